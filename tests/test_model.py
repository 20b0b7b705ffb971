"""The swimmer model against every statement the paper makes about it (Section II).

Reference truths and where they come from:
* det M < 0 and M maps velocities to drag: the paper, text after Remark 2; a drag
  matrix is symmetric negative definite because RFT drag dissipates energy.
* D vanishes on (−π, π)² only at (0, 0): the paper, Section III and Fig. 3.
* The closed-form 2×2 minor of the Kalman matrix: the paper, equation (determinant_sub).
* Zero patterns of A and B at α0 = 0: the paper, Remark 3.
* Invariance under rotation and translation: the paper, Remark 1.
* RFT forces and torques: recomputed by Gauss–Legendre quadrature in the lab frame
  (numpy), a second code path independent of the closed-form CasADi integrals.
"""

from __future__ import annotations

import math
import warnings

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

from models import AlignedRestWarning, Swimmer, SwimmerParams, build_model, linearise, simulate_nd
from models.linearize import jacobians, kalman_minor_SI, paper_kalman_minor_SI
from models.simulate import elastic_energy_nd, ode_function
from models.swimmer import SwimmerModel

GRID_POINTS = 241
"""Points per axis of the dense grid of (−π, π)² (endpoints excluded)."""
ROUNDOFF = 1e-12
"""Agreement of two evaluations of the same double-precision expression (nondimensional O(1) values)."""


def _grid(n: int = GRID_POINTS) -> tuple[np.ndarray, np.ndarray]:
    a = np.linspace(-math.pi, math.pi, n)[1:-1]
    A1, A2 = np.meshgrid(a, a, indexing="ij")
    return A1, A2


def _on_grid(fun: ca.Function, A1: np.ndarray, A2: np.ndarray) -> np.ndarray:
    out = fun.map(A1.size)(np.vstack([A1.ravel(), A2.ravel()]))
    return np.array(out)


def _random_params(rng: np.random.Generator, alpha0: float | None = None) -> SwimmerParams:
    return SwimmerParams(
        length_um=float(rng.uniform(1, 50)),
        eta_N_s_per_m2=float(rng.uniform(1e-3, 5e-2)),
        xi_N_s_per_m2=float(rng.uniform(1e-3, 5e-2)),
        magnetization_A_um2=tuple(float(v) for v in rng.uniform(0.5, 5, 3)),
        stiffness_N_um=(float(rng.uniform(1e-7, 1e-6)),) * 2,
        rest_angles_rad=(0.0, float(rng.uniform(-3, 3)) if alpha0 is None else alpha0),
    )


# --- 1. det M < 0 ----------------------------------------------------------------------


def test_det_M_negative_on_dense_grid_table(paper_model: SwimmerModel) -> None:
    A1, A2 = _grid()
    Ms = _on_grid(paper_model.M, A1, A2).reshape(5, A1.size, 5).transpose(1, 0, 2)
    dets = np.linalg.det(Ms)
    assert np.all(dets < 0), f"det M >= 0 at {np.argwhere(dets >= 0)[:3]}"


@settings(max_examples=25, deadline=None)
@given(
    ratio=st.floats(0.05, 20.0),
    a1=st.floats(-3.14, 3.14),
    a2=st.floats(-3.14, 3.14),
)
def test_det_M_negative_random_parameters(ratio: float, a1: float, a2: float) -> None:
    # M depends on the parameters only through ξ/η once lengths are in ℓ and drag in η.
    p = SwimmerParams(xi_N_s_per_m2=ratio * SwimmerParams().eta_N_s_per_m2)
    M = np.array(build_model(p).M([a1, a2]))
    assert np.linalg.det(M) < 0
    # Symmetric negative definite: the dissipation argument behind the sign.
    assert np.max(np.abs(M - M.T)) <= ROUNDOFF
    assert np.max(np.linalg.eigvalsh(M)) < 0


@pytest.mark.parametrize("n_links", [2, 3, 4])
def test_M_negative_definite_any_number_of_links(n_links: int) -> None:
    rng = np.random.default_rng(n_links)
    p = SwimmerParams(
        magnetization_A_um2=tuple(rng.uniform(0.5, 3, n_links)),
        stiffness_N_um=(8.3e-7,) * (n_links - 1),
        rest_angles_rad=tuple(rng.uniform(-1, 1, n_links - 1)),
    )
    model = build_model(p)
    for _ in range(20):
        M = np.array(model.M(rng.uniform(-3, 3, n_links - 1)))
        assert M.shape == (n_links + 2, n_links + 2)
        assert np.max(np.abs(M - M.T)) <= ROUNDOFF
        assert np.max(np.linalg.eigvalsh(M)) < 0
    # (−1)^n det: odd state dimension (3 links, 5 states) gives det < 0.
    if n_links == 3:
        assert np.linalg.det(np.array(model.M([0.3, 0.2]))) < 0


# --- 2. D vanishes only at the origin ------------------------------------------------


D_ZERO_TOL = 1e-8
"""D below this counts as zero (units D₀; D at rest is ≈ 3.6)."""
ORIGIN_RADIUS = 1e-3
"""A minimiser within this distance (rad) of (0, 0) is the origin."""


def test_D_zero_only_at_origin(paper_model: SwimmerModel) -> None:
    A1, A2 = _grid()
    D = _on_grid(paper_model.D, A1, A2).reshape(A1.shape)
    assert float(paper_model.D([0.0, 0.0])) == pytest.approx(0.0, abs=1e-15)
    # Positive everywhere on the grid away from the origin (one sign: see ocp's D ≥ δ).
    away = np.hypot(A1, A2) > 1e-9
    assert np.all(D[away] > 0)
    # Local minimisation from every grid local minimum and a coarse set of starts.
    D_fun = lambda a: float(paper_model.D(a))  # noqa: E731
    margin = 1e-2
    bounds = [(-math.pi + margin, math.pi - margin)] * 2
    starts = [(x, y) for x in np.linspace(-3, 3, 7) for y in np.linspace(-3, 3, 7)]
    for x0 in starts:
        res = minimize(D_fun, x0, bounds=bounds, method="L-BFGS-B", options={"ftol": 1e-15, "gtol": 1e-12})
        if res.fun < D_ZERO_TOL:
            assert np.hypot(*res.x) < ORIGIN_RADIUS, f"D≈0 away from the origin at {res.x}"


def test_D_small_only_near_folded_collinear_shapes(paper_model: SwimmerModel) -> None:
    """Where else D gets small: at the boundary of the square, where the segments fold
    back onto each other and the swimmer is collinear again (α_i = ±π)."""
    A1, A2 = _grid()
    D = _on_grid(paper_model.D, A1, A2).reshape(A1.shape)
    small = (D < 0.05) & (np.hypot(A1, A2) > 0.5)
    dist_to_fold = np.minimum(math.pi - np.abs(A1), math.pi - np.abs(A2))
    assert np.all(dist_to_fold[small] < 0.15)
    # and near the origin D is a positive definite quadratic form: an isolated zero
    a = ca.SX.sym("a", 2)
    hess = ca.Function("D_hessian", [a], [ca.hessian(paper_model.D(a), a)[0]])
    assert np.min(np.linalg.eigvalsh(np.array(hess([0.0, 0.0])))) > 0


# --- 3. The closed-form determinant of the proof of Theorem 3 --------------------------


MINOR_RTOL = 1e-9
"""Two double-precision evaluations of the same rational function of the parameters."""


def test_closed_form_minor_matches_paper_up_to_the_elastic_sign() -> None:
    rng = np.random.default_rng(20261213)
    for _ in range(12):
        p = _random_params(rng)
        ratio = kalman_minor_SI(p) / paper_kalman_minor_SI(p)
        # L in the paper is the segment length ℓ. The sign is −1: the physical model's
        # F0 (restoring springs) is −F0 of the paper's literal Y, so A = ∂F0/∂Z flips
        # sign while B does not, and the minor det(B e1, A B e1) changes sign. The
        # paper's claim "numerator of the sign opposite to α0" thus becomes "the sign
        # of α0" here (for |α0| up to a critical angle, see the next test).
        assert ratio == pytest.approx(-1.0, rel=MINOR_RTOL)


def test_minor_vanishes_at_a_critical_angle_but_rank_stays_two() -> None:
    """The paper's sign argument covers Ξ and the denominator, not the bracket
    −9ηξ(19η+54ξ)cos α0 − 2Ξ(η+2ξ), which is positive near |α0| = π. For the Table
    (ξ = η/2) it reads −10c² − 207c − 44 (c = cos α0), zero at c ≈ −0.2146,
    |α0| ≈ 1.787 rad: there the chosen minor vanishes, yet Π₂K keeps rank 2 through
    its other columns, so Theorem 3 still holds."""
    from scipy.optimize import brentq

    def minor(a0: float) -> float:
        return kalman_minor_SI(SwimmerParams.paper(a0))

    for a0 in (0.2, 0.8, 1.5):
        assert np.sign(minor(a0)) == 1.0 and np.sign(minor(-a0)) == -1.0
    assert np.sign(minor(3.0)) == -1.0  # past the critical angle the sign flips
    a_c = brentq(minor, 1.5, 3.0, xtol=1e-14)
    c = (-207 + math.sqrt(207**2 - 4 * 10 * 44)) / (2 * 10)  # root of the hand-reduced bracket
    assert a_c == pytest.approx(math.acos(c), abs=1e-10)
    assert linearise(build_model(SwimmerParams.paper(a_c))).pi2_rank == 2


# --- 4. The linearisation at α0 = 0 and α0 ≠ 0 -------------------------------------


LINEAR_ZERO_TOL = 1e-12
"""Entries below this are structural zeros (nondimensional, O(1) non-zeros)."""


def test_straight_swimmer_zero_pattern_and_kalman() -> None:
    with pytest.warns(AlignedRestWarning):
        p = SwimmerParams.paper(alpha0=0.0)
    lin = linearise(build_model(p))
    A, B, K = lin.A, lin.B, lin.kalman
    # Remark 3: first row of A and B zero; columns x, y, θ of A zero; first column of B zero.
    assert np.all(np.abs(A[0]) < LINEAR_ZERO_TOL)
    assert np.all(np.abs(A[:, :3]) < LINEAR_ZERO_TOL)
    assert np.all(np.abs(B[:, 0]) < LINEAR_ZERO_TOL)
    assert np.all(np.abs(B[0]) < LINEAR_ZERO_TOL)
    # and the starred entries are really there
    assert np.all(np.abs(A[1:, 3:]) > 1e-3)
    assert np.all(np.abs(B[1:, 1]) > 1e-3)
    assert np.all(np.abs(K[0]) < LINEAR_ZERO_TOL)
    assert lin.pi2_rank == 1


@pytest.mark.parametrize("alpha0", [-2.5, -0.7, -0.01, 0.01, math.pi / 4, 1.5, 3.0])
def test_bent_swimmer_pi2_rank_two(alpha0: float) -> None:
    lin = linearise(build_model(SwimmerParams.paper(alpha0)))
    assert lin.pi2_rank == 2
    # the smallest singular value is far above the rank tolerance, not marginal
    assert lin.pi2_singular_values[1] > 1e-6


# --- 5. Zero field: equilibria, stability, dissipation ---------------------------------


def test_equilibria_and_stability(paper_model: SwimmerModel) -> None:
    rng = np.random.default_rng(5)
    a0 = paper_model.params.rest_angles_rad[1]
    for _ in range(5):
        Z = np.array([*rng.uniform(-5, 5, 2), rng.uniform(-3, 3), 0.0, a0])
        assert np.max(np.abs(np.array(paper_model.dynamics(Z, [0, 0])))) < LINEAR_ZERO_TOL
    A, _ = jacobians(paper_model)
    shape_block = A[3:, 3:]
    eig = np.linalg.eigvals(shape_block)
    assert np.all(eig.real < 0), eig
    # Relaxation times 1/|λ| in τ: the fast and slow shape modes. Second code path: at
    # rest Y0 = 0, so ∂F0/∂α = M⁻¹ ∂Y0/∂α = M⁻¹[:, shape] diag(κ_nd), from a numpy inverse
    # of the drag matrix (not CasADi's Jacobian of the dynamics); the two agree to
    # round-off of a 5×5 inverse (1e-10 relative).
    relax = np.sort(1.0 / np.abs(eig.real))
    p = paper_model.params
    Minv = np.linalg.inv(np.array(paper_model.M(p.rest_angles_rad)))
    shape_numpy = Minv[3:, 3:] @ np.diag(p.stiffness_nd)
    relax_numpy = np.sort(1.0 / np.abs(np.linalg.eigvals(shape_numpy).real))
    np.testing.assert_allclose(relax, relax_numpy, rtol=1e-10)
    # the README states them to three decimals: 0.037 τ and 0.178 τ
    np.testing.assert_allclose(relax, [0.037, 0.178], atol=5e-4)


def test_relaxation_to_rest_dissipates_elastic_energy(paper_model: SwimmerModel) -> None:
    p = paper_model.params
    t = np.linspace(0.0, 3.0, 301)
    Z0 = [0.3, -0.2, 0.4, 1.2, -1.5]
    res = simulate_nd(paper_model, Z0, t, np.zeros((300, 2)))
    assert res.success
    E = elastic_energy_nd(p, res.Z[:, 3:])
    # dE/dt = Vᵀ M V ≤ 0 (M negative definite): strictly decreasing until round-off.
    assert np.all(np.diff(E)[E[1:] > 1e-14] < 0)
    assert np.allclose(res.Z[-1, 3:], p.rest_angles_rad, atol=1e-4)


# --- 6. Invariance under rotation and translation (Remark 1) --------------------------


@settings(max_examples=12, deadline=None)
@given(
    rot=st.floats(-math.pi, math.pi),
    dx=st.floats(-10, 10),
    dy=st.floats(-10, 10),
    seed=st.integers(0, 2**16),
)
def test_rigid_motion_invariance(rot: float, dx: float, dy: float, seed: int) -> None:
    model = build_model(SwimmerParams.paper())
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 4.0, 21)
    H = rng.uniform(-1.5, 1.5, (20, 2))
    Z0 = np.array([*rng.uniform(-1, 1, 2), rng.uniform(-3, 3), *rng.uniform(-0.5, 0.5, 2)])
    R = np.array([[math.cos(rot), -math.sin(rot)], [math.sin(rot), math.cos(rot)]])
    Z0b = Z0.copy()
    Z0b[:2] = R @ Z0[:2] + [dx, dy]
    Z0b[2] += rot
    a = simulate_nd(model, Z0, t, H)
    b = simulate_nd(model, Z0b, t, H)
    assert a.success and b.success
    # integrator tolerance (rtol 1e-10) on O(10) positions
    assert np.allclose(b.Z[:, :2], a.Z[:, :2] @ R.T + [dx, dy], atol=1e-7)
    assert np.allclose(b.Z[:, 2], a.Z[:, 2] + rot, atol=1e-7)
    assert np.allclose(b.Z[:, 3:], a.Z[:, 3:], atol=1e-7)


# --- 7. M against a brute-force RFT quadrature in the lab frame -----------------------


def _rft_quadrature_rows(p: SwimmerParams, Z: np.ndarray, Zdot: np.ndarray, n_gauss: int = 6) -> np.ndarray:
    """Generalised drag forces by Gauss–Legendre quadrature along each segment (lab frame,
    nondimensional: ℓ = η = 1): the paper's rows with the point velocity computed from
    positions r(s) of material points, not from the closed-form integrals."""
    xs, ws = np.polynomial.legendre.leggauss(n_gauss)
    s_nodes, w = (xs + 1) / 2, ws / 2  # on [0, 1]
    n = p.n_links
    xi = p.drag_ratio
    th = Z[2] + np.concatenate([[0.0], np.cumsum(Z[3:])])
    om = Zdot[2] + np.concatenate([[0.0], np.cumsum(Zdot[3:])])
    joints, jvel = [np.array(Z[:2], dtype=float)], [np.array(Zdot[:2], dtype=float)]
    for i in range(n - 1):
        e = np.array([math.cos(th[i]), math.sin(th[i])])
        joints.append(joints[-1] + e)
        jvel.append(jvel[-1] + om[i] * np.array([-e[1], e[0]]))
    # density of force at each quadrature point
    pts, dens = [], []
    for i in range(n):
        e = np.array([math.cos(th[i]), math.sin(th[i])])
        nrm = np.array([-e[1], e[0]])
        pts_i, f_i = [], []
        for s in s_nodes:
            r = joints[i] + s * e
            u = jvel[i] + s * om[i] * nrm
            f = -xi * (u @ e) * e - (u @ nrm) * nrm
            pts_i.append(r)
            f_i.append(f)
        pts.append(np.array(pts_i))
        dens.append(np.array(f_i))
    cross = lambda a, b: a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]  # noqa: E731
    force = sum((w[:, None] * dens[i]).sum(axis=0) for i in range(n))
    rows = [force[0], force[1]]
    for j in range(n):  # about joint j: segments j … n−1
        rows.append(sum((w * cross(pts[i] - joints[j], dens[i])).sum() for i in range(j, n)))
    return np.array(rows)


def test_M_equals_rft_quadrature_in_lab_frame() -> None:
    rng = np.random.default_rng(7)
    for n_links in (2, 3, 4):
        p = SwimmerParams(
            xi_N_s_per_m2=float(rng.uniform(1e-3, 3e-2)),
            magnetization_A_um2=(1.0,) * n_links,
            stiffness_N_um=(1e-6,) * (n_links - 1),
            rest_angles_rad=(0.3,) * (n_links - 1),
        )
        model = build_model(p)
        for _ in range(10):
            Z = np.array([*rng.uniform(-2, 2, 2), rng.uniform(-math.pi, math.pi), *rng.uniform(-3, 3, n_links - 1)])
            Zdot = rng.normal(size=n_links + 2)
            c, s = math.cos(Z[2]), math.sin(Z[2])
            V = Zdot.copy()
            V[:2] = [c * Zdot[0] + s * Zdot[1], -s * Zdot[0] + c * Zdot[1]]
            body_rows = np.array(model.M(Z[3:])).dot(V)
            lab_rows = body_rows.copy()
            lab_rows[:2] = [c * body_rows[0] - s * body_rows[1], s * body_rows[0] + c * body_rows[1]]
            # Gauss with 6 nodes is exact for the degree ≤ 2 integrands: agreement to round-off
            assert np.allclose(lab_rows, _rft_quadrature_rows(p, Z, Zdot), atol=1e-11, rtol=1e-11)


# --- 8. Every consumer gives the same numbers -------------------------------------------


def test_consumers_agree(paper_params: SwimmerParams, paper_model: SwimmerModel) -> None:
    sw = Swimmer(paper_params)
    sc = paper_params.scales
    ode = ode_function(paper_model, "body")
    rng = np.random.default_rng(8)
    for _ in range(20):
        Z = np.array([*rng.uniform(-2, 2, 2), rng.uniform(-3, 3), *rng.uniform(-3, 3, 2)])
        H = rng.uniform(-2, 2, 2)
        f_casadi = np.array(paper_model.dynamics(Z, H)).ravel()
        f_sim = np.array(ode(0.0, Z, [*H, 0, 0])).ravel()
        Zp = Z.copy()
        Zp[:2] *= sc.length_um
        f_np = sw.rhs(Zp, H * sc.field_mT)
        f_np[:2] /= sc.velocity_um_per_s
        f_np[2:] /= sc.rate_per_s
        np.testing.assert_allclose(f_sim, f_casadi, rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(f_np, f_casadi, rtol=1e-12, atol=1e-12)
        # implicit form is satisfied by the explicit dynamics
        res = np.array(paper_model.residual(Z, f_casadi, H)).ravel()
        assert np.max(np.abs(res)) < 1e-12
        # F, D, M of the numpy view are the same Functions, scaled
        F0, F1, F2 = sw.F(*Z[3:])
        f1 = np.array(paper_model.F(Z[3:])[1]).ravel()
        np.testing.assert_allclose(F1[:2], f1[:2] * sc.velocity_um_per_s / sc.field_mT, rtol=1e-12)
        assert sw.D(*Z[3:]) == pytest.approx(float(paper_model.D(Z[3:])) * sc.D_scale, rel=1e-12)
        # D (Schur-complement form) against det of the position rows of F1, F2 (M⁻¹ form)
        f2 = np.array(paper_model.F(Z[3:])[2]).ravel()
        assert float(paper_model.D(Z[3:])) == pytest.approx(f1[0] * f2[1] - f2[0] * f1[1], rel=1e-10, abs=1e-13)
        V = np.array(paper_model.F(Z[3:])[0]).ravel() + H[0] * f1 + H[1] * np.array(paper_model.F(Z[3:])[2]).ravel()
        np.testing.assert_allclose(np.array(paper_model.M(Z[3:])) @ V, np.array(paper_model.Y(Z[3:], H)).ravel(), atol=1e-12)


def test_units_table_values(paper_params: SwimmerParams) -> None:
    # τ = ηℓ³/κ and H₀ = κ/M₁ by hand from the Table (SI).
    tau = 12.4e-3 * (10e-6) ** 3 / 8.3e-13
    H0_mT = 8.3e-13 / 1.6e-12 * 1e3
    assert paper_params.scales.time_s == pytest.approx(tau, rel=1e-14)
    assert paper_params.scales.field_mT == pytest.approx(H0_mT, rel=1e-14)
    assert tau == pytest.approx(14.94e-6, rel=1e-3)


# --- Validation -----------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, needle",
    [
        ({"length_um": 0.0}, "length_um"),
        ({"length_um": -1.0}, "length_um"),
        ({"eta_N_s_per_m2": float("nan")}, "eta_N_s_per_m2"),
        ({"xi_N_s_per_m2": float("inf")}, "xi_N_s_per_m2"),
        ({"stiffness_N_um": (8.3e-7, 0.0)}, "stiffness_N_um[1]"),
        ({"rest_angles_rad": (0.0, math.pi)}, "rest_angles_rad[1]"),
        ({"rest_angles_rad": (0.0,)}, "rest_angles_rad"),
        ({"magnetization_A_um2": (1.0, float("nan"), 2.0)}, "magnetization_A_um2[1]"),
        ({"magnetization_A_um2": (0.0, 1.0, 2.0)}, "magnetization_A_um2[0]"),
        ({"length_um": "ten"}, "length_um"),
        ({"xi_N_s_per_m2": "1"}, "xi_N_s_per_m2"),
        ({"stiffness_N_um": (0.0, 1e-6)}, "stiffness_N_um[0]"),
        ({"length_um": 5e104}, "out of floating-point range"),  # τ = ηℓ³/κ overflows
        ({"length_um": 1e200}, "out of floating-point range"),  # ℓ³ beyond a double
    ],
)
def test_params_validation_names_field_and_value(kwargs: dict, needle: str) -> None:
    with pytest.raises(ValueError) as err:
        SwimmerParams(**kwargs)
    assert needle in str(err.value)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    "build, needle",
    [
        (lambda: SwimmerParams.paper(4.0), "alpha0"),
        (lambda: SwimmerParams.paper(-math.pi), "alpha0"),
        (lambda: SwimmerParams.from_dict(5), "5"),
        (lambda: SwimmerParams.from_dict({"length": 10.0}), "length"),
    ],
)
def test_params_constructors_name_the_bad_value(build, needle: str) -> None:
    with pytest.raises(ValueError) as err:
        build()
    assert needle in str(err.value)


def test_alpha0_zero_warns_but_builds() -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        p = SwimmerParams.paper(0.0)
    assert any(issubclass(w.category, AlignedRestWarning) for w in caught)
    assert p.rest_angles_rad == (0.0, 0.0)
