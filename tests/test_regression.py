"""Regression on Ipopt objectives, per scenario and mode (tests/regression/NAME.json).

The committed values were written by `make regression-update`; this test recomputes them.
Each value is also backed by an independent truth that does not come from the stored file:
the plan is verified (its re-simulated trajectory stays within the verdict's tolerance); a tube solution never needs more
energy than exact tracking, when exact tracking is feasible (the explicit method completes);
D ≥ δ holds along the solution; a point-to-point solution ends on its target.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ocp.explicit import track
from ocp.solver import IpoptOptions
from scenarios.regression import OBJECTIVE_RTOL, compute, stored
from scenarios.registry import registry

ITERATION_BAND = 0.1
"""Iteration counts may differ by this fraction (at least 3): Ipopt is deterministic on one
build, but MUMPS's pivoting on another CPU can move a line search by an iteration or two; the
objective at OBJECTIVE_RTOL is the real check."""
CONSTRAINT_TOL = 10 * IpoptOptions().constr_viol_tol
"""Slack on constraints checked after the solve (nondimensional): Ipopt's constr_viol_tol, with
a factor 10 for the round trip of the saved states through physical units."""

SCENARIOS = registry()


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_objective_matches_committed_value(name: str) -> None:
    ref = stored(name)
    assert ref is not None, f"tests/regression/{name}.json missing: run `make regression-update`"
    sc = SCENARIOS[name]
    new, sols = compute(sc)
    assert set(new["modes"]) == set(ref["modes"])
    for mode, rec in new["modes"].items():
        was = ref["modes"][mode]
        assert rec["status"] == was["status"]
        assert rec["objective"] == pytest.approx(was["objective"], rel=OBJECTIVE_RTOL)
        band = max(3, math.ceil(ITERATION_BAND * was["iterations"]))
        assert abs(rec["iterations"] - was["iterations"]) <= band
        sol = sols[mode]
        # independent truths: the fields, re-simulated with CVODES, keep the swimmer within
        # the verdict's default tolerance (1e-3 ℓ) of the plan (and of the tube or target)
        assert sol.verified, sol.verdict
        assert sol.stats["resim_error_ell"] <= sol.stats["resim_tol_um"] / sc.params.length_um
        problem = sc.problem(sc.regression or sc.ocp)
        assert sol.min_D >= problem.delta - CONSTRAINT_TOL
        if mode == "tube":
            ex = track(sc.params, sc.path, sc.T_s, theta0_rad=sc.theta0_rad, options=sc.explicit)
            if ex.status == "completed":
                # Exact tracking lies inside every tube; the explicit field is continuous, not
                # piecewise constant, so this holds up to the pwc discretisation of exact
                # tracking, far below the margins seen here (orders of magnitude).
                assert sol.energy_mT2_s <= ex.energy_mT2_s * (1 + 1e-6)
            eps_ell = problem.eps_um / sc.params.length_um
            err = sol.tracking_error_um / sc.params.length_um
            assert np.max(err) <= eps_ell + CONSTRAINT_TOL
        if mode == "point":
            end = sol.Z[-1, :2]
            assert np.linalg.norm(end - np.asarray(problem.target_um)) / sc.params.length_um <= CONSTRAINT_TOL
