"""The one run skeleton: a results folder assembled beside its destination and swapped in
whole, stopped cleanly by Ctrl-C or SIGTERM.

Every command that writes a results folder (solve, compare, long moves, gait libraries, the
execution study, sweeps) does it through :func:`staged_run`::

    with staged_run(out / name, summary) as run:
        run.step = "optimal control"          # what a stop would interrupt
        ...                                     # compute, write into run.dir
        run.on_stop(lambda: save_what_exists(run.dir))
    if run.interrupted: ...                    # exit 130

* The block runs inside the stop guard (:func:`ocp.interrupts.stop_on_signals`): a stop
  signal sets a flag the computation checks between CasADi calls, and the StopRequested
  (a KeyboardInterrupt) it raises ends the block.
* On a stop: ``summary["status"] = "interrupted"``, ``summary["interrupted_during"] =
  run.step``, the savers registered with :meth:`StagedRun.on_stop` run (what was computed
  is saved), then the summary is written and the folder swapped in.
* On any other exception the staged folder is discarded: the previous results stay, nothing
  half-written is left (every temporary name starts with ".").
* Otherwise the summary (its "status" set by the caller) is written and the folder swapped
  in; a stop signal during the swap waits for its end, then stops the run.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any

from ocp.files import StagedFolder, atomic_write_text, to_json
from ocp.interrupts import check_stop, stop_on_signals, stop_signals_deferred

INTERRUPTED: str = "interrupted"
"""summary.json's status of a run stopped by Ctrl-C or SIGTERM."""
SUMMARY_FILE: str = "summary.json"
"""The summary's file name in a results folder."""


@dataclass
class StagedRun:
    """One run's staged folder and summary (see the module doc).

    Attributes:
        final: the destination folder.
        summary: the summary written at the end (mutable: the run fills it).
        stage: the staged folder (``dir`` is where files go).
        step: what the run is doing (recorded as ``interrupted_during`` on a stop).
        interrupted: the run was stopped by Ctrl-C or SIGTERM.
    """

    final: FsPath
    summary: dict[str, Any]
    stage: StagedFolder
    step: str = ""
    interrupted: bool = False
    savers: list[Callable[[], None]] = field(default_factory=list)

    @property
    def dir(self) -> FsPath:
        """The staged folder: write the run's files here."""
        return self.stage.dir

    def on_stop(self, save: Callable[[], None]) -> None:
        """Run ``save`` if the run is stopped (in registration order), to keep what exists."""
        self.savers.append(save)

    def enter(self, step: str) -> None:
        """Start ``step``: stop here if a stop was requested (StopRequested names the step)."""
        self.step = step
        check_stop(step)


def _save_on_stop(run: StagedRun) -> None:
    run.interrupted = True
    run.summary["status"] = INTERRUPTED
    run.summary.setdefault("interrupted_during", run.step)
    with stop_signals_deferred():
        for save in run.savers:
            save()


@contextlib.contextmanager
def staged_run(final: str | FsPath, summary: dict[str, Any], *, summary_file: str | None = SUMMARY_FILE) -> Iterator[StagedRun]:
    """The run skeleton of the module doc; ``summary_file`` None writes no summary."""
    stage = StagedFolder(final)
    run = StagedRun(FsPath(final), summary, stage)
    with stop_on_signals():
        try:
            try:
                yield run
            except KeyboardInterrupt:
                _save_on_stop(run)
            with stop_signals_deferred():
                if summary_file is not None:
                    atomic_write_text(stage.dir / summary_file, to_json(summary))
            stage.commit()
        except BaseException:
            stage.discard()
            raise
        if not run.interrupted:
            check_stop("writing the results")  # a stop during the swap: the results are whole, now stop


__all__ = ["INTERRUPTED", "SUMMARY_FILE", "StagedRun", "staged_run"]
