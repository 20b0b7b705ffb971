"""Figures of gaits (every function returns the matplotlib Figure and never shows it).

* :func:`shape_loops`: the shape loops (α₁(t), α₂(t)) of gaits over contours of D(α₁, α₂);
* :func:`field_loop`: one gait's field loop, (H∥, H⊥) in S1's frame and (Hx, Hy) in the
  start frame, with the disc |H| ≤ Hmax;
* :func:`cycle_snapshots`: the swimmer over one cycle, the tracked point's path and the net
  displacement (with a zoom on the tracked point: strokes are small against the body);
* :func:`speed_vs_hmax`: mean speed against the bound for optimal gaits and the sinusoid;
* :func:`animate_cycles`: a GIF of a few cycles (re-simulated with CVODES).

Lengths in μm, times in s, fields in mT, D in units of D₀ (see :mod:`models.units`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.animation import FuncAnimation, PillowWriter
from matplotlib.figure import Figure

from models.params import SwimmerParams
from models.swimmer import build_model, joint_positions
from ocp.gait.record import Gait
from ocp.plots import SWIMMER_COLOUR, FigureNotApplicable

D_CONTOUR_POINTS: int = 161
"""Grid points per axis of the D map behind the shape loops."""
D_LEVELS: tuple[float, ...] = (0.05, 0.2, 0.5, 1.0, 2.0, 3.0, 4.0, 6.0)
"""Contour levels of D (units D₀); 0.05 is the default δ."""
LOOP_MARGIN_RAD: float = 0.35
"""Margin around the loops in the shape plane (rad)."""
SNAPSHOTS_PER_CYCLE: int = 8
"""Swimmer drawings in :func:`cycle_snapshots`."""
TRACK_COLOUR: str = "tab:blue"
ARROW_COLOUR: str = "tab:red"
SINUSOID_COLOUR: str = "tab:orange"


def shape_loops(gaits: Sequence[Gait], ax: Any = None, title: str | None = None) -> Figure:
    """Shape loops of ``gaits`` (one swimmer) over contours of D; start shapes marked, the
    rest shape as a white dot. FigureNotApplicable for a swimmer without exactly two joints
    (the shape plane is (α₁, α₂))."""
    if not gaits:
        raise ValueError("shape_loops needs at least one gait")
    params = gaits[0].params
    if params.n_joints != 2:
        raise FigureNotApplicable(f"shape loops need a 3-link swimmer (2 joints), got {params.n_joints}")
    loops = [g.Z[:, 3:5] for g in gaits if g.Z is not None]
    pts = np.vstack(loops + [np.array([params.rest_angles_rad])])
    lo, hi = pts.min(axis=0) - LOOP_MARGIN_RAD, pts.max(axis=0) + LOOP_MARGIN_RAD
    model = build_model(params)
    a1 = np.linspace(lo[0], hi[0], D_CONTOUR_POINTS)
    a2 = np.linspace(lo[1], hi[1], D_CONTOUR_POINTS)
    A1, A2 = np.meshgrid(a1, a2)
    D = np.array(model.D.map(A1.size)(np.vstack([A1.ravel(), A2.ravel()]))).reshape(A1.shape)
    fig = plt.figure(figsize=(6.0, 5.0)) if ax is None else ax.figure
    if ax is None:
        ax = fig.add_subplot(1, 1, 1)
    cs = ax.contour(A1, A2, D, levels=[v for v in D_LEVELS if D.min() < v < D.max()], colors="0.55", linewidths=0.7)
    ax.clabel(cs, fmt="D=%g", fontsize=7)
    for g in gaits:
        if g.Z is None:
            continue
        line, = ax.plot(g.Z[:, 3], g.Z[:, 4], "-", lw=1.4, label=f"{g.name} ({g.speed_um_per_s:.3g} μm/s)")
        ax.plot(g.Z[0, 3], g.Z[0, 4], "o", color=line.get_color(), ms=4)
        k = len(g.Z) // 4  # an arrowhead a quarter of the way round: the sense of the loop
        ax.annotate("", xy=g.Z[k + 1, 3:5], xytext=g.Z[k, 3:5], arrowprops={"arrowstyle": "->", "color": line.get_color()})
    rest = params.rest_angles_rad
    ax.plot([rest[0]], [rest[1]], "o", color="white", mec="black", ms=6, label="rest shape")
    ax.set_xlabel("α₁ (rad)")
    ax.set_ylabel("α₂ (rad)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.set_title(title or "shape loops over contours of D (units D₀)", fontsize=10)
    ax.legend(loc="best", fontsize=7)
    return fig


def field_loop(gait: Gait, title: str | None = None) -> Figure:
    """(H∥, H⊥) along the cycle (S1's frame) and (Hx, Hy) (start frame, the coils' field),
    each with the disc |H| ≤ Hmax."""
    if gait.Z is None:
        raise ValueError(f"gait {gait.name!r} has no states Z (not re-simulated)")
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 4.4))
    body = gait.solution().H
    circle = np.linspace(0.0, 2 * math.pi, 181)
    for ax, H, labels, name in (
        (axes[0], body, ("H∥ (mT)", "H⊥ (mT)"), "S1's frame (at each switch)"),
        (axes[1], gait.H_start_mT, ("Hx (mT)", "Hy (mT)"), "start frame (applied, piecewise constant)"),
    ):
        ax.plot(gait.hmax_mT * np.cos(circle), gait.hmax_mT * np.sin(circle), ":", color="0.5", lw=1.0, label="|H| = Hmax")
        ax.plot(H[:-1, 0], H[:-1, 1], "o-", ms=2.5, lw=1.0, label="field rows")
        ax.plot(H[0, 0], H[0, 1], "s", color="black", ms=5, label="t = 0")
        ax.annotate("", xy=H[2], xytext=H[1], arrowprops={"arrowstyle": "->"})
        ax.set_xlabel(labels[0])
        ax.set_ylabel(labels[1])
        ax.set_aspect("equal")
        ax.grid(True, lw=0.3, alpha=0.5)
        ax.set_title(name, fontsize=9)
    axes[0].legend(loc="lower left", fontsize=7)
    fig.suptitle(title or f"{gait.name}: field loop, P = {gait.period_s:.3g} s, Hmax = {gait.hmax_mT:g} mT", fontsize=10)
    fig.tight_layout()
    return fig


def cycle_snapshots(gait: Gait, title: str | None = None) -> Figure:
    """The swimmer at SNAPSHOTS_PER_CYCLE times of one cycle (darker later), the tracked
    point's path and the net displacement g (arrow), with a zoom on the tracked point."""
    if gait.Z is None:
        raise ValueError(f"gait {gait.name!r} has no states Z (not re-simulated)")
    fig, (ax, zoom) = plt.subplots(1, 2, figsize=(10.0, 4.6), gridspec_kw={"width_ratios": [1.4, 1.0]})
    idx = np.linspace(0, len(gait.t_s) - 1, SNAPSHOTS_PER_CYCLE).round().astype(int)
    for j, k in enumerate(idx):
        pts = joint_positions(gait.params, gait.Z[k])
        shade = 0.25 + 0.75 * (j + 1) / len(idx)
        ax.plot(pts[:, 0], pts[:, 1], "-", color=SWIMMER_COLOUR, lw=2.0, alpha=shade, solid_capstyle="round")
        ax.plot(pts[1:-1, 0], pts[1:-1, 1], "o", color=SWIMMER_COLOUR, ms=2.5, alpha=shade)
    for a in (ax, zoom):
        a.plot(gait.Z[:, 0], gait.Z[:, 1], "-", color=TRACK_COLOUR, lw=1.2, label="tracked point over the cycle")
        a.annotate("", xy=gait.g[:2], xytext=(0.0, 0.0), arrowprops={"arrowstyle": "->", "color": ARROW_COLOUR, "lw": 1.6})
        a.plot([0.0], [0.0], "o", color=TRACK_COLOUR, mec="black", ms=4)
        a.set_xlabel("x (μm), start frame")
        a.set_ylabel("y (μm)")
        a.grid(True, lw=0.3, alpha=0.5)
        a.set_aspect("equal", adjustable="datalim")
    zoom.plot([], [], "-", color=ARROW_COLOUR, label=f"net displacement {gait.distance_um:.3g} μm, Δθ = {gait.turn_rad:+.3g} rad")
    zoom.legend(loc="best", fontsize=7)
    zoom.set_title("zoom on the tracked point", fontsize=9)
    ax.set_title(title or f"{gait.name}: one cycle (P = {gait.period_s:.3g} s), {gait.speed_um_per_s:.4g} μm/s", fontsize=10)
    fig.tight_layout()
    return fig


def speed_vs_hmax(rows: Sequence[dict[str, Any]], title: str | None = None) -> Figure:
    """Mean speed (μm/s) against Hmax (mT), log–log, for the fastest optimal gait and the
    best sinusoid; ``rows`` have keys hmax_mT, gait_speed_um_per_s, sinusoid_speed_um_per_s
    (and optionally gait_verified), with a slope-2 guide (speed ∝ Hmax² at small fields)."""
    if not rows:
        raise ValueError("speed_vs_hmax needs at least one row")
    h = np.array([r["hmax_mT"] for r in rows], dtype=float)
    vg = np.array([r["gait_speed_um_per_s"] for r in rows], dtype=float)
    vs = np.array([r["sinusoid_speed_um_per_s"] for r in rows], dtype=float)
    ok = np.array([bool(r.get("gait_verified", True)) for r in rows])
    fig, (ax, axr) = plt.subplots(1, 2, figsize=(10.0, 4.2))
    ax.loglog(h[ok], vg[ok], "o-", label="fastest optimal gait (verified)")
    if np.any(~ok):
        ax.loglog(h[~ok], vg[~ok], "x", color="tab:red", ms=8, label="gait not verified")
    ax.loglog(h, vs, "s--", color=SINUSOID_COLOUR, label="best sinusoid")
    guide = vs[0] * (h / h[0]) ** 2
    ax.loglog(h, guide, ":", color="0.5", lw=1.0, label="∝ Hmax²")
    ax.set_xlabel("Hmax (mT)")
    ax.set_ylabel("mean speed (μm/s)")
    ax.grid(True, which="both", lw=0.3, alpha=0.5)
    ax.legend(fontsize=8)
    axr.semilogx(h, vg / vs, "o-")
    axr.axhline(2.0, color="0.5", ls=":", lw=1.0, label="target 2×")
    axr.set_xlabel("Hmax (mT)")
    axr.set_ylabel("speed ratio gait / sinusoid")
    axr.grid(True, which="both", lw=0.3, alpha=0.5)
    axr.legend(fontsize=8)
    fig.suptitle(title or "speed against the field bound", fontsize=10)
    fig.tight_layout()
    return fig


def animate_cycles(
    params: SwimmerParams, t_s: np.ndarray, Z: np.ndarray, path_gif: str | os.PathLike, title: str = "", n_frames: int = 60, fps: int = 15, dpi: int = 80
) -> Figure:
    """A GIF of the swimmer along states Z at times t_s (e.g. a few re-simulated cycles),
    with the trail of the tracked point (matplotlib's PillowWriter)."""
    for name, value in (("n_frames", n_frames), ("fps", fps), ("dpi", dpi)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    fig, ax = plt.subplots(figsize=(5.0, 4.0))
    pts = joint_positions(params, Z).reshape(-1, 2)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = 0.05 * float(np.max(hi - lo)) + 1e-9
    frames = np.linspace(0, len(t_s) - 1, int(n_frames)).round().astype(int)

    def frame(j: int) -> list:
        k = frames[j]
        ax.clear()
        ax.plot(Z[: k + 1, 0], Z[: k + 1, 1], "-", color=TRACK_COLOUR, lw=1.0)
        p = joint_positions(params, Z[k])
        ax.plot(p[:, 0], p[:, 1], "-", color=SWIMMER_COLOUR, lw=2.0, solid_capstyle="round")
        ax.plot(p[1:-1, 0], p[1:-1, 1], "o", color=SWIMMER_COLOUR, ms=2.5)
        ax.plot(p[0, 0], p[0, 1], "o", color=TRACK_COLOUR, mec=SWIMMER_COLOUR, ms=4)
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
        ax.set_aspect("equal")
        ax.set_xlabel("x (μm)")
        ax.set_ylabel("y (μm)")
        ax.set_title(f"{title} t = {t_s[k]:.3e} s", fontsize=9)
        return []

    anim = FuncAnimation(fig, frame, frames=int(n_frames), blit=False)
    anim.save(os.fspath(path_gif), writer=PillowWriter(fps=int(fps)), dpi=int(dpi))
    return fig


__all__ = ["animate_cycles", "cycle_snapshots", "field_loop", "shape_loops", "speed_vs_hmax"]
