"""Per-method statistics of the execution study: success fractions with their Wilson interval,
quantiles of the errors and the energy overhead, times, MPC re-plan figures.

A row is one draw (:func:`ocp.control.study.draw_row`); units are the rows' (μm, mT²·s, s).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

WILSON_Z: float = 1.959963984540054
"""z of a two-sided 95 % normal interval (Wilson interval of a success fraction)."""
QUANTILES: tuple[tuple[str, float], ...] = (("median", 50.0), ("p90", 90.0))
"""The percentiles reported for every distribution (name, percent)."""


def wilson_interval(k: int, n: int, z: float = WILSON_Z) -> tuple[float, float]:
    """95 % Wilson score interval of a success fraction k/n."""
    if n == 0:
        return (float("nan"), float("nan"))
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


def quantiles(x: np.ndarray) -> dict[str, float]:
    """Median and p90 (over all values when all are finite, else over the finite ones), the
    largest value and the mean of the finite ones, and how many are finite."""
    x = np.asarray(x, dtype=float)
    finite = x[np.isfinite(x)]
    out: dict[str, float] = {"n_finite": int(finite.size)}
    for name, q in QUANTILES:
        if x.size and finite.size == x.size:
            out[name] = float(np.percentile(x, q))
        else:
            out[name] = float(np.percentile(finite, q)) if finite.size else float("nan")
    out["max"] = float(np.max(x)) if x.size else float("nan")
    out["mean_finite"] = float(np.mean(finite)) if finite.size else float("nan")
    return out


def replan_summary(rows: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The MPC re-plans of the rows: count, accepted, statuses, times and iterations (None
    when there were none)."""
    recs = [rec for r in rows for rec in r.get("_replan_records", [])]
    if not recs:
        return None
    return {
        "count": len(recs),
        "accepted": int(sum(r["accepted"] for r in recs)),
        "statuses": {s: sum(r["status"] == s for r in recs) for s in sorted({r["status"] for r in recs})},
        "cpu_s": quantiles(np.array([r["cpu_s"] for r in recs])),
        "wall_s": quantiles(np.array([r["wall_s"] for r in recs])),
        "solve_wall_s": quantiles(np.array([r["solve_wall_s"] for r in recs])),
        "iterations": quantiles(np.array([r["iterations"] for r in recs], dtype=float)),
    }


def method_summary(rows: list[dict[str, Any]], wall_s: float, cpu_s: float) -> dict[str, Any]:
    """Per-method figures of summary.json (``wall_s``, ``cpu_s``: the method's totals)."""
    n = len(rows)
    k = sum(r["success"] for r in rows)
    lo, hi = wilson_interval(k, n)
    out = {
        "draws": n,
        "successes": k,
        "success_fraction": k / n if n else float("nan"),
        "success_wilson95": [lo, hi],
        "statuses": {s: sum(r["status"] == s for r in rows) for s in sorted({r["status"] for r in rows})},
        "max_error_um": quantiles(np.array([r["max_error_um"] for r in rows])),
        "final_error_um": quantiles(np.array([r["final_error_um"] for r in rows])),
        "max_plan_deviation_um": quantiles(np.array([r["max_plan_deviation_um"] for r in rows])),
        "energy_overhead": quantiles(np.array([r["energy_overhead"] for r in rows])),
        "saturated_fraction_mean": float(np.mean([r["saturated_fraction"] for r in rows])) if n else float("nan"),
        "wall_s_total": wall_s,
        "cpu_s_total": cpu_s,
        "draw_wall_s_mean": float(np.mean([r["wall_s"] for r in rows])) if n else float("nan"),
        "draw_cpu_s_mean": float(np.mean([r["cpu_s"] for r in rows])) if n else float("nan"),
    }
    replans = replan_summary(rows)
    if replans is not None:
        out["replans"] = replans
    return out


__all__ = ["QUANTILES", "WILSON_Z", "method_summary", "quantiles", "replan_summary", "wilson_interval"]
