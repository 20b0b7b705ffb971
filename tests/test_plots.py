"""The GIF writer of ocp.plots: frames, size, timing fields, and each frame drawn once.

No timing is asserted (the time of ``plots.animate`` is a benchmark figure: ``python -m
benchmarks figures``). What is checked has an independent truth:

* the GIF holds the frames asked for, of the figure's size in inches times the dpi, looping
  forever (Pillow's reading of the file);
* without blitting the canvas is drawn once per frame (counted by wrapping its ``draw``);
  with blitting it is drawn once for the whole GIF and each changing artist once per frame;
* a blitted frame has the pixels of the same frame drawn in full (matplotlib's own full draw
  is the truth of what the figure looks like).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path as FsPath
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.text import Text
from PIL import Image

from models.params import SwimmerParams
from ocp import plots
from ocp.paths import Line
from ocp.solution import Solution

FIG_INCHES: tuple[float, float] = (2.0, 1.5)
"""Size of the small test figure (inches)."""
DPI: int = 40
"""Its GIF resolution: 80 × 60 pixels."""
FPS: int = 10
"""Frames per second: 100 ms a frame, a whole number of the GIF's centiseconds."""
N_FRAMES: int = 7
"""Frames of the small GIFs."""
GIF_TICK_MS: int = 10
"""A GIF stores frame durations in hundredths of a second (the GIF89a specification)."""


def _counting(monkeypatch: pytest.MonkeyPatch, owner: Any, name: str, counts: dict[str, int], key: str,
              only: Callable[[Any], bool] = lambda _self: True) -> None:
    """Wrap ``owner.name`` (a method) so that each call (passing ``only``) adds one to counts[key]."""
    original = getattr(owner, name)
    is_class = isinstance(owner, type)

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        if only(args[0] if is_class else owner):
            counts[key] = counts.get(key, 0) + 1
        return original(*args, **kwargs)

    monkeypatch.setattr(owner, name, wrapper)


def _moving_dot() -> tuple[Any, Callable[[int], list[Any]]]:
    """A figure with a dot that moves inside the axes and a title that counts frames."""
    fig, ax = plt.subplots(figsize=FIG_INCHES)
    ax.set_xlim(-1.0, N_FRAMES)
    ax.set_ylim(-1.0, 1.0)
    (dot,) = ax.plot([0.0], [0.0], "o", color="tab:red")

    def update(k: int) -> list[Any]:
        dot.set_data([float(k)], [0.5 * np.sin(k)])
        return [dot, ax.set_title(f"frame {k}", fontsize=6)]

    return fig, update


def _frames(path: FsPath) -> tuple[Image.Image, list[np.ndarray]]:
    """The GIF as Pillow opened it and its frames as RGB arrays."""
    im = Image.open(path)
    frames = []
    for k in range(im.n_frames):
        im.seek(k)
        frames.append(np.asarray(im.convert("RGB")))
    im.seek(0)
    return im, frames


def test_write_gif_frames_size_loop_and_one_draw_per_frame(tmp_path: FsPath, monkeypatch: pytest.MonkeyPatch) -> None:
    fig, update = _moving_dot()
    counts: dict[str, int] = {}
    _counting(monkeypatch, fig.canvas, "draw", counts, "canvas")
    out = tmp_path / "dot.gif"
    plots.write_gif(fig, update, N_FRAMES, out, FPS, DPI)
    assert counts["canvas"] == N_FRAMES
    im, frames = _frames(out)
    assert im.n_frames == N_FRAMES
    assert im.size == (round(FIG_INCHES[0] * DPI), round(FIG_INCHES[1] * DPI))
    assert im.info["loop"] == 0  # 0: forever
    assert im.info["duration"] == 1000 // FPS // GIF_TICK_MS * GIF_TICK_MS
    # every frame is its own drawing (the dot moved): no frame aliases the canvas's buffer
    assert all(not np.array_equal(a, b) for a, b in zip(frames, frames[1:]))
    assert fig.dpi == plt.rcParams["figure.dpi"]  # the figure's own dpi is restored
    plt.close(fig)


def test_blit_draws_the_figure_once_and_each_artist_once_per_frame(tmp_path: FsPath, monkeypatch: pytest.MonkeyPatch) -> None:
    fig, update = _moving_dot()
    plots.write_gif(fig, update, N_FRAMES, tmp_path / "full.gif", FPS, DPI)
    plt.close(fig)
    fig, update = _moving_dot()
    dot = fig.axes[0].lines[0]
    counts: dict[str, int] = {}
    _counting(monkeypatch, fig.canvas, "draw", counts, "canvas")
    _counting(monkeypatch, dot, "draw", counts, "dot")
    plots.write_gif(fig, update, N_FRAMES, tmp_path / "blit.gif", FPS, DPI, blit=True)
    assert counts == {"canvas": 1, "dot": N_FRAMES}
    assert not dot.get_animated()  # left as an ordinary artist, showing the last frame
    _, full = _frames(tmp_path / "full.gif")
    _, blit = _frames(tmp_path / "blit.gif")
    assert len(blit) == N_FRAMES
    for k, (a, b) in enumerate(zip(full, blit)):
        assert np.array_equal(a, b), f"frame {k}: {(a != b).any(axis=2).sum()} pixels differ from the full draw"
    plt.close(fig)


def test_write_gif_rejects_bad_input(tmp_path: FsPath) -> None:
    fig, update = _moving_dot()
    for kw, name in (({"n_frames": 0}, "n_frames"), ({"fps": True}, "fps"), ({"dpi": 2.5}, "dpi")):
        args = {"n_frames": N_FRAMES, "fps": FPS, "dpi": DPI, **kw}
        with pytest.raises(ValueError, match=name):
            plots.write_gif(fig, update, path_gif=tmp_path / "bad.gif", **args)
    with pytest.raises(ValueError, match="must return the artists"):
        plots.write_gif(fig, lambda k: None, N_FRAMES, tmp_path / "bad.gif", FPS, DPI, blit=True)
    assert not (tmp_path / "bad.gif").exists()
    plt.close(fig)


def _straight_solution() -> Solution:
    """A swimmer sliding along a line at rest shape: enough of a Solution to animate."""
    params = SwimmerParams.paper()
    t = np.linspace(0.0, 1.0, 11)
    Z = np.zeros((len(t), params.n_states))
    Z[:, 0] = 2.0 * t
    Z[:, 3:] = params.rest_angles_rad
    return Solution(method="explicit", params=params, t=t, Z=Z, H=np.zeros((len(t), 2)), D=np.ones(len(t)),
                    status="completed", success=True, path=Line(speed_um_per_s=2.0), T_s=1.0)


def test_animate_draws_each_frame_once(tmp_path: FsPath, monkeypatch: pytest.MonkeyPatch) -> None:
    counts: dict[str, int] = {}
    _counting(monkeypatch, FigureCanvasAgg, "draw", counts, "canvas")
    # the frame titles ("t = … s"): drawn once per frame (matplotlib's FuncAnimation and
    # PillowWriter drew each frame twice)
    _counting(monkeypatch, Text, "draw", counts, "title", only=lambda text: text.get_text().startswith("t = "))
    n = 5
    fig = plots.animate(_straight_solution(), tmp_path / "swimmer.gif", n_frames=n)
    assert counts == {"canvas": 1, "title": n}
    im, frames = _frames(tmp_path / "swimmer.gif")
    assert im.n_frames == n
    w_in, h_in = fig.get_size_inches()
    assert im.size == (round(w_in * 80), round(h_in * 80))  # animate's default dpi = 80
    assert im.size == (400, 320)  # the demo's GIF (results/rescue_line/swimmer.gif) keeps its size
    assert not np.array_equal(frames[0], frames[-1])  # the swimmer moved
    plt.close(fig)
