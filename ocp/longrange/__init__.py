"""Long moves: a two-scale planner on optimal gaits, verified end to end.

* :mod:`ocp.longrange.family`: the smooth stroke family spanned by a gait library;
* :mod:`ocp.longrange.feasibility`: is a move possible under a bound and a tube (the speed
  needed against the fastest verified straight stroke and the strokes that fit the tube);
* :mod:`ocp.longrange.cycles`: the cycle-scale model on SE(2) and its CasADi/Ipopt problem;
* :mod:`ocp.longrange.synthesis`: the lab-frame field of a sequence of cycles;
* :mod:`ocp.longrange.correction`: the plan closed on the re-simulated dynamics, window by window;
* :mod:`ocp.longrange.curve` and :mod:`ocp.longrange.verify`: the path as a curve, and the one
  end-to-end re-simulation that decides whether a move was followed (the verdict record);
* :mod:`ocp.longrange.result`: what a move is asked and what it gives;
* :mod:`ocp.longrange.planner`: :func:`plan_long_move`, all of the above in order;
* :mod:`ocp.longrange.plots`: its figures.
"""

from ocp.longrange.family import GaitFamily, fit_family
from ocp.longrange.feasibility import LongRangeInfeasible, Stroke, straight_strokes
from ocp.longrange.planner import plan_long_move
from ocp.longrange.result import LongRangeResult, LongRangeSettings, LongRangeStopped

__all__ = [
    "GaitFamily", "LongRangeInfeasible", "LongRangeResult", "LongRangeSettings", "LongRangeStopped", "Stroke", "fit_family",
    "plan_long_move", "straight_strokes",
]
