"""The verdict (ocp.verdict): a plan is verified only if its fields, re-simulated, do what it claims.

Truths used:

* the three plans of tests/data/unverified_*.toml are solved by Ipopt (Solve_Succeeded)
  but their fields, re-simulated with CVODES, leave the plan by many times the tube; the
  verdict must say so (exit status 3), and the numbers it reports are recomputed here from
  the saved files;
* the verdict is a comparison against a tolerance: the same plan flips from verified to
  unverified between a tolerance above its re-simulated deviation and one a tenth of it;
* the open-loop growth factor is the largest norm of a product of matrix exponentials: for
  a constant Jacobian (the swimmer at rest, no field) it must equal max ‖e^{A t}‖₂ over
  the lags t, computed directly with scipy's expm;
* a warm start that makes Ipopt fail falls back to another start that succeeds, and the
  Solution says which start won.
"""

from __future__ import annotations

import json
import math
from pathlib import Path as FsPath

import matplotlib.pyplot as plt
import numpy as np
import pytest
import scipy.linalg

from models.linearize import jacobians
from models.simulate import simulate
from ocp.collocation import Grid
from ocp.paths import Line
from ocp.problem import Problem
from ocp.solution import Solution
from ocp.solver import solve
from ocp.judge import judge, open_loop_growth, resimulate
from ocp.files import jsonable
from ocp.verdict import GROWTH_WARN, Verdict
from ocp import plots
from scenarios import runner
from scenarios.__main__ import EXIT_UNVERIFIED, main

DATA = FsPath(__file__).resolve().parent / "data"
UNVERIFIED_CASES = sorted(p.stem for p in DATA.glob("unverified_*.toml"))
REFERENCE_RTOL: float = 1e-13
"""CVODES's tolerance for the second code path's reference on the unstable plans."""
REFERENCE_REL_ERROR: float = 1e-8
"""Relative error of that reference at the end of the unstable plans (measured against runs
converged to 1e-11: 8e-9)."""
LINE_T_TAU: float = 100.0
"""Horizon of the 'line' scenario's path (τ)."""


@pytest.mark.parametrize("name", UNVERIFIED_CASES)
def test_unstable_plans_end_unverified_with_exit_3(
    name: str, tmp_path: FsPath, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    with_figures = name == UNVERIFIED_CASES[0]  # the figures of one case are looked at below
    if not with_figures:
        monkeypatch.setattr(runner, "_figures", lambda *a, **k: [])
    out = tmp_path / "out"
    code = main(["solve", str(DATA / f"{name}.toml"), "--out", str(out), "--quiet", "--no-gif"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == EXIT_UNVERIFIED, err
    # one line: which check failed, by how much, and what to try
    assert len(err) == 1 and "unverified: re-simulation leaves the plan by" in err[0], err
    assert "open-loop unstable" in err[0] and "try:" in err[0]
    folder = out / name
    s = json.loads((folder / "summary.json").read_text())
    oc = s["methods"]["ocp"]
    assert s["status"] == "unverified"
    assert oc["status"] == "Solve_Succeeded" and oc["success"] is True  # the solver's own status stays on record
    assert oc["verified"] is False and oc["verdict"].startswith("unverified")
    eps = s["scenario"]["ocp"]["eps_um"]
    assert oc["resim_error_um"] > 2 * eps  # far beyond the tube, not a borderline case
    assert oc["open_loop_growth"] > GROWTH_WARN and oc["open_loop_warning"]
    # the numbers behind the verdict, recomputed from the saved files
    plan = Solution.load(folder / "ocp")
    rs = Solution.load(folder / "ocp_resim")
    dev = np.linalg.norm(rs.Z[:, :2] - plan.sample(rs.t)[:, :2], axis=1)
    assert float(dev.max()) == pytest.approx(oc["resim_error_um"], rel=1e-6)
    assert float(rs.t[np.argmax(dev)]) == pytest.approx(oc["resim_error_t_s"], rel=1e-9)
    # and by a second code path, CVODES (models.simulate) on the plan's own grid (outputs at the
    # mesh times only): the tracked point ends as far from the plan as the saved re-simulation
    # says, within the propagator's own error estimate plus CVODES's. The plan amplifies every
    # error (growth above 1e13): CVODES at its default rtol 1e-10 ends 1.2e-5 um off the
    # converged end on the r5_100tau circle, the propagator 8e-7 um within its estimate, so the
    # reference is CVODES at rtol 1e-13 (8e-9 relative from the converged end there)
    again = simulate(plan.params, plan.Z[0], plan.t, plan.H[:-1], frame="body", kind="pwc",
                     rtol=REFERENCE_RTOL, atol=REFERENCE_RTOL * 1e-2)
    assert again.success
    scale = max(1.0, float(np.abs(rs.Z[-1, :2]).max()))
    np.testing.assert_allclose(again.Z[-1, :2], rs.Z[-1, :2], rtol=0,
                               atol=rs.stats["error_point_um"] + REFERENCE_REL_ERROR * scale)
    assert rs.stats["error_point_um"] < 1e-3 * oc["resim_error_um"]  # the estimate is far below what it judges
    if with_figures:
        # the figures say it: the snapshot title names the verdict, the re-simulation is drawn
        fig = plots.snapshots(plan)
        assert "UNVERIFIED" in fig.axes[0].get_title()
        assert any(line.get_label() == "re-simulated" for line in fig.axes[0].get_lines())
        plt.close(fig)
        assert (folder / "snapshots.png").stat().st_size > 0 and (folder / "timeseries_ocp.png").stat().st_size > 0


def test_a_verified_plan_flips_at_a_tenth_of_its_tolerance(paper_model, tmp_path: FsPath) -> None:
    sc = paper_model.params.scales
    path = Line(direction_rad=math.pi / 2, speed_um_per_s=0.05 * sc.length_um / (LINE_T_TAU * sc.time_s))
    T = LINE_T_TAU * sc.time_s
    base = solve(Problem(paper_model, path, T, mode="tube", eps_um=0.5), Grid(N=10))
    assert base.success
    dev = base.stats["resim_error_um"]
    assert 0 < dev < base.stats["resim_tol_um"]
    tol = 2.0 * dev  # verified at 2·dev, not at a tenth of it (0.2·dev < dev)
    loose = judge(base, tol_um=tol, tube_um=0.5)
    tight = judge(base, tol_um=tol / 10, tube_um=0.5)
    assert loose.verified and loose.reason == "verified"
    assert not tight.verified and tight.failed_check == "plan"
    assert f"leaves the plan by {dev:.3g} um" in tight.reason
    # the Solution carries the whole record, and it survives a save and a load
    assert base.judgement is not None and base.judgement.kind == "plan" and base.judgement.verified
    assert base.judgement.verdict == base.verdict == "verified"
    assert base.judgement.max_deviation_um == dev
    again = Verdict.from_dict(json.loads(json.dumps(base.judgement.to_dict())))
    assert jsonable(again.to_dict()) == jsonable(base.judgement.to_dict())  # NaN compares as null
    base.save(tmp_path / "plan")
    loaded = Solution.load(tmp_path / "plan")
    assert loaded.judgement is not None and jsonable(loaded.judgement.to_dict()) == jsonable(base.judgement.to_dict())
    assert loaded.judgement.resim is loaded.resim
    # the same through the Problem's option (what --resim-tol sets)
    sol = solve(Problem(paper_model, path, T, mode="tube", eps_um=0.5, resim_tol_um=tol / 10), Grid(N=10))
    assert not sol.verified and sol.verdict.startswith("unverified") and sol.stats["resim_tol_um"] == tol / 10


def test_growth_factor_of_a_constant_jacobian_is_the_largest_exponential(paper_model) -> None:
    # At rest with H = 0 the Jacobian is the same at every time, so Φ(t, s) = e^{A (t − s)}
    # and G = max over the lags of ‖e^{A t}‖₂ (scipy's expm, no product of steps).
    p = paper_model.params
    sc = p.scales
    t = np.linspace(0.0, 2.0, 41) * sc.time_s  # 2 τ: many relaxation times
    Z = np.tile(p.rest_state(), (t.size, 1))
    sol = Solution(method="rest", params=p, t=t, Z=Z, H=np.zeros((t.size, 2)), D=np.full(t.size, 3.6),
                   status="completed", success=True)
    A, _ = jacobians(paper_model)
    lags = (t - t[0]) / sc.time_s
    expected = max(float(np.linalg.norm(scipy.linalg.expm(A * lag), 2)) for lag in lags)
    g = open_loop_growth(sol, paper_model)
    # the product of 40 step exponentials equals the exponential of their sum to round-off
    assert g.growth_factor == pytest.approx(expected, rel=1e-10)
    assert g.growth_factor >= 1.0 and not g.warning  # at rest errors do not grow
    # and the re-simulation of a field-free rest state stays at rest
    rs = resimulate(sol, paper_model)
    np.testing.assert_allclose(rs.Z, Z, rtol=0, atol=1e-12)


def test_failed_warm_start_falls_back_and_says_which_start_won(paper_model) -> None:
    # A warm start whose field is 1e160 mT makes the energy overflow at the first point:
    # Ipopt stops with Invalid_Number_Detected; from rest the same problem solves.
    p = paper_model.params
    sc = p.scales
    T = LINE_T_TAU * sc.time_s
    path = Line(direction_rad=math.pi / 2, speed_um_per_s=0.05 * sc.length_um / T)
    absurd = Solution(method="guess", params=p, t=np.array([0.0, T]), Z=np.array([p.rest_state()] * 2),
                      H=np.full((2, 2), 1e160), D=np.full(2, 3.6), status="guess", success=False)
    prob = Problem(paper_model, path, T, mode="tube", eps_um=0.5)
    alone = solve(prob, Grid(N=6), init=absurd)
    assert alone.status == "Invalid_Number_Detected" and "attempts" not in alone.stats
    sol = solve(prob, Grid(N=6), init=absurd, fallback=True)
    assert sol.success and sol.stats["init"] == "rest" and sol.stats["init_requested"] == "solution:guess"
    assert [a["init"] for a in sol.stats["attempts"]] == ["solution:guess", "rest"]
    assert [a["status"] for a in sol.stats["attempts"]] == ["Invalid_Number_Detected", "Solve_Succeeded"]
    # the fallback's optimum is the optimum from rest
    direct = solve(prob, Grid(N=6), init="rest")
    assert sol.stats["objective"] == pytest.approx(direct.stats["objective"], rel=1e-12)
