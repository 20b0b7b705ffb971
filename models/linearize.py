"""Linearisation of the swimmer at its equilibrium O = (0, 0, 0, rest angles), H = 0.

A = ∂Ż/∂Z and B = ∂Ż/∂H from CasADi Jacobians of :attr:`SwimmerModel.dynamics`
(nondimensional: A in 1/τ, B in (ℓ/τ or rad/τ) per H₀). The Π₂ Kalman test of the
paper (Theorem 1) looks at the first two rows of K = (B, AB, …, A^{n−1}B).
"""

from __future__ import annotations

from dataclasses import dataclass

import math

import casadi as ca
import numpy as np

from models.params import SwimmerParams
from models.swimmer import SwimmerModel, as_model, build_model
from models.units import MT_PER_T, UM_PER_M

KALMAN_RANK_RTOL: float = 1e-9
"""Singular values of the scaled Π₂K below this fraction of the largest count as zero.

Columns of Π₂K are normalised to unit length before the SVD (the blocks A^k B grow or
shrink like the relaxation rates to the power k, and an unscaled rank decision would
depend on τ); 1e-9 sits many orders above the round-off of the ~1e-16 entries of the
nondimensional model and many below the smallest genuine singular value seen
(≈1e-3 at |α0| = 0.01, see tests)."""


@dataclass(frozen=True)
class Linearisation:
    """ż = A z + B H at the equilibrium O (nondimensional), the swimmer it came from and
    the Π₂ Kalman data.

    Attributes:
        params: the swimmer.
        A, B: ∂Ż/∂Z (1/τ) and ∂Ż/∂H ((ℓ/τ or rad/τ) per H₀) at O, H = 0.
        kalman: K = (B, AB, …, A^{n−1}B).
        pi2_singular_values: the two singular values of Π₂K on unit-normalised columns.
        pi2_rank: the rank decided with KALMAN_RANK_RTOL.
    """

    params: SwimmerParams
    A: np.ndarray
    B: np.ndarray
    kalman: np.ndarray
    pi2_singular_values: np.ndarray
    pi2_rank: int

    @property
    def nx(self) -> int:
        """State dimension n + 2."""
        return int(self.A.shape[0])


def jacobian_function(model: SwimmerModel) -> ca.Function:
    """The CasADi Function (Z, H) → (A, B) = (∂Ż/∂Z, ∂Ż/∂H) of the body-frame dynamics
    (nondimensional; map it to evaluate along a trajectory)."""
    Zs = ca.SX.sym("Z", model.nx)
    Hs = ca.SX.sym("H", 2)
    f = model.dynamics(Zs, Hs)
    return ca.Function("AB", [Zs, Hs], [ca.jacobian(f, Zs), ca.jacobian(f, Hs)], ["Z", "H"], ["A", "B"])


def jacobians(model: SwimmerModel, Z: np.ndarray | None = None, H: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A = ∂Ż/∂Z and B = ∂Ż/∂H at (Z, H) (default: the rest state O, H = 0)."""
    z = model.rest_state_nd if Z is None else np.asarray(Z, dtype=float)
    h = np.zeros(2) if H is None else np.asarray(H, dtype=float)
    A, B = jacobian_function(model)(z, h)
    return np.array(A), np.array(B)


def kalman_matrix(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """K = (B, AB, …, A^{n−1} B)."""
    blocks = [B]
    for _ in range(A.shape[0] - 1):
        blocks.append(A @ blocks[-1])
    return np.hstack(blocks)


def scaled_rank(K: np.ndarray, rows: int | None = None, rtol: float = KALMAN_RANK_RTOL) -> tuple[int, np.ndarray]:
    """The Kalman rank rule: rank of the first ``rows`` rows of K (all rows for None), each
    column divided by the norm of K's column (zero columns dropped), a singular value counting
    when above rtol·max(1, σ₁) (see KALMAN_RANK_RTOL); the rank and the singular values."""
    P = K if rows is None else K[:rows, :]
    norms = np.linalg.norm(K, axis=0)
    keep = norms > 0
    P = P[:, keep] / norms[keep]
    if P.size == 0:
        return 0, np.zeros(P.shape[0])
    s = np.linalg.svd(P, compute_uv=False)
    col_scale = max(1.0, float(s[0]))
    return int(np.sum(s > rtol * col_scale)), s


def pi2_rank(K: np.ndarray, rtol: float = KALMAN_RANK_RTOL) -> tuple[int, np.ndarray]:
    """Rank of the first two rows of K, on unit-normalised columns (:func:`scaled_rank`);
    two singular values (zeros appended when K has fewer columns)."""
    rank, s = scaled_rank(K, 2, rtol)
    return rank, np.pad(s, (0, 2 - s.size)) if s.size < 2 else s


def linearise(swimmer: SwimmerParams | SwimmerModel) -> Linearisation:
    """A, B, K and the Π₂ rank at the equilibrium O (of the parameters' or the model's swimmer)."""
    model = as_model(swimmer)
    A, B = jacobians(model)
    K = kalman_matrix(A, B)
    rank, s = pi2_rank(K)
    return Linearisation(model.params, A, B, K, s, rank)


def kalman_minor_SI(params: SwimmerParams) -> float:
    """det of the first two entries of the first columns of B and AB (SI units).

    The 2×2 minor chosen in the proof of the paper's Theorem 3, from this model's
    linearisation. Units (m·s⁻¹·T⁻¹)·(m·s⁻²·T⁻¹).
    """
    lin = linearise(build_model(params))
    b, ab = lin.B[:, 0], (lin.A @ lin.B)[:, 0]
    det_nd = b[0] * ab[1] - b[1] * ab[0]
    sc = params.scales
    ell, tau, H0 = params.length_um / UM_PER_M, sc.time_s, sc.field_mT / MT_PER_T
    # B entries scale as (ℓ/τ)/H₀, AB entries as (ℓ/τ²)/H₀.
    return det_nd * (ell / tau / H0) * (ell / tau**2 / H0)


def paper_kalman_minor_SI(params: SwimmerParams) -> float:
    """The paper's closed form of that minor, equation (determinant_sub), in SI units.

    Typed from the paper, with its L read as the segment length ℓ; it assumes one
    stiffness κ for both joints and rest angles (0, α0). For the paper's literal
    model; this (physical) model gives exactly its negative, see the README.
    """
    a0 = params.rest_angles_rad[1]
    eta, xi = params.eta_N_s_per_m2, params.xi_N_s_per_m2
    L = params.length_um / UM_PER_M
    M3 = params.magnetization_A_um2[2] / UM_PER_M**2
    kappa = params.stiffness_N_um[0] / UM_PER_M
    Xi = eta**2 + 19 * eta * xi + 7 * xi**2 - (eta**2 - 8 * eta * xi + 7 * xi**2) * math.cos(2 * a0)
    bracket = -9 * eta * xi * (19 * eta + 54 * xi) * math.cos(a0) - 2 * Xi * (eta + 2 * xi)
    num = 108 * M3**2 * kappa * bracket * math.sin(a0) ** 3
    den = L**7 * eta**2 * (eta**2 + 34 * eta * xi + 28 * xi**2 - (eta**2 - 11 * eta * xi + 28 * xi**2) * math.cos(2 * a0)) ** 2
    return num / den
