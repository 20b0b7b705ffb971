"""Figures of a long move (return Figures, never show).

* :func:`overview`: the whole path and its tube, the re-simulated trajectory of the tracked
  point (at the cycle starts, with its wiggle within the cycles as a light band under the
  path), the swimmer drawn every few cycles (and the uncorrected plan's trajectory, when it
  was re-simulated: what the correction removes);
* :func:`distance`: the distance of the tracked point to the path against time, with ε and
  the stroke's own wiggle;
* :func:`cycles`: per cycle, the heading at the cycle starts and the controls (steer,
  amplitude) planned and applied, and the cycle model's drift per correction window;
* :func:`animate`: a GIF of the whole move at a watchable speed.

Lengths in μm, times in s (the Solution's units).
"""

from __future__ import annotations

import os
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.animation import FuncAnimation, PillowWriter
from matplotlib.figure import Figure

from models.swimmer import joint_positions
from ocp.interrupts import check_stop
from ocp.plots import PATH_COLOUR, SWIMMER_COLOUR

SNAPSHOTS: int = 14
"""Swimmers drawn along the path in :func:`overview`."""
TUBE_COLOUR: str = "tab:blue"
OPEN_LOOP_COLOUR: str = "tab:red"
WIGGLE_COLOUR: str = "0.55"
"""Grey of the re-simulated tracked point within the cycles: its wiggle (a few μm either side
over hundreds of cycles) is a band under the path, not a black stroke over it."""
WIGGLE_ALPHA: float = 0.45
"""Opacity of that band."""
GIF_FRAMES: int = 150
"""Frames of the GIF (at GIF_FPS: ten seconds, whatever the move's length)."""
GIF_FPS: int = 15


def _tube(ax: Any, curve: Any, eps: float) -> None:
    p = curve.points[:: max(1, curve.points.shape[0] // 3000)]
    d = np.gradient(p, axis=0)
    n = np.column_stack([-d[:, 1], d[:, 0]]) / np.maximum(np.linalg.norm(d, axis=1), 1e-300)[:, None]
    for sgn in (1, -1):
        q = p + sgn * eps * n
        ax.plot(q[:, 0], q[:, 1], "-", color=TUBE_COLOUR, lw=0.5, alpha=0.5)
    ax.plot(p[:, 0], p[:, 1], "-", color=PATH_COLOUR, lw=1.5, label="path", zorder=2)


def _swimmer(ax: Any, params: Any, z: np.ndarray, alpha: float = 1.0) -> None:
    pts = joint_positions(params, z)
    ax.plot(pts[:, 0], pts[:, 1], "-", color=SWIMMER_COLOUR, lw=1.5, alpha=alpha, solid_capstyle="round")
    ax.plot(pts[0, 0], pts[0, 1], "o", color=PATH_COLOUR, mec=SWIMMER_COLOUR, ms=3, alpha=alpha)


def overview(result: Any, title: str | None = None) -> Figure:
    """The path with its tube, the re-simulated trajectory and the swimmer every few cycles."""
    sol, curve = result.solution, result.curve
    eps = result.settings.eps_um
    fig, ax = plt.subplots(figsize=(9.0, 5.5))
    _tube(ax, curve, eps)
    ol = result.open_loop_xy
    if ol is not None:
        ax.plot(ol[:, 0], ol[:, 1], "--", color=OPEN_LOOP_COLOUR, lw=0.8, label="uncorrected plan, re-simulated")
    n = result.family.n_intervals
    ax.plot(sol.Z[:, 0], sol.Z[:, 1], "-", color=WIGGLE_COLOUR, lw=0.5, alpha=WIGGLE_ALPHA, zorder=1,
            label="re-simulated tracked point (within the cycles)")
    ax.plot(sol.Z[::n, 0], sol.Z[::n, 1], "-", color=SWIMMER_COLOUR, lw=0.8, zorder=3, label="re-simulated, at the cycle starts")
    K = result.plan.K
    for j, k in enumerate(np.linspace(0, K, SNAPSHOTS).astype(int)):
        _swimmer(ax, sol.params, sol.Z[min(k * n, len(sol.t) - 1)], alpha=0.35 + 0.65 * (j + 1) / SNAPSHOTS)
    ax.plot(*curve.points[0], "s", color="tab:green", ms=6, label="start")
    ax.plot(*curve.end_um, "*", color="tab:orange", ms=10, label="end of the path")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (μm)")
    ax.set_ylabel("y (μm)")
    ax.grid(True, lw=0.3, alpha=0.5)
    chk = result.check
    ax.set_title(title or f"{result.status}: {K} cycles, max distance {chk.max_distance_um:.3g} μm (ε = {eps:g} μm)", fontsize=10)
    ax.legend(loc="best", fontsize=7)
    fig.tight_layout()
    return fig


def distance(result: Any, title: str | None = None) -> Figure:
    """Distance of the tracked point to the path (as a curve) against time, with ε."""
    sol, chk = result.solution, result.check
    fig, ax = plt.subplots(figsize=(8.0, 3.8))
    ax.plot(sol.t, chk.distance_um, "-", color=SWIMMER_COLOUR, lw=0.7, label="corrected, re-simulated")
    if result.open_loop is not None:
        ax.plot(sol.t[: len(result.open_loop.distance_um)], result.open_loop.distance_um, "--", color=OPEN_LOOP_COLOUR, lw=0.7,
                label="uncorrected plan, re-simulated")
    ax.axhline(result.settings.eps_um, color="tab:blue", ls="-", lw=1.0, label=f"ε = {result.settings.eps_um:g} μm")
    w = result.figures.get("wiggle_um")
    if w is not None:
        ax.axhline(w, color="0.5", ls=":", lw=1.0, label=f"stroke wiggle {w:.3g} μm")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("distance to the path (μm)")
    top = max(2.0 * result.settings.eps_um, float(np.nanmax(chk.distance_um)) * 1.1)
    ax.set_ylim(0.0, top)
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.legend(loc="upper right", fontsize=7)
    ax.set_title(title or "distance of the tracked point to the path", fontsize=10)
    fig.tight_layout()
    return fig


def cycles(result: Any, title: str | None = None) -> Figure:
    """Heading at the cycle starts and the controls per cycle (planned and applied)."""
    sol, plan, corr = result.solution, result.plan, result.correction
    n, K = result.family.n_intervals, plan.K
    k = np.arange(K)
    fig, axes = plt.subplots(4, 1, figsize=(8.0, 8.0), sharex=True)
    axes[0].plot(k, sol.Z[k * n, 2], "-", color=SWIMMER_COLOUR, lw=1.0, label="θ re-simulated")
    axes[0].plot(k, plan.X[:-1, 2], ":", color="tab:orange", lw=1.0, label="θ planned (cycle model)")
    axes[0].set_ylabel("heading (rad)")
    axes[1].plot(k, corr.U[:, 0], "-", lw=1.0, label="steer s applied")
    axes[1].plot(k, plan.U[:, 0], ":", lw=1.0, label="steer s planned")
    axes[1].set_ylabel("steer s")
    axes[2].plot(k, corr.U[:, 1], "-", lw=1.0, label="amplitude a applied")
    axes[2].plot(k, plan.U[:, 1], ":", lw=1.0, label="amplitude a planned")
    axes[2].set_ylabel("amplitude a")
    k0 = np.array([w["k0"] for w in corr.windows if "drift_ell" in w])
    drift = np.array([w["drift_ell"] for w in corr.windows if "drift_ell" in w]) * sol.params.length_um
    axes[3].semilogy(k0, np.maximum(drift, 1e-12), ".", ms=3, label="cycle model's drift per window")
    axes[3].set_ylabel("drift (μm)")
    axes[3].set_xlabel("cycle")
    for ax in axes:
        ax.grid(True, lw=0.3, alpha=0.5)
        ax.legend(loc="best", fontsize=7)
    axes[0].set_title(title or "heading and controls per cycle", fontsize=10)
    fig.tight_layout()
    return fig


def animate(result: Any, path_gif: str | os.PathLike, n_frames: int = GIF_FRAMES, fps: int = GIF_FPS, dpi: int = 70) -> Figure:
    """Write a GIF of the whole move (frames evenly spaced in time); returns the Figure."""
    sol, curve = result.solution, result.curve
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    pts = np.vstack([joint_positions(sol.params, sol.Z[:: max(1, len(sol.t) // 400)]).reshape(-1, 2), curve.points])
    lo, hi = np.nanmin(pts, axis=0), np.nanmax(pts, axis=0)
    pad = 0.05 * float(np.max(hi - lo)) + 1e-9
    idx = np.linspace(0, len(sol.t) - 1, int(n_frames)).astype(int)
    s_done = result.check.nearest_um
    dist_s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(curve.points, axis=0), axis=1))])
    _, s_at = curve.distance(s_done[idx])

    def frame(j: int) -> list:
        check_stop("the animation")  # between frames (the GIF is written atomically: nothing half-written)
        ax.clear()
        k = idx[j]
        done = dist_s <= s_at[j]
        ax.plot(curve.points[done, 0], curve.points[done, 1], "-", color=PATH_COLOUR, lw=2.0)
        ax.plot(curve.points[~done, 0], curve.points[~done, 1], ":", color=PATH_COLOUR, lw=2.0)
        ax.plot(sol.Z[: k + 1, 0], sol.Z[: k + 1, 1], "-", color=SWIMMER_COLOUR, lw=0.5, alpha=0.6)
        _swimmer(ax, sol.params, sol.Z[k])
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
        ax.set_aspect("equal")
        ax.set_xlabel("x (μm)")
        ax.set_ylabel("y (μm)")
        ax.set_title(f"t = {sol.t[k]:.4f} s   cycle {k // result.family.n_intervals}/{result.plan.K}", fontsize=9)
        return []

    anim = FuncAnimation(fig, frame, frames=int(n_frames), blit=False)
    anim.save(os.fspath(path_gif), writer=PillowWriter(fps=int(fps)), dpi=int(dpi))
    return fig


__all__ = ["animate", "cycles", "distance", "overview"]
