"""The correction loop (ocp/longrange/correction.py): why its fields are anchored to the plan's
headings, and its settings.

The gait library and its stroke family are the committed ones of results/ (the library the
long-range scenarios use, and the family.json saved beside their results), so that no test
pays for a gait optimisation or a family fit. Truths: the family's one-cycle heading multiplier (measured once by finite
differences) against a 20-cycle CVODES run; rotation invariance for the field turned with the
heading error.
"""

from __future__ import annotations

import math
from pathlib import Path as FsPath

import numpy as np
import pytest

from models.simulate import simulate_nd
from models.swimmer import build_model
from ocp.longrange.correction import WindowSettings
from ocp.longrange.family import OUTPUTS, steady_cycle
from ocp.longrange.synthesis import cycle_fields
from scenarios.longrange import get, load_family

ROOT = FsPath(__file__).resolve().parents[1]
SHORT = ROOT / "tests" / "data" / "longrange_short.toml"


@pytest.fixture(scope="module")
def short():
    return get(str(SHORT))


@pytest.fixture(scope="module")
def model(short):
    return build_model(short.base.params)


@pytest.fixture(scope="module")
def family(short, model):
    fam, info = load_family(short, ROOT / "results", model, log=lambda _s: None)
    assert info["family_source"] != "fitted", "the committed family.json of the scenarios' library is missing"
    return fam



LOCK_CYCLES: int = 20
"""Cycles of the locking test: long enough for the heading error to fall measurably
(μ^20 ≈ 0.3 for the family's straight stroke at a = 0.7)."""
LOCK_PERTURBATION_RAD: float = 0.01
"""Start heading error of the locking test: small enough for the linear one-cycle map
(the error's decay then agrees with μ^k to a few per cent), large against CVODES's 1e-10."""


def test_field_anchored_to_the_plan_pulls_the_heading_back(family, model):
    """Why the correction rotates each cycle's field to the plan's heading (anchor
    "planned"): a straight stroke of the family repeated LOCK_CYCLES times from its steady
    start state with the start heading off by δ, its field anchored to the unperturbed
    headings, is pulled back onto them: the heading error after k cycles is δ·μ^k, μ the
    family's one-cycle multiplier (measured once, on one cycle, by finite differences;
    checked here over 20 cycles of a CVODES run, to 10 % of the decay; 4.3 % measured). The
    same stroke with every field rotated to the measured heading (anchor "measured": by
    rotation invariance, the reference's headings + δ) turns with the error, which stays δ
    (to CVODES's tolerance)."""
    a = 0.7
    s = family.straight_steer(a)
    assert s is not None
    _, Z = steady_cycle(model, family.t_cycle, family.field_start(s, a), family.alpha_guess(s, a))
    mu = math.exp(float(family.evaluate(s, a)[0, OUTPUTS.index("log_growth")]))
    assert mu < 1.0, "the library's straight stroke no longer locks onto the field"
    U = np.tile([s, a], (LOCK_CYCLES, 1))
    theta = np.zeros(LOCK_CYCLES)  # the straight stroke turns by < 1e-6 rad per cycle
    t = np.concatenate([[0.0]] + [k * family.period + family.t_cycle[1:] for k in range(LOCK_CYCLES)])
    z0 = Z[0].copy()
    z0[2] += LOCK_PERTURBATION_RAD
    res = simulate_nd(model, z0, t, cycle_fields(family, U, theta), frame="lab", kind="pwc")
    ref = simulate_nd(model, Z[0], t, cycle_fields(family, U, theta), frame="lab", kind="pwc")
    assert res.success and ref.success
    err = np.abs(res.Z[:: family.n_intervals, 2] - ref.Z[:: family.n_intervals, 2]) / LOCK_PERTURBATION_RAD
    expected = mu ** np.arange(LOCK_CYCLES + 1)
    assert err[-1] < 0.5, err[-1]
    assert np.all(np.abs(err[5:] - expected[5:]) <= 0.1 * (1.0 - expected[5:])), np.column_stack([err, expected])[5:]
    turned = simulate_nd(model, z0, t, cycle_fields(family, U, theta + LOCK_PERTURBATION_RAD), frame="lab", kind="pwc")
    assert turned.success
    kept = np.abs(turned.Z[:: family.n_intervals, 2] - ref.Z[:: family.n_intervals, 2]) / LOCK_PERTURBATION_RAD
    assert np.max(np.abs(kept - 1.0)) < 1e-6, kept


def test_window_settings_reject_bad_values():
    """Bad correction settings name the field and the value."""
    with pytest.raises(ValueError, match="anchor"):
        WindowSettings(anchor="body")
    with pytest.raises(ValueError, match="replan_threshold"):
        WindowSettings(replan_threshold=-1.0)
    with pytest.raises(ValueError, match="track_weight"):
        WindowSettings(track_weight=float("nan"))
