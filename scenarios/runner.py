"""Solve scenarios, compare methods, save results (atomically, whole folders).

``solve_scenario`` runs the explicit method, then the optimal control warm-started as asked
(falling back to the other starts if that fails), judges both by re-simulation
(:mod:`ocp.verdict`), and writes ``OUT/NAME/``: ``summary.json``, ``explicit.csv``/``.json``,
``ocp.csv``/``.json`` with the re-simulated plan ``ocp_resim.csv``/``.json`` beside it, the
figures and an animated GIF. A failed solve's last iterate is written as
``ocp_failed.*`` (``ocp_interrupted.*`` after a stop request), never as a plan. The folder
is assembled next to its destination and swapped in at the end, so a re-run replaces a
scenario's results whole and an interrupted one leaves the previous results untouched (or,
on Ctrl-C or SIGTERM, the partial results marked "interrupted").
"""

from __future__ import annotations

import glob
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any

import casadi as ca
import matplotlib.pyplot as plt

from models.swimmer import SwimmerModel, build_model
from ocp import plots
from ocp.interrupts import StopRequested, check_stop
from ocp.solution import Solution
from ocp.solver import INTERRUPTED_STATUS, solve
from ocp.judge import judge, with_verdict
from scenarios.figures import save_figure, save_with
from scenarios.progress import progress as progress_bar
from scenarios.registry import OcpSettings, Scenario
from scenarios.staging import staged_run

COMPARISON_FILE: str = "comparison.json"
"""The comparison table's file in OUT/NAME/compare/."""
RUN_STATUSES: tuple[str, ...] = ("verified", "unverified", "ocp_failed", "interrupted")
"""summary.json "status" of a scenario run: the optimal control's verdict, its failure, or a stop."""


def ipopt_version() -> str:
    """Ipopt's version, read from the library CasADi ships."""
    libdir = os.path.dirname(ca.__file__)
    found = sorted(glob.glob(os.path.join(libdir, "libipopt.so.*.*.*")) + glob.glob(os.path.join(libdir, "libipopt.*.dylib")))
    for f in found:
        tail = os.path.basename(f).split("libipopt.so.")[-1]
        if tail.count(".") == 2:
            return tail
    return "unknown"


def versions() -> dict[str, str]:
    """Versions of the solvers behind a result."""
    return {"casadi": ca.__version__, "ipopt": ipopt_version()}


def ocp_stem(sol: Solution) -> str:
    """File stem of an optimal-control Solution: "ocp" for a plan, "ocp_failed" or
    "ocp_interrupted" for the last iterate of a solve that did not succeed."""
    if sol.success:
        return "ocp"
    return "ocp_interrupted" if sol.status == INTERRUPTED_STATUS else "ocp_failed"


def run_status(sol: Solution | None) -> str:
    """The run's status (RUN_STATUSES) from its optimal-control Solution."""
    if sol is None:
        return "ocp_failed"
    if sol.status == INTERRUPTED_STATUS:
        return "interrupted"
    if not sol.success:
        return "ocp_failed"
    return "verified" if sol.verified else "unverified"


@dataclass
class RunResult:
    """What one scenario run produced."""

    name: str
    out_dir: FsPath
    summary: dict[str, Any]
    explicit: Solution | None = None
    ocp: Solution | None = None
    interrupted: bool = False
    files: list[str] = field(default_factory=list)

    @property
    def status(self) -> str:
        """One of RUN_STATUSES."""
        return "interrupted" if self.interrupted else run_status(self.ocp)


def _title(sc: Scenario, label: str, sol: Solution) -> str:
    note = plots.verdict_note(sol)
    return f"{sc.name} — {label}: {sol.status}" + (f"\n{note}" if note else "")


def _figures(out: FsPath, sc: Scenario, sols: dict[str, Solution], gif: bool) -> list[str]:
    written = []
    n = len(sols)
    fig, axes = plt.subplots(1, n, figsize=(5.5 * n, 5.0), squeeze=False)
    for ax, (label, sol) in zip(axes[0], sols.items()):
        plots.snapshots(sol, ax=ax, title=_title(sc, label, sol))
    fig.tight_layout()
    written.append(save_figure(out, "snapshots.png", fig))
    for label, sol in sols.items():
        check_stop("figures")
        written.append(save_figure(out, f"timeseries_{label}.png", plots.timeseries(sol, title=_title(sc, label, sol))))
    if gif:
        ocp = sols.get("ocp")
        best = ocp if ocp is not None and ocp.success else next(iter(sols.values()))
        written.append(save_with(out, "swimmer.gif", lambda f: plt.close(plots.animate(best, f))))
    return written


def solve_optimal_control(
    sc: Scenario,
    settings: OcpSettings | None = None,
    *,
    model: SwimmerModel | None = None,
    explicit: Solution | None = None,
    init: str | Solution | None = None,
    fallback: bool = True,
    progress: bool | Callable[[dict[str, float]], None] | None = None,
    diagnose: bool = False,
) -> Solution:
    """The scenario's optimal control with its (or the given) settings: the Problem of the
    settings on ``model`` (built when not given), solved from ``init`` (default: the settings'
    start, ``OcpSettings.start()``; a Solution to continue from, e.g. a smaller tube's) on the
    settings' grid with their Ipopt limits and solver, with mesh refinement to the verdict's
    tolerance when the settings say ``refine``, falling back to the other starts when the
    first fails (``fallback``), and judged (ocp.judge). ``explicit``: the explicit method's
    Solution (the "explicit" start and the field-bound hint); run with the scenario's
    stopping rules when the start is "explicit" and none is given. Every start and round
    together within the settings' wall budget (``budget_s``); ``diagnose``: a failure says
    which constraint stays violated and which loosened problem solves (:mod:`ocp.diagnosis`)."""
    settings = sc.ocp if settings is None else settings
    model = build_model(sc.params) if model is None else model
    problem = sc.problem(settings, model=model)
    start = settings.start() if init is None else init
    if explicit is None and isinstance(start, str) and start == "explicit":
        explicit = sc.explicit_solution(model)
    refine_um = problem.resim_tolerance_um if settings.refine else None
    return solve(problem, settings.grid, init=start, ipopt=sc.ipopt(settings), progress=progress, fallback=fallback,
                 explicit=explicit, refine=refine_um, solver=settings.solver, budget_s=settings.budget_s, diagnose=diagnose)


def _log_verdict(log: Any, name: str, label: str, sol: Solution) -> None:
    log(f"[{name}] {label} verdict: {sol.verdict}")
    warning = sol.stats.get("open_loop_warning")
    if warning:
        log(f"[{name}] {label} warning: {warning}")


def _save_method(stage_dir: FsPath, label: str, sol: Solution) -> str:
    """Save a method's Solution under its stem; returns the stem."""
    stem = ocp_stem(sol) if label == "ocp" else label
    sol.save(stage_dir / stem)
    return stem


def solve_scenario(
    sc: Scenario,
    out_root: FsPath,
    settings: OcpSettings | None = None,
    progress: bool = True,
    gif: bool = True,
    log: Any = print,
) -> RunResult:
    """Explicit method, then the optimal control, each judged, then files in ``out_root/NAME``.

    The swimmer's model is built once and handed to the explicit method, the Problem and
    the verdicts. summary.json's "status" is the optimal control's verdict ("verified",
    "unverified"), "ocp_failed" or "interrupted"; each method's entry is its
    ``Solution.summary()`` (status, verdict, re-simulated error, open-loop growth, …).

    Ctrl-C or SIGTERM (a stop request, or an optimal control returned as "interrupted")
    stops the run (:mod:`scenarios.staging`): what exists is saved, summary.json says
    ``"status": "interrupted"`` (and ``"interrupted_during"``), and ``RunResult.interrupted``
    is set. Any other exception discards the staged folder (the previous results stay) and
    propagates.
    """
    settings = sc.ocp if settings is None else settings
    model: SwimmerModel = build_model(sc.params)
    sc.problem(settings, model=model)  # bad input: before any work
    result = RunResult(sc.name, out_root / sc.name, {})
    sols: dict[str, Solution] = {}
    summary: dict[str, Any] = {
        "scenario": sc.to_dict(),
        "params": sc.params.to_dict(),
        "control": "piecewise_constant",
        "versions": versions(),
        "methods": {},
        "files": {},
    }
    with staged_run(out_root / sc.name, summary) as run:
        run.on_stop(lambda: summary["files"].update({k: _save_method(run.dir, k, v) for k, v in sols.items()}))
        run.enter("explicit method")
        sols["explicit"] = result.explicit = _explicit(sc, model, run, log)
        run.enter("optimal control")
        oc = _optimal_control(sc, model, settings, sols["explicit"], progress, log)
        sols["ocp"] = result.ocp = oc
        summary["methods"]["ocp"] = oc.summary()
        summary["files"]["ocp"] = _save_method(run.dir, "ocp", oc)
        if oc.status == INTERRUPTED_STATUS:
            raise StopRequested("the optimal control was interrupted")
        run.enter("figures")
        result.files += _figures(run.dir, sc, sols, gif)
        summary["status"] = run_status(result.ocp)
    result.interrupted = run.interrupted
    result.summary = summary
    return result


def _explicit(sc: Scenario, model: SwimmerModel, run: Any, log: Any) -> Solution:
    """The explicit method, judged, saved into the run's folder and its summary."""
    log(f"[{sc.name}] explicit method (exact tracking) over T = {sc.T_s:.4g} s ...")
    ex = sc.explicit_solution(model)
    ex = with_verdict(ex, judge(ex, model=model))
    run.summary["methods"]["explicit"] = ex.summary()
    run.summary["files"]["explicit"] = _save_method(run.dir, "explicit", ex)
    log(
        f"[{sc.name}] explicit: {ex.status} at t = {ex.t[-1]:.4g} s, energy {ex.energy_mT2_s:.4g} mT^2 s, "
        f"max |H| {ex.max_field_mT:.4g} mT"
    )
    _log_verdict(log, sc.name, "explicit", ex)
    return ex


def _optimal_control(sc: Scenario, model: SwimmerModel, settings: OcpSettings, ex: Solution, progress: bool,
                     log: Any) -> Solution:
    """The optimal control from the scenario's start (falling back to the others), judged."""
    g = settings.grid
    problem = sc.problem(settings, model=model)
    log(
        f"[{sc.name}] optimal control: mode {problem.mode}, N = {g.N}, {g.scheme} degree {g.degree}, "
        f"{g.elements} elements/interval, init {settings.start()}"
        + (f", mesh refinement to {problem.resim_tolerance_um:.3g} um" if settings.refine else "") + " ..."
    )
    oc = solve_optimal_control(sc, settings, model=model, explicit=ex, progress=progress, diagnose=True)
    if oc.status == INTERRUPTED_STATUS:
        return oc
    won = oc.stats.get("init")
    asked = oc.stats.get("init_requested")
    start = f" (start {asked} failed, {won} won)" if asked and asked != won and oc.success else ""
    log(
        f"[{sc.name}] ocp: {oc.status} in {oc.stats.get('iterations')} iterations{start}, "
        f"{oc.stats.get('wall_time_s', float('nan')):.3g} s; objective {oc.stats.get('objective', float('nan')):.6g}, "
        f"energy {oc.energy_mT2_s:.4g} mT^2 s"
    )
    if "refine" in oc.stats:
        rf = oc.stats["refine"]
        log(f"[{sc.name}] mesh refinement: {len(rf['rounds']) - 1} rounds, {oc.stats['grid']['n_elements']} elements "
            f"(from {g.n_elements}); {rf['reason']}")
    _log_verdict(log, sc.name, "ocp", oc)
    return oc


def compare_scenario(sc: Scenario, out_root: FsPath, progress: bool = True, log: Any = print) -> dict[str, Any]:
    """Exact tracking against the optimal control in its modes, and the Pareto sweep of
    energy against ε (tube mode, ε increasing, each tube warm-started from the optimum of
    the previous one, which is feasible for it; a start that fails falls back to the others,
    and the row says which start won); writes ``OUT/NAME/compare/``.

    Every run's problem is validated before any work. Ctrl-C or SIGTERM stops the sweep: the
    rows computed so far are saved with ``"status": "interrupted"`` (no figures) and the
    returned table has ``"interrupted": True``.
    """
    base = sc.ocp.with_overrides(refine=False)  # every row on the scenario's grid as it is
    runs: list[tuple[str, OcpSettings]] = [
        ("exact", base.with_overrides(mode="exact")),
        ("penalty", base.with_overrides(mode="penalty")),
    ]
    eps_list = sorted(sc.compare_eps_um)
    runs += [(f"tube eps={e:g}", base.with_overrides(mode="tube", eps_um=e)) for e in eps_list]
    model = build_model(sc.params)
    for _, settings in runs:  # bad input: before any work
        sc.problem(settings, model=model)
    rows: dict[str, dict[str, Any]] = {}
    sols: dict[str, Solution] = {}
    table: dict[str, Any] = {"scenario": sc.name, "status": "completed", "rows": rows, "versions": versions()}
    with staged_run(out_root / sc.name / "compare", table, summary_file=COMPARISON_FILE) as run:
        run.enter("explicit method")
        ex = sc.explicit_solution(model)
        ex = with_verdict(ex, judge(ex, model=model))
        rows["explicit"] = ex.summary()
        previous_tube: Solution | None = None
        for label, settings in progress_bar(runs, len(runs), f"[{sc.name}] compare", enabled=progress):
            run.enter(label)
            # continuation in ε: the optimum of the next smaller tube is feasible here
            init = previous_tube if label.startswith("tube") else None
            sol = solve_optimal_control(sc, settings, model=model, explicit=ex, init=init)
            sols[label] = sol
            rows[label] = sol.summary()
            rows[label]["attempts"] = sol.stats.get("attempts")
            sol.save(run.dir / _mode_stem(label, sol))
            if label.startswith("tube") and sol.success:
                previous_tube = sol
            if sol.status == INTERRUPTED_STATUS:
                raise StopRequested(f"the {label} solve was interrupted")
        run.enter("figures")
        _compare_figures(run.dir, sc, ex, sols, eps_list)
    if run.interrupted and progress:
        sys.stderr.write("\n")
    table.pop("interrupted_during", None)
    table["interrupted"] = run.interrupted
    for label, row in rows.items():
        log(
            f"  {label:18s} {row['status']:28s} {_verdict_word(row):10s} energy {_fmt(row['energy_mT2_s'])} mT^2 s  max|H| "
            f"{_fmt(row['max_field_mT'])} mT  err {_fmt(row['max_tracking_error_um'])} um  resim {_fmt(row['resim_error_um'])} um  "
            f"min D {_fmt(row['min_D'])}  start {row.get('init') or '-'}"
        )
    return table


def _mode_stem(label: str, sol: Solution) -> str:
    """File stem of one comparison row's Solution: "exact", "penalty", "tube_eps=0.5", with
    "_failed"/"_interrupted" when it is the last iterate of a solve that did not succeed."""
    stem = label.replace(" ", "_")
    return stem if sol.success else f"{stem}_{'interrupted' if sol.status == INTERRUPTED_STATUS else 'failed'}"


def _verdict_word(row: dict[str, Any]) -> str:
    if row.get("verified"):
        return "verified"
    return (row.get("verdict") or "").split(":")[0] or "-"


def _fmt(v: Any) -> str:
    return "   n/a   " if v is None else f"{float(v):9.4g}"


def _compare_figures(out: FsPath, sc: Scenario, ex: Solution, sols: dict[str, Solution], eps_list: list[float]) -> None:
    fig, ax = plt.subplots(figsize=(6, 4.2))
    labels = ["explicit", *sols]
    energies = [ex.energy_mT2_s, *(s.energy_mT2_s for s in sols.values())]
    colours = ["0.5"] + [
        "tab:green" if s.verified else ("tab:orange" if s.success else "tab:red") for s in sols.values()
    ]
    ax.barh(labels, energies, color=colours)
    ax.set_xlabel("field energy ∫|H|² dt (mT² s)")
    ax.set_title(f"{sc.name}: exact tracking vs optimal control\n(green: verified, orange: unverified, red: not solved)",
                 fontsize=10)
    fig.tight_layout()
    save_figure(out, "comparison.png", fig)
    if eps_list:
        tube = [(e, sols[f"tube eps={e:g}"]) for e in eps_list]
        fig, ax = plt.subplots(figsize=(6, 4.2))
        ok = [(e, s.energy_mT2_s) for e, s in tube if s.verified]
        if ok:
            ax.plot(*zip(*ok), "o-", label="tube optimum (verified)")
        bad = [(e, s.energy_mT2_s) for e, s in tube if s.success and not s.verified]
        if bad:
            ax.plot(*zip(*bad), "x", color="tab:orange", label="tube optimum, unverified")
        if "exact" in sols and sols["exact"].success:
            ax.axhline(sols["exact"].energy_mT2_s, color="tab:orange", ls="--", label="exact (collocation)")
        if ex.status == "completed":
            ax.axhline(ex.energy_mT2_s, color="0.4", ls=":", label="explicit method")
        ax.set_xscale("log")
        ax.set_xlabel("tube radius ε (μm)")
        ax.set_ylabel("energy (mT² s)")
        ax.set_title(f"{sc.name}: energy against tracking tolerance", fontsize=10)
        ax.legend(fontsize=8)
        fig.tight_layout()
        save_figure(out, "pareto.png", fig)
