"""The multi-level mesh cascade: a large-N solve started from the same problem solved on
coarser grids.

From the requested N the number of control intervals is halved (rounding up), at least
once, down to a coarse grid of at most COARSE_N intervals, which is solved from rest; then it is doubled
back up, each level started from the previous level's Solution, primal (its collocation
polynomials resampled) and dual (its multipliers as densities in time,
:mod:`ocp.warmstart`), with Ipopt's warm-start options (``IpoptOptions.warm``). The last
level, N itself, is the solve the caller asked for.

Why from rest: on the benchmark problem the explicit method aligns at 57.5 τ, and its
guess resampled on 25 intervals leads Ipopt into a basin with J = 1476 that the cascade
then carries up; from rest the 25-interval level solves in 13 iterations. Measured on the
benchmark (README, make bench): the levels above 200 take 15-25 iterations each where a
rest start takes 152 (N = 400) to over 1300 (N = 1600) iterations. The optimum reached is
a local one and can differ from a rest start's by a fraction of a percent either way (the
benchmark has many nearby local optima); AUTO_N is where the cascade pays.

The module knows nothing of Ipopt: ``ocp.solver`` hands it a function that solves one
level from a previous Solution (or from rest).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

from ocp.collocation import Grid
from ocp.solution import Solution

COARSE_N: int = 25
"""The coarsest level has at most this many control intervals (solved from rest)."""
AUTO_N: int = 400
"""``solve(init="auto")`` uses the cascade from this many control intervals on (measured
on the benchmark problem: break-even near 200, 2-3x less time at 400, 5-10x at 800, and
the only start that converges at 1600 within minutes)."""
MU_INIT: float = 1e-4
"""Ipopt's initial barrier parameter on a warm-started level (1e-6 gives the same
iterations and optima on the benchmark)."""

SolveLevel = Callable[[Grid, "Solution | None"], Solution]
"""(grid of the level, previous level's Solution or None for rest) → the level's Solution."""


def levels(N: int, coarse_N: int = COARSE_N) -> list[int]:
    """The cascade's N from the coarsest to N itself: N halved (rounding up) at least once
    and then until at most ``coarse_N``; [1] alone for N = 1."""
    if N < 1 or coarse_N < 1:
        raise ValueError(f"N and coarse_N must be positive, got {N!r} and {coarse_N!r}")
    out = [int(N)]
    while out[-1] > 1 and (len(out) == 1 or out[-1] > coarse_N):
        out.append(math.ceil(out[-1] / 2))
    return out[::-1]


def level_record(sol: Solution, cpu_s: float, wall_s: float) -> dict[str, Any]:
    """What is kept of one level in ``stats["cascade"]``."""
    st = sol.stats
    return {
        "N": int(st.get("grid", {}).get("N", len(sol.t) - 1)),
        "iterations": st.get("iterations"),
        "status": sol.status,
        "objective": st.get("objective"),
        "n_variables": st.get("n_variables"),
        "build_time_s": st.get("build_time_s"),
        "solve_time_s": st.get("wall_time_s"),
        "wall_time_s": wall_s,
        "cpu_time_s": cpu_s,
        "warm": st.get("init"),
    }


def coarse_levels(grid: Grid, solve_level: SolveLevel, interrupted: Callable[[Solution], bool]) -> tuple[Solution | None, list[dict[str, Any]]]:
    """Solve every level below ``grid.N`` (the first from rest, each next from the one
    before); the last of them (None when there is no coarser level, or when the last one
    failed) and every level's record. Stops at an interrupted level (``interrupted(sol)``),
    which is then returned. After a failed level the next one starts from rest again (a
    failed iterate is no start: on the complex scenario at N = 20 the tube cannot be
    followed and the level ends infeasible)."""
    Ns = levels(grid.N)[:-1]
    records: list[dict[str, Any]] = []
    prev: Solution | None = None
    for n in Ns:
        c0, w0 = time.process_time(), time.perf_counter()
        sol = solve_level(grid.uniform(n), prev)
        records.append(level_record(sol, time.process_time() - c0, time.perf_counter() - w0))
        if interrupted(sol):
            return sol, records
        prev = sol if sol.success else None
    return prev, records


__all__ = ["AUTO_N", "COARSE_N", "MU_INIT", "coarse_levels", "level_record", "levels"]
