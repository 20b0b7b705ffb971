"""Reference paths (f(t), g(t)) as CasADi expressions of time.

A path is defined in physical units (μm, s): :meth:`Path.position` maps a time in s
(a float or a CasADi symbol) to (x, y) in μm, written with CasADi operations so that
velocities come from automatic differentiation. :meth:`Path.functions` gives the
nondimensional p(t) and p'(t) (units ℓ and ℓ/τ, t in τ) used inside ``ocp``.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import casadi as ca
import numpy as np

from models.units import Scales


def _finite(name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return v


def _positive(name: str, value: float) -> float:
    v = _finite(name, value)
    if v <= 0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    return v


@dataclass(frozen=True)
class PathFunctions:
    """Nondimensional path: p(t) in ℓ and v(t) = p'(t) in ℓ/τ, t in τ."""

    p: ca.Function
    v: ca.Function


class Path(ABC):
    """A planar C¹ path in μm, parametrised by time in s."""

    @abstractmethod
    def position(self, t: ca.SX | float) -> ca.SX:
        """(x, y) in μm at time t (s), as a CasADi 2-vector."""

    def functions(self, scales: Scales) -> PathFunctions:
        """p and p' nondimensional (see :class:`PathFunctions`)."""
        tn = ca.SX.sym("t")
        p = self.position(tn * scales.time_s) / scales.length_um
        if p.shape != (2, 1):
            raise ValueError(f"{type(self).__name__}.position must return 2 components, got {p.shape}")
        v = ca.jacobian(p, tn)
        return PathFunctions(ca.Function("p_ref", [tn], [p]), ca.Function("v_ref", [tn], [v]))

    def sample(self, t_s: np.ndarray) -> np.ndarray:
        """Positions (len(t), 2) in μm at the times t_s (s)."""
        ts = ca.SX.sym("t")
        f = ca.Function("p", [ts], [self.position(ts)])
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        return np.array(f.map(t.size)(t.reshape(1, -1))).T

    def velocity(self, t_s: np.ndarray) -> np.ndarray:
        """Velocities (len(t), 2) in μm/s at the times t_s (s)."""
        ts = ca.SX.sym("t")
        f = ca.Function("v", [ts], [ca.jacobian(self.position(ts), ts)])
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        return np.array(f.map(t.size)(t.reshape(1, -1))).T

    def start(self) -> np.ndarray:
        """(x, y) in μm at t = 0."""
        return self.sample(np.array([0.0]))[0]

    def length(self, T_s: float, n: int = 2001) -> float:
        """Arc length (μm) over [0, T_s], by the trapezoidal rule on n points."""
        t = np.linspace(0.0, T_s, n)
        speed = np.linalg.norm(self.velocity(t), axis=1)
        return float(np.sum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t)))


@dataclass(frozen=True)
class Line(Path):
    """Straight line from ``start_um`` in direction ``direction_rad`` at ``speed_um_per_s``."""

    start_um: tuple[float, float] = (0.0, 0.0)
    direction_rad: float = 0.0
    speed_um_per_s: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "start_um", (_finite("start_um[0]", self.start_um[0]), _finite("start_um[1]", self.start_um[1])))
        object.__setattr__(self, "direction_rad", _finite("direction_rad", self.direction_rad))
        object.__setattr__(self, "speed_um_per_s", _positive("speed_um_per_s", self.speed_um_per_s))

    def position(self, t: ca.SX | float) -> ca.SX:
        d = self.speed_um_per_s * t
        return ca.vertcat(
            self.start_um[0] + d * math.cos(self.direction_rad),
            self.start_um[1] + d * math.sin(self.direction_rad),
        )


@dataclass(frozen=True)
class Circle(Path):
    """Circle through ``start_um``, back to it after ``period_s``.

    The tangent at the start is ``heading_rad``; ``counterclockwise`` sets the turning
    direction. The centre is at distance ``radius_um`` to the left (ccw) or right (cw)
    of the heading.
    """

    radius_um: float = 2.0
    period_s: float = 1.5e-3
    start_um: tuple[float, float] = (0.0, 0.0)
    heading_rad: float = 0.0
    counterclockwise: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "radius_um", _positive("radius_um", self.radius_um))
        object.__setattr__(self, "period_s", _positive("period_s", self.period_s))
        object.__setattr__(self, "start_um", (_finite("start_um[0]", self.start_um[0]), _finite("start_um[1]", self.start_um[1])))
        object.__setattr__(self, "heading_rad", _finite("heading_rad", self.heading_rad))

    def position(self, t: ca.SX | float) -> ca.SX:
        s = 1.0 if self.counterclockwise else -1.0
        phase = 2 * math.pi * t / self.period_s
        # local frame: heading along u, centre along s·n
        local_u = self.radius_um * ca.sin(phase)
        local_n = s * self.radius_um * (1 - ca.cos(phase))
        c, sn = math.cos(self.heading_rad), math.sin(self.heading_rad)
        return ca.vertcat(
            self.start_um[0] + c * local_u - sn * local_n,
            self.start_um[1] + sn * local_u + c * local_n,
        )
