"""The section ``figures`` of ``python -m benchmarks``: the time of the demo's animated GIF.

``plots.animate`` on the committed plan of the demo (``results/rescue_line/ocp``, the plan
``make demo`` draws) with the demo's settings (60 frames, 15 fps, 80 dpi), into a temporary
folder: wall and CPU time (best of 3), the full Agg draws of the figure it made (counted by
wrapping ``FigureCanvasAgg.draw`` for the call), and the GIF's frames and size as Pillow reads
them back. Target: at most 1.5 s for the 60 frames. ``--quick`` draws 5 frames once (for the
test suite; timings meaningless; no target). The figures go to the "figures" entry of
``results/benchmark.json`` (:mod:`benchmarks.registry`).
"""

from __future__ import annotations

import contextlib
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path as FsPath
from typing import Any

import matplotlib.pyplot as plt
from matplotlib.backends.backend_agg import FigureCanvasAgg
from PIL import Image

from benchmarks import core
from benchmarks.core import Log, best_of
from benchmarks.report import target, target_lines
from ocp import plots
from ocp.solution import Solution

DEMO_PLAN: str = "results/rescue_line/ocp"
"""The demo's plan as ``make results`` saved it (relative to the working directory)."""
GIF_FRAMES: int = 60
"""Frames of the demo's GIF (``plots.animate``'s default)."""
QUICK_FRAMES: int = 5
"""Frames of a quick run."""
REPEATS: int = 3
"""Calls of a full run (the least wall and CPU time are kept)."""
TARGET_ANIMATE_S: float = 1.5
"""Target: the demo's 60-frame GIF in at most this wall time (s)."""


@contextlib.contextmanager
def _counting_draws() -> Iterator[dict[str, int]]:
    """Count full Agg draws of any figure for the duration (``counts["draws"]``)."""
    counts = {"draws": 0}
    original = FigureCanvasAgg.draw

    def draw(self: FigureCanvasAgg, *args: Any, **kwargs: Any) -> Any:
        counts["draws"] += 1
        return original(self, *args, **kwargs)

    FigureCanvasAgg.draw = draw  # type: ignore[method-assign]
    try:
        yield counts
    finally:
        FigureCanvasAgg.draw = original  # type: ignore[method-assign]


def run(quick: bool = False, log: Log = core.log, plan: str = DEMO_PLAN) -> dict[str, Any]:
    """The GIF of ``plan`` (a saved Solution) timed; JSON-ready, with the target."""
    if not FsPath(plan).with_suffix(".json").exists():
        raise FileNotFoundError(f"no saved plan at {plan!r}: run `python -m scenarios solve rescue_line --out results` first")
    sol = Solution.load(plan)
    n = QUICK_FRAMES if quick else GIF_FRAMES
    repeats = 1 if quick else REPEATS
    data: dict[str, Any] = {"meta": core.machine_meta(quick), "plan": plan}
    with tempfile.TemporaryDirectory(prefix="bench_figures_") as tmp:
        gif = FsPath(tmp) / "swimmer.gif"
        with _counting_draws() as counts:
            _, wall, cpu = best_of(lambda: plt.close(plots.animate(sol, gif, n_frames=n)), repeats)
        with Image.open(gif) as im:
            frames, size = im.n_frames, list(im.size)
    data["animate"] = {"n_frames": n, "repeats": repeats, "wall_s": wall, "cpu_s": cpu, "agg_draws_per_gif": counts["draws"] / repeats,
                       "gif_frames": frames, "gif_size_px": size}
    log(f"  plots.animate, {n} frames: {wall:.2f} s wall, {cpu:.2f} s CPU (best of {repeats}), "
        f"{counts['draws'] / repeats:g} Agg draws per GIF, {frames} frames of {size[0]}x{size[1]} px")
    data["targets"] = [] if quick else [target(f"plots.animate: the demo's {GIF_FRAMES}-frame GIF in <= {TARGET_ANIMATE_S:g} s wall",
                                               wall, "s", wall <= TARGET_ANIMATE_S)]
    data["meta"]["loadavg_end"] = core.loadavg()
    return data


def format_report(data: dict[str, Any]) -> str:
    """The section as text."""
    a = data["animate"]
    L = [f"Figures: plots.animate on {data['plan']} (wall and CPU s, best of {a['repeats']})",
         f"  {a['n_frames']} frames: {a['wall_s']:.2f} s wall, {a['cpu_s']:.2f} s CPU, {a['agg_draws_per_gif']:g} full Agg draws per GIF; "
         f"the GIF has {a['gif_frames']} frames of {a['gif_size_px'][0]}x{a['gif_size_px'][1]} px"]
    return "\n".join(L + target_lines(data["targets"])) + "\n"


__all__ = ["format_report", "run"]


if __name__ == "__main__":  # python -m benchmarks.figures: the same as python -m benchmarks figures
    from benchmarks.__main__ import main

    sys.exit(main(["figures", *sys.argv[1:]]))
