"""The swimmer: parameters, units, the CasADi model, simulation and linearisation."""

from models.linearize import Linearisation, linearise
from models.params import AlignedRestWarning, SwimmerParams
from models.simulate import SimulationResult, simulate, simulate_nd
from models.swimmer import Swimmer, SwimmerModel, build_model, joint_positions
from models.units import Scales

__all__ = [
    "AlignedRestWarning",
    "Linearisation",
    "Scales",
    "SimulationResult",
    "Swimmer",
    "SwimmerModel",
    "SwimmerParams",
    "build_model",
    "joint_positions",
    "linearise",
    "simulate",
    "simulate_nd",
]
