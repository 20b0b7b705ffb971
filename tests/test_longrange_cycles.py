"""The cycle-scale model and its NLP (ocp/longrange/cycles.py).

The gait library and its stroke family are the committed ones of results/ (the library the
long-range scenarios use, and the family.json saved beside their results), so that no test
pays for a gait optimisation or a family fit. Truths:

* the cycle-scale model (Remark 1's composition of rigid motions) against CVODES on a few
  cycles of library gaits: per-cycle pose errors within the gait library's own verified
  accuracy (VERIFY_RTOL of the cycle's motion);
* invariance (Remark 1): a rotated and translated path gives the rotated, translated plan.
"""

from __future__ import annotations

import math
from pathlib import Path as FsPath

import numpy as np
import pytest

from models.frames import rotation
from models.simulate import simulate
from models.swimmer import build_model
from ocp.gait import VERIFY_RTOL, GaitLibrary
from ocp.longrange.curve import Curve
from ocp.longrange.cycles import CycleNLP, initial_guess
from ocp.longrange.family import family_gaits
from ocp.paths import Line
from scenarios.longrange import get, library_folder, load_family

ROOT = FsPath(__file__).resolve().parents[1]
SHORT = ROOT / "tests" / "data" / "longrange_short.toml"


@pytest.fixture(scope="module")
def short():
    return get(str(SHORT))


@pytest.fixture(scope="module")
def model(short):
    return build_model(short.base.params)


@pytest.fixture(scope="module")
def library(short):
    return GaitLibrary.load(library_folder(short, ROOT / "results"))


@pytest.fixture(scope="module")
def family(short, model):
    fam, info = load_family(short, ROOT / "results", model, log=lambda _s: None)
    assert info["family_source"] != "fitted", "the committed family.json of the scenarios' library is missing"
    return fam


@pytest.mark.parametrize("which", ["straight", "left"])
def test_cycle_model_against_cvodes(library, model, which):
    """Four cycles of one library gait (the straightest, and the tightest left turn) from its
    start state, each cycle's field rotated to the heading the cycle model predicts for its
    start: per cycle, the re-simulated rigid motion in the swimmer's frame agrees with the
    gait's g to the library's verified accuracy (VERIFY_RTOL of |Δp| + ℓ|Δθ|, the measure the
    gaits were verified with), and the composed poses (Remark 1) follow the re-simulation to
    the sum of those errors, each turned by the heading error reached so far (≤ the sum too).

    A switch between different gaits starts a cycle off its steady shape: that transient is
    outside the cycle model and is what the correction loop removes (not tested here)."""
    gaits = family_gaits(library)
    g = min(gaits, key=lambda g: abs(g.turn_rad)) if which == "straight" else max(gaits, key=lambda g: g.turn_rad)
    cycles = 4
    L = library.params.length_um
    pose = np.zeros(3)
    poses = [pose]
    rows, t = [], [0.0]
    for _ in range(cycles):
        rows.append(g.lab_field_mT(pose[2])[:-1])
        t.extend(t[-1] + g.t_s[1:])
        pose = np.array(g.compose(tuple(pose)))
        poses.append(pose)
    res = simulate(model, g.start_state(), np.array(t), np.vstack(rows), frame="lab", kind="pwc")
    assert res.success
    ends = res.Z[:: g.n_intervals]
    scale = math.hypot(g.g[0], g.g[1]) + L * abs(g.turn_rad)
    for k in range(cycles):
        local = rotation(ends[k, 2]).T @ (ends[k + 1, 0:2] - ends[k, 0:2])
        err = np.linalg.norm(local - np.array(g.g[0:2])) + L * abs(ends[k + 1, 2] - ends[k, 2] - g.turn_rad)
        assert err <= VERIFY_RTOL * scale, (k, g.name, err / scale)
    drift = np.linalg.norm(ends[-1, 0:2] - poses[-1][0:2]) + L * abs(ends[-1, 2] - poses[-1][2])
    assert drift <= VERIFY_RTOL * scale * cycles * (1 + VERIFY_RTOL * cycles)


def test_plan_invariance(family):
    """Remark 1: the cycle-scale plan of a path rotated by φ and translated by b is the plan
    rotated and translated (same controls; the free start heading turned by φ), to Ipopt's
    tolerance. The move is the short scenario's (800 um/s, plan tube 3 um) over 60 cycles."""
    sc = family.params.scales
    L, tau = sc.length_um, sc.time_s
    K = 60
    T = K * family.period * tau
    base = Line(start_um=(0.0, 0.0), direction_rad=0.0, speed_um_per_s=800.0)
    phi, b = 0.9, np.array([12.0, -5.0])
    moved = Line(start_um=tuple(b), direction_rad=phi, speed_um_per_s=800.0)
    sols = []
    for path in (base, moved):
        curve = Curve.from_path(path, T)
        X0 = np.array([*curve.points[0] / L, 0.0])
        guess = initial_guess(family, curve.t / tau, curve.points / L, curve.tangent_angle(curve.t), curve.curvature(curve.t) * L,
                              K, 0.6, X0, True, curve.length_um / L)
        nlp = CycleNLP(family, path.functions(sc).p, T / tau, K)
        sols.append(nlp.solve(guess, X0, theta_free=True, eps_plan=3.0 / L, eps_end=0.75 / L, a_max=1.0, smoothness=100.0))
    a, c = sols
    assert a.success and c.success, (a.status, c.status)
    R = rotation(phi)
    mapped = a.X[:, 0:2] @ R.T + b / L
    # Ipopt's tol 1e-8 on the scaled KKT: the controls agree to ~1e-6, the poses to ~1e-6 ℓ
    assert np.max(np.abs(c.U - a.U)) < 1e-5
    assert np.max(np.abs(c.X[:, 0:2] - mapped)) < 1e-5
    assert np.max(np.abs(c.X[:, 2] - a.X[:, 2] - phi)) < 1e-5
