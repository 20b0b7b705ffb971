"""A reference path seen as a curve: the set of its points, not a schedule.

Long moves are judged by the distance of the tracked point to the path *as a curve* (the
nearest point of the path, whatever its time), and by the distance of the final point to the
path's end. :class:`Curve` samples an :class:`ocp.paths.Path` densely on [0, T] (its own
``sample``, so there is one path definition), keeps the polyline, its arc length and
tangents, and answers distance queries exactly against the polyline: the nearest vertices
by a k-d tree, then the projection on their adjacent segments. Between its vertices the
polyline departs from the curve by at most h²κ/8 (h the vertex spacing, κ the curvature),
which :data:`CURVE_SPACING_UM` keeps below 1e-5 μm for curvatures up to 1 μm⁻¹.

Physical units (μm, s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ocp.paths import Path

CURVE_SPACING_UM: float = 0.01
"""Largest spacing (μm) between the vertices of the polyline (with at least CURVE_MIN_POINTS)."""
CURVE_MIN_POINTS: int = 2001
"""Fewest vertices of the polyline."""
NEAREST_VERTICES: int = 4
"""Vertices tried per query (their adjacent segments are projected on)."""


@dataclass(frozen=True, eq=False)
class Curve:
    """The polyline of a path over [0, T_s].

    Attributes:
        path: the path (μm, s).
        T_s: the horizon (s): the curve is the path's points on [0, T_s].
        t: (n,) sample times (s).
        points: (n, 2) positions (μm).
        s: (n,) arc length from the start (μm).
    """

    path: Path
    T_s: float
    t: np.ndarray
    points: np.ndarray
    s: np.ndarray
    tree: cKDTree

    @classmethod
    def from_path(cls, path: Path, T_s: float) -> "Curve":
        """Sample ``path`` on [0, T_s] finely enough for :data:`CURVE_SPACING_UM`."""
        length = path.length(T_s)
        n = max(CURVE_MIN_POINTS, int(math.ceil(length / CURVE_SPACING_UM)) + 1)
        t = np.linspace(0.0, float(T_s), n)
        pts = path.sample(t)
        # a path at uneven speed: refine where the vertices are far apart
        gaps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        if np.max(gaps) > 2 * CURVE_SPACING_UM:
            reps = np.maximum(1, np.ceil(gaps / CURVE_SPACING_UM).astype(int))
            t = np.concatenate([np.linspace(t[k], t[k + 1], r, endpoint=False) for k, r in enumerate(reps)] + [t[-1:]])
            pts = path.sample(t)
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        return cls(path=path, T_s=float(T_s), t=t, points=pts, s=s, tree=cKDTree(pts))

    @property
    def length_um(self) -> float:
        """Arc length (μm)."""
        return float(self.s[-1])

    @property
    def end_um(self) -> np.ndarray:
        """The path's end point (μm)."""
        return self.points[-1]

    def distance(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(distance μm, arc length μm of the nearest point) of each row of ``q`` (μm)."""
        d, s, _ = self.distance_and_nearest(q)
        return d, s

    def distance_and_nearest(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(distance μm, arc length μm, nearest point μm (len, 2)) of each row of ``q`` (μm)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        k = min(NEAREST_VERTICES, self.points.shape[0])
        _, idx = self.tree.query(q, k=k)
        idx = np.atleast_2d(idx.reshape(q.shape[0], -1))
        best = np.full(q.shape[0], np.inf)
        where = np.zeros(q.shape[0])
        nearest = np.zeros((q.shape[0], 2))
        n = self.points.shape[0]
        for col in range(idx.shape[1]):
            for offset in (-1, 0):  # the segments before and after the vertex
                a_i = np.clip(idx[:, col] + offset, 0, n - 2)
                A, B = self.points[a_i], self.points[a_i + 1]
                AB = B - A
                L2 = np.einsum("ij,ij->i", AB, AB)
                u = np.clip(np.einsum("ij,ij->i", q - A, AB) / np.where(L2 > 0, L2, 1.0), 0.0, 1.0)
                P = A + u[:, None] * AB
                d = np.linalg.norm(q - P, axis=1)
                better = d < best
                best[better] = d[better]
                where[better] = (self.s[a_i] + u * (self.s[a_i + 1] - self.s[a_i]))[better]
                nearest[better] = P[better]
        return best, where, nearest

    def time_at_arclength(self, s_um: np.ndarray) -> np.ndarray:
        """The path's time (s) at arc lengths ``s_um`` (μm), by interpolation."""
        return np.interp(s_um, self.s, self.t)

    def tangent_angle(self, t_s: np.ndarray) -> np.ndarray:
        """Direction (rad, unwrapped) of the path's velocity at times t_s."""
        v = self.path.velocity(np.atleast_1d(t_s))
        return np.unwrap(np.arctan2(v[:, 1], v[:, 0]))

    def curvature(self, t_s: np.ndarray, dt_fraction: float = 1e-4) -> np.ndarray:
        """Signed curvature (1/μm, > 0 turning left) at times t_s, from the tangent's turn
        over ±dt_fraction·T (central differences of the path's velocity direction)."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        h = dt_fraction * self.T_s
        lo, hi = np.clip(t - h, 0.0, self.T_s), np.clip(t + h, 0.0, self.T_s)
        a0, a1 = self.tangent_angle(lo), self.tangent_angle(hi)
        dphi = np.angle(np.exp(1j * (a1 - a0)))
        ds = np.linalg.norm(self.path.sample(hi) - self.path.sample(lo), axis=1)
        return np.where(ds > 0, dphi / np.where(ds > 0, ds, 1.0), 0.0)


__all__ = ["CURVE_SPACING_UM", "Curve"]
