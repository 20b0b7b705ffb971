"""Running sweeps (scenarios/sweep/run.py, scenarios/sweep/dask.py): the local Dask cluster
against a serial run, fault tolerance, interruption and resumption.

Truths: the serial run (this process, no Dask: a second execution path of the same cell
function) for the cluster's rows; for resumption, the rows written by the interrupted run,
which must come back unchanged (not recomputed); for fault tolerance, the set of cells of the
spec (each exactly once) and files that parse; the controllability study's Kalman sweep for
the kalman column; the bit-reversal's closed form for the submission order.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from scenarios.sweep import CELL_FAILED, CELL_OK, KINDS, TABLE_PARQUET, CellKind, load_spec, plan, run_sweep, spread_order, sweep_dir

OBJECTIVE_RTOL = 1e-9
"""Serial and cluster objectives must agree to this (the sweep's determinism requirement).
Both runs solve the same NLP from the same data; the only difference is the BLAS thread
count (Dask starts its workers with OPENBLAS_NUM_THREADS=1), which moves the explicit
method's warm start by ~1e-11 relative (the integrator's roundoff) and can change Ipopt's
iteration count by one, not the optimum beyond roundoff."""
EXPLICIT_RTOL = 1e-8
"""Explicit energies serial vs cluster: the explicit integrator's relative tolerance
(ExplicitOptions.rtol) bounds what a change of roundoff can move."""
SUBPROCESS_TIMEOUT_S = 240.0
"""Upper bound on one command-line sweep of the tests (a loaded 2-core machine)."""

TINY = """
base = ["line", "rescue_line"]
compute = ["explicit", "ocp", "kalman"]
[set]
"ocp.N" = 10
[axes]
"swimmer.alpha0_rad" = [0.4, 0.8, 1.6]
"""
"""Six cells of about a second each (N = 10)."""

SLOW = """
base = "line"
compute = ["ocp"]
[set]
"ocp.N" = 30
[axes]
"swimmer.alpha0_rad" = [0.6, 0.7, 0.8]
"""
"""Three cells of about 2 s of CPU each (N = 30; the explicit warm start and two verdicts
included): long enough to be killed or interrupted in (the kill and the interrupt follow a
finished row by milliseconds), few enough to keep the tests short. Three is the fewest that
leaves a cell queued behind the two running ones when the first row appears."""


@pytest.fixture(scope="module")
def cluster_client():
    """A LocalCluster of 2 workers (a cell fails after 2 worker deaths, to keep the fault
    test short), shut down after the module."""
    from scenarios.sweep.dask import start_local_cluster

    cluster, client = start_local_cluster(2, worker_deaths=2)
    yield client
    client.close()
    cluster.close()


def test_spread_order_is_a_permutation_whose_prefixes_cover_the_range():
    """Bit-reversal: the first 2^k of n = 2^m indices are the multiples of 2^(m−k)."""
    for n in (1, 2, 6, 7, 136):
        assert sorted(spread_order(n)) == list(range(n))
    order = spread_order(64)
    for k in range(7):
        assert sorted(order[: 2**k]) == list(range(0, 64, 64 // 2**k))


# ---- cluster = serial ------------------------------------------------------------------------
def test_local_cluster_rows_equal_the_serial_rows(tmp_path, sweep_file, whole_table, cluster_client):
    spec = load_spec(str(sweep_file("tiny", TINY)))
    quiet = {"progress": False, "log": lambda s: None, "figures": False}
    serial = run_sweep(spec, tmp_path / "serial", serial=True, **quiet)
    # through the scheduler's address, as --scheduler does (the sweep opens its own client)
    cluster = run_sweep(spec, tmp_path / "cluster", scheduler=cluster_client.scheduler.address, **quiet)
    assert cluster.meta["executor"]["kind"] == "scheduler"
    assert serial.ran == cluster.ran == 6 and not serial.failed_keys and not cluster.failed_keys
    a = whole_table(serial.folder).set_index("key")
    b = whole_table(cluster.folder).set_index("key")
    assert list(a.index) == list(b.index) == [c.key for c in spec.cells]
    assert set(a["worker"]) == {"serial"} and all(w.startswith("tcp://") for w in b["worker"])
    for col in ("ocp.status", "ocp.success", "explicit.status", "kalman.rank", "cell_status"):
        assert list(a[col]) == list(b[col]), col
    np.testing.assert_allclose(b["ocp.objective"], a["ocp.objective"], rtol=OBJECTIVE_RTOL, atol=0)
    np.testing.assert_allclose(b["ocp.energy_mT2_s"], a["ocp.energy_mT2_s"], rtol=OBJECTIVE_RTOL, atol=0)
    np.testing.assert_allclose(b["explicit.energy_mT2_s"], a["explicit.energy_mT2_s"], rtol=EXPLICIT_RTOL, atol=0)
    np.testing.assert_allclose(b["kalman.sigma2"], a["kalman.sigma2"], rtol=1e-12, atol=0)
    # the kalman column is the controllability module's σ₂ (kalman_sweep builds its own
    # swimmer from the Table for each α0; the scenarios use the Table swimmer)
    from ocp.controllability import kalman_sweep

    ks = kalman_sweep(np.array([0.4, 0.8, 1.6]))
    np.testing.assert_allclose(a["kalman.sigma2"], np.tile(ks.singular_values[:, 1], 2), rtol=1e-12, atol=0)
    # the axis columns say which cell each row is
    assert list(a["scenario"]) == ["line"] * 3 + ["rescue_line"] * 3
    np.testing.assert_array_equal(a["swimmer.alpha0_rad"], [0.4, 0.8, 1.6] * 2)
    # a re-run finds every row and runs nothing
    again = run_sweep(spec, tmp_path / "cluster", client=cluster_client, **quiet)
    assert again.ran == 0 and again.done_before == 6


def test_cell_that_kills_its_workers_is_recorded_failed(tmp_path, sweep_file, whole_table, cluster_client):
    """A cell whose worker process dies every time it runs it is recorded as failed with
    Dask's reason after the allowed deaths; the other cells complete."""
    spec = load_spec(str(sweep_file("tiny", TINY)))
    victim = spec.cells[1]  # line, alpha0 = 0.8

    def die_on_victim(ctx):
        if ctx.data["swimmer"]["rest_angles_rad"][-1] == 0.8 and ctx.name == "line":
            os._exit(1)
        return {}

    spec = replace(spec, kinds=(KINDS["kalman"], CellKind("die", die_on_victim, ())))
    out = run_sweep(spec, tmp_path, client=cluster_client, progress=False, log=lambda s: None, figures=False)
    df = whole_table(out.folder).set_index("key")
    assert out.failed_keys == [victim.key]
    assert df.loc[victim.key, "cell_status"] == CELL_FAILED
    assert "KilledWorker" in df.loc[victim.key, "error"] and "died" in df.loc[victim.key, "error"]
    others = df.drop(index=victim.key)
    assert len(others) == 5 and set(others["cell_status"]) == {CELL_OK}
    rows = {k: {"cell_status": v} for k, v in df["cell_status"].items()}
    assert plan(spec, rows, retry_failed=False) == ([], 6)
    assert plan(spec, rows, retry_failed=True) == ([victim.index], 5)


# ---- fault tolerance; the command line: interrupt and resume -------------------------------
def _start(spec: Path, out: Path, workers: int) -> subprocess.Popen:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    cmd = [sys.executable, "-m", "scenarios", "sweep", str(spec), "--out", str(out), "--workers", str(workers)]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def _wait_for_first_row(proc: subprocess.Popen, table: Path) -> pd.DataFrame:
    t0 = time.monotonic()
    while time.monotonic() - t0 < SUBPROCESS_TIMEOUT_S:
        if proc.poll() is not None:
            raise AssertionError(f"the sweep ended early: {proc.communicate()}")
        if table.exists():
            return pd.read_parquet(table)
        time.sleep(0.05)
    proc.kill()
    raise AssertionError("no row appeared")


def test_killing_a_worker_mid_cell_costs_only_that_cell(tmp_path, sweep_file, whole_table, cluster_client):
    """SIGKILL to a worker's PID while the sweep runs (on the module's cluster: no second
    cluster to start): the sweep completes, each cell has exactly one row, the files parse."""
    spec = load_spec(str(sweep_file("slow", SLOW)))
    table = sweep_dir(tmp_path / "out", "slow") / TABLE_PARQUET
    killed: dict[str, object] = {}

    def kill_after_first_row() -> None:
        # the worker that just finished a cell got the next one within a scheduler round
        # trip (milliseconds; the cells last seconds): kill it mid-cell
        t0 = time.monotonic()
        while time.monotonic() - t0 < SUBPROCESS_TIMEOUT_S and not table.exists():
            time.sleep(0.02)
        if table.exists():
            killed["pid"] = int(pd.read_parquet(table)["worker_pid"].iloc[0])
            os.kill(killed["pid"], signal.SIGKILL)
            killed["at"] = pd.Timestamp.now(tz="UTC")

    killer = threading.Thread(target=kill_after_first_row, daemon=True)
    killer.start()
    lines: list[str] = []
    out = run_sweep(spec, tmp_path / "out", client=cluster_client, progress=False, log=lines.append, figures=False)
    killer.join(timeout=SUBPROCESS_TIMEOUT_S)
    assert "pid" in killed, "no row appeared"
    assert not out.interrupted and out.ran == len(spec.cells) and not out.failed_keys
    assert any(re.search(r"worker tcp://\S+ left", line) for line in lines), lines
    df = whole_table(out.folder)
    assert sorted(df["key"]) == sorted(c.key for c in spec.cells)  # each cell exactly once
    assert set(df["cell_status"]) == {CELL_OK}
    later = df[pd.to_datetime(df["finished_at"]) > killed["at"]]
    assert len(later) >= 1 and killed["pid"] not in set(later["worker_pid"])


def test_interrupt_then_resume_runs_only_the_missing_cells(tmp_path, sweep_file, whole_table):
    spec_path = sweep_file("slow", SLOW)
    spec = load_spec(str(spec_path))
    folder = sweep_dir(tmp_path / "out", "slow")
    proc = _start(spec_path, tmp_path / "out", workers=1)  # one worker is enough to be busy
    _wait_for_first_row(proc, folder / TABLE_PARQUET)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=SUBPROCESS_TIMEOUT_S)
    assert proc.returncode == 130, stderr
    before = whole_table(folder)
    k = len(before)
    assert 1 <= k < len(spec.cells) and set(before["cell_status"]) == {CELL_OK}
    todo, kept = plan(spec, {r["key"]: r for r in before.to_dict("records")}, retry_failed=False)
    assert kept == k and len(todo) == len(spec.cells) - k
    # resume (in this process, serially: which cells run is decided before the executor)
    out = run_sweep(spec, tmp_path / "out", serial=True, progress=False, log=lambda s: None, figures=False)
    assert out.done_before == k and out.ran == len(spec.cells) - k
    after = whole_table(folder).set_index("key")
    assert list(after.index) == [c.key for c in spec.cells]
    for r in before.to_dict("records"):  # the interrupted run's rows are kept, not recomputed
        assert after.loc[r["key"], "finished_at"] == r["finished_at"]
        assert after.loc[r["key"], "worker_pid"] == r["worker_pid"]
    assert set(after.drop(index=before["key"])["worker"]) == {"serial"}
