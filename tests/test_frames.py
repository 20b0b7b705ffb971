"""The small planar mathematics (models.frames), against independent truths.

Truths used: the rotation group's laws (r_a r_b = r_{a+b}, r_θ orthogonal with det 1); the
field conversions are each other's inverse and keep |H|; SE(2) is a group (composition is
associative, inverse undoes, relative recovers the motion) and composing with a motion given
in the start frame is Remark 1 of the paper: rotating the start pose by φ rotates the end
position about the origin by φ; the batched exponential against scipy.linalg.expm (Padé).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import scipy.linalg

from models.frames import (
    body_to_lab,
    compose,
    compose_sym,
    expm_batch,
    inverse,
    lab_to_body,
    relative,
    rotate,
    rotation,
)

RNG_SEED: int = 7
"""Seed of the random test data."""


def test_rotations_form_a_group() -> None:
    rng = np.random.default_rng(RNG_SEED)
    a, b = rng.uniform(-4, 4, 50), rng.uniform(-4, 4, 50)
    Ra, Rb = rotation(a), rotation(b)
    np.testing.assert_allclose(Ra @ Rb, rotation(a + b), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(Ra), 1.0, atol=1e-14)
    np.testing.assert_allclose(Ra @ np.swapaxes(Ra, -1, -2), np.broadcast_to(np.eye(2), Ra.shape), atol=1e-14)
    v = rng.standard_normal((50, 2))
    np.testing.assert_allclose(rotate(v, a), np.einsum("kij,kj->ki", Ra, v), atol=1e-14)
    np.testing.assert_allclose(rotation(math.pi / 2) @ [1.0, 0.0], [0.0, 1.0], atol=1e-15)  # e_x turns to e_y


def test_field_conversions_are_inverse_and_keep_the_magnitude() -> None:
    rng = np.random.default_rng(RNG_SEED + 1)
    H = rng.standard_normal((40, 2)) * 50.0
    th = rng.uniform(-math.pi, math.pi, 40)
    lab = body_to_lab(H, th)
    np.testing.assert_allclose(lab_to_body(lab, th), H, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(lab, axis=1), np.linalg.norm(H, axis=1), rtol=1e-14)
    # H∥ along S1: in the lab it points along (cos θ, sin θ)
    np.testing.assert_allclose(body_to_lab(np.array([[1.0, 0.0]]), 0.3), [[math.cos(0.3), math.sin(0.3)]], atol=1e-15)


def test_poses_form_a_group_and_rotating_the_start_rotates_the_motion() -> None:
    rng = np.random.default_rng(RNG_SEED + 2)
    x, g, h = (np.column_stack([rng.standard_normal((30, 2)), rng.uniform(-3, 3, 30)]) for _ in range(3))
    np.testing.assert_allclose(compose(compose(x, g), h), compose(x, compose(g, h)), atol=1e-12)
    np.testing.assert_allclose(compose(compose(x, g), inverse(g)), x, atol=1e-12)
    np.testing.assert_allclose(compose(x, relative(x, h)), h, atol=1e-12)
    phi = 0.7  # Remark 1: the same motion from a start turned by phi about the origin
    turned = np.column_stack([rotate(x[:, :2], phi), x[:, 2] + phi])
    end = compose(turned, g)
    np.testing.assert_allclose(end[:, :2], rotate(compose(x, g)[:, :2], phi), atol=1e-12)
    p, q = ca.SX.sym("p", 3), ca.SX.sym("q", 3)
    f = ca.Function("compose", [p, q], [compose_sym(p, q)])
    np.testing.assert_allclose(np.array(f(x[0], g[0])).ravel(), compose(x[0], g[0]), atol=1e-14)


def test_batched_exponential_matches_scipy() -> None:
    # expm_batch (scaling and squaring, Taylor degree 12) against scipy's Padé expm, one
    # matrix at a time, on matrices like the swimmer's A·dt: stiff (norms up to 1e3) and
    # nilpotent parts (the rigid-motion columns). Both are accurate to ~1e-13 relative to
    # the exponential's norm; squaring a dozen times loses at most a few digits more.
    rng = np.random.default_rng(1)
    M = rng.standard_normal((30, 5, 5)) * np.logspace(-3, 2.5, 30)[:, None, None]
    M[:, :, :2] = 0.0  # translation invariance: no column for x, y
    E = expm_batch(M)
    for k in range(M.shape[0]):
        ref = scipy.linalg.expm(M[k])
        assert np.max(np.abs(E[k] - ref)) <= 1e-10 * np.max(np.abs(ref))
