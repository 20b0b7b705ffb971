"""Benchmarks of executing plans: TVLQR gains, one executed run, the 100-draw study.

The section ``execution`` of ``python -m benchmarks`` (``python -m benchmarks execution
[--study] [--draws N] [--workers N]``; ``python -m benchmarks.execution`` is the same) measures

* the TVLQR gains (linearisation, discretisation, Riccati) along the benchmark problem's
  optimum at N = 100 (:mod:`benchmarks.problem`, solved here from rest), one measurement
  per control interval and four: target ≤ 50 ms;
* one executed run of the circle scenario's plan with the study's settings (10 % mismatch,
  noise, Brownian motion, 4 measurements per control interval), per method: target ≤ 2 s
  for open loop and TVLQR (MPC re-plans with Ipopt and is reported, not targeted);
* with ``--study``: the 100-draw study per scenario and method on a pool of 2 workers
  (``scenarios.execute.run_scenario`` into a temporary folder): target ≤ 5 min each.
  Without it the figures the last study run recorded in ``results/execution/*/summary.json``
  are printed, marked as such.

Times are best-of-``repeats`` CPU (``time.process_time``) and wall; on a shared machine the
CPU figures are the ones to compare. ``--quick`` runs tiny sizes (seconds; timings
meaningless). Results go to ``results/benchmark_execution.json`` (full runs only, or --out;
:mod:`benchmarks.registry`).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path as FsPath
from typing import Any

from benchmarks import core
from benchmarks.core import Log, best_of
from benchmarks.problem import BENCHMARK
from ocp.control import (
    ExecutionSettings,
    MpcController,
    OpenLoopController,
    StudySettings,
    TvlqrController,
    default_hmax_mT,
    execute,
    lab_jacobians,
    make_mpc_plan,
    make_plan,
    tvlqr,
)
from ocp.control.study import DEFAULT_PER_INTERVAL, draw_work
from ocp.control.workers import WorkerPool
from ocp.solver import solve
from scenarios.execute import STUDY_SCENARIOS, run_scenario, study_case

TARGET_GAINS_S: float = 0.050
"""Target: TVLQR gains at N = 100 in at most this time (s)."""
TARGET_RUN_S: float = 2.0
"""Target: one executed run in at most this time (s)."""
TARGET_STUDY_S: float = 300.0
"""Target: 100 draws of one scenario and method on 2 workers in at most this wall time (s)."""
REPEATS: int = 5
"""Repetitions of the short measurements (best of)."""
N_GAINS: int = 100
"""Control intervals of the gains benchmark."""
QUICK_N_GAINS: int = 10
"""Control intervals of the gains benchmark in a quick run."""
RUN_REPEATS: int = 3
"""Repetitions of one executed run (best of; one in a quick run)."""
STUDY_DRAWS: int = 100
"""Draws per scenario and method of the study (its target is stated for 100)."""
STUDY_WORKERS: int = 2
"""Workers of the study (one per core of the 2-core machine)."""
QUICK_STUDY_DRAWS: int = 2
"""Draws of a quick study (one scenario)."""
RUN_SCENARIO: str = "circle"
"""The scenario of the one executed run."""
RESULTS: str = "results"
"""Where the last study recorded its timings (``results/execution/*/summary.json``)."""


def bench_gains(N: int, repeats: int, log: Log) -> list[dict[str, Any]]:
    """TVLQR gains along the benchmark problem's optimum (N intervals)."""
    problem = BENCHMARK.problem()
    plan = solve(problem, BENCHMARK.grid(N, elements=None))
    model = problem.model
    jac = lab_jacobians(model)
    rows = []
    for per in (1, 4):
        for label, kw in (("jacobian Function built", {}), ("jacobian Function reused", {"jacobians": jac})):
            law, wall, cpu = best_of(lambda: tvlqr(plan, model=model, per_interval=per, eps_um=0.5, **kw), repeats)
            rows.append({"N": N, "per_interval": per, "intervals": law.grid.n, "case": label, "cpu_s": cpu, "wall_s": wall})
            log(f"  gains N={N} x{per} ({law.grid.n} intervals, {label}): cpu {1e3 * cpu:.1f} ms, wall {1e3 * wall:.1f} ms")
    return rows


def bench_run(name: str, repeats: int, log: Log, per_interval: int = DEFAULT_PER_INTERVAL) -> list[dict[str, Any]]:
    """One executed run of the scenario's plan per method (study settings, seed 0)."""
    sc = study_case(name)
    pb = sc.problem
    plan = make_plan(sc)
    eps = sc.eps_um
    hmax = default_hmax_mT(plan, pb.hmax_mT)
    law = tvlqr(plan, model=pb.model, per_interval=per_interval, eps_um=eps, hmax_mT=hmax)
    st = ExecutionSettings()
    rows = []
    makers: dict[str, Callable[[], Any]] = {
        "open_loop": lambda: OpenLoopController(law, "lab"),
        "tvlqr": lambda: TvlqrController(law),
    }
    for method, make in makers.items():
        ex, wall, cpu = best_of(lambda: execute(law.grid, plan.params, make(), st, 0), repeats)
        rows.append({"scenario": name, "method": method, "cpu_s": cpu, "wall_s": wall, "steps": int(len(ex.t_s) - 1), "intervals": law.grid.n})
        log(f"  one run {name} {method}: cpu {cpu:.2f} s, wall {wall:.2f} s ({law.grid.n} measurements, {len(ex.t_s) - 1} steps)")
    settings = StudySettings(per_interval=per_interval)
    mpc_plan, fraction, _ = make_mpc_plan(sc, plan, settings.mpc)
    settings = replace(settings, mpc=replace(settings.mpc, tube_fraction=fraction))
    mpc_law = tvlqr(mpc_plan, model=pb.model, per_interval=per_interval, eps_um=eps, hmax_mT=hmax)
    c0, w0 = time.process_time(), time.perf_counter()
    ctrl = MpcController(pb, sc.grid, mpc_plan, settings.mpc, hmax_mT=hmax, per_interval=per_interval, model=pb.model, nominal=mpc_law)
    execute(law.grid, plan.params, ctrl, st, 0)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    rec = [{"t_tau": r.t_s / plan.params.scales.time_s, "status": r.status, "iterations": r.iterations, "cpu_s": r.cpu_s, "wall_s": r.wall_s, "solve_wall_s": r.solve_wall_s} for r in ctrl.records]
    rows.append({"scenario": name, "method": "mpc", "cpu_s": cpu, "wall_s": wall, "replans": rec})
    log(f"  one run {name} mpc: cpu {cpu:.2f} s, wall {wall:.2f} s; re-plans (CPU s): {[round(r['cpu_s'], 2) for r in rec]}")
    return rows


def bench_study(names: Sequence[str], draws: int, workers: int, log: Log) -> list[dict[str, Any]]:
    """The study per scenario and method, into a temporary folder."""
    settings = StudySettings(draws=draws, workers=workers)
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_execution_") as tmp, WorkerPool(workers, draw_work) as pool:
        for name in names:
            res = run_scenario(name, FsPath(tmp), settings, pool=pool, log=None)
            for m, ms in res.summary["methods"].items():
                rows.append({"scenario": res.name, "method": m, "draws": ms["draws"], "wall_s": ms["wall_s_total"], "cpu_s": ms["cpu_s_total"], "source": "measured"})
                log(f"  study {res.name} {m}: {ms['draws']} draws, wall {ms['wall_s_total']:.0f} s, CPU {ms['cpu_s_total']:.0f} s")
    return rows


def recorded_study(root: FsPath, log: Log) -> list[dict[str, Any]]:
    """The study timings recorded by the last ``python -m scenarios execute`` under root."""
    rows = []
    base = root / "execution"
    if not base.is_dir():
        return rows
    for d in sorted(p for p in base.iterdir() if (p / "summary.json").is_file()):
        s = json.loads((d / "summary.json").read_text(encoding="utf-8"))
        for m, ms in s["methods"].items():
            rows.append({"scenario": d.name, "method": m, "draws": ms["draws"], "wall_s": ms["wall_s_total"], "cpu_s": ms["cpu_s_total"],
                         "source": "recorded", "loadavg": s.get("loadavg")})
            log(f"  study {d.name} {m}: {ms['draws']} draws, wall {ms['wall_s_total']:.0f} s, CPU {ms['cpu_s_total']:.0f} s (recorded)")
    return rows


def check_targets(data: dict[str, Any]) -> dict[str, Any]:
    """The three targets, on CPU time where the machine may be shared."""
    g = [r for r in data["gains"] if r["per_interval"] == 1 and r["N"] == N_GAINS]
    runs = [r for r in data["run"] if r["method"] in ("open_loop", "tvlqr")]
    study = [r for r in data["study"] if r["draws"] >= 100]
    return {
        "gains_N100_le_50ms_cpu": (min(r["cpu_s"] for r in g) <= TARGET_GAINS_S) if g else None,
        "one_run_le_2s_cpu": all(r["cpu_s"] <= TARGET_RUN_S for r in runs) if runs else None,
        "study_le_5min_wall": {f"{r['scenario']}/{r['method']}": r["wall_s"] <= TARGET_STUDY_S for r in study} or None,
    }


def _positive(name: str, value: Any) -> int:
    """``value`` as a positive int, or a ValueError naming it."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return value


def run(quick: bool = False, log: Log = core.log, study: bool = False, draws: int = STUDY_DRAWS, workers: int = STUDY_WORKERS) -> dict[str, Any]:
    """The gains, one executed run and the study (``study``: measured now, ``draws`` per
    scenario and method on ``workers``; else the figures the last study recorded); the targets."""
    draws, workers = _positive("draws", draws), _positive("workers", workers)
    repeats = 1 if quick else REPEATS
    data: dict[str, Any] = {"meta": core.machine_meta(quick)}
    log("TVLQR gains along the benchmark optimum")
    data["gains"] = bench_gains(QUICK_N_GAINS if quick else N_GAINS, repeats, log)
    log(f"one executed run ({RUN_SCENARIO}, study settings)")
    data["run"] = bench_run(RUN_SCENARIO, 1 if quick else RUN_REPEATS, log)
    if study:
        log("the study per scenario and method")
        data["study"] = bench_study(STUDY_SCENARIOS[:1] if quick else STUDY_SCENARIOS, QUICK_STUDY_DRAWS if quick else draws, workers, log)
    else:
        data["study"] = recorded_study(FsPath(RESULTS), log)
    data["targets"] = check_targets(data)
    data["meta"]["loadavg_end"] = core.loadavg()
    log(f"targets: {data['targets']}")
    return data


def add_options(ap: argparse.ArgumentParser) -> None:
    """The section's own options (``python -m benchmarks execution --help``)."""
    ap.add_argument("--study", action="store_true", help="run the 100-draw study per scenario and method (long)")
    ap.add_argument("--draws", type=int, help=f"draws of --study (default {STUDY_DRAWS})")
    ap.add_argument("--workers", type=int, help=f"workers of --study (default {STUDY_WORKERS})")


__all__ = ["add_options", "bench_gains", "bench_run", "bench_study", "check_targets", "recorded_study", "run"]


if __name__ == "__main__":  # python -m benchmarks.execution: the same as python -m benchmarks execution
    from benchmarks.__main__ import main

    sys.exit(main(["execution", *sys.argv[1:]]))
