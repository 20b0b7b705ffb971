"""Long moves as scenarios (the two-scale planner of :mod:`ocp.longrange`).

* :mod:`scenarios.longrange.spec`: long-range scenario files (a scenario with a [longrange] table);
* :mod:`scenarios.longrange.library`: the gait library of a scenario, its stroke family and the
  verified strokes at hand (every missing piece named with the command that builds it);
* :mod:`scenarios.longrange.run`: ``python -m scenarios solve NAME`` and the ε study;
* :mod:`scenarios.longrange.compare`: ``python -m scenarios compare NAME``;
* :mod:`scenarios.longrange.report`: the long moves' table of results/README.md;
* :mod:`scenarios.longrange.regression`: the regression record of the short move.
"""

from scenarios.longrange import regression
from scenarios.longrange.compare import cmd_compare, compare_longrange
from scenarios.longrange.library import available_strokes, library_folder, load_family, repo_results
from scenarios.longrange.report import is_longrange_summary, longrange_section, smallest_eps_held
from scenarios.longrange.run import LongRangeRun, cmd_solve, eps_study, list_lines, run_planner, solve_longrange
from scenarios.longrange.spec import LongRangeScenario, LongRangeSpecError, get, is_longrange, names, scenario_from_toml

__all__ = [
    "LongRangeRun", "LongRangeScenario", "LongRangeSpecError", "available_strokes", "cmd_compare", "cmd_solve", "compare_longrange",
    "eps_study", "get", "is_longrange", "is_longrange_summary", "library_folder", "list_lines", "load_family", "longrange_section",
    "names", "regression", "repo_results", "run_planner", "scenario_from_toml", "smallest_eps_held", "solve_longrange",
]
