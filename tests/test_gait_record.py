"""Tests of ocp.gait.record: the Gait record's validation, its verdict, and the rigid-motion
bookkeeping.

Truths, and where they come from:
* invariance (the paper's Remark 1): a gait's field rotated by φ, started from the start state
  rotated by φ, gives the displacement rotated by φ and the same turn and shape; two CVODES
  runs of the same motion written in two frames;
* zero field: the rest shape is the only periodic shape (it is a stable equilibrium, see the
  README) and nothing moves;
* the verdict: ``verified``, ``verdict`` and ``judgement`` of a gait say the same thing (one
  record, ocp.verdict.Verdict of kind "gait").
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from models.params import SwimmerParams
from ocp.gait import Gait
from ocp.verdict import Verdict


def test_gait_rejects_bad_records(straight_gait: Gait) -> None:
    with pytest.raises(ValueError, match="t_s"):
        replace(straight_gait, t_s=straight_gait.t_s[::-1])
    with pytest.raises(ValueError, match="H_start_mT"):
        replace(straight_gait, H_start_mT=straight_gait.H_start_mT[:-1])
    # a record whose verified flag contradicts its verdict record is refused
    with pytest.raises(ValueError, match="judgement"):
        replace(straight_gait, verified=not straight_gait.verified)


def test_verified_verdict_and_judgement_agree(straight_gait: Gait) -> None:
    j = straight_gait.judgement
    assert isinstance(j, Verdict) and j.kind == "gait"
    assert straight_gait.verified and j.verified and straight_gait.verdict == j.reason == "verified"
    assert j.state == "open-loop stable"
    # the per-run figures of the verification are the record's details
    assert j.details["from_start"] == straight_gait.verification["from_start"]
    back = Verdict.from_dict(straight_gait.to_dict()["judgement"])
    assert back.verified and back.state == j.state and back.details["from_rest"]["cycles"] == j.details["from_rest"]["cycles"]


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    phi=st.floats(-math.pi, math.pi),
    x0=st.floats(-50.0, 50.0),
    y0=st.floats(-50.0, 50.0),
)
def test_rotated_gait_does_the_rotated_motion(straight_gait: Gait, gait_rotation_tol_um: float, phi: float, x0: float,
                                              y0: float) -> None:
    # Remark 1: lab field r_φ H_start from (x0, y0, φ, α_start) moves the pose by r_φ(Δx, Δy), φ + Δθ
    straight = straight_gait
    tol = gait_rotation_tol_um
    _, Z = straight.simulate_cycles(1, Z0=straight.start_state(x0, y0, phi), heading_rad=phi)
    x, y, th = straight.compose((x0, y0, phi))
    assert abs(Z[-1, 0] - x) <= tol and abs(Z[-1, 1] - y) <= tol
    assert abs(Z[-1, 2] - th) <= tol / straight.params.length_um
    # and the shape is the unrotated run's
    _, Z0 = straight.simulate_cycles(1)
    assert np.max(np.abs(Z[:, 3:] - Z0[:, 3:])) <= tol / straight.params.length_um


def test_zero_field_keeps_the_rest_shape_and_does_not_move(paper_params: SwimmerParams, gait_hmax_mT: float) -> None:
    params = paper_params
    tau = params.scales.time_s
    t = np.linspace(0.0, 4 * tau, 9)
    zero = Gait(name="zero", params=params, hmax_mT=gait_hmax_mT, period_s=4 * tau, t_s=t, H_start_mT=np.zeros((9, 2)),
                alpha_start_rad=params.rest_angles_rad, g=(0.0, 0.0, 0.0), energy_mT2_s=0.0)
    _, Z = zero.simulate_cycles(3)
    # with H = 0 the rest shape is an equilibrium: CVODES keeps it to its round-off
    assert np.max(np.abs(Z[:, :3])) == 0.0
    assert np.max(np.abs(Z[:, 3:] - np.asarray(params.rest_angles_rad))) == 0.0
    assert zero.compose((1.0, 2.0, 0.3)) == (1.0, 2.0, 0.3)
    assert zero.judgement is None and not zero.verified and zero.verdict.startswith("unverified")
