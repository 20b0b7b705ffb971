"""Where the solver section's time goes: the product's NLP solved with CasADi's timing record and
Ipopt's timing table (per callback, wall and CPU; linear algebra against function
evaluations), at the textbook N, at the profile N (with and without jit), and over the first
iterations at small and large N (with a what-if of Ipopt options the product does not set).
"""

from __future__ import annotations

import math
import os
import re
import tempfile
import time
from dataclasses import replace
from pathlib import Path as FsPath
from typing import Any

import casadi as ca
import numpy as np

from benchmarks.config import RunConfig
from benchmarks.core import MS_PER_S, Log
from benchmarks.problem import BenchmarkProblem
from benchmarks.side_by_side import grid_dict
from ocp.collocation import Grid, transcribe
from ocp.problem import Problem
from ocp.solver import IpoptOptions
from ocp.judge import deviation_um, resimulate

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
        "grid": grid_dict(grid),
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


def run_harness(cfg: RunConfig, bench: BenchmarkProblem, ipopt: IpoptOptions, log: Log) -> tuple[dict[int, dict[str, Any]], dict[str, Any] | None]:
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


def run_scaling_profile(cfg: RunConfig, bench: BenchmarkProblem, ipopt: IpoptOptions, log: Log) -> list[dict[str, Any]]:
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


__all__ = ["WHAT_IF_IPOPT", "run_harness", "run_profile", "run_scaling_profile"]
