"""The fast propagator (models.propagate) against CVODES (models.simulate) at tight tolerance.

Truths: CVODES at rtol 1e-12 (atol 1e-14) is the reference, an independent integrator (BDF,
adaptive) on the same model Functions. Where its own error matters (replays of the explicit
method's sampled field, whose errors are ~5e-10, and one-step checks accurate to 1e-13) the
comparison is with CVODES at rtol 1e-13 instead, and the difference of the two CVODES runs
(about the rtol 1e-12 run's error, ten times the tighter run's) is the allowance for the
reference's own error. On every kind of plan the propagator's state stays within its own
error estimate of the reference (so the estimate is honest), the estimate is within
OVERESTIMATE_MAX of the true error (not absurdly pessimistic) and below the tolerance asked
for. Switches on and off a uniform substep grid, piecewise-linear fields, the callback
between chunks, clean failures and bad input are checked on small synthetic cases whose
truth is again CVODES (or, for the failure paths, what the result must say).
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import math
import shutil
from pathlib import Path as FsPath

import numpy as np
import pytest

from models import SwimmerParams, build_model
from models.frames import body_to_lab
from models.propagate import (
    DEFAULT_TOL,
    PropagationResult,
    propagate,
    propagate_nd,
    propagate_steps,
)
from models.simulate import simulate, simulate_nd, simulate_steps
from models.swimmer import SwimmerModel

RESULTS = FsPath(__file__).resolve().parents[1] / "results"
REF_RTOL: float = 1e-12
"""CVODES reference tolerances (relative; absolute 100× smaller, nondimensional states)."""
CHECK_RTOL: float = 1e-13
"""The tighter CVODES run where the reference's own error matters."""
OVERESTIMATE_MAX: float = 30.0
"""The estimate may exceed the true error by at most this factor: measured 1.7–19 on these cases
(6× typically, models.propagate.ERROR_SAFETY)."""
GAIT_CYCLES: int = 20
"""Cycles of the gait check, as the gait verification runs them (ocp/gait/verify.py)."""
LONG_ROWS: int = 1000
"""Field rows of the long move used here (of 36 635): 220 τ, a test of about two seconds."""
PERTURBATION: float = 1.1
"""eta, xi and M_i scaled by this: an execution draw's mismatched swimmer."""
REF_FLOOR: float = 1e-12
"""What CVODES does not resolve on a one-τ step: its runs at rtol 1e-12 and 1e-13 differ by up to
4e-12 there, so a step whose own error is 1e-14 is checked only to this level."""
JIT_RTOL: float = 1e-12
"""Compiled against interpreted evaluation of the same Functions (floating-point contraction)."""


def _csv(name: str) -> np.ndarray:
    path = RESULTS / name
    if not path.is_file():
        pytest.skip(f"{path} not present (written by make results)")
    return np.loadtxt(path, delimiter=",", skiprows=1)


def _nd(params: SwimmerParams, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(t in τ, Z0 nondimensional) of rows in the scenario CSV columns."""
    sc = params.scales
    Z0 = rows[0, 1:6].copy()
    Z0[:2] /= sc.length_um
    return rows[:, 0] / sc.time_s, Z0


def _reference(model: SwimmerModel, Z0, t, H, frame: str, kind: str = "pwc", rtol: float = REF_RTOL) -> np.ndarray:
    res = simulate_nd(model, Z0, t, H, frame=frame, kind=kind, rtol=rtol, atol=rtol * 1e-2)
    assert res.success, res.message
    return res.Z


def _check(res: PropagationResult, ref: np.ndarray, ref_error: float = 0.0) -> float:
    """The propagator's state within its estimate of the reference (plus the reference's own
    error), the estimate not absurdly pessimistic and within its tolerance; the true error."""
    assert res.success and res.status == "completed", res.message
    true = float(np.max(np.abs(res.Z - ref)))
    true_point = float(np.max(np.hypot(res.Z[:, 0] - ref[:, 0], res.Z[:, 1] - ref[:, 1])))
    assert true <= res.error_estimate + ref_error
    assert true_point <= res.error_point + ref_error
    if ref_error == 0.0:  # where the reference resolves it: not absurdly pessimistic, at every time
        assert res.error_estimate <= OVERESTIMATE_MAX * true
        assert np.all(np.max(np.abs(res.Z - ref), axis=1) <= OVERESTIMATE_MAX * res.error_per_time)
    assert res.error_estimate <= res.tol
    return true


@pytest.fixture(scope="module")
def gait_fields(paper_params: SwimmerParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The fastest 50 mT gait repeated GAIT_CYCLES times in the lab: (t s, Z0 physical, rows mT);
    cycle k applies r_{kΔθ} H_start, as ocp/gait/verify.py (cycle_fields) builds its open-loop field."""
    rows = _csv("gaits/table_50mT/fastest.csv")
    lib = json.loads((RESULTS / "gaits/table_50mT/library.json").read_text(encoding="utf-8"))
    turn = next(g["turn_rad"] for g in lib["gaits"] if g["name"] == "fastest")
    t_cycle, H_start = rows[:, 0], rows[:-1, 8:10]
    period = t_cycle[-1]
    t = np.concatenate([[0.0]] + [k * period + t_cycle[1:] for k in range(GAIT_CYCLES)])
    H = np.vstack([body_to_lab(H_start, k * turn) for k in range(GAIT_CYCLES)])
    return t, rows[0, 1:6], H


def test_ocp_plan_body_frame(paper_params: SwimmerParams, paper_model: SwimmerModel) -> None:
    rows = _csv("circle/ocp.csv")
    t, Z0 = _nd(paper_params, rows)
    H = rows[:-1, 6:8] / paper_params.scales.field_mT
    res = propagate_nd(paper_model, Z0, t, H, frame="body")
    _check(res, _reference(paper_model, Z0, t, H, "body"))
    assert res.stats["passes"][1] == 2 * res.stats["passes"][0] and res.stats["refinements"] == 0


def test_gait_twenty_cycles_lab_frame(paper_params: SwimmerParams, paper_model: SwimmerModel, gait_fields) -> None:
    t_s, Z0_phys, H_mT = gait_fields
    res = propagate(paper_params, Z0_phys, t_s, H_mT, frame="lab")
    ref = simulate(paper_params, Z0_phys, t_s, H_mT, frame="lab", rtol=REF_RTOL, atol=REF_RTOL * 1e-2)
    sc = paper_params.scales
    nd = lambda Z: np.column_stack([Z[:, :2] / sc.length_um, Z[:, 2:]])
    assert res.success
    true = float(np.max(np.abs(nd(res.Z) - nd(ref.Z))))
    assert true <= res.error_estimate <= OVERESTIMATE_MAX * true
    # the physical wrapper reports the tracked point's error in μm
    true_um = float(np.max(np.hypot(*(res.Z[:, :2] - ref.Z[:, :2]).T)))
    assert true_um <= res.error_point <= OVERESTIMATE_MAX * true_um
    assert res.t[-1] == pytest.approx(t_s[-1], rel=1e-15)


def test_long_move_lab_frame(paper_params: SwimmerParams, paper_model: SwimmerModel) -> None:
    rows = _csv("long_line/longrange.csv")[: LONG_ROWS + 1]
    t, Z0 = _nd(paper_params, rows)
    H = rows[:-1, 8:10] / paper_params.scales.field_mT
    res = propagate_nd(paper_model, Z0, t, H, frame="lab")
    _check(res, _reference(paper_model, Z0, t, H, "lab"))
    # 2 coarse and 4 fine substeps a 0.22 τ interval at 50 mT (models.propagate.COARSE_STEP_RATE)
    assert res.stats["min"] == res.stats["max"] == 4


def test_perturbed_swimmer(paper_params: SwimmerParams, gait_fields) -> None:
    """A mismatched swimmer (η, ξ, M_i × 1.1) under the same physical field: another model,
    its own stiffness bound, the same accuracy."""
    pp = dataclasses.replace(
        paper_params,
        eta_N_s_per_m2=paper_params.eta_N_s_per_m2 * PERTURBATION,
        xi_N_s_per_m2=paper_params.xi_N_s_per_m2 * PERTURBATION,
        magnetization_A_um2=tuple(PERTURBATION * m for m in paper_params.magnetization_A_um2),
    )
    t_s, Z0_phys, H_mT = gait_fields
    res = propagate(pp, Z0_phys, t_s, H_mT, frame="lab")
    ref = simulate(pp, Z0_phys, t_s, H_mT, frame="lab", rtol=REF_RTOL, atol=REF_RTOL * 1e-2)
    true_um = float(np.max(np.hypot(*(res.Z[:, :2] - ref.Z[:, :2]).T)))
    assert res.success and true_um <= res.error_point <= OVERESTIMATE_MAX * true_um
    nominal = propagate(paper_params, Z0_phys, t_s, H_mT, frame="lab")
    assert np.max(np.abs(nominal.Z[-1, :2] - res.Z[-1, :2])) > 1e3 * res.error_point  # another swimmer indeed


def _field(mag_mT: float, angle: float, field_mT: float) -> np.ndarray:
    return mag_mT / field_mT * np.array([math.cos(angle), math.sin(angle)])


@pytest.mark.parametrize("case", ["aligning_lab", "aligning_body", "flip_body", "flip_lab"])
def test_very_strong_fields(paper_model: SwimmerModel, case: str) -> None:
    """1e4–1e5 mT on intervals of 0.01–0.05 τ: the substeps follow the stiffness (hundreds of
    times the 50 mT count) and the result is stable and within its estimate. "aligning":
    from rest, 1e5 mT near S1's direction, then 2e4 mT, then 50 mT for a τ; "flip": fields of
    ~1e5 mT against the swimmer that spin it round and fold it, then relaxation."""
    H0 = paper_model.params.scales.field_mT
    kind, frame = case.split("_")
    if kind == "aligning":
        t = np.array([0.0, 0.01, 0.03, 1.03])
        H = np.array([_field(1e5, 0.35, H0), _field(2e4, -0.5, H0), _field(50.0, 0.2, H0)])
        Z0 = paper_model.rest_state_nd
    else:
        t = np.array([0.0, 0.3, 0.35, 0.4, 1.0])
        H = np.array([[0.05, 0.02], [100.0, -150.0], [-190.0, 40.0], [0.1, 0.0]])
        Z0 = np.array([0.0, 0.0, 0.3, 0.1, 0.7])
    assert np.max(np.hypot(*H.T)) * H0 > 5e4
    res = propagate_nd(paper_model, Z0, t, H, frame=frame)
    _check(res, _reference(paper_model, Z0, t, H, frame))
    assert res.stats["h_max"] >= 50 * res.stats["h_min"]


def test_switch_on_and_inside_a_substep(paper_model: SwimmerModel) -> None:
    """A switch at 0.5 τ of [0, 1] lies on the uniform substep grid of the whole horizon; one at
    0.37 τ falls inside one of its substeps. The propagator cuts its substeps at every switch
    (the state at the switch does not depend on the field after it, to the last bit) and
    matches CVODES in both cases."""
    Z0 = paper_model.rest_state_nd
    H = np.array([[0.08, -0.05], [-0.06, 0.09]])
    for t_switch in (0.5, 0.37):
        t = np.array([0.0, t_switch, 1.0])
        res = propagate_nd(paper_model, Z0, t, H, frame="lab")
        _check(res, _reference(paper_model, Z0, t, H, "lab"))
        alone = propagate_nd(paper_model, Z0, t[:2], H[:1], frame="lab")
        np.testing.assert_array_equal(alone.Z[-1], res.Z[1])
    # an output time that is not a switch (the same field on both sides) changes nothing
    t = np.array([0.0, 0.37, 0.61, 1.0])
    split = propagate_nd(paper_model, Z0, t, H[[0, 1, 1]], frame="lab")
    whole = propagate_nd(paper_model, Z0, t[[0, 1, 3]], H, frame="lab")
    assert np.max(np.abs(split.Z[[0, 1, 3]] - whole.Z)) <= split.error_estimate + whole.error_estimate


def test_piecewise_linear_fields(paper_params: SwimmerParams, paper_model: SwimmerModel) -> None:
    """pwl: the circle plan's rows read as samples of a continuous field (the estimate bounds
    the true error), and the explicit method's sampled fields replayed as the verdict does (up
    to 4.5e4 mT on rescue_line), where CVODES's own error (5e-10) is the resolution."""
    rows = _csv("circle/ocp.csv")
    t, Z0 = _nd(paper_params, rows)
    H = rows[:, 6:8] / paper_params.scales.field_mT
    res = propagate_nd(paper_model, Z0, t, H, frame="body", kind="pwl")
    _check(res, _reference(paper_model, Z0, t, H, "body", "pwl"))
    pwc = propagate_nd(paper_model, Z0, t, H[:-1], frame="body", kind="pwc")
    assert np.max(np.abs(pwc.Z - res.Z)) > 1e3 * res.error_estimate  # the two readings differ
    rows = _csv("rescue_line/explicit.csv")[::4]
    t, Z0 = _nd(paper_params, rows)
    H = rows[:, 6:8] / paper_params.scales.field_mT
    ref = _reference(paper_model, Z0, t, H, "body", "pwl", CHECK_RTOL)
    ref_error = float(np.max(np.abs(ref - _reference(paper_model, Z0, t, H, "body", "pwl"))))
    res = propagate_nd(paper_model, Z0, t, H, frame="body", kind="pwl")
    assert np.max(np.hypot(*H.T)) * paper_params.scales.field_mT > 1e4
    true = _check(res, ref, ref_error)
    assert true <= 1e-8  # the replay itself is far inside the verdict's 1e-3 ℓ


def test_on_chunk_reports_progress_and_its_exception_propagates(paper_model: SwimmerModel) -> None:
    K = 3000  # 0.2 τ intervals at a weak field: 6 000 coarse and 12 000 fine substeps, 3 chunks
    t = np.arange(K + 1) * 0.2
    H = np.tile([0.05, 0.03], (K, 1))
    calls: list[tuple[int, int]] = []
    res = propagate_nd(paper_model, paper_model.rest_state_nd, t, H, frame="lab", on_chunk=lambda d, n: calls.append((d, n)))
    assert res.success and len(calls) >= 3
    done = [d for d, _ in calls]
    assert done == sorted(done) and calls[-1][0] == calls[-1][1] == sum(res.stats["passes"])

    class Stop(Exception):
        pass

    def stop(done: int, total: int) -> None:
        raise Stop(f"{done}/{total}")

    with pytest.raises(Stop):
        propagate_nd(paper_model, paper_model.rest_state_nd, t, H, frame="lab", on_chunk=stop)

    def interrupt(done: int, total: int) -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        propagate_nd(paper_model, paper_model.rest_state_nd, t, H, frame="lab", on_chunk=interrupt)


def test_blow_up_stops_cleanly(paper_model: SwimmerModel, monkeypatch: pytest.MonkeyPatch) -> None:
    """Substeps far beyond the stability disc (the rate forced to 2000, no refinement): the
    run stops with a status and the last good time, NaN after it, no exception."""
    mod = importlib.import_module("models.propagate")
    monkeypatch.setattr(mod, "COARSE_STEP_RATE", 2000.0)
    monkeypatch.setattr(mod, "MAX_REFINEMENTS", 0)
    t = np.arange(41) * 1.0
    res = propagate_nd(paper_model, paper_model.rest_state_nd + [0, 0, 0, 0.3, -0.2], t, np.tile([3.0, 1.0], (40, 1)))
    assert not res.success and res.status == "integrator_failed"
    assert res.t_fail is not None and 0.0 <= res.t_fail < t[-1]
    k = int(np.searchsorted(t, res.t_fail))
    assert np.all(np.isfinite(res.Z[: k + 1])) and np.all(np.isnan(res.Z[k + 1 :]))
    assert "blown-up" in res.message


def test_substep_budget_stops_where_the_field_needs_too_many(paper_model: SwimmerModel, monkeypatch: pytest.MonkeyPatch) -> None:
    mod = importlib.import_module("models.propagate")
    monkeypatch.setattr(mod, "MAX_SUBSTEPS_PER_PASS", 2000)
    t = np.array([0.0, 1.0, 2.0, 3.0])
    H = np.array([[0.05, 0.0], [1e4, 0.0], [0.05, 0.0]])  # 5e6 mT for a τ: ~4e4 substeps
    res = propagate_nd(paper_model, paper_model.rest_state_nd, t, H)
    assert res.status == "integrator_failed" and res.t_fail == 1.0
    assert np.all(np.isfinite(res.Z[:2])) and np.all(np.isnan(res.Z[2:])) and "substeps" in res.message


def test_independent_steps_against_cvodes(paper_params: SwimmerParams, paper_model: SwimmerModel) -> None:
    """One-step checks from a plan's own states (as mesh refinement runs them), with a few
    steps of 0.01 τ at ~1e5 mT among them; each end state within its own estimate (plus the
    reference's own error, measured, since many steps are accurate to 1e-13)."""
    rows = _csv("circle/ocp.csv")
    t, _ = _nd(paper_params, rows)
    Z = rows[:-1, 1:6].copy()
    Z[:, :2] /= paper_params.scales.length_um
    H = rows[:-1, 6:8] / paper_params.scales.field_mT
    h = np.diff(t)
    strong = np.arange(0, H.shape[0], 20)
    H[strong] *= 1e5 / (np.hypot(*H[strong].T) * paper_params.scales.field_mT)[:, None]
    h[strong] = 0.01
    ref = simulate_steps(paper_model, Z, t[:-1], h, H, rtol=CHECK_RTOL, atol=CHECK_RTOL * 1e-2)
    check = simulate_steps(paper_model, Z, t[:-1], h, H, rtol=REF_RTOL, atol=REF_RTOL * 1e-2)
    res = propagate_steps(paper_model, Z, h, H)
    assert res.success and np.all(res.error <= res.tol)
    err = np.max(np.abs(res.Z - ref), axis=1)
    assert np.all(err <= res.error + np.max(np.abs(ref - check), axis=1) + REF_FLOOR)
    assert float(np.max(err)) <= float(np.max(res.error)) <= OVERESTIMATE_MAX * float(np.max(err))
    assert res.stats["h_max"] > 50 * res.stats["h_min"]


def test_compiled_and_interpreted_agree(paper_params: SwimmerParams, paper_model: SwimmerModel) -> None:
    if shutil.which("gcc") is None:
        pytest.skip("no C compiler")
    rows = _csv("circle/ocp.csv")
    t, Z0 = _nd(paper_params, rows)
    H = rows[:-1, 6:8] / paper_params.scales.field_mT
    comp = propagate_nd(paper_model, Z0, t, H, jit=True)
    interp = propagate_nd(paper_model, Z0, t, H, jit=False)
    assert comp.jit and comp.jit_note in ("compiled", "loaded from the cache")
    assert not interp.jit and interp.jit_note == "not asked"
    np.testing.assert_allclose(comp.Z, interp.Z, rtol=JIT_RTOL, atol=JIT_RTOL)
    again = propagate_nd(paper_model, Z0, t, H, jit="auto")  # now in the cache: loaded, not compiled
    assert again.jit


def test_no_compiler_falls_back_to_the_interpreter(paper_params: SwimmerParams, monkeypatch: pytest.MonkeyPatch) -> None:
    stepping = importlib.import_module("models.stepping")
    monkeypatch.setattr(stepping, "JIT_COMPILER", "no-such-compiler-xyz")
    model = build_model(dataclasses.replace(paper_params, rest_angles_rad=(0.0, 0.6)))  # not compiled before
    res = propagate_nd(model, model.rest_state_nd, np.array([0.0, 1.0]), np.array([[0.1, 0.0]]), jit=True)
    assert res.success and not res.jit and "no C compiler" in res.jit_note


def test_record_names_the_propagator(paper_model: SwimmerModel) -> None:
    res = propagate_nd(paper_model, paper_model.rest_state_nd, np.array([0.0, 1.0]), np.array([[0.1, 0.0]]))
    rec = res.record()
    assert rec["propagator"] == "models.propagate" and rec["error_estimate"] == res.error_estimate
    assert rec["tol"] == DEFAULT_TOL and "DOP853" in rec["scheme"]
    json.dumps(rec)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"frame": "world"}, "frame"),
        ({"kind": "spline"}, "kind"),
        ({"tol": 0.0}, "tol"),
        ({"tol": float("nan")}, "tol"),
        ({"jit": "yes"}, "jit"),
        ({"on_chunk": 3}, "on_chunk"),
        ({"t": [0.0, 1.0, 1.0]}, "strictly increasing"),
        ({"H": [[0.1, float("inf")], [0.0, 0.0]]}, "NaN or inf"),
        ({"H": [[0.1, 0.0, 0.0]]}, "shape"),
        ({"Z0": [0.0, 0.0, 0.0]}, "Z0"),
        ({"Z0": [0.0, 0.0, float("nan"), 0.0, 0.0]}, "Z0"),
    ],
)
def test_bad_input_is_a_value_error(paper_model: SwimmerModel, kwargs: dict, match: str) -> None:
    args = {"Z0": paper_model.rest_state_nd, "t": [0.0, 1.0, 2.0], "H": [[0.1, 0.0], [0.0, 0.1]]}
    args.update({k: kwargs.pop(k) for k in list(kwargs) if k in args})
    with pytest.raises(ValueError, match=match):
        propagate_nd(paper_model, args["Z0"], args["t"], args["H"], **kwargs)


def test_bad_steps_input_is_a_value_error(paper_model: SwimmerModel) -> None:
    Z = np.tile(paper_model.rest_state_nd, (3, 1))
    with pytest.raises(ValueError, match="h must be positive"):
        propagate_steps(paper_model, Z, [0.1, 0.0, 0.1], np.zeros((3, 2)))
    with pytest.raises(ValueError, match="h must be one length"):
        propagate_steps(paper_model, Z, [0.1, 0.1], np.zeros((3, 2)))
    with pytest.raises(ValueError, match="H must have shape"):
        propagate_steps(paper_model, Z, 0.1, np.zeros((2, 2)))
    with pytest.raises(ValueError, match="Z_starts"):
        propagate_steps(paper_model, Z[:, :4], 0.1, np.zeros((3, 2)))


def test_benchmark_quick_run(tmp_path: FsPath) -> None:
    """``python -m benchmarks.propagate --quick`` end to end: no timing is asserted, only that
    every run completed and each propagator run is within its own estimate of the reference."""
    from benchmarks.propagate import main as bench_main

    out = tmp_path / "bench.json"
    assert bench_main(["--quick", "--out", str(out)]) == 0
    data = json.loads(out.read_text(encoding="utf-8"))
    assert {c["case"] for c in data["cases"]} == {"long_line", "circle", "gait"}
    for case in data["cases"]:
        for r in case["runs"]:
            assert r["status"] == "completed"
            if "error_estimate_um" in r:
                assert r["max_error_um"] <= r["error_estimate_um"]
    assert data["compile"][0]["warm"]["note"] == "loaded from the cache" or not data["compile"][0]["cold"]["compiled"]


def test_scheme_order_and_stability_disc(paper_model: SwimmerModel) -> None:
    """The substep Function is the 8th-order DOP853 step: on a smooth interval, halving the
    substep divides the differences of successive runs by about 2^8 (the truth is the order of
    the tableau); its stability function |R(z)| = |1 + z bᵀ(I − zA)⁻¹1| stays ≤ 1 on the disc
    the constants rely on, and the coarse substeps stay inside it."""
    from scipy.integrate import DOP853

    from models.propagate import COARSE_STEP_RATE
    from models.stepping import HEAD_ROWS, STABILITY_RADIUS, call_chunk, chunk_functions

    funcs = chunk_functions(paper_model, "body", False)
    z0 = np.array([0.0, 0.0, 0.3, 0.1, 0.7])

    def run(n: int) -> np.ndarray:
        Q = np.zeros((HEAD_ROWS + paper_model.nx, n))
        Q[0], Q[1], Q[2] = 0.6 / n, 0.05, 0.02
        return call_chunk(funcs, z0, Q)[:, -1]

    Z = [run(n) for n in (8, 16, 32)]
    ratio = np.max(np.abs(Z[0] - Z[1])) / np.max(np.abs(Z[1] - Z[2]))
    assert 2.0**7.5 < ratio < 2.0**8.5
    A, b = DOP853.A, DOP853.B
    ones = np.ones(b.size)
    for angle in np.linspace(math.pi / 2, math.pi, 31):
        z = STABILITY_RADIUS * complex(math.cos(angle), math.sin(angle))
        R = 1.0 + z * b @ np.linalg.solve(np.eye(b.size) - z * A, ones)
        assert abs(R) <= 1.0 + 1e-9
    assert COARSE_STEP_RATE < STABILITY_RADIUS
