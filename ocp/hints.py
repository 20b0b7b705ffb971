"""What a solver failure means and what to try: one sentence per status, with a number where
a field bound is the likely cause.

:func:`ipopt_outcome` decides a run's status and success once, from Ipopt's return status
(and whether a stop was requested, the start abandoned by the fail-fast rule or the wall
budget spent); :func:`failure_hint` and :data:`FAILURE_HINTS` say what to try;
:func:`field_bound_hint` measures the field a bounded problem needs.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from ocp.guesses import explicit_guess
from ocp.nlp import ABANDONED_STATUS, ACCEPTED_STATUSES, BUDGET_STATUS, INTERRUPTED_STATUS
from ocp.problem import Problem
from ocp.solution import Solution

INTERRUPTED_HINT: str = "stopped by Ctrl-C or SIGTERM: the last iterate is saved, it is not a solution"
FAILURE_HINTS: Mapping[str, str] = MappingProxyType(
    {
        "Infeasible_Problem_Detected": (
            "delta, eps or Hmax may be too tight for this horizon; try a larger eps or T, "
            "a smaller delta or a larger Hmax"
        ),
        "Maximum_Iterations_Exceeded": (
            "Ipopt hit its iteration limit; raise --max-iter, or warm-start with --init explicit or cascade"
        ),
        "Maximum_WallTime_Exceeded": "Ipopt hit its wall-time limit; raise --max-wall-time or use a smaller N",
        "Maximum_CpuTime_Exceeded": "Ipopt hit its CPU-time limit; raise it or use a smaller N",
        "Restoration_Failed": (
            "Ipopt could not get back to a feasible point from this iterate; try another --init, "
            "a coarser N first, or a looser delta, eps or Hmax"
        ),
        "Invalid_Number_Detected": (
            "a NaN or inf appeared in the objective or constraints; check the parameters' scales, "
            "the path (finite, written with CasADi operations) and the initial guess"
        ),
        "Diverging_Iterates": "the iterates grew without bound; bound the field with --hmax or start from --init explicit",
        "Search_Direction_Becomes_Too_Small": (
            "Ipopt stalled before its tolerance; the last iterate may be nearly optimal, try --init cascade or another N"
        ),
        "Error_In_Step_Computation": (
            "the linearised KKT system was singular; try another --init, a positive delta or a different N"
        ),
        "Not_Enough_Degrees_Of_Freedom": (
            "more equality constraints than unknowns; use a larger N or drop rest_at_end/exact tracking"
        ),
        "User_Requested_Stop": "the iteration callback asked Ipopt to stop",
        "Feasible_Point_Found": "Ipopt stopped at a feasible point that is not proven optimal",
        ABANDONED_STATUS: (
            "this start's iterates were not approaching feasibility, so it was abandoned for the next start"
        ),
        BUDGET_STATUS: (
            "the wall budget of the whole solve (--budget) ran out; raise it, or start from a coarser grid "
            "(--init cascade or a smaller --N)"
        ),
    }
)
"""One sentence per Ipopt failure status: what it usually means here and what to try."""
GENERIC_HINT: str = "Ipopt did not converge; try another --init, a different N or looser tolerances"
"""Hint for an Ipopt failure status missing from FAILURE_HINTS."""
FIELD_BOUND_STATUSES: frozenset[str] = frozenset(
    {"Infeasible_Problem_Detected", "Restoration_Failed", "Maximum_Iterations_Exceeded", "Search_Direction_Becomes_Too_Small"}
)
"""Failures for which, when |H| ≤ Hmax is imposed, the hint measures the field the problem needs."""
HINT_LINEAR_INTERVALS: int = 50
"""Field intervals of the linearised least-bound estimate in the point-mode hint (the
controllability study's point-to-point grid, scenarios/controllability.py)."""



def failure_hint(status: str) -> str:
    """The hint for an Ipopt return status ("" for the accepted ones)."""
    if status in ACCEPTED_STATUSES:
        return ""
    if status == INTERRUPTED_STATUS:
        return INTERRUPTED_HINT
    return FAILURE_HINTS.get(status, GENERIC_HINT)


@dataclass(frozen=True)
class Outcome:
    """What the solver decides from Ipopt's return status, once.

    Attributes:
        return_status: Ipopt's status.
        status: the Solution's status (Ipopt's, or "interrupted").
        success: an accepted status of a run that was not interrupted.
        interrupted: stopped by Ctrl-C or SIGTERM.
        hint: :func:`failure_hint` of ``status`` ("" on success).
    """

    return_status: str
    status: str
    success: bool
    interrupted: bool
    hint: str


def ipopt_outcome(return_status: str, interrupted: bool = False) -> Outcome:
    """The :class:`Outcome` of Ipopt's ``return_status``."""
    status = INTERRUPTED_STATUS if interrupted else return_status
    return Outcome(
        return_status=return_status,
        status=status,
        success=(not interrupted) and return_status in ACCEPTED_STATUSES,
        interrupted=bool(interrupted),
        hint=failure_hint(status),
    )


def field_bound_hint(problem: Problem, explicit: Solution | None = None) -> str:
    """A number to act on when a problem with |H| ≤ Hmax fails ("" without a bound).

    With a path: the largest field exact tracking needs (the explicit method, ``explicit``
    or computed now); exact tracking lies in every tube, so a bound above it is feasible up
    to the piecewise-constant discretisation. In point mode from rest at the origin: the
    least bound for which the linearised swimmer reaches the target (a convex problem,
    ``ocp.linear_steering.min_peak_field_mT``; valid while the target is small, below ~0.3 μm).
    """
    if problem.hmax_mT is None:
        return ""
    hmax = problem.hmax_mT
    if problem.path is not None:
        try:
            ex = explicit if explicit is not None else explicit_guess(problem)
        except ValueError:  # a start the explicit method cannot take (off the path)
            return ""
        need = ex.max_field_mT
        if ex.status != "completed":
            t_tau = ex.t[-1] / problem.params.scales.time_s
            return (f"exact tracking of this path stops ({ex.status}) at t = {ex.t[-1]:.4g} s ({t_tau:.3g} tau) with "
                    f"max|H| = {need:.4g} mT, so it gives no feasible bound; Hmax = {hmax:.4g} mT")
        if need > hmax:
            return (f"exact tracking of this path needs max|H| = {need:.4g} mT (explicit method), above Hmax = "
                    f"{hmax:.4g} mT: with --hmax {math.ceil(need)} the problem has a feasible point")
        return (f"exact tracking needs only max|H| = {need:.4g} mT, within Hmax = {hmax:.4g} mT: the field bound is "
                "not the cause; look at delta, eps or the horizon")
    z0 = problem.initial_state
    at_rest = np.allclose(z0, problem.params.rest_state(0.0, 0.0, 0.0))
    if problem.mode != "point" or not at_rest:
        return ""
    from ocp import linear_steering

    try:
        need = linear_steering.min_peak_field_mT(problem.model, problem.target_um, problem.T_s, HINT_LINEAR_INTERVALS)
    except (ValueError, RuntimeError):
        return ""
    side = "above" if need > hmax else "within"
    return (f"the linearised swimmer needs max|H| >= {need:.4g} mT to reach the target in T (least bound, "
            f"convex problem), {side} Hmax = {hmax:.4g} mT")


__all__ = ["FAILURE_HINTS", "FIELD_BOUND_STATUSES", "GENERIC_HINT", "INTERRUPTED_HINT", "Outcome", "failure_hint", "field_bound_hint", "ipopt_outcome"]
