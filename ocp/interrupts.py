"""Stop requests (Ctrl-C, SIGTERM) turned into something the code can act on.

Two needs, one guard:

* Ipopt only looks at its iteration callback, so a signal during a solve must set a flag
  the callback reads (``ocp.solver``);
* renaming a results folder into place must not be cut in half, so a signal during the
  swap must wait until it is done (``ocp.files.StagedFolder``).

:func:`stop_signals_deferred` does both: within the block, SIGINT and SIGTERM are recorded
in the yielded list instead of acting. :func:`sigterm_as_interrupt` makes SIGTERM (what
``timeout`` and ``kill`` send) raise KeyboardInterrupt like Ctrl-C, so that a terminated
command saves what it has, as an interrupted one does (used by the command line).
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from types import FrameType

STOP_SIGNALS: tuple[signal.Signals, ...] = (signal.SIGINT, signal.SIGTERM)
"""The signals that ask a run to stop (Ctrl-C and ``kill``/``timeout``)."""


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def stop_signals_deferred() -> Iterator[list[int]]:
    """Within the block, SIGINT and SIGTERM are appended to the yielded list instead of
    acting; the previous handlers are restored on exit and the caller decides what to do.

    Main thread only (Python delivers signals there); elsewhere nothing is installed and
    the list stays empty.
    """
    caught: list[int] = []
    if not _in_main_thread():
        yield caught
        return

    def record(signum: int, frame: FrameType | None) -> None:
        caught.append(signum)

    previous = {s: signal.signal(s, record) for s in STOP_SIGNALS}
    try:
        yield caught
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler if handler is not None else signal.SIG_DFL)


def _raise_interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt(f"signal {signal.Signals(signum).name}")


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Within the block SIGTERM raises KeyboardInterrupt, as SIGINT does (main thread only)."""
    if not _in_main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)


__all__ = ["STOP_SIGNALS", "stop_signals_deferred", "sigterm_as_interrupt"]
