"""Stop requests (ocp.interrupts) and the one run skeleton (scenarios.staging).

Truths used: signals sent to this very process with os.kill (delivered to the main thread
before the next bytecode); the guard's contract as its module states it: a signal inside a
guard sets the flag and raises nothing, nested guards share one flag, a second signal raises
at once except inside a critical section, the previous handlers come back on exit; the run
skeleton's contract: a stop saves what exists marked "interrupted", any other exception leaves
the previous results untouched, nothing temporary is left.
"""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path as FsPath

import pytest

from ocp.interrupts import (
    StopRequested,
    check_stop,
    stop_on_signals,
    stop_requested,
    stop_signals_deferred,
)
from scenarios.staging import staged_run


def _hidden(root: FsPath) -> list[str]:
    return [str(p) for p in root.rglob(".*")]


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_in_a_guard_sets_the_flag_and_raises_nothing(signum: int) -> None:
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    with stop_on_signals() as flag:
        assert not flag and not stop_requested()
        os.kill(os.getpid(), signum)
        assert flag and stop_requested() and flag.signals == [signum]
        with pytest.raises(StopRequested, match=f"{signal.Signals(signum).name} during the test step"):
            check_stop("the test step")
    assert {s: signal.getsignal(s) for s in before} == before
    assert not stop_requested()  # outside every guard
    check_stop("nothing")  # no guard: never raises


def test_nested_guards_share_one_flag_and_a_second_signal_forces() -> None:
    with stop_on_signals() as outer:
        with stop_on_signals() as inner:
            assert inner is outer
            os.kill(os.getpid(), signal.SIGINT)
        assert outer.signals == [signal.SIGINT]
        with pytest.raises(StopRequested, match="again"):
            os.kill(os.getpid(), signal.SIGINT)


def test_no_forced_stop_inside_a_critical_section() -> None:
    with stop_on_signals() as flag:
        os.kill(os.getpid(), signal.SIGINT)
        with stop_signals_deferred() as window:
            assert not window  # the earlier signal is not this window's
            os.kill(os.getpid(), signal.SIGTERM)  # a second signal: no raise inside
            assert window
        assert flag.signals == [signal.SIGINT, signal.SIGTERM]


def test_staged_run_commits_whole(tmp_path: FsPath) -> None:
    final = tmp_path / "res"
    summary: dict = {"status": "completed"}
    with staged_run(final, summary) as run:
        (run.dir / "a.txt").write_text("a")
    assert not run.interrupted
    assert sorted(p.name for p in final.iterdir()) == ["a.txt", "summary.json"]
    assert json.loads((final / "summary.json").read_text()) == {"status": "completed"}
    assert not _hidden(tmp_path)


def test_staged_run_stopped_saves_what_exists_marked_interrupted(tmp_path: FsPath) -> None:
    final = tmp_path / "res"
    summary: dict = {}
    with staged_run(final, summary) as run:
        run.on_stop(lambda: (run.dir / "partial.txt").write_text("so far"))
        run.enter("step one")
        os.kill(os.getpid(), signal.SIGTERM)
        run.enter("step two")  # the stop is honoured here
        (run.dir / "never.txt").write_text("x")
    assert run.interrupted
    assert json.loads((final / "summary.json").read_text()) == {"status": "interrupted", "interrupted_during": "step two"}
    assert sorted(p.name for p in final.iterdir()) == ["partial.txt", "summary.json"]
    assert not _hidden(tmp_path)


def test_staged_run_crash_keeps_previous_results(tmp_path: FsPath) -> None:
    final = tmp_path / "res"
    final.mkdir()
    (final / "old.txt").write_text("previous")
    with pytest.raises(RuntimeError, match="boom"):
        with staged_run(final, {}) as run:
            (run.dir / "new.txt").write_text("new")
            raise RuntimeError("boom")
    assert sorted(p.name for p in final.iterdir()) == ["old.txt"]
    assert not _hidden(tmp_path)
