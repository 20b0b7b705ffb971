"""results/README.md: one table over all saved scenario summaries."""

from __future__ import annotations

import json
import os
from pathlib import Path as FsPath
from typing import Any

from ocp.files import atomic_write_text
from scenarios.longrange.report import is_longrange_summary, longrange_section
from scenarios.sweep.report import readme_section as sweeps_readme_section


def _f(v: Any, fmt: str = ".4g") -> str:
    return "–" if v is None else format(float(v), fmt)


def _verdict(s: dict[str, Any], oc: dict[str, Any]) -> str:
    """The verdict cell: the run's status, with the re-simulation's deviation when unverified."""
    status = s.get("status", "–")
    if status == "unverified" and oc.get("resim_error_um") is not None:
        return f"**unverified** ({_f(oc['resim_error_um'], '.3g')} μm)"
    if status == "ocp_failed":
        return "**solver failed**"
    return str(status)


def scenario_summaries(out_root: FsPath) -> list[tuple[str, dict[str, Any]]]:
    """(name, summary) of every ``OUT/NAME/summary.json`` of a scenario run, by name."""
    found = []
    for summary_path in sorted(FsPath(out_root).glob("*/summary.json")):
        s = json.loads(summary_path.read_text(encoding="utf-8"))
        if "methods" in s:  # not a scenario run otherwise (e.g. controllability/)
            found.append((summary_path.parent.name, s))
    return found


def results_table(out_root: FsPath) -> str:
    """Markdown table of every ``OUT/NAME/summary.json``."""
    rows = [
        "| scenario | verdict | explicit | t_end (s) | E explicit (mT² s) | max\\|H\\| explicit (mT) | ocp status | iter | "
        "objective | E ocp (mT² s) | max\\|H\\| ocp (mT) | max err (μm) | min D | re-sim err (μm) | open-loop growth | wall (s) |",
        "|" + "---|" * 16,
    ]
    for name, s in scenario_summaries(out_root):
        if is_longrange_summary(s):  # in their own table (scenarios/longrange/report.py)
            continue
        ex = s.get("methods", {}).get("explicit", {})
        oc = s.get("methods", {}).get("ocp", {})
        rows.append(
            f"| [{name}]({name}/) | {_verdict(s, oc)} | {ex.get('status', '–')} | {_f(ex.get('t_end_s'))} | "
            f"{_f(ex.get('energy_mT2_s'))} | {_f(ex.get('max_field_mT'))} | {oc.get('status', '–')} | "
            f"{oc.get('iterations', '–')} | {_f(oc.get('objective'), '.8g')} | {_f(oc.get('energy_mT2_s'))} | "
            f"{_f(oc.get('max_field_mT'))} | {_f(oc.get('max_tracking_error_um'))} | {_f(oc.get('min_D'))} | "
            f"{_f(oc.get('resim_error_um'), '.2e')} | {_f(oc.get('open_loop_growth'), '.3g')} | "
            f"{_f(oc.get('wall_time_s'), '.3g')} |"
        )
    return "\n".join(rows) + "\n"


def write_results_readme(out_root: FsPath) -> FsPath:
    """Write ``OUT/README.md`` (atomically) and return its path; a ValueError (one line)
    when ``out_root`` is missing, holds no scenario summary, or cannot be written."""
    root = FsPath(out_root)
    if not root.is_dir():
        raise ValueError(f"--out {str(root)!r} is not an existing folder (run `python -m scenarios solve` into it first)")
    if not scenario_summaries(root):
        raise ValueError(f"--out {str(root)!r} holds no scenario results (no NAME/summary.json with methods)")
    if not os.access(root, os.W_OK | os.X_OK):
        raise ValueError(f"--out {str(root)!r} is not writable")
    text = (
        "# Results\n\n"
        "Written by `make results` (do not edit by hand). One folder per scenario: `summary.json`, "
        "`explicit.csv` and `ocp.csv` (t in s, x and y in μm, angles in rad, fields in mT; the field "
        "row at t_k is applied on [t_k, t_{k+1})), `ocp_resim.csv` (the optimal fields re-simulated with "
        "CVODES, same columns), figures (the re-simulated tracked point in red beside the plan) and "
        "`swimmer.gif`. *verdict*: `verified` when the re-simulated trajectory stays within 1e-3 ℓ of the "
        "plan (and, in tube mode, within ε + 1e-3 ℓ of the path; in point mode, ends within 1e-3 ℓ of the "
        "target), else `unverified` (with the largest deviation) or `solver failed`. E is the field energy "
        "∫|H|² dt; *max err* is the largest distance of the planned tracked point from the reference; "
        "*re-sim err* is the largest distance between the plan and its re-simulation; *open-loop growth* "
        "is the largest factor by which a small state error grows along the plan (above 10 the plan cannot "
        "be executed open loop); min D in units D₀ = (M₁/(ηℓ²))². The explicit method stops where exact "
        "tracking breaks down (alignment D → 0, folding |α| → π, or a field bound).\n\n"
        + results_table(root)
        + longrange_section(scenario_summaries(root))
        + sweeps_readme_section(root)
        + "\nAlso here: `controllability/` (`python -m scenarios controllability`: Kalman test, "
        "minimum-energy steering of the linearisation, its check on the nonlinear model), "
        "`line/compare/` and `circle/compare/` (`python -m scenarios compare NAME`: exact tracking "
        "against the optimal-control modes and the energy against the tube radius), `gaits/` "
        "(`python -m scenarios gaits`: gait libraries, the sinusoid baseline, speed against Hmax), "
        "`execution/` (`python -m scenarios execute`: plans executed open loop, with TVLQR and with "
        "MPC on perturbed, noisy swimmers; its own README), `sweeps/` (`python -m scenarios sweep`: "
        "the α0 and gait-speed studies; its own README), and `benchmark*.json`, written by `make bench`.\n"
    )
    path = root / "README.md"
    try:
        atomic_write_text(path, text)
    except OSError as err:
        raise ValueError(f"--out {str(root)!r}: cannot write README.md ({err.strerror or err})") from None
    return path
