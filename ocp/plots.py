"""Figures from Solutions, in the style of the paper's figures.

Every function returns the matplotlib Figure (and never calls ``show``). Lengths are
in μm, times in s, fields in mT, D in units of D₀ (see :mod:`models.units`).

* :func:`snapshots`: the swimmer (black) at several times along its path; the
  reference already done is solid, the part to come dotted (paper, Figs. 4, 5, 7, 9).
* :func:`timeseries`: θ, α₁, α₂; H∥, H⊥; Hx, Hy and the distance to the path against time
  (paper, Figs. 6, 8, 10).
* :func:`D_map`: D(α₁, α₂) over (−π, π)² with its zero at the origin (paper, Fig. 3).
* :func:`animate`: a GIF of the swimmer moving along the path.
* :func:`write_gif`: any figure as a looping GIF, each frame drawn once (the writer of
  :func:`animate`, for other animations too).

The reference path and horizon are the Solution's own (``sol.path``, ``sol.horizon_s``);
the swimmer's geometry is ``models.swimmer.joint_positions``. Where a Solution carries
its re-simulation (``sol.resim``, see :mod:`ocp.verdict`), the re-simulated tracked point
is drawn in red beside the plan, and :func:`verdict_note` puts the verdict in the title.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from typing import Any, Sequence

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.artist import Artist
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from PIL import Image

from models.params import SwimmerParams
from models.swimmer import build_model, joint_positions
from ocp.paths import Path, SpeedProfile, Wavy



class FigureNotApplicable(ValueError):
    """A figure that does not apply to this result (e.g. shape loops of a swimmer with more
    than two joints): the caller skips it with a note instead of failing the run."""


PATH_COLOUR: str = "tab:blue"
"""Reference path (the paper draws it in blue)."""
SWIMMER_COLOUR: str = "black"
"""Swimmer segments."""
GLOBAL_DIRECTION_COLOUR: str = "tab:red"
"""The global direction of a wavy path (the paper's red line)."""
DENSE_PATH_POINTS: int = 600
"""Samples used to draw a reference path."""
D_MAP_POINTS: int = 201
"""Grid points per axis of :func:`D_map`."""
D_MAP_FLOOR: float = 1e-3
"""Smallest D (units D₀) resolved by the colours of :func:`D_map` (the default D_min)."""
PATH_ZORDER: int = 5
"""Draw the reference above the swimmer so that short paths stay visible."""
RESIM_COLOUR: str = "tab:red"
"""The re-simulated trajectory."""
RESIM_ZORDER: int = 6
"""Draw the re-simulation above the path."""
MS_PER_S: float = 1e3
"""Milliseconds per second (a GIF's frame duration is in whole ms)."""
GIF_LOOP_FOREVER: int = 0
"""Pillow's ``loop`` value of a GIF that repeats forever (what matplotlib's PillowWriter writes)."""
GIF_COLOURS: int = 256
"""Colours of a GIF frame's palette (the most the format holds)."""
GIF_QUANTIZE: Image.Quantize = Image.Quantize.FASTOCTREE
"""Pillow's palette method for an opaque frame: the fast octree takes ~1 ms a frame of the demo's
400 × 320 GIF where Pillow's default (median cut) takes ~13 ms, and on these line drawings on
white the two look the same."""
OPAQUE_ALPHA: int = 255
"""The alpha byte of an opaque pixel: a frame whose least alpha is this goes to the GIF as RGB."""


def verdict_note(sol: Any) -> str:
    """One line for a figure title: how the re-simulation compares with the plan."""
    verdict = getattr(sol, "verdict", "")
    stats = getattr(sol, "stats", {})
    if not getattr(sol, "success", True):
        if sol.method == "explicit":  # stopped early: its status says why
            return ""
        return f"{verdict or 'solver failed: ' + sol.status} (last iterate, not a plan)"
    if not verdict:
        return ""
    err = stats.get("resim_error_um")
    if getattr(sol, "verified", False):
        return f"verified: re-simulation and plan coincide to {err:.2g} um"
    if verdict.startswith("unverified") and err is not None:
        return f"UNVERIFIED: re-simulation (red) leaves the plan by {err:.3g} um"
    return verdict


def _draw_swimmer(ax: Any, params: SwimmerParams, z: np.ndarray, alpha: float = 1.0, lw: float = 2.0) -> None:
    pts = joint_positions(params, z)
    ax.plot(pts[:, 0], pts[:, 1], "-", color=SWIMMER_COLOUR, lw=lw, alpha=alpha, solid_capstyle="round")
    ax.plot(pts[1:-1, 0], pts[1:-1, 1], "o", color=SWIMMER_COLOUR, ms=2.5, alpha=alpha)
    ax.plot(pts[0, 0], pts[0, 1], "o", color=PATH_COLOUR, mec=SWIMMER_COLOUR, ms=4, alpha=alpha)


def _draw_resim(ax: Any, sol: Any, t_now: float) -> None:
    rs = getattr(sol, "resim", None)
    if rs is None:
        return
    shown = rs.t <= t_now + 1e-15 * max(1.0, abs(t_now))
    ax.plot(rs.Z[shown, 0], rs.Z[shown, 1], "--", color=RESIM_COLOUR, lw=1.2, label="re-simulated", zorder=RESIM_ZORDER)


def _draw_reference(ax: Any, sol: Any, t_now: float, path: Path | None) -> None:
    T = sol.horizon_s
    if path is not None:
        t_done = np.linspace(0.0, t_now, DENSE_PATH_POINTS)
        p_done = path.sample(t_done)
        ax.plot(p_done[:, 0], p_done[:, 1], "-", color=PATH_COLOUR, lw=2.0, label="path done", zorder=PATH_ZORDER)
        if T > t_now:
            t_rest = np.linspace(t_now, T, DENSE_PATH_POINTS)
            p_rest = path.sample(t_rest)
            ax.plot(p_rest[:, 0], p_rest[:, 1], ":", color=PATH_COLOUR, lw=2.0, label="path to come", zorder=PATH_ZORDER)
        if isinstance(path, Wavy) or (isinstance(path, SpeedProfile) and isinstance(path.path, Wavy)):
            wavy = path if isinstance(path, Wavy) else path.path
            s_end = path.clock(T) if isinstance(path, SpeedProfile) else T
            g = wavy.global_line(float(np.asarray(s_end, dtype=float)))
            ax.plot(g[:, 0], g[:, 1], "-", color=GLOBAL_DIRECTION_COLOUR, lw=1.0, label="global direction", zorder=PATH_ZORDER - 1)
    elif sol.p_ref is not None:
        mask = sol.t <= t_now
        ax.plot(sol.p_ref[mask, 0], sol.p_ref[mask, 1], "-", color=PATH_COLOUR, lw=1.5, label="path done")
        ax.plot(sol.p_ref[~mask, 0], sol.p_ref[~mask, 1], ":", color=PATH_COLOUR, lw=1.5, label="path to come")


def snapshots(
    sol: Any,
    ax: Any = None,
    n_snapshots: int = 8,
    t_now_s: float | None = None,
    title: str | None = None,
    show_trajectory: bool = True,
) -> Figure:
    """The swimmer at ``n_snapshots`` evenly spaced times up to ``t_now_s``.

    The reference up to ``t_now_s`` (default: the solution's last time) is solid,
    the rest of the horizon dotted; the tracked point's planned trajectory is thin black
    and its re-simulation, when the Solution has one, dashed red.
    """
    if isinstance(n_snapshots, bool) or not isinstance(n_snapshots, (int, np.integer)) or n_snapshots < 1:
        raise ValueError(f"n_snapshots must be a positive integer, got {n_snapshots!r}")
    fig = plt.figure(figsize=(6.0, 5.0)) if ax is None else ax.figure
    if ax is None:
        ax = fig.add_subplot(1, 1, 1)
    t_now = float(sol.t[-1]) if t_now_s is None else float(t_now_s)
    path = sol.path
    _draw_reference(ax, sol, t_now, path)
    shown = sol.t <= t_now + 1e-15 * max(1.0, abs(t_now))
    if show_trajectory:
        ax.plot(sol.Z[shown, 0], sol.Z[shown, 1], "-", color=SWIMMER_COLOUR, lw=0.5, alpha=0.5, label="plan")
        _draw_resim(ax, sol, t_now)
    t_snap = np.linspace(float(sol.t[0]), t_now, int(n_snapshots)) if n_snapshots > 1 else np.array([t_now])
    Zs = sol.sample(t_snap)
    for k, z in enumerate(Zs):
        _draw_swimmer(ax, sol.params, z, alpha=0.35 + 0.65 * (k + 1) / len(Zs))
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (μm)")
    ax.set_ylabel("y (μm)")
    ax.grid(True, lw=0.3, alpha=0.5)
    if title is None:
        note = verdict_note(sol)
        title = f"{sol.method}: {sol.status}, t = {t_now:.3g} s" + (f"\n{note}" if note else "")
    ax.set_title(title, fontsize=10)
    ax.legend(loc="best", fontsize=8)
    return fig


def _distance_to_path(sol: Any) -> np.ndarray | None:
    """|p − p_ref| (μm) on the Solution's times, from its path (or p_ref); None without one."""
    if sol.path is not None:
        return np.linalg.norm(sol.Z[:, :2] - sol.path.sample(sol.t), axis=1)
    if sol.p_ref is not None:
        return np.linalg.norm(sol.Z[:, :2] - sol.p_ref, axis=1)
    return None


def timeseries(sol: Any, axes: Sequence[Any] | None = None, title: str | None = None) -> Figure:
    """θ, α_i (rad); H∥, H⊥ (mT); Hx, Hy (mT); and, when there is a path, the distance
    of the tracked point from it (μm, re-simulated when the Solution has a re-simulation)
    against time (s)."""
    dist = _distance_to_path(sol)
    rs = getattr(sol, "resim", None)
    n_panels = 4 if dist is not None else 3
    if axes is None:
        fig, axes = plt.subplots(n_panels, 1, figsize=(6.5, 2.4 * n_panels), sharex=True)
    else:
        fig = axes[0].figure
    t = sol.t
    ax0, ax1, ax2 = axes[0], axes[1], axes[2]
    ax0.plot(t, sol.Z[:, 2], label="θ")
    for j in range(sol.params.n_joints):
        ax0.plot(t, sol.Z[:, 3 + j], label=f"α{j + 1}")
    if rs is not None:
        ax0.plot(rs.t, rs.Z[:, 2], "--", color=RESIM_COLOUR, lw=0.8, label="re-simulated")
        for j in range(sol.params.n_joints):
            ax0.plot(rs.t, rs.Z[:, 3 + j], "--", color=RESIM_COLOUR, lw=0.8)
    ax0.set_ylabel("angle (rad)")
    draw = "steps-post" if sol.control == "piecewise_constant" else "default"
    ax1.plot(t, sol.H[:, 0], drawstyle=draw, label="H∥")
    ax1.plot(t, sol.H[:, 1], drawstyle=draw, label="H⊥")
    ax1.set_ylabel("body field (mT)")
    H_lab = sol.H_lab
    ax2.plot(t, H_lab[:, 0], drawstyle=draw, label="Hx")
    ax2.plot(t, H_lab[:, 1], drawstyle=draw, label="Hy")
    ax2.set_ylabel("lab field (mT)")
    if dist is not None and len(axes) > 3:
        ax3 = axes[3]
        ax3.plot(t, dist, "-", color=SWIMMER_COLOUR, lw=0.8, label="plan")
        rs_dist = _distance_to_path(rs) if rs is not None else None
        if rs_dist is not None:
            ax3.plot(rs.t, rs_dist, "--", color=RESIM_COLOUR, lw=1.2, label="re-simulated")
        tube = sol.stats.get("verdict_tube_um") if hasattr(sol, "stats") else None
        if tube:
            ax3.axhline(float(tube), color=PATH_COLOUR, ls=":", lw=1.0, label=f"tube ε = {float(tube):g} μm")
        ax3.set_ylabel("distance to path (μm)")
    axes[-1].set_xlabel("t (s)")
    for ax in axes:
        ax.grid(True, lw=0.3, alpha=0.5)
        ax.legend(loc="best", fontsize=8)
        ax.axhline(0.0, color="0.6", lw=0.5)
    if title is None:
        note = verdict_note(sol)
        title = f"{sol.method}: {sol.status}" + (f"\n{note}" if note else "")
    axes[0].set_title(title, fontsize=10)
    fig.tight_layout()
    return fig


def D_map(
    params: SwimmerParams,
    ax: Any = None,
    n: int = D_MAP_POINTS,
    solutions: Sequence[Any] = (),
    log_scale: bool = True,
) -> Figure:
    """D(α₁, α₂) (units D₀) over (−π, π)², its zero at the origin marked.

    ``solutions`` (optional) are drawn as curves (α₁(t), α₂(t)) on the map.
    """
    if params.n_joints != 2:
        raise ValueError(f"D_map needs a 3-link swimmer (2 joints), got {params.n_joints} joints")
    model = build_model(params)
    a = np.linspace(-math.pi, math.pi, int(n))
    A1, A2 = np.meshgrid(a, a, indexing="xy")
    vals = np.array(model.D.map(A1.size)(np.vstack([A1.ravel(), A2.ravel()]))).reshape(A1.shape)
    fig = plt.figure(figsize=(6.0, 5.0)) if ax is None else ax.figure
    if ax is None:
        ax = fig.add_subplot(1, 1, 1)
    if log_scale:
        mesh = ax.pcolormesh(A1, A2, np.log10(np.fmax(vals, D_MAP_FLOOR)), shading="auto", cmap="viridis")
        fig.colorbar(mesh, ax=ax, label=f"log₁₀ D (units D₀), clipped at {D_MAP_FLOOR:g}")
    else:
        mesh = ax.pcolormesh(A1, A2, vals, shading="auto", cmap="viridis")
        fig.colorbar(mesh, ax=ax, label="D (units D₀)")
    levels = np.array([1e-2, 1e-1, 1.0, 10.0])
    cs = ax.contour(A1, A2, vals, levels=levels[(levels > np.nanmin(vals)) & (levels < np.nanmax(vals))], colors="white", linewidths=0.6)
    ax.clabel(cs, fmt="%g", fontsize=7)
    ax.plot([0.0], [0.0], "x", color="red", ms=9, mew=2, label="D = 0 (straight shape)")
    rest = params.rest_angles_rad
    ax.plot([rest[0]], [rest[1]], "o", color="white", mec="black", ms=6, label=f"rest shape (0, {rest[1]:.3g})")
    for k, sol in enumerate(solutions):
        ax.plot(sol.Z[:, 3], sol.Z[:, 4], "-", lw=1.2, label=getattr(sol, "status", f"solution {k}"))
    ax.set_xlim(-math.pi, math.pi)
    ax.set_ylim(-math.pi, math.pi)
    ax.set_aspect("equal")
    ax.set_xlabel("α₁ (rad)")
    ax.set_ylabel("α₂ (rad)")
    ax.set_title("D(α₁, α₂) on (−π, π)²", fontsize=10)
    ax.legend(loc="lower left", fontsize=7, framealpha=0.85)
    return fig


def _positive_int(name: str, value: Any) -> int:
    """``value`` as an int, or a ValueError naming it unless it is a positive integer."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _frame_image(canvas: FigureCanvasAgg) -> Image.Image:
    """The canvas's last drawing as a Pillow image of its own (the canvas's buffer is reused by
    the next draw): an opaque frame as a palette image (GIF_QUANTIZE, GIF_COLOURS), a frame
    with transparency as RGBA for Pillow to convert, as matplotlib's PillowWriter hands it."""
    rgba = np.asarray(canvas.buffer_rgba())
    im = Image.frombuffer("RGBA", (rgba.shape[1], rgba.shape[0]), rgba.tobytes(), "raw", "RGBA", 0, 1)
    if im.getextrema()[3][0] < OPAQUE_ALPHA:
        return im
    return im.convert("RGB").quantize(GIF_COLOURS, method=GIF_QUANTIZE)


def _blit(canvas: FigureCanvasAgg, background: Any, artists: Sequence[Artist]) -> None:
    """The background restored and ``artists`` drawn over it in matplotlib's order (zorder,
    then the order given), as a full draw would stack them."""
    canvas.restore_region(background)
    renderer = canvas.get_renderer()
    for artist in sorted(artists, key=lambda a: a.get_zorder()):
        artist.draw(renderer)


def _changed_artists(update: Callable[[int], Any], k: int) -> list[Artist]:
    """``update(k)``'s artists (blitting needs them), or a ValueError saying so."""
    returned = update(k)
    artists = [] if returned is None else list(returned)
    if not artists or not all(isinstance(a, Artist) for a in artists):
        raise ValueError(f"with blit=True, update({k}) must return the artists it changed, got {returned!r}")
    return artists


def write_gif(fig: Figure, update: Callable[[int], Any], n_frames: int, path_gif: str | os.PathLike, fps: int, dpi: int,
              blit: bool = False) -> None:
    """Write ``n_frames`` frames of ``fig`` as a GIF that loops forever, each frame drawn once.

    ``update(k)`` sets the figure's artists for frame k (k = 0 … n_frames − 1). Without
    ``blit`` the whole figure is then drawn once per frame. With ``blit``, ``update(k)``
    returns the artists it changed (or created): everything else (axes, ticks, labels) is
    drawn once for all frames, after ``update(0)`` with those artists left out, and each
    frame draws only its artists over that background. The frames are drawn by Agg at
    ``dpi`` (pixels per inch: the GIF is the figure's size in inches × dpi) and written by
    Pillow with a frame duration of 1000/fps ms (whole ms), as matplotlib's PillowWriter
    does, without its second draw of each frame. The figure's own dpi is restored afterwards,
    and the last frame's artists are left as ordinary (not animated) artists.
    """
    n_frames, fps, dpi = _positive_int("n_frames", n_frames), _positive_int("fps", fps), _positive_int("dpi", dpi)
    canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    dpi_before = fig.dpi
    frames: list[Image.Image] = []
    artists: list[Artist] = []
    try:
        fig.set_dpi(dpi)
        background = None
        for k in range(n_frames):
            if not blit:
                update(k)
                canvas.draw()
            else:
                artists = _changed_artists(update, k)
                for artist in artists:
                    artist.set_animated(True)
                if background is None:
                    canvas.draw()
                    background = canvas.copy_from_bbox(fig.bbox)
                _blit(canvas, background, artists)
            frames.append(_frame_image(canvas))
    finally:
        fig.set_dpi(dpi_before)
        for artist in artists:
            artist.set_animated(False)
    frames[0].save(os.fspath(path_gif), format="GIF", save_all=True, append_images=frames[1:],
                   duration=int(MS_PER_S / fps), loop=GIF_LOOP_FOREVER)


def animate(
    sol: Any,
    path_gif: str | os.PathLike,
    n_frames: int = 60,
    fps: int = 15,
    dpi: int = 80,
) -> Figure:
    """Write a GIF of the swimmer moving along its path (:func:`write_gif`: each frame drawn once).

    Each frame shows the reference done (solid) and to come (dotted) and the swimmer
    at that time. The axes (limits, labels, ticks) are set once; each frame replaces only
    the lines and the title. Returns the Figure used for the frames.
    """
    for name, value in (("n_frames", n_frames), ("fps", fps), ("dpi", dpi)):
        _positive_int(name, value)
    fig, ax = plt.subplots(figsize=(5.0, 4.0))
    path = sol.path
    # fixed limits: everything that will be drawn
    pts = joint_positions(sol.params, sol.Z).reshape(-1, 2)
    if path is not None:
        pts = np.vstack([pts, path.sample(np.linspace(0.0, sol.horizon_s, DENSE_PATH_POINTS))])
    rs = getattr(sol, "resim", None)
    if rs is not None:
        pts = np.vstack([pts, rs.Z[np.all(np.isfinite(rs.Z), axis=1), :2]])
    note = verdict_note(sol)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = 0.05 * float(np.max(hi - lo)) + 1e-9
    times = np.linspace(float(sol.t[0]), float(sol.t[-1]), int(n_frames))
    Zs = sol.sample(times)
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x (μm)")
    ax.set_ylabel("y (μm)")

    def frame(k: int) -> list[Artist]:
        for line in list(ax.lines):
            line.remove()
        _draw_reference(ax, sol, float(times[k]), path)
        _draw_resim(ax, sol, float(times[k]))
        _draw_swimmer(ax, sol.params, Zs[k])
        title = ax.set_title(f"t = {times[k]:.3e} s" + (f"\n{note}" if note else ""), fontsize=9)
        return [*ax.lines, title]

    write_gif(fig, frame, int(n_frames), path_gif, int(fps), int(dpi), blit=True)
    return fig


__all__ = ["snapshots", "timeseries", "D_map", "animate", "write_gif", "verdict_note"]
