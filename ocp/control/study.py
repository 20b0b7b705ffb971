"""The execution study's library side: its settings, its plans and their checks, its draws.

Does a plan survive execution on a swimmer that is not the nominal one? For each scenario
(a :class:`StudyCase`: the problem, its grid and start, its tube radius) the study

1. plans it (:func:`make_plan`: ``ocp.solver.solve`` from the scenario's start, with the
   fallback starts, on the scenario's own grid, Ipopt's progress reported), and the plan MPC
   starts from (:func:`make_mpc_plan`: the same problem in the tightened tube);
2. checks the plan (:func:`plan_checks`): the plan's verdict (:mod:`ocp.verdict`, the one
   verdict every plan carries: re-simulation within the verdict's tolerance, tube), the growth
   of errors along its lab playback open and closed loop, and its nominal executions;
3. executes it ``draws`` times per method (:func:`draw_rows`) on true swimmers drawn by
   :mod:`ocp.control.execution` (parameter mismatch, initial error, measurement noise, Brownian
   motion), in worker processes (:mod:`ocp.control.workers`) or here, with progress and a
   time-left estimate.

Methods: ``open_loop`` (the plan's fields played back by the coils, turned with the planned
heading), ``open_loop_body`` (turned with the true heading at every instant, the plan's
re-simulation setting: an idealisation), ``tvlqr`` and ``mpc``. A draw is a pure function of
(scenario, method, seed, settings, plan files) (:func:`draw_work`); the same seed draws the
same swimmer and noise for every method. Success: the true tracked point stays within
TUBE_FACTOR·ε of the path (ε the scenario's tube radius) at every integration step.

A scenario reaches the workers as a name and a :data:`CaseFactory` (a module-level function of
the caller, pickled by reference) that builds its StudyCase in each worker: the library does
not know where scenarios come from. Statistics: :mod:`ocp.control.stats`; files and resuming:
:mod:`ocp.control.records`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from ocp.collocation import Grid
from ocp.control.execution import Execution, ExecutionSettings, execute
from ocp.control.mpc import MpcController, MpcSettings
from ocp.control.plan import default_hmax_mT
from ocp.control.tvlqr import DEFAULT_POSITION_UM, LqrWeights, OpenLoopController, Tvlqr, TvlqrController, tvlqr
from ocp.control.workers import WorkerPool
from ocp.interrupts import check_stop, stop_on_signals
from ocp.judge import judge
from ocp.paths import Path
from ocp.problem import Problem
from ocp.progress import Progress, duration
from ocp.solution import Solution
from ocp.solver import IpoptOptions, solve

METHODS: tuple[str, ...] = ("open_loop", "open_loop_body", "tvlqr", "mpc")
"""The execution methods, in the order of tables and figures."""
DEFAULT_DRAWS: int = 100
"""Draws per scenario and method."""
DEFAULT_WORKERS: int = 2
"""Worker processes (the machine has 2 cores)."""
DEFAULT_PER_INTERVAL: int = 4
"""Measurements per control interval: every 0.31 τ on the circles (0.42 τ on rescue_line),
where the lab playback of the circle plans lets errors grow tenfold every 1.5-2.6 τ, so they
grow by at most ×1.6 between two measurements (one per control interval, ×6, was too slow
for TVLQR under 5 % mismatch; see README)."""
TUBE_FACTOR: float = 2.0
"""A draw succeeds if the tracked point stays within TUBE_FACTOR·ε of the path."""
MPC_PLAN_MAX_ITER: int = 500
"""Ipopt iterations allowed to the tightened plan MPC starts from (warm-started from the
plan, it takes 30-80 where it is feasible)."""
FAN_SAMPLES: int = 200
"""Trajectory points saved per draw for the fan (evenly spaced in time)."""

Log = Callable[[str], Any] | None
"""Where progress lines go (None: nowhere); the library never prints by itself."""


@dataclass(frozen=True)
class StudySettings:
    """What the study runs (physical units at the boundary).

    Attributes:
        draws: draws per scenario and method.
        methods: a subset of METHODS.
        execution: the uncertainty of each draw.
        weights: TVLQR weights (also MPC's inner loop).
        mpc: MPC settings.
        per_interval: measurements per control interval.
        first_seed: seeds are first_seed … first_seed + draws − 1.
        workers: worker processes.
    """

    draws: int = DEFAULT_DRAWS
    methods: tuple[str, ...] = METHODS
    execution: ExecutionSettings = ExecutionSettings()
    weights: LqrWeights = LqrWeights()
    mpc: MpcSettings = MpcSettings()
    per_interval: int = DEFAULT_PER_INTERVAL
    first_seed: int = 0
    workers: int = DEFAULT_WORKERS

    def __post_init__(self) -> None:
        for name in ("draws", "per_interval", "workers"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        if isinstance(self.first_seed, bool) or not isinstance(self.first_seed, (int, np.integer)) or self.first_seed < 0:
            raise ValueError(f"first_seed must be a non-negative integer, got {self.first_seed!r}")
        methods = tuple(self.methods)
        bad = [m for m in methods if m not in METHODS]
        if bad or not methods:
            raise ValueError(f"methods must be a non-empty subset of {METHODS}, got {list(methods)!r}")
        object.__setattr__(self, "methods", methods)

    @property
    def seeds(self) -> list[int]:
        """The draws' seeds, first_seed … first_seed + draws − 1."""
        return list(range(self.first_seed, self.first_seed + self.draws))

    def to_dict(self) -> dict[str, Any]:
        return {
            "draws": self.draws,
            "methods": list(self.methods),
            "execution": self.execution.to_dict(),
            "weights": asdict(self.weights),
            "mpc": asdict(self.mpc),
            "per_interval": self.per_interval,
            "first_seed": self.first_seed,
            "workers": self.workers,
        }


@dataclass(frozen=True)
class StudyCase:
    """One scenario of the study as the library needs it.

    Attributes:
        name: the scenario's name (tables, files, log lines).
        problem: its optimal-control problem (the swimmer, the path, the horizon, the tube).
        grid: its collocation grid (the plan's, and the MPC re-plans').
        start: the plan's start (``ocp.solver.solve``'s ``init``: "rest", "explicit", …).
        ipopt: its Ipopt options.
        solver: "ipopt" or "fatrop".
        eps_um: ε, the tube radius of the success test and of the TVLQR weights (μm).
        explicit: makes the explicit method's Solution, for the "explicit" start.
    """

    name: str
    problem: Problem
    grid: Grid
    start: str = "auto"
    ipopt: IpoptOptions = IpoptOptions()
    solver: str = "ipopt"
    eps_um: float = DEFAULT_POSITION_UM
    explicit: Callable[[], Solution] | None = None

    @property
    def path(self) -> Path:
        """The reference path (μm, s)."""
        if self.problem.path is None:
            raise ValueError(f"scenario {self.name!r} has no path: the execution study needs one")
        return self.problem.path

    @property
    def T_s(self) -> float:
        """The horizon (s)."""
        return self.problem.T_s


CaseFactory = Callable[[str], StudyCase]
"""name → StudyCase: a module-level function (the workers call it to rebuild a scenario)."""


class PlanFailed(RuntimeError):
    """The scenario's optimal control did not reach an accepted Ipopt status."""


# ---- plans -----------------------------------------------------------------------------------
def ipopt_progress(label: str, log: Log) -> Callable[[dict[str, float]], None] | None:
    """A ``solve`` progress callback writing one line per report to ``log`` (None: quiet)."""
    if log is None:
        return None

    def report(info: dict[str, float]) -> None:
        log(f"{label}: Ipopt iteration {int(info['iteration'])}, objective {info['objective']:.6g}, "
            f"constraint violation {info['constraint_violation']:.2e}, {duration(info['elapsed_s'])} elapsed")

    return report


def _with_path(case: StudyCase, plan: Solution) -> Solution:
    plan.stats.setdefault("path", case.path.to_dict())
    plan.stats.setdefault("T_s", case.T_s)
    return plan


def make_plan(case: StudyCase, log: Log = None) -> Solution:
    """The scenario's optimal plan (``solve`` from ``case.start``, with its fallback starts
    when that one fails), on the scenario's own grid: without the ``solve`` command's mesh
    refinement, so that an open-loop unstable plan (the study's α0 = 0.1 circle) is executed
    as collocated rather than refined in vain. Judged by the one verdict. PlanFailed unless
    Ipopt's status is accepted; a stop request raises StopRequested (never PlanFailed)."""
    with stop_on_signals():
        explicit = case.explicit() if case.start == "explicit" and case.explicit is not None else None
        plan = solve(case.problem, case.grid, init=case.start, ipopt=case.ipopt, solver=case.solver, fallback=True,
                     explicit=explicit, progress=ipopt_progress(f"[{case.name}] plan", log))
        check_stop("the plan")  # an interrupted solve is a stop, not a failed plan
        if log is not None:
            log(f"[{case.name}] plan: {plan.status}, {plan.stats.get('iterations')} iterations, "
                f"energy {plan.energy_mT2_s:.4g} mT^2 s; verdict: {plan.verdict}")
        if not plan.success:
            hint = plan.stats.get("hint", "")
            raise PlanFailed(f"optimal control failed: Ipopt status {plan.status}{'; ' + hint if hint else ''}")
        return _with_path(case, plan)


def make_mpc_plan(case: StudyCase, plan: Solution, mpc: MpcSettings, log: Log = None) -> tuple[Solution, float, str]:
    """The plan MPC starts from, the tube fraction its re-plans use, and the status of the
    tightened solve: the scenario's problem in the tightened tube and within the execution's
    field bound, warm-started from ``plan``. When that problem is not solved within
    MPC_PLAN_MAX_ITER iterations (the tightened tube needs more field than the coils give),
    MPC starts from ``plan`` and re-plans in the full tube (fraction 1)."""
    problem = case.problem
    if problem.mode != "tube":
        return plan, 1.0, "not tube mode"
    with stop_on_signals():
        hmax = default_hmax_mT(plan, problem.hmax_mT)
        ipopt = replace(case.ipopt, max_iter=MPC_PLAN_MAX_ITER)
        tight = solve(replace(problem, eps_um=mpc.tube_fraction * problem.eps_um, hmax_mT=hmax), case.grid, init=plan, ipopt=ipopt,
                      progress=ipopt_progress(f"[{case.name}] MPC plan", log))
        check_stop("the MPC plan")
    if tight.success:
        return _with_path(case, tight), mpc.tube_fraction, tight.status
    return plan, 1.0, tight.status


def study_law(case: StudyCase, plan: Solution, settings: StudySettings, diagnose: bool = False) -> Tvlqr:
    """The study's TVLQR along ``plan``: its weights, its measurements, the execution's field
    bound (the problem's, else twice the plan's largest field), the scenario's tube radius."""
    return tvlqr(plan, settings.weights, hmax_mT=default_hmax_mT(plan, case.problem.hmax_mT), per_interval=settings.per_interval,
                 model=case.problem.model, eps_um=case.eps_um, diagnose=diagnose)


def plan_checks(case: StudyCase, plan: Solution, settings: StudySettings) -> dict[str, Any]:
    """The plan's checks: its verdict (the one verdict, ``plan.judgement``; judged here when
    the plan carries none), the growth of errors along its lab playback open loop and under
    TVLQR (:func:`ocp.control.tvlqr.growth_info`), and its nominal executions with no
    uncertainty (open loop in both frames, TVLQR)."""
    with stop_on_signals():
        verdict = plan.judgement if plan.judgement is not None else judge(plan, case.problem)
        law = study_law(case, plan, settings, diagnose=True)
        sens = verdict.sensitivity
        out: dict[str, Any] = {
            "status": plan.status,
            "iterations": plan.stats.get("iterations"),
            "energy_mT2_s": plan.energy_mT2_s,
            "max_field_mT": plan.max_field_mT,
            "hmax_execution_mT": law.hmax_mT,
            "max_tracking_error_um": plan.max_tracking_error_um,
            "min_D": plan.min_D,
            "verified": verdict.verified,
            "verdict": verdict.reason,
            "verdict_check": verdict.failed_check,
            "verdict_hint": verdict.hint,
            "resim_deviation_um": verdict.max_deviation_um,
            "resim_tolerance_um": verdict.tol_um,
            "resim_status": verdict.resim_status,
            "tube_um": verdict.tube_um,
            "path_distance_um": verdict.path_distance_um,
            "open_loop_growth_body": None if sens is None else sens.growth_factor,
            "open_loop_growth_lab": law.info["open_loop_growth"],
            "growth_open_lab_per_tau": law.info["growth_open_per_tau"],
            "tenfold_open_lab_tau": law.info["open_loop_tenfold_tau"],
            "closed_loop_growth_tvlqr": law.info["closed_loop_growth"],
            "tvlqr_weights": law.info["weights"],
            "tvlqr_build_s": law.info["build_time_s"],
        }
        out.update(nominal_executions(plan, law))
    return out


def nominal_executions(plan: Solution, law: Tvlqr) -> dict[str, Any]:
    """The largest distance (μm) between measured (here: true) and planned positions, and the
    status, of the plan executed with no uncertainty: open loop in both frames and TVLQR."""
    out: dict[str, Any] = {}
    ideal = ExecutionSettings.ideal()
    for name, ctrl in (("open_loop", OpenLoopController(law, "lab")), ("open_loop_body", OpenLoopController(law, "body")),
                       ("tvlqr", TvlqrController(law))):
        ex = execute(law.grid, plan.params, ctrl, ideal, 0)
        d = np.linalg.norm(ex.Z_meas[:, :2] - law.grid.Z[: len(ex.Z_meas), :2], axis=1)
        out[f"nominal_{name}_deviation_um"] = float(np.max(d)) if np.all(np.isfinite(d)) else float("inf")
        out[f"nominal_{name}_status"] = ex.status
    return out


# ---- draws -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class DrawJob:
    """What the draws of one (scenario, method) share (picklable: sent to the workers).

    Attributes:
        factory: builds the scenario's StudyCase from ``case`` (module-level function).
        case: the scenario's name for the factory.
        method: one of METHODS.
        settings: the study's settings (for MPC: with the tube fraction its re-plans use).
        plan_stem, mpc_plan_stem: the plan's files (Solution.save stems), read only.
    """

    factory: CaseFactory
    case: str
    method: str
    settings: StudySettings
    plan_stem: str
    mpc_plan_stem: str | None = None

    @property
    def label(self) -> str:
        """"[scenario] method", for progress lines."""
        name = FsPath(self.case).stem if self.case.endswith(".toml") else self.case
        return f"[{name}] {self.method}"


@dataclass(frozen=True)
class DrawContext:
    """What the draws of one job share, built once per worker: the case, the plan(s), the gains."""

    case: StudyCase
    method: str
    plan: Solution
    law: Tvlqr
    settings: StudySettings
    mpc_plan: Solution | None = None
    mpc_law: Tvlqr | None = None


def draw_context(job: DrawJob) -> DrawContext:
    """Build the case, load the plan(s) and compute the nominal TVLQR gains."""
    if job.method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {job.method!r}")
    case = job.factory(job.case)
    plan = Solution.load(job.plan_stem)
    law = study_law(case, plan, job.settings)
    mpc_plan = mpc_law = None
    if job.method == "mpc" and job.mpc_plan_stem is not None:
        mpc_plan = Solution.load(job.mpc_plan_stem)
        mpc_law = tvlqr(mpc_plan, job.settings.weights, hmax_mT=law.hmax_mT, per_interval=job.settings.per_interval,
                        model=case.problem.model, eps_um=case.eps_um)
    return DrawContext(case, job.method, plan, law, job.settings, mpc_plan, mpc_law)


def controller_for(ctx: DrawContext) -> Any:
    """A fresh controller of ctx.method (MPC is stateful: one per draw)."""
    if ctx.method == "open_loop":
        return OpenLoopController(ctx.law, "lab")
    if ctx.method == "open_loop_body":
        return OpenLoopController(ctx.law, "body")
    if ctx.method == "tvlqr":
        return TvlqrController(ctx.law)
    pb = ctx.case.problem
    return MpcController(
        pb, ctx.case.grid, ctx.mpc_plan if ctx.mpc_plan is not None else ctx.plan, ctx.settings.mpc, ctx.settings.weights,
        hmax_mT=ctx.law.hmax_mT, per_interval=ctx.settings.per_interval, model=pb.model, nominal=ctx.mpc_law,
    )


def draw_row(ctx: DrawContext, ex: Execution) -> dict[str, Any]:
    """The draws.csv row of one execution, with its decimated trajectory ("_fan": t, x, y)
    and its MPC re-plans ("_replan_records")."""
    eps = ctx.case.eps_um
    err = ex.tracking_error_um(ctx.case.path)
    complete = ex.status == "completed"
    max_err = float(np.max(err)) if np.all(np.isfinite(err)) else float("inf")
    final_err = float(err[-1]) if complete and np.isfinite(err[-1]) else float("inf")
    dev = np.linalg.norm(ex.Z_meas[:, :2] - ctx.law.grid.Z[: len(ex.Z_meas), :2], axis=1)
    replans = ex.extra.get("replans", [])
    cpu = [r.cpu_s for r in replans]
    row = {
        "scenario": ctx.case.name,
        "method": ctx.method,
        "seed": ex.seed,
        "status": ex.status,
        "success": bool(complete and max_err <= TUBE_FACTOR * eps),
        "max_error_um": max_err,
        "final_error_um": final_err,
        "max_plan_deviation_um": float(np.max(dev)) if np.all(np.isfinite(dev)) else float("inf"),
        "energy_mT2_s": ex.energy_mT2_s,
        "energy_overhead": ex.energy_mT2_s / ctx.plan.energy_mT2_s - 1.0 if complete else float("nan"),
        "saturated_fraction": float(np.mean(ex.saturated)) if len(ex.saturated) else 0.0,
        "replans": len(replans),
        "replans_accepted": int(sum(r.accepted for r in replans)),
        "replan_cpu_mean_s": float(np.mean(cpu)) if cpu else float("nan"),
        "replan_cpu_max_s": float(np.max(cpu)) if cpu else float("nan"),
        "replan_solve_wall_mean_s": float(np.mean([r.solve_wall_s for r in replans])) if replans else float("nan"),
        "wall_s": ex.wall_s,
        "cpu_s": ex.cpu_s,
    }
    t_fan = np.linspace(ex.t_s[0], ex.t_s[-1], FAN_SAMPLES)
    row["_fan"] = np.column_stack([t_fan, np.interp(t_fan, ex.t_s, ex.Z[:, 0]), np.interp(t_fan, ex.t_s, ex.Z[:, 1])])
    row["_replan_records"] = [asdict(r) for r in replans]
    return row


def draw_work(task: tuple[DrawJob, int], cache: dict[str, Any]) -> dict[str, Any]:
    """One draw (a worker's task): the row of ``seed`` under ``job``; ``cache`` keeps the
    job's DrawContext from one draw to the next (see :mod:`ocp.control.workers`)."""
    job, seed = task
    if cache.get("job") != job:
        cache.clear()
        cache["ctx"] = draw_context(job)
        cache["job"] = job
    ctx: DrawContext = cache["ctx"]
    return draw_row(ctx, execute(ctx.law.grid, ctx.plan.params, controller_for(ctx), job.settings.execution, int(seed)))


def draw_rows(job: DrawJob, seeds: Sequence[int], *, pool: WorkerPool | None = None,
              on_row: Callable[[dict[str, Any]], None] | None = None, log: Log = None) -> list[dict[str, Any]]:
    """The rows of ``job``'s draws for ``seeds`` (in seed order), on ``pool``'s workers or
    here. ``on_row`` is called with each row as it finishes (a caller keeps what finished
    before a stop: a stop request raises StopRequested); ``log`` gets progress lines with the
    time left."""
    with stop_on_signals():
        progress = Progress(job.label, len(seeds), log, unit="draws")
        rows: list[dict[str, Any]] = []

        def got(row: dict[str, Any]) -> None:
            rows.append(row)
            if on_row is not None:
                on_row(row)
            progress.tick(len(rows))

        if pool is None:
            cache: dict[str, Any] = {}
            for seed in seeds:
                check_stop(f"the {job.method} draws")
                got(draw_work((job, int(seed)), cache))
        else:
            pool.run([(job, int(s)) for s in seeds], got, where=f"the {job.method} draws")
        return sorted(rows, key=lambda r: r["seed"])


__all__ = [
    "DEFAULT_DRAWS",
    "DEFAULT_PER_INTERVAL",
    "DEFAULT_WORKERS",
    "FAN_SAMPLES",
    "METHODS",
    "TUBE_FACTOR",
    "CaseFactory",
    "DrawContext",
    "DrawJob",
    "PlanFailed",
    "StudyCase",
    "StudySettings",
    "controller_for",
    "draw_context",
    "draw_row",
    "draw_rows",
    "draw_work",
    "ipopt_progress",
    "make_mpc_plan",
    "make_plan",
    "nominal_executions",
    "plan_checks",
    "study_law",
]
