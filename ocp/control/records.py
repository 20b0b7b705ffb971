"""The execution study's row files, and what a new run may reuse of a previous one.

Files (one folder per scenario; each CSV opens with a comment line saying which field columns
are held per row, in which frame: here none, the product's one file convention):

* ``draws.csv``: one row per draw and method (DRAW_COLUMNS);
* ``fan_METHOD.csv``: every draw's true tracked point, decimated (seed, t s, x μm, y μm, lab);
* ``replans.csv``: one row per MPC re-plan (REPLAN_COLUMNS), when MPC ran.

Readers accept the files with and without the comment line (older runs wrote none).

Reuse (:func:`previous_run`): the rows of the previous run in the folder are reused when it
used the same settings (besides methods, draws and workers) and its plan equals the one
solved now (KEEP_PLAN_TOL): with ``keep`` the methods this run does not repeat are kept
whole; after an interrupted run (summary status "interrupted") the draws it finished are
kept and only the missing ones run (the study resumes).
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from ocp.control.study import StudySettings
from ocp.files import to_json
from ocp.solution import Solution

DRAW_COLUMNS: tuple[str, ...] = (
    "scenario", "method", "seed", "status", "success", "max_error_um", "final_error_um",
    "max_plan_deviation_um", "energy_mT2_s", "energy_overhead", "saturated_fraction",
    "replans", "replans_accepted", "replan_cpu_mean_s", "replan_cpu_max_s", "replan_solve_wall_mean_s",
    "wall_s", "cpu_s",
)
"""Columns of draws.csv (μm, mT²·s, s)."""
REPLAN_COLUMNS: tuple[str, ...] = (
    "method", "seed", "t_s", "status", "accepted", "iterations", "wall_s", "cpu_s", "solve_wall_s", "resim_error_um",
)
"""Columns of replans.csv (one MPC re-plan per row: its time s, Ipopt's status, its costs s)."""
DRAWS_COMMENT: str = "# field held per row: none (one executed draw per row; errors in um, energy in mT^2 s, times in s)"
"""First line of draws.csv: the file convention (which field columns each row holds)."""
FAN_COMMENT: str = "# field held per row: none (true tracked point of each draw: t in s, x and y in um, lab frame)"
"""First line of fan_METHOD.csv."""
REPLANS_COMMENT: str = "# field held per row: none (one MPC re-plan per row: t in s, times in s)"
"""First line of replans.csv."""
DRAWS_FILE: str = "draws.csv"
"""The rows' file."""
REPLANS_FILE: str = "replans.csv"
"""The MPC re-plans' file."""
INTERRUPTED: str = "interrupted"
"""summary.json's status of a run stopped by Ctrl-C or SIGTERM (the one a run resumes from)."""
KEEP_PLAN_TOL: float = 1e-9
"""Largest state difference (ℓ, rad) between a re-solved plan and the kept run's plan for the
kept draws to count as executions of the same plan (Ipopt is deterministic: they agree to
round-off or not at all)."""
INT_COLUMNS: tuple[str, ...] = ("seed", "replans", "replans_accepted", "iterations")
"""Integer columns of the row files."""
STR_COLUMNS: tuple[str, ...] = ("scenario", "method", "status")
"""Text columns of the row files."""
BOOL_COLUMNS: tuple[str, ...] = ("success", "accepted")
"""Boolean columns of the row files (written 1/0)."""


def fan_file(method: str) -> str:
    """The fan file of a method."""
    return f"fan_{method}.csv"


def _fmt(v: Any) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "1" if v else "0"
    if isinstance(v, float):
        return f"{v:.9g}"
    return str(v)


def _table_text(comment: str, columns: Sequence[str], rows: Sequence[dict[str, Any]]) -> str:
    lines = [comment, ",".join(columns)]
    lines += [",".join(_fmt(r[c]) for c in columns) for r in rows]
    return "\n".join(lines) + "\n"


def draws_csv_text(rows: Sequence[dict[str, Any]]) -> str:
    """draws.csv: one line per row (9 significant digits)."""
    return _table_text(DRAWS_COMMENT, DRAW_COLUMNS, rows)


def fan_csv_text(rows: Sequence[dict[str, Any]]) -> str:
    """fan_METHOD.csv: the decimated trajectory ("_fan") of every row."""
    lines = [FAN_COMMENT, "seed,t,x,y"]
    for r in rows:
        lines += [f"{r['seed']},{t:.9g},{x:.9g},{y:.9g}" for t, x, y in r["_fan"]]
    return "\n".join(lines) + "\n"


def replans_csv_text(rows: Sequence[dict[str, Any]]) -> str:
    """replans.csv: the "_replan_records" of every row."""
    recs = [{"method": r["method"], "seed": r["seed"], **rec} for r in rows for rec in r.get("_replan_records", [])]
    return _table_text(REPLANS_COMMENT, REPLAN_COLUMNS, recs)


def _data_text(path: FsPath) -> str:
    """The file's text without its comment lines."""
    lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    return "".join(line for line in lines if not line.startswith("#"))


def _typed(rec: dict[str, str], columns: Sequence[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for c in columns:
        v = rec[c]
        if c in STR_COLUMNS:
            out[c] = v
        elif c in INT_COLUMNS:
            out[c] = int(v)
        elif c in BOOL_COLUMNS:
            out[c] = v == "1"
        else:
            out[c] = float(v)
    return out


def read_rows(folder: FsPath, methods: Sequence[str]) -> dict[str, list[dict[str, Any]]]:
    """The draws.csv rows of ``methods`` with their fans (and MPC re-plans), as a run holds them."""
    folder = FsPath(folder)
    out: dict[str, list[dict[str, Any]]] = {m: [] for m in methods}
    for rec in csv.DictReader(io.StringIO(_data_text(folder / DRAWS_FILE))):
        if rec["method"] in out:
            out[rec["method"]].append(_typed(rec, DRAW_COLUMNS))
    replans: dict[tuple[str, int], list[dict[str, Any]]] = {}
    if (folder / REPLANS_FILE).is_file():
        for rec in csv.DictReader(io.StringIO(_data_text(folder / REPLANS_FILE))):
            r = _typed(rec, REPLAN_COLUMNS)
            replans.setdefault((r.pop("method"), r.pop("seed")), []).append(r)
    for m in methods:
        fan = np.loadtxt(io.StringIO(_data_text(folder / fan_file(m))), delimiter=",", skiprows=1, ndmin=2)
        for row in out[m]:
            row["_fan"] = fan[fan[:, 0] == row["seed"], 1:]
            row["_replan_records"] = replans.get((m, row["seed"]), [])
    return out


def comparable_settings(d: dict[str, Any]) -> dict[str, Any]:
    """A settings dict without what may differ between the runs of one study (which methods
    run, how many draws, on how many workers)."""
    return {k: v for k, v in d.items() if k not in ("methods", "draws", "workers")}


def same_plan(a: Solution, b: Solution) -> bool:
    """Whether two plans agree within KEEP_PLAN_TOL (states in ℓ and rad, fields in H₀)."""
    if a.Z.shape != b.Z.shape or a.H.shape != b.H.shape:
        return False
    sc = a.params.scales
    dZ = np.abs(a.Z - b.Z)
    dZ[:, :2] /= sc.length_um
    return max(float(np.max(dZ)), float(np.max(np.abs(a.H - b.H))) / sc.field_mT) <= KEEP_PLAN_TOL


@dataclass
class PreviousRun:
    """What a run reuses of the previous one in its folder.

    Attributes:
        summary: the previous run's summary ({} when there is none or nothing is reused).
        kept: methods kept whole (``keep``: those this run does not repeat).
        resumed: per method this run repeats, the seeds whose rows an interrupted run finished.
        rows: the reused rows per method (kept and resumed).
    """

    summary: dict[str, Any] = field(default_factory=dict)
    kept: list[str] = field(default_factory=list)
    resumed: dict[str, list[int]] = field(default_factory=dict)
    rows: dict[str, list[dict[str, Any]]] = field(default_factory=dict)


def _mismatch(final: FsPath, old: dict[str, Any], settings: StudySettings, plan: Solution) -> str:
    """Why the previous run's rows cannot be tabled with this run's ("" when they can)."""
    if comparable_settings(old.get("settings", {})) != comparable_settings(json.loads(to_json(settings.to_dict()))):
        return f"{final} was run with other settings"
    if not (final / "plan.json").is_file() or not same_plan(Solution.load(final / "plan"), plan):
        return f"the plan in {final} differs from the one solved now"
    return ""


def previous_run(final: FsPath, settings: StudySettings, plan: Solution, *, keep: bool = False,
                 log: Callable[[str], Any] | None = None) -> PreviousRun:
    """What this run reuses of the previous run in ``final`` (see the module doc). With
    ``keep``, a previous run with other settings or another plan is a ValueError (its draws
    could not be tabled with this run's); without, an interrupted run that differs is not
    resumed (said through ``log``)."""
    final = FsPath(final)
    path = final / "summary.json"
    if not path.is_file():
        return PreviousRun()
    old = json.loads(path.read_text(encoding="utf-8"))
    interrupted = old.get("status") == INTERRUPTED
    if not (keep or interrupted):
        return PreviousRun()
    why = _mismatch(final, old, settings, plan)
    if why:
        if keep:
            raise ValueError(f"--keep: {why}; run all methods again")
        if log is not None:
            log(f"not resumed: {why}")
        return PreviousRun()
    done = [m for m in old.get("methods", {}) if (final / fan_file(m)).is_file()]
    kept = [m for m in done if m not in settings.methods] if keep else []
    again = [m for m in settings.methods if m in done] if interrupted else []
    rows = read_rows(final, kept + again)
    seeds = set(settings.seeds)
    for m in again:
        rows[m] = [r for r in rows[m] if r["seed"] in seeds]
    return PreviousRun(summary=old, kept=kept, resumed={m: [r["seed"] for r in rows[m]] for m in again}, rows=rows)


__all__ = [
    "DRAWS_COMMENT",
    "DRAWS_FILE",
    "DRAW_COLUMNS",
    "FAN_COMMENT",
    "INTERRUPTED",
    "KEEP_PLAN_TOL",
    "REPLANS_FILE",
    "PreviousRun",
    "comparable_settings",
    "draws_csv_text",
    "fan_csv_text",
    "fan_file",
    "previous_run",
    "read_rows",
    "replans_csv_text",
    "same_plan",
]
