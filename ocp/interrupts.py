"""Stop requests (Ctrl-C, SIGTERM): a flag that the code checks, never an exception inside CasADi.

Why a flag. CasADi catches a KeyboardInterrupt raised inside CVODES, an Ipopt callback or
any Function it evaluates, and reports an integrator or solver *failure*; the code above
would then record that failure as a result (a gait "rejected", a long move "not followed").
So while a guard is active a stop signal only sets a flag, and the code stops itself at the
next safe point, between two CasADi calls:

* :func:`stop_on_signals` installs the guard (SIGINT and SIGTERM set the flag; nested guards
  share the outermost one's flag, so a signal received anywhere inside is seen by every
  level). The command line holds one guard for the whole command; the long library entry
  points (``ocp.solver.solve``, the gait and long-move planners, …) hold their own, so
  library use from Python behaves the same.
* :func:`check_stop` raises :class:`StopRequested` (a KeyboardInterrupt) when a stop was
  requested: called between CasADi calls, before a failure of such a call is interpreted
  (so a failure caused by a signal is never taken for a result), and between chunks of
  long computations (re-simulations are cut into calls of well under a second: the stop is
  honoured within seconds, STOP_LATENCY_S).
* Ipopt looks only at its iteration callback: :mod:`ocp.nlp`'s callback asks Ipopt to stop
  when :func:`stop_requested`, and the run is reported "interrupted".
* A second signal while a stop is pending raises at once (an escape hatch when a
  computation does not reach a safe point soon enough).

:func:`stop_signals_deferred` is the same guard seen as a window: it is true when a signal
arrived during its own block (renaming a results folder into place must not be cut in half:
``ocp.files.StagedFolder``).

Main thread only (Python delivers signals there); elsewhere no handler is installed and the
flag is never set by a signal.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from contextvars import ContextVar
from dataclasses import dataclass, field
from types import FrameType

STOP_SIGNALS: tuple[signal.Signals, ...] = (signal.SIGINT, signal.SIGTERM)
"""The signals that ask a run to stop (Ctrl-C and ``kill``/``timeout``)."""
FORCE_AFTER: int = 2
"""The signal count at which the handler raises at once instead of setting the flag."""
STOP_LATENCY_S: float = 5.0
"""The promise (s): a command stops within this time of a stop signal. Long CasADi calls are
cut into pieces well below it (re-simulation chunks, one Ipopt iteration)."""


class StopRequested(KeyboardInterrupt):
    """Raised at a safe point after a stop signal (a KeyboardInterrupt, so every handler of
    Ctrl-C sees it)."""


@dataclass
class StopFlag:
    """The stop signals received while a guard is active, in arrival order."""

    signals: list[int] = field(default_factory=list)
    critical: int = 0
    """Depth of :func:`stop_signals_deferred` blocks in progress: no forced raise inside them."""

    def __bool__(self) -> bool:
        return bool(self.signals)

    @property
    def signal_name(self) -> str:
        """Name of the first signal received ("" when none)."""
        return signal.Signals(self.signals[0]).name if self.signals else ""

    def request(self, signum: int = signal.SIGINT) -> None:
        """Record a stop that reached this process otherwise than as a signal (a parent
        process relaying its own stop to its workers): :func:`check_stop` then raises."""
        self.signals.append(int(signum))


@dataclass
class StopWindow:
    """The part of a StopFlag that arrived after the window opened (:func:`stop_signals_deferred`)."""

    flag: StopFlag
    start: int

    def __bool__(self) -> bool:
        return len(self.flag.signals) > self.start


_ACTIVE: ContextVar[StopFlag | None] = ContextVar("ocp_stop_flag", default=None)
"""The active guard's flag (None outside every guard). A context variable, not a global:
it is set only for the duration of a guard's block, and a thread sees its own."""


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def stop_on_signals() -> Iterator[StopFlag]:
    """Within the block SIGINT and SIGTERM set the yielded flag instead of raising (from the
    FORCE_AFTER-th signal on they raise StopRequested at once). Nested: the outermost guard's
    flag is yielded and no handler is installed again. On exit the previous handlers are
    restored; the caller decides what a set flag means (usually: :func:`check_stop`)."""
    outer = _ACTIVE.get()
    if outer is not None:
        yield outer
        return
    flag = StopFlag()
    if not _in_main_thread():
        token = _ACTIVE.set(flag)
        try:
            yield flag
        finally:
            _ACTIVE.reset(token)
        return

    def record(signum: int, frame: FrameType | None) -> None:
        flag.signals.append(signum)
        if len(flag.signals) >= FORCE_AFTER and flag.critical == 0:
            raise StopRequested(f"signal {signal.Signals(signum).name} (again)")

    previous = {s: signal.signal(s, record) for s in STOP_SIGNALS}
    token = _ACTIVE.set(flag)
    try:
        yield flag
    finally:
        _ACTIVE.reset(token)
        for s, handler in previous.items():
            signal.signal(s, handler if handler is not None else signal.SIG_DFL)


@contextlib.contextmanager
def stop_signals_deferred() -> Iterator[StopWindow]:
    """A guard (see :func:`stop_on_signals`) whose yielded window is true when a stop signal
    arrived during this block; the caller decides what to do (e.g. finish a rename, then
    raise). A critical section: no signal raises inside it, however many arrive."""
    with stop_on_signals() as flag:
        flag.critical += 1
        try:
            yield StopWindow(flag, len(flag.signals))
        finally:
            flag.critical -= 1


def stop_requested() -> bool:
    """True when a stop signal was received by the active guard (False outside every guard)."""
    flag = _ACTIVE.get()
    return bool(flag)


def check_stop(where: str = "") -> None:
    """Raise StopRequested when a stop was requested (naming the signal and ``where``)."""
    flag = _ACTIVE.get()
    if flag:
        raise StopRequested(f"stopped by {flag.signal_name}" + (f" during {where}" if where else ""))


__all__ = [
    "FORCE_AFTER",
    "STOP_LATENCY_S",
    "STOP_SIGNALS",
    "StopFlag",
    "StopRequested",
    "StopWindow",
    "check_stop",
    "stop_on_signals",
    "stop_requested",
    "stop_signals_deferred",
]
