"""Field synthesis: the lab-frame field of a sequence of cycles.

Cycle k of the family with controls (s_k, a_k), started at the heading θ_k, applies the lab
field r_{θ_k} · a_k Σ_i B_i(s_k) H_i (the blend of :mod:`ocp.longrange.family` rotated to
the heading at its start), piecewise constant on the cycle's switch times; the cycles follow
each other without a gap, and a horizon longer than the cycles ends with the field off.

The bound holds by construction: |r_θ a Σ B_i H_i| ≤ a Σ B_i |H_i| ≤ a·Hmax (convex weights,
|H_i| ≤ Hmax for every library gait, rotations keep norms). D ≥ δ through the transitions is
not implied: it is checked on the re-simulation (:mod:`ocp.longrange.verify`).

Nondimensional (τ, H₀).
"""

from __future__ import annotations

import numpy as np

from models.frames import rotate
from ocp.longrange.family import GaitFamily


def cycle_fields(family: GaitFamily, U: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Lab-frame rows (K·n, 2) of the cycles U (K, 2) started at the headings θ (K,), H₀."""
    U = np.atleast_2d(np.asarray(U, dtype=float))
    theta = np.atleast_1d(np.asarray(theta, dtype=float))
    if U.shape[0] != theta.size:
        raise ValueError(f"{U.shape[0]} cycles but {theta.size} headings")
    if U.shape[0] == 0:
        return np.zeros((0, 2))
    rows = np.stack([family.field_start(s, a) for s, a in U])  # (K, n, 2) start frame
    return rotate(rows, theta[:, None]).reshape(-1, 2)  # cycle k's rows turned by r_θk


def time_grid(family: GaitFamily, K: int, T: float | None = None, tail_step: float | None = None) -> np.ndarray:
    """Switch times (τ) of K cycles from t = 0, then (when T > K·P) the field-off tail to T in
    steps of at most ``tail_step`` (default one field interval)."""
    P, tc = family.period, family.t_cycle
    t = np.concatenate([[0.0]] + [k * P + tc[1:] for k in range(K)]) if K else np.array([0.0])
    if T is not None and T > t[-1] * (1 + 1e-12):
        step = float(np.min(np.diff(tc))) if tail_step is None else float(tail_step)
        n_tail = max(1, int(np.ceil((T - t[-1]) / step)))
        t = np.concatenate([t, np.linspace(t[-1], T, n_tail + 1)[1:]])
    return t


def energy(t: np.ndarray, H: np.ndarray) -> float:
    """∫|H|²dt of piecewise-constant rows H on the times t (row k on [t_k, t_{k+1}))."""
    return float(np.sum(np.diff(t) * np.sum(np.asarray(H)[: len(t) - 1] ** 2, axis=1)))


__all__ = ["cycle_fields", "energy", "time_grid"]
