"""Tests of ocp.gait.solver (and its NLP, ocp.gait.transcription): the optima against truths
computed another way, and a stop request during a solve.

Truths, and where they come from:
* zero field: the least-energy primitive with g = 0 is the zero field (E ≥ 0, with equality
  only there);
* re-simulation: CVODES (rtol 1e-10) against the collocation, with the tolerance taken from the
  collocation's own grid error (the same field collocated on the same mesh at a higher
  degree);
* the optimum against its initial guess: the best sinusoid's steady orbit, projected on the
  gait grid, is a feasible stroke of the same problem, so the optimum is at least as fast;
* stop requests: a solve stopped by a signal raises StopRequested (it is no result).
"""

from __future__ import annotations

import math
import os
import signal
import threading
from dataclasses import replace

import numpy as np
import pytest

from models.params import SwimmerParams
from ocp.gait import VERIFY_RTOL, CycleGuess, Gait, GaitProblem, GaitSolver
from ocp.gait.sinusoid import SinusoidOrbit
from ocp.interrupts import StopRequested, stop_on_signals
from ocp.nlp import IpoptOptions

CVODES_TOL_ELL = 1e-8
"""CVODES error of one cycle (ℓ): rtol 1e-10 on O(1) states over a few thousand steps."""
GRID_SAFETY = 2.0
"""|e_coarse| ≤ |g_coarse − g_fine| + |e_fine| ≤ 2 |g_coarse − g_fine| when the finer
collocation (two more degrees on the same mesh) has at most half the error, which it has
many times over (measured: 1e-3 of it)."""
TURN_RADIUS_UM = 20.0
"""Radius of the turning test gait (tests/conftest.py: dtheta = (straight distance per cycle) / R)."""
SIGNAL_DELAY_S = 0.05
"""When the test's SIGINT arrives after the solve starts (s): inside the NLP build or Ipopt."""


def test_least_energy_gait_for_no_motion_is_the_zero_field(gait_solver: GaitSolver, paper_params: SwimmerParams,
                                                            straight_gait: Gait, gait_hmax_mT: float) -> None:
    # E ≥ 0 with E = 0 only for H = 0, whose only periodic shape is the rest shape; started
    # from a real stroke, so the solver has to remove it
    params = paper_params
    g = gait_solver.solve(GaitProblem(params, gait_hmax_mT, mode="primitive", g=(0.0, 0.0, 0.0), period_s=straight_gait.period_s),
                          straight_gait, verify=False)
    assert g.stats["success"], g.status
    ipopt_tol = IpoptOptions().tol
    # objective E/Hmax² (units H0²τ) within Ipopt's tol of 0 bounds the rms field: |H| ≲ Hmax·sqrt(tol·τ/P)
    h_bound = gait_hmax_mT * math.sqrt(ipopt_tol * params.scales.time_s / straight_gait.period_s)
    assert g.max_field_mT <= h_bound
    # the shape responds to the field with an O(1) gain (units H0): |Δα| ≲ |H|/H0
    assert np.max(np.abs(np.array(g.alpha_start_rad) - params.rest_angles_rad)) <= h_bound / params.scales.field_mT
    assert np.hypot(*g.g[:2]) <= h_bound / params.scales.field_mT * params.length_um
    # not verified (verification not asked for), and its record says so
    assert not g.verified and g.judgement is not None and g.judgement.failed_check == "not run"


@pytest.mark.parametrize("which", ["straight_gait", "turning_gait"])
def test_one_cycle_resimulation_agrees_within_the_grid_error(which: str, request, gait_solver: GaitSolver, paper_model,
                                                             gait_hmax_mT: float) -> None:
    gait: Gait = request.getfixturevalue(which)
    assert gait.stats["success"], gait.status
    ell = gait.params.length_um
    g_col = np.array(gait.stats["g_collocation"], dtype=float)
    g_col[:2] /= ell
    # the collocation's own error for this field: the same mesh at two more degrees
    same, st_same = gait_solver.collocated_motion(gait)
    finer = GaitSolver(paper_model, gait_hmax_mT, replace(gait_solver.grid, degree=gait_solver.grid.degree + 2))
    fine, st_fine = finer.collocated_motion(gait)
    assert st_same == st_fine == "Solve_Succeeded"
    np.testing.assert_allclose(same, g_col, atol=CVODES_TOL_ELL)  # the square system is the optimum's
    grid_err = np.abs(same - fine)
    g_sim = np.array(gait.g, dtype=float)
    g_sim[:2] /= ell
    err = np.abs(g_sim - g_col)
    print(f"{which}: grid error estimate {grid_err}, CVODES - collocation {err}")
    assert np.all(err <= GRID_SAFETY * grid_err + CVODES_TOL_ELL)


def test_turning_gait_turns_as_asked(turning_gait: Gait, straight_gait: Gait) -> None:
    # the collocation imposes dtheta; CVODES reproduces it within the verification tolerance
    turning = turning_gait
    asked = straight_gait.distance_um / TURN_RADIUS_UM
    assert turning.problem["turn_rad"] == pytest.approx(asked, rel=1e-12)
    assert abs(turning.turn_rad - asked) <= VERIFY_RTOL * (turning.distance_um / turning.params.length_um + abs(asked))


def test_optimum_is_not_slower_than_the_projected_sinusoid(straight_gait: Gait, gait_orbit: SinusoidOrbit,
                                                           paper_params: SwimmerParams, gait_hmax_mT: float) -> None:
    straight, orbit, params = straight_gait, gait_orbit, paper_params
    guess = CycleGuess.from_sinusoid(orbit, straight.n_intervals, params)
    sc = params.scales
    proj = Gait(name="projected", params=params, hmax_mT=gait_hmax_mT, period_s=orbit.period_s,
                t_s=np.linspace(0.0, orbit.period_s, straight.n_intervals + 1),
                H_start_mT=np.vstack([guess.H_start, guess.H_start[-1:]]) * sc.field_mT,
                alpha_start_rad=orbit.alpha_start_rad, g=(0.0, 0.0, 0.0), energy_mT2_s=0.0)
    # its steady speed: the lab field repeated (dtheta = 0) until the heading has locked
    _, Z = proj.simulate_cycles(24)
    ends = Z[:: straight.n_intervals]
    v_proj = float(np.linalg.norm(ends[-1, :2] - ends[-2, :2])) / orbit.period_s
    v_prev = float(np.linalg.norm(ends[-2, :2] - ends[-3, :2])) / orbit.period_s
    assert abs(v_proj - v_prev) <= VERIFY_RTOL * v_proj  # steady
    assert max(np.linalg.norm(guess.H_start, axis=1)) * sc.field_mT <= gait_hmax_mT * (1 + 1e-12)  # same bound
    print(f"projected sinusoid {v_proj:.5g} um/s (continuous {orbit.speed_um_per_s:.5g}), optimum {straight.speed_um_per_s:.5g}")
    assert straight.speed_um_per_s >= v_proj * (1 - VERIFY_RTOL)


def test_a_signal_during_a_solve_raises_and_returns_no_gait(paper_model, paper_params: SwimmerParams, straight_gait: Gait,
                                                             gait_hmax_mT: float) -> None:
    # a fresh solver (its NLP not built yet) and a signal shortly after the solve starts: the
    # flag is set, Ipopt is asked to stop, and the solve raises instead of returning a gait
    solver = GaitSolver(paper_model, gait_hmax_mT)
    problem = GaitProblem(paper_params, gait_hmax_mT, mode="speed", direction_rad=straight_gait.direction_rad + 1.0)
    timer = threading.Timer(SIGNAL_DELAY_S, lambda: os.kill(os.getpid(), signal.SIGINT))
    with stop_on_signals() as flag:
        timer.start()
        try:
            with pytest.raises(StopRequested):
                solver.solve(problem, straight_gait)
        finally:
            timer.cancel()
    assert flag.signal_name == "SIGINT"
