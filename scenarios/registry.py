"""Named scenarios, as data: one small TOML file each in ``scenarios/data/``.

A scenario file holds the swimmer (the Table values unless overridden), the reference path
(any :mod:`ocp.paths` type, by its fields), the horizon, optionally the start state, the
explicit method's stopping rules and the optimal-control settings (problem and grid); the
README's "Scenario files" section describes it for users. Example::

    description = "A small circle back to its start"
    T_s = 1.494e-3
    theta0_rad = 0.0
    # Z0 = [0.0, 0.0, 0.0, 0.0, 0.785]   # optional start (x um, y um, theta, alpha1, alpha2 rad);
    #                                     # default: rest shape on the path's start, heading theta0_rad

    [swimmer]                     # SwimmerParams fields; the Table values by default
    rest_angles_rad = [0.0, 0.7853981634]

    [path]
    type = "Circle"               # a class of ocp.paths, with its fields
    radius_um = 2.0
    period_s = 1.494e-3

    [explicit]                    # ocp.explicit.ExplicitOptions fields
    D_min = 1e-3

    [ocp]                         # ocp.problem.Problem fields (mode, eps_um, resim_tol_um, …),
    mode = "tube"                 # grid fields (N, degree, scheme, elements, grading),
    eps_um = 0.5                  # plus init, max_iter, max_wall_time_s, budget_s, refine, solver
    N = 100

    [compare]
    eps_um = [0.1, 0.2, 0.5, 1.0] # the Pareto sweep of `python -m scenarios compare`

    [regression]                  # optional: a smaller grid for the regression test
    N = 40

Every error names the file and the bad key or value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path as FsPath
from typing import Any

from models.params import SwimmerParams
from models.swimmer import SwimmerModel
from ocp import cascade
from ocp.collocation import Grid
from ocp.explicit import START_TOLERANCE_ELL, ExplicitOptions, track
from ocp.paths import Path, path_from_dict
from ocp.problem import Problem
from ocp.solution import Solution
from ocp.solver import INIT_AUTO, INIT_KINDS, SOLVERS, IpoptOptions
from scenarios.specs import SpecError, builtin_names, check_keys, errors_as, number, read_builtin, read_toml, table

SCENARIO_LEVEL_KEYS: frozenset[str] = frozenset({"params", "path", "T_s", "theta0_rad", "Z0"})
"""Problem fields a scenario sets once for all its runs (swimmer, path, horizon, start)."""
PROBLEM_KEYS: frozenset[str] = frozenset({f.name for f in fields(Problem) if f.init} - SCENARIO_LEVEL_KEYS)
"""Problem fields an [ocp] table (or the command line) may set."""
GRID_KEYS: frozenset[str] = frozenset({f.name for f in fields(Grid)})
RUN_KEYS: frozenset[str] = frozenset({"init", "max_iter", "max_wall_time_s", "budget_s", "refine", "solver"})
DEFAULT_BUDGET_S: float = 900.0
"""Wall budget (s) of a scenario's optimal control, every start, cascade level and mesh
refinement round together (``--budget``): 15 minutes, generous for every committed scenario
(the slowest, circle, took 79-190 s wall on a loaded machine), so that a problem that cannot
be solved ends with a diagnosis in bounded time instead of running for tens of minutes."""
TOP_KEYS: frozenset[str] = frozenset(
    {"description", "T_s", "theta0_rad", "Z0", "swimmer", "path", "explicit", "ocp", "compare", "regression"}
)
BUILTIN_FOLDER: str = "data"
"""Folder of the built-in scenario files inside the scenarios package."""


class ScenarioError(SpecError):
    """A scenario file or name that cannot be used; the message says which and why."""


@dataclass(frozen=True)
class OcpSettings:
    """The optimal-control part of a scenario (physical units, as in :class:`Problem`).

    ``init`` "auto" (the default) is resolved by :meth:`start`; ``refine`` (on by default
    for scenario runs): mesh refinement by re-simulation from ``grid`` to the verdict's
    tolerance (``solve(..., refine=...)``); ``solver``: "ipopt" or "fatrop"."""

    problem: dict[str, Any] = field(default_factory=dict)
    grid: Grid = Grid()
    init: str = INIT_AUTO
    max_iter: int = IpoptOptions().max_iter
    max_wall_time_s: float = IpoptOptions().max_wall_time_s
    budget_s: float = DEFAULT_BUDGET_S
    refine: bool = True
    solver: str = "ipopt"

    def start(self) -> str:
        """The initial guess a scenario run solves from: ``init``, with "auto" resolved to
        "cascade" from cascade.AUTO_N control intervals on (a uniform grid: there the
        cascade is faster than a single solve, see the README), else to "explicit" (a
        scenario has a path to track)."""
        if self.init != INIT_AUTO:
            return self.init
        return "cascade" if self.grid.counts is None and self.grid.N >= cascade.AUTO_N else "explicit"

    def with_overrides(self, **kw: Any) -> "OcpSettings":
        """A copy with command-line style overrides (None means: keep)."""
        problem = dict(self.problem)
        grid_kw: dict[str, Any] = {}
        out = self
        for key, value in kw.items():
            if value is None:
                continue
            if key in PROBLEM_KEYS:
                problem[key] = value
            elif key in GRID_KEYS:
                grid_kw[key] = value
            elif key in RUN_KEYS:
                out = replace(out, **{key: value})
            else:
                raise ScenarioError(f"unknown optimal-control setting {key!r}")
        if grid_kw:
            out = replace(out, grid=replace(out.grid, **grid_kw))
        if not isinstance(out.init, str) or out.init not in (*INIT_KINDS, INIT_AUTO):
            raise ScenarioError(f"init must be one of {(*INIT_KINDS, INIT_AUTO)}, got {out.init!r}")
        if not isinstance(out.refine, bool):
            raise ScenarioError(f"refine must be true or false, got {out.refine!r}")
        if out.solver not in SOLVERS:
            raise ScenarioError(f"solver must be one of {SOLVERS}, got {out.solver!r}")
        if isinstance(out.max_iter, bool) or not isinstance(out.max_iter, int) or out.max_iter < 1:
            raise ScenarioError(f"max_iter must be a positive integer, got {out.max_iter!r}")
        wall = out.max_wall_time_s
        if isinstance(wall, bool) or not isinstance(wall, (int, float)) or not (math.isfinite(wall) and wall > 0):
            raise ScenarioError(f"max_wall_time_s must be a positive number of seconds, got {wall!r}")
        budget = out.budget_s
        if isinstance(budget, bool) or not isinstance(budget, (int, float)) or not (math.isfinite(budget) and budget > 0):
            raise ScenarioError(f"budget_s must be a positive number of seconds, got {budget!r}")
        return replace(out, problem=problem, max_wall_time_s=float(wall), budget_s=float(budget))


@dataclass(frozen=True)
class Scenario:
    """One named scenario."""

    name: str
    description: str
    params: SwimmerParams
    path: Path
    T_s: float
    theta0_rad: float
    explicit: ExplicitOptions
    ocp: OcpSettings
    compare_eps_um: tuple[float, ...] = ()
    regression: OcpSettings | None = None
    source: str = ""
    Z0: tuple[float, ...] | None = None

    def problem(self, settings: OcpSettings | None = None, model: SwimmerModel | None = None) -> Problem:
        """The :class:`Problem` of these (or the given) optimal-control settings
        (``model``: the scenario's swimmer, already built, handed down to the Problem)."""
        s = self.ocp if settings is None else settings
        kw = dict(s.problem)
        if "target_um" in kw and kw["target_um"] is not None:
            kw["target_um"] = tuple(kw["target_um"])
        path = None if kw.get("mode") == "point" else self.path
        swimmer: SwimmerParams | SwimmerModel = self.params if model is None else model
        return Problem(params=swimmer, path=path, T_s=self.T_s, theta0_rad=self.theta0_rad, Z0=self.Z0, **kw)

    def explicit_solution(self, model: SwimmerModel | None = None) -> Solution:
        """The paper's explicit method on this scenario (``model``: an already built one)."""
        swimmer = self.params if model is None else model
        return track(swimmer, self.path, self.T_s, theta0_rad=self.theta0_rad, options=self.explicit, Z0=self.Z0)

    def ipopt(self, settings: OcpSettings | None = None) -> IpoptOptions:
        """Ipopt options of these (or the given) settings."""
        s = self.ocp if settings is None else settings
        return replace(IpoptOptions(), max_iter=s.max_iter, max_wall_time_s=s.max_wall_time_s)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (for summary.json)."""
        return {
            "name": self.name,
            "description": self.description,
            "T_s": self.T_s,
            "T_tau": self.T_s / self.params.scales.time_s,
            "theta0_rad": self.theta0_rad,
            "Z0": None if self.Z0 is None else list(self.Z0),
            "path": self.path.to_dict(),
            "explicit": {f.name: getattr(self.explicit, f.name) for f in fields(ExplicitOptions)},
            "ocp": {
                **self.ocp.problem,
                **{f.name: getattr(self.ocp.grid, f.name) for f in fields(Grid)},
                "init": self.ocp.init,
                "max_iter": self.ocp.max_iter,
                "max_wall_time_s": self.ocp.max_wall_time_s,
                "budget_s": self.ocp.budget_s,
                "refine": self.ocp.refine,
                "solver": self.ocp.solver,
            },
        }


def _ocp_settings(src: str, where: str, entries: dict[str, Any], base: OcpSettings | None = None) -> OcpSettings:
    """The optimal-control settings of table ``where`` ("ocp" or "regression") over ``base``."""
    check_keys(src, where, entries, PROBLEM_KEYS | GRID_KEYS | RUN_KEYS)
    start = OcpSettings() if base is None else base
    try:
        return start.with_overrides(**entries)
    except (TypeError, ValueError) as err:
        raise ScenarioError(f"{src}: [{where}] {err}") from None


def _start_state(src: str, raw: Any, params: SwimmerParams, path: Path) -> tuple[float, ...]:
    """The Z0 entry: n_states numbers on the path's start (ScenarioError otherwise)."""
    if not isinstance(raw, list) or len(raw) != params.n_states:
        raise ScenarioError(
            f"{src}: Z0 must be a list of {params.n_states} numbers (x um, y um, theta rad, alpha rad ...), got {raw!r}"
        )
    Z0 = tuple(number(src, f"Z0[{i}]", v) for i, v in enumerate(raw))
    gap = math.hypot(Z0[0] - path.start()[0], Z0[1] - path.start()[1])
    if gap > START_TOLERANCE_ELL * params.length_um:
        raise ScenarioError(
            f"{src}: Z0 = {list(Z0)} starts {gap:.3g} um from the path's start {path.start().tolist()} um; the "
            "explicit method starts on the path: move the path (its start_um) instead"
        )
    return Z0


def _compare_eps(src: str, data: dict[str, Any]) -> tuple[float, ...]:
    """The [compare] tube radii (μm, each positive)."""
    eps = table(src, data, "compare").get("eps_um", [])
    if not isinstance(eps, list):
        raise ScenarioError(f"{src}: [compare] eps_um must be a list, got {eps!r}")
    return tuple(number(src, f"[compare] eps_um[{i}]", e, positive=True) for i, e in enumerate(eps))


def _swimmer_path_explicit(src: str, data: dict[str, Any]) -> tuple[SwimmerParams, Path, ExplicitOptions]:
    """The [swimmer], [path] and [explicit] tables, each error naming its table."""
    try:
        params = SwimmerParams.from_dict(table(src, data, "swimmer")) if "swimmer" in data else SwimmerParams.paper()
    except SpecError:
        raise
    except ValueError as err:
        raise ScenarioError(f"{src}: [swimmer] {err}") from None
    try:
        path = path_from_dict(table(src, data, "path"))
    except SpecError:
        raise
    except (TypeError, ValueError) as err:
        raise ScenarioError(f"{src}: [path] {err}") from None
    try:
        explicit = ExplicitOptions(**table(src, data, "explicit"))
    except SpecError:
        raise
    except (TypeError, ValueError) as err:
        raise ScenarioError(f"{src}: [explicit] {err}") from None
    return params, path, explicit


@errors_as(ScenarioError)
def scenario_from_dict(name: str, data: dict[str, Any], src: str = "<dict>") -> Scenario:
    """Build and validate a scenario from the content of its TOML file."""
    check_keys(src, "", data, TOP_KEYS)
    for key in ("T_s", "path"):
        if key not in data:
            raise ScenarioError(f"{src}: missing required key {key!r}")
    params, path, explicit = _swimmer_path_explicit(src, data)
    ocp = _ocp_settings(src, "ocp", table(src, data, "ocp"))
    regression = _ocp_settings(src, "regression", table(src, data, "regression"), ocp) if "regression" in data else None
    sc = Scenario(
        name=name,
        description=str(data.get("description", "")),
        params=params,
        path=path,
        T_s=number(src, "T_s", data["T_s"], positive=True),
        theta0_rad=number(src, "theta0_rad", data.get("theta0_rad", 0.0)),
        explicit=explicit,
        ocp=ocp,
        compare_eps_um=_compare_eps(src, data),
        regression=regression,
        source=src,
        Z0=_start_state(src, data["Z0"], params, path) if "Z0" in data else None,
    )
    try:
        sc.problem()  # validates the optimal-control statement now, not at solve time
        if regression is not None:
            sc.problem(regression)
    except ValueError as err:
        raise ScenarioError(f"{src}: {err}") from None
    return sc


@errors_as(ScenarioError)
def load_file(path: str | FsPath) -> Scenario:
    """A scenario from a TOML file (its name is the file's stem)."""
    p = FsPath(path)
    return scenario_from_dict(p.stem, read_toml(p, "scenario file"), str(p))


def registry() -> dict[str, Scenario]:
    """All built-in scenarios by name (a fresh dict each call)."""
    return {name: get(name) for name in names()}


def names() -> list[str]:
    """Names of the built-in scenarios, without loading them."""
    return builtin_names(BUILTIN_FOLDER)


@errors_as(ScenarioError)
def get(name: str) -> Scenario:
    """The built-in scenario ``name``, or a scenario file's path; unknown names get
    a ScenarioError suggesting the closest names."""
    if name.endswith(".toml"):
        return load_file(name)
    data, src = read_builtin(BUILTIN_FOLDER, name, "scenario")
    return scenario_from_dict(name, data, src)
