"""Regression values of the Ipopt objectives, per scenario and mode, and per pinned gait of
the gait specifications (``tests/regression/gaits_SPEC.json``).

``tests/regression/NAME.json`` holds, for each pinned mode of scenario NAME, Ipopt's return
status, iteration count and objective, computed with the scenario's ``[regression]`` settings
(a grid small enough for the test suite; the scenario's own settings when it has none),
including its initial guess. Only ``make regression-update`` (this module with ``--update``)
writes them; it prints old and new values side by side.
"""

from __future__ import annotations

import json
from dataclasses import replace
from typing import Any

from models.swimmer import build_model
from ocp.files import atomic_write_text, to_json
from ocp.solution import Solution
from scenarios.exit_codes import EXIT_OK
from scenarios.locations import REGRESSION_DIR
from scenarios.registry import OcpSettings, Scenario, registry
from scenarios.runner import solve_optimal_control

OBJECTIVE_RTOL: float = 1e-6
"""Relative tolerance on the recomputed objective: Ipopt stops at tol 1e-8 on a scaled
problem, so two runs on the same software stack agree far closer; 1e-6 leaves room for a
different BLAS/MUMPS build but catches any change of the model or the transcription."""


def pinned_settings(sc: Scenario) -> dict[str, OcpSettings]:
    """The modes pinned for ``sc``: its own mode, on its regression grid as it is (no mesh
    refinement: the values pin the transcription and the solver on a fixed grid)."""
    base = sc.regression if sc.regression is not None else sc.ocp
    mode = base.problem.get("mode", "penalty")
    return {mode: replace(base, refine=False)}


def compute(sc: Scenario) -> tuple[dict[str, Any], dict[str, Solution]]:
    """Solve every pinned mode of ``sc``; the record to store and the Solutions."""
    record: dict[str, Any] = {"scenario": sc.name, "modes": {}}
    sols: dict[str, Solution] = {}
    model = build_model(sc.params)
    for mode, settings in pinned_settings(sc).items():
        sol = solve_optimal_control(sc, settings, model=model, fallback=False)  # the pinned start only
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


GAIT_PREFIX: str = "gaits_"
"""Regression records of gait specifications are tests/regression/gaits_SPEC.json."""


def gait_specs() -> dict[str, Any]:
    """The gait specifications with a [regression] table, by record name (gaits_SPEC)."""
    from scenarios.gaits import load_spec, spec_names

    specs = {f"{GAIT_PREFIX}{n}": load_spec(n) for n in spec_names()}
    return {k: v for k, v in specs.items() if v.regression is not None}


def compute_gaits(spec: Any) -> tuple[dict[str, Any], list[Any]]:
    """Solve the gaits pinned by ``spec``'s [regression] table on its grid (N), from its fixed
    sinusoid (no search, a single start: no multi-start), without the many-cycle
    verification; the record and the Gaits."""
    from dataclasses import replace

    from models.swimmer import build_model
    from ocp.gait import solve_entries, steady_orbit

    reg = spec.regression
    grid = replace(spec.grid, N=reg["N"]) if "N" in reg else spec.grid
    spec = replace(spec, grid=grid)
    orbit = steady_orbit(build_model(spec.params), spec.hmax_mT, reg["sinusoid_beta_rad"], reg["sinusoid_period_s"])
    gaits = solve_entries(spec, orbit, names=list(reg["gaits"]), verify=False, log=lambda _s: None,
                           multistart=False)
    record: dict[str, Any] = {"specification": spec.name, "hmax_mT": spec.hmax_mT, "N": grid.N, "gaits": {}}
    for g in gaits:
        record["gaits"][g.name] = {
            "status": g.status,
            "iterations": g.stats.get("iterations"),
            "objective": g.stats.get("objective"),
            "speed_um_per_s": g.speed_um_per_s,
            "period_s": g.period_s,
        }
    return record, gaits


def stored(name: str) -> dict[str, Any] | None:
    """The committed record of scenario ``name``, or None."""
    path = REGRESSION_DIR / f"{name}.json"
    return json.loads(path.read_text(encoding="utf-8")) if path.exists() else None


def run_regression(names: list[str] | None = None, update: bool = False) -> int:
    """Recompute, print old against new, and with ``update`` write the files."""
    from scenarios.longrange import regression as longrange_regression  # the two-scale planner's record

    reg = registry()
    gspecs = gait_specs()
    unknown = [n for n in names or [] if n not in reg and n not in gspecs and n != longrange_regression.NAME]
    if unknown:
        raise ValueError(f"unknown scenario(s) {unknown}; known: {sorted(reg) + sorted(gspecs) + [longrange_regression.NAME]}")
    for name in [n for n in names or sorted(reg) + sorted(gspecs) if n in reg or n in gspecs]:
        if name in gspecs:
            new_g, _ = compute_gaits(gspecs[name])
            old_g = stored(name) or {"gaits": {}}
            for gname, rec in new_g["gaits"].items():
                was = old_g["gaits"].get(gname, {})
                print(
                    f"{name:18s} {gname:8s} objective {was.get('objective')!s:>22} -> {rec['objective']!s:<22} "
                    f"iterations {was.get('iterations')!s:>5} -> {rec['iterations']!s:<5} status {was.get('status')} -> {rec['status']}"
                )
            if update:
                atomic_write_text(REGRESSION_DIR / f"{name}.json", to_json(new_g))
            continue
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
    if not names or longrange_regression.NAME in names:
        longrange_regression.run(update=update)
    return EXIT_OK
