"""The multi-level cascade (ocp.cascade, solve(init="cascade")).

Truths: the levels halve down to at most COARSE_N and double back up (arithmetic); on the
benchmark problem at N = 100 the cascade and a single rest start reach the same local
optimum (the benchmark's same-optimum criterion, 1e-6 relative: both stop at Ipopt's tol 1e-8, and the
fields agree too, so it is one optimum and not two close ones); every level is recorded,
and the last record is the solve itself.
"""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.problem import BENCHMARK
from ocp import cascade
from ocp.solver import solve

SAME_OPTIMUM_RTOL = 1e-6
"""Objective agreement of two solves that reach the same local optimum (the benchmark's same-optimum criterion)."""
FIELD_AGREE_MT = 1e-2
"""The same optimum's fields from two starts (mT): Ipopt's tol 1e-8 on the scaled NLP leaves
differences of ~1e-7 H₀ = 5e-5 mT; 1e-2 mT is far below the fields (~10-100 mT) and far
below the differences between the benchmark's nearby local optima (≥ 1 mT)."""


@pytest.mark.parametrize("N", [1, 2, 20, 25, 26, 100, 400, 1600])
def test_levels_halve_down_and_double_up(N: int) -> None:
    lv = cascade.levels(N)
    assert lv[-1] == N
    if N == 1:
        assert lv == [1]
        return
    if N <= cascade.COARSE_N:  # at least one coarser level
        assert lv == [-(-N // 2), N]
    else:  # the coarsest is the first at or below COARSE_N
        assert lv[0] <= cascade.COARSE_N < lv[1]
    for a, b in zip(lv, lv[1:]):
        assert a == -(-b // 2)  # each level is the next one halved, rounded up


def test_cascade_and_rest_reach_the_same_optimum_on_the_benchmark() -> None:
    prob = BENCHMARK.problem()
    grid = BENCHMARK.grid(100)
    rest = solve(prob, grid, init="rest", verdict=False)
    casc = solve(prob, grid, init="cascade", verdict=False)
    assert rest.success and casc.success, (rest.status, casc.status)
    assert casc.stats["objective"] == pytest.approx(rest.stats["objective"], rel=SAME_OPTIMUM_RTOL)
    H_rest, H_casc = np.asarray(rest.stats["H_control_mT"]), np.asarray(casc.stats["H_control_mT"])
    assert np.max(np.abs(H_rest - H_casc)) <= FIELD_AGREE_MT
    levels = casc.stats["cascade"]
    assert [lv["N"] for lv in levels] == cascade.levels(100)
    assert levels[-1]["iterations"] == casc.stats["iterations"]
    assert casc.stats["init_iterations"] == sum(lv["iterations"] for lv in levels[:-1])
    assert all(lv["status"] == "Solve_Succeeded" for lv in levels)


def test_auto_start_is_the_cascade_from_its_threshold_on(line_problem) -> None:
    # init="auto" below AUTO_N is a rest start (the same iterations as asking for it)
    prob = line_problem("penalty")
    from ocp.collocation import Grid

    g = Grid(N=6)
    auto, rest = solve(prob, g, verdict=False), solve(prob, g, init="rest", verdict=False)
    assert auto.stats["init"] == "rest" and auto.stats["iterations"] == rest.stats["iterations"]
    with pytest.raises(ValueError, match="uniform grid"):
        solve(prob, g.with_counts((1, 2, 1, 1, 1, 1)), init="cascade")


def test_scenario_auto_start_is_the_cascade_from_its_threshold_on() -> None:
    # a scenario's "auto" start: the explicit method below AUTO_N (a scenario has a path),
    # the cascade from AUTO_N on (uniform grids only); a named start is kept as it is
    from ocp.collocation import Grid
    from scenarios.registry import OcpSettings

    assert OcpSettings(grid=Grid(N=cascade.AUTO_N - 1)).start() == "explicit"
    assert OcpSettings(grid=Grid(N=cascade.AUTO_N)).start() == "cascade"
    assert OcpSettings(grid=Grid(N=cascade.AUTO_N).with_counts((1,) * cascade.AUTO_N)).start() == "explicit"
    assert OcpSettings(grid=Grid(N=cascade.AUTO_N), init="rest").start() == "rest"
