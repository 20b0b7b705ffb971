"""``python -m scenarios compare NAME`` for a long move: exact tracking, one full-horizon
collocation and the two-scale planner side by side.

Writes ``OUT/NAME/compare/``: ``comparison.json`` (one row per method) and ``comparison.png``.
The planner's row is read from the run of ``solve`` with the same scenario when there is one.
The collocation runs in a child process (its address space limited, Ipopt capped); a stop
request (Ctrl-C, SIGTERM) ends the child and the command within seconds, the rows so far
saved with status "interrupted" (:func:`scenarios.staging.staged_run`).
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import queue
import resource
import signal
import sys
import time
from dataclasses import replace
from pathlib import Path as FsPath
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from models.swimmer import build_model
from ocp.files import to_json
from ocp.interrupts import check_stop
from ocp.longrange import LongRangeInfeasible, LongRangeResult
from ocp.longrange.plots import WIGGLE_ALPHA
from ocp.solution import Solution
from scenarios.exit_codes import EXIT_INTERRUPTED, EXIT_OK, EXIT_SOLVER_FAILED, EXIT_UNVERIFIED
from scenarios.figures import save_figure
from scenarios.longrange.library import available_strokes, load_family
from scenarios.longrange.run import run_planner
from scenarios.longrange.spec import LongRangeScenario, get
from scenarios.staging import staged_run

COMPARISON_FILE: str = "comparison.json"
"""The comparison table's file in OUT/NAME/compare/."""
COLLOCATION_BUILD_ALLOWANCE_S: float = 300.0
"""The child process running the collocation is stopped this long after Ipopt's cap (the
NLP's build is not under Ipopt's cap)."""
COLLOCATION_MEMORY_BYTES: int = 6 * 1024**3
"""Address-space limit of that child process (it shares the machine)."""
POLL_S: float = 0.5
"""How often the command looks at the child (and at a stop request) while it runs (s)."""
ROW_KEYS: tuple[str, ...] = ("status", "T_s", "cycles", "energy_mT2_s", "max_field_mT", "max_distance_um", "end_distance_um",
                             "wall_time_s", "planning_wall_s", "correction_wall_s")
"""The planner's figures in its row."""


def _collocation_child(sc_name: str, src: str, N: int, cap_s: float, out_queue: Any) -> None:
    """Child process: the full-horizon collocation at N control intervals (Ipopt capped).
    Stop signals are the parent's to handle: it ends the child."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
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
    out_queue.put(out)


def _ended(proc: Any, N: int, t0: float) -> dict[str, Any]:
    """The row of a child that gave no answer: how it ended."""
    if proc.exitcode in (None, -signal.SIGTERM):
        status = "stopped"
    elif proc.exitcode == -signal.SIGABRT:  # how a C++ allocation failure (std::bad_alloc) under RLIMIT_AS ends
        status = f"aborted (SIGABRT, as an allocation failure under its {COLLOCATION_MEMORY_BYTES / 1024**3:g} GB address-space limit ends)"
    else:
        status = f"crashed (exit code {proc.exitcode})"
    return {"N": N, "status": status, "success": False, "wall_s": time.perf_counter() - t0}


def full_horizon_collocation(lsc: LongRangeScenario, N: int, log: Any = print) -> dict[str, Any]:
    """The scenario's [ocp] problem at N control intervals in a child process (address space
    limited, Ipopt capped at the scenario's collocation_cap_s, the child stopped
    COLLOCATION_BUILD_ALLOWANCE_S later or on a stop request): its summary, or how it ended."""
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    proc = ctx.Process(target=_collocation_child, args=(lsc.name, lsc.source, int(N), lsc.collocation_cap_s, q))
    t0 = time.perf_counter()
    proc.start()
    out: dict[str, Any] | None = None
    try:
        while out is None and time.perf_counter() - t0 < lsc.collocation_cap_s + COLLOCATION_BUILD_ALLOWANCE_S:
            check_stop("the full-horizon collocation")
            try:
                out = q.get(timeout=POLL_S)
            except queue.Empty:
                if not proc.is_alive():
                    break
        if out is None:
            try:
                out = q.get_nowait()
            except queue.Empty:
                out = None
    finally:
        if proc.is_alive():
            proc.terminate()
            proc.join(10)
    if out is None:
        out = _ended(proc, N, t0)
    log(f"[{lsc.name}] full-horizon collocation at N = {N}: {out.get('status')} after {out.get('wall_s', float('nan')):.0f} s")
    return out


def _planner_row(lsc: LongRangeScenario, out_root: FsPath, say: Any) -> tuple[dict[str, Any], int, np.ndarray | None, int]:
    """The planner's row, its cycles, its re-simulated tracked point (μm) and the intervals per cycle."""
    model = build_model(lsc.base.params)
    family, _ = load_family(lsc, out_root, model, log=say)
    solved = _solved_run(lsc, FsPath(out_root))
    if solved is not None:  # the planner's row from the run of `solve` with the same scenario and settings
        s, xy = solved
        return {**{k: s.get(k) for k in ROW_KEYS}, "source": str(FsPath(out_root) / lsc.name / "summary.json")}, int(s["cycles"]), xy, \
            family.n_intervals
    try:
        res: LongRangeResult = run_planner(lsc, family, model, replace(lsc.settings, open_loop_check=False, growth_check=False),
                                           log=say, strokes=available_strokes(lsc, out_root))
    except LongRangeInfeasible as err:
        K = int(math.floor(lsc.base.T_s / (family.period * family.params.scales.time_s)))
        return {"status": "infeasible", "reason": str(err)}, K, None, family.n_intervals
    s = res.summary()
    xy = None if res.solution is None else res.solution.Z[:, 0:2]
    return {k: s.get(k) for k in ROW_KEYS}, res.plan.K, xy, family.n_intervals


def compare_longrange(lsc: LongRangeScenario, out_root: FsPath, *, progress: bool = True, log: Any = print,
                      collocation: bool = True) -> dict[str, Any]:
    """Exact tracking (where it stops), one full-horizon collocation at the N the move needs
    (capped), and the planner: one table (comparison.json) and one figure (comparison.png).
    On a stop request the rows so far are saved with status "interrupted" and the table has
    ``"interrupted": True``."""
    say = log if progress else (lambda _s: None)
    L = lsc.base.path.length(lsc.base.T_s)
    rows: dict[str, dict[str, Any]] = {}
    table: dict[str, Any] = {"scenario": lsc.name, "status": "completed", "path_length_um": L, "collocation_cap_s": lsc.collocation_cap_s,
                             "rows": rows}
    with staged_run(FsPath(out_root) / lsc.name / "compare", table, summary_file=COMPARISON_FILE) as run:
        run.enter("explicit method")
        ex = lsc.base.explicit_solution(build_model(lsc.base.params))
        ex_dist = float(np.sum(np.linalg.norm(np.diff(ex.Z[:, 0:2], axis=0), axis=1)))
        rows["explicit"] = {"status": ex.status, "t_end_s": float(ex.t[-1]), "distance_um": ex_dist, "fraction_of_path": ex_dist / L,
                            "energy_mT2_s": ex.energy_mT2_s, "max_field_mT": ex.max_field_mT}
        run.enter("long-range planner")
        rows["longrange"], K, planner_xy, n = _planner_row(lsc, FsPath(out_root), say)
        table.update({"N_needed": K * n, "cycles": K, "intervals_per_cycle": n})
        if collocation:
            run.enter("full-horizon collocation")
            rows["collocation"] = full_horizon_collocation(lsc, K * n, log=say)
        run.enter("figures")
        save_figure(run.dir, "comparison.png", _comparison_figure(lsc, ex, planner_xy, rows, L))
    table["interrupted"] = run.interrupted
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
    """The paths of the methods (the planner's tracked point light, under the path: it wiggles
    by microns over hundreds of cycles) and the fraction of the path each followed."""
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11.0, 4.5), gridspec_kw={"width_ratios": [2.0, 1.0]})
    curve_p = lsc.base.path.sample(np.linspace(0.0, lsc.base.T_s, 2000))
    if planner_xy is not None:
        ax.plot(planner_xy[:, 0], planner_xy[:, 1], "-", color="black", lw=0.5, alpha=WIGGLE_ALPHA, zorder=1,
                label=f"two-scale planner ({rows['longrange'].get('status')})")
    ax.plot(curve_p[:, 0], curve_p[:, 1], "-", color="tab:blue", lw=1.5, label="path", zorder=2)
    ax.plot(ex.Z[:, 0], ex.Z[:, 1], "-", color="tab:red", lw=2.0, label=f"exact tracking ({ex.status})", zorder=3)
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


def cmd_compare(args: Any) -> int:
    """``python -m scenarios compare NAME`` for a long-range scenario."""
    lsc = get(args.name)
    table = compare_longrange(lsc, args.out, progress=not args.quiet, log=print)
    print(f"[{lsc.name}] comparison in {FsPath(args.out) / lsc.name / 'compare'}/")
    if table.get("interrupted"):
        print(f"[{lsc.name}] interrupted: the rows computed so far are saved with status 'interrupted'", file=sys.stderr)
        return EXIT_INTERRUPTED
    status = table["rows"].get("longrange", {}).get("status")
    return EXIT_OK if status == "followed" else EXIT_UNVERIFIED if status == "not_followed" else EXIT_SOLVER_FAILED


__all__ = ["COMPARISON_FILE", "cmd_compare", "compare_longrange", "full_horizon_collocation"]
