"""Mesh refinement driven by re-simulation (``ocp.solver.solve(..., refine=tol_um)``).

Solve on the given grid; then, for each control interval k, integrate the model with
CVODES from the plan's own state at the interval's start under its field H_k and compare
with the plan's state at its end (the one-step error, local: it does not accumulate);
give more collocation elements to the intervals whose error is above their share of the
tolerance, re-solve warm-started from the previous round (primal and multipliers), and
repeat until the whole-horizon re-simulation stays within the tolerance.

* One-step error of interval k: e_k = |Δp_k| + L_k |Δθ_k| (ℓ), Δ the difference at the
  interval's end, L_k the largest distance the plan's tracked point goes from where it is
  at that end until T: a heading error turns the rest of the path about the tracked point
  (shape errors relax within 0.04-0.18 τ and are not counted).
* Threshold (the horizon-aware budget): the N local errors add up along the horizon
  (position and heading are drift states), so interval k is refined when
  e_k > BUDGET_SHARE · tol / N. Measured on the benchmark: the errors sit in a few
  intervals (half of Σe_k in 5 of 100), which is why a share above 1 refines least and
  still passes (0.5-8 over-refine: more variables than the default grid); the stop is
  the whole-horizon check, never the budget.
* Growth: a marked interval's element count c becomes c·clip(⌈(e_k/threshold)^(1/d)⌉,
  GROWTH_MIN, GROWTH_MAX), d the degree; more elements rather than a higher degree, because
  the error sits in the shape transient after each field jump (going from one to two
  graded elements divided Σe_k by 8-45 on the benchmark, one degree more by 1.6-2.5).
* Elements only ever get added: the first round is the grid the caller gives (the product's
  default in the command line), so a refined plan never has fewer elements than it.
* Stop: the whole-horizon check passes (verified), a round fails, MAX_ROUNDS rounds, or
  the element cap MAX_ELEMENT_FACTOR × the first grid's.

The one-step checks use the propagator at ONE_STEP_TOL (they rank intervals); the stopping test
is the verdict's whole-horizon re-simulation (:mod:`ocp.verdict`). This module knows
nothing of Ipopt or of the verdict: ``ocp.solver`` hands it the functions that solve a
round and judge a Solution.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from models.swimmer import SwimmerModel
from ocp.collocation import Grid
from ocp.solution import Solution
from ocp.verdict import resimulate_steps_nd

BUDGET_SHARE: float = 32.0
"""Interval k is refined when its one-step error exceeds BUDGET_SHARE · tol / N (see the
module docstring; the best of 0.5 … 32 on the benchmark problem)."""
GROWTH_MIN: int = 2
"""A refined interval gets at least this factor more elements."""
GROWTH_MAX: int = 4
"""… and at most this factor, per round."""
MAX_ROUNDS: int = 8
"""Refinement rounds after the first solve, at most."""
MAX_ELEMENT_FACTOR: int = 16
"""The refined grid has at most this many times the first grid's elements."""
SKIP_WHOLE_FACTOR: float = 4.0
"""The whole-horizon check is skipped while Σ e_k exceeds this many tolerances (measured:
Σ e_k bounded the whole-horizon error within a factor 2 in every run)."""
FALLBACK_QUANTILE: float = 0.8
"""When no interval is above its share but the whole horizon still fails, the intervals
above this quantile of e_k are refined."""
ONE_STEP_TOL: float = 1e-10
"""Error bound of the one-step checks (ℓ, rad; the propagator's own estimate): four decades
below the smallest per-interval threshold used (1e-3 ℓ · 32 / N at N ≤ 3000)."""
MU_INIT: float = 1e-6
"""Ipopt's barrier start on a refinement round (warm-started: 2-4 iterations per round
on the benchmark, against 30-60 from rest)."""

SolveRound = Callable[[Grid, "Solution | None"], Solution]
"""(grid, previous round's Solution or None for the first round) → the round's Solution."""


def intervals_of(sol: Solution) -> tuple[Grid, np.ndarray, np.ndarray]:
    """The grid of a collocation Solution and, per control interval, the mesh rows of its
    start and its end."""
    grid = Grid.from_dict(sol.stats["grid"])
    ends = np.cumsum(grid.per_interval)
    return grid, ends - grid.per_interval, ends


def one_step_errors(sol: Solution, model: SwimmerModel) -> np.ndarray:
    """e_k (ℓ) of every control interval of a collocation Solution (module docstring)."""
    sc = sol.params.scales
    grid, starts, ends = intervals_of(sol)
    Z = np.asarray(sol.Z, dtype=float).copy()
    Z[:, :2] /= sc.length_um
    T = sol.horizon_s / sc.time_s
    hk = T / grid.N
    H = np.asarray(sol.stats["H_control_mT"], dtype=float) / sc.field_mT
    Zf = resimulate_steps_nd(model, Z[starts], hk, H, tol=ONE_STEP_TOL)
    dev = Zf - Z[ends]
    p = Z[:, :2]
    # L_k: the largest distance of the plan's point, from the end of interval k on, to its position there
    lever = np.array([np.max(np.linalg.norm(p[e:] - p[e], axis=1)) for e in ends])
    e = np.linalg.norm(dev[:, :2], axis=1) + lever * np.abs(dev[:, 2])
    return np.where(np.isfinite(e), e, np.inf)


def refined_counts(counts: np.ndarray, e: np.ndarray, tol_ell: float, degree: int) -> np.ndarray:
    """The element counts of the next round (see the module docstring)."""
    N = counts.size
    thr = BUDGET_SHARE * tol_ell / N
    mark = e > thr
    if not np.any(mark):
        mark = e > np.quantile(e, FALLBACK_QUANTILE)
    if not np.any(mark):
        mark = e >= np.max(e)
    ratio = np.where(np.isfinite(e), e / thr, GROWTH_MAX ** degree)
    factor = np.clip(np.ceil(np.maximum(ratio, 1.0) ** (1.0 / degree)), GROWTH_MIN, GROWTH_MAX).astype(np.int64)
    out = counts.copy()
    out[mark] = counts[mark] * factor[mark]
    return out


def refine(
    grid: Grid,
    tol_um: float,
    model: SwimmerModel,
    solve_round: SolveRound,
    check: Callable[[Solution], float],
    stop: Callable[[Solution], bool] = lambda sol: False,
    log: Callable[[str], None] | None = None,
) -> Solution:
    """Refine from ``grid`` until the whole-horizon check passes; the last round's Solution
    with ``stats["refine"]`` (tol_um, verified, reason, every round's figures).
    ``check(sol)`` is the whole-horizon figure in μm, passed when at most ``tol_um`` (the
    solver hands in the verdict, :func:`ocp.judge.judge`: its largest re-simulated
    deviation, or more than ``tol_um`` when another of its checks fails); ``stop(sol)``
    ends the loop at once (an interrupted round)."""
    if not (isinstance(tol_um, (int, float)) and not isinstance(tol_um, bool) and math.isfinite(tol_um) and tol_um > 0):
        raise ValueError(f"refine must be a positive tolerance in um, got {tol_um!r}")
    ell = model.params.length_um
    tol_ell = tol_um / ell
    first_elements = grid.n_elements
    rounds: list[dict[str, Any]] = []
    prev: Solution | None = None
    reason = ""
    verified = False
    sol: Solution | None = None
    for r in range(MAX_ROUNDS + 1):
        c0, w0 = time.process_time(), time.perf_counter()
        sol = solve_round(grid, prev)
        rec: dict[str, Any] = {
            "round": r,
            "n_elements": grid.n_elements,
            "max_elements_per_interval": int(np.max(grid.per_interval)),
            "n_variables": sol.stats.get("n_variables"),
            "iterations": sol.stats.get("iterations"),
            "objective": sol.stats.get("objective"),
            "status": sol.status,
            "solve_wall_s": time.perf_counter() - w0,
        }
        if stop(sol) or not sol.success:
            rec["cpu_s"] = time.process_time() - c0
            rounds.append(rec)
            reason = f"round {r} did not solve: {sol.status}"
            break
        e = one_step_errors(sol, model)
        rec["sum_one_step_ell"], rec["max_one_step_ell"] = float(np.sum(e)), float(np.max(e))
        whole = math.nan
        if np.sum(e) <= SKIP_WHOLE_FACTOR * tol_ell:
            whole = check(sol)
        rec["resim_error_um"] = whole
        rec["cpu_s"] = time.process_time() - c0
        rec["wall_s"] = time.perf_counter() - w0
        rounds.append(rec)
        if log is not None:
            log(
                f"refine round {r}: {grid.n_elements} elements, {sol.stats.get('iterations')} it, "
                f"J = {sol.stats.get('objective', math.nan):.8g}, sum e_k = {np.sum(e):.2e} l, "
                f"re-simulated error {whole:.3g} um (tol {tol_um:.3g} um)"
            )
        if whole <= tol_um:
            verified, reason = True, f"re-simulated error {whole:.3g} um <= {tol_um:.3g} um after {r} refinement rounds"
            break
        new = refined_counts(grid.per_interval, e, tol_ell, grid.degree)
        if r == MAX_ROUNDS:
            reason = f"not within {tol_um:.3g} um after {MAX_ROUNDS} refinement rounds"
            break
        if new.sum() > MAX_ELEMENT_FACTOR * first_elements:
            reason = f"the next grid ({int(new.sum())} elements) would exceed {MAX_ELEMENT_FACTOR}x the first ({first_elements})"
            break
        grid = grid.with_counts(new)
        prev = sol
    assert sol is not None
    sol.stats["refine"] = {"tol_um": float(tol_um), "verified": verified, "reason": reason, "rounds": rounds}
    return sol


__all__ = [
    "BUDGET_SHARE",
    "MAX_ROUNDS",
    "intervals_of",
    "one_step_errors",
    "refine",
    "refined_counts",
]
