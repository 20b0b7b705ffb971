"""Long moves through the command line (scenarios/longrange/run.py and the planner behind it).

The gait library and its stroke family are the committed ones of results/ (no test pays for a
gait optimisation or a family fit). Truths:

* end to end on a short move: the re-simulated trajectory in longrange.csv stays within ε of
  the path, measured here by a second code path (brute force against a dense sampling of the
  path), its field obeys the bound, and a re-simulation here reproduces it;
* the move's verdict record (ocp.verdict.Verdict, kind "move") in summary.json reads back as
  the record saved with the Solution, and carries the figures summary.json states;
* regression values of the short move (tests/regression/longrange_short.json);
* stop means stop: SIGINT and SIGTERM to the command's process group during the planning and
  the correction end it with exit 130 within the promised 5 s (ocp.interrupts.STOP_LATENCY_S),
  what was computed saved and marked interrupted, nothing hidden left.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path as FsPath

import numpy as np
import pandas as pd
import pytest

from models.simulate import simulate
from models.swimmer import build_model
from ocp.files import to_json
from ocp.interrupts import STOP_LATENCY_S
from ocp.solution import Solution
from ocp.verdict import Verdict
from scenarios.__main__ import main as cli
from scenarios.exit_codes import EXIT_INTERRUPTED
from scenarios.longrange import get, load_family
from scenarios.longrange import regression as longrange_regression
from scenarios.regression import OBJECTIVE_RTOL

ROOT = FsPath(__file__).resolve().parents[1]
SHORT = ROOT / "tests" / "data" / "longrange_short.toml"
ITERATION_BAND: float = 0.1
"""The plan's Ipopt iterations may differ by this fraction (at least 3), as in
tests/test_regression.py: MUMPS's pivoting on another CPU can move a line search."""
FINAL_ENERGY_RTOL: float = 1e-4
"""The final field is the plan's, re-planned in the windows where the re-simulated swimmer is
off the plan (none on the short move as committed: the final energy equals the plan's);
a re-plan starts from a CVODES state (rtol 1e-10) and is solved to Ipopt's tol 1e-8, and
whether a window is re-planned depends on a threshold test, so differences of the plan at
OBJECTIVE_RTOL can pass through; 1e-4 leaves that room and still catches any change of the
loop."""
DISTANCE_TOL_UM: float = 1e-3
"""The re-simulated largest distance to the path (um): the same chain of windows, 1e-4 of
the ~3 um measured."""


@pytest.fixture(scope="module")
def short():
    return get(str(SHORT))


@pytest.fixture(scope="module")
def family(short):
    fam, info = load_family(short, ROOT / "results", build_model(short.base.params), log=lambda _s: None)
    assert info["family_source"] != "fitted", "the committed family.json of the scenarios' library is missing"
    return fam


def test_cli_bad_option_for_long_move(capsys):
    """An option of the collocation on a long-range scenario: exit 2 and one line."""
    assert cli(["solve", str(SHORT), "--N", "40", "--out", "/tmp/unused"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--N" in err[0]


@pytest.fixture(scope="module")
def short_run(tmp_path_factory, family):
    out = tmp_path_factory.mktemp("longrange")
    code = cli(["solve", str(SHORT), "--out", str(out), "--no-gif", "--quiet"])
    return code, out / "longrange_short"


def _brute_distance(path, T, pts, n=200001):
    """Distance of each point to the path sampled at n times (a second code path to
    Curve.distance: no polyline, no k-d tree)."""
    P = path.sample(np.linspace(0.0, T, n))
    out = np.empty(len(pts))
    for i in range(0, len(pts), 256):
        q = pts[i : i + 256]
        out[i : i + 256] = np.sqrt(np.min(np.sum((q[:, None, :] - P[None, :, :]) ** 2, axis=2), axis=1))
    return out


def test_short_move_end_to_end(short_run, short):
    """The short move is followed: its saved re-simulation stays within ε of the path at every
    sample and ends within ε of the end (by brute force here), under the bound, with D ≥ δ."""
    code, folder = short_run
    assert code == 0
    summary = json.loads((folder / "summary.json").read_text())
    lr = summary["methods"]["longrange"]
    assert lr["status"] == "followed" and lr["verified"]
    assert summary["methods"]["explicit"]["status"] != "completed"  # exact tracking stops early, on record
    lines = (folder / "longrange.csv").read_text().splitlines()
    assert lines[0].startswith("# field held per row: Hx,Hy (lab frame)")  # the file says which columns are held per row
    header = lines[1]
    assert header == "t,x,y,theta,alpha1,alpha2,H_par,H_perp,Hx,Hy"
    data = np.loadtxt(folder / "longrange.csv", delimiter=",", skiprows=2)
    # the readers of the product and pandas skip the comment line
    assert np.array_equal(pd.read_csv(folder / "longrange.csv", comment="#").to_numpy(), data)
    saved = Solution.load(folder / "longrange")
    assert np.array_equal(saved.t, data[:, 0]) and np.array_equal(saved.Z, data[:, 1:6])
    path, T, eps = short.base.path, short.base.T_s, short.settings.eps_um
    d = _brute_distance(path, T, data[:, 1:3])
    # brute-force sampling is coarser than the curve's polyline by at most half a sample
    # spacing: the two distances agree to that
    spacing = path.length(T) / 200000
    assert np.max(d) <= eps + spacing
    assert abs(np.max(d) - lr["max_distance_um"]) <= spacing
    end = path.sample(np.array([T]))[0]
    assert np.linalg.norm(data[-1, 1:3] - end) <= eps
    H = np.linalg.norm(data[:-1, 8:10], axis=1)
    assert np.max(H) <= short.settings.hmax_mT * (1 + 1e-9)
    # the body-frame columns are the lab rows rotated by -theta at the row's time
    c, s = np.cos(data[:, 3]), np.sin(data[:, 3])
    assert np.allclose(c * data[:, 6] - s * data[:, 7], data[:, 8], atol=1e-8)
    # the re-simulation of the saved field, here, from the saved start: the same trajectory
    # (CVODES at rtol 1e-10, a short move of modest open-loop growth)
    model = build_model(short.base.params)
    res = simulate(model, data[0, 1:6], data[:, 0], data[:-1, 8:10], frame="lab", kind="pwc")
    assert res.success
    assert np.max(np.linalg.norm(res.Z[:, 0:2] - data[:, 1:3], axis=1)) < 1e-6 * path.length(T) * max(1.0, lr.get("heading_growth_measured") or 1.0)
    assert lr["min_D"] >= short.settings.delta


def test_short_move_regression(short_run):
    """The short move's figures against tests/regression/longrange_short.json (written by
    `make regression-update` through scenarios/longrange/regression.py, the planner called
    directly; recomputed here through the command line). The verdict, the cycles and the
    plan's Ipopt status exactly; the plan's iterations within ITERATION_BAND; the plan's
    energy to OBJECTIVE_RTOL (Ipopt's tol 1e-8 on the scaled problem); the final field's
    energy to FINAL_ENERGY_RTOL and the re-simulated distance to DISTANCE_TOL_UM."""
    code, folder = short_run
    ref = longrange_regression.stored()
    assert ref is not None, "tests/regression/longrange_short.json missing: run `make regression-update`"
    new = longrange_regression.record_of(json.loads((folder / "summary.json").read_text())["methods"]["longrange"])
    for k in ("status", "cycles", "plan_status"):
        assert new[k] == ref[k], k
    assert abs(new["plan_iterations"] - ref["plan_iterations"]) <= max(3, math.ceil(ITERATION_BAND * ref["plan_iterations"]))
    assert math.isclose(new["plan_energy_mT2_s"], ref["plan_energy_mT2_s"], rel_tol=OBJECTIVE_RTOL)
    assert math.isclose(new["energy_mT2_s"], ref["energy_mT2_s"], rel_tol=FINAL_ENERGY_RTOL)
    assert abs(new["max_distance_um"] - ref["max_distance_um"]) <= DISTANCE_TOL_UM


def test_move_verdict_round_trips_through_summary(short_run, short):
    """summary.json's methods.longrange carries the move's verdict record (kind "move", state
    "followed"), which reads back (Verdict.from_dict) as the record saved with the Solution in
    longrange.json, and whose figures are those summary.json states: the tube, the largest
    distance and when, the end's miss, the path's end as the target."""
    code, folder = short_run
    assert code == 0
    lr = json.loads((folder / "summary.json").read_text())["methods"]["longrange"]
    record = Verdict.from_dict(lr["judgement"])
    assert json.loads(to_json(record.to_dict())) == lr["judgement"]  # a fixed point of the round trip (NaN written as null)
    saved = Solution.load(folder / "longrange").judgement
    assert saved is not None and to_json(saved.to_dict()) == to_json(record.to_dict())
    assert record.kind == "move" and record.state == "followed" and record.verified and record.failed_check == ""
    assert lr["status"] == "followed" and lr["verified"] and lr["verdict"] == record.verdict == "verified"
    assert record.tube_um == short.settings.eps_um
    assert record.path_distance_um == lr["max_distance_um"] and record.end_miss_um == lr["end_distance_um"]
    end = short.base.path.sample(np.array([short.base.T_s]))[0]
    assert np.allclose(record.target_um, end, atol=1e-9)
    assert record.details["min_D"] == lr["min_D"] and record.details["delta"] == short.settings.delta


# ---- stop means stop ---------------------------------------------------------------------------
SLOW_IPOPT_S: float = 0.3
"""Sleep per Ipopt iteration in the planning case: the short move's plan takes 17 iterations,
~0.3 s in all, too short to be hit reliably by a signal sent on its first progress line;
slowed, it lasts ~5 s (the sleep is in the iteration callback, where Ipopt asks whether to stop)."""
SLOW_IPOPT = f"""
import sys, time
from ocp import nlp
_eval = nlp.IterationCallback.eval
def _slow(self, arg):
    time.sleep({SLOW_IPOPT_S})
    return _eval(self, arg)
nlp.IterationCallback.eval = _slow
from scenarios.__main__ import main
sys.exit(main(sys.argv[1:]))
"""
SLOW_RESIM_S: float = 0.3
"""Sleep before each call of the final verification in that case, cut into calls of
SLOW_RESIM_CHUNK intervals: the short move's verification takes well under a second with the
compiled propagator, too short to be hit by a signal sent on its first progress line; slowed,
it lasts ~10 s (the stop is honoured between the calls, as in a long move's verification)."""
SLOW_RESIM_CHUNK: int = 200
"""Field intervals per verification call in that case (5 cycles of the short move)."""
SLOW_RESIM = f"""
import sys, time
from ocp.longrange import verify
verify.RESIM_CHUNK_INTERVALS = {SLOW_RESIM_CHUNK}
_resim = verify.resimulate_fields
def _slow(*args, **kwargs):
    time.sleep({SLOW_RESIM_S})
    return _resim(*args, **kwargs)
verify.resimulate_fields = _slow
from scenarios.__main__ import main
sys.exit(main(sys.argv[1:]))
"""
PLAIN = "import sys\nfrom scenarios.__main__ import main\nsys.exit(main(sys.argv[1:]))\n"
PHASES: dict[str, tuple[str, str]] = {
    "planning": ("cycle-scale plan: Ipopt iteration 0", SLOW_IPOPT),
    "correction": ("correction: ", PLAIN),
    "verification": ("verification: the final field re-simulated: ", SLOW_RESIM),
}
"""Per phase: the progress line on which the signal is sent, and the program run."""
RUN_TIMEOUT_S: float = 600.0


def _hidden(root: FsPath) -> list[str]:
    return [str(p) for p in root.rglob(".*")]


def _stopped_run(out: FsPath, signum: int, phase: str) -> tuple[int, str, float]:
    """Run `solve` on the short move in its own process group, send ``signum`` to the group on
    the phase's progress line; (exit status, stderr, seconds from the signal to the exit)."""
    line, program = PHASES[phase]
    proc = subprocess.Popen([sys.executable, "-u", "-c", program, "solve", str(SHORT), "--out", str(out), "--no-gif"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            env={**os.environ, "MPLBACKEND": "Agg"})
    sent = None
    try:
        assert proc.stdout is not None
        for text in proc.stdout:
            if line in text:
                os.killpg(proc.pid, signum)
                sent = time.monotonic()
                break
        _, err = proc.communicate(timeout=RUN_TIMEOUT_S)
        done = time.monotonic()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert sent is not None, f"the run ended before its {phase} line: {proc.returncode}"
    return proc.returncode, err, done - sent


@pytest.mark.slow
@pytest.mark.parametrize("signum, phase", [(signal.SIGINT, "planning"), (signal.SIGTERM, "planning"),
                                           (signal.SIGINT, "correction"), (signal.SIGTERM, "correction"),
                                           (signal.SIGTERM, "verification")])
def test_a_stop_signal_stops_the_long_move(tmp_path, signum, phase):
    """Ctrl-C or SIGTERM during the long move: exit 130 within STOP_LATENCY_S of the signal,
    no traceback; summary.json says interrupted during the phase, with the explicit method's
    results and the family saved; after the plan, the plan is saved; nothing hidden left."""
    out = tmp_path / "out"
    code, err, seconds = _stopped_run(out, signum, phase)
    assert code == EXIT_INTERRUPTED, err
    assert seconds < STOP_LATENCY_S, seconds
    assert "Traceback" not in err and "interrupted" in err
    folder = out / "longrange_short"
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["interrupted_during"] == phase
    lr = summary["methods"]["longrange"]
    assert lr["status"] == "interrupted" and lr["interrupted_during"] == phase and not lr["verified"]
    assert summary["methods"]["explicit"]["status"] and (folder / "explicit.csv").is_file() and (folder / "family.json").is_file()
    assert not (folder / "longrange.csv").exists()  # no move was presented as a result
    partial = json.loads((folder / "longrange_interrupted.json").read_text())
    if phase == "planning":
        assert "nominal_controls" not in partial  # the plan's iterate is not used
    else:
        assert len(partial["nominal_controls"]) == lr["cycles"] == partial["cycles"]
    assert not _hidden(out)
