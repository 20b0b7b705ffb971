"""The execution study: does a plan survive execution on a swimmer that is not the nominal one?

``python -m scenarios execute [NAME ...]`` (default: the study's three scenarios) plans each
scenario with the product's ``solve`` (as ``python -m scenarios solve`` does), checks the plan
by re-simulation, then executes it ``draws`` times per method on true swimmers drawn by
:mod:`ocp.execution` (parameter mismatch, initial error, measurement noise, Brownian motion)
and writes ``OUT/execution/NAME/``:

* ``plan.csv``/``.json``: the plan; ``plan_mpc.csv``/``.json``: the plan MPC starts from (the
  same problem in the tightened tube, see ``MpcSettings.tube_fraction``);
* ``draws.csv``: one row per draw and method: status, success, the largest and the final
  distance of the true tracked point from the path, the largest distance between the measured
  and the planned position at the measurement times (camera noise included), the energy and
  its overhead over the plan, the fraction of saturated intervals, MPC re-plan figures, times;
* ``fan_METHOD.csv``: every draw's true trajectory, decimated (seed, t, x, y);
* ``summary.json``: the settings, the plan's checks, the Table swimmer's diffusion
  coefficients, per method the success fraction (with its 95 % Wilson interval), the final
  error and energy overhead distributions, wall and CPU times, the MPC re-plan times;
* ``fan.png`` (the executed trajectories per method over the path and its 2ε tube) and
  ``errors.png`` (distributions of the largest and final errors and of the energy overhead).

and ``OUT/execution/README.md``, a table over every scenario in ``OUT/execution``. With
``--keep`` a run repeats only the methods it names and keeps the others from the folder's
previous run, when that run had the same settings and plan (:func:`kept_methods`).

Methods: ``open_loop`` (the plan's fields played back by the coils, turned with the planned
heading), ``open_loop_body`` (the field turned with the true heading at every instant, the
plan's re-simulation setting: an idealisation), ``tvlqr`` and ``mpc`` (:mod:`ocp.feedback`).
A draw is a pure function of (scenario, method, seed, settings, plan files)
(:func:`run_draws`), run on a process pool over both cores; the same seed draws the same
swimmer and noise for every method. Success: the true tracked point stays within 2ε of the
path (ε the scenario's tube radius) at every integration step.
"""

from __future__ import annotations

import concurrent.futures as cf
import math
import os
import shutil
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from importlib import resources
from pathlib import Path as FsPath
from types import MappingProxyType
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from models.simulate import simulate
from ocp.execution import (
    Execution,
    ExecutionSettings,
    diffusion_coefficients,
    execute,
    thermal_number,
)
from ocp.feedback import (
    DEFAULT_POSITION_UM,
    LqrWeights,
    MpcController,
    MpcSettings,
    OpenLoopController,
    TvlqrController,
    default_hmax_mT,
    tvlqr,
)
from ocp.files import StagedFolder, atomic_write_text, to_json
from ocp.solution import Solution
from ocp.solver import solve
from scenarios.progress import progress as progress_bar
from scenarios.registry import Scenario, ScenarioError, get, load_file
from scenarios.figures import FIGURE_DPI
from scenarios.runner import versions

METHODS: tuple[str, ...] = ("open_loop", "open_loop_body", "tvlqr", "mpc")
"""The execution methods, in the order of tables and figures."""
STUDY_DATA: str = "execute_data"
"""Folder (in the scenarios package) of the study's own scenario files."""
STUDY_SCENARIOS: tuple[str, ...] = ("circle", "rescue_line", "circle_alpha0_0.1")
"""The study's scenarios: registry names, or files in STUDY_DATA."""
DEFAULT_DRAWS: int = 100
"""Draws per scenario and method."""
DEFAULT_WORKERS: int = 2
"""Worker processes (the machine has 2 cores)."""
DEFAULT_PER_INTERVAL: int = 4
"""Measurements per control interval: every 0.31 τ on the circles (0.42 τ on rescue_line),
where the lab playback of the circle plans lets errors grow tenfold every 1.5-2 τ, so they
grow by at most ×1.6 between two measurements (one per control interval, ×6, was too slow
for TVLQR under 5 % mismatch; see README)."""
TUBE_FACTOR: float = 2.0
"""A draw succeeds if the tracked point stays within TUBE_FACTOR·ε of the path."""
PLAN_RESIM_FRACTION: float = 0.1
"""A plan counts as verified open loop if its re-simulation stays within this fraction of
the tube radius of its planned trajectory."""
MPC_PLAN_MAX_ITER: int = 500
"""Ipopt iterations allowed to the tightened plan MPC starts from (warm-started from the
plan, it takes 30-80 where it is feasible)."""
FAN_SAMPLES: int = 200
"""Trajectory points saved per draw for the fan (evenly spaced in time)."""
WILSON_Z: float = 1.959963984540054
"""z of a two-sided 95 % normal interval (Wilson interval of a success fraction)."""
DRAW_COLUMNS: tuple[str, ...] = (
    "scenario", "method", "seed", "status", "success", "max_error_um", "final_error_um",
    "max_plan_deviation_um", "energy_mT2_s", "energy_overhead", "saturated_fraction",
    "replans", "replans_accepted", "replan_cpu_mean_s", "replan_cpu_max_s", "replan_solve_wall_mean_s",
    "wall_s", "cpu_s",
)
METHOD_COLOURS: Mapping[str, str] = MappingProxyType({"open_loop": "tab:red", "open_loop_body": "tab:orange", "tvlqr": "tab:green", "mpc": "tab:purple"})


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


# ---- scenarios and plans ------------------------------------------------------------------------
def scenario(name: str) -> Scenario:
    """A registry scenario, a file of the study's own data (by stem), or a .toml path."""
    if not name.endswith(".toml"):
        entry = resources.files("scenarios").joinpath(STUDY_DATA, f"{name}.toml")
        if entry.is_file():
            return load_file(os.fspath(entry))
    try:
        return get(name)
    except ScenarioError as err:
        raise ScenarioError(f"{err}; the study's own: {', '.join(STUDY_SCENARIOS)}") from None


def tube_radius_um(sc: Scenario) -> float:
    """ε of the scenario (μm): its tube radius, else the TVLQR default position scale."""
    eps = sc.ocp.problem.get("eps_um")
    return float(eps) if eps else DEFAULT_POSITION_UM


def _resimulation_deviation_um(plan: Solution) -> tuple[float, str]:
    """Largest distance (μm) between the plan and its fields re-simulated with CVODES."""
    res = simulate(plan.params, plan.Z[0], plan.t, plan.H, frame="body", kind="pwc")
    if not res.success:
        return float("inf"), res.status
    return float(np.max(np.linalg.norm(res.Z[:, :2] - plan.Z[:, :2], axis=1))), res.status


class PlanFailed(RuntimeError):
    """The scenario's optimal control did not reach an accepted Ipopt status."""


def make_plan(sc: Scenario, log: Callable[[str], Any] = print) -> Solution:
    """The scenario's optimal plan (explicit method, then ``solve`` from the start the
    ``solve`` command takes, ``OcpSettings.start()``, with its fallback starts when that one
    fails), on the scenario's own grid: without
    the command's mesh refinement, so that an open-loop unstable plan (the study's α0 = 0.1
    circle) is executed as collocated rather than refined in vain. PlanFailed unless Ipopt's
    status is accepted."""
    problem = sc.problem()
    explicit = sc.explicit_solution(problem.model) if sc.ocp.start() == "explicit" else None
    plan = solve(problem, sc.ocp.grid, init=sc.ocp.start(), ipopt=sc.ipopt(), solver=sc.ocp.solver, fallback=True,
                 explicit=explicit)
    log(f"[{sc.name}] plan: {plan.status}, {plan.stats.get('iterations')} iterations, energy {plan.energy_mT2_s:.4g} mT^2 s")
    if not plan.success:
        hint = plan.stats.get("hint", "")
        raise PlanFailed(f"optimal control failed: Ipopt status {plan.status}{'; ' + hint if hint else ''}")
    return plan


def make_mpc_plan(sc: Scenario, plan: Solution, mpc: MpcSettings) -> tuple[Solution, float, str]:
    """The plan MPC starts from, the tube fraction its re-plans use, and the status of the
    tightened solve: the scenario's problem in the tightened tube and within the execution's
    field bound, warm-started from ``plan``. When that problem is not solved within
    MPC_PLAN_MAX_ITER iterations (the tightened tube needs more field than the coils give),
    MPC starts from ``plan`` and re-plans in the full tube (fraction 1)."""
    problem = sc.problem()
    if problem.mode != "tube":
        return plan, 1.0, "not tube mode"
    hmax = default_hmax_mT(plan, problem.hmax_mT)
    ipopt = replace(sc.ipopt(), max_iter=MPC_PLAN_MAX_ITER)
    tight = solve(replace(problem, eps_um=mpc.tube_fraction * problem.eps_um, hmax_mT=hmax), sc.ocp.grid, init=plan, ipopt=ipopt)
    if tight.success:
        return tight, mpc.tube_fraction, tight.status
    return plan, 1.0, tight.status


@dataclass(frozen=True)
class DrawContext:
    """What the draws of one (scenario, method) share: built once per chunk of draws."""

    sc: Scenario
    method: str
    plan: Solution
    law: Any
    settings: StudySettings
    mpc_plan: Solution | None = None
    mpc_law: Any = None


def draw_context(scenario_name: str, method: str, settings: StudySettings, plan_stem: str, mpc_plan_stem: str | None) -> DrawContext:
    """Load the plan(s) and compute the nominal TVLQR gains."""
    sc = scenario(scenario_name)
    problem = sc.problem()
    plan = Solution.load(plan_stem)
    eps = tube_radius_um(sc)
    hmax = default_hmax_mT(plan, problem.hmax_mT)
    law = tvlqr(plan, settings.weights, hmax_mT=hmax, per_interval=settings.per_interval, model=problem.model, eps_um=eps)
    mpc_plan = mpc_law = None
    if method == "mpc" and mpc_plan_stem is not None:
        mpc_plan = Solution.load(mpc_plan_stem)
        mpc_law = tvlqr(mpc_plan, settings.weights, hmax_mT=hmax, per_interval=settings.per_interval, model=problem.model, eps_um=eps)
    return DrawContext(sc, method, plan, law, settings, mpc_plan, mpc_law)


def controller_for(ctx: DrawContext) -> Any:
    """A fresh controller of ctx.method (MPC is stateful: one per draw)."""
    if ctx.method == "open_loop":
        return OpenLoopController(ctx.law, "lab")
    if ctx.method == "open_loop_body":
        return OpenLoopController(ctx.law, "body")
    if ctx.method == "tvlqr":
        return TvlqrController(ctx.law)
    pb = ctx.sc.problem()
    return MpcController(
        pb, ctx.sc.ocp.grid, ctx.mpc_plan, ctx.settings.mpc, ctx.settings.weights,
        hmax_mT=ctx.law.hmax_mT, per_interval=ctx.settings.per_interval, model=pb.model, nominal=ctx.mpc_law,
    )


def draw_row(ctx: DrawContext, ex: Execution) -> dict[str, Any]:
    """The draws.csv row of one execution, and its decimated trajectory."""
    eps = tube_radius_um(ctx.sc)
    err = ex.tracking_error_um(ctx.sc.path)
    complete = ex.status == "completed"
    max_err = float(np.max(err)) if np.all(np.isfinite(err)) else float("inf")
    final_err = float(err[-1]) if complete and math.isfinite(err[-1]) else float("inf")
    dev = np.linalg.norm(ex.Z_meas[:, :2] - ctx.law.grid.Z[: len(ex.Z_meas), :2], axis=1)
    replans = ex.extra.get("replans", [])
    cpu = [r.cpu_s for r in replans]
    row = {
        "scenario": ctx.sc.name,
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
    fan = np.column_stack([t_fan, np.interp(t_fan, ex.t_s, ex.Z[:, 0]), np.interp(t_fan, ex.t_s, ex.Z[:, 1])])
    row["_fan"] = fan
    row["_replan_records"] = [asdict(r) for r in replans]
    return row


def run_draws(
    scenario_name: str, method: str, seeds: Sequence[int], settings: StudySettings, plan_stem: str, mpc_plan_stem: str | None = None
) -> list[dict[str, Any]]:
    """The rows of the given draws: a pure function of its arguments (files are read only)."""
    ctx = draw_context(scenario_name, method, settings, plan_stem, mpc_plan_stem)
    rows = []
    for seed in seeds:
        ex = execute(ctx.law.grid, ctx.plan.params, controller_for(ctx), settings.execution, int(seed))
        rows.append(draw_row(ctx, ex))
    return rows


def run_draw(scenario_name: str, method: str, seed: int, settings: StudySettings, plan_stem: str, mpc_plan_stem: str | None = None) -> dict[str, Any]:
    """One draw (see :func:`run_draws`)."""
    return run_draws(scenario_name, method, [seed], settings, plan_stem, mpc_plan_stem)[0]


# ---- statistics ---------------------------------------------------------------------------------
def wilson_interval(k: int, n: int, z: float = WILSON_Z) -> tuple[float, float]:
    """95 % Wilson score interval of a success fraction k/n."""
    if n == 0:
        return (float("nan"), float("nan"))
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


def _quantiles(x: np.ndarray) -> dict[str, float]:
    x = np.asarray(x, dtype=float)
    finite = x[np.isfinite(x)]
    out = {"n_finite": int(finite.size)}
    for name, q in (("median", 50), ("p90", 90)):
        out[name] = float(np.percentile(x, q)) if x.size and finite.size == x.size else (float(np.percentile(finite, q)) if finite.size else float("nan"))
    out["max"] = float(np.max(x)) if x.size else float("nan")
    out["mean_finite"] = float(np.mean(finite)) if finite.size else float("nan")
    return out


def method_summary(rows: list[dict[str, Any]], wall_s: float, cpu_s: float) -> dict[str, Any]:
    """Per-method figures of summary.json."""
    n = len(rows)
    k = sum(r["success"] for r in rows)
    lo, hi = wilson_interval(k, n)
    out = {
        "draws": n,
        "successes": k,
        "success_fraction": k / n if n else float("nan"),
        "success_wilson95": [lo, hi],
        "statuses": {s: sum(r["status"] == s for r in rows) for s in sorted({r["status"] for r in rows})},
        "max_error_um": _quantiles(np.array([r["max_error_um"] for r in rows])),
        "final_error_um": _quantiles(np.array([r["final_error_um"] for r in rows])),
        "max_plan_deviation_um": _quantiles(np.array([r["max_plan_deviation_um"] for r in rows])),
        "energy_overhead": _quantiles(np.array([r["energy_overhead"] for r in rows])),
        "saturated_fraction_mean": float(np.mean([r["saturated_fraction"] for r in rows])) if n else float("nan"),
        "wall_s_total": wall_s,
        "cpu_s_total": cpu_s,
        "draw_wall_s_mean": float(np.mean([r["wall_s"] for r in rows])) if n else float("nan"),
        "draw_cpu_s_mean": float(np.mean([r["cpu_s"] for r in rows])) if n else float("nan"),
    }
    recs = [rec for r in rows for rec in r.get("_replan_records", [])]
    if recs:
        out["replans"] = {
            "count": len(recs),
            "accepted": int(sum(r["accepted"] for r in recs)),
            "statuses": {s: sum(r["status"] == s for r in recs) for s in sorted({r["status"] for r in recs})},
            "cpu_s": _quantiles(np.array([r["cpu_s"] for r in recs])),
            "wall_s": _quantiles(np.array([r["wall_s"] for r in recs])),
            "solve_wall_s": _quantiles(np.array([r["solve_wall_s"] for r in recs])),
            "iterations": _quantiles(np.array([r["iterations"] for r in recs], dtype=float)),
        }
    return out


# ---- plan checks ------------------------------------------------------------------------------
def plan_checks(sc: Scenario, plan: Solution, settings: StudySettings) -> dict[str, Any]:
    """The plan's verdicts: its re-simulation (body frame, CVODES), the nominal executions with
    no uncertainty (open loop in both frames, TVLQR), and the growth rates of its
    linearisation (lab playback) open and closed loop."""
    eps = tube_radius_um(sc)
    dev, status = _resimulation_deviation_um(plan)
    problem = sc.problem()
    law = tvlqr(plan, settings.weights, hmax_mT=default_hmax_mT(plan, problem.hmax_mT), per_interval=settings.per_interval,
                model=problem.model, eps_um=eps, diagnose=True)
    ideal = ExecutionSettings.ideal()
    out: dict[str, Any] = {
        "status": plan.status,
        "iterations": plan.stats.get("iterations"),
        "energy_mT2_s": plan.energy_mT2_s,
        "max_field_mT": plan.max_field_mT,
        "hmax_execution_mT": law.hmax_mT,
        "max_tracking_error_um": plan.max_tracking_error_um,
        "min_D": plan.min_D,
        "solver_resim_error_um": plan.stats.get("resim_error_um"),
        "resim_deviation_um": dev,
        "resim_status": status,
        "verified_open_loop": bool(dev <= PLAN_RESIM_FRACTION * eps),
        "resim_tolerance_um": PLAN_RESIM_FRACTION * eps,
        "growth_open_lab_per_tau": law.info["growth_open_per_tau"],
        "growth_closed_tvlqr_per_tau": law.info["growth_closed_per_tau"],
        "tvlqr_weights": law.info["weights"],
        "tvlqr_build_s": law.info["build_time_s"],
    }
    for name, ctrl in (("open_loop", OpenLoopController(law, "lab")), ("open_loop_body", OpenLoopController(law, "body")), ("tvlqr", TvlqrController(law))):
        ex = execute(law.grid, plan.params, ctrl, ideal, 0)
        d = np.linalg.norm(ex.Z_meas[:, :2] - law.grid.Z[: len(ex.Z_meas), :2], axis=1)
        out[f"nominal_{name}_deviation_um"] = float(np.max(d)) if np.all(np.isfinite(d)) else float("inf")
        out[f"nominal_{name}_status"] = ex.status
    return out


# ---- figures ----------------------------------------------------------------------------------
def fan_figure(sc: Scenario, plan: Solution, fans: dict[str, list[np.ndarray]], success: dict[str, list[bool]], eps_um: float) -> Figure:
    """Executed trajectories per method (green: within 2ε throughout, red: not) over the path
    (blue), its 2ε band (grey) and the plan (black dashed)."""
    methods = list(fans)
    fig, axes = plt.subplots(1, len(methods), figsize=(4.6 * len(methods), 4.6), squeeze=False)
    t = np.linspace(0.0, sc.T_s, 600)
    p = sc.path.sample(t)
    for ax, m in zip(axes[0], methods):
        ax.plot(p[:, 0], p[:, 1], "-", color="tab:blue", lw=1.5, label="path", zorder=5)
        for tr, ok in zip(fans[m], success[m]):
            ax.plot(tr[:, 1], tr[:, 2], "-", color="tab:green" if ok else "tab:red", lw=0.5, alpha=0.35)
        ax.plot(plan.Z[:, 0], plan.Z[:, 1], "--", color="black", lw=1.0, label="plan", zorder=6)
        _tube_band(ax, p, TUBE_FACTOR * eps_um)
        k = sum(success[m])
        ax.set_title(f"{m}: {k}/{len(success[m])} within 2ε", fontsize=10)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("x (μm)")
        ax.set_ylabel("y (μm)")
        ax.grid(True, lw=0.3, alpha=0.5)
        span = np.ptp(p, axis=0).max() + 4 * TUBE_FACTOR * eps_um
        c = 0.5 * (p.max(axis=0) + p.min(axis=0))
        ax.set_xlim(c[0] - span / 2, c[0] + span / 2)
        ax.set_ylim(c[1] - span / 2, c[1] + span / 2)
    axes[0][0].legend(loc="best", fontsize=8)
    fig.suptitle(f"{sc.name}: executed trajectories ({_draws_label({m: len(v) for m, v in success.items()})}; grey: 2ε = {TUBE_FACTOR * eps_um:g} μm band)", fontsize=10)
    fig.tight_layout()
    return fig


def _draws_label(n: dict[str, int]) -> str:
    """"100 draws per method", or the draws of each method where they differ."""
    if len(set(n.values())) == 1:
        return f"{next(iter(n.values()))} draws per method"
    return ", ".join(f"{m} {k} draws" for m, k in n.items())


def _tube_band(ax: Any, p: np.ndarray, r: float) -> None:
    """Shade the band of half-width r around the polyline p (μm)."""
    d = np.gradient(p, axis=0)
    n = np.column_stack([-d[:, 1], d[:, 0]])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    left, right = p + r * n, p - r * n
    poly = np.vstack([left, right[::-1]])
    ax.fill(poly[:, 0], poly[:, 1], color="0.6", alpha=0.25, lw=0, zorder=0)


def errors_figure(sc: Scenario, rows: dict[str, list[dict[str, Any]]], eps_um: float) -> Figure:
    """Empirical distributions of the largest and the final tracking error per method, and
    of the energy overhead over the plan."""
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.3))
    for m, rs in rows.items():
        col = METHOD_COLOURS.get(m, None)
        for ax, key in zip(axes[:2], ("max_error_um", "final_error_um")):
            x = np.sort(np.array([r[key] for r in rs], dtype=float))
            x = np.where(np.isfinite(x), x, np.nan)
            y = np.arange(1, x.size + 1) / x.size
            ax.step(x, y, where="post", color=col, label=m)
        e = np.array([r["energy_overhead"] for r in rs], dtype=float)
        e = np.sort(e[np.isfinite(e)])
        if e.size:
            axes[2].step(100 * e, np.arange(1, e.size + 1) / len(rs), where="post", color=col, label=m)
    for ax, title in zip(axes[:2], ("largest distance from the path", "distance from the path at T")):
        ax.axvline(TUBE_FACTOR * eps_um, color="0.3", ls="--", lw=1, label="2ε")
        ax.set_xscale("log")
        ax.set_xlabel(f"{title} (μm)")
        ax.set_ylabel("fraction of draws ≤ x")
        ax.grid(True, lw=0.3, alpha=0.5)
    axes[2].set_xlabel("energy overhead over the plan (%), completed draws")
    axes[2].set_ylabel("fraction of draws ≤ x")
    axes[2].grid(True, lw=0.3, alpha=0.5)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{sc.name}: error and energy distributions ({_draws_label({m: len(v) for m, v in rows.items()})})", fontsize=10)
    fig.tight_layout()
    return fig


# ---- files ------------------------------------------------------------------------------------
def _csv(rows: list[dict[str, Any]]) -> str:
    def fmt(v: Any) -> str:
        if isinstance(v, (bool, np.bool_)):
            return "1" if v else "0"
        if isinstance(v, float):
            return f"{v:.9g}"
        return str(v)

    lines = [",".join(DRAW_COLUMNS)]
    lines += [",".join(fmt(r[c]) for c in DRAW_COLUMNS) for r in rows]
    return "\n".join(lines) + "\n"


def _fan_csv(rows: list[dict[str, Any]]) -> str:
    lines = ["seed,t,x,y"]
    for r in rows:
        lines += [f"{r['seed']},{t:.9g},{x:.9g},{y:.9g}" for t, x, y in r["_fan"]]
    return "\n".join(lines) + "\n"


def _save_figure(fig: Figure, path: FsPath) -> None:
    partial = path.with_name(f".{path.stem}.partial{path.suffix}")
    fig.savefig(partial, dpi=FIGURE_DPI)
    plt.close(fig)
    os.replace(partial, path)


# ---- keeping a previous run's methods -----------------------------------------------------------
KEEP_PLAN_TOL: float = 1e-9
"""Largest state difference (ℓ, rad) between a re-solved plan and the kept run's plan for the
kept draws to count as executions of the same plan (Ipopt is deterministic: they agree to
round-off or not at all)."""
_INT_COLUMNS: tuple[str, ...] = ("seed", "replans", "replans_accepted")
_STR_COLUMNS: tuple[str, ...] = ("scenario", "method", "status")


def _comparable_settings(d: dict[str, Any]) -> dict[str, Any]:
    """A settings dict without what may differ between the runs of one study (which methods
    run, how many draws, on how many workers)."""
    return {k: v for k, v in d.items() if k not in ("methods", "draws", "workers")}


def _read_rows(folder: FsPath, methods: Sequence[str]) -> dict[str, list[dict[str, Any]]]:
    """The draws.csv rows of ``methods`` with their fans, as run_scenario holds them."""
    import csv

    out: dict[str, list[dict[str, Any]]] = {m: [] for m in methods}
    with open(folder / "draws.csv", newline="", encoding="utf-8") as fh:
        for rec in csv.DictReader(fh):
            if rec["method"] not in out:
                continue
            row: dict[str, Any] = {}
            for c in DRAW_COLUMNS:
                v = rec[c]
                row[c] = v if c in _STR_COLUMNS else (int(v) if c in _INT_COLUMNS else (v == "1" if c == "success" else float(v)))
            out[rec["method"]].append(row)
    for m in methods:
        fan = np.loadtxt(folder / f"fan_{m}.csv", delimiter=",", skiprows=1, ndmin=2)
        for row in out[m]:
            row["_fan"] = fan[fan[:, 0] == row["seed"], 1:]
    return out


def kept_methods(final: FsPath, settings: StudySettings, plan: Solution) -> tuple[list[str], dict[str, Any]]:
    """The methods of the previous run in ``final`` that this run does not repeat, and that
    run's summary. ValueError if that run used other settings (besides methods, draws and
    workers) or another plan, whose draws could not be tabled with this run's."""
    import json

    path = final / "summary.json"
    if not path.is_file():
        return [], {}
    old = json.loads(path.read_text(encoding="utf-8"))
    if _comparable_settings(old["settings"]) != _comparable_settings(json.loads(to_json(settings.to_dict()))):
        raise ValueError(f"--keep: {final} was run with other settings; run all methods again")
    old_plan = Solution.load(final / "plan")
    same = old_plan.Z.shape == plan.Z.shape and old_plan.H.shape == plan.H.shape
    if same:
        sc = plan.params.scales
        dZ = np.abs(old_plan.Z - plan.Z)
        dZ[:, :2] /= sc.length_um
        dev = max(float(np.max(dZ)), float(np.max(np.abs(old_plan.H - plan.H))) / sc.field_mT)
        same = dev <= KEEP_PLAN_TOL
    if not same:
        raise ValueError(f"--keep: the plan in {final} differs from the one solved now; run all methods again")
    return [m for m in old["methods"] if m not in settings.methods], old


# ---- the study --------------------------------------------------------------------------------
@dataclass
class ScenarioResult:
    """What one scenario of the study produced."""

    name: str
    out_dir: FsPath
    summary: dict[str, Any]
    rows: dict[str, list[dict[str, Any]]] = field(default_factory=dict)


def _chunks(seeds: list[int], n: int) -> list[list[int]]:
    size = max(1, math.ceil(len(seeds) / n))
    return [seeds[i : i + size] for i in range(0, len(seeds), size)]


def run_scenario(
    name: str,
    out_root: FsPath,
    settings: StudySettings = StudySettings(),
    *,
    pool: cf.Executor | None = None,
    progress: bool = True,
    log: Callable[[str], Any] = print,
    keep: bool = False,
) -> ScenarioResult:
    """Plan, check and execute one scenario; write ``out_root/execution/NAME/`` whole.

    With ``keep``, the methods of the previous run in that folder that ``settings.methods``
    does not name are kept (their rows, fans and summaries), provided that run used the same
    settings (besides methods, draws, workers) and the same plan (see :func:`kept_methods`)."""
    sc = scenario(name)
    eps = tube_radius_um(sc)
    final = FsPath(out_root) / "execution" / sc.name
    stage = StagedFolder(final)
    try:
        t0 = time.perf_counter()
        plan = make_plan(sc, log)
        plan.stats.setdefault("path", sc.path.to_dict())
        plan.stats.setdefault("T_s", sc.T_s)
        plan.save(stage.dir / "plan")
        kept, old = kept_methods(final, settings, Solution.load(stage.dir / "plan")) if keep else ([], {})
        old_rows = _read_rows(final, kept) if kept else {}
        if kept:
            log(f"[{sc.name}] kept from the previous run (same settings and plan): {', '.join(kept)}")
        mpc_stem = None
        mpc_info: dict[str, Any] = dict(old.get("mpc", {})) if "mpc" in kept else {}
        if "mpc" in kept:
            for suffix in (".csv", ".json"):
                shutil.copy2(final / f"plan_mpc{suffix}", stage.dir / f"plan_mpc{suffix}")
        mpc_settings = settings
        if "mpc" in settings.methods:
            mpc_plan, fraction, tight_status = make_mpc_plan(sc, plan, settings.mpc)
            mpc_plan.stats.setdefault("path", sc.path.to_dict())
            mpc_plan.stats.setdefault("T_s", sc.T_s)
            mpc_plan.save(stage.dir / "plan_mpc")
            mpc_stem = os.fspath(stage.dir / "plan_mpc")
            mpc_settings = replace(settings, mpc=replace(settings.mpc, tube_fraction=fraction))
            mpc_info = {"tightened_status": tight_status, "tube_fraction_used": fraction, "plan_energy_mT2_s": mpc_plan.energy_mT2_s,
                        "plan_max_field_mT": mpc_plan.max_field_mT}
            log(f"[{sc.name}] MPC plan: tightened tube {tight_status}; re-plans in {fraction:g} eps, start plan energy {mpc_plan.energy_mT2_s:.4g} mT^2 s")
        checks = plan_checks(sc, plan, settings)
        log(
            f"[{sc.name}] re-simulation {checks['resim_deviation_um']:.3g} um ({'verified' if checks['verified_open_loop'] else 'NOT verified'} open loop); "
            f"lab-playback growth {checks['growth_open_lab_per_tau']:.3g}/tau, with TVLQR {checks['growth_closed_tvlqr_per_tau']:.3g}/tau; "
            f"nominal TVLQR deviation {checks['nominal_tvlqr_deviation_um']:.3g} um"
        )
        seeds = list(range(settings.first_seed, settings.first_seed + settings.draws))
        rows: dict[str, list[dict[str, Any]]] = {}
        timing: dict[str, tuple[float, float]] = {}
        stem = os.fspath(stage.dir / "plan")
        for method in settings.methods:
            run_settings = mpc_settings if method == "mpc" else settings
            w0 = time.perf_counter()
            jobs = _chunks(seeds, 4 * settings.workers)
            got: list[dict[str, Any]] = []
            if pool is None:
                it = (run_draws(name, method, ch, run_settings, stem, mpc_stem) for ch in jobs)
                for part in progress_bar(it, len(jobs), f"[{sc.name}] {method}", enabled=progress):
                    got += part
            else:
                futs = [pool.submit(run_draws, name, method, ch, run_settings, stem, mpc_stem) for ch in jobs]
                for f in progress_bar(cf.as_completed(futs), len(futs), f"[{sc.name}] {method}", enabled=progress):
                    got += f.result()
            got.sort(key=lambda r: r["seed"])
            rows[method] = got
            timing[method] = (time.perf_counter() - w0, float(sum(r["cpu_s"] for r in got)))
            ms = method_summary(got, *timing[method])
            log(
                f"[{sc.name}] {method}: {ms['successes']}/{ms['draws']} within 2 eps, final error median "
                f"{ms['final_error_um']['median']:.3g} um, energy overhead median {100 * ms['energy_overhead']['median']:.3g} %, "
                f"{timing[method][0]:.1f} s wall"
            )
        methods = [m for m in METHODS if m in settings.methods or m in kept]
        rows.update(old_rows)
        method_summaries = {m: (old["methods"][m] if m in kept else method_summary(rows[m], *timing[m])) for m in methods}
        summary = {
            "scenario": sc.to_dict(),
            "params": sc.params.to_dict(),
            "eps_um": eps,
            "success_radius_um": TUBE_FACTOR * eps,
            "settings": {**settings.to_dict(), "methods": methods},
            "draws_per_method": {m: len(rows[m]) for m in methods},
            "kept_methods": kept,
            "plan": checks,
            "diffusion": diffusion_coefficients(sc.params, settings.execution.temperature_K),
            "thermal_number": thermal_number(sc.params, settings.execution.temperature_K),
            "methods": method_summaries,
            "mpc": mpc_info,
            "wall_s": time.perf_counter() - t0,
            "versions": versions(),
            "loadavg": list(os.getloadavg()),
            "cpu_count": os.cpu_count(),
        }
        all_rows = [r for m in methods for r in rows[m]]
        atomic_write_text(stage.dir / "draws.csv", _csv(all_rows))
        for m in methods:
            atomic_write_text(stage.dir / f"fan_{m}.csv", _fan_csv(rows[m]))
        _save_figure(
            fan_figure(sc, plan, {m: [r["_fan"] for r in rows[m]] for m in methods}, {m: [r["success"] for r in rows[m]] for m in methods}, eps),
            stage.dir / "fan.png",
        )
        _save_figure(errors_figure(sc, {m: rows[m] for m in methods}, eps), stage.dir / "errors.png")
        atomic_write_text(stage.dir / "summary.json", to_json(summary))
        stage.commit()
    except BaseException:
        stage.discard()
        raise
    return ScenarioResult(sc.name, final, summary, rows)


def write_readme(out_root: FsPath) -> FsPath:
    """``OUT/execution/README.md``: one row per scenario and method from the summaries."""
    root = FsPath(out_root) / "execution"
    import json

    lines = [
        "# Executing plans",
        "",
        "Written by `python -m scenarios execute` (do not edit by hand). Each draw executes the scenario's optimal plan on a true "
        "swimmer whose η, ξ, κ_j, M_i are off by up to ±X % (uniform), starting off the plan, measured with noise at every feedback "
        "time, with Brownian motion at 300 K (see the README, *Executing a plan*). *within 2ε*: the tracked point stays within twice "
        "the tube radius of the path at every integration step, k of n draws (95 % Wilson interval); a method may have fewer draws "
        "than the others (MPC, whose Ipopt re-plans make a draw ~10 times dearer): its seeds are then the first n of theirs, so the "
        "swimmers are the same; errors in μm; *energy overhead*: executed ∫|H|²dt over the plan's, minus 1; *wall*: the method's "
        "draws on the worker pool (loaded machine).",
        "",
        "| scenario | plan re-sim (μm) | lab growth (1/τ) | method | within 2ε | 95 % interval | final err median (μm) | final err p90 (μm) | max err median (μm) | energy overhead median | energy overhead p90 | wall (s) | MPC re-plan CPU median (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for d in sorted(p for p in root.iterdir() if (p / "summary.json").is_file()):
        s = json.loads((d / "summary.json").read_text(encoding="utf-8"))
        pl = s["plan"]
        for m, ms in s["methods"].items():
            lo, hi = ms["success_wilson95"]
            rp = ms.get("replans", {}).get("cpu_s", {}).get("median")
            lines.append(
                f"| [{d.name}]({d.name}/) | {pl['resim_deviation_um']:.3g} | {pl['growth_open_lab_per_tau']:.3g} | {m} | "
                f"{ms['successes']}/{ms['draws']} | {lo:.2f}–{hi:.2f} | {ms['final_error_um']['median']:.3g} | {ms['final_error_um']['p90']:.3g} | "
                f"{ms['max_error_um']['median']:.3g} | {100 * ms['energy_overhead']['median']:+.2f} % | {100 * ms['energy_overhead']['p90']:+.2f} % | "
                f"{ms['wall_s_total']:.0f} | "
                f"{'–' if rp is None else f'{rp:.2f}'} |"
            )
    lines.append("")
    path = root / "README.md"
    atomic_write_text(path, "\n".join(lines))
    return path


def run_study(
    names: Sequence[str] = STUDY_SCENARIOS,
    out_root: FsPath = FsPath("results"),
    settings: StudySettings = StudySettings(),
    progress: bool = True,
    log: Callable[[str], Any] = print,
) -> list[ScenarioResult]:
    """Every scenario of ``names`` on one process pool; then the README table."""
    for n in names:  # bad names fail before any work
        scenario(n)
    results = []
    with cf.ProcessPoolExecutor(max_workers=settings.workers) as pool:
        try:
            for n in names:
                results.append(run_scenario(n, out_root, settings, pool=pool, progress=progress, log=log))
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
    write_readme(out_root)
    return results


__all__ = [
    "METHODS",
    "PlanFailed",
    "cli",
    "STUDY_SCENARIOS",
    "StudySettings",
    "make_plan",
    "run_draw",
    "run_draws",
    "run_scenario",
    "run_study",
    "scenario",
    "wilson_interval",
    "write_readme",
]


# ---- command line -------------------------------------------------------------------------------
def settings_from_args(args: Any) -> StudySettings:
    """StudySettings from the ``execute`` command's options (None: the default)."""
    kw: dict[str, Any] = {}
    if args.draws is not None:
        kw["draws"] = args.draws
    if args.methods is not None:
        kw["methods"] = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    if args.workers is not None:
        kw["workers"] = args.workers
    if args.per_interval is not None:
        kw["per_interval"] = args.per_interval
    if args.first_seed is not None:
        kw["first_seed"] = args.first_seed
    if args.mismatch is not None:
        kw["execution"] = replace(ExecutionSettings(), mismatch_pct=args.mismatch)
    return StudySettings(**kw)


def cli(args: Any, log: Callable[[str], Any] = print) -> int:
    """``python -m scenarios execute``: 0 when every plan was solved and executed, 1 when a
    scenario's plan failed (its Ipopt status is printed; nothing is executed on it).
    Bad input raises ValueError (exit 2 in the command line)."""
    settings = settings_from_args(args)
    names = list(args.names) or list(STUDY_SCENARIOS)
    for n in names:
        scenario(n)
    quiet = bool(args.quiet)
    say: Callable[[str], Any] = (lambda *a: None) if quiet else log
    status = 0
    with cf.ProcessPoolExecutor(max_workers=settings.workers) as pool:
        try:
            for n in names:
                try:
                    res = run_scenario(n, args.out, settings, pool=pool, progress=not quiet, log=say, keep=bool(getattr(args, "keep", False)))
                except PlanFailed as err:
                    log(f"[{n}] {err}")
                    status = 1
                    continue
                log(f"[{res.name}] results in {res.out_dir}/")
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
    path = write_readme(args.out)
    log(f"wrote {path}")
    return status
