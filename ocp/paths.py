"""Reference paths (f(t), g(t)) as CasADi expressions of time.

A path is defined in physical units (μm, s): :meth:`Path.position` maps a time in s
(a float or a CasADi symbol) to (x, y) in μm, written with CasADi operations so that
velocities come from automatic differentiation. :meth:`Path.functions` gives the
nondimensional p(t) and p'(t) (units ℓ and ℓ/τ, t in τ) used inside ``ocp``.

Every concrete path is a frozen dataclass that describes itself as JSON-ready data:
``path.to_dict()`` and :func:`path_from_dict` are inverse to each other, so scenario
files can hold paths.

Paths: :class:`Line`, :class:`Circle`, :class:`Wavy` (a sinusoid along a global
direction), :class:`Spline` (a C² natural cubic spline through timed waypoints) and
:class:`SpeedProfile` (a time reparametrisation of any path), :class:`TimeShift` (a path
started later along it, possibly from a point off it that rejoins it).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, fields
from functools import cached_property
from types import MappingProxyType
from typing import Any, Callable, ClassVar, Mapping

import casadi as ca
import numpy as np

from models.units import Scales
from models.validation import nonnegative_number, positive_number, real_number

SPEED_PROFILE_KINDS: tuple[str, ...] = ("uniform", "smoothstep", "ramp")
"""Time maps offered by :class:`SpeedProfile`."""
FINITE_CHECK_POINTS: int = 257
"""Times on [0, T] at which :meth:`Path.check_finite` evaluates position and velocity."""


def _point(name: str, value: Any) -> tuple[float, float]:
    try:
        items = tuple(value)
    except TypeError:
        raise ValueError(f"{name} must be a pair (x, y) in μm, got {value!r}") from None
    if len(items) != 2:
        raise ValueError(f"{name} must be a pair (x, y) in μm, got {value!r}")
    return (real_number(f"{name}[0]", items[0]), real_number(f"{name}[1]", items[1]))


def _bool(name: str, value: Any) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def _one_of(options: tuple[str, ...]) -> Callable[[str, Any], str]:
    def check(name: str, value: Any) -> str:
        if value not in options:
            raise ValueError(f"{name} must be one of {options}, got {value!r}")
        return value

    return check


def _waypoints(name: str, value: Any) -> tuple[tuple[float, float], ...]:
    try:
        raw = tuple(value)
    except TypeError:
        raise ValueError(f"{name} must be a sequence of (x, y) pairs, got {value!r}") from None
    pts = tuple(_point(f"{name}[{i}]", p) for i, p in enumerate(raw))
    if len(pts) < 2:
        raise ValueError(f"{name} must hold at least 2 points, got {len(pts)}")
    return pts


def _times(name: str, value: Any) -> tuple[float, ...]:
    try:
        items = tuple(value)
    except TypeError:
        raise ValueError(f"{name} must be a sequence of times in s, got {value!r}") from None
    return tuple(real_number(f"{name}[{i}]", v) for i, v in enumerate(items))


def _path(name: str, value: Any) -> "Path":
    if isinstance(value, Mapping):
        value = path_from_dict(value)
    if not isinstance(value, Path):
        raise ValueError(f"{name} must be a Path, got {value!r}")
    return value


def _rotate(c: float, s: float, u: ca.SX, n: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Components of u·e + n·e⊥ with e = (c, s)."""
    return c * u - s * n, s * u + c * n


@dataclass(frozen=True)
class PathFunctions:
    """Nondimensional path: p(t) in ℓ and v(t) = p'(t) in ℓ/τ, t in τ."""

    p: ca.Function
    v: ca.Function


Validator = Callable[[str, Any], Any]
"""(field name, value) → the checked value, or a ValueError naming the field and the value."""


class Path(ABC):
    """A planar C¹ path in μm, parametrised by time in s.

    Concrete paths are frozen dataclasses; ``FIELD_CHECKS`` maps each field to its
    validator, applied by ``__post_init__`` (which a path extends for checks that involve
    several fields).
    """

    FIELD_CHECKS: ClassVar[Mapping[str, Validator]] = MappingProxyType({})

    def __post_init__(self) -> None:
        for name, check in self.FIELD_CHECKS.items():
            object.__setattr__(self, name, check(name, getattr(self, name)))

    @abstractmethod
    def position(self, t: ca.SX | float) -> ca.SX:
        """(x, y) in μm at time t (s), as a CasADi 2-vector."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description: {"type": class name, field: value, …}."""
        out: dict[str, Any] = {"type": type(self).__name__}
        for f in fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            if isinstance(value, Path):
                out[f.name] = value.to_dict()
            elif isinstance(value, tuple):
                out[f.name] = [list(v) if isinstance(v, tuple) else v for v in value]
            else:
                out[f.name] = value
        return out

    def _symbolic_position(self, t: ca.SX) -> ca.SX:
        """``position(t)`` of a CasADi symbol, or a ValueError saying what is wrong with it."""
        name = type(self).__name__
        try:
            p = self.position(t)
        except Exception as err:  # user code: report it at the boundary, in one line
            raise ValueError(
                f"{name}.position(t) failed on a CasADi symbol t (write it with CasADi operations): "
                f"{type(err).__name__}: {err}"
            ) from None
        if not isinstance(p, (ca.SX, ca.DM)):
            raise ValueError(f"{name}.position must return a CasADi 2-vector (ca.vertcat(x, y)), got {type(p).__name__}")
        if p.shape != (2, 1):
            raise ValueError(f"{name}.position must return 2 components, got {p.shape}")
        return ca.SX(p)

    @cached_property
    def _position_function(self) -> ca.Function:
        """(p, p') in μm and μm/s of t in s, built once per path (sample and velocity use it)."""
        ts = ca.SX.sym("t")
        p = self._symbolic_position(ts)
        return ca.Function("p", [ts], [p, ca.jacobian(p, ts)])

    def check_finite(self, T_s: float, n: int = FINITE_CHECK_POINTS) -> None:
        """ValueError unless position and velocity are finite at ``n`` times on [0, T_s] (s)."""
        t = np.linspace(0.0, positive_number("T_s", T_s), int(n))
        p, v = self.sample(t), self.velocity(t)
        bad = ~(np.all(np.isfinite(p), axis=1) & np.all(np.isfinite(v), axis=1))
        if np.any(bad):
            k = int(np.argmax(bad))
            raise ValueError(
                f"{type(self).__name__}.position is not finite on [0, T_s]: at t = {t[k]:.6g} s position "
                f"{p[k].tolist()} um, velocity {v[k].tolist()} um/s (write it with CasADi operations, "
                "e.g. ca.sin, not math.sin)"
            )

    def functions(self, scales: Scales) -> PathFunctions:
        """p and p' nondimensional (see :class:`PathFunctions`)."""
        tn = ca.SX.sym("t")
        p = self._symbolic_position(tn * scales.time_s) / scales.length_um
        v = ca.jacobian(p, tn)
        return PathFunctions(ca.Function("p_ref", [tn], [p]), ca.Function("v_ref", [tn], [v]))

    def _eval(self, t_s: np.ndarray, which: int) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t_s, dtype=float)).ravel()
        f = self._position_function
        return np.array(f.map(t.size)(t.reshape(1, -1))[which]).T

    def sample(self, t_s: np.ndarray) -> np.ndarray:
        """Positions (len(t), 2) in μm at the times t_s (s)."""
        return self._eval(t_s, 0)

    def velocity(self, t_s: np.ndarray) -> np.ndarray:
        """Velocities (len(t), 2) in μm/s at the times t_s (s)."""
        return self._eval(t_s, 1)

    def start(self) -> np.ndarray:
        """(x, y) in μm at t = 0."""
        return self.sample(np.array([0.0]))[0]

    def length(self, T_s: float, n: int = 2001) -> float:
        """Arc length (μm) over [0, T_s], by the trapezoidal rule on n points."""
        t = np.linspace(0.0, nonnegative_number("T_s", T_s), int(n))
        speed = np.linalg.norm(self.velocity(t), axis=1)
        return float(np.sum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t)))


@dataclass(frozen=True)
class Line(Path):
    """Straight line from ``start_um`` in direction ``direction_rad`` at ``speed_um_per_s``."""

    start_um: tuple[float, float] = (0.0, 0.0)
    direction_rad: float = 0.0
    speed_um_per_s: float = 1.0

    FIELD_CHECKS: ClassVar[Mapping[str, Validator]] = MappingProxyType(
        {"start_um": _point, "direction_rad": real_number, "speed_um_per_s": positive_number}
    )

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

    FIELD_CHECKS: ClassVar[Mapping[str, Validator]] = MappingProxyType(
        {
            "radius_um": positive_number,
            "period_s": positive_number,
            "start_um": _point,
            "heading_rad": real_number,
            "counterclockwise": _bool,
        }
    )

    def position(self, t: ca.SX | float) -> ca.SX:
        s = 1.0 if self.counterclockwise else -1.0
        phase = 2 * math.pi * t / self.period_s
        # local frame: heading along u, centre along s·n
        local_u = self.radius_um * ca.sin(phase)
        local_n = s * self.radius_um * (1 - ca.cos(phase))
        px, py = _rotate(math.cos(self.heading_rad), math.sin(self.heading_rad), local_u, local_n)
        return ca.vertcat(self.start_um[0] + px, self.start_um[1] + py)


@dataclass(frozen=True)
class Wavy(Path):
    """A sinusoid about a straight line: the "complex path close to a global direction".

    The path advances along the global direction ``direction_rad`` at
    ``speed_um_per_s`` and oscillates across it:
    p(t) = start + s e + A (sin(2π s/λ + φ) − sin φ) e⊥ with s = speed·t,
    so that p(0) = start. A in μm (``amplitude_um``), λ in μm (``wavelength_um``),
    φ in rad (``phase_rad``).
    """

    start_um: tuple[float, float] = (0.0, 0.0)
    direction_rad: float = 0.0
    speed_um_per_s: float = 1.0
    amplitude_um: float = 1.0
    wavelength_um: float = 5.0
    phase_rad: float = 0.0

    FIELD_CHECKS: ClassVar[Mapping[str, Validator]] = MappingProxyType(
        {
            "start_um": _point,
            "direction_rad": real_number,
            "speed_um_per_s": positive_number,
            "amplitude_um": nonnegative_number,
            "wavelength_um": positive_number,
            "phase_rad": real_number,
        }
    )

    def position(self, t: ca.SX | float) -> ca.SX:
        s = self.speed_um_per_s * t
        n = self.amplitude_um * (ca.sin(2 * math.pi * s / self.wavelength_um + self.phase_rad) - math.sin(self.phase_rad))
        px, py = _rotate(math.cos(self.direction_rad), math.sin(self.direction_rad), s, n)
        return ca.vertcat(self.start_um[0] + px, self.start_um[1] + py)

    def global_line(self, T_s: float) -> np.ndarray:
        """End points (2, 2) in μm of the global direction over [0, T_s] (for figures)."""
        d = self.speed_um_per_s * nonnegative_number("T_s", T_s)
        e = np.array([math.cos(self.direction_rad), math.sin(self.direction_rad)])
        p0 = np.asarray(self.start_um)
        return np.vstack([p0, p0 + d * e])


def _natural_cubic_coefficients(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Coefficients (n−1, 4) of the natural cubic spline through (t_k, y_k).

    On [t_k, t_{k+1}] the spline is c0 + c1 h + c2 h² + c3 h³, h = t − t_k; second
    derivatives vanish at both ends (with two points it is the straight segment).
    """
    n = t.size
    dt = np.diff(t)
    slope = np.diff(y) / dt
    m = np.zeros(n)  # second derivatives at the knots
    if n > 2:
        A = np.zeros((n - 2, n - 2))
        rhs = 6.0 * np.diff(slope)
        for i in range(n - 2):
            A[i, i] = 2.0 * (dt[i] + dt[i + 1])
            if i > 0:
                A[i, i - 1] = dt[i]
            if i < n - 3:
                A[i, i + 1] = dt[i + 1]
        m[1:-1] = np.linalg.solve(A, rhs)
    c0 = y[:-1]
    c1 = slope - dt * (2.0 * m[:-1] + m[1:]) / 6.0
    c2 = m[:-1] / 2.0
    c3 = (m[1:] - m[:-1]) / (6.0 * dt)
    return np.column_stack([c0, c1, c2, c3])


@dataclass(frozen=True)
class Spline(Path):
    """A C² natural cubic spline through waypoints reached at given times.

    ``waypoints_um`` ((x, y) pairs in μm, at least 2) are passed at ``times_s``
    (s, strictly increasing, starting at 0). When ``times_s`` is empty the waypoints
    are spread uniformly over ``duration_s``. Beyond the last time the last cubic is
    continued. The position is a nest of ``casadi.if_else`` over the pieces, so its
    derivatives come from automatic differentiation.
    """

    waypoints_um: tuple[tuple[float, float], ...] = ((0.0, 0.0), (5.0, 0.0))
    times_s: tuple[float, ...] = ()
    duration_s: float = 1.5e-3

    FIELD_CHECKS: ClassVar[Mapping[str, Validator]] = MappingProxyType(
        {"waypoints_um": _waypoints, "times_s": _times, "duration_s": positive_number}
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        pts, times = self.waypoints_um, self.times_s
        if times:
            if len(times) != len(pts):
                raise ValueError(f"times_s must have one time per waypoint ({len(pts)}), got {len(times)}")
            if times[0] != 0.0:
                raise ValueError(f"times_s[0] must be 0, got {times[0]!r}")
            for i in range(1, len(times)):
                if times[i] <= times[i - 1]:
                    raise ValueError(
                        f"times_s must be strictly increasing; times_s[{i}]={times[i]!r} <= times_s[{i - 1}]={times[i - 1]!r}"
                    )

    @property
    def knots_s(self) -> np.ndarray:
        """The times (s) at which the waypoints are passed."""
        if self.times_s:
            return np.asarray(self.times_s, dtype=float)
        return np.linspace(0.0, self.duration_s, len(self.waypoints_um))

    def position(self, t: ca.SX | float) -> ca.SX:
        knots = self.knots_s
        pts = np.asarray(self.waypoints_um, dtype=float)
        comps = []
        for dim in range(2):
            coef = _natural_cubic_coefficients(knots, pts[:, dim])
            n_piece = coef.shape[0]

            def piece(k: int) -> ca.SX:
                h = t - knots[k]
                c = coef[k]
                return c[0] + h * (c[1] + h * (c[2] + h * c[3]))

            expr = piece(n_piece - 1)
            for k in range(n_piece - 2, -1, -1):
                expr = ca.if_else(t < knots[k + 1], piece(k), expr)
            comps.append(expr)
        return ca.vertcat(*comps)


@dataclass(frozen=True)
class SpeedProfile(Path):
    """Any path run on a new clock: position(t) = path.position(s(t)).

    Kinds of time map s(t) (t, s in s):

    * ``"uniform"``: s = rate·t.
    * ``"smoothstep"``: s = rate·T·(3u² − 2u³), u = t/T (T = ``duration_s``): starts
      and ends at rest, mean speed unchanged on [0, T]; beyond T the clock stops.
    * ``"ramp"``: the clock speeds up from 0 to ``rate`` over ``ramp_s`` (s' =
      rate·(1 − cos(π t/ramp_s))/2), then runs at ``rate``.
    """

    path: Path = Line()
    kind: str = "smoothstep"
    duration_s: float = 1.5e-3
    ramp_s: float = 1.5e-4
    rate: float = 1.0

    FIELD_CHECKS: ClassVar[Mapping[str, Validator]] = MappingProxyType(
        {
            "path": _path,
            "kind": _one_of(SPEED_PROFILE_KINDS),
            "duration_s": positive_number,
            "ramp_s": positive_number,
            "rate": positive_number,
        }
    )

    def clock(self, t: ca.SX | float) -> ca.SX:
        """s(t) in s."""
        if self.kind == "uniform":
            return self.rate * t
        if self.kind == "smoothstep":
            T = self.duration_s
            u = ca.fmin(ca.fmax(t / T, 0.0), 1.0)
            return self.rate * T * u * u * (3.0 - 2.0 * u)
        r = self.ramp_s
        early = 0.5 * t - r / (2.0 * math.pi) * ca.sin(math.pi * t / r)
        return self.rate * ca.if_else(t < r, early, t - 0.5 * r)

    def position(self, t: ca.SX | float) -> ca.SX:
        return self.path.position(self.clock(t))


@dataclass(frozen=True)
class TimeShift(Path):
    """Any path started ``offset_s`` later along it, optionally from a point off it.

    position(t) = path.position(t + offset_s) + w(t) · start_offset_um, with
    w = 1 − (3u² − 2u³), u = min(t/return_s, 1): the curve starts ``start_offset_um`` away
    from the path and rejoins it smoothly (C¹) at t = return_s, then follows it. A
    receding-horizon re-plan at time t₀ from a measured point p uses offset_s = t₀ and
    start_offset_um = p − path(t₀) (see :mod:`ocp.control.mpc`).
    """

    path: Path = Line()
    offset_s: float = 0.0
    start_offset_um: tuple[float, float] = (0.0, 0.0)
    return_s: float = 1.0e-4

    def __post_init__(self) -> None:
        if isinstance(self.path, Mapping):
            object.__setattr__(self, "path", path_from_dict(self.path))
        if not isinstance(self.path, Path):
            raise ValueError(f"path must be a Path, got {self.path!r}")
        object.__setattr__(self, "offset_s", nonnegative_number("offset_s", self.offset_s))
        object.__setattr__(self, "start_offset_um", _point("start_offset_um", self.start_offset_um))
        object.__setattr__(self, "return_s", positive_number("return_s", self.return_s))

    def position(self, t: ca.SX | float) -> ca.SX:
        base = self.path.position(t + self.offset_s)
        if self.start_offset_um == (0.0, 0.0):
            return base
        u = ca.fmin(ca.fmax(t / self.return_s, 0.0), 1.0)
        w = 1.0 - u * u * (3.0 - 2.0 * u)
        return base + w * ca.vertcat(*self.start_offset_um)

def _path_classes() -> Mapping[str, type]:
    return MappingProxyType(
        {cls.__name__: cls for cls in (Line, Circle, Wavy, Spline, SpeedProfile, TimeShift)}
    )


def path_from_dict(d: Mapping[str, Any]) -> Path:
    """The path described by ``d`` (the output of ``Path.to_dict``)."""
    if not isinstance(d, Mapping):
        raise ValueError(f"path description must be a mapping, got {d!r}")
    classes = _path_classes()
    kind = d.get("type")
    if kind not in classes:
        raise ValueError(f"path type must be one of {sorted(classes)}, got {kind!r}")
    cls = classes[kind]
    allowed = {f.name for f in fields(cls)}
    args = {k: v for k, v in d.items() if k != "type"}
    unknown = set(args) - allowed
    if unknown:
        raise ValueError(f"unknown field(s) {sorted(unknown)} for path type {kind}; allowed: {sorted(allowed)}")
    if "path" in args:
        args["path"] = path_from_dict(args["path"])
    for key in ("start_um", "start_offset_um"):
        if key in args and isinstance(args[key], list):
            args[key] = tuple(args[key])
    if "waypoints_um" in args:
        args["waypoints_um"] = tuple(tuple(p) for p in args["waypoints_um"])
    if "times_s" in args:
        args["times_s"] = tuple(args["times_s"])
    return cls(**args)


__all__ = [
    "Path",
    "PathFunctions",
    "Line",
    "Circle",
    "Wavy",
    "Spline",
    "SpeedProfile",
    "TimeShift",
    "path_from_dict",
    "SPEED_PROFILE_KINDS",
]
