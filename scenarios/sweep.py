"""Design and parameter sweeps: ``python -m scenarios sweep SPEC``.

A sweep file (format in :mod:`scenarios.sweep_spec`) is expanded into cells, every cell is
validated, then the cells that have no row yet run, one task per cell
(:func:`scenarios.sweep_cells.run_cell`, a pure function of the cell), on

* a ``LocalCluster`` of worker processes (one thread each, ``--workers``, default one per
  core) started and shut down here: the default;
* an existing Dask cluster (``--scheduler ADDRESS``), whose workers must have this package
  installed;
* or this process, one cell after the other (``--serial``).

Results go to ``OUT/sweeps/NAME/``: ``table.parquet`` and ``table.csv`` (one row per cell:
the key, the axes' values, ``cell_status`` and ``error``, the kinds' columns, wall and CPU
time of the cell and the worker that ran it), ``spec.toml`` as run, ``sweep.json`` (counts,
timings, the cluster, the best cells) and ``sweep.png`` (also after Ctrl-C, of the rows
there are). Both tables are rewritten atomically
as cells finish, so an interrupted or killed sweep leaves every finished row and no
half-written file.

Cells are submitted in an order spread over the grid (bit-reversed cell index), so a sweep
stopped early has already covered its axes coarsely, and its time-left estimate mixes cheap
and dear cells. Ipopt gets no wall-time limit in a cell (a row must not depend on how loaded
the machine was): ``ocp.max_iter`` bounds it.

Re-running a sweep runs only the cells without a row (``--retry-failed``: also those whose
``cell_status`` is "failed": the cell raised, or its workers died
:data:`scenarios.sweep_dask.CELL_WORKER_DEATHS` times while running it). A solver that did
not converge is a result (its status is in the row), not a failed cell. A worker that dies mid-cell costs that
cell only: Dask runs it again elsewhere. Ctrl-C stops the sweep and keeps the finished rows.

Exit status (see :mod:`scenarios.__main__`): 0 every cell has a row with ``cell_status``
"ok"; 1 some cells failed; 2 a bad sweep file (nothing started); 130 interrupted.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any

import pandas as pd

from ocp.files import atomic_write_bytes, to_json
from ocp.interrupts import check_stop, stop_signals_deferred
from scenarios.sweep_cells import (
    CELL_OK,
    META_COLUMNS,
    CellTask,
    kind_columns,
    run_cell,
    warm_up,
)
from scenarios.sweep_spec import SCENARIO_AXIS, SweepSpec, package_version, validate

PROGRESS_EVERY_S: float = 10.0
"""Seconds between two progress lines when nothing finishes (non-terminal output)."""
TABLE_CSV: str = "table.csv"
TABLE_PARQUET: str = "table.parquet"
SPEC_FILE: str = "spec.toml"
SWEEP_JSON: str = "sweep.json"
FIGURE_FILE: str = "sweep.png"
SWEEPS_DIR: str = "sweeps"
"""Sub-folder of the results root holding one folder per sweep."""
SCHEDULER_CONNECT_TIMEOUT_S: float = 30.0
"""How long connecting to an existing scheduler may take (s)."""
CLUSTER_CLOSE_TIMEOUT_S: float = 20.0
"""How long shutting the local cluster down may take (s)."""


def _plain(v: Any) -> Any:
    return list(v) if isinstance(v, tuple) else v


def sweep_dir(out_root: FsPath, name: str) -> FsPath:
    """``OUT/sweeps/NAME``."""
    return FsPath(out_root) / SWEEPS_DIR / name


@dataclass
class SweepTable:
    """The rows of one sweep, by cell key, and their two files (written atomically)."""

    folder: FsPath
    columns: list[str]
    rows: dict[str, dict[str, Any]] = field(default_factory=dict)

    def load(self) -> dict[str, dict[str, Any]]:
        """The rows already on disk (table.parquet), by key ({} when there is none)."""
        path = self.folder / TABLE_PARQUET
        if not path.exists():
            return {}
        try:
            df = pd.read_parquet(path)
        except Exception as err:  # an unreadable table is the user's to move away, not ours to overwrite
            raise ValueError(f"{path}: cannot read the existing table ({err}); move it away to start afresh") from None
        return {str(r["key"]): r for r in df.to_dict(orient="records")}

    def frame(self, order: Sequence[str]) -> pd.DataFrame:
        """The rows in the order of the keys ``order`` (those present), columns in table order."""
        recs = [self.rows[k] for k in order if k in self.rows]
        df = pd.DataFrame.from_records(recs, columns=self.columns) if recs else pd.DataFrame(columns=self.columns)
        return df

    def write(self, order: Sequence[str]) -> bool:
        """Rewrite table.parquet and table.csv from the rows, both atomically, with stop
        requests (Ctrl-C, SIGTERM) deferred until both are written; returns whether one
        came meanwhile."""
        with stop_signals_deferred() as late:
            df = self.frame(order)
            buf = io.BytesIO()
            df.to_parquet(buf, index=False)
            atomic_write_bytes(self.folder / TABLE_PARQUET, buf.getvalue())
            atomic_write_bytes(self.folder / TABLE_CSV, df.to_csv(index=False).encode("utf-8"))
        return bool(late)


def table_columns(spec: SweepSpec) -> list[str]:
    """The table's columns: key, axes, status, the kinds', the cell's meta data."""
    return ["key", *spec.axis_keys, "cell_status", "error", *kind_columns(spec.kinds), *META_COLUMNS]


# ---- progress ------------------------------------------------------------------------------
@dataclass
class Progress:
    """Counts of one run and a line on standard error: done / failed / running, time left."""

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
        return self.done + self.failed

    def time_left_s(self) -> float:
        """Remaining cells over the rate of this run so far (NaN before the first)."""
        if self.finished == 0:
            return math.nan
        rate = self.finished / max(time.perf_counter() - self.started, 1e-9)
        return (self.total - self.done_before - self.finished) / rate

    def line(self) -> str:
        left = self.time_left_s()
        eta = "?" if not math.isfinite(left) else _hms(left)
        return (
            f"[{self.name}] {self.done_before + self.done}/{self.total} done, {self.failed} failed, "
            f"{self.running} running, ~{eta} left"
        )

    def draw(self, note: str = "", force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if not force and not note and now - self.last_draw < (0.5 if self.tty else PROGRESS_EVERY_S):
            return
        self.last_draw = now
        text = self.line() + (f"  {note}" if note else "")
        if self.tty:
            sys.stderr.write("\r\033[K" + text)
        else:
            sys.stderr.write(text + "\n")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled and self.tty:
            sys.stderr.write("\n")
            sys.stderr.flush()


def _hms(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else (f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s")


# ---- executors -----------------------------------------------------------------------------
class ClusterLost(RuntimeError):
    """The cluster cancelled or lost cells (it shut down, or the connection dropped)."""


RowSink = Callable[[list[tuple[CellTask, dict[str, Any]]]], None]
"""Receives finished cells with their rows: records them, counts them, draws progress."""


def execute_serial(tasks: Sequence[CellTask], sink: RowSink, progress: Progress) -> None:
    """Run the cells in this process, one after the other; each row goes to ``sink``."""
    for task in tasks:
        check_stop("the sweep")
        progress.running = 1
        progress.draw()
        sink([(task, run_cell(task))])
    progress.running = 0


def _note(task: CellTask, row: dict[str, Any]) -> str:
    bits = [task.context.source.split(" [", 1)[-1].rstrip("]")]
    if row.get("cell_status") != CELL_OK:
        bits.append(f"FAILED: {row.get('error')}")
    else:
        for kind in task.kinds:
            st = row.get(f"{kind.name}.status")
            if st is not None:
                bits.append(f"{kind.name} {st}")
        bits.append(f"{row.get('wall_time_s', math.nan):.1f} s")
    return " | ".join(bits)


# ---- the sweep ------------------------------------------------------------------------------
@dataclass
class SweepOutcome:
    """What one run of a sweep did."""

    folder: FsPath
    n_cells: int
    ran: int
    done_before: int
    failed_keys: list[str]
    interrupted: bool
    meta: dict[str, Any]


def spread_order(n: int) -> list[int]:
    """0 … n−1 in bit-reversed order (van der Corput): every prefix is spread over the
    range, so the first cells of a sweep already cover its grid coarsely."""
    bits = max(1, (n - 1).bit_length())
    return sorted(range(n), key=lambda i: int(f"{i:0{bits}b}"[::-1], 2))


def plan(spec: SweepSpec, existing: dict[str, dict[str, Any]], retry_failed: bool) -> tuple[list[int], int]:
    """Indices of the cells to run, in the order they are submitted (:func:`spread_order`
    of the cells), and how many already have a row that is kept."""
    todo, kept = [], 0
    for i in spread_order(len(spec.cells)):
        row = existing.get(spec.cells[i].key)
        if row is None or (retry_failed and row.get("cell_status") != CELL_OK):
            todo.append(i)
        else:
            kept += 1
    return todo, kept


def run_sweep(
    spec: SweepSpec,
    out_root: FsPath,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    serial: bool = False,
    client: Any = None,
    retry_failed: bool = False,
    progress: bool = True,
    figures: bool = True,
    log: Callable[[str], None] = print,
) -> SweepOutcome:
    """Validate every cell, then run the missing ones and write ``OUT/sweeps/NAME/``.

    Args:
        spec: the parsed sweep (:func:`scenarios.sweep_spec.load_spec`).
        out_root: the results root.
        workers: size of the local cluster (default: one per core).
        scheduler: address of an existing Dask scheduler instead of a local cluster.
        serial: run in this process instead (no Dask).
        client: an existing ``distributed.Client`` to use (tests, benchmarks).
        retry_failed: also run the cells whose row says "failed".
        progress: progress lines on standard error.
        figures: draw sweep.png at the end.
        log: where one-line messages go.

    Bad cells raise SweepSpecError (a ValueError) before any cluster starts. Ctrl-C
    returns with ``interrupted`` set, the finished rows on disk.
    """
    t_start = time.perf_counter()
    contexts = validate(spec)
    folder = sweep_dir(out_root, spec.name)
    table = SweepTable(folder, table_columns(spec))
    existing = table.load()
    in_spec = {c.key for c in spec.cells}
    dropped = sorted(set(existing) - in_spec)
    todo, kept = plan(spec, existing, retry_failed)
    table.rows = {k: v for k, v in existing.items() if k in in_spec}  # a retried cell's row is replaced when it finishes
    order = [c.key for c in spec.cells]
    log(
        f"[{spec.name}] {len(spec.cells)} cells ({' x '.join(str(n) for n in _shape(spec))}), "
        f"{kept} with a row already, {len(todo)} to run"
        + (f"; {len(dropped)} rows of cells no longer in the sweep dropped" if dropped else "")
    )
    folder.mkdir(parents=True, exist_ok=True)
    with stop_signals_deferred() as late:
        atomic_write_bytes(folder / SPEC_FILE, spec.text.encode("utf-8"))
    if late:
        raise KeyboardInterrupt
    tasks = [CellTask(spec.cells[i].key, contexts[i], spec.kinds) for i in todo]
    meta: dict[str, Any] = {
        "name": spec.name,
        "description": spec.description,
        "source": spec.source,
        "n_cells": len(spec.cells),
        "axes": {SCENARIO_AXIS: list(spec.bases)} | {a.key: list(a.values) for a in spec.axes},
        "set": dict(spec.fixed),
        "compute": [k.name for k in spec.kinds],
        "version": package_version(),
        "versions": _versions(),
    }
    prog = Progress(spec.name, len(spec.cells), kept, enabled=progress)
    axis_values = {c.key: {SCENARIO_AXIS: c.base, **{k: _plain(v) for k, v in c.assignments}} for c in spec.cells}

    def sink(finished: list[tuple[CellTask, dict[str, Any]]]) -> None:
        for _, row in finished:
            table.rows[row["key"]] = {**row, **axis_values[row["key"]]}
        late = table.write(order)
        for task, row in finished:  # counted once on disk, before a deferred Ctrl-C is raised
            if row["cell_status"] == CELL_OK:
                prog.done += 1
            else:
                prog.failed += 1
            prog.draw(note=_note(task, row))
        if late:
            raise KeyboardInterrupt

    interrupted = False
    own_cluster = None
    own_client = None
    t_run = time.perf_counter()
    try:
        if (table.rows or dropped) and table.write(order):  # the kept rows only, in the sweep's order
            raise KeyboardInterrupt
        if not tasks:
            meta["executor"] = {"kind": "none"}
        elif serial:
            meta["executor"] = {"kind": "serial", "pid": os.getpid()}
            t_run = prog.started = time.perf_counter()
            cpu0 = time.process_time()
            execute_serial(tasks, sink, prog)
            meta["executor"]["driver_cpu_s"] = time.process_time() - cpu0
        else:
            from distributed import Client

            from scenarios.sweep_dask import dashboard_note, execute_dask, start_local_cluster

            if client is None:
                if scheduler is not None:
                    try:
                        own_client = client = Client(scheduler, timeout=SCHEDULER_CONNECT_TIMEOUT_S)
                    except (OSError, TimeoutError) as err:
                        raise ValueError(f"--scheduler {scheduler!r}: cannot connect ({err})") from None
                    meta["executor"] = {"kind": "scheduler", "address": scheduler}
                else:
                    n = workers if workers is not None else (os.cpu_count() or 1)
                    own_cluster, own_client = start_local_cluster(n)
                    client = own_client
                    meta["executor"] = {"kind": "local", "workers": n}
            else:
                meta["executor"] = {"kind": "client", "address": str(getattr(client.scheduler, "address", ""))}
            pids = client.run(warm_up)  # imports the cell code on every worker, before timing
            meta["executor"]["worker_pids"] = sorted(pids.values())
            meta["executor"]["threads"] = int(sum(client.nthreads().values()))
            log(
                f"[{spec.name}] {meta['executor']['threads']} worker threads (worker pids "
                f"{', '.join(map(str, meta['executor']['worker_pids']))}); {dashboard_note(client)}"
            )
            t_run = prog.started = time.perf_counter()
            cpu0, wcpu0 = time.process_time(), client.run(time.process_time)
            execute_dask(client, tasks, sink, prog, log)
            # CPU of the run outside the cells' own threads is overhead: measured here because
            # on a loaded machine wall times say little (workers that died are not counted)
            wcpu1 = client.run(time.process_time)
            meta["executor"]["driver_cpu_s"] = time.process_time() - cpu0
            meta["executor"]["worker_cpu_s"] = sum(wcpu1[w] - wcpu0[w] for w in wcpu1 if w in wcpu0)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        prog.close()
        if own_client is not None:
            with contextlib.suppress(Exception):
                own_client.close(timeout=CLUSTER_CLOSE_TIMEOUT_S)
        if own_cluster is not None:
            with contextlib.suppress(Exception):
                own_cluster.close(timeout=CLUSTER_CLOSE_TIMEOUT_S)
    t_end = time.perf_counter()
    failed = [k for k in order if k in table.rows and table.rows[k].get("cell_status") != CELL_OK]
    meta.update(
        {
            "status": "interrupted" if interrupted else ("completed" if not failed else "completed with failed cells"),
            "cells_with_row": len(table.rows),
            "cells_failed": len(failed),
            "ran_this_time": prog.finished,
            "kept_from_before": kept,
            "validation_and_setup_s": t_run - t_start,
            "run_s": t_end - t_run,
            "total_s": t_end - t_start,
            "loadavg_end": [round(v, 2) for v in os.getloadavg()],
        }
    )
    # the best cells and the figure of the rows there are, also after Ctrl-C (a second
    # Ctrl-C waits the second or so the figure takes)
    with stop_signals_deferred() as late:
        from scenarios import sweep_plots

        df = table.frame(order)
        meta["best"] = sweep_plots.best_cells(spec, df)
        meta["kalman_vs_metric"] = sweep_plots.kalman_agreement(spec, df)
        if figures and len(df) and sweep_plots.write_figure(spec, df, folder / FIGURE_FILE):
            meta["figure"] = FIGURE_FILE
    if late:
        interrupted = True
        meta["status"] = "interrupted"
    with stop_signals_deferred() as late:
        atomic_write_bytes(folder / SWEEP_JSON, to_json(meta).encode("utf-8"))
    interrupted = interrupted or bool(late)
    return SweepOutcome(folder, len(spec.cells), prog.finished, kept, failed, interrupted, meta)


def _shape(spec: SweepSpec) -> list[int]:
    return [len(spec.bases)] + [len(a.values) for a in spec.axes]


def _versions() -> dict[str, str]:
    import casadi as ca
    import dask
    import distributed
    import pyarrow

    return {
        "casadi": ca.__version__,
        "dask": dask.__version__,
        "distributed": distributed.__version__,
        "pandas": pd.__version__,
        "pyarrow": pyarrow.__version__,
        "python": sys.version.split()[0],
    }


def load_table(out_root: FsPath, name: str) -> pd.DataFrame:
    """A sweep's table.parquet as a DataFrame."""
    return pd.read_parquet(sweep_dir(out_root, name) / TABLE_PARQUET)


def command(args: Any) -> int:
    """The ``sweep`` command (arguments from :mod:`scenarios.__main__`); its exit status."""
    from scenarios.sweep_spec import load_spec

    spec = load_spec(args.spec)
    if args.workers is not None and (args.serial or args.scheduler):
        raise ValueError("--workers sizes the local cluster: not with --serial or --scheduler")
    if args.serial and args.scheduler:
        raise ValueError("--serial and --scheduler exclude each other")
    if args.dry_run:
        validate(spec)
        table = SweepTable(sweep_dir(args.out, spec.name), table_columns(spec))
        todo, kept = plan(spec, table.load(), args.retry_failed)
        print(f"[{spec.name}] {len(spec.cells)} cells valid; {kept} with a row already, {len(todo)} to run")
        for i in todo:
            print(f"  {spec.cells[i].key}  {spec.cells[i].label()}")
        return 0
    log: Callable[[str], None] = (lambda s: None) if args.quiet else (lambda s: print(s, flush=True))
    try:
        out = run_sweep(
            spec,
            args.out,
            workers=args.workers,
            scheduler=args.scheduler,
            serial=args.serial,
            retry_failed=args.retry_failed,
            progress=not args.quiet,
            log=log,
        )
    except ClusterLost as err:
        print(f"[{spec.name}] the cluster went away: {err}; the finished rows are saved", file=sys.stderr)
        return 1
    print(f"[{spec.name}] {out.meta['cells_with_row']}/{out.n_cells} cells have a row; results in {out.folder}/")
    if out.interrupted:
        print(f"[{spec.name}] interrupted: {out.ran} cells finished this time are saved; re-run to finish", file=sys.stderr)
        return 130
    if out.failed_keys:
        print(f"[{spec.name}] {len(out.failed_keys)} cells failed (see cell_status and error in {TABLE_CSV}); "
              f"--retry-failed runs them again", file=sys.stderr)
        return 1
    return 0
