"""Tests of ocp.gait, ocp.sinusoid and the gait library (scenarios.gaits).

Truths, and where they come from:
* invariance (the paper's Remark 1): a gait's field rotated by φ, started from the start state
  rotated by φ, gives the displacement rotated by φ and the same turn and shape; two CVODES
  runs of the same motion written in two frames;
* zero field: the rest shape is the only periodic shape (it is a stable equilibrium, see the
  README) and nothing moves; and the least-energy primitive with g = 0 is the zero field
  (E ≥ 0, with equality only there);
* re-simulation: CVODES (rtol 1e-10) against the collocation, with the tolerance taken from the
  collocation's own grid error (the same field collocated on the same mesh at a higher
  degree), and the README's 1 % per-cycle criterion over 20 cycles from the start state and
  from rest;
* the optimum against its initial guess: the best sinusoid's steady orbit, projected on the
  gait grid, is a feasible stroke of the same problem, so the optimum is at least as fast;
* files: a saved library loads back to the same numbers (CSV precision) and its gaits still
  re-simulate to their g.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from models.params import SwimmerParams
from models.swimmer import SwimmerModel
from ocp.gait import (
    VERIFY_RTOL,
    CycleGuess,
    Gait,
    GaitLibrary,
    GaitProblem,
    GaitSolver,
    verify_gait,
)
from ocp.sinusoid import steady_orbit
from ocp.solver import IpoptOptions
from scenarios.__main__ import main as cli
from scenarios.gaits import GaitSpecError, load_spec, spec_from_dict

HMAX_MT = 200.0
"""Bound of the test gaits: under 200 mT the heading locks within about 10 cycles from rest
(under 50 mT it takes 30–60), so the verification runs stay short."""
SIN_BETA_RAD = 1.3
SIN_PERIOD_TAU = 4.0
"""The test sinusoid (near the best at 200 mT, measured: 9.15e3 um/s)."""
TURN_RADIUS_UM = 20.0
"""Radius of the turning test gait: dtheta = (straight distance per cycle) / R."""
CVODES_TOL_ELL = 1e-8
"""CVODES error of one cycle (ℓ): rtol 1e-10 on O(1) states over a few thousand steps."""
GRID_SAFETY = 2.0
"""|e_coarse| ≤ |g_coarse − g_fine| + |e_fine| ≤ 2 |g_coarse − g_fine| when the finer
collocation (two more degrees on the same mesh) has at most half the error, which it has
many times over (measured: 1e-3 of it)."""
ROTATION_TOL_UM = 1e-5
"""Two CVODES runs of one motion in two frames agree to their error: rtol 1e-10 relative on
|Z| ≲ 5 (ℓ, rad) accumulated over ~1e4 steps, ≤ 1e-5 ℓ; taken in μm (ℓ = 10 μm) with margin."""


@pytest.fixture(scope="module")
def params() -> SwimmerParams:
    return SwimmerParams.paper()


@pytest.fixture(scope="module")
def orbit(paper_model: SwimmerModel):
    tau = paper_model.params.scales.time_s
    return steady_orbit(paper_model, HMAX_MT, SIN_BETA_RAD, SIN_PERIOD_TAU * tau)


@pytest.fixture(scope="module")
def solver(paper_model: SwimmerModel) -> GaitSolver:
    return GaitSolver(paper_model, HMAX_MT)


@pytest.fixture(scope="module")
def straight(solver: GaitSolver, params: SwimmerParams, orbit) -> Gait:
    """The fastest gait at the test sinusoid's period (direction free), verified."""
    problem = GaitProblem(params, HMAX_MT, mode="speed", period_s=orbit.period_s, name="straight")
    return solver.solve(problem, CycleGuess.from_sinusoid(orbit, solver.grid.N, params))


@pytest.fixture(scope="module")
def turning(solver: GaitSolver, params: SwimmerParams, straight: Gait) -> Gait:
    """Progress along the straight gait's direction while turning left at radius TURN_RADIUS_UM."""
    problem = GaitProblem(params, HMAX_MT, mode="speed", direction_rad=straight.direction_rad,
                          turn_rad=straight.distance_um / TURN_RADIUS_UM, period_s=straight.period_s, name="turning")
    return solver.solve(problem, straight)


# ---- validation -------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"mode": "sprint"}, "mode"),
        ({"hmax_mT": 0.0}, "hmax_mT"),
        ({"hmax_mT": float("nan")}, "hmax_mT"),
        ({"mode": "primitive"}, "g"),
        ({"g": (1.0, 0.0, 0.0)}, "primitive"),
        ({"mode": "efficiency"}, "min_speed_um_per_s"),
        ({"min_speed_um_per_s": 10.0}, "efficiency"),
        ({"period_s": -1.0}, "period_s"),
        ({"period_s": 1e-4, "period_bounds_s": (1e-5, 1e-4)}, "not both"),
        ({"period_bounds_s": (2e-4, 1e-4)}, "period_bounds_s"),
        ({"delta": -0.1}, "delta"),
        ({"alpha_margin_rad": 4.0}, "alpha_margin_rad"),
        ({"name": "a/b"}, "name"),
        ({"turn_rad": "left"}, "turn_rad"),
    ],
)
def test_problem_rejects_bad_values(params: SwimmerParams, kwargs: dict, field: str) -> None:
    base = {"hmax_mT": 50.0}
    base.update(kwargs)
    with pytest.raises(ValueError, match=field):
        GaitProblem(params, **base)


def test_gait_and_library_reject_bad_records(straight: Gait) -> None:
    with pytest.raises(ValueError, match="t_s"):
        replace(straight, t_s=straight.t_s[::-1])
    with pytest.raises(ValueError, match="H_start_mT"):
        replace(straight, H_start_mT=straight.H_start_mT[:-1])
    with pytest.raises(ValueError, match="unique"):
        GaitLibrary(params=straight.params, hmax_mT=HMAX_MT, gaits=(straight, straight))
    with pytest.raises(ValueError, match="another swimmer"):
        GaitLibrary(params=SwimmerParams.paper(alpha0=0.5), hmax_mT=HMAX_MT, gaits=(straight,))


def test_load_of_a_folder_without_library_is_a_value_error(tmp_path) -> None:
    with pytest.raises(ValueError, match="library.json"):
        GaitLibrary.load(tmp_path)


# ---- the bookkeeping: invariance and zero field -----------------------------------------------
@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    phi=st.floats(-math.pi, math.pi),
    x0=st.floats(-50.0, 50.0),
    y0=st.floats(-50.0, 50.0),
)
def test_rotated_gait_does_the_rotated_motion(straight: Gait, phi: float, x0: float, y0: float) -> None:
    # Remark 1: lab field r_φ H_start from (x0, y0, φ, α_start) moves the pose by r_φ(Δx, Δy), φ + Δθ
    _, Z = straight.simulate_cycles(1, Z0=straight.start_state(x0, y0, phi), heading_rad=phi)
    x, y, th = straight.compose((x0, y0, phi))
    assert abs(Z[-1, 0] - x) <= ROTATION_TOL_UM and abs(Z[-1, 1] - y) <= ROTATION_TOL_UM
    assert abs(Z[-1, 2] - th) <= ROTATION_TOL_UM / straight.params.length_um
    # and the shape is the unrotated run's
    _, Z0 = straight.simulate_cycles(1)
    assert np.max(np.abs(Z[:, 3:] - Z0[:, 3:])) <= ROTATION_TOL_UM / straight.params.length_um


def test_zero_field_keeps_the_rest_shape_and_does_not_move(params: SwimmerParams) -> None:
    tau = params.scales.time_s
    t = np.linspace(0.0, 4 * tau, 9)
    zero = Gait(name="zero", params=params, hmax_mT=HMAX_MT, period_s=4 * tau, t_s=t, H_start_mT=np.zeros((9, 2)),
                alpha_start_rad=params.rest_angles_rad, g=(0.0, 0.0, 0.0), energy_mT2_s=0.0)
    _, Z = zero.simulate_cycles(3)
    # with H = 0 the rest shape is an equilibrium: CVODES keeps it to its round-off
    assert np.max(np.abs(Z[:, :3])) == 0.0
    assert np.max(np.abs(Z[:, 3:] - np.asarray(params.rest_angles_rad))) == 0.0
    assert zero.compose((1.0, 2.0, 0.3)) == (1.0, 2.0, 0.3)


def test_least_energy_gait_for_no_motion_is_the_zero_field(solver: GaitSolver, params: SwimmerParams, straight: Gait) -> None:
    # E ≥ 0 with E = 0 only for H = 0, whose only periodic shape is the rest shape; started
    # from a real stroke, so the solver has to remove it
    g = solver.solve(GaitProblem(params, HMAX_MT, mode="primitive", g=(0.0, 0.0, 0.0), period_s=straight.period_s), straight, verify=False)
    assert g.stats["success"], g.status
    ipopt_tol = IpoptOptions().tol
    # objective E/Hmax² (units H0²τ) within Ipopt's tol of 0 bounds the rms field: |H| ≲ Hmax·sqrt(tol·τ/P)
    h_bound = HMAX_MT * math.sqrt(ipopt_tol * params.scales.time_s / straight.period_s)
    assert g.max_field_mT <= h_bound
    # the shape responds to the field with an O(1) gain (units H0): |Δα| ≲ |H|/H0
    assert np.max(np.abs(np.array(g.alpha_start_rad) - params.rest_angles_rad)) <= h_bound / params.scales.field_mT
    assert np.hypot(*g.g[:2]) <= h_bound / params.scales.field_mT * params.length_um


# ---- re-simulation agreement (two gaits: one straight, one turning) --------------------------
@pytest.mark.parametrize("which", ["straight", "turning"])
def test_one_cycle_resimulation_agrees_within_the_grid_error(which: str, request, solver: GaitSolver, paper_model) -> None:
    gait: Gait = request.getfixturevalue(which)
    assert gait.stats["success"], gait.status
    ell = gait.params.length_um
    g_col = np.array(gait.stats["g_collocation"], dtype=float)
    g_col[:2] /= ell
    # the collocation's own error for this field: the same mesh at two more degrees
    same, st_same = solver.collocated_motion(gait)
    fine, st_fine = GaitSolver(paper_model, HMAX_MT, replace(solver.grid, degree=solver.grid.degree + 2)).collocated_motion(gait)
    assert st_same == st_fine == "Solve_Succeeded"
    np.testing.assert_allclose(same, g_col, atol=CVODES_TOL_ELL)  # the square system is the optimum's
    grid_err = np.abs(same - fine)
    g_sim = np.array(gait.g, dtype=float)
    g_sim[:2] /= ell
    err = np.abs(g_sim - g_col)
    print(f"{which}: grid error estimate {grid_err}, CVODES - collocation {err}")
    assert np.all(err <= GRID_SAFETY * grid_err + CVODES_TOL_ELL)


@pytest.mark.parametrize("which", ["straight", "turning"])
def test_twenty_cycles_from_start_and_from_rest_agree(which: str, request) -> None:
    gait: Gait = request.getfixturevalue(which)
    v = gait.verification
    assert gait.verified, v.get("reason")
    start, rest = v["from_start"], v["from_rest"]
    assert start["cycles"] >= 20 and start["transient_cycles"] == 0
    assert max(start["cycle_error"]) <= VERIFY_RTOL and max(start["shape_error"]) <= VERIFY_RTOL
    assert rest["cycles"] >= 20 and rest["cycles"] - rest["transient_cycles"] >= 5
    assert max(rest["cycle_error"][rest["transient_cycles"]:]) <= VERIFY_RTOL
    assert min(start["min_D"], rest["min_D"]) >= GaitProblem(gait.params, HMAX_MT).delta
    print(f"{which}: transient from rest {rest['transient_cycles']} cycles ({rest['transient_tau']:.3g} tau), "
          f"largest error after it {rest['max_error_after_transient']:.2e}, from start {start['max_error_after_transient']:.2e}")


def test_turning_gait_turns_as_asked(turning: Gait, straight: Gait) -> None:
    # the collocation imposes dtheta; CVODES reproduces it within the verification tolerance
    asked = straight.distance_um / TURN_RADIUS_UM
    assert turning.problem["turn_rad"] == pytest.approx(asked, rel=1e-12)
    assert abs(turning.turn_rad - asked) <= VERIFY_RTOL * (turning.distance_um / turning.params.length_um + abs(asked))


# ---- the optimum against the baseline it started from -------------------------------------------
def test_optimum_is_not_slower_than_the_projected_sinusoid(straight: Gait, orbit, params: SwimmerParams) -> None:
    guess = CycleGuess.from_sinusoid(orbit, straight.n_intervals, params)
    sc = params.scales
    proj = Gait(name="projected", params=params, hmax_mT=HMAX_MT, period_s=orbit.period_s,
                t_s=np.linspace(0.0, orbit.period_s, straight.n_intervals + 1),
                H_start_mT=np.vstack([guess.H_start, guess.H_start[-1:]]) * sc.field_mT,
                alpha_start_rad=orbit.alpha_start_rad, g=(0.0, 0.0, 0.0), energy_mT2_s=0.0)
    # its steady speed: the lab field repeated (dtheta = 0) until the heading has locked
    _, Z = proj.simulate_cycles(24)
    ends = Z[:: straight.n_intervals]
    v_proj = float(np.linalg.norm(ends[-1, :2] - ends[-2, :2])) / orbit.period_s
    v_prev = float(np.linalg.norm(ends[-2, :2] - ends[-3, :2])) / orbit.period_s
    assert abs(v_proj - v_prev) <= VERIFY_RTOL * v_proj  # steady
    assert max(np.linalg.norm(guess.H_start, axis=1)) * sc.field_mT <= HMAX_MT * (1 + 1e-12)  # same bound
    print(f"projected sinusoid {v_proj:.5g} um/s (continuous {orbit.speed_um_per_s:.5g}), optimum {straight.speed_um_per_s:.5g}")
    assert straight.speed_um_per_s >= v_proj * (1 - VERIFY_RTOL)


def test_sinusoid_orbit_is_the_same_from_rest_and_from_another_orbit(paper_model: SwimmerModel, orbit) -> None:
    # two paths to the steady orbit: from rest, and continued from another sinusoid's orbit
    tau = paper_model.params.scales.time_s
    other = steady_orbit(paper_model, HMAX_MT, SIN_BETA_RAD + 0.1, SIN_PERIOD_TAU * tau)
    again = steady_orbit(paper_model, HMAX_MT, SIN_BETA_RAD, SIN_PERIOD_TAU * tau, start_nd=other.state_nd)
    assert orbit.converged and again.converged
    assert again.speed_um_per_s == pytest.approx(orbit.speed_um_per_s, rel=1e-6)
    assert again.theta_cycle_start_rad == pytest.approx(orbit.theta_cycle_start_rad, abs=1e-6)
    # energy per cycle, closed form (Bx² + By²/2) P against a quadrature of the field
    t = np.linspace(0.0, orbit.period_s, 20001)
    H2 = orbit.Bx_mT**2 + (orbit.By_mT * np.sin(2 * np.pi * t / orbit.period_s)) ** 2
    assert orbit.energy_mT2_s == pytest.approx(np.trapezoid(H2, t), rel=1e-7)


# ---- the library's files --------------------------------------------------------------------------
def test_library_saves_and_loads_back(tmp_path, straight: Gait, turning: Gait, orbit) -> None:
    lib = GaitLibrary(params=straight.params, hmax_mT=HMAX_MT, gaits=(straight, turning), baseline=orbit.to_dict(), meta={"note": "test"})
    lib.save(tmp_path)
    meta = json.loads((tmp_path / "library.json").read_text())
    assert meta["params"] == straight.params.to_dict()
    back = GaitLibrary.load(tmp_path)
    assert [g.name for g in back.gaits] == ["straight", "turning"]
    assert back.baseline == json.loads(json.dumps(orbit.to_dict()))
    for a, b in zip(lib.gaits, back.gaits):
        assert b.g == a.g and b.period_s == a.period_s and b.alpha_start_rad == a.alpha_start_rad
        assert b.energy_mT2_s == a.energy_mT2_s and b.verified == a.verified
        # CSV columns carry 12 significant digits
        np.testing.assert_allclose(b.t_s, a.t_s, rtol=1e-11, atol=0)
        np.testing.assert_allclose(b.H_start_mT, a.H_start_mT, rtol=1e-11, atol=1e-11 * HMAX_MT)
        np.testing.assert_allclose(b.Z, a.Z, rtol=1e-11, atol=1e-11)
        # the loaded field still does what the gait says
        _, Z = b.simulate_cycles(1)
        assert np.hypot(Z[-1, 0] - b.g[0], Z[-1, 1] - b.g[1]) <= ROTATION_TOL_UM
    with open(tmp_path / "straight.csv") as fh:
        assert fh.readline().startswith("# field held per row: Hx,Hy (lab frame)")  # the start frame's field, held
        assert fh.readline().strip() == "t,x,y,theta,alpha1,alpha2,H_par,H_perp,Hx,Hy"


def test_verify_gait_rejects_a_wrong_prediction(paper_model: SwimmerModel, straight: Gait) -> None:
    # the same field with g claimed 5 % longer: re-simulation disagrees, so not verified
    guess = CycleGuess.from_gait(straight)
    g = np.array(straight.g) * 1.05
    g[:2] /= straight.params.length_um
    v = verify_gait(paper_model, guess.H_start, guess.period, guess.alpha_start, g, 0.05, cycles=5, max_cycles=5)
    assert not v["verified"] and "from_start" in v["reason"]


# ---- specifications and the command line -----------------------------------------------------------
def test_builtin_spec_loads() -> None:
    spec = load_spec("table")
    assert spec.hmax_mT == 50.0 and spec.entries[0]["name"] == "fastest"
    assert spec.with_overrides(hmax_mT=200.0).library_name == "table_200mT"


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"gait": [{"name": "a", "mode": "speed"}]}, "hmax_mT"),
        ({"hmax_mT": 50.0}, "gait"),
        ({"hmax_mT": 50.0, "gait": [{"name": "a", "mode": "speed", "speed": 3}]}, "speed"),
        ({"hmax_mT": 50.0, "gait": [{"name": "a", "mode": "speed", "direction_rad": 0, "direction_offset_rad": 0}]}, "not both"),
        ({"hmax_mT": 50.0, "gait": [{"name": "a", "mode": "speed", "init": "b"}]}, "init"),
        ({"hmax_mT": 50.0, "gait": [{"name": "a", "mode": "primitive"}]}, "g"),
        ({"hmax_mT": 50.0, "grid": {"N": 0}, "gait": [{"name": "a"}]}, "N"),
        ({"hmax_mT": 50.0, "bogus": 1, "gait": [{"name": "a"}]}, "bogus"),
    ],
)
def test_bad_spec_names_the_key(data: dict, match: str) -> None:
    with pytest.raises(GaitSpecError, match=match):
        spec_from_dict("bad", data, "bad.toml")


def test_cli_bad_input_is_one_line_and_exit_2(capsys) -> None:
    assert cli(["gaits", "--hmax", "-5"]) == 2
    assert cli(["gaits", "no_such_spec"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("error:") for line in err)
