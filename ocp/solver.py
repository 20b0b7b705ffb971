"""Solve a :class:`ocp.problem.Problem` with Ipopt on a collocation grid, and judge the
result by re-simulating its fields (:mod:`ocp.verdict`).

``solve`` returns a :class:`ocp.solution.Solution` (method "ocp", piecewise-constant
fields) whatever Ipopt reports. The solver decides ``status`` and ``success`` once
(:func:`ipopt_outcome`): success for "Solve_Succeeded" and "Solved_To_Acceptable_Level"
(``ACCEPTED_STATUSES``); on failure the Solution carries the last iterate, ``status`` is
Ipopt's return status and ``stats["hint"]`` says what to try (``FAILURE_HINTS``, with a
number where a field bound is the likely cause). Then the verdict decides ``verified``:
success is not enough (see :func:`ocp.judge.judge`).

A failed warm start can fall back (``fallback=True``): the other starts of INIT_KINDS are
tried in turn on the same transcription, and ``stats["init"]`` names the start that won.

Ctrl-C (SIGINT) or SIGTERM is a stop request (:mod:`ocp.interrupts`): during Ipopt it is
honoured at the next iteration (:mod:`ocp.nlp`'s callback), and ``solve`` returns the last
iterate with status ``"interrupted"`` (Ipopt's own status, "User_Requested_Stop", stays in
``stats["return_status"]``); it is never judged, and no other start is tried after it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import MISSING, dataclass, field, fields, replace
from typing import Any

import casadi as ca
import numpy as np

from ocp import cascade, fatrop, refine as refinement, warmstart
from ocp.collocation import Grid, Transcription, element_functions_cached, transcribe
from ocp.diagnosis import Violation, relaxations, summarise, violations
from ocp.interrupts import check_stop, stop_on_signals
from ocp.guesses import explicit_guess, guess_from_solution, rest_guess
from ocp.hints import (
    FAILURE_HINTS,
    FIELD_BOUND_STATUSES,
    GENERIC_HINT,
    INTERRUPTED_HINT,
    Outcome,
    failure_hint,
    field_bound_hint,
    ipopt_outcome,
)
from ocp.nlp import (
    ABANDONED_STATUS,
    ACCEPTED_STATUSES,
    BUDGET_STATUS,
    INTERRUPTED_STATUS,
    FailFast,
    IpoptOptions,
    IterationCallback,
    NlpRun,
    build_ipopt,
    run_nlp,
)
from ocp.problem import Problem
from ocp.solution import Solution
from ocp.judge import judge, with_verdict
from ocp.verdict import Verdict
from ocp.warmstart import WarmStart

INIT_KINDS: tuple[str, ...] = ("rest", "explicit", "cascade")
"""The named initial guesses (and the order in which a failed start falls back)."""
INIT_AUTO: str = "auto"
"""``solve``'s default start: "cascade" from cascade.AUTO_N control intervals on (uniform
grids), "rest" below."""
SOLVERS: tuple[str, ...] = ("ipopt", "fatrop")
"""The NLP solvers: Ipopt with MUMPS (the default) or fatrop (:mod:`ocp.fatrop`)."""
JIT_AUTO_ELEMENTS: int = 200
"""With jit="auto", compile the element Functions from this many collocation elements on:
measured break-even of the 1.3-1.9 s compile against the evaluation time saved lies
between 100 and 200 elements (benchmark problem, 2 cores)."""
NO_FALLBACK_STATUSES: frozenset[str] = frozenset({"Maximum_WallTime_Exceeded", "Maximum_CpuTime_Exceeded", BUDGET_STATUS})
"""Failures after which no other start is tried: the time budget the user gave is spent."""
FAIL_FAST: FailFast = FailFast()
"""The rule that abandons a start for the next one (every start but the last)."""
DIAGNOSED_STATUSES: frozenset[str] = frozenset(
    {"Infeasible_Problem_Detected", "Restoration_Failed", "Maximum_Iterations_Exceeded", "Search_Direction_Becomes_Too_Small",
     "Maximum_WallTime_Exceeded", BUDGET_STATUS, ABANDONED_STATUS}
)
"""Failures after which ``solve(..., diagnose=True)`` solves loosened problems on a coarse grid
to say what to change (:func:`ocp.diagnosis.relaxations`)."""
def _check_ipopt_options(ipopt: Any) -> None:
    """ValueError naming the field and value of an IpoptOptions field of the wrong kind
    (the value ranges are Ipopt's to check: see :func:`_build_solver`)."""
    if not isinstance(ipopt, IpoptOptions):
        raise ValueError(f"ipopt must be an ocp.solver.IpoptOptions, got {type(ipopt).__name__}")
    for f in fields(ipopt):
        value, default = getattr(ipopt, f.name), f.default
        if default is MISSING:
            continue
        if isinstance(default, bool):
            ok = isinstance(value, (bool, np.bool_))
        elif isinstance(default, int):
            ok = isinstance(value, (int, np.integer)) and not isinstance(value, bool) and value >= 0
        elif isinstance(default, float):
            ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
            ok = ok and not math.isnan(value) and value >= 0
        elif isinstance(default, str):
            ok = isinstance(value, str)
        else:
            continue
        if not ok:
            kind = "a non-negative integer" if isinstance(default, int) and not isinstance(default, bool) else (
                "a non-negative number" if isinstance(default, float) else type(default).__name__
            )
            raise ValueError(f"ipopt.{f.name} must be {kind}, got {value!r}")


def _build_solver(tr: Transcription, opts: dict[str, Any], ipopt: IpoptOptions, callback: IterationCallback | None) -> ca.Function:
    """The Ipopt nlpsol of ``tr`` (:func:`ocp.nlp.build_ipopt`, with ``tr``'s derivatives)."""
    return build_ipopt("ocp", tr.nlp, ipopt, callback, extra=opts)


def _check_transcribed_path(tr: Transcription) -> None:
    """ValueError when the path's samples or the field scale built from its velocity are
    not finite (a position that is NaN at isolated times, or a velocity that blows up)."""
    name = type(tr.problem.path).__name__ if tr.problem.path is not None else "path"
    for label, arr in (("collocation", getattr(tr, "p_ref_colloc", None)), ("mesh", getattr(tr, "p_ref_mesh", None))):
        if arr is not None and not np.all(np.isfinite(arr)):
            bad = int(np.argmax(~np.all(np.isfinite(arr), axis=1)))
            raise ValueError(f"path {name}.position is not finite at {label} point {bad} of the grid: {arr[bad].tolist()}")
    if not math.isfinite(float(tr.field_scale)):
        raise ValueError(f"path {name}: its velocity is not finite on [0, T_s] (field scale {tr.field_scale!r})")


def _print_progress(info: dict[str, float]) -> None:
    print(
        f"iter {info['iteration']:5d}  J={info['objective']:.6e}  "
        f"viol={info['constraint_violation']:.2e}  t={info['elapsed_s']:.2f}s",
        flush=True,
    )


@dataclass
class _Built:
    """One transcription with its solver, reused by every start tried on it.

    ``jit_rule`` is the caller's jit request (True, False or "auto"), which the coarse
    levels of a cascade and the rounds of a refinement resolve for their own size."""

    problem: Problem
    grid: Grid
    ipopt: IpoptOptions
    jit: bool
    tr: Transcription
    nlp_solver: ca.Function
    callback: IterationCallback | None
    build_time_s: float
    explicit: Solution | None = None  # computed once if asked for
    solver: str = "ipopt"
    fatrop_options: fatrop.FatropOptions = field(default_factory=fatrop.FatropOptions)
    jit_rule: bool | str = "auto"
    warm_solvers: dict[float, ca.Function] = field(default_factory=dict)
    deadline: float | None = None  # time.monotonic() at which the command's wall budget ends

    def solver_for(self, start: np.ndarray | WarmStart) -> ca.Function:
        """The nlpsol for a start: Ipopt with its warm-start options for a primal-dual
        start (built once per barrier start), else the one built."""
        if self.solver != "ipopt" or not isinstance(start, WarmStart):
            return self.nlp_solver
        mu = float(start.mu_init)
        if mu not in self.warm_solvers:
            warm = self.ipopt.warm(mu)
            self.warm_solvers[mu] = _build_solver(self.tr, self.tr.derivatives, warm, self.callback)
        return self.warm_solvers[mu]


def _resolve_jit(jit: bool | str, problem: Problem, grid: Grid) -> bool:
    """jit="auto": compile from JIT_AUTO_ELEMENTS elements on, or whenever the compiled
    element Functions are already in the on-disk cache (then it costs only loading them)."""
    if isinstance(jit, str) and jit == "auto":
        return grid.n_elements >= JIT_AUTO_ELEMENTS or element_functions_cached(problem, grid)
    return bool(jit)


def _build(problem: Problem, grid: Grid, ipopt: IpoptOptions, progress: Any, jit: bool | str,
           solver: str = "ipopt", fatrop_options: fatrop.FatropOptions = fatrop.FatropOptions()) -> _Built:
    t_build = time.perf_counter()
    use_jit = _resolve_jit(jit, problem, grid)
    tr = transcribe(problem, grid, jit=use_jit, order="stage" if solver == "fatrop" else "canonical")
    _check_transcribed_path(tr)
    report = None if not progress else (_print_progress if progress is True else progress)
    cb: IterationCallback | None = None
    if solver == "fatrop":  # no iteration callback: fatrop's interface does not call one
        nlp_solver = fatrop.build(tr, fatrop_options)
    else:
        cb = IterationCallback(tr.layout.n_w, int(tr.lbg.size), report=report, name="progress")
        nlp_solver = _build_solver(tr, tr.derivatives, ipopt, cb)
    return _Built(problem, grid, ipopt, use_jit, tr, nlp_solver, cb, time.perf_counter() - t_build,
                  solver=solver, fatrop_options=fatrop_options, jit_rule=jit)


def _rebuild(built: _Built, grid: Grid, progress: Any = None) -> _Built:
    """A build of another grid with the same problem, options, solver and jit request."""
    b = _build(built.problem, grid, built.ipopt, progress, built.jit_rule, built.solver, built.fatrop_options)
    b.explicit = built.explicit
    b.deadline = built.deadline
    return b


def _warm_start(tr: Transcription, sol: Solution, mu_init: float) -> np.ndarray | WarmStart:
    """``sol`` resampled on ``tr``, with its multipliers when it carries them."""
    x0 = guess_from_solution(tr, sol)
    if sol.multipliers is None:
        return x0
    lam_g0, lam_x0 = warmstart.multipliers_for(tr, sol.multipliers)
    return WarmStart(x0, lam_g0, lam_x0, mu_init)


def initial_guess(built: _Built, init: str | Solution, duals: bool = False) -> tuple[np.ndarray | WarmStart | Solution, dict[str, Any]]:
    """The start (a decision vector, or with ``duals`` and a Solution that carries
    multipliers, a primal-dual WarmStart), and what to record about it; for a cascade
    whose coarse solve was interrupted, that coarse Solution instead (what exists)."""
    tr, problem = built.tr, built.problem
    info: dict[str, Any] = {"init": init if isinstance(init, str) else f"solution:{init.method}"}
    if isinstance(init, Solution):
        if duals:
            return _warm_start(tr, init, refinement.MU_INIT), info
        return guess_from_solution(tr, init), info
    if init == "rest":
        return rest_guess(tr), info
    if init == "explicit":
        if built.explicit is None:
            built.explicit = explicit_guess(problem)
        guess = built.explicit
        info["init_explicit_status"] = guess.status
        info["init_explicit_t_end_s"] = float(guess.t[-1])
        return guess_from_solution(tr, guess), info

    def solve_level(grid: Grid, prev: Solution | None) -> Solution:
        b = _rebuild(built, grid)
        if prev is None:
            return _solve_unjudged(b, ["rest"])
        start = _warm_start(b.tr, prev, cascade.MU_INIT)
        return _run_solver(b, start, {"init": f"cascade level N={prev.stats['grid']['N']}"}, 0.0)

    coarse, levels = cascade.coarse_levels(built.grid, solve_level, lambda s: s.status == INTERRUPTED_STATUS)
    if coarse is None:  # nothing coarser (N = 1), or the last coarse level failed: a rest start
        if levels:
            info["cascade"] = levels
            info["init_iterations"] = int(sum(lv["iterations"] or 0 for lv in levels))
            info["init_status"] = levels[-1]["status"]
        return rest_guess(tr), info
    if coarse.status == INTERRUPTED_STATUS:  # what exists is the coarse iterate
        coarse.stats["interrupted_in"] = f"cascade: the N = {coarse.stats['grid']['N']} solve"
        coarse.stats["cascade"] = levels
        return coarse, info
    info["cascade"] = levels
    info["init_iterations"] = int(sum(lv["iterations"] or 0 for lv in levels))
    info["init_status"] = coarse.status
    info["init_wall_time_s"] = float(sum(lv["wall_time_s"] for lv in levels))
    return _warm_start(tr, coarse, cascade.MU_INIT), info


def _run_solver(built: _Built, start: np.ndarray | WarmStart, info: dict[str, Any], init_time: float,
                fail_fast: FailFast | None = None) -> Solution:
    """One solver run from ``start``: the Solution with the status and success decided once
    (not judged), and its multipliers (as densities, for the next warm start). A run that
    fails keeps its least infeasible iterate when that is better than the last one
    (``stats["iterate"]`` says which), with the constraints it violates
    (``stats["violations"]``, :func:`ocp.diagnosis.violations`)."""
    tr = built.tr
    warm = start if isinstance(start, WarmStart) else None
    status_of = (lambda st: fatrop.status_of(st, built.fatrop_options)) if built.solver == "fatrop" else None
    run = run_nlp(built.solver_for(start), x0=start if warm is None else warm.x0, lbx=tr.lbx, ubx=tr.ubx, lbg=tr.lbg,
                  ubg=tr.ubg, lam_g0=None if warm is None else warm.lam_g0, lam_x0=None if warm is None else warm.lam_x0,
                  callback=built.callback, status_of=status_of, fail_fast=fail_fast, deadline=built.deadline)
    st, wall, cpu = run.stats, run.wall_s, run.cpu_s
    x_opt, g_opt = run.x, run.g
    eval_keys = [k for k in st if k.startswith("t_wall_nlp_")]
    viol = float(np.max(np.concatenate([[0.0], tr.lbg - g_opt, g_opt - tr.ubg])))  # rows only, as reported since v1
    own = run.status in (ABANDONED_STATUS, BUDGET_STATUS)
    outcome = ipopt_outcome(run.status if own else run.return_status, run.interrupted)
    iterate: dict[str, Any] = {}
    if not outcome.success and not outcome.interrupted:
        x_opt, iterate = _kept_iterate(tr, run)
    stats: dict[str, Any] = {
        "iterations": run.iterations,
        "objective": run.f,
        "wall_time_s": wall,
        "cpu_time_s": cpu,
        "build_time_s": built.build_time_s,
        "init_time_s": init_time,
        "nlp_eval_s": float(sum(st[k] for k in eval_keys)),
        "t_wall_nlp": {k: float(st[k]) for k in eval_keys},
        "constraint_violation": viol,
        "n_variables": tr.layout.n_w,
        "n_constraints": int(tr.lbg.size),
        "field_scale_H0": tr.field_scale,
        "solver": built.solver,
        "jit": bool(built.jit),
        "return_status": run.return_status,
        "interrupted": outcome.interrupted,
        "hint": outcome.hint + (f" ({run.abandoned})" if run.abandoned else ""),
        **iterate,
        **info,
    }
    sol = tr.solution_from(x_opt, stats, status=outcome.status, success=outcome.success)
    lam_g, lam_x = run.lam_g, run.lam_x
    if np.all(np.isfinite(lam_g)) and np.all(np.isfinite(lam_x)):
        sol.multipliers = warmstart.densities(tr, lam_g, lam_x)
    return sol


def _kept_iterate(tr: Transcription, run: NlpRun) -> tuple[np.ndarray, dict[str, Any]]:
    """The iterate a failed run keeps (its least infeasible one when better than the last)
    and what to record of it: which iterate, and the constraints it violates."""
    x, label = run.x, "last"
    least = run.least_infeasible
    if least is not None and least[0] < run.max_violation:
        x, label = least[1], f"least infeasible (iteration {least[3]}, violation {least[0]:.3g}; the last: {run.max_violation:.3g})"
    found = violations(tr, x)
    return x, {"iterate": label, "violations": [{**v.__dict__, "text": v.text()} for v in found],
               "worst_violation": found[0].text() if found else ""}


def _run_ipopt(built: _Built, x0: np.ndarray, info: dict[str, Any], init_time: float) -> Solution:
    """One Ipopt run from ``x0`` (see :func:`_run_solver`)."""
    return _run_solver(built, x0, info, init_time)


def _attempt(built: _Built, init: str | Solution, duals: bool = False, fail_fast: FailFast | None = None) -> Solution:
    t_init = time.perf_counter()
    start, info = initial_guess(built, init, duals)
    if isinstance(start, Solution):
        return start
    sol = _run_solver(built, start, info, time.perf_counter() - t_init, fail_fast)
    if "cascade" in sol.stats:
        sol.stats["cascade"] = [*sol.stats["cascade"], cascade.level_record(sol, sol.stats["cpu_time_s"], sol.stats["wall_time_s"])]
    return sol


def _solve_unjudged(built: _Built, starts: list[str | Solution], duals: bool = False) -> Solution:
    """Try ``starts`` in turn until one succeeds (or a stop is requested, or a time limit is
    hit: NO_FALLBACK_STATUSES); every start but the last is abandoned early when its iterates
    do not approach feasibility (:class:`ocp.nlp.FailFast`). The winner, or the first failure
    that was not abandoned, with every attempt recorded when there was more than one."""
    attempts: list[dict[str, Any]] = []
    failures: list[Solution] = []
    sol: Solution | None = None
    for i, init in enumerate(starts):
        sol = _attempt(built, init, duals, FAIL_FAST if i < len(starts) - 1 else None)
        failures.append(sol)
        attempts.append({k: sol.stats.get(k) for k in ("init", "iterations", "wall_time_s")} | {"status": sol.status})
        if sol.status == ABANDONED_STATUS:
            attempts[-1]["abandoned"] = sol.stats.get("hint", "")
        if sol.success or sol.status == INTERRUPTED_STATUS or sol.status in NO_FALLBACK_STATUSES:
            break
    assert sol is not None
    kept = [f for f in failures if f.status != ABANDONED_STATUS] or failures
    out = sol if (sol.success or sol.status in (INTERRUPTED_STATUS, BUDGET_STATUS)) else kept[0]
    if len(attempts) > 1:
        out.stats["attempts"] = attempts
        out.stats["init_requested"] = attempts[0]["init"]
    return out


def _fallback_starts(problem: Problem, init: str | Solution, explicit: Solution | None = None) -> list[str | Solution]:
    """``init`` first, then every other start of INIT_KINDS that applies; but an "explicit"
    start whose explicit method stopped early (``explicit`` given, not "completed") goes after
    the rest start: its guess past the stop is only the path with the field off (measured on
    rescue_line: from rest 12 iterations, from the explicit method 30, the same optimum)."""
    others = [k for k in INIT_KINDS if k != init and not (k == "explicit" and problem.path is None)]
    order = [init, *others]
    if init == "explicit" and explicit is not None and explicit.status != "completed":
        order.remove("rest")
        order.insert(0, "rest")
    return order


# ---- solve ------------------------------------------------------------------------------
def solve(
    problem: Problem,
    grid: Grid = Grid(),
    init: str | Solution = INIT_AUTO,
    ipopt: IpoptOptions = IpoptOptions(),
    progress: bool | Callable[[dict[str, float]], None] | None = None,
    *,
    jit: bool | str = "auto",
    fallback: bool = False,
    verdict: bool = True,
    explicit: Solution | None = None,
    solver: str = "ipopt",
    refine: float | None = None,
    duals: bool = False,
    fatrop_options: fatrop.FatropOptions = fatrop.FatropOptions(),
    budget_s: float | None = None,
    diagnose: bool = False,
) -> Solution:
    """Transcribe, solve, judge by re-simulation; a :class:`Solution` in physical units.

    Args:
        problem: what to solve.
        grid: the collocation grid (with ``refine``: the first round's).
        init: "auto" (default: "cascade" from cascade.AUTO_N control intervals on, on a
            uniform grid, else "rest"), "rest" (every state Z0, H = 0), "explicit" (the
            explicit method's solution, continued after it stops), "cascade" (the
            multi-level cascade of :mod:`ocp.cascade`: halving down to a coarse grid solved
            from rest, then doubling up, each level warm-started primal and dual;
            stats["cascade"] lists every level), or a Solution to resample.
        ipopt: Ipopt options.
        progress: None/False (quiet), True (print a line every ocp.nlp.PROGRESS_EVERY iterations)
            or a callable receiving a dict (iteration, objective, constraint_violation,
            elapsed_s) as often (Ipopt only: fatrop calls no iteration callback).
        jit: compile the element Functions with the system C compiler (see
            :func:`ocp.collocation.transcribe`; compiled once per machine into the cache of
            :mod:`ocp.jit`): about 6 times less time in function evaluations. "auto"
            (default) compiles from JIT_AUTO_ELEMENTS collocation elements on, where a
            first compile pays for itself, and whenever the compiled code is in the cache.
        fallback: when the solve from ``init`` fails, try the other starts of INIT_KINDS
            (in that order) before reporting the failure (not after a time limit);
            stats["attempts"] lists them.
        verdict: judge the result (:func:`ocp.judge.judge`: re-simulation, tube or
            target, open-loop growth); without it ``verified`` stays False.
        explicit: the explicit method's Solution on this problem, if already computed (with
            the caller's stopping rules): the "explicit" start and the field-bound hint use
            it instead of running the method again.
        solver: "ipopt" (default) or "fatrop" (:mod:`ocp.fatrop`: Radau only, no iteration
            callback, no dual warm start).
        refine: a tolerance (μm): mesh refinement driven by re-simulation
            (:mod:`ocp.refine`) from ``grid``, adding elements where the one-step errors
            are large until the verdict at this tolerance passes; stats["refine"] lists the
            rounds and stats["grid"] holds the final grid (its per-interval element counts).
        duals: with ``init`` a Solution that carries multipliers, start from them too
            (a primal-dual warm start with Ipopt's warm-start options).
        fatrop_options: fatrop's options (``solver="fatrop"``).
        budget_s: a wall budget (s) for everything this call solves (every start, cascade
            level and refinement round together; ``ipopt.max_wall_time_s`` still limits each
            single Ipopt run): when it runs out the run stops with status
            "Wall_Budget_Exhausted" and its best iterate. None: no budget.
        diagnose: after a failure (DIAGNOSED_STATUSES), solve loosened problems on a coarse
            grid (:mod:`ocp.diagnosis`, at most DIAGNOSIS_WALL_S more) and add what solves to
            the hint and ``stats["diagnosis"]``.

    The stats dict holds return_status (the solver's), interrupted, hint (one sentence, ""
    on success), iterations, objective, wall_time_s, cpu_time_s, build_time_s, nlp_eval_s
    (s in all of the solver's function evaluations), init (the start that produced the
    Solution), init_iterations (all coarse levels of a cascade), cascade, refine, and the
    verdict's figures (resim_error_um, resim_error_ell, open_loop_growth, …).

    Ctrl-C or SIGTERM during Ipopt stops it at the next iteration (fatrop: when it
    returns); the Solution then has status "interrupted", the last iterate and the verdict
    "solver failed: interrupted". Ctrl-C during the explicit initial guess raises
    KeyboardInterrupt as usual; during the verdict it is caught and the Solution is
    returned as interrupted. Bad arguments are a ValueError.
    """
    _check_solve_args(problem, grid, init, ipopt, progress, jit, explicit, solver, fatrop_options, refine, duals)
    if budget_s is not None and not (isinstance(budget_s, (int, float)) and not isinstance(budget_s, bool)
                                     and math.isfinite(budget_s) and budget_s > 0):
        raise ValueError(f"budget_s must be None or a positive number of seconds, got {budget_s!r}")
    deadline = None if budget_s is None else time.monotonic() + float(budget_s)
    with stop_on_signals():
        sol = _solve_guarded(problem, grid, init, ipopt, progress, jit=jit, fallback=fallback, verdict=verdict,
                             explicit=explicit, solver=solver, refine=refine, duals=duals, fatrop_options=fatrop_options,
                             deadline=deadline)
        if diagnose and not sol.success and sol.status in DIAGNOSED_STATUSES:
            _add_diagnosis(sol, problem, grid, ipopt)
        return sol


def _solve_coarse(problem: Problem, grid: Grid, ipopt: IpoptOptions) -> Solution:
    """The diagnosis's quick solve: from rest, unjudged, no fallback."""
    return solve(problem, grid, init="rest", ipopt=ipopt, verdict=False)


def _add_diagnosis(sol: Solution, problem: Problem, grid: Grid, ipopt: IpoptOptions) -> None:
    """``stats["diagnosis"]`` and the hint of a failed Solution: its violations and which
    loosened problem solves on a coarse grid."""
    found = [Violation(**{k: (tuple(v) if k == "where_um" and v is not None else v) for k, v in d.items() if k != "text"})
             for d in sol.stats.get("violations") or []]
    rows = relaxations(problem, grid, _solve_coarse)
    diag = summarise(found, rows)
    sol.stats["diagnosis"] = diag.to_dict()
    sol.stats["hint"] = f"{sol.stats.get('hint', '')}; {diag.text}" if sol.stats.get("hint") else diag.text


def _check_solve_args(problem: Any, grid: Any, init: Any, ipopt: Any, progress: Any, jit: Any, explicit: Any, solver: Any,
                      fatrop_options: Any, refine: Any, duals: Any) -> None:
    """ValueError naming the first bad argument of :func:`solve`."""
    if not isinstance(problem, Problem):
        raise ValueError(f"problem must be an ocp.problem.Problem, got {type(problem).__name__}")
    if not isinstance(grid, Grid):
        raise ValueError(f"grid must be an ocp.collocation.Grid, got {type(grid).__name__}")
    if not isinstance(init, Solution) and not (isinstance(init, str) and init in (*INIT_KINDS, INIT_AUTO)):
        raise ValueError(f"init must be one of {(*INIT_KINDS, INIT_AUTO)} or a Solution, got {init!r}")
    _check_ipopt_options(ipopt)
    if progress is not None and not isinstance(progress, bool) and not callable(progress):
        raise ValueError(f"progress must be None, a bool or a callable, got {progress!r}")
    if not (isinstance(jit, (bool, np.bool_)) or (isinstance(jit, str) and jit == "auto")):
        raise ValueError(f"jit must be a bool or 'auto', got {jit!r}")
    if explicit is not None and not isinstance(explicit, Solution):
        raise ValueError(f"explicit must be a Solution or None, got {type(explicit).__name__}")
    if solver not in SOLVERS:
        raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
    if solver == "fatrop" and grid.scheme != "radau":
        raise ValueError(f"solver 'fatrop' needs scheme 'radau' (the stage structure), got {grid.scheme!r}")
    if not isinstance(fatrop_options, fatrop.FatropOptions):
        raise ValueError(f"fatrop_options must be an ocp.fatrop.FatropOptions, got {type(fatrop_options).__name__}")
    if refine is not None and not (isinstance(refine, (int, float, np.integer, np.floating)) and not isinstance(refine, bool)
                                   and math.isfinite(refine) and refine > 0):
        raise ValueError(f"refine must be None or a positive tolerance in um, got {refine!r}")
    if not isinstance(duals, (bool, np.bool_)):
        raise ValueError(f"duals must be a bool, got {duals!r}")


def _solve_guarded(problem: Problem, grid: Grid, init: str | Solution, ipopt: IpoptOptions, progress: Any, *, jit: bool | str,
                   fallback: bool, verdict: bool, explicit: Solution | None, solver: str, refine: float | None, duals: bool,
                   fatrop_options: fatrop.FatropOptions, deadline: float | None) -> Solution:
    """The body of :func:`solve`, within its stop guard."""
    if isinstance(init, str) and init == INIT_AUTO:
        init = "cascade" if grid.counts is None and grid.N >= cascade.AUTO_N else "rest"
    if isinstance(init, str) and init == "cascade" and grid.counts is not None:
        raise ValueError("init='cascade' needs a uniform grid (counts=None)")
    starts = _fallback_starts(problem, init, explicit) if fallback else [init]
    last_verdict: Verdict | None = None
    if refine is None:
        built = _build(problem, grid, ipopt, progress, jit, solver, fatrop_options)
        built.explicit, built.deadline = explicit, deadline
        sol = _solve_unjudged(built, starts, bool(duals))
    else:
        sol, last_verdict = _solve_refined(problem, grid, starts, ipopt, progress, jit, solver, fatrop_options,
                                           float(refine), bool(duals), explicit, deadline)
    if not sol.success and sol.status != INTERRUPTED_STATUS and sol.stats.get("return_status") in FIELD_BOUND_STATUSES:
        number = field_bound_hint(problem, explicit)
        if number:
            sol.stats["hint"] = f"{sol.stats['hint']}; {number}"
    if not verdict:
        return sol
    try:
        if last_verdict is None or last_verdict.tol_um != problem.resim_tolerance_um:
            last_verdict = judge(sol, problem)
        check_stop("the verdict")
        return with_verdict(sol, last_verdict)
    except KeyboardInterrupt:  # during the verdict: the run stops, the iterate is not judged
        stats = {**sol.stats, "interrupted": True, "hint": INTERRUPTED_HINT, "resim_status": "skipped: interrupted"}
        return replace(sol, status=INTERRUPTED_STATUS, success=False, stats=stats)


def _solve_refined(problem: Problem, grid: Grid, starts: list[str | Solution], ipopt: IpoptOptions, progress: Any,
                   jit: bool | str, solver: str, fatrop_options: fatrop.FatropOptions, tol_um: float, duals: bool,
                   explicit: Solution | None, deadline: float | None = None) -> tuple[Solution, Verdict | None]:
    """``solve(..., refine=tol_um)``: the rounds of :func:`ocp.refine.refine`, the first
    from ``starts``, each next one warm-started primal and dual from the one before, each
    checked by the verdict at ``tol_um``; the last round and its verdict (None when it was
    not judged)."""
    verdicts: list[Verdict] = []

    def solve_round(g: Grid, prev: Solution | None) -> Solution:
        b = _build(problem, g, ipopt, progress, jit, solver, fatrop_options)
        b.explicit, b.deadline = explicit, deadline
        return _solve_unjudged(b, starts, duals) if prev is None else _attempt(b, prev, duals=True)

    def check(s: Solution) -> float:
        v = judge(s, problem, tol_um=tol_um)
        verdicts.append(v)
        return v.max_deviation_um if v.verified else max(v.max_deviation_um, math.nextafter(tol_um, math.inf))

    log = (lambda s: print(s, flush=True)) if progress is True else None
    sol = refinement.refine(grid, tol_um, problem.model, solve_round, check,
                            stop=lambda s: s.status in (INTERRUPTED_STATUS, BUDGET_STATUS), log=log)
    rounds = sol.stats["refine"]["rounds"]
    sol.stats["iterations_all_rounds"] = int(sum(r.get("iterations") or 0 for r in rounds))
    judged_last = bool(rounds) and math.isfinite(rounds[-1].get("resim_error_um", math.nan))
    return sol, (verdicts[-1] if judged_last and verdicts else None)


__all__ = [
    # the solver
    "DIAGNOSED_STATUSES",
    "FAIL_FAST",
    "INIT_AUTO",
    "INIT_KINDS",
    "JIT_AUTO_ELEMENTS",
    "NO_FALLBACK_STATUSES",
    "SOLVERS",
    "initial_guess",
    "solve",
    # the names a solve's caller reads, from where they are defined
    "ACCEPTED_STATUSES",
    "BUDGET_STATUS",
    "FAILURE_HINTS",
    "GENERIC_HINT",
    "INTERRUPTED_HINT",
    "INTERRUPTED_STATUS",
    "IpoptOptions",
    "Outcome",
    "explicit_guess",
    "failure_hint",
    "field_bound_hint",
    "guess_from_solution",
    "ipopt_outcome",
    "rest_guess",
]
