"""Judging a plan: a Solution is verified only if its fields, re-simulated, do what it claims.

Every method's Solution (explicit tracking, collocation, and whatever else produces a
Solution) is judged here, by one function, :func:`judge`, into the one verdict record
(:class:`ocp.verdict.Verdict`, kind "plan"):

1. a Solution whose method failed (``success`` False) is "solver failed: <status>";
2. otherwise its fields are re-simulated (:func:`ocp.verdict.resimulate_fields`) from its
   initial state (:func:`resimulate`), on its own times and, for a collocation Solution, at
   every collocation point too;
3. it is verified when the re-simulated tracked point stays within ``tol_um`` of the
   planned one at every such time, and, where asked, within ``tube_um + tol_um`` of the
   path (tube mode) and within ``tol_um`` of a target at the end (point mode);
   otherwise "unverified: re-simulation leaves the plan by X um at t = Y s" (or the tube,
   or the target), with a hint of what to try.

The verdict also carries the open-loop sensitivity of the plan (:func:`open_loop_growth`):
how much a small state error can grow along it, from the linearisation along the planned
trajectory (``models.linearize.jacobian_function``; the measure is
:func:`ocp.verdict.growth_of_transitions`). A plan whose errors grow more than
GROWTH_WARN-fold cannot be executed open loop, however well it re-simulates: that is a
warning, not a failed check, since the re-simulation is the check of the plan itself.

Units: physical at the boundary (μm, s); the sensitivity is measured in the
nondimensional state norm (positions in ℓ, angles in rad), where 1 ℓ of position and
1 rad of angle weigh the same.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from models.frames import expm_batch
from models.linearize import jacobian_function
from models.params import SwimmerParams
from models.swimmer import SwimmerModel, as_model
from ocp.problem import Problem
from ocp.solution import D_along, Solution
from models.propagate import ABOVE_TOLERANCE as RESIM_IMPRECISE
from ocp.verdict import (
    DEFAULT_TOL_ELL,
    FIELD_FINITE_MT,
    GROWTH_WARN,
    RESIM_PROPAGATOR,
    RESIM_TOL,
    SAME_TIME_REL,
    Sensitivity,
    Verdict,
    growth_of_transitions,
    resimulate_fields,
)

# ---- re-simulation ------------------------------------------------------------------------
def comparison_times(sol: Solution) -> np.ndarray:
    """The times (s) at which a Solution is re-simulated and compared: its own, and for a
    collocation Solution every collocation point as well."""
    t = np.asarray(sol.t, dtype=float)
    if sol.collocation is None or len(t) < 2:
        return t
    tau = np.asarray(sol.collocation["tau"], dtype=float)[1:]
    inner = (t[:-1, None] + tau[None, :] * np.diff(t)[:, None]).ravel()
    u = np.sort(np.concatenate([t, inner]), kind="stable")
    span = max(sol.params.scales.time_s, float(t[-1] - t[0]))
    keep = np.concatenate([[True], np.diff(u) > SAME_TIME_REL * span])
    return u[keep]


def _fields_on(sol: Solution, u: np.ndarray) -> np.ndarray:
    """The Solution's body-frame field (mT) for a re-simulation on times ``u``: for a
    piecewise-constant control the row applied on each [u_i, u_{i+1}) (plus the last
    row repeated), for a continuous one the values at ``u`` (piecewise linear)."""
    if sol.control == "piecewise_constant":
        k = np.clip(np.searchsorted(sol.t, u, side="right") - 1, 0, len(sol.t) - 2)
        return sol.H[k]
    return np.column_stack([np.interp(u, sol.t, sol.H[:, i]) for i in range(2)])


def _energy(u: np.ndarray, H: np.ndarray, control: str) -> float:
    """∫|H|² dt (mT²·s) of samples on ``u`` read as ``control`` says."""
    sq = np.sum(H**2, axis=1)
    if control == "piecewise_constant":
        return float(np.sum(sq[:-1] * np.diff(u)))
    return float(np.sum(0.5 * (sq[1:] + sq[:-1]) * np.diff(u)))


RESIM_ERROR_SHARE: float = 0.1
"""The largest share of the verdict's tolerance the re-simulation's own error estimate may
take: above it the re-simulation cannot judge the plan (the propagator aims at RESIM_TOL, a
tenth of the default tolerance)."""


def resimulate(sol: Solution, model: SwimmerModel | None = None, tol: float = RESIM_TOL) -> Solution:
    """The Solution's fields re-simulated (:func:`ocp.verdict.resimulate_fields`) from its
    initial state, on :func:`comparison_times` (a Solution of method "resim"; its status is
    the propagator's, rows after a failure are NaN; ``stats["error_point_um"]`` is the
    propagator's own error estimate of the tracked point; ``tol`` its error bound, ℓ and rad). A run whose error estimate stayed
    above the propagator's tolerance ("above_tolerance") is complete: the verdict decides
    with its estimate."""
    m = as_model(sol.params if model is None else model, "model")
    u = comparison_times(sol)
    H = _fields_on(sol, u)
    kind = "pwc" if sol.control == "piecewise_constant" else "pwl"
    res = resimulate_fields(m, sol.Z[0], u, H, frame="body", kind=kind, tol=tol)
    p_ref = sol.path.sample(u) if sol.path is not None else None
    rec = res.record()
    rec["error_point_um"] = rec.pop("error_point")  # the physical wrapper's: μm
    stats: dict[str, Any] = {"of": sol.method, **rec}
    if res.message:
        stats["message"] = res.message
    if res.t_fail is not None:
        stats["t_fail_s"] = res.t_fail
    return Solution(
        method="resim",
        params=m.params,
        t=u,
        Z=res.Z,
        H=H,
        D=D_along(m, res.Z),
        status=res.status,
        success=bool(res.success) or res.status == RESIM_IMPRECISE,
        control=sol.control,
        p_ref=p_ref,
        path=sol.path,
        T_s=sol.T_s,
        energy_mT2_s=_energy(u, H, sol.control),
        stats=stats,
    )


def deviation_um(sol: Solution, resim: Solution) -> tuple[float, float]:
    """The largest distance (μm) between the re-simulated and the planned tracked point on
    the re-simulation's times, and where (s); (inf, t_fail) when the integration failed."""
    if not resim.success:
        return math.inf, float(resim.stats.get("t_fail_s", math.nan))
    plan = sol.sample(resim.t)
    dev = np.linalg.norm(resim.Z[:, :2] - plan[:, :2], axis=1)
    k = int(np.argmax(dev))
    return float(dev[k]), float(resim.t[k])


# ---- open-loop sensitivity -----------------------------------------------------------------
def transition_matrices(sol: Solution, model: SwimmerModel) -> tuple[np.ndarray, np.ndarray]:
    """Φ over each interval of ``sol.t`` (nondimensional), from the linearisation along the
    plan: on every sub-interval of :func:`comparison_times` the Jacobian A = ∂Ż/∂Z is
    averaged over its two ends (the field of the interval held) and exponentiated, and
    the sub-interval matrices are multiplied up to each interval of ``sol.t``."""
    sc = sol.params.scales
    u = comparison_times(sol)
    Z = sol.sample(u) if sol.collocation is not None else np.asarray(sol.Z, dtype=float)
    Z = Z.copy()
    Z[:, :2] /= sc.length_um
    H = _fields_on(sol, u) / sc.field_mT
    n, nx = u.size - 1, model.nx
    # sub-interval i holds the field H[i]: A at both of its ends with that field
    Zs = np.concatenate([Z[:-1], Z[1:]])
    Hs = np.concatenate([H[:-1], H[:-1]])
    A = np.array(jacobian_function(model).map(2 * n)(Zs.T, Hs.T)[0]).reshape(nx, 2 * n, nx).transpose(1, 0, 2)
    dt = np.diff(u) / sc.time_s
    Phi_sub = expm_batch(0.5 * (A[:n] + A[n:]) * dt[:, None, None])
    owner = np.clip(np.searchsorted(sol.t, u[:-1], side="right") - 1, 0, len(sol.t) - 2)
    Phi = np.repeat(np.eye(model.nx)[None], len(sol.t) - 1, axis=0)
    for i, k in enumerate(owner):
        Phi[k] = Phi_sub[i] @ Phi[k]
    return Phi, np.asarray(sol.t, dtype=float)


def open_loop_growth(sol: Solution, model: SwimmerModel | None = None, threshold: float = GROWTH_WARN) -> Sensitivity:
    """G = max_{s ≤ t} ‖Φ(t, s)‖₂ along the plan, where it is reached, and a warning when
    G > ``threshold``: :func:`ocp.verdict.growth_of_transitions` of the transition matrices
    of :func:`transition_matrices` (s and t run over the Solution's times, or over
    GROWTH_MAX_BLOCKS evenly spread of them on longer grids)."""
    m = as_model(sol.params if model is None else model, "model")
    Phi, t = transition_matrices(sol, m)
    return growth_of_transitions(Phi, t, sol.params.scales.time_s, threshold)


# ---- the verdict ---------------------------------------------------------------------------
def _checks_of(problem: Problem) -> dict[str, Any]:
    """tol_um, tube_um and target_um of a Problem's mode."""
    return {
        "tol_um": problem.resim_tolerance_um,
        "tube_um": problem.eps_um if problem.mode == "tube" else None,
        "target_um": problem.target_um if problem.mode == "point" else None,
    }


def _unverified_hint(check: str, sens: Sensitivity | None, sol: Solution) -> str:
    tau_s = sol.params.scales.time_s
    if sens is not None and sens.warning:
        return (
            f"the plan is open-loop unstable (a small error grows {sens.growth_factor:.2g}-fold, tenfold every "
            f"{sens.tenfold_time_s / tau_s:.3g} tau): a finer grid will not help; try a shorter horizon, a slower or "
            "different path, a wider tube or another swimmer (rest angle), or execute it with feedback"
        )
    if check == "integrator":
        return "CVODES could not follow these fields; check the plan's field magnitude, try another --init or a finer grid"
    if sol.control != "piecewise_constant":
        return (
            f"the field is replayed piecewise linearly between its {len(sol.t)} samples: more samples "
            "(ExplicitOptions.n_out for the explicit method) bring the replay closer"
        )
    return (
        "the grid is too coarse for these fields (discretisation error): try a larger --N or --elements, "
        "or a higher --degree"
    )


def judge(
    sol: Solution,
    problem: Problem | None = None,
    *,
    tol_um: float | None = None,
    tube_um: float | None = None,
    target_um: tuple[float, float] | None = None,
    model: SwimmerModel | None = None,
    sensitivity: bool = True,
) -> Verdict:
    """The verdict on ``sol`` (see the module docstring).

    Args:
        sol: any Solution (its ``path`` is the tube's reference).
        problem: optional; supplies tol_um (its resim_tol), tube_um (tube mode) and
            target_um (point mode) where they are not given, and its model.
        tol_um: tolerance (μm); default DEFAULT_TOL_ELL·ℓ.
        tube_um: check the re-simulated point stays within tube_um + tol_um of the path.
        target_um: check the re-simulated end is within tol_um of this point (μm).
        model: the swimmer's model, if already built (saves building it again).
        sensitivity: also compute the open-loop growth (:func:`open_loop_growth`).
    """
    if not isinstance(sol, Solution):
        raise ValueError(f"sol must be an ocp.solution.Solution, got {type(sol).__name__}")
    if problem is not None:
        checks = _checks_of(problem)
        tol_um = checks["tol_um"] if tol_um is None else tol_um
        tube_um = checks["tube_um"] if tube_um is None else tube_um
        target_um = checks["target_um"] if target_um is None else target_um
        model = problem.model if model is None else model
    params: SwimmerParams = sol.params
    ell = params.length_um
    tol = DEFAULT_TOL_ELL * ell if tol_um is None else float(tol_um)
    if not (math.isfinite(tol) and tol > 0):
        raise ValueError(f"tol_um must be positive and finite, got {tol_um!r}")
    if tube_um is not None and sol.path is None and sol.p_ref is None:
        raise ValueError("tube_um needs a Solution with a path (or p_ref) to measure the tube from")
    base = {"tol_um": tol, "tube_um": tube_um, "target_um": None if target_um is None else tuple(target_um)}
    if not sol.success:
        return Verdict(False, f"solver failed: {sol.status}", "solver", sol.stats.get("hint", "") or "", **base,
                       resim_status=f"skipped: {sol.status}")
    finite = np.all(np.isfinite(sol.Z)) and np.all(np.isfinite(sol.H)) and np.max(np.abs(sol.H)) < FIELD_FINITE_MT
    if not finite:
        return Verdict(False, "unverified: the plan's states or fields are not finite", "plan",
                       "the solver returned a non-finite plan; try another --init", **base, resim_status="skipped: not finite")
    m = as_model(params if model is None else model, "model")
    # the propagator aims at a tenth of the verdict's tolerance (at most its own default)
    rs = resimulate(sol, m, tol=min(RESIM_TOL, RESIM_ERROR_SHARE * tol / ell))
    sens = open_loop_growth(sol, m) if sensitivity else None
    own = {"propagator": str(rs.stats.get("propagator", RESIM_PROPAGATOR)),
           "propagator_error_um": float(rs.stats.get("error_point_um", math.nan))}
    if not rs.success:
        t_fail = rs.stats.get("t_fail_s", math.nan)
        reason = f"unverified: the re-simulation failed at t = {t_fail:.4g} s ({rs.stats.get('message', rs.status)})"
        return Verdict(False, reason, "integrator", _unverified_hint("integrator", sens, sol), **base, resim=rs,
                       resim_status=rs.status, sensitivity=sens, **own)
    if not own["propagator_error_um"] <= RESIM_ERROR_SHARE * tol:
        reason = (f"unverified: the re-simulation's own error estimate, {own['propagator_error_um']:.3g} um, is above "
                  f"{RESIM_ERROR_SHARE:g} of the tolerance {tol:.3g} um: it cannot judge the plan")
        return Verdict(False, reason, "integrator", _unverified_hint("integrator", sens, sol), **base, resim=rs,
                       resim_status=rs.status, sensitivity=sens, **own)
    max_dev, t_dev = deviation_um(sol, rs)
    state_dev = np.abs(rs.Z - sol.sample(rs.t))
    state_dev[:, :2] /= ell
    fig: dict[str, Any] = {
        "max_deviation_um": max_dev,
        "t_max_deviation_s": t_dev,
        "max_state_deviation": float(np.max(state_dev)),
        "resim": rs,
        "resim_status": rs.status,
        "sensitivity": sens,
        **own,
    }
    failures: list[tuple[str, str]] = []
    if max_dev > tol:
        failures.append(("plan", f"re-simulation leaves the plan by {max_dev:.3g} um at t = {t_dev:.4g} s "
                                 f"(tolerance {tol:.3g} um)"))
    if tube_um is not None:
        ref = rs.p_ref if rs.p_ref is not None else np.column_stack(
            [np.interp(rs.t, sol.t, sol.p_ref[:, i]) for i in range(2)])
        dist = np.linalg.norm(rs.Z[:, :2] - ref, axis=1)
        j = int(np.argmax(dist))
        fig["path_distance_um"], fig["t_path_distance_s"] = float(dist[j]), float(rs.t[j])
        if dist[j] > tube_um + tol:
            failures.append(("tube", f"re-simulation leaves the tube of {tube_um:.3g} um by {dist[j] - tube_um:.3g} um "
                                     f"at t = {rs.t[j]:.4g} s (tolerance {tol:.3g} um)"))
    if target_um is not None:
        miss = float(np.linalg.norm(rs.Z[-1, :2] - np.asarray(target_um, dtype=float)))
        fig["end_miss_um"] = miss
        if miss > tol:
            failures.append(("target", f"re-simulation ends {miss:.3g} um from the target (tolerance {tol:.3g} um)"))
    if not failures:
        return Verdict(True, "verified", "", "", **base, **fig)
    check = failures[0][0]
    reason = "unverified: " + "; ".join(text for _, text in failures)
    return Verdict(False, reason, check, _unverified_hint(check, sens, sol), **base, **fig)


def with_verdict(sol: Solution, verdict: Verdict) -> Solution:
    """``sol`` with the verdict's outcome: verified, verdict (its reason), the
    re-simulation, and the verdict's numbers added to stats."""
    stats = {**sol.stats, **verdict.figures(sol.params.length_um)}
    return replace(sol, verified=verdict.verified, verdict=verdict.reason, resim=verdict.resim, stats=stats,
                   judgement=verdict)


__all__ = [
    "comparison_times",
    "deviation_um",
    "judge",
    "open_loop_growth",
    "resimulate",
    "transition_matrices",
    "with_verdict",
]
