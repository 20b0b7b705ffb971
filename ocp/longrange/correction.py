"""Correction: the cycle-scale plan closed on the true dynamics, window by window.

The averaged cycle model drifts from the swimmer: the first cycle starts from the rest shape,
not from a steady start shape; consecutive cycles with different controls start from each
other's end shapes (transients); the family is an interpolant between measured nodes. Each of
these errors is small per cycle but a heading error turns the rest of the move.

Two things hold the swimmer to the plan. The first is the field itself: each cycle's field is
rotated to the heading the plan in force gives that cycle (anchor "planned"), not to the
heading the swimmer happens to have; the library's strokes lock onto the field (their
heading multiplier μ is below one), so a heading error decays cycle by cycle without any
re-plan. Rotating the field to the measured heading instead (anchor "measured") turns the
field with every error, which then stays: on a 100 μm line at ε = 6 μm that loop drifted
0.1–0.4 rad off the plan's heading and ended 16–24 μm short, while the plan's own field,
applied open loop, ends 1.3 μm from the end within 5.1 μm of the path. The second is the
re-plan, for windows of W cycles:

1. when the re-simulated tracked point at a window's start is more than ``replan_threshold``
   · ε_p from the plan in force, re-plan the next M ≥ W cycles from the measured position
   (with the plan's heading: the field's frame) with the cycle-scale NLP
   (:class:`ocp.longrange.cycles.CycleNLP`, the same problem as the full plan on a receding
   horizon: the band inside the tube, progress along the curve, smooth transitions from the
   last applied control, a tracking cost pulling every pose of the window to the full plan's
   and a terminal cost on the pose after M cycles, and, when the horizon reaches the end, the
   end condition itself). The tracking term dominates the energy on purpose: on a window of
   M cycles, falling behind the nominal looks cheaper than catching up (the energy per
   distance is nearly independent of the amplitude, so the energy a lag saves in the window
   is paid after it), and re-plans with energy and a terminal cost alone were seen to fall
   behind window after window (35 μm short of a 100 μm line);
2. synthesise the window's field cycle by cycle (:mod:`ocp.longrange.synthesis`) and
   re-simulate each cycle (:func:`ocp.verdict.resimulate_fields_nd`, the one re-simulation
   entry point) from the state reached;
3. record how far the cycle model's prediction of the window's end (from the window's
   start pose, under the window's controls) is from the re-simulated end, and how far the
   swimmer was from the plan in force: the drift the re-plans remove.

The re-simulated windows chain exactly into the whole move: CVODES restarts at every field
switch in both, so one run over the whole horizon (:mod:`ocp.longrange.verify`) reproduces
them to the integrator's tolerance; that single run is the verdict.

Nondimensional (ℓ, τ, H₀).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from models.swimmer import SwimmerModel
from ocp.interrupts import check_stop, stop_on_signals
from ocp.longrange.cycles import CycleNLP, CycleSolution, rollout
from ocp.longrange.family import OUTPUTS, GaitFamily
from ocp.longrange.synthesis import cycle_fields
from ocp.progress import Progress
from ocp.verdict import resimulate_fields_nd


ANCHORS: tuple[str, ...] = ("measured", "planned")
"""What a cycle's field is rotated to (see :class:`WindowSettings`)."""
PROGRESS_WINDOWS: int = 10
"""Windows between two progress lines of the loop (50 cycles at W = 5: a line every few
seconds on the 50 mT moves)."""


@dataclass(frozen=True)
class WindowSettings:
    """The receding horizon (cycles) and the weights of the re-plan.

    Attributes:
        window: W, cycles applied between two re-plans.
        horizon: M ≥ W, cycles of each re-plan.
        terminal_weight: w_T of the terminal cost w_T·E_ref·|X_M − X_nom|²/ε_p² (nondimensional;
            a deviation of ε_p after M cycles costs w_T cycles of energy).
        track_weight: w of the tracking cost w·E_ref·Σ_k |X_k − X_nom,k|²/ε_p² over the
            window's poses (a deviation of ε_p at one cycle costs w cycles of energy).
        anchor: what each cycle's field is rotated to: "measured", the heading the swimmer
            has at the cycle's start (the cycle model's assumption: a heading error then
            stays, the field turns with it), or "planned", the heading the current plan
            gives that cycle (a stroke that locks onto the field, μ < 1, then pulls the
            swimmer's heading back to the plan's by itself).
    """

    window: int = 5
    horizon: int = 30
    terminal_weight: float = 30.0
    track_weight: float = 100.0
    anchor: str = "planned"
    replan_threshold: float = 0.25

    def __post_init__(self) -> None:
        for name in ("window", "horizon"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        if self.horizon < self.window:
            raise ValueError(f"horizon ({self.horizon}) must be at least the window ({self.window})")
        if self.anchor not in ANCHORS:
            raise ValueError(f"anchor must be one of {ANCHORS}, got {self.anchor!r}")
        for name in ("terminal_weight", "track_weight", "replan_threshold"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a non-negative number, got {v!r}")


@dataclass
class Correction:
    """What the loop produced (nondimensional).

    Attributes:
        U: (K, 2) the controls applied.
        theta_anchor: (K,) the heading each cycle's field was rotated to.
        H_lab: (len(t) − 1, 2) the lab-frame field rows (H₀), the field-off tail included.
        Z: (len(t), n+2) the re-simulated states, window after window.
        success: every window integrated.
        windows: one record per window (JSON-ready).
        cpu_s, wall_s: the loop's times (re-plans and re-simulations).
        replan_cpu_s, simulate_cpu_s: their split.
    """

    U: np.ndarray
    theta_anchor: np.ndarray
    H_lab: np.ndarray
    Z: np.ndarray
    success: bool
    windows: list[dict[str, Any]] = field(default_factory=list)
    cpu_s: float = 0.0
    wall_s: float = 0.0
    replan_cpu_s: float = 0.0
    simulate_cpu_s: float = 0.0
    failed_replans: int = 0

    def drift_summary(self, length_ell: float) -> dict[str, Any]:
        """The cycle model's error over each window, against the re-simulation (μm, rad):
        what the re-plans removed."""
        pos = np.array([w["drift_ell"] for w in self.windows]) * length_ell
        head = np.array([abs(w["drift_rad"]) for w in self.windows])
        cyc = np.array([w["cycles"] for w in self.windows])
        first = self.windows[0] if self.windows else None
        later = pos[1:] if pos.size > 1 else pos
        return {
            "windows": int(pos.size),
            "first_window_drift_um": None if first is None else float(pos[0]),
            "first_window_heading_drift_rad": None if first is None else float(head[0]),
            "max_window_drift_um": float(np.max(later)) if later.size else None,
            "mean_drift_per_cycle_um": float(np.sum(pos) / max(1, np.sum(cyc))),
            "max_heading_drift_rad": float(np.max(head)) if head.size else None,
            "total_drift_um": float(np.sum(pos)),
            "failed_replans": self.failed_replans,
            "replans": int(sum(1 for w in self.windows if "replan_status" in w)),
            "max_deviation_um": float(max((w.get("deviation_ell", 0.0) for w in self.windows), default=0.0)) * length_ell,
        }


@dataclass
class _Loop:
    """The correction loop's state (nondimensional; see :func:`correct`)."""

    U: np.ndarray
    sigma: np.ndarray
    theta_anchor: np.ndarray
    H: np.ndarray
    Z: np.ndarray
    X_plan: np.ndarray
    X_nom_ext: np.ndarray
    z: np.ndarray
    windows: list[dict[str, Any]] = field(default_factory=list)
    replan_cpu: float = 0.0
    sim_cpu: float = 0.0
    failed: int = 0


def _log_mu(family: GaitFamily, U: np.ndarray) -> float:
    """Σ log μ(u_k) of the controls U (the open-loop growth a plan uses up)."""
    return float(np.sum(family.evaluate(U[:, 0], U[:, 1])[:, OUTPUTS.index("log_growth")])) if len(U) else 0.0


def _replan(family: GaitFamily, mpc: CycleNLP, loop: _Loop, nominal: CycleSolution, k0: int, pose: np.ndarray, record: dict[str, Any],
            *, eps_replan: float, eps_end: float, a_max: float, smoothness: float, log_growth_budget: float, w_T: float,
            w_track: float) -> None:
    """Re-plan the next M cycles from ``pose`` (step 1 of the module doc), in place."""
    K, M = nominal.K, mpc.K
    c0 = time.process_time()
    U_ext = np.vstack([loop.U[k0 : k0 + M], np.zeros((max(0, k0 + M - K), 2))])
    X_guess = rollout(family, pose, U_ext)
    sig_guess = np.concatenate([loop.sigma[k0 : k0 + M], np.full(max(0, k0 + M - K), mpc.S)])
    at_end = k0 + M >= K
    # the growth budget left, shared out over the cycles left (never below the plan's own use)
    left = log_growth_budget - _log_mu(family, loop.U[:k0])
    budget = max(_log_mu(family, U_ext), left * min(1.0, M / (K - k0))) if np.isfinite(left) else float("inf")
    sol = mpc.solve(
        (X_guess, U_ext, sig_guess), pose, theta_free=False, eps_plan=eps_replan,
        eps_end=eps_end if at_end else None, a_max=a_max, smoothness=smoothness, log_growth_budget=budget,
        u_prev=loop.U[k0 - 1], w_prev=(1.0, 1.0), X_nom=None if at_end else nominal.X[k0 + M], w_T=0.0 if at_end else w_T,
        idle_from=(K - k0) if k0 + M > K else None, sigma_min=float(loop.sigma[k0 - 1]),
        X_ref=loop.X_nom_ext[k0 : k0 + M + 1], w_track=w_track,
    )
    loop.replan_cpu += time.process_time() - c0
    m = min(M, K - k0)
    record.update({"replan_status": sol.status, "replan_iterations": sol.iterations, "replan_cpu_s": sol.cpu_s})
    if sol.usable:
        loop.U[k0 : k0 + m] = sol.U[:m]
        loop.sigma[k0 : k0 + m] = sol.sigma[:m]
        loop.X_plan[k0 : k0 + m + 1] = sol.X[: m + 1]
    else:
        loop.failed += 1


def _simulate_window(family: GaitFamily, model: SwimmerModel, loop: _Loop, t: np.ndarray, k0: int, k1: int, anchor: str,
                     record: dict[str, Any]) -> bool:
    """Synthesise and re-simulate cycles k0 … k1−1 one by one from the state reached (step 2),
    each cycle's field rotated to its anchor heading; False when an integration failed (a
    stop request is honoured between cycles, and before a failure is recorded)."""
    n = family.n_intervals
    c0 = time.process_time()
    try:
        for k in range(k0, k1):
            check_stop("correction")
            loop.theta_anchor[k] = loop.z[2] if anchor == "measured" else loop.X_plan[k, 2]
            rows = cycle_fields(family, loop.U[k : k + 1], loop.theta_anchor[k : k + 1])
            i0, i1 = k * n, (k + 1) * n
            loop.H[i0:i1] = rows
            res = resimulate_fields_nd(model, loop.z, t[i0 : i1 + 1], rows, frame="lab", kind="pwc")
            loop.Z[i0 : i1 + 1] = res.Z
            if not res.success:
                check_stop("correction")
                record["simulation"] = res.message
                return False
            loop.z = res.Z[-1].copy()
    finally:
        loop.sim_cpu += time.process_time() - c0
    return True


def correct(
    family: GaitFamily,
    model: SwimmerModel,
    nominal: CycleSolution,
    mpc: CycleNLP,
    Z0: np.ndarray,
    t: np.ndarray,
    *,
    settings: WindowSettings,
    eps_plan: float,
    eps_end: float,
    eps_replan: float | None = None,
    a_max: float,
    smoothness: float,
    log_growth_budget: float = float("inf"),
    progress: Callable[[str], None] | None = None,
) -> Correction:
    """Run the loop of the module doc over the nominal plan's K cycles, then the field-off
    tail of the time grid ``t`` (τ), from the full state Z0 (ℓ, rad). The nominal was planned
    in the tube ``eps_plan``; the re-plans keep their bands in ``eps_replan`` (default the
    same), which may be wider: room to absorb what the cycle model did not see. A stop
    request raises StopRequested between cycles (and stops a re-plan's Ipopt)."""
    eps_rp = eps_plan if eps_replan is None else float(eps_replan)
    cpu0, t0 = time.process_time(), time.perf_counter()
    K, M, W = nominal.K, mpc.K, settings.window
    Z_all = np.full((len(t), model.nx), np.nan)
    Z_all[0] = Z0
    loop = _Loop(U=nominal.U.copy(), sigma=nominal.sigma.copy(), theta_anchor=np.zeros(K), H=np.zeros((len(t) - 1, 2)), Z=Z_all,
                 X_plan=nominal.X.copy(), X_nom_ext=np.vstack([nominal.X, np.repeat(nominal.X[-1:], M, axis=0)]),
                 z=np.asarray(Z0, dtype=float).copy())
    tol = max(eps_plan, 1e-12)
    weights = {"w_T": settings.terminal_weight / tol**2, "w_track": settings.track_weight / tol**2}
    meter = Progress("correction", K, None, "cycles re-simulated")
    ok = True
    with stop_on_signals():
        for k0 in range(0, K, W):
            k1 = min(K, k0 + W)
            pose = loop.z[0:3].copy()
            if settings.anchor == "planned":  # the field's frame, not the body's, is the pose's heading
                pose[2] = loop.X_plan[k0, 2]
            deviation = float(np.linalg.norm(loop.z[0:2] - loop.X_plan[k0, 0:2]))
            record: dict[str, Any] = {"k0": k0, "cycles": k1 - k0, "deviation_ell": deviation}
            if k0 > 0 and deviation > settings.replan_threshold * tol:
                check_stop("correction")
                _replan(family, mpc, loop, nominal, k0, pose, record, eps_replan=eps_rp, eps_end=eps_end, a_max=a_max,
                        smoothness=smoothness, log_growth_budget=log_growth_budget, **weights)
            X_pred = rollout(family, pose, loop.U[k0:k1])
            ok = _simulate_window(family, model, loop, t, k0, k1, settings.anchor, record)
            loop.windows.append(record)
            if not ok:
                break
            z = loop.z
            record.update({"predicted_end": X_pred[-1].tolist(), "simulated_end": z[0:3].tolist(),
                           "drift_ell": float(np.linalg.norm(z[0:2] - X_pred[-1, 0:2])), "drift_rad": float(z[2] - X_pred[-1, 2])})
            if progress is not None and (len(loop.windows) % PROGRESS_WINDOWS == 0 or k1 == K):
                progress(f"{meter.line(k1)}; last window's drift {record['drift_ell']:.3g} l")
        ok = ok and _tail(model, loop, t, K * family.n_intervals)
    return Correction(
        U=loop.U, theta_anchor=loop.theta_anchor, H_lab=loop.H, Z=loop.Z, success=ok, windows=loop.windows,
        cpu_s=time.process_time() - cpu0, wall_s=time.perf_counter() - t0,
        replan_cpu_s=loop.replan_cpu, simulate_cpu_s=loop.sim_cpu, failed_replans=loop.failed,
    )


def _tail(model: SwimmerModel, loop: _Loop, t: np.ndarray, i_end: int) -> bool:
    """The field-off tail of the grid after the last cycle's interval ``i_end``."""
    if len(t) - 1 <= i_end:
        return True
    check_stop("correction")
    c0 = time.process_time()
    res = resimulate_fields_nd(model, loop.z, t[i_end:], np.zeros((len(t) - 1 - i_end, 2)), frame="lab", kind="pwc")
    loop.sim_cpu += time.process_time() - c0
    loop.Z[i_end:] = res.Z
    if not res.success:
        check_stop("correction")
    return bool(res.success)


__all__ = ["Correction", "WindowSettings", "correct"]
