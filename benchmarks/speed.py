"""Benchmarks of the speed work: a verified optimum from rest, the multi-level cascade at
large N, mesh refinement per scenario against the uniform default grid, fatrop against
Ipopt, and the cost per iteration from N = 100 to 1600 (a section of ``make bench``).

Every figure is measured in the run that reports it, the old behaviour beside the new one
(the product keeps the old paths as options: ``init="rest"``, no refinement, jit compiled
without the on-disk cache, Ipopt with MUMPS's automatic ordering), so before/after ratios
come from one machine in one run. "A fresh process" means the in-process memo of the
element Functions cleared first (``ocp.collocation.clear_element_cache``); "compiled" means
the on-disk cache of ``ocp.jit`` off, so gcc runs as on the first run on a machine.
Wall times are the figures the targets name; CPU times (``time.process_time``, this process
only: gcc children not included) beside them, for loaded machines.
"""

from __future__ import annotations

import contextlib
import math
import os
import statistics
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from typing import Any

import casadi as ca

from benchmarks.core import MS_PER_S, fmt, timed
from benchmarks.problem import BENCHMARK, BenchmarkProblem
from models.swimmer import build_model
from ocp import cascade, fatrop
from ocp.collocation import Grid, clear_element_cache, transcribe
from ocp.jit import CACHE_ENV
from ocp.solution import Solution
from ocp.solver import IpoptOptions, rest_guess, solve
from scenarios.regression import pinned_settings
from scenarios.registry import registry

AMD_ORDERING: int = 0
"""MUMPS's pivot order for AMD (Ipopt's mumps_pivot_order)."""
SAME_OPTIMUM_RTOL: float = 1e-6
"""Two objectives closer than this (relative) are the same local optimum."""
VERIFIED_TOL_ELL: float = 1e-3
"""The verified-from-rest target's re-simulation tolerance (units ℓ), the verdict's default."""


@dataclass(frozen=True)
class SpeedConfig:
    """What the speed section measures.

    Attributes:
        verified_N: N of the verified-from-rest target (the benchmark problem).
        verified_repeats: repeats of each verified-from-rest variant (the median is kept).
        verified_again: also time each variant again in the same process (memo warm).
        cascade_N: N of the cascade target (the benchmark grid, init="auto").
        cascade_amd: also run the cascade with MUMPS's AMD ordering.
        regression_cascade: cascade against rest on every regression scenario.
        refine_cases: "benchmark" and scenario names of the refinement comparison.
        refine_coarse: also refine from one element per interval.
        fatrop_N: N of the fatrop/Ipopt comparison from rest (benchmark grid, jit).
        per_iter_N: N of the per-iteration profile (first ``per_iter_iters`` iterations).
        per_iter_iters: iterations of that profile.
        per_iter_fatrop: include fatrop in the per-iteration profile (its set-up at
            N = 1600 is about a minute).
        refine_benchmark_N: N of the benchmark case of the refinement comparison.
        jit: compile the element Functions where the product would (off for the test
            suite's quick run: compiling takes seconds).
        quick: tiny sizes for the test suite.
    """

    verified_N: int = 100
    verified_repeats: int = 3
    verified_again: bool = True
    cascade_N: int = 1600
    cascade_amd: bool = True
    regression_cascade: bool = True
    refine_cases: tuple[str, ...] = ("benchmark", "bad_line", "circle", "complex", "line", "point_to_point", "rescue_line")
    refine_coarse: bool = True
    fatrop_N: tuple[int, ...] = (100, 400)
    per_iter_N: tuple[int, ...] = (100, 1600)
    per_iter_iters: int = 15
    per_iter_fatrop: bool = True
    refine_benchmark_N: int = 100
    jit: bool = True
    quick: bool = False


QUICK_SPEED = SpeedConfig(
    verified_N=8,
    verified_repeats=1,
    verified_again=False,
    cascade_N=40,
    cascade_amd=True,
    regression_cascade=False,
    refine_cases=("benchmark",),
    refine_coarse=False,
    fatrop_N=(8,),
    per_iter_N=(8, 16),
    per_iter_iters=5,
    per_iter_fatrop=True,
    refine_benchmark_N=8,
    jit=False,
    quick=True,
)
"""The speed section of ``--quick``."""


@contextlib.contextmanager
def _jit_cache_off() -> Iterator[None]:
    """The on-disk compile cache off for the duration (gcc runs as on a first run)."""
    old = os.environ.get(CACHE_ENV)
    os.environ[CACHE_ENV] = "off"
    try:
        yield
    finally:
        if old is None:
            del os.environ[CACHE_ENV]
        else:
            os.environ[CACHE_ENV] = old


def _row(label: str, sol: Solution, wall: float, cpu: float, **extra: Any) -> dict[str, Any]:
    st = sol.stats
    rf = st.get("refine")
    out = {
        "label": label,
        "status": sol.status,
        "success": bool(sol.success),
        "verified": bool(sol.verified),
        "verdict": sol.verdict,
        "objective": st.get("objective"),
        "iterations": st.get("iterations"),
        "iterations_all": st.get("iterations_all_rounds", (st.get("iterations") or 0) + (st.get("init_iterations") or 0)),
        "n_variables": st.get("n_variables"),
        "n_elements": st.get("grid", {}).get("n_elements"),
        "resim_error_ell": st.get("resim_error_ell"),
        "wall_s": wall,
        "cpu_s": cpu,
        "build_s": st.get("build_time_s"),
        "solve_s": st.get("wall_time_s"),
        "jit": st.get("jit"),
        "solver": st.get("solver"),
        "init": st.get("init"),
    }
    if rf is not None:
        out["refine_rounds"] = [{k: r.get(k) for k in ("n_elements", "iterations", "resim_error_um", "objective")} for r in rf["rounds"]]
        out["refine_reason"] = rf["reason"]
    if "cascade" in st:
        out["cascade"] = st["cascade"]
    out.update(extra)
    return out


# ---- a verified optimum from rest ---------------------------------------------------------
def run_verified_from_rest(cfg: SpeedConfig, bench: BenchmarkProblem, log: Any) -> list[dict[str, Any]]:
    """Build + solve + verdict of the benchmark problem from rest, to a plan whose
    re-simulated error is ≤ 1e-3 ℓ: the product's uniform default grid before (jit
    compiled, no cache: what a first run does) and now (jit loaded from the cache), and
    refinement from the default grid (the command line's path) and from one element per
    interval; each from a fresh process (memo cleared) and again in the same process."""
    prob = bench.problem()
    tol_um = VERIFIED_TOL_ELL * prob.params.length_um
    N = cfg.verified_N
    default = Grid(N=N)
    one = Grid(N=N, elements=1)
    jit: bool | str = "auto" if cfg.jit else False
    variants: list[tuple[str, Callable[[], Solution], bool]] = []
    if cfg.jit:
        # the compiled element Functions are put in the on-disk cache once, beforehand
        solve(prob, default, init="rest", jit=True, verdict=False, ipopt=IpoptOptions(max_iter=1))
        variants.append(("default grid, rest, jit compiled (no cache): the old path", lambda: solve(prob, default, init="rest", jit=True), True))
    variants += [
        ("default grid, rest, jit from the cache", lambda: solve(prob, default, init="rest", jit=jit), False),
        ("refine from the default grid (command line)", lambda: solve(prob, default, init="rest", refine=tol_um, jit=jit), False),
        ("refine from one element per interval", lambda: solve(prob, one, init="rest", refine=tol_um, jit=jit), False),
    ]
    rows = []
    for label, fn, cache_off in variants:
        for fresh in (True, False) if cfg.verified_again else (True,):
            walls, cpus, sol = [], [], None
            for _ in range(cfg.verified_repeats):
                if fresh:
                    clear_element_cache()
                ctx = _jit_cache_off() if cache_off else contextlib.nullcontext()
                with ctx:
                    sol, w, c = timed(fn)
                walls.append(w)
                cpus.append(c)
            assert sol is not None
            row = _row(label, sol, statistics.median(walls), statistics.median(cpus), fresh_process=fresh,
                       walls_s=walls, cpus_s=cpus, N=N)
            rows.append(row)
            log(f"  verified-from-rest {label:<52s} {'fresh' if fresh else 'again'}: {row['wall_s']:.2f} s wall, "
                f"{row['cpu_s']:.2f} s CPU, {row['n_variables']} variables, resim {row['resim_error_ell']:.2e} l, {sol.verdict}")
    return rows


# ---- the cascade at large N -------------------------------------------------------------
def run_cascade(cfg: SpeedConfig, bench: BenchmarkProblem, log: Any) -> list[dict[str, Any]]:
    """solve(init="auto") at cascade_N on the benchmark grid (the cascade), with Ipopt's
    options and with MUMPS's AMD ordering: levels, iterations, objective, wall."""
    prob = bench.problem()
    grid = bench.grid(cfg.cascade_N, 1)
    rows = []
    variants = [("cascade (init='auto')", IpoptOptions())]
    if cfg.cascade_amd:
        variants.append(("cascade, MUMPS AMD ordering", IpoptOptions(mumps_pivot_order=AMD_ORDERING)))
    init = "auto" if cfg.cascade_N >= cascade.AUTO_N else "cascade"
    for label, ip in variants:
        sol, wall, cpu = timed(lambda: solve(prob, grid, init=init, ipopt=ip, jit="auto" if cfg.jit else False))
        row = _row(label, sol, wall, cpu, N=cfg.cascade_N, mumps_pivot_order=ip.mumps_pivot_order)
        for lv in row.get("cascade", []):
            lv["ms_per_iter_wall"] = (lv["solve_time_s"] or math.nan) / max(1, lv["iterations"] or 0) * MS_PER_S
        rows.append(row)
        log(f"  {label}: N={cfg.cascade_N} {sol.status} {row['wall_s']:.1f} s wall ({row['cpu_s']:.1f} s CPU), J={row['objective']:.10f}, "
            f"levels " + ", ".join(f"{lv['N']}:{lv['iterations']}" for lv in row.get("cascade", [])))
    return rows


def run_cascade_vs_rest(log: Any) -> list[dict[str, Any]]:
    """Cascade and rest start on every regression scenario (its pinned grid): objective,
    iterations (all levels), CPU."""
    rows = []
    for name, sc in registry().items():
        model = build_model(sc.params)
        for mode, st in pinned_settings(sc).items():
            prob = sc.problem(st, model=model)
            out: dict[str, Any] = {"scenario": name, "mode": mode, "N": st.grid.N, "scenario_init": st.start()}
            for init in ("rest", "cascade"):
                sol, wall, cpu = timed(lambda: solve(prob, st.grid, init=init, ipopt=sc.ipopt(st), verdict=False))
                out[init] = _row(init, sol, wall, cpu)
            jr, jc = out["rest"]["objective"], out["cascade"]["objective"]
            out["cascade_rel_to_rest"] = (jc - jr) / abs(jr) if out["cascade"]["success"] and out["rest"]["success"] else math.nan
            rows.append(out)
            log(f"  cascade vs rest {name:<16s} rest J={jr:.8g} ({out['rest']['iterations_all']} it) cascade J={jc:.8g} "
                f"({out['cascade']['iterations_all']} it, {out['cascade']['status']}): {out['cascade_rel_to_rest']:+.2e}")
    return rows


# ---- refinement per scenario --------------------------------------------------------------
def _case(name: str, benchmark_N: int) -> tuple[Any, Grid, Any, Any]:
    """(problem, its grid, its start, its Ipopt options) of a refinement case."""
    if name == "benchmark":
        return BENCHMARK.problem(), Grid(N=benchmark_N), "rest", IpoptOptions()
    sc = registry()[name]
    model = build_model(sc.params)
    return sc.problem(sc.ocp, model=model), sc.ocp.grid, sc.ocp.start(), sc.ipopt(sc.ocp)


def run_refinement(cfg: SpeedConfig, log: Any) -> list[dict[str, Any]]:
    """Per case, its uniform grid (the scenario's own; Grid(N) for the benchmark) against
    refinement from it (the command line's default) and from one element per interval:
    variables, time, re-simulated error, verdict. On cases whose own grid is not the
    product's default Grid (bad_line), that uniform default too."""
    rows = []
    for name in cfg.refine_cases:
        prob, grid, init, ip = _case(name, cfg.refine_benchmark_N)
        tol_um = prob.resim_tolerance_um
        plans: list[tuple[str, Grid, float | None]] = [("uniform (own grid)", grid, None), ("refined from its grid", grid, tol_um)]
        default = Grid(N=grid.N)
        if default != grid:
            plans.append(("uniform product default Grid(N)", default, None))
        if cfg.refine_coarse:
            plans.append(("refined from one element", Grid(N=grid.N, degree=grid.degree, scheme=grid.scheme, elements=1), tol_um))
        for label, g, tol in plans:
            sol, wall, cpu = timed(lambda: solve(prob, g, init=init, ipopt=ip, refine=tol, fallback=True, jit="auto" if cfg.jit else False))
            row = _row(label, sol, wall, cpu, case=name, start_grid=g.to_dict())
            rows.append(row)
            log(f"  refine {name:<15s} {label:<32s} {sol.status} verified={sol.verified} n_w={row['n_variables']} "
                f"{row['wall_s']:.1f} s ({row['cpu_s']:.1f} CPU) resim {row['resim_error_ell']:.2e} l J={row['objective']:.8g}")
    return rows


# ---- fatrop ---------------------------------------------------------------------------
def run_fatrop(cfg: SpeedConfig, bench: BenchmarkProblem, log: Any) -> list[dict[str, Any]]:
    """From rest on the benchmark grid (jit): Ipopt, Ipopt with AMD, fatrop; set-up, iterations,
    objective, wall and CPU."""
    prob = bench.problem()
    rows = []
    for N in cfg.fatrop_N:
        grid = bench.grid(N, 1)
        for label, kw in (("ipopt", {}), ("ipopt, AMD", {"ipopt": IpoptOptions(mumps_pivot_order=AMD_ORDERING)}), ("fatrop", {"solver": "fatrop"})):
            sol, wall, cpu = timed(lambda: solve(prob, grid, init="rest", jit=cfg.jit, **kw))
            row = _row(label, sol, wall, cpu, N=N)
            row["ms_per_iter_wall"] = (row["solve_s"] or math.nan) / max(1, row["iterations"] or 0) * MS_PER_S
            rows.append(row)
            log(f"  fatrop/ipopt N={N:5d} {label:<11s} {sol.status} it={row['iterations']} J={row['objective']:.10f} "
                f"build {row['build_s']:.2f} s solve {row['solve_s']:.2f} s ({row['ms_per_iter_wall']:.1f} ms/it) total {row['wall_s']:.2f} s")
    return rows


# ---- cost per iteration ---------------------------------------------------------------------
def _first_iterations(prob: Any, grid: Grid, iters: int, solver: str, ordering: int, jit: bool) -> dict[str, Any]:
    """CPU per iteration over the first ``iters`` iterations from rest (jit), set-up apart."""
    order = "stage" if solver == "fatrop" else "canonical"
    c0 = time.process_time()
    tr = transcribe(prob, grid, jit=jit, order=order)
    if solver == "fatrop":
        S = fatrop.build(tr, replace(fatrop.FatropOptions(), max_iter=iters))
    else:
        ip = replace(IpoptOptions(), max_iter=iters, mumps_pivot_order=ordering)
        S = ca.nlpsol("per_iter", "ipopt", tr.nlp, {**ip.nlpsol_options(), **tr.derivatives})
    setup = time.process_time() - c0
    c1, w1 = time.process_time(), time.perf_counter()
    S(x0=rest_guess(tr), lbx=tr.lbx, ubx=tr.ubx, lbg=tr.lbg, ubg=tr.ubg)
    cpu, wall = time.process_time() - c1, time.perf_counter() - w1
    st = S.stats()
    it = max(1, int(st.get("iter_count", iters)))
    ev = sum(float(v) for k, v in st.items() if k.startswith("t_proc_nlp_"))
    return {
        "N": grid.N, "solver": solver, "mumps_pivot_order": ordering if solver == "ipopt" else None, "iterations": it,
        "setup_cpu_s": setup, "cpu_s": cpu, "wall_s": wall, "ms_per_iter_cpu": cpu / it * MS_PER_S,
        "evaluations_ms_per_iter_cpu": ev / it * MS_PER_S, "rest_ms_per_iter_cpu": (cpu - ev) / it * MS_PER_S,
    }


def run_per_iteration(cfg: SpeedConfig, bench: BenchmarkProblem, log: Any) -> list[dict[str, Any]]:
    """Per-iteration CPU at each per_iter_N: Ipopt (automatic and AMD ordering) and fatrop, jit."""
    prob = bench.problem()
    rows = []
    variants = [("ipopt", 7), ("ipopt", AMD_ORDERING)] + ([("fatrop", 7)] if cfg.per_iter_fatrop else [])
    for solver, ordering in variants:
        for N in cfg.per_iter_N:
            r = _first_iterations(prob, bench.grid(N, 1), cfg.per_iter_iters, solver, ordering, cfg.jit)
            rows.append(r)
            log(f"  per-iteration {solver:<6s} order {ordering} N={N:5d}: {r['ms_per_iter_cpu']:.1f} ms/it CPU "
                f"({r['evaluations_ms_per_iter_cpu']:.1f} evaluations), set-up {r['setup_cpu_s']:.2f} s CPU")
    return rows


def run(cfg: SpeedConfig, log: Any = print) -> dict[str, Any]:
    """Every part of the speed section."""
    bench = BENCHMARK
    out: dict[str, Any] = {"config": cfg.__dict__.copy()}
    log("speed: verified optimum from rest")
    out["verified_from_rest"] = run_verified_from_rest(cfg, bench, log)
    log(f"speed: cascade at N={cfg.cascade_N}")
    out["cascade"] = run_cascade(cfg, bench, log)
    if cfg.regression_cascade:
        log("speed: cascade against rest on the regression scenarios")
        out["cascade_vs_rest"] = run_cascade_vs_rest(log)
    log("speed: mesh refinement per scenario")
    out["refinement"] = run_refinement(cfg, log)
    log("speed: fatrop against Ipopt")
    out["fatrop"] = run_fatrop(cfg, bench, log)
    log("speed: cost per iteration")
    out["per_iteration"] = run_per_iteration(cfg, bench, log)
    return out


# ---- report ---------------------------------------------------------------------------------
def format_lines(sp: dict[str, Any]) -> list[str]:
    """The speed section's tables."""
    L: list[str] = []
    L.append("Verified optimum from rest (benchmark problem; wall = the whole solve() call: build, solve, verdict; median of repeats)")
    L.append(f"{'variant':<54s} {'process':<7s} {'wall s':>7s} {'CPU s':>7s} {'n_w':>6s} {'it':>5s} {'resim ℓ':>9s} {'objective':>13s}  verdict")
    for r in sp.get("verified_from_rest", []):
        L.append(f"{r['label']:<54s} {'fresh' if r['fresh_process'] else 'again':<7s} {fmt(r['wall_s'], '7.2f')} {fmt(r['cpu_s'], '7.2f')} "
                 f"{fmt(r['n_variables'], '6d')} {fmt(r['iterations_all'], '5d')} {fmt(r['resim_error_ell'], '9.2e')} {fmt(r['objective'], '13.8f')}  {r['verdict']}")
    L.append("")
    L.append("Cascade at large N (benchmark grid, init='auto'): levels N:iterations (ms/it wall)")
    for r in sp.get("cascade", []):
        lv = ", ".join(f"{x['N']}:{x['iterations']} ({fmt(x.get('ms_per_iter_wall'), '.0f')})" for x in r.get("cascade", []))
        L.append(f"  {r['label']:<30s} {r['status']} {fmt(r['wall_s'], '.1f')} s wall ({fmt(r['cpu_s'], '.1f')} s CPU), J = {fmt(r['objective'], '.10f')}, {r['verdict']}")
        L.append(f"      {lv}")
    if sp.get("cascade_vs_rest"):
        L.append("")
        L.append("Cascade against a rest start on the regression scenarios (pinned grids): objective, iterations of all levels, CPU s")
        L.append(f"{'scenario':<16s} {'N':>4s} {'J rest':>14s} {'it':>5s} {'CPU':>6s} {'J cascade':>14s} {'it':>5s} {'CPU':>6s} {'cascade/rest-1':>15s}  cascade status")
        for r in sp["cascade_vs_rest"]:
            a, b = r["rest"], r["cascade"]
            L.append(f"{r['scenario']:<16s} {r['N']:>4d} {fmt(a['objective'], '14.8g')} {fmt(a['iterations_all'], '5d')} {fmt(a['cpu_s'], '6.1f')} "
                     f"{fmt(b['objective'], '14.8g')} {fmt(b['iterations_all'], '5d')} {fmt(b['cpu_s'], '6.1f')} {fmt(r['cascade_rel_to_rest'], '+15.2e')}  {b['status']}")
    L.append("")
    L.append("Mesh refinement by re-simulation (tol 1e-3 ℓ) against the uniform grid, each case's own N, mode and start")
    L.append(f"{'case':<15s} {'grid':<32s} {'n_w':>6s} {'elements':>8s} {'wall s':>7s} {'CPU s':>6s} {'it':>5s} {'resim ℓ':>9s} {'objective':>13s} {'verified':>8s}  rounds (elements:it)")
    for r in sp.get("refinement", []):
        rounds = " ".join(f"{x['n_elements']}:{x['iterations']}" for x in r.get("refine_rounds", []))
        L.append(f"{r['case']:<15s} {r['label']:<32s} {fmt(r['n_variables'], '6d')} {fmt(r['n_elements'], '8d')} {fmt(r['wall_s'], '7.1f')} {fmt(r['cpu_s'], '6.1f')} "
                 f"{fmt(r['iterations_all'], '5d')} {fmt(r['resim_error_ell'], '9.2e')} {fmt(r['objective'], '13.8g')} {str(r['verified']):>8s}  {rounds}")
    L.append("")
    L.append("fatrop against Ipopt from rest (benchmark grid, jit)")
    L.append(f"{'N':>5s} {'solver':<11s} {'it':>5s} {'objective':>15s} {'build s':>8s} {'solve s':>8s} {'ms/it':>7s} {'wall s':>7s}  status")
    for r in sp.get("fatrop", []):
        L.append(f"{r['N']:>5d} {r['label']:<11s} {fmt(r['iterations'], '5d')} {fmt(r['objective'], '15.10f')} {fmt(r['build_s'], '8.2f')} {fmt(r['solve_s'], '8.2f')} "
                 f"{fmt(r['ms_per_iter_wall'], '7.1f')} {fmt(r['wall_s'], '7.2f')}  {r['status']}")
    L.append("")
    L.append("Cost per iteration, first iterations from rest (benchmark grid, jit; CPU)")
    L.append(f"{'solver':<8s} {'ordering':>8s} {'N':>5s} {'ms/it':>8s} {'eval ms/it':>10s} {'rest ms/it':>10s} {'set-up s':>9s}")
    for r in sp.get("per_iteration", []):
        L.append(f"{r['solver']:<8s} {fmt(r['mumps_pivot_order'], '8d')} {r['N']:>5d} {fmt(r['ms_per_iter_cpu'], '8.1f')} {fmt(r['evaluations_ms_per_iter_cpu'], '10.1f')} "
                 f"{fmt(r['rest_ms_per_iter_cpu'], '10.1f')} {fmt(r['setup_cpu_s'], '9.2f')}")
    return L


__all__ = ["QUICK_SPEED", "SpeedConfig", "format_lines", "run"]
