"""The command line's progress lines (scenarios/progress.py): the time-left estimate.

Truth: the estimate's definition (the mean time per finished item so far times the items
left), worked by hand on a clock that the test sets.
"""

from __future__ import annotations

import math

import pytest

from scenarios import progress as pg


def test_time_left_is_the_mean_rate_times_what_is_left() -> None:
    assert pg.time_left_s(30.0, 3, 10) == pytest.approx(70.0, rel=1e-15)  # 10 s each, 7 left
    assert pg.time_left_s(30.0, 10, 10) == 0.0
    assert math.isnan(pg.time_left_s(5.0, 0, 10))  # nothing done yet: unknown


def test_bar_line_says_the_time_left_until_the_end() -> None:
    line = pg.bar_line("solves", 1, 4, 20.0)
    assert line.startswith("solves [" + "#" * (pg.BAR_WIDTH // 4) + " ")
    assert "1/4" in line and line.endswith("about 60 s left")
    assert "left" not in pg.bar_line("solves", 4, 4, 80.0)


def test_cell_counts_line_on_a_set_clock(monkeypatch: pytest.MonkeyPatch) -> None:
    now = [100.0]
    monkeypatch.setattr(pg.time, "perf_counter", lambda: now[0])
    counts = pg.CellCounts("alpha0", total=40, done_before=10, enabled=False, started=now[0])
    assert counts.line() == "[alpha0] 10/40 done, 0 failed, 0 running, about ? left"
    now[0] += 300.0  # 5 cells in 300 s: 60 s each, 25 of this run's 30 left
    counts.done, counts.failed, counts.running = 4, 1, 2
    assert counts.time_left_s() == pytest.approx(25 * 60.0, rel=1e-15)
    assert counts.line() == "[alpha0] 14/40 done, 1 failed, 2 running, about 25.0 min left"
