"""The scenario runner end to end on a small grid: files, formats, summary keys.

The contract checked here is the documented one (README, "Results"): summary.json's
"params" keys in the Table's units, the per-method entries with their verdicts, the CSV
columns and their units, the saved re-simulation, and whole-folder replacement on a re-run.
"""

from __future__ import annotations

import json
from pathlib import Path as FsPath

import numpy as np
import pytest

from ocp.solution import Solution, read_csv_table
from scenarios.registry import get
from ocp.solver import ACCEPTED_STATUSES
from scenarios.runner import solve_scenario

PARAM_KEYS = {"length_um", "eta_N_s_per_m2", "xi_N_s_per_m2", "magnetization_A_um2", "stiffness_N_um", "rest_angles_rad"}
METHOD_KEYS = {"status", "success", "verified", "verdict", "energy_mT2_s", "max_field_mT", "max_tracking_error_um",
               "min_D", "iterations", "objective", "wall_time_s", "resim_error_um", "open_loop_growth"}
CSV_COLUMNS = "t,x,y,theta,alpha1,alpha2,H_par,H_perp,Hx,Hy"


@pytest.fixture(scope="module")
def line_run(tmp_path_factory: pytest.TempPathFactory):
    out = tmp_path_factory.mktemp("results")
    sc = get("line")
    settings = sc.ocp.with_overrides(N=20)
    return sc, out, solve_scenario(sc, out, settings, progress=False, gif=False, log=lambda *a: None)


def test_files_and_summary(line_run) -> None:
    sc, out, res = line_run
    folder = out / sc.name
    for name in ("summary.json", "explicit.csv", "explicit.json", "ocp.csv", "ocp.json", "ocp_resim.csv",
                 "ocp_resim.json", "explicit_resim.csv", "snapshots.png", "timeseries_explicit.png", "timeseries_ocp.png"):
        assert (folder / name).is_file(), name
    s = json.loads((folder / "summary.json").read_text())
    assert set(s["params"]) == PARAM_KEYS
    assert s["params"]["length_um"] == 10.0 and s["params"]["magnetization_A_um2"] == [1.6, 2.4, 3.2]
    assert s["control"] == "piecewise_constant"
    assert set(s["versions"]) >= {"casadi", "ipopt"}
    for method in ("explicit", "ocp"):
        assert METHOD_KEYS <= set(s["methods"][method])
    assert s["methods"]["ocp"]["status"] in ACCEPTED_STATUSES
    # the verdict: the run's status follows the plan's re-simulation
    assert s["status"] == "verified" and s["methods"]["ocp"]["verdict"] == "verified"
    assert s["methods"]["ocp"]["resim_error_um"] <= s["methods"]["ocp"]["resim_tol_um"]
    assert s["methods"]["explicit"]["status"] == "completed"
    # the optimal tube solution never needs more energy than exact tracking (independent truth:
    # exact tracking lies in the tube; up to the piecewise-constant discretisation of the
    # explicit method's continuous field, orders of magnitude below the margin here)
    assert s["methods"]["ocp"]["energy_mT2_s"] <= s["methods"]["explicit"]["energy_mT2_s"]
    # no temporary folders left behind
    assert not [p for p in out.iterdir() if p.name.startswith(".")]


def test_csv_columns_and_units(line_run) -> None:
    sc, out, res = line_run
    for stem in ("explicit", "ocp"):
        text = (out / sc.name / f"{stem}.csv").read_text()
        assert text.splitlines()[0].startswith("# field ") and text.splitlines()[1] == CSV_COLUMNS
        sol = Solution.load(out / sc.name / stem)
        _, _, data = read_csv_table(out / sc.name / f"{stem}.csv")
        assert data[-1, 0] == pytest.approx(sc.T_s, rel=1e-9)  # t in s
        # x, y in μm: the tracked point stays within a few μm of the 5 μm line
        assert np.max(np.abs(data[:, 1:3])) < 10.0
        # Hx, Hy are the body field rotated by θ
        c, s_ = np.cos(data[:, 3]), np.sin(data[:, 3])
        scale = max(1, np.abs(data[:, 6:]).max())
        np.testing.assert_allclose(data[:, 8], c * data[:, 6] - s_ * data[:, 7], atol=1e-9 * scale)
        np.testing.assert_allclose(data[:, 9], s_ * data[:, 6] + c * data[:, 7], atol=1e-9 * scale)
        assert sol.status == res.summary["methods"][stem]["status"]


def test_rerun_replaces_folder_whole(line_run, tmp_path: FsPath) -> None:
    sc, out, _ = line_run
    stale = out / sc.name / "stale.txt"
    stale.write_text("from an earlier run")
    solve_scenario(sc, out, sc.ocp.with_overrides(N=10), progress=False, gif=False, log=lambda *a: None)
    assert not stale.exists()
    assert (out / sc.name / "summary.json").is_file()


def test_saved_resimulation_agrees_with_the_summary(line_run) -> None:
    sc, out, res = line_run
    folder = out / sc.name
    assert (folder / "ocp_resim.csv").read_text().splitlines()[1] == CSV_COLUMNS  # after the convention line
    plan = Solution.load(folder / "ocp")
    rs = Solution.load(folder / "ocp_resim")
    assert plan.resim is not None and plan.verified and plan.verdict == "verified"
    np.testing.assert_array_equal(plan.resim.Z, rs.Z)
    # Recomputed from the files alone: the plan (its collocation polynomial) at the
    # re-simulation's times against the re-simulated states. The CSV holds 12 significant
    # digits, so the two agree to ~1e-12 of the positions (μm).
    dev = np.max(np.linalg.norm(rs.Z[:, :2] - plan.sample(rs.t)[:, :2], axis=1))
    s = json.loads((folder / "summary.json").read_text())
    assert dev == pytest.approx(s["methods"]["ocp"]["resim_error_um"], rel=1e-6, abs=1e-10)
    # the re-simulation starts where the plan starts and runs over the same horizon
    np.testing.assert_allclose(rs.Z[0], plan.Z[0], rtol=0, atol=1e-12)
    assert rs.t[-1] == pytest.approx(plan.t[-1], rel=1e-12)


def test_solve_optimal_control_is_the_direct_solve(scenario_file) -> None:
    """The one "scenario -> solve" against ocp.solver.solve called directly as the regression
    record was computed before it existed (the Problem of the settings, the explicit method's
    Solution with the scenario's stopping rules as the start, no fallback, no refinement):
    the same NLP from the same start, so the same iterations and objective; with refinement
    the tolerance is the scenario's verdict tolerance."""
    from ocp.solver import solve
    from scenarios.registry import load_file
    from scenarios.runner import solve_optimal_control

    sc = load_file(scenario_file())
    settings = sc.ocp.with_overrides(refine=False, init="explicit")
    sol = solve_optimal_control(sc, settings, fallback=False)
    direct = solve(sc.problem(settings), settings.grid, init=sc.explicit_solution(), ipopt=sc.ipopt(settings))
    assert sol.status == direct.status and sol.success
    assert sol.stats["iterations"] == direct.stats["iterations"]
    assert sol.stats["objective"] == pytest.approx(direct.stats["objective"], rel=1e-12)
    assert sol.stats["init"] == "explicit" and "refine" not in sol.stats
    refined = solve_optimal_control(sc, settings.with_overrides(refine=True))
    assert refined.stats["refine"]["tol_um"] == pytest.approx(sc.problem(settings).resim_tolerance_um, rel=1e-15)
