"""Long moves as scenarios: files, the planner's run, the comparison, the ε study.

A long-range scenario is a scenario file (``scenarios/data/longrange/NAME.toml``, or any
.toml path) with a ``[longrange]`` table; the rest of the file is an ordinary scenario (the
swimmer, the path, the horizon, the explicit method's rules and an ``[ocp]`` table, used by
the full-horizon collocation of ``compare``)::

    [longrange]
    library = "table"          # gait library: OUT/gaits/<library>_<Hmax>mT (or a folder path)
    hmax_mT = 50.0             # bound on |H| (mT), at most the library's
    eps_um = 2.0               # the tube (um)
    mode = "fixed_T"           # or "min_time"
    theta0 = "free"            # or a heading (rad)
    eps_study_um = [3.0, 2.0, 1.5, 1.0]   # --eps-study: the smallest eps the planner holds
    # and any LongRangeSettings field: margin, smoothness, max_growth, window, horizon, ...

``python -m scenarios solve NAME`` writes ``OUT/NAME/``: ``summary.json`` (``methods.explicit``
and ``methods.longrange``), ``explicit.csv``/``.json``, ``longrange.csv``/``.json`` (the
applied lab- and body-frame field and the re-simulated trajectory, the columns and row
convention of ``ocp.csv``), ``family.json`` (the stroke family used), the figures and
``swimmer.gif``. The folder is assembled beside its destination and swapped in whole.
``python -m scenarios compare NAME`` writes ``OUT/NAME/compare/``.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import resource
import signal
import sys
import time
import tomllib
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path as FsPath
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from models.swimmer import SwimmerModel, build_model
from ocp.files import StagedFolder, atomic_write, atomic_write_text, to_json
from ocp.interrupts import stop_signals_deferred
from ocp.longrange import plots as lr_plots
from ocp.longrange.correction import WindowSettings
from ocp.longrange.family import GaitFamily, fit_family
from scenarios.longrange_report import smallest_eps_held
from ocp.longrange.planner import LongRangeInfeasible, LongRangeResult, LongRangeSettings, plan_long_move
from ocp.plots import timeseries
from ocp.solution import Solution
from scenarios.registry import Scenario, ScenarioError, scenario_from_dict

DATA_DIR: str = "longrange"
"""Folder of the built-in long-range scenarios under ``scenarios/data``."""
FIGURE_DPI: int = 110
LONGRANGE_KEYS: frozenset[str] = frozenset(
    {"library", "hmax_mT", "eps_um", "mode", "theta0", "eps_study_um", "margin", "smoothness", "max_growth",
     "window", "horizon", "terminal_weight", "track_weight", "anchor", "replan_threshold", "delta", "open_loop_check", "growth_check", "collocation_cap_s"}
)
EXIT_NOT_FOLLOWED: int = 3
"""Exit status of a move planned but not followed (the verdict's "unverified")."""
EXIT_NO_PLAN: int = 1
"""Exit status when the planner produced no plan (a solver failure)."""
COLLOCATION_CAP_S: float = 600.0
"""Wall-time cap of the full-horizon collocation of ``compare`` (Ipopt's max_wall_time)."""
COLLOCATION_BUILD_ALLOWANCE_S: float = 300.0
"""The child process running it is stopped this long after Ipopt's cap (the NLP's build is
not under Ipopt's cap)."""
COLLOCATION_MEMORY_BYTES: int = 6 * 1024**3
"""Address-space limit of that child process (it shares the machine)."""


@dataclass(frozen=True)
class LongRangeScenario:
    """A scenario with the planner's settings."""

    name: str
    base: Scenario
    settings: LongRangeSettings
    library: str
    eps_study_um: tuple[float, ...] = ()
    source: str = ""
    collocation_cap_s: float = COLLOCATION_CAP_S

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (summary.json's "scenario")."""
        return {**self.base.to_dict(), "longrange": {"library": self.library, **self.settings.to_dict(),
                                                     "eps_study_um": list(self.eps_study_um)}}


# ---- files -----------------------------------------------------------------------------------
def _data_files() -> dict[str, Any]:
    root = resources.files("scenarios").joinpath("data", DATA_DIR)
    return {e.name[: -len(".toml")]: e for e in root.iterdir() if e.name.endswith(".toml")} if root.is_dir() else {}


def names() -> list[str]:
    """The built-in long-range scenarios."""
    return sorted(_data_files())


def is_longrange(name: str) -> bool:
    """A built-in long-range scenario's name, or a .toml file with a [longrange] table."""
    if name in _data_files():
        return True
    if name.endswith(".toml") and os.path.isfile(name):
        try:
            return "longrange" in tomllib.loads(FsPath(name).read_text(encoding="utf-8"))
        except (tomllib.TOMLDecodeError, UnicodeDecodeError, OSError):
            return False
    return False


def scenario_from_toml(name: str, data: dict[str, Any], src: str) -> LongRangeScenario:
    """Validate a long-range scenario file's content (ScenarioError names the bad key)."""
    data = dict(data)
    lr = data.pop("longrange", None)
    if not isinstance(lr, dict):
        raise ScenarioError(f"{src}: a long-range scenario needs a [longrange] table")
    unknown = set(lr) - LONGRANGE_KEYS
    if unknown:
        raise ScenarioError(f"{src}: unknown key(s) {sorted(unknown)} in [longrange]; allowed: {sorted(LONGRANGE_KEYS)}")
    base = scenario_from_dict(name, data, src)
    lib = lr.get("library", "table")
    if not isinstance(lib, str) or not lib:
        raise ScenarioError(f"{src}: [longrange] library must be a library name or folder, got {lib!r}")
    theta0 = lr.get("theta0", "free")
    if theta0 == "free":
        theta0 = None
    elif isinstance(theta0, bool) or not isinstance(theta0, (int, float)):
        raise ScenarioError(f"{src}: [longrange] theta0 must be \"free\" or a heading in rad, got {theta0!r}")
    win = WindowSettings()
    try:
        window = WindowSettings(window=lr.get("window", win.window), horizon=lr.get("horizon", win.horizon),
                                terminal_weight=float(lr.get("terminal_weight", win.terminal_weight)),
                                track_weight=float(lr.get("track_weight", win.track_weight)),
                                anchor=lr.get("anchor", win.anchor),
                                replan_threshold=float(lr.get("replan_threshold", win.replan_threshold)))
        kw = {k: lr[k] for k in ("hmax_mT", "eps_um", "mode", "margin", "smoothness", "max_growth", "delta",
                                 "open_loop_check", "growth_check") if k in lr}
        settings = LongRangeSettings(theta0_rad=theta0, window=window, **kw)
    except (TypeError, ValueError) as err:
        raise ScenarioError(f"{src}: [longrange] {err}") from None
    study = lr.get("eps_study_um", [])
    if not isinstance(study, list) or not all(isinstance(e, (int, float)) and not isinstance(e, bool) and e > 0 for e in study):
        raise ScenarioError(f"{src}: [longrange] eps_study_um must be a list of positive numbers (um), got {study!r}")
    cap = lr.get("collocation_cap_s", COLLOCATION_CAP_S)
    if isinstance(cap, bool) or not isinstance(cap, (int, float)) or not cap > 0:
        raise ScenarioError(f"{src}: [longrange] collocation_cap_s must be a positive number of seconds, got {cap!r}")
    return LongRangeScenario(name, base, settings, lib, tuple(sorted((float(e) for e in study), reverse=True)), src, float(cap))


def get(name: str) -> LongRangeScenario:
    """A built-in long-range scenario, or one from a .toml path."""
    files = _data_files()
    if name in files:
        entry = files[name]
        src = f"scenarios/data/{DATA_DIR}/{entry.name}"
        return scenario_from_toml(name, tomllib.loads(entry.read_text(encoding="utf-8")), src)
    p = FsPath(name)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ScenarioError(f"long-range scenario {name!r}: no such built-in scenario or file (built-in: {', '.join(names())})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ScenarioError(f"{p}: not a valid TOML file: {err}") from None
    return scenario_from_toml(p.stem, data, str(p))


# ---- the gait library and its family ---------------------------------------------------------------
def repo_results() -> FsPath:
    """The repository's results/ folder (committed gait libraries and stroke families)."""
    return FsPath(__file__).resolve().parents[1] / "results"


def library_folder(lsc: LongRangeScenario, out_root: FsPath) -> FsPath:
    """Where the scenario's gait library is: a folder path, or OUT/gaits/NAME_<Hmax>mT (then
    the repository's results/gaits/); ValueError saying how to build it when missing."""
    if "/" in lsc.library or os.sep in lsc.library:
        folder = FsPath(lsc.library)
        if (folder / "library.json").is_file():
            return folder
        raise ValueError(f"[{lsc.name}] no gait library in {str(folder)!r} (library.json missing)")
    hmax = lsc.settings.hmax_mT
    tag = f"{lsc.library}_{hmax:g}mT" if hmax is not None else lsc.library
    for root in (FsPath(out_root) / "gaits", repo_results() / "gaits"):
        if (root / tag / "library.json").is_file():
            return root / tag
    raise ValueError(
        f"[{lsc.name}] no gait library {tag!r} under {str(FsPath(out_root) / 'gaits')!r} or {str(repo_results() / 'gaits')!r}: "
        f"build it with `python -m scenarios gaits {lsc.library} --hmax {hmax:g}`"
    )


def load_family(lsc: LongRangeScenario, out_root: FsPath, model: SwimmerModel, log: Any = print) -> tuple[GaitFamily, dict[str, Any]]:
    """The stroke family of the scenario's library: an existing family.json of the same library
    (same digest) in OUT/*/ or the repository's results/*/ if there is one, else fitted now
    (CVODES on every node; tens of seconds)."""
    from ocp.gait import GaitLibrary  # the gait module's library format

    from ocp.longrange.family import FAMILY_FORMAT_VERSION, library_digest

    folder = library_folder(lsc, out_root)
    library = GaitLibrary.load(folder)
    if library.params != lsc.base.params:
        raise ValueError(f"[{lsc.name}] the gait library in {folder} is for another swimmer than the scenario's")
    digest = library_digest(library)
    info = {"library_folder": str(folder), "library_digest": digest, "gaits": [g.name for g in library.gaits]}
    candidates = sorted(FsPath(out_root).glob("*/family.json")) + sorted(repo_results().glob("*/family.json"))
    for cand in candidates:
        try:
            d = json.loads(cand.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            continue
        if d.get("digest") == digest and d.get("format_version") == FAMILY_FORMAT_VERSION:
            info["family_source"] = str(cand)
            return GaitFamily.from_dict(d), info
    log(f"[{lsc.name}] fitting the stroke family to {folder} (CVODES on every node) ...")
    fam = fit_family(library, model, progress=None)
    info["family_source"] = "fitted"
    log(f"[{lsc.name}] family: {len(fam.names)} gaits, {fam.stats['nodes']} nodes, {fam.stats['cpu_s']:.1f} s CPU; "
        f"multiplier per cycle {fam.stats['multiplier_range'][0]:.3g}-{fam.stats['multiplier_range'][1]:.3g}")
    return fam, info


# ---- solve ------------------------------------------------------------------------------------------
def _save_figure(out: FsPath, name: str, fig: Any) -> str:
    atomic_write(out / name, lambda f: fig.savefig(f, dpi=FIGURE_DPI))
    plt.close(fig)
    return name


def _figures(out: FsPath, lsc: LongRangeScenario, res: LongRangeResult, explicit: Solution, gif: bool) -> list[str]:
    written = [
        _save_figure(out, "path.png", lr_plots.overview(res, title=f"{lsc.name}: {res.status}, {res.plan.K} cycles, "
                                                                   f"max distance {res.check.max_distance_um:.3g} um (eps {lsc.settings.eps_um:g} um)")),
        _save_figure(out, "distance.png", lr_plots.distance(res, title=f"{lsc.name}: distance to the path")),
        _save_figure(out, "cycles.png", lr_plots.cycles(res, title=f"{lsc.name}: heading and controls per cycle")),
        _save_figure(out, "timeseries_longrange.png", timeseries(res.solution, title=f"{lsc.name} — longrange: {res.status}")),
        _save_figure(out, "timeseries_explicit.png", timeseries(explicit, title=f"{lsc.name} — explicit: {explicit.status}")),
    ]
    if gif:
        atomic_write(out / "swimmer.gif", lambda f: plt.close(lr_plots.animate(res, f)))
        written.append("swimmer.gif")
    return written


def _family_summary(fam: GaitFamily, info: dict[str, Any]) -> dict[str, Any]:
    return {**info, "gaits_blended": list(fam.names), "turns_rad": fam.turns.tolist(), "period_s": fam.period * fam.params.scales.time_s,
            "nodes": fam.stats.get("nodes"), "check_error_rel": fam.stats.get("check_error_rel"),
            "multiplier_range": fam.stats.get("multiplier_range"), "fit_cpu_s": fam.stats.get("cpu_s")}


def run_planner(lsc: LongRangeScenario, family: GaitFamily, model: SwimmerModel, settings: LongRangeSettings | None = None,
                log: Any = print) -> LongRangeResult:
    """The planner on the scenario's path and horizon."""
    return plan_long_move(family, lsc.base.path, lsc.base.T_s, lsc.settings if settings is None else settings, model=model,
                          progress=lambda s: log(f"[{lsc.name}] {s}"))


def eps_study(lsc: LongRangeScenario, family: GaitFamily, model: SwimmerModel, log: Any = print) -> list[dict[str, Any]]:
    """The planner at each ε of the study, from the largest down, until one is not held
    (without the diagnostic re-simulations); one row each."""
    rows = []
    for eps in lsc.eps_study_um:
        st = replace(lsc.settings, eps_um=eps, open_loop_check=False, growth_check=False)
        try:
            r = run_planner(lsc, family, model, st, log=lambda _s: None)
            row = {"eps_um": eps, "status": r.status, "max_distance_um": None if r.check is None else r.check.max_distance_um,
                   "end_distance_um": None if r.check is None else r.check.end_distance_um, "energy_mT2_s":
                   None if r.solution is None else r.solution.energy_mT2_s, "wiggle_um": r.figures.get("wiggle_um"),
                   "wall_time_s": r.figures.get("wall_time_s")}
        except LongRangeInfeasible as err:
            row = {"eps_um": eps, "status": "infeasible", "reason": str(err)}
        log(f"[{lsc.name}] eps study: eps = {eps:g} um: {row['status']}"
            + (f", max distance {row['max_distance_um']:.3g} um" if row.get("max_distance_um") is not None else ""))
        rows.append(row)
        if row["status"] != "followed":
            break
    return rows


@dataclass
class LongRangeRun:
    """What one run produced."""

    name: str
    out_dir: FsPath
    summary: dict[str, Any]
    result: LongRangeResult | None = None
    interrupted: bool = False

    @property
    def status(self) -> str:
        """summary.json's status."""
        return str(self.summary.get("status"))


def solve_longrange(lsc: LongRangeScenario, out_root: FsPath, *, gif: bool = True, study: bool = False,
                    progress: bool = True, log: Any = print) -> LongRangeRun:
    """The explicit method (its early stop on record), then the planner, files in OUT/NAME/."""
    say = log if progress else (lambda _s: None)
    model = build_model(lsc.base.params)
    family, info = load_family(lsc, out_root, model, log=say)
    stage = StagedFolder(FsPath(out_root) / lsc.name)
    from scenarios.runner import versions

    summary: dict[str, Any] = {"scenario": lsc.to_dict(), "params": lsc.base.params.to_dict(), "control": "piecewise_constant",
                               "field_frame_longrange": "lab", "versions": versions(), "methods": {}, "files": {},
                               "family": _family_summary(family, info)}
    run = LongRangeRun(lsc.name, FsPath(out_root) / lsc.name, summary)
    try:
        say(f"[{lsc.name}] explicit method (exact tracking) over T = {lsc.base.T_s:.4g} s ...")
        ex = lsc.base.explicit_solution(model)
        summary["methods"]["explicit"] = ex.summary()
        ex.save(stage.dir / "explicit")
        summary["files"]["explicit"] = "explicit"
        say(f"[{lsc.name}] explicit: {ex.status} at t = {ex.t[-1]:.4g} s, after "
            f"{float(np.sum(np.linalg.norm(np.diff(ex.Z[:, 0:2], axis=0), axis=1))):.3g} um")
        family.save(stage.dir / "family.json")
        summary["files"]["family"] = "family.json"
        try:
            res = run_planner(lsc, family, model, log=say)
        except LongRangeInfeasible as err:
            summary["methods"]["longrange"] = {"method": "longrange", "status": "infeasible", "success": False, "reason": str(err),
                                               **{k: v for k, v in err.figures.items() if not isinstance(v, (list, dict))}}
            summary["status"] = "infeasible"
            res = None
        run.result = res
        if res is not None:
            summary["methods"]["longrange"] = res.summary()
            summary["longrange_details"] = {"drift": res.figures.get("drift"), "min_time": res.figures.get("min_time_progress"),
                                            "wiggle_per_cycle_um": res.figures.get("wiggle_per_cycle_um")}
            summary["status"] = res.status
            if res.solution is not None:
                res.solution.save(stage.dir / "longrange")
                summary["files"]["longrange"] = "longrange"
                summary["files"]["figures"] = _figures(stage.dir, lsc, res, ex, gif)
        if study and lsc.eps_study_um:
            summary["eps_study"] = eps_study(lsc, family, model, log=say)
            summary["smallest_eps_held_um"] = smallest_eps_held(summary)
    except KeyboardInterrupt:
        run.interrupted = True
        summary["status"] = "interrupted"
    except BaseException:
        stage.discard()
        raise
    try:
        with stop_signals_deferred() as late:
            atomic_write_text(stage.dir / "summary.json", to_json(summary))
        stage.commit()
    except BaseException:
        stage.discard()
        raise
    if late and not run.interrupted:
        raise KeyboardInterrupt
    return run


# ---- compare ----------------------------------------------------------------------------------------
def _collocation_child(sc_name: str, src: str, N: int, cap_s: float, queue: Any) -> None:
    """Child process: the full-horizon collocation at N control intervals (Ipopt capped)."""
    try:
        resource.setrlimit(resource.RLIMIT_AS, (COLLOCATION_MEMORY_BYTES, COLLOCATION_MEMORY_BYTES))
    except (ValueError, OSError):
        pass
    t0 = time.perf_counter()
    out: dict[str, Any] = {"N": N}
    try:
        from ocp.solver import IpoptOptions, solve

        lsc = get(src if src.endswith(".toml") else sc_name)
        sc = lsc.base
        settings = sc.ocp.with_overrides(N=N)
        problem = sc.problem(settings)
        sol = solve(problem, settings.grid, init="rest", ipopt=replace(IpoptOptions(), max_wall_time_s=cap_s, max_iter=settings.max_iter))
        out.update({k: v for k, v in sol.summary().items()})
        out["build_time_s"] = sol.stats.get("build_time_s")
        out["n_variables"] = sol.stats.get("n_variables")
        p = sol.Z[:, 0:2]
        out["reached_um"] = float(np.linalg.norm(p[-1] - p[0]))
        out["path_length_um"] = float(sc.path.length(sc.T_s))
    except MemoryError:
        out.update({"status": "out_of_memory", "success": False})
    except Exception as err:  # the child reports whatever stopped it
        out.update({"status": f"error: {type(err).__name__}: {str(err).splitlines()[-1] if str(err) else ''}", "success": False})
    out["wall_s"] = time.perf_counter() - t0
    out["peak_rss_MB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    queue.put(out)


def full_horizon_collocation(lsc: LongRangeScenario, N: int, log: Any = print) -> dict[str, Any]:
    """The scenario's [ocp] problem at N control intervals in a child process (address space
    limited, Ipopt capped at the scenario's collocation_cap_s, the child stopped
    COLLOCATION_BUILD_ALLOWANCE_S later): its summary, or how it ended."""
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    proc = ctx.Process(target=_collocation_child, args=(lsc.name, lsc.source, int(N), lsc.collocation_cap_s, q))
    t0 = time.perf_counter()
    proc.start()
    out: dict[str, Any] | None = None
    while proc.is_alive() and time.perf_counter() - t0 < lsc.collocation_cap_s + COLLOCATION_BUILD_ALLOWANCE_S:
        try:
            out = q.get(timeout=5.0)
            break
        except Exception:  # queue.Empty
            continue
    if out is None:
        try:
            out = q.get_nowait()
        except Exception:
            out = None
    if proc.is_alive():
        proc.terminate()
        proc.join(10)
    if out is None:
        if proc.exitcode in (None, -signal.SIGTERM):
            status = "stopped"
        elif proc.exitcode == -signal.SIGABRT:  # how a C++ allocation failure (std::bad_alloc) under RLIMIT_AS ends
            status = f"aborted (SIGABRT, as an allocation failure under its {COLLOCATION_MEMORY_BYTES / 1024**3:g} GB address-space limit ends)"
        else:
            status = f"crashed (exit code {proc.exitcode})"
        out = {"N": N, "status": status, "success": False, "wall_s": time.perf_counter() - t0}
    log(f"[{lsc.name}] full-horizon collocation at N = {N}: {out.get('status')} after {out.get('wall_s', float('nan')):.0f} s")
    return out


def compare_longrange(lsc: LongRangeScenario, out_root: FsPath, *, progress: bool = True, log: Any = print,
                      collocation: bool = True) -> dict[str, Any]:
    """Exact tracking (where it stops), one full-horizon collocation at the N the move needs
    (capped), and the planner: one table (comparison.json) and one figure (comparison.png)."""
    say = log if progress else (lambda _s: None)
    model = build_model(lsc.base.params)
    family, _ = load_family(lsc, out_root, model, log=say)
    ex = lsc.base.explicit_solution(model)
    L = lsc.base.path.length(lsc.base.T_s)
    ex_dist = float(np.sum(np.linalg.norm(np.diff(ex.Z[:, 0:2], axis=0), axis=1)))
    rows: dict[str, dict[str, Any]] = {"explicit": {"status": ex.status, "t_end_s": float(ex.t[-1]), "distance_um": ex_dist,
                                                    "fraction_of_path": ex_dist / L, "energy_mT2_s": ex.energy_mT2_s,
                                                    "max_field_mT": ex.max_field_mT}}
    keys = ("status", "T_s", "cycles", "energy_mT2_s", "max_field_mT", "max_distance_um", "end_distance_um", "wall_time_s",
            "planning_wall_s", "correction_wall_s")
    solved = _solved_run(lsc, FsPath(out_root))
    res: LongRangeResult | None = None
    planner_xy: np.ndarray | None = None
    if solved is not None:  # the planner's row from the run of `solve` with the same scenario and settings
        s, planner_xy = solved
        rows["longrange"] = {**{k: s.get(k) for k in keys}, "source": str(FsPath(out_root) / lsc.name / "summary.json")}
        K = int(s["cycles"])
    else:
        try:
            res = run_planner(lsc, family, model, replace(lsc.settings, open_loop_check=False, growth_check=False), log=say)
            s = res.summary()
            rows["longrange"] = {k: s.get(k) for k in keys}
            K = res.plan.K
            planner_xy = None if res.solution is None else res.solution.Z[:, 0:2]
        except LongRangeInfeasible as err:
            rows["longrange"] = {"status": "infeasible", "reason": str(err)}
            K = int(math.floor(lsc.base.T_s / (family.period * family.params.scales.time_s)))
    N = K * family.n_intervals
    if collocation:
        rows["collocation"] = full_horizon_collocation(lsc, N, log=say)
    table = {"scenario": lsc.name, "path_length_um": L, "N_needed": N, "cycles": K, "intervals_per_cycle": family.n_intervals,
             "collocation_cap_s": lsc.collocation_cap_s, "rows": rows}
    stage = StagedFolder(FsPath(out_root) / lsc.name / "compare")
    try:
        atomic_write_text(stage.dir / "comparison.json", to_json(table))
        _save_figure(stage.dir, "comparison.png", _comparison_figure(lsc, ex, planner_xy, rows, L))
        stage.commit()
    except BaseException:
        stage.discard()
        raise
    for label, row in rows.items():
        say(f"  {label:12s} {row}")
    return table


def _solved_run(lsc: LongRangeScenario, out_root: FsPath) -> tuple[dict[str, Any], np.ndarray] | None:
    """``methods.longrange`` and the re-simulated tracked point (μm) of OUT/NAME/ when `solve`
    wrote it for this very scenario (same file content and settings), else None."""
    folder = out_root / lsc.name
    try:
        summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None
    lr = summary.get("methods", {}).get("longrange")
    if not lr or json.loads(to_json(lsc.to_dict())) != summary.get("scenario") or "longrange" not in summary.get("files", {}):
        return None
    try:
        sol = Solution.load(folder / summary["files"]["longrange"])
    except (OSError, ValueError, KeyError):
        return None
    return lr, sol.Z[:, 0:2]


def _comparison_figure(lsc: LongRangeScenario, ex: Solution, planner_xy: np.ndarray | None, rows: dict[str, Any], L: float) -> Any:
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11.0, 4.5), gridspec_kw={"width_ratios": [2.0, 1.0]})
    curve_p = lsc.base.path.sample(np.linspace(0.0, lsc.base.T_s, 2000))
    ax.plot(curve_p[:, 0], curve_p[:, 1], "-", color="tab:blue", lw=1.5, label="path")
    ax.plot(ex.Z[:, 0], ex.Z[:, 1], "-", color="tab:red", lw=2.0, label=f"exact tracking ({ex.status})")
    if planner_xy is not None:
        ax.plot(planner_xy[:, 0], planner_xy[:, 1], "-", color="black", lw=0.6, label=f"two-scale planner ({rows['longrange'].get('status')})")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (μm)")
    ax.set_ylabel("y (μm)")
    ax.legend(fontsize=7)
    ax.grid(True, lw=0.3, alpha=0.5)
    labels, frac = [], []
    for label, row in rows.items():
        labels.append(f"{label}\n{row.get('status')}")
        if label == "explicit":
            frac.append(row["fraction_of_path"])
        elif label == "longrange":
            frac.append(1.0 if row.get("status") == "followed" else 0.0)
        else:
            reached = row.get("reached_um")
            frac.append(0.0 if reached is None or not row.get("success") else min(1.0, reached / L))
    bx.barh(labels, frac, color=["tab:red", "black", "tab:green"][: len(labels)])
    bx.set_xlim(0, 1.05)
    bx.set_xlabel("fraction of the path followed")
    fig.suptitle(f"{lsc.name}: exact tracking, full-horizon collocation, two-scale planner", fontsize=10)
    fig.tight_layout()
    return fig


# ---- command line -------------------------------------------------------------------------------------
NOT_FOR_LONGRANGE: tuple[str, ...] = ("N", "degree", "scheme", "elements", "mode", "weight", "delta", "init", "max_iter")
"""Options of ``solve`` that set the collocation, not the planner."""


def cmd_solve(args: Any) -> int:
    """``python -m scenarios solve NAME`` for a long-range scenario (exit 0 followed, 3 planned
    but not followed by the end-to-end re-simulation, 1 no plan, 2 infeasible, 130
    interrupted): the exit statuses of ``python -m scenarios solve``."""
    bad = [k for k in NOT_FOR_LONGRANGE if getattr(args, k, None) is not None]
    if bad:
        raise ValueError(f"option(s) {', '.join('--' + b.replace('_', '-') for b in bad)} do not apply to a long-range scenario")
    lsc = get(args.name)
    over = {k: v for k, v in (("eps_um", getattr(args, "eps_um", None)), ("hmax_mT", getattr(args, "hmax_mT", None))) if v is not None}
    if over:
        try:
            lsc = replace(lsc, settings=replace(lsc.settings, **over))
        except ValueError as err:
            raise ValueError(f"[{lsc.name}] {err}") from None
    run = solve_longrange(lsc, args.out, gif=not args.no_gif, study=bool(getattr(args, "eps_study", False)), progress=not args.quiet,
                          log=print)
    print(f"[{lsc.name}] results in {run.out_dir}/ ({run.status})")
    if run.interrupted:
        print(f"[{lsc.name}] interrupted: partial results saved with status 'interrupted'", file=sys.stderr)
        return 130
    if run.status != "followed":
        reason = run.summary.get("methods", {}).get("longrange", {}).get("reason", "")
        print(f"[{lsc.name}] {run.status}: {reason}", file=sys.stderr)
        return EXIT_NOT_FOLLOWED if run.status == "not_followed" else EXIT_NO_PLAN
    return 0


def cmd_compare(args: Any) -> int:
    """``python -m scenarios compare NAME`` for a long-range scenario."""
    lsc = get(args.name)
    table = compare_longrange(lsc, args.out, progress=not args.quiet, log=print)
    print(f"[{lsc.name}] comparison in {FsPath(args.out) / lsc.name / 'compare'}/")
    status = table["rows"].get("longrange", {}).get("status")
    return 0 if status == "followed" else EXIT_NOT_FOLLOWED if status == "not_followed" else EXIT_NO_PLAN


def list_lines() -> list[str]:
    """One line per built-in long-range scenario (for ``python -m scenarios list``)."""
    out = []
    for name in names():
        try:
            lsc = get(name)
        except ScenarioError as err:
            out.append(f"{name:18s} (invalid: {err})")
            continue
        st = lsc.settings
        hmax = "library's" if st.hmax_mT is None else f"{st.hmax_mT:g} mT"
        out.append(f"{name:18s} {type(lsc.base.path).__name__:12s} T = {lsc.base.T_s:.4g} s  longrange: {st.mode}, "
                   f"Hmax = {hmax}, eps = {st.eps_um:g} um   {lsc.base.description}")
    return out


__all__ = ["LongRangeRun", "LongRangeScenario", "cmd_compare", "cmd_solve", "compare_longrange", "eps_study", "get", "is_longrange",
           "library_folder", "list_lines", "load_family", "names", "repo_results", "scenario_from_toml", "solve_longrange"]
