"""Optimal periodic gaits (strokes) of the magnetic swimmer, verified by re-simulation: the problem,
the gait record, its NLP, solver and verification, the sinusoid baseline, and the library (record,
specification, build algorithm); the figures are in ocp.gait.plots (imported alone: matplotlib)."""

from ocp.gait.guess import CycleGuess
from ocp.gait.library import (
    FIELD_ROW_COMMENT,
    GaitLibrary,
    GaitSpec,
    LibraryBuild,
    baseline,
    build_library,
    comparison,
    reference_starts,
    solve_entries,
)
from ocp.gait.problem import GAIT_MODES, PERIOD_BOUNDS_TAU, GaitProblem
from ocp.gait.record import Gait
from ocp.gait.sinusoid import SinusoidOrbit, SinusoidSearch, best_sinusoid, steady_orbit
from ocp.gait.solver import DEFAULT_GAIT_GRID, GaitSolver
from ocp.gait.verify import VERIFY_CYCLES, VERIFY_RTOL, gait_judgement, verify_gait

__all__ = [
    "CycleGuess",
    "DEFAULT_GAIT_GRID",
    "FIELD_ROW_COMMENT",
    "GAIT_MODES",
    "Gait",
    "GaitLibrary",
    "GaitProblem",
    "GaitSolver",
    "GaitSpec",
    "LibraryBuild",
    "PERIOD_BOUNDS_TAU",
    "SinusoidOrbit",
    "SinusoidSearch",
    "VERIFY_CYCLES",
    "VERIFY_RTOL",
    "baseline",
    "best_sinusoid",
    "build_library",
    "comparison",
    "gait_judgement",
    "reference_starts",
    "solve_entries",
    "steady_orbit",
    "verify_gait",
]
