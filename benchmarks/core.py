"""What every benchmark section shares: the log, timing, the run's record of the machine and the
code measured, and the JSON files the sections write.

A section is a module with ``run(quick: bool = False, ...) -> dict`` (JSON-ready figures) and,
optionally, ``format_report(data) -> str`` and ``add_options(parser)`` (options of its own);
:mod:`benchmarks.registry` lists them and ``python -m benchmarks`` runs them.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import platform
import subprocess
import time
from collections.abc import Callable, Iterable
from pathlib import Path as FsPath
from typing import Any, TypeVar

import casadi as ca

from ocp.files import atomic_write_text, to_json

Log = Callable[[str], Any]
"""Where a section's progress lines go."""
T = TypeVar("T")

MS_PER_S: float = 1e3
"""Milliseconds per second."""
LOADAVG_DIGITS: int = 2
"""Decimals of the load averages recorded (they are a note on the machine, not a figure)."""
DIGEST_HEX: int = 12
"""Hex digits kept of a source file's SHA-256 (enough to tell two versions apart)."""
GIT_TIMEOUT_S: float = 10.0
"""Longest wait for ``git rev-parse`` (s)."""
MEASURED_PACKAGES: tuple[str, ...] = ("models", "ocp", "benchmarks")
"""The packages whose sources a run's digests cover."""
ROOT: FsPath = FsPath(__file__).resolve().parent.parent
"""The checkout the measured code comes from."""


def log(line: str) -> None:
    """Print one progress line at once (a benchmark's output is often piped to a file)."""
    print(line, flush=True)


def timed(fn: Callable[[], T]) -> tuple[T, float, float]:
    """``fn()`` once: (its result, wall s, CPU s of this process)."""
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def best_of(fn: Callable[[], T], repeats: int) -> tuple[T, float, float]:
    """``fn()`` ``repeats`` times: (the last result, the least wall s, the least CPU s)."""
    if repeats < 1:
        raise ValueError(f"repeats must be positive, got {repeats!r}")
    wall = cpu = float("inf")
    out: Any = None
    for _ in range(repeats):
        out, w, c = timed(fn)
        wall, cpu = min(wall, w), min(cpu, c)
    return out, wall, cpu


def per_iter(t: float, it: int) -> float:
    """A time per iteration (NaN without iterations)."""
    return t / it if it > 0 else math.nan


def ratio(a: float, b: float) -> float:
    """a / b, NaN when either is not finite or b is zero."""
    return a / b if b and math.isfinite(a) and math.isfinite(b) else math.nan


def fmt(v: Any, spec: str) -> str:
    """``v`` formatted by ``spec`` for a table; "-" for None and non-finite numbers."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return format(v, spec)


def loadavg() -> list[float]:
    """The 1, 5 and 15 min load averages now (the machine may be shared)."""
    return [round(v, LOADAVG_DIGITS) for v in os.getloadavg()]


def now() -> str:
    """The local date and time, as the result files record it."""
    return time.strftime("%Y-%m-%d %H:%M:%S %Z")


def machine_meta(quick: bool) -> dict[str, Any]:
    """The start of a run's "meta" record: when, quick or full, the software and the machine."""
    return {
        "date": now(),
        "quick": quick,
        "casadi": ca.__version__,
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
        "loadavg_start": loadavg(),
    }


def source_digests(packages: Iterable[str] = MEASURED_PACKAGES) -> dict[str, str]:
    """SHA-256 (first DIGEST_HEX hex digits) of each source file of ``packages``, sub-packages
    included (the product changes between commits; this says which version was measured)."""
    out = {}
    for pkg in packages:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            out[f.relative_to(ROOT).as_posix()] = hashlib.sha256(f.read_bytes()).hexdigest()[:DIGEST_HEX]
    return out


def git_head() -> str:
    """The commit checked out ("" when git cannot tell)."""
    try:
        run = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=GIT_TIMEOUT_S, check=False, cwd=ROOT)
    except (OSError, subprocess.SubprocessError):
        return ""
    return run.stdout.strip()


def write_result(path: str | os.PathLike, data: dict[str, Any], key: str | None = None, keep: Iterable[str] = ()) -> None:
    """Write a section's figures to a JSON file atomically.

    ``key`` None: ``data`` is the file, except for the entries named in ``keep`` (the parts of
    other sections sharing the file), which an existing file's copy keeps. ``key`` given:
    ``data`` replaces that entry of the file and everything else stays."""
    p = FsPath(path)
    old: dict[str, Any] = {}
    if p.exists():
        try:
            old = json.loads(p.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise ValueError(f"{p} is not a JSON file; not overwriting it ({exc})") from exc
    if key is None:
        merged = {**data, **{k: old[k] for k in keep if k in old and k not in data}}
    else:
        merged = {**old, key: data}
    atomic_write_text(p, to_json(merged))


__all__ = ["Log", "MS_PER_S", "best_of", "fmt", "git_head", "loadavg", "log", "machine_meta", "now", "per_iter", "ratio", "source_digests", "timed", "write_result"]
