"""Design and parameter sweeps: ``python -m scenarios sweep SPEC``.

A sweep file (format in :mod:`scenarios.sweep.spec`) is expanded into cells, every cell is
validated, then the cells that have no row yet run, one task per cell
(:func:`scenarios.sweep.cells.run_cell`, a pure function of the cell), on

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
:data:`scenarios.sweep.dask.CELL_WORKER_DEATHS` times while running it). A solver that did
not converge is a result (its status is in the row), not a failed cell. A worker that dies mid-cell costs that
cell only: Dask runs it again elsewhere. Ctrl-C or SIGTERM stops the sweep and keeps the
finished rows: the signal sets the stop flag (:mod:`ocp.interrupts`), the serial run looks at
it between cells and the Dask run while it waits for rows.

Why not :func:`scenarios.staging.staged_run`: that skeleton assembles a folder aside and swaps
it in at the end, while a sweep's folder must hold every finished row at once (a killed sweep
is resumed from it). Each file is written atomically instead (:mod:`ocp.files`), the tables
with stop requests deferred until both are written.

Exit status (:mod:`scenarios.exit_codes`): 0 every cell has a row with ``cell_status`` "ok";
1 some cells failed (or the cluster went away); 2 a bad sweep file (nothing started); 130
interrupted.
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
from ocp.interrupts import StopRequested, check_stop, stop_on_signals, stop_signals_deferred
from ocp.plots import FigureNotApplicable
from scenarios.exit_codes import EXIT_INTERRUPTED, EXIT_OK, EXIT_SOLVER_FAILED
from scenarios.figures import save_figure
from scenarios.progress import CellCounts
from scenarios.staging import INTERRUPTED
from scenarios.sweep.plots import best_cells, kalman_agreement, sweep_figure
from scenarios.sweep.cells import CELL_OK, META_COLUMNS, CellTask, ClusterLost, RowSink, kind_columns, run_cell, warm_up
from scenarios.sweep.spec import SCENARIO_AXIS, SweepSpec, load_spec, package_version, plain_value, validate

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


def execute_serial(tasks: Sequence[CellTask], sink: RowSink, counts: CellCounts) -> None:
    """Run the cells in this process, one after the other; each row goes to ``sink``; a stop
    request is honoured between two cells (and inside one by its solver)."""
    for task in tasks:
        check_stop("the sweep")
        counts.running = 1
        counts.draw()
        sink([(task, run_cell(task))])
    counts.running = 0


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


@dataclass
class SweepRun:
    """One run of a sweep under way: the table, the cells to run, what sweep.json will say.

    Attributes:
        spec: the sweep. table: its rows (those kept from before, then the finished ones).
        order: the cell keys in the spec's order (the tables' row order).
        tasks: the cells to run, in submission order. kept: cells whose row is kept.
        rewrite: the tables on disk must be rewritten before the run (rows kept or dropped).
        axis_values: per cell key, the axis columns of its row.
        meta: sweep.json's content. counts: the progress counts and line.
        t_start, t_run: when the run started and when the first cell was submitted (s).
    """

    spec: SweepSpec
    table: SweepTable
    order: list[str]
    tasks: list[CellTask]
    kept: int
    rewrite: bool
    axis_values: dict[str, dict[str, Any]]
    meta: dict[str, Any]
    counts: CellCounts
    t_start: float
    t_run: float

    def write_kept(self) -> None:
        """Rewrite the tables with the kept rows only, in the sweep's order (when rows were
        kept or dropped)."""
        if self.rewrite and self.table.write(self.order):
            raise StopRequested("stopped while the tables were written")

    def sink(self, finished: list[tuple[CellTask, dict[str, Any]]]) -> None:
        """Record finished cells (their axis values added), rewrite the tables, count and
        report them; a stop request that came while the tables were written is raised after
        (each row is on disk, and counted, once)."""
        for _, row in finished:
            self.table.rows[row["key"]] = {**row, **self.axis_values[row["key"]]}
        late = self.table.write(self.order)
        for task, row in finished:
            if row["cell_status"] == CELL_OK:
                self.counts.done += 1
            else:
                self.counts.failed += 1
            self.counts.draw(note=_note(task, row))
        if late:
            raise StopRequested("stopped while the tables were written")


def _meta(spec: SweepSpec) -> dict[str, Any]:
    """What sweep.json says of the sweep itself (the run adds counts, timings, the best cells)."""
    return {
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


def _prepare(spec: SweepSpec, out_root: FsPath, retry_failed: bool, progress: bool, log: Callable[[str], None]) -> SweepRun:
    """Validate every cell, read the rows on disk, decide what runs and write spec.toml (the
    kept rows are rewritten by :meth:`SweepRun.write_kept`, within the run)."""
    t_start = time.perf_counter()
    contexts = validate(spec)
    folder = sweep_dir(out_root, spec.name)
    table = SweepTable(folder, table_columns(spec))
    existing = table.load()
    in_spec = {c.key for c in spec.cells}
    dropped = sorted(set(existing) - in_spec)
    todo, kept = plan(spec, existing, retry_failed)
    table.rows = {k: v for k, v in existing.items() if k in in_spec}  # a retried cell's row is replaced when it finishes
    log(
        f"[{spec.name}] {len(spec.cells)} cells ({' x '.join(str(n) for n in _shape(spec))}), "
        f"{kept} with a row already, {len(todo)} to run"
        + (f"; {len(dropped)} rows of cells no longer in the sweep dropped" if dropped else "")
    )
    folder.mkdir(parents=True, exist_ok=True)
    with stop_signals_deferred() as late:
        atomic_write_bytes(folder / SPEC_FILE, spec.text.encode("utf-8"))
    if late:
        raise StopRequested("stopped while spec.toml was written")
    tasks = [CellTask(spec.cells[i].key, contexts[i], spec.kinds) for i in todo]
    axis_values = {c.key: {SCENARIO_AXIS: c.base, **{k: plain_value(v) for k, v in c.assignments}} for c in spec.cells}
    counts = CellCounts(spec.name, len(spec.cells), kept, enabled=progress)
    return SweepRun(spec, table, [c.key for c in spec.cells], tasks, kept, bool(table.rows or dropped), axis_values,
                    _meta(spec), counts, t_start, time.perf_counter())


def _run_serial(run: SweepRun) -> None:
    """The cells in this process (no Dask)."""
    run.meta["executor"] = {"kind": "serial", "pid": os.getpid()}
    run.t_run = run.counts.started = time.perf_counter()
    cpu0 = time.process_time()
    execute_serial(run.tasks, run.sink, run.counts)
    run.meta["executor"]["driver_cpu_s"] = time.process_time() - cpu0


def _connect(workers: int | None, scheduler: str | None, stack: contextlib.ExitStack) -> tuple[Any, dict[str, Any]]:
    """A client of an existing scheduler, or of a local cluster started here (both closed by
    ``stack``); and the executor's description for sweep.json."""
    from distributed import Client

    from scenarios.sweep.dask import start_local_cluster, stop_workers_now

    def closing(thing: Any) -> Any:
        stack.callback(lambda: _quietly_close(thing))
        return thing

    if scheduler is not None:
        try:
            client = closing(Client(scheduler, timeout=SCHEDULER_CONNECT_TIMEOUT_S))
        except (OSError, TimeoutError) as err:
            raise ValueError(f"--scheduler {scheduler!r}: cannot connect ({err})") from None
        return client, {"kind": "scheduler", "address": scheduler}
    n = workers if workers is not None else (os.cpu_count() or 1)
    cluster, client = start_local_cluster(n)
    closing(cluster)
    closing(client)  # closed first (last in, first out)

    def on_stop(exc_type: type[BaseException] | None, exc: BaseException | None, tb: Any) -> bool:
        if exc_type is not None and issubclass(exc_type, KeyboardInterrupt):  # our own workers only
            with contextlib.suppress(Exception):
                stop_workers_now(cluster)
        return False

    stack.push(on_stop)  # before the client and the cluster are closed
    return client, {"kind": "local", "workers": n}


def _quietly_close(thing: Any) -> None:
    with contextlib.suppress(Exception):
        thing.close(timeout=CLUSTER_CLOSE_TIMEOUT_S)


def _run_on_dask(run: SweepRun, client: Any, workers: int | None, scheduler: str | None, log: Callable[[str], None]) -> None:
    """The cells as Dask tasks on ``client`` (or on a cluster connected or started here, shut
    down at the end), with the CPU the run spent outside the cells' own threads measured."""
    from scenarios.sweep.dask import dashboard_note, execute_dask

    with contextlib.ExitStack() as stack:
        if client is None:
            client, run.meta["executor"] = _connect(workers, scheduler, stack)
        else:
            run.meta["executor"] = {"kind": "client", "address": str(getattr(client.scheduler, "address", ""))}
        ex = run.meta["executor"]
        pids = client.run(warm_up)  # imports the cell code on every worker, before timing
        ex["worker_pids"] = sorted(pids.values())
        ex["threads"] = int(sum(client.nthreads().values()))
        log(f"[{run.spec.name}] {ex['threads']} worker threads (worker pids {', '.join(map(str, ex['worker_pids']))}); "
            f"{dashboard_note(client)}")
        run.t_run = run.counts.started = time.perf_counter()
        cpu0, wcpu0 = time.process_time(), client.run(time.process_time)
        execute_dask(client, run.tasks, run.sink, run.counts, log)
        # CPU of the run outside the cells' own threads is overhead: measured here because
        # on a loaded machine wall times say little (workers that died are not counted)
        wcpu1 = client.run(time.process_time)
        ex["driver_cpu_s"] = time.process_time() - cpu0
        ex["worker_cpu_s"] = sum(wcpu1[w] - wcpu0[w] for w in wcpu1 if w in wcpu0)


def _finish(run: SweepRun, interrupted: bool, figures: bool, log: Callable[[str], None]) -> SweepOutcome:
    """Counts, timings, the best cells and the figure of the rows there are (also after a stop:
    a second Ctrl-C waits the second or so the figure takes), then sweep.json."""
    t_end, t_run = time.perf_counter(), run.t_run
    failed = [k for k in run.order if k in run.table.rows and run.table.rows[k].get("cell_status") != CELL_OK]
    run.meta.update(
        {
            "status": INTERRUPTED if interrupted else ("completed" if not failed else "completed with failed cells"),
            "cells_with_row": len(run.table.rows),
            "cells_failed": len(failed),
            "ran_this_time": run.counts.finished,
            "kept_from_before": run.kept,
            "validation_and_setup_s": t_run - run.t_start,
            "run_s": t_end - t_run,
            "total_s": t_end - run.t_start,
            "loadavg_end": [round(v, 2) for v in os.getloadavg()],
        }
    )
    folder = run.table.folder
    with stop_signals_deferred() as late:
        df = run.table.frame(run.order)
        run.meta["best"] = best_cells(run.spec, df)
        run.meta["kalman_vs_metric"] = kalman_agreement(run.spec, df)
        if figures and len(df):
            try:
                run.meta["figure"] = save_figure(folder, FIGURE_FILE, sweep_figure(run.spec, df))
            except FigureNotApplicable as why:
                log(f"[{run.spec.name}] no {FIGURE_FILE}: {why}")
    if late:
        interrupted = True
        run.meta["status"] = INTERRUPTED
    with stop_signals_deferred() as late:
        atomic_write_bytes(folder / SWEEP_JSON, to_json(run.meta).encode("utf-8"))
    interrupted = interrupted or bool(late)
    return SweepOutcome(folder, len(run.spec.cells), run.counts.finished, run.kept, failed, interrupted, run.meta)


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
        spec: the parsed sweep (:func:`scenarios.sweep.spec.load_spec`).
        out_root: the results root.
        workers: size of the local cluster (default: one per core).
        scheduler: address of an existing Dask scheduler instead of a local cluster.
        serial: run in this process instead (no Dask).
        client: an existing ``distributed.Client`` to use (tests, benchmarks).
        retry_failed: also run the cells whose row says "failed".
        progress: progress lines on standard error.
        figures: draw sweep.png at the end.
        log: where one-line messages go.

    Bad cells raise SweepSpecError (a ValueError) before any cluster starts. Ctrl-C or
    SIGTERM (within the stop guard held here, or the caller's) returns with ``interrupted``
    set, the finished rows on disk.
    """
    with stop_on_signals():
        run = _prepare(spec, out_root, retry_failed, progress, log)
        interrupted = False
        try:
            run.write_kept()
            if not run.tasks:
                run.meta["executor"] = {"kind": "none"}
            elif serial:
                _run_serial(run)
            else:
                _run_on_dask(run, client, workers, scheduler, log)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            run.counts.close()
        return _finish(run, interrupted, figures, log)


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


def dry_run(spec: SweepSpec, out_root: FsPath, retry_failed: bool) -> int:
    """Validate every cell and list those still to run (``--dry-run``); nothing runs."""
    validate(spec)
    table = SweepTable(sweep_dir(out_root, spec.name), table_columns(spec))
    todo, kept = plan(spec, table.load(), retry_failed)
    print(f"[{spec.name}] {len(spec.cells)} cells valid; {kept} with a row already, {len(todo)} to run")
    for i in todo:
        print(f"  {spec.cells[i].key}  {spec.cells[i].label()}")
    return EXIT_OK


def command(args: Any) -> int:
    """The ``sweep`` command (arguments from :mod:`scenarios.__main__`); its exit status."""
    spec = load_spec(args.spec)
    if args.workers is not None and (args.serial or args.scheduler):
        raise ValueError("--workers sizes the local cluster: not with --serial or --scheduler")
    if args.serial and args.scheduler:
        raise ValueError("--serial and --scheduler exclude each other")
    if args.dry_run:
        return dry_run(spec, args.out, args.retry_failed)
    log: Callable[[str], None] = (lambda s: None) if args.quiet else (lambda s: print(s, flush=True))
    try:
        out = run_sweep(spec, args.out, workers=args.workers, scheduler=args.scheduler, serial=args.serial,
                        retry_failed=args.retry_failed, progress=not args.quiet, log=log)
    except ClusterLost as err:
        print(f"[{spec.name}] the cluster went away: {err}; the finished rows are saved", file=sys.stderr)
        return EXIT_SOLVER_FAILED
    print(f"[{spec.name}] {out.meta['cells_with_row']}/{out.n_cells} cells have a row; results in {out.folder}/")
    if out.interrupted:
        print(f"[{spec.name}] interrupted: {out.ran} cells finished this time are saved; re-run to finish", file=sys.stderr)
        return EXIT_INTERRUPTED
    if out.failed_keys:
        print(f"[{spec.name}] {len(out.failed_keys)} cells failed (see cell_status and error in {TABLE_CSV}); "
              f"--retry-failed runs them again", file=sys.stderr)
        return EXIT_SOLVER_FAILED
    return EXIT_OK
