"""Optimal periodic gaits (strokes) of the magnetic swimmer, verified by re-simulation.

A *gait* is one period P of a field that is fixed in the lab (the coils make it), written in
the frame of S1 at the cycle start (the *start frame*: the lab frame when the cycle starts at
θ = 0), piecewise constant on N equal control intervals, with the periodic shape it drives
and the rigid motion g = (Δx, Δy, Δθ) of the tracked point and of S1's heading over one
cycle, in the start frame. By the invariance of the paper's Remark 1, a cycle started at the
pose (x, y, θ) with the lab field r_θ H_start(t) moves the pose to
(x, y) + r_θ (Δx, Δy), θ + Δθ, provided it starts from the gait's start shape.

The periodic optimal-control problem of one stroke (:class:`GaitProblem`, solved by
:class:`GaitSolver`), nondimensional inside (ℓ, τ, H₀ of :mod:`models.units`):

* unknowns: the start-frame field H_k on each control interval, the state on the collocation
  grid of one cycle (the product's :class:`ocp.collocation.Grid` and
  :class:`ocp.collocation.Layout`, time normalised by P), and P (fixed, or free within bounds);
* dynamics: ``model.residual(Z, Ż, r_{−θ} H)`` at every collocation point (the body-frame
  field is the start-frame field rotated by −θ, through ``model.field_to_lab``);
* x(0) = y(0) = θ(0) = 0 (the start frame), α(P) = α(0) (the start shape is free);
* |H_k| ≤ Hmax (a disc), D(α) ≥ δ, |α_i| ≤ π − margin;
* per mode: ``speed`` maximises the mean velocity along a direction of the start frame
  (the progress e_φ·Δp/P; the lateral part is free, so the gait's own direction of travel
  is an outcome) or, with the direction free, its magnitude |Δp|/P (solved as a short
  sequence of fixed directions, see :meth:`GaitSolver.solve`), with θ(P) = Δθ (0 by
  default); ``efficiency`` minimises the energy per unit distance along a direction (or in
  any direction) at a mean speed of at least a given one, θ(P) = Δθ; ``primitive``
  prescribes g = (Δx, Δy, Δθ) at least energy ∫|H|² dt.

Why a piecewise-constant start-frame field: it is what fixed coils apply between two
updates, it is exactly what the gait CSV stores (row k applied on [t_k, t_{k+1})), and it is
what a planner rotates by the heading at each cycle start. The body-frame field is then
periodic by construction (the next cycle applies r_{Δθ} H_start while θ has advanced by Δθ),
so no field periodicity constraint is needed.

Verification is the arbiter: every gait returned as found has its field re-simulated with
CVODES (:func:`models.simulate.simulate_nd`) for ``cycles`` ≥ 20 periods from its start state
and separately from the rest shape, with the open-loop lab field r_{kΔθ} H_start in cycle k.
It is *verified* only when, after a transient (whose length is recorded), the rigid motion of
every cycle in the frame of the swimmer at that cycle's start agrees with g to
VERIFY_RTOL, the shape returns to the start shape at cycle ends, and D ≥ δ along both
re-simulations. A gait that fails is refined on a finer grid (by :class:`GaitSolver` when
``refine`` is set) or reported unverified, never as found.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path as FsPath
from typing import Any

import casadi as ca
import numpy as np

from models.params import SwimmerParams
from models.simulate import DEFAULT_ATOL, DEFAULT_RTOL, simulate_nd
from models.swimmer import SwimmerModel, as_model, build_model
from models.validation import nonnegative_number, positive_number, real_number
from ocp.collocation import Grid, Layout, _assembly, _triplets, element_defects
from ocp.problem import DEFAULT_ALPHA_MARGIN_RAD, DEFAULT_DELTA
from ocp.sinusoid import SinusoidOrbit
from ocp.files import atomic_write_text, to_json
from ocp.solution import read_csv_table
from ocp.solution import D_along, Solution
from ocp.solver import IpoptOptions, ipopt_outcome

GAIT_MODES: tuple[str, ...] = ("speed", "efficiency", "primitive")
"""Objectives of :class:`GaitProblem`."""
DEFAULT_GAIT_GRID: Grid = Grid(N=40, degree=4, scheme="radau", elements=2, grading=4.0)
"""Grid of one cycle: 40 piecewise-constant field intervals, each cut into two Radau
elements (degree 4), the first a fifth of the interval (the product's default element
layout: the shape's fast transient follows every field jump). See the README for the
measured effect of N on speed, solve time and re-simulated error."""
PERIOD_BOUNDS_TAU: tuple[float, float] = (0.5, 20.0)
"""Default bounds of a free period (τ): the shape relaxes in 0.04–0.18 τ, so a cycle shorter
than 0.5 τ cannot move it far, and beyond 20 τ the quasi-static stroke gains no distance."""
VERIFY_CYCLES: int = 20
"""Cycles of each verification re-simulation (from the start state and from rest)."""
VERIFY_RTOL: float = 0.01
"""Per-cycle rigid motion must agree with g to this fraction (after the transient), the
shape at cycle ends must come back to the start shape to this fraction of the stroke."""
VERIFY_TAIL: int = 5
"""A run agrees when its last VERIFY_TAIL cycles (at least) all agree with the gait."""
MAX_VERIFY_CYCLES: int = 120
"""Longest re-simulation from rest (cycles) while waiting for the transient to end (the
fastest gait at 50 mT needs about 35: the heading locks slowly under a weak field)."""
CONVERGENCE_FACTOR: float = 0.5
"""A run from rest is given up when its error over the last cycles did not at least halve
over the last batch of cycles (it settled on another motion)."""
POSITION_LIMIT_ELL: float = 2.0
"""Bound on |x|, |y| within a cycle (ℓ): strokes move the tracked point by a fraction of ℓ
per cycle; the bound only keeps Ipopt's iterates away from meaningless regions."""
HEADING_LIMIT_RAD: float = math.pi
"""Bound on |θ| − |Δθ| within a cycle (rad): no gait turns the swimmer round within a cycle
(without it, iterates were seen to wander through whole turns and diverge)."""
MULTISTART_KEEP: int = 3
"""Starts of a multi-start solve taken on to the free period (the best by objective)."""
FREE_DIRECTION_TOL_RAD: float = 0.01
"""A free direction is settled when the optimum's direction of travel moves by less (rad);
the speed is then settled to far better than the verification's 1 % (it is stationary)."""
FREE_DIRECTION_MAX_SOLVES: int = 4
"""Most fixed-direction solves spent on a free direction."""
GAIT_MAX_ITER: int = 500
"""Ipopt iteration limit of a gait solve (they converge in 10–100 iterations when they do)."""
REFINE_FACTOR: int = 2
"""A gait whose verification fails is re-solved with this many times more field intervals."""
GAIT_NAME_PATTERN: re.Pattern[str] = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")
"""Gait names are file names (one CSV per gait)."""
LIBRARY_FILE: str = "library.json"
LIBRARY_FORMAT_VERSION: int = 1


# ---- the problem -----------------------------------------------------------------------------
def _optional_tuple(name: str, value: Any, n: int) -> tuple[float, ...] | None:
    if value is None:
        return None
    try:
        items = tuple(value)
    except TypeError:
        raise ValueError(f"{name} must be a sequence of {n} numbers, got {value!r}") from None
    if len(items) != n:
        raise ValueError(f"{name} must have {n} entries, got {len(items)}: {value!r}")
    return tuple(real_number(f"{name}[{i}]", v) for i, v in enumerate(items))


@dataclass(frozen=True)
class GaitProblem:
    """One stroke to optimise (physical units).

    Attributes:
        params: the swimmer.
        hmax_mT: bound on |H| (mT), a disc; required (the coils' limit).
        mode: "speed", "efficiency" or "primitive" (see the module doc).
        direction_rad: direction of travel in the start frame (rad; 0 is along S1 at the
            cycle start, from the tracked point towards the body), speed and efficiency
            modes; None leaves it free.
        turn_rad: Δθ per cycle (rad), speed and efficiency modes.
        g: (Δx μm, Δy μm, Δθ rad) per cycle, primitive mode.
        period_s: fixed period (s); None for a free period within ``period_bounds_s``.
        period_bounds_s: (min, max) of a free period (s); default PERIOD_BOUNDS_TAU·τ.
        min_speed_um_per_s: efficiency mode: the mean speed along the direction (or in any
            direction) is at least this (μm/s), > 0; energy per distance alone does not fix
            the amplitude (it tends to a constant as the amplitude goes to 0).
        delta: lower bound on D(α) (units D₀).
        alpha_margin_rad: |α_i| ≤ π − margin.
        name: the gait's name (a file name), "" for one made from the mode.
    """

    params: SwimmerParams
    hmax_mT: float
    mode: str = "speed"
    direction_rad: float | None = None
    turn_rad: float = 0.0
    g: tuple[float, float, float] | None = None
    period_s: float | None = None
    period_bounds_s: tuple[float, float] | None = None
    min_speed_um_per_s: float | None = None
    delta: float = DEFAULT_DELTA
    alpha_margin_rad: float = DEFAULT_ALPHA_MARGIN_RAD
    name: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.params, SwimmerParams):
            raise ValueError(f"params must be a SwimmerParams, got {type(self.params).__name__}")
        if self.mode not in GAIT_MODES:
            raise ValueError(f"mode must be one of {GAIT_MODES}, got {self.mode!r}")
        object.__setattr__(self, "hmax_mT", positive_number("hmax_mT", self.hmax_mT))
        if self.direction_rad is not None:
            object.__setattr__(self, "direction_rad", real_number("direction_rad", self.direction_rad))
        object.__setattr__(self, "turn_rad", real_number("turn_rad", self.turn_rad))
        object.__setattr__(self, "g", _optional_tuple("g", self.g, 3))
        if self.mode == "primitive":
            if self.g is None:
                raise ValueError("g = (dx_um, dy_um, dtheta_rad) is required in primitive mode, got None")
            if self.direction_rad is not None or self.turn_rad != 0.0:
                raise ValueError("primitive mode takes g, not direction_rad/turn_rad")
        elif self.g is not None:
            raise ValueError(f"g is for primitive mode only (mode {self.mode!r}); use direction_rad and turn_rad")
        tau = self.params.scales.time_s
        if self.period_s is not None:
            object.__setattr__(self, "period_s", positive_number("period_s", self.period_s))
            if self.period_bounds_s is not None:
                raise ValueError("give period_s (fixed) or period_bounds_s (free), not both")
        bounds = _optional_tuple("period_bounds_s", self.period_bounds_s, 2)
        if bounds is not None:
            lo, hi = bounds
            if not 0 < lo <= hi:
                raise ValueError(f"period_bounds_s must satisfy 0 < min <= max, got {self.period_bounds_s!r}")
        elif self.period_s is None:
            bounds = (PERIOD_BOUNDS_TAU[0] * tau, PERIOD_BOUNDS_TAU[1] * tau)
        object.__setattr__(self, "period_bounds_s", bounds)
        if self.mode == "efficiency":
            if self.min_speed_um_per_s is None:
                raise ValueError("min_speed_um_per_s is required in efficiency mode, got None")
            object.__setattr__(self, "min_speed_um_per_s", positive_number("min_speed_um_per_s", self.min_speed_um_per_s))
        elif self.min_speed_um_per_s is not None:
            raise ValueError(f"min_speed_um_per_s is for efficiency mode only (mode {self.mode!r})")
        object.__setattr__(self, "delta", nonnegative_number("delta", self.delta))
        margin = real_number("alpha_margin_rad", self.alpha_margin_rad)
        if not 0 < margin < math.pi:
            raise ValueError(f"alpha_margin_rad must lie in (0, pi), got {self.alpha_margin_rad!r}")
        object.__setattr__(self, "alpha_margin_rad", margin)
        if not isinstance(self.name, str) or (self.name and not GAIT_NAME_PATTERN.match(self.name)):
            raise ValueError(f"name must be a file name (letters, digits, _ . + -), got {self.name!r}")

    @property
    def kind(self) -> str:
        """The objective's form (one NLP is built per kind and grid)."""
        if self.mode == "primitive":
            return "primitive"
        return f"{self.mode}_{'free' if self.direction_rad is None else 'direction'}"

    @property
    def free_period(self) -> bool:
        """P is a decision variable."""
        return self.period_s is None

    @property
    def label(self) -> str:
        """The name, or one made from the mode and its numbers."""
        if self.name:
            return self.name
        if self.mode == "primitive":
            dx, dy, dth = self.g  # type: ignore[misc]
            return f"primitive_{dx:+.3g}um_{dy:+.3g}um_{dth:+.3g}rad"
        d = "free" if self.direction_rad is None else f"{self.direction_rad:+.3g}rad"
        return f"{self.mode}_{d}_turn{self.turn_rad:+.3g}rad"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (the swimmer is stored once per library)."""
        return {
            "name": self.label,
            "mode": self.mode,
            "hmax_mT": self.hmax_mT,
            "direction_rad": self.direction_rad,
            "turn_rad": self.turn_rad,
            "g": None if self.g is None else list(self.g),
            "period_s": self.period_s,
            "period_bounds_s": None if self.period_bounds_s is None else list(self.period_bounds_s),
            "min_speed_um_per_s": self.min_speed_um_per_s,
            "delta": self.delta,
            "alpha_margin_rad": self.alpha_margin_rad,
        }


# ---- the gait record ---------------------------------------------------------------------------
def _rot(theta: np.ndarray | float) -> np.ndarray:
    """r_θ as (…, 2, 2)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([np.stack([c, -s], axis=-1), np.stack([s, c], axis=-1)], axis=-2)


def _readonly(a: Any, shape_tail: tuple[int, ...], name: str) -> np.ndarray:
    arr = np.array(a, dtype=float)
    if arr.ndim != 1 + len(shape_tail) or arr.shape[1:] != shape_tail:
        raise ValueError(f"{name} must have shape (K+1, {', '.join(map(str, shape_tail))}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Gait:
    """One stroke (physical units; see the module doc for the frames).

    Attributes:
        name: a file name.
        params: the swimmer.
        hmax_mT: the bound it was optimised under (mT).
        period_s: P (s).
        t_s: (K+1,) sample times over one cycle, 0 … P.
        H_start_mT: (K+1, 2) field in the start frame (mT), piecewise constant: row k is
            applied on [t_k, t_{k+1}); the last row repeats the one before.
        alpha_start_rad: the shape at the cycle start (and, periodic, at its end).
        g: (Δx μm, Δy μm, Δθ rad) over one cycle, in the start frame, from the CVODES
            re-simulation of one cycle from the start state.
        energy_mT2_s: ∫|H|² dt over one cycle (exact for the piecewise-constant field).
        Z: (K+1, n+2) states at ``t_s`` over one cycle from the start state (CVODES), or None.
        status: Ipopt's return status of the solve ("" when not from a solve).
        verified: True only when the re-simulation checks of the module doc passed.
        verification: the figures of those checks (see :func:`verify_gait`).
        problem: the GaitProblem's description (JSON-ready).
        stats: solver statistics (iterations, times, objective, grid).
    """

    name: str
    params: SwimmerParams
    hmax_mT: float
    period_s: float
    t_s: np.ndarray
    H_start_mT: np.ndarray
    alpha_start_rad: tuple[float, ...]
    g: tuple[float, float, float]
    energy_mT2_s: float
    Z: np.ndarray | None = None
    status: str = ""
    verified: bool = False
    verification: Mapping[str, Any] = field(default_factory=dict)
    problem: Mapping[str, Any] = field(default_factory=dict)
    stats: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not GAIT_NAME_PATTERN.match(self.name):
            raise ValueError(f"gait name must be a file name (letters, digits, _ . + -), got {self.name!r}")
        if not isinstance(self.params, SwimmerParams):
            raise ValueError(f"params must be a SwimmerParams, got {type(self.params).__name__}")
        object.__setattr__(self, "hmax_mT", positive_number("hmax_mT", self.hmax_mT))
        object.__setattr__(self, "period_s", positive_number("period_s", self.period_s))
        t = np.array(self.t_s, dtype=float).ravel()
        if t.size < 2 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise ValueError("t_s must be at least 2 finite, strictly increasing times")
        if abs(t[0]) > 0 or not math.isclose(t[-1], self.period_s, rel_tol=1e-9):
            raise ValueError(f"t_s must run from 0 to period_s={self.period_s!r}, got {t[0]!r} … {t[-1]!r}")
        t.setflags(write=False)
        object.__setattr__(self, "t_s", t)
        H = _readonly(self.H_start_mT, (2,), "H_start_mT")
        if H.shape[0] != t.size:
            raise ValueError(f"H_start_mT must have {t.size} rows (one per time), got {H.shape[0]}")
        object.__setattr__(self, "H_start_mT", H)
        a = _optional_tuple("alpha_start_rad", self.alpha_start_rad, self.params.n_joints)
        object.__setattr__(self, "alpha_start_rad", a)
        object.__setattr__(self, "g", _optional_tuple("g", self.g, 3))
        object.__setattr__(self, "energy_mT2_s", nonnegative_number("energy_mT2_s", self.energy_mT2_s))
        if self.Z is not None:
            Z = _readonly(self.Z, (self.params.n_states,), "Z")
            if Z.shape[0] != t.size:
                raise ValueError(f"Z must have {t.size} rows (one per time), got {Z.shape[0]}")
            object.__setattr__(self, "Z", Z)

    # ---- derived figures ---------------------------------------------------------------
    @property
    def n_intervals(self) -> int:
        """Number of piecewise-constant field intervals K."""
        return int(self.t_s.size - 1)

    @property
    def distance_um(self) -> float:
        """|(Δx, Δy)| per cycle (μm)."""
        return float(math.hypot(self.g[0], self.g[1]))

    @property
    def speed_um_per_s(self) -> float:
        """Mean speed of the tracked point, |(Δx, Δy)|/P (μm/s)."""
        return self.distance_um / self.period_s

    @property
    def direction_rad(self) -> float:
        """atan2(Δy, Δx): the direction of travel in the start frame (rad)."""
        return float(math.atan2(self.g[1], self.g[0]))

    @property
    def turn_rad(self) -> float:
        """Δθ per cycle (rad)."""
        return float(self.g[2])

    @property
    def turn_rate_rad_per_s(self) -> float:
        """Δθ/P (rad/s)."""
        return self.turn_rad / self.period_s

    @property
    def energy_per_distance_mT2_s_per_um(self) -> float:
        """Energy per unit distance (mT²·s/μm); inf for a gait that does not move."""
        d = self.distance_um
        return self.energy_mT2_s / d if d > 0 else math.inf

    @property
    def max_field_mT(self) -> float:
        """max_k |H_k| (mT)."""
        return float(np.max(np.linalg.norm(self.H_start_mT[:-1], axis=1)))

    def lab_field_mT(self, theta_rad: float = 0.0) -> np.ndarray:
        """The field rows (mT) of a cycle started at heading ``theta_rad``: r_θ H_start."""
        return self.H_start_mT @ _rot(real_number("theta_rad", theta_rad)).T

    def start_state(self, x_um: float = 0.0, y_um: float = 0.0, theta_rad: float = 0.0) -> np.ndarray:
        """(x, y, θ, α_start) (μm, rad): where a cycle of this gait starts."""
        return np.array([x_um, y_um, theta_rad, *self.alpha_start_rad], dtype=float)

    def compose(self, pose: tuple[float, float, float]) -> tuple[float, float, float]:
        """The pose (x μm, y μm, θ rad) after one cycle started at ``pose`` (Remark 1)."""
        x, y, th = (real_number(f"pose[{i}]", v) for i, v in enumerate(pose))
        dx, dy = _rot(th) @ np.array(self.g[:2])
        return (x + float(dx), y + float(dy), th + self.turn_rad)

    def simulate_cycles(self, cycles: int, Z0: Any = None, heading_rad: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Re-simulate ``cycles`` repetitions with CVODES, the open-loop lab field
        r_{φ + kΔθ} H_start in cycle k (φ = ``heading_rad``, the heading the first cycle is
        planned for), from Z0 (physical; default the gait's start state at the origin with
        θ = φ); returns (t s, Z) at every field switch. Raises ValueError if CVODES fails."""
        phi = real_number("heading_rad", heading_rad)
        if Z0 is None:
            Z0 = self.start_state(theta_rad=phi)
        if isinstance(cycles, bool) or not isinstance(cycles, (int, np.integer)) or cycles < 1:
            raise ValueError(f"cycles must be a positive integer, got {cycles!r}")
        sc = self.params.scales
        z0 = np.array(Z0, dtype=float).ravel()
        if z0.shape != (self.params.n_states,):
            raise ValueError(f"Z0 must have {self.params.n_states} entries, got {z0.shape[0]}")
        z0 = z0.copy()
        z0[:2] /= sc.length_um
        model = build_model(self.params)
        t_cycle = self.t_s / sc.time_s
        H = self.H_start_mT[:-1] @ _rot(phi).T / sc.field_mT
        Z, ok, msg = _resimulate_cycles(model, t_cycle, H, self.turn_rad, z0, int(cycles))
        if not ok:
            raise ValueError(f"gait {self.name!r}: CVODES failed: {msg}")
        Z = Z.copy()
        Z[:, :2] *= sc.length_um
        t = np.concatenate([[0.0]] + [k * self.period_s + self.t_s[1:] for k in range(int(cycles))])
        return t, Z

    def summary(self) -> dict[str, Any]:
        """The figures of merit (JSON-ready)."""
        return {
            "name": self.name,
            "period_s": self.period_s,
            "period_tau": self.period_s / self.params.scales.time_s,
            "speed_um_per_s": self.speed_um_per_s,
            "direction_rad": self.direction_rad,
            "turn_rad": self.turn_rad,
            "turn_rate_rad_per_s": self.turn_rate_rad_per_s,
            "distance_um": self.distance_um,
            "energy_mT2_s": self.energy_mT2_s,
            "energy_per_distance_mT2_s_per_um": self.energy_per_distance_mT2_s_per_um,
            "max_field_mT": self.max_field_mT,
            "hmax_mT": self.hmax_mT,
            "verified": bool(self.verified),
        }

    def solution(self) -> Solution:
        """One cycle from the start state as a :class:`Solution` (method "gait"): body-frame
        rows r_{−θ(t_k)} H_start,k (so that ``H_lab`` gives the start-frame rows back)."""
        if self.Z is None:
            raise ValueError(f"gait {self.name!r} has no states Z (not re-simulated)")
        th = self.Z[:, 2]
        H_body = np.einsum("kji,kj->ki", _rot(th), self.H_start_mT)  # r_{−θ} H = r_θᵀ H
        model_free_D = self.verification.get("D_cycle") if self.verification else None
        D = np.asarray(model_free_D, dtype=float) if model_free_D is not None else np.full(self.t_s.size, np.nan)
        return Solution(
            method="gait",
            params=self.params,
            t=np.array(self.t_s),
            Z=np.array(self.Z),
            H=H_body,
            D=D,
            status=self.status or ("verified" if self.verified else "unverified"),
            success=bool(self.verified),
            control="piecewise_constant",
            energy_mT2_s=self.energy_mT2_s,
            stats={"gait": self.summary()},
            field_frame="lab",
        )

    def to_dict(self) -> dict[str, Any]:
        """The library.json entry (everything but the per-sample columns of the CSV)."""
        return {
            **self.summary(),
            "file": f"{self.name}.csv",
            "alpha_start_rad": list(self.alpha_start_rad),
            "g": {"dx_um": self.g[0], "dy_um": self.g[1], "dtheta_rad": self.g[2]},
            "n_intervals": self.n_intervals,
            "status": self.status,
            "verification": {k: v for k, v in dict(self.verification).items() if k != "D_cycle"},
            "D_cycle": None if not self.verification else self.verification.get("D_cycle"),
            "problem": dict(self.problem),
            "stats": dict(self.stats),
        }


# ---- the library -----------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class GaitLibrary:
    """Gaits of one swimmer under one bound (the input of the long-path planner).

    Attributes:
        params: the swimmer.
        hmax_mT: the bound (mT).
        gaits: the verified gaits.
        baseline: the best classic oscillating field under the same bound (see
            :mod:`ocp.sinusoid`), JSON-ready, or None.
        meta: anything else worth keeping (rejected gaits, timings, versions), JSON-ready.
    """

    params: SwimmerParams
    hmax_mT: float
    gaits: tuple[Gait, ...]
    baseline: Mapping[str, Any] | None = None
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "hmax_mT", positive_number("hmax_mT", self.hmax_mT))
        gaits = tuple(self.gaits)
        names = [g.name for g in gaits]
        if len(set(names)) != len(names):
            raise ValueError(f"gait names must be unique, got {names}")
        for g in gaits:
            if not isinstance(g, Gait):
                raise ValueError(f"gaits must be Gait records, got {type(g).__name__}")
            if g.params != self.params:
                raise ValueError(f"gait {g.name!r} is for another swimmer than the library's")
        object.__setattr__(self, "gaits", gaits)

    def __getitem__(self, name: str) -> Gait:
        for g in self.gaits:
            if g.name == name:
                return g
        raise KeyError(f"no gait {name!r} in the library (gaits: {[g.name for g in self.gaits]})")

    def fastest(self) -> Gait:
        """The gait of largest mean speed."""
        if not self.gaits:
            raise ValueError("the library has no gaits")
        return max(self.gaits, key=lambda g: g.speed_um_per_s)

    def to_dict(self) -> dict[str, Any]:
        """The content of library.json."""
        return {
            "format_version": LIBRARY_FORMAT_VERSION,
            "params": self.params.to_dict(),
            "hmax_mT": self.hmax_mT,
            "units": {"t": "s", "x": "um", "y": "um", "angles": "rad", "H": "mT", "energy": "mT^2 s"},
            "field_convention": (
                "H_start (CSV columns Hx, Hy) is the field in the frame of S1 at the cycle start; row k "
                "is applied on [t_k, t_{k+1}); a cycle started at heading theta applies r_theta H_start"
            ),
            "baseline": None if self.baseline is None else dict(self.baseline),
            "gaits": [g.to_dict() for g in self.gaits],
            "meta": dict(self.meta),
        }

    def save(self, folder: str | FsPath) -> FsPath:
        """Write ``folder/library.json`` and one ``NAME.csv`` per gait (each file atomically,
        library.json last); returns the folder."""
        out = FsPath(folder)
        for g in self.gaits:
            atomic_write_text(out / f"{g.name}.csv", g.solution().to_csv_text())
        atomic_write_text(out / LIBRARY_FILE, to_json(self.to_dict()))
        return out

    @classmethod
    def load(cls, folder: str | FsPath) -> "GaitLibrary":
        """Read a library written by :meth:`save`."""
        import json

        root = FsPath(folder)
        path = root / LIBRARY_FILE
        try:
            meta = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ValueError(f"no gait library in {str(root)!r} ({LIBRARY_FILE} missing)") from None
        except json.JSONDecodeError as err:
            raise ValueError(f"{path}: not valid JSON: {err}") from None
        params = SwimmerParams.from_dict(meta["params"])
        nj = params.n_joints
        gaits = []
        for entry in meta.get("gaits", []):
            _, _, data = read_csv_table(root / entry["file"])
            t, Z, H_lab = data[:, 0], data[:, 1 : 4 + nj], data[:, 6 + nj : 8 + nj]
            verification = dict(entry.get("verification") or {})
            if entry.get("D_cycle") is not None:
                verification["D_cycle"] = entry["D_cycle"]
            g = entry["g"]
            gaits.append(
                Gait(
                    name=entry["name"],
                    params=params,
                    hmax_mT=float(entry["hmax_mT"]),
                    period_s=float(entry["period_s"]),
                    t_s=t,
                    H_start_mT=H_lab,
                    alpha_start_rad=tuple(entry["alpha_start_rad"]),
                    g=(float(g["dx_um"]), float(g["dy_um"]), float(g["dtheta_rad"])),
                    energy_mT2_s=float(entry["energy_mT2_s"]),
                    Z=Z,
                    status=str(entry.get("status", "")),
                    verified=bool(entry.get("verified", False)),
                    verification=verification,
                    problem=dict(entry.get("problem") or {}),
                    stats=dict(entry.get("stats") or {}),
                )
            )
        return cls(params=params, hmax_mT=float(meta["hmax_mT"]), gaits=tuple(gaits), baseline=meta.get("baseline"), meta=meta.get("meta") or {})


# ---- re-simulation and verification ---------------------------------------------------------
def _cycle_fields(H_start_nd: np.ndarray, turn: float, cycles: int, first: int = 0) -> np.ndarray:
    """Open-loop lab field rows of cycles first … first+cycles−1: cycle k applies r_{kΔθ} H_start."""
    return np.vstack([H_start_nd @ _rot(k * turn).T for k in range(first, first + cycles)])


def _resimulate_cycles(
    model: SwimmerModel, t_cycle: np.ndarray, H_start_nd: np.ndarray, turn: float, Z0: np.ndarray, cycles: int, first: int = 0
) -> tuple[np.ndarray, bool, str]:
    """CVODES over cycles first … first+cycles−1 of the open-loop lab field, from Z0
    (nondimensional; ``t_cycle`` the switch times of one cycle, 0 … P, row k of
    ``H_start_nd`` applied on [t_k, t_{k+1})).

    The one place the gait work re-simulates (to be pointed at the shared verdict function
    when it exists): ``models.simulate.simulate_nd``, lab frame, piecewise constant, output
    at every field switch. Returns (Z at the switches, success, message).
    """
    P = float(t_cycle[-1])
    t = np.concatenate([[first * P]] + [(first + k) * P + t_cycle[1:] for k in range(cycles)])
    res = simulate_nd(
        model, Z0, t, _cycle_fields(H_start_nd, turn, cycles, first), frame="lab", kind="pwc", rtol=DEFAULT_RTOL, atol=DEFAULT_ATOL
    )
    return res.Z, bool(res.success), res.message


def _per_cycle_motion(Z: np.ndarray, n: int) -> np.ndarray:
    """(cycles, 3): rigid motion of each cycle in the frame of the swimmer at its start."""
    ends = Z[::n]
    dp = np.diff(ends[:, :2], axis=0)
    th = ends[:-1, 2]
    local = np.einsum("kji,kj->ki", _rot(th), dp)  # r_{−θ_k} Δp_k
    return np.column_stack([local, np.diff(ends[:, 2])])


def _run_figures(Z: np.ndarray, n: int, g_nd: np.ndarray, alpha_start: np.ndarray, stroke: float, model: SwimmerModel) -> dict[str, Any]:
    """Per-cycle agreement of one re-simulated run with the gait (nondimensional inputs).

    The error of cycle k is (|Δp_k − Δp| + ℓ|Δθ_k − Δθ|) / (|Δp| + ℓ|Δθ|) (a heading error δθ
    moves a point one body length away by ℓδθ, so both parts are lengths); the shape error
    is max_i |α_i(kP) − α_i,start| over the stroke's extent max_i (max α_i − min α_i).
    """
    motion = _per_cycle_motion(Z, n)
    scale = math.hypot(g_nd[0], g_nd[1]) + abs(g_nd[2])
    err = (np.linalg.norm(motion[:, :2] - g_nd[:2], axis=1) + np.abs(motion[:, 2] - g_nd[2])) / max(scale, 1e-300)
    shape_err = np.max(np.abs(Z[n::n, 3:] - alpha_start), axis=1) / max(stroke, 1e-300)
    ok = (err <= VERIFY_RTOL) & (shape_err <= VERIFY_RTOL)
    bad = np.nonzero(~ok)[0]
    transient = 0 if bad.size == 0 else int(bad[-1]) + 1  # cycles before the last run of agreeing ones
    D = np.array(model.D.map(Z.shape[0])(Z[:, 3:].T)).ravel()
    after = err[transient:]
    pos = err[1:][err[1:] > 0]
    growth = float((pos[-1] / pos[0]) ** (1.0 / (pos.size - 1))) if pos.size >= 2 else float("nan")
    return {
        "error_growth_per_cycle": growth,
        "cycles": int(err.size),
        "cycle_error": err.tolist(),
        "shape_error": shape_err.tolist(),
        "transient_cycles": transient,
        "agrees": bool(err.size - transient >= VERIFY_TAIL),
        "max_error_after_transient": float(np.max(after)) if after.size else math.inf,
        "min_D": float(np.min(D)),
        "final_motion_nd": motion[-1].tolist(),
        "heading_offset_rad": float(Z[-1, 2] - err.size * g_nd[2]),
    }


def verify_gait(
    model: SwimmerModel,
    H_start_nd: np.ndarray,
    period: float,
    alpha_start: np.ndarray,
    g_nd: np.ndarray,
    delta: float,
    cycles: int = VERIFY_CYCLES,
    max_cycles: int = MAX_VERIFY_CYCLES,
) -> dict[str, Any]:
    """The re-simulation checks of the module doc, nondimensional (ℓ, τ, H₀).

    From the start state: ``cycles`` periods, every one of which must agree (no transient).
    From the rest shape (θ = 0 at the origin): ``cycles`` periods, continued ``cycles`` at a
    time while the last VERIFY_TAIL cycles do not all agree, up to ``max_cycles``: the
    transient is the number of cycles before the agreement starts (reported in cycles and τ).
    Both runs must keep D ≥ δ at every field switch.

    Returns a JSON-ready dict: ``verified``, ``reason`` (why not, "" if verified), per run
    ("from_start", "from_rest") the per-cycle errors and figures of :func:`_run_figures`, the
    CVODES CPU time, and ``Z_cycle``, the states of the first cycle from the start state.
    """
    for name, value in (("cycles", cycles), ("max_cycles", max_cycles)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < VERIFY_TAIL:
            raise ValueError(f"{name} must be an integer >= {VERIFY_TAIL}, got {value!r}")
    n = H_start_nd.shape[0]
    t_cycle = np.linspace(0.0, period, n + 1)
    turn = float(g_nd[2])
    cpu0 = time.process_time()
    out: dict[str, Any] = {"rtol": VERIFY_RTOL, "tail_cycles": VERIFY_TAIL}
    reasons: list[str] = []
    z_start = np.concatenate([[0.0, 0.0, 0.0], alpha_start])
    Z, ok, msg = _resimulate_cycles(model, t_cycle, H_start_nd, turn, z_start, int(cycles))
    Z_cycle = Z[: n + 1] if ok else None
    stroke = float(np.max(np.ptp(Z[: n + 1, 3:], axis=0))) if ok else 1.0
    if ok:
        fig = _run_figures(Z, n, g_nd, alpha_start, stroke, model)
        out["from_start"] = fig
        if fig["transient_cycles"] > 0:
            reasons.append(
                f"from_start: cycle {fig['transient_cycles'] - 1} disagrees by more than {VERIFY_RTOL:.0%} "
                f"(largest error {max(fig['cycle_error']):.3g})"
            )
    else:
        out["from_start"] = {"agrees": False, "message": msg}
        reasons.append(f"from_start: integrator failed ({msg})")
    rest = np.concatenate([[0.0, 0.0, 0.0], np.asarray(model.params.rest_angles_rad, dtype=float)])
    runs: list[np.ndarray] = []
    z, done = rest, 0
    tail_errors: list[float] = []
    while done < max_cycles and not reasons:  # a gait off its own orbit is not worth a run from rest
        batch = min(int(cycles), int(max_cycles) - done)
        Zb, ok_b, msg_b = _resimulate_cycles(model, t_cycle, H_start_nd, turn, z, batch, first=done)
        if not ok_b:
            reasons.append(f"from_rest: integrator failed ({msg_b})")
            break
        runs.append(Zb if not runs else Zb[1:])
        done += batch
        z = Zb[-1]
        fig = _run_figures(np.vstack(runs), n, g_nd, alpha_start, stroke, model)
        if fig["agrees"]:
            break
        tail_errors.append(float(np.median(fig["cycle_error"][-VERIFY_TAIL:])))
        if len(tail_errors) >= 2 and tail_errors[-1] > CONVERGENCE_FACTOR * tail_errors[-2]:
            break  # not approaching the gait: the swimmer settled on another motion
    if not runs and reasons:
        out["from_rest"] = {"agrees": False, "message": "skipped: the run from the start state failed"}
    if runs:
        fig = _run_figures(np.vstack(runs), n, g_nd, alpha_start, stroke, model)
        fig["transient_tau"] = fig["transient_cycles"] * period
        out["from_rest"] = fig
        if not fig["agrees"]:
            reasons.append(
                f"from_rest: no {VERIFY_TAIL} agreeing cycles within {done} cycles (last error {fig['cycle_error'][-1]:.3g}"
                f"{', not decreasing' if done < max_cycles else ''})"
            )
    for label in ("from_start", "from_rest"):
        fig = out.get(label, {})
        if "min_D" in fig and fig["min_D"] < delta:
            reasons.append(f"{label}: D falls to {fig['min_D']:.4g} < delta = {delta:g}")
    out["verified"] = not reasons
    out["reason"] = "; ".join(reasons)
    out["cpu_s"] = time.process_time() - cpu0
    out["Z_cycle"] = Z_cycle
    return out


# ---- the transcription ------------------------------------------------------------------------
@dataclass(frozen=True)
class _GaitNLP:
    """One built NLP (a kind of objective on a grid) and its index maps."""

    kind: str
    solver: ca.Function
    layout: Layout
    n_w: int
    nc: int
    n_dyn: int
    nD: int
    g_slices: dict[str, slice]
    ng: int
    s_mesh: np.ndarray
    tau: np.ndarray
    field_scale: float
    build_time_s: float
    energy: ca.Function
    end_pose: ca.Function


def _lab_residual(model: SwimmerModel) -> ca.Function:
    """(Z, Ż, H_start) → model.residual(Z, Ż, r_{−θ} H_start): the field fixed in the start frame."""
    Z = ca.SX.sym("Z", model.nx)
    Zd = ca.SX.sym("Zdot", model.nx)
    H = ca.SX.sym("H", 2)
    return ca.Function("residual_lab", [Z, Zd, H], [model.residual(Z, Zd, model.field_to_lab(-Z[2], H))])


def _build_nlp(model: SwimmerModel, grid: Grid, kind: str, field_scale: float, ipopt: IpoptOptions) -> _GaitNLP:
    """The periodic NLP of one cycle on ``grid`` with time normalised by P.

    Decision vector w = [Layout(Xm, Xc, U); P]: U is the start-frame field divided by
    ``field_scale`` (= Hmax, so |U| ≤ 1), P the period (τ). The constraints of each element
    (collocation residuals with the element length P·Δs, continuity, D at the collocation
    points) are one SX Function of the element's unknowns and P, mapped over the elements;
    their Jacobian and Lagrangian Hessian are taken per element and summed into the global
    sparse matrices with :mod:`ocp.collocation`'s assembly (as the tracking NLP does). The
    global terms (objective, periodicity, |H| ≤ Hmax, the speed floor) are SX of w.
    NLP parameter p = (cos φ, sin φ, s): the direction φ (unused by the free and primitive
    kinds) and the objective's scale s = (Hmax/H₀)² of the problem solved: the progress per
    cycle grows like the field squared, so speed/s and energy/s are O(0.1–1) at any bound.
    """
    t0 = time.perf_counter()
    nx, d, m = model.nx, grid.degree, grid.elements
    Ne, N = grid.n_elements, grid.N
    K = Ne + 1
    lay = Layout(nx=nx, K=K, Ne=Ne, d=d, N=N)
    n_w = lay.n_w + 1
    legendre = grid.scheme == "legendre"
    tau = np.asarray(ca.collocation_points(d, grid.scheme), dtype=float)
    Cm, Dm, _ = (np.asarray(v, dtype=float) for v in ca.collocation_coeff(list(tau)))
    Dm = Dm.ravel()
    s_mesh = grid.mesh(1.0)
    ds = np.diff(s_mesh)
    res_lab = _lab_residual(model)
    fs = float(field_scale)

    # ---- one element: v = [X_start, X_1..X_d, X_end, U, P], q = [Δs]
    nv = nx * (d + 2) + 3
    v = ca.SX.sym("v", nv)
    q = ca.SX.sym("q", 1)
    Xs = v[0:nx]
    Xc_e = [v[nx * (1 + j) : nx * (2 + j)] for j in range(d)]
    Xe = v[nx * (d + 1) : nx * (d + 2)]
    He = fs * v[nx * (d + 2) : nx * (d + 2) + 2]
    h = v[nv - 1] * q[0]
    parts = element_defects(Xs, Xc_e, Xe, Cm, Dm, lambda Z, Zdot: res_lab(Z, Zdot, He), h)
    n_dyn = nx * (d + 1)
    D_args = [Xc_e[j][3:] for j in range(d)] + ([Xe[3:]] if legendre else [])
    parts += [model.D(a) for a in D_args]
    nD = len(D_args)
    c_e = ca.vertcat(*parts)
    nc = c_e.numel()
    lam_e = ca.SX.sym("lam", nc)
    J_e = ca.jacobian(c_e, v)
    H_e = ca.triu(ca.hessian(ca.dot(lam_e, c_e), v)[0])
    f_c = ca.Function("gait_elem_c", [v, q], [ca.cse(c_e)])
    f_J = ca.Function("gait_elem_J", [v, q], [ca.cse(ca.vertcat(*J_e.nonzeros()))])
    f_H = ca.Function("gait_elem_H", [v, q, lam_e], [ca.cse(ca.vertcat(*H_e.nonzeros()))])
    Jr, Jc = _triplets(J_e.sparsity())
    Hr, Hc = _triplets(H_e.sparsity())

    e_idx = np.arange(Ne)
    base_c, base_u = K * nx, K * nx + Ne * d * nx
    V_idx = np.empty((nv, Ne), dtype=np.int64)
    V_idx[0:nx] = e_idx[None, :] * nx + np.arange(nx)[:, None]
    for j in range(d):
        V_idx[nx * (1 + j) : nx * (2 + j)] = base_c + (e_idx[None, :] * d + j) * nx + np.arange(nx)[:, None]
    V_idx[nx * (d + 1) : nx * (d + 2)] = (e_idx[None, :] + 1) * nx + np.arange(nx)[:, None]
    V_idx[nx * (d + 2) : nx * (d + 2) + 2] = base_u + (e_idx[None, :] // m) * 2 + np.arange(2)[:, None]
    V_idx[nv - 1] = n_w - 1
    Qd = ca.DM(ds.reshape(1, -1))

    # ---- global part (SX of w and p)
    ws = ca.SX.sym("w", n_w)
    ps = ca.SX.sym("p", 3)
    Xm, _, U = lay.unpack(ws[0 : lay.n_w])
    P = ws[n_w - 1]
    energy = P / N * fs**2 * ca.sumsqr(U)
    dx, dy = Xm[K - 1, 0], Xm[K - 1, 1]
    along = ps[0] * dx + ps[1] * dy
    dist2 = dx**2 + dy**2
    v2 = ps[2]  # (Hmax/H₀)² of the problem: progress per cycle grows like the field squared
    glob: list[tuple[str, ca.SX]] = [
        ("periodic", (Xm[K - 1, 3:] - Xm[0, 3:]).T),
        ("hmax", ca.sum2(U**2)),
    ]
    if kind == "speed_direction":
        f_expr = -along / P / v2
    elif kind == "speed_free":
        f_expr = -dist2 / P**2 / v2**2
    elif kind == "efficiency_direction":
        f_expr = energy / along
        glob.append(("speed_floor", along / P))
    elif kind == "efficiency_free":
        f_expr = energy / ca.sqrt(dist2)
        glob.append(("speed_floor", ca.sqrt(dist2) / P))
    elif kind == "primitive":
        f_expr = energy / v2
    else:  # pragma: no cover - kinds come from GaitProblem.kind
        raise ValueError(f"unknown gait NLP kind {kind!r}")
    g_glob = ca.vertcat(*[b[1] for b in glob])
    ng_glob = g_glob.numel()
    lam_glob = ca.SX.sym("lam_glob", ng_glob)
    sigma = ca.SX.sym("sigma")
    Jg = ca.jacobian(g_glob, ws)
    Hg = ca.triu(ca.hessian(sigma * f_expr + ca.dot(lam_glob, g_glob), ws)[0])
    gradf_fun = ca.Function("gradf", [ws, ps], [f_expr, ca.gradient(f_expr, ws)])
    gg_fun = ca.Function("g_glob", [ws, ps], [g_glob])
    Jg_fun = ca.Function("J_glob", [ws, ps], [ca.vertcat(*Jg.nonzeros())])
    Hg_fun = ca.Function("H_glob", [ws, ps, sigma, lam_glob], [ca.vertcat(*Hg.nonzeros())])
    Jgr, Jgc = _triplets(Jg.sparsity())
    Hgr, Hgc = _triplets(Hg.sparsity())

    # ---- assemble the MX NLP and its derivatives
    ng_el = nc * Ne
    ng = ng_el + ng_glob
    x = ca.MX.sym("x", n_w)
    p = ca.MX.sym("p", 3)
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", ng)
    Vx = ca.reshape(x[V_idx.T.ravel().tolist()], nv, Ne)
    g_mx = ca.vertcat(ca.vec(f_c.map(Ne)(Vx, Qd)), gg_fun(x, p))
    rows = np.concatenate([(e_idx[None, :] * nc + Jr[:, None]).ravel(order="F"), ng_el + Jgr])
    cols = np.concatenate([V_idx[Jc, :].ravel(order="F"), Jgc])
    spJ, AJ = _assembly(ng, n_w, rows, cols)
    J_nz = ca.vertcat(ca.vec(f_J.map(Ne)(Vx, Qd)), Jg_fun(x, p))
    jac_g = ca.Function("jac_g", [x, p], [g_mx, ca.MX(spJ, ca.mtimes(AJ, J_nz))], ["x", "p"], ["g", "jac_g_x"])
    gi, gj = V_idx[Hr, :], V_idx[Hc, :]
    rows = np.concatenate([np.minimum(gi, gj).ravel(order="F"), np.minimum(Hgr, Hgc)])
    cols = np.concatenate([np.maximum(gi, gj).ravel(order="F"), np.maximum(Hgr, Hgc)])
    spH, AH = _assembly(n_w, n_w, rows, cols)
    lam_el = ca.reshape(lam_g[0:ng_el], nc, Ne)
    H_nz = ca.vertcat(ca.vec(f_H.map(Ne)(Vx, Qd, lam_el)), Hg_fun(x, p, lam_f, lam_g[ng_el:]))
    hess_lag = ca.Function(
        "hess_lag", [x, p, lam_f, lam_g], [ca.MX(spH, ca.mtimes(AH, H_nz))], ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]
    )
    f_x, gf_x = gradf_fun(x, p)
    grad_f = ca.Function("grad_f", [x, p], [f_x, gf_x], ["x", "p"], ["f", "grad_f_x"])
    opts = ipopt.nlpsol_options()
    opts.update({"grad_f": grad_f, "jac_g": jac_g, "hess_lag": hess_lag})
    solver = ca.nlpsol(f"gait_{kind}", "ipopt", {"x": x, "p": p, "f": f_x, "g": g_mx}, opts)
    g_slices = {"elements": slice(0, ng_el)}
    off = ng_el
    for name, expr in glob:
        g_slices[name] = slice(off, off + expr.numel())
        off += expr.numel()
    return _GaitNLP(
        kind=kind,
        solver=solver,
        layout=lay,
        n_w=n_w,
        nc=nc,
        n_dyn=n_dyn,
        nD=nD,
        g_slices=g_slices,
        ng=ng,
        s_mesh=s_mesh,
        tau=tau,
        field_scale=fs,
        build_time_s=time.perf_counter() - t0,
        energy=ca.Function("energy", [ws], [energy]),
        end_pose=ca.Function("end_pose", [ws], [Xm[K - 1, 0:3].T]),
    )


# ---- initial guesses ---------------------------------------------------------------------------
@dataclass(frozen=True)
class CycleGuess:
    """An initial guess for one cycle (nondimensional): start-frame field samples, piecewise
    constant on equal intervals, the start shape and the period (τ)."""

    H_start: np.ndarray
    alpha_start: np.ndarray
    period: float

    @classmethod
    def from_gait(cls, gait: Gait) -> "CycleGuess":
        """The gait's own field, shape and period, nondimensional."""
        sc = gait.params.scales
        t = gait.t_s
        if not np.allclose(np.diff(t), t[1] - t[0], rtol=1e-9, atol=0.0):
            raise ValueError(f"gait {gait.name!r}: a guess needs equal field intervals")
        return cls(gait.H_start_mT[:-1] / sc.field_mT, np.array(gait.alpha_start_rad), gait.period_s / sc.time_s)

    @classmethod
    def from_sinusoid(cls, orbit: SinusoidOrbit, n: int, params: SwimmerParams) -> "CycleGuess":
        """The sinusoid's steady orbit projected on ``n`` piecewise-constant intervals, in the
        frame of S1 at its cycle start (see :meth:`SinusoidOrbit.start_frame_samples`)."""
        sc = params.scales
        H = orbit.start_frame_samples(n, sc.time_s, sc.field_mT)
        return cls(H, np.array(orbit.alpha_start_rad), orbit.period_s / sc.time_s)


def _resample_pwc(H: np.ndarray, n: int) -> np.ndarray:
    """Piecewise-constant samples on ``len(H)`` equal intervals, averaged onto ``n`` equal ones."""
    m = H.shape[0]
    edges = np.linspace(0.0, 1.0, n + 1)
    src = np.linspace(0.0, 1.0, m + 1)
    out = np.zeros((n, 2))
    for k in range(n):
        a, b = edges[k], edges[k + 1]
        overlap = np.clip(np.minimum(src[1:], b) - np.maximum(src[:-1], a), 0.0, None)
        out[k] = overlap @ H / (b - a)
    return out


# ---- the solver ------------------------------------------------------------------------------
class GaitSolver:
    """Gait problems of one swimmer on one grid: the NLP of each objective kind is built once
    (on first use) and reused for every gait of that kind, only bounds and the direction
    changing between solves.

    Args:
        swimmer: the swimmer (parameters or its built model).
        grid: the collocation grid of one cycle (N field intervals).
        ipopt: Ipopt options (the product's, from :mod:`ocp.solver`).
        hmax_mT: the bound the NLPs are scaled for (fields are divided by it); every
            problem solved here must have this bound.
    """

    def __init__(
        self,
        swimmer: SwimmerParams | SwimmerModel,
        hmax_mT: float,
        grid: Grid = DEFAULT_GAIT_GRID,
        ipopt: IpoptOptions = IpoptOptions(max_iter=GAIT_MAX_ITER),
    ) -> None:
        self.model = as_model(swimmer, "swimmer")
        self.params = self.model.params
        if not isinstance(grid, Grid):
            raise ValueError(f"grid must be an ocp.collocation.Grid, got {type(grid).__name__}")
        if not isinstance(ipopt, IpoptOptions):
            raise ValueError(f"ipopt must be an ocp.solver.IpoptOptions, got {type(ipopt).__name__}")
        self.grid = grid
        self.ipopt = ipopt
        self.hmax_mT = positive_number("hmax_mT", hmax_mT)
        self._nlps: dict[str, _GaitNLP] = {}

    def nlp(self, kind: str) -> _GaitNLP:
        """The NLP of ``kind`` on this grid (built on first use)."""
        if kind not in self._nlps:
            fs = self.hmax_mT / self.params.scales.field_mT
            self._nlps[kind] = _build_nlp(self.model, self.grid, kind, fs, self.ipopt)
        return self._nlps[kind]

    # ---- bounds and guesses ---------------------------------------------------------------
    def _bounds(self, problem: GaitProblem, nlp: _GaitNLP) -> tuple[np.ndarray, ...]:
        sc = self.params.scales
        lay = nlp.layout
        nx, K = lay.nx, lay.K
        lim = math.pi - problem.alpha_margin_rad
        turn = abs(problem.g[2]) if problem.mode == "primitive" else abs(problem.turn_rad)  # type: ignore[index]
        pose_lo = np.array([-POSITION_LIMIT_ELL, -POSITION_LIMIT_ELL, -(HEADING_LIMIT_RAD + turn)])
        lo_m = np.full((K, nx), -np.inf)
        hi_m = np.full((K, nx), np.inf)
        lo_m[:, 0:3], hi_m[:, 0:3] = pose_lo, -pose_lo
        lo_m[:, 3:], hi_m[:, 3:] = -lim, lim
        lo_m[0, 0:3] = hi_m[0, 0:3] = 0.0
        if problem.mode == "primitive":
            gx, gy, gth = problem.g  # type: ignore[misc]
            end = np.array([gx / sc.length_um, gy / sc.length_um, gth])
            lo_m[K - 1, 0:3] = hi_m[K - 1, 0:3] = end
        else:
            lo_m[K - 1, 2] = hi_m[K - 1, 2] = problem.turn_rad
        lo_c = np.full((lay.Ne * lay.d, nx), -np.inf)
        hi_c = np.full((lay.Ne * lay.d, nx), np.inf)
        lo_c[:, 0:3], hi_c[:, 0:3] = pose_lo, -pose_lo
        lo_c[:, 3:], hi_c[:, 3:] = -lim, lim
        # no box on U: it would be redundant with the disc and active with it wherever the
        # optimal field lies on an axis, and Ipopt then needs hundreds of iterations
        lo_u = np.full((lay.N, 2), -np.inf)
        hi_u = np.full((lay.N, 2), np.inf)
        if problem.free_period:
            p_lo, p_hi = (b / sc.time_s for b in problem.period_bounds_s)  # type: ignore[union-attr]
        else:
            p_lo = p_hi = problem.period_s / sc.time_s  # type: ignore[operator]
        lbx = np.concatenate([lay.pack(lo_m, lo_c, lo_u), [p_lo]])
        ubx = np.concatenate([lay.pack(hi_m, hi_c, hi_u), [p_hi]])
        per_elem_lo = np.concatenate([np.zeros(nlp.n_dyn), np.full(nlp.nD, problem.delta)])
        per_elem_hi = np.concatenate([np.zeros(nlp.n_dyn), np.full(nlp.nD, np.inf)])
        lbg = np.full(nlp.ng, -np.inf)
        ubg = np.full(nlp.ng, np.inf)
        lbg[nlp.g_slices["elements"]] = np.tile(per_elem_lo, lay.Ne)
        ubg[nlp.g_slices["elements"]] = np.tile(per_elem_hi, lay.Ne)
        lbg[nlp.g_slices["periodic"]] = ubg[nlp.g_slices["periodic"]] = 0.0
        ubg[nlp.g_slices["hmax"]] = (problem.hmax_mT / self.hmax_mT) ** 2
        if "speed_floor" in nlp.g_slices:
            lbg[nlp.g_slices["speed_floor"]] = problem.min_speed_um_per_s / sc.velocity_um_per_s  # type: ignore[operator]
        return lbx, ubx, lbg, ubg

    def _guess(self, problem: GaitProblem, nlp: _GaitNLP, guess: CycleGuess, lbx: np.ndarray, ubx: np.ndarray) -> np.ndarray:
        """Decision vector from a guess: its field resampled onto the grid, the period put
        into the bounds, the states of one cycle re-simulated at the field switches
        (CVODES) and interpolated linearly onto the mesh and collocation points."""
        lay = nlp.layout
        N = lay.N
        P = float(np.clip(guess.period, lbx[-1], ubx[-1]))
        H = _resample_pwc(np.asarray(guess.H_start, dtype=float), N)
        hmax_nd = problem.hmax_mT / self.params.scales.field_mT
        norms = np.linalg.norm(H, axis=1)
        H = H * np.minimum(1.0, hmax_nd / np.maximum(norms, 1e-300))[:, None]
        z0 = np.concatenate([[0.0, 0.0, 0.0], guess.alpha_start])
        t_ctrl = np.linspace(0.0, P, N + 1)
        res = simulate_nd(self.model, z0, t_ctrl, H, frame="lab", kind="pwc")
        Zc = res.Z if res.success else np.tile(z0, (N + 1, 1))
        s_mesh = nlp.s_mesh
        s_col = (s_mesh[:-1, None] + nlp.tau[None, :] * np.diff(s_mesh)[:, None]).ravel()
        s_ctrl = np.linspace(0.0, 1.0, N + 1)

        def at(s: np.ndarray) -> np.ndarray:
            return np.column_stack([np.interp(s, s_ctrl, Zc[:, i]) for i in range(lay.nx)])

        Xm, Xc = at(s_mesh), at(s_col)
        Xm[0, 0:3] = 0.0
        w = np.concatenate([lay.pack(Xm, Xc, H / nlp.field_scale), [P]])
        return np.clip(w, lbx, ubx)

    def collocated_motion(self, gait: Gait) -> tuple[np.ndarray, str]:
        """The rigid motion (Δx ℓ, Δy ℓ, Δθ rad; nondimensional) that this solver's
        collocation gives for ``gait``'s own field, period and start shape, with the
        periodicity not imposed: the states are then the solution of a square system, which
        Ipopt solves (its status is returned too). Comparing grids that differ only in the
        elements per field interval gives the discretisation error of the states for the same
        field (how the tests derive their tolerances)."""
        sc = self.params.scales
        if gait.n_intervals != self.grid.N or not np.allclose(np.diff(gait.t_s), gait.t_s[1], rtol=1e-9, atol=0.0):
            raise ValueError(f"gait {gait.name!r} has {gait.n_intervals} field intervals; this grid has N = {self.grid.N} equal ones")
        probe = GaitProblem(self.params, self.hmax_mT, mode="primitive", g=(0.0, 0.0, 0.0), period_s=gait.period_s, delta=0.0)
        nlp = self.nlp(probe.kind)
        lbx, ubx, lbg, ubg = self._bounds(probe, nlp)
        lay = nlp.layout
        guess = CycleGuess.from_gait(gait)
        x0 = self._guess(probe, nlp, guess, lbx, ubx)
        lo_m, lo_c, _ = lay.unpack(lbx[: lay.n_w])
        hi_m, hi_c, _ = lay.unpack(ubx[: lay.n_w])
        lo_m, hi_m = lo_m.copy(), hi_m.copy()
        lo_m[-1, 0:3], hi_m[-1, 0:3] = -np.inf, np.inf
        lo_m[0, 3:] = hi_m[0, 3:] = np.asarray(gait.alpha_start_rad)
        lo_m[1:, 3:], hi_m[1:, 3:] = -np.inf, np.inf
        U = guess.H_start / nlp.field_scale
        lbx = np.concatenate([lay.pack(lo_m, np.full_like(lo_c, -np.inf), U), lbx[-1:]])
        ubx = np.concatenate([lay.pack(hi_m, np.full_like(hi_c, np.inf), U), ubx[-1:]])
        lbg, ubg = lbg.copy(), ubg.copy()
        for name in ("periodic", "hmax"):
            lbg[nlp.g_slices[name]], ubg[nlp.g_slices[name]] = -np.inf, np.inf
        per_elem = np.concatenate([np.zeros(nlp.n_dyn), np.full(nlp.nD, -np.inf)])
        lbg[nlp.g_slices["elements"]] = np.tile(per_elem, lay.Ne)
        res = nlp.solver(x0=np.clip(x0, lbx, ubx), p=np.array([1.0, 0.0, 1.0]), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        w = np.asarray(res["x"], dtype=float).ravel()
        status = str(nlp.solver.stats().get("return_status", "unknown"))
        return np.asarray(nlp.end_pose(w), dtype=float).ravel(), status

    # ---- solve --------------------------------------------------------------------------------
    def solve(
        self,
        problem: GaitProblem,
        init: Gait | CycleGuess | Sequence[Gait | CycleGuess],
        *,
        verify: bool = True,
        cycles: int = VERIFY_CYCLES,
        refine: bool = True,
    ) -> Gait:
        """Solve ``problem`` from ``init``, re-simulate, verify; a :class:`Gait`.

        The returned gait's ``verified`` is True only when :func:`verify_gait` passed (with
        ``verify``); when it fails because the very first re-simulated cycle disagrees (grid
        error) and ``refine`` is set, the problem is solved again on a grid with REFINE_FACTOR
        times more field intervals, warm-started from the first optimum, and that result is
        returned (verified or not; ``stats["refined_from"]`` says why).

        A free direction (speed and efficiency modes) is solved as a short sequence of fixed
        directions (see :meth:`_solve_free_direction`). With a sequence of initial guesses
        the problem is solved from each (see :meth:`_multistart`) and the best verified kept.
        """
        if not isinstance(problem, GaitProblem):
            raise ValueError(f"problem must be a GaitProblem, got {type(problem).__name__}")
        if problem.params != self.params:
            raise ValueError("problem.params is not the swimmer this GaitSolver was built for")
        if problem.hmax_mT > self.hmax_mT * (1 + 1e-12):
            raise ValueError(f"problem.hmax_mT={problem.hmax_mT!r} exceeds the solver's hmax_mT={self.hmax_mT!r}")
        guesses: list[CycleGuess] | None = None
        if isinstance(init, (list, tuple)):
            guesses = [CycleGuess.from_gait(i) if isinstance(i, Gait) else i for i in init]
            if not guesses or not all(isinstance(gu, CycleGuess) for gu in guesses):
                raise ValueError("init must be a Gait, a CycleGuess or a non-empty sequence of them")
            guess = guesses[0]
        else:
            guess = CycleGuess.from_gait(init) if isinstance(init, Gait) else init
            if not isinstance(guess, CycleGuess):
                raise ValueError(f"init must be a Gait, a CycleGuess or a sequence of them, got {type(init).__name__}")
        if guesses is not None:
            gait = self._multistart(problem, guesses, verify=verify, cycles=cycles)
        else:
            gait = self._solve_any(problem, guess, verify=verify, cycles=cycles)
        first_cycle = (gait.verification.get("from_start") or {}).get("cycle_error", [0.0])[0]
        if verify and refine and not gait.verified and gait.stats.get("success") and first_cycle > VERIFY_RTOL:
            # the first cycle already disagrees: grid error, which a finer grid reduces (a gait
            # whose error grows over the cycles is open-loop unstable: no grid fixes that)
            finer = GaitSolver(self.model, self.hmax_mT, replace(self.grid, N=self.grid.N * REFINE_FACTOR), self.ipopt)
            second = finer._solve_once(problem, CycleGuess.from_gait(gait), verify=True, cycles=cycles)
            stats = dict(second.stats)
            stats["refined_from"] = {"N": self.grid.N, "reason": gait.verification.get("reason", ""), "status": gait.status}
            gait = replace(second, stats=stats)
        return gait

    def _solve_free_direction(
        self, problem: GaitProblem, guess: CycleGuess, *, verify: bool, cycles: int, period_first: bool = True
    ) -> Gait:
        """A free direction as a short sequence of fixed ones (objectives linear in Δp).

        φ₀ is the direction the guess travels in its first cycle (CVODES); with
        ``period_first`` (and a free period) the first solve keeps the guess's period, which
        from a weak guess converges where a free period wanders. Then φ_{k+1} is the direction
        of travel of the optimum at φ_k, until they agree to FREE_DIRECTION_TOL_RAD or after
        FREE_DIRECTION_MAX_SOLVES solves. At that fixed point the lateral part of the motion
        is zero: the best progress over directions is stationary there (its derivative in φ
        is the lateral part, by the envelope theorem). Objectives in |Δp| itself have a
        stationary point at Δp = 0, where Ipopt was seen to stop, even from good guesses.
        The optimum is nearly degenerate in φ (a phase shift of the cycle rotates the start
        frame), so the speed is settled long before the direction.
        """
        phi = self._guess_direction(guess)
        history: list[dict[str, Any]] = []
        current: CycleGuess = guess
        gait: Gait | None = None
        for k in range(FREE_DIRECTION_MAX_SOLVES):
            sub = replace(problem, direction_rad=phi)
            if k == 0 and period_first and sub.free_period:
                lo, hi = sub.period_bounds_s  # type: ignore[misc]
                P = float(np.clip(guess.period * self.params.scales.time_s, lo, hi))
                sub = replace(sub, period_s=P, period_bounds_s=None)
            result = self._solve_once(sub, current, verify=False, cycles=cycles)
            history.append({"direction_rad": phi, "status": result.status, "iterations": result.stats.get("iterations"),
                            "speed_um_per_s": result.speed_um_per_s, "period_s": result.period_s})
            if not result.stats.get("success"):
                if gait is None:
                    gait = result
                break
            gait = result
            new_phi = result.direction_rad
            settled = abs(math.remainder(new_phi - phi, 2 * math.pi)) <= FREE_DIRECTION_TOL_RAD
            if settled and sub.free_period == problem.free_period:
                break
            phi, current = new_phi, CycleGuess.from_gait(result)
        assert gait is not None
        if verify and gait.stats.get("success"):
            gait = self._verified(gait, problem.delta, cycles)
        return replace(gait, problem=problem.to_dict(), stats={**dict(gait.stats), "free_direction": history})

    def _multistart(self, problem: GaitProblem, guesses: list[CycleGuess], *, verify: bool, cycles: int) -> Gait:
        """Every guess solved (at its own period when the problem's is free), the
        MULTISTART_KEEP best of those solved again as the problem states (free period), and
        the best of these by objective that passes verification returned (or the best, when
        none does or ``verify`` is off). The problem has local optima at several periods
        under strong fields, and which one a single start reaches was seen to depend on small
        details of the start (a sinusoid and the same sinusoid with a square wave, 10 % apart
        in period, ended 10 × apart in speed); several starts make the fastest gait found a
        property of the problem rather than of one start."""
        table: list[dict[str, Any]] = []
        first: list[Gait] = []
        for k, guess in enumerate(guesses):
            sub = problem
            if problem.free_period:
                lo, hi = problem.period_bounds_s  # type: ignore[misc]
                P = float(np.clip(guess.period * self.params.scales.time_s, lo, hi))
                sub = replace(problem, period_s=P, period_bounds_s=None)
            g = self._solve_any(sub, guess, verify=False, cycles=cycles)
            table.append({"start": k, "period_s": sub.period_s, "stage": "start", "status": g.status,
                          "objective": g.stats.get("objective"), "speed_um_per_s": g.speed_um_per_s})
            if g.stats.get("success"):
                first.append(replace(g, stats={**dict(g.stats), "start": k}))
        if not first:
            return self._solve_any(problem, guesses[0], verify=verify, cycles=cycles)
        first.sort(key=lambda g: g.stats["objective"])
        finals: list[Gait] = []
        for g in first[:MULTISTART_KEEP]:
            f = self._solve_any(problem, CycleGuess.from_gait(g), verify=False, cycles=cycles) if problem.free_period else g
            if not f.stats.get("success") or f.stats["objective"] > g.stats["objective"]:
                f = replace(g, problem=problem.to_dict())  # freeing the period did not improve it
            table.append({"start": g.stats["start"], "period_s": f.period_s, "stage": "final", "status": f.status,
                          "objective": f.stats.get("objective"), "speed_um_per_s": f.speed_um_per_s})
            finals.append(f)
        finals.sort(key=lambda g: g.stats["objective"])
        chosen = finals[0]
        if verify:
            for f in finals:
                v = self._verified(f, problem.delta, cycles)
                if v.verified:
                    chosen = v
                    break
                if f is finals[0]:
                    chosen = v  # none verifies: report the best, unverified, with its reason
        return replace(chosen, stats={**dict(chosen.stats), "multistart": table})

    def _solve_any(self, problem: GaitProblem, guess: CycleGuess, *, verify: bool, cycles: int) -> Gait:
        """One start: a free direction as fixed ones, else the problem as stated."""
        if problem.mode != "primitive" and problem.direction_rad is None:
            return self._solve_free_direction(problem, guess, verify=verify, cycles=cycles)
        return self._solve_once(problem, guess, verify=verify, cycles=cycles)

    def _verified(self, gait: Gait, delta: float, cycles: int) -> Gait:
        """``gait`` with :func:`verify_gait` run on its field (nondimensional inputs from the
        gait itself; the predicted g is the collocation's, in ``stats``)."""
        sc = self.params.scales
        guess = CycleGuess.from_gait(gait)
        g_col = np.array(gait.stats["g_collocation"], dtype=float)
        g_col[:2] /= sc.length_um
        ver = verify_gait(self.model, guess.H_start, guess.period, guess.alpha_start, g_col, delta, cycles)
        ver.pop("Z_cycle", None)
        ver["D_cycle"] = (gait.verification or {}).get("D_cycle")
        return replace(gait, verification=ver, verified=bool(gait.stats.get("success") and ver["verified"]))

    def _guess_direction(self, guess: CycleGuess) -> float:
        """Direction of travel (start frame, rad) of one cycle of the guess (CVODES)."""
        n = guess.H_start.shape[0]
        z0 = np.concatenate([[0.0, 0.0, 0.0], guess.alpha_start])
        Z, ok, msg = _resimulate_cycles(self.model, np.linspace(0.0, guess.period, n + 1), guess.H_start, 0.0, z0, 1)
        if not ok:
            raise ValueError(f"the initial guess cannot be simulated ({msg}); give one with a field CVODES can follow")
        return float(math.atan2(Z[-1, 1], Z[-1, 0]))

    def _solve_once(self, problem: GaitProblem, guess: CycleGuess, *, verify: bool, cycles: int) -> Gait:
        sc = self.params.scales
        nlp = self.nlp(problem.kind)
        lbx, ubx, lbg, ubg = self._bounds(problem, nlp)
        cpu0, t0 = time.process_time(), time.perf_counter()
        x0 = self._guess(problem, nlp, guess, lbx, ubx)
        phi = 0.0 if problem.direction_rad is None else problem.direction_rad
        p = np.array([math.cos(phi), math.sin(phi), (problem.hmax_mT / sc.field_mT) ** 2])
        result = nlp.solver(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        st = nlp.solver.stats()
        solve_wall, solve_cpu = time.perf_counter() - t0, time.process_time() - cpu0
        w = np.asarray(result["x"], dtype=float).ravel()
        gval = np.asarray(result["g"], dtype=float).ravel()
        outcome = ipopt_outcome(str(st.get("return_status", "unknown")))
        lay = nlp.layout
        Xm, _, U = lay.unpack(w[: lay.n_w])
        P = float(w[-1])
        H = U * nlp.field_scale
        energy = float(nlp.energy(w))
        g_col = np.asarray(nlp.end_pose(w), dtype=float).ravel()
        viol = float(np.max(np.concatenate([[0.0], lbg - gval, gval - ubg])))
        stats: dict[str, Any] = {
            "iterations": int(st.get("iter_count", -1)),
            "objective": float(result["f"]),
            "return_status": outcome.return_status,
            "success": outcome.success,
            "hint": outcome.hint,
            "constraint_violation": viol,
            "solve_wall_s": solve_wall,
            "solve_cpu_s": solve_cpu,
            "build_time_s": nlp.build_time_s,
            "grid": {"N": self.grid.N, "degree": self.grid.degree, "scheme": self.grid.scheme, "elements": self.grid.elements, "grading": self.grid.grading},
            "g_collocation": [g_col[0] * sc.length_um, g_col[1] * sc.length_um, g_col[2]],
            "alpha_end_collocation": Xm[-1, 3:].tolist(),
        }
        alpha0 = Xm[0, 3:].copy()
        finite = bool(np.all(np.isfinite(w)))
        ver: dict[str, Any] = {}
        Z_cycle = None
        g_out = (g_col[0] * sc.length_um, g_col[1] * sc.length_um, float(g_col[2]))
        if finite and verify:
            ver = verify_gait(self.model, H, P, alpha0, g_col, problem.delta, cycles)
            Z_cycle = ver.pop("Z_cycle", None)
        elif finite:
            Z_one, ok, _ = _resimulate_cycles(self.model, np.linspace(0.0, P, lay.N + 1), H, float(g_col[2]), np.concatenate([[0.0, 0.0, 0.0], alpha0]), 1)
            Z_cycle = Z_one if ok else None
        if Z_cycle is not None:
            g_sim = _per_cycle_motion(Z_cycle, lay.N)[0]
            stats["one_cycle_resim_error_ell"] = float(np.linalg.norm(g_sim[:2] - g_col[:2]))
            stats["one_cycle_resim_turn_error_rad"] = float(abs(g_sim[2] - g_col[2]))
            g_out = (float(g_sim[0] * sc.length_um), float(g_sim[1] * sc.length_um), float(g_sim[2]))
            Z_phys = np.array(Z_cycle)
            Z_phys[:, :2] *= sc.length_um
            ver["D_cycle"] = D_along(self.model, Z_phys).tolist()
        else:
            Z_phys = None
        stats["total_wall_s"] = time.perf_counter() - t0
        stats["total_cpu_s"] = time.process_time() - cpu0
        t_s = np.linspace(0.0, P, lay.N + 1) * sc.time_s
        H_rows = np.vstack([H, H[-1:]]) * sc.field_mT
        return Gait(
            name=problem.label,
            params=self.params,
            hmax_mT=problem.hmax_mT,
            period_s=P * sc.time_s,
            t_s=t_s,
            H_start_mT=H_rows if finite else np.zeros_like(H_rows),
            alpha_start_rad=tuple(alpha0.tolist()) if finite else tuple(self.params.rest_angles_rad),
            g=g_out if finite else (0.0, 0.0, 0.0),
            energy_mT2_s=energy * sc.energy_mT2_s if finite else 0.0,
            Z=Z_phys,
            status=outcome.status,
            verified=bool(outcome.success and ver.get("verified", False)),
            verification=ver,
            problem=problem.to_dict(),
            stats=stats,
        )


__all__ = [
    "CycleGuess",
    "DEFAULT_GAIT_GRID",
    "GAIT_MODES",
    "Gait",
    "GaitLibrary",
    "GaitProblem",
    "GaitSolver",
    "PERIOD_BOUNDS_TAU",
    "VERIFY_CYCLES",
    "VERIFY_RTOL",
    "verify_gait",
]
