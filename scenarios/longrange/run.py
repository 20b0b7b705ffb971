"""Long moves as scenarios: the planner's run (``solve``), the ε study, the command line.

``python -m scenarios solve NAME`` writes ``OUT/NAME/``: ``summary.json`` (``methods.explicit``
and ``methods.longrange``, with the move's verdict record ``judgement``),
``explicit.csv``/``.json``, ``longrange.csv``/``.json`` (the applied field and the
re-simulated trajectory: the columns of ``ocp.csv``, but the field held per row is the lab
frame's (Hx, Hy), which the file's first line says, ``# field held per row: Hx,Hy (lab
frame)``; H_par, H_perp are its body-frame values at the row's time), ``family.json`` (the
stroke family used), the figures and ``swimmer.gif``. The folder is assembled beside its
destination and swapped in whole (:func:`scenarios.staging.staged_run`): a stop request
(Ctrl-C, SIGTERM) ends the run within seconds with what was computed saved, summary.json's
status "interrupted" and ``interrupted_during`` the phase (``longrange_interrupted.json``
holds the plan when the planner had one).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, replace
from pathlib import Path as FsPath
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from models.swimmer import SwimmerModel, build_model
from ocp.files import atomic_write_text, to_json
from ocp.longrange import GaitFamily, LongRangeInfeasible, LongRangeResult, LongRangeSettings, LongRangeStopped, Stroke, plan_long_move
from ocp.longrange import plots as lr_plots
from ocp.longrange.result import METHOD
from ocp.plots import timeseries
from ocp.progress import Progress
from ocp.solution import Solution
from scenarios.exit_codes import EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_OK, EXIT_SOLVER_FAILED, EXIT_UNVERIFIED
from scenarios.figures import save_figures, save_with
from scenarios.longrange.library import available_strokes, build_command, family_summary, load_family
from scenarios.longrange.report import smallest_eps_held
from scenarios.longrange.spec import LongRangeScenario, get, names
from scenarios.registry import ScenarioError
from scenarios.staging import staged_run

INTERRUPTED_FILE: str = "longrange_interrupted.json"
"""What the planner had computed when a stop request ended it (the plan's figures, controls, poses)."""
RUN_EXIT: dict[str, int] = {"followed": EXIT_OK, "not_followed": EXIT_UNVERIFIED, "infeasible": EXIT_BAD_INPUT,
                            "plan_failed": EXIT_SOLVER_FAILED, "interrupted": EXIT_INTERRUPTED}
"""Exit status of a long-range run by summary.json's status: followed; planned but not followed
by the end-to-end re-simulation; impossible under the bound and tube asked (the input to
change is named); the cycle-scale plan failed; stopped."""
NOT_FOR_LONGRANGE: tuple[str, ...] = ("N", "degree", "scheme", "elements", "mode", "weight", "delta", "init", "max_iter")
"""Options of ``solve`` that set the collocation, not the planner."""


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


def run_planner(lsc: LongRangeScenario, family: GaitFamily, model: SwimmerModel, settings: LongRangeSettings | None = None,
                log: Any = print, strokes: list[Stroke] | tuple[Stroke, ...] = ()) -> LongRangeResult:
    """The planner on the scenario's path and horizon (``strokes``: the verified straight
    strokes at hand, for the speed check and its message)."""
    return plan_long_move(family, lsc.base.path, lsc.base.T_s, lsc.settings if settings is None else settings, model=model,
                          progress=lambda s: log(f"[{lsc.name}] {s}"), strokes=strokes, build=build_command(lsc))


def eps_study(lsc: LongRangeScenario, family: GaitFamily, model: SwimmerModel, log: Any = print,
              strokes: list[Stroke] | tuple[Stroke, ...] = ()) -> list[dict[str, Any]]:
    """The planner at each ε of the study, from the largest down, until one is not held
    (without the diagnostic re-simulations); one row each."""
    rows = []
    meter = Progress("tubes done", len(lsc.eps_study_um), None)
    for eps in lsc.eps_study_um:
        st = replace(lsc.settings, eps_um=eps, open_loop_check=False, growth_check=False)
        try:
            r = run_planner(lsc, family, model, st, log=lambda _s: None, strokes=strokes)
            row = {"eps_um": eps, "status": r.status, "max_distance_um": None if r.check is None else r.check.max_distance_um,
                   "end_distance_um": None if r.check is None else r.check.end_distance_um, "energy_mT2_s":
                   None if r.solution is None else r.solution.energy_mT2_s, "wiggle_um": r.figures.get("wiggle_um"),
                   "wall_time_s": r.figures.get("wall_time_s")}
        except LongRangeInfeasible as err:
            row = {"eps_um": eps, "status": "infeasible", "reason": str(err)}
        rows.append(row)
        log(f"[{lsc.name}] eps study: eps = {eps:g} um: {row['status']}"
            + (f", max distance {row['max_distance_um']:.3g} um" if row.get("max_distance_um") is not None else "")
            + f" ({meter.line(len(rows))})")
        if row["status"] != "followed":
            break
    return rows


def _scalars(figures: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in figures.items() if not isinstance(v, (list, dict))}


def _planner(lsc: LongRangeScenario, family: GaitFamily, model: SwimmerModel, strokes: list[Stroke], summary: dict[str, Any],
             partial: dict[str, Any], say: Any) -> LongRangeResult | None:
    """The planner's run, its entry in the summary; None when the move is infeasible. A stop
    request is recorded (the phase, what was computed) and re-raised."""
    try:
        res = run_planner(lsc, family, model, log=say, strokes=strokes)
    except LongRangeInfeasible as err:
        summary["methods"]["longrange"] = {"method": METHOD, "status": "infeasible", "success": False, "verified": False,
                                           "reason": str(err), **_scalars(err.figures)}
        summary["status"] = "infeasible"
        return None
    except LongRangeStopped as stop:
        summary["interrupted_during"] = stop.phase
        summary["methods"]["longrange"] = {"method": METHOD, "status": "interrupted", "success": False, "verified": False,
                                           "interrupted_during": stop.phase, **_scalars(stop.figures)}
        partial.update(stop.figures)
        raise
    summary["methods"]["longrange"] = res.summary()
    summary["longrange_details"] = {"drift": res.figures.get("drift"), "min_time": res.figures.get("min_time_progress"),
                                    "wiggle_per_cycle_um": res.figures.get("wiggle_per_cycle_um")}
    summary["status"] = res.status
    return res


def _figures(out: FsPath, lsc: LongRangeScenario, res: LongRangeResult, explicit: Solution, gif: bool, log: Any) -> list[str]:
    """The move's figures (and GIF), each saved atomically; a stop request is honoured between them."""
    title = (f"{lsc.name}: {res.status}, {res.plan.K} cycles, max distance {res.check.max_distance_um:.3g} um "  # type: ignore[union-attr]
             f"(eps {lsc.settings.eps_um:g} um)")
    written, _ = save_figures(out, [
        ("path.png", lambda: lr_plots.overview(res, title=title)),
        ("distance.png", lambda: lr_plots.distance(res, title=f"{lsc.name}: distance to the path")),
        ("cycles.png", lambda: lr_plots.cycles(res, title=f"{lsc.name}: heading and controls per cycle")),
        ("timeseries_longrange.png", lambda: timeseries(res.solution, title=f"{lsc.name} — longrange: {res.status}")),
        ("timeseries_explicit.png", lambda: timeseries(explicit, title=f"{lsc.name} — explicit: {explicit.status}")),
    ], log=log)
    if gif:
        written.append(save_with(out, "swimmer.gif", lambda f: plt.close(lr_plots.animate(res, f))))
    return written


def _save_interrupted(folder: FsPath, partial: dict[str, Any], summary: dict[str, Any]) -> None:
    """On a stop: what the planner had computed, beside the summary."""
    if partial:
        atomic_write_text(folder / INTERRUPTED_FILE, to_json(partial))
        summary["files"]["longrange_interrupted"] = INTERRUPTED_FILE


def solve_longrange(lsc: LongRangeScenario, out_root: FsPath, *, gif: bool = True, study: bool = False,
                    progress: bool = True, log: Any = print) -> LongRangeRun:
    """The explicit method (its early stop on record), then the planner, files in OUT/NAME/
    (see the module doc)."""
    from scenarios.runner import versions

    say = log if progress else (lambda _s: None)
    model = build_model(lsc.base.params)
    summary: dict[str, Any] = {"scenario": lsc.to_dict(), "params": lsc.base.params.to_dict(), "control": "piecewise_constant",
                               "field_frame_longrange": "lab", "versions": versions(), "methods": {}, "files": {}}
    out = LongRangeRun(lsc.name, FsPath(out_root) / lsc.name, summary)
    partial: dict[str, Any] = {}
    with staged_run(FsPath(out_root) / lsc.name, summary) as run:
        run.on_stop(lambda: _save_interrupted(run.dir, partial, summary))
        run.enter("stroke family")  # read, or fitted (tens of seconds)
        family, info = load_family(lsc, out_root, model, log=say)
        strokes = available_strokes(lsc, out_root)
        summary.update({"family": family_summary(family, info), "strokes_at_hand": [s.to_dict() for s in strokes]})
        run.enter("explicit method")
        say(f"[{lsc.name}] explicit method (exact tracking) over T = {lsc.base.T_s:.4g} s ...")
        ex = lsc.base.explicit_solution(model)
        summary["methods"]["explicit"] = ex.summary()
        ex.save(run.dir / "explicit")
        summary["files"]["explicit"] = "explicit"
        say(f"[{lsc.name}] explicit: {ex.status} at t = {ex.t[-1]:.4g} s, after "
            f"{float(np.sum(np.linalg.norm(np.diff(ex.Z[:, 0:2], axis=0), axis=1))):.3g} um")
        family.save(run.dir / "family.json")
        summary["files"]["family"] = "family.json"
        run.enter("long-range planner")
        out.result = res = _planner(lsc, family, model, strokes, summary, partial, say)
        if res is not None and res.solution is not None:
            res.solution.save(run.dir / "longrange")  # its first line: the field held per row, Hx,Hy (lab frame)
            summary["files"]["longrange"] = "longrange"
            run.enter("figures")
            summary["files"]["figures"] = _figures(run.dir, lsc, res, ex, gif, say)
        if study and lsc.eps_study_um:
            run.enter("eps study")
            summary["eps_study"] = eps_study(lsc, family, model, log=say, strokes=strokes)
            summary["smallest_eps_held_um"] = smallest_eps_held(summary)
    out.interrupted = run.interrupted
    return out


def cmd_solve(args: Any) -> int:
    """``python -m scenarios solve NAME`` for a long-range scenario; the exit status of
    :data:`RUN_EXIT` (the statuses of ``python -m scenarios solve``), the reason on one line
    of standard error when it is not 0."""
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
        print(f"[{lsc.name}] interrupted during {run.summary.get('interrupted_during')}: partial results saved with status "
              "'interrupted'", file=sys.stderr)
        return EXIT_INTERRUPTED
    code = RUN_EXIT.get(run.status, EXIT_SOLVER_FAILED)
    if code != EXIT_OK:
        reason = str(run.summary.get("methods", {}).get("longrange", {}).get("reason", ""))
        print(f"[{lsc.name}] {reason if reason.startswith(run.status) else f'{run.status}: {reason}'}", file=sys.stderr)
    return code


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


__all__ = ["INTERRUPTED_FILE", "LongRangeRun", "NOT_FOR_LONGRANGE", "RUN_EXIT", "cmd_solve", "eps_study",
           "list_lines", "run_planner", "solve_longrange"]
