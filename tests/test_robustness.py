"""Bad input, solver failure and interruption: clear errors, nothing lost.

The reference for each check is the documented contract:

* bad input at a public boundary is a ValueError naming the field and the value
  (command line: exit status 2 and one line, no traceback);
* an Ipopt failure is reported with Ipopt's status and the hint of
  ``ocp.solver.FAILURE_HINTS``, the last iterate is saved with its status, the command
  exits with 1 and says so on one line, and it is never counted as success;
* Ctrl-C (SIGINT) or SIGTERM stops a solve or a sweep, what exists is saved with status
  "interrupted", the command exits with 130, and no file is ever half-written.

Input validation of each module's own values lives with that module's tests (test_model,
test_paths, test_ocp, test_collocation; scenario files and the command line in
test_scenarios); here are the boundaries between modules (user-written paths, solve's
arguments) and the fuzzing.

Statuses are produced by problems built to trigger them (the argument why each one must
fail is next to it); Restoration_Failed could not be produced on purpose (see its test).
"""

from __future__ import annotations

import itertools
import json
import math
import os
import signal
import subprocess
import sys
import warnings
from dataclasses import replace
from pathlib import Path as FsPath
from typing import Any

import casadi as ca
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from models.params import AlignedRestWarning, SwimmerParams
from models.swimmer import build_model
from ocp import files
from ocp.collocation import Grid
from ocp.explicit import track
from ocp.paths import Circle, Line, Path, Spline, Wavy
from ocp.problem import Problem
from ocp.solution import Solution
from ocp.solver import (
    ACCEPTED_STATUSES,
    FAILURE_HINTS,
    INTERRUPTED_STATUS,
    IpoptOptions,
    failure_hint,
    Outcome,
    ipopt_outcome,
    solve,
)
from scenarios import runner
from scenarios.__main__ import EXIT_INTERRUPTED, EXIT_SOLVER_FAILED, main
from scenarios.registry import Scenario, load_file

LINE_T_S = 1.4939759036144582e-3
"""Horizon of the 'line' scenario: 100 τ (s)."""
LINE = Line((0.0, 0.0), math.pi / 2, 3346.774193548386)
"""The 'line' scenario's path: 5 μm across the body in 100 τ."""
ABSURD_FIELD_MT = 1e160
"""A field whose square overflows a double once divided by H₀ ≈ 519 mT: (1e160/519)² ≈ 4e314."""
TINY_HMAX_MT = 1e-3
"""A field bound 5 orders of magnitude below the 70 mT exact tracking needs on 'line'."""

def _hidden_entries(root: FsPath) -> list[str]:
    """Temporary/partial files or folders (every one the runner makes starts with '.')."""
    return [str(p) for p in root.rglob(".*")]


def _paper() -> SwimmerParams:
    return SwimmerParams.paper()


def _sigint_self(info: dict[str, float]) -> None:
    """A progress callback that presses Ctrl-C at the first iteration."""
    os.kill(os.getpid(), signal.SIGINT)


# ---- 1. Solver failure: statuses, hints, saved iterate, exit status 1 ----------------------
@pytest.mark.parametrize(
    "status", ["Infeasible_Problem_Detected", "Maximum_Iterations_Exceeded", "Restoration_Failed", "Invalid_Number_Detected"]
)
def test_failure_statuses_have_specific_hints_and_never_succeed(status: str) -> None:
    out = ipopt_outcome(status)
    assert out.success is False and out.status == status and out.return_status == status
    assert out.hint == FAILURE_HINTS[status] == failure_hint(status)
    assert len(out.hint) > 20 and "\n" not in out.hint
    # each hint is its own sentence, not a shared fallback
    others = {FAILURE_HINTS[s] for s in FAILURE_HINTS if s != status}
    assert out.hint not in others


def test_accepted_and_interrupted_outcomes() -> None:
    for status in ACCEPTED_STATUSES:
        assert ipopt_outcome(status) == Outcome(status, status, True, False, "")
    # a solve stopped by Ctrl-C is never a success, even if Ipopt had just converged
    out = ipopt_outcome("Solve_Succeeded", interrupted=True)
    assert out.status == INTERRUPTED_STATUS and out.success is False and out.return_status == "Solve_Succeeded"
    assert "Ctrl-C" in out.hint


def test_restoration_failed_status_goes_through_the_hint_table() -> None:
    # Restoration_Failed could not be produced on purpose (neither on the swimmer problem nor
    # on ~20 small CasADi NLPs: degenerate constraints, complementarity, wrong derivatives,
    # start_with_resto with capped restoration iterations: all gave other statuses). What
    # solve() does with it is the same table look-up as for the statuses produced below:
    # ipopt_outcome(status) -> stats. An unknown status gets the generic hint, not nothing.
    out = ipopt_outcome("Restoration_Failed")
    assert "feasible point" in out.hint and out.success is False
    assert failure_hint("Some_Future_Status")  # generic, non-empty


def test_max_iter_reported_saved_and_exit_one(
    tmp_path: FsPath, scenario_file, capsys: pytest.CaptureFixture[str]
) -> None:
    # One Ipopt iteration from the explicit guess cannot reach tol 1e-8 (the converged run
    # takes 12): Maximum_Iterations_Exceeded by construction.
    toml = scenario_file()
    code = main(["solve", str(toml), "--max-iter", "1", "--out", str(tmp_path / "out"), "--quiet", "--no-gif"])
    assert code == EXIT_SOLVER_FAILED
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "Maximum_Iterations_Exceeded" in err[0] and FAILURE_HINTS["Maximum_Iterations_Exceeded"] in err[0]
    folder = tmp_path / "out" / "case"
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["status"] == "ocp_failed"
    ocp = summary["methods"]["ocp"]
    assert ocp["status"] == "Maximum_Iterations_Exceeded" and ocp["success"] is False
    assert ocp["hint"].startswith(FAILURE_HINTS["Maximum_Iterations_Exceeded"]) and ocp["iterations"] == 1
    assert ocp["verdict"] == "solver failed: Maximum_Iterations_Exceeded" and ocp["verified"] is False
    # every start was tried (each stops after one iteration), the requested one is reported
    assert [a["init"] for a in ocp["attempts"]] == ["explicit", "rest", "cascade"]
    assert all(a["status"] == "Maximum_Iterations_Exceeded" for a in ocp["attempts"])
    # the last iterate is saved under a name that says what it is, never as a plan
    assert not (folder / "ocp.csv").exists() and not (folder / "ocp_resim.csv").exists()
    last = Solution.load(folder / "ocp_failed")
    assert last.status == "Maximum_Iterations_Exceeded" and not last.success and not last.verified
    assert last.t.size == 6 * 2 + 1  # N = 6 intervals, 2 elements each
    assert not _hidden_entries(tmp_path / "out")


def test_infeasible_reported() -> None:
    # Exact tracking of 5 μm in 100 τ with |H| <= 1e-3 mT: at rest the swimmer moves only
    # through H (F0 = 0 at rest), and the explicit method needs ~70 mT on this path, so a
    # bound 7e4 times smaller cannot be met; Ipopt must say infeasible (or fail), not succeed.
    sol = solve(Problem(_paper(), LINE, LINE_T_S, mode="exact", hmax_mT=TINY_HMAX_MT), Grid(N=3))
    assert sol.status == "Infeasible_Problem_Detected"
    assert not sol.success and not sol.verified and sol.verdict == "solver failed: Infeasible_Problem_Detected"
    assert sol.stats["hint"].startswith(FAILURE_HINTS["Infeasible_Problem_Detected"])
    # the hint gives the field exact tracking needs on this path (the explicit method,
    # computed here independently), a number to set --hmax from
    ex = track(_paper(), LINE, LINE_T_S)
    assert ex.status == "completed"
    assert f"max|H| = {ex.max_field_mT:.4g} mT" in sol.stats["hint"] and f"--hmax {math.ceil(ex.max_field_mT)}" in sol.stats["hint"]


def test_invalid_number_reported_and_not_resimulated() -> None:
    # A warm start whose field is 1e160 mT: the energy term (H/H0)^2 overflows to inf at
    # the initial point, which Ipopt reports as Invalid_Number_Detected.
    p = _paper()
    z = np.array([p.rest_state(0.0, 0.0, 0.0)] * 2)
    absurd = Solution(method="guess", params=p, t=np.array([0.0, LINE_T_S]), Z=z,
                      H=np.full((2, 2), ABSURD_FIELD_MT), D=np.full(2, 3.6), status="guess", success=False)
    sol = solve(Problem(p, LINE, LINE_T_S, mode="tube", eps_um=0.5), Grid(N=3), init=absurd)
    assert sol.status == "Invalid_Number_Detected" and not sol.success
    assert sol.stats["hint"] == FAILURE_HINTS["Invalid_Number_Detected"]
    assert sol.stats["resim_status"].startswith("skipped")


# ---- 2. Interruption ---------------------------------------------------------------------
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_stop_signal_subprocess_solve_saves_interrupted_and_exits_130(tmp_path: FsPath, signum: int) -> None:
    # N = 80 from rest: Ipopt needs ~15 iterations (~1.5 s) after the first progress line,
    # so the signal sent on that line arrives while Ipopt runs. SIGTERM (what `timeout`
    # sends) behaves as Ctrl-C does.
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "scenarios", "solve", "line", "--N", "80", "--init", "rest", "--out", str(out), "--no-gif"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={**os.environ, "MPLBACKEND": "Agg"},
    )
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            if line.startswith("iter"):
                proc.send_signal(signum)
                break
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == EXIT_INTERRUPTED, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1 and "interrupted" in err
    summary = json.loads((out / "line" / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["interrupted_during"] == "optimal control"
    ocp = summary["methods"]["ocp"]
    assert ocp["status"] == INTERRUPTED_STATUS and ocp["return_status"] == "User_Requested_Stop"
    assert ocp["success"] is False
    assert summary["methods"]["explicit"]["status"] == "completed"
    last = Solution.load(out / "line" / "ocp_interrupted")
    assert last.status == INTERRUPTED_STATUS and last.t.size == 80 * 2 + 1
    assert not _hidden_entries(out)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_stop_signal_in_process_stops_ipopt_and_restores_handlers(signum: int) -> None:
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

    def press(info: dict[str, float]) -> None:  # the signal at the first iteration
        os.kill(os.getpid(), signum)

    sol = solve(Problem(_paper(), LINE, LINE_T_S, mode="tube", eps_um=0.5), Grid(N=10), progress=press)
    assert {s: signal.getsignal(s) for s in before} == before
    assert sol.status == INTERRUPTED_STATUS and not sol.success
    assert sol.stats["return_status"] == "User_Requested_Stop" and sol.stats["interrupted"] is True
    # the stop is requested at the first iteration (Ipopt's count is the iterations done)
    assert sol.stats["iterations"] <= 1
    assert sol.stats["resim_status"] == "skipped: interrupted"


def test_sigint_during_compare_sweep_saves_rows_and_exits_130(
    tmp_path: FsPath, scenario_file, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    calls: list[int] = []
    real_solve = runner.solve

    def second_solve_interrupted(*args: Any, **kwargs: Any) -> Solution:
        calls.append(1)
        if len(calls) == 2:
            kwargs["progress"] = _sigint_self
        return real_solve(*args, **kwargs)

    monkeypatch.setattr(runner, "solve", second_solve_interrupted)
    toml = scenario_file()
    out = tmp_path / "out"
    assert main(["compare", str(toml), "--out", str(out), "--quiet"]) == EXIT_INTERRUPTED
    assert len(calls) == 2  # the sweep stopped at the interrupted run
    table = json.loads((out / "case" / "compare" / "comparison.json").read_text())
    assert table["status"] == "interrupted"
    assert list(table["rows"]) == ["explicit", "exact", "penalty"]
    assert table["rows"]["penalty"]["status"] == INTERRUPTED_STATUS
    assert table["rows"]["exact"]["status"] in ACCEPTED_STATUSES
    assert not _hidden_entries(out)
    assert "interrupted" in capsys.readouterr().err


def test_ctrl_c_in_explicit_method_saves_interrupted_summary(
    tmp_path: FsPath, scenario_file, monkeypatch: pytest.MonkeyPatch
) -> None:
    def interrupted_track(*args: Any, **kwargs: Any) -> Solution:
        raise KeyboardInterrupt

    monkeypatch.setattr(Scenario, "explicit_solution", interrupted_track)
    out = tmp_path / "out"
    assert main(["solve", str(scenario_file()), "--out", str(out), "--quiet", "--no-gif"]) == EXIT_INTERRUPTED
    summary = json.loads((out / "case" / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["interrupted_during"] == "explicit method"
    assert summary["methods"] == {}
    assert sorted(p.name for p in (out / "case").iterdir()) == ["summary.json"]
    assert not _hidden_entries(out)


def test_ctrl_c_while_writing_a_figure_leaves_no_partial_file(
    tmp_path: FsPath, scenario_file, monkeypatch: pytest.MonkeyPatch
) -> None:
    def half_written_gif(sol: Solution, path: str, **kw: Any) -> Any:
        with open(path, "wb") as fh:
            fh.write(b"GIF89a")  # a truncated file, then Ctrl-C
        raise KeyboardInterrupt

    monkeypatch.setattr(runner.plots, "animate", half_written_gif)
    out = tmp_path / "out"
    res = runner.solve_scenario(load_file(scenario_file()), out, progress=False, gif=True, log=lambda *a: None)
    assert res.interrupted
    folder = out / "case"
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["interrupted_during"] == "figures"
    assert not (folder / "swimmer.gif").exists()
    assert not _hidden_entries(out)
    # what was written before the interruption is whole: the PNG figures decode
    import matplotlib.image as mpimg

    for png in ("snapshots.png", "timeseries_explicit.png", "timeseries_ocp.png"):
        assert mpimg.imread(folder / png).ndim == 3
    plan = Solution.load(folder / "ocp")
    assert plan.status in ACCEPTED_STATUSES and plan.verified and plan.resim is not None


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_commit_finishes_the_swap_before_raising_ctrl_c(
    tmp_path: FsPath, monkeypatch: pytest.MonkeyPatch, signum: int
) -> None:
    final = tmp_path / "res"
    final.mkdir()
    (final / "old.txt").write_text("previous results")
    stage = files.StagedFolder(final)
    (stage.dir / "new.txt").write_text("new results")
    os.chmod(stage.dir / "new.txt", 0o600)  # as atomic_write_text's temporary files are
    real_replace = os.replace
    pressed: list[int] = []

    def replace_with_ctrl_c(src: Any, dst: Any) -> None:
        if not pressed:  # Ctrl-C (or SIGTERM) between the two renames of the swap
            pressed.append(1)
            os.kill(os.getpid(), signum)
        real_replace(src, dst)

    monkeypatch.setattr(files.os, "replace", replace_with_ctrl_c)
    with pytest.raises(KeyboardInterrupt):
        stage.commit()
    assert pressed
    assert sorted(p.name for p in final.iterdir()) == ["new.txt"]
    assert not _hidden_entries(tmp_path)
    # published readable as the umask allows (temporary files are created owner-only)
    mask = files.process_umask()
    assert (final / "new.txt").stat().st_mode & 0o777 == 0o666 & ~mask


def test_crash_keeps_previous_results(tmp_path: FsPath, scenario_file, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "out"
    (out / "case").mkdir(parents=True)
    (out / "case" / "summary.json").write_text('{"status": "completed"}')

    def crashing_solve(*args: Any, **kwargs: Any) -> Solution:
        raise RuntimeError("solver crashed")

    monkeypatch.setattr(runner, "solve", crashing_solve)
    with pytest.raises(RuntimeError):
        runner.solve_scenario(load_file(scenario_file()), out, progress=False, gif=False, log=lambda *a: None)
    assert json.loads((out / "case" / "summary.json").read_text()) == {"status": "completed"}
    assert sorted(p.name for p in (out / "case").iterdir()) == ["summary.json"]
    assert not _hidden_entries(out)


# ---- 3. Bad input at every boundary --------------------------------------------------------
class _ListPath(Path):
    def position(self, t: Any) -> Any:
        return [t, t]


class _NonePath(Path):
    def position(self, t: Any) -> Any:
        return None


class _RaisingPath(Path):
    def position(self, t: Any) -> Any:
        raise RuntimeError("boom")


class _MathSinPath(Path):
    """math.sin of a CasADi symbol is NaN, silently."""

    def position(self, t: Any) -> Any:
        return ca.vertcat(math.sin(t), 0.0)


class _SqrtPath(Path):
    """Not C¹ at 0: infinite velocity."""

    def position(self, t: Any) -> Any:
        return ca.vertcat(10.0 * ca.sqrt(t), 0.0)


class _ThreeD(Path):
    def position(self, t: Any) -> Any:
        return ca.vertcat(t, t, t)


def _tube(**kw: Any) -> Problem:
    return Problem(_paper(), kw.pop("path", LINE), kw.pop("T_s", LINE_T_S), **{"mode": "tube", "eps_um": 0.5, **kw})


def _solve_small(**kw: Any) -> Solution:
    return solve(_tube(), Grid(N=3), **kw)


BAD_API = [
    ("position list", lambda: _tube(path=_ListPath()), "list"),
    ("position None", lambda: _tube(path=_NonePath()), "NoneType"),
    ("position raises", lambda: _tube(path=_RaisingPath()), "boom"),
    ("position math.sin", lambda: _tube(path=_MathSinPath()), "not finite"),
    ("velocity inf", lambda: _tube(path=_SqrtPath()), "inf"),
    ("position 3-vector", lambda: _tube(path=_ThreeD()), "2 components"),
    ("path a function", lambda: Problem(_paper(), lambda t: (t, t), LINE_T_S), "path"),
    ("params a dict", lambda: Problem({"length_um": 10.0}, LINE, LINE_T_S), "params"),
    ("problem a dict", lambda: solve({"mode": "tube"}), "problem"),
    ("grid a dict", lambda: solve(_tube(), {"N": 3}), "grid"),
    ("ipopt None", lambda: _solve_small(ipopt=None), "ipopt"),
    ("max_iter -1", lambda: _solve_small(ipopt=replace(IpoptOptions(), max_iter=-1)), "max_iter"),
    ("max_iter 2.5", lambda: _solve_small(ipopt=replace(IpoptOptions(), max_iter=2.5)), "max_iter"),
    ("tol nan", lambda: _solve_small(ipopt=replace(IpoptOptions(), tol=float("nan"))), "tol"),
    ("mu_strategy", lambda: _solve_small(ipopt=replace(IpoptOptions(), mu_strategy="fastest")), "fastest"),
    ("progress 5", lambda: _solve_small(progress=5), "progress"),
    ("jit 'yes'", lambda: _solve_small(jit="yes"), "jit"),
    ("init unknown", lambda: _solve_small(init="warm"), "init"),
]


@pytest.mark.parametrize("case, build, needle", BAD_API, ids=[c[0] for c in BAD_API])
def test_api_bad_input_is_a_value_error_naming_it(case: str, build: Any, needle: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AlignedRestWarning)
        with pytest.raises(ValueError) as err:
            build()
    assert needle in str(err.value), str(err.value)
    assert "\n" not in str(err.value)


# ---- 4. Fuzzing the public boundary ---------------------------------------------------------
_ANY_SCALAR = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.integers(-10, 10), st.text(max_size=3), st.none(), st.booleans()
)
_ANY_VECTOR = st.one_of(_ANY_SCALAR, st.lists(st.floats(-5, 5), min_size=0, max_size=4))


@settings(max_examples=150, deadline=None)
@given(
    length=_ANY_SCALAR, eta=_ANY_SCALAR, xi=_ANY_SCALAR, mags=_ANY_VECTOR, kappas=_ANY_VECTOR, rests=_ANY_VECTOR
)
def test_fuzz_swimmer_params_junk_is_a_value_error(length: Any, eta: Any, xi: Any, mags: Any, kappas: Any, rests: Any) -> None:
    # arbitrary values (almost never a valid swimmer): a ValueError, never another exception
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AlignedRestWarning)
        try:
            SwimmerParams(length, eta, xi, mags, kappas, rests)
        except ValueError as err:
            assert "\n" not in str(err)


_DECADES = st.one_of(st.floats(-3.0, 3.0), st.floats(-300.0, 300.0))
"""log10 of a factor on a Table value: mostly moderate (valid swimmers), sometimes beyond
the range of a double (where the scales overflow or underflow)."""


@st.composite
def _swimmers_any_scale(draw: st.DrawFn) -> dict[str, Any]:
    f = lambda: 10.0 ** draw(_DECADES)  # noqa: E731
    return {
        "length_um": 10.0 * f(),
        "eta_N_s_per_m2": 12.4e-3 * f(),
        "xi_N_s_per_m2": 6.2e-3 * f(),
        "magnetization_A_um2": (1.6 * f(), 2.4 * f(), 3.2 * f()),
        "stiffness_N_um": (8.3e-7 * f(), 8.3e-7 * f()),
        "rest_angles_rad": (draw(st.floats(-3.0, 3.0)), draw(st.floats(0.05, 3.0))),
    }


@settings(max_examples=150, deadline=None)
@given(kw=_swimmers_any_scale())
def test_fuzz_swimmer_params_over_every_scale(kw: dict[str, Any]) -> None:
    # positive, finite values of every magnitude: either a ValueError naming the scale that
    # leaves the range of a double, or a swimmer whose scales and model are all finite
    try:
        p = SwimmerParams(**kw)
    except ValueError as err:
        message = str(err)
        assert "out of floating-point range" in message or "ratio" in message, message
        return
    sc = p.scales
    for v in (sc.time_s, sc.field_mT, sc.velocity_um_per_s, sc.energy_mT2_s, sc.D_scale):
        assert math.isfinite(v) and v > 0
    assert math.isfinite(float(build_model(p).D(p.rest_angles_rad)))


def test_extreme_drag_ratio_is_rejected_not_miscomputed() -> None:
    # found by the fuzzing above: xi = 3.4e24 N s/m^2 beside eta = 0.0124 passed the 1e+-50
    # ratio check and gave a D at rest of -5e-38 (true value ~1.6e-26, by D ~ 4.5 eta/xi):
    # D cancels down to O(eta/xi) and loses its digits far before any overflow
    with pytest.raises(ValueError, match="xi_N_s_per_m2 / eta_N_s_per_m2"):
        SwimmerParams(length_um=10.0, eta_N_s_per_m2=0.0124, xi_N_s_per_m2=3.3864544890436963e24)
    # within the range D still follows its large-ratio law D ~ 4.5 eta/xi (Table swimmer, rest
    # angles (1, 2)) to 1e-5
    p = SwimmerParams(length_um=10.0, eta_N_s_per_m2=0.0124, xi_N_s_per_m2=0.0124 * 1e8, rest_angles_rad=(1.0, 2.0))
    assert math.isclose(float(build_model(p).D(p.rest_angles_rad)), 4.5e-8, rel_tol=1e-5)


@pytest.mark.parametrize("corner", list(itertools.product((1e-3, 1e3), repeat=4)))
def test_scale_fuzzing_moderate_branch_is_valid(corner: tuple[float, ...]) -> None:
    # The fuzzing above is worth something only if many draws are valid swimmers. The scales
    # are monotone in ℓ, η, κ₁ and M₁ (products of powers), so if every corner of the
    # moderate branch (factors 1e-3 and 1e3) is valid, every moderate draw is.
    fl, fe, fk, fm = corner
    p = SwimmerParams(length_um=10.0 * fl, eta_N_s_per_m2=12.4e-3 * fe, xi_N_s_per_m2=6.2e-3 * fe,
                      magnetization_A_um2=(1.6 * fm, 2.4, 3.2), stiffness_N_um=(8.3e-7 * fk, 8.3e-7))
    assert math.isfinite(p.scales.energy_mT2_s) and p.scales.D_scale > 0


_PATH_NUMBER = st.one_of(st.floats(-50, 50), st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=2))
_PAIR = st.one_of(st.tuples(_PATH_NUMBER, _PATH_NUMBER), st.lists(st.floats(-5, 5), max_size=3), _PATH_NUMBER)


@settings(max_examples=60, deadline=None)
@given(
    kind=st.sampled_from(["Line", "Circle", "Wavy", "Spline"]),
    a=_PATH_NUMBER, b=_PATH_NUMBER, c=_PATH_NUMBER, start=_PAIR,
    waypoints=st.lists(_PAIR, max_size=4), ccw=st.one_of(st.booleans(), st.integers(0, 1)),
)
def test_fuzz_paths(kind: str, a: Any, b: Any, c: Any, start: Any, waypoints: list, ccw: Any) -> None:
    try:
        if kind == "Line":
            path: Path = Line(start, a, b)
        elif kind == "Circle":
            path = Circle(a, b, start, c, ccw)
        elif kind == "Wavy":
            path = Wavy(start, a, b, c, 5.0, 0.0)
        else:
            path = Spline(tuple(waypoints), (), a)
    except ValueError:
        return
    t = np.linspace(0.0, 1e-3, 7)
    assert np.all(np.isfinite(path.sample(t))) and path.sample(t).shape == (7, 2)
    path.check_finite(1e-3)  # a valid path is finite: no error


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    mode=st.sampled_from(["exact", "tube", "penalty", "point", "fast"]),
    T_s=st.one_of(st.floats(-1e-3, 3e-3), st.just(float("nan"))),
    eps=st.one_of(st.none(), st.floats(-1.0, 2.0)),
    delta=st.one_of(st.floats(-1.0, 10.0), st.just(float("inf"))),
    hmax=st.one_of(st.none(), st.floats(-10.0, 100.0)),
    weight=st.floats(-1.0, 100.0),
    margin=st.floats(-0.5, 3.5),
    theta0=st.one_of(st.none(), st.floats(-4.0, 4.0)),
    target=st.one_of(st.none(), st.tuples(st.floats(-5, 5), st.floats(-5, 5)), st.just((1.0,))),
)
def test_fuzz_problem(mode: str, T_s: float, eps: Any, delta: float, hmax: Any, weight: float, margin: float,
                      theta0: Any, target: Any) -> None:
    path = None if mode == "point" else LINE
    try:
        prob = Problem(_paper(), path, T_s, mode=mode, eps_um=eps, weight=weight, target_um=target, delta=delta,
                       alpha_margin_rad=margin, hmax_mT=hmax, theta0_rad=theta0)
    except ValueError:
        return
    # what was accepted is consistent: positive horizon, D at the start above delta
    assert prob.T_s > 0 and prob.delta >= 0
    assert float(prob.model.D(prob.initial_state[3:])) >= prob.delta


@settings(max_examples=100, deadline=None)
@given(
    N=st.one_of(st.integers(-2, 300), st.floats(0, 10), st.text(max_size=2), st.booleans()),
    degree=st.one_of(st.integers(-1, 12), st.floats(0, 10)),
    scheme=st.one_of(st.sampled_from(["radau", "legendre", "gauss", "Radau"]), st.integers()),
    elements=st.one_of(st.integers(-1, 5), st.floats(0, 3)),
    grading=st.floats(allow_nan=True, allow_infinity=True),
)
def test_fuzz_grid(N: Any, degree: Any, scheme: Any, elements: Any, grading: float) -> None:
    try:
        g = Grid(N, degree, scheme, elements, grading)
    except ValueError:
        return
    assert g.N >= 1 and 1 <= g.degree <= 9 and g.elements >= 1 and g.grading >= 1
    assert np.all(np.diff(g.mesh(1.0)) > 0)


@pytest.mark.parametrize("grading", [None, "4", True])
def test_grid_grading_of_wrong_type_is_a_value_error(grading: object) -> None:
    with pytest.raises(ValueError, match="grading"):
        Grid(grading=grading)  # type: ignore[arg-type]


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    mode=st.sampled_from(["exact", "tube", "penalty", "point"]),
    N=st.integers(1, 4),
    degree=st.integers(1, 5),
    scheme=st.sampled_from(["radau", "legendre"]),
)
def test_fuzz_valid_solves_return_a_status(mode: str, N: int, degree: int, scheme: str) -> None:
    # any valid small problem comes back as a Solution with a status, never an exception
    path = None if mode == "point" else LINE
    prob = Problem(_paper(), path, LINE_T_S / 10, mode=mode, eps_um=0.5, target_um=(0.0, 0.2))
    sol = solve(prob, Grid(N=N, degree=degree, scheme=scheme), ipopt=replace(IpoptOptions(), max_iter=50))
    assert isinstance(sol.status, str) and sol.success == (sol.status in ACCEPTED_STATUSES)
    assert sol.success or sol.stats["hint"]


_RATIO = st.floats(0.05, 20.0)


@st.composite
def _swimmers(draw: st.DrawFn) -> SwimmerParams:
    eta = 12.4e-3 * draw(_RATIO)
    return SwimmerParams(
        length_um=draw(st.floats(0.5, 100.0)),
        eta_N_s_per_m2=eta,
        xi_N_s_per_m2=eta * draw(_RATIO),
        magnetization_A_um2=tuple(draw(st.floats(0.1, 10.0)) * s for s in (1, draw(_RATIO), draw(_RATIO))),
        stiffness_N_um=(8.3e-7 * draw(_RATIO), 8.3e-7 * draw(_RATIO)),
        rest_angles_rad=(draw(st.floats(-3.0, 3.0)), draw(st.floats(0.05, 3.0))),
    )


@settings(max_examples=30, deadline=None)
@given(p=_swimmers(), a1=st.floats(-3.1, 3.1), a2=st.floats(-3.1, 3.1))
def test_fuzz_det_M_negative(p: SwimmerParams, a1: float, a2: float) -> None:
    # det M < 0 for any valid swimmer and shape (paper, after Remark 2: M is symmetric
    # negative definite as a dissipation matrix, and 5 is odd)
    M = np.array(build_model(p).M([a1, a2]))
    assert np.linalg.det(M) < 0
    assert np.max(np.linalg.eigvalsh(0.5 * (M + M.T))) < 0


@settings(max_examples=30, deadline=None)
@given(
    p=_swimmers(),
    z=st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-3.1, 3.1), st.floats(-2.5, 2.5), st.floats(-2.5, 2.5)),
    H=st.tuples(st.floats(-2, 2), st.floats(-2, 2)),
    rot=st.floats(-math.pi, math.pi),
    shift=st.tuples(st.floats(-10, 10), st.floats(-10, 10)),
)
def test_fuzz_rigid_motion_invariance(p: SwimmerParams, z: tuple, H: tuple, rot: float, shift: tuple) -> None:
    # Stokes drag is isotropic and homogeneous and H is given in S1's frame: moving and
    # turning the swimmer rotates its velocity and changes nothing else.
    model = build_model(p)
    Z = np.array(z)
    R = np.array([[math.cos(rot), -math.sin(rot)], [math.sin(rot), math.cos(rot)]])
    Zb = Z.copy()
    Zb[:2] = R @ Z[:2] + np.array(shift)
    Zb[2] += rot
    a = np.array(model.dynamics(Z, H)).ravel()
    b = np.array(model.dynamics(Zb, H)).ravel()
    scale = max(1.0, float(np.max(np.abs(a))))
    # a 5x5 solve in double precision: relative round-off well below 1e-9 for these shapes
    assert np.allclose(b[:2], R @ a[:2], rtol=0, atol=1e-9 * scale)
    assert np.allclose(b[2:], a[2:], rtol=0, atol=1e-9 * scale)
