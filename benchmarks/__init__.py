"""Benchmarks of the optimal-control solver: the fixed benchmark problem
(:mod:`benchmarks.problem`), the textbook CasADi reference (:mod:`benchmarks.textbook`)
and the run that compares them (``python -m benchmarks``, ``make bench``)."""
