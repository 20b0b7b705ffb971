"""Benchmarks: sections listed in :mod:`benchmarks.registry`, each a module that measures one
part of the product and writes ``results/benchmark*.json`` with its targets (``python -m
benchmarks``, ``make bench``). The solver section compares the product on the fixed benchmark
problem (:mod:`benchmarks.problem`) with the textbook CasADi reference (:mod:`benchmarks.textbook`)."""
