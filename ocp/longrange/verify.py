"""End-to-end verification of a long move: the only figure that counts as "followed".

One CVODES re-simulation (:func:`models.simulate.simulate`, lab frame, piecewise constant,
rtol 1e-10) of the final lab-frame field over the whole horizon, from the rest shape at the
path's start; the move is *followed* when the re-simulated tracked point stays within ε of the
path as a curve (:class:`ocp.longrange.curve.Curve`) at every sample (every field switch and
every step of the field-off tail), ends within ε of the path's end, and D ≥ δ at every
sample. :func:`resimulate_lab` is the one place the long-range planner re-simulates a whole
move (to be pointed at the shared verdict once it judges lab-frame fields).

Physical units at this boundary (s, μm, rad, mT).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from models.simulate import DEFAULT_ATOL, DEFAULT_RTOL, SimulationResult, simulate
from models.swimmer import SwimmerModel
from ocp.longrange.curve import Curve
from ocp.solution import D_along


def resimulate_lab(model: SwimmerModel, Z0: np.ndarray, t_s: np.ndarray, H_lab_mT: np.ndarray) -> SimulationResult:
    """CVODES on the whole horizon: states (μm, rad) at the times t_s under the lab rows
    H_lab_mT (row k on [t_k, t_{k+1})), from Z0 (μm, rad)."""
    return simulate(model, Z0, t_s, H_lab_mT, frame="lab", kind="pwc", rtol=DEFAULT_RTOL, atol=DEFAULT_ATOL)


@dataclass(frozen=True)
class MoveCheck:
    """How a re-simulated move sits against the path (μm, s).

    Attributes:
        followed: within ε of the curve at every sample, within ε of its end, D ≥ δ, and the
            integration completed.
        reason: why not ("" when followed).
        distance_um: (len(t),) distance of the tracked point to the curve.
        nearest_um: (len(t), 2) the nearest points of the curve.
        max_distance_um, t_max_s: the largest distance and when.
        end_distance_um: distance of the final tracked point to the path's end.
        min_D: smallest D (units D₀) at the samples.
        max_step_um: largest move of the tracked point between two samples (the sampling
            resolution of the distance check).
    """

    followed: bool
    reason: str
    distance_um: np.ndarray
    nearest_um: np.ndarray
    max_distance_um: float
    t_max_s: float
    end_distance_um: float
    min_D: float
    max_step_um: float

    def summary(self) -> dict[str, Any]:
        """The scalar figures (JSON-ready)."""
        return {
            "followed": self.followed,
            "reason": self.reason,
            "max_distance_um": self.max_distance_um,
            "t_max_distance_s": self.t_max_s,
            "end_distance_um": self.end_distance_um,
            "min_D": self.min_D,
            "max_sample_step_um": self.max_step_um,
        }


def check_move(model: SwimmerModel, curve: Curve, t_s: np.ndarray, Z: np.ndarray, success: bool, eps_um: float, delta: float) -> MoveCheck:
    """The figures of :class:`MoveCheck` for a re-simulated move (states Z at t_s)."""
    ok = np.all(np.isfinite(Z), axis=1)
    last = int(np.nonzero(ok)[0].max()) + 1 if np.any(ok) else 1
    p = Z[:last, 0:2]
    dist, _, nearest = curve.distance_and_nearest(p)
    dist_full = np.full(len(t_s), np.nan)
    dist_full[:last] = dist
    near_full = np.full((len(t_s), 2), np.nan)
    near_full[:last] = nearest
    k = int(np.nanargmax(dist))
    end = float(np.linalg.norm(Z[last - 1, 0:2] - curve.end_um))
    D = D_along(model, Z[:last])
    min_D = float(np.min(D))
    step = float(np.max(np.linalg.norm(np.diff(p, axis=0), axis=1))) if last > 1 else 0.0
    reasons = []
    if not success:
        reasons.append(f"the re-simulation stopped at t = {t_s[last - 1]:.6g} s")
    if dist[k] > eps_um:
        reasons.append(f"the tracked point leaves the tube: {dist[k]:.4g} um from the path at t = {t_s[k]:.6g} s (eps = {eps_um:g} um)")
    if end > eps_um:
        reasons.append(f"it ends {end:.4g} um from the path's end (eps = {eps_um:g} um)")
    if min_D < delta:
        reasons.append(f"D falls to {min_D:.4g} < delta = {delta:g}")
    return MoveCheck(not reasons, "; ".join(reasons), dist_full, near_full, float(dist[k]), float(t_s[k]), end, min_D, step)


__all__ = ["MoveCheck", "check_move", "resimulate_lab"]
