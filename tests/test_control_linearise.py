"""The linearisation of a plan's lab playback (ocp.control.linearise).

Truth used: CVODES forward sensitivities (CasADi ``integrator`` Jacobians) of the lab playback
flow over a feedback interval, against the exponential midpoint rule, with the rule's own
error estimated by Richardson extrapolation (second order in its sub-step).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ocp.control.linearise import discretise
from ocp.control.plan import feedback_grid


def test_discretisation_against_cvodes_sensitivities(control_circle, control_plan, control_model, control_law):
    """(A_k, B_k) of the exponential midpoint rule against CVODES forward sensitivities of the
    lab playback flow over the same interval (field r_θref(t)(H_k + u), θ_ref from the
    plan, as a linear interpolant on 400 points); the rule is second order in its sub-step,
    so the difference must be within twice the Richardson estimate |Φ_S − Φ_2S|·4/3."""
    circle, plan, model = control_circle, control_plan, control_model
    per_interval = control_law.info["per_interval"]
    sc = circle.params.scales
    g = feedback_grid(plan, per_interval)
    lin8 = discretise(plan, g, model, substeps=8)
    lin16 = discretise(plan, g, model, substeps=16)
    Z = ca.SX.sym("Z", 5)
    u = ca.SX.sym("u", 2)
    s = ca.SX.sym("s")
    for k in (0, 1, 2 * per_interval + 1):
        t0, t1 = g.t_s[k], g.t_s[k + 1]
        ts = np.linspace(t0, t1, 400)
        th = plan.sample(ts)[:, 2]
        cos_i = ca.interpolant(f"c{k}", "linear", [(ts - t0) / (t1 - t0)], np.cos(th))
        sin_i = ca.interpolant(f"s{k}", "linear", [(ts - t0) / (t1 - t0)], np.sin(th))
        H = ca.DM(g.H_mT[k] / sc.field_mT) + u
        c, sn = cos_i(s), sin_i(s)
        Hl = ca.vertcat(c * H[0] - sn * H[1], sn * H[0] + c * H[1])
        h = (t1 - t0) / sc.time_s
        F = ca.integrator("F", "cvodes", {"x": Z, "p": u, "t": s, "ode": h * model.dynamics_lab(Z, Hl)}, 0.0, 1.0,
                          {"abstol": 1e-12, "reltol": 1e-10})
        J = F.factory("J", ["x0", "p"], ["jac:xf:x0", "jac:xf:p"])
        z0 = g.Z[k].copy()
        z0[:2] /= sc.length_um
        A_ref, B_ref = (np.array(v) for v in J(z0, np.zeros(2)))
        est_A = 4.0 / 3.0 * np.max(np.abs(lin8.A[k] - lin16.A[k]))
        est_B = 4.0 / 3.0 * np.max(np.abs(lin8.B[k] - lin16.B[k]))
        assert np.max(np.abs(lin8.A[k] - A_ref)) <= 2.0 * est_A + 1e-7
        assert np.max(np.abs(lin8.B[k] - B_ref)) <= 2.0 * est_B + 1e-7
        assert np.max(np.abs(lin16.A[k] - A_ref)) < np.max(np.abs(lin8.A[k] - A_ref))  # converging
