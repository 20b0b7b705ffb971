"""Worker processes that stop when their parent does (the execution study's draws on 2 cores).

A process pool of the standard library cannot ask a busy worker to stop, its workers get the
terminal's Ctrl-C and die with tracebacks, and a task's result comes back only whole. Here:

* Workers start by the "spawn" method (a fresh interpreter: no copy of the parent's stop
  guard, threads or CasADi state), with SIGINT and SIGTERM blocked while they start, then
  ignored: the terminal's Ctrl-C, sent to the whole process group, is the parent's to act on.
* Each worker holds a stop guard (:mod:`ocp.interrupts`) for its whole life; a relay thread
  turns the parent's stop event into a stop request on that guard's flag
  (:meth:`ocp.interrupts.StopFlag.request`), so the task stops at its next
  :func:`ocp.interrupts.check_stop`, between two CasADi calls (a draw checks at every feedback
  interval, Ipopt at every iteration). A worker whose parent has died stops the same way.
* Tasks are fed IN_FLIGHT per worker at a time and each result comes back when it is done;
  while waiting the parent checks its own stop flag every POLL_S.
* On a stop the parent sets the event, still takes the results that arrive until every
  worker has exited (or STOP_WAIT_S has passed: the rest are killed), then raises
  StopRequested. An exception in a task is raised in the parent; a worker that dies is a
  :class:`WorkerLost`.

``work(task, cache)`` is a module-level function (pickled by reference); ``cache`` is a dict
private to one worker, kept from task to task (what consecutive tasks share, built once). As
with any "spawn" pool, a script that starts one needs the ``if __name__ == "__main__":`` guard
(a worker imports the main module; the command line's modules have it).
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import pickle
import queue
import signal
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from types import TracebackType
from typing import Any

from ocp.interrupts import STOP_SIGNALS, StopFlag, check_stop, stop_on_signals

WorkFn = Callable[[Any, dict[str, Any]], Any]
"""A task's work: ``work(task, cache) -> result``, run in a worker."""

START_METHOD: str = "spawn"
"""How workers start: a fresh interpreter (a forked copy would inherit the parent's guard)."""
POLL_S: float = 0.2
"""How often (s) the parent checks its stop flag and its workers while it waits."""
STOP_WAIT_S: float = 2.5
"""How long (s) the parent waits after a stop for its workers to exit before killing them:
a worker stops at its next check (milliseconds in a draw, one Ipopt iteration in a re-plan),
so this is a bound, well inside the 5 s promise (ocp.interrupts.STOP_LATENCY_S)."""
CLOSE_WAIT_S: float = 10.0
"""How long (s) idle workers may take to exit after the last task (then they are killed)."""
PARENT_CHECK_S: float = 1.0
"""How often (s) a worker checks that its parent is alive (an orphaned worker stops)."""
IN_FLIGHT: int = 2
"""Tasks handed to each worker ahead of time (one running, one waiting)."""


class WorkerLost(RuntimeError):
    """A worker process died (killed, crashed) or stopped while no stop was requested."""


class TaskFailed(RuntimeError):
    """A task raised an exception that cannot be sent to the parent as it is (its text)."""


def _ignore_stop_signals() -> None:
    for s in STOP_SIGNALS:
        signal.signal(s, signal.SIG_IGN)


@contextlib.contextmanager
def _stop_signals_blocked() -> Iterator[None]:
    """SIGINT and SIGTERM held back in this thread (and in processes started meanwhile, which
    inherit the mask); a signal that arrives is delivered when the block ends."""
    old = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _relay_stop(stop: Any, flag: StopFlag, parent_pid: int) -> None:
    """Wait for the parent's stop (or its death), then request a stop on the worker's flag."""
    while not stop.wait(PARENT_CHECK_S):
        if os.getppid() != parent_pid:
            break
    flag.request(signal.SIGINT)


def _portable(err: BaseException) -> BaseException:
    """``err`` if it can be pickled to the parent, else a TaskFailed with its text."""
    try:
        pickle.dumps(err)
        return err
    except Exception:  # any pickling failure: send the text
        return TaskFailed(f"{type(err).__name__}: {err}")


def _worker_main(work: WorkFn, tasks: Any, results: Any, stop: Any, parent_pid: int) -> None:
    """A worker's life: tasks in, results out, until the sentinel, a stop or the parent's death."""
    _ignore_stop_signals()
    signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)  # what arrived while starting is ignored
    with stop_on_signals() as flag:
        _ignore_stop_signals()  # the guard is kept for its flag; the parent says when to stop
        threading.Thread(target=_relay_stop, args=(stop, flag, parent_pid), daemon=True).start()
        cache: dict[str, Any] = {}
        while not flag:
            try:
                item = tasks.get(timeout=PARENT_CHECK_S)
            except queue.Empty:
                continue
            if item is None:
                break
            index, task = item
            try:
                results.put(("done", index, work(task, cache)))
            except KeyboardInterrupt:  # the relayed stop, at a safe point
                results.put(("stopped", index, None))
                break
            except Exception as err:  # the parent raises it
                results.put(("error", index, _portable(err)))
    results.put(("exit", os.getpid(), None))


class WorkerPool:
    """``workers`` processes running ``work`` (see the module doc); a context manager."""

    def __init__(self, workers: int, work: WorkFn) -> None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ValueError(f"workers must be a positive integer, got {workers!r}")
        ctx = mp.get_context(START_METHOD)
        self._tasks, self._results, self._stop = ctx.Queue(), ctx.Queue(), ctx.Event()
        self._tasks.cancel_join_thread()  # never wait at exit for tasks no worker will take
        self._closed = False
        with _stop_signals_blocked():
            self._procs = [
                ctx.Process(target=_worker_main, args=(work, self._tasks, self._results, self._stop, os.getpid()),
                            name=f"worker-{i}", daemon=True)
                for i in range(workers)
            ]
            for p in self._procs:
                p.start()

    @property
    def workers(self) -> int:
        """The number of worker processes."""
        return len(self._procs)

    def alive(self) -> int:
        """How many worker processes are alive."""
        return sum(p.is_alive() for p in self._procs)

    def run(self, tasks: Sequence[Any], on_result: Callable[[Any], None], where: str = "the workers' tasks") -> None:
        """Run every task; ``on_result(result)`` in the order they finish. A stop request
        stops the workers (results that still arrive go to ``on_result``) and raises
        StopRequested; a task's exception is raised here; a dead worker is WorkerLost."""
        if self._closed:
            raise RuntimeError("the worker pool is closed")
        todo = list(enumerate(tasks))
        sent = done = 0
        try:
            while done < len(todo):
                while sent < len(todo) and sent - done < IN_FLIGHT * len(self._procs):
                    self._tasks.put(todo[sent])
                    sent += 1
                kind, _, payload = self._receive(where)
                if kind == "done":
                    on_result(payload)
                    done += 1
                elif kind == "error":
                    raise payload
                else:
                    raise WorkerLost(f"a worker stopped ({kind}) during {where} without a stop request")
        except KeyboardInterrupt:
            self._shutdown(stopping=True, on_result=on_result)
            raise
        except BaseException:
            self._shutdown(stopping=True)
            raise

    def _receive(self, where: str) -> tuple[str, int, Any]:
        """The next message of a worker, checking for a stop request and for dead workers."""
        while True:
            check_stop(where)
            try:
                return self._results.get(timeout=POLL_S)
            except queue.Empty:
                pass
            dead = [p for p in self._procs if not p.is_alive()]
            if dead:
                raise WorkerLost(f"worker {dead[0].name} died (exit code {dead[0].exitcode}) during {where}")

    def _shutdown(self, stopping: bool, on_result: Callable[[Any], None] | None = None) -> None:
        """Let the workers exit (after asking them to stop, when ``stopping``), taking the
        results that still arrive; kill those that have not exited in time."""
        if self._closed:
            return
        self._closed = True
        if stopping:
            self._stop.set()
        for _ in self._procs:
            self._tasks.put(None)
        deadline = time.monotonic() + (STOP_WAIT_S if stopping else CLOSE_WAIT_S)
        running = {p.pid for p in self._procs}
        while running and time.monotonic() < deadline:
            try:
                kind, index, payload = self._results.get(timeout=POLL_S)
            except queue.Empty:
                running &= {p.pid for p in self._procs if p.is_alive()}
                continue
            if kind == "exit":
                running.discard(index)
            elif kind == "done" and on_result is not None:
                on_result(payload)
        for p in self._procs:
            p.join(timeout=POLL_S)
            if p.is_alive():
                p.kill()
                p.join()
        self._results.close()
        self._tasks.close()

    def close(self) -> None:
        """Let idle workers exit (the pool cannot be used afterwards)."""
        self._shutdown(stopping=False)

    def __enter__(self) -> "WorkerPool":
        return self

    def __exit__(self, kind: type[BaseException] | None, err: BaseException | None, tb: TracebackType | None) -> None:
        self._shutdown(stopping=kind is not None)


__all__ = ["IN_FLIGHT", "POLL_S", "STOP_WAIT_S", "TaskFailed", "WorkFn", "WorkerLost", "WorkerPool"]
