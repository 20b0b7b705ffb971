"""Benchmark of the two-scale planner: planning time, correction and re-simulation time, memory.

The section ``longrange`` of ``python -m benchmarks`` (``python -m benchmarks longrange
[--scenarios NAME …] [--results DIR]``, default long_line; ``python -m benchmarks.longrange`` is
the same) runs, for each long-range scenario, the planner in a fresh child process (so that its peak memory is its own) on the
scenario's stroke family (taken from a saved family.json of the same library when there is
one: fitting it is a one-off per library, timed separately), and prints

* planning: the cycle-scale solve and the field synthesis (target ≤ 10 s wall);
* correction and the end-to-end re-simulation (target ≤ 180 s wall);
* the child's peak resident memory (target < 2 GB);

with CPU times beside the wall times (the machine may be shared: the load average is
recorded at the start and the end) and the figures of the move (cycles, max distance to the
path). Writes ``results/benchmark_longrange.json`` (``--out``). It has no quick mode (a run is
the planner's own run).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import resource
import sys
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path as FsPath
from typing import Any

from benchmarks import core
from benchmarks.core import Log

DEFAULT_SCENARIOS: tuple[str, ...] = ("long_line",)
"""The scenarios of a default run."""
DEFAULT_RESULTS: str = "results"
"""Where the gait libraries and saved families are looked up."""
TARGET_PLANNING_S: float = 10.0
"""Target: the cycle-scale solve and field synthesis of a 10 ℓ move (wall)."""
TARGET_CORRECTION_S: float = 180.0
"""Target: the correction loop and the end-to-end re-simulation (wall)."""
TARGET_MEMORY_MB: float = 2048.0
"""Target: peak resident memory of a planner run (MB)."""
KB_PER_MB: float = 1024.0
"""kB per MB (``ru_maxrss`` is in kB on Linux)."""


def _child(name: str, out_root: str, queue: Any) -> None:
    """One planner run in a fresh process; puts its figures and peak memory on ``queue``."""
    from models.swimmer import build_model
    from scenarios.longrange import get, load_family, run_planner

    lsc = get(name)
    model = build_model(lsc.base.params)
    t0, c0 = time.perf_counter(), time.process_time()
    family, info = load_family(lsc, FsPath(out_root), model, log=lambda _s: None)
    fam_wall, fam_cpu = time.perf_counter() - t0, time.process_time() - c0
    # the diagnostic re-simulations are not part of the method: timed without them
    st = replace(lsc.settings, open_loop_check=False, growth_check=False)
    res = run_planner(lsc, family, model, st, log=lambda _s: None)
    f = res.figures
    queue.put({
        "scenario": name,
        "status": res.status,
        "cycles": res.plan.K,
        "intervals": res.plan.K * family.n_intervals,
        "max_distance_um": None if res.check is None else res.check.max_distance_um,
        "end_distance_um": None if res.check is None else res.check.end_distance_um,
        "family_source": info.get("family_source"),
        "family_wall_s": fam_wall,
        "family_cpu_s": fam_cpu,
        "planning_wall_s": f.get("planning_wall_s"),
        "planning_cpu_s": f.get("planning_cpu_s"),
        "plan_iterations": f.get("plan_iterations"),
        "correction_wall_s": f.get("correction_wall_s"),
        "correction_cpu_s": f.get("correction_cpu_s"),
        "correction_replan_cpu_s": f.get("correction_replan_cpu_s"),
        "correction_simulate_cpu_s": f.get("correction_simulate_cpu_s"),
        "verification_wall_s": f.get("verification_wall_s"),
        "verification_cpu_s": f.get("verification_cpu_s"),
        "peak_rss_MB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / KB_PER_MB,
    })


def run_one(name: str, out_root: str) -> dict[str, Any]:
    """The figures of one scenario's run, measured in a child process."""
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    p = ctx.Process(target=_child, args=(name, out_root, q))
    p.start()
    row = q.get()
    p.join()
    return row


def check_targets(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Each target per scenario: (value, target, met)."""
    out = {}
    for r in rows:
        out[r["scenario"]] = {
            "planning_wall_s": (r["planning_wall_s"], TARGET_PLANNING_S, r["planning_wall_s"] <= TARGET_PLANNING_S),
            "correction_and_resim_wall_s": (r["correction_wall_s"], TARGET_CORRECTION_S, r["correction_wall_s"] <= TARGET_CORRECTION_S),
            "peak_rss_MB": (r["peak_rss_MB"], TARGET_MEMORY_MB, r["peak_rss_MB"] < TARGET_MEMORY_MB),
        }
    return out


def format_report(data: dict[str, Any]) -> str:
    """The table of the run."""
    lines = [
        f"two-scale planner (load average {data['loadavg_start']} at the start, {data['loadavg_end']} at the end; wall and CPU s)",
        f"{'scenario':14s} {'status':13s} {'cycles':>6s} {'max dist um':>11s} {'plan wall':>9s} {'plan cpu':>8s} "
        f"{'corr+resim wall':>15s} {'cpu':>6s} {'peak MB':>8s}",
    ]
    for r in data["rows"]:
        lines.append(
            f"{r['scenario']:14s} {r['status']:13s} {r['cycles']:6d} {r['max_distance_um'] or float('nan'):11.3g} "
            f"{r['planning_wall_s']:9.2f} {r['planning_cpu_s']:8.2f} {r['correction_wall_s']:15.1f} {r['correction_cpu_s']:6.1f} "
            f"{r['peak_rss_MB']:8.0f}"
        )
    for name, t in data["targets"].items():
        for k, (v, target, ok) in t.items():
            lines.append(f"  {name}: {k} = {v:.4g} (target {target:g}): {'met' if ok else 'NOT MET'}")
    return "\n".join(lines) + "\n"


def run(quick: bool = False, log: Log = core.log, scenarios: Sequence[str] = DEFAULT_SCENARIOS, results: str = DEFAULT_RESULTS) -> dict[str, Any]:
    """Every scenario in turn (the libraries and families under ``results``); the targets checked."""
    if quick:
        raise ValueError("the long-range benchmark has no quick mode (quick=True)")
    data: dict[str, Any] = {"loadavg_start": core.loadavg(), "rows": []}
    for name in scenarios:
        log(f"long-range benchmark: {name} ...")
        data["rows"].append(run_one(name, results))
    data["loadavg_end"] = core.loadavg()
    data["targets"] = check_targets(data["rows"])
    return data


def add_options(ap: argparse.ArgumentParser) -> None:
    """The section's own options (``python -m benchmarks longrange --help``)."""
    ap.add_argument("--scenarios", nargs="+", metavar="NAME", help=f"long-range scenarios (default: {', '.join(DEFAULT_SCENARIOS)})")
    ap.add_argument("--results", metavar="DIR", help=f"where the gait libraries and saved families are (default: {DEFAULT_RESULTS})")


__all__ = ["add_options", "check_targets", "format_report", "run", "run_one"]


if __name__ == "__main__":  # python -m benchmarks.longrange: the same as python -m benchmarks longrange
    from benchmarks.__main__ import main

    sys.exit(main(["longrange", *sys.argv[1:]]))
