"""What is solved: the energy-optimal steering problem, in physical units at the boundary.

A :class:`Problem` states the swimmer, the reference path and horizon, the tracking mode
and the safeguards. Nondimensionally (ℓ, τ, H₀, D₀ of :mod:`models.units`) the objective is

    J = ∫₀ᵀ |H|² dt  (+ w ∫₀ᵀ |p − p_ref|² dt  in penalty mode),

subject to the swimmer's dynamics from the initial state Z0 and, per mode,

* ``exact``:   p(t_k) = p_ref(t_k) at every control-interval end t_k;
* ``tube``:    |p − p_ref| ≤ ε at every collocation point;
* ``penalty``: only the objective term above;
* ``point``:   p(T) = target (no path needed);

and always D(α) ≥ δ, |α_i| ≤ π − margin, optionally |H| ≤ Hmax (a disc) and α(T) = rest.

D(α) ≥ 0 on the whole box |α_i| < π for the Table values (zero only at the straight shape
α = 0), so the constraint D ≥ δ is smooth and needs no |D| (checked in tests/test_ocp.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal

import numpy as np

from models.params import SwimmerParams
from models.swimmer import SwimmerModel, as_model
from models.validation import real_number
from ocp.paths import Path
from ocp.verdict import DEFAULT_TOL_ELL

Mode = Literal["exact", "tube", "penalty", "point"]
MODES: tuple[str, ...] = ("exact", "tube", "penalty", "point")

DEFAULT_DELTA: float = 0.05
"""Default lower bound on D(α), units D₀ (the benchmark's value)."""
DEFAULT_ALPHA_MARGIN_RAD: float = 0.1
"""Default margin from the overlapping shapes |α_i| = π (rad)."""
D_SEARCH_POINTS: int = 161
"""Grid points per joint angle when searching the largest reachable D (validation only)."""
START_ON_PATH_TOL_UM: float = 1e-6
"""How far (μm) Z0's tracked point may sit from p_ref(0) in exact mode."""


@dataclass(frozen=True)
class Problem:
    """An energy-optimal steering problem (physical units).

    Attributes:
        params: the swimmer: its SwimmerParams, or its already built SwimmerModel (then
            ``params`` holds the model's parameters and :attr:`model` is that model; build
            the model once per run and hand it to every Problem of the run).
        path: reference path (μm, s), or None for point-to-point.
        T_s: horizon (s), > 0.
        mode: "exact", "tube", "penalty" or "point".
        eps_um: tube radius (μm), tube mode only.
        weight: nondimensional w of the penalty term ∫ w|p − p_ref|²/ℓ² dt/τ.
        target_um: (x, y) to reach at T (μm), point mode only.
        delta: lower bound on D(α) (units D₀), ≥ 0.
        alpha_margin_rad: |α_i| ≤ π − margin (rad), in (0, π).
        hmax_mT: optional bound on |H| (mT), a disc.
        rest_at_end: require α(T) = rest angles.
        theta0_rad: initial orientation (rad), or None for a free orientation.
        Z0: initial state (x μm, y μm, θ rad, α rad …); default the rest shape at the
            path's start (or at the origin in point mode) with θ = theta0_rad (0 if free).
        resim_tol_um: the verdict's tolerance (μm): a plan is verified when its fields,
            re-simulated, keep the swimmer within it of the plan (and of the tube or the
            target); None for ``ocp.verdict.DEFAULT_TOL_ELL``·ℓ (1e-3 ℓ).
        model: the swimmer's CasADi Functions (derived from ``params``, not an argument;
            ``dataclasses.replace`` rebuilds it unless given ``params=problem.model``).
    """

    params: SwimmerParams | SwimmerModel
    path: Path | None
    T_s: float
    mode: Mode = "penalty"
    eps_um: float | None = None
    weight: float = 10.0
    target_um: tuple[float, float] | None = None
    delta: float = DEFAULT_DELTA
    alpha_margin_rad: float = DEFAULT_ALPHA_MARGIN_RAD
    hmax_mT: float | None = None
    rest_at_end: bool = False
    theta0_rad: float | None = 0.0
    Z0: tuple[float, ...] | None = field(default=None)
    resim_tol_um: float | None = None
    model: SwimmerModel = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.params, (SwimmerParams, SwimmerModel)):
            raise ValueError(f"params must be a SwimmerParams or a SwimmerModel, got {type(self.params).__name__}")
        model = as_model(self.params, "params")
        object.__setattr__(self, "model", model)
        object.__setattr__(self, "params", model.params)
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        T = real_number("T_s", self.T_s)
        if T <= 0:
            raise ValueError(f"T_s must be positive, got {self.T_s!r}")
        object.__setattr__(self, "T_s", T)
        if self.path is not None and not isinstance(self.path, Path):
            raise ValueError(f"path must be an ocp.paths.Path or None, got {type(self.path).__name__}")
        if self.mode != "point" and self.path is None:
            raise ValueError(f"path is required in mode {self.mode!r}, got None")
        if self.path is not None:
            self.path.check_finite(T)
        if self.mode == "tube":
            if self.eps_um is None:
                raise ValueError("eps_um is required in tube mode, got None")
            eps = real_number("eps_um", self.eps_um)
            if eps <= 0:
                raise ValueError(f"eps_um must be positive, got {self.eps_um!r}")
            object.__setattr__(self, "eps_um", eps)
        w = real_number("weight", self.weight)
        if w < 0 or (self.mode == "penalty" and w == 0):
            raise ValueError(f"weight must be positive in penalty mode (≥ 0 otherwise), got {self.weight!r}")
        object.__setattr__(self, "weight", w)
        if self.mode == "point":
            if self.target_um is None:
                raise ValueError("target_um is required in point mode, got None")
            try:
                tx, ty = self.target_um
            except (TypeError, ValueError):
                raise ValueError(f"target_um must be an (x, y) pair in μm, got {self.target_um!r}") from None
            object.__setattr__(self, "target_um", (real_number("target_um[0]", tx), real_number("target_um[1]", ty)))
        margin = real_number("alpha_margin_rad", self.alpha_margin_rad)
        if not 0 < margin < math.pi:
            raise ValueError(f"alpha_margin_rad must lie in (0, pi), got {self.alpha_margin_rad!r}")
        object.__setattr__(self, "alpha_margin_rad", margin)
        delta = real_number("delta", self.delta)
        if delta < 0:
            raise ValueError(f"delta must be non-negative, got {self.delta!r}")
        object.__setattr__(self, "delta", delta)
        if self.hmax_mT is not None:
            hmax = real_number("hmax_mT", self.hmax_mT)
            if hmax <= 0:
                raise ValueError(f"hmax_mT must be positive, got {self.hmax_mT!r}")
            object.__setattr__(self, "hmax_mT", hmax)
        if not isinstance(self.rest_at_end, (bool, np.bool_)):
            raise ValueError(f"rest_at_end must be a bool, got {self.rest_at_end!r}")
        if self.theta0_rad is not None:
            object.__setattr__(self, "theta0_rad", real_number("theta0_rad", self.theta0_rad))
        if self.resim_tol_um is not None:
            tol = real_number("resim_tol_um", self.resim_tol_um)
            if tol <= 0:
                raise ValueError(f"resim_tol_um must be positive, got {self.resim_tol_um!r}")
            object.__setattr__(self, "resim_tol_um", tol)
        self._check_initial_state()
        self.validate_start()
        alpha0 = self.initial_state[3:]
        if np.any(np.abs(alpha0) > math.pi - margin):
            raise ValueError(f"Z0 shape angles {alpha0.tolist()} violate |alpha_i| <= pi - {margin:g}")
        d0 = float(self.model.D(alpha0))
        if d0 < delta:
            # Only now is the grid search worth it: D(α0) ≥ δ already proves δ is reachable.
            d_max = self.max_reachable_D
            if delta > d_max:
                raise ValueError(
                    f"delta={delta!r} is above the largest D reachable with |alpha_i| <= pi - "
                    f"{margin:g}: {d_max:.6g} (units D0)"
                )
            raise ValueError(f"Z0 has D={d0:.6g} below delta={delta!r} (units D0)")

    def _check_initial_state(self) -> None:
        n = self.params.n_states
        if self.Z0 is None:
            return
        try:
            z = tuple(real_number(f"Z0[{i}]", v) for i, v in enumerate(self.Z0))
        except TypeError:
            raise ValueError(f"Z0 must be a sequence of {n} numbers, got {self.Z0!r}") from None
        if len(z) != n:
            raise ValueError(f"Z0 must have {n} entries, got {len(z)}: {self.Z0!r}")
        if self.theta0_rad is not None and self.theta0_rad != 0.0 and z[2] != self.theta0_rad:
            raise ValueError(f"theta0_rad={self.theta0_rad!r} contradicts Z0[2]={z[2]!r}; give one of them")
        object.__setattr__(self, "Z0", z)

    # ---- derived ------------------------------------------------------------------
    @property
    def resim_tolerance_um(self) -> float:
        """The verdict's tolerance in μm (resim_tol_um, or DEFAULT_TOL_ELL·ℓ)."""
        if self.resim_tol_um is not None:
            return self.resim_tol_um
        return DEFAULT_TOL_ELL * self.params.length_um

    @cached_property
    def max_reachable_D(self) -> float:
        """Largest D(α) (units D₀) on a grid of the allowed box |α_i| ≤ π − margin."""
        lim = math.pi - self.alpha_margin_rad
        axes = [np.linspace(-lim, lim, D_SEARCH_POINTS)] * self.params.n_joints
        pts = np.stack([g.ravel() for g in np.meshgrid(*axes)])
        return float(np.max(np.array(self.model.D.map(pts.shape[1])(pts))))

    @property
    def initial_state(self) -> np.ndarray:
        """Z0 in physical units (μm, rad), the default filled in."""
        if self.Z0 is not None:
            z = np.array(self.Z0, dtype=float)
        else:
            start = self.path.start() if self.path is not None else np.zeros(2)
            theta = 0.0 if self.theta0_rad is None else self.theta0_rad
            z = np.array(self.params.rest_state(start[0], start[1], theta), dtype=float)
        return z

    @property
    def initial_state_nd(self) -> np.ndarray:
        """Z0 nondimensional (ℓ, rad)."""
        z = self.initial_state.copy()
        z[:2] /= self.params.scales.length_um
        return z

    @property
    def free_orientation(self) -> bool:
        """θ(0) is a decision variable."""
        return self.theta0_rad is None

    @property
    def T_nd(self) -> float:
        """Horizon in τ."""
        return self.T_s / self.params.scales.time_s

    def validate_start(self) -> None:
        """Raise ValueError when the start is incompatible with the mode's path condition."""
        if self.path is None:
            return
        gap = float(np.linalg.norm(self.initial_state[:2] - self.path.start()))
        if self.mode == "exact" and gap > START_ON_PATH_TOL_UM:
            raise ValueError(f"Z0 is {gap:.3g} μm off the path's start in exact mode (Z0={self.initial_state.tolist()})")
        if self.mode == "tube" and self.eps_um is not None and gap > self.eps_um:
            raise ValueError(f"Z0 is {gap:.3g} μm from the path's start, outside the tube eps_um={self.eps_um}")
