"""Tests of ocp.linear_steering: minimum-energy steering (cvxpy), nonlinear check (the Kalman
test across α0 is in tests/test_controllability.py).

Units: physical at the public boundary (μm, s, mT, mT²·s); the reference computations
below work in the model's nondimensional units (ℓ, τ, H₀) and convert.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from models.linearize import linearise
from models.params import AlignedRestWarning, SwimmerParams
from models.swimmer import build_model
from ocp import linear_steering as L

HORIZON_TAU: float = 10.0
"""Steering horizon in τ (≈ 0.15 ms): many relaxation times (0.04–0.18 τ) long."""
N_INTERVALS: int = 40
"""Field intervals for the QP tests (h = 0.25 τ)."""
TARGET_UM: tuple[float, float] = (0.1, -0.05)
"""A small target (μm), 1e-2 ℓ: deep in the linear regime."""
DYNAMICS_TOL: float = 1e-8
"""Required residual of the discrete dynamics, relative to |δp| (the required figure)."""
ENERGY_RTOL: float = 1e-6
"""Required agreement of QP energy and Gramian formula (the required figure)."""
EXACT_RTOL: float = 1e-12
"""Agreement of two exact (closed-form) evaluations of the same matrix, a few hundred
ulps: both are round-off only."""


def _paper(alpha0: float) -> SwimmerParams:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AlignedRestWarning)
        return SwimmerParams.paper(alpha0)


@pytest.fixture(scope="module")
def bent(paper_params, paper_model):
    """The Table swimmer with α0 = π/4 (tests/conftest.py), and its linearisation."""
    assert paper_params.rest_angles_rad == (0.0, math.pi / 4)
    return paper_params, paper_model, linearise(paper_model)


@pytest.fixture(scope="module")
def straight():
    p = _paper(0.0)
    model = build_model(p)
    return p, model, linearise(model)


def _closed_form_zoh(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Reference ZOH, independent of scipy.linalg.expm.

    By translation/rotation invariance (paper, Remark 1) the columns of A for x, y, θ are
    zero, so A = [[0, C], [0, Q]] with Q the 2×2 shape block (stable: the springs relax).
    Then e^{At} = [[I, C Q⁻¹(e^{Qt} − I)], [0, e^{Qt}]] and, integrating once more,
    Bd = [[h I, C Q⁻¹(Q⁻¹(e^{Qh} − I) − h I)], [0, Q⁻¹(e^{Qh} − I)]] B, with e^{Qh} from the
    eigendecomposition of Q.
    """
    assert np.all(A[:, :3] == 0.0), "the structure the reference relies on"
    C, Q = A[:3, 3:], A[3:, 3:]
    lam, V = np.linalg.eig(Q)
    eQ = np.real(V @ np.diag(np.exp(lam * h)) @ np.linalg.inv(V))
    Qi = np.linalg.inv(Q)
    I2, I3 = np.eye(2), np.eye(3)
    Ad = np.block([[I3, C @ Qi @ (eQ - I2)], [np.zeros((2, 3)), eQ]])
    S = np.block([[h * I3, C @ Qi @ (Qi @ (eQ - I2) - h * I2)], [np.zeros((2, 3)), Qi @ (eQ - I2)]])
    return Ad, S @ B


# --- the discrete QP ---------------------------------------------------------------------
def test_qp_solution_satisfies_discrete_dynamics(bent):
    p, _, lin = bent
    sc = p.scales
    T_s = HORIZON_TAU * sc.time_s
    res = L.steer_min_energy(lin, TARGET_UM, T_s, N_INTERVALS)
    assert res.status == "optimal", res.message
    h = HORIZON_TAU / N_INTERVALS
    Ad, Bd = _closed_form_zoh(lin.A, lin.B, h)
    Ad_lib, Bd_lib = L.zoh(lin.A, lin.B, h)
    assert np.allclose(Ad_lib, Ad, rtol=0, atol=EXACT_RTOL * np.abs(Ad).max())
    assert np.allclose(Bd_lib, Bd, rtol=0, atol=EXACT_RTOL * np.abs(Bd).max())
    scale = np.linalg.norm(TARGET_UM) / sc.length_um
    x, H = res.x_nd, res.H_nd
    resid = np.abs(x[1:] - x[:-1] @ Ad.T - H @ Bd.T).max() / scale
    assert resid <= DYNAMICS_TOL
    assert np.abs(x[0]).max() / scale <= DYNAMICS_TOL
    assert np.abs(x[-1, :2] * sc.length_um - np.asarray(TARGET_UM)).max() / np.linalg.norm(TARGET_UM) <= DYNAMICS_TOL
    # the physical field is the nondimensional one times H₀
    assert np.allclose(res.H_mT, H * sc.field_mT, rtol=1e-14, atol=0)


def test_qp_energy_equals_gramian_formula(bent):
    p, _, lin = bent
    sc = p.scales
    T_s = HORIZON_TAU * sc.time_s
    res = L.steer_min_energy(lin, TARGET_UM, T_s, N_INTERVALS)
    assert res.success, res.message
    # Reference: the least-norm solution of G u = δp, G = Π₂[Φ_0 … Φ_{N−1}], Φ_k = Ad^{N−1−k} Bd
    # (closed-form Ad, Bd above), costs h·δpᵀ(G Gᵀ)⁻¹δp; this stacks G, unlike the library's
    # Stein recursion, and uses no convex solver.
    h = HORIZON_TAU / N_INTERVALS
    Ad, Bd = _closed_form_zoh(lin.A, lin.B, h)
    blocks, P = [], Bd
    for _ in range(N_INTERVALS):
        blocks.append(P[:2])
        P = Ad @ P
    G = np.hstack(blocks[::-1])
    dp = np.asarray(TARGET_UM) / sc.length_um
    e_ref = h * dp @ np.linalg.solve(G @ G.T, dp) * sc.energy_mT2_s
    assert res.energy_mT2_s == pytest.approx(e_ref, rel=ENERGY_RTOL)
    W = L.gramian(lin, T_s, N_INTERVALS)
    dp_um = np.asarray(TARGET_UM)
    assert dp_um @ np.linalg.solve(W, dp_um) == pytest.approx(e_ref, rel=ENERGY_RTOL)
    assert res.gramian_energy_mT2_s == pytest.approx(e_ref, rel=ENERGY_RTOL)


def test_discrete_energy_decreases_with_refinement_towards_the_continuous_one(bent):
    p, _, lin = bent
    dp = np.asarray(TARGET_UM) / p.scales.length_um
    # Piecewise-constant fields on N intervals are also piecewise constant on 2N, and all of
    # them are L² fields: so E(N) ≥ E(2N) ≥ E_continuous (a minimum over a larger set).
    e = [L.gramian_energy_nd(L.discrete_gramian_nd(lin.A, lin.B, HORIZON_TAU, n), dp) for n in (20, 40, 80, 160)]
    ec = L.gramian_energy_nd(L.continuous_gramian_nd(lin.A, lin.B, HORIZON_TAU), dp)
    assert all(a > b for a, b in zip(e, e[1:]))
    assert e[-1] > ec
    # and the gap closes (second order in h for a smooth optimal field): it at least halves
    gaps = [x - ec for x in e]
    assert all(g1 < 0.5 * g0 for g0, g1 in zip(gaps, gaps[1:]))


def test_soc_bound_respected_and_costs_more(bent):
    p, _, lin = bent
    T_s = HORIZON_TAU * p.scales.time_s
    free = L.steer_min_energy(lin, TARGET_UM, T_s, N_INTERVALS)
    hmin = L.min_peak_field_mT(lin, TARGET_UM, T_s, N_INTERVALS)
    # the least feasible bound is below the free optimum's peak (that field is feasible for it)
    assert hmin < free.max_field_mT
    # any bound between them is feasible by convexity, and active
    hmax = 0.5 * (hmin + free.max_field_mT)
    bounded = L.steer_min_energy(lin, TARGET_UM, T_s, N_INTERVALS, Hmax_mT=hmax)
    assert bounded.status == "optimal", bounded.message
    # the interior-point solution may sit on the bound within its feasibility tolerance
    assert bounded.max_field_mT <= hmax * (1 + 1e-8)
    # the bounded problem's feasible set is a subset of the free one's: it cannot cost less
    assert bounded.energy_mT2_s >= free.energy_mT2_s * (1 - 1e-9)
    assert bounded.energy_mT2_s > free.energy_mT2_s * (1 + 1e-6)  # the bound is active
    assert bounded.dynamics_residual <= DYNAMICS_TOL
    # a bound below the least feasible one is reported, not raised
    tight = L.steer_min_energy(lin, TARGET_UM, T_s, N_INTERVALS, Hmax_mT=0.9 * hmin)
    assert tight.status == "infeasible" and not tight.success
    assert "Hmax_mT" in tight.message and np.all(np.isnan(tight.H_mT))


# --- the straight swimmer ------------------------------------------------------------------
def test_alpha0_zero_axis_target_unreachable(straight):
    p, _, lin = straight
    T_s = HORIZON_TAU * p.scales.time_s
    # Truth: paper, Remark after Theorem 3: for α0 = 0 the x row of A and B is zero, so no
    # field moves S1's end along the axis (+x at rest) in the linearisation.
    assert np.all(lin.A[0] == 0.0) and np.all(lin.B[0] == 0.0)
    with pytest.raises(L.UnreachableTargetError, match=r"swimmer's axis.*alpha0") as info:
        L.steer_min_energy(lin, (0.1, 0.0), T_s, N_INTERVALS)
    assert isinstance(info.value, ValueError)
    assert "Kalman rank is 1" in str(info.value)
    with pytest.raises(L.UnreachableTargetError):
        L.steer_min_energy(lin, (0.01, 0.1), T_s, N_INTERVALS)  # any axial component
    # across the axis the straight swimmer can be steered, at the pseudo-inverse energy
    ok = L.steer_min_energy(lin, (0.0, 0.1), T_s, N_INTERVALS)
    assert ok.status == "optimal", ok.message
    assert ok.energy_mT2_s == pytest.approx(ok.gramian_energy_mT2_s, rel=ENERGY_RTOL)


# --- the nonlinear model -------------------------------------------------------------------
def test_nonlinear_error_grows_like_square_of_target(bent):
    p, model, _ = bent
    sc = p.scales
    # |δp| from 1e-4 ℓ (integration error, ~1e-10 ℓ, still 1e-2 of the miss) to 3e-2 ℓ
    # (miss ≈ 15 % of |δp|: the edge of the nonlinear regime).
    mags = np.logspace(-4, math.log10(3e-2), 5) * sc.length_um
    sweep = L.error_sweep(model, (1.0, 1.0), mags, HORIZON_TAU * sc.time_s, 25)
    # Truth: the end-point map s ↦ p_NL(T; s·H*) is smooth with derivative the linear map,
    # so the miss is O(s²) (the inverse-mapping argument behind Theorem 2): slope 2.
    assert sweep.slope == pytest.approx(2.0, abs=0.2)
    assert np.all(sweep.errors_um < mags)


def test_linear_warm_start_solution(bent):
    p, model, _ = bent
    sc = p.scales
    T_s = HORIZON_TAU * sc.time_s
    sol = L.linear_warm_start(model, TARGET_UM, T_s, 20)
    st = L.steer_min_energy(model, TARGET_UM, T_s, 20)
    assert sol.method == "linear" and sol.control == "piecewise_constant"
    assert sol.t.shape == (21,) and sol.Z.shape == (21, 5) and sol.H.shape == (21, 2)
    assert np.allclose(sol.H[:-1], st.H_mT, rtol=1e-12, atol=0)
    assert sol.energy_mT2_s == pytest.approx(st.energy_mT2_s, rel=1e-12)
    # the recorded miss is the re-simulated end's distance to the target, and the linear field
    # at least brings the end closer to the target than the start was
    miss = np.linalg.norm(sol.Z[-1, :2] - np.asarray(TARGET_UM))
    assert sol.stats["final_error_um"] == pytest.approx(miss, rel=1e-12)
    assert miss < np.linalg.norm(TARGET_UM)
    assert np.all(np.isfinite(sol.D))


def test_point_to_point_optimum_tends_to_the_linear_one(bent):
    from ocp.collocation import Grid
    from ocp.problem import Problem
    from ocp.solver import solve

    p, _, _ = bent
    T_s = HORIZON_TAU * p.scales.time_s
    n = 25
    gaps = []
    mags = (0.03, 0.003)
    for s in mags:
        guess = L.linear_warm_start(p, (s, s), T_s, n)
        sol = solve(Problem(p, None, T_s, mode="point", target_um=(s, s)), Grid(N=n), init=guess)
        assert sol.success, sol.status
        gaps.append(abs(sol.energy_mT2_s / guess.energy_mT2_s - 1.0))
    # Truth: over the same piecewise-constant fields the nonlinear problem is a smooth
    # perturbation of the QP, so its optimal energy is E_QP·(1 + O(|δp|)): the gap shrinks
    # like |δp| (slope 1 over the decade; measured ≈ 1.0 for N = 50). Tolerance ±0.25 leaves
    # room for Ipopt's tolerance on a 1e-6 mT²·s objective and the collocation error.
    slope = math.log10(gaps[0] / gaps[1]) / math.log10(mags[0] / mags[1])
    assert slope == pytest.approx(1.0, abs=0.25)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"target_um": (0.0, 0.0)}, "target_um"),
        ({"target_um": (1.0, math.nan)}, "target_um"),
        ({"T_s": -1.0}, "T_s"),
        ({"N": 0}, "N"),
        ({"Hmax_mT": -2.0}, "Hmax_mT"),
    ],
)
def test_bad_input_names_the_field(bent, kwargs, field):
    p, _, lin = bent
    args = {"target_um": TARGET_UM, "T_s": HORIZON_TAU * p.scales.time_s, "N": 10}
    args.update(kwargs)
    with pytest.raises(ValueError, match=field):
        L.steer_min_energy(lin, **args)
