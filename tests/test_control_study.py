"""The execution study's library side (ocp.control.study): its draws and its plan check.

Truths used: the execution a row describes, recomputed here through ``execute``; the one
verdict (``ocp.judge.judge``) for the plan check: a plan the verdict calls unverified is
reported unverified by the study, with the verdict's own reason, though its re-simulation
stays within the 0.1 ε the study used to accept.
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from ocp.control.execution import execute
from ocp.control.study import TUBE_FACTOR, DrawJob, StudySettings, draw_context, draw_rows, make_plan, plan_checks
from ocp.control.tvlqr import TvlqrController
from ocp.judge import judge
from scenarios.execute import case_of, study_case
from scenarios.registry import load_file

OLD_RULE_FRACTION: float = 0.1
"""The study's own rule before it used the verdict: re-simulation within 0.1 ε of the plan."""


def test_a_draw_is_a_pure_function_of_its_arguments(tmp_path, control_plan):
    """draw_rows reads the plan file and returns the same row twice, and the row's figures
    are those of the execution it describes (recomputed here through execute)."""
    control_plan.save(tmp_path / "plan")
    st = StudySettings(draws=1, methods=("tvlqr",))
    job = DrawJob(study_case, "circle", "tvlqr", st, str(tmp_path / "plan"))
    a = draw_rows(job, [3])[0]
    b = draw_rows(job, [3])[0]
    for key in ("status", "success", "max_error_um", "final_error_um", "energy_mT2_s"):
        assert a[key] == b[key]
    ctx = draw_context(job)
    ex = execute(ctx.law.grid, ctx.plan.params, TvlqrController(ctx.law), st.execution, 3)
    err = ex.tracking_error_um(ctx.case.path)
    assert a["max_error_um"] == float(err.max()) and a["final_error_um"] == float(err[-1])
    assert a["success"] == (ex.status == "completed" and err.max() <= TUBE_FACTOR * 0.5)


@pytest.mark.slow
def test_the_plan_check_is_the_plans_verdict(scenario_file, short_circle_toml):
    """The short circle solved with a verdict tolerance of 1e-7 um is unverified (its
    re-simulation leaves the plan by more), though within the 0.1 ε of the study's old rule;
    the study's plan check says unverified with the verdict's reason. With the default
    tolerance the same plan is verified and so reported. A plan without a verdict record is
    judged by the check itself, with the same outcome."""
    strict = load_file(scenario_file(short_circle_toml.replace('N = 6\n', 'N = 6\nresim_tol_um = 1e-7\n'), "strict.toml"))
    case = case_of(strict)
    plan = make_plan(case)
    st = StudySettings(draws=1, methods=("open_loop",))
    checks = plan_checks(case, plan, st)
    assert not plan.verified and checks["verified"] is False
    assert checks["verdict"] == plan.verdict and checks["verdict"].startswith("unverified: re-simulation leaves the plan")
    assert checks["resim_tolerance_um"] == pytest.approx(1e-7)
    assert 1e-7 < checks["resim_deviation_um"] <= OLD_RULE_FRACTION * case.eps_um  # the old rule would pass it
    unjudged = plan_checks(case, replace(plan, judgement=None), st)
    assert unjudged["verified"] is False and unjudged["verdict"] == checks["verdict"]
    default = case_of(load_file(scenario_file(short_circle_toml, "default.toml")))
    verdict = judge(plan, default.problem)
    assert verdict.verified
    assert plan_checks(default, replace(plan, judgement=verdict), st)["verified"] is True
