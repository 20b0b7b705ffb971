"""Tests of ocp.gait.verify: the 20-cycle verification and its verdict record.

Truths, and where they come from:
* the README's 1 % per-cycle criterion over 20 cycles from the start state and from rest,
  on the two test gaits (tests/conftest.py);
* a claim that is wrong by 5 % (the same field, g claimed 5 % longer) is not verified, and
  its record names the failed check;
* cutting a re-simulation into calls of VERIFY_BATCH_CYCLES cycles is the same integration:
  one CVODES call over all the cycles agrees to CVODES's own error.
"""

from __future__ import annotations

import numpy as np
import pytest

from models.swimmer import SwimmerModel
from ocp.gait import VERIFY_RTOL, CycleGuess, Gait, GaitProblem, gait_judgement, verify_gait
from ocp.gait.verify import VERIFY_BATCH_CYCLES, cycle_fields, resimulate_cycles
from ocp.verdict import RESIM_TOL, resimulate_fields_nd

BATCH_TOL = 2 * RESIM_TOL
"""Batches of VERIFY_BATCH_CYCLES cycles against one integration of the same field: each run is
within the propagator's tolerance RESIM_TOL of the true trajectory (its error estimate, checked
against CVODES in tests/test_propagate.py, is kept below it), so they agree within twice that."""


@pytest.mark.parametrize("which", ["straight_gait", "turning_gait"])
def test_twenty_cycles_from_start_and_from_rest_agree(which: str, request) -> None:
    gait: Gait = request.getfixturevalue(which)
    v = gait.verification
    assert gait.verified, v.get("reason")
    start, rest = v["from_start"], v["from_rest"]
    assert start["cycles"] >= 20 and start["transient_cycles"] == 0
    assert max(start["cycle_error"]) <= VERIFY_RTOL and max(start["shape_error"]) <= VERIFY_RTOL
    assert rest["cycles"] >= 20 and rest["cycles"] - rest["transient_cycles"] >= 5
    assert max(rest["cycle_error"][rest["transient_cycles"]:]) <= VERIFY_RTOL
    assert min(start["min_D"], rest["min_D"]) >= GaitProblem(gait.params, gait.hmax_mT).delta
    print(f"{which}: transient from rest {rest['transient_cycles']} cycles ({rest['transient_tau']:.3g} tau), "
          f"largest error after it {rest['max_error_after_transient']:.2e}, from start {start['max_error_after_transient']:.2e}")


def test_verify_gait_rejects_a_wrong_prediction(paper_model: SwimmerModel, straight_gait: Gait) -> None:
    # the same field with g claimed 5 % longer: re-simulation disagrees, so not verified
    guess = CycleGuess.from_gait(straight_gait)
    g = np.array(straight_gait.g) * 1.05
    g[:2] /= straight_gait.params.length_um
    v = verify_gait(paper_model, guess.H_start, guess.period, guess.alpha_start, g, 0.05, cycles=5, max_cycles=5)
    assert not v["verified"] and "from_start" in v["reason"]
    record = gait_judgement(v, solved=True, status="Solve_Succeeded", hint="", distance_ell=float(np.hypot(*g[:2])),
                            turn_rad=float(g[2]), length_um=straight_gait.params.length_um)
    assert not record.verified and record.kind == "gait" and record.state == "rejected"
    assert record.failed_check == "from_start" and record.reason.startswith("unverified: from_start")
    # the worst per-cycle error, as a length, is above the tolerance it failed
    assert record.max_deviation_um > record.tol_um


def test_a_failed_solve_is_a_solver_verdict() -> None:
    record = gait_judgement(None, solved=False, status="Maximum_Iterations_Exceeded", hint="raise max_iter", distance_ell=0.1,
                            turn_rad=0.0, length_um=10.0)
    assert not record.verified and record.reason == "solver failed: Maximum_Iterations_Exceeded"
    assert record.failed_check == "solver" and record.state == "rejected" and record.hint == "raise max_iter"


def test_batched_resimulation_is_one_integration(paper_model: SwimmerModel, straight_gait: Gait) -> None:
    guess = CycleGuess.from_gait(straight_gait)
    n = guess.H_start.shape[0]
    cycles = 2 * VERIFY_BATCH_CYCLES + 1
    t_cycle = np.linspace(0.0, guess.period, n + 1)
    turn = float(straight_gait.turn_rad)
    z0 = np.concatenate([[0.0, 0.0, 0.0], guess.alpha_start])
    Z, ok, _ = resimulate_cycles(paper_model, t_cycle, guess.H_start, turn, z0, cycles)
    t = np.concatenate([[0.0]] + [k * guess.period + t_cycle[1:] for k in range(cycles)])
    whole = resimulate_fields_nd(paper_model, z0, t, cycle_fields(guess.H_start, turn, cycles), frame="lab", kind="pwc")
    assert ok and whole.success and Z.shape == whole.Z.shape == (cycles * n + 1, paper_model.nx)
    np.testing.assert_allclose(Z, whole.Z, rtol=0.0, atol=BATCH_TOL)
