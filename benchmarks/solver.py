"""The solver section: solve speed, warm starts and scaling in N, against a textbook implementation.

``python -m benchmarks solver`` (part of ``make bench``) runs, in one process,

* the product (``ocp.solver.solve``) on the benchmark problem of
  :mod:`benchmarks.problem` from rest for N in 50 … 1600 on the benchmark's own grid
  (one Radau polynomial per control interval, ``Grid(elements=1)``);
* side by side at N = 50 and 100, interleaved and repeated (best of 3): the textbook
  reference (:mod:`benchmarks.textbook`) and the product on the benchmark grid, on its
  default grid (several graded elements per control interval) and with JIT, with the
  ratios product/textbook of time per iteration and of solve time, both objectives and
  the re-simulated error beside each (and, when the objectives differ, the textbook
  started at the product's optimum, to tell two local optima from a disagreement);
* warm starts (rest, explicit method, mesh cascade N/2 → N);
* the explicit method on every scenario of the registry;
* profiles: per-callback wall and CPU times of an N = 100 solve (with and without JIT),
  and CPU per iteration over the first iterations at N = 100 and 1600, split by Ipopt's
  timing table into function evaluations and linear algebra;
* the speed work (:mod:`benchmarks.speed`): a verified optimum from rest, the cascade at
  large N, mesh refinement, fatrop, the cost per iteration;

then prints the tables (:mod:`benchmarks.report`), checks the benchmark's targets (wall time,
and CPU time where it is recorded, since the machine may be shared) and writes
``results/benchmark.json``. ``--quick`` does the same at tiny N in seconds (for the
test suite; its timings mean nothing). The side-by-side runs are in
:mod:`benchmarks.side_by_side`, the profiles in :mod:`benchmarks.ipopt_profile`.
"""

from __future__ import annotations

import argparse
import math
import platform
import sys
import time
from dataclasses import asdict, replace
from typing import Any

import numpy as np

from benchmarks import core, speed
from benchmarks.config import QUICK, RunConfig
from benchmarks.core import MS_PER_S, Log
from benchmarks.ipopt_profile import run_harness, run_profile, run_scaling_profile
from benchmarks.problem import BENCHMARK, BenchmarkProblem
from benchmarks.report import check_targets, format_tables
from benchmarks.side_by_side import product_row, run_side_by_side
from models.swimmer import build_model
from ocp import explicit
from ocp.problem import Problem
from ocp.solver import IpoptOptions
from scenarios.registry import get as get_scenario
from scenarios.registry import registry

WARM_SCENARIO: str = "circle"
"""Registry scenario on which the explicit method completes (the warm-start test path)."""
EXPLICIT_REPEATS: int = 5
"""Calls of the explicit method per scenario (the median is kept)."""
TIMING_NOTES: str = (
    "product solve_s is Solution.stats['wall_time_s'] (the Ipopt call), build_s is "
    "stats['build_time_s'] (transcribe + nlpsol); textbook solve_s is Ipopt's t_wall_total and "
    "build_s the Opti building plus nlpsol construction. nlp_eval_share = sum of t_wall_nlp_* / solve_s."
)
"""How the result file's times are measured (recorded in its meta)."""


# ---- parts of the section ---------------------------------------------------------------
def run_scaling(cfg: RunConfig, bench: BenchmarkProblem, ipopt: IpoptOptions, log: Log) -> list[dict[str, Any]]:
    """The product from rest for every N (benchmark grid), on its default grid and with
    JIT (one run each)."""
    problem = bench.problem()
    rows: list[dict[str, Any]] = []
    plan = [(N, 1, False) for N in cfg.scaling_N] + [(N, None, False) for N in cfg.default_grid_N]
    plan += [(N, 1, True) for N in cfg.jit_N]
    for N, el, jit in plan:
        grid = bench.grid(N, el)
        row, _ = product_row(problem, grid, ipopt, jit=jit)
        rows.append(row)
        log(f"  product N={N:5d} {row['grid_label']:<48s} {row.get('status')} it={row.get('iterations')} solve={row.get('solve_s', math.nan):.3f}s")
    return rows




def _warm_problem(bench: BenchmarkProblem) -> Problem:
    """The benchmark's settings (penalty w, δ, margin, Z0 at rest) on the registry circle."""
    sc = get_scenario(WARM_SCENARIO)
    return Problem(
        params=sc.params,
        path=sc.path,
        T_s=sc.T_s,
        mode="penalty",
        weight=bench.weight,
        delta=bench.delta_D0,
        alpha_margin_rad=bench.alpha_margin_rad,
        theta0_rad=sc.theta0_rad,
    )


def run_warm_starts(cfg: RunConfig, bench: BenchmarkProblem, ipopt: IpoptOptions, log: Log) -> list[dict[str, Any]]:
    """Iterations and time from rest, from the explicit method and from the cascade."""
    cases = [("benchmark", bench.problem()), (f"{WARM_SCENARIO} (penalty, benchmark settings)", _warm_problem(bench))]
    grids = [bench.grid(cfg.warm_N, 1)] + ([bench.grid(cfg.warm_N, None)] if cfg.default_grid_warm else [])
    rows = []
    for case, problem in cases:
        for grid in grids:
            for init in ("rest", "explicit", "cascade"):
                row, _ = product_row(problem, grid, ipopt, init=init, case=case)
                total = sum(row.get(k, 0.0) for k in ("build_s", "init_s", "solve_s"))
                row["total_s"] = total
                if init == "cascade":
                    row["total_iterations"] = row.get("iterations", 0) + int(row.get("init_iterations", 0))
                rows.append(row)
                log(f"  warm {case:<40s} N={grid.N} el={grid.elements} {init:<8s} {row.get('status')} it={row.get('iterations')} solve={row.get('solve_s', math.nan):.3f}s total={total:.3f}s")
    return rows



def run_explicit(log: Log, repeats: int = EXPLICIT_REPEATS) -> list[dict[str, Any]]:
    """The explicit method on every registry scenario: model build, the rest of the call
    (closed-loop Function build, output sampling) and the integration itself (CVODES with
    its event location, ``stats["wall_time_s"]``); times are medians of ``repeats`` calls."""
    rows = []
    for name, sc in registry().items():
        t0 = time.perf_counter()
        model = build_model(sc.params)
        t_model = time.perf_counter() - t0
        walls, cpus, integs = [], [], []
        for _ in range(repeats):
            t1, c1 = time.perf_counter(), time.process_time()
            sol = explicit.track(model, sc.path, sc.T_s, theta0_rad=sc.theta0_rad, options=sc.explicit)
            walls.append(time.perf_counter() - t1)
            cpus.append(time.process_time() - c1)
            integs.append(float(sol.stats.get("wall_time_s", math.nan)))
        t_call, c_call, integ = float(np.median(walls)), float(np.median(cpus)), float(np.median(integs))
        rows.append(
            {
                "scenario": name,
                "status": sol.status,
                "t_stop_tau": float(sol.stats.get("t_stop_tau", math.nan)),
                "T_tau": sc.T_s / sc.params.scales.time_s,
                "model_build_s": t_model,
                "call_s": t_call,
                "call_cpu_s": c_call,
                "integration_s": integ,
                "functions_and_output_s": t_call - integ,
                "n_rhs": int(sol.stats.get("n_rhs", -1)),
                "n_jac": int(sol.stats.get("n_jac", -1)),
                "n_steps": int(sol.stats.get("n_steps", -1)),
                "integrator_calls": int(sol.stats.get("integrator_calls", -1)),
                "integrator": sol.stats.get("integrator"),
                "us_per_rhs": integ / max(1, int(sol.stats.get("n_rhs", 0))) * 1e6,
                "energy_mT2_s": sol.energy_mT2_s,
                "max_tracking_error_ell": sol.max_tracking_error_um / sc.params.length_um,
                "repeats": repeats,
            }
        )
        log(f"  explicit {name:<16s} {sol.status:<10s} integration={integ * MS_PER_S:.1f} ms (call {t_call * MS_PER_S:.1f} ms, CPU {c_call * MS_PER_S:.1f} ms; median of {repeats})")
    return rows


def _meta(cfg: RunConfig, bench: BenchmarkProblem, ipopt: IpoptOptions) -> dict[str, Any]:
    """The run's record: when, on what, which code, with which settings."""
    meta = core.machine_meta(cfg.quick)
    meta.update({
        "config": asdict(cfg),
        "machine": platform.machine(),
        "git_head": core.git_head(),
        "source_sha256": core.source_digests(),
        "benchmark_problem": asdict(bench),
        "ipopt_options": asdict(ipopt),
        "textbook_max_iter": cfg.textbook_max_iter,
        "timing_notes": TIMING_NOTES,
    })
    return meta


def run_with(cfg: RunConfig, log: Log = core.log) -> dict[str, Any]:
    """Every part of the solver section under ``cfg``; the JSON-ready results."""
    bench = BENCHMARK
    ipopt = IpoptOptions(max_wall_time_s=cfg.solve_wall_cap_s)
    model = build_model(bench.params)
    data: dict[str, Any] = {"meta": _meta(cfg, bench, ipopt)}
    t0 = time.perf_counter()
    log("scaling in N (product, from rest)")
    data["scaling"] = run_scaling(cfg, bench, ipopt, log)
    log("product NLP with CasADi's timing record (wall and CPU)")
    harness, jit = run_harness(cfg, bench, ipopt, log)
    log(f"side by side: product and textbook, interleaved, best of {cfg.repeats}")
    data["textbook"], data["side_by_side"], data["comparison"] = run_side_by_side(cfg, bench, ipopt, model, harness, log)
    log("warm starts")
    data["warm_starts"] = run_warm_starts(cfg, bench, ipopt, log)
    log("explicit method per scenario")
    data["explicit"] = run_explicit(log)
    data["profile"] = run_profile(cfg, harness, jit, data["textbook"])
    log(f"per-iteration profile of the first {cfg.scaling_profile_iters} iterations")
    data["scaling_profile"] = run_scaling_profile(cfg, bench, ipopt, log)
    log("section speed")
    data["speed"] = speed.run(cfg.speed, log)
    data["targets"] = check_targets(cfg, data)
    data["meta"]["loadavg_end"] = core.loadavg()
    data["meta"]["total_run_s"] = time.perf_counter() - t0
    return data


def run(quick: bool = False, log: Log = core.log, textbook_max_iter: int | None = None, default_grid_warm: bool = False) -> dict[str, Any]:
    """The section (``quick``: :data:`benchmarks.config.QUICK`); ``textbook_max_iter`` caps the
    textbook's Ipopt iterations, ``default_grid_warm`` adds warm starts on the default grid."""
    cfg = QUICK if quick else RunConfig()
    if textbook_max_iter is not None:
        if isinstance(textbook_max_iter, bool) or not isinstance(textbook_max_iter, int) or textbook_max_iter < 1:
            raise ValueError(f"textbook_max_iter must be a positive integer, got {textbook_max_iter!r}")
        cfg = replace(cfg, textbook_max_iter=textbook_max_iter)
    if default_grid_warm:
        cfg = replace(cfg, default_grid_warm=True)
    return run_with(cfg, log)


def format_report(data: dict[str, Any]) -> str:
    """The section's tables (:func:`benchmarks.report.format_tables`), the speed part's with them."""
    return format_tables(data, speed.format_lines(data["speed"]) if "speed" in data else None)


def add_options(ap: argparse.ArgumentParser) -> None:
    """The section's own options (``python -m benchmarks solver --help``)."""
    ap.add_argument("--textbook-max-iter", dest="textbook_max_iter", type=int, help="Ipopt iteration cap of the textbook reference (default 300)")
    ap.add_argument("--default-grid-warm", dest="default_grid_warm", action="store_true", help="also run the warm starts on the product's default grid")


__all__ = ["QUICK", "RunConfig", "add_options", "format_report", "run", "run_explicit", "run_scaling", "run_warm_starts", "run_with"]


if __name__ == "__main__":  # python -m benchmarks.solver: the same as python -m benchmarks solver
    from benchmarks.__main__ import main

    sys.exit(main(["solver", *sys.argv[1:]]))
