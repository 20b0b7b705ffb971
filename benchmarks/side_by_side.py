"""The solver section's solves as table rows, and the product against the textbook side by side.

A row is one solve of the benchmark problem (:mod:`benchmarks.problem`): the product through
the public ``ocp.solver.solve`` or the textbook reference (:mod:`benchmarks.textbook`), with its
status, iterations, objective, re-simulated error, build and solve times and their split into
NLP callbacks and Ipopt's own work (s).
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any

import numpy as np

from benchmarks import textbook
from benchmarks.config import RunConfig
from benchmarks.core import MS_PER_S, Log, per_iter, ratio
from benchmarks.problem import BenchmarkProblem
from models.swimmer import SwimmerModel
from ocp.collocation import Grid
from ocp.problem import Problem
from ocp.solution import Solution
from ocp.solver import IpoptOptions, solve

SAME_OPTIMUM_RTOL: float = 1e-6
"""Relative objective agreement expected when both formulations reach the same local optimum."""

Variant = tuple[int | None, bool, str]
"""A product variant side by side: (elements per interval, None for the default grid; jit; solver)."""


def grid_label(grid: Grid) -> str:
    """The grid as the tables name it."""
    if grid.elements == 1:
        return "benchmark grid (elements=1)"
    return f"product default grid (elements={grid.elements}, grading={grid.grading:g})"


def grid_dict(grid: Grid) -> dict[str, Any]:
    """The grid as the result files record it."""
    return {"N": grid.N, "degree": grid.degree, "scheme": grid.scheme, "elements": grid.elements, "grading": grid.grading}



def product_row(problem: Problem, grid: Grid, ipopt: IpoptOptions, init: str = "rest", case: str = "benchmark", jit: bool = False,
                 solver: str = "ipopt") -> tuple[dict[str, Any], Solution | None]:
    """One product solve through the public ``ocp.solver.solve``, as a table row."""
    label = grid_label(grid) + (" + jit" if jit else "") + (f" + {solver}" if solver != "ipopt" else "")
    row: dict[str, Any] = {"method": "product", "case": case, "grid_label": label, "grid": grid_dict(grid), "init": init, "jit": jit,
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
            "s_per_iter": per_iter(solve_s, it),
            "nlp_eval_s": fg,
            "nlp_eval_share": ratio(fg, solve_s),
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


def textbook_row(bench: BenchmarkProblem, N: int, opts: dict[str, Any], model: SwimmerModel, initial: textbook.Initial | None = None) -> tuple[dict[str, Any], textbook.TextbookResult | None]:
    """One textbook solve (from rest, or from ``initial``), as a table row."""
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
            "s_per_iter": per_iter(r.solve_time_s, r.iterations),
            "nlp_eval_s": r.t_wall_nlp_fg,
            "nlp_eval_share": ratio(r.t_wall_nlp_fg, r.solve_time_s),
            "ipopt_internal_s": r.solve_time_s - r.t_wall_nlp_fg,
            "t_wall_nlp": r.t_wall_nlp,
            "n_call": r.n_call,
            "n_variables": r.n_variables,
            "n_constraints": r.n_constraints,
        }
    )
    return row, r


def initial_from_solution(sol: Solution, bench: BenchmarkProblem) -> textbook.Initial | None:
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


def best(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The repeat with the least wall time per iteration, with every repeat's figure."""
    timed = [r for r in rows if "s_per_iter" in r and math.isfinite(r["s_per_iter"])]
    if not timed:
        return rows[-1]
    row = dict(min(timed, key=lambda r: r["s_per_iter"]))
    row["repeats"] = len(rows)
    row["repeats_s_per_iter"] = [r.get("s_per_iter") for r in rows]
    row["repeats_solve_s"] = [r.get("solve_s") for r in rows]
    return row



def _variants(cfg: RunConfig) -> list[Variant]:
    """The product's variants side by side: benchmark and default grid, with jit, with fatrop."""
    variants: list[Variant] = [(1, False, "ipopt"), (None, False, "ipopt")]
    variants += [(1, True, "ipopt")] if cfg.side_by_side_jit else []
    variants += [(1, True, "fatrop")] if cfg.side_by_side_fatrop else []
    return variants


def _repeats(cfg: RunConfig, bench: BenchmarkProblem, ipopt: IpoptOptions, opts: dict[str, Any], model: SwimmerModel, N: int,
             log: Log) -> tuple[list[dict[str, Any]], dict[Variant, list[dict[str, Any]]], Solution | None, textbook.TextbookResult | None]:
    """Every product variant and the textbook at one N, interleaved, ``cfg.repeats`` times:
    (textbook rows, product rows per variant, the last benchmark-grid product solution, the
    last textbook result)."""
    problem = bench.problem()
    variants = _variants(cfg)
    runs_p: dict[Variant, list[dict[str, Any]]] = {v: [] for v in variants}
    runs_t: list[dict[str, Any]] = []
    sol_el1: Solution | None = None
    res: textbook.TextbookResult | None = None
    for rep in range(cfg.repeats):
        for el, jit, solver in variants:
            prow, sol = product_row(problem, bench.grid(N, el), ipopt, jit=jit, solver=solver)
            runs_p[(el, jit, solver)].append(prow)
            if el == 1 and not jit and sol is not None:
                sol_el1 = sol
        trow, tres = textbook_row(bench, N, opts, model)
        runs_t.append(trow)
        res = tres if tres is not None else res
        log(
            f"  N={N:5d} repeat {rep + 1}/{cfg.repeats}: textbook {trow.get('status')} it={trow.get('iterations')} "
            f"{trow.get('s_per_iter', math.nan) * MS_PER_S:.1f} ms/it; product "
            + ", ".join(f"{runs_p[v][-1]['grid_label']}: {runs_p[v][-1].get('s_per_iter', math.nan) * MS_PER_S:.1f} ms/it" for v in variants)
        )
    return runs_t, runs_p, sol_el1, res


def _comparison_row(N: int, prow: dict[str, Any], row: dict[str, Any]) -> dict[str, Any]:
    """Product row against textbook row at one N: objectives, iterations, time ratios."""
    return {
        "N": N,
        "product_grid": prow["grid_label"],
        "product_objective": prow["objective"],
        "textbook_objective": row.get("objective", math.nan),
        "product_resim_error_ell": prow["resim_error_ell"],
        "textbook_resim_error_ell": row.get("resim_error_ell", math.nan),
        "product_iterations": prow["iterations"],
        "textbook_iterations": row.get("iterations", -1),
        "ratio_time_per_iter": ratio(prow["s_per_iter"], row.get("s_per_iter", math.nan)),
        "ratio_solve_time": ratio(prow["solve_s"], row.get("solve_s", math.nan)),
        "speedup_per_iter": ratio(row.get("s_per_iter", math.nan), prow["s_per_iter"]),
        "speedup_solve": ratio(row.get("solve_s", math.nan), prow["solve_s"]),
        "same_discretisation": prow["grid"]["elements"] == 1,
        "product_jit": bool(prow.get("jit")),
        "product_solver": prow.get("solver", "ipopt"),
    }


def _cpu_ratios(cmp: dict[str, Any], hz: dict[str, Any] | None, row: dict[str, Any]) -> None:
    """CPU-time ratios into ``cmp``: the product's NLP timed by CasADi's record (``hz``, the
    harness on the benchmark grid) against the textbook's Ipopt t_proc_total."""
    if not (cmp["same_discretisation"] and not cmp["product_jit"] and hz is not None and "t_proc_total" in hz and "solve_cpu_s" in row):
        return
    cpu_it_p = per_iter(hz["t_proc_total"], hz["iterations"])
    cpu_it_t = per_iter(row["solve_cpu_s"], row["iterations"])
    cmp["cpu_ratio_time_per_iter"] = ratio(cpu_it_p, cpu_it_t)
    cmp["cpu_ratio_solve_time"] = ratio(hz["t_proc_total"], row["solve_cpu_s"])
    cmp["cpu_speedup_per_iter"] = ratio(cpu_it_t, cpu_it_p)
    cmp["cpu_speedup_solve"] = ratio(row["solve_cpu_s"], hz["t_proc_total"])


def _same_optimum(cmp: dict[str, Any], bench: BenchmarkProblem, sol_el1: Solution, res: textbook.TextbookResult,
                  opts: dict[str, Any], model: SwimmerModel, log: Log) -> None:
    """The fields' largest difference and whether both reached the same optimum, into ``cmp``;
    when not, which local optimum is which: the textbook started at the product's optimum."""
    H_p = np.asarray(sol_el1.stats["H_control_mT"], dtype=float) / bench.params.scales.field_mT
    cmp["max_field_diff_H0"] = float(np.max(np.abs(H_p - res.H)))
    cmp["agree_1e-6"] = bool(cmp["objective_rel_diff"] <= SAME_OPTIMUM_RTOL)
    if cmp["agree_1e-6"]:
        return
    init = initial_from_solution(sol_el1, bench)
    if init is None:
        return
    N, jp = cmp["N"], cmp["product_objective"]
    xrow, _ = textbook_row(bench, N, opts, model, init)
    cmp["textbook_from_product_optimum"] = {k: xrow.get(k) for k in ("status", "iterations", "objective", "resim_error_ell", "solve_s")}
    jx = xrow.get("objective", math.nan)
    cmp["textbook_from_product_optimum"]["rel_diff_to_product"] = abs(jx - jp) / abs(jp) if math.isfinite(jx) else math.nan
    log(f"    N={N}: objectives differ by {cmp['objective_rel_diff']:.2e}; textbook from the product's optimum: J={jx:.10g} in {xrow.get('iterations')} it")


def run_side_by_side(
    cfg: RunConfig,
    bench: BenchmarkProblem,
    ipopt: IpoptOptions,
    model: SwimmerModel,
    harness: dict[int, dict[str, Any]],
    log: Log,
) -> tuple[list[dict[str, Any]], list[dict[str, Any]], list[dict[str, Any]]]:
    """Product and textbook at each textbook N, interleaved and repeated (best of
    ``cfg.repeats`` by wall time per iteration, so that both see the same machine load);
    the ratios and the check that both reach the same optimum.

    Wall-time ratios use the product's ``solve``; CPU-time ratios (less sensitive to other
    load on the machine) use the product's NLP measured with CasADi's timing record
    (``harness``, benchmark grid) against the textbook's Ipopt t_proc_total.

    Returns (textbook rows, product rows, comparison rows)."""
    opts = replace(ipopt, max_iter=cfg.textbook_max_iter).nlpsol_options()["ipopt"]
    t_rows, p_rows, comparison = [], [], []
    for N in cfg.textbook_N:
        runs_t, runs_p, sol_el1, res = _repeats(cfg, bench, ipopt, opts, model, N, log)
        row = best(runs_t)
        t_rows.append(row)
        for v in runs_p:
            prow = best(runs_p[v])
            p_rows.append(prow)
            if "solve_s" not in prow:
                continue
            cmp = _comparison_row(N, prow, row)
            _cpu_ratios(cmp, harness.get(N), row)
            jp, jt = cmp["product_objective"], cmp["textbook_objective"]
            cmp["objective_rel_diff"] = abs(jp - jt) / abs(jp) if math.isfinite(jp) and math.isfinite(jt) and jp else math.nan
            if cmp["same_discretisation"] and not cmp["product_jit"] and res is not None and sol_el1 is not None:
                _same_optimum(cmp, bench, sol_el1, res, opts, model, log)
            comparison.append(cmp)
    return t_rows, p_rows, comparison


__all__ = ["SAME_OPTIMUM_RTOL", "best", "grid_dict", "grid_label", "initial_from_solution", "product_row", "run_side_by_side", "textbook_row"]
