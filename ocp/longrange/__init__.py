"""Long moves: a two-scale planner on optimal gaits, verified end to end.

* :mod:`ocp.longrange.family`: the smooth stroke family spanned by a gait library;
* :mod:`ocp.longrange.cycles`: the cycle-scale model on SE(2) and its CasADi/Ipopt problem;
* :mod:`ocp.longrange.synthesis`: the lab-frame field of a sequence of cycles;
* :mod:`ocp.longrange.correction`: the plan closed on the re-simulated dynamics, window by window;
* :mod:`ocp.longrange.curve` and :mod:`ocp.longrange.verify`: the path as a curve, and the one
  end-to-end re-simulation that decides whether a move was followed;
* :mod:`ocp.longrange.planner`: :func:`plan_long_move`, all of the above in order;
* :mod:`ocp.longrange.plots`: its figures.
"""

from ocp.longrange.family import GaitFamily, fit_family
from ocp.longrange.planner import LongRangeInfeasible, LongRangeResult, LongRangeSettings, plan_long_move

__all__ = ["GaitFamily", "LongRangeInfeasible", "LongRangeResult", "LongRangeSettings", "fit_family", "plan_long_move"]
