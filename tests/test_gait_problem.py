"""Tests of ocp.gait.problem: a GaitProblem rejects every bad value with a ValueError naming it."""

from __future__ import annotations

import pytest

from models.params import SwimmerParams
from ocp.gait import GaitProblem


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"mode": "sprint"}, "mode"),
        ({"hmax_mT": 0.0}, "hmax_mT"),
        ({"hmax_mT": float("nan")}, "hmax_mT"),
        ({"mode": "primitive"}, "g"),
        ({"g": (1.0, 0.0, 0.0)}, "primitive"),
        ({"mode": "efficiency"}, "min_speed_um_per_s"),
        ({"min_speed_um_per_s": 10.0}, "efficiency"),
        ({"period_s": -1.0}, "period_s"),
        ({"period_s": 1e-4, "period_bounds_s": (1e-5, 1e-4)}, "not both"),
        ({"period_bounds_s": (2e-4, 1e-4)}, "period_bounds_s"),
        ({"delta": -0.1}, "delta"),
        ({"alpha_margin_rad": 4.0}, "alpha_margin_rad"),
        ({"name": "a/b"}, "name"),
        ({"turn_rad": "left"}, "turn_rad"),
    ],
)
def test_problem_rejects_bad_values(paper_params: SwimmerParams, kwargs: dict, field: str) -> None:
    base = {"hmax_mT": 50.0}
    base.update(kwargs)
    with pytest.raises(ValueError, match=field):
        GaitProblem(paper_params, **base)
