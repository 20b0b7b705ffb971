"""What one cell of a sweep computes: the cell kinds and the pure cell function.

A cell is one scenario (a base scenario with the sweep's overrides applied, validated before
anything runs) and a list of kinds to compute on it. :func:`run_cell` is a pure function of
its :class:`CellTask`: it builds the swimmer model once, runs each kind in order and returns
one row (a flat dict of plain values: the kinds' columns prefixed ``KIND.``, the cell's
status, wall and CPU time, and which worker ran it).

A kind is one :class:`CellKind`: a function of a :class:`CellContext` returning its columns
(physical units, as in the rest of the package), the list of those columns (so that failed
cells have the same schema) and the column a figure minimises. The built-in kinds are
``explicit`` (the paper's explicit tracking), ``ocp`` (the energy-optimal steering, warm
started as the scenario says), both with their Solution's verdict (:mod:`ocp.verdict`:
``verified``, the reason, the re-simulated error), and ``kalman`` (the Π₂ Kalman singular
values of the linearisation at rest, from :mod:`models.linearize`), and ``gait`` (the fastest
verified gait of the cell's swimmer under ``gait.hmax_mT``, from :mod:`ocp.gait` through
:mod:`scenarios.gaits`; its metric, the speed, is maximised). A new kind (a long-range plan)
is one function and one entry of :data:`KINDS`; a kind that needs settings of its own reads them
from a top-level table of the cell's data named by ``CellKind.table``, which is kept out of
the scenario.

Also here, because both executors (:mod:`scenarios.sweep.run`'s serial one and
:mod:`scenarios.sweep.dask`) hand rows on the same way: :data:`RowSink`, what receives the
finished cells, and :class:`ClusterLost`.
"""

from __future__ import annotations

import datetime as _dt
import os
import socket
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from functools import cached_property
from types import MappingProxyType
from typing import Any

from models.linearize import linearise
from models.swimmer import SwimmerModel, build_model
from ocp.interrupts import stop_signals_deferred
from ocp.judge import judge, with_verdict
from ocp.solution import Solution
from ocp.solver import INTERRUPTED_STATUS
from scenarios.registry import Scenario, scenario_from_dict
from scenarios.runner import solve_optimal_control
from scenarios.specs import boolean, check_keys, integer, number

CELL_MAX_WALL_TIME_S: float = 1e6
"""Ipopt's wall-time limit in a cell (s): in effect none. A wall-time limit would make a
cell's row depend on how loaded its machine was; cells end by Ipopt's iteration limit
(``ocp.max_iter``, a deterministic bound) instead."""
CELL_CODE_VERSION: int = 1
"""Version of what the cells compute, part of every cell's key (scenarios.sweep.spec.cell_key):
bump it when a kind's computation changes (not its speed or its messages), so that a resumed
sweep recomputes its cells instead of mixing rows of the old and the new code. Version 1 is
left out of the key, which keeps the keys of the rows computed before the version existed."""
CELL_OK: str = "ok"
"""``cell_status`` of a cell whose kinds all ran (whatever their solvers reported)."""
CELL_FAILED: str = "failed"
"""``cell_status`` of a cell that raised, or whose workers died while running it."""


@dataclass
class CellContext:
    """What the kinds of one cell share: its data and, built once on first use, the
    scenario, the swimmer model and the explicit solution.

    Attributes:
        name: the base scenario's name.
        data: the cell's data (the scenario's TOML content with the overrides applied).
        source: where the data came from (for error messages).
        kind_tables: top-level tables owned by kinds, kept out of the scenario.
    """

    name: str
    data: dict[str, Any]
    source: str
    kind_tables: frozenset[str] = frozenset()

    def settings(self, table: str) -> dict[str, Any]:
        """The top-level table ``table`` of the cell's data ({} when absent)."""
        value = self.data.get(table, {})
        return dict(value) if isinstance(value, Mapping) else {}

    @cached_property
    def scenario(self) -> Scenario:
        """The validated scenario (ScenarioError naming the bad key or value otherwise)."""
        data = {k: v for k, v in self.data.items() if k not in self.kind_tables}
        return scenario_from_dict(self.name, data, self.source)

    @cached_property
    def model(self) -> SwimmerModel:
        """The swimmer's CasADi Functions, built once per cell and handed to every kind."""
        return build_model(self.scenario.params)

    @cached_property
    def explicit(self) -> Solution:
        """The explicit method on the scenario, judged by re-simulation (ocp.verdict); also
        the ocp's warm start."""
        ex = self.scenario.explicit_solution(self.model)
        return with_verdict(ex, judge(ex, model=self.model))

    def __getstate__(self) -> dict[str, Any]:
        # Ship the validated scenario, not the model or solutions: the worker builds those.
        state = {k: self.__dict__[k] for k in ("name", "data", "source", "kind_tables")}
        if "scenario" in self.__dict__:
            state["scenario"] = self.__dict__["scenario"]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)


KindRun = Callable[[CellContext], dict[str, Any]]
KindCheck = Callable[[CellContext], None]


def check_scenario(ctx: CellContext) -> None:
    """The default check of a kind: the cell's scenario validates."""
    ctx.scenario  # noqa: B018 (building it is the check)


@dataclass(frozen=True)
class CellKind:
    """One thing a cell can compute.

    Attributes:
        name: the kind's name in sweep files (``compute = [...]``) and its column prefix.
        run: the computation; returns a dict with (a subset of) ``columns``.
        columns: the kind's columns (without prefix), in table order.
        check: validation before anything runs (raises ValueError naming the bad value).
        metric: the column a figure shows and minimises ("" for none).
        ok: boolean columns that must all be true for the metric to count as a result.
        table: a top-level table of the cell's data holding the kind's own settings,
            kept out of the scenario ("" for none).
        maximise: the best cell has the largest metric (a speed), not the least (an energy).
        panels: columns drawn under the metric in a line figure, with whether on a log scale.
    """

    name: str
    run: KindRun
    columns: tuple[str, ...]
    check: KindCheck = check_scenario
    metric: str = ""
    ok: tuple[str, ...] = ()
    table: str = ""
    maximise: bool = False
    panels: tuple[tuple[str, bool], ...] = (("max_field_mT", True), ("min_D", False))


# ---- the built-in kinds -------------------------------------------------------------------
EXPLICIT_COLUMNS: tuple[str, ...] = (
    "status", "success", "verified", "verdict", "t_end_s", "energy_mT2_s", "max_field_mT",
    "max_tracking_error_um", "min_D", "resim_error_um",
)
OCP_COLUMNS: tuple[str, ...] = (
    "status", "success", "verified", "verdict", "return_status", "objective", "energy_mT2_s", "max_field_mT",
    "min_D", "max_tracking_error_um", "resim_error_um", "open_loop_growth", "iterations", "wall_time_s", "init",
    "hint",
)
KALMAN_COLUMNS: tuple[str, ...] = ("rank", "sigma1", "sigma2")


def explicit_cell(ctx: CellContext) -> dict[str, Any]:
    """The paper's explicit method: where it stops, its verdict, energy, peak field, min D."""
    s = ctx.explicit.summary()
    return {k: s.get(k) for k in EXPLICIT_COLUMNS}


def ocp_cell(ctx: CellContext) -> dict[str, Any]:
    """The energy-optimal steering with the scenario's settings as ``python -m scenarios solve``
    solves it (:func:`scenarios.runner.solve_optimal_control`: its start, the fallback starts,
    the cell's explicit Solution), with no wall-time limit (see CELL_MAX_WALL_TIME_S), on the
    scenario's own grid: without the command's mesh refinement, so that a cell's verdict
    reports the scenario's grid as it is. The row's ``verified``, ``verdict`` and ``resim_error_um`` are
    the Solution's verdict (ocp.judge.judge)."""
    sc = ctx.scenario
    settings = sc.ocp.with_overrides(max_wall_time_s=CELL_MAX_WALL_TIME_S, refine=False)
    sol = solve_optimal_control(sc, settings, model=ctx.model, explicit=ctx.explicit)
    if sol.status == INTERRUPTED_STATUS:  # Ctrl-C in a serial run: not a result
        raise KeyboardInterrupt
    s = sol.summary()
    return {k: s.get(k) for k in OCP_COLUMNS}


def kalman_cell(ctx: CellContext) -> dict[str, Any]:
    """Π₂ Kalman rank and singular values at rest (dimensionless, unit-normalised columns
    of K; see :mod:`models.linearize`) of the cell's swimmer."""
    lin = linearise(ctx.model)
    s = lin.pi2_singular_values
    return {"rank": int(lin.pi2_rank), "sigma1": float(s[0]), "sigma2": float(s[1])}


# ---- the gait kind ------------------------------------------------------------------------
GAIT_TABLE: str = "gait"
"""The top-level table of a gait cell's settings (``gait.hmax_mT`` and the keys below)."""
GAIT_SETTINGS: frozenset[str] = frozenset({"hmax_mT", "spec", "N", "multistart", "sinusoid_betas_rad", "sinusoid_periods_s"})
"""Keys of the gait table: the bound (mT, required), the gait specification whose first
(reference) entry is solved (default GAIT_DEFAULT_SPEC), the field intervals per cycle (its
grid's N by default), whether the reference is solved from several starts (default true, as
``python -m scenarios gaits``), and the sinusoid search grid of the baseline (β in rad,
periods in s; ocp.gait.sinusoid's default grid when absent)."""
GAIT_DEFAULT_SPEC: str = "table"
"""The gait specification a gait cell takes its reference problem from (the fastest stroke,
direction and period free)."""
GAIT_COLUMNS: tuple[str, ...] = (
    "status", "success", "verified", "verdict", "bound_mT", "speed_um_per_s", "direction_rad", "period_s",
    "energy_per_distance_mT2_s_per_um", "max_field_mT", "min_D", "iterations", "intervals", "transient_cycles",
    "sinusoid_speed_um_per_s", "speed_ratio", "wall_time_s", "cpu_time_s",
)


def _gait_list(src: str, key: str, value: Any) -> list[float]:
    if not isinstance(value, (list, tuple)) or not value:
        raise ValueError(f"{src}: {key} must be a non-empty list of numbers, got {value!r}")
    return [number(src, key, v, positive=True) for v in value]


def gait_spec(ctx: CellContext) -> Any:
    """The :class:`scenarios.gaits.GaitSpec` of a gait cell: the specification named by
    ``gait.spec`` reduced to its first (reference) entry, on the cell's swimmer (the
    scenario's ``[swimmer]``, with the sweep's overrides) under ``gait.hmax_mT``; a ValueError
    naming the key of any bad setting."""
    from scenarios.gaits import load_spec

    s = ctx.settings(GAIT_TABLE)
    src = ctx.source

    def key(k: str) -> str:
        return f"{GAIT_TABLE}.{k}"

    check_keys(src, "", [key(k) for k in s], [key(k) for k in GAIT_SETTINGS])
    name = s.get("spec", GAIT_DEFAULT_SPEC)
    if not isinstance(name, str):
        raise ValueError(f"{src}: {key('spec')} must be the name of a gait specification, got {name!r}")
    try:
        spec = load_spec(name)
    except ValueError as err:
        raise ValueError(f"{src}: {key('spec')} = {name!r}: {err}") from None
    grid = replace(spec.grid, N=integer(src, key("N"), s["N"], minimum=1)) if "N" in s else spec.grid
    boolean(src, key("multistart"), s.get("multistart", True))
    sinusoid = dict(spec.sinusoid)
    if "sinusoid_betas_rad" in s:
        sinusoid["betas_rad"] = _gait_list(src, key("sinusoid_betas_rad"), s["sinusoid_betas_rad"])
    if "sinusoid_periods_s" in s:
        sinusoid["periods_s"] = _gait_list(src, key("sinusoid_periods_s"), s["sinusoid_periods_s"])
    if "hmax_mT" not in s:
        raise ValueError(f"{src}: {key('hmax_mT')} (the bound on |H|, mT) is required by the gait kind")
    hmax = number(src, key("hmax_mT"), s["hmax_mT"], positive=True)
    out = replace(spec, params=ctx.scenario.params, hmax_mT=hmax, grid=grid, entries=spec.entries[:1], sinusoid=sinusoid)
    out.problem(out.entries[0], None, None)  # the reference problem validates (GaitSpecError otherwise)
    return out


def check_gait(ctx: CellContext) -> None:
    """A gait cell's check: its scenario validates and so do its gait settings."""
    check_scenario(ctx)
    gait_spec(ctx)


def gait_cell(ctx: CellContext) -> dict[str, Any]:
    """The fastest verified gait of the cell's swimmer under ``gait.hmax_mT``: the best
    sinusoid under the bound as the baseline (:func:`scenarios.gaits.baseline`), then the
    specification's reference gait problem solved from it (and, with ``gait.multistart``,
    from square waves around it; the best verified kept) and verified by re-simulation
    (:func:`scenarios.gaits.solve_entries`, :class:`ocp.gait.GaitSolver`), as ``python -m
    scenarios gaits`` builds a library's reference gait. Speed μm/s, period s, energy per
    distance mT²·s/μm; ``bound_mT`` the bound; ``intervals`` the field intervals per cycle of
    the result (twice ``gait.N`` when a refinement was needed); ``verified`` and ``verdict``
    from :func:`ocp.gait.verify_gait`;
    ``min_D`` the least D (D₀) over the re-simulations; ``iterations`` Ipopt's of the
    returned solve; ``wall_time_s``/``cpu_time_s`` of the baseline and the solve."""
    from ocp.gait import GaitSolver, baseline, solve_entries

    spec = gait_spec(ctx)
    multistart = bool(ctx.settings(GAIT_TABLE).get("multistart", True))
    t0, c0 = time.perf_counter(), time.thread_time()
    # A stop request (serial runs: this is the main thread) waits for the end of the cell: a
    # KeyboardInterrupt raised inside a CVODES right-hand side is reported by CasADi as an
    # integrator failure, which the gait code records as a failed re-simulation, so the row
    # would look like a result. On a Dask worker (another thread) nothing is deferred.
    with stop_signals_deferred() as stop:
        base, _ = baseline(spec)
        solver = GaitSolver(ctx.model, spec.hmax_mT, spec.grid)
        g = solve_entries(spec, base, solver=solver, log=lambda _s: None, multistart=multistart)[0]
    if stop or g.status == INTERRUPTED_STATUS:  # Ctrl-C in a serial run: not a result
        raise KeyboardInterrupt
    ver = g.verification or {}
    min_d = [float(ver[k]["min_D"]) for k in ("from_start", "from_rest") if isinstance(ver.get(k), Mapping) and "min_D" in ver[k]]
    rest = ver.get("from_rest") if isinstance(ver.get("from_rest"), Mapping) else {}
    return {
        "status": g.status,
        "success": bool(g.stats.get("success", False)),
        "verified": bool(g.verified),
        "verdict": str(ver.get("reason") or g.stats.get("hint", "")),
        "bound_mT": spec.hmax_mT,
        "speed_um_per_s": g.speed_um_per_s,
        "direction_rad": g.direction_rad,
        "period_s": g.period_s,
        "energy_per_distance_mT2_s_per_um": g.energy_per_distance_mT2_s_per_um,
        "max_field_mT": g.max_field_mT,
        "min_D": min(min_d) if min_d else None,
        "iterations": int(g.stats.get("iterations", -1)),
        "intervals": int(g.n_intervals),
        "transient_cycles": rest.get("transient_cycles") if rest else None,
        "sinusoid_speed_um_per_s": base.speed_um_per_s,
        "speed_ratio": g.speed_um_per_s / base.speed_um_per_s,
        "wall_time_s": time.perf_counter() - t0,
        "cpu_time_s": time.thread_time() - c0,
    }


KINDS: Mapping[str, CellKind] = MappingProxyType(
    {
        k.name: k
        for k in (
            CellKind("explicit", explicit_cell, EXPLICIT_COLUMNS, metric="energy_mT2_s", ok=("verified",)),
            CellKind("ocp", ocp_cell, OCP_COLUMNS, metric="energy_mT2_s", ok=("verified",)),
            CellKind("kalman", kalman_cell, KALMAN_COLUMNS),
            CellKind("gait", gait_cell, GAIT_COLUMNS, check=check_gait, metric="speed_um_per_s", ok=("verified",),
                     table=GAIT_TABLE, maximise=True,
                     panels=(("period_s", True), ("energy_per_distance_mT2_s_per_um", True))),
        )
    }
)
"""The cell kinds by name."""


# ---- the cell function ----------------------------------------------------------------------
class ClusterLost(RuntimeError):
    """The cluster cancelled or lost cells (it shut down, or the connection dropped)."""


META_COLUMNS: tuple[str, ...] = ("wall_time_s", "cpu_time_s", "worker", "worker_pid", "host", "finished_at")
"""Columns every row has after the kinds' (s, s, worker address, pid, host, UTC time)."""


@dataclass(frozen=True)
class CellTask:
    """Everything a worker needs for one cell (picklable; kinds travel by reference, or by
    value when they are local functions)."""

    key: str
    context: CellContext
    kinds: tuple[CellKind, ...] = field(default_factory=tuple)


RowSink = Callable[[list[tuple[CellTask, dict[str, Any]]]], None]
"""Receives finished cells with their rows (the executors call it): records them, counts
them, draws progress."""


def kind_columns(kinds: tuple[CellKind, ...]) -> list[str]:
    """The prefixed columns of ``kinds``, in order."""
    return [f"{k.name}.{c}" for k in kinds for c in k.columns]


def _worker_address() -> str:
    """The Dask worker's address, or "serial" outside a worker (Dask is never imported here
    just to find out: a serial run does not load it)."""
    dist = sys.modules.get("distributed")
    if dist is None:
        return "serial"
    try:
        return str(dist.get_worker().address)
    except ValueError:
        return "serial"


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def run_cell(task: CellTask) -> dict[str, Any]:
    """Run the kinds of one cell; the row (see the module docstring).

    An exception in a kind makes the row ``cell_status = "failed"`` with the exception on
    one line in ``error``; KeyboardInterrupt propagates (an interrupted cell has no row).
    """
    t0, c0 = time.perf_counter(), time.thread_time()
    row: dict[str, Any] = {"key": task.key, "cell_status": CELL_OK, "error": ""}
    try:
        for kind in task.kinds:
            out = kind.run(task.context)
            row.update({f"{kind.name}.{c}": out.get(c) for c in kind.columns})
    except KeyboardInterrupt:
        raise
    except Exception as exc:  # a cell's failure is data: record it, the sweep goes on
        row["cell_status"] = CELL_FAILED
        row["error"] = _one_line(exc)
    row.update(
        {
            "wall_time_s": time.perf_counter() - t0,
            "cpu_time_s": time.thread_time() - c0,
            "worker": _worker_address(),
            "worker_pid": os.getpid(),
            "host": socket.gethostname(),
            "finished_at": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds"),
        }
    )
    return row


def failed_row(key: str, reason: str) -> dict[str, Any]:
    """The row of a cell that produced none (its workers died, or it was lost)."""
    return {
        "key": key,
        "cell_status": CELL_FAILED,
        "error": reason,
        "finished_at": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds"),
    }


def warm_up() -> int:
    """Import what the cells need (run once on each worker before the first cell, so the
    first cells do not pay the imports); returns the worker's pid."""
    return os.getpid()
