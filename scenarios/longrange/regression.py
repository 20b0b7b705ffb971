"""Regression values of the two-scale planner: the short long move of the tests.

``tests/regression/longrange_short.json`` holds the planner's figures on
``tests/data/longrange_short.toml`` (a 2 body-length line; its stroke family is the one
saved beside the long-range results): the verdict, the cycles, the cycle-scale plan's Ipopt
status, iterations and energy, the energy of the final (corrected) field and the re-simulated
largest distance to the path. Only ``make regression-update`` writes it (with the other
regression files); ``tests/test_longrange_run.py`` recomputes it through the command line.
"""

from __future__ import annotations

import json
from pathlib import Path as FsPath
from typing import Any

from models.swimmer import build_model
from ocp.files import atomic_write_text, to_json
from scenarios.locations import REGRESSION_DIR
from scenarios.longrange.library import available_strokes, load_family, repo_results
from scenarios.longrange.run import run_planner
from scenarios.longrange.spec import get

NAME: str = "longrange_short"
"""The record's name (tests/regression/NAME.json)."""
SCENARIO_FILE: FsPath = REGRESSION_DIR.parent / "data" / f"{NAME}.toml"
"""The short move's scenario file (tests/data/)."""
KEYS: tuple[str, ...] = ("status", "cycles", "plan_status", "plan_iterations", "plan_energy_mT2_s", "energy_mT2_s", "max_distance_um")
"""The figures of ``methods.longrange`` that are pinned."""


def record_of(summary_longrange: dict[str, Any]) -> dict[str, Any]:
    """The pinned figures of a ``methods.longrange`` entry."""
    return {"scenario": NAME, **{k: summary_longrange.get(k) for k in KEYS}}


def compute() -> dict[str, Any]:
    """Run the planner on the short move (as ``solve`` does) and return its record."""
    lsc = get(str(SCENARIO_FILE))
    model = build_model(lsc.base.params)
    family, _ = load_family(lsc, repo_results(), model, log=lambda _s: None)
    strokes = available_strokes(lsc, repo_results())
    return record_of(run_planner(lsc, family, model, log=lambda _s: None, strokes=strokes).summary())


def stored() -> dict[str, Any] | None:
    """The committed record, or None."""
    path = REGRESSION_DIR / f"{NAME}.json"
    return json.loads(path.read_text(encoding="utf-8")) if path.exists() else None


def run(update: bool = False) -> int:
    """Recompute, print old against new, and with ``update`` write the file."""
    new = compute()
    old = stored() or {}
    for k in KEYS:
        print(f"{NAME:18s} {k:18s} {old.get(k)!s:>22} -> {new[k]!s}")
    if update:
        atomic_write_text(REGRESSION_DIR / f"{NAME}.json", to_json(new))
    return 0


__all__ = ["KEYS", "NAME", "SCENARIO_FILE", "compute", "record_of", "run", "stored"]
