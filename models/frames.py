"""The small planar mathematics, written once: rotations, body ↔ lab fields, SE(2) poses,
the batched matrix exponential.

Conventions (the paper's, Section II): r_θ = [[cos θ, −sin θ], [sin θ, cos θ]] turns a vector
given in a frame at angle θ into the lab frame; the field in S1's frame (H∥, H⊥) is
(Hx, Hy) = r_θ (H∥, H⊥) in the lab. A pose is (x, y, θ); a rigid motion g = (Δx, Δy, Δθ) is
given in the frame of the pose it starts from (Remark 1: the motion of a cycle started at a
rotated pose is the rotated motion), so composing a pose with g moves it by r_θ (Δx, Δy) and
turns it by Δθ.

Every function accepts a scalar angle or one angle per row, and numpy arrays; the ``*_sym``
variants take CasADi symbols (for the NLPs). Units are the caller's (lengths in any unit,
angles in rad).
"""

from __future__ import annotations

import math
from typing import Any

import casadi as ca
import numpy as np

EXPM_TAYLOR_DEGREE: int = 12
"""Degree of the Taylor polynomial of :func:`expm_batch` (on matrices scaled to 1-norm ≤ 1/2:
remainder ≤ 0.5¹³/13! · e^{0.5} ≈ 3e-14, relative)."""
EXPM_SCALED_NORM: float = 0.5
"""1-norm the matrices are scaled down to before the Taylor polynomial of :func:`expm_batch`."""


def rotation(theta: Any) -> np.ndarray:
    """r_θ, shape (…, 2, 2) for θ of shape (…)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([np.stack([c, -s], axis=-1), np.stack([s, c], axis=-1)], axis=-2)


def rotate(v: np.ndarray, theta: Any) -> np.ndarray:
    """r_θ v for rows v (…, 2): θ a scalar or one angle per row."""
    v = np.asarray(v, dtype=float)
    c, s = np.cos(theta), np.sin(theta)
    x, y = v[..., 0], v[..., 1]
    return np.stack([c * x - s * y, s * x + c * y], axis=-1)


def body_to_lab(H_body: np.ndarray, theta: Any) -> np.ndarray:
    """(Hx, Hy) = r_θ (H∥, H⊥), rows (…, 2), θ the heading of S1 (scalar or per row)."""
    return rotate(H_body, theta)


def lab_to_body(H_lab: np.ndarray, theta: Any) -> np.ndarray:
    """(H∥, H⊥) = r_{−θ} (Hx, Hy), rows (…, 2), θ the heading of S1 (scalar or per row)."""
    return rotate(H_lab, -np.asarray(theta, dtype=float))


def compose(pose: np.ndarray, g: np.ndarray) -> np.ndarray:
    """The pose after the rigid motion g (in the frame of ``pose``): (p + r_θ Δp, θ + Δθ);
    rows (…, 3), broadcast against each other."""
    pose, g = np.asarray(pose, dtype=float), np.asarray(g, dtype=float)
    p = pose[..., :2] + rotate(g[..., :2], pose[..., 2])
    return np.concatenate([p, (pose[..., 2] + g[..., 2])[..., None]], axis=-1)


def inverse(g: np.ndarray) -> np.ndarray:
    """The motion undoing g: compose(compose(x, g), inverse(g)) = x; rows (…, 3)."""
    g = np.asarray(g, dtype=float)
    back = -rotate(g[..., :2], -g[..., 2])
    return np.concatenate([back, (-g[..., 2])[..., None]], axis=-1)


def relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The motion g from pose ``a`` to pose ``b``, in the frame of ``a``: compose(a, g) = b."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    d = rotate(b[..., :2] - a[..., :2], -a[..., 2])
    return np.concatenate([d, (b[..., 2] - a[..., 2])[..., None]], axis=-1)


def compose_sym(pose: Any, g: Any) -> Any:
    """:func:`compose` for CasADi column 3-vectors (SX or MX)."""
    c, s = ca.cos(pose[2]), ca.sin(pose[2])
    return ca.vertcat(pose[0] + c * g[0] - s * g[1], pose[1] + s * g[0] + c * g[1], pose[2] + g[2])


def rotate_sym(v: Any, theta: Any) -> Any:
    """r_θ v for a CasADi column 2-vector."""
    c, s = ca.cos(theta), ca.sin(theta)
    return ca.vertcat(c * v[0] - s * v[1], s * v[0] + c * v[1])


def expm_batch(M: np.ndarray) -> np.ndarray:
    """e^M for a stack of square matrices (..., n, n), by scaling and squaring: a degree
    EXPM_TAYLOR_DEGREE Taylor polynomial of M/2^s (1-norm ≤ EXPM_SCALED_NORM), squared s
    times. One vectorised call for the whole stack: scipy.linalg.expm takes one matrix at
    a time (tests/test_frames.py compares the two)."""
    M = np.asarray(M, dtype=float)
    n = M.shape[-1]
    if M.size == 0:
        return M.copy()
    norm = float(np.max(np.abs(M).sum(axis=-2)))
    s = max(0, math.ceil(math.log2(norm / EXPM_SCALED_NORM))) if norm > 0 else 0
    X = M / 2.0**s
    eye = np.eye(n)
    E = eye + X / EXPM_TAYLOR_DEGREE
    for k in range(EXPM_TAYLOR_DEGREE - 1, 0, -1):  # Horner: I + X/1 (I + X/2 (I + …))
        E = eye + np.matmul(X, E) / k
    for _ in range(s):
        E = np.matmul(E, E)
    return E


__all__ = [
    "EXPM_SCALED_NORM",
    "EXPM_TAYLOR_DEGREE",
    "body_to_lab",
    "compose",
    "compose_sym",
    "expm_batch",
    "inverse",
    "lab_to_body",
    "relative",
    "rotate",
    "rotate_sym",
    "rotation",
]
