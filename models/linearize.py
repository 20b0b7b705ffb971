"""Linearisation of the swimmer at its equilibrium O = (0, 0, 0, rest angles), H = 0.

A = ∂Ż/∂Z and B = ∂Ż/∂H from CasADi Jacobians of :attr:`SwimmerModel.dynamics`
(nondimensional: A in 1/τ, B in (ℓ/τ or rad/τ) per H₀). The Π₂ Kalman test of the
paper (Theorem 1) looks at the first two rows of K = (B, AB, …, A^{n−1}B).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from models.swimmer import SwimmerModel

KALMAN_RANK_RTOL: float = 1e-9
"""Singular values of the scaled Π₂K below this fraction of the largest count as zero.

Columns of Π₂K are normalised to unit length before the SVD (the blocks A^k B grow or
shrink like the relaxation rates to the power k, and an unscaled rank decision would
depend on τ); 1e-9 sits many orders above the round-off of the ~1e-16 entries of the
nondimensional model and many below the smallest genuine singular value seen
(≈1e-3 at |α0| = 0.01, see tests)."""


@dataclass(frozen=True)
class Linearisation:
    """A, B at the equilibrium and the Π₂ Kalman data (nondimensional)."""

    A: np.ndarray
    B: np.ndarray
    kalman: np.ndarray
    pi2_singular_values: np.ndarray
    pi2_rank: int


def jacobians(model: SwimmerModel, Z: np.ndarray | None = None, H: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A = ∂Ż/∂Z and B = ∂Ż/∂H at (Z, H) (default: the rest state O, H = 0)."""
    Zs = ca.SX.sym("Z", model.nx)
    Hs = ca.SX.sym("H", 2)
    f = model.dynamics(Zs, Hs)
    jac = ca.Function("AB", [Zs, Hs], [ca.jacobian(f, Zs), ca.jacobian(f, Hs)])
    z = model.rest_state_nd if Z is None else np.asarray(Z, dtype=float)
    h = np.zeros(2) if H is None else np.asarray(H, dtype=float)
    A, B = jac(z, h)
    return np.array(A), np.array(B)


def kalman_matrix(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """K = (B, AB, …, A^{n−1} B)."""
    blocks = [B]
    for _ in range(A.shape[0] - 1):
        blocks.append(A @ blocks[-1])
    return np.hstack(blocks)


def pi2_rank(K: np.ndarray, rtol: float = KALMAN_RANK_RTOL) -> tuple[int, np.ndarray]:
    """Rank of the first two rows of K, on unit-normalised columns (see KALMAN_RANK_RTOL)."""
    P = K[:2, :]
    norms = np.linalg.norm(K, axis=0)
    keep = norms > 0
    P = P[:, keep] / norms[keep]
    if P.size == 0:
        return 0, np.zeros(2)
    s = np.linalg.svd(P, compute_uv=False)
    if s.size < 2:
        s = np.pad(s, (0, 2 - s.size))
    col_scale = max(1.0, float(s[0]))
    return int(np.sum(s > rtol * col_scale)), s


def linearise(model: SwimmerModel) -> Linearisation:
    """A, B, K and the Π₂ rank at the equilibrium O."""
    A, B = jacobians(model)
    K = kalman_matrix(A, B)
    rank, s = pi2_rank(K)
    return Linearisation(A, B, K, s, rank)
