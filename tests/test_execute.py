"""The execution study on the command line (scenarios/execute.py).

Truths used: the command's contract: bad input exits 2 naming the bad value before any work;
Ctrl-C (SIGINT to the whole process group, as a terminal sends it, workers included) or
SIGTERM exits 130 within ocp.interrupts.STOP_LATENCY_S with no traceback, the draws finished so
far saved marked "interrupted" and nothing hidden left, and the next run computes only the
missing draws (the rows kept are the interrupted run's, byte for byte); the one verdict for the
plan's check (a plan the verdict calls unverified is tabled as such).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path as FsPath

import pytest

from ocp.control.study import StudySettings
from ocp.interrupts import STOP_LATENCY_S
from scenarios.exit_codes import EXIT_INTERRUPTED, EXIT_OK
from scenarios.execute import run_scenario, write_readme

SUBPROCESS_TIMEOUT_S: float = 300.0
"""Generous bound on one study subprocess (a few seconds of solves and draws when unloaded)."""
CIRCLE_100_TAU_TOML: str = """
description = "a 1 um circle in 100 tau for the study's tests: a draw takes most of a second"
T_s = 1.5e-3
theta0_rad = 0.0

[path]
type = "Circle"
radius_um = 1.0
period_s = 1.5e-3
heading_rad = -1.5707963268
counterclockwise = true

[ocp]
mode = "tube"
eps_um = 0.5
N = 10
"""
"""The study's test scenario: its plan solves in about a second, a draw takes ~0.7 s."""


def _hidden(root: FsPath) -> list[str]:
    return [str(p) for p in root.rglob(".*")]


def _start(args: list[str]) -> subprocess.Popen:
    """The command in its own process group (a terminal's Ctrl-C reaches the whole group)."""
    return subprocess.Popen([sys.executable, "-m", "scenarios", "execute", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, "MPLBACKEND": "Agg"}, start_new_session=True)


def _signal_on(proc: subprocess.Popen, marker: str, signum: int) -> tuple[float, int, str, str]:
    """Send ``signum`` to the process group on the first stdout line containing ``marker``;
    (seconds from the signal to the exit, exit status, stdout, stderr)."""
    assert proc.stdout is not None
    seen = []
    try:
        for line in proc.stdout:
            seen.append(line)
            if marker in line:
                t0 = time.monotonic()
                os.killpg(proc.pid, signum)
                break
        else:
            raise AssertionError(f"no line with {marker!r} in: {''.join(seen)}")
        out, err = proc.communicate(timeout=SUBPROCESS_TIMEOUT_S)
        return time.monotonic() - t0, proc.returncode, "".join(seen) + out, err
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


def test_execute_command_rejects_bad_input(capsys):
    """Bad input is exit status 2 and one line naming the bad value, before any work."""
    from scenarios.__main__ import main

    assert main(["execute", "no_such_scenario", "--draws", "1"]) == 2
    assert "no_such_scenario" in capsys.readouterr().err
    assert main(["execute", "circle", "--methods", "open_loop,bogus", "--draws", "1"]) == 2
    assert "bogus" in capsys.readouterr().err
    assert main(["execute", "circle", "--mismatch", "120", "--draws", "1"]) == 2
    assert "mismatch_pct" in capsys.readouterr().err


@pytest.mark.slow
def test_sigint_during_the_draws_exits_130_and_the_rerun_runs_only_the_missing_draws(scenario_file):
    toml = scenario_file(CIRCLE_100_TAU_TOML, "circ.toml")
    out = toml.parent / "out"
    args = [str(toml), "--draws", "2", "--workers", "1", "--methods", "open_loop,tvlqr", "--out", str(out)]
    latency, rc, stdout, err = _signal_on(_start(args), "open_loop: 1/2 draws", signal.SIGINT)
    assert rc == EXIT_INTERRUPTED, (stdout, err)
    assert latency <= STOP_LATENCY_S, latency
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    folder = out / "execution" / "circ"
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["interrupted_during"] == "the open_loop draws"
    assert summary["draws_per_method"] == {"open_loop": 1}
    before = (folder / "draws.csv").read_text().splitlines()
    assert len(before) == 3 and before[0].startswith("# field held per row")  # comment, header, one row
    assert not _hidden(out)
    # the re-run: only the missing draws
    proc = _start(args)
    stdout, err = proc.communicate(timeout=SUBPROCESS_TIMEOUT_S)
    assert proc.returncode == EXIT_OK, err
    assert "open_loop: 1 draws kept from the interrupted run, 1 to run" in stdout
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["resumed_draws"] == {"open_loop": 1}
    assert summary["draws_per_method"] == {"open_loop": 2, "tvlqr": 2}
    after = (folder / "draws.csv").read_text().splitlines()
    assert after[2] == before[2]  # the kept row, byte for byte
    assert [line.split(",")[1:3] for line in after[2:]] == [["open_loop", "0"], ["open_loop", "1"], ["tvlqr", "0"], ["tvlqr", "1"]]
    assert not _hidden(out)


@pytest.mark.slow
def test_sigterm_during_the_plan_solve_exits_130_within_the_promise(scenario_file):
    """N = 80 from rest: Ipopt runs for seconds after its first progress line."""
    toml = scenario_file(CIRCLE_100_TAU_TOML.replace("N = 10\n", 'N = 80\ninit = "rest"\n'), "circ.toml")
    out = toml.parent / "out"
    latency, rc, stdout, err = _signal_on(_start([str(toml), "--draws", "2", "--out", str(out)]), "plan: Ipopt iteration", signal.SIGTERM)
    assert rc == EXIT_INTERRUPTED, (stdout, err)
    assert "interrupted during the plan" in err and "Traceback" not in err, (stdout, err)
    assert latency <= STOP_LATENCY_S, latency
    summary = json.loads((out / "execution" / "circ" / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["interrupted_during"] == "the plan"
    assert sorted(p.name for p in (out / "execution" / "circ").iterdir()) == ["summary.json"]
    assert not _hidden(out)


@pytest.mark.slow
def test_the_study_reports_an_unverified_plan_as_such(scenario_file, short_circle_toml, tmp_path):
    """The short circle with a verdict tolerance of 1e-7 um: its plan is unverified by the
    verdict, and the study's summary and table say so (with the verdict's reason)."""
    toml = scenario_file(short_circle_toml.replace("N = 6\n", "N = 6\nresim_tol_um = 1e-7\n"), "strict.toml")
    res = run_scenario(str(toml), tmp_path / "out", StudySettings(draws=1, methods=("open_loop",), workers=1), log=None)
    plan = res.summary["plan"]
    assert plan["verified"] is False and plan["verdict"].startswith("unverified: re-simulation leaves the plan")
    table = write_readme(tmp_path / "out").read_text()
    row = next(line for line in table.splitlines() if line.startswith("| [strict]"))
    assert "| unverified |" in row
