"""What a sweep cell computes (scenarios/sweep/cells.py): the gait kind against the gait code
called directly, and the ocp kind against the scenario's optimal control.

Truths: for the gait cell kind, ocp.gait's solver called directly on the same problem, the
committed gait regression record of the same problem from another start, and the field
bound; for the ocp kind, scenarios.runner.solve_optimal_control on the cell's scenario (the
one "scenario -> solve" of the command line) with the cell's settings.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from scenarios.sweep import CELL_OK, load_spec, run_sweep
from scenarios.sweep.cells import CELL_MAX_WALL_TIME_S, GAIT_COLUMNS, OCP_COLUMNS, CellTask, run_cell
from scenarios.sweep.spec import context_of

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


def test_gait_cell_equals_the_gait_module_called_directly(tmp_path, sweep_file, whole_table):
    """A gait cell's row against ocp.gait's GaitSolver on the same problem from the same
    start (a second path: the sinusoid search and the solve called directly), against the
    committed regression record of the same problem from another start, and the row's
    fields against their definitions and the field bound."""
    import json

    from models.swimmer import build_model
    from ocp.collocation import Grid
    from ocp.gait import CycleGuess, GaitProblem, GaitSolver, best_sinusoid
    spec = load_spec(str(sweep_file("gait", GAIT_TINY)))
    (cell,) = spec.cells
    ctx = context_of(spec, cell)
    out = run_sweep(spec, tmp_path / "out", serial=True, progress=False, log=lambda s: None)
    (row,) = whole_table(out.folder).to_dict("records")  # the row as the table holds it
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


OCP_TINY = """
base = "line"
compute = ["ocp"]
[set]
"ocp.N" = 10
"""
"""One ocp cell of about a second (N = 10)."""


def test_ocp_cell_is_the_scenarios_optimal_control(sweep_file):
    """The ocp kind's row is the Solution of the command line's optimal control of the cell's
    scenario, on its own grid (no mesh refinement) without a wall-time limit."""
    from scenarios.runner import solve_optimal_control

    spec = load_spec(str(sweep_file("ocp", OCP_TINY)))
    (cell,) = spec.cells
    ctx = context_of(spec, cell)
    row = run_cell(CellTask(cell.key, ctx, spec.kinds))
    assert row["cell_status"] == CELL_OK, row["error"]
    sc = ctx.scenario
    settings = sc.ocp.with_overrides(refine=False, max_wall_time_s=CELL_MAX_WALL_TIME_S)
    sol = solve_optimal_control(sc, settings)
    direct = sol.summary()
    assert row["ocp.status"] == direct["status"] and row["ocp.iterations"] == direct["iterations"]
    # the same NLP from the same start on one process: the same iterates
    assert row["ocp.objective"] == pytest.approx(direct["objective"], rel=1e-12)
    assert row["ocp.verified"] == direct["verified"] and "refine" not in sol.stats
    assert set(OCP_COLUMNS) <= set(direct)
