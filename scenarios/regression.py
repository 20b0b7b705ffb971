"""Regression values of the Ipopt objectives, per scenario and mode.

``tests/regression/NAME.json`` holds, for each pinned mode of scenario NAME, Ipopt's return
status, iteration count and objective, computed with the scenario's ``[regression]`` settings
(a grid small enough for the test suite; the scenario's own settings when it has none),
including its initial guess. Only ``make regression-update`` (this module with ``--update``)
writes them; it prints old and new values side by side.
"""

from __future__ import annotations

import json
from pathlib import Path as FsPath
from typing import Any

from models.swimmer import build_model
from ocp.files import atomic_write_text, to_json
from ocp.solution import Solution
from ocp.solver import solve
from scenarios.registry import OcpSettings, Scenario, registry

REGRESSION_DIR = FsPath(__file__).resolve().parent.parent / "tests" / "regression"
OBJECTIVE_RTOL: float = 1e-6
"""Relative tolerance on the recomputed objective: Ipopt stops at tol 1e-8 on a scaled
problem, so two runs on the same software stack agree far closer; 1e-6 leaves room for a
different BLAS/MUMPS build but catches any change of the model or the transcription."""


def pinned_settings(sc: Scenario) -> dict[str, OcpSettings]:
    """The modes pinned for ``sc``: its own mode, on its regression grid."""
    base = sc.regression if sc.regression is not None else sc.ocp
    mode = base.problem.get("mode", "penalty")
    return {mode: base}


def compute(sc: Scenario) -> tuple[dict[str, Any], dict[str, Solution]]:
    """Solve every pinned mode of ``sc``; the record to store and the Solutions."""
    record: dict[str, Any] = {"scenario": sc.name, "modes": {}}
    sols: dict[str, Solution] = {}
    model = build_model(sc.params)
    for mode, settings in pinned_settings(sc).items():
        init: Any = settings.init
        problem = sc.problem(settings, model=model)
        if init == "explicit":
            init = sc.explicit_solution(model)
        sol = solve(problem, settings.grid, init=init, ipopt=sc.ipopt(settings))
        sols[mode] = sol
        record["modes"][mode] = {
            "status": sol.status,
            "iterations": sol.stats.get("iterations"),
            "objective": sol.stats.get("objective"),
            "N": settings.grid.N,
            "degree": settings.grid.degree,
            "scheme": settings.grid.scheme,
            "elements": settings.grid.elements,
        }
    return record, sols


def stored(name: str) -> dict[str, Any] | None:
    """The committed record of scenario ``name``, or None."""
    path = REGRESSION_DIR / f"{name}.json"
    return json.loads(path.read_text(encoding="utf-8")) if path.exists() else None


def run_regression(names: list[str] | None = None, update: bool = False) -> int:
    """Recompute, print old against new, and with ``update`` write the files."""
    reg = registry()
    unknown = [n for n in names or [] if n not in reg]
    if unknown:
        raise ValueError(f"unknown scenario(s) {unknown}; known: {sorted(reg)}")
    for name in names or sorted(reg):
        new, _ = compute(reg[name])
        old = stored(name) or {"modes": {}}
        for mode, rec in new["modes"].items():
            was = old["modes"].get(mode, {})
            print(
                f"{name:18s} {mode:8s} objective {was.get('objective')!s:>22} -> {rec['objective']!s:<22} "
                f"iterations {was.get('iterations')!s:>5} -> {rec['iterations']!s:<5} "
                f"status {was.get('status')} -> {rec['status']}"
            )
        if update:
            atomic_write_text(REGRESSION_DIR / f"{name}.json", to_json(new))
    return 0
