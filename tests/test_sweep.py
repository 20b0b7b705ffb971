"""Sweeps (scenarios/sweep*.py): the spec, the local Dask cluster against a serial run, fault
tolerance, interruption and resumption, bad specs.

Truths: the serial run (this process, no Dask: a second execution path of the same cell
function) for the cluster's rows; closed forms for the expanded ranges; for resumption, the
rows written by the interrupted run, which must come back unchanged (not recomputed); for
fault tolerance, the set of cells of the spec (each exactly once) and files that parse; for
the gait cell kind, ocp.gait's solver called directly on the same problem, the committed gait
regression record of the same problem from another start, and the field bound.
"""

from __future__ import annotations

import math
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

from scenarios.__main__ import main
from scenarios.sweep import TABLE_CSV, TABLE_PARQUET, plan, run_sweep, spread_order, sweep_dir
from scenarios.sweep_cells import CELL_CODE_VERSION, CELL_FAILED, CELL_OK, KINDS, CellKind
from scenarios.sweep_spec import cell_key, load_spec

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


def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / f"{name}.toml"
    p.write_text(text, encoding="utf-8")
    return p


@pytest.fixture(scope="module")
def cluster_client():
    """A LocalCluster of 2 workers (a cell fails after 2 worker deaths, to keep the fault
    test short), shut down after the module."""
    from scenarios.sweep_dask import start_local_cluster

    cluster, client = start_local_cluster(2, worker_deaths=2)
    yield client
    client.close()
    cluster.close()


def _assert_whole(folder: Path) -> pd.DataFrame:
    """Both tables parse, hold the same rows, one per key; no partial file is left."""
    leftovers = [f.name for f in folder.iterdir() if f.name.startswith(".")]
    assert not leftovers, f"partial files left: {leftovers}"
    pq = pd.read_parquet(folder / TABLE_PARQUET)
    csv = pd.read_csv(folder / TABLE_CSV, dtype={"key": str})
    assert list(pq["key"]) == list(csv["key"])
    assert pq["key"].is_unique
    np.testing.assert_allclose(pq["wall_time_s"].to_numpy(float), csv["wall_time_s"].to_numpy(float), rtol=1e-15)
    return pq


# ---- the spec ------------------------------------------------------------------------------
def test_study_spec_expands_to_the_closed_form_grid():
    """The committed study: 34 angles (−170° … 170° by 10°, 0 excluded) × 4 scenarios."""
    spec = load_spec("alpha0")
    assert spec.bases == ("line", "circle", "complex", "rescue_line")
    (axis,) = spec.axes
    expected = [math.radians(10.0 * k) for k in range(-17, 18) if k != 0]
    assert len(axis.values) == 34
    np.testing.assert_allclose(axis.values, expected, rtol=0, atol=1e-15)
    assert len(spec.cells) == 136
    assert len({c.key for c in spec.cells}) == 136
    assert [c.key for c in load_spec("alpha0").cells] == [c.key for c in spec.cells]  # stable
    cell = spec.cells[0]
    assert cell.data["swimmer"]["rest_angles_rad"] == [0.0, expected[0]]
    kinds = tuple(k.name for k in spec.kinds)
    assert cell.key == cell_key(cell.base, cell.data, kinds, spec_version())
    assert cell.key != cell_key(cell.base, cell.data, kinds, spec_version() + ".post1")
    # cell code version 1 hashes as the keys did before it existed (the committed rows stay
    # valid): the SHA-256 of the canonical JSON without it, computed here; any other changes it
    import hashlib
    import json

    legacy = json.dumps({"base": cell.base, "data": cell.data, "kinds": list(kinds), "version": spec_version()},
                        sort_keys=True, separators=(",", ":"), allow_nan=False, ensure_ascii=True)
    assert CELL_CODE_VERSION == 1
    assert cell.key == hashlib.sha256(legacy.encode("utf-8")).hexdigest()[: len(cell.key)]
    assert cell.key != cell_key(cell.base, cell.data, kinds, spec_version(), code_version=2)


def spec_version() -> str:
    from scenarios.sweep_spec import package_version

    return package_version()


def test_ranges_num_log_and_dotted_keys(tmp_path):
    """num/log ranges against their closed forms; TOML dotted keys equal quoted ones."""
    p = _write(
        tmp_path,
        "r",
        'base = "line"\ncompute = ["kalman"]\n[axes]\nocp.hmax_mT = { start = 5, stop = 500, num = 3, spacing = "log" }\n'
        '"ocp.eps_um" = { start = 0.25, stop = 1.0, num = 4 }\n',
    )
    spec = load_spec(str(p))
    hmax, eps = spec.axes
    assert hmax.key == "ocp.hmax_mT" and eps.key == "ocp.eps_um"
    np.testing.assert_allclose(hmax.values, [5.0, 50.0, 500.0], rtol=1e-14)
    assert eps.values == (0.25, 0.5, 0.75, 1.0)
    assert len(spec.cells) == 12


def test_spread_order_is_a_permutation_whose_prefixes_cover_the_range():
    """Bit-reversal: the first 2^k of n = 2^m indices are the multiples of 2^(m−k)."""
    for n in (1, 2, 6, 7, 136):
        assert sorted(spread_order(n)) == list(range(n))
    order = spread_order(64)
    for k in range(7):
        assert sorted(order[: 2**k]) == list(range(0, 64, 64 // 2**k))


# ---- bad specs -------------------------------------------------------------------------------
BAD_SPECS = [
    ('base = "line"\n[axes]\n"ocp.foo" = [1, 2]\n', ["ocp.foo"]),
    ('base = "line"\n[axes]\n"ocp.eps_um" = []\n', ["ocp.eps_um", "empty"]),
    ('base = "line"\n[axes]\n"swimmer.alpha0_rad" = [0.5, 4.0]\n', ["swimmer.alpha0_rad", "4.0"]),
    ('base = "line"\n[axes]\n"ocp.eps_um" = [0.5, -1.0]\n', ["ocp.eps_um", "-1.0"]),
    ('base = "line"\n[axes]\n"ocp.N" = [10, 2.5]\n', ["ocp.N", "2.5"]),
    ('base = "line"\ncompute = ["ocp", "gate"]\n', ["gate"]),
    ('base = "lin"\n', ["lin"]),
    ('base = "line"\n[axes]\n"swimmer.alpha0_rad" = { start = 0.1, stop = 1.0, step = 0.4 }\n', ["swimmer.alpha0_rad", "step"]),
    ('base = "line"\n[axes]\n"ocp.N" = { start = 10, stop = 30, step = 10, unit = "deg" }\n', ["ocp.N", "unit"]),
]


@pytest.mark.parametrize("text,named", BAD_SPECS, ids=[n[0] for _, n in BAD_SPECS])
def test_bad_spec_exits_2_naming_key_and_value_before_any_cluster(tmp_path, monkeypatch, capsys, text, named):
    import distributed

    import scenarios.sweep_dask

    def no_cluster(*a, **k):
        raise AssertionError("a cluster was started for a bad spec")

    monkeypatch.setattr(scenarios.sweep_dask, "start_local_cluster", no_cluster)
    monkeypatch.setattr(distributed, "Client", no_cluster)
    p = _write(tmp_path, "bad", text)
    out = tmp_path / "out"
    assert main(["sweep", str(p), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for word in named:
        assert word in err, err
    assert not (out / "sweeps").exists()  # nothing written either


# ---- cluster = serial ------------------------------------------------------------------------
def test_local_cluster_rows_equal_the_serial_rows(tmp_path, cluster_client):
    spec = load_spec(str(_write(tmp_path, "tiny", TINY)))
    quiet = {"progress": False, "log": lambda s: None, "figures": False}
    serial = run_sweep(spec, tmp_path / "serial", serial=True, **quiet)
    # through the scheduler's address, as --scheduler does (the sweep opens its own client)
    cluster = run_sweep(spec, tmp_path / "cluster", scheduler=cluster_client.scheduler.address, **quiet)
    assert cluster.meta["executor"]["kind"] == "scheduler"
    assert serial.ran == cluster.ran == 6 and not serial.failed_keys and not cluster.failed_keys
    a = _assert_whole(serial.folder).set_index("key")
    b = _assert_whole(cluster.folder).set_index("key")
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
    from ocp.linear import kalman_sweep

    ks = kalman_sweep(np.array([0.4, 0.8, 1.6]))
    np.testing.assert_allclose(a["kalman.sigma2"], np.tile(ks.singular_values[:, 1], 2), rtol=1e-12, atol=0)
    # the axis columns say which cell each row is
    assert list(a["scenario"]) == ["line"] * 3 + ["rescue_line"] * 3
    np.testing.assert_array_equal(a["swimmer.alpha0_rad"], [0.4, 0.8, 1.6] * 2)
    # a re-run finds every row and runs nothing
    again = run_sweep(spec, tmp_path / "cluster", client=cluster_client, **quiet)
    assert again.ran == 0 and again.done_before == 6


def test_cell_that_kills_its_workers_is_recorded_failed(tmp_path, cluster_client):
    """A cell whose worker process dies every time it runs it is recorded as failed with
    Dask's reason after the allowed deaths; the other cells complete."""
    spec = load_spec(str(_write(tmp_path, "tiny", TINY)))
    victim = spec.cells[1]  # line, alpha0 = 0.8

    def die_on_victim(ctx):
        if ctx.data["swimmer"]["rest_angles_rad"][-1] == 0.8 and ctx.name == "line":
            os._exit(1)
        return {}

    spec = replace(spec, kinds=(KINDS["kalman"], CellKind("die", die_on_victim, ())))
    out = run_sweep(spec, tmp_path, client=cluster_client, progress=False, log=lambda s: None, figures=False)
    df = _assert_whole(out.folder).set_index("key")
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


def test_killing_a_worker_mid_cell_costs_only_that_cell(tmp_path, cluster_client):
    """SIGKILL to a worker's PID while the sweep runs (on the module's cluster: no second
    cluster to start): the sweep completes, each cell has exactly one row, the files parse."""
    spec = load_spec(str(_write(tmp_path, "slow", SLOW)))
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
    df = _assert_whole(out.folder)
    assert sorted(df["key"]) == sorted(c.key for c in spec.cells)  # each cell exactly once
    assert set(df["cell_status"]) == {CELL_OK}
    later = df[pd.to_datetime(df["finished_at"]) > killed["at"]]
    assert len(later) >= 1 and killed["pid"] not in set(later["worker_pid"])


def test_interrupt_then_resume_runs_only_the_missing_cells(tmp_path):
    spec_path = _write(tmp_path, "slow", SLOW)
    spec = load_spec(str(spec_path))
    folder = sweep_dir(tmp_path / "out", "slow")
    proc = _start(spec_path, tmp_path / "out", workers=1)  # one worker is enough to be busy
    _wait_for_first_row(proc, folder / TABLE_PARQUET)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=SUBPROCESS_TIMEOUT_S)
    assert proc.returncode == 130, stderr
    before = _assert_whole(folder)
    k = len(before)
    assert 1 <= k < len(spec.cells) and set(before["cell_status"]) == {CELL_OK}
    todo, kept = plan(spec, {r["key"]: r for r in before.to_dict("records")}, retry_failed=False)
    assert kept == k and len(todo) == len(spec.cells) - k
    # resume (in this process, serially: which cells run is decided before the executor)
    out = run_sweep(spec, tmp_path / "out", serial=True, progress=False, log=lambda s: None, figures=False)
    assert out.done_before == k and out.ran == len(spec.cells) - k
    after = _assert_whole(folder).set_index("key")
    assert list(after.index) == [c.key for c in spec.cells]
    for r in before.to_dict("records"):  # the interrupted run's rows are kept, not recomputed
        assert after.loc[r["key"], "finished_at"] == r["finished_at"]
        assert after.loc[r["key"], "worker_pid"] == r["worker_pid"]
    assert set(after.drop(index=before["key"])["worker"]) == {"serial"}


# ---- the gait kind ---------------------------------------------------------------------------
GAIT_HMAX_MT = 50.0
GAIT_N = 24
GAIT_BETA_RAD = 1.35
GAIT_PERIOD_S = 8.963855421686748e-05
"""A tiny gait cell: the bound, grid and fixed sinusoid of the gait regression record
(tests/regression/gaits_table.json), a one-point sinusoid search (its 3 x 3 refinement
included) and a single start: about 10 s of CPU."""
GAIT_TINY = f"""
base = "line"
compute = ["gait"]
[set]
"gait.hmax_mT" = {GAIT_HMAX_MT}
"gait.N" = {GAIT_N}
"gait.multistart" = false
"gait.sinusoid_betas_rad" = [{GAIT_BETA_RAD}]
"gait.sinusoid_periods_s" = [{GAIT_PERIOD_S}]
"""
GAIT_RESIM_RTOL = 100 * 1e-10
"""The cell's speed (from the first cycle of the 20-cycle verification re-simulation) against
the direct solve's (a one-cycle re-simulation of the same field): both CVODES at
models.simulate.DEFAULT_RTOL = 1e-10 per step; a cycle's few hundred steps bound the
difference at 100 times that."""
GAIT_REGRESSION_RTOL = 1e-4
"""The cell (start: the best sinusoid of its search) against the regression record (start:
the fixed sinusoid), the same problem from two starts: the free direction is settled to
FREE_DIRECTION_TOL_RAD = 0.01 rad at a stationary maximum of the speed, so the speed differs
by O(0.01²) relative."""
FIELD_BOUND_RTOL = 1e-6
"""|H| ≤ Hmax holds to Ipopt's constraint tolerance (1e-8 on |H/Hmax|², scaled): far below."""


def test_gait_cell_equals_the_gait_module_called_directly(tmp_path):
    """A gait cell's row against ocp.gait's GaitSolver on the same problem from the same
    start (a second path: the sinusoid search and the solve called directly), against the
    committed regression record of the same problem from another start, and the row's
    fields against their definitions and the field bound."""
    import json

    from models.swimmer import build_model
    from ocp.collocation import Grid
    from ocp.gait import CycleGuess, GaitProblem, GaitSolver
    from ocp.gait import best_sinusoid
    from scenarios.sweep_cells import GAIT_COLUMNS
    from scenarios.sweep_spec import context_of

    spec = load_spec(str(_write(tmp_path, "gait", GAIT_TINY)))
    (cell,) = spec.cells
    ctx = context_of(spec, cell)
    out = run_sweep(spec, tmp_path / "out", serial=True, progress=False, log=lambda s: None)
    (row,) = _assert_whole(out.folder).to_dict("records")  # the row as the table holds it
    assert row["cell_status"] == CELL_OK, row["error"]
    r = {c: row[f"gait.{c}"] for c in GAIT_COLUMNS}
    assert r["status"] == "Solve_Succeeded" and bool(r["success"])
    assert bool(r["verified"]) and not r["verdict"]  # an empty verdict: nothing disagreed
    assert r["intervals"] == GAIT_N and r["bound_mT"] == GAIT_HMAX_MT
    assert r["iterations"] > 0 and r["iterations"] == int(r["iterations"])
    assert 0 < r["cpu_time_s"] <= row["cpu_time_s"] and r["wall_time_s"] > 0
    # the direct path: the Table swimmer (line has no [swimmer] table), the same search and problem
    params = ctx.scenario.params
    model = build_model(params)
    tau = params.scales.time_s
    base = best_sinusoid(model, GAIT_HMAX_MT, [GAIT_BETA_RAD], [GAIT_PERIOD_S / tau]).best
    solver = GaitSolver(model, GAIT_HMAX_MT, Grid(N=GAIT_N))  # the table spec's grid: [grid] N only
    g = solver.solve(GaitProblem(params, GAIT_HMAX_MT, mode="speed", name="fastest"),
                     CycleGuess.from_sinusoid(base, GAIT_N, params), verify=False)
    assert g.status == r["status"] and g.stats["iterations"] == r["iterations"]
    np.testing.assert_allclose(r["speed_um_per_s"], g.speed_um_per_s, rtol=GAIT_RESIM_RTOL)
    np.testing.assert_allclose(r["period_s"], g.period_s, rtol=GAIT_RESIM_RTOL)
    np.testing.assert_allclose(r["energy_per_distance_mT2_s_per_um"], g.energy_per_distance_mT2_s_per_um, rtol=GAIT_RESIM_RTOL)
    np.testing.assert_allclose(r["sinusoid_speed_um_per_s"], base.speed_um_per_s, rtol=1e-12)
    # the committed record of the same problem (fixed sinusoid start, scenarios.regression)
    record = json.loads((Path(__file__).parent / "regression" / "gaits_table.json").read_text())
    assert record["N"] == GAIT_N and record["hmax_mT"] == GAIT_HMAX_MT
    np.testing.assert_allclose(r["speed_um_per_s"], record["gaits"]["fastest"]["speed_um_per_s"], rtol=GAIT_REGRESSION_RTOL)
    # definitions: the ratio to the baseline; energy per cycle / period = speed x energy per
    # distance is the mean |H|², at most Hmax²; the peak field within the bound
    np.testing.assert_allclose(r["speed_ratio"], r["speed_um_per_s"] / r["sinusoid_speed_um_per_s"], rtol=1e-15)
    assert r["speed_um_per_s"] * r["energy_per_distance_mT2_s_per_um"] <= GAIT_HMAX_MT**2 * (1 + FIELD_BOUND_RTOL)
    assert r["max_field_mT"] <= GAIT_HMAX_MT * (1 + FIELD_BOUND_RTOL)
    assert r["min_D"] >= GaitProblem(params, GAIT_HMAX_MT).delta


BAD_GAIT_SPECS = [
    ('base = "line"\ncompute = ["gait"]\n[axes]\n"gait.hmax_mT" = [50.0, -5.0]\n', ["gait.hmax_mT", "-5.0"]),
    ('base = "line"\ncompute = ["gait"]\n[set]\n"gait.hmax_mT" = 50.0\n"gait.hmx" = 1\n', ["gait.hmx"]),
    ('base = "line"\ncompute = ["gait"]\n[set]\n"gait.hmax_mT" = 50.0\n[axes]\n"gait.N" = [24, 0]\n', ["gait.N", "0"]),
    ('base = "line"\ncompute = ["gait"]\n[set]\n"gait.N" = 24\n', ["gait.hmax_mT", "required"]),
    ('base = "line"\ncompute = ["gait"]\n[set]\n"gait.hmax_mT" = 50.0\n"gait.speed_um_per_s" = 1.0\n', ["gait.speed_um_per_s", "column"]),
    ('base = "line"\ncompute = ["gait"]\n[set]\n"gait.hmax_mT" = 50.0\n"gait.spec" = "tabel"\n', ["gait.spec", "tabel"]),
    ('base = "line"\ncompute = ["gait"]\n[set]\n"gait.hmax_mT" = 50.0\n[figure]\nx = "gait.N"\nlines = "a"\n', ["[figure]", "'gait.N' is not an axis"]),
]


@pytest.mark.parametrize("text,named", BAD_GAIT_SPECS, ids=[n[0] for _, n in BAD_GAIT_SPECS])
def test_bad_gait_spec_exits_2_naming_key(tmp_path, monkeypatch, capsys, text, named):
    test_bad_spec_exits_2_naming_key_and_value_before_any_cluster(tmp_path, monkeypatch, capsys, text, named)
