"""How to steer the swimmer: paths, the explicit method, collocation, linear analysis."""
