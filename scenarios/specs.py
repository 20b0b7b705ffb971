"""Reading the product's TOML files: one helper for every kind (scenarios, sweeps, gait
specifications, long moves, the execution study).

Every error is a :class:`SpecError` (a ValueError: the command line reports it on one line,
exit 2) that names the file and the bad key or value; an unknown key or name comes with the
closest allowed ones.
"""

from __future__ import annotations

import contextlib
import difflib
import math
import tomllib
from collections.abc import Iterable, Iterator
from importlib import resources
from pathlib import Path as FsPath
from typing import Any

CLOSE_NAMES: int = 3
"""How many close names an unknown key or name is offered."""
CLOSE_CUTOFF: float = 0.5
"""difflib's similarity cutoff for a close name (0 … 1)."""


class SpecError(ValueError):
    """A file, key or value that cannot be used; the message says which and why."""


@contextlib.contextmanager
def errors_as(error: type[SpecError]) -> Iterator[None]:
    """Within the block (or the decorated function), a SpecError of these helpers is raised
    again as ``error`` (a loader's own subclass of SpecError), with the same message."""
    try:
        yield
    except error:
        raise
    except SpecError as err:
        raise error(str(err)) from None


def suggestion(name: str, known: Iterable[str]) -> str:
    """"; did you mean a, b?" for the known names closest to ``name`` ("" when none is close)."""
    close = difflib.get_close_matches(str(name), sorted(known), n=CLOSE_NAMES, cutoff=CLOSE_CUTOFF)
    return f"; did you mean {', '.join(close)}?" if close else ""


def check_keys(src: str, where: str, keys: Iterable[str], allowed: Iterable[str]) -> None:
    """SpecError naming the first unknown key of ``keys`` in table ``where`` of ``src``, with
    the closest allowed keys, and the allowed ones."""
    allowed = sorted(allowed)
    for key in keys:
        if key not in allowed:
            place = f" in [{where}]" if where else ""
            raise SpecError(f"{src}: unknown key {key!r}{place}{suggestion(key, allowed)} (allowed: {', '.join(allowed)})")


def unknown_name(kind: str, name: str, known: Iterable[str]) -> SpecError:
    """The error for an unknown built-in name, with the closest known ones."""
    known = sorted(known)
    return SpecError(f"unknown {kind} {name!r}{suggestion(name, known)} (known: {', '.join(known)})")


def table(src: str, data: dict[str, Any], key: str) -> dict[str, Any]:
    """``data[key]`` as a table (empty when absent); SpecError when it is not a table."""
    value = data.get(key, {})
    if not isinstance(value, dict):
        raise SpecError(f"{src}: [{key}] must be a table, got {value!r}")
    return value


def number(src: str, key: str, value: Any, *, positive: bool = False, nonnegative: bool = False) -> float:
    """``value`` as a finite float (booleans are not numbers); optionally > 0 or ≥ 0."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SpecError(f"{src}: {key} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise SpecError(f"{src}: {key} must be finite, got {value!r}")
    if positive and value <= 0:
        raise SpecError(f"{src}: {key} must be positive, got {value!r}")
    if nonnegative and value < 0:
        raise SpecError(f"{src}: {key} must be non-negative, got {value!r}")
    return float(value)


def integer(src: str, key: str, value: Any, *, minimum: int | None = None) -> int:
    """``value`` as an int (booleans and floats are not), optionally ≥ ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise SpecError(f"{src}: {key} must be an integer, got {value!r}")
    if minimum is not None and value < minimum:
        raise SpecError(f"{src}: {key} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def boolean(src: str, key: str, value: Any) -> bool:
    """``value`` as a bool (TOML true/false only)."""
    if not isinstance(value, bool):
        raise SpecError(f"{src}: {key} must be true or false, got {value!r}")
    return value


def parse_toml(text: str, src: str) -> dict[str, Any]:
    """TOML text to a dict; SpecError naming ``src`` when it is not valid TOML."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SpecError(f"{src}: not valid TOML: {err}") from None


def read_toml(path: str | FsPath, what: str = "file") -> dict[str, Any]:
    """The TOML file at ``path``; SpecError saying what is wrong with it (missing, unreadable,
    not UTF-8, not TOML). ``what`` names the kind of file in the message."""
    p = FsPath(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SpecError(f"{what} {str(p)!r} does not exist") from None
    except UnicodeDecodeError as err:
        raise SpecError(f"{p}: not a UTF-8 text file: {err}") from None
    except OSError as err:
        raise SpecError(f"{what} {str(p)!r} cannot be read: {err.strerror or err}") from None
    return parse_toml(text, str(p))


def builtin_names(folder: str) -> list[str]:
    """Stems of the TOML files in the package folder ``scenarios/<folder>`` (sorted)."""
    base = resources.files("scenarios").joinpath(*folder.split("/"))
    return sorted(e.name[: -len(".toml")] for e in base.iterdir() if e.name.endswith(".toml"))


def read_builtin(folder: str, name: str, kind: str) -> tuple[dict[str, Any], str]:
    """The built-in TOML file ``scenarios/<folder>/<name>.toml`` and its display path;
    SpecError with close names when there is none."""
    known = builtin_names(folder)
    if name not in known:
        raise unknown_name(kind, name, known)
    src = f"scenarios/{folder}/{name}.toml"
    entry = resources.files("scenarios").joinpath(*folder.split("/"), f"{name}.toml")
    return parse_toml(entry.read_text(encoding="utf-8"), src), src


__all__ = [
    "SpecError",
    "boolean",
    "builtin_names",
    "check_keys",
    "errors_as",
    "integer",
    "number",
    "parse_toml",
    "read_builtin",
    "read_toml",
    "suggestion",
    "table",
    "unknown_name",
]
