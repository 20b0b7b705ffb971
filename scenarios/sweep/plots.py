"""A sweep's figure and its best cells, from its table.

The figure metric is that of the last kind of the sweep that has one (``ocp``: the field
energy ∫|H|² dt in mT²·s); a cell counts as a result when its ``cell_status`` is "ok" and
the kind's ``ok`` columns are all true (``explicit`` and ``ocp``: the Solution's verdict,
``verified``: it converged and its fields, re-simulated, do what it claims). Axes whose values are not all numbers (the scenario, a list-valued axis) make
categories, one line or one panel each; one numeric axis gives lines (metric, peak field,
min D, or the kind's own panels, and, when computed, the Kalman σ₂ against it), two give
heatmaps, or lines (one per value of one axis, against the other) when the sweep file's
``[figure]`` says so. The best cell is the least metric, or the largest for kinds that
maximise it (``CellKind.maximise``: the gait speed). Angles (keys ending in ``_rad``) are
drawn in degrees.
"""

from __future__ import annotations

import math
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from ocp.plots import FigureNotApplicable
from scenarios.sweep.cells import CELL_OK, CellKind
from scenarios.sweep.spec import SCENARIO_AXIS, SweepSpec

PANEL_W_IN: float = 7.5
PANEL_H_IN: float = 2.4
"""Size of one panel of the line figure (inches)."""


def metric_kind(spec: SweepSpec) -> CellKind | None:
    """The kind whose metric the figure shows (the last one that has a metric)."""
    for kind in reversed(spec.kinds):
        if kind.metric:
            return kind
    return None


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def split_axes(spec: SweepSpec) -> tuple[list[str], list[str]]:
    """(category axes, numeric axes) of the sweep; a single-valued axis is neither."""
    cats = [SCENARIO_AXIS] if len(spec.bases) > 1 else []
    nums = []
    for a in spec.axes:
        if len(a.values) < 2:
            continue
        (nums if all(_is_number(v) for v in a.values) else cats).append(a.key)
    return cats, nums


def ok_mask(kind: CellKind, df: pd.DataFrame) -> pd.Series:
    """Rows that are results of ``kind`` (see the module docstring)."""
    ok = df["cell_status"] == CELL_OK
    for col in kind.ok:
        ok &= df[f"{kind.name}.{col}"].fillna(False).astype(bool)
    return ok


def _label(key: str, v: Any) -> str:
    if isinstance(v, str):
        return v
    if key.endswith("_rad") and _is_number(v):
        return f"{key.removesuffix('_rad')} {math.degrees(float(v)):.4g}°"
    return f"{key} {v:.4g}" if _is_number(v) else f"{key} {v}"


def _category(df: pd.DataFrame, cats: list[str]) -> pd.Series:
    if not cats:
        return pd.Series(["all"] * len(df), index=df.index)
    return df[cats].apply(lambda r: " ".join(_label(k, r[k]) for k in cats), axis=1)


def _best(kind: CellKind, values: pd.Series) -> Any:
    """Index of the best value: the largest for a kind that maximises its metric, else the least."""
    v = values.astype(float)
    return v.idxmax() if kind.maximise else v.idxmin()


def _best_word(kind: CellKind) -> str:
    return "largest" if kind.maximise else "least"


def _scale(key: str) -> tuple[float, str]:
    return (180.0 / math.pi, f"{key} (shown in degrees)") if key.endswith("_rad") else (1.0, key)


def _axis_values(row: pd.Series, keys: list[str]) -> dict[str, Any]:
    out = {}
    for k in keys:
        v = row[k]
        out[k] = v.tolist() if hasattr(v, "tolist") else v
    return out


def best_cells(spec: SweepSpec, df: pd.DataFrame) -> dict[str, Any]:
    """Per category (and per line of the figure, when the sweep file's [figure] draws lines):
    the best cell among the results, and how many cells are not results."""
    kind = metric_kind(spec)
    if kind is None or df.empty:
        return {}
    cats, nums = split_axes(spec)
    if spec.figure.lines in nums:
        cats, nums = [*cats, spec.figure.lines], [n for n in nums if n != spec.figure.lines]
    col = f"{kind.name}.{kind.metric}"
    ok = ok_mask(kind, df)
    cat = _category(df, cats)
    out: dict[str, Any] = {}
    for label in dict.fromkeys(cat):
        sel = cat == label
        good = df[sel & ok & df[col].notna()]
        entry: dict[str, Any] = {"cells": int(sel.sum()), "results": int(len(good)), "not_results": int((sel & ~ok).sum())}
        if len(good):
            best = good.loc[_best(kind, good[col])]
            entry.update({"metric": col, "best": _best_word(kind), "value": float(best[col]), "key": str(best["key"]),
                          **_axis_values(best, nums)})
        out[label] = entry
    return out


def kalman_agreement(spec: SweepSpec, df: pd.DataFrame) -> dict[str, Any]:
    """Per category, whether the Kalman σ₂ predicts the metric: Spearman's rank correlation
    of σ₂ with the metric over the results, and where each is best (needs the kalman kind
    and one numeric axis)."""
    kind = metric_kind(spec)
    cats, nums = split_axes(spec)
    if kind is None or "kalman.sigma2" not in df or len(nums) != 1 or df.empty:
        return {}
    col, axis = f"{kind.name}.{kind.metric}", nums[0]
    ok = ok_mask(kind, df)
    cat = _category(df, cats)
    out: dict[str, Any] = {}
    for label in dict.fromkeys(cat):
        good = df[(cat == label) & ok & df[col].notna()]
        if len(good) < 3:
            continue
        rho = good[col].astype(float).corr(good["kalman.sigma2"].astype(float), method="spearman")
        out[label] = {
            "spearman_metric_vs_sigma2": float(rho),
            f"{axis} of {_best_word(kind)} metric": float(good.loc[_best(kind, good[col]), axis]),
            f"{axis} of largest sigma2": float(good.loc[good["kalman.sigma2"].astype(float).idxmax(), axis]),
        }
    return out


def sweep_figure(spec: SweepSpec, df: pd.DataFrame) -> Figure:
    """The sweep's figure (saved as sweep.png by the run); FigureNotApplicable when its axes
    have none (no kind with a metric, no numeric axis, or more than two)."""
    kind = metric_kind(spec)
    cats, nums = split_axes(spec)
    if kind is None:
        raise FigureNotApplicable("no kind of the sweep has a metric to draw")
    if not 1 <= len(nums) <= 2:
        raise FigureNotApplicable(f"{len(nums)} numeric axes with two or more values (a figure needs 1 or 2)")
    if len(nums) == 2 and spec.figure.x in nums and spec.figure.lines in nums:
        return line_figure(spec, df, kind, [*cats, spec.figure.lines], spec.figure.x, log_x=spec.figure.log_x)
    if len(nums) == 1:
        return line_figure(spec, df, kind, cats, nums[0])
    return heatmap_figure(spec, df, kind, cats, nums)


def line_figure(spec: SweepSpec, df: pd.DataFrame, kind: CellKind, cats: list[str], axis: str, log_x: bool = False) -> Figure:
    """Metric and the kind's panels (peak field, min D by default; and Kalman σ₂) against
    the numeric axis ``axis``, one line per category (``cats``: axis keys)."""
    panels = [(kind.metric, True), *kind.panels]
    panels = [(f"{kind.name}.{c}", log) for c, log in panels if f"{kind.name}.{c}" in df]
    if "kalman.sigma2" in df:
        panels.append(("kalman.sigma2", False))
    fig, axes = plt.subplots(len(panels), 1, figsize=(PANEL_W_IN, PANEL_H_IN * len(panels)), sharex=True, squeeze=False)
    axes = axes[:, 0]
    scale, xlabel = _scale(axis)
    ok = ok_mask(kind, df)
    cat = _category(df, cats)
    metric = f"{kind.name}.{kind.metric}"
    for i, label in enumerate(dict.fromkeys(cat)):
        colour = f"C{i}"
        sel = (cat == label).to_numpy()
        sub = df[sel].sort_values(axis)
        sub_ok = ok[sel].loc[sub.index]
        x = sub[axis].astype(float).to_numpy() * scale
        for ax, (col, _) in zip(axes, panels):
            y = sub[col].astype(float).to_numpy()
            if col == "kalman.sigma2":  # drawn once, over every row (it depends on the swimmer only)
                continue
            yo = np.where(sub_ok.to_numpy(), y, np.nan)
            ax.plot(x, yo, ".-", color=colour, lw=1, label=label if col == metric else None)
            bad = ~sub_ok.to_numpy() & np.isfinite(y)
            if np.any(bad):
                ax.plot(x[bad], y[bad], "x", color=colour, ms=7, mew=1.5)
        good = sub[sub_ok & sub[metric].notna()]
        if len(good):
            b = good.loc[_best(kind, good[metric])]
            axes[0].plot(float(b[axis]) * scale, float(b[metric]), "*", color=colour, ms=14, mec="k", zorder=5)
    if panels[-1][0] == "kalman.sigma2":
        sig = df[[axis, "kalman.sigma2"]].astype(float).dropna().groupby(axis)["kalman.sigma2"].mean()
        axes[-1].plot(sig.index.to_numpy() * scale, sig.to_numpy(), "k.-", lw=1)
    for ax, (col, log) in zip(axes, panels):
        vals = df[col].astype(float)
        if log and (vals > 0).any():
            ax.set_yscale("log")
        if log_x:
            ax.set_xscale("log")
        ax.set_ylabel(_ylabel(col), fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=2)
    axes[0].set_title(  # two lines: one is wider than the figure
        f"sweep {spec.name}: star = {_best_word(kind)} {kind.name} {_ylabel(metric).partition(': ')[2].split(' (')[0]} "
        f"per {', '.join(cats) or 'sweep'}\nx = not verified (solver failed or re-simulation disagrees)",
        fontsize=9,
    )
    axes[-1].set_xlabel(xlabel)
    fig.tight_layout()
    return fig


def heatmap_figure(spec: SweepSpec, df: pd.DataFrame, kind: CellKind, cats: list[str], nums: list[str]) -> Figure:
    """log10 of the metric over the two numeric axes, one panel per category."""
    metric = f"{kind.name}.{kind.metric}"
    cat = _category(df, cats)
    labels = list(dict.fromkeys(cat))
    fig, axes = plt.subplots(1, len(labels), figsize=(4.8 * len(labels), 4.0), squeeze=False)
    ok = ok_mask(kind, df)
    (sx, lx), (sy, ly) = _scale(nums[0]), _scale(nums[1])
    for ax, label in zip(axes[0], labels):
        sub = df[cat == label]
        xs = sorted(sub[nums[0]].astype(float).unique())
        ys = sorted(sub[nums[1]].astype(float).unique())
        Z = np.full((len(ys), len(xs)), np.nan)
        for idx, r in sub.iterrows():
            if ok[idx] and np.isfinite(r[metric]) and r[metric] > 0:
                Z[ys.index(float(r[nums[1]])), xs.index(float(r[nums[0]]))] = math.log10(float(r[metric]))
        im = ax.imshow(Z, origin="lower", aspect="auto", cmap="viridis")
        ax.set_xticks(range(len(xs)), [f"{v * sx:.3g}" for v in xs], fontsize=7, rotation=45)
        ax.set_yticks(range(len(ys)), [f"{v * sy:.3g}" for v in ys], fontsize=7)
        if np.any(np.isfinite(Z)):
            j, i = np.unravel_index(np.nanargmax(Z) if kind.maximise else np.nanargmin(Z), Z.shape)
            ax.plot(i, j, "*", color="w", ms=14, mec="k")
        ax.set_xlabel(lx)
        ax.set_ylabel(ly)
        ax.set_title(f"{label}: log10 {metric}", fontsize=9)
        fig.colorbar(im, ax=ax, fraction=0.046)
    fig.suptitle(f"sweep {spec.name}: star = {_best_word(kind)}; blank = not a result", fontsize=9)
    fig.tight_layout()
    return fig


def _ylabel(col: str) -> str:
    units = {
        "energy_mT2_s": "energy ∫|H|² dt (mT² s)",
        "max_field_mT": "max |H| (mT)",
        "min_D": "min D (D₀)",
        "sigma2": "Kalman σ₂ of Π₂K",
        "speed_um_per_s": "speed (μm/s)",
        "period_s": "period (s)",
        "energy_per_distance_mT2_s_per_um": "energy per distance (mT² s/μm)",
    }
    kind, _, name = col.partition(".")
    return f"{kind}: {units.get(name, name)}"
