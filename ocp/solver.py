"""Solve a :class:`ocp.problem.Problem` with Ipopt on a collocation grid, and check the
result by re-simulating its fields with CVODES.

``solve`` returns a :class:`ocp.solution.Solution` (method "ocp", piecewise-constant
fields) whatever Ipopt reports: on failure it carries the last iterate, ``success`` is
False and ``status`` is Ipopt's return status. ``success`` accepts "Solve_Succeeded" and
"Solved_To_Acceptable_Level" (see ``ACCEPTED_STATUSES``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import casadi as ca
import numpy as np

from models.simulate import simulate_nd
from ocp.collocation import Grid, Transcription, transcribe
from ocp.problem import Problem
from ocp.solution import Solution

ACCEPTED_STATUSES: tuple[str, ...] = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
"""Ipopt return statuses counted as success."""
PROGRESS_EVERY: int = 10
"""Ipopt iterations between two progress lines."""
RESIM_RTOL: float = 1e-10
"""CVODES relative tolerance of the re-simulation."""
RESIM_ATOL: float = 1e-12
"""CVODES absolute tolerance of the re-simulation (ℓ, rad)."""
INIT_KINDS: tuple[str, ...] = ("rest", "explicit", "cascade")
SAME_TIME_REL: float = 1e-12
"""Times closer than this (relative to max(1, T/τ)) are one re-simulation output time
(a Radau element's last point and the next element's start)."""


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


class _Progress(ca.Callback):
    """Ipopt iteration callback: every PROGRESS_EVERY iterations, call ``report``."""

    def __init__(self, tr: Transcription, report: Callable[[dict[str, float]], None]) -> None:
        ca.Callback.__init__(self)
        self.nx_ = tr.layout.n_w
        self.ng_ = int(tr.lbg.size)
        self.lbg, self.ubg = tr.lbg, tr.ubg
        self.report = report
        self.count = 0
        self.t0 = time.perf_counter()
        self.construct("progress", {})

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
        if self.count % PROGRESS_EVERY == 0:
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
        return [ca.DM(0)]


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
        collocation=None,
    )


def explicit_guess(problem: Problem) -> Solution:
    """The explicit method's Solution for the problem's path and start."""
    from ocp import explicit

    if problem.path is None:
        raise ValueError("init='explicit' needs a path (point mode has none)")
    theta0 = float(problem.initial_state[2])
    return explicit.track(problem.params, problem.path, problem.T_s, theta0_rad=theta0, Z0=problem.initial_state)


# ---- re-simulation ----------------------------------------------------------------------
def resimulate(tr: Transcription, x_opt: np.ndarray) -> dict[str, Any]:
    """Re-simulate the optimal piecewise-constant fields with CVODES (tight tolerances).

    Returns the max over mesh and collocation times of |p_resim − p_colloc| (ℓ and μm),
    the max state deviation, and the integrator's status.
    """
    lay = tr.layout
    Xm, Xc, _ = lay.unpack(x_opt)
    H = tr.fields(x_opt)[tr.control_of_element]  # per element
    # all distinct times: element starts, collocation points, final time
    t_all = np.concatenate([tr.mesh, tr.t_colloc])
    Z_all = np.concatenate([Xm, Xc])
    order = np.argsort(t_all, kind="stable")
    t_all, Z_all = t_all[order], Z_all[order]
    keep = np.concatenate([[True], np.diff(t_all) > SAME_TIME_REL * max(1.0, tr.problem.T_nd)])
    t_all, Z_all = t_all[keep], Z_all[keep]
    elem = np.clip(np.searchsorted(tr.mesh, t_all[:-1], side="right") - 1, 0, lay.Ne - 1)
    res = simulate_nd(tr.problem.model, Xm[0], t_all, H[elem], frame="body", kind="pwc", rtol=RESIM_RTOL, atol=RESIM_ATOL)
    dev = res.Z - Z_all
    pos = np.linalg.norm(dev[:, :2], axis=1)
    err = float(np.nanmax(pos)) if res.success else float("inf")
    return {
        "resim_error_ell": err,
        "resim_error_um": err * tr.problem.params.scales.length_um,
        "resim_error_end_ell": float(pos[-1]) if res.success else float("inf"),
        "resim_state_error_max": float(np.nanmax(np.abs(dev))) if res.success else float("inf"),
        "resim_status": res.status,
    }


# ---- solve ------------------------------------------------------------------------------
def solve(
    problem: Problem,
    grid: Grid = Grid(),
    init: str | Solution = "rest",
    ipopt: IpoptOptions = IpoptOptions(),
    progress: bool | Callable[[dict[str, float]], None] | None = None,
    *,
    jit: bool = False,
) -> Solution:
    """Transcribe, solve with Ipopt, re-simulate; a :class:`Solution` in physical units.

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
            :func:`ocp.collocation.transcribe`): a few seconds more to build, several
            times less time in function evaluations.

    The stats dict holds return_status, success, iterations, objective, wall_time_s,
    build_time_s, t_wall_nlp_fg (s in Ipopt's function evaluations), init,
    init_iterations (the N/2 solve of a cascade), resim_error_ell, resim_error_um.
    """
    if not isinstance(problem, Problem):
        raise ValueError(f"problem must be an ocp.problem.Problem, got {type(problem).__name__}")
    if not isinstance(grid, Grid):
        raise ValueError(f"grid must be an ocp.collocation.Grid, got {type(grid).__name__}")
    if not isinstance(init, Solution) and init not in INIT_KINDS:
        raise ValueError(f"init must be one of {INIT_KINDS} or a Solution, got {init!r}")
    t_build = time.perf_counter()
    tr = transcribe(problem, grid, jit=jit)
    opts = ipopt.nlpsol_options()
    opts.update(tr.derivatives)
    cb = None
    if progress:
        cb = _Progress(tr, _print_progress if progress is True else progress)
        opts["iteration_callback"] = cb
    nlp_solver = ca.nlpsol("ocp", "ipopt", tr.nlp, opts)
    build_time = time.perf_counter() - t_build

    init_stats: dict[str, Any] = {"init": init if isinstance(init, str) else f"solution:{init.method}"}
    t_init = time.perf_counter()
    if isinstance(init, Solution):
        x0 = guess_from_solution(tr, init)
    elif init == "rest":
        x0 = rest_guess(tr)
    elif init == "explicit":
        guess = explicit_guess(problem)
        init_stats["init_explicit_status"] = guess.status
        init_stats["init_explicit_t_end_s"] = float(guess.t[-1])
        x0 = guess_from_solution(tr, guess)
    else:  # cascade
        coarse = solve(problem, grid.halved(), init="rest", ipopt=ipopt, jit=jit)
        init_stats["init_iterations"] = coarse.stats["iterations"]
        init_stats["init_status"] = coarse.status
        init_stats["init_wall_time_s"] = coarse.stats["wall_time_s"]
        x0 = guess_from_solution(tr, coarse)
    init_time = time.perf_counter() - t_init

    t0 = time.perf_counter()
    result = nlp_solver(x0=x0, lbx=tr.lbx, ubx=tr.ubx, lbg=tr.lbg, ubg=tr.ubg)
    wall = time.perf_counter() - t0
    st = nlp_solver.stats()
    x_opt = np.asarray(result["x"], dtype=float).ravel()
    g_opt = np.asarray(result["g"], dtype=float).ravel()
    status = str(st.get("return_status", "unknown"))
    fg_keys = [k for k in st if k.startswith("t_wall_nlp_")]
    viol = float(np.max(np.concatenate([[0.0], tr.lbg - g_opt, g_opt - tr.ubg])))
    stats: dict[str, Any] = {
        "return_status": status,
        "success": status in ACCEPTED_STATUSES,
        "iterations": int(st.get("iter_count", -1)),
        "objective": float(result["f"]),
        "wall_time_s": wall,
        "build_time_s": build_time,
        "init_time_s": init_time,
        "t_wall_nlp_fg": float(sum(st[k] for k in fg_keys)),
        "t_wall_nlp": {k: float(st[k]) for k in fg_keys},
        "constraint_violation": viol,
        "n_variables": tr.layout.n_w,
        "n_constraints": int(tr.lbg.size),
        "field_scale_H0": tr.field_scale,
    }
    stats.update(init_stats)
    stats.update(resimulate(tr, x_opt))
    sol = tr.solution_from(x_opt, stats)
    return sol


def solve_transcription(tr: Transcription, x0: np.ndarray, ipopt: IpoptOptions = IpoptOptions()) -> tuple[np.ndarray, dict[str, Any]]:
    """Solve an already built transcription from ``x0``; (x_opt, Ipopt stats)."""
    nlp_solver = ca.nlpsol("ocp", "ipopt", tr.nlp, {**ipopt.nlpsol_options(), **tr.derivatives})
    result = nlp_solver(x0=x0, lbx=tr.lbx, ubx=tr.ubx, lbg=tr.lbg, ubg=tr.ubg)
    return np.asarray(result["x"], dtype=float).ravel(), dict(nlp_solver.stats())
