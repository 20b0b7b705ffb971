"""The benchmark sections: one registry, each section a module imported only when it runs.

A section module has ``run(quick: bool = False, ...) -> dict`` (its JSON-ready figures) and
may have ``format_report(data) -> str`` (its tables, printed and stored under "report") and
``add_options(parser)`` (options of its own, passed to ``run`` as keywords). A section whose
module is not in this checkout is listed as missing and skipped: nothing else depends on it.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from types import ModuleType

MAIN_OUT: str = "results/benchmark.json"
"""The file of the solver section, which the gait and figure sections share (under their keys)."""


@dataclass(frozen=True)
class Section:
    """One benchmark section.

    Attributes:
        name: its name on the command line (``python -m benchmarks NAME``).
        module: the module that measures it (imported by name when it runs).
        summary: what it measures, one line.
        out: the JSON file a full run writes (relative to the working directory).
        key: None when the section is the whole file (but for the entries of other sections
            sharing it); else the entry of ``out`` it writes.
        default: part of ``python -m benchmarks`` (what ``make bench`` runs).
        quick: it has a ``--quick`` mode (tiny sizes for the test suite; timings meaningless).
    """

    name: str
    module: str
    summary: str
    out: str
    key: str | None = None
    default: bool = True
    quick: bool = True


SECTIONS: tuple[Section, ...] = (
    Section("solver", "benchmarks.solver", "the benchmark problem: scaling in N, against the textbook, warm starts, "
            "the explicit method, profiles, and the speed work (verified from rest, cascade, refinement, fatrop)", MAIN_OUT),
    Section("sweeps", "benchmarks.sweeps", "sweep throughput and per-cell overhead, serially and on a local Dask cluster",
            "results/benchmark_sweeps.json"),
    Section("gaits", "benchmarks.gaits", "one gait solve and a library of 15 gaits", MAIN_OUT, key="gaits"),
    Section("figures", "benchmarks.figures", "the demo's animated GIF (plots.animate, 60 frames)", MAIN_OUT, key="figures"),
    Section("propagate", "benchmarks.propagate", "re-simulation: the compiled propagator against CVODES",
            "results/benchmark_propagate.json"),
    Section("longrange", "benchmarks.longrange", "the two-scale planner: planning, correction and re-simulation, memory",
            "results/benchmark_longrange.json", quick=False),
    Section("execution", "benchmarks.execution", "executing plans: TVLQR gains, one executed run, the 100-draw study",
            "results/benchmark_execution.json"),
)
"""Every section, in the order ``python -m benchmarks`` runs them."""


def names() -> list[str]:
    """The sections' names, in run order."""
    return [s.name for s in SECTIONS]


def get(name: str) -> Section:
    """The section called ``name``, or a ValueError naming it and the known ones."""
    for s in SECTIONS:
        if s.name == name:
            return s
    raise ValueError(f"unknown benchmark section {name!r}; known: {', '.join(names())}")


def default_sections(quick: bool) -> list[Section]:
    """What ``python -m benchmarks`` runs: the default sections (with ``quick``, those that
    have a quick mode)."""
    return [s for s in SECTIONS if s.default and (s.quick or not quick)]


def load(section: Section) -> ModuleType | None:
    """The section's module, or None when this checkout has no such module (an error inside
    an existing module is raised as it is)."""
    try:
        return importlib.import_module(section.module)
    except ModuleNotFoundError as exc:
        if exc.name == section.module:
            return None
        raise


def shared_keys(section: Section) -> list[str]:
    """The entries that other sections write into ``section``'s file (kept when it is rewritten)."""
    return [s.key for s in SECTIONS if s.out == section.out and s.key is not None and s is not section]


__all__ = ["MAIN_OUT", "SECTIONS", "Section", "default_sections", "get", "load", "names", "shared_keys"]
