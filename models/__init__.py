"""What the swimmer is and how it moves under a given field: parameters and units (params,
units), the RFT model as CasADi Functions (swimmer), the small planar maths (frames), the fast
propagator and the CVODES reference (propagate, stepping, simulate), linearisation, the compile cache."""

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
