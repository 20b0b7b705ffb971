"""Sweep files: a base scenario, axes of overrides, what to compute; expanded into cells.

A sweep file is TOML::

    description = "Energy against the rest angle, four scenarios"
    base = ["line", "circle"]          # one scenario (name or .toml path, relative to this
                                       # file) or a list: the "scenario" axis
    compute = ["explicit", "ocp"]      # cell kinds (scenarios.sweep.cells.KINDS)

    [set]                              # overrides applied to every cell
    "ocp.N" = 40

    [axes]                             # the outer product of these, in this order
    "swimmer.alpha0_rad" = { start = -170, stop = 170, step = 10, unit = "deg", exclude = [0] }
    "ocp.eps_um" = [0.25, 0.5, 1.0]
    "ocp.hmax_mT" = { start = 5, stop = 500, num = 5, spacing = "log" }

    [figure]                           # optional: with two numeric axes, lines instead of
    x = "ocp.hmax_mT"                  # heatmaps: the metric against axis x, one line per
    lines = "ocp.eps_um"               # value of axis "lines"; log_x = true for a log x axis
    log_x = true

Keys are dotted paths into the scenario's file (``T_s``, ``theta0_rad``, ``swimmer.FIELD``,
``path.FIELD``, ``explicit.FIELD``, ``ocp.FIELD``; see :mod:`scenarios.registry`), plus
``swimmer.alpha0_rad``, the last rest angle (the paper's α0). Quoted (``"ocp.N" = …``) or as
TOML dotted keys (``ocp.N = …``), the same. An axis is a non-empty list of distinct values or
a range: ``start``, ``stop`` and either ``step`` (stop − start a whole number of steps, both
ends included) or ``num`` (points, ``spacing = "linear"`` or ``"log"``); ``exclude`` drops
values of the range, ``unit = "deg"`` (keys ending in ``_rad`` only) gives start, stop, step
and exclude in degrees.

Every cell is validated before anything runs; an error (a :class:`SweepSpecError`, a
ValueError) names the file, the key and the value. Each cell is keyed by a hash of its
resolved data, the kinds it computes, the package's version and the cell code's version
(:data:`scenarios.sweep.cells.CELL_CODE_VERSION`). The file is read and its numbers, keys and
names checked through :mod:`scenarios.specs`.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from importlib import metadata, resources
from pathlib import Path as FsPath
from types import MappingProxyType
from typing import Any

from models.params import SwimmerParams
from ocp.explicit import ExplicitOptions
from scenarios import registry
from scenarios.specs import (
    SpecError,
    builtin_names as builtin_toml_names,
    check_keys,
    errors_as,
    integer,
    number,
    read_builtin,
    read_toml,
    suggestion,
)
from scenarios.sweep.cells import CELL_CODE_VERSION, KINDS, CellContext, CellKind

PACKAGE: str = "microswimmer-ocp"
"""The distribution whose version enters every cell's key."""
KEY_HEX_DIGITS: int = 16
"""Length of a cell key (hex digits of SHA-256)."""
SPEC_KEYS: frozenset[str] = frozenset({"description", "base", "compute", "set", "axes", "figure"})
FIGURE_KEYS: frozenset[str] = frozenset({"x", "lines", "log_x"})
"""Keys of the optional [figure] table (see the module docstring)."""
RANGE_KEYS: frozenset[str] = frozenset({"start", "stop", "step", "num", "spacing", "unit", "exclude"})
SPACINGS: tuple[str, ...] = ("linear", "log")
RANGE_REL_TOL: float = 1e-9
"""Relative tolerance of "a whole number of steps" and of matching excluded values
(far above the rounding of start + k·step, far below any step a user means)."""
ALPHA0_KEY: str = "swimmer.alpha0_rad"
"""Alias of the last rest angle, swimmer.rest_angles_rad[-1] (rad)."""
SCENARIO_AXIS: str = "scenario"
"""Name of the axis (and column) of the base scenario."""
BUILTIN_SWEEPS: str = "data/sweeps"
"""Folder of the built-in sweep files inside the scenarios package."""
_SCALAR_TOP: frozenset[str] = frozenset({"T_s", "theta0_rad", "description"})
_TABLE_FIELDS: Mapping[str, frozenset[str]] = MappingProxyType(
    {
        "swimmer": frozenset(
            {"length_um", "eta_N_s_per_m2", "xi_N_s_per_m2", "magnetization_A_um2", "stiffness_N_um", "rest_angles_rad",
             "alpha0_rad"}
        ),
        "explicit": frozenset(f.name for f in fields(ExplicitOptions)),
        "ocp": registry.PROBLEM_KEYS | registry.GRID_KEYS | registry.RUN_KEYS,
    }
)


class SweepSpecError(SpecError):
    """A sweep file that cannot be run; the message names the file, key and value."""


def package_version() -> str:
    """The installed version of the package (part of every cell's key)."""
    try:
        return metadata.version(PACKAGE)
    except metadata.PackageNotFoundError:
        return "unknown"


@dataclass(frozen=True)
class Axis:
    """One axis: a dotted key and its values (in the units of the scenario files)."""

    key: str
    values: tuple[Any, ...]


@dataclass(frozen=True)
class Cell:
    """One cell: its key, base scenario, the axis values that define it and its data."""

    index: int
    key: str
    base: str
    assignments: tuple[tuple[str, Any], ...]
    data_json: str

    @property
    def data(self) -> dict[str, Any]:
        """The resolved scenario data (a fresh dict)."""
        return json.loads(self.data_json)

    def label(self) -> str:
        """``base key=value …`` (for progress lines and messages)."""
        parts = [self.base] + [f"{k}={_short(v)}" for k, v in self.assignments]
        return " ".join(parts)


@dataclass(frozen=True)
class FigureSpec:
    """How the figure draws two numeric axes: the metric against ``x``, one line per value of
    ``lines`` (both axis keys; empty: heatmaps), x on a log scale when ``log_x``."""

    x: str = ""
    lines: str = ""
    log_x: bool = False


@dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep file, its cells expanded (not yet validated: see :func:`validate`).

    ``bases`` are the base scenarios' names and ``base_data`` their files' data (canonical
    JSON), in the same order."""

    name: str
    description: str
    source: str
    text: str
    bases: tuple[str, ...]
    base_data: tuple[str, ...]
    kinds: tuple[CellKind, ...]
    fixed: tuple[tuple[str, Any], ...]
    axes: tuple[Axis, ...]
    cells: tuple[Cell, ...]
    figure: FigureSpec = FigureSpec()

    @property
    def axis_keys(self) -> tuple[str, ...]:
        """Column names of the axes: "scenario", then the [axes] keys."""
        return (SCENARIO_AXIS, *(a.key for a in self.axes))


def _short(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(_short(x) for x in v) + "]"
    return str(v)


def canonical_json(obj: Any) -> str:
    """Deterministic JSON (sorted keys, no spaces, floats as Python's shortest repr)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False, ensure_ascii=True)


def cell_key(base: str, data: dict[str, Any], kinds: tuple[str, ...], version: str, code_version: int = CELL_CODE_VERSION) -> str:
    """Hash of what defines a cell's row: base name, resolved data, kinds, package version and
    the cell code's version (left out when it is 1: see CELL_CODE_VERSION)."""
    what: dict[str, Any] = {"base": base, "data": data, "kinds": list(kinds), "version": version}
    if code_version != 1:
        what["cell_code"] = code_version
    blob = canonical_json(what)
    return hashlib.sha256(blob.encode("utf-8")).hexdigest()[:KEY_HEX_DIGITS]


# ---- parsing ------------------------------------------------------------------------------
def _flatten(src: str, table: dict[str, Any], where: str, prefix: str = "") -> list[tuple[str, Any]]:
    """Dotted keys of a table: nested tables are walked, except ranges (tables with "start")."""
    out: list[tuple[str, Any]] = []
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and "start" not in v:
            if not v:
                raise SweepSpecError(f"{src}: [{where}] {key!r} is an empty table")
            out += _flatten(src, v, where, key + ".")
        else:
            out.append((key, v))
    return out


def _check_key(src: str, where: str, key: str, kind_tables: frozenset[str]) -> None:
    parts = key.split(".")
    top = parts[0]
    if top == SCENARIO_AXIS and len(parts) == 1:
        raise SweepSpecError(f"{src}: [{where}] {key!r}: give the scenarios as base = [...]")
    if top in kind_tables:
        if len(parts) < 2:
            raise SweepSpecError(f"{src}: [{where}] {key!r} must name a field, e.g. {top}.FIELD")
        return
    if top in _SCALAR_TOP:
        if len(parts) != 1:
            raise SweepSpecError(f"{src}: [{where}] {key!r}: {top} is a number, not a table")
        return
    if top == "path":
        if len(parts) != 2:
            raise SweepSpecError(f"{src}: [{where}] {key!r} must be path.FIELD")
        return
    if top in _TABLE_FIELDS:
        if len(parts) != 2:
            raise SweepSpecError(f"{src}: [{where}] {key!r} must be {top}.FIELD")
        if parts[1] not in _TABLE_FIELDS[top]:
            hint = suggestion(key, (f"{top}.{f}" for f in _TABLE_FIELDS[top]))
            raise SweepSpecError(
                f"{src}: [{where}] unknown key {key!r}{hint} (fields of {top}: {', '.join(sorted(_TABLE_FIELDS[top]))})"
            )
        return
    known = sorted(_SCALAR_TOP | set(_TABLE_FIELDS) | {"path"} | set(kind_tables))
    raise SweepSpecError(f"{src}: [{where}] unknown key {key!r}{suggestion(top, known)} "
                         f"(its first part must be one of {', '.join(known)})")


def _range_by_step(src: str, key: str, start: float, stop: float, spec: dict[str, Any], spacing: str) -> tuple[list[float], float]:
    """start, start + step, …, stop (a whole number of steps); and the spacing of the points."""
    if spacing != "linear":
        raise SweepSpecError(f"{src}: axis {key!r}: 'step' goes with linear spacing, got spacing = {spacing!r}")
    step = number(src, f"axis {key!r}: step", spec["step"])
    if step == 0 or (stop - start) * step < 0:
        raise SweepSpecError(f"{src}: axis {key!r}: step = {step!r} does not lead from start = {start!r} to stop = {stop!r}")
    n_steps = (stop - start) / step
    k = round(n_steps)
    if abs(n_steps - k) > RANGE_REL_TOL * max(1.0, abs(n_steps)):
        raise SweepSpecError(f"{src}: axis {key!r}: stop - start = {stop - start!r} is not a whole number of steps of {step!r}")
    return [start + i * step for i in range(k + 1)], abs(step)


def _range_by_num(src: str, key: str, start: float, stop: float, spec: dict[str, Any], spacing: str) -> tuple[list[float], float]:
    """``num`` points from start to stop, linearly or logarithmically spaced; and their spacing."""
    num = integer(src, f"axis {key!r}: num", spec["num"], minimum=1)
    if num == 1 and start != stop:
        raise SweepSpecError(f"{src}: axis {key!r}: num = 1 needs start = stop, got {start!r} and {stop!r}")
    end = [stop] if num > 1 else []
    if spacing == "log":
        if start <= 0 or stop <= 0:
            raise SweepSpecError(f"{src}: axis {key!r}: log spacing needs positive start and stop, got {start!r}, {stop!r}")
        la, lb = math.log(start), math.log(stop)
        values = [start] + [math.exp(la + (lb - la) * i / (num - 1)) for i in range(1, num - 1)] + end
    else:
        values = [start] + [start + (stop - start) * i / (num - 1) for i in range(1, num - 1)] + end
    return values, abs(stop - start) / max(num - 1, 1)


def _excluded(src: str, key: str, values: list[float], scale: float, exclude: Any) -> list[float]:
    """``values`` without the points of ``exclude`` (each must be one, to RANGE_REL_TOL)."""
    if not isinstance(exclude, list):
        raise SweepSpecError(f"{src}: axis {key!r}: exclude must be a list, got {exclude!r}")
    tol = RANGE_REL_TOL * max(scale, max((abs(v) for v in values), default=1.0))
    for e in exclude:
        ev = number(src, f"axis {key!r}: exclude", e)
        if not any(abs(v - ev) <= tol for v in values):
            raise SweepSpecError(f"{src}: axis {key!r}: excluded value {e!r} is not a point of the range")
        values = [v for v in values if abs(v - ev) > tol]
    return values


def _expand_range(src: str, key: str, spec: dict[str, Any]) -> tuple[float, ...]:
    """The values of a range table (see the module docstring), in radians for unit = "deg"."""
    check_keys(src, f'axes."{key}"', spec, RANGE_KEYS)
    for req in ("start", "stop"):
        if req not in spec:
            raise SweepSpecError(f"{src}: axis {key!r}: a range needs {req!r}")
    start = number(src, f"axis {key!r}: start", spec["start"])
    stop = number(src, f"axis {key!r}: stop", spec["stop"])
    if ("step" in spec) == ("num" in spec):
        raise SweepSpecError(f"{src}: axis {key!r}: give exactly one of 'step' and 'num', got {sorted(set(spec) & {'step', 'num'})}")
    spacing = spec.get("spacing", "linear")
    if spacing not in SPACINGS:
        raise SweepSpecError(f"{src}: axis {key!r}: spacing must be one of {SPACINGS}, got {spacing!r}")
    unit = spec.get("unit", "")
    if unit not in ("", "rad", "deg"):
        raise SweepSpecError(f"{src}: axis {key!r}: unit must be 'deg' or 'rad', got {unit!r}")
    if unit and not key.endswith("_rad"):
        raise SweepSpecError(f"{src}: axis {key!r}: 'unit' is only for keys ending in _rad, got unit = {unit!r}")
    points = _range_by_step if "step" in spec else _range_by_num
    values, scale = points(src, key, start, stop, spec, spacing)
    values = _excluded(src, key, values, scale, spec.get("exclude", []))
    if unit == "deg":
        values = [math.radians(v) for v in values]
    if not values:
        raise SweepSpecError(f"{src}: axis {key!r} is empty (every point excluded)")
    return tuple(values)


def _axis_values(src: str, key: str, value: Any) -> tuple[Any, ...]:
    if isinstance(value, dict):
        return _expand_range(src, key, value)
    if not isinstance(value, list):
        raise SweepSpecError(f"{src}: axis {key!r} must be a list of values or a range table, got {value!r}")
    if not value:
        raise SweepSpecError(f"{src}: axis {key!r} is empty")
    seen: list[Any] = []
    for v in value:
        if isinstance(v, float) and not math.isfinite(v):
            raise SweepSpecError(f"{src}: axis {key!r}: value {v!r} is not finite")
        if v in seen:
            raise SweepSpecError(f"{src}: axis {key!r}: value {v!r} appears twice")
        seen.append(v)
    return tuple(tuple(v) if isinstance(v, list) else v for v in value)


def plain_value(v: Any) -> Any:
    """An axis value as the scenario data holds it (tuples, from list-valued axes, as lists)."""
    return list(v) if isinstance(v, tuple) else v


def apply_override(data: dict[str, Any], key: str, value: Any) -> None:
    """Set the dotted ``key`` of a scenario's data to ``value`` (in place)."""
    value = plain_value(value)
    if key == ALPHA0_KEY:
        swimmer = data.setdefault("swimmer", {})
        if not isinstance(swimmer, dict):
            raise SweepSpecError(f"[swimmer] must be a table, got {swimmer!r}")
        rests = list(swimmer.get("rest_angles_rad", SwimmerParams().rest_angles_rad))
        if not rests:
            raise SweepSpecError(f"{ALPHA0_KEY}: the swimmer has no joint (rest_angles_rad = {rests!r})")
        rests[-1] = value
        swimmer["rest_angles_rad"] = rests
        return
    parts = key.split(".")
    node = data
    for p in parts[:-1]:
        nxt = node.setdefault(p, {})
        if not isinstance(nxt, dict):
            raise SweepSpecError(f"{key!r}: {p} is not a table in the base scenario (it is {nxt!r})")
        node = nxt
    node[parts[-1]] = value


def _kind_list(src: str, value: Any) -> tuple[CellKind, ...]:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not value:
        raise SweepSpecError(f"{src}: compute must be a non-empty list of kinds ({', '.join(KINDS)}), got {value!r}")
    out: list[CellKind] = []
    for k in value:
        if not isinstance(k, str) or k not in KINDS:
            raise SweepSpecError(f"{src}: compute: unknown kind {k!r}{suggestion(str(k), KINDS)} (known: {', '.join(KINDS)})")
        if KINDS[k] in out:
            raise SweepSpecError(f"{src}: compute: kind {k!r} appears twice")
        out.append(KINDS[k])
    return tuple(out)


def _load_base(src: str, folder: FsPath, name: Any) -> tuple[str, dict[str, Any], str]:
    """(scenario name, its file's data, where it came from) of a base entry."""
    if not isinstance(name, str) or not name:
        raise SweepSpecError(f"{src}: base entries must be scenario names or .toml paths, got {name!r}")
    try:
        if name.endswith(".toml"):
            p = FsPath(name) if FsPath(name).is_absolute() else folder / name
            return p.stem, read_toml(p, "base scenario file"), str(p)
        data, where = read_builtin(registry.BUILTIN_FOLDER, name, "scenario")
    except SpecError as err:
        raise SweepSpecError(f"{src}: base: {err}") from None
    return name, data, where


def builtin_names() -> list[str]:
    """Names of the built-in sweep files."""
    return builtin_toml_names(BUILTIN_SWEEPS)


def resolve_spec_path(name_or_path: str) -> FsPath:
    """The sweep file of a built-in name or a path (SweepSpecError when neither)."""
    p = FsPath(name_or_path)
    if name_or_path.endswith(".toml") or p.exists():
        if not p.is_file():
            raise SweepSpecError(f"sweep file {name_or_path!r} does not exist")
        return p
    known = builtin_names()
    if name_or_path not in known:
        raise SweepSpecError(f"unknown sweep {name_or_path!r}{suggestion(name_or_path, known)} "
                             f"(built in: {', '.join(known)}; or give a .toml path)")
    return FsPath(str(resources.files("scenarios").joinpath(*BUILTIN_SWEEPS.split("/"), f"{name_or_path}.toml")))


@errors_as(SweepSpecError)
def load_spec(name_or_path: str) -> SweepSpec:
    """Parse a sweep file and expand its cells (SweepSpecError on any bad entry)."""
    path = resolve_spec_path(name_or_path)
    raw = read_toml(path, "sweep file")
    return spec_from_dict(path.stem, raw, str(path), path.read_text(encoding="utf-8"), path.parent)


def _bases(src: str, raw: dict[str, Any], folder: FsPath) -> list[tuple[str, dict[str, Any], str]]:
    """The base entries: (scenario name, its file's data, where it came from), each once."""
    if "base" not in raw:
        raise SweepSpecError(f"{src}: missing required key 'base' (a scenario name, a .toml path, or a list of them)")
    bases_raw = raw["base"] if isinstance(raw["base"], list) else [raw["base"]]
    if not bases_raw:
        raise SweepSpecError(f"{src}: base is an empty list")
    bases = [_load_base(src, folder, b) for b in bases_raw]
    names = [b[0] for b in bases]
    dup = [n for n in names if names.count(n) > 1]
    if dup:
        raise SweepSpecError(f"{src}: base: scenario {dup[0]!r} appears twice")
    return bases


def _overrides(src: str, raw: dict[str, Any], kinds: tuple[CellKind, ...]) -> tuple[list[tuple[str, Any]], list[Axis]]:
    """The [set] overrides and the [axes], their keys checked (none both, none a column)."""
    kind_tables = frozenset(k.table for k in kinds if k.table)
    for name in ("set", "axes"):
        if name in raw and not isinstance(raw[name], dict):
            raise SweepSpecError(f"{src}: [{name}] must be a table, got {raw[name]!r}")
    fixed = _flatten(src, raw.get("set", {}), "set")
    for key, _ in fixed:
        _check_key(src, "set", key, kind_tables)
    axes: list[Axis] = []
    for key, value in _flatten(src, raw.get("axes", {}), "axes"):
        _check_key(src, "axes", key, kind_tables)
        if key in dict(fixed):
            raise SweepSpecError(f"{src}: {key!r} is both in [set] and in [axes]")
        axes.append(Axis(key, _axis_values(src, key, value)))
    columns = {f"{k.name}.{c}" for k in kinds for c in k.columns}
    clash = [key for key, _ in (*fixed, *((a.key, None) for a in axes)) if key in columns]
    if clash:  # a kind's settings table shares its name with the kind's column prefix
        raise SweepSpecError(f"{src}: {clash[0]!r} is also a column of the table; it cannot be a setting")
    return fixed, axes


def _expand_cells(src: str, bases: list[tuple[str, dict[str, Any], str]], kinds: tuple[CellKind, ...],
                  fixed: list[tuple[str, Any]], axes: list[Axis]) -> list[Cell]:
    """The outer product of the bases and the axes, the overrides applied, each cell keyed."""
    version = package_version()
    kind_names = tuple(k.name for k in kinds)
    cells: list[Cell] = []
    for base_name, base_data, base_src in bases:
        for combo in itertools.product(*(a.values for a in axes)):
            data = copy.deepcopy(base_data)
            assignments = tuple(zip((a.key for a in axes), combo))
            for key, value in (*fixed, *assignments):
                try:
                    apply_override(data, key, value)
                except SweepSpecError as err:
                    raise SweepSpecError(f"{src}: {key!r} = {plain_value(value)!r} on {base_src}: {err}") from None
            cells.append(
                Cell(len(cells), cell_key(base_name, data, kind_names, version), base_name, assignments, canonical_json(data))
            )
    return cells


@errors_as(SweepSpecError)
def spec_from_dict(name: str, raw: dict[str, Any], src: str, text: str = "", folder: FsPath = FsPath(".")) -> SweepSpec:
    """A :class:`SweepSpec` from the content of a sweep file."""
    check_keys(src, "", raw, SPEC_KEYS)
    kinds = _kind_list(src, raw.get("compute", ["ocp"]))
    bases = _bases(src, raw, folder)
    fixed, axes = _overrides(src, raw, kinds)
    figure = _figure_spec(src, raw.get("figure", {}), axes)
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise SweepSpecError(f"{src}: description must be a string, got {description!r}")
    return SweepSpec(
        name=name,
        description=description,
        source=src,
        text=text,
        bases=tuple(b[0] for b in bases),
        base_data=tuple(canonical_json(b[1]) for b in bases),
        kinds=kinds,
        fixed=tuple(fixed),
        axes=tuple(axes),
        cells=tuple(_expand_cells(src, bases, kinds, fixed, axes)),
        figure=figure,
    )


def _figure_spec(src: str, table: Any, axes: list[Axis]) -> FigureSpec:
    """The [figure] table, checked against the axes (SweepSpecError naming the key)."""
    if not isinstance(table, dict):
        raise SweepSpecError(f"{src}: [figure] must be a table, got {table!r}")
    check_keys(src, "figure", table, FIGURE_KEYS)
    if not table:
        return FigureSpec()
    keys = [a.key for a in axes]
    for k in ("x", "lines"):
        if k not in table:
            raise SweepSpecError(f"{src}: [figure] needs both 'x' and 'lines' (axis keys), {k!r} is missing")
        if table[k] not in keys:
            raise SweepSpecError(f"{src}: [figure] {k} = {table[k]!r} is not an axis (axes: {', '.join(keys)})")
    if table["x"] == table["lines"]:
        raise SweepSpecError(f"{src}: [figure] x and lines must be different axes, both are {table['x']!r}")
    log_x = table.get("log_x", False)
    if not isinstance(log_x, bool):
        raise SweepSpecError(f"{src}: [figure] log_x must be true or false, got {log_x!r}")
    if log_x and any(not isinstance(v, (int, float)) or v <= 0 for a in axes if a.key == table["x"] for v in a.values):
        raise SweepSpecError(f"{src}: [figure] log_x needs positive values of axis {table['x']!r}")
    return FigureSpec(table["x"], table["lines"], log_x)


# ---- validation -----------------------------------------------------------------------------
def context_of(spec: SweepSpec, cell: Cell) -> CellContext:
    """The (not yet validated) context of a cell."""
    kind_tables = frozenset(k.table for k in spec.kinds if k.table)
    return CellContext(cell.base, cell.data, f"{cell.base} [{cell.label()}]", kind_tables)


def _check(spec: SweepSpec, ctx: CellContext) -> None:
    for kind in spec.kinds:
        kind.check(ctx)


def _culprit(spec: SweepSpec, cell: Cell) -> str:
    """Which single override (if any) makes ``cell`` invalid on its own, as ``key = value``."""
    base_data = json.loads(spec.base_data[spec.bases.index(cell.base)])
    kind_tables = frozenset(k.table for k in spec.kinds if k.table)
    try:
        _check(spec, CellContext(cell.base, copy.deepcopy(base_data), cell.base, kind_tables))
    except ValueError:
        return ""  # bad without any override (e.g. a kind's required setting is missing)
    for key, value in (*spec.fixed, *cell.assignments):
        data = copy.deepcopy(base_data)
        apply_override(data, key, value)
        try:
            _check(spec, CellContext(cell.base, data, cell.base, kind_tables))
        except ValueError:
            return f"{key!r} = {plain_value(value)!r}"
    return ""


def validate(spec: SweepSpec, progress: Any = None) -> list[CellContext]:
    """Validate every cell (the kinds' checks); their contexts, in cell order.

    A bad cell is a SweepSpecError naming the file, the axis key and value that make it
    bad (or the cell's full assignment, when no single override does), and the reason.
    """
    out: list[CellContext] = []
    for cell in spec.cells:
        ctx = context_of(spec, cell)
        try:
            _check(spec, ctx)
        except ValueError as err:
            culprit = _culprit(spec, cell)
            what = culprit or (f"cell [{cell.label()}]" if cell.assignments or spec.fixed else f"base scenario {cell.base!r}")
            reason = str(err).removeprefix(f"{ctx.source}: ")
            raise SweepSpecError(f"{spec.source}: {what} (scenario {cell.base}): {reason}") from None
        out.append(ctx)
        if progress is not None:
            progress(cell.index + 1, len(spec.cells))
    return out
