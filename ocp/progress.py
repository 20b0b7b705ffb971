"""Progress and time left of a long phase, as one line of text.

Long computations (a gait library, a long move's correction and verification, an execution
study's draws, re-simulations of thousands of cycles) report ``done/total``, the time elapsed
and an estimate of the time left, through a ``log`` callable the caller gives (the library
never prints by itself). The estimate is the mean time per unit of work so far times the
work left.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

MIN_REPORT_S: float = 2.0
"""Least time between two reports of :meth:`Progress.tick` (s): a phase of many small steps
does not flood its log."""


def duration(seconds: float) -> str:
    """A short human duration: "42 s", "3.5 min", "1.2 h"."""
    if seconds != seconds or seconds < 0:  # NaN or negative: unknown
        return "?"
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


@dataclass
class Progress:
    """Progress of one phase of ``total`` units of work, reported through ``log``.

    ``tick(done)`` logs "LABEL: done/total UNIT, 12 s elapsed, about 40 s left" at most every
    MIN_REPORT_S seconds (always at the end); ``log`` None reports nothing.
    """

    label: str
    total: float
    log: Callable[[str], None] | None = None
    unit: str = ""
    start: float = field(default_factory=time.perf_counter)
    last: float = -1.0

    def line(self, done: float) -> str:
        """The progress line for ``done`` units."""
        elapsed = time.perf_counter() - self.start
        left = elapsed / done * (self.total - done) if done > 0 else float("nan")
        unit = f" {self.unit}" if self.unit else ""
        tail = "" if done >= self.total else f", about {duration(left)} left"
        return f"{self.label}: {done:g}/{self.total:g}{unit}, {duration(elapsed)} elapsed{tail}"

    def tick(self, done: float, force: bool = False) -> None:
        """Report ``done`` units (rate-limited; always when done == total or ``force``)."""
        if self.log is None:
            return
        now = time.perf_counter()
        if force or done >= self.total or self.last < 0 or now - self.last >= MIN_REPORT_S:
            self.last = now
            self.log(self.line(done))


__all__ = ["MIN_REPORT_S", "Progress", "duration"]
