"""How to steer the swimmer: paths, the explicit method, the optimal-control problem and its
collocation (problem, grid, assembly, collocation, nlp, solver, cascade, refine), the one verdict
(verdict, judge, replay), and a sub-package per capability: gait/, longrange/, control/."""
