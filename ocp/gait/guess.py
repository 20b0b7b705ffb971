"""Initial guesses of a gait solve: :class:`CycleGuess` (one cycle, nondimensional), from a
gait or from a steady orbit of the sinusoid baseline, and their resampling onto a grid."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from models.params import SwimmerParams
from ocp.gait.record import Gait
from ocp.gait.sinusoid import SinusoidOrbit


@dataclass(frozen=True)
class CycleGuess:
    """An initial guess for one cycle (nondimensional): start-frame field samples, piecewise
    constant on equal intervals, the start shape and the period (τ)."""

    H_start: np.ndarray
    alpha_start: np.ndarray
    period: float

    @classmethod
    def from_gait(cls, gait: Gait) -> "CycleGuess":
        """The gait's own field, shape and period, nondimensional."""
        sc = gait.params.scales
        t = gait.t_s
        if not np.allclose(np.diff(t), t[1] - t[0], rtol=1e-9, atol=0.0):
            raise ValueError(f"gait {gait.name!r}: a guess needs equal field intervals")
        return cls(gait.H_start_mT[:-1] / sc.field_mT, np.array(gait.alpha_start_rad), gait.period_s / sc.time_s)

    @classmethod
    def from_sinusoid(cls, orbit: SinusoidOrbit, n: int, params: SwimmerParams) -> "CycleGuess":
        """The sinusoid's steady orbit projected on ``n`` piecewise-constant intervals, in the
        frame of S1 at its cycle start (see :meth:`SinusoidOrbit.start_frame_samples`)."""
        sc = params.scales
        H = orbit.start_frame_samples(n, sc.time_s, sc.field_mT)
        return cls(H, np.array(orbit.alpha_start_rad), orbit.period_s / sc.time_s)


def resample_pwc(H: np.ndarray, n: int) -> np.ndarray:
    """Piecewise-constant samples on ``len(H)`` equal intervals, averaged onto ``n`` equal ones."""
    m = H.shape[0]
    edges = np.linspace(0.0, 1.0, n + 1)
    src = np.linspace(0.0, 1.0, m + 1)
    out = np.zeros((n, 2))
    for k in range(n):
        a, b = edges[k], edges[k + 1]
        overlap = np.clip(np.minimum(src[1:], b) - np.maximum(src[:-1], a), 0.0, None)
        out[k] = overlap @ H / (b - a)
    return out


__all__ = ["CycleGuess", "resample_pwc"]
