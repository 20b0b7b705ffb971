"""The statement of one stroke to optimise: :class:`GaitProblem` (physical units).

The periodic optimal-control problem of one stroke (solved by :class:`ocp.gait.solver.GaitSolver`
on the NLP of :mod:`ocp.gait.transcription`), nondimensional inside (ℓ, τ, H₀):

* unknowns: the start-frame field H_k on each control interval, the state on the collocation
  grid of one cycle (time normalised by P), and P (fixed, or free within bounds);
* dynamics: ``model.residual(Z, Ż, r_{−θ} H)`` at every collocation point (the body-frame
  field is the start-frame field rotated by −θ);
* x(0) = y(0) = θ(0) = 0 (the start frame), α(P) = α(0) (the start shape is free);
* |H_k| ≤ Hmax (a disc), D(α) ≥ δ, |α_i| ≤ π − margin;
* per mode (GAIT_MODES): ``speed`` maximises the mean velocity along a direction of the start
  frame (the progress e_φ·Δp/P; the lateral part is free, so the gait's own direction of
  travel is an outcome) or, with the direction free, its magnitude |Δp|/P, with θ(P) = Δθ
  (0 by default); ``efficiency`` minimises the energy per unit distance along a direction (or
  in any direction) at a mean speed of at least a given one, θ(P) = Δθ; ``primitive``
  prescribes g = (Δx, Δy, Δθ) at least energy ∫|H|² dt.

Why a piecewise-constant start-frame field: it is what fixed coils apply between two
updates, it is exactly what the gait CSV stores (row k applied on [t_k, t_{k+1})), and it is
what a planner rotates by the heading at each cycle start. The body-frame field is then
periodic by construction (the next cycle applies r_{Δθ} H_start while θ has advanced by Δθ),
so no field periodicity constraint is needed.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

from models.params import SwimmerParams
from models.validation import nonnegative_number, positive_number, real_number
from ocp.problem import DEFAULT_ALPHA_MARGIN_RAD, DEFAULT_DELTA

GAIT_MODES: tuple[str, ...] = ("speed", "efficiency", "primitive")
"""Objectives of :class:`GaitProblem`."""
PERIOD_BOUNDS_TAU: tuple[float, float] = (0.5, 20.0)
"""Default bounds of a free period (τ): the shape relaxes in 0.04–0.18 τ, so a cycle shorter
than 0.5 τ cannot move it far, and beyond 20 τ the quasi-static stroke gains no distance."""
GAIT_NAME_PATTERN: re.Pattern[str] = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")
"""Gait names are file names (one CSV per gait)."""


def optional_tuple(name: str, value: Any, n: int) -> tuple[float, ...] | None:
    """None, or ``value`` as a tuple of ``n`` real numbers (ValueError naming ``name`` otherwise)."""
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
        object.__setattr__(self, "g", optional_tuple("g", self.g, 3))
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
        bounds = optional_tuple("period_bounds_s", self.period_bounds_s, 2)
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


__all__ = ["GAIT_MODES", "GAIT_NAME_PATTERN", "PERIOD_BOUNDS_TAU", "GaitProblem", "optional_tuple"]
