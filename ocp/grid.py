"""The collocation grid of a horizon: control intervals (the field constant on each) cut into
collocation elements graded towards the field jumps.

Times are fractions of the horizon or nondimensional (τ); :class:`Grid` is what every
transcription (the tracking NLP of :mod:`ocp.collocation`, the gait cycle of
:mod:`ocp.gait`) and every mesh refinement (:mod:`ocp.refine`) is given.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

SCHEMES: tuple[str, ...] = ("radau", "legendre")
"""Collocation schemes (casadi.collocation_points)."""
MAX_DEGREE: int = 9
"""Highest degree casadi.collocation_points supplies."""
MAX_GRADING: float = 1e3
"""Largest ratio of consecutive element lengths: beyond it the shortest elements of a control
interval fall towards round-off of the interval (found by fuzzing: 9e15 gave zero-length ones)."""


@dataclass(frozen=True)
class Grid:
    """The collocation grid.

    The default (Radau, degree 4, two elements per control interval, the first a fifth
    of it) was chosen by re-simulation: on the benchmark problem (100 τ circle, penalty
    mode, N = 100) its re-simulated position error is 4e-4 ℓ, against 8e-3 ℓ for the
    textbook Radau degree 3 with one element (tests/test_ocp.py checks that the error
    falls with N and stays below the verdict's default tolerance, 1e-3 ℓ, at N = 100).

    Attributes:
        N: number of control intervals (fields constant on each), ≥ 1.
        degree: collocation polynomial degree d, 1 … 9.
        scheme: "radau" (stiffly accurate, L-stable) or "legendre".
        elements: collocation elements per control interval, ≥ 1 (a uniform grid).
        grading: a uniform grid's ratio of consecutive element lengths inside a control
            interval (≥ 1; 1 is uniform; > 1 puts the shortest element right after the
            field jump). On a non-uniform grid (``counts``) the ratio of the last to the
            first element of each interval with two elements or more (for two elements
            the same thing), so that more elements refine the whole interval.
        counts: None (every interval has ``elements``), or the number of elements of
            each control interval (N positive integers): a non-uniform grid, as mesh
            refinement makes them (:meth:`with_counts`, :mod:`ocp.refine`).
    """

    N: int = 100
    degree: int = 4
    scheme: str = "radau"
    elements: int = 2
    grading: float = 4.0
    counts: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        for name in ("N", "degree", "elements"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
            object.__setattr__(self, name, int(v))
        if self.degree > MAX_DEGREE:
            raise ValueError(f"degree must be at most {MAX_DEGREE}, got {self.degree!r}")
        if self.scheme not in SCHEMES:
            raise ValueError(f"scheme must be one of {SCHEMES}, got {self.scheme!r}")
        if isinstance(self.grading, bool) or not isinstance(self.grading, (int, float, np.integer, np.floating)):
            raise ValueError(f"grading must be a finite number >= 1, got {self.grading!r}")
        g = float(self.grading)
        if not math.isfinite(g) or g < 1.0 or g > MAX_GRADING:
            raise ValueError(f"grading must be a number in [1, {MAX_GRADING:g}], got {self.grading!r}")
        object.__setattr__(self, "grading", g)
        if self.counts is not None:
            try:
                c = tuple(self.counts)
            except TypeError:
                raise ValueError(f"counts must be None or {self.N} positive integers, got {self.counts!r}") from None
            bad = [v for v in c if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1]
            if len(c) != self.N or bad:
                raise ValueError(f"counts must be None or N={self.N} positive integers, got {self.counts!r}")
            object.__setattr__(self, "counts", tuple(int(v) for v in c))

    @property
    def per_interval(self) -> np.ndarray:
        """Elements of each control interval, shape (N,)."""
        if self.counts is None:
            return np.full(self.N, self.elements, dtype=np.int64)
        return np.asarray(self.counts, dtype=np.int64)

    @property
    def n_elements(self) -> int:
        """Total number of collocation elements (N·elements on a uniform grid)."""
        return int(self.per_interval.sum())

    def element_fractions(self, count: int | None = None) -> np.ndarray:
        """Element lengths inside a control interval of ``count`` elements (default
        ``elements``), as fractions summing to 1."""
        c = self.elements if count is None else int(count)
        if self.counts is None:
            w = self.grading ** np.arange(c)
        else:  # grading = last/first: the consecutive ratio is its (c − 1)-th root
            w = (self.grading ** (1.0 / max(c - 1, 1))) ** np.arange(c)
        return w / w.sum()

    def mesh(self, T: float) -> np.ndarray:
        """Element boundaries (n_elements + 1,) on [0, T] (T in any unit)."""
        h = T / self.N
        if self.counts is None:
            local = np.concatenate([[0.0], np.cumsum(self.element_fractions())])[:-1]
            starts = (np.arange(self.N)[:, None] * h + local[None, :] * h).ravel()
            return np.concatenate([starts, [T]])
        local = {c: np.concatenate([[0.0], np.cumsum(self.element_fractions(c))])[:-1] for c in set(self.counts)}
        starts = [k * h + local[c] * h for k, c in enumerate(self.counts)]
        return np.concatenate(starts + [np.array([T])])

    def with_counts(self, counts: Any) -> "Grid":
        """The non-uniform grid with ``counts`` elements per control interval and, inside
        each interval, the same stretch as this grid: last/first ratio grading^(elements−1)
        of a uniform grid (its intervals with ``elements`` elements keep their mesh, to
        rounding), this grid's own ratio on a non-uniform or one-element grid."""
        if self.counts is None and self.elements >= 2:
            ratio = self.grading ** (self.elements - 1)
        else:
            ratio = self.grading
        if ratio > MAX_GRADING:
            raise ValueError(
                f"a non-uniform grid from elements={self.elements}, grading={self.grading:g} needs a last/first "
                f"ratio {ratio:g} above {MAX_GRADING:g}"
            )
        return Grid(self.N, self.degree, self.scheme, self.elements, ratio, tuple(counts))

    def uniform(self, N: int | None = None) -> "Grid":
        """This grid's degree, scheme, elements and grading, uniform, with N (default
        this N) control intervals."""
        if self.counts is not None:
            raise ValueError("a non-uniform grid has no uniform version with the same meaning of grading")
        return Grid(self.N if N is None else N, self.degree, self.scheme, self.elements, self.grading)

    def halved(self) -> "Grid":
        """The same grid with N/2 control intervals (at least 1)."""
        return self.uniform(max(1, self.N // 2))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (``Grid.from_dict`` reads it back)."""
        return {
            "N": self.N,
            "degree": self.degree,
            "scheme": self.scheme,
            "elements": self.elements,
            "grading": self.grading,
            "counts": None if self.counts is None else list(self.counts),
            "n_elements": self.n_elements,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "Grid":
        """The Grid of :meth:`to_dict` (extra keys such as n_elements are ignored)."""
        keys = ("N", "degree", "scheme", "elements", "grading", "counts")
        kw = {k: data[k] for k in keys if k in data}
        if kw.get("counts") is not None:
            kw["counts"] = tuple(kw["counts"])
        return cls(**kw)



__all__ = ["Grid", "MAX_DEGREE", "MAX_GRADING", "SCHEMES"]
