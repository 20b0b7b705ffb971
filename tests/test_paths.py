"""Reference paths: derivatives, spline interpolation, time maps, JSON round trips, validation."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from models.params import SwimmerParams
from ocp.paths import Circle, Line, Path, SpeedProfile, Spline, TimeShift, Wavy, path_from_dict

T_S: float = 1.5e-3
"""Horizon (s) used for the sample paths (about 100 τ)."""

WAYPOINTS_UM: tuple[tuple[float, float], ...] = ((0.0, 0.0), (2.0, 1.0), (4.0, -0.5), (6.0, 0.5), (8.0, 0.0))
KNOTS_S: tuple[float, ...] = (0.0, 2e-4, 7e-4, 1.1e-3, 1.5e-3)


def sample_paths() -> list[Path]:
    line = Line(start_um=(1.0, -2.0), direction_rad=0.7, speed_um_per_s=3.0e3)
    wavy = Wavy(start_um=(0.5, 0.5), direction_rad=-0.4, speed_um_per_s=6.0e3, amplitude_um=1.0, wavelength_um=4.0, phase_rad=0.3)
    return [
        line,
        Circle(radius_um=2.0, period_s=T_S, start_um=(1.0, 1.0), heading_rad=1.2, counterclockwise=False),
        wavy,
        Spline(WAYPOINTS_UM, times_s=KNOTS_S),
        Spline(WAYPOINTS_UM, duration_s=T_S),
        SpeedProfile(wavy, "smoothstep", duration_s=T_S),
        SpeedProfile(line, "ramp", ramp_s=3e-4, rate=0.5),
        SpeedProfile(wavy, "uniform", rate=2.0),
    ]


@pytest.mark.parametrize("path", sample_paths(), ids=lambda p: type(p).__name__)
def test_velocity_matches_central_differences(path: Path) -> None:
    # Truth: central differences of the sampled position, a second route to p'.
    # Step h = 1e-8 s (T/1.5e5): truncation h²|p'''|/6 ≲ 1e-4 μm/s for these paths,
    # round-off ~ 1e-16·10 μm/h ≈ 1e-7 μm/s; speeds are ~1e3-1e4 μm/s, so 1e-6
    # relative leaves a margin of ~10 over both. Times avoid the spline knots.
    t = np.linspace(0.013, 0.987, 37) * T_S
    h = 1e-8
    fd = (path.sample(t + h) - path.sample(t - h)) / (2 * h)
    ad = path.velocity(t)
    scale = float(np.max(np.linalg.norm(ad, axis=1)))
    assert scale > 0
    np.testing.assert_allclose(ad, fd, rtol=0, atol=1e-6 * scale)


def test_nondimensional_functions_match_physical_velocity() -> None:
    # p(t/τ)·ℓ = sample(t) and v·ℓ/τ = velocity(t): the same path in the two unit systems.
    sc = SwimmerParams.paper().scales
    path = sample_paths()[2]
    pf = path.functions(sc)
    t = np.linspace(0.0, T_S, 7)
    p_nd = np.array([np.array(pf.p(tk / sc.time_s)).ravel() for tk in t])
    v_nd = np.array([np.array(pf.v(tk / sc.time_s)).ravel() for tk in t])
    np.testing.assert_allclose(p_nd * sc.length_um, path.sample(t), rtol=1e-13, atol=1e-12)
    np.testing.assert_allclose(v_nd * sc.velocity_um_per_s, path.velocity(t), rtol=1e-12, atol=1e-9)


def test_spline_matches_scipy_natural_cubic_spline() -> None:
    # Independent truth: scipy's CubicSpline with natural end conditions, same data.
    spline = Spline(WAYPOINTS_UM, times_s=KNOTS_S)
    ref = CubicSpline(np.asarray(KNOTS_S), np.asarray(WAYPOINTS_UM), bc_type="natural")
    t = np.linspace(0.0, T_S, 301)
    np.testing.assert_allclose(spline.sample(t), ref(t), rtol=0, atol=1e-12)
    np.testing.assert_allclose(spline.velocity(t), ref(t, 1), rtol=1e-10, atol=1e-6)
    # passes through the waypoints at the knot times (the data itself)
    np.testing.assert_allclose(spline.sample(np.asarray(KNOTS_S)), np.asarray(WAYPOINTS_UM), atol=1e-12)


def test_spline_uniform_knots() -> None:
    spline = Spline(WAYPOINTS_UM, duration_s=T_S)
    np.testing.assert_allclose(spline.knots_s, np.linspace(0.0, T_S, len(WAYPOINTS_UM)))
    np.testing.assert_allclose(spline.sample(spline.knots_s), np.asarray(WAYPOINTS_UM), atol=1e-12)


def test_circle_closes_and_keeps_its_radius() -> None:
    c = Circle(radius_um=1.5, period_s=T_S, start_um=(2.0, -1.0), heading_rad=0.4, counterclockwise=True)
    t = np.linspace(0.0, T_S, 50)
    p = c.sample(t)
    np.testing.assert_allclose(p[-1], p[0], atol=1e-12)
    # centre: 1.5 μm to the left of the heading
    centre = np.array([2.0, -1.0]) + 1.5 * np.array([-math.sin(0.4), math.cos(0.4)])
    np.testing.assert_allclose(np.linalg.norm(p - centre, axis=1), 1.5, rtol=1e-12)
    v0 = c.velocity(np.array([0.0]))[0]
    np.testing.assert_allclose(v0 / np.linalg.norm(v0), [math.cos(0.4), math.sin(0.4)], atol=1e-12)
    # length = 2πr (trapezoid on 2001 points: relative error ~1e-7)
    assert c.length(T_S) == pytest.approx(2 * math.pi * 1.5, rel=1e-6)


def test_wavy_advances_along_its_direction() -> None:
    w = Wavy(start_um=(1.0, 2.0), direction_rad=0.5, speed_um_per_s=4.0e3, amplitude_um=0.8, wavelength_um=3.0)
    t = np.linspace(0.0, T_S, 400)
    p = w.sample(t) - np.array([1.0, 2.0])
    e = np.array([math.cos(0.5), math.sin(0.5)])
    n = np.array([-math.sin(0.5), math.cos(0.5)])
    np.testing.assert_allclose(p @ e, 4.0e3 * t, atol=1e-12)
    np.testing.assert_allclose(p @ n, 0.8 * np.sin(2 * math.pi * 4.0e3 * t / 3.0), atol=1e-12)
    np.testing.assert_allclose(w.global_line(T_S)[1], [1.0, 2.0] + 4.0e3 * T_S * e)


def test_speed_profiles() -> None:
    base = Line(direction_rad=0.3, speed_um_per_s=2.0e3)
    smooth = SpeedProfile(base, "smoothstep", duration_s=T_S)
    # smoothstep: same end points as the base path over [0, T], at rest at both ends
    np.testing.assert_allclose(smooth.sample(np.array([0.0, T_S])), base.sample(np.array([0.0, T_S])), atol=1e-12)
    np.testing.assert_allclose(smooth.velocity(np.array([0.0, T_S])), 0.0, atol=1e-9)
    # peak speed 1.5× the mean at T/2 (s' = 6u(1−u) at u = 1/2)
    assert np.linalg.norm(smooth.velocity(np.array([T_S / 2]))[0]) == pytest.approx(1.5 * 2.0e3, rel=1e-12)
    ramp = SpeedProfile(base, "ramp", ramp_s=2e-4, rate=0.5)
    np.testing.assert_allclose(ramp.velocity(np.array([0.0]))[0], 0.0, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(ramp.velocity(np.array([3e-4, 1e-3])), axis=1), 0.5 * 2.0e3, rtol=1e-12)
    # after the ramp, the clock lags by ramp/2: s(t) = rate (t − ramp/2)
    np.testing.assert_allclose(ramp.sample(np.array([1e-3]))[0], base.sample(np.array([0.5 * (1e-3 - 1e-4)]))[0], atol=1e-12)
    uniform = SpeedProfile(base, "uniform", rate=2.0)
    np.testing.assert_allclose(uniform.sample(np.array([4e-4])), base.sample(np.array([8e-4])), atol=1e-12)


@pytest.mark.parametrize("path", sample_paths(), ids=lambda p: type(p).__name__)
def test_json_round_trip(path: Path) -> None:
    text = json.dumps(path.to_dict())
    back = path_from_dict(json.loads(text))
    assert back == path
    t = np.linspace(0.0, T_S, 11)
    np.testing.assert_array_equal(back.sample(t), path.sample(t))


@pytest.mark.parametrize(
    "make, field, value",
    [
        (lambda: Line(speed_um_per_s=-1.0), "speed_um_per_s", "-1.0"),
        (lambda: Line(start_um=(0.0, float("nan"))), "start_um[1]", "nan"),
        (lambda: Circle(radius_um=0.0), "radius_um", "0.0"),
        (lambda: Circle(counterclockwise="yes"), "counterclockwise", "'yes'"),
        (lambda: Wavy(wavelength_um=0.0), "wavelength_um", "0.0"),
        (lambda: Wavy(amplitude_um=-0.5), "amplitude_um", "-0.5"),
        (lambda: Spline(((0.0, 0.0),)), "waypoints_um", "1"),
        (lambda: Spline(((0.0, 0.0), (1.0, 2.0, 3.0))), "waypoints_um[1]", "(1.0, 2.0, 3.0)"),
        (lambda: Spline(((0.0, 0.0), (1.0, 1.0)), times_s=(0.0, 0.0)), "times_s", "0.0"),
        (lambda: Spline(((0.0, 0.0), (1.0, 1.0)), times_s=(1e-4, 2e-4)), "times_s[0]", "0.0001"),
        (lambda: Spline(((0.0, 0.0), (1.0, 1.0)), times_s=(0.0,)), "times_s", "1"),
        (lambda: SpeedProfile(Line(), "warp"), "kind", "'warp'"),
        (lambda: SpeedProfile(Line(), "ramp", ramp_s=0.0), "ramp_s", "0.0"),
        (lambda: SpeedProfile("line"), "path", "'line'"),
        (lambda: path_from_dict({"type": "Ellipse"}), "path type", "'Ellipse'"),
        (lambda: path_from_dict({"type": "Line", "speed": 1.0}), "speed", "Line"),
    ],
)
def test_validation_names_field_and_value(make, field: str, value: str) -> None:
    with pytest.raises(ValueError) as err:
        make()
    assert field in str(err.value)
    assert value in str(err.value)


def test_time_shift_path():
    """TimeShift is the path delayed, starting off it and rejoining it at return_s."""
    base = Circle(radius_um=2.0, period_s=1e-3)
    sh = TimeShift(base, 2e-4, (0.3, -0.1), 1e-4)
    assert sh.sample(np.array([0.0]))[0] == pytest.approx(base.sample(np.array([2e-4]))[0] + [0.3, -0.1], abs=1e-12)
    t = np.array([1e-4, 3e-4, 5e-4])
    assert sh.sample(t) == pytest.approx(base.sample(t + 2e-4), abs=1e-12)
    assert path_from_dict(sh.to_dict()) == sh
