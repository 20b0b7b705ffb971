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
from collections.abc import Callable, Mapping
from dataclasses import MISSING, dataclass, field, fields, replace
from types import MappingProxyType
from typing import Any

import casadi as ca
import numpy as np

from ocp import cascade, fatrop, refine as refinement, warmstart
from ocp.collocation import Grid, Transcription, element_functions_cached, transcribe
from ocp.interrupts import check_stop, stop_on_signals
from ocp.nlp import (
    ACCEPTED_STATUSES,
    INTERRUPTED_STATUS,
    IpoptOptions,
    IterationCallback,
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
INTERRUPTED_HINT: str = "stopped by Ctrl-C or SIGTERM: the last iterate is saved, it is not a solution"
FAILURE_HINTS: Mapping[str, str] = MappingProxyType(
    {
        "Infeasible_Problem_Detected": (
            "delta, eps or Hmax may be too tight for this horizon; try a larger eps or T, "
            "a smaller delta or a larger Hmax"
        ),
        "Maximum_Iterations_Exceeded": (
            "Ipopt hit its iteration limit; raise --max-iter, or warm-start with --init explicit or cascade"
        ),
        "Maximum_WallTime_Exceeded": "Ipopt hit its wall-time limit; raise --max-wall-time or use a smaller N",
        "Maximum_CpuTime_Exceeded": "Ipopt hit its CPU-time limit; raise it or use a smaller N",
        "Restoration_Failed": (
            "Ipopt could not get back to a feasible point from this iterate; try another --init, "
            "a coarser N first, or a looser delta, eps or Hmax"
        ),
        "Invalid_Number_Detected": (
            "a NaN or inf appeared in the objective or constraints; check the parameters' scales, "
            "the path (finite, written with CasADi operations) and the initial guess"
        ),
        "Diverging_Iterates": "the iterates grew without bound; bound the field with --hmax or start from --init explicit",
        "Search_Direction_Becomes_Too_Small": (
            "Ipopt stalled before its tolerance; the last iterate may be nearly optimal, try --init cascade or another N"
        ),
        "Error_In_Step_Computation": (
            "the linearised KKT system was singular; try another --init, a positive delta or a different N"
        ),
        "Not_Enough_Degrees_Of_Freedom": (
            "more equality constraints than unknowns; use a larger N or drop rest_at_end/exact tracking"
        ),
        "User_Requested_Stop": "the iteration callback asked Ipopt to stop",
        "Feasible_Point_Found": "Ipopt stopped at a feasible point that is not proven optimal",
    }
)
"""One sentence per Ipopt failure status: what it usually means here and what to try."""
GENERIC_HINT: str = "Ipopt did not converge; try another --init, a different N or looser tolerances"
"""Hint for an Ipopt failure status missing from FAILURE_HINTS."""
FIELD_BOUND_STATUSES: frozenset[str] = frozenset(
    {"Infeasible_Problem_Detected", "Restoration_Failed", "Maximum_Iterations_Exceeded", "Search_Direction_Becomes_Too_Small"}
)
"""Failures for which, when |H| ≤ Hmax is imposed, the hint measures the field the problem needs."""
NO_FALLBACK_STATUSES: frozenset[str] = frozenset({"Maximum_WallTime_Exceeded", "Maximum_CpuTime_Exceeded"})
"""Failures after which no other start is tried: the time budget the user gave is spent."""
HINT_LINEAR_INTERVALS: int = 50
"""Field intervals of the linearised least-bound estimate in the point-mode hint (the
controllability study's point-to-point grid, scenarios/controllability.py)."""


# ---- outcome, hints --------------------------------------------------------------------
def failure_hint(status: str) -> str:
    """The hint for an Ipopt return status ("" for the accepted ones)."""
    if status in ACCEPTED_STATUSES:
        return ""
    if status == INTERRUPTED_STATUS:
        return INTERRUPTED_HINT
    return FAILURE_HINTS.get(status, GENERIC_HINT)


@dataclass(frozen=True)
class Outcome:
    """What the solver decides from Ipopt's return status, once.

    Attributes:
        return_status: Ipopt's status.
        status: the Solution's status (Ipopt's, or "interrupted").
        success: an accepted status of a run that was not interrupted.
        interrupted: stopped by Ctrl-C or SIGTERM.
        hint: :func:`failure_hint` of ``status`` ("" on success).
    """

    return_status: str
    status: str
    success: bool
    interrupted: bool
    hint: str


def ipopt_outcome(return_status: str, interrupted: bool = False) -> Outcome:
    """The :class:`Outcome` of Ipopt's ``return_status``."""
    status = INTERRUPTED_STATUS if interrupted else return_status
    return Outcome(
        return_status=return_status,
        status=status,
        success=(not interrupted) and return_status in ACCEPTED_STATUSES,
        interrupted=bool(interrupted),
        hint=failure_hint(status),
    )


def field_bound_hint(problem: Problem, explicit: Solution | None = None) -> str:
    """A number to act on when a problem with |H| ≤ Hmax fails ("" without a bound).

    With a path: the largest field exact tracking needs (the explicit method, ``explicit``
    or computed now); exact tracking lies in every tube, so a bound above it is feasible up
    to the piecewise-constant discretisation. In point mode from rest at the origin: the
    least bound for which the linearised swimmer reaches the target (a convex problem,
    ``ocp.linear_steering.min_peak_field_mT``; valid while the target is small, below ~0.3 μm).
    """
    if problem.hmax_mT is None:
        return ""
    hmax = problem.hmax_mT
    if problem.path is not None:
        try:
            ex = explicit if explicit is not None else explicit_guess(problem)
        except ValueError:  # a start the explicit method cannot take (off the path)
            return ""
        need = ex.max_field_mT
        if ex.status != "completed":
            t_tau = ex.t[-1] / problem.params.scales.time_s
            return (f"exact tracking of this path stops ({ex.status}) at t = {ex.t[-1]:.4g} s ({t_tau:.3g} tau) with "
                    f"max|H| = {need:.4g} mT, so it gives no feasible bound; Hmax = {hmax:.4g} mT")
        if need > hmax:
            return (f"exact tracking of this path needs max|H| = {need:.4g} mT (explicit method), above Hmax = "
                    f"{hmax:.4g} mT: with --hmax {math.ceil(need)} the problem has a feasible point")
        return (f"exact tracking needs only max|H| = {need:.4g} mT, within Hmax = {hmax:.4g} mT: the field bound is "
                "not the cause; look at delta, eps or the horizon")
    z0 = problem.initial_state
    at_rest = np.allclose(z0, problem.params.rest_state(0.0, 0.0, 0.0))
    if problem.mode != "point" or not at_rest:
        return ""
    from ocp import linear_steering

    try:
        need = linear_steering.min_peak_field_mT(problem.model, problem.target_um, problem.T_s, HINT_LINEAR_INTERVALS)
    except (ValueError, RuntimeError):
        return ""
    side = "above" if need > hmax else "within"
    return (f"the linearised swimmer needs max|H| >= {need:.4g} mT to reach the target in T (least bound, "
            f"convex problem), {side} Hmax = {hmax:.4g} mT")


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


# ---- initial guesses --------------------------------------------------------------------
def rest_guess(tr: Transcription) -> np.ndarray:
    """Every state at Z0, every field zero (a decision vector of ``tr``)."""
    lay = tr.layout
    z0 = tr.problem.initial_state_nd
    return lay.pack(np.tile(z0, (lay.K, 1)), np.tile(z0, (lay.Ne * lay.d, 1)), np.zeros((lay.N, 2)))


def _solution_fields_at(sol: Solution, t_s: np.ndarray) -> np.ndarray:
    """Body-frame field (mT) of ``sol`` at times t_s (step or linear, as its control says)."""
    if sol.control == "piecewise_constant":
        k = np.clip(np.searchsorted(sol.t, t_s, side="right") - 1, 0, len(sol.t) - 1)
        return sol.H[k]
    return np.column_stack([np.interp(t_s, sol.t, sol.H[:, i]) for i in range(2)])


def guess_from_solution(tr: Transcription, sol: Solution) -> np.ndarray:
    """Resample ``sol`` onto the grid of ``tr`` (a decision vector).

    Up to the last finite time of ``sol`` its states (collocation polynomial when it has
    one) and fields are used; afterwards the shape and orientation are held, the tracked
    point continues along the reference path (shifted to where ``sol`` stopped) and the
    field is zero.
    """
    prob, lay = tr.problem, tr.layout
    sc = prob.params.scales
    finite = np.all(np.isfinite(sol.Z), axis=1) & np.all(np.isfinite(sol.H), axis=1)
    if not np.any(finite):
        return rest_guess(tr)
    t_stop = float(sol.t[np.nonzero(finite)[0].max()])
    good = sol if np.all(finite) else _truncated(sol, finite)

    def states_at(t_nd: np.ndarray) -> np.ndarray:
        t_s = t_nd * sc.time_s
        inside = t_s <= t_stop
        Z = np.empty((t_nd.size, lay.nx))
        if np.any(inside):
            Zs = good.sample(t_s[inside])
            Zs[:, :2] /= sc.length_um
            Z[inside] = Zs
        if np.any(~inside):
            last = good.sample(np.array([t_stop]))[0]
            last[:2] /= sc.length_um
            Z[~inside] = last
            if prob.path is not None:
                pr = prob.path.sample(t_s[~inside]) - prob.path.sample(np.array([t_stop]))[0]
                Z[~inside, :2] += pr / sc.length_um
        return Z

    Xm = states_at(tr.mesh)
    Xc = states_at(tr.t_colloc)
    theta_guess = Xm[0, 2]
    Xm[0] = prob.initial_state_nd
    if prob.free_orientation:
        Xm[0, 2] = theta_guess
    hk = prob.T_s / tr.grid.N
    t_mid = (np.arange(tr.grid.N) + 0.5) * hk
    H = np.zeros((tr.grid.N, 2))
    inside = t_mid <= t_stop
    H[inside] = _solution_fields_at(good, t_mid[inside]) / sc.field_mT
    lim = np.pi - prob.alpha_margin_rad
    Xm[:, 3:] = np.clip(Xm[:, 3:], -lim, lim)
    Xc[:, 3:] = np.clip(Xc[:, 3:], -lim, lim)
    return lay.pack(Xm, Xc, H / tr.field_scale)


def _truncated(sol: Solution, keep: np.ndarray) -> Solution:
    """``sol`` restricted to its rows up to the last one where ``keep`` holds."""
    last = int(np.nonzero(keep)[0].max()) + 1
    return Solution(
        method=sol.method,
        params=sol.params,
        t=sol.t[:last],
        Z=sol.Z[:last],
        H=sol.H[:last],
        D=sol.D[:last] if len(sol.D) == len(sol.t) else sol.D,
        status=sol.status,
        success=sol.success,
        control=sol.control,
        path=sol.path,
        T_s=sol.T_s,
        collocation=None,
    )


def explicit_guess(problem: Problem) -> Solution:
    """The explicit method's Solution for the problem's path and start."""
    from ocp import explicit

    if problem.path is None:
        raise ValueError("init='explicit' needs a path (point mode has none)")
    # the Problem's model: no second derivation of the swimmer for the guess
    return explicit.track(problem.model, problem.path, problem.T_s, Z0=problem.initial_state)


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


def _run_solver(built: _Built, start: np.ndarray | WarmStart, info: dict[str, Any], init_time: float) -> Solution:
    """One solver run from ``start``: the Solution with the status and success decided once
    (not judged), and its multipliers (as densities, for the next warm start)."""
    tr = built.tr
    warm = start if isinstance(start, WarmStart) else None
    status_of = (lambda st: fatrop.status_of(st, built.fatrop_options)) if built.solver == "fatrop" else None
    run = run_nlp(built.solver_for(start), x0=start if warm is None else warm.x0, lbx=tr.lbx, ubx=tr.ubx, lbg=tr.lbg,
                  ubg=tr.ubg, lam_g0=None if warm is None else warm.lam_g0, lam_x0=None if warm is None else warm.lam_x0,
                  callback=built.callback, status_of=status_of)
    st, wall, cpu = run.stats, run.wall_s, run.cpu_s
    x_opt, g_opt = run.x, run.g
    eval_keys = [k for k in st if k.startswith("t_wall_nlp_")]
    viol = float(np.max(np.concatenate([[0.0], tr.lbg - g_opt, g_opt - tr.ubg])))  # rows only, as reported since v1
    outcome = ipopt_outcome(run.return_status, run.interrupted)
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
        "return_status": outcome.return_status,
        "interrupted": outcome.interrupted,
        "hint": outcome.hint,
        **info,
    }
    sol = tr.solution_from(x_opt, stats, status=outcome.status, success=outcome.success)
    lam_g, lam_x = run.lam_g, run.lam_x
    if np.all(np.isfinite(lam_g)) and np.all(np.isfinite(lam_x)):
        sol.multipliers = warmstart.densities(tr, lam_g, lam_x)
    return sol


def _run_ipopt(built: _Built, x0: np.ndarray, info: dict[str, Any], init_time: float) -> Solution:
    """One Ipopt run from ``x0`` (see :func:`_run_solver`)."""
    return _run_solver(built, x0, info, init_time)


def _attempt(built: _Built, init: str | Solution, duals: bool = False) -> Solution:
    t_init = time.perf_counter()
    start, info = initial_guess(built, init, duals)
    if isinstance(start, Solution):
        return start
    sol = _run_solver(built, start, info, time.perf_counter() - t_init)
    if "cascade" in sol.stats:
        sol.stats["cascade"] = [*sol.stats["cascade"], cascade.level_record(sol, sol.stats["cpu_time_s"], sol.stats["wall_time_s"])]
    return sol


def _solve_unjudged(built: _Built, starts: list[str | Solution], duals: bool = False) -> Solution:
    """Try ``starts`` in turn until one succeeds (or a stop is requested, or a time limit is
    hit: NO_FALLBACK_STATUSES); the winner, or the first start's failure, with every attempt
    recorded when there was more than one."""
    attempts: list[dict[str, Any]] = []
    first: Solution | None = None
    sol: Solution | None = None
    for init in starts:
        sol = _attempt(built, init, duals)
        first = sol if first is None else first
        attempts.append({k: sol.stats.get(k) for k in ("init", "iterations", "wall_time_s")} | {"status": sol.status})
        if sol.success or sol.status == INTERRUPTED_STATUS or sol.status in NO_FALLBACK_STATUSES:
            break
    assert sol is not None and first is not None
    out = sol if (sol.success or sol.status == INTERRUPTED_STATUS) else first
    if len(attempts) > 1:
        out.stats["attempts"] = attempts
        out.stats["init_requested"] = attempts[0]["init"]
    return out


def _fallback_starts(problem: Problem, init: str | Solution) -> list[str | Solution]:
    """``init`` first, then every other start of INIT_KINDS that applies."""
    others = [k for k in INIT_KINDS if k != init and not (k == "explicit" and problem.path is None)]
    return [init, *others]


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
    with stop_on_signals():
        return _solve_guarded(problem, grid, init, ipopt, progress, jit=jit, fallback=fallback, verdict=verdict,
                              explicit=explicit, solver=solver, refine=refine, duals=duals, fatrop_options=fatrop_options)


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
                   fatrop_options: fatrop.FatropOptions) -> Solution:
    """The body of :func:`solve`, within its stop guard."""
    if isinstance(init, str) and init == INIT_AUTO:
        init = "cascade" if grid.counts is None and grid.N >= cascade.AUTO_N else "rest"
    if isinstance(init, str) and init == "cascade" and grid.counts is not None:
        raise ValueError("init='cascade' needs a uniform grid (counts=None)")
    starts = _fallback_starts(problem, init) if fallback else [init]
    last_verdict: Verdict | None = None
    if refine is None:
        built = _build(problem, grid, ipopt, progress, jit, solver, fatrop_options)
        built.explicit = explicit
        sol = _solve_unjudged(built, starts, bool(duals))
    else:
        sol, last_verdict = _solve_refined(problem, grid, starts, ipopt, progress, jit, solver, fatrop_options,
                                           float(refine), bool(duals), explicit)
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
                   explicit: Solution | None) -> tuple[Solution, Verdict | None]:
    """``solve(..., refine=tol_um)``: the rounds of :func:`ocp.refine.refine`, the first
    from ``starts``, each next one warm-started primal and dual from the one before, each
    checked by the verdict at ``tol_um``; the last round and its verdict (None when it was
    not judged)."""
    verdicts: list[Verdict] = []

    def solve_round(g: Grid, prev: Solution | None) -> Solution:
        b = _build(problem, g, ipopt, progress, jit, solver, fatrop_options)
        b.explicit = explicit
        return _solve_unjudged(b, starts, duals) if prev is None else _attempt(b, prev, duals=True)

    def check(s: Solution) -> float:
        v = judge(s, problem, tol_um=tol_um)
        verdicts.append(v)
        return v.max_deviation_um if v.verified else max(v.max_deviation_um, math.nextafter(tol_um, math.inf))

    log = (lambda s: print(s, flush=True)) if progress is True else None
    sol = refinement.refine(grid, tol_um, problem.model, solve_round, check,
                            stop=lambda s: s.status == INTERRUPTED_STATUS, log=log)
    rounds = sol.stats["refine"]["rounds"]
    sol.stats["iterations_all_rounds"] = int(sum(r.get("iterations") or 0 for r in rounds))
    judged_last = bool(rounds) and math.isfinite(rounds[-1].get("resim_error_um", math.nan))
    return sol, (verdicts[-1] if judged_last and verdicts else None)
