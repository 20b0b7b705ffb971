"""Primal-dual warm starts (ocp.warmstart).

Truths: on its own grid the density mapping is the identity (each multiplier is divided by
its weight and multiplied back: equal to rounding, 1e-12 relative); started from its own
optimum and multipliers, Ipopt with the warm-start options is at a KKT point already, so it
stops after the barrier update (at most WARM_ITERATIONS iterations, against the cold solve's
many) at the same objective (Ipopt's tol, 1e-8 relative); on a finer grid the mapped
multipliers give a start from which the warm solve needs fewer iterations than the cold
one (which local optimum each start reaches is not compared). Every mode and both orders of the transcription (Ipopt's canonical, fatrop's stage
order) are covered, with a field bound so that the Hmax rows are mapped too.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from ocp import warmstart
from ocp.collocation import Grid, transcribe
from ocp.problem import Problem
from ocp.solver import IpoptOptions, rest_guess, solve

IDENTITY_RTOL = 1e-12
"""Division and multiplication by the same weights (rounding)."""
WARM_ITERATIONS = 2
"""Iterations of a warm start at its own optimum: the barrier problem at μ = 1e-6 is solved
by the start already; Ipopt takes one step to it and, at most, one to confirm."""
OBJECTIVE_RTOL = 1e-8
"""Ipopt's tol (scaled NLP error): two converged solves of one NLP agree to it."""
HMAX_MT = 200.0
"""A field bound (mT) well above the fields of these moves: its rows exist, inactive."""


def _problem(line_problem, paper_params, mode: str) -> Problem:
    ell = paper_params.length_um
    kw = {"eps_um": 0.05 * ell} if mode == "tube" else {}
    prob = line_problem(mode if mode != "point" else "penalty", hmax_mT=HMAX_MT, **kw)
    if mode == "point":
        prob = Problem(prob.model, None, prob.T_s, mode="point", target_um=(0.0, 0.03 * ell), hmax_mT=HMAX_MT)
    return prob


def _raw_solve(tr):
    opts = {**IpoptOptions().nlpsol_options(), **tr.derivatives}
    S = ca.nlpsol("raw", "ipopt", tr.nlp, opts)
    r = S(x0=rest_guess(tr), lbx=tr.lbx, ubx=tr.ubx, lbg=tr.lbg, ubg=tr.ubg)
    return np.asarray(r["lam_g"]).ravel(), np.asarray(r["lam_x"]).ravel()


@pytest.mark.parametrize("mode", ["penalty", "tube", "exact", "point"])
@pytest.mark.parametrize("order", ["canonical", "stage"])
def test_mapping_onto_the_same_grid_is_the_identity(line_problem, paper_params, mode: str, order: str) -> None:
    tr = transcribe(_problem(line_problem, paper_params, mode), Grid(N=6, degree=3), order=order)
    lam_g, lam_x = _raw_solve(tr)
    g2, x2 = warmstart.multipliers_for(tr, warmstart.densities(tr, lam_g, lam_x))
    np.testing.assert_allclose(g2, lam_g, rtol=IDENTITY_RTOL, atol=1e-300)
    np.testing.assert_allclose(x2, lam_x, rtol=IDENTITY_RTOL, atol=1e-300)


@pytest.mark.parametrize("mode", ["penalty", "tube"])
def test_warm_start_at_its_own_optimum_stops_at_once(line_problem, paper_params, mode: str) -> None:
    prob = _problem(line_problem, paper_params, mode)
    grid = Grid(N=8)
    cold = solve(prob, grid, init="rest")
    assert cold.success and cold.multipliers is not None
    warm = solve(prob, grid, init=cold, duals=True)
    assert warm.success
    assert warm.stats["iterations"] <= WARM_ITERATIONS < cold.stats["iterations"]
    assert warm.stats["objective"] == pytest.approx(cold.stats["objective"], rel=OBJECTIVE_RTOL)


def test_duals_carry_over_to_a_finer_grid(line_problem, paper_params) -> None:
    prob = _problem(line_problem, paper_params, "penalty")
    coarse = solve(prob, Grid(N=8), init="rest")
    cold = solve(prob, Grid(N=16), init="rest")
    primal = solve(prob, Grid(N=16), init=coarse)
    dual = solve(prob, Grid(N=16), init=coarse, duals=True)
    assert cold.success and primal.success and dual.success
    # fewer iterations than both other starts; the objectives are not compared: this NLP
    # has nearby local optima (here 4e-6 apart), and which one a start reaches is not a truth
    assert dual.stats["iterations"] < min(cold.stats["iterations"], primal.stats["iterations"])
