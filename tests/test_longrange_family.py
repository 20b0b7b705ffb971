"""The stroke family (ocp/longrange/family.py) and the field synthesis (ocp/longrange/synthesis.py).

The gait library and its stroke family are the committed ones of results/ (the library the
long-range scenarios use, and the family.json saved beside their results), so that no test
pays for a gait optimisation or a family fit. Truths: the saved family against a node re-measured by CVODES here (a committed
file recomputed); the synthesised field is the start-frame field rotated by the heading
(models.frames.rotation, a second code path) and within the bound.
"""

from __future__ import annotations

import math
from pathlib import Path as FsPath

import numpy as np
import pytest

from models.frames import rotation
from models.swimmer import build_model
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


def test_family_node_recomputed(family, model):
    """A node of the saved family re-measured by CVODES here: the same steady cycle, to the
    orbit tolerance (1e-8 rad on the shape) times the figures' sensitivity (O(1))."""
    i, j = family.s_nodes.size // 3, family.a_nodes.size - 2
    s, a = float(family.s_nodes[i]), float(family.a_nodes[j])
    fig, _ = steady_cycle(model, family.t_cycle, family.field_start(s, a), family.alpha_guess(s, a))
    assert np.allclose(fig.row(), family.table[i, j], rtol=1e-6, atol=1e-7)
    # the interpolant passes through its nodes (cubic B-spline interpolation)
    assert np.allclose(family.evaluate(s, a)[0, [0, 1, 2, 4, 5, 6, 7]], family.table[i, j, [0, 1, 2, 4, 5, 6, 7]], atol=1e-9)
    # and the energy is a² times the blend's, exactly
    assert math.isclose(family.evaluate(s, a)[0, OUTPUTS.index("energy")], family.energy_exact(s, a), rel_tol=1e-3)


def test_field_synthesis_rotates_and_bounds(family):
    """A cycle's lab field is its start-frame field rotated by the heading; |H| ≤ a·Hmax."""
    U = np.array([[0.3, 0.8], [-0.7, 1.0]])
    th = np.array([0.4, -2.0])
    H = cycle_fields(family, U, th).reshape(2, family.n_intervals, 2)
    for k in range(2):
        back = H[k] @ rotation(th[k])  # r_{−θ} applied to row vectors
        assert np.allclose(back, family.field_start(*U[k]), atol=1e-15)
        hmax = U[k, 1] * family.hmax_mT / family.params.scales.field_mT
        assert np.max(np.linalg.norm(H[k], axis=1)) <= hmax * (1 + 1e-12)
