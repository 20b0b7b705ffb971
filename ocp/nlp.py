"""The one Ipopt call site: options, the iteration callback, building and running an NLP.

Every NLP of the product (the collocation of :mod:`ocp.solver`, the gait cycle, the long
move's cycle-scale plan) is built with :func:`build_ipopt` and solved with :func:`run_nlp`,
which give it the same :class:`IterationCallback`:

* progress: every PROGRESS_EVERY iterations a report (iteration, objective, constraint
  violation, elapsed time) to a callable, if one is given;
* the best feasible iterate: with ``keep_best_feasible`` the iterate of least objective among
  those satisfying bounds and constraints to ``feasibility_tol`` is kept (Ipopt returns its
  last iterate, which at an iteration cap need not be feasible);
* stopping: after each iteration Ipopt is asked to stop when a stop signal was received
  (:func:`ocp.interrupts.stop_requested`); the run is then reported ``interrupted`` and its
  status is never mistaken for a result.

:class:`NlpRun` holds what one run returns (point, multipliers, Ipopt's status and counts,
wall and CPU time, the largest violation, whether it was interrupted). Nondimensional: the
NLPs are written in the model's units.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from typing import Any

import casadi as ca
import numpy as np

from ocp.interrupts import stop_on_signals, stop_requested

ACCEPTED_STATUSES: tuple[str, ...] = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
"""Ipopt return statuses counted as success."""
INTERRUPTED_STATUS: str = "interrupted"
"""Status of a run stopped by Ctrl-C (SIGINT) or SIGTERM."""
PROGRESS_EVERY: int = 10
"""Ipopt iterations between two progress reports."""
WARM_START_PUSH: float = 1e-9
"""Ipopt's warm_start_{bound,slack_bound,mult_bound}_push and _frac for a primal-dual
start: the warm-started point is kept where it is, not pushed into the interior."""

Report = Callable[[dict[str, float]], None]
"""A progress report: called with iteration, objective, constraint_violation, elapsed_s."""
ABANDONED_STATUS: str = "Start_Abandoned"
"""Status of a run stopped by the fail-fast rule (:class:`FailFast`): its iterates were not
approaching feasibility, and another start was waiting."""
BUDGET_STATUS: str = "Wall_Budget_Exhausted"
"""Status of a run stopped because the command's total wall budget ran out."""


@dataclass(frozen=True)
class FailFast:
    """When a start is abandoned for the next one: its iterates are not approaching feasibility.

    Measured on the circle scenario (N = 80, tube 0.5 μm), whose explicit start runs 1 112
    iterations to Infeasible_Problem_Detected while the rest start solves in 450: from the
    explicit start the constraint violation jumps from 2.2e-2 to 62 within 50 iterations and
    then stalls at 1.572 (less than 0.1 % change over the last 700 iterations); from rest it
    starts at 0.16, rises to 0.66 and then falls by 10-50 % every 100 iterations to 5e-8.

    Attributes:
        min_growth_iterations: no divergence decision before this many iterations (Ipopt's
            first steps from a near-feasible start may leave it; on the circle the explicit
            start's violation is 94 at iteration 10).
        min_iterations: no stall decision before this many iterations.
        window: iterations over which progress is measured.
        stall_ratio: a stall is a violation at the end of the window at least this fraction of
            the violation at its start, while infeasible (1e-2 = "less than 1 % progress").
        growth_factor, growth_floor: divergence is a violation above growth_factor × the least
            one seen so far and above growth_floor (nondimensional).
        infeasible_above: violation above which an iterate is infeasible (nondimensional).
    """

    min_growth_iterations: int = 10
    min_iterations: int = 200
    window: int = 100
    stall_ratio: float = 0.99
    growth_factor: float = 1000.0
    growth_floor: float = 1.0
    infeasible_above: float = 1e-6

    def verdict(self, history: list[float]) -> str:
        """"" while the run may go on, else why it is abandoned (``history``: the violation at
        every iteration so far)."""
        k = len(history)
        if k == 0:
            return ""
        v = history[-1]
        least = min(history)
        if k >= self.min_growth_iterations and v > self.growth_floor and v > self.growth_factor * least:
            return f"the constraint violation grew to {v:.3g}, {v / max(least, 1e-300):.3g} times the least seen ({least:.3g})"
        if k >= max(self.min_iterations, self.window + 1) and v > self.infeasible_above:
            before = history[-1 - self.window]
            if v >= self.stall_ratio * before:
                return (f"the constraint violation stalled at {v:.3g} (from {before:.3g} {self.window} iterations "
                        "earlier)")
        return ""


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
        mu_init, bound_push, bound_frac: the barrier's start and how far the initial
            point is pushed inside its bounds (Ipopt's defaults).
        warm_start_init_point, warm_start_*: a primal-dual start ("yes" with the
            multipliers given; :meth:`warm`).
        mumps_pivot_order: MUMPS's ordering (7: automatic, Ipopt's default; 0: AMD).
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
    mu_init: float = 0.1
    bound_push: float = 1e-2
    bound_frac: float = 1e-2
    warm_start_init_point: str = "no"
    warm_start_bound_push: float = 1e-3
    warm_start_bound_frac: float = 1e-3
    warm_start_slack_bound_push: float = 1e-3
    warm_start_slack_bound_frac: float = 1e-3
    warm_start_mult_bound_push: float = 1e-3
    mumps_pivot_order: int = 7

    def warm(self, mu_init: float) -> "IpoptOptions":
        """These options for a primal-dual warm start with barrier parameter ``mu_init``."""
        p = WARM_START_PUSH
        return replace(
            self, warm_start_init_point="yes", mu_init=mu_init, warm_start_bound_push=p, warm_start_bound_frac=p,
            warm_start_slack_bound_push=p, warm_start_slack_bound_frac=p, warm_start_mult_bound_push=p,
        )

    def nlpsol_options(self) -> dict[str, Any]:
        """Options dict for ``casadi.nlpsol(..., 'ipopt', opts)``."""
        ip = asdict(self)
        ip["max_wall_time"] = ip.pop("max_wall_time_s")
        ip["sb"] = "yes"  # no banner
        return {"ipopt": ip, "print_time": False}


def violation(x: np.ndarray, g: np.ndarray, lbx: np.ndarray, ubx: np.ndarray, lbg: np.ndarray, ubg: np.ndarray) -> float:
    """Largest violation of a bound or constraint row (inf when not finite)."""
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(g))):
        return math.inf
    rows = float(np.max(np.maximum(lbg - g, g - ubg), initial=0.0))
    bounds = float(np.max(np.maximum(lbx - x, x - ubx), initial=0.0))
    return max(rows, bounds, 0.0)


class IterationCallback(ca.Callback):
    """Ipopt's iteration callback (see the module doc): progress, best feasible iterate, stop.

    Built once per nlpsol (Ipopt holds it); :meth:`reset` before each run sets its bounds and
    counts from zero.
    """

    def __init__(self, n_x: int, n_g: int, *, report: Report | None = None, keep_best_feasible: bool = False,
                 feasibility_tol: float = 0.0, name: str = "iteration") -> None:
        ca.Callback.__init__(self)
        self.n_x, self.n_g = int(n_x), int(n_g)
        self.report = report
        self.keep_best_feasible = bool(keep_best_feasible)
        self.feasibility_tol = float(feasibility_tol)
        self.reset(np.zeros(self.n_x), np.zeros(self.n_x), np.zeros(self.n_g), np.zeros(self.n_g))
        self.construct(name, {})

    def reset(self, lbx: np.ndarray, ubx: np.ndarray, lbg: np.ndarray, ubg: np.ndarray, *,
              fail_fast: FailFast | None = None, deadline: float | None = None) -> None:
        """Before a run: its bounds, its fail-fast rule (None: run to the end) and its deadline
        (time.monotonic(); None: none); nothing kept, count from zero."""
        self.bounds = tuple(np.asarray(b, dtype=float).ravel() for b in (lbx, ubx, lbg, ubg))
        self.best: tuple[float, np.ndarray, float] | None = None
        self.least_infeasible: tuple[float, np.ndarray, float, int] | None = None
        self.history: list[float] = []
        self.fail_fast, self.deadline = fail_fast, deadline
        self.count = 0
        self.stopped = False
        self.abandoned = ""
        self.out_of_budget = False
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
        name = ca.nlpsol_out(i)
        if name == "f":
            return ca.Sparsity.scalar()
        if name in ("x", "lam_x"):
            return ca.Sparsity.dense(self.n_x)
        if name in ("g", "lam_g"):
            return ca.Sparsity.dense(self.n_g)
        return ca.Sparsity(0, 0)

    def eval(self, arg: list[Any]) -> list[Any]:
        names = ca.nlpsol_out()
        if self.report is not None and self.count % PROGRESS_EVERY == 0:
            g = np.asarray(arg[names.index("g")], dtype=float).ravel()
            lbg, ubg = self.bounds[2], self.bounds[3]
            viol = float(np.max(np.concatenate([[0.0], lbg - g, g - ubg])))
            self.report({"iteration": self.count, "objective": float(arg[names.index("f")]),
                         "constraint_violation": viol, "elapsed_s": time.perf_counter() - self.t0})
        x = np.asarray(arg[names.index("x")], dtype=float).ravel()
        g = np.asarray(arg[names.index("g")], dtype=float).ravel()
        f = float(arg[names.index("f")])
        viol = violation(x, g, *self.bounds)
        self.history.append(viol)
        if self.keep_best_feasible and viol <= self.feasibility_tol and (self.best is None or f < self.best[0]):
            self.best = (f, x.copy(), viol)
        if self.least_infeasible is None or viol < self.least_infeasible[0]:
            self.least_infeasible = (viol, x.copy(), f, self.count)
        self.count += 1
        # a nonzero return asks Ipopt to stop (it returns User_Requested_Stop)
        if stop_requested():
            self.stopped = True
            return [ca.DM(1)]
        if self.deadline is not None and time.monotonic() > self.deadline:
            self.out_of_budget = True
            return [ca.DM(1)]
        if self.fail_fast is not None:
            self.abandoned = self.fail_fast.verdict(self.history)
            if self.abandoned:
                return [ca.DM(1)]
        return [ca.DM(0)]


def build_ipopt(name: str, nlp: dict[str, Any], ipopt: IpoptOptions, callback: IterationCallback | None = None,
                extra: dict[str, Any] | None = None) -> ca.Function:
    """``casadi.nlpsol(name, "ipopt", nlp, options)`` with the callback and ``extra`` options
    (user derivative Functions); options Ipopt rejects are a ValueError (one line)."""
    opts = ipopt.nlpsol_options()
    if extra:
        opts.update(extra)
    if callback is not None:
        opts["iteration_callback"] = callback
    try:
        return ca.nlpsol(name, "ipopt", nlp, opts)
    except RuntimeError as err:
        text = str(err)
        if "option" not in text.lower():
            raise
        detail = [ln.strip() for ln in text.splitlines() if ln.strip()][-1].split(": ", 1)[-1]
        raise ValueError(f"ipopt: Ipopt rejected the options ({detail}) in {ipopt!r}") from None


@dataclass(frozen=True)
class NlpRun:
    """What one solver run returned (nondimensional, as the NLP).

    Attributes:
        x, f, g, lam_g, lam_x: the returned point, objective, constraint values, multipliers.
        return_status: the solver's own status ("User_Requested_Stop" after a stop request).
        status: ``return_status``, or INTERRUPTED_STATUS when a stop was requested.
        success: an accepted status of a run that was not interrupted.
        interrupted: a stop signal was received during the run.
        iterations: the solver's iteration count.
        wall_s, cpu_s: time of the run (s).
        max_violation: largest bound or constraint violation of ``x``.
        best_feasible: (f, x, violation) of the best feasible iterate seen, when kept.
        stats: the solver's own statistics (``Function.stats()``).
        abandoned: why the fail-fast rule stopped the run ("" when it did not); status
            ABANDONED_STATUS.
        out_of_budget: the deadline stopped the run; status BUDGET_STATUS.
        least_infeasible: (violation, x, f, iteration) of the least infeasible iterate seen
            (the best iterate to keep when the run fails), None without a callback.
        history: the constraint violation (rows and bounds) at every iteration.
    """

    x: np.ndarray
    f: float
    g: np.ndarray
    lam_g: np.ndarray
    lam_x: np.ndarray
    return_status: str
    status: str
    success: bool
    interrupted: bool
    iterations: int
    wall_s: float
    cpu_s: float
    max_violation: float
    best_feasible: tuple[float, np.ndarray, float] | None
    stats: dict[str, Any]
    abandoned: str = ""
    out_of_budget: bool = False
    least_infeasible: tuple[float, np.ndarray, float, int] | None = None
    history: tuple[float, ...] = ()


def run_nlp(solver: ca.Function, *, x0: np.ndarray, lbx: np.ndarray, ubx: np.ndarray, lbg: np.ndarray, ubg: np.ndarray,
            p: np.ndarray | None = None, lam_g0: np.ndarray | None = None, lam_x0: np.ndarray | None = None,
            callback: IterationCallback | None = None, status_of: Callable[[dict[str, Any]], str] | None = None,
            fail_fast: FailFast | None = None, deadline: float | None = None) -> NlpRun:
    """One run of ``solver`` from ``x0`` within a stop guard (see the module doc).

    ``callback`` is the IterationCallback the solver was built with (reset here);
    ``status_of`` reads the status from the solver's stats for solvers other than Ipopt
    (fatrop), default ``stats["return_status"]``; ``fail_fast`` abandons a run whose iterates
    do not approach feasibility (status ABANDONED_STATUS); ``deadline`` (time.monotonic())
    stops it when the time is up (status BUDGET_STATUS). Both need the callback.
    """
    args: dict[str, Any] = {"x0": x0, "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}
    if p is not None:
        args["p"] = p
    if lam_g0 is not None:
        args["lam_g0"] = lam_g0
    if lam_x0 is not None:
        args["lam_x0"] = lam_x0
    if callback is not None:
        callback.reset(lbx, ubx, lbg, ubg, fail_fast=fail_fast, deadline=deadline)
    t0, c0 = time.perf_counter(), time.process_time()
    with stop_on_signals() as flag:
        result = solver(**args)
        # any pending stop request: this run's outcome is not a result (not only a signal
        # received during it: one received before stops Ipopt at its first iteration)
        interrupted = bool(flag) or bool(callback is not None and callback.stopped)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    st = dict(solver.stats())
    return_status = status_of(st) if status_of is not None else str(st.get("return_status", "unknown"))
    x = np.asarray(result["x"], dtype=float).ravel()
    g = np.asarray(result["g"], dtype=float).ravel()
    abandoned = "" if callback is None or interrupted else callback.abandoned
    out_of_budget = bool(callback is not None and not interrupted and not abandoned and callback.out_of_budget)
    status = INTERRUPTED_STATUS if interrupted else (ABANDONED_STATUS if abandoned else (BUDGET_STATUS if out_of_budget else return_status))
    return NlpRun(
        x=x, f=float(result["f"]), g=g,
        lam_g=np.asarray(result["lam_g"], dtype=float).ravel(), lam_x=np.asarray(result["lam_x"], dtype=float).ravel(),
        return_status=return_status, status=status,
        success=status in ACCEPTED_STATUSES, interrupted=interrupted,
        iterations=int(st.get("iter_count", -1)), wall_s=wall, cpu_s=cpu,
        max_violation=violation(x, g, np.asarray(lbx, dtype=float), np.asarray(ubx, dtype=float),
                                np.asarray(lbg, dtype=float), np.asarray(ubg, dtype=float)),
        best_feasible=None if callback is None else callback.best, stats=st, abandoned=abandoned,
        out_of_budget=out_of_budget, least_infeasible=None if callback is None else callback.least_infeasible,
        history=() if callback is None else tuple(callback.history),
    )


__all__ = [
    "ABANDONED_STATUS",
    "ACCEPTED_STATUSES",
    "BUDGET_STATUS",
    "FailFast",
    "INTERRUPTED_STATUS",
    "IpoptOptions",
    "IterationCallback",
    "NlpRun",
    "PROGRESS_EVERY",
    "Report",
    "WARM_START_PUSH",
    "build_ipopt",
    "run_nlp",
    "violation",
]
