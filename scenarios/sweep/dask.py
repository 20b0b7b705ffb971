"""The Dask side of a sweep: the local cluster, one task per cell, rows as they finish.

Imported only when a sweep runs on Dask (a serial run does not load Dask). The wait for
finished cells looks at the stop flag (:mod:`ocp.interrupts`; the command line holds the
guard, SIGINT and SIGTERM only set it) every POLL_S, so a stop request ends the run within
a fraction of a second; the rows already on disk stay.
"""

from __future__ import annotations

import asyncio
import importlib.util
import logging
import signal
import threading
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from types import MappingProxyType
from typing import Any

import dask
from distributed import Client, LocalCluster, WorkerPlugin, as_completed

from ocp.interrupts import check_stop
from scenarios.progress import CellCounts
from scenarios.sweep.cells import CellTask, ClusterLost, RowSink, failed_row, run_cell

CELL_WORKER_DEATHS: int = 3
"""A cell is recorded as failed once this many workers died while running it (local
cluster; an existing cluster applies its own ``distributed.scheduler.allowed-failures``)."""
POLL_S: float = 0.05
"""How often the driver looks for finished cells (s; a look is local to the client, no
message); the workers never wait for it, the scheduler queues the next cells on them."""
WORKER_CHECK_S: float = 1.0
"""How often the driver asks the scheduler which workers there are (s): for the "worker
left" lines and the running count (a round trip to the scheduler each time)."""
RESULT_TIMEOUT_S: float = 10.0
"""How long fetching a finished cell's row may take (s) before the driver looks again (its
worker may have died holding it: the cell then runs again)."""
WORKER_SATURATION: float = 1.0
"""Cells sent to a worker per thread (Dask's default 1.1 queues a second cell on a 1-thread
worker; the round trip it saves is milliseconds against cells of seconds)."""
LOW_OVERHEAD_CONFIG: Mapping[str, object] = MappingProxyType(
    {
        "distributed.worker.profile.enabled": False,
        "distributed.admin.tick.interval": "1s",
        "distributed.worker.memory.monitor-interval": "1s",
        "distributed.admin.system-monitor.interval": "5s",
    }
)
"""Dask settings of the local cluster that cut its own CPU use, which competes with the cells
for the cores. Dask's statistical profiler samples every thread's stack every 10 ms (about
0.5 s of worker CPU per 3 s cell); the event-loop health tick (20 ms), the memory monitor
(100 ms) and the system monitor (500 ms) run in the driver (scheduler and nannies) and in
every worker. Measured on an idle 1-worker cluster: 47 ms/s of driver CPU and 25 ms/s of
worker CPU with Dask's defaults, 9 and 5 ms/s with these. What they cost: the dashboard's
profile page is empty and its system plots are coarser, a blocked event loop is noticed
within a second instead of 20 ms, and a worker's memory limit is enforced within 1 s
instead of 0.1 s."""
DASHBOARD_ADDRESS: str = ":8787"
"""The local cluster's dashboard (the next free port when taken)."""
STOP_GRACE_S: float = 0.5
"""After a stop request, how long the local cluster's workers may take to leave before they
are killed (s). Dask's own close gives a worker 4 s to finish the cell it runs, a cell whose
row would not be kept; this keeps the command's exit within ocp.interrupts.STOP_LATENCY_S."""


class IgnoreSigint(WorkerPlugin):
    """Local workers ignore SIGINT: Ctrl-C in a terminal reaches the whole process group,
    and the sweep itself shuts its workers down (no traceback from each of them)."""

    name = "sweep-ignore-sigint"

    def setup(self, worker: Any) -> None:
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)


def start_local_cluster(workers: int, worker_deaths: int = CELL_WORKER_DEATHS) -> tuple[LocalCluster, Client]:
    """A LocalCluster of ``workers`` processes with one thread each (quiet logs, the
    settings of LOW_OVERHEAD_CONFIG), and its client; its workers ignore SIGINT; a cell is
    failed after ``worker_deaths`` deaths."""
    if isinstance(worker_deaths, bool) or not isinstance(worker_deaths, int) or worker_deaths < 1:
        raise ValueError(f"worker_deaths must be a positive integer, got {worker_deaths!r}")
    config = {
        **LOW_OVERHEAD_CONFIG,
        "distributed.scheduler.allowed-failures": worker_deaths - 1,
        # one cell per worker thread at a time: when a worker dies, the cells it held get a
        # strike towards "kills workers"; with nothing queued on it, only the running one does
        "distributed.scheduler.worker-saturation": WORKER_SATURATION,
    }
    with dask.config.set(config), warnings.catch_warnings():
        # a busy dashboard port moves to a free one; the sweep prints where
        warnings.filterwarnings("ignore", message="Port .* is already in use", category=UserWarning)
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            silence_logs=logging.CRITICAL,  # worker deaths and retries are reported by the sweep
            dashboard_address=DASHBOARD_ADDRESS,
        )
    client = Client(cluster)
    client.register_plugin(IgnoreSigint())
    return cluster, client


def stop_workers_now(cluster: LocalCluster, grace_s: float = STOP_GRACE_S) -> None:
    """Close the local cluster's workers at once (each gets ``grace_s``, then is killed), so
    that closing the cluster after a stop request does not wait for the cells they run."""

    async def close_all() -> None:
        await asyncio.gather(*(nanny.close(timeout=grace_s, reason="sweep-stopped") for nanny in list(cluster.workers.values())),
                             return_exceptions=True)

    cluster.sync(close_all)


def dashboard_note(client: Any) -> str:
    """Where the dashboard is (it needs bokeh, which is not a dependency of this package)."""
    link = getattr(client, "dashboard_link", None)
    if importlib.util.find_spec("bokeh") is None:
        return f"dashboard {link} needs bokeh (pip install bokeh)" if link else "no dashboard (pip install bokeh)"
    return f"dashboard {link}" if link else "no dashboard"


def execute_dask(client: Any, tasks: Sequence[CellTask], sink: RowSink, progress: CellCounts, log: Callable[[str], None]) -> None:
    """Submit one task per cell to ``client``'s cluster; each finished row goes to ``sink``
    as soon as it arrives (rows that finish together are passed together). A task whose
    workers died too often (KilledWorker) or that raised gives a failed row with the reason.
    On any exit the submitted tasks still pending are cancelled."""
    by_key = {f"sweep-cell-{t.key}": t for t in tasks}
    futures = [client.submit(run_cell, t, key=k, pure=False) for k, t in by_key.items()]
    ac = as_completed(futures, raise_errors=False)
    nthreads = client.nthreads()
    workers = set(nthreads)
    checked = time.monotonic()
    try:
        while not ac.is_empty():
            check_stop("the sweep")  # a stop request (the command's guard): within POLL_S
            batch = ac.next_batch(block=False) if ac.has_ready() else []
            if not batch:
                time.sleep(POLL_S)
                if time.monotonic() - checked < WORKER_CHECK_S:
                    continue
                nthreads, checked = client.nthreads(), time.monotonic()
                now = set(nthreads)
                for w in sorted(workers - now):
                    log(f"[{progress.name}] worker {w} left; its cells are run again elsewhere")
                workers = now
                progress.running = min(sum(nthreads.values()), len(futures) - progress.finished)
                progress.draw()
                continue
            rows = []
            for fut in batch:
                task = by_key[fut.key]
                if fut.status in ("lost", "pending"):  # its result died with a worker: computed again
                    ac.add(fut)
                    continue
                if fut.status == "finished":
                    try:
                        row = fut.result(timeout=RESULT_TIMEOUT_S)
                    except TimeoutError:  # lost meanwhile with its worker: wait for the new run
                        ac.add(fut)
                        continue
                elif fut.status == "error":
                    exc = fut.exception()
                    row = failed_row(task.key, " ".join(f"{type(exc).__name__}: {exc}".split()))
                else:  # cancelled: the cluster went away; no row, the cell stays missing
                    raise ClusterLost(f"cell {task.key} was {fut.status} by the cluster; re-run the sweep to finish it")
                rows.append((task, row))
                fut.release()
            if rows:
                progress.running = min(sum(nthreads.values()), len(futures) - progress.finished - len(rows))
                sink(rows)
    finally:
        pending = [f for f in futures if f.status == "pending"]
        if pending:
            client.cancel(pending)
