"""Feedback around a plan (ocp.feedback) and its execution simulator (ocp.execution).

Truths used, each named where it is used:

* CVODES (``models.simulate``) for the stochastic stepper with the noise off, and for the
  plans built by ``resimulated_plan``; its forward sensitivities (CasADi ``integrator``
  Jacobians) for the discrete linearisation;
* a dense finite-horizon LQR (the whole control sequence as one least-squares problem,
  scipy) and the stationary Riccati solution (``scipy.linalg.solve_discrete_are``) for the
  Riccati recursion;
* the exact covariance of the linearised Langevin equation at rest (Van Loan's matrix
  exponential, from ``models.linearize.jacobians`` and the drag matrix M) for the Brownian
  motion, with a statistical tolerance;
* the instability of the α0 = 0.1 circle's optimal plan, re-solved here at a coarser grid.
"""

from __future__ import annotations

import math
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
import scipy.linalg as sla

from models import SwimmerParams, build_model
from models.linearize import jacobians
from models.simulate import simulate
from ocp.execution import (
    ExecutionSettings,
    diffusion_coefficients,
    draw_streams,
    execute,
    perturbed_params,
    thermal_number,
    true_swimmer,
)
from ocp.feedback import (
    LqrWeights,
    OpenLoopController,
    TvlqrController,
    discretise,
    feedback_grid,
    resimulated_plan,
    riccati,
    tvlqr,
)
from ocp.paths import Circle, TimeShift, path_from_dict
from ocp.solver import solve
from scenarios.execute import TUBE_FACTOR, scenario, wilson_interval

N_CTRL: int = 20
"""Control intervals of the test plan (100 τ circle: 5 τ each)."""
PER_INTERVAL: int = 4
"""Measurements per control interval in the tests."""
CVODES_TOL: float = 1e-9
"""Agreement of two CVODES runs at rtol 1e-10 (ℓ, rad)."""


@pytest.fixture(scope="module")
def circle():
    return scenario("circle")


@pytest.fixture(scope="module")
def model(circle):
    return build_model(circle.params)


@pytest.fixture(scope="module")
def plan(circle, model):
    """A plan whose states are CVODES's: the explicit method's fields on the circle, held
    piecewise constant on 20 intervals, re-simulated (fine graded mesh)."""
    ex = circle.explicit_solution(model)
    tc = np.linspace(0.0, circle.T_s, N_CTRL + 1)
    tm = 0.5 * (tc[1:] + tc[:-1])
    Hc = np.column_stack([np.interp(tm, ex.t, ex.H[:, 0]), np.interp(tm, ex.t, ex.H[:, 1])])
    return resimulated_plan(circle.params, ex.Z[0], tc, Hc, model=model, elements=32, grading=1.15)


@pytest.fixture(scope="module")
def law(plan, model):
    return tvlqr(plan, model=model, eps_um=0.5, per_interval=PER_INTERVAL, diagnose=True)


def _state_dev(a: np.ndarray, b: np.ndarray, ell: float) -> float:
    """Largest difference of two state arrays, positions in ℓ, angles in rad."""
    d = np.abs(np.asarray(a) - np.asarray(b))
    d[..., :2] /= ell
    return float(np.max(d))


# ---- the stepper against CVODES -------------------------------------------------------------
def test_stepping_matches_cvodes_with_noise_off(circle, plan, law):
    """No uncertainty, the field turned with the true heading (the plan's re-simulation
    setting): the RK4 + Euler–Maruyama stepper with the noise off is RK4 on the model's
    Function and must agree with CVODES within its own error, estimated by Richardson
    extrapolation from steps dt and dt/2 (fourth order: e(dt) ≈ 16/15 |Z_dt − Z_dt/2|)."""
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


def test_tvlqr_without_uncertainty_is_the_open_loop_resimulation(circle, plan, law):
    """No mismatch, no noise: TVLQR executes the plan's CVODES trajectory and its feedback
    term stays at the level of the errors fed into the loop: the stepper's (RK4, Richardson
    estimate) and that of the reference heading between grid points (which the coils' lab
    playback uses; measured against a dense CVODES run). The loop turns injected errors into
    deviations by at most its ℓ1 gain G = max_k Σ_j ‖Φ_cl(k, j)‖ (Φ_cl the closed-loop
    transition of the law's own linearisation), so deviation ≤ G·(e_rk4 + e_θ)·2."""
    ell = circle.params.length_um
    st = ExecutionSettings.ideal()
    ex = execute(law.grid, circle.params, TvlqrController(law), st, 0)
    ex2 = execute(law.grid, circle.params, TvlqrController(law), replace(st, max_step_tau=0.02), 0)
    assert ex.status == "completed"
    e_rk4 = 16.0 / 15.0 * _state_dev(ex2.Z_meas, ex.Z_meas, ell) / 16.0
    t_dense = np.linspace(0.0, circle.T_s, 2001)
    tc = np.linspace(0.0, circle.T_s, N_CTRL + 1)
    k = np.clip(np.searchsorted(tc, t_dense[:-1], side="right") - 1, 0, N_CTRL - 1)
    dense = simulate(circle.params, plan.Z[0], t_dense, law.grid.H_mT[::PER_INTERVAL][k])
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


# ---- the linearisation and the Riccati recursion ------------------------------------------------------
def test_discretisation_against_cvodes_sensitivities(circle, plan, model, law):
    """(A_k, B_k) of the exponential midpoint rule against CVODES forward sensitivities of the
    lab playback flow over the same interval (field r_θref(t)(H_k + u), θ_ref from the
    plan, as a linear interpolant on 400 points); the rule is second order in its sub-step,
    so the difference must be within twice the Richardson estimate |Φ_S − Φ_2S|·4/3."""
    sc = circle.params.scales
    g = feedback_grid(plan, PER_INTERVAL)
    lin8 = discretise(plan, g, model, substeps=8)
    lin16 = discretise(plan, g, model, substeps=16)
    Z = ca.SX.sym("Z", 5)
    u = ca.SX.sym("u", 2)
    s = ca.SX.sym("s")
    for k in (0, 1, 2 * PER_INTERVAL + 1):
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


def test_riccati_against_dense_lqr_and_dare(law):
    """On a frozen linearisation (A, B) = (A_k, B_k) of the plan, repeated n times:
    (1) the recursion's control sequence u_k = K_k x_k equals the minimiser of the whole
    finite-horizon cost written as one dense least-squares problem in (u_0, …, u_{n−1}),
    to the round-off of that dense solve (condition number × machine epsilon);
    (2) for a long horizon K_0 converges to the stationary gain of scipy's DARE solution."""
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


# ---- the unstable plan --------------------------------------------------------------------------------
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
    error, measurement noise and Brownian motion inside it."""
    sc, pb, plan = bent_circle
    eps = pb.eps_um
    law = tvlqr(plan, model=pb.model, eps_um=eps, per_interval=8, diagnose=True)
    assert law.info["growth_open_per_tau"] > 0.5  # errors grow tenfold within ~4 τ or faster
    assert law.info["growth_closed_per_tau"] < 0.0
    for frame in ("lab", "body"):
        ex = execute(law.grid, plan.params, OpenLoopController(law, frame), ExecutionSettings.ideal(), 0)
        assert ex.tracking_error_um(sc.path).max() > TUBE_FACTOR * eps
    st = ExecutionSettings(mismatch_pct=0.0)
    for seed in range(3):
        ex = execute(law.grid, plan.params, TvlqrController(law), st, seed)
        assert ex.status == "completed"
        assert ex.tracking_error_um(sc.path).max() <= TUBE_FACTOR * eps


# ---- Brownian motion ------------------------------------------------------------------------------
VAN_LOAN_STEP_TAU: float = 0.05
"""Van Loan's exponential is taken over at most this time (τ): exp(−A t) holds e^{27 t}
for the fastest shape mode, which overflows beyond a few τ; longer times by doubling."""


def _van_loan_covariance(A: np.ndarray, Dm: np.ndarray, t: float) -> np.ndarray:
    """Cov of x(t) for dx = A x dt + dB, ⟨dB dBᵀ⟩ = 2 Dm dt, x(0) = 0: Van Loan's formula
    over t/2^j ≤ VAN_LOAN_STEP_TAU, then P(2s) = P(s) + e^{As} P(s) e^{Aᵀs}."""
    n = A.shape[0]
    j = max(0, math.ceil(math.log2(t / VAN_LOAN_STEP_TAU)))
    s = t / 2**j
    E = sla.expm(np.block([[-A, 2.0 * Dm], [np.zeros((n, n)), A.T]]) * s)
    P = E[n:, n:].T @ E[:n, n:]
    Phi = sla.expm(A * s)
    for _ in range(j):
        P = P + Phi @ P @ Phi.T
        Phi = Phi @ Phi
    return P


def test_brownian_motion_alone_matches_the_diffusion_coefficients():
    """Zero field, nominal swimmer at rest, 300 K. Truth: the linearised Langevin equation
    dZ = A Z dt + √(2Θ) S dW (A from models.linearize.jacobians, the noise covariance Θ·G
    with G = −M⁻¹ at rest) has the exact covariance P(t) of Van Loan's formula; the
    simulated mean squared displacement of the tracked point must match tr P_xy(t) within
    4 standard errors (√(2 tr P²/n) for a Gaussian displacement, n draws) plus the
    stepper's bias (from the same recursion applied to the linear system). The derivation
    of diffusion_coefficients is checked on P(t) itself: slope 2 D_short for t ≪ the shape
    relaxation, 2 D_long (the frozen-shape rigid body) for t ≫ it."""
    params = SwimmerParams.paper()
    model = build_model(params)
    sc = params.scales
    theta = thermal_number(params, 300.0)
    A, _ = jacobians(model)
    G = np.linalg.inv(-np.array(model.M(np.asarray(params.rest_angles_rad))))
    Dm = theta * G
    # the derivation: P(t)/(2t) → D_short as t → 0 and its slope → D_long for large t
    coeffs = diffusion_coefficients(params, 300.0)
    to_nd = sc.time_s / sc.length_um**2
    t_small = 1e-4
    P_small = _van_loan_covariance(A, Dm, t_small)
    assert P_small[1, 1] / (2 * t_small) == pytest.approx(coeffs["short_time"]["D_yy_um2_per_s"] * to_nd, rel=1e-2)
    P1, P2 = _van_loan_covariance(A, Dm, 50.0), _van_loan_covariance(A, Dm, 60.0)
    slope = (P2 - P1) / (2 * 10.0)
    assert slope[0, 0] == pytest.approx(coeffs["long_time"]["D_xx_um2_per_s"] * to_nd, rel=1e-6)
    assert slope[1, 1] == pytest.approx(coeffs["long_time"]["D_yy_um2_per_s"] * to_nd, rel=1e-6)
    assert P2[3:, 3:] == pytest.approx(theta * np.eye(2), rel=1e-6)  # equipartition ⟨δα²⟩ = k_B T/κ
    # the simulation: n draws at once, t_end = 0.5 τ in steps of 0.005 τ
    n_draws, n_steps, dt = 1000, 100, 0.005
    sw = true_swimmer(params, params, n_steps, 300.0, "lab")
    F = sw.interval.map(n_draws)
    rng = np.random.default_rng(11)
    z0 = np.tile(np.concatenate([[0.0, 0.0, 0.0], params.rest_angles_rad])[:, None], (1, n_draws))
    Zt = np.array(F(z0, np.zeros((6, n_steps * n_draws)), rng.standard_normal((5, n_steps * n_draws)), dt))
    Zend = Zt.reshape(5, n_draws, n_steps)[:, :, -1]
    disp = Zend[:2] - z0[:2]
    msd = float(np.mean(np.sum(disp**2, axis=0)))
    t_end = n_steps * dt
    P = _van_loan_covariance(A, Dm, t_end)
    # the stepper applied to the linear system: RK4 on the drift then the noise increment
    Ad = sum(np.linalg.matrix_power(A * dt, j) / math.factorial(j) for j in range(5))
    Pd = np.zeros_like(P)
    for _ in range(n_steps):
        Pd = Ad @ Pd @ Ad.T + 2.0 * dt * Dm
    bias = abs(np.trace(Pd[:2, :2]) - np.trace(P[:2, :2]))
    se = math.sqrt(2.0 * np.trace(Pd[:2, :2] @ Pd[:2, :2]) / n_draws)
    assert abs(msd - np.trace(P[:2, :2])) <= 4.0 * se + bias, (msd, np.trace(P[:2, :2]), se, bias)
    assert bias < 0.05 * np.trace(P[:2, :2])  # the step resolves the shape relaxation


# ---- seeds, parameters, paths ----------------------------------------------------------------------
def test_draws_are_reproducible_and_paired(circle, law):
    """The same seed gives the same execution bit for bit, and the same true swimmer and
    noise whatever the controller; another seed gives another swimmer."""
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


def test_perturbed_parameters_stay_within_the_mismatch(circle):
    """Each of η, ξ, κ_j, M_i within ±X %; ℓ and the rest angles kept."""
    nominal = circle.params
    rng = draw_streams(0)["params"]
    for _ in range(50):
        p = perturbed_params(nominal, rng, 10.0)
        ratios = [p.eta_N_s_per_m2 / nominal.eta_N_s_per_m2, p.xi_N_s_per_m2 / nominal.xi_N_s_per_m2]
        ratios += [a / b for a, b in zip(p.stiffness_N_um, nominal.stiffness_N_um)]
        ratios += [a / b for a, b in zip(p.magnetization_A_um2, nominal.magnetization_A_um2)]
        assert all(0.9 <= r <= 1.1 for r in ratios)
        assert p.length_um == nominal.length_um and p.rest_angles_rad == nominal.rest_angles_rad
    with pytest.raises(ValueError, match="mismatch_pct"):
        ExecutionSettings(mismatch_pct=100.0)


def test_time_shift_path():
    """TimeShift is the path delayed, starting off it and rejoining it at return_s."""
    base = Circle(radius_um=2.0, period_s=1e-3)
    sh = TimeShift(base, 2e-4, (0.3, -0.1), 1e-4)
    assert sh.sample(np.array([0.0]))[0] == pytest.approx(base.sample(np.array([2e-4]))[0] + [0.3, -0.1], abs=1e-12)
    t = np.array([1e-4, 3e-4, 5e-4])
    assert sh.sample(t) == pytest.approx(base.sample(t + 2e-4), abs=1e-12)
    assert path_from_dict(sh.to_dict()) == sh


def test_wilson_interval():
    """The Wilson interval contains the observed fraction and is the known one at 0/100."""
    lo, hi = wilson_interval(0, 100)
    assert lo == pytest.approx(0.0, abs=1e-15) and hi == pytest.approx(3.8415 / (100 + 3.8415), rel=1e-4)  # z²/(n+z²)
    lo, hi = wilson_interval(50, 100)
    assert lo < 0.5 < hi and hi - 0.5 == pytest.approx(0.5 - lo)


def test_execute_command_rejects_bad_input(capsys):
    """Bad input is exit status 2 and one line naming the bad value, before any work."""
    from scenarios.__main__ import main

    assert main(["execute", "no_such_scenario", "--draws", "1"]) == 2
    assert "no_such_scenario" in capsys.readouterr().err
    assert main(["execute", "circle", "--methods", "open_loop,bogus", "--draws", "1"]) == 2
    assert "bogus" in capsys.readouterr().err
    assert main(["execute", "circle", "--mismatch", "120", "--draws", "1"]) == 2
    assert "mismatch_pct" in capsys.readouterr().err


def test_a_draw_is_a_pure_function_of_its_arguments(tmp_path, plan):
    """run_draws reads the plan file and returns the same row twice, and the row's figures
    are those of the execution it describes (recomputed here through execute)."""
    from scenarios.execute import StudySettings, draw_context, run_draws

    plan.save(tmp_path / "plan")
    st = StudySettings(draws=1, methods=("tvlqr",))
    a = run_draws("circle", "tvlqr", [3], st, str(tmp_path / "plan"))[0]
    b = run_draws("circle", "tvlqr", [3], st, str(tmp_path / "plan"))[0]
    for key in ("status", "success", "max_error_um", "final_error_um", "energy_mT2_s"):
        assert a[key] == b[key]
    ctx = draw_context("circle", "tvlqr", st, str(tmp_path / "plan"), None)
    ex = execute(ctx.law.grid, ctx.plan.params, TvlqrController(ctx.law), st.execution, 3)
    err = ex.tracking_error_um(ctx.sc.path)
    assert a["max_error_um"] == float(err.max()) and a["final_error_um"] == float(err[-1])
    assert a["success"] == (ex.status == "completed" and err.max() <= TUBE_FACTOR * 0.5)


def test_keep_reads_back_the_previous_run_and_refuses_another(tmp_path, plan):
    """--keep: the rows and fans of a previous run are read back as written (draws.csv holds
    9 significant digits, hence rel 1e-8), and a run with other settings or another plan is
    refused rather than tabled with it."""
    import json

    from ocp.files import to_json
    from ocp.solution import Solution
    from scenarios.execute import StudySettings, _csv, _fan_csv, _read_rows, kept_methods, run_draws

    plan.save(tmp_path / "plan")
    st = StudySettings(draws=2, methods=("tvlqr",))
    rows = run_draws("circle", "tvlqr", [3, 4], st, str(tmp_path / "plan"))
    (tmp_path / "draws.csv").write_text(_csv(rows), encoding="utf-8")
    (tmp_path / "fan_tvlqr.csv").write_text(_fan_csv(rows), encoding="utf-8")
    (tmp_path / "summary.json").write_text(to_json({"settings": st.to_dict(), "methods": {"tvlqr": {}}}), encoding="utf-8")
    same = Solution.load(tmp_path / "plan")
    kept, old = kept_methods(tmp_path, StudySettings(draws=1, methods=("mpc",), workers=1), same)
    assert kept == ["tvlqr"] and old["settings"] == json.loads(to_json(st.to_dict()))
    assert kept_methods(tmp_path, StudySettings(methods=("tvlqr",)), same)[0] == []  # re-run, nothing kept
    back = _read_rows(tmp_path, ["tvlqr"])["tvlqr"]
    for a, b in zip(rows, back):
        for key in ("seed", "status", "success", "replans"):
            assert a[key] == b[key]
        for key in ("max_error_um", "final_error_um", "energy_mT2_s", "energy_overhead"):
            assert b[key] == pytest.approx(a[key], rel=1e-8)
        assert b["_fan"] == pytest.approx(a["_fan"], rel=1e-8, abs=1e-12)
    with pytest.raises(ValueError, match="other settings"):
        kept_methods(tmp_path, StudySettings(methods=("mpc",), per_interval=2), same)
    other = replace(same, H=same.H * (1.0 + 1e-6))
    with pytest.raises(ValueError, match="plan"):
        kept_methods(tmp_path, StudySettings(methods=("mpc",)), other)
