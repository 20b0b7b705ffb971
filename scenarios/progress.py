"""Progress on standard error for the command line: a bar over a batch of items (a
comparison's solves, the controllability study's steps) and a counts line for the cells of a
sweep (done / failed / running). Both estimate the time left as the mean time per finished
item so far times the items left, written with :func:`ocp.progress.duration`.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import TypeVar

from ocp.progress import duration

T = TypeVar("T")

BAR_WIDTH: int = 30
"""Characters of the bar."""
TTY_REDRAW_S: float = 0.5
"""Least time between two redraws of the counts line on a terminal (s)."""
LOG_EVERY_S: float = 10.0
"""Seconds between two counts lines when nothing finishes and standard error is not a
terminal (a log file gets a line per finished cell, and one this often otherwise)."""


def time_left_s(elapsed_s: float, done: float, total: float) -> float:
    """The time left (s) at the mean rate so far: elapsed/done per item times the items
    left; NaN before the first item is done."""
    if done <= 0:
        return math.nan
    return elapsed_s / done * max(total - done, 0.0)


def bar_line(label: str, done: int, total: int, elapsed_s: float) -> str:
    """``label [####      ] done/total  elapsed s, about X left`` (no estimate at the end)."""
    filled = int(BAR_WIDTH * done / max(total, 1))
    bar = "#" * filled + " " * (BAR_WIDTH - filled)
    tail = "" if done >= total else f", about {duration(time_left_s(elapsed_s, done, total))} left"
    return f"{label} [{bar}] {done}/{total}  {elapsed_s:6.1f} s{tail}"


def progress(items: Iterable[T], total: int, label: str, enabled: bool = True) -> Iterator[T]:
    """Yield ``items``, drawing :func:`bar_line` on standard error after each."""
    start = time.perf_counter()
    clear = "\r\033[K" if sys.stderr.isatty() else "\r"  # the line's length changes with the estimate

    def draw(k: int) -> None:
        if not enabled:
            return
        sys.stderr.write(clear + bar_line(label, k, total, time.perf_counter() - start))
        if k == total:
            sys.stderr.write("\n")
        sys.stderr.flush()

    draw(0)
    for k, item in enumerate(items, start=1):
        yield item
        draw(k)


@dataclass
class CellCounts:
    """Counts of one run over ``total`` cells (``done_before`` of them finished by earlier
    runs) and a line on standard error: done / failed / running, about X left.

    On a terminal the line is redrawn in place (at most every TTY_REDRAW_S); otherwise a
    line is written per note (a finished cell) and every LOG_EVERY_S in between.
    """

    name: str
    total: int
    done_before: int
    enabled: bool = True
    done: int = 0
    failed: int = 0
    running: int = 0
    started: float = field(default_factory=time.perf_counter)
    last_draw: float = 0.0
    tty: bool = field(default_factory=lambda: sys.stderr.isatty())

    @property
    def finished(self) -> int:
        """Cells finished in this run (done or failed)."""
        return self.done + self.failed

    def time_left_s(self) -> float:
        """Remaining cells at the rate of this run so far (NaN before the first)."""
        return time_left_s(time.perf_counter() - self.started, self.finished, self.total - self.done_before)

    def line(self) -> str:
        """``[NAME] k/total done, f failed, r running, about X left``."""
        left = self.time_left_s()
        eta = "?" if not math.isfinite(left) else duration(left)
        return (
            f"[{self.name}] {self.done_before + self.done}/{self.total} done, {self.failed} failed, "
            f"{self.running} running, about {eta} left"
        )

    def draw(self, note: str = "", force: bool = False) -> None:
        """Write the line (with ``note``, e.g. the cell that finished), rate-limited unless
        there is a note or ``force``."""
        if not self.enabled:
            return
        now = time.perf_counter()
        if not force and not note and now - self.last_draw < (TTY_REDRAW_S if self.tty else LOG_EVERY_S):
            return
        self.last_draw = now
        text = self.line() + (f"  {note}" if note else "")
        sys.stderr.write("\r\033[K" + text if self.tty else text + "\n")
        sys.stderr.flush()

    def close(self) -> None:
        """End the redrawn line (terminal only)."""
        if self.enabled and self.tty:
            sys.stderr.write("\n")
            sys.stderr.flush()


__all__ = ["BAR_WIDTH", "CellCounts", "bar_line", "progress", "time_left_s"]
