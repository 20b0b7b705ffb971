"""Mesh refinement driven by re-simulation (ocp.refine, solve(..., refine=tol_um)).

Truths:
* the one-step error of a plan whose states are the model's own trajectory under its
  fields is the integration error only (CVODES at ONE_STEP_RTOL against a reference at
  rtol 1e-12: below ONE_STEP_TRUTH_ELL), while a collocation plan's is its discretisation
  error (orders of magnitude larger on a one-element grid);
* the refined plan re-simulates within its tolerance on two scenarios, checked by a second
  re-simulation at a tighter integrator tolerance than the verdict's (the two differ by
  the CVODES error, RESIM_AGREE_ELL at most), and its grid is saved with it;
* a grid that already passes is left as it is (no refinement round);
* the counts grow only where the error is above its share, by GROWTH_MIN…GROWTH_MAX.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from models.simulate import simulate
from ocp import refine
from ocp.collocation import Grid
from ocp.solution import Solution
from ocp.solver import solve
from ocp.judge import comparison_times
from scenarios.registry import registry

ONE_STEP_TRUTH_ELL = 1e-6
"""One-step error of an exact trajectory (ℓ): CVODES at rtol 1e-8 over one interval leaves
~1e-8 relative on O(1) states; 1e-6 leaves room for the lever L_k ≤ a few ℓ on θ."""
RESIM_AGREE_ELL = 1e-6
"""Two CVODES re-simulations of one plan (rtol 1e-10 and 1e-12) over ≤ 100 τ (ℓ): their
global errors are ~1e-8 ℓ; 1e-6 ℓ is 0.1 % of the 1e-3 ℓ tolerance."""


def test_refined_counts_grow_only_where_the_error_is_above_its_share() -> None:
    counts = np.array([1, 2, 1, 3])
    tol = 1e-3
    thr = refine.BUDGET_SHARE * tol / counts.size
    e = np.array([0.5 * thr, 2.0 * thr, 1e6 * thr, 0.0])
    new = refine.refined_counts(counts, e, tol, degree=4)
    assert new[0] == 1 and new[3] == 3  # below the share: unchanged
    assert new[1] == refine.GROWTH_MIN * 2  # just above: the least growth
    assert new[2] == refine.GROWTH_MAX * 1  # far above: the most growth per round
    # none above the share: the largest errors are refined anyway (the whole horizon failed)
    few = refine.refined_counts(counts, np.array([0.1, 0.2, 0.3, 0.4]) * thr, tol, degree=4)
    assert few[3] > counts[3] and np.all(few[:3] == counts[:3])


def test_one_step_error_of_an_exact_trajectory_is_the_integration_error(line_problem, paper_model) -> None:
    prob = line_problem("penalty")
    sol = solve(prob, Grid(N=8, degree=2, elements=1), init="rest", verdict=False)
    assert sol.success
    e_plan = refine.one_step_errors(sol, paper_model)
    exact = simulate(paper_model, sol.Z[0], sol.t, sol.H, frame="body", kind="pwc", rtol=1e-12, atol=1e-14)
    assert exact.success
    twin = Solution(method="ocp", params=sol.params, t=sol.t, Z=exact.Z, H=sol.H, D=sol.D, status=sol.status,
                    success=True, path=sol.path, T_s=sol.T_s, stats=sol.stats)
    e_exact = refine.one_step_errors(twin, paper_model)
    assert np.max(e_exact) <= ONE_STEP_TRUTH_ELL
    assert np.max(e_plan) > 10 * ONE_STEP_TRUTH_ELL  # the coarse plan's own error, for contrast


@pytest.mark.parametrize("name", ["circle", "complex"])
def test_refined_plan_resimulates_within_its_tolerance(name: str, tmp_path) -> None:
    # from one element per interval (which fails the verdict on these two tubes), on the
    # scenarios' regression N with their own start
    sc = registry()[name]
    settings = sc.regression or sc.ocp
    prob = sc.problem(settings)
    ell = prob.params.length_um
    tol_um = 1e-3 * ell
    start = Grid(N=settings.grid.N, degree=settings.grid.degree, elements=1)
    sol = solve(prob, start, init=settings.start(), refine=tol_um)
    info = sol.stats["refine"]
    assert sol.success and info["verified"], info
    assert len(info["rounds"]) >= 2  # the start did not pass: refinement did the work
    assert sol.verified and sol.stats["resim_error_um"] <= tol_um
    # a second re-simulation, tighter than the verdict's, at the verdict's comparison times
    u = comparison_times(sol)
    k = np.clip(np.searchsorted(sol.t, u, side="right") - 1, 0, len(sol.t) - 2)
    res = simulate(prob.model, sol.Z[0], u, sol.H[k], frame="body", kind="pwc", rtol=1e-12, atol=1e-14)
    dev = np.max(np.linalg.norm(res.Z[:, :2] - sol.sample(u)[:, :2], axis=1))
    assert dev <= tol_um + RESIM_AGREE_ELL * ell
    # the grid that results is the Solution's, only ever finer than the start
    grid = Grid.from_dict(sol.stats["grid"])
    assert grid.counts is not None and np.all(grid.per_interval >= start.per_interval)
    assert grid.n_elements == len(sol.t) - 1
    sol.save(tmp_path / "ocp")
    assert Grid.from_dict(Solution.load(tmp_path / "ocp").stats["grid"]) == grid


def test_a_grid_that_passes_is_not_refined(line_problem, paper_params) -> None:
    prob = line_problem("tube", eps_um=0.05 * paper_params.length_um)
    grid = Grid(N=10)
    sol = solve(prob, grid, init="rest", refine=1e-3 * paper_params.length_um)
    rounds = sol.stats["refine"]["rounds"]
    assert sol.verified and len(rounds) == 1 and sol.stats["grid"]["n_elements"] == grid.n_elements
    assert math.isfinite(rounds[0]["resim_error_um"])
