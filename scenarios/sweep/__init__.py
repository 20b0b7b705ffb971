"""Design and parameter sweeps: ``python -m scenarios sweep SPEC`` (the README's "Sweeps").

The sub-package, one module per responsibility, each depending only on those before it:

* :mod:`~scenarios.sweep.cells`: what one cell computes (the kinds: explicit, ocp, kalman,
  gait) and the pure cell function; the records both executors share (RowSink, ClusterLost);
* :mod:`~scenarios.sweep.spec`: sweep files, expanded into cells and validated;
* :mod:`~scenarios.sweep.plots`: the figure and the best cells, from a table;
* :mod:`~scenarios.sweep.run`: the run (tables, resumption, the serial executor, sweep.json)
  and the command;
* :mod:`~scenarios.sweep.dask`: the Dask executor and the local cluster (imported only when
  a sweep runs on Dask);
* :mod:`~scenarios.sweep.report`: the Sweeps section of results/README.md.

This facade re-exports what callers use.
"""

from __future__ import annotations

from scenarios.sweep.cells import CELL_CODE_VERSION, CELL_FAILED, CELL_OK, KINDS, CellKind, ClusterLost
from scenarios.sweep.run import (
    TABLE_CSV,
    TABLE_PARQUET,
    SweepOutcome,
    command,
    load_table,
    plan,
    run_sweep,
    spread_order,
    sweep_dir,
)
from scenarios.sweep.spec import SweepSpec, SweepSpecError, cell_key, load_spec, spec_from_dict

__all__ = [
    "CELL_CODE_VERSION",
    "CELL_FAILED",
    "CELL_OK",
    "KINDS",
    "TABLE_CSV",
    "TABLE_PARQUET",
    "CellKind",
    "ClusterLost",
    "SweepOutcome",
    "SweepSpec",
    "SweepSpecError",
    "cell_key",
    "command",
    "load_spec",
    "load_table",
    "plan",
    "run_sweep",
    "spec_from_dict",
    "spread_order",
    "sweep_dir",
]
