"""One execution (ocp.control.execution): the stochastic stepper against CVODES, seeds.

Truths used, each named where it is used: CVODES (``models.simulate``) through the plans of
``ocp.control.plan.resimulated_plan``, whose states are CVODES's, for the stepper with the
noise off (Richardson extrapolation of the stepper's own error); the seeds' contract (the
same seed draws the same swimmer and noise under every controller).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ocp.control.execution import ExecutionSettings, execute
from ocp.control.tvlqr import OpenLoopController, TvlqrController

CVODES_TOL: float = 1e-9
"""Agreement of two CVODES runs at rtol 1e-10 (ℓ, rad)."""


def _state_dev(a: np.ndarray, b: np.ndarray, ell: float) -> float:
    """Largest difference of two state arrays, positions in ℓ, angles in rad."""
    d = np.abs(np.asarray(a) - np.asarray(b))
    d[..., :2] /= ell
    return float(np.max(d))


def test_stepping_matches_cvodes_with_noise_off(control_circle, control_law):
    """No uncertainty, the field turned with the true heading (the plan's re-simulation
    setting): the RK4 + Euler–Maruyama stepper with the noise off is RK4 on the model's
    Function and must agree with CVODES within its own error, estimated by Richardson
    extrapolation from steps dt and dt/2 (fourth order: e(dt) ≈ 16/15 |Z_dt − Z_dt/2|)."""
    circle, law = control_circle, control_law
    ell = circle.params.length_um
    runs = {}
    for dt in (0.02, 0.01):
        st = replace(ExecutionSettings.ideal(), max_step_tau=dt)
        runs[dt] = execute(law.grid, circle.params, OpenLoopController(law, "body"), st, 0)
    for ex in runs.values():
        assert ex.status == "completed"
    e_rk4 = 16.0 / 15.0 * _state_dev(runs[0.02].Z_meas, runs[0.01].Z_meas, ell)
    err = {dt: _state_dev(ex.Z_meas, law.grid.Z[:-1], ell) for dt, ex in runs.items()}
    # the Richardson estimate is of the dt = 0.02 error; dt = 0.01 must be ~16x smaller
    assert err[0.02] <= 2.0 * e_rk4 + CVODES_TOL
    assert err[0.01] <= 2.0 * e_rk4 / 16.0 + CVODES_TOL
    assert err[0.02] / max(err[0.01], 1e-300) > 8.0  # fourth order (16 in the limit)
    assert err[0.01] < 1e-6  # the default step: far below the plan's re-simulation errors (1e-3 ℓ)


def test_draws_are_reproducible_and_paired(control_circle, control_law):
    """The same seed gives the same execution bit for bit, and the same true swimmer and
    noise whatever the controller; another seed gives another swimmer."""
    circle, law = control_circle, control_law
    st = ExecutionSettings()
    short = replace(law, grid=replace(law.grid, t_s=law.grid.t_s[:9], Z=law.grid.Z[:9], H_mT=law.grid.H_mT[:8]))
    a = execute(short.grid, circle.params, TvlqrController(law), st, 7)
    b = execute(short.grid, circle.params, TvlqrController(law), st, 7)
    c = execute(short.grid, circle.params, OpenLoopController(law), st, 7)
    d = execute(short.grid, circle.params, TvlqrController(law), st, 8)
    assert np.array_equal(a.Z, b.Z) and np.array_equal(a.Z_meas, b.Z_meas)
    assert a.params == c.params and np.array_equal(a.Z[0], c.Z[0])
    assert np.array_equal(a.Z_meas[0], c.Z_meas[0])
    assert a.params != d.params
