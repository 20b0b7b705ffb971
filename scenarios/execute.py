"""``python -m scenarios execute [NAME ...]``: the execution study on the command line.

Parses, calls the library (:mod:`ocp.control.study`: plans, checks, draws on worker
processes; :mod:`ocp.control.stats`, :mod:`ocp.control.records`, :mod:`ocp.control.plots`)
and writes ``OUT/execution/NAME/`` through the one run skeleton (:mod:`scenarios.staging`):

* ``plan.csv``/``.json``: the plan; ``plan_mpc.csv``/``.json``: the plan MPC starts from (the
  same problem in the tightened tube, see ``MpcSettings.tube_fraction``);
* ``draws.csv``: one row per draw and method; ``fan_METHOD.csv``: every draw's true trajectory,
  decimated; ``replans.csv``: MPC's re-plans (each CSV opens with its file-convention line);
* ``summary.json``: the settings, the plan's checks (its verdict, the growth of errors along
  its lab playback), the Table swimmer's diffusion coefficients, per method the success
  fraction (with its 95 % Wilson interval), the error and energy distributions, times;
* ``fan.png`` and ``errors.png``;

and ``OUT/execution/README.md``, a table over every scenario in ``OUT/execution``. Ctrl-C or
SIGTERM stops the run within seconds (the workers too): the draws finished so far are saved
with ``"status": "interrupted"``, and the next run resumes them (only the missing draws run).
With ``--keep`` a run repeats only the methods it names and keeps the others from the
folder's previous run (same settings and plan: :func:`ocp.control.records.previous_run`).
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path as FsPath
from typing import Any

from ocp.control.execution import ExecutionSettings
from ocp.control.plots import errors_figure, fan_figure
from ocp.control.records import (
    DRAWS_FILE,
    REPLANS_FILE,
    PreviousRun,
    draws_csv_text,
    fan_csv_text,
    fan_file,
    previous_run,
    replans_csv_text,
    same_plan,
)
from ocp.control.stats import method_summary
from ocp.control.study import (
    METHODS,
    TUBE_FACTOR,
    DrawJob,
    PlanFailed,
    StudyCase,
    StudySettings,
    draw_rows,
    draw_work,
    make_mpc_plan,
    make_plan,
    plan_checks,
)
from ocp.control.truth import diffusion_coefficients, thermal_number
from ocp.control.tvlqr import DEFAULT_POSITION_UM
from ocp.control.workers import WorkerPool
from ocp.files import atomic_write_text
from ocp.solution import Solution
from scenarios.exit_codes import EXIT_INTERRUPTED, EXIT_OK, EXIT_SOLVER_FAILED, worst
from scenarios.figures import save_figures
from scenarios.registry import Scenario, ScenarioError, get, scenario_from_dict
from scenarios.runner import versions
from scenarios.specs import builtin_names, read_builtin
from scenarios.staging import staged_run

STUDY_DATA: str = "execute_data"
"""Folder (in the scenarios package) of the study's own scenario files."""
STUDY_SCENARIOS: tuple[str, ...] = ("circle", "rescue_line", "circle_alpha0_0.1")
"""The study's scenarios: registry names, or files in STUDY_DATA."""
MPC_PLAN_STEM: str = "plan_mpc"
"""File stem of the plan MPC starts from."""


def scenario(name: str) -> Scenario:
    """A file of the study's own data (by stem), a registry scenario, or a .toml path."""
    if not name.endswith(".toml") and name in builtin_names(STUDY_DATA):
        data, src = read_builtin(STUDY_DATA, name, "execution scenario")
        return scenario_from_dict(name, data, src)
    try:
        return get(name)
    except ScenarioError as err:
        raise ScenarioError(f"{err}; the study's own: {', '.join(STUDY_SCENARIOS)}") from None


def tube_radius_um(sc: Scenario) -> float:
    """ε of the scenario (μm): its tube radius, else the TVLQR default position scale."""
    eps = sc.ocp.problem.get("eps_um")
    return float(eps) if eps else DEFAULT_POSITION_UM


def case_of(sc: Scenario) -> StudyCase:
    """The scenario as the study's library needs it."""
    problem = sc.problem()
    return StudyCase(name=sc.name, problem=problem, grid=sc.ocp.grid, start=sc.ocp.start(), ipopt=sc.ipopt(),
                     solver=sc.ocp.solver, eps_um=tube_radius_um(sc), explicit=lambda: sc.explicit_solution(problem.model))


def study_case(name: str) -> StudyCase:
    """The study's case factory (the workers rebuild a scenario with it): :func:`case_of` of
    :func:`scenario`."""
    return case_of(scenario(name))


@dataclass
class ScenarioResult:
    """What one scenario of the study produced."""

    name: str
    out_dir: FsPath
    summary: dict[str, Any]
    rows: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    interrupted: bool = False


@dataclass
class _Draws:
    """The rows of one scenario's run as they arrive, and the time each method took."""

    rows: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    wall_s: dict[str, float] = field(default_factory=dict)
    previous: PreviousRun = field(default_factory=PreviousRun)

    def methods(self) -> list[str]:
        return [m for m in METHODS if self.rows.get(m)]

    def summaries(self) -> dict[str, Any]:
        out = {}
        for m in self.methods():
            if m in self.previous.kept:
                out[m] = self.previous.summary["methods"][m]
                continue
            old = self.previous.summary.get("methods", {}).get(m, {}) if m in self.previous.resumed else {}
            wall = self.wall_s.get(m, 0.0) + float(old.get("wall_s_total") or 0.0)
            out[m] = method_summary(self.rows[m], wall, float(sum(r["cpu_s"] for r in self.rows[m])))
        return out


def _save_rows(folder: FsPath, draws: _Draws, summary: dict[str, Any]) -> None:
    """draws.csv, the fans, replans.csv and the per-method summaries of the rows so far."""
    methods = draws.methods()
    by_seed = {m: sorted(draws.rows[m], key=lambda r: r["seed"]) for m in methods}
    all_rows = [r for m in methods for r in by_seed[m]]
    if all_rows:
        atomic_write_text(folder / DRAWS_FILE, draws_csv_text(all_rows))
    for m in methods:
        atomic_write_text(folder / fan_file(m), fan_csv_text(by_seed[m]))
    if any(r.get("_replan_records") for r in all_rows):
        atomic_write_text(folder / REPLANS_FILE, replans_csv_text(all_rows))
    summary["methods"] = draws.summaries()
    summary["draws_per_method"] = {m: len(draws.rows[m]) for m in methods}


def _mpc_plan(sc: StudyCase, plan: Solution, final: FsPath, stage: FsPath, settings: StudySettings, draws: _Draws,
              log: Callable[[str], Any] | None) -> tuple[StudySettings, dict[str, Any]]:
    """The plan MPC starts from, saved; MPC's settings (its tube fraction) and summary entry.
    A kept MPC keeps its plan's files; resumed MPC rows need the same MPC plan."""
    if "mpc" in draws.previous.kept:
        for f in final.glob(f"{MPC_PLAN_STEM}*"):
            shutil.copy2(f, stage / f.name)
        return settings, dict(draws.previous.summary.get("mpc", {}))
    mpc_plan, fraction, tight_status = make_mpc_plan(sc, plan, settings.mpc, log)
    mpc_plan.save(stage / MPC_PLAN_STEM)
    old = final / f"{MPC_PLAN_STEM}.json"
    if "mpc" in draws.previous.resumed and not (old.is_file() and same_plan(Solution.load(final / MPC_PLAN_STEM), mpc_plan)):
        draws.previous.resumed.pop("mpc")
        draws.rows.pop("mpc", None)
    if log is not None:
        log(f"[{sc.name}] MPC plan: tightened tube {tight_status}; re-plans in {fraction:g} eps, start plan energy "
            f"{mpc_plan.energy_mT2_s:.4g} mT^2 s")
    info = {"tightened_status": tight_status, "tube_fraction_used": fraction, "plan_energy_mT2_s": mpc_plan.energy_mT2_s,
            "plan_max_field_mT": mpc_plan.max_field_mT}
    return replace(settings, mpc=replace(settings.mpc, tube_fraction=fraction)), info


def _log_checks(log: Callable[[str], Any] | None, name: str, c: dict[str, Any]) -> None:
    if log is not None:
        log(f"[{name}] plan verdict: {c['verdict']} (re-simulation {c['resim_deviation_um']:.3g} um, tolerance "
            f"{c['resim_tolerance_um']:.3g} um); lab playback: errors grow {c['open_loop_growth_lab']:.3g}-fold "
            f"({c['growth_open_lab_per_tau']:.3g}/tau), {c['closed_loop_growth_tvlqr']:.3g}-fold with TVLQR; "
            f"nominal TVLQR deviation {c['nominal_tvlqr_deviation_um']:.3g} um")


def _run_draws(name: str, sc: StudyCase, settings: StudySettings, mpc_settings: StudySettings, stage: FsPath,
               draws: _Draws, pool: WorkerPool | None, log: Callable[[str], Any] | None, run: Any) -> None:
    """Every method's missing draws, their rows kept in ``draws`` as they arrive."""
    for method in settings.methods:
        run.enter(f"the {method} draws")
        done = set(draws.previous.resumed.get(method, []))
        todo = [s for s in settings.seeds if s not in done]
        if done and log is not None:
            log(f"[{sc.name}] {method}: {len(done)} draws kept from the interrupted run, {len(todo)} to run")
        job = DrawJob(study_case, name, method, mpc_settings if method == "mpc" else settings, os.fspath(stage / "plan"),
                      os.fspath(stage / MPC_PLAN_STEM) if method == "mpc" else None)
        rows = draws.rows.setdefault(method, [])
        w0 = time.perf_counter()
        try:
            draw_rows(job, todo, pool=pool, on_row=rows.append, log=log)
        finally:
            draws.wall_s[method] = time.perf_counter() - w0
            rows.sort(key=lambda r: r["seed"])
        if log is not None:
            ms = method_summary(rows, draws.wall_s[method], 0.0)
            log(f"[{sc.name}] {method}: {ms['successes']}/{ms['draws']} within 2 eps, final error median "
                f"{ms['final_error_um']['median']:.3g} um, energy overhead median {100 * ms['energy_overhead']['median']:.3g} %, "
                f"{draws.wall_s[method]:.1f} s wall")


def run_scenario(name: str, out_root: FsPath, settings: StudySettings = StudySettings(), *, pool: WorkerPool | None = None,
                 log: Callable[[str], Any] | None = print, keep: bool = False) -> ScenarioResult:
    """Plan, check and execute one scenario; write ``out_root/execution/NAME/`` whole (see the
    module doc). A stop saves the draws finished so far, marked "interrupted"."""
    src = scenario(name)
    sc = case_of(src)
    final = FsPath(out_root) / "execution" / sc.name
    draws = _Draws()
    summary: dict[str, Any] = {"scenario": src.to_dict(), "params": src.params.to_dict(), "eps_um": sc.eps_um,
                               "success_radius_um": TUBE_FACTOR * sc.eps_um, "settings": settings.to_dict(), "methods": {}}
    t0 = time.perf_counter()
    with staged_run(final, summary) as run:
        run.on_stop(lambda: (_save_rows(run.dir, draws, summary), summary.update(_environment(src, settings, draws, t0))))
        run.enter("the plan")
        plan = make_plan(sc, log)
        plan.save(run.dir / "plan")
        draws.previous = previous_run(final, settings, Solution.load(run.dir / "plan"), keep=keep, log=log)
        draws.rows.update({m: list(r) for m, r in draws.previous.rows.items()})
        if draws.previous.kept and log is not None:
            log(f"[{sc.name}] kept from the previous run (same settings and plan): {', '.join(draws.previous.kept)}")
        mpc_settings, summary["mpc"] = settings, {}
        if "mpc" in settings.methods or "mpc" in draws.previous.kept:
            run.enter("the MPC plan")
            mpc_settings, summary["mpc"] = _mpc_plan(sc, plan, final, run.dir, settings, draws, log)
        run.enter("the plan checks")
        summary["plan"] = plan_checks(sc, plan, settings)
        _log_checks(log, sc.name, summary["plan"])
        _run_draws(name, sc, settings, mpc_settings, run.dir, draws, pool, log, run)
        _save_rows(run.dir, draws, summary)
        summary.update(_environment(src, settings, draws, t0))
        run.enter("figures")
        methods = draws.methods()
        save_figures(run.dir, [
            ("fan.png", lambda: fan_figure(sc.name, sc.path, sc.T_s, plan, {m: [r["_fan"] for r in draws.rows[m]] for m in methods},
                                           {m: [r["success"] for r in draws.rows[m]] for m in methods}, sc.eps_um)),
            ("errors.png", lambda: errors_figure(sc.name, {m: draws.rows[m] for m in methods}, sc.eps_um)),
        ], log=log if log is not None else (lambda _: None))
        summary["status"] = "completed"
    return ScenarioResult(sc.name, final, summary, draws.rows, interrupted=run.interrupted)


def _environment(src: Scenario, settings: StudySettings, draws: _Draws, t0: float) -> dict[str, Any]:
    """The summary's entries about the run (methods, reuse, diffusion, times, machine)."""
    methods = draws.methods()
    return {
        "settings": {**settings.to_dict(), "methods": methods},
        "kept_methods": draws.previous.kept,
        "resumed_draws": {m: len(s) for m, s in draws.previous.resumed.items()},
        "diffusion": diffusion_coefficients(src.params, settings.execution.temperature_K),
        "thermal_number": thermal_number(src.params, settings.execution.temperature_K),
        "wall_s": time.perf_counter() - t0,
        "versions": versions(),
        "loadavg": list(os.getloadavg()),
        "cpu_count": os.cpu_count(),
    }


def _plan_verdict(pl: dict[str, Any]) -> str:
    """The plan's verdict word in the table ("verified" or "unverified"); a summary written
    before the study used the one verdict has only its own rule (re-simulation within 0.1 ε)."""
    if "verified" in pl:
        return "verified" if pl["verified"] else "unverified"
    return f"{'within' if pl.get('verified_open_loop') else 'beyond'} 0.1 ε (older rule)"


def write_readme(out_root: FsPath) -> FsPath:
    """``OUT/execution/README.md``: one row per scenario and method from the summaries."""
    root = FsPath(out_root) / "execution"
    lines = [
        "# Executing plans",
        "",
        "Written by `python -m scenarios execute` (do not edit by hand). Each draw executes the scenario's optimal plan on a true "
        "swimmer whose η, ξ, κ_j, M_i are off by up to ±X % (uniform), starting off the plan, measured with noise at every feedback "
        "time, with Brownian motion at 300 K (see the README, *Executing a plan*). *plan*: the plan's verdict (its fields "
        "re-simulated stay within 1e-3 ℓ of the plan and of the tube) and the largest re-simulated deviation; *lab growth*: "
        "the rate ln G / Δt at which errors grow along the lab playback of the plan; *within 2ε*: the tracked point stays within twice "
        "the tube radius of the path at every integration step, k of n draws (95 % Wilson interval); a method may have fewer draws "
        "than the others (MPC, whose Ipopt re-plans make a draw ~10 times dearer): its seeds are then the first n of theirs, so the "
        "swimmers are the same; errors in μm; *energy overhead*: executed ∫|H|²dt over the plan's, minus 1; *wall*: the method's "
        "draws on the worker pool (loaded machine).",
        "",
        "| scenario | plan | plan re-sim (μm) | lab growth (1/τ) | method | within 2ε | 95 % interval | final err median (μm) | final err p90 (μm) | max err median (μm) | energy overhead median | energy overhead p90 | wall (s) | MPC re-plan CPU median (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for d in sorted(p for p in root.iterdir() if (p / "summary.json").is_file()):
        s = json.loads((d / "summary.json").read_text(encoding="utf-8"))
        pl = s.get("plan")
        if not pl:  # stopped before its plan was checked: nothing to table
            continue
        note = " (interrupted)" if s.get("status") == "interrupted" else ""
        for m, ms in s["methods"].items():
            lo, hi = ms["success_wilson95"]
            rp = ms.get("replans", {}).get("cpu_s", {}).get("median")
            lines.append(
                f"| [{d.name}]({d.name}/){note} | {_plan_verdict(pl)} | {pl['resim_deviation_um']:.3g} | {pl['growth_open_lab_per_tau']:.3g} | "
                f"{m} | {ms['successes']}/{ms['draws']} | {lo:.2f}–{hi:.2f} | {ms['final_error_um']['median']:.3g} | "
                f"{ms['final_error_um']['p90']:.3g} | {ms['max_error_um']['median']:.3g} | {100 * ms['energy_overhead']['median']:+.2f} % | "
                f"{100 * ms['energy_overhead']['p90']:+.2f} % | {ms['wall_s_total']:.0f} | {'–' if rp is None else f'{rp:.2f}'} |"
            )
    lines.append("")
    path = root / "README.md"
    atomic_write_text(path, "\n".join(lines))
    return path


def run_study(names: Sequence[str] = STUDY_SCENARIOS, out_root: FsPath = FsPath("results"), settings: StudySettings = StudySettings(),
              log: Callable[[str], Any] | None = print) -> list[ScenarioResult]:
    """Every scenario of ``names`` on one worker pool; then the README table (not after a stop)."""
    for n in names:  # bad names fail before any work
        scenario(n)
    results = []
    with WorkerPool(settings.workers, draw_work) as pool:
        for n in names:
            results.append(run_scenario(n, out_root, settings, pool=pool, log=log))
            if results[-1].interrupted:
                return results
    write_readme(out_root)
    return results


# ---- command line -------------------------------------------------------------------------------
def settings_from_args(args: Any) -> StudySettings:
    """StudySettings from the ``execute`` command's options (None: the default)."""
    kw: dict[str, Any] = {}
    if args.draws is not None:
        kw["draws"] = args.draws
    if args.methods is not None:
        kw["methods"] = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    if args.workers is not None:
        kw["workers"] = args.workers
    if args.per_interval is not None:
        kw["per_interval"] = args.per_interval
    if args.first_seed is not None:
        kw["first_seed"] = args.first_seed
    if args.mismatch is not None:
        kw["execution"] = replace(ExecutionSettings(), mismatch_pct=args.mismatch)
    return StudySettings(**kw)


def _print(line: str) -> None:
    print(line, flush=True)  # progress lines appear as they happen, also through a pipe


def cli(args: Any, log: Callable[[str], Any] = _print) -> int:
    """``python -m scenarios execute``: 0 when every plan was solved and executed, 1 when a
    scenario's plan failed (its Ipopt status is printed; nothing is executed on it), 130 when
    stopped (the draws so far saved, resumed by the next run). Bad input raises ValueError
    (exit 2 in the command line)."""
    settings = settings_from_args(args)
    names = list(args.names) or list(STUDY_SCENARIOS)
    for n in names:
        scenario(n)
    say = None if args.quiet else log
    codes = [EXIT_OK]
    with WorkerPool(settings.workers, draw_work) as pool:
        for n in names:
            try:
                res = run_scenario(n, args.out, settings, pool=pool, log=say, keep=bool(getattr(args, "keep", False)))
            except PlanFailed as err:
                log(f"[{n}] {err}")
                codes.append(EXIT_SOLVER_FAILED)
                continue
            log(f"[{res.name}] results in {res.out_dir}/")
            if res.interrupted:
                print(f"[{res.name}] interrupted during {res.summary.get('interrupted_during')}: what was computed is saved with "
                      "status 'interrupted'; the same command again resumes the draws", file=sys.stderr)
                return EXIT_INTERRUPTED
    log(f"wrote {write_readme(args.out)}")
    return worst(codes)


__all__ = [
    "STUDY_SCENARIOS",
    "ScenarioResult",
    "case_of",
    "cli",
    "run_scenario",
    "run_study",
    "scenario",
    "settings_from_args",
    "study_case",
    "tube_radius_um",
    "write_readme",
]
