"""The true swimmer (ocp.control.truth): perturbed parameters, Brownian motion.

Truths used: the exact covariance of the linearised Langevin equation at rest (Van Loan's
matrix exponential, from ``models.linearize.jacobians`` and the drag matrix M) for the
Brownian motion, with a statistical tolerance; the mismatch's definition (each parameter
within ±X %) for the perturbed parameters.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg as sla

from models import SwimmerParams, build_model
from models.linearize import jacobians
from ocp.control.execution import ExecutionSettings, draw_streams
from ocp.control.truth import diffusion_coefficients, perturbed_params, thermal_number, true_swimmer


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


def test_perturbed_parameters_stay_within_the_mismatch(control_circle):
    """Each of η, ξ, κ_j, M_i within ±X %; ℓ and the rest angles kept."""
    nominal = control_circle.params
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


def test_mobility_is_the_rotated_inverse_drag_matrix(control_model):
    """mobility_function's G_lab = S_lab S_labᵀ equals R (−M⁻¹) Rᵀ with R = blockdiag(r_θ, I),
    computed here with numpy from the model's drag matrix M (the truth: the definition), at
    shapes and headings away from the rest state."""
    from models.frames import rotation
    from ocp.control.truth import mobility_function

    fn = mobility_function(control_model)
    rng = np.random.default_rng(5)
    for _ in range(5):
        z = np.concatenate([rng.normal(size=2), rng.uniform(-math.pi, math.pi, 1), rng.uniform(-2.0, 2.0, 2)])
        G_lab, S_lab, _ = (np.array(v) for v in fn(z))
        R = np.eye(5)
        R[:2, :2] = rotation(z[2])
        G_ref = R @ np.linalg.inv(-np.array(control_model.M(z[3:]))) @ R.T
        assert np.max(np.abs(G_lab - G_ref)) <= 1e-12 * np.max(np.abs(G_ref))
        assert np.max(np.abs(S_lab @ S_lab.T - G_ref)) <= 1e-12 * np.max(np.abs(G_ref))
