"""The sweeps' section of ``results/README.md``: per sweep, how complete it is and its best
cells, read from ``OUT/sweeps/NAME/sweep.json`` (written by :func:`scenarios.sweep.run.run_sweep`)."""

from __future__ import annotations

import json
import math
from pathlib import Path as FsPath
from typing import Any

from scenarios.sweep.run import SWEEP_JSON, SWEEPS_DIR

BEST_KEYS: frozenset[str] = frozenset({"cells", "results", "not_results", "metric", "best", "value", "key"})
"""Entries of a best cell that are not axis values."""


def _axis_text(key: str, value: Any) -> str:
    if key.endswith("_rad") and isinstance(value, (int, float)):
        return f"{key.removesuffix('_rad')} = {math.degrees(value):.4g}°"
    return f"{key} = {value:.4g}" if isinstance(value, (int, float)) else f"{key} = {value}"


def _rows(meta: dict[str, Any]) -> list[str]:
    kalman = meta.get("kalman_vs_metric") or {}
    out = []
    for label, b in (meta.get("best") or {}).items():
        at = ", ".join(_axis_text(k, v) for k, v in b.items() if k not in BEST_KEYS) or "–"
        best = f"{b['value']:.4g} ({b.get('best', 'least')} {b['metric']})" if "value" in b else "no result"
        k = kalman.get(label, {})
        rho = k.get("spearman_metric_vs_sigma2")
        peak = ", ".join(_axis_text(a.removesuffix(" of largest sigma2"), v) for a, v in k.items() if a.endswith(" of largest sigma2"))
        out.append(f"| {meta['name']} | {label} | {best} | {at} | {b['results']} / {b['cells']} | "
                   f"{'–' if rho is None else f'{rho:+.2f}'} | {peak or '–'} |")
    return out


def readme_section(out_root: str | FsPath) -> str:
    """Markdown: a table of every sweep under ``out_root/sweeps`` ("" when there is none)."""
    folder = FsPath(out_root) / SWEEPS_DIR
    metas = []
    for p in sorted(folder.glob(f"*/{SWEEP_JSON}")):
        try:
            metas.append(json.loads(p.read_text(encoding="utf-8")))
        except (OSError, ValueError):
            continue
    if not metas:
        return ""
    lines = [
        "\n## Sweeps\n",
        "`python -m scenarios sweep NAME` (the findings in `sweeps/README.md`). Per sweep and category, the best "
        "cell among the results (a cell is a result when its solution or gait is verified by re-simulation), "
        "how many cells are results, and, where the sweep computes the Kalman σ₂, Spearman's rank correlation "
        "of the metric with σ₂ over the results and where σ₂ is largest (σ₂ predicts the best cell only if "
        "that is where the best cell is).\n",
        " ".join(f"{m['name']}: {m.get('cells_with_row', '?')} of {m.get('n_cells', '?')} cells ({m.get('status', '?')})."
                 for m in metas) + "\n",
        "| sweep | category | best | at | results / cells | Spearman (metric, σ₂) | σ₂ largest at |",
        "|---|---|---|---|---|---|---|",
    ]
    for m in metas:
        lines += _rows(m)
    return "\n".join(lines) + "\n"


__all__ = ["readme_section"]
