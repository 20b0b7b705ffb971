"""Receding-horizon re-planning (MPC) with TVLQR between re-plans.

:class:`MpcController` re-solves the steering problem with the product's
:func:`ocp.solver.solve` (the one Ipopt call site inside) every ``replan_every_tau`` from the
measured state, over a window of ``window_tau`` (the path shifted in time with
:class:`ocp.paths.TimeShift`), in a tightened tube (``tube_fraction`` of ε) and within the
coils' bound |H| ≤ Hmax, primal warm-started from the previous plan shifted to the new start;
between re-plans a TVLQR (:mod:`ocp.control.tvlqr`) around the current plan runs at every
measurement. Ipopt's multipliers cannot be passed to ``solve`` today (see the README); a
re-plan whose solve fails keeps the previous plan. A stop request during a re-plan stops the
execution (it is never recorded as a failed re-plan).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from models.swimmer import SwimmerModel
from models.validation import positive_number
from ocp.collocation import Grid
from ocp.control.linearise import lab_jacobians
from ocp.control.plan import default_hmax_mT, plan_eps_um
from ocp.control.tvlqr import LqrWeights, Tvlqr, tvlqr
from ocp.interrupts import StopRequested, check_stop
from ocp.paths import TimeShift
from ocp.problem import Problem
from ocp.solution import Solution
from ocp.solver import INTERRUPTED_STATUS, IpoptOptions, solve

DEFAULT_REPLAN_EVERY_TAU: float = 25.0
"""Time between two MPC re-plans (τ): three re-plans over a 100 τ scenario."""
DEFAULT_WINDOW_TAU: float = 30.0
"""Horizon of an MPC re-plan (τ): longer than the re-plan period, so a plan never runs out."""
DEFAULT_MPC_MAX_ITER: int = 80
"""Ipopt iteration cap of a re-plan; warm-started re-plans take 10-40 iterations, one that
needs more keeps the previous plan."""
DEFAULT_RETURN_TAU: float = 10.0
"""Time (τ) in which a re-plan's reference rejoins the path from the measured position."""
DEFAULT_TUBE_FRACTION: float = 0.5
"""Fraction of the tube radius used by the re-plans (the rest is the margin for execution
error; TVLQR deviations from the plan under 10 % mismatch reach about half the circle's tube)."""
START_INSIDE_FRACTION: float = 0.9
"""A re-plan's start is kept this fraction of the tube radius from the path (see
MpcController.start_offset)."""


@dataclass(frozen=True)
class MpcSettings:
    """Receding-horizon re-planning.

    Attributes:
        replan_every_tau: time between re-plans (τ), rounded to whole feedback intervals.
        window_tau: horizon of each re-plan (τ), cut at the end of the scenario.
        max_iter: Ipopt iteration limit of a re-plan.
        return_tau: a start outside the tube would make the re-plan infeasible; its
            reference then starts offset towards the measured position and rejoins the path
            within this time (τ) (:class:`ocp.paths.TimeShift`, see
            ``MpcController.start_offset``).
        tube_fraction: re-plans use this fraction of the scenario's tube radius, keeping the
            rest as a margin for execution error (constraint tightening: an energy-optimal
            plan rides its tube's boundary, so a plan in the full tube leaves no margin).
        replan_at_start: re-plan at t = 0 from the measured start too (else the first
            period follows the nominal plan).
    """

    replan_every_tau: float = DEFAULT_REPLAN_EVERY_TAU
    window_tau: float = DEFAULT_WINDOW_TAU
    max_iter: int = DEFAULT_MPC_MAX_ITER
    return_tau: float = DEFAULT_RETURN_TAU
    tube_fraction: float = DEFAULT_TUBE_FRACTION
    replan_at_start: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "replan_every_tau", positive_number("replan_every_tau", self.replan_every_tau))
        object.__setattr__(self, "window_tau", positive_number("window_tau", self.window_tau))
        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, (int, np.integer)) or self.max_iter < 1:
            raise ValueError(f"max_iter must be a positive integer, got {self.max_iter!r}")
        object.__setattr__(self, "return_tau", positive_number("return_tau", self.return_tau))
        f = positive_number("tube_fraction", self.tube_fraction)
        if f > 1:
            raise ValueError(f"tube_fraction must lie in (0, 1], got {self.tube_fraction!r}")
        object.__setattr__(self, "tube_fraction", f)
        if not isinstance(self.replan_at_start, (bool, np.bool_)):
            raise ValueError(f"replan_at_start must be a bool, got {self.replan_at_start!r}")


@dataclass(frozen=True)
class ReplanRecord:
    """One re-plan: when, how it went, what it cost.

    Attributes:
        t_s: execution-clock time of the re-plan (s).
        status: Ipopt's status (or "error: ..." for a re-plan that could not be stated).
        accepted: whether its plan replaced the previous one.
        iterations: Ipopt iterations.
        wall_s, cpu_s: wall and CPU time of the whole re-plan (transcription, solve,
            re-simulation, new TVLQR gains).
        solve_wall_s: wall time of the Ipopt call alone.
        resim_error_um: the window plan's open-loop re-simulation error (μm).
    """

    t_s: float
    status: str
    accepted: bool
    iterations: int
    wall_s: float
    cpu_s: float
    solve_wall_s: float
    resim_error_um: float


def shifted(sol: Solution, t_shift_s: float) -> Solution:
    """The part of ``sol`` from its mesh time nearest ``t_shift_s`` on, with that time as 0."""
    e0 = int(np.argmin(np.abs(sol.t - t_shift_s)))
    e0 = min(e0, len(sol.t) - 2)
    coll = None
    if sol.collocation is not None:
        coll = dict(sol.collocation)
        coll["Xc"] = np.asarray(sol.collocation["Xc"])[e0:].tolist()
    return Solution(
        method=sol.method,
        params=sol.params,
        t=sol.t[e0:] - sol.t[e0],
        Z=sol.Z[e0:].copy(),
        H=sol.H[e0:].copy(),
        D=sol.D[e0:].copy() if len(sol.D) == len(sol.t) else sol.D,
        status=sol.status,
        success=sol.success,
        control=sol.control,
        p_ref=None if sol.p_ref is None else sol.p_ref[e0:].copy(),
        energy_mT2_s=float("nan"),
        stats={k: v for k, v in sol.stats.items() if k in ("grid", "eps_um", "mode")},
        collocation=coll,
    )


class MpcController:
    """Re-planning every ``replan_every`` intervals, TVLQR around the current plan in between.

    Stateful (one per execution): :meth:`command` is called once per feedback interval, in
    order. ``records`` holds one :class:`ReplanRecord` per re-plan.
    """

    name = "mpc"

    def __init__(
        self,
        problem: Problem,
        grid: Grid,
        plan: Solution,
        settings: MpcSettings = MpcSettings(),
        weights: LqrWeights = LqrWeights(),
        *,
        hmax_mT: float | None = None,
        per_interval: int = 1,
        model: SwimmerModel | None = None,
        nominal: Tvlqr | None = None,
    ) -> None:
        if not isinstance(problem, Problem):
            raise ValueError(f"problem must be an ocp.problem.Problem, got {type(problem).__name__}")
        if not isinstance(settings, MpcSettings):
            raise ValueError(f"settings must be an MpcSettings, got {type(settings).__name__}")
        self.problem = problem
        self.grid = grid
        self.settings = settings
        self.weights = weights
        self.per_interval = int(per_interval)
        self.model = problem.model if model is None else model
        self.jacobians = lab_jacobians(self.model)
        self.eps_um = problem.eps_um if problem.mode == "tube" else plan_eps_um(plan)
        self.hmax_mT = default_hmax_mT(plan, problem.hmax_mT) if hmax_mT is None else float(hmax_mT)
        self.nominal = nominal if nominal is not None else tvlqr(
            plan, weights, hmax_mT=self.hmax_mT, per_interval=self.per_interval, model=self.model, eps_um=self.eps_um,
            jacobians=self.jacobians,
        )
        self.clock = self.nominal.grid.t_s
        h_ctrl_tau = problem.T_s / grid.N / problem.params.scales.time_s
        self.control_h_s = problem.T_s / grid.N
        every_ctrl = max(1, int(round(settings.replan_every_tau / h_ctrl_tau)))
        self.window_ctrl = max(every_ctrl, int(round(settings.window_tau / h_ctrl_tau)))
        self.replan_every = every_ctrl * self.per_interval  # in feedback intervals
        self.current = self.nominal
        self.k_start = 0
        self.records: list[ReplanRecord] = []

    def start_offset(self, t0: float, Z_meas: np.ndarray) -> tuple[float, float]:
        """Offset (μm) of the re-plan's reference start from the path: the part of the gap
        beyond START_INSIDE_FRACTION of the tube radius (zero for a start well inside the
        tube, so the re-plan's tube is the scenario's; otherwise the start sits just inside
        the re-plan's tube, which closes back onto the scenario's within ``return_tau``)."""
        pb = self.problem
        if pb.mode != "tube" or pb.eps_um is None:
            return (0.0, 0.0)
        gap = Z_meas[:2] - pb.path.sample(np.array([t0]))[0]
        dist = float(np.linalg.norm(gap))
        inside = START_INSIDE_FRACTION * self.settings.tube_fraction * pb.eps_um
        if dist <= inside:
            return (0.0, 0.0)
        off = gap * (dist - inside) / dist
        return (float(off[0]), float(off[1]))

    def window_problem(self, t0: float, Z_meas: np.ndarray) -> tuple[Problem, int]:
        """The re-plan's problem from the measured state at clock time t0 (s), and its number
        of control intervals; ValueError when it cannot be stated (e.g. D below δ)."""
        pb = self.problem
        n_ctrl = int(round((pb.T_s - t0) / self.control_h_s))
        n_win = min(self.window_ctrl, n_ctrl)
        path = None
        if pb.path is not None:
            ret = min(self.settings.return_tau * pb.params.scales.time_s, n_win * self.control_h_s)
            path = TimeShift(pb.path, t0, self.start_offset(t0, Z_meas), ret)
        kw: dict[str, Any] = {"hmax_mT": self.hmax_mT}  # a plan beyond the coils is no plan
        if pb.mode == "tube" and pb.eps_um is not None:
            kw["eps_um"] = self.settings.tube_fraction * pb.eps_um
        window = replace(pb, **kw, path=path, T_s=n_win * self.control_h_s, Z0=tuple(float(v) for v in Z_meas),
                         theta0_rad=float(Z_meas[2]), rest_at_end=pb.rest_at_end and n_win == n_ctrl)
        return window, n_win

    def _replan(self, k: int, Z_meas: np.ndarray) -> None:
        t0 = float(self.clock[k])
        wall0, cpu0 = time.perf_counter(), time.process_time()
        try:
            window, n_win = self.window_problem(t0, Z_meas)
        except ValueError as err:
            self.records.append(ReplanRecord(t0, f"error: {err}", False, 0, time.perf_counter() - wall0, time.process_time() - cpu0, 0.0, float("nan")))
            return
        init = shifted(self.current.plan, t0 - self.current.t0_s)
        ipopt = replace(IpoptOptions(), max_iter=self.settings.max_iter)
        sol = solve(window, replace(self.grid, N=n_win), init=init, ipopt=ipopt)
        check_stop("an MPC re-plan")  # a solve cut short by a stop is no failed re-plan
        if sol.status == INTERRUPTED_STATUS:
            raise StopRequested("an MPC re-plan was interrupted")
        accepted = sol.success
        if accepted:
            self.current = tvlqr(
                sol, self.weights, hmax_mT=self.hmax_mT, per_interval=self.per_interval, model=self.model,
                eps_um=self.eps_um, t0_s=t0, jacobians=self.jacobians,
            )
            self.k_start = k
        self.records.append(
            ReplanRecord(
                t_s=t0,
                status=sol.status,
                accepted=accepted,
                iterations=int(sol.stats.get("iterations", -1)),
                wall_s=time.perf_counter() - wall0,
                cpu_s=time.process_time() - cpu0,
                solve_wall_s=float(sol.stats.get("wall_time_s", float("nan"))),
                resim_error_um=float(sol.stats.get("resim_error_um", float("nan"))),
            )
        )

    def command(self, k: int, Z_meas: np.ndarray) -> tuple[np.ndarray, bool]:
        """The field on interval k (body frame of the current plan, mT) and saturation flag."""
        if k % self.replan_every == 0 and (k > 0 or self.settings.replan_at_start):
            self._replan(k, np.asarray(Z_meas, dtype=float))
        j = k - self.k_start
        if j >= self.current.grid.n:  # the window ran out (re-plans failed): back to the plan
            self.current, self.k_start, j = self.nominal, 0, k
        return self.current.command(j, Z_meas)

    def theta_ref(self, t_clock_s: np.ndarray) -> np.ndarray:
        """Heading of the current reference (rad) at execution-clock times."""
        return self.current.theta_ref(t_clock_s)


__all__ = ["MpcController", "MpcSettings", "ReplanRecord", "shifted"]
