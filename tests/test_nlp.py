"""The one Ipopt call site (ocp.nlp): the fail-fast rule and the wall budget.

Truths used: the fail-fast rule's contract as documented (a violation that grows a
thousand-fold past the least one seen and above 1, or stalls within 1 % over a window while
infeasible, abandons the start; a violation that falls by 10-50 % per 100 iterations, as the
circle's successful start from rest does, never does), checked on histories built from those
shapes; and on the circle scenario (N = 80), whose explicit start is known to run 1 112
iterations to Infeasible_Problem_Detected (results/circle/summary.json before this rule):
with the rule it is abandoned within 20 iterations and the next start runs; a budget stops
that next start at its deadline with the best iterate kept and labelled.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from ocp.nlp import ABANDONED_STATUS, BUDGET_STATUS, FailFast
from ocp.solver import solve
from scenarios.registry import get

RULE = FailFast()
BUDGET_S: float = 15.0
"""Wall budget of the circle solve in the test (s): the rest start needs ~60-200 s."""
BUDGET_SLACK_S: float = 10.0
"""Time allowed past the budget (s): the iteration that crosses the deadline, building the
transcription and keeping the iterate (a loaded 2-core machine)."""


def _verdict_along(history: list[float]) -> tuple[int, str]:
    """The first iteration at which the rule abandons a run with this history (or -1)."""
    for k in range(1, len(history) + 1):
        why = RULE.verdict(history[:k])
        if why:
            return k, why
    return -1, ""


def test_a_growing_violation_is_abandoned_after_the_grace_iterations() -> None:
    hist = [2e-2] + [90.0] * 30  # the circle's explicit start: 2.2e-2, then ~94 from iteration 10 on
    k, why = _verdict_along(hist)
    assert k == RULE.min_growth_iterations and "grew to 90" in why


def test_a_stalled_violation_is_abandoned_a_steadily_falling_one_is_not() -> None:
    stalled = list(np.geomspace(60.0, 1.572, 400)) + [1.572] * 300
    k, why = _verdict_along(stalled)
    assert RULE.min_iterations <= k <= 400 + RULE.window + 1 and "stalled" in why
    falling = [0.16, 0.4, 0.66] + list(0.66 * 0.85 ** (np.arange(450) / 30))  # -15 % per 30 iterations
    assert _verdict_along(falling) == (-1, "")
    # feasible but slow (optimality, not feasibility, takes the time): never abandoned
    assert _verdict_along([1e-9] * 1000) == (-1, "")


def test_circle_explicit_start_is_abandoned_and_the_budget_stops_the_next() -> None:
    sc = get("circle")
    problem = sc.problem(sc.ocp)
    ex = sc.explicit_solution(problem.model)
    t0 = time.monotonic()
    sol = solve(problem, sc.ocp.grid, init="explicit", ipopt=sc.ipopt(sc.ocp), fallback=True, explicit=ex,
                budget_s=BUDGET_S, verdict=False)
    elapsed = time.monotonic() - t0
    first, second = sol.stats["attempts"][:2]
    assert first["init"] == "explicit" and first["status"] == ABANDONED_STATUS and first["iterations"] <= 20
    assert "grew to" in first["abandoned"]
    assert second["init"] == "rest" and second["status"] == BUDGET_STATUS
    assert len(sol.stats["attempts"]) == 2  # no start after the budget ran out
    assert sol.status == BUDGET_STATUS and not sol.success and elapsed < BUDGET_S + BUDGET_SLACK_S
    assert sol.stats["iterate"] == "last" or sol.stats["iterate"].startswith("least infeasible")
    assert sol.stats["violations"], "the kept iterate's violated constraints are listed"
