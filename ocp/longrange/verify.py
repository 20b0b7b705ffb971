"""End-to-end verification of a long move: the only figure that counts as "followed".

One re-simulation (:func:`ocp.verdict.resimulate_fields`, the product's one re-simulation
entry point: lab frame, piecewise constant) of the final lab-frame field over the whole
horizon, from the rest shape at the path's start; the move is *followed* when the
re-simulated tracked point stays within ε of the path as a curve
(:class:`ocp.longrange.curve.Curve`) at every sample (every field switch and every step of
the field-off tail), ends within ε of the path's end, and D ≥ δ at every sample.
:func:`resimulate_lab` is the one place the long-range planner re-simulates a whole move: it
cuts the horizon into calls of RESIM_CHUNK_INTERVALS field intervals, checks for a stop
request between them and reports its progress. :func:`move_verdict` turns the figures of :class:`MoveCheck` into the
verdict record (:class:`ocp.verdict.Verdict`, kind "move").

Physical units at this boundary (s, μm, rad, mT).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from models.simulate import SimulationResult
from models.swimmer import SwimmerModel
from ocp.interrupts import check_stop, stop_on_signals
from ocp.longrange.curve import Curve
from ocp.progress import Progress
from ocp.solution import D_along
from ocp.verdict import Verdict, resimulate_fields

RESIM_CHUNK_INTERVALS: int = 20_000
"""Field intervals per call of a whole-move re-simulation (a progress line after each): the
propagator behind the entry point honours a stop request between its own compiled calls
(8 192 substeps, ~40 ms), so the chunks are only for the progress report; long ones let it
run compiled (the 36 635 intervals of long_line in 1.25 s CPU instead of 47 s of CVODES). A
multiple of the stroke's intervals where that divides it, so the chunks are whole cycles."""
MOVE_STATES: tuple[str, str] = ("followed", "not followed")
"""The verdict record's ``state`` of a move."""
HINTS: dict[str, str] = {
    "integrator": "the re-simulation did not complete: the field drives the swimmer where CVODES cannot follow (a fold or an "
                  "alignment); a smaller bound or a longer T",
    "tube": "a wider tube (eps) or a longer T (slower strokes wiggle less); a smaller margin leaves the plan more room",
    "target": "a longer T (room to reach the end), or a correction horizon that reaches it",
    "shape": "strokes that keep the shape further from straight (a larger delta in the gait library)",
    "solver": "the cycle-scale plan found no feasible point: a longer T, a wider tube, or the minimum-time mode",
}
"""What to try, by failed check of a move."""


def chunk_size(n_intervals: int, chunk: int = RESIM_CHUNK_INTERVALS) -> int:
    """Intervals per re-simulation call: whole cycles of ``n_intervals`` when a cycle fits in
    ``chunk``, else ``chunk``."""
    return max(1, chunk // n_intervals) * n_intervals if 0 < n_intervals <= chunk else chunk


def resimulate_lab(model: SwimmerModel, Z0: np.ndarray, t_s: np.ndarray, H_lab_mT: np.ndarray, *,
                   chunk: int | None = None, label: str = "verification",
                   progress: Callable[[str], None] | None = None) -> SimulationResult:
    """The states (μm, rad) at the times t_s under the lab rows H_lab_mT (row k on
    [t_k, t_{k+1})), from Z0 (μm, rad), through the one re-simulation entry point, ``chunk``
    intervals per call (the integrator restarts at every field switch, so the chunks chain
    into the one trajectory to its tolerance). Between calls a stop request raises
    StopRequested (also before a failed call is reported: a failure a signal caused is no
    result) and ``progress`` gets a line with the time left."""
    t_s = np.asarray(t_s, dtype=float)
    H = np.asarray(H_lab_mT, dtype=float)
    K = t_s.size - 1
    chunk = RESIM_CHUNK_INTERVALS if chunk is None else chunk
    Z = np.full((t_s.size, model.nx), np.nan)
    Z[0] = Z0
    meter = Progress(label, K, progress, "field intervals")
    meter.tick(0, force=True)  # the phase starts (long moves fit in one or two calls)
    with stop_on_signals():
        z = np.asarray(Z0, dtype=float)
        for a in range(0, K, max(1, int(chunk))):
            check_stop(label)
            b = min(K, a + max(1, int(chunk)))
            res = resimulate_fields(model, z, t_s[a : b + 1], H[a:b], frame="lab", kind="pwc")
            Z[a : b + 1] = res.Z
            if not res.success:
                check_stop(label)
                return SimulationResult(t_s, Z, False, res.status, res.message, res.t_fail)
            z = res.Z[-1]
            meter.tick(b)
    return SimulationResult(t_s, Z, True, "completed")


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
        failed_check: the first check that failed: "" (followed), "integrator", "tube",
            "target" (the end) or "shape" (D < δ).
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
    failed_check: str = ""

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
    reasons: list[tuple[str, str]] = []
    if not success:
        reasons.append(("integrator", f"the re-simulation stopped at t = {t_s[last - 1]:.6g} s"))
    if dist[k] > eps_um:
        reasons.append(("tube", f"the tracked point leaves the tube: {dist[k]:.4g} um from the path at t = {t_s[k]:.6g} s "
                                f"(eps = {eps_um:g} um)"))
    if end > eps_um:
        reasons.append(("target", f"it ends {end:.4g} um from the path's end (eps = {eps_um:g} um)"))
    if min_D < delta:
        reasons.append(("shape", f"D falls to {min_D:.4g} < delta = {delta:g}"))
    return MoveCheck(not reasons, "; ".join(r for _, r in reasons), dist_full, near_full, float(dist[k]), float(t_s[k]), end,
                     min_D, step, reasons[0][0] if reasons else "")


def move_verdict(chk: MoveCheck, curve: Curve, eps_um: float, delta: float, details: dict[str, Any] | None = None) -> Verdict:
    """The verdict record of a re-simulated move (kind "move"): the tube, the largest distance
    to the path and when, the path's end as the target and the miss, the first failed check
    with what to try; the MoveCheck's other figures (and ``details``) in ``details``."""
    state = MOVE_STATES[0] if chk.followed else MOVE_STATES[1]
    return Verdict(
        verified=chk.followed,
        reason="verified" if chk.followed else f"unverified: {chk.reason}",
        failed_check=chk.failed_check,
        hint="" if chk.followed else HINTS.get(chk.failed_check, ""),
        tube_um=float(eps_um),
        path_distance_um=chk.max_distance_um,
        t_path_distance_s=chk.t_max_s,
        target_um=(float(curve.end_um[0]), float(curve.end_um[1])),
        end_miss_um=chk.end_distance_um,
        resim_status="completed" if chk.failed_check != "integrator" else "integrator_failed",
        kind="move",
        state=state,
        details={**chk.summary(), "delta": float(delta), **(details or {})},
    )


def plan_failed_verdict(status: str) -> Verdict:
    """The verdict record of a move whose cycle-scale plan failed (nothing re-simulated)."""
    return Verdict(verified=False, reason=f"solver failed: {status}", failed_check="solver", hint=HINTS["solver"],
                   resim_status="skipped: no plan", kind="move", state=MOVE_STATES[1])


__all__ = ["HINTS", "MOVE_STATES", "MoveCheck", "RESIM_CHUNK_INTERVALS", "check_move", "chunk_size", "move_verdict",
           "plan_failed_verdict", "resimulate_lab"]
