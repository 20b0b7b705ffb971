"""The fixed benchmark problem, as data (so that figures are comparable across versions).

Table values with α0 = π/4; in the units ℓ, τ, H₀, D₀ of :mod:`models.units`:

* reference p_ref(t) = (R sin(2πt/T), R(1 − cos(2πt/T))), R = 0.2 ℓ, T = 100 τ: a circle
  through the origin, heading +x at t = 0, counter-clockwise (centre at (0, R));
* initial state fixed at Z0 = (0, 0, 0, 0, α0): S1's free end at the path's start, the
  swimmer along +x;
* objective ∫₀ᵀ (|H|²/H₀² + w |p − p_ref|²/ℓ²) dt/τ, w = 10 (penalty mode), with the
  collocation quadrature;
* D(α) ≥ 0.05 D₀ and |α_i| ≤ π − 0.1 at every collocation point;
* Radau collocation of degree 3, fields piecewise constant per control interval, N = 100;
* initial guess: rest (every state Z0, H = 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from models.params import SwimmerParams
from ocp.collocation import Grid
from ocp.paths import Circle
from ocp.problem import Problem

ALPHA0_RAD: float = math.pi / 4
"""Rest angle of the second joint (rad)."""
RADIUS_ELL: float = 0.2
"""Circle radius R (units ℓ)."""
PERIOD_TAU: float = 100.0
"""Circle period T (units τ); also the horizon."""
WEIGHT: float = 10.0
"""Penalty weight w (nondimensional)."""
DELTA_D0: float = 0.05
"""Lower bound on D(α) (units D₀)."""
ALPHA_MARGIN_RAD: float = 0.1
"""|α_i| ≤ π − margin (rad)."""
DEGREE: int = 3
"""Collocation polynomial degree."""
SCHEME: str = "radau"
"""Collocation points."""
N_DEFAULT: int = 100
"""Control intervals unless varied."""


@dataclass(frozen=True)
class BenchmarkProblem:
    """The benchmark problem (nondimensional data, see the module docstring).

    Attributes:
        alpha0_rad: rest angle α0 (rad).
        radius_ell: R (ℓ).
        period_tau: T (τ), the horizon as well.
        weight: w.
        delta_D0: lower bound on D (D₀).
        alpha_margin_rad: margin from |α_i| = π (rad).
        degree, scheme: the collocation.
    """

    alpha0_rad: float = ALPHA0_RAD
    radius_ell: float = RADIUS_ELL
    period_tau: float = PERIOD_TAU
    weight: float = WEIGHT
    delta_D0: float = DELTA_D0
    alpha_margin_rad: float = ALPHA_MARGIN_RAD
    degree: int = DEGREE
    scheme: str = SCHEME

    @property
    def params(self) -> SwimmerParams:
        """The Table swimmer with rest angles (0, α0)."""
        return SwimmerParams.paper(self.alpha0_rad)

    @property
    def T_s(self) -> float:
        """Horizon (s)."""
        return self.period_tau * self.params.scales.time_s

    @property
    def Z0_nd(self) -> np.ndarray:
        """Initial state (x ℓ, y ℓ, θ, α1, α2) = (0, 0, 0, 0, α0)."""
        return np.array([0.0, 0.0, 0.0, 0.0, self.alpha0_rad])

    def p_ref_nd(self, t_tau: np.ndarray) -> np.ndarray:
        """p_ref at times t (τ), shape (len(t), 2), units ℓ (written out, not via ocp.paths)."""
        t = np.asarray(t_tau, dtype=float).ravel()
        ph = 2.0 * math.pi * t / self.period_tau
        return np.column_stack([self.radius_ell * np.sin(ph), self.radius_ell * (1.0 - np.cos(ph))])

    def path(self) -> Circle:
        """The same circle as an :class:`ocp.paths.Circle` (μm, s)."""
        sc = self.params.scales
        return Circle(
            radius_um=self.radius_ell * sc.length_um,
            period_s=self.T_s,
            start_um=(0.0, 0.0),
            heading_rad=0.0,
            counterclockwise=True,
        )

    def problem(self) -> Problem:
        """The product's :class:`ocp.problem.Problem` of the benchmark."""
        p = self.params
        z0 = self.Z0_nd.copy()
        z0[:2] *= p.scales.length_um
        return Problem(
            params=p,
            path=self.path(),
            T_s=self.T_s,
            mode="penalty",
            weight=self.weight,
            delta=self.delta_D0,
            alpha_margin_rad=self.alpha_margin_rad,
            theta0_rad=0.0,
            Z0=tuple(float(v) for v in z0),
        )

    def grid(self, N: int, elements: int | None = 1) -> Grid:
        """The product's grid: ``elements=1`` is the benchmark's own discretisation (one
        collocation polynomial per control interval, as in the textbook reference);
        ``elements=None`` is the product's default grid (its degree, elements and grading)."""
        if elements is None:
            return Grid(N=N)
        return Grid(N=N, degree=self.degree, scheme=self.scheme, elements=elements)


BENCHMARK = BenchmarkProblem()
"""The benchmark problem (immutable)."""
