"""Tests of scenarios.gaits, the ``gaits`` command: its specifications, the files it writes,
its exit statuses and its stops.

Truths, and where they come from:
* bad input is one line and exit 2 (scenarios.exit_codes);
* the exit status follows what was asked for, a library of verified gaits: 0 with at least
  one verified gait, even when the reference gait is rejected (the summary says which and why);
* a 4-link swimmer's library is saved, and the figure that needs a 3-link swimmer (the shape
  loops in the (α1, α2) plane) is skipped with a note;
* a stop (SIGINT, SIGTERM, sent to the command's own process group) inside a gait solve or a
  verification ends the command with exit 130 within ocp.interrupts.STOP_LATENCY_S, the gaits
  finished before are saved in a library marked "interrupted", the gait in progress is not
  recorded at all (never "rejected" because of the signal), and no temporary folder is left.

The end-to-end runs use small specifications (N = 8–10 field intervals per cycle, one start,
200 mT: the heading locks within ~10 cycles) and take 10–20 s each on a loaded 2-core machine.
"""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path as FsPath

import pytest

from ocp.interrupts import STOP_LATENCY_S
from scenarios.__main__ import main as cli
from scenarios.exit_codes import EXIT_INTERRUPTED, EXIT_OK
from scenarios.gaits import GaitSpecError, load_spec, spec_from_dict
from scenarios.specs import SpecError

REPO = FsPath(__file__).resolve().parents[1]
"""The checkout whose code the subprocesses run."""
LINE_TIMEOUT_S = 240.0
"""Longest wait for a progress line of a subprocess (s): the sinusoid search and the first
solve take 10–30 s on a loaded machine."""
EXIT_TIMEOUT_S = 240.0
"""Longest wait for a whole run that is not stopped (s)."""
TINY = """
description = "two gaits for the stop tests"
hmax_mT = 200.0
multistart = false
[grid]
N = 10
[sinusoid]
betas_rad = [1.3]
periods_s = [4.5e-5]
[[gait]]
name = "fastest"
mode = "speed"
period_s = 4.5e-5
[[gait]]
name = "dir45"
mode = "speed"
direction_offset_rad = 0.785
period = "reference"
"""
"""A library of two gaits: the first verified in seconds, the second solved at once from it
(the first gait's NLP is built by then, so a signal right after its announcement lands in
Ipopt)."""
RULE = """
description = "a rejected reference and a verified gait"
hmax_mT = 200.0
multistart = false
[grid]
N = 10
[sinusoid]
betas_rad = [1.3]
periods_s = [4.5e-5]
[[gait]]
name = "back"
mode = "speed"
direction_rad = 4.04
period_s = 4.5e-5
[[gait]]
name = "fastest"
mode = "speed"
period_s = 4.5e-5
init = "sinusoid"
"""
"""The reference asks for progress opposite the stroke the sinusoid starts (measured: an
open-loop unstable optimum, its 20th cycle off by ~100 %), the second gait for the fastest
stroke at the same period (measured: verified)."""
FOUR_LINK = """
description = "a 4-link swimmer, one gait"
hmax_mT = 200.0
multistart = false
[swimmer]
magnetization_A_um2 = [1.6, 2.4, 3.2, 3.2]
stiffness_N_um = [8.3e-7, 8.3e-7, 8.3e-7]
rest_angles_rad = [0.0, 0.785, 0.0]
[grid]
N = 8
[sinusoid]
betas_rad = [1.3]
periods_s = [4.5e-5]
[[gait]]
name = "fastest"
mode = "speed"
direction_rad = 0.9
period_s = 4.5e-5
"""
"""The Table swimmer with a fourth link (the last segment's moment, a straight third joint)."""


# ---- specifications -----------------------------------------------------------------------------
def test_builtin_spec_loads() -> None:
    spec = load_spec("table")
    assert spec.hmax_mT == 50.0 and spec.entries[0]["name"] == "fastest" and spec.multistart
    assert spec.with_overrides(hmax_mT=200.0).library_name == "table_200mT"
    assert replace(spec, multistart=False).library_name == "table_50mT"


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"gait": [{"name": "a", "mode": "speed"}]}, "hmax_mT"),
        ({"hmax_mT": 50.0}, "gait"),
        ({"hmax_mT": 50.0, "gait": [{"name": "a", "mode": "speed", "speed": 3}]}, "speed"),
        ({"hmax_mT": 50.0, "gait": [{"name": "a", "mode": "speed", "direction_rad": 0, "direction_offset_rad": 0}]}, "not both"),
        ({"hmax_mT": 50.0, "gait": [{"name": "a", "mode": "speed", "init": "b"}]}, "init"),
        ({"hmax_mT": 50.0, "gait": [{"name": "a", "mode": "primitive"}]}, "g"),
        ({"hmax_mT": 50.0, "grid": {"N": 0}, "gait": [{"name": "a"}]}, "N"),
        ({"hmax_mT": 50.0, "bogus": 1, "gait": [{"name": "a"}]}, "bogus"),
        ({"hmax_mT": 50.0, "multistart": "yes", "gait": [{"name": "a"}]}, "multistart"),
    ],
)
def test_bad_spec_names_the_key(data: dict, match: str) -> None:
    with pytest.raises(GaitSpecError, match=match) as err:
        spec_from_dict("bad", data, "bad.toml")
    assert isinstance(err.value, SpecError)  # the one TOML helper's error class


# ---- bad input ----------------------------------------------------------------------------------
def test_cli_bad_input_is_one_line_and_exit_2(capsys) -> None:
    assert cli(["gaits", "--hmax", "-5"]) == 2
    assert cli(["gaits", "no_such_spec"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("error:") for line in err)


# ---- end to end ---------------------------------------------------------------------------------
def _library(out: FsPath, name: str) -> tuple[dict, dict]:
    folder = out / "gaits" / name
    return (json.loads((folder / "library.json").read_text()), json.loads((folder / "summary.json").read_text()))


def _hidden(out: FsPath) -> list[str]:
    """Every file or folder under ``out`` whose name starts with "." (the staging names)."""
    return [str(p) for p in out.rglob(".*")]


@pytest.mark.slow
def test_a_library_with_verified_gaits_exits_0_though_its_reference_is_rejected(tmp_path, capsys) -> None:
    spec = tmp_path / "rule.toml"
    spec.write_text(RULE)
    code = cli(["gaits", str(spec), "--out", str(tmp_path), "--no-gif", "--quiet"])
    err = capsys.readouterr().err
    lib, summary = _library(tmp_path, "rule_200mT")
    assert code == EXIT_OK, err
    assert [g["name"] for g in lib["gaits"]] == ["fastest"] and summary["verified"] == ["fastest"]
    assert [r["name"] for r in lib["meta"]["rejected"]] == ["back"]
    rejected = summary["rejected"][0]
    assert rejected["name"] == "back" and rejected["verdict"].startswith("unverified: from_start")
    assert "rejected back: unverified" in err  # and the command says so
    assert summary["status"] == "completed" and lib["meta"]["status"] == "completed"


@pytest.mark.slow
def test_a_four_link_library_is_saved_with_the_three_link_figures_skipped(tmp_path) -> None:
    spec = tmp_path / "four.toml"
    spec.write_text(FOUR_LINK)
    code = cli(["gaits", str(spec), "--out", str(tmp_path), "--no-gif", "--quiet"])
    lib, summary = _library(tmp_path, "four_200mT")
    folder = tmp_path / "gaits" / "four_200mT"
    assert code == EXIT_OK and [g["name"] for g in lib["gaits"]] == ["fastest"]
    assert len(lib["params"]["magnetization_A_um2"]) == 4
    assert [s["figure"] for s in summary["figures_skipped"]] == ["shape_loops.png"]
    assert "3-link" in summary["figures_skipped"][0]["reason"]
    assert not (folder / "shape_loops.png").exists() and (folder / "field_loop_fastest.png").exists()
    assert (folder / "fastest.csv").read_text().splitlines()[1].split(",")[4:7] == ["alpha1", "alpha2", "alpha3"]


# ---- stops --------------------------------------------------------------------------------------
def _start(spec: FsPath, out: FsPath) -> tuple[subprocess.Popen, queue.Queue]:
    """The command in its own process group, its output lines in a queue as they come."""
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "scenarios", "gaits", str(spec), "--out", str(out), "--no-gif"],
                            cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    lines: queue.Queue = queue.Queue()

    def pump() -> None:
        for line in proc.stdout:  # type: ignore[union-attr]
            lines.put(line)
        lines.put(None)

    threading.Thread(target=pump, daemon=True).start()
    return proc, lines


def _wait_for(proc: subprocess.Popen, lines: queue.Queue, text: str) -> list[str]:
    """The lines up to and including the first that contains ``text``."""
    seen: list[str] = []
    deadline = time.monotonic() + LINE_TIMEOUT_S
    while time.monotonic() < deadline:
        try:
            line = lines.get(timeout=1.0)
        except queue.Empty:
            continue
        if line is None:
            pytest.fail(f"the command ended (exit {proc.wait()}) before {text!r}:\n{''.join(seen)}")
        seen.append(line)
        if text in line:
            return seen
    proc.kill()
    pytest.fail(f"no line with {text!r} within {LINE_TIMEOUT_S} s:\n{''.join(seen)}")


def _stop(proc: subprocess.Popen, sig: signal.Signals) -> float:
    """Send ``sig`` to the command's process group; the seconds until it exits."""
    t0 = time.monotonic()
    os.killpg(proc.pid, sig)
    try:
        proc.wait(timeout=EXIT_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    return time.monotonic() - t0


@pytest.mark.slow
def test_sigint_during_a_gait_solve_saves_the_finished_gaits(tmp_path) -> None:
    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY)
    proc, lines = _start(spec, tmp_path)
    _wait_for(proc, lines, "dir45: solving")
    elapsed = _stop(proc, signal.SIGINT)
    print(f"SIGINT during the solve of dir45: exit {proc.returncode} after {elapsed:.2f} s")
    assert proc.returncode == EXIT_INTERRUPTED and elapsed <= STOP_LATENCY_S
    lib, summary = _library(tmp_path, "tiny_200mT")
    assert lib["meta"]["status"] == "interrupted" and summary["status"] == "interrupted"
    assert [g["name"] for g in lib["gaits"]] == ["fastest"]
    assert lib["meta"]["rejected"] == [] and summary["rejected"] == []  # dir45 is not "rejected": it was stopped
    assert summary["interrupted_during"] == "gait dir45"
    assert _hidden(tmp_path) == []


@pytest.mark.slow
def test_sigterm_during_a_verification_saves_what_exists(tmp_path) -> None:
    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY)
    proc, lines = _start(spec, tmp_path)
    _wait_for(proc, lines, "fastest: verifying")
    elapsed = _stop(proc, signal.SIGTERM)
    print(f"SIGTERM during the verification of fastest: exit {proc.returncode} after {elapsed:.2f} s")
    assert proc.returncode == EXIT_INTERRUPTED and elapsed <= STOP_LATENCY_S
    lib, summary = _library(tmp_path, "tiny_200mT")
    assert lib["meta"]["status"] == "interrupted" and lib["gaits"] == []
    assert lib["meta"]["rejected"] == [] and summary["rejected"] == []  # fastest is not "rejected": it was stopped
    assert lib["baseline"]["speed_um_per_s"] > 0  # what was computed (the baseline) is kept
    assert not (tmp_path / "gaits" / "tiny_200mT" / "rejected").exists()
    assert _hidden(tmp_path) == []
