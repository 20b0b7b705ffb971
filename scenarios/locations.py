"""Where the repository keeps its committed data: the regression records and results/.

A module of constants only, imported by the modules that read or write those folders
(``scenarios.regression`` and ``scenarios.longrange``), so that neither imports the other
for a path.
"""

from __future__ import annotations

from pathlib import Path as FsPath

REPO_ROOT: FsPath = FsPath(__file__).resolve().parent.parent
"""The repository's root (the folder holding models/, ocp/, scenarios/, tests/, results/)."""
REGRESSION_DIR: FsPath = REPO_ROOT / "tests" / "regression"
"""The regression records, written only by ``make regression-update``."""
REPO_RESULTS: FsPath = REPO_ROOT / "results"
"""The committed output of ``make results`` (gait libraries, stroke families, summaries)."""

__all__ = ["REGRESSION_DIR", "REPO_RESULTS", "REPO_ROOT"]
