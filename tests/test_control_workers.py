"""Worker processes that stop when their parent does (ocp.control.workers).

Truths used: the tasks' own results (squares, computed here); the pool's contract as its
module states it: a task's exception is raised in the parent, a stop request stops the
workers within STOP_WAIT_S plus a poll and raises StopRequested, results that finish are
given back, and no worker survives the pool.
"""

from __future__ import annotations

import os
import signal
import time
from typing import Any

import pytest

from ocp.control.workers import POLL_S, STOP_WAIT_S, WorkerPool
from ocp.interrupts import StopRequested, check_stop, stop_on_signals

BUSY_S: float = 30.0
"""A task that runs this long (s) unless stopped: far beyond what the test waits."""


def square(task: int, cache: dict[str, Any]) -> tuple[int, int, int]:
    """(task, task², pid); raises ValueError on a negative task."""
    if task < 0:
        raise ValueError(f"negative task {task}")
    cache["n"] = cache.get("n", 0) + 1
    return task, task * task, os.getpid()


def busy(task: int, cache: dict[str, Any]) -> int:
    """Task 0 returns at once; any other checks for a stop every 10 ms for BUSY_S."""
    end = time.monotonic() + (0.0 if task == 0 else BUSY_S)
    while time.monotonic() < end:
        check_stop("a busy task")
        time.sleep(0.01)
    return task


def test_results_come_back_and_a_task_error_is_raised_here():
    got: list[tuple[int, int, int]] = []
    with WorkerPool(2, square) as pool:
        pool.run(list(range(10)), got.append)
        assert sorted(r[:2] for r in got) == [(k, k * k) for k in range(10)]
        with pytest.raises(ValueError, match="negative task -1"):
            pool.run([1, -1, 2], lambda r: None)
    assert len({r[2] for r in got}) <= 2


def test_a_stop_request_stops_busy_workers_and_keeps_what_finished():
    """Signal this process while two workers are busy: run raises StopRequested within
    STOP_WAIT_S (+ polls), the finished task's result was given back, the workers are gone."""
    got: list[int] = []
    with stop_on_signals():
        pool = WorkerPool(2, busy)
        t_signal: list[float] = []

        def on_result(r: int) -> None:
            got.append(r)
            if r == 0:  # the quick task is done: the others are running
                t_signal.append(time.monotonic())
                os.kill(os.getpid(), signal.SIGINT)

        with pytest.raises(StopRequested):
            pool.run([0, 1, 2, 3], on_result)
        elapsed = time.monotonic() - t_signal[0]
    assert got == [0]
    assert elapsed <= STOP_WAIT_S + 4 * POLL_S
    assert pool.alive() == 0
