"""Executing a plan on a swimmer that is not the nominal one: feedback, simulation, the study.
plan, linearise, tvlqr, mpc: the reference, its lab-playback linearisation, time-varying LQR, re-planning;
truth, execution: the perturbed noisy swimmer and one execution; study, stats, records, workers, plots: the Monte Carlo study.
"""

from ocp.control.execution import Controller, Execution, ExecutionSettings, execute
from ocp.control.linearise import DiscreteLinearisation, discretise, lab_jacobians
from ocp.control.mpc import MpcController, MpcSettings, ReplanRecord
from ocp.control.plan import FeedbackGrid, default_hmax_mT, feedback_grid, resimulated_plan
from ocp.control.study import METHODS, StudyCase, StudySettings, draw_rows, make_mpc_plan, make_plan, plan_checks
from ocp.control.truth import TrueSwimmer, diffusion_coefficients, thermal_number, true_swimmer
from ocp.control.tvlqr import LqrWeights, OpenLoopController, Tvlqr, TvlqrController, tvlqr

__all__ = [
    "METHODS",
    "Controller",
    "DiscreteLinearisation",
    "Execution",
    "ExecutionSettings",
    "FeedbackGrid",
    "LqrWeights",
    "MpcController",
    "MpcSettings",
    "OpenLoopController",
    "ReplanRecord",
    "StudyCase",
    "StudySettings",
    "TrueSwimmer",
    "Tvlqr",
    "TvlqrController",
    "default_hmax_mT",
    "diffusion_coefficients",
    "discretise",
    "draw_rows",
    "execute",
    "feedback_grid",
    "lab_jacobians",
    "make_mpc_plan",
    "make_plan",
    "plan_checks",
    "resimulated_plan",
    "thermal_number",
    "true_swimmer",
    "tvlqr",
]
