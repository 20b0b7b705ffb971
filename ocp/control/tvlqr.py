"""Time-varying LQR (TVLQR) along a plan, and the controllers that play a plan back.

**Riccati.** Finite-horizon, discrete, on the linearisation of :mod:`ocp.control.linearise`,
with the running cost sampled on the feedback grid:
J = Σ_k (δZ_kᵀ Q δZ_k + u_kᵀ R u_k) h_k + δZ_Kᵀ Q_f δZ_K (nondimensional: δZ in ℓ and rad,
u in H₀, h in τ); u_k = K_k δZ_k with K_k = −(R h_k + B_kᵀ P_{k+1} B_k)⁻¹ B_kᵀ P_{k+1} A_k
and P_k = Q h_k + A_kᵀ P_{k+1} (A_k + B_k K_k). The weights (:class:`LqrWeights`) follow
Bryson's rule: a position error of the tube radius ε, an angle error of ``angle_rad`` and a
field correction of u_s cost the same, with u_s a fraction (``field_fraction``, 20 %) of the
plan's RMS field: a parameter error of X % calls for corrections of order X % of the plan's
field, so those of the default 10 % mismatch are cheap next to an ε error. A Riccati
solution stabilises the linearisation whatever the weights (if it is stabilisable); the
weights set how hard it tracks. Their measured effect is small (see the README).

The executed field is H_k + K_k (Z_meas − Z_plan(t_k)), saturated to |H| ≤ Hmax
(:func:`ocp.control.plan.saturate`). Controllers (:class:`TvlqrController`,
:class:`OpenLoopController`) meet :class:`ocp.control.execution.Controller`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from models.params import SwimmerParams
from models.swimmer import SwimmerModel, build_model
from models.validation import positive_number
from ocp.control.linearise import DEFAULT_SUBSTEPS, DiscreteLinearisation, discretise, growth_rate_per_tau, transition_growth
from ocp.control.plan import FeedbackGrid, default_hmax_mT, feedback_grid, plan_eps_um, saturate, with_array_collocation
from ocp.solution import Solution

DEFAULT_POSITION_UM: float = 0.5
"""Acceptable position deviation (μm) when the plan has no tube radius."""
DEFAULT_ANGLE_RAD: float = 0.5
"""Acceptable deviation of θ and of the shape angles (rad): the scale on which the shape
dynamics and D(α) change, so the linearisation stays meaningful."""
DEFAULT_FIELD_FRACTION: float = 0.2
"""Field correction (fraction of the plan's RMS field) as costly as an ε position error: a
parameter error of X % calls for corrections of order X % of the plan's field, so 0.2 makes
those of the default 10 % mismatch cheap next to an ε error (see README)."""
DEFAULT_TERMINAL_TIME_TAU: float = 1.0
"""Q_f = Q·T_f: a final error weighs like the same error held for T_f (τ)."""


@dataclass(frozen=True)
class LqrWeights:
    """Bryson scales of the TVLQR cost (physical at the boundary, see module doc).

    Attributes:
        position_um: acceptable tracked-point deviation ε (μm); None: the tube radius given
            to :func:`tvlqr`, else DEFAULT_POSITION_UM.
        angle_rad: acceptable deviation of θ and the shape angles (rad).
        field_fraction: u_s, the field correction as costly as an ε position error, as a
            fraction of the plan's RMS field.
        field_mT: u_s (mT) directly, overriding ``field_fraction``.
        terminal_time_tau: Q_f = Q·T_f (τ): a final error weighs like an error held for T_f.
    """

    position_um: float | None = None
    angle_rad: float = DEFAULT_ANGLE_RAD
    field_fraction: float = DEFAULT_FIELD_FRACTION
    field_mT: float | None = None
    terminal_time_tau: float = DEFAULT_TERMINAL_TIME_TAU

    def __post_init__(self) -> None:
        if self.position_um is not None:
            object.__setattr__(self, "position_um", positive_number("position_um", self.position_um))
        object.__setattr__(self, "angle_rad", positive_number("angle_rad", self.angle_rad))
        object.__setattr__(self, "field_fraction", positive_number("field_fraction", self.field_fraction))
        if self.field_mT is not None:
            object.__setattr__(self, "field_mT", positive_number("field_mT", self.field_mT))
        object.__setattr__(self, "terminal_time_tau", positive_number("terminal_time_tau", self.terminal_time_tau))

    def scales(self, grid: FeedbackGrid, eps_um: float | None = None) -> dict[str, float]:
        """The physical scales used: ε (μm), angle (rad), u_s (mT), the plan's RMS field (mT)."""
        eps = self.position_um if self.position_um is not None else (eps_um if eps_um else DEFAULT_POSITION_UM)
        h = np.diff(grid.t_s)
        rms = float(np.sqrt(np.sum(np.sum(grid.H_mT**2, axis=1) * h) / np.sum(h)))
        u = self.field_mT if self.field_mT is not None else self.field_fraction * rms
        if not u > 0:
            raise ValueError(f"the field scale must be positive, got {u!r} mT (a plan with zero field needs field_mT)")
        return {"position_um": eps, "angle_rad": self.angle_rad, "field_mT": u, "plan_rms_field_mT": rms,
                "terminal_time_tau": self.terminal_time_tau}

    def matrices(self, grid: FeedbackGrid, params: SwimmerParams, eps_um: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Q, R, Q_f), nondimensional (per ℓ², rad², H₀², per τ for Q and R)."""
        s = self.scales(grid, eps_um)
        sc = params.scales
        q = np.full(params.n_states, 1.0 / s["angle_rad"] ** 2)
        q[:2] = 1.0 / (s["position_um"] / sc.length_um) ** 2
        Q = np.diag(q)
        R = np.eye(2) / (s["field_mT"] / sc.field_mT) ** 2
        return Q, R, Q * self.terminal_time_tau


def riccati(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, Q_f: np.ndarray, h: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Finite-horizon discrete Riccati recursion (see module doc).

    Returns (K_gains (K, m, n), P (K+1, n, n)) with u_k = K_k δZ_k optimal.
    """
    n_k, n, m = A.shape[0], A.shape[1], B.shape[2]
    gains = np.empty((n_k, m, n))
    P_all = np.empty((n_k + 1, n, n))
    P = np.array(Q_f, dtype=float)
    P_all[n_k] = P
    for k in range(n_k - 1, -1, -1):
        Ak, Bk = A[k], B[k]
        PB = P @ Bk
        G = np.linalg.solve(R * h[k] + Bk.T @ PB, PB.T @ Ak)
        gains[k] = -G
        P = Q * h[k] + Ak.T @ P @ (Ak - Bk @ G)
        P = 0.5 * (P + P.T)
        P_all[k] = P
    return gains, P_all


@dataclass(frozen=True)
class Tvlqr:
    """Time-varying LQR along a plan.

    Attributes:
        plan: the reference (its states between grid times give θ_ref for the playback).
        grid: the feedback grid (physical units).
        gains: (K, 2, n+2) nondimensional K_k (H₀ per ℓ or rad).
        lin: the discrete linearisation used.
        hmax_mT: the field bound of the executed field.
        t0_s: the plan's start on the execution clock (s); plan time = clock − t0_s.
        info: weights used, growth open and closed loop (with ``diagnose``), build time (s).
    """

    plan: Solution
    grid: FeedbackGrid
    gains: np.ndarray
    lin: DiscreteLinearisation
    hmax_mT: float
    t0_s: float = 0.0
    info: dict[str, Any] = field(default_factory=dict)

    def correction_mT(self, k: int, Z_meas: np.ndarray) -> np.ndarray:
        """u_k = K_k (Z_meas − Z_plan(t_k)) in mT (Z_meas physical: μm, rad)."""
        sc = self.plan.params.scales
        dz = np.asarray(Z_meas, dtype=float) - self.grid.Z[k]
        dz[:2] /= sc.length_um
        return (self.gains[k] @ dz) * sc.field_mT

    def command(self, k: int, Z_meas: np.ndarray) -> tuple[np.ndarray, bool]:
        """The body-frame field (mT) on interval k, saturated; and whether it was."""
        return saturate(self.grid.H_mT[k] + self.correction_mT(k, Z_meas), self.hmax_mT)

    def theta_ref(self, t_clock_s: np.ndarray) -> np.ndarray:
        """The plan's heading θ_ref (rad) at execution-clock times."""
        return self.plan.sample(np.asarray(t_clock_s, dtype=float) - self.t0_s)[:, 2]


def growth_info(lin: DiscreteLinearisation, gains: np.ndarray, tau_s: float) -> dict[str, float]:
    """The growth of small errors along the lab playback, open loop (A_k) and under the law
    (A_k + B_k K_k): the one measure G (:func:`ocp.control.linearise.transition_growth`); for
    the open loop also its rate (1/τ) and tenfold time (τ). (A closed loop's G is reached over
    a transient of a few intervals: its rate would say nothing of the horizon, so none is given.)"""
    open_ = transition_growth(lin.A, lin.h, tau_s)
    closed = transition_growth(lin.A + lin.B @ gains, lin.h, tau_s)
    return {
        "open_loop_growth": open_.growth_factor,
        "growth_open_per_tau": growth_rate_per_tau(open_, tau_s),
        "open_loop_tenfold_tau": open_.tenfold_time_s / tau_s,
        "closed_loop_growth": closed.growth_factor,
    }


def tvlqr(
    plan: Solution,
    weights: LqrWeights = LqrWeights(),
    *,
    hmax_mT: float | None = None,
    per_interval: int = 1,
    model: SwimmerModel | None = None,
    substeps: int = DEFAULT_SUBSTEPS,
    eps_um: float | None = None,
    t0_s: float = 0.0,
    jacobians: ca.Function | None = None,
    diagnose: bool = False,
) -> Tvlqr:
    """TVLQR gains along ``plan`` (nominal model ``model`` or one built from plan.params).

    ``hmax_mT`` bounds the executed field (default :func:`ocp.control.plan.default_hmax_mT`);
    ``eps_um`` is the tube radius for the weights when the plan does not record one;
    ``jacobians`` is :func:`ocp.control.linearise.lab_jacobians` of ``model`` if already
    built; ``diagnose`` adds the growth of the linearisation open and closed loop to
    ``info`` (:func:`growth_info`).
    """
    if not isinstance(weights, LqrWeights):
        raise ValueError(f"weights must be an LqrWeights, got {type(weights).__name__}")
    t_start = time.perf_counter()
    model = build_model(plan.params) if model is None else model
    plan = with_array_collocation(plan)
    grid = feedback_grid(plan, per_interval)
    lin = discretise(plan, grid, model, substeps, jacobians=jacobians)
    eps = eps_um if eps_um is not None else plan_eps_um(plan)
    Q, R, Q_f = weights.matrices(grid, plan.params, eps)
    gains, _ = riccati(lin.A, lin.B, Q, R, Q_f, lin.h)
    hmax = default_hmax_mT(plan) if hmax_mT is None else positive_number("hmax_mT", hmax_mT)
    info: dict[str, Any] = {
        "weights": weights.scales(grid, eps),
        "per_interval": int(per_interval),
        "substeps": int(substeps),
        "build_time_s": time.perf_counter() - t_start,
    }
    if diagnose:
        info.update(growth_info(lin, gains, plan.params.scales.time_s))
    return Tvlqr(plan=plan, grid=grid, gains=gains, lin=lin, hmax_mT=hmax, t0_s=float(t0_s), info=info)


class TvlqrController:
    """TVLQR around a fixed plan (stateless apart from the gains)."""

    name = "tvlqr"

    def __init__(self, law: Tvlqr) -> None:
        self.law = law

    def command(self, k: int, Z_meas: np.ndarray) -> tuple[np.ndarray, bool]:
        return self.law.command(k, Z_meas)

    def theta_ref(self, t_clock_s: np.ndarray) -> np.ndarray:
        return self.law.theta_ref(t_clock_s)


class OpenLoopController:
    """The plan's fields played back unchanged (saturation cannot bind: |H_plan| ≤ Hmax).

    ``frame="lab"``: the coils play back r_{θ_ref(t)} H_k (no measurement used);
    ``frame="body"``: the field is turned with the swimmer's true heading at every instant,
    as in the plan's re-simulation (an idealisation: it needs the heading continuously).
    """

    def __init__(self, law: Tvlqr, frame: str = "lab") -> None:
        if frame not in ("lab", "body"):
            raise ValueError(f"frame must be 'lab' or 'body', got {frame!r}")
        self.law = law
        self.frame = frame
        self.name = "open_loop" if frame == "lab" else "open_loop_body"

    def command(self, k: int, Z_meas: np.ndarray) -> tuple[np.ndarray, bool]:
        return saturate(self.law.grid.H_mT[k].copy(), self.law.hmax_mT)

    def theta_ref(self, t_clock_s: np.ndarray) -> np.ndarray:
        return self.law.theta_ref(t_clock_s)


__all__ = [
    "DEFAULT_POSITION_UM",
    "LqrWeights",
    "OpenLoopController",
    "Tvlqr",
    "TvlqrController",
    "growth_info",
    "riccati",
    "tvlqr",
]
