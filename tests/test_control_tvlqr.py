"""TVLQR along a plan (ocp.control.tvlqr) and the growth of errors along its lab playback.

Truths used, each named where it is used: CVODES (the test plan's states are CVODES's,
``ocp.control.plan.resimulated_plan``) and the closed loop's own ℓ1 gain for the nominal
execution; a dense finite-horizon LQR (the whole control sequence as one least-squares
problem, scipy) and the stationary Riccati solution (``scipy.linalg.solve_discrete_are``) for
the Riccati recursion; the instability of the α0 = 0.1 circle's optimal plan, re-solved here
at a coarser grid, measured by the one growth measure (``ocp.verdict.growth_of_transitions``)
against the verdict's own threshold GROWTH_WARN.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import scipy.linalg as sla

from models.simulate import simulate
from ocp.control.execution import ExecutionSettings, execute
from ocp.control.study import TUBE_FACTOR
from ocp.control.tvlqr import LqrWeights, OpenLoopController, TvlqrController, riccati, tvlqr
from ocp.solver import solve
from ocp.verdict import GROWTH_WARN
from scenarios.execute import scenario


def _state_dev(a: np.ndarray, b: np.ndarray, ell: float) -> float:
    """Largest difference of two state arrays, positions in ℓ, angles in rad."""
    d = np.abs(np.asarray(a) - np.asarray(b))
    d[..., :2] /= ell
    return float(np.max(d))


def test_tvlqr_without_uncertainty_is_the_open_loop_resimulation(control_circle, control_plan, control_law):
    """No mismatch, no noise: TVLQR executes the plan's CVODES trajectory and its feedback
    term stays at the level of the errors fed into the loop: the stepper's (RK4, Richardson
    estimate) and that of the reference heading between grid points (which the coils' lab
    playback uses; measured against a dense CVODES run). The loop turns injected errors into
    deviations by at most its ℓ1 gain G = max_k Σ_j ‖Φ_cl(k, j)‖ (Φ_cl the closed-loop
    transition of the law's own linearisation), so deviation ≤ G·(e_rk4 + e_θ)·2."""
    circle, plan, law = control_circle, control_plan, control_law
    n_ctrl, per_interval = plan.stats["grid"]["N"], law.info["per_interval"]
    ell = circle.params.length_um
    st = ExecutionSettings.ideal()
    ex = execute(law.grid, circle.params, TvlqrController(law), st, 0)
    ex2 = execute(law.grid, circle.params, TvlqrController(law), replace(st, max_step_tau=0.02), 0)
    assert ex.status == "completed"
    e_rk4 = 16.0 / 15.0 * _state_dev(ex2.Z_meas, ex.Z_meas, ell) / 16.0
    t_dense = np.linspace(0.0, circle.T_s, 2001)
    tc = np.linspace(0.0, circle.T_s, n_ctrl + 1)
    k = np.clip(np.searchsorted(tc, t_dense[:-1], side="right") - 1, 0, n_ctrl - 1)
    dense = simulate(circle.params, plan.Z[0], t_dense, law.grid.H_mT[::per_interval][k])
    e_theta = float(np.max(np.abs(plan.sample(t_dense)[:, 2] - dense.Z[:, 2])))
    Acl = law.lin.A + law.lin.B @ law.gains
    Phis: list[np.ndarray] = []  # Φ(k, j) for j ≤ k, updated as k advances
    G = 0.0
    for Ak in Acl:
        Phis = [Ak @ P for P in Phis] + [np.eye(Acl.shape[1])]
        G = max(G, sum(float(np.linalg.norm(P, 2)) for P in Phis))
    tol = 2.0 * G * (e_rk4 + e_theta)
    dev = _state_dev(ex.Z_meas, law.grid.Z[:-1], ell)
    assert dev <= tol, (dev, tol, G, e_rk4, e_theta)
    u = np.array([law.correction_mT(k, ex.Z_meas[k]) for k in range(law.grid.n)])
    gain = max(float(np.linalg.norm(K, 2)) for K in law.gains)  # H₀ per (ℓ, rad)
    u_tol = gain * tol * circle.params.scales.field_mT
    assert np.max(np.abs(u)) <= u_tol
    assert np.max(np.abs(u)) < 1e-6 * np.max(np.abs(law.grid.H_mT))  # at the integrator's level
    assert not np.any(ex.saturated)


def test_riccati_against_dense_lqr_and_dare(control_law):
    """On a frozen linearisation (A, B) = (A_k, B_k) of the plan, repeated n times:
    (1) the recursion's control sequence u_k = K_k x_k equals the minimiser of the whole
    finite-horizon cost written as one dense least-squares problem in (u_0, …, u_{n−1}),
    to the round-off of that dense solve (condition number × machine epsilon);
    (2) for a long horizon K_0 converges to the stationary gain of scipy's DARE solution."""
    law = control_law
    Q, R, Qf = LqrWeights().matrices(law.grid, law.plan.params, 0.5)
    # dense: an interval whose A grows errors ×1.6 per step, so that A^n stays well scaled
    A, B, h = law.lin.A[5], law.lin.B[5], float(law.lin.h[5])
    n, nx = 12, A.shape[0]
    K, _ = riccati(np.repeat(A[None], n, 0), np.repeat(B[None], n, 0), Q, R, Qf, np.full(n, h))
    # dense: x = Φ x0 + Γ u, cost Σ x_kᵀ Q h x_k (k < n) + x_nᵀ Qf x_n + Σ u_kᵀ R h u_k
    Phi = np.vstack([np.linalg.matrix_power(A, i) for i in range(n + 1)])
    Gam = np.zeros(((n + 1) * nx, 2 * n))
    for i in range(1, n + 1):
        for j in range(i):
            Gam[i * nx:(i + 1) * nx, 2 * j:2 * j + 2] = np.linalg.matrix_power(A, i - 1 - j) @ B
    Qbar = sla.block_diag(*([Q * h] * n + [Qf]))
    Rbar = sla.block_diag(*([R * h] * n))
    x0 = np.random.default_rng(3).normal(size=nx)
    normal = Gam.T @ Qbar @ Gam + Rbar
    u_dense = -np.linalg.solve(normal, Gam.T @ Qbar @ Phi @ x0)
    # round-off of a dense solve: relative error ≲ cond · machine epsilon (with a factor 100)
    tol = max(1e-12, 100.0 * np.linalg.cond(normal) * np.finfo(float).eps)
    x, u_rec = x0.copy(), []
    for i in range(n):
        u_rec.append(K[i] @ x)
        x = A @ x + B @ u_rec[-1]
    u_rec = np.concatenate(u_rec)
    assert np.max(np.abs(u_rec - u_dense)) <= tol * np.max(np.abs(u_dense))
    assert tol < 1e-6
    # stationary limit, on a well-controllable interval (the closed loop contracts ×0.96)
    # the recursion converges like ρ^n, ρ the closed loop's spectral radius; n: ρ^n = 1e-10
    A, B, h = law.lin.A[20], law.lin.B[20], float(law.lin.h[20])
    P = sla.solve_discrete_are(A, B, Q * h, R * h)
    K_inf = -np.linalg.solve(R * h + B.T @ P @ B, B.T @ P @ A)
    rho = float(np.max(np.abs(np.linalg.eigvals(A + B @ K_inf))))
    assert rho < 1.0  # the DARE solution is the stabilising one
    n_long = int(math.ceil(math.log(1e-10) / math.log(rho)))
    K_long, P_long = riccati(np.repeat(A[None], n_long, 0), np.repeat(B[None], n_long, 0), Q, R, Qf, np.full(n_long, h))
    assert np.max(np.abs(K_long[0] - K_inf)) <= 1e-6 * np.max(np.abs(K_inf))
    assert np.max(np.abs(P_long[0] - P)) <= 1e-6 * np.max(np.abs(P))


@pytest.fixture(scope="module")
def bent_circle():
    """The α0 = 0.1 circle's optimal plan, at N = 40 (the scenario uses 80)."""
    sc = scenario("circle_alpha0_0.1")
    pb = sc.problem()
    plan = solve(pb, replace(sc.ocp.grid, N=40), init=sc.explicit_solution(pb.model), ipopt=sc.ipopt())
    assert plan.success
    return sc, pb, plan


def test_unstable_plan_open_loop_leaves_the_tube_tvlqr_keeps_it(bent_circle):
    """The α0 = 0.1 circle's plan is unstable in open loop: even with no uncertainty at all
    its own fields, played back by the coils or turned with the true heading, leave the 2ε
    tube; TVLQR (measurements every 0.31 τ) keeps seeded draws with the default initial
    error, measurement noise and Brownian motion inside it. Measured by the one growth
    measure: errors grow beyond the verdict's threshold GROWTH_WARN along the lab playback,
    tenfold within ~4 τ or faster, and stay below it under TVLQR."""
    sc, pb, plan = bent_circle
    eps = pb.eps_um
    law = tvlqr(plan, model=pb.model, eps_um=eps, per_interval=8, diagnose=True)
    assert law.info["growth_open_per_tau"] > 0.5  # errors grow tenfold within ~4 τ or faster
    assert law.info["open_loop_growth"] > GROWTH_WARN
    assert law.info["closed_loop_growth"] < GROWTH_WARN
    for frame in ("lab", "body"):
        ex = execute(law.grid, plan.params, OpenLoopController(law, frame), ExecutionSettings.ideal(), 0)
        assert ex.tracking_error_um(sc.path).max() > TUBE_FACTOR * eps
    st = ExecutionSettings(mismatch_pct=0.0)
    for seed in range(3):
        ex = execute(law.grid, plan.params, TvlqrController(law), st, seed)
        assert ex.status == "completed"
        assert ex.tracking_error_um(sc.path).max() <= TUBE_FACTOR * eps
