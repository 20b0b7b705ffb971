"""Benchmarks: solve speed, warm starts and scaling in N, against a textbook implementation.

``python -m benchmarks`` (``make bench``) runs, in one process,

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

then prints the tables, checks the benchmark's targets (wall time, and CPU
time where it is recorded, since the machine may be shared) and writes
``results/benchmark.json``. ``--quick`` does the same at tiny N in seconds (for the
test suite; its timings mean nothing).
"""

from __future__ import annotations

import argparse
import hashlib
import math
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path as FsPath
from typing import Any

import casadi as ca
import numpy as np

from benchmarks import speed, textbook
from benchmarks.problem import BENCHMARK, BenchmarkProblem
from models.swimmer import SwimmerModel, build_model
from ocp import explicit
from ocp.collocation import Grid, transcribe
from ocp.files import atomic_write_text, to_json
from ocp.problem import Problem
from ocp.solution import Solution
from ocp.solver import IpoptOptions, solve
from ocp.judge import deviation_um, resimulate
from scenarios.registry import get as get_scenario
from scenarios.registry import registry

DEFAULT_OUT: str = "results/benchmark.json"
"""Where the full run writes its results (relative to the working directory)."""
SAME_OPTIMUM_RTOL: float = 1e-6
"""Relative objective agreement expected when both formulations reach the same local optimum."""
TARGET_SOLVE_S: float = 1.0
"""Target: the benchmark problem from rest to a verified optimum (re-simulated error ≤ 1e-3 ℓ)
in at most this wall time (s): build + solve + re-simulation."""
TARGET_PER_ITER_SPEEDUP: float = 15.0
"""Target: the product's time per iteration is at least this many times below the textbook's."""
TARGET_SCALING_RATIO: float = 18.0
"""Target: per-iteration time at N = 1600 is at most this many times that at N = 100
(linear is 16)."""
TARGET_LARGE_N_S: float = 20.0
"""Target: the benchmark problem at N = 1600 solved to convergence in at most this wall time (s)."""
LARGE_N: int = 1600
"""N of the large-N targets."""
TARGET_EXPLICIT_S: float = 0.050
"""Target: the explicit method integrates a full scenario in at most this wall time (s)."""
WARM_SCENARIO: str = "circle"
"""Registry scenario on which the explicit method completes (the warm-start test path)."""
MS_PER_S: float = 1e3
"""Milliseconds per second."""
IPOPT_FILE_PRINT_LEVEL: int = 5
"""Ipopt's verbosity in the profile's log file (5: one line per iteration, timing table)."""
IPOPT_LOG_COLUMNS: int = 10
"""Columns of an iteration line of Ipopt's log (iter, objective, …, ls)."""
IPOPT_LOG_RG_COLUMN: int = 6
"""Index of the lg(rg) column (Hessian regularisation, "-" when none)."""
WHAT_IF_IPOPT: tuple[tuple[str, Any], ...] = (("mumps_pivot_order", 0),)
"""A what-if of the per-iteration profile: Ipopt options the product does not set
(MUMPS with the AMD ordering instead of its automatic choice)."""


EXTRA_SECTIONS: tuple[tuple[str, Any, Any], ...] = (
    ("speed", lambda cfg, log: speed.run(cfg.speed, log), speed.format_lines),
)
"""Further sections of the run, one line each: (key in benchmark.json, run(cfg, log) → JSON-ready
dict, format(that dict) → report lines). A benchmark module of its own hooks in here."""


@dataclass(frozen=True)
class RunConfig:
    """What one benchmark run measures.

    Attributes:
        scaling_N: N for the product on the benchmark grid (elements=1).
        default_grid_N: further N for the product on its default grid (the textbook N
            are always run on it, side by side).
        jit_N: further N for the product with ``solve(..., jit=True)`` (benchmark grid;
            the textbook N are always run with it, side by side).
        textbook_N: N for the textbook reference (and the side-by-side ratios).
        warm_N: N of the warm-start comparison (the cascade solves N/2 first).
        default_grid_warm: also run the warm starts on the product's default grid.
        textbook_max_iter: Ipopt iteration cap of the textbook (reported when reached).
        repeats: side-by-side repeats at each textbook N (the best wall time per iteration is kept).
        side_by_side_jit: also run the product with JIT side by side.
        solve_wall_cap_s: Ipopt wall-time cap of every single solve (s).
        profile_N: N of the per-callback profile and of the JIT what-if.
        jit_profile: also measure the product's NLP with its element Functions compiled.
        scaling_profile_N: N of the per-iteration profile of the first iterations.
        scaling_profile_iters: iterations of that profile (Ipopt max_iter).
        side_by_side_fatrop: also run the product with fatrop side by side (jit).
        speed: the speed section (benchmarks/speed.py).
        quick: tiny sizes for the test suite.
    """

    scaling_N: tuple[int, ...] = (50, 100, 200, 400, 800, 1600)
    default_grid_N: tuple[int, ...] = ()
    jit_N: tuple[int, ...] = (400,)
    textbook_N: tuple[int, ...] = (50, 100)
    warm_N: int = 100
    default_grid_warm: bool = False
    textbook_max_iter: int = 300
    repeats: int = 3
    side_by_side_jit: bool = True
    solve_wall_cap_s: float = 240.0
    profile_N: int = 100
    jit_profile: bool = True
    scaling_profile_N: tuple[int, ...] = (100, 1600)
    scaling_profile_iters: int = 15
    side_by_side_fatrop: bool = True
    speed: speed.SpeedConfig = speed.SpeedConfig()
    quick: bool = False


QUICK = RunConfig(
    scaling_N=(8, 16),
    default_grid_N=(8,),
    jit_N=(),
    textbook_N=(8, 16),
    warm_N=16,
    default_grid_warm=False,
    textbook_max_iter=200,
    repeats=1,
    side_by_side_jit=False,
    solve_wall_cap_s=60.0,
    profile_N=8,
    jit_profile=False,
    scaling_profile_N=(8, 16),
    scaling_profile_iters=5,
    side_by_side_fatrop=True,
    speed=speed.QUICK_SPEED,
    quick=True,
)
"""The configuration of ``--quick``."""


# ---- helpers ----------------------------------------------------------------------------
def _per_iter(t: float, it: int) -> float:
    return t / it if it > 0 else math.nan


def _ratio(a: float, b: float) -> float:
    return a / b if b and math.isfinite(a) and math.isfinite(b) else math.nan


def _grid_label(grid: Grid) -> str:
    if grid.elements == 1:
        return "benchmark grid (elements=1)"
    return f"product default grid (elements={grid.elements}, grading={grid.grading:g})"


def _grid_dict(grid: Grid) -> dict[str, Any]:
    return {"N": grid.N, "degree": grid.degree, "scheme": grid.scheme, "elements": grid.elements, "grading": grid.grading}


def _product_row(problem: Problem, grid: Grid, ipopt: IpoptOptions, init: str = "rest", case: str = "benchmark", jit: bool = False,
                 solver: str = "ipopt") -> tuple[dict[str, Any], Solution | None]:
    """One product solve through the public ``ocp.solver.solve``, as a table row."""
    label = _grid_label(grid) + (" + jit" if jit else "") + (f" + {solver}" if solver != "ipopt" else "")
    row: dict[str, Any] = {"method": "product", "case": case, "grid_label": label, "grid": _grid_dict(grid), "init": init, "jit": jit,
                           "solver": solver}
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        sol = solve(problem, grid, init=init, ipopt=ipopt, jit=bool(jit), solver=solver)
    except Exception as exc:  # a benchmark records failures instead of stopping
        row.update({"status": f"error: {type(exc).__name__}: {exc}", "success": False})
        return row, None
    call, call_cpu = time.perf_counter() - t0, time.process_time() - c0
    st = sol.stats
    it = int(st.get("iterations", -1))
    solve_s = float(st.get("wall_time_s", math.nan))
    fg = float(st.get("nlp_eval_s", math.nan))
    nlp = {k: float(v) for k, v in dict(st.get("t_wall_nlp", {})).items()}
    row.update(
        {
            "status": sol.status,
            "success": bool(sol.success),
            "iterations": it,
            "objective": float(st.get("objective", math.nan)),
            "energy_nd": float(st.get("energy_nd", math.nan)),
            "tracking_term_nd": float(st.get("tracking_term_nd", math.nan)),
            "resim_error_ell": float(st.get("resim_error_ell", math.nan)),
            "n_variables": int(st.get("n_variables", -1)),
            "n_constraints": int(st.get("n_constraints", -1)),
            "build_s": float(st.get("build_time_s", math.nan)),
            "init_s": float(st.get("init_time_s", 0.0)),
            "solve_s": solve_s,
            "s_per_iter": _per_iter(solve_s, it),
            "nlp_eval_s": fg,
            "nlp_eval_share": _ratio(fg, solve_s),
            "ipopt_internal_s": solve_s - fg,
            "t_wall_nlp": nlp,
            "call_s": call,
            "call_cpu_s": call_cpu,
        }
    )
    for key in ("init_iterations", "init_status", "init_wall_time_s", "init_explicit_status", "init_explicit_t_end_s"):
        if key in st:
            row[key] = st[key]
    return row, sol


def _textbook_row(bench: BenchmarkProblem, N: int, opts: dict[str, Any], model: SwimmerModel, initial: textbook.Initial | None = None) -> tuple[dict[str, Any], textbook.TextbookResult | None]:
    row: dict[str, Any] = {"method": "textbook", "case": "benchmark", "grid_label": "textbook (Opti, MX, inv(M))", "grid": {"N": N, "degree": bench.degree, "scheme": bench.scheme, "elements": 1}}
    row["init"] = "rest" if initial is None else "product optimum"
    try:
        r = textbook.solve(bench, N, opts, model, initial)
    except Exception as exc:
        row.update({"status": f"error: {type(exc).__name__}: {exc}", "success": False})
        return row, None
    row.update(
        {
            "status": r.status,
            "success": r.success,
            "iterations": r.iterations,
            "max_iter_reached": r.max_iter_reached,
            "max_iter": int(opts.get("max_iter", -1)),
            "objective": r.objective,
            "resim_error_ell": r.resim_error_ell,
            "resim_status": r.resim_status,
            "build_s": r.build_time_s,
            "solve_s": r.solve_time_s,
            "solve_cpu_s": r.solve_cpu_s,
            "s_per_iter": _per_iter(r.solve_time_s, r.iterations),
            "nlp_eval_s": r.t_wall_nlp_fg,
            "nlp_eval_share": _ratio(r.t_wall_nlp_fg, r.solve_time_s),
            "ipopt_internal_s": r.solve_time_s - r.t_wall_nlp_fg,
            "t_wall_nlp": r.t_wall_nlp,
            "n_call": r.n_call,
            "n_variables": r.n_variables,
            "n_constraints": r.n_constraints,
        }
    )
    return row, r


def _initial_from_solution(sol: Solution, bench: BenchmarkProblem) -> textbook.Initial | None:
    """The product's optimum on the benchmark grid as a textbook initial guess (ℓ, rad, H₀)."""
    coll = sol.collocation or {}
    if "Xc" not in coll or "H_control_mT" not in sol.stats:
        return None
    sc = bench.params.scales
    Xc = np.asarray(coll["Xc"], dtype=float)  # (N, d+1, nx): element start, then the points
    Z = np.asarray(sol.Z, dtype=float).copy()
    Z[:, :2] /= sc.length_um
    H = np.asarray(sol.stats["H_control_mT"], dtype=float) / sc.field_mT
    return Z, Xc[:, 1:, :], H


# ---- sections ---------------------------------------------------------------------------
def run_scaling(cfg: RunConfig, bench: BenchmarkProblem, ipopt: IpoptOptions, log: Any) -> list[dict[str, Any]]:
    """The product from rest for every N (benchmark grid), on its default grid and with
    JIT (one run each)."""
    problem = bench.problem()
    rows: list[dict[str, Any]] = []
    plan = [(N, 1, False) for N in cfg.scaling_N] + [(N, None, False) for N in cfg.default_grid_N]
    plan += [(N, 1, True) for N in cfg.jit_N]
    for N, el, jit in plan:
        grid = bench.grid(N, el)
        row, _ = _product_row(problem, grid, ipopt, jit=jit)
        rows.append(row)
        log(f"  product N={N:5d} {row['grid_label']:<48s} {row.get('status')} it={row.get('iterations')} solve={row.get('solve_s', math.nan):.3f}s")
    return rows


def _best(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The repeat with the least wall time per iteration, with every repeat's figure."""
    timed = [r for r in rows if "s_per_iter" in r and math.isfinite(r["s_per_iter"])]
    if not timed:
        return rows[-1]
    best = dict(min(timed, key=lambda r: r["s_per_iter"]))
    best["repeats"] = len(rows)
    best["repeats_s_per_iter"] = [r.get("s_per_iter") for r in rows]
    best["repeats_solve_s"] = [r.get("solve_s") for r in rows]
    return best


def run_side_by_side(
    cfg: RunConfig,
    bench: BenchmarkProblem,
    ipopt: IpoptOptions,
    model: SwimmerModel,
    harness: dict[int, dict[str, Any]],
    log: Any,
) -> tuple[list[dict[str, Any]], list[dict[str, Any]], list[dict[str, Any]]]:
    """Product and textbook at each textbook N, interleaved and repeated (best of
    ``cfg.repeats`` by wall time per iteration, so that both see the same machine load);
    the ratios and the check that both reach the same optimum.

    Wall-time ratios use the product's ``solve``; CPU-time ratios (less sensitive to other
    load on the machine) use the product's NLP measured with CasADi's timing record
    (``harness``, benchmark grid) against the textbook's Ipopt t_proc_total.

    Returns (textbook rows, product rows, comparison rows)."""
    opts = replace(ipopt, max_iter=cfg.textbook_max_iter).nlpsol_options()["ipopt"]
    problem = bench.problem()
    variants: list[tuple[int | None, bool, str]] = [(1, False, "ipopt"), (None, False, "ipopt")]
    variants += [(1, True, "ipopt")] if cfg.side_by_side_jit else []
    variants += [(1, True, "fatrop")] if cfg.side_by_side_fatrop else []
    t_rows, p_rows, comparison = [], [], []
    for N in cfg.textbook_N:
        runs_p: dict[tuple[int | None, bool, str], list[dict[str, Any]]] = {v: [] for v in variants}
        runs_t: list[dict[str, Any]] = []
        sol_el1: Solution | None = None
        res: textbook.TextbookResult | None = None
        for rep in range(cfg.repeats):
            for el, jit, solver in variants:
                prow, sol = _product_row(problem, bench.grid(N, el), ipopt, jit=jit, solver=solver)
                runs_p[(el, jit, solver)].append(prow)
                if el == 1 and not jit and sol is not None:
                    sol_el1 = sol
            trow, tres = _textbook_row(bench, N, opts, model)
            runs_t.append(trow)
            res = tres if tres is not None else res
            log(
                f"  N={N:5d} repeat {rep + 1}/{cfg.repeats}: textbook {trow.get('status')} it={trow.get('iterations')} "
                f"{trow.get('s_per_iter', math.nan) * MS_PER_S:.1f} ms/it; product "
                + ", ".join(f"{runs_p[v][-1]['grid_label']}: {runs_p[v][-1].get('s_per_iter', math.nan) * MS_PER_S:.1f} ms/it" for v in variants)
            )
        row = _best(runs_t)
        t_rows.append(row)
        for v in variants:
            prow = _best(runs_p[v])
            p_rows.append(prow)
            if "solve_s" not in prow:
                continue
            cmp: dict[str, Any] = {
                "N": N,
                "product_grid": prow["grid_label"],
                "product_objective": prow["objective"],
                "textbook_objective": row.get("objective", math.nan),
                "product_resim_error_ell": prow["resim_error_ell"],
                "textbook_resim_error_ell": row.get("resim_error_ell", math.nan),
                "product_iterations": prow["iterations"],
                "textbook_iterations": row.get("iterations", -1),
                "ratio_time_per_iter": _ratio(prow["s_per_iter"], row.get("s_per_iter", math.nan)),
                "ratio_solve_time": _ratio(prow["solve_s"], row.get("solve_s", math.nan)),
                "speedup_per_iter": _ratio(row.get("s_per_iter", math.nan), prow["s_per_iter"]),
                "speedup_solve": _ratio(row.get("solve_s", math.nan), prow["solve_s"]),
                "same_discretisation": prow["grid"]["elements"] == 1,
                "product_jit": bool(prow.get("jit")),
                "product_solver": prow.get("solver", "ipopt"),
            }
            hz = harness.get(N)
            if cmp["same_discretisation"] and not cmp["product_jit"] and hz is not None and "t_proc_total" in hz and "solve_cpu_s" in row:
                cpu_it_p = _per_iter(hz["t_proc_total"], hz["iterations"])
                cpu_it_t = _per_iter(row["solve_cpu_s"], row["iterations"])
                cmp["cpu_ratio_time_per_iter"] = _ratio(cpu_it_p, cpu_it_t)
                cmp["cpu_ratio_solve_time"] = _ratio(hz["t_proc_total"], row["solve_cpu_s"])
                cmp["cpu_speedup_per_iter"] = _ratio(cpu_it_t, cpu_it_p)
                cmp["cpu_speedup_solve"] = _ratio(row["solve_cpu_s"], hz["t_proc_total"])
            jp, jt = cmp["product_objective"], cmp["textbook_objective"]
            cmp["objective_rel_diff"] = abs(jp - jt) / abs(jp) if math.isfinite(jp) and math.isfinite(jt) and jp else math.nan
            if cmp["same_discretisation"] and not cmp["product_jit"] and res is not None and sol_el1 is not None:
                H_p = np.asarray(sol_el1.stats["H_control_mT"], dtype=float) / bench.params.scales.field_mT
                cmp["max_field_diff_H0"] = float(np.max(np.abs(H_p - res.H)))
                cmp["agree_1e-6"] = bool(cmp["objective_rel_diff"] <= SAME_OPTIMUM_RTOL)
                if not cmp["agree_1e-6"]:
                    # Which local optimum is which: start the textbook at the product's optimum.
                    init = _initial_from_solution(sol_el1, bench)
                    if init is not None:
                        xrow, _ = _textbook_row(bench, N, opts, model, init)
                        cmp["textbook_from_product_optimum"] = {
                            k: xrow.get(k) for k in ("status", "iterations", "objective", "resim_error_ell", "solve_s")
                        }
                        jx = xrow.get("objective", math.nan)
                        cmp["textbook_from_product_optimum"]["rel_diff_to_product"] = abs(jx - jp) / abs(jp) if math.isfinite(jx) else math.nan
                        log(f"    N={N}: objectives differ by {cmp['objective_rel_diff']:.2e}; textbook from the product's optimum: J={jx:.10g} in {xrow.get('iterations')} it")
            comparison.append(cmp)
    return t_rows, p_rows, comparison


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


def run_warm_starts(cfg: RunConfig, bench: BenchmarkProblem, ipopt: IpoptOptions, log: Any) -> list[dict[str, Any]]:
    """Iterations and time from rest, from the explicit method and from the cascade."""
    cases = [("benchmark", bench.problem()), (f"{WARM_SCENARIO} (penalty, benchmark settings)", _warm_problem(bench))]
    grids = [bench.grid(cfg.warm_N, 1)] + ([bench.grid(cfg.warm_N, None)] if cfg.default_grid_warm else [])
    rows = []
    for case, problem in cases:
        for grid in grids:
            for init in ("rest", "explicit", "cascade"):
                row, _ = _product_row(problem, grid, ipopt, init=init, case=case)
                total = sum(row.get(k, 0.0) for k in ("build_s", "init_s", "solve_s"))
                row["total_s"] = total
                if init == "cascade":
                    row["total_iterations"] = row.get("iterations", 0) + int(row.get("init_iterations", 0))
                rows.append(row)
                log(f"  warm {case:<40s} N={grid.N} el={grid.elements} {init:<8s} {row.get('status')} it={row.get('iterations')} solve={row.get('solve_s', math.nan):.3f}s total={total:.3f}s")
    return rows


def run_explicit(log: Any, repeats: int = 5) -> list[dict[str, Any]]:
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


_IPOPT_TIMING_LINE = re.compile(r"^\s*([A-Za-z][\w ]*?)\.{2,}:\s+([\d.]+) \(sys:\s+([\d.]+) wall:\s+([\d.]+)\)")
"""A line of Ipopt's print_timing_statistics table: name, CPU, sys and wall seconds."""
_IPOPT_TIMING_KEYS: tuple[str, ...] = ("OverallAlgorithm", "Function Evaluations", "PDSystemSolverTotal", "LinearSystemSymbolicFactorization", "LinearSystemBackSolve")


def _ipopt_timing(text: str) -> dict[str, dict[str, float]]:
    """Selected rows of Ipopt's timing table (CPU = user time, s)."""
    out = {}
    for line in text.splitlines():
        m = _IPOPT_TIMING_LINE.match(line)
        if m and m.group(1) in _IPOPT_TIMING_KEYS:
            out[m.group(1)] = {"cpu_s": float(m.group(2)), "sys_s": float(m.group(3)), "wall_s": float(m.group(4))}
    return out


def _resim_error_ell(tr: Any, x_opt: np.ndarray, status: str) -> float:
    """Largest distance (ℓ) between the decision vector's plan and its re-simulation."""
    sol = tr.solution_from(x_opt, status=status, success=True)
    return deviation_um(sol, resimulate(sol, tr.problem.model))[0] / sol.params.length_um


def _harness(problem: Problem, grid: Grid, ipopt: IpoptOptions, jit: bool, max_iter: int | None = None, extra_ipopt: dict[str, Any] | None = None) -> dict[str, Any]:
    """The product's NLP (``transcribe``) solved from rest with the product's options and
    CasADi's full timing record (wall and CPU per callback, Ipopt's total) plus Ipopt's own
    timing table (linear algebra vs function evaluations). ``max_iter`` caps the
    iterations (a profile of the first iterations); ``extra_ipopt`` adds Ipopt options
    the product does not set (a what-if)."""
    t0 = time.perf_counter()
    tr = transcribe(problem, grid, jit=jit)
    t_tr = time.perf_counter() - t0
    if max_iter is not None:
        ipopt = replace(ipopt, max_iter=max_iter)
    with tempfile.TemporaryDirectory(prefix="bench_ipopt_") as tmp:
        log_file = os.path.join(tmp, "ipopt.txt")
        opts = {**ipopt.nlpsol_options(), **tr.derivatives, "record_time": True}
        opts["ipopt"] = {**opts["ipopt"], **(extra_ipopt or {}), "output_file": log_file, "file_print_level": IPOPT_FILE_PRINT_LEVEL, "print_timing_statistics": "yes"}
        t1 = time.perf_counter()
        nlp = ca.nlpsol("bench", "ipopt", tr.nlp, opts)
        t_nlpsol = time.perf_counter() - t1
        lay = tr.layout
        z0 = problem.initial_state_nd
        x0 = lay.pack(np.tile(z0, (lay.K, 1)), np.tile(z0, (lay.Ne * lay.d, 1)), np.zeros((lay.N, 2)))
        t2 = time.perf_counter()
        res = nlp(x0=x0, lbx=tr.lbx, ubx=tr.ubx, lbg=tr.lbg, ubg=tr.ubg)
        t_call = time.perf_counter() - t2
        st = nlp.stats()
        ipopt_log = FsPath(log_file).read_text(encoding="utf-8", errors="replace") if os.path.exists(log_file) else ""
    x_opt = np.asarray(res["x"], dtype=float).ravel()
    out: dict[str, Any] = {
        "grid": _grid_dict(grid),
        "jit": jit,
        "transcribe_s": t_tr,
        "nlpsol_s": t_nlpsol,
        "status": str(st.get("return_status")),
        "iterations": int(st.get("iter_count", -1)),
        "objective": float(res["f"]),
        "resim_error_ell": _resim_error_ell(tr, x_opt, str(st.get("return_status"))),
        "solver_call_s": t_call,
        "t_wall_total": float(st.get("t_wall_total", math.nan)),
        "t_proc_total": float(st.get("t_proc_total", math.nan)),
        "element_instructions": {k: _n_instructions(f) for k, f in tr.element_functions.items()},
        "n_elements": lay.Ne,
        "max_iter": ipopt.max_iter,
        "extra_ipopt": dict(extra_ipopt or {}),
        "ipopt_timing": _ipopt_timing(ipopt_log),
        "regularised_iterations": _regularised_iterations(ipopt_log),
        "callbacks": {},
    }
    tw = tp = 0.0
    for key in sorted(st):
        if key.startswith("n_call_nlp_") and st[key]:
            name = key[len("n_call_nlp_") :]
            w, p, n = float(st[f"t_wall_nlp_{name}"]), float(st[f"t_proc_nlp_{name}"]), int(st[key])
            tw, tp = tw + w, tp + p
            out["callbacks"][name] = {"calls": n, "wall_s": w, "cpu_s": p, "ms_per_call_wall": w / n * MS_PER_S, "ms_per_call_cpu": p / n * MS_PER_S}
    out["ipopt_internal_wall_s"] = out["t_wall_total"] - tw
    out["ipopt_internal_cpu_s"] = out["t_proc_total"] - tp
    it = max(1, out["iterations"])
    out["ms_per_iter_wall"] = out["t_wall_total"] / it * MS_PER_S
    out["ms_per_iter_cpu"] = out["t_proc_total"] / it * MS_PER_S
    out["ipopt_internal_ms_per_iter_cpu"] = out["ipopt_internal_cpu_s"] / it * MS_PER_S
    tm = out["ipopt_timing"]
    if "PDSystemSolverTotal" in tm:
        out["linear_algebra_ms_per_iter_cpu"] = tm["PDSystemSolverTotal"]["cpu_s"] / it * MS_PER_S
    if "Function Evaluations" in tm:
        out["function_evaluations_ms_per_iter_cpu"] = tm["Function Evaluations"]["cpu_s"] / it * MS_PER_S
    return out


def _n_instructions(f: ca.Function) -> int | None:
    """Instructions of an SX Function; None for compiled (External) ones."""
    try:
        return int(f.n_instructions())
    except RuntimeError:
        return None


def _regularised_iterations(log_text: str) -> int:
    """Iterations in Ipopt's log whose lg(rg) column shows a Hessian regularisation
    (an inertia correction: at least one extra KKT factorisation)."""
    n = 0
    for line in log_text.splitlines():
        parts = line.split()
        if len(parts) >= IPOPT_LOG_COLUMNS and parts[0].isdigit() and parts[IPOPT_LOG_RG_COLUMN] != "-":
            n += 1
    return n


def run_harness(cfg: RunConfig, bench: BenchmarkProblem, ipopt: IpoptOptions, log: Any) -> tuple[dict[int, dict[str, Any]], dict[str, Any] | None]:
    """The product's NLP with full timing at each textbook N and profile_N, and its JIT
    variant at profile_N (not reachable through ``solve``, which builds without JIT)."""
    problem = bench.problem()
    out: dict[int, dict[str, Any]] = {}
    for N in sorted(set(cfg.textbook_N) | {cfg.profile_N}):
        try:
            out[N] = _harness(problem, bench.grid(N, 1), ipopt, jit=False)
            p = out[N]
            log(f"  harness N={N:5d} it={p['iterations']} wall={p['t_wall_total']:.3f}s cpu={p['t_proc_total']:.3f}s ({p['ms_per_iter_cpu']:.1f} ms/it cpu)")
        except Exception as exc:
            out[N] = {"error": f"{type(exc).__name__}: {exc}"}
    jit = None
    if cfg.jit_profile:
        try:
            jit = _harness(problem, bench.grid(cfg.profile_N, 1), ipopt, jit=True)
            log(f"  harness N={cfg.profile_N:5d} JIT it={jit['iterations']} wall={jit['t_wall_total']:.3f}s cpu={jit['t_proc_total']:.3f}s ({jit['ms_per_iter_cpu']:.1f} ms/it cpu)")
        except Exception as exc:
            jit = {"error": f"{type(exc).__name__}: {exc}"}
    return out, jit


def run_scaling_profile(cfg: RunConfig, bench: BenchmarkProblem, ipopt: IpoptOptions, log: Any) -> list[dict[str, Any]]:
    """CPU per iteration over the first iterations at each scaling_profile_N, split into
    function evaluations and Ipopt's linear algebra (its timing table)."""
    rows = []
    for extra in (None, dict(WHAT_IF_IPOPT)):
        for N in cfg.scaling_profile_N:
            try:
                p = _harness(bench.problem(), bench.grid(N, 1), ipopt, jit=False, max_iter=cfg.scaling_profile_iters, extra_ipopt=extra)
            except Exception as exc:
                rows.append({"grid": {"N": N}, "extra_ipopt": dict(extra or {}), "error": f"{type(exc).__name__}: {exc}"})
                continue
            rows.append(p)
            log(
                f"  first {cfg.scaling_profile_iters} it, N={N:5d} {extra or 'product options'}: {p['ms_per_iter_cpu']:.1f} ms/it CPU "
                f"({p.get('function_evaluations_ms_per_iter_cpu', math.nan):.1f} evaluations, {p.get('linear_algebra_ms_per_iter_cpu', math.nan):.1f} linear algebra)"
            )
    return rows


def run_profile(cfg: RunConfig, harness: dict[int, dict[str, Any]], jit: dict[str, Any] | None, textbook_rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Where the time of an N = profile_N solve goes (product; its JIT variant; textbook)."""
    prof: dict[str, Any] = {"N": cfg.profile_N}
    if cfg.profile_N in harness:
        prof["product"] = harness[cfg.profile_N]
    if jit is not None:
        prof["product_jit"] = jit
    for row in textbook_rows:
        if row["grid"]["N"] == cfg.profile_N and "n_call" in row:
            it = max(1, row["iterations"])
            cb = {}
            for k, n in row["n_call"].items():
                name = k[len("n_call_nlp_") :]
                w = row["t_wall_nlp"].get(f"t_wall_nlp_{name}", 0.0)
                if n:
                    cb[name] = {"calls": n, "wall_s": w, "ms_per_call_wall": w / n * MS_PER_S}
            prof["textbook"] = {
                "iterations": row["iterations"],
                "t_wall_total": row["solve_s"],
                "t_proc_total": row["solve_cpu_s"],
                "ms_per_iter_wall": row["solve_s"] / it * MS_PER_S,
                "ms_per_iter_cpu": row["solve_cpu_s"] / it * MS_PER_S,
                "callbacks": cb,
            }
    return prof


def _target(target: str, measured: float, unit: str, met: bool, before: float | None = None, before_what: str = "",
            limited_by: str = "", rows: dict[str, Any] | None = None) -> dict[str, Any]:
    return {"target": target, "measured": measured, "unit": unit, "met": bool(met), "before": before, "before_what": before_what,
            "limited_by": limited_by, "rows": rows or {}}


def check_targets(cfg: RunConfig, data: dict[str, Any]) -> list[dict[str, Any]]:
    """The benchmark's targets, met or missed: the figure of this run ("measured", the product
    as it is now) beside the old behaviour measured in the same run ("before"), and what
    limits the figure. Wall times are the targets' own; CPU figures are in the sections."""
    out: list[dict[str, Any]] = []
    sp = data.get("speed", {})
    n_ref = 100 if not cfg.quick else cfg.speed.verified_N
    # 1. a verified optimum from rest
    vf = [r for r in sp.get("verified_from_rest", []) if r["fresh_process"]]
    old = next((r for r in vf if "old path" in r["label"]), None)
    new = [r for r in vf if "old path" not in r["label"] and r["verified"]]
    if new:
        best = min(new, key=lambda r: r["wall_s"])
        solve_s = best.get("solve_s") or math.nan
        limit = (f"{best['label']}: {best['iterations_all']} Ipopt iterations, the last round's solve {solve_s:.2f} s, build "
                 f"{best.get('build_s') or math.nan:.2f} s, the rest (earlier rounds, one-step checks, verdict) "
                 f"{best['wall_s'] - solve_s - (best.get('build_s') or 0.0):.2f} s; the first solve from rest needs 30-60 "
                 "iterations of 15-25 ms (the KKT factorisations, see the per-iteration profile)")
        out.append(_target(f"benchmark N={n_ref} from rest to a verified optimum (re-simulated <= 1e-3 l) in <= {TARGET_SOLVE_S:g} s wall, "
                           "build + solve + re-simulation, a fresh process", best["wall_s"], "s", best["wall_s"] <= TARGET_SOLVE_S,
                           None if old is None else old["wall_s"], "" if old is None else old["label"], limit,
                           {"after": best["label"], "after_n_variables": best["n_variables"], "before_verified": None if old is None else old["verified"]}))
    # 2. per-iteration speed-up against the textbook, at equal objective
    cmp = [c for c in data.get("comparison", []) if c["N"] == n_ref and c["same_discretisation"]]
    old_c = next((c for c in cmp if not c["product_jit"] and c.get("product_solver", "ipopt") == "ipopt"), None)
    equal = [c for c in cmp if c["objective_rel_diff"] <= SAME_OPTIMUM_RTOL or c.get("textbook_from_product_optimum", {}).get("rel_diff_to_product", 1.0) <= SAME_OPTIMUM_RTOL]
    if equal:
        best_c = max(equal, key=lambda c: c["speedup_per_iter"])
        prof = data.get("profile", {}).get("product_jit", {})
        la = prof.get("linear_algebra_ms_per_iter_cpu")
        limit = (f"{best_c['product_grid']}: the KKT factorisations (MUMPS, ~2 per iteration with inertia corrections"
                 + (f"; {la:.1f} of {prof.get('ms_per_iter_cpu', math.nan):.1f} ms/it CPU in the linear algebra with jit" if la else "")
                 + "); fatrop's Riccati recursion is 1.5-2x cheaper; 15x needs a smaller KKT (condensed collocation states)")
        out.append(_target(f"N={n_ref} benchmark grid: time per iteration >= {TARGET_PER_ITER_SPEEDUP:g}x below the textbook, wall, at equal objective",
                           best_c["speedup_per_iter"], "x", best_c["speedup_per_iter"] >= TARGET_PER_ITER_SPEEDUP,
                           None if old_c is None else old_c["speedup_per_iter"], "" if old_c is None else old_c["product_grid"], limit,
                           {"after": best_c["product_grid"]}))
    # 3. N = 1600 to convergence
    n_big = cfg.speed.cascade_N
    casc = next((r for r in sp.get("cascade", []) if r.get("mumps_pivot_order") == 7), None)
    rest_big = next((r for r in data.get("scaling", []) if r["grid"]["N"] == n_big and r["grid"]["elements"] == 1 and not r.get("jit")), None)
    if casc is not None:
        lv = casc.get("cascade", [])
        limit = ("the levels' solves: " + ", ".join(f"N={x['N']} {x['iterations']} it {x.get('solve_time_s') or math.nan:.1f} s" for x in lv)
                 + "; the finest level's iterations cost ~0.3-0.6 s each (MUMPS grows faster than N)")
        out.append(_target(f"benchmark grid N={n_big} solved to convergence in <= {TARGET_LARGE_N_S:g} s wall (init='auto': the cascade)",
                           casc["wall_s"], "s", casc["success"] and casc["wall_s"] <= TARGET_LARGE_N_S,
                           None if rest_big is None else rest_big.get("call_s"),
                           "" if rest_big is None else f"rest start: {rest_big['status']} after {rest_big.get('iterations')} it", limit,
                           {"after_objective": casc["objective"], "before_objective": None if rest_big is None else rest_big.get("objective")}))
    # 4. per-iteration growth from N = 100 to 1600
    pi = sp.get("per_iteration", [])
    lo, hi = (min(cfg.speed.per_iter_N), max(cfg.speed.per_iter_N)) if pi else (0, 0)
    ratios = {}
    for r in pi:
        key = r["solver"] + ("" if r["solver"] == "fatrop" else f" ordering {r['mumps_pivot_order']}")
        ratios.setdefault(key, {})[r["N"]] = r
    growth = {k: _ratio(v[hi]["ms_per_iter_cpu"], v[lo]["ms_per_iter_cpu"]) for k, v in ratios.items() if lo in v and hi in v}
    prof = {p["grid"]["N"]: p for p in data.get("scaling_profile", []) if "ms_per_iter_cpu" in p and not p.get("extra_ipopt")}
    before = _ratio(prof[hi]["ms_per_iter_cpu"], prof[lo]["ms_per_iter_cpu"]) if lo in prof and hi in prof else None
    if growth:
        k_best = min(growth, key=lambda k: growth[k])
        r_lo, r_hi = ratios[k_best][lo], ratios[k_best][hi]
        ev = _ratio(r_hi["evaluations_ms_per_iter_cpu"], r_lo["evaluations_ms_per_iter_cpu"])
        rest_r = _ratio(r_hi["rest_ms_per_iter_cpu"], r_lo["rest_ms_per_iter_cpu"])
        limit = (f"{k_best}: evaluations grow {ev:.1f}x, the solver's linear algebra {rest_r:.1f}x (MUMPS's fill-in grows faster "
                 f"than N with its automatic ordering; AMD and fatrop's Riccati recursion are near linear); all variants: "
                 + ", ".join(f"{k} {g:.1f}x" for k, g in growth.items()))
        out.append(_target(f"per-iteration CPU at N={hi} <= {TARGET_SCALING_RATIO:g}x that at N={lo} (first {cfg.speed.per_iter_iters} iterations from rest, jit)",
                           growth[k_best], "x", growth[k_best] <= TARGET_SCALING_RATIO, before, "product options without jit (the old path)", limit,
                           {"after": k_best, "all": growth}))
    # 5. the explicit method
    for e in data.get("explicit", []):
        full = e["status"] == "completed"
        what = "full" if full else "stops at " + format(e["t_stop_tau"], ".1f") + " tau: " + e["status"]
        out.append(_target(f"explicit method, scenario {e['scenario']} ({what}), integration <= {TARGET_EXPLICIT_S * MS_PER_S:g} ms",
                           e["integration_s"] * MS_PER_S, "ms", e["integration_s"] <= TARGET_EXPLICIT_S,
                           limited_by="" if e["integration_s"] <= TARGET_EXPLICIT_S else "CVODES steps of the closed loop"))
    return out


# ---- printing ---------------------------------------------------------------------------
def _fmt(v: Any, spec: str) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return format(v, spec)


def _table_row(r: dict[str, Any]) -> str:
    if "solve_s" not in r:
        return f"{r['method']:<9s} {r['grid_label'][:30]:<30s} {r['grid']['N']:>5d}  {r['status']}"
    g = r["grid"]
    glab = "textbook (Opti/MX/inv M)" if r["method"] == "textbook" else ("benchmark (elements=1)" if g["elements"] == 1 else f"default (el={g['elements']}, gr={g['grading']:g})")
    if r.get("jit"):
        glab += " + jit"
    hess = r["t_wall_nlp"].get("t_wall_nlp_hess_l", math.nan) / max(1, r["iterations"]) * MS_PER_S
    status = r["status"] + (" (max_iter cap)" if r.get("max_iter_reached") else "")
    return (
        f"{r['method']:<9s} {glab:<30s} {g['N']:>5d} {r.get('n_variables', -1):>7d} {_fmt(r['build_s'], '8.3f')} {_fmt(r['solve_s'], '8.3f')} {r['iterations']:>5d} "
        f"{_fmt(r['s_per_iter'] * MS_PER_S, '8.2f')} {_fmt(r['nlp_eval_share'], '5.2f')} {_fmt(hess, '10.2f')} {_fmt(r['objective'], '15.10f')} {_fmt(r['resim_error_ell'], '11.2e')} "
        f"{_fmt(r.get('call_cpu_s', r.get('solve_cpu_s')), '8.3f')}  {status}"
    )


def format_report(data: dict[str, Any]) -> str:
    """The human-readable tables of one run."""
    L: list[str] = []
    meta = data["meta"]
    L.append(f"Benchmark ({'quick' if meta['quick'] else 'full'}), {meta['date']}, casadi {meta['casadi']}, {meta['cpu_count']} CPUs, load average at start {meta['loadavg_start']}")
    L.append("")
    head = f"{'method':<9s} {'grid':<30s} {'N':>5s} {'n_w':>7s} {'build s':>8s} {'solve s':>8s} {'it':>5s} {'ms/it':>8s} {'eval':>5s} {'hess ms/it':>10s} {'objective':>15s} {'resim err ℓ':>11s} {'CPU s':>8s}  status"
    for title, rows in (
        ("Scaling in N: product from rest on the benchmark problem (one run each)", data["scaling"]),
        (f"Side by side at the textbook N (best of {meta['config']['repeats']} interleaved runs by wall time per iteration)", data["side_by_side"] + data["textbook"]),
    ):
        L.append(title + ". ms/it = Ipopt wall time / iterations; eval = its share in NLP callbacks")
        L.append(head)
        for r in rows:
            L.append(_table_row(r))
        L.append("")
    L.append("CPU s: product = process CPU of the whole solve() call (build, solve, re-simulation); textbook = Ipopt's t_proc_total")
    L.append("")
    L.append("Product vs textbook (ratio = product/textbook; speedup = textbook/product)")
    L.append(
        f"{'N':>5s} {'product grid':<48s} {'J product':>15s} {'J textbook':>15s} {'rel diff':>9s} {'ratio t/it':>10s} {'ratio solve':>11s} {'speedup/it':>10s}"
        f" {'CPU ratio t/it':>14s} {'CPU ratio solve':>15s} {'CPU speedup/it':>14s}"
    )
    for c in data["comparison"]:
        L.append(
            f"{c['N']:>5d} {c['product_grid']:<48s} {_fmt(c['product_objective'], '15.10f')} {_fmt(c['textbook_objective'], '15.10f')} {_fmt(c['objective_rel_diff'], '9.1e')} "
            f"{_fmt(c['ratio_time_per_iter'], '10.3f')} {_fmt(c['ratio_solve_time'], '11.3f')} {_fmt(c['speedup_per_iter'], '10.2f')}"
            f" {_fmt(c.get('cpu_ratio_time_per_iter'), '14.3f')} {_fmt(c.get('cpu_ratio_solve_time'), '15.3f')} {_fmt(c.get('cpu_speedup_per_iter'), '14.2f')}"
        )
        if "textbook_from_product_optimum" in c:
            x = c["textbook_from_product_optimum"]
            L.append(f"      not the same local optimum (|ΔJ|/J > {SAME_OPTIMUM_RTOL:g}); textbook started at the product's optimum: J = {_fmt(x.get('objective'), '.10f')} after {x.get('iterations')} it (rel. diff to product {_fmt(x.get('rel_diff_to_product'), '.1e')})")
    L.append("")
    L.append("Warm starts (product; total = build + initial guess + solve)")
    L.append(f"{'case':<42s} {'grid':<9s} {'init':<9s} {'it':>5s} {'(+coarse)':>9s} {'solve s':>8s} {'init s':>7s} {'total s':>8s} {'objective':>15s} {'resim err ℓ':>11s}  status")
    for r in data["warm_starts"]:
        if "solve_s" not in r:
            L.append(f"{r['case']:<42s} {r['init']:<9s} {r['status']}")
            continue
        g = "el=1" if r["grid"]["elements"] == 1 else f"el={r['grid']['elements']}"
        extra = f"+{r['init_iterations']}" if "init_iterations" in r else ""
        note = ""
        if "init_explicit_status" in r:
            note = f" (explicit: {r['init_explicit_status']} at {r['init_explicit_t_end_s'] / BENCHMARK.params.scales.time_s:.1f} τ)"
        L.append(
            f"{r['case'][:42]:<42s} {g + ' N=' + str(r['grid']['N']):<9s} {r['init']:<9s} {r['iterations']:>5d} {extra:>9s} {_fmt(r['solve_s'], '8.3f')} {_fmt(r['init_s'], '7.3f')} "
            f"{_fmt(r['total_s'], '8.3f')} {_fmt(r['objective'], '15.10f')} {_fmt(r['resim_error_ell'], '11.2e')}  {r['status']}{note}"
        )
    L.append("")
    L.append("Explicit method per scenario (integration = the integrator loop; the rest of the call builds its Functions and samples the output)")
    L.append(f"{'scenario':<16s} {'status':<11s} {'t_stop τ':>9s} {'model ms':>9s} {'other ms':>9s} {'integ. ms':>10s} {'n_rhs':>6s} {'μs/rhs':>7s} {'call CPU ms':>11s}")
    for e in data["explicit"]:
        L.append(
            f"{e['scenario']:<16s} {e['status']:<11s} {e['t_stop_tau']:>9.2f} {e['model_build_s'] * MS_PER_S:>9.1f} {e['functions_and_output_s'] * MS_PER_S:>9.1f} "
            f"{e['integration_s'] * MS_PER_S:>10.1f} {e['n_rhs']:>6d} {e['us_per_rhs']:>7.1f} {e['call_cpu_s'] * MS_PER_S:>11.1f}"
        )
    prof = data.get("profile", {})
    if prof:
        L.append("")
        L.append(f"Profile at N={prof['N']} (benchmark grid), per callback: calls, wall ms/call, CPU ms/call")
        for key in ("product", "product_jit", "textbook"):
            p = prof.get(key)
            if not p or "error" in p:
                if p:
                    L.append(f"  {key}: {p['error']}")
                continue
            cbs = ", ".join(
                f"{n} {c['calls']}×{c['ms_per_call_wall']:.2f}" + (f"/{c['ms_per_call_cpu']:.2f}" if "ms_per_call_cpu" in c else "") for n, c in p["callbacks"].items()
            )
            extra = ""
            if "ipopt_internal_cpu_s" in p:
                extra = f"; Ipopt internal (KKT etc.) {p['ipopt_internal_ms_per_iter_cpu']:.2f} ms/it CPU; transcribe {p['transcribe_s']:.2f} s, nlpsol {p['nlpsol_s']:.2f} s"
            L.append(f"  {key:<12s} it={p['iterations']}, {p['ms_per_iter_wall']:.2f} ms/it wall, {p['ms_per_iter_cpu']:.2f} ms/it CPU{extra}")
            L.append(f"               {cbs}")
            if "element_instructions" in p:
                L.append(f"               element Function instructions {p['element_instructions']} × {p['n_elements']} elements")
    sp = [p for p in data.get("scaling_profile", []) if "ms_per_iter_cpu" in p]
    if sp:
        L.append("")
        L.append(f"Per-iteration CPU over the first {data['meta']['config']['scaling_profile_iters']} iterations (product NLP, benchmark grid; Ipopt's timing table)")
        L.append(f"{'Ipopt options':<26s} {'N':>5s} {'it':>4s} {'ms/it CPU':>10s} {'evaluations':>12s} {'hess_l ms':>10s} {'jac_g ms':>9s} {'lin. algebra':>13s} {'regularised it':>15s}")
        for p in sp:
            it = max(1, p["iterations"])
            cb = p["callbacks"]
            opt = ", ".join(f"{k}={v}" for k, v in p.get("extra_ipopt", {}).items()) or "product's"
            L.append(
                f"{opt:<26s} {p['grid']['N']:>5d} {p['iterations']:>4d} {p['ms_per_iter_cpu']:>10.2f} {_fmt(p.get('function_evaluations_ms_per_iter_cpu'), '12.2f')} "
                f"{cb.get('hess_l', {}).get('cpu_s', math.nan) / it * MS_PER_S:>10.2f} {cb.get('jac_g', {}).get('cpu_s', math.nan) / it * MS_PER_S:>9.2f} "
                f"{_fmt(p.get('linear_algebra_ms_per_iter_cpu'), '13.2f')} {p['regularised_iterations']:>15d}"
            )
        by = {(bool(p.get("extra_ipopt")), p["grid"]["N"]): p for p in sp}
        ns = sorted({p["grid"]["N"] for p in sp})
        if len(ns) >= 2:
            lo, hi = ns[0], ns[-1]
            for what_if in (False, True):
                if (what_if, lo) in by and (what_if, hi) in by:
                    a, b = by[(what_if, lo)], by[(what_if, hi)]
                    L.append(
                        f"  N={hi}/N={lo} per iteration ({'what-if options' if what_if else 'product options'}): total {_ratio(b['ms_per_iter_cpu'], a['ms_per_iter_cpu']):.1f}x, "
                        f"evaluations {_ratio(b.get('function_evaluations_ms_per_iter_cpu', math.nan), a.get('function_evaluations_ms_per_iter_cpu', math.nan)):.1f}x, "
                        f"linear algebra {_ratio(b.get('linear_algebra_ms_per_iter_cpu', math.nan), a.get('linear_algebra_ms_per_iter_cpu', math.nan)):.1f}x"
                    )
    L.append("")
    for key, _, fmt in EXTRA_SECTIONS:
        if key in data:
            L.append("")
            L.extend(fmt(data[key]))
    L.append("")
    L.append("Targets (measured now; before = the old behaviour measured in the same run)")
    for t in data["targets"]:
        before = f" (before: {_fmt(t.get('before'), '.3g')} {t['unit']}, {t.get('before_what', '')})" if t.get("before") is not None else ""
        L.append(f"  [{'met' if t['met'] else 'MISSED'}] {t['target']}: {_fmt(t['measured'], '.3g')} {t['unit']}{before}")
        if t.get("limited_by") and not t["met"]:
            L.append(f"        limited by: {t['limited_by']}")
    return "\n".join(L) + "\n"


def _source_digests() -> dict[str, str]:
    """SHA-256 (first 12 hex digits) of each measured source file (the product may change
    between commits; this says which version was measured)."""
    root = FsPath(__file__).resolve().parent.parent
    out = {}
    for pkg in ("models", "ocp", "benchmarks"):
        for f in sorted((root / pkg).glob("*.py")):
            out[f"{pkg}/{f.name}"] = hashlib.sha256(f.read_bytes()).hexdigest()[:12]
    return out


def _git_head() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10, check=False).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def run(cfg: RunConfig, log: Any = print) -> dict[str, Any]:
    """Every section of the benchmark; the JSON-ready results."""
    bench = BENCHMARK
    ipopt = IpoptOptions(max_wall_time_s=cfg.solve_wall_cap_s)
    model = build_model(bench.params)
    data: dict[str, Any] = {
        "meta": {
            "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
            "quick": cfg.quick,
            "config": asdict(cfg),
            "casadi": ca.__version__,
            "python": platform.python_version(),
            "machine": platform.machine(),
            "cpu_count": os.cpu_count(),
            "loadavg_start": [round(v, 2) for v in os.getloadavg()],
            "git_head": _git_head(),
            "source_sha256": _source_digests(),
            "benchmark_problem": asdict(bench),
            "ipopt_options": asdict(ipopt),
            "textbook_max_iter": cfg.textbook_max_iter,
            "timing_notes": (
                "product solve_s is Solution.stats['wall_time_s'] (the Ipopt call), build_s is "
                "stats['build_time_s'] (transcribe + nlpsol); textbook solve_s is Ipopt's t_wall_total and "
                "build_s the Opti building plus nlpsol construction. nlp_eval_share = sum of t_wall_nlp_* / solve_s."
            ),
        }
    }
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
    for key, section, _ in EXTRA_SECTIONS:
        log(f"section {key}")
        data[key] = section(cfg, log)
    data["targets"] = check_targets(cfg, data)
    data["meta"]["loadavg_end"] = [round(v, 2) for v in os.getloadavg()]
    data["meta"]["total_run_s"] = time.perf_counter() - t0
    return data


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m benchmarks [--quick] [--out PATH]``;
    ``python -m benchmarks execution [...]`` runs :mod:`benchmarks.execution` instead."""
    rest = list(sys.argv[1:] if argv is None else argv)
    if rest[:1] == ["execution"]:
        from benchmarks.execution import main as execution_main

        return execution_main(rest[1:])
    ap = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny N (seconds; timings meaningless)")
    ap.add_argument("--out", default=None, help=f"JSON output (default {DEFAULT_OUT}; --quick writes nothing unless given)")
    ap.add_argument("--textbook-max-iter", type=int, default=None, help="Ipopt iteration cap of the textbook reference")
    ap.add_argument("--default-grid-warm", action="store_true", help="also run the warm starts on the product's default grid")
    ap.add_argument("--longrange", action="store_true", help="only the two-scale planner's benchmark (benchmarks/longrange.py)")
    args = ap.parse_args(argv)
    if args.longrange:
        from benchmarks import longrange

        return longrange.main([])
    cfg = QUICK if args.quick else RunConfig()
    if args.textbook_max_iter is not None:
        if args.textbook_max_iter < 1:
            raise ValueError(f"--textbook-max-iter must be positive, got {args.textbook_max_iter}")
        cfg = replace(cfg, textbook_max_iter=args.textbook_max_iter)
    if args.default_grid_warm:
        cfg = replace(cfg, default_grid_warm=True)
    data = run(cfg, log=lambda s: print(s, flush=True))
    from benchmarks import sweeps  # the sweep section: benchmarks/sweeps.py

    data["sweeps"] = sweeps.run(quick=cfg.quick, log=lambda s: print(s, flush=True))
    data["sweeps"]["report"] = sweeps.format_report(data["sweeps"])
    report = format_report(data)
    if not cfg.quick:  # the gait benchmarks (benchmarks/gaits.py; quick runs of it: python -m benchmarks.gaits --quick)
        from benchmarks import gaits as gait_benchmarks

        data["gaits"] = gait_benchmarks.run(log=lambda s: print(s, flush=True))
        report += gait_benchmarks.format_report(data["gaits"])
    print()
    print(report + "\n" + data["sweeps"]["report"], end="")
    out = args.out if args.out is not None else (None if cfg.quick else DEFAULT_OUT)
    if out is not None:
        data["report"] = report
        atomic_write_text(FsPath(out), to_json(data))
        print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
