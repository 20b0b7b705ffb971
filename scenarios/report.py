"""results/README.md: one table over all saved scenario summaries."""

from __future__ import annotations

import json
from pathlib import Path as FsPath
from typing import Any

from ocp.files import atomic_write_text


def _f(v: Any, fmt: str = ".4g") -> str:
    return "–" if v is None else format(float(v), fmt)


def results_table(out_root: FsPath) -> str:
    """Markdown table of every ``OUT/NAME/summary.json``."""
    rows = [
        "| scenario | explicit | t_end (s) | E explicit (mT² s) | max\\|H\\| explicit (mT) | ocp status | iter | "
        "objective | E ocp (mT² s) | max\\|H\\| ocp (mT) | max err (μm) | min D | re-sim err (μm) | wall (s) |",
        "|" + "---|" * 14,
    ]
    for summary_path in sorted(out_root.glob("*/summary.json")):
        s = json.loads(summary_path.read_text(encoding="utf-8"))
        if "methods" not in s:  # not a scenario run (e.g. controllability/)
            continue
        ex = s.get("methods", {}).get("explicit", {})
        oc = s.get("methods", {}).get("ocp", {})
        rows.append(
            f"| [{summary_path.parent.name}]({summary_path.parent.name}/) | {ex.get('status', '–')} | {_f(ex.get('t_end_s'))} | "
            f"{_f(ex.get('energy_mT2_s'))} | {_f(ex.get('max_field_mT'))} | {oc.get('status', '–')} | "
            f"{oc.get('iterations', '–')} | {_f(oc.get('objective'), '.8g')} | {_f(oc.get('energy_mT2_s'))} | "
            f"{_f(oc.get('max_field_mT'))} | {_f(oc.get('max_tracking_error_um'))} | {_f(oc.get('min_D'))} | "
            f"{_f(oc.get('resim_error_um'), '.2e')} | {_f(oc.get('wall_time_s'), '.3g')} |"
        )
    return "\n".join(rows) + "\n"


def write_results_readme(out_root: FsPath) -> FsPath:
    """Write ``OUT/README.md`` (atomically) and return its path."""
    text = (
        "# Results\n\n"
        "Written by `make results` (do not edit by hand). One folder per scenario: `summary.json`, "
        "`explicit.csv` and `ocp.csv` (t in s, x and y in μm, angles in rad, fields in mT; the field "
        "row at t_k is applied on [t_k, t_{k+1})), figures and `swimmer.gif`. E is the field energy "
        "∫|H|² dt; *max err* is the largest distance of the tracked point from the reference; *re-sim err* "
        "is the largest distance between the collocation trajectory and the optimal fields re-simulated "
        "with CVODES; min D in units D₀ = (M₁/(ηℓ²))². The explicit method stops where exact tracking "
        "breaks down (alignment D → 0, folding |α| → π, or a field bound).\n\n"
        + results_table(out_root)
        + "\nAlso here: `controllability/` (`python -m scenarios controllability`: Kalman test, "
        "minimum-energy steering of the linearisation, its check on the nonlinear model), "
        "`line/compare/` and `circle/compare/` (`python -m scenarios compare NAME`: exact tracking "
        "against the optimal-control modes and the energy against the tube radius), and "
        "`benchmark.json`, written by `make bench`.\n"
    )
    path = out_root / "README.md"
    atomic_write_text(path, text)
    return path
