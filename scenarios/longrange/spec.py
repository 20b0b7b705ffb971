"""Long-range scenario files: an ordinary scenario with a ``[longrange]`` table.

A long-range scenario is a scenario file (``scenarios/data/longrange/NAME.toml``, or any
.toml path) with a ``[longrange]`` table; the rest of the file is an ordinary scenario (the
swimmer, the path, the horizon, the explicit method's rules and an ``[ocp]`` table, used by
the full-horizon collocation of ``compare``)::

    [longrange]
    library = "table"          # gait library: OUT/gaits/<library>_<Hmax>mT (or a folder path)
    hmax_mT = 50.0             # bound on |H| (mT): the library's
    eps_um = 2.0               # the tube (um)
    mode = "fixed_T"           # or "min_time"
    theta0 = "free"            # or a heading (rad)
    eps_study_um = [3.0, 2.0, 1.5, 1.0]   # --eps-study: the smallest eps the planner holds
    # and any LongRangeSettings field: margin, smoothness, max_growth, window, horizon, ...

Every value is checked by the one TOML helper (:mod:`scenarios.specs`): an unknown key gets
the closest allowed ones, a bad value is named with the file (a :class:`LongRangeSpecError`,
which is both a ScenarioError and a SpecError).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Any

from ocp.longrange import LongRangeSettings
from ocp.longrange.correction import WindowSettings
from scenarios.registry import Scenario, ScenarioError, scenario_from_dict
from scenarios.specs import (
    SpecError, boolean, builtin_names, check_keys, integer, number, read_builtin, read_toml, unknown_name,
)

DATA_DIR: str = "data/longrange"
"""Folder of the built-in long-range scenarios under the ``scenarios`` package."""
COLLOCATION_CAP_S: float = 600.0
"""Wall-time cap of the full-horizon collocation of ``compare`` (Ipopt's max_wall_time)."""
SETTING_KEYS: tuple[str, ...] = ("hmax_mT", "eps_um", "mode", "margin", "smoothness", "max_growth", "delta", "open_loop_check",
                                 "growth_check")
"""The [longrange] keys that are LongRangeSettings fields of the same name."""
WINDOW_KEYS: tuple[str, ...] = ("window", "horizon", "terminal_weight", "track_weight", "anchor", "replan_threshold")
"""The [longrange] keys that are WindowSettings fields of the same name."""
LONGRANGE_KEYS: frozenset[str] = frozenset(
    {"library", "theta0", "eps_study_um", "collocation_cap_s", *SETTING_KEYS, *WINDOW_KEYS}
)
"""Every key a [longrange] table may have."""


class LongRangeSpecError(ScenarioError, SpecError):
    """A long-range scenario file, key or value that cannot be used (the message says which and why)."""


@dataclass(frozen=True)
class LongRangeScenario:
    """A scenario with the planner's settings."""

    name: str
    base: Scenario
    settings: LongRangeSettings
    library: str
    eps_study_um: tuple[float, ...] = ()
    source: str = ""
    collocation_cap_s: float = COLLOCATION_CAP_S

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (summary.json's "scenario")."""
        return {**self.base.to_dict(), "longrange": {"library": self.library, **self.settings.to_dict(),
                                                     "eps_study_um": list(self.eps_study_um)}}


def names() -> list[str]:
    """The built-in long-range scenarios."""
    return builtin_names(DATA_DIR)


def is_longrange(name: str) -> bool:
    """A built-in long-range scenario's name, or a .toml file with a [longrange] table."""
    if name in names():
        return True
    if name.endswith(".toml") and os.path.isfile(name):
        try:
            return "longrange" in read_toml(name)
        except SpecError:
            return False
    return False


def _settings(src: str, lr: dict[str, Any]) -> LongRangeSettings:
    """The LongRangeSettings of a [longrange] table (values checked by scenarios.specs)."""
    where = "[longrange]"
    win = WindowSettings()
    wkw: dict[str, Any] = {}
    for key in ("window", "horizon"):
        if key in lr:
            wkw[key] = integer(src, f"{where} {key}", lr[key], minimum=1)
    for key in ("terminal_weight", "track_weight", "replan_threshold"):
        if key in lr:
            wkw[key] = number(src, f"{where} {key}", lr[key], nonnegative=True)
    if "anchor" in lr:
        wkw["anchor"] = lr["anchor"]
    kw: dict[str, Any] = {}
    for key in ("hmax_mT", "eps_um"):
        if key in lr:
            kw[key] = number(src, f"{where} {key}", lr[key], positive=True)
    for key in ("margin", "smoothness", "delta"):
        if key in lr:
            kw[key] = number(src, f"{where} {key}", lr[key])
    if "max_growth" in lr:  # inf: no bound on the growth
        v = lr["max_growth"]
        kw["max_growth"] = v if isinstance(v, float) and math.isinf(v) else number(src, f"{where} max_growth", v)
    for key in ("open_loop_check", "growth_check"):
        if key in lr:
            kw[key] = boolean(src, f"{where} {key}", lr[key])
    if "mode" in lr:
        kw["mode"] = lr["mode"]
    theta0 = lr.get("theta0", "free")
    if theta0 != "free" and (isinstance(theta0, bool) or not isinstance(theta0, (int, float))):
        raise LongRangeSpecError(f"{src}: {where} theta0 must be \"free\" or a heading in rad, got {theta0!r}")
    try:
        window = WindowSettings(**{**{k: getattr(win, k) for k in WINDOW_KEYS}, **wkw})
        return LongRangeSettings(theta0_rad=None if theta0 == "free" else float(theta0), window=window, **kw)
    except (TypeError, ValueError) as err:
        raise LongRangeSpecError(f"{src}: {where} {err}") from None


def scenario_from_toml(name: str, data: dict[str, Any], src: str) -> LongRangeScenario:
    """Validate a long-range scenario file's content (LongRangeSpecError names the bad key)."""
    data = dict(data)
    lr = data.pop("longrange", None)
    if not isinstance(lr, dict):
        raise LongRangeSpecError(f"{src}: a long-range scenario needs a [longrange] table")
    try:
        check_keys(src, "longrange", lr, LONGRANGE_KEYS)
        settings = _settings(src, lr)
        lib = lr.get("library", "table")
        if not isinstance(lib, str) or not lib:
            raise LongRangeSpecError(f"{src}: [longrange] library must be a library name or folder, got {lib!r}")
        study = lr.get("eps_study_um", [])
        if not isinstance(study, list):
            raise LongRangeSpecError(f"{src}: [longrange] eps_study_um must be a list of positive numbers (um), got {study!r}")
        eps = [number(src, f"[longrange] eps_study_um[{i}]", e, positive=True) for i, e in enumerate(study)]
        cap = number(src, "[longrange] collocation_cap_s", lr.get("collocation_cap_s", COLLOCATION_CAP_S), positive=True)
    except LongRangeSpecError:
        raise
    except SpecError as err:
        raise LongRangeSpecError(str(err)) from None
    base = scenario_from_dict(name, data, src)
    return LongRangeScenario(name, base, settings, lib, tuple(sorted(eps, reverse=True)), src, float(cap))


def get(name: str) -> LongRangeScenario:
    """A built-in long-range scenario, or one from a .toml path."""
    try:
        if name in names():
            data, src = read_builtin(DATA_DIR, name, "long-range scenario")
            return scenario_from_toml(name, data, src)
        if not (name.endswith(".toml") or os.sep in name or "/" in name):
            raise LongRangeSpecError(str(unknown_name("long-range scenario", name, names())))
        p = FsPath(name)
        return scenario_from_toml(p.stem, read_toml(p, "long-range scenario file"), str(p))
    except LongRangeSpecError:
        raise
    except SpecError as err:
        raise LongRangeSpecError(str(err)) from None


__all__ = ["COLLOCATION_CAP_S", "DATA_DIR", "LONGRANGE_KEYS", "LongRangeScenario", "LongRangeSpecError", "get", "is_longrange",
           "names", "scenario_from_toml"]
