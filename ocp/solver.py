"""Solve a :class:`ocp.problem.Problem` with Ipopt on a collocation grid, and judge the
result by re-simulating its fields (:mod:`ocp.verdict`).

``solve`` returns a :class:`ocp.solution.Solution` (method "ocp", piecewise-constant
fields) whatever Ipopt reports. The solver decides ``status`` and ``success`` once
(:func:`ipopt_outcome`): success for "Solve_Succeeded" and "Solved_To_Acceptable_Level"
(``ACCEPTED_STATUSES``); on failure the Solution carries the last iterate, ``status`` is
Ipopt's return status and ``stats["hint"]`` says what to try (``FAILURE_HINTS``, with a
number where a field bound is the likely cause). Then the verdict decides ``verified``:
success is not enough (see :func:`ocp.verdict.judge`).

A failed warm start can fall back (``fallback=True``): the other starts of INIT_KINDS are
tried in turn on the same transcription, and ``stats["init"]`` names the start that won.

Ctrl-C (SIGINT) or SIGTERM during Ipopt is honoured at the next iteration: for the
duration of the Ipopt call (main thread only) the signal is recorded instead of acting
(:func:`ocp.interrupts.stop_signals_deferred`) and the iteration callback turns it into
a stop request; ``solve`` then returns the last iterate with status ``"interrupted"``
(Ipopt's own status, "User_Requested_Stop", stays in ``stats["return_status"]``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import MISSING, asdict, dataclass, fields, replace
from types import MappingProxyType
from typing import Any

import casadi as ca
import numpy as np

from ocp.collocation import Grid, Transcription, transcribe
from ocp.interrupts import stop_signals_deferred
from ocp.problem import Problem
from ocp.solution import Solution
from ocp.verdict import judge, with_verdict

ACCEPTED_STATUSES: tuple[str, ...] = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
"""Ipopt return statuses counted as success."""
PROGRESS_EVERY: int = 10
"""Ipopt iterations between two progress lines."""
INIT_KINDS: tuple[str, ...] = ("rest", "explicit", "cascade")
"""The named initial guesses (and the order in which a failed start falls back)."""
JIT_AUTO_ELEMENTS: int = 200
"""With jit="auto", compile the element Functions from this many collocation elements on:
measured break-even of the 1.3-1.9 s compile against the evaluation time saved lies
between 100 and 200 elements (benchmark problem, 2 cores)."""
INTERRUPTED_STATUS: str = "interrupted"
"""``Solution.status`` of a solve stopped by Ctrl-C (SIGINT) or SIGTERM."""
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


@dataclass(frozen=True)
class IpoptOptions:
    """Every Ipopt option used (MUMPS linear solver).

    Attributes:
        tol: Ipopt's overall convergence tolerance (scaled NLP error).
        constr_viol_tol: absolute constraint violation tolerance (nondimensional).
        acceptable_tol, acceptable_constr_viol_tol, acceptable_iter: the
            "Solved_To_Acceptable_Level" test (after acceptable_iter such iterations).
        max_iter: iteration limit.
        max_wall_time_s: wall-time limit (s).
        print_level: Ipopt's verbosity (0 is silent).
        mu_strategy: barrier update ("adaptive" or "monotone").
        linear_solver: "mumps".
        nlp_scaling_method: "gradient-based" or "none".
        hessian_approximation: "exact" or "limited-memory".
        bound_relax_factor: Ipopt's relaxation of the bounds.
    """

    tol: float = 1e-8
    constr_viol_tol: float = 1e-9
    acceptable_tol: float = 1e-6
    acceptable_constr_viol_tol: float = 1e-7
    acceptable_iter: int = 15
    max_iter: int = 3000
    max_wall_time_s: float = 600.0
    print_level: int = 0
    mu_strategy: str = "adaptive"
    linear_solver: str = "mumps"
    nlp_scaling_method: str = "gradient-based"
    hessian_approximation: str = "exact"
    bound_relax_factor: float = 1e-10

    def nlpsol_options(self) -> dict[str, Any]:
        """Options dict for ``casadi.nlpsol(..., 'ipopt', opts)``."""
        ip = asdict(self)
        ip["max_wall_time"] = ip.pop("max_wall_time_s")
        ip["sb"] = "yes"  # no banner
        return {"ipopt": ip, "print_time": False}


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
    ``ocp.linear.min_peak_field_mT``; valid while the target is small, below ~0.3 μm).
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
    from ocp import linear

    try:
        need = linear.min_peak_field_mT(problem.model, problem.target_um, problem.T_s, HINT_LINEAR_INTERVALS)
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


def _build_solver(tr: Transcription, opts: dict[str, Any], ipopt: IpoptOptions) -> ca.Function:
    """``casadi.nlpsol`` of ``tr``; options Ipopt rejects are a ValueError (one line)."""
    try:
        return ca.nlpsol("ocp", "ipopt", tr.nlp, opts)
    except RuntimeError as err:
        text = str(err)
        if "option" not in text.lower():
            raise
        detail = [ln.strip() for ln in text.splitlines() if ln.strip()][-1].split(": ", 1)[-1]
        raise ValueError(f"ipopt: Ipopt rejected the options ({detail}) in {ipopt!r}") from None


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


class _Progress(ca.Callback):
    """Ipopt iteration callback: every PROGRESS_EVERY iterations, call ``report`` (if
    any); after each iteration, ask Ipopt to stop when ``stop_requests`` is non-empty
    (the list of :func:`ocp.interrupts.stop_signals_deferred`)."""

    def __init__(self, tr: Transcription, report: Callable[[dict[str, float]], None] | None) -> None:
        ca.Callback.__init__(self)
        self.nx_ = tr.layout.n_w
        self.ng_ = int(tr.lbg.size)
        self.lbg, self.ubg = tr.lbg, tr.ubg
        self.report = report
        self.stop_requests: list[int] = []
        self.count = 0
        self.t0 = time.perf_counter()
        self.construct("progress", {})

    def restart(self, stop_requests: list[int]) -> None:
        """Count from zero again, for a new Ipopt run that stops on ``stop_requests``."""
        self.stop_requests = stop_requests
        self.count = 0
        self.t0 = time.perf_counter()

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:
        return "ret"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        n = ca.nlpsol_out(i)
        if n in ("f",):
            return ca.Sparsity.scalar()
        if n in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx_)
        if n in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng_)
        return ca.Sparsity(0, 0)

    def eval(self, arg: list[ca.DM]) -> list[ca.DM]:
        if self.report is not None and self.count % PROGRESS_EVERY == 0:
            g = np.asarray(arg[ca.nlpsol_out().index("g")]).ravel()
            viol = float(np.max(np.concatenate([[0.0], self.lbg - g, g - self.ubg])))
            self.report(
                {
                    "iteration": self.count,
                    "objective": float(arg[ca.nlpsol_out().index("f")]),
                    "constraint_violation": viol,
                    "elapsed_s": time.perf_counter() - self.t0,
                }
            )
        self.count += 1
        # a nonzero return asks Ipopt to stop (it returns User_Requested_Stop)
        return [ca.DM(1 if self.stop_requests else 0)]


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
    """One transcription with its Ipopt solver, reused by every start tried on it."""

    problem: Problem
    grid: Grid
    ipopt: IpoptOptions
    jit: bool
    tr: Transcription
    nlp_solver: ca.Function
    callback: _Progress
    build_time_s: float
    explicit: Solution | None = None  # computed once if asked for


def _build(problem: Problem, grid: Grid, ipopt: IpoptOptions, progress: Any, jit: bool) -> _Built:
    t_build = time.perf_counter()
    tr = transcribe(problem, grid, jit=jit)
    _check_transcribed_path(tr)
    opts = ipopt.nlpsol_options()
    opts.update(tr.derivatives)
    report = None if not progress else (_print_progress if progress is True else progress)
    cb = _Progress(tr, report)
    opts["iteration_callback"] = cb
    nlp_solver = _build_solver(tr, opts, ipopt)
    return _Built(problem, grid, ipopt, jit, tr, nlp_solver, cb, time.perf_counter() - t_build)


def initial_guess(built: _Built, init: str | Solution) -> tuple[np.ndarray | Solution, dict[str, Any]]:
    """The decision vector of a start, and what to record about it; for a cascade whose
    coarse solve was interrupted, that coarse Solution instead (what exists)."""
    tr, problem = built.tr, built.problem
    info: dict[str, Any] = {"init": init if isinstance(init, str) else f"solution:{init.method}"}
    if isinstance(init, Solution):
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
    coarse_grid = built.grid.halved()
    coarse = _solve_unjudged(_build(problem, coarse_grid, built.ipopt, None, built.jit), ["rest"])
    if coarse.status == INTERRUPTED_STATUS:  # what exists is the coarse iterate
        coarse.stats["interrupted_in"] = f"cascade: the N = {coarse_grid.N} solve"
        return coarse, info
    info["init_iterations"] = coarse.stats["iterations"]
    info["init_status"] = coarse.status
    info["init_wall_time_s"] = coarse.stats["wall_time_s"]
    return guess_from_solution(tr, coarse), info


def _run_ipopt(built: _Built, x0: np.ndarray, info: dict[str, Any], init_time: float) -> Solution:
    """One Ipopt run from ``x0``: the Solution with the status and success decided once."""
    tr = built.tr
    t0 = time.perf_counter()
    with stop_signals_deferred() as stop_requests:
        built.callback.restart(stop_requests)
        result = built.nlp_solver(x0=x0, lbx=tr.lbx, ubx=tr.ubx, lbg=tr.lbg, ubg=tr.ubg)
    wall = time.perf_counter() - t0
    st = built.nlp_solver.stats()
    x_opt = np.asarray(result["x"], dtype=float).ravel()
    g_opt = np.asarray(result["g"], dtype=float).ravel()
    eval_keys = [k for k in st if k.startswith("t_wall_nlp_")]
    viol = float(np.max(np.concatenate([[0.0], tr.lbg - g_opt, g_opt - tr.ubg])))
    outcome = ipopt_outcome(str(st.get("return_status", "unknown")), bool(stop_requests))
    stats: dict[str, Any] = {
        "iterations": int(st.get("iter_count", -1)),
        "objective": float(result["f"]),
        "wall_time_s": wall,
        "build_time_s": built.build_time_s,
        "init_time_s": init_time,
        "nlp_eval_s": float(sum(st[k] for k in eval_keys)),
        "t_wall_nlp": {k: float(st[k]) for k in eval_keys},
        "constraint_violation": viol,
        "n_variables": tr.layout.n_w,
        "n_constraints": int(tr.lbg.size),
        "field_scale_H0": tr.field_scale,
        "return_status": outcome.return_status,
        "interrupted": outcome.interrupted,
        "hint": outcome.hint,
        **info,
    }
    return tr.solution_from(x_opt, stats, status=outcome.status, success=outcome.success)


def _attempt(built: _Built, init: str | Solution) -> Solution:
    t_init = time.perf_counter()
    x0, info = initial_guess(built, init)
    if isinstance(x0, Solution):
        return x0
    return _run_ipopt(built, x0, info, time.perf_counter() - t_init)


def _solve_unjudged(built: _Built, starts: list[str | Solution]) -> Solution:
    """Try ``starts`` in turn until one succeeds (or a stop is requested, or a time limit is
    hit: NO_FALLBACK_STATUSES); the winner, or the first start's failure, with every attempt
    recorded when there was more than one."""
    attempts: list[dict[str, Any]] = []
    first: Solution | None = None
    sol: Solution | None = None
    for init in starts:
        sol = _attempt(built, init)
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
    init: str | Solution = "rest",
    ipopt: IpoptOptions = IpoptOptions(),
    progress: bool | Callable[[dict[str, float]], None] | None = None,
    *,
    jit: bool | str = "auto",
    fallback: bool = False,
    verdict: bool = True,
    explicit: Solution | None = None,
) -> Solution:
    """Transcribe, solve with Ipopt, judge by re-simulation; a :class:`Solution` in physical units.

    Args:
        problem: what to solve.
        grid: the collocation grid.
        init: "rest" (every state Z0, H = 0), "explicit" (the explicit method's solution,
            continued after it stops), "cascade" (solve on N/2 from rest, interpolate), or
            a Solution to resample.
        ipopt: Ipopt options.
        progress: None/False (quiet), True (print a line every PROGRESS_EVERY iterations)
            or a callable receiving a dict (iteration, objective, constraint_violation,
            elapsed_s) as often.
        jit: compile the element Functions with the system C compiler (see
            :func:`ocp.collocation.transcribe`): 1-2 s more to build, about 6 times less
            time in function evaluations. "auto" (default) compiles from
            JIT_AUTO_ELEMENTS collocation elements on, where it pays for itself.
        fallback: when the solve from ``init`` fails, try the other starts of INIT_KINDS
            (in that order) before reporting the failure (not after a time limit);
            stats["attempts"] lists them.
        verdict: judge the result (:func:`ocp.verdict.judge`: re-simulation, tube or
            target, open-loop growth); without it ``verified`` stays False.
        explicit: the explicit method's Solution on this problem, if already computed (with
            the caller's stopping rules): the "explicit" start and the field-bound hint use
            it instead of running the method again.

    The stats dict holds return_status (Ipopt's), interrupted, hint (one sentence, "" on
    success), iterations, objective, wall_time_s, build_time_s, nlp_eval_s (s in all of
    Ipopt's function evaluations), init (the start that produced the Solution),
    init_iterations (the N/2 solve of a cascade), and the verdict's figures
    (resim_error_um, resim_error_ell, open_loop_growth, …).

    Ctrl-C or SIGTERM during Ipopt stops it at the next iteration; the Solution then has
    status "interrupted", the last iterate and the verdict "solver failed: interrupted".
    Ctrl-C during the explicit initial guess raises KeyboardInterrupt as usual; during the
    verdict it is caught and the Solution is returned as interrupted. Bad arguments are a
    ValueError.
    """
    if not isinstance(problem, Problem):
        raise ValueError(f"problem must be an ocp.problem.Problem, got {type(problem).__name__}")
    if not isinstance(grid, Grid):
        raise ValueError(f"grid must be an ocp.collocation.Grid, got {type(grid).__name__}")
    if not isinstance(init, Solution) and not (isinstance(init, str) and init in INIT_KINDS):
        raise ValueError(f"init must be one of {INIT_KINDS} or a Solution, got {init!r}")
    _check_ipopt_options(ipopt)
    if progress is not None and not isinstance(progress, bool) and not callable(progress):
        raise ValueError(f"progress must be None, a bool or a callable, got {progress!r}")
    if isinstance(jit, str) and jit == "auto":
        jit = grid.n_elements >= JIT_AUTO_ELEMENTS
    if not isinstance(jit, (bool, np.bool_)):
        raise ValueError(f"jit must be a bool or 'auto', got {jit!r}")
    if explicit is not None and not isinstance(explicit, Solution):
        raise ValueError(f"explicit must be a Solution or None, got {type(explicit).__name__}")
    built = _build(problem, grid, ipopt, progress, bool(jit))
    built.explicit = explicit
    starts = _fallback_starts(problem, init) if fallback else [init]
    sol = _solve_unjudged(built, starts)
    if not sol.success and sol.status != INTERRUPTED_STATUS and sol.stats.get("return_status") in FIELD_BOUND_STATUSES:
        number = field_bound_hint(problem, built.explicit)
        if number:
            sol.stats["hint"] = f"{sol.stats['hint']}; {number}"
    if not verdict:
        return sol
    try:
        return with_verdict(sol, judge(sol, problem))
    except KeyboardInterrupt:  # during the verdict: the run stops, the iterate is not judged
        stats = {**sol.stats, "interrupted": True, "hint": INTERRUPTED_HINT, "resim_status": "skipped: interrupted"}
        return replace(sol, status=INTERRUPTED_STATUS, success=False, stats=stats)
