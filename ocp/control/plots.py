"""Figures of the execution study: the executed trajectories per method over the path and its
2ε band (:func:`fan_figure`), and the distributions of the errors and of the energy overhead
(:func:`errors_figure`). Each returns a matplotlib Figure (never shown, never saved here).

Units: μm, %; rows are the study's (:func:`ocp.control.study.draw_row`).
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from ocp.control.study import TUBE_FACTOR
from ocp.paths import Path
from ocp.solution import Solution

METHOD_COLOURS: Mapping[str, str] = MappingProxyType({"open_loop": "tab:red", "open_loop_body": "tab:orange", "tvlqr": "tab:green", "mpc": "tab:purple"})
"""The colour of each method in the figures."""
PATH_SAMPLES: int = 600
"""Points of the path drawn in the fan figure."""
FAN_PANEL_IN: float = 4.6
"""Width and height of one method's panel of the fan figure (inches)."""


def draws_label(n: dict[str, int]) -> str:
    """"100 draws per method", or the draws of each method where they differ."""
    if len(set(n.values())) == 1:
        return f"{next(iter(n.values()))} draws per method"
    return ", ".join(f"{m} {k} draws" for m, k in n.items())


def tube_band(ax: Any, p: np.ndarray, r: float) -> None:
    """Shade the band of half-width r around the polyline p (μm)."""
    d = np.gradient(p, axis=0)
    n = np.column_stack([-d[:, 1], d[:, 0]])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    left, right = p + r * n, p - r * n
    poly = np.vstack([left, right[::-1]])
    ax.fill(poly[:, 0], poly[:, 1], color="0.6", alpha=0.25, lw=0, zorder=0)


def fan_figure(name: str, path: Path, T_s: float, plan: Solution, fans: dict[str, list[np.ndarray]],
               success: dict[str, list[bool]], eps_um: float) -> Figure:
    """Executed trajectories per method (green: within 2ε throughout, red: not) over the path
    (blue), its 2ε band (grey) and the plan (black dashed); ``fans``: per method, each draw's
    (t, x, y) rows."""
    methods = list(fans)
    fig, axes = plt.subplots(1, len(methods), figsize=(FAN_PANEL_IN * len(methods), FAN_PANEL_IN), squeeze=False)
    p = path.sample(np.linspace(0.0, T_s, PATH_SAMPLES))
    for ax, m in zip(axes[0], methods):
        ax.plot(p[:, 0], p[:, 1], "-", color="tab:blue", lw=1.5, label="path", zorder=5)
        for tr, ok in zip(fans[m], success[m]):
            ax.plot(tr[:, 1], tr[:, 2], "-", color="tab:green" if ok else "tab:red", lw=0.5, alpha=0.35)
        ax.plot(plan.Z[:, 0], plan.Z[:, 1], "--", color="black", lw=1.0, label="plan", zorder=6)
        tube_band(ax, p, TUBE_FACTOR * eps_um)
        ax.set_title(f"{m}: {sum(success[m])}/{len(success[m])} within 2ε", fontsize=10)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("x (μm)")
        ax.set_ylabel("y (μm)")
        ax.grid(True, lw=0.3, alpha=0.5)
        span = np.ptp(p, axis=0).max() + 4 * TUBE_FACTOR * eps_um
        c = 0.5 * (p.max(axis=0) + p.min(axis=0))
        ax.set_xlim(c[0] - span / 2, c[0] + span / 2)
        ax.set_ylim(c[1] - span / 2, c[1] + span / 2)
    axes[0][0].legend(loc="best", fontsize=8)
    fig.suptitle(f"{name}: executed trajectories ({draws_label({m: len(v) for m, v in success.items()})}; "
                 f"grey: 2ε = {TUBE_FACTOR * eps_um:g} μm band)", fontsize=10)
    fig.tight_layout()
    return fig


def errors_figure(name: str, rows: dict[str, list[dict[str, Any]]], eps_um: float) -> Figure:
    """Empirical distributions of the largest and the final tracking error per method, and
    of the energy overhead over the plan."""
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.3))
    for m, rs in rows.items():
        col = METHOD_COLOURS.get(m, None)
        for ax, key in zip(axes[:2], ("max_error_um", "final_error_um")):
            x = np.sort(np.array([r[key] for r in rs], dtype=float))
            x = np.where(np.isfinite(x), x, np.nan)
            y = np.arange(1, x.size + 1) / x.size
            ax.step(x, y, where="post", color=col, label=m)
        e = np.array([r["energy_overhead"] for r in rs], dtype=float)
        e = np.sort(e[np.isfinite(e)])
        if e.size:
            axes[2].step(100 * e, np.arange(1, e.size + 1) / len(rs), where="post", color=col, label=m)
    for ax, title in zip(axes[:2], ("largest distance from the path", "distance from the path at T")):
        ax.axvline(TUBE_FACTOR * eps_um, color="0.3", ls="--", lw=1, label="2ε")
        ax.set_xscale("log")
        ax.set_xlabel(f"{title} (μm)")
        ax.set_ylabel("fraction of draws ≤ x")
        ax.grid(True, lw=0.3, alpha=0.5)
    axes[2].set_xlabel("energy overhead over the plan (%), completed draws")
    axes[2].set_ylabel("fraction of draws ≤ x")
    axes[2].grid(True, lw=0.3, alpha=0.5)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{name}: error and energy distributions ({draws_label({m: len(v) for m, v in rows.items()})})", fontsize=10)
    fig.tight_layout()
    return fig


__all__ = ["METHOD_COLOURS", "draws_label", "errors_figure", "fan_figure", "tube_band"]
