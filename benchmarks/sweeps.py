"""Sweep throughput and per-cell overhead: the section ``sweeps`` of ``python -m benchmarks``
(``python -m benchmarks sweeps [--cells N]``; ``python -m benchmarks.sweeps`` is the same).

The same 20 cells (the circle scenario at N = 30, about 2 s each on a quiet core; α0 moved by
1e-3 rad from cell to cell so that every cell is distinct and they cost the same) run three
times through :func:`scenarios.sweep.run_sweep`, each into a fresh folder:

* serially in this process (no Dask);
* on a LocalCluster of 1 worker: the cells then run one after the other on the worker, so
  everything of the run's wall time that is not inside a cell is the sweep's overhead
  (scheduling, shipping the cell and its row, the driver writing the tables):
  overhead per cell = (run wall time − Σ cell wall times) / cells; and, what a loaded
  machine does not distort, CPU overhead per cell = (CPU of the driver process, which holds
  the scheduler, + CPU of the workers − Σ CPU of the cells' own threads) / cells;
* on a LocalCluster of 2 workers (one per core): throughput = cells / run wall time, against
  the serial run's; and, what a loaded machine does not distort, the same ratio estimated
  from the CPU each run spends per cell (:func:`cpu_bound_speedup`).

"run wall time" starts when the first cell is submitted (the cluster is up and its workers
have imported the cell code) and ends when the last row is on disk; the times including the
cluster's start-up are reported beside. The targets: overhead per cell at most 5 % of a 2 s
cell; 2 workers at least 1.7 times the serial throughput. The load average before and after
each run is recorded: on a shared machine the wall-time figures are only as good as it was
quiet. ``--quick`` runs 2 tiny cells serially (for the test suite; timings meaningless).
Results go to ``results/benchmark_sweeps.json`` (:mod:`benchmarks.registry`).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path as FsPath
from typing import Any

import pandas as pd

from benchmarks import core
from benchmarks.core import Log
from scenarios.sweep import SweepSpec, run_sweep, spec_from_dict

N_CELLS: int = 20
"""Cells of the throughput sweep (the 20-cell sweep of the throughput target)."""
CELL_SCENARIO: str = "circle"
"""The scenario of the benchmark cells."""
CELL_N: int = 30
"""Control intervals of a benchmark cell: about 2 s of Ipopt and re-simulation on a quiet core."""
ALPHA0_START_RAD: float = math.pi / 4
ALPHA0_STEP_RAD: float = 1e-3
"""α0 of cell k is ALPHA0_START_RAD + k·ALPHA0_STEP_RAD (distinct keys, the same cost)."""
NOMINAL_CELL_S: float = 2.0
"""The cell duration the overhead target refers to (s)."""
TARGET_OVERHEAD_FRACTION: float = 0.05
"""Target: overhead per cell at most this fraction of a NOMINAL_CELL_S cell."""
TARGET_SPEEDUP: float = 1.7
"""Target: 2 workers give at least this many times the serial throughput."""
QUICK_CELLS: int = 2
"""Cells of the quick run."""
QUICK_N: int = 8
"""Control intervals of a quick cell."""
MIN_CELLS: int = 2
"""Fewest cells of a run (the overhead per cell needs more than one)."""


def bench_spec(n_cells: int = N_CELLS, N: int = CELL_N, scenario: str = CELL_SCENARIO) -> SweepSpec:
    """The benchmark sweep: ``n_cells`` optimal controls of ``scenario`` at ``N``."""
    alphas = [ALPHA0_START_RAD + k * ALPHA0_STEP_RAD for k in range(n_cells)]
    raw = {"base": scenario, "compute": ["ocp"], "set": {"ocp.N": N}, "axes": {"swimmer.alpha0_rad": alphas}}
    return spec_from_dict("bench", raw, "benchmarks/sweeps.py", text="")


def measure(label: str, spec: SweepSpec, workers: int, run: Callable[[FsPath], Any]) -> dict[str, Any]:
    """One run of the benchmark sweep into a fresh folder, and its figures."""
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="sweep-bench-") as tmp:
        t0 = time.perf_counter()
        out = run(FsPath(tmp))
        total = time.perf_counter() - t0
        if out.interrupted:  # the sweep swallowed the Ctrl-C to save its rows: stop the benchmark
            raise KeyboardInterrupt
        df = pd.read_parquet(out.folder / "table.parquet")
    n = len(df)
    wall = df["wall_time_s"].astype(float)
    run_s = float(out.meta["run_s"])
    overhead = (workers * run_s - float(wall.sum())) / n if n else math.nan
    ex = out.meta.get("executor", {})
    cpu_total = float(ex.get("driver_cpu_s", math.nan)) + float(ex.get("worker_cpu_s", 0.0))
    cpu_overhead = (cpu_total - float(df["cpu_time_s"].astype(float).sum())) / n if n else math.nan
    return {
        "label": label,
        "workers": workers,
        "cells": n,
        "cells_ok": int((df["cell_status"] == "ok").sum()),
        "ocp_solved": int(df["ocp.success"].fillna(False).astype(bool).sum()),
        "run_s": run_s,
        "total_s_with_startup": total,
        "setup_s": float(out.meta["validation_and_setup_s"]),
        "cell_wall_s_mean": float(wall.mean()),
        "cell_wall_s_min": float(wall.min()),
        "cell_wall_s_max": float(wall.max()),
        "cell_cpu_s_mean": float(df["cpu_time_s"].astype(float).mean()),
        "overhead_per_cell_s": overhead,
        "cpu_overhead_per_cell_s": cpu_overhead,
        "throughput_cells_per_s": n / run_s if run_s > 0 else math.nan,
        "throughput_with_startup_cells_per_s": n / total if total > 0 else math.nan,
        "worker_pids": sorted({int(p) for p in df["worker_pid"]}),
        "loadavg_before": [round(v, 2) for v in load0],
        "loadavg_after": [round(v, 2) for v in os.getloadavg()],
    }


def cpu_bound_speedup(serial: dict[str, Any], parallel: dict[str, Any], cores: int = 2) -> float:
    """Throughput of ``parallel`` over ``serial`` if ``cores`` cores were free for the run and
    CPU were all a cell needs: each run's CPU per cell (the cells' own threads + the CPU
    overhead per cell) is what a core spends on a cell, so the ratio is
    cores·(serial CPU per cell) / (parallel CPU per cell). Unlike the wall-time speedup it
    does not depend on what else the machine runs (the scheduler's share of a core is in the
    overhead, so a third process is accounted for only through its CPU)."""
    per_cell = {k: r["cell_cpu_s_mean"] + r["cpu_overhead_per_cell_s"] for k, r in (("s", serial), ("p", parallel))}
    return cores * per_cell["s"] / per_cell["p"] if per_cell["p"] > 0 else math.nan


def run(quick: bool = False, log: Log = core.log, cells: int = N_CELLS) -> dict[str, Any]:
    """The three runs (serial, 1 worker, 2 workers) of ``cells`` cells and the targets;
    JSON-ready (the speedup target is stated for 20 cells)."""
    if isinstance(cells, bool) or not isinstance(cells, int) or cells < MIN_CELLS:
        raise ValueError(f"cells must be an integer of at least {MIN_CELLS}, got {cells!r}")
    quiet: dict[str, Any] = {"progress": False, "log": lambda s: None, "figures": False}
    if quick:
        spec = bench_spec(QUICK_CELLS, QUICK_N, "line")
        r = measure("serial", spec, 1, lambda d: run_sweep(spec, d, serial=True, **quiet))
        return {"quick": True, "runs": [r], "targets": []}
    spec = bench_spec(cells)
    runs = []
    for label, workers in (("serial", 1), ("local cluster, 1 worker", 1), ("local cluster, 2 workers", 2)):
        log(f"sweep benchmark: {label}, {len(spec.cells)} cells ...")
        if label == "serial":
            r = measure(label, spec, 1, lambda d: run_sweep(spec, d, serial=True, **quiet))
        else:
            r = measure(label, spec, workers, lambda d, w=workers: run_sweep(spec, d, workers=w, **quiet))
        log(
            f"  run {r['run_s']:.1f} s, cells {r['cell_wall_s_mean']:.2f} s on average, overhead "
            f"{r['overhead_per_cell_s'] * 1e3:.0f} ms/cell wall, {r['cpu_overhead_per_cell_s'] * 1e3:.0f} ms/cell CPU"
        )
        runs.append(r)
    serial, one, two = runs
    speedup = two["throughput_cells_per_s"] / serial["throughput_cells_per_s"]
    speedup_cpu = cpu_bound_speedup(serial, two)
    speedup_startup = two["throughput_with_startup_cells_per_s"] / serial["throughput_with_startup_cells_per_s"]
    frac = one["overhead_per_cell_s"] / NOMINAL_CELL_S
    frac_cpu = one["cpu_overhead_per_cell_s"] / NOMINAL_CELL_S
    targets = [
        {
            "target": f"overhead per cell on the local cluster <= {TARGET_OVERHEAD_FRACTION:.0%} of a {NOMINAL_CELL_S:g} s cell (wall)",
            "measured": frac,
            "unit": "fraction",
            "met": bool(frac <= TARGET_OVERHEAD_FRACTION),
        },
        {
            "target": f"overhead per cell on the local cluster <= {TARGET_OVERHEAD_FRACTION:.0%} of a {NOMINAL_CELL_S:g} s cell (CPU)",
            "measured": frac_cpu,
            "unit": "fraction",
            "met": bool(frac_cpu <= TARGET_OVERHEAD_FRACTION),
        },
        {
            "target": f"2 workers >= {TARGET_SPEEDUP:g}x the serial throughput ({len(spec.cells)} cells)",
            "measured": speedup,
            "unit": "x",
            "met": bool(speedup >= TARGET_SPEEDUP),
        },
        {
            "target": f"2 workers >= {TARGET_SPEEDUP:g}x the serial throughput ({len(spec.cells)} cells; "
            "CPU-bound estimate for 2 free cores)",
            "measured": speedup_cpu,
            "unit": "x",
            "met": bool(speedup_cpu >= TARGET_SPEEDUP),
        },
    ]
    return {
        "quick": False,
        "cell": {"scenario": CELL_SCENARIO, "N": CELL_N, "cells": len(spec.cells)},
        "loadavg_note": "wall-time figures are only as good as the machine was quiet: see each run's loadavg",
        "runs": runs,
        "speedup_2_workers": speedup,
        "speedup_2_workers_with_startup": speedup_startup,
        "speedup_2_workers_cpu_bound": speedup_cpu,
        "cpu_count": os.cpu_count(),
        "targets": targets,
    }


def format_report(data: dict[str, Any]) -> str:
    """The figures as a text table."""
    L = ["Sweeps (scenarios/sweep.py): the same cells serially and on a LocalCluster"]
    L.append(
        f"{'run':<26s} {'cells':>5s} {'run s':>7s} {'+startup s':>10s} {'cell s (mean)':>13s} {'overhead ms/cell':>16s} "
        f"{'CPU overhead ms/cell':>20s} {'cells/s':>8s} {'load before/after':>18s}"
    )
    for r in data["runs"]:
        L.append(
            f"{r['label']:<26s} {r['cells']:>5d} {r['run_s']:>7.2f} {r['total_s_with_startup']:>10.2f} {r['cell_wall_s_mean']:>13.3f} "
            f"{r['overhead_per_cell_s'] * 1e3:>16.1f} {r['cpu_overhead_per_cell_s'] * 1e3:>20.1f} {r['throughput_cells_per_s']:>8.3f} "
            f"{r['loadavg_before'][0]:>8.2f}/{r['loadavg_after'][0]:<8.2f}"
        )
    if not data.get("quick"):
        L.append(
            f"  2 workers / serial throughput: {data['speedup_2_workers']:.2f}x "
            f"({data['speedup_2_workers_with_startup']:.2f}x counting the cluster's start-up; "
            f"{data['speedup_2_workers_cpu_bound']:.2f}x from CPU per cell, for 2 free cores)"
        )
    for t in data["targets"]:
        L.append(f"  [{'met' if t['met'] else 'MISSED'}] {t['target']}: {t['measured']:.3g} {t['unit']}")
    return "\n".join(L) + "\n"


def add_options(ap: argparse.ArgumentParser) -> None:
    """The section's own options (``python -m benchmarks sweeps --help``)."""
    ap.add_argument("--cells", type=int, help=f"cells per run (default {N_CELLS})")


__all__ = ["add_options", "bench_spec", "cpu_bound_speedup", "format_report", "measure", "run"]


if __name__ == "__main__":  # python -m benchmarks.sweeps: the same as python -m benchmarks sweeps
    from benchmarks.__main__ import main

    sys.exit(main(["sweeps", *sys.argv[1:]]))
