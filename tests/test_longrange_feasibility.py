"""Is a long move possible? (ocp/longrange/feasibility.py, its use by the planner and the
scenario layer's library lookup).

The gait libraries and stroke families are the committed ones of results/ (no test pays for a
gait optimisation or a family fit). Truths: the speeds of the libraries' gaits as
results/gaits/*/library.json records them (measured by the gait module's own re-simulation),
the path's length and horizon of the scenario, and the number of cycles floor(T/P) the
planner's fixed-T mode uses, recomputed here. Each case fails before any optimisation.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path as FsPath

import pytest

from models.swimmer import build_model
from ocp.gait import GaitLibrary
from ocp.longrange import LongRangeInfeasible, LongRangeSettings, plan_long_move, straight_strokes
from ocp.longrange.feasibility import fastest_within
from ocp.paths import Line
from scenarios.__main__ import main as cli
from scenarios.exit_codes import EXIT_BAD_INPUT
from scenarios.longrange import get, load_family

ROOT = FsPath(__file__).resolve().parents[1]
SHORT = ROOT / "tests" / "data" / "longrange_short.toml"
LIB_50 = ROOT / "results" / "gaits" / "steering_50mT"
LONG_LINE = ROOT / "scenarios" / "data" / "longrange" / "long_line.toml"
FAIL_FAST_S: float = 60.0
"""An impossible move fails within this (s): before any optimisation (the explicit method,
loading the committed family and the libraries take seconds)."""
SMALL_BOUND_MT: float = 20.0
"""The bound of the issue's case: the long line (834 um/s) under 20 mT with the 50 mT library."""


@pytest.fixture(scope="module")
def short():
    return get(str(SHORT))


@pytest.fixture(scope="module")
def model(short):
    return build_model(short.base.params)


@pytest.fixture(scope="module")
def family(short, model):
    fam, info = load_family(short, ROOT / "results", model, log=lambda _s: None)
    assert info["family_source"] != "fitted", "the committed family.json of the scenarios' library is missing"
    return fam


def _library_json(folder: FsPath) -> dict:
    return json.loads((folder / "library.json").read_text())


def _fastest_straight_recorded(folder: FsPath) -> tuple[str, float]:
    """The fastest verified gait whose problem asked no turn, as library.json records it."""
    gaits = [g for g in _library_json(folder)["gaits"] if g["verified"] and g["problem"].get("turn_rad") == 0.0]
    best = max(gaits, key=lambda g: g["speed_um_per_s"])
    return best["name"], best["speed_um_per_s"]


def test_too_small_bound_is_a_clear_infeasibility(family):
    """A bound far too small for the horizon: LongRangeInfeasible, naming the mean speed the
    path needs and the largest the family allows, before any optimisation."""
    sc = family.params.scales
    T = 30 * family.period * sc.time_s
    path = Line(start_um=(0.0, 0.0), direction_rad=0.0, speed_um_per_s=20.0 / T)
    with pytest.raises(LongRangeInfeasible) as info:
        plan_long_move(family, path, T, LongRangeSettings(eps_um=3.0, hmax_mT=0.05 * family.hmax_mT))
    msg = str(info.value)
    assert "needs a mean speed of" in msg and "mT would be needed" in msg
    f = info.value.figures
    assert f["speed_needed_um_per_s"] > f["speed_max_um_per_s"]
    assert math.isclose(f["speed_needed_um_per_s"], 20.0 / (30 * family.period * sc.time_s), rel_tol=1e-9)


def test_strokes_of_a_library_are_its_verified_straight_gaits():
    """straight_strokes: the verified gaits that asked no turn, fastest first, with the speed
    and field library.json records; under a smaller bound than their field, none qualifies."""
    strokes = straight_strokes(GaitLibrary.load(LIB_50), LIB_50.name)
    name, speed = _fastest_straight_recorded(LIB_50)
    assert strokes and strokes[0].gait == name and math.isclose(strokes[0].speed_um_per_s, speed, rel_tol=1e-12)
    assert all(s.library == LIB_50.name and s.hmax_mT == 50.0 for s in strokes)
    assert fastest_within(strokes, 50.0) == strokes[0]
    assert fastest_within(strokes, SMALL_BOUND_MT) is None


def test_faster_than_the_fastest_verified_straight_stroke_fails_in_seconds(family):
    """Under the library's own bound, a line that needs more than its fastest verified
    straight stroke: LongRangeInfeasible before any optimisation, with the speed needed, the
    speed available and the horizon that would do (the family's turning cycles, faster than
    the straight stroke, are not counted: they cannot be repeated along a line)."""
    strokes = straight_strokes(GaitLibrary.load(LIB_50), LIB_50.name)
    _, v_straight = _fastest_straight_recorded(LIB_50)
    P = family.period * family.params.scales.time_s
    K = 100
    T = K * P
    length = 1.25 * v_straight * T  # a quarter faster than the straight stroke
    path = Line(start_um=(0.0, 0.0), direction_rad=0.0, speed_um_per_s=length / T)
    t0 = time.perf_counter()
    with pytest.raises(LongRangeInfeasible) as info:
        plan_long_move(family, path, T, LongRangeSettings(eps_um=6.0, hmax_mT=50.0), strokes=strokes)
    assert time.perf_counter() - t0 < FAIL_FAST_S
    msg, f = str(info.value), info.value.figures
    assert math.isclose(f["speed_needed_um_per_s"], length / T, rel_tol=1e-6)
    assert math.isclose(f["speed_available_um_per_s"], v_straight, rel_tol=1e-12)
    assert f"needs a mean speed of {length / T:.4g} um/s" in msg
    assert f"the fastest verified stroke under 50 mT makes {v_straight:.4g} um/s" in msg
    assert f"T >= {path.length(T) / v_straight:.4g} s" in msg


def _issue_case(tmp_path: FsPath) -> FsPath:
    """The long line (100 um in 0.12 s) with the 50 mT library named by its folder and a 20 mT bound."""
    text = LONG_LINE.read_text().replace('library = "steering"', f'library = "{LIB_50}"')
    text = text.replace("hmax_mT = 50.0\neps_um = 6.0", f"hmax_mT = {SMALL_BOUND_MT}\neps_um = 6.0")
    assert f'library = "{LIB_50}"' in text and f"hmax_mT = {SMALL_BOUND_MT}" in text
    path = tmp_path / "long_line_20mT.toml"
    path.write_text(text)
    return path


def _needed(lib: FsPath, length_um: float, T_s: float) -> float:
    """The planner's speed needed: the length over the floor(T/P) cycles' time."""
    P = _library_json(lib)["gaits"][0]["period_s"]
    K = math.floor(T_s / P * (1 + 1e-12))
    return length_um / (K * P)


def test_a_larger_bound_library_is_not_used_under_a_smaller_bound(tmp_path, capsys):
    """The issue's case through the command line: the 10 body-length line under 20 mT with the
    50 mT steering library fails in seconds (not after minutes of planning and correction,
    "not followed"): exit 2, one line naming the speed needed, the speed available under 20 mT
    (none of the libraries at hand has a verified stroke within 20 mT), the bound that would
    do with its library and the command that builds a library for 20 mT; summary.json says
    "infeasible" with the figures."""
    scenario = _issue_case(tmp_path)
    out = tmp_path / "out"
    t0 = time.perf_counter()
    code = cli(["solve", str(scenario), "--out", str(out), "--no-gif", "--quiet"])
    assert time.perf_counter() - t0 < FAIL_FAST_S
    err = capsys.readouterr().err.strip().splitlines()
    assert code == EXIT_BAD_INPUT and len(err) == 1, err
    v_need = _needed(LIB_50, 100.0, 0.12)
    name, v50 = _fastest_straight_recorded(LIB_50)
    msg = err[0]
    assert f"needs a mean speed of {v_need:.4g} um/s" in msg
    assert f"the fastest verified stroke under {SMALL_BOUND_MT:g} mT makes 0 um/s" in msg
    assert f"built for |H| <= 50 mT and is not used under {SMALL_BOUND_MT:g} mT" in msg
    assert f"Hmax >= 50 mT ({LIB_50.name}'s {name!r} makes {v50:.4g} um/s)" in msg
    assert f"python -m scenarios gaits steering --hmax {SMALL_BOUND_MT:g}" in msg
    summary = json.loads((out / scenario.stem / "summary.json").read_text())
    lr = summary["methods"]["longrange"]
    assert summary["status"] == "infeasible" and lr["reason"] in msg
    assert math.isclose(lr["speed_needed_um_per_s"], v_need, rel_tol=1e-9) and lr["speed_available_um_per_s"] == 0.0


def test_no_library_for_the_bound_names_the_speeds_and_the_command(tmp_path, capsys):
    """`--hmax 20` on the long line (library "steering", none built for 20 mT): exit 2 before
    any computation, the folder looked for, the speed needed (length over T), the libraries
    of the specification at hand that would do, and the command that builds one for 20 mT."""
    code = cli(["solve", "long_line", "--hmax", f"{SMALL_BOUND_MT:g}", "--out", str(tmp_path), "--no-gif", "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == EXIT_BAD_INPUT and len(err) == 1, err
    msg = err[0]
    name, v50 = _fastest_straight_recorded(LIB_50)
    assert "no gait library 'steering_20mT' under" in msg and str(ROOT / "results" / "gaits") in msg
    assert f"needs a mean speed of {100.0 / 0.12:.4g} um/s" in msg
    assert f"Hmax >= 50 mT ({LIB_50.name}'s {name!r} makes {v50:.4g} um/s)" in msg
    assert "build a library for 20 mT with: python -m scenarios gaits steering --hmax 20" in msg
    assert not any(tmp_path.iterdir())
