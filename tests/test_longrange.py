"""The two-scale planner of long moves (ocp/longrange/, scenarios/longrange_run.py).

The gait library and its stroke family are the committed ones of results/ (the library the
long-range scenarios use, and the family.json saved beside their results), so that no test
pays for a gait optimisation or a family fit. Truths:

* the cycle-scale model (Remark 1's composition of rigid motions) against CVODES on a few
  cycles of library gaits: per-cycle pose errors within the gait library's own verified
  accuracy (VERIFY_RTOL of the cycle's motion);
* the saved family against a node re-measured by CVODES here (a committed file recomputed);
* invariance (Remark 1): a rotated and translated path gives the rotated, translated plan;
* end to end through the command line on a short move: the re-simulated trajectory in
  longrange.csv stays within ε of the path, measured here by a second code path (brute force
  against a dense sampling of the path), and its field obeys the bound;
* a bound too small for the horizon: a clear infeasibility naming the speeds, no partial result;
* regression values of the short move (tests/regression/longrange_short.json).
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path as FsPath

import numpy as np

from ocp.solution import read_csv_table
import pytest

from models.simulate import simulate, simulate_nd
from models.swimmer import build_model
from ocp.gait import VERIFY_RTOL, GaitLibrary
from ocp.longrange import GaitFamily, LongRangeInfeasible, LongRangeSettings, plan_long_move
from ocp.longrange.correction import WindowSettings
from ocp.longrange.curve import Curve
from ocp.longrange.cycles import CycleNLP, compose, initial_guess
from ocp.longrange.family import OUTPUTS, family_gaits, steady_cycle
from ocp.longrange.synthesis import cycle_fields, rotation
from ocp.paths import Line
from scenarios import longrange_regression
from scenarios.__main__ import main as cli
from scenarios.longrange_run import get, library_folder, load_family
from scenarios.regression import OBJECTIVE_RTOL

ROOT = FsPath(__file__).resolve().parents[1]
SHORT = ROOT / "tests" / "data" / "longrange_short.toml"
CVODES_RTOL: float = 1e-10
"""models.simulate's default relative tolerance."""
ITERATION_BAND: float = 0.1
"""The plan's Ipopt iterations may differ by this fraction (at least 3), as in
tests/test_regression.py: MUMPS's pivoting on another CPU can move a line search."""
FINAL_ENERGY_RTOL: float = 1e-4
"""The final field is the plan's, re-planned in the windows where the re-simulated swimmer is
off the plan (none on the short move as committed: the final energy equals the plan's);
a re-plan starts from a CVODES state (rtol 1e-10) and is solved to Ipopt's tol 1e-8, and
whether a window is re-planned depends on a threshold test, so differences of the plan at
OBJECTIVE_RTOL can pass through; 1e-4 leaves that room and still catches any change of the
loop."""
DISTANCE_TOL_UM: float = 1e-3
"""The re-simulated largest distance to the path (um): the same chain of windows, 1e-4 of
the ~3 um measured."""


@pytest.fixture(scope="module")
def short():
    return get(str(SHORT))


@pytest.fixture(scope="module")
def model(short):
    return build_model(short.base.params)


@pytest.fixture(scope="module")
def library(short):
    return GaitLibrary.load(library_folder(short, ROOT / "results"))


@pytest.fixture(scope="module")
def family(short, model):
    fam, info = load_family(short, ROOT / "results", model, log=lambda _s: None)
    assert info["family_source"] != "fitted", "the committed family.json of the scenarios' library is missing"
    return fam


@pytest.mark.parametrize("which", ["straight", "left"])
def test_cycle_model_against_cvodes(library, model, which):
    """Four cycles of one library gait (the straightest, and the tightest left turn) from its
    start state, each cycle's field rotated to the heading the cycle model predicts for its
    start: per cycle, the re-simulated rigid motion in the swimmer's frame agrees with the
    gait's g to the library's verified accuracy (VERIFY_RTOL of |Δp| + ℓ|Δθ|, the measure the
    gaits were verified with), and the composed poses (Remark 1) follow the re-simulation to
    the sum of those errors, each turned by the heading error reached so far (≤ the sum too).

    A switch between different gaits starts a cycle off its steady shape: that transient is
    outside the cycle model and is what the correction loop removes (not tested here)."""
    gaits = family_gaits(library)
    g = min(gaits, key=lambda g: abs(g.turn_rad)) if which == "straight" else max(gaits, key=lambda g: g.turn_rad)
    cycles = 4
    L = library.params.length_um
    pose = np.zeros(3)
    poses = [pose]
    rows, t = [], [0.0]
    for _ in range(cycles):
        rows.append(g.lab_field_mT(pose[2])[:-1])
        t.extend(t[-1] + g.t_s[1:])
        pose = np.array(g.compose(tuple(pose)))
        poses.append(pose)
    res = simulate(model, g.start_state(), np.array(t), np.vstack(rows), frame="lab", kind="pwc")
    assert res.success
    ends = res.Z[:: g.n_intervals]
    scale = math.hypot(g.g[0], g.g[1]) + L * abs(g.turn_rad)
    for k in range(cycles):
        local = rotation(ends[k, 2]).T @ (ends[k + 1, 0:2] - ends[k, 0:2])
        err = np.linalg.norm(local - np.array(g.g[0:2])) + L * abs(ends[k + 1, 2] - ends[k, 2] - g.turn_rad)
        assert err <= VERIFY_RTOL * scale, (k, g.name, err / scale)
    drift = np.linalg.norm(ends[-1, 0:2] - poses[-1][0:2]) + L * abs(ends[-1, 2] - poses[-1][2])
    assert drift <= VERIFY_RTOL * scale * cycles * (1 + VERIFY_RTOL * cycles)


def test_family_node_recomputed(family, model):
    """A node of the saved family re-measured by CVODES here: the same steady cycle, to the
    orbit tolerance (1e-8 rad on the shape) times the figures' sensitivity (O(1))."""
    i, j = family.s_nodes.size // 3, family.a_nodes.size - 2
    s, a = float(family.s_nodes[i]), float(family.a_nodes[j])
    fig, _ = steady_cycle(model, family.t_cycle, family.field_start(s, a), family.alpha_guess(s, a))
    assert np.allclose(fig.row(), family.table[i, j], rtol=1e-6, atol=1e-7)
    # the interpolant passes through its nodes (cubic B-spline interpolation)
    assert np.allclose(family.evaluate(s, a)[0, [0, 1, 2, 4, 5, 6, 7]], family.table[i, j, [0, 1, 2, 4, 5, 6, 7]], atol=1e-9)
    # and the energy is a² times the blend's, exactly
    assert math.isclose(family.evaluate(s, a)[0, OUTPUTS.index("energy")], family.energy_exact(s, a), rel_tol=1e-3)


def test_field_synthesis_rotates_and_bounds(family):
    """A cycle's lab field is its start-frame field rotated by the heading; |H| ≤ a·Hmax."""
    U = np.array([[0.3, 0.8], [-0.7, 1.0]])
    th = np.array([0.4, -2.0])
    H = cycle_fields(family, U, th).reshape(2, family.n_intervals, 2)
    for k in range(2):
        back = H[k] @ rotation(th[k])  # r_{−θ} applied to row vectors
        assert np.allclose(back, family.field_start(*U[k]), atol=1e-15)
        hmax = U[k, 1] * family.hmax_mT / family.params.scales.field_mT
        assert np.max(np.linalg.norm(H[k], axis=1)) <= hmax * (1 + 1e-12)


def test_plan_invariance(family):
    """Remark 1: the cycle-scale plan of a path rotated by φ and translated by b is the plan
    rotated and translated (same controls; the free start heading turned by φ), to Ipopt's
    tolerance. The move is the short scenario's (800 um/s, plan tube 3 um) over 60 cycles."""
    sc = family.params.scales
    L, tau = sc.length_um, sc.time_s
    K = 60
    T = K * family.period * tau
    base = Line(start_um=(0.0, 0.0), direction_rad=0.0, speed_um_per_s=800.0)
    phi, b = 0.9, np.array([12.0, -5.0])
    moved = Line(start_um=tuple(b), direction_rad=phi, speed_um_per_s=800.0)
    sols = []
    for path in (base, moved):
        curve = Curve.from_path(path, T)
        X0 = np.array([*curve.points[0] / L, 0.0])
        guess = initial_guess(family, curve.t / tau, curve.points / L, curve.tangent_angle(curve.t), curve.curvature(curve.t) * L,
                              K, 0.6, X0, True, curve.length_um / L)
        nlp = CycleNLP(family, path.functions(sc).p, T / tau, K)
        sols.append(nlp.solve(guess, X0, theta_free=True, eps_plan=3.0 / L, eps_end=0.75 / L, a_max=1.0, smoothness=100.0))
    a, c = sols
    assert a.success and c.success, (a.status, c.status)
    R = rotation(phi)
    mapped = a.X[:, 0:2] @ R.T + b / L
    # Ipopt's tol 1e-8 on the scaled KKT: the controls agree to ~1e-6, the poses to ~1e-6 ℓ
    assert np.max(np.abs(c.U - a.U)) < 1e-5
    assert np.max(np.abs(c.X[:, 0:2] - mapped)) < 1e-5
    assert np.max(np.abs(c.X[:, 2] - a.X[:, 2] - phi)) < 1e-5


LOCK_CYCLES: int = 20
"""Cycles of the locking test: long enough for the heading error to fall measurably
(μ^20 ≈ 0.3 for the family's straight stroke at a = 0.7)."""
LOCK_PERTURBATION_RAD: float = 0.01
"""Start heading error of the locking test: small enough for the linear one-cycle map
(the error's decay then agrees with μ^k to a few per cent), large against CVODES's 1e-10."""


def test_field_anchored_to_the_plan_pulls_the_heading_back(family, model):
    """Why the correction rotates each cycle's field to the plan's heading (anchor
    "planned"): a straight stroke of the family repeated LOCK_CYCLES times from its steady
    start state with the start heading off by δ, its field anchored to the unperturbed
    headings, is pulled back onto them: the heading error after k cycles is δ·μ^k, μ the
    family's one-cycle multiplier (measured once, on one cycle, by finite differences;
    checked here over 20 cycles of a CVODES run, to 10 % of the decay; 4.3 % measured). The
    same stroke with every field rotated to the measured heading (anchor "measured": by
    rotation invariance, the reference's headings + δ) turns with the error, which stays δ
    (to CVODES's tolerance)."""
    a = 0.7
    s = family.straight_steer(a)
    assert s is not None
    _, Z = steady_cycle(model, family.t_cycle, family.field_start(s, a), family.alpha_guess(s, a))
    mu = math.exp(float(family.evaluate(s, a)[0, OUTPUTS.index("log_growth")]))
    assert mu < 1.0, "the library's straight stroke no longer locks onto the field"
    U = np.tile([s, a], (LOCK_CYCLES, 1))
    theta = np.zeros(LOCK_CYCLES)  # the straight stroke turns by < 1e-6 rad per cycle
    t = np.concatenate([[0.0]] + [k * family.period + family.t_cycle[1:] for k in range(LOCK_CYCLES)])
    z0 = Z[0].copy()
    z0[2] += LOCK_PERTURBATION_RAD
    res = simulate_nd(model, z0, t, cycle_fields(family, U, theta), frame="lab", kind="pwc")
    ref = simulate_nd(model, Z[0], t, cycle_fields(family, U, theta), frame="lab", kind="pwc")
    assert res.success and ref.success
    err = np.abs(res.Z[:: family.n_intervals, 2] - ref.Z[:: family.n_intervals, 2]) / LOCK_PERTURBATION_RAD
    expected = mu ** np.arange(LOCK_CYCLES + 1)
    assert err[-1] < 0.5, err[-1]
    assert np.all(np.abs(err[5:] - expected[5:]) <= 0.1 * (1.0 - expected[5:])), np.column_stack([err, expected])[5:]
    turned = simulate_nd(model, z0, t, cycle_fields(family, U, theta + LOCK_PERTURBATION_RAD), frame="lab", kind="pwc")
    assert turned.success
    kept = np.abs(turned.Z[:: family.n_intervals, 2] - ref.Z[:: family.n_intervals, 2]) / LOCK_PERTURBATION_RAD
    assert np.max(np.abs(kept - 1.0)) < 1e-6, kept


def test_window_settings_reject_bad_values():
    """Bad correction settings name the field and the value."""
    with pytest.raises(ValueError, match="anchor"):
        WindowSettings(anchor="body")
    with pytest.raises(ValueError, match="replan_threshold"):
        WindowSettings(replan_threshold=-1.0)
    with pytest.raises(ValueError, match="track_weight"):
        WindowSettings(track_weight=float("nan"))


def test_too_small_bound_is_a_clear_infeasibility(family):
    """A bound far too small for the horizon: LongRangeInfeasible, naming the mean speed the
    path needs and the largest the family allows, before any optimisation."""
    sc = family.params.scales
    T = 30 * family.period * sc.time_s
    path = Line(start_um=(0.0, 0.0), direction_rad=0.0, speed_um_per_s=20.0 / T)
    with pytest.raises(LongRangeInfeasible) as info:
        plan_long_move(family, path, T, LongRangeSettings(eps_um=3.0, hmax_mT=0.05 * family.hmax_mT))
    msg = str(info.value)
    assert "needs a mean speed of" in msg and "mT would be needed" in msg
    f = info.value.figures
    assert f["speed_needed_um_per_s"] > f["speed_max_um_per_s"]
    assert math.isclose(f["speed_needed_um_per_s"], 20.0 / (30 * family.period * sc.time_s), rel_tol=1e-9)


def test_cli_bad_option_for_long_move(capsys):
    """An option of the collocation on a long-range scenario: exit 2 and one line."""
    assert cli(["solve", str(SHORT), "--N", "40", "--out", "/tmp/unused"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--N" in err[0]


@pytest.fixture(scope="module")
def short_run(tmp_path_factory, family):
    out = tmp_path_factory.mktemp("longrange")
    code = cli(["solve", str(SHORT), "--out", str(out), "--no-gif", "--quiet"])
    return code, out / "longrange_short"


def _brute_distance(path, T, pts, n=200001):
    """Distance of each point to the path sampled at n times (a second code path to
    Curve.distance: no polyline, no k-d tree)."""
    P = path.sample(np.linspace(0.0, T, n))
    out = np.empty(len(pts))
    for i in range(0, len(pts), 256):
        q = pts[i : i + 256]
        out[i : i + 256] = np.sqrt(np.min(np.sum((q[:, None, :] - P[None, :, :]) ** 2, axis=2), axis=1))
    return out


def test_short_move_end_to_end(short_run, short):
    """The short move is followed: its saved re-simulation stays within ε of the path at every
    sample and ends within ε of the end (by brute force here), under the bound, with D ≥ δ."""
    code, folder = short_run
    assert code == 0
    summary = json.loads((folder / "summary.json").read_text())
    lr = summary["methods"]["longrange"]
    assert lr["status"] == "followed" and lr["verified"]
    assert summary["methods"]["explicit"]["status"] != "completed"  # exact tracking stops early, on record
    convention, names, data = read_csv_table(folder / "longrange.csv")
    assert ",".join(names) == "t,x,y,theta,alpha1,alpha2,H_par,H_perp,Hx,Hy"
    assert convention.startswith("# field held per row: Hx,Hy (lab frame)")
    path, T, eps = short.base.path, short.base.T_s, short.settings.eps_um
    d = _brute_distance(path, T, data[:, 1:3])
    # brute-force sampling is coarser than the curve's polyline by at most half a sample
    # spacing: the two distances agree to that
    spacing = path.length(T) / 200000
    assert np.max(d) <= eps + spacing
    assert abs(np.max(d) - lr["max_distance_um"]) <= spacing
    end = path.sample(np.array([T]))[0]
    assert np.linalg.norm(data[-1, 1:3] - end) <= eps
    H = np.linalg.norm(data[:-1, 8:10], axis=1)
    assert np.max(H) <= short.settings.hmax_mT * (1 + 1e-9)
    # the body-frame columns are the lab rows rotated by -theta at the row's time
    c, s = np.cos(data[:, 3]), np.sin(data[:, 3])
    assert np.allclose(c * data[:, 6] - s * data[:, 7], data[:, 8], atol=1e-8)
    # the re-simulation of the saved field, here, from the saved start: the same trajectory
    # (CVODES at rtol 1e-10, a short move of modest open-loop growth)
    model = build_model(short.base.params)
    res = simulate(model, data[0, 1:6], data[:, 0], data[:-1, 8:10], frame="lab", kind="pwc")
    assert res.success
    assert np.max(np.linalg.norm(res.Z[:, 0:2] - data[:, 1:3], axis=1)) < 1e-6 * path.length(T) * max(1.0, lr.get("heading_growth_measured") or 1.0)
    assert lr["min_D"] >= short.settings.delta


def test_short_move_regression(short_run):
    """The short move's figures against tests/regression/longrange_short.json (written by
    `make regression-update` through scenarios/longrange_regression.py, the planner called
    directly; recomputed here through the command line). The verdict, the cycles and the
    plan's Ipopt status exactly; the plan's iterations within ITERATION_BAND; the plan's
    energy to OBJECTIVE_RTOL (Ipopt's tol 1e-8 on the scaled problem); the final field's
    energy to FINAL_ENERGY_RTOL and the re-simulated distance to DISTANCE_TOL_UM."""
    code, folder = short_run
    ref = longrange_regression.stored()
    assert ref is not None, "tests/regression/longrange_short.json missing: run `make regression-update`"
    new = longrange_regression.record_of(json.loads((folder / "summary.json").read_text())["methods"]["longrange"])
    for k in ("status", "cycles", "plan_status"):
        assert new[k] == ref[k], k
    assert abs(new["plan_iterations"] - ref["plan_iterations"]) <= max(3, math.ceil(ITERATION_BAND * ref["plan_iterations"]))
    assert math.isclose(new["plan_energy_mT2_s"], ref["plan_energy_mT2_s"], rel_tol=OBJECTIVE_RTOL)
    assert math.isclose(new["energy_mT2_s"], ref["energy_mT2_s"], rel_tol=FINAL_ENERGY_RTOL)
    assert abs(new["max_distance_um"] - ref["max_distance_um"]) <= DISTANCE_TOL_UM
