"""Saving figures: one resolution, one atomic writer, figures that do not apply skipped.

Results are saved before figures are drawn (a figure step that fails must not lose them), and
a figure that does not apply to a result (:class:`ocp.plots.FigureNotApplicable`) is skipped
with a note instead of failing the run.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path as FsPath
from typing import Any

import matplotlib.pyplot as plt
from matplotlib.figure import Figure

from ocp.files import atomic_write
from ocp.interrupts import check_stop
from ocp.plots import FigureNotApplicable

FIGURE_DPI: int = 110
"""Resolution of the PNG figures (dots per inch)."""


def save_with(folder: str | FsPath, name: str, write: Callable[[str], Any]) -> str:
    """``write(tmp_path)`` into ``folder/name`` atomically (no half-written file after an
    interruption); returns ``name``."""
    atomic_write(FsPath(folder) / name, write)
    return name


def save_figure(folder: str | FsPath, name: str, fig: Figure, dpi: int = FIGURE_DPI) -> str:
    """Save ``fig`` as ``folder/name`` atomically at ``dpi`` and close it; returns ``name``."""
    try:
        return save_with(folder, name, lambda f: fig.savefig(f, dpi=dpi))
    finally:
        plt.close(fig)


def save_figures(folder: str | FsPath, makers: Iterable[tuple[str, Callable[[], Figure]]],
                 log: Callable[[str], None] = print) -> tuple[list[str], list[dict[str, str]]]:
    """Draw and save each ``(name, make)`` in turn (a stop request is honoured between two
    figures); a figure whose ``make`` raises FigureNotApplicable is skipped with a note.
    Returns (the names written, the skipped ones as {"figure", "reason"})."""
    written: list[str] = []
    skipped: list[dict[str, str]] = []
    for name, make in makers:
        check_stop("figures")
        try:
            fig = make()
        except FigureNotApplicable as why:
            skipped.append({"figure": name, "reason": str(why)})
            log(f"  figure {name} skipped: {why}")
            continue
        written.append(save_figure(folder, name, fig))
    return written, skipped


__all__ = ["FIGURE_DPI", "save_figure", "save_figures", "save_with"]
