"""Shared fixtures: the paper's swimmer (built once per test session), the slow test line,
a small scenario file, sweep files and the check that a sweep's tables are whole, the test
gaits (a straight and a turning stroke at 200 mT, solved and verified once per session), the
execution study's test plan, and an empty compile cache for the session (as on a fresh clone)."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path as FsPath

import numpy as np
import pandas as pd
import pytest

from models import SwimmerParams, build_model
from models.swimmer import SwimmerModel
from ocp.gait import CycleGuess, Gait, GaitProblem, GaitSolver, SinusoidOrbit, steady_orbit
from ocp.jit import CACHE_ENV as JIT_CACHE_ENV
from ocp.paths import Line, SpeedProfile
from ocp.problem import Problem
from scenarios.sweep import TABLE_CSV, TABLE_PARQUET

LINE_SPEED_ELL_PER_TAU: float = 0.002
"""Mean speed of the test line (ℓ/τ): slow enough for the explicit method to complete."""
LINE_T_TAU: float = 20.0
"""Horizon of the test line (τ)."""

SHORT_CIRCLE_TOML: str = """
description = "short circle for the tests"
T_s = 1.5e-4
theta0_rad = 0.0

[path]
type = "Circle"
radius_um = 1.0
period_s = 1.5e-4
heading_rad = -1.5707963268
counterclockwise = true

[ocp]
mode = "tube"
eps_um = 0.5
N = 6

[compare]
eps_um = [0.5, 1.0]
"""
"""A 1 μm circle in 10 τ, tube 0.5 μm, N = 6: a scenario that solves in about a second."""


@pytest.fixture(scope="session", autouse=True)
def empty_jit_cache(tmp_path_factory: pytest.TempPathFactory):
    """The compiled-Function cache of ocp.jit in a fresh folder for the whole session: no
    test depends on what an earlier run (or the user) compiled."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv(JIT_CACHE_ENV, str(tmp_path_factory.mktemp("jit_cache")))
        yield


@pytest.fixture(scope="session")
def paper_params() -> SwimmerParams:
    """The Table values with the default rest angle α0 = π/4."""
    return SwimmerParams.paper()


@pytest.fixture(scope="session")
def paper_model(paper_params: SwimmerParams) -> SwimmerModel:
    """The CasADi model of the Table swimmer."""
    return build_model(paper_params)


@pytest.fixture(scope="session")
def line_path(paper_params: SwimmerParams) -> SpeedProfile:
    """Along +y (across the resting swimmer) at LINE_SPEED_ELL_PER_TAU on average over
    LINE_T_TAU, started and stopped smoothly (the explicit method completes on it)."""
    sc = paper_params.scales
    return SpeedProfile(
        path=Line(direction_rad=math.pi / 2, speed_um_per_s=LINE_SPEED_ELL_PER_TAU * sc.length_um / sc.time_s),
        kind="smoothstep",
        duration_s=LINE_T_TAU * sc.time_s,
    )


@pytest.fixture(scope="session")
def line_problem(paper_model: SwimmerModel, line_path: SpeedProfile) -> Callable[..., Problem]:
    """``line_problem(mode, **kw)``: the Problem of ``line_path`` over LINE_T_TAU in that mode."""

    def make(mode: str, **kw) -> Problem:
        return Problem(paper_model, line_path, LINE_T_TAU * paper_model.params.scales.time_s, mode=mode, **kw)

    return make


@pytest.fixture
def scenario_file(tmp_path: FsPath) -> Callable[..., FsPath]:
    """``scenario_file(text=SHORT_CIRCLE_TOML, name="case.toml")``: the text written to tmp_path."""

    def write(text: str = SHORT_CIRCLE_TOML, name: str = "case.toml") -> FsPath:
        p = tmp_path / name
        p.write_text(text, encoding="utf-8")
        return p

    return write


@pytest.fixture(scope="session")
def short_circle_toml() -> str:
    """The text of SHORT_CIRCLE_TOML (edit it with str.replace for the bad-file cases)."""
    return SHORT_CIRCLE_TOML


@pytest.fixture
def sweep_file(tmp_path: FsPath) -> Callable[[str, str], FsPath]:
    """``sweep_file(name, text)``: the sweep file tmp_path/NAME.toml holding ``text``."""

    def write(name: str, text: str) -> FsPath:
        p = tmp_path / f"{name}.toml"
        p.write_text(text, encoding="utf-8")
        return p

    return write


@pytest.fixture(scope="session")
def whole_table() -> Callable[[FsPath], pd.DataFrame]:
    """``whole_table(folder)``: a sweep folder's table.parquet, after checking that both
    tables parse and hold the same rows, one per key, and that no partial file is left."""

    def check(folder: FsPath) -> pd.DataFrame:
        leftovers = [f.name for f in folder.iterdir() if f.name.startswith(".")]
        assert not leftovers, f"partial files left: {leftovers}"
        pq = pd.read_parquet(folder / TABLE_PARQUET)
        csv = pd.read_csv(folder / TABLE_CSV, dtype={"key": str})
        assert list(pq["key"]) == list(csv["key"])
        assert pq["key"].is_unique
        np.testing.assert_allclose(pq["wall_time_s"].to_numpy(float), csv["wall_time_s"].to_numpy(float), rtol=1e-15)
        return pq

    return check
# ---- the execution study's test plan (tests/test_control_*.py) -------------------------------
CONTROL_N_CTRL: int = 20
"""Control intervals of the feedback tests' plan (the 100 τ circle: 5 τ each)."""
CONTROL_PER_INTERVAL: int = 4
"""Measurements per control interval in the feedback tests."""


@pytest.fixture(scope="session")
def control_circle():
    """The execution study's circle scenario (scenarios.execute.scenario)."""
    from scenarios.execute import scenario

    return scenario("circle")


@pytest.fixture(scope="session")
def control_model(control_circle) -> SwimmerModel:
    """The circle scenario's swimmer."""
    return build_model(control_circle.params)


@pytest.fixture(scope="session")
def control_plan(control_circle, control_model):
    """A plan whose states are CVODES's: the explicit method's fields on the circle, held
    piecewise constant on CONTROL_N_CTRL intervals, re-simulated (fine graded mesh)."""
    import numpy as np

    from ocp.control.plan import resimulated_plan

    ex = control_circle.explicit_solution(control_model)
    tc = np.linspace(0.0, control_circle.T_s, CONTROL_N_CTRL + 1)
    tm = 0.5 * (tc[1:] + tc[:-1])
    Hc = np.column_stack([np.interp(tm, ex.t, ex.H[:, 0]), np.interp(tm, ex.t, ex.H[:, 1])])
    return resimulated_plan(control_circle.params, ex.Z[0], tc, Hc, model=control_model, elements=32, grading=1.15)


@pytest.fixture(scope="session")
def control_law(control_plan, control_model):
    """TVLQR along the test plan (tube 0.5 μm, CONTROL_PER_INTERVAL measurements per interval)."""
    from ocp.control.tvlqr import tvlqr

    return tvlqr(control_plan, model=control_model, eps_um=0.5, per_interval=CONTROL_PER_INTERVAL, diagnose=True)
# ---- the test gaits ---------------------------------------------------------------------------
GAIT_HMAX_MT: float = 200.0
"""Bound of the test gaits: under 200 mT the heading locks within about 10 cycles from rest
(under 50 mT it takes 30–60), so the verification runs stay short."""
GAIT_SIN_BETA_RAD: float = 1.3
GAIT_SIN_PERIOD_TAU: float = 4.0
"""The test sinusoid (near the best at 200 mT, measured: 9.15e3 um/s)."""
GAIT_TURN_RADIUS_UM: float = 20.0
"""Radius of the turning test gait: dtheta = (straight distance per cycle) / R."""


@pytest.fixture(scope="session")
def gait_orbit(paper_model: SwimmerModel) -> SinusoidOrbit:
    """The steady orbit of the test sinusoid under GAIT_HMAX_MT."""
    tau = paper_model.params.scales.time_s
    return steady_orbit(paper_model, GAIT_HMAX_MT, GAIT_SIN_BETA_RAD, GAIT_SIN_PERIOD_TAU * tau)


@pytest.fixture(scope="session")
def gait_solver(paper_model: SwimmerModel) -> GaitSolver:
    """A GaitSolver of the Table swimmer under GAIT_HMAX_MT on the default gait grid."""
    return GaitSolver(paper_model, GAIT_HMAX_MT)


@pytest.fixture(scope="session")
def straight_gait(gait_solver: GaitSolver, paper_params: SwimmerParams, gait_orbit: SinusoidOrbit) -> Gait:
    """The fastest gait at the test sinusoid's period (direction free), verified."""
    problem = GaitProblem(paper_params, GAIT_HMAX_MT, mode="speed", period_s=gait_orbit.period_s, name="straight")
    return gait_solver.solve(problem, CycleGuess.from_sinusoid(gait_orbit, gait_solver.grid.N, paper_params))


@pytest.fixture(scope="session")
def turning_gait(gait_solver: GaitSolver, paper_params: SwimmerParams, straight_gait: Gait) -> Gait:
    """Progress along the straight gait's direction while turning left at radius GAIT_TURN_RADIUS_UM."""
    problem = GaitProblem(paper_params, GAIT_HMAX_MT, mode="speed", direction_rad=straight_gait.direction_rad,
                          turn_rad=straight_gait.distance_um / GAIT_TURN_RADIUS_UM, period_s=straight_gait.period_s,
                          name="turning")
    return gait_solver.solve(problem, straight_gait)
GAIT_ROTATION_TOL_UM: float = 1e-5
"""Two CVODES runs of one motion in two frames agree to their error: rtol 1e-10 relative on
|Z| ≲ 5 (ℓ, rad) accumulated over ~1e4 steps, ≤ 1e-5 ℓ; taken in μm (ℓ = 10 μm) with margin."""


@pytest.fixture(scope="session")
def gait_hmax_mT() -> float:
    """GAIT_HMAX_MT, the bound of the test gaits (mT)."""
    return GAIT_HMAX_MT


@pytest.fixture(scope="session")
def gait_rotation_tol_um() -> float:
    """GAIT_ROTATION_TOL_UM (μm)."""
    return GAIT_ROTATION_TOL_UM
