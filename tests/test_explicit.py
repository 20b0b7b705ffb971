"""The paper's explicit tracking: exact following, clean stops, the 2×2 system, invariance.

Truths used here: the path itself (sampled independently of the integration), the 2×2
system assembled in numpy from ``model.F``, the model's own dynamics at random states,
Remark 1 (invariance), Simpson's rule on the output samples (energy), scipy's Radau as a
second integrator of the closed loop (stop times), and ``models.simulate`` replaying the
computed field open loop (the trajectory).
"""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import simpson, solve_ivp

from models.params import SwimmerParams
from models.simulate import simulate
from models.swimmer import build_model
from ocp.explicit import STATUSES, ExplicitOptions, explicit_field, track
from ocp.paths import Circle, Line, Wavy
from ocp.plots import D_map, joint_positions, snapshots, timeseries
from ocp.solution import Solution

PARAMS = SwimmerParams.paper()  # α0 = π/4
TAU_S: float = PARAMS.scales.time_s
ELL_UM: float = PARAMS.length_um
T_S: float = 100 * TAU_S
"""Horizon of the runs: 100 τ ≈ 1.5 ms."""
RTOL: float = ExplicitOptions().rtol
"""The integrator's default relative tolerance (1e-10)."""
RADAU_RTOL: float = 1e-10
"""scipy's Radau, the second integrator of the stop-time checks (atol 1e-2 of it)."""
PHASE_FACTOR: float = 10.0
"""An integration at relative tolerance rtol over [0, t] shifts the trajectory in time by
up to about rtol·t (the stop-time offsets measured here are 0.05–2 times (rtol + Radau's
rtol)·t); the checks allow this many times that."""


@pytest.fixture(scope="module")
def model():
    return build_model(PARAMS)


@pytest.fixture(scope="module")
def circle_run(model):
    # Completes (r = 2 μm, heading ⟂ to the body, clockwise; the same circle as the
    # registry's scenario 'circle').
    path = Circle(radius_um=2.0, period_s=T_S, heading_rad=math.pi / 2, counterclockwise=False)
    return path, track(model, path, T_S, options=ExplicitOptions(n_out=1001))


@pytest.fixture(scope="module")
def alignment_run(model):
    # Moving away from the body (the swimmer lies along +x from the tracked point).
    path = Line(direction_rad=math.pi, speed_um_per_s=5.0 / T_S)
    opts = ExplicitOptions(D_min=1e-3)
    return opts, track(model, path, T_S, options=opts)


def _as_2x2_numpy(model, sol: Solution, path, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A, b of the 2×2 system and H at row k, through numpy from model.F's values (nondim)."""
    sc = PARAMS.scales
    alpha = sol.Z[k, 3:]
    F0, F1, F2 = (np.array(v).ravel() for v in model.F(alpha))
    A = np.array([[F1[0], F2[0]], [F1[1], F2[1]]])
    th = sol.Z[k, 2]
    v = path.velocity(np.array([sol.t[k]]))[0] / sc.velocity_um_per_s
    r_minus = np.array([[math.cos(th), math.sin(th)], [-math.sin(th), math.cos(th)]])
    b = -F0[:2] + r_minus @ v
    return A, b, sol.H[k] / sc.field_mT


def test_completed_run_tracks_to_integrator_tolerance(circle_run) -> None:
    path, sol = circle_run
    assert sol.status == "completed" and sol.success
    assert sol.method == "explicit" and sol.control == "continuous"
    assert sol.stats["t_stop_s"] == pytest.approx(T_S, rel=1e-12)
    # Truth: the path itself, sampled independently of the integration. The integrator
    # (rtol 1e-10, atol 1e-12 ℓ) integrates ẋ = f′(t); the requirement is ≤ 1e-6 ℓ, and
    # at this tolerance it stays ~1e-10 ℓ (1e-9 ℓ allows for the phase error rtol·t).
    err = np.linalg.norm(sol.Z[:, :2] - path.sample(sol.t), axis=1)
    assert np.max(err) <= 1e-6 * ELL_UM
    assert np.max(err) <= PHASE_FACTOR * RTOL * (T_S / TAU_S) * ELL_UM
    np.testing.assert_allclose(sol.p_ref, path.sample(sol.t), atol=1e-12)
    # the circle returns to its start
    np.testing.assert_allclose(sol.Z[-1, :2], sol.Z[0, :2], atol=1e-6 * ELL_UM)
    for key in ("t_stop_s", "event", "wall_time_s", "n_rhs", "n_jac", "integrator_calls"):
        assert key in sol.stats
    assert sol.stats["event"] is None and sol.stats["n_rhs"] > 0
    # one CVODES call integrates a run that completes
    assert sol.stats["integrator_calls"] == 1


def test_computed_field_solves_the_2x2_system(model, circle_run) -> None:
    # Second route: the 2×2 system assembled in numpy from model.F at the stored states;
    # residual relative to |A||H| + |b| at round-off level (≤ 1e-10 asked).
    path, sol = circle_run
    for k in np.linspace(0, len(sol.t) - 1, 25).astype(int):
        A, b, H = _as_2x2_numpy(model, sol, path, k)
        res = np.linalg.norm(A @ H - b)
        assert res <= 1e-10 * (np.linalg.norm(A) * np.linalg.norm(H) + np.linalg.norm(b))
        # and D is the determinant of that matrix
        assert float(model.D(sol.Z[k, 3:])) == pytest.approx(np.linalg.det(A), rel=1e-12)


def test_feedback_makes_the_position_follow_the_path_at_any_state(model) -> None:
    # The defining property, checked at random states (not on a trajectory): the
    # model's own dynamics under H(t, Z) move (x, y) with the path's velocity.
    sc = PARAMS.scales
    path = Wavy(direction_rad=0.3, speed_um_per_s=5e3, amplitude_um=1.0, wavelength_um=4.0)
    fb = explicit_field(model, path.functions(sc))
    rng = np.random.default_rng(3)
    for _ in range(20):
        Z = np.concatenate([rng.normal(size=2), rng.uniform(-math.pi, math.pi, 1), rng.uniform(0.3, 2.5, 2) * rng.choice([-1, 1], 2)])
        t = rng.uniform(0, T_S / TAU_S)
        H = np.array(fb(t, Z)).ravel()
        zdot = np.array(model.dynamics(Z, H)).ravel()
        v = path.velocity(np.array([t * TAU_S]))[0] / sc.velocity_um_per_s
        np.testing.assert_allclose(zdot[:2], v, rtol=1e-10, atol=1e-12 * max(1.0, float(np.max(np.abs(H)))))


def _radau_stop_offset(model, path, sol: Solution, level) -> float:
    """How far (τ) the reported stop is from where scipy's Radau puts it: the closed loop
    (explicit_field and model.dynamics) integrated by Radau from the reported state at the
    last output time before the stop to the reported stop time; there, the stopped level
    minus its value at the reported stop state, divided by the level's rate. ``level`` is
    a function (t, Z) → CasADi scalar (nondimensional)."""
    sc = PARAMS.scales
    fb = explicit_field(model, path.functions(sc))
    t, Z = ca.SX.sym("t"), ca.SX.sym("Z", model.nx)
    f = model.dynamics(Z, fb(t, Z))
    g = level(t, Z)
    rhs, jac = ca.Function("f", [t, Z], [f]), ca.Function("J", [t, Z], [ca.jacobian(f, Z)])
    g_rate = ca.Function("g", [t, Z], [g, ca.jtimes(g, Z, f) + ca.jacobian(g, t)])
    z = sol.Z[-2].copy()
    z[:2] /= ELL_UM
    t0, t1 = sol.t[-2] / TAU_S, sol.t[-1] / TAU_S
    res = solve_ivp(lambda tt, zz: np.array(rhs(tt, zz)).ravel(), (t0, t1), z, method="Radau",
                    jac=lambda tt, zz: np.array(jac(tt, zz)), rtol=RADAU_RTOL, atol=1e-2 * RADAU_RTOL)
    assert res.status == 0
    z_stop = sol.Z[-1].copy()
    z_stop[:2] /= ELL_UM
    g_radau, rate = (float(v) for v in g_rate(t1, res.y[:, -1]))
    g_reported = float(g_rate(t1, z_stop)[0])
    offset = (g_radau - g_reported) / rate
    print(f"stop at {t1:.12g} τ: Radau puts it {offset:+.2e} τ away ({res.nfev} right-hand sides)")
    return offset


def _stop_tolerance_tau(sol: Solution) -> float:
    """Allowed stop-time offset (τ): the phase error of both integrations over [0, t_stop]."""
    return PHASE_FACTOR * (RTOL + RADAU_RTOL) * max(1.0, sol.stats["t_stop_tau"])


def test_alignment_stops_on_its_event_before_the_integrator_fails(model, alignment_run) -> None:
    opts, sol = alignment_run
    assert sol.status == "alignment" and not sol.success
    assert sol.stats["event"] == "alignment"
    assert "termination event" in sol.stats["message"]
    assert sol.stats["t_stop_s"] < T_S
    # D at the stop, from the stored state through the model: at the threshold. The stop
    # is located by a Newton iteration on the time to a margin of ~1e-15 (1e-12 relative
    # at most), so D_stop equals D_min to ~1e-10 relative, from either side.
    D_stop = float(model.D(sol.Z[-1, 3:]))
    assert D_stop <= opts.D_min * (1 + 1e-8)
    assert D_stop >= opts.D_min * (1 - 1e-8)
    assert np.all(sol.D[:-1] > opts.D_min)
    # the shape is straightening (D = 0 only at α = 0) and H∥ blows up
    assert np.max(np.abs(sol.Z[-1, 3:])) < 0.05
    assert abs(sol.H[-1, 0]) > 100 * np.linalg.norm(sol.H[1])
    # a second integrator (scipy's Radau) reaches D_min at the same time
    path = Line(direction_rad=math.pi, speed_um_per_s=5.0 / T_S)
    offset = _radau_stop_offset(model, path, sol, lambda t, Z: model.D(Z[3:]))
    assert abs(offset) <= _stop_tolerance_tau(sol)
    # with a tenfold lower threshold the same path stops later, still on the event
    later = track(model, path, T_S, options=ExplicitOptions(D_min=1e-4))
    assert later.status == "alignment"
    assert later.stats["t_stop_s"] > sol.stats["t_stop_s"]
    assert later.max_field_mT > sol.max_field_mT


def test_alignment_time_converges_as_D_min_vanishes(model) -> None:
    # The shape straightens at a finite time t* (D = 0 there and the field is infinite):
    # the stop times for D_min → 0 increase towards t*, by ever smaller increments, and
    # each is where a second integrator (scipy's Radau) puts the crossing.
    path = Line(direction_rad=math.pi, speed_um_per_s=5.0 / T_S)
    d_mins = (1e-3, 1e-4, 1e-5, 1e-6)
    runs = [track(model, path, T_S, options=ExplicitOptions(D_min=d)) for d in d_mins]
    assert all(r.status == "alignment" for r in runs)
    t_stop = np.array([r.stats["t_stop_tau"] for r in runs])
    steps = np.diff(t_stop)
    assert np.all(steps > 0)
    assert np.all(steps[1:] < 0.5 * steps[:-1])  # measured ≈ 1/10 per decade of D_min
    print(f"alignment: D_min={d_mins} t_stop={t_stop.tolist()} τ")
    for d, r in zip(d_mins, runs):
        assert float(model.D(r.Z[-1, 3:])) == pytest.approx(d, rel=1e-8)
    offset = _radau_stop_offset(model, path, runs[-1], lambda t, Z: model.D(Z[3:]))
    assert abs(offset) <= _stop_tolerance_tau(runs[-1])


def test_folding_run_stops_at_pi(model) -> None:
    # Towards the body, 20 μm in 20 τ: α1 reaches π first.
    path = Line(direction_rad=0.0, speed_um_per_s=20.0 / (20 * TAU_S))
    sol = track(model, path, 20 * TAU_S)
    assert sol.status == "folding" and sol.stats["event"] == "folding"
    assert np.max(np.abs(sol.Z[-1, 3:])) == pytest.approx(math.pi, abs=1e-9)
    assert np.all(np.max(np.abs(sol.Z[:-1, 3:]), axis=1) < math.pi)
    assert sol.min_D > ExplicitOptions().D_min  # not an alignment
    j = int(np.argmax(np.abs(sol.Z[-1, 3:])))
    offset = _radau_stop_offset(model, path, sol, lambda t, Z: ca.fabs(Z[3 + j]))
    assert abs(offset) <= _stop_tolerance_tau(sol)
    # a lower limit stops earlier on the same path
    early = track(model, path, 20 * TAU_S, options=ExplicitOptions(alpha_limit_rad=2.5))
    assert early.status == "folding"
    assert np.max(np.abs(early.Z[-1, 3:])) == pytest.approx(2.5, abs=1e-9)
    assert early.stats["t_stop_s"] < sol.stats["t_stop_s"]


def test_field_bound_stops_at_the_bound(model) -> None:
    # The same straight line towards the body needs ~375 mT (unbounded run); cap at 100.
    path = Line(direction_rad=0.0, speed_um_per_s=5.0 / T_S)
    sol = track(model, path, T_S, options=ExplicitOptions(H_max_mT=100.0))
    assert sol.status == "field_bound"
    assert np.linalg.norm(sol.H[-1]) == pytest.approx(100.0, rel=1e-9)
    assert np.all(np.linalg.norm(sol.H[:-1], axis=1) < 100.0)
    fb = explicit_field(model, path.functions(PARAMS.scales))
    offset = _radau_stop_offset(model, path, sol, lambda t, Z: ca.norm_2(fb(t, Z)))
    assert abs(offset) <= _stop_tolerance_tau(sol)


def test_rotating_path_and_orientation_leaves_body_fields_unchanged(model, circle_run) -> None:
    # Remark 1 of the paper (invariance under rotations and translations). Both runs
    # carry their own integration error (≲ 1e-9 relative at rtol 1e-10): 1e-6 relative.
    path, sol = circle_run
    phi = 1.0
    turned = Circle(radius_um=2.0, period_s=T_S, heading_rad=math.pi / 2 + phi, counterclockwise=False, start_um=(3.0, -4.0))
    other = track(model, turned, T_S, theta0_rad=phi, options=ExplicitOptions(n_out=1001))
    assert other.status == "completed"
    np.testing.assert_allclose(other.H, sol.H, rtol=0, atol=1e-6 * np.max(np.abs(sol.H)))
    np.testing.assert_allclose(other.Z[:, 2] - phi, sol.Z[:, 2], atol=1e-6)
    np.testing.assert_allclose(other.Z[:, 3:], sol.Z[:, 3:], atol=1e-6)
    assert other.energy_mT2_s == pytest.approx(sol.energy_mT2_s, rel=1e-6)


def test_energy_quadrature_matches_simpson_on_the_samples(circle_run) -> None:
    # Second route: Simpson's rule on |H|² at the 1001 outputs (h = 0.1 τ; the error
    # h⁴-order is ~1e-8 relative for this smooth field), against the integrated state.
    _, sol = circle_run
    e = simpson(np.sum(sol.H**2, axis=1), x=sol.t)
    assert sol.energy_mT2_s == pytest.approx(e, rel=1e-6)


def test_field_replayed_open_loop_reproduces_the_trajectory(circle_run) -> None:
    # models.simulate (CVODES, rtol 1e-10) replays the computed field open loop, linearly
    # interpolated between the output samples. Linear interpolation is second order, so
    # the replay converges to the explicit trajectory like h²: halving h divides the gap
    # by 4 (the field's integration error, ~1e-10, is far below both gaps). A field that
    # did not produce this trajectory would converge to another one.
    path, coarse = circle_run
    fine = track(PARAMS, path, T_S, options=ExplicitOptions(n_out=2 * (len(coarse.t) - 1) + 1))
    gaps = []
    for sol in (coarse, fine):
        replay = simulate(PARAMS, sol.Z[0], sol.t, sol.H, frame="body", kind="pwl")
        assert replay.success
        gaps.append(float(np.max(np.linalg.norm(replay.Z[:, :2] - sol.Z[:, :2], axis=1))))
    order = math.log2(gaps[0] / gaps[1])
    print(f"open-loop replay: gap {gaps[0] / ELL_UM:.3e} → {gaps[1] / ELL_UM:.3e} ℓ, order {order:.3f}")
    assert order == pytest.approx(2.0, abs=0.1)
    assert gaps[1] <= 1e-3 * ELL_UM


def test_given_start_state(model, circle_run) -> None:
    path, sol = circle_run
    z0 = PARAMS.rest_state(0.0, 0.0, 0.0)
    same = track(model, path, T_S, Z0=z0, options=ExplicitOptions(n_out=1001))
    np.testing.assert_allclose(same.H, sol.H, rtol=0, atol=1e-9 * np.max(np.abs(sol.H)))
    off = [0.3, 0.4, 0.0, 0.0, math.pi / 4]
    with pytest.raises(ValueError, match=r"0\.5 μm"):
        track(model, path, T_S, Z0=off)


def test_stop_condition_at_start(model) -> None:
    # D(0, π/4) ≈ 3.6: a threshold above it stops at once, without integrating.
    sol = track(model, Line(speed_um_per_s=1e3), T_S, options=ExplicitOptions(D_min=4.0))
    assert sol.status == "alignment" and sol.stats["t_stop_s"] == 0.0 and sol.stats["n_rhs"] == 0


def test_integrator_failure_is_reported_with_what_was_computed(model) -> None:
    # CVODES refuses a tolerance below double precision at its first step: a failure at
    # t = 0, reported with its message, not an exception.
    path = Line(direction_rad=math.pi / 2, speed_um_per_s=5.0 / T_S)
    sol = track(model, path, T_S, options=ExplicitOptions(rtol=1e-16, atol=1e-20))
    assert sol.status == "integrator_failed" and not sol.success
    assert sol.stats["event"] is None and sol.stats["t_stop_s"] == 0.0
    assert "CV_TOO_MUCH_ACC" in sol.stats["message"]
    assert len(sol.t) == 1 and np.all(np.isfinite(sol.Z))
    # D_min below what double precision can resolve: the field outgrows the integrator
    # before D reaches it; the trajectory up to the last check time reached is kept.
    away = Line(direction_rad=math.pi, speed_um_per_s=5.0 / T_S)
    deep = track(model, away, T_S, options=ExplicitOptions(D_min=1e-200, n_out=101))
    assert deep.status == "integrator_failed"
    t_align = track(model, away, T_S, options=ExplicitOptions(D_min=1e-6)).stats["t_stop_tau"]
    assert t_align - 1.0 < deep.stats["t_stop_tau"] <= t_align  # within a check interval (≤ 1 τ here)
    assert len(deep.t) == 101 and np.all(np.isfinite(deep.Z)) and np.all(np.isfinite(deep.H))
    np.testing.assert_allclose(np.diff(deep.t), deep.t[-1] / 100, rtol=1e-9)


def test_other_integrator_settings_give_the_same_run(model, circle_run) -> None:
    # Adams instead of BDF, and a step limit (each step ≤ max_step_tau, so at least
    # T/max_step_tau of them): the same trajectory to the integrators' tolerance.
    path, ref = circle_run
    n = len(ref.t)
    adams = track(model, path, T_S, options=ExplicitOptions(n_out=n, method="adams"))
    capped = track(model, path, T_S, options=ExplicitOptions(n_out=n, max_step_tau=0.05))
    assert capped.stats["n_steps"] >= (T_S / TAU_S) / 0.05
    for sol in (adams, capped):
        assert sol.status == "completed"
        np.testing.assert_allclose(sol.Z, ref.Z, rtol=0, atol=PHASE_FACTOR * RTOL * (T_S / TAU_S) * ELL_UM)
        assert sol.energy_mT2_s == pytest.approx(ref.energy_mT2_s, rel=1e-7)


def test_solution_saves_and_loads(tmp_path, alignment_run) -> None:
    _, sol = alignment_run
    sol.save(tmp_path / "run")
    back = Solution.load(tmp_path / "run")
    assert back.status == sol.status and back.stats["event"] == "alignment"
    np.testing.assert_allclose(back.H, sol.H, rtol=1e-11)
    assert back.path == sol.path and back.T_s == sol.T_s
    assert set(STATUSES) >= {back.status}


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"D_min": 0.0}, "D_min"),
        ({"D_min": float("nan")}, "D_min"),
        ({"H_max_mT": -1.0}, "H_max_mT"),
        ({"alpha_limit_rad": 4.0}, "alpha_limit_rad"),
        ({"rtol": 0.0}, "rtol"),
        ({"atol": "small"}, "atol"),
        ({"n_out": 1}, "n_out"),
        ({"n_out": 10.5}, "n_out"),
        ({"max_step_tau": 0.0}, "max_step_tau"),
        ({"method": "RK45"}, "method"),
    ],
)
def test_options_validation(kwargs, field) -> None:
    with pytest.raises(ValueError) as err:
        ExplicitOptions(**kwargs)
    assert field in str(err.value)
    assert repr(next(iter(kwargs.values()))) in str(err.value)


def test_track_validation(model) -> None:
    path = Line(speed_um_per_s=1e3)
    with pytest.raises(ValueError, match="T_s"):
        track(model, path, -1.0)
    with pytest.raises(ValueError, match="path"):
        track(model, "line", T_S)
    with pytest.raises(ValueError, match="Z0"):
        track(model, path, T_S, Z0=[0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="params_or_model"):
        track(None, path, T_S)


def test_joint_positions_and_figures(circle_run) -> None:
    _, sol = circle_run
    pts = joint_positions(PARAMS, sol.Z)
    assert pts.shape == (len(sol.t), 4, 2)
    # every segment has length ℓ; S1 points along θ from the tracked point
    np.testing.assert_allclose(np.linalg.norm(np.diff(pts, axis=1), axis=2), ELL_UM, rtol=1e-12)
    d1 = pts[:, 1] - pts[:, 0]
    np.testing.assert_allclose(np.arctan2(d1[:, 1], d1[:, 0]), np.angle(np.exp(1j * sol.Z[:, 2])), atol=1e-12)
    import matplotlib.pyplot as plt

    for fig in (snapshots(sol), timeseries(sol), D_map(PARAMS, n=41, solutions=[sol])):
        assert fig.axes
        plt.close(fig)
