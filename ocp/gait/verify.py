"""Verification of a gait by re-simulation, and its verdict record.

A gait's field is re-simulated (:func:`ocp.verdict.resimulate_fields_nd`, lab frame,
piecewise constant) for ``cycles`` ≥ 20 periods from its start state and separately from the
rest shape, with the open-loop lab field r_{kΔθ} H_start in cycle k. It is *verified* only
when, after a transient (whose length is recorded), the rigid motion of every cycle in the
frame of the swimmer at that cycle's start agrees with g to VERIFY_RTOL, the shape returns
to the start shape at cycle ends, and D ≥ δ along both re-simulations.

The re-simulations are cut into calls of VERIFY_BATCH_CYCLES cycles, with a stop check
(:func:`ocp.interrupts.check_stop`) before each and before a failed call is interpreted, so
that a stop signal ends a verification within a second and is never recorded as a failed
re-simulation. :func:`gait_judgement` turns the figures into the one verdict record
(:class:`ocp.verdict.Verdict`, kind "gait"). Nondimensional inside (ℓ, τ, H₀).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from models.frames import rotation
from models.swimmer import SwimmerModel
from ocp.interrupts import check_stop
from ocp.verdict import RESIM_TOL, Verdict, resimulate_fields_nd

VERIFY_CYCLES: int = 20
"""Cycles of each verification re-simulation (from the start state and from rest)."""
VERIFY_RTOL: float = 0.01
"""Per-cycle rigid motion must agree with g to this fraction (after the transient), the
shape at cycle ends must come back to the start shape to this fraction of the stroke."""
VERIFY_TAIL: int = 5
"""A run agrees when its last VERIFY_TAIL cycles (at least) all agree with the gait."""
MAX_VERIFY_CYCLES: int = 120
"""Longest re-simulation from rest (cycles) while waiting for the transient to end (the
fastest gait at 50 mT needs about 35: the heading locks slowly under a weak field)."""
CONVERGENCE_FACTOR: float = 0.5
"""A run from rest is given up when its error over the last cycles did not at least halve
over the last batch of cycles (it settled on another motion)."""
VERIFY_BATCH_CYCLES: int = 4
"""Cycles per CVODES call of a multi-cycle re-simulation: a stop request is honoured between
two calls (measured: 0.05–0.06 s CPU per cycle at N = 40 field intervals, 50 and 200 mT, so a
call takes ~0.25 s CPU, ~0.5 s at the refined N = 80; the stop promise is 5 s)."""
GAIT_STATES: tuple[str, ...] = ("open-loop stable", "needs heading feedback", "rejected")
"""The kind-specific states of a gait's verdict: verified; reproduced from its own start
state but not reached open loop from rest; any other failure."""


def cycle_fields(H_start_nd: np.ndarray, turn: float, cycles: int, first: int = 0) -> np.ndarray:
    """Open-loop lab field rows of cycles first … first+cycles−1: cycle k applies r_{kΔθ} H_start."""
    return np.vstack([H_start_nd @ rotation(k * turn).T for k in range(first, first + cycles)])


ONE_CYCLE_TOL: float = 1e-10
"""Error bound of the propagator (ℓ, rad) on the one cycle a gait's rigid motion g is taken
from: g is the gait's record, compared in the tests with the collocation to its grid error
(~1e-9 ℓ for the test gaits); one cycle at this bound costs a few milliseconds."""


def resimulate_cycles(
    model: SwimmerModel, t_cycle: np.ndarray, H_start_nd: np.ndarray, turn: float, Z0: np.ndarray, cycles: int,
    first: int = 0, tol: float = RESIM_TOL,
) -> tuple[np.ndarray, bool, str]:
    """The open-loop lab field of cycles first … first+cycles−1 re-simulated from Z0
    (nondimensional; ``t_cycle`` the switch times of one cycle, 0 … P, row k of
    ``H_start_nd`` applied on [t_k, t_{k+1})), VERIFY_BATCH_CYCLES cycles per call with a
    stop check before each; returns (Z at every switch, success, message). A failed call
    ends the run (the states so far are returned). ``tol``: the propagator's error bound (ℓ,
    rad); the one cycle that defines a gait's g is taken at ONE_CYCLE_TOL."""
    P = float(t_cycle[-1])
    rows = [np.asarray(Z0, dtype=float)[None, :]]
    z = np.asarray(Z0, dtype=float)
    done = 0
    while done < cycles:
        batch = min(VERIFY_BATCH_CYCLES, cycles - done)
        k0 = first + done
        t = np.concatenate([[k0 * P]] + [(k0 + k) * P + t_cycle[1:] for k in range(batch)])
        check_stop("the re-simulation of a gait")
        res = resimulate_fields_nd(model, z, t, cycle_fields(H_start_nd, turn, batch, k0), frame="lab", kind="pwc", tol=tol)
        check_stop("the re-simulation of a gait")  # a failure caused by a stop request is no result
        if not res.success:
            return np.vstack(rows), False, res.message
        rows.append(res.Z[1:])
        z = res.Z[-1]
        done += batch
    return np.vstack(rows), True, ""


def per_cycle_motion(Z: np.ndarray, n: int) -> np.ndarray:
    """(cycles, 3): rigid motion of each cycle in the frame of the swimmer at its start."""
    ends = Z[::n]
    dp = np.diff(ends[:, :2], axis=0)
    local = np.einsum("kji,kj->ki", rotation(ends[:-1, 2]), dp)  # r_{−θ_k} Δp_k
    return np.column_stack([local, np.diff(ends[:, 2])])


def run_figures(Z: np.ndarray, n: int, g_nd: np.ndarray, alpha_start: np.ndarray, stroke: float, model: SwimmerModel) -> dict[str, Any]:
    """Per-cycle agreement of one re-simulated run with the gait (nondimensional inputs).

    The error of cycle k is (|Δp_k − Δp| + ℓ|Δθ_k − Δθ|) / (|Δp| + ℓ|Δθ|) (a heading error δθ
    moves a point one body length away by ℓδθ, so both parts are lengths); the shape error
    is max_i |α_i(kP) − α_i,start| over the stroke's extent max_i (max α_i − min α_i).
    """
    motion = per_cycle_motion(Z, n)
    scale = math.hypot(g_nd[0], g_nd[1]) + abs(g_nd[2])
    err = (np.linalg.norm(motion[:, :2] - g_nd[:2], axis=1) + np.abs(motion[:, 2] - g_nd[2])) / max(scale, 1e-300)
    shape_err = np.max(np.abs(Z[n::n, 3:] - alpha_start), axis=1) / max(stroke, 1e-300)
    ok = (err <= VERIFY_RTOL) & (shape_err <= VERIFY_RTOL)
    bad = np.nonzero(~ok)[0]
    transient = 0 if bad.size == 0 else int(bad[-1]) + 1  # cycles before the last run of agreeing ones
    D = np.array(model.D.map(Z.shape[0])(Z[:, 3:].T)).ravel()
    after = err[transient:]
    pos = err[1:][err[1:] > 0]
    growth = float((pos[-1] / pos[0]) ** (1.0 / (pos.size - 1))) if pos.size >= 2 else float("nan")
    return {
        "error_growth_per_cycle": growth,
        "cycles": int(err.size),
        "cycle_error": err.tolist(),
        "shape_error": shape_err.tolist(),
        "transient_cycles": transient,
        "agrees": bool(err.size - transient >= VERIFY_TAIL),
        "max_error_after_transient": float(np.max(after)) if after.size else math.inf,
        "min_D": float(np.min(D)),
        "final_motion_nd": motion[-1].tolist(),
        "heading_offset_rad": float(Z[-1, 2] - err.size * g_nd[2]),
    }


def _from_rest(model: SwimmerModel, t_cycle: np.ndarray, H_start_nd: np.ndarray, g_nd: np.ndarray, alpha_start: np.ndarray,
               stroke: float, cycles: int, max_cycles: int) -> tuple[dict[str, Any], str]:
    """The run from the rest shape (θ = 0 at the origin): ``cycles`` periods, continued
    ``cycles`` at a time while the last VERIFY_TAIL cycles do not all agree, up to
    ``max_cycles`` or until the error stops decreasing; (figures, reason or "")."""
    n = H_start_nd.shape[0]
    period, turn = float(t_cycle[-1]), float(g_nd[2])
    z = np.concatenate([[0.0, 0.0, 0.0], np.asarray(model.params.rest_angles_rad, dtype=float)])
    runs: list[np.ndarray] = []
    done = 0
    tail_errors: list[float] = []
    while done < max_cycles:
        batch = min(int(cycles), int(max_cycles) - done)
        Zb, ok_b, msg_b = resimulate_cycles(model, t_cycle, H_start_nd, turn, z, batch, first=done)
        if not ok_b:
            return {"agrees": False, "message": msg_b}, f"from_rest: integrator failed ({msg_b})"
        runs.append(Zb if not runs else Zb[1:])
        done += batch
        z = Zb[-1]
        fig = run_figures(np.vstack(runs), n, g_nd, alpha_start, stroke, model)
        if fig["agrees"]:
            break
        tail_errors.append(float(np.median(fig["cycle_error"][-VERIFY_TAIL:])))
        if len(tail_errors) >= 2 and tail_errors[-1] > CONVERGENCE_FACTOR * tail_errors[-2]:
            break  # not approaching the gait: the swimmer settled on another motion
    fig = run_figures(np.vstack(runs), n, g_nd, alpha_start, stroke, model)
    fig["transient_tau"] = fig["transient_cycles"] * period
    reason = ""
    if not fig["agrees"]:
        reason = (f"from_rest: no {VERIFY_TAIL} agreeing cycles within {done} cycles (last error {fig['cycle_error'][-1]:.3g}"
                  f"{', not decreasing' if done < max_cycles else ''})")
    return fig, reason


def verify_gait(
    model: SwimmerModel,
    H_start_nd: np.ndarray,
    period: float,
    alpha_start: np.ndarray,
    g_nd: np.ndarray,
    delta: float,
    cycles: int = VERIFY_CYCLES,
    max_cycles: int = MAX_VERIFY_CYCLES,
    log: Callable[[str], None] | None = None,
    label: str = "gait",
) -> dict[str, Any]:
    """The re-simulation checks of the module doc, nondimensional (ℓ, τ, H₀).

    From the start state: ``cycles`` periods, every one of which must agree (no transient).
    From the rest shape (θ = 0 at the origin), only when the first run agrees: see
    :func:`_from_rest`; the transient is the number of cycles before the agreement starts
    (reported in cycles and τ). Both runs must keep D ≥ δ at every field switch. ``log``
    (if given) is told when the verification starts, naming ``label``.

    Returns a JSON-ready dict: ``verified``, ``reason`` (why not, "" if verified), per run
    ("from_start", "from_rest") the per-cycle errors and figures of :func:`run_figures`, the
    CVODES CPU time, and ``Z_cycle``, the states of the first cycle from the start state.
    """
    for name, value in (("cycles", cycles), ("max_cycles", max_cycles)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < VERIFY_TAIL:
            raise ValueError(f"{name} must be an integer >= {VERIFY_TAIL}, got {value!r}")
    if log is not None:
        log(f"  {label}: verifying ({cycles} cycles from its start state, then from rest, up to {max_cycles}) ...")
    n = H_start_nd.shape[0]
    t_cycle = np.linspace(0.0, period, n + 1)
    cpu0 = time.process_time()
    out: dict[str, Any] = {"rtol": VERIFY_RTOL, "tail_cycles": VERIFY_TAIL}
    reasons: list[str] = []
    z_start = np.concatenate([[0.0, 0.0, 0.0], alpha_start])
    Z, ok, msg = resimulate_cycles(model, t_cycle, H_start_nd, float(g_nd[2]), z_start, int(cycles), tol=ONE_CYCLE_TOL)
    Z_cycle = Z[: n + 1] if ok else None
    stroke = float(np.max(np.ptp(Z[: n + 1, 3:], axis=0))) if ok else 1.0
    if ok:
        fig = run_figures(Z, n, g_nd, alpha_start, stroke, model)
        out["from_start"] = fig
        if fig["transient_cycles"] > 0:
            reasons.append(f"from_start: cycle {fig['transient_cycles'] - 1} disagrees by more than {VERIFY_RTOL:.0%} "
                           f"(largest error {max(fig['cycle_error']):.3g})")
    else:
        out["from_start"] = {"agrees": False, "message": msg}
        reasons.append(f"from_start: integrator failed ({msg})")
    if reasons:  # a gait off its own orbit is not worth a run from rest
        out["from_rest"] = {"agrees": False, "message": "skipped: the run from the start state failed"}
    else:
        out["from_rest"], why = _from_rest(model, t_cycle, H_start_nd, g_nd, alpha_start, stroke, int(cycles), int(max_cycles))
        reasons += [why] if why else []
    for run in ("from_start", "from_rest"):
        fig = out.get(run, {})
        if "min_D" in fig and fig["min_D"] < delta:
            reasons.append(f"{run}: D falls to {fig['min_D']:.4g} < delta = {delta:g}")
    out["verified"] = not reasons
    out["reason"] = "; ".join(reasons)
    out["cpu_s"] = time.process_time() - cpu0
    out["Z_cycle"] = Z_cycle
    return out


def _failed_check(ver: Mapping[str, Any]) -> tuple[str, str]:
    """(the first failed check, what to try) of a verification that did not pass."""
    reason = str(ver.get("reason", ""))
    if "integrator failed" in reason:
        return "integrator", "the field drives the swimmer where CVODES cannot follow: solve again from another start"
    if reason.startswith("from_start"):
        return "from_start", "the predicted cycle is not reproduced: a finer grid (more field intervals per cycle)"
    if reason.startswith("from_rest"):
        return "from_rest", ("from rest the swimmer settles on another motion: start it from the gait's start shape, "
                             "or turn the field with the measured heading")
    return "D", "the shape comes too close to the straight one: a larger delta"


def gait_judgement(ver: Mapping[str, Any] | None, *, solved: bool, status: str, hint: str, distance_ell: float,
                   turn_rad: float, length_um: float) -> Verdict:
    """The verdict record (kind "gait") of a gait from its solve and its verification figures
    (``ver``, from :func:`verify_gait`; None when it was not run). ``distance_ell`` and
    ``turn_rad`` (the predicted |Δp| in ℓ and Δθ per cycle) turn the relative per-cycle
    tolerance into a length: tol_um = VERIFY_RTOL·(|Δp| + ℓ|Δθ|), and max_deviation_um is the
    largest per-cycle error after the transient, in the same units."""
    if not solved:
        return Verdict(False, f"solver failed: {status}", "solver", hint, kind="gait", state="rejected")
    if ver is None:
        return Verdict(False, "unverified: the many-cycle re-simulation was not run", "not run",
                       "verify the gait (GaitSolver.verified)", kind="gait", state="")
    details = {k: v for k, v in ver.items() if k not in ("Z_cycle", "D_cycle")}
    scale_um = (distance_ell + abs(turn_rad)) * length_um
    runs = [ver.get(r) or {} for r in ("from_start", "from_rest")]
    after = [float(r["max_error_after_transient"]) for r in runs if "max_error_after_transient" in r]
    worst = max(after) * scale_um if after else math.nan
    if ver.get("verified"):
        return Verdict(True, "verified", "", "", tol_um=VERIFY_RTOL * scale_um, max_deviation_um=worst, kind="gait",
                       state=GAIT_STATES[0], details=details)
    check, try_this = _failed_check(ver)
    start_agrees = bool(runs[0].get("agrees")) and runs[0].get("transient_cycles", 1) == 0
    state = GAIT_STATES[1] if check == "from_rest" and start_agrees else GAIT_STATES[2]
    return Verdict(False, f"unverified: {ver.get('reason', '')}", check, try_this, tol_um=VERIFY_RTOL * scale_um,
                   max_deviation_um=worst, kind="gait", state=state, details=details)


__all__ = [
    "CONVERGENCE_FACTOR",
    "GAIT_STATES",
    "MAX_VERIFY_CYCLES",
    "VERIFY_BATCH_CYCLES",
    "VERIFY_CYCLES",
    "VERIFY_RTOL",
    "VERIFY_TAIL",
    "cycle_fields",
    "gait_judgement",
    "per_cycle_motion",
    "resimulate_cycles",
    "run_figures",
    "verify_gait",
]
