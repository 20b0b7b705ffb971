"""The linearisation of a plan's lab playback, discretised on its feedback grid, and its growth.

On each feedback interval A(t) = ∂f/∂Z and B(t) = ∂f/∂H_lab · r_{θ_ref(t)}, f the model's own
``SwimmerModel.dynamics_lab``, are CasADi Jacobians at the plan's states (the playback holds
the lab field r_{θ_ref} H_k, so a heading error turns the field the swimmer sees: the
linearisation includes it). The interval's transition (A_k, B_k) is the product of
exp([[A, B], [0, 0]] δ_j) over ``substeps`` sub-steps whose lengths grow geometrically from
the interval's start (where the shape's transient after a field jump lives; longest/shortest
= SUBSTEP_SPREAD), A and B taken at each sub-step's midpoint: the exponential midpoint rule,
second order in δ_j, exact for the stiff shape modes of a frozen A (checked against CVODES
forward sensitivities in ``tests/test_control_linearise.py``). The exponentials are
``models.frames.expm_batch``.

Growth: how much a small error grows along the playback (open loop) or under a feedback law
(closed loop) is the one measure of :func:`ocp.verdict.growth_of_transitions`, G = max_{s ≤ t}
‖Φ(t, s)‖₂ over the feedback grid, with its rate ln G/(t − s) (:func:`growth_rate_per_tau`).

Units: nondimensional (ℓ, rad, H₀, τ) inside, physical times at the boundary.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from models.frames import body_to_lab, expm_batch, rotate_sym
from models.swimmer import SwimmerModel, build_model
from ocp.control.plan import FeedbackGrid
from ocp.solution import Solution
from ocp.verdict import Sensitivity, growth_of_transitions

DEFAULT_SUBSTEPS: int = 8
"""Sub-steps per feedback interval of the exponential midpoint discretisation: 3e-4 largest
error in the O(1) entries of A_k, B_k against CVODES sensitivities on the test circle plan,
second order in the sub-step (tests/test_control_linearise.py)."""
SUBSTEP_SPREAD: float = 8.0
"""Ratio of the longest to the shortest sub-step (the shortest right after the field jump);
consecutive lengths grow geometrically, so refining keeps the same family of meshes."""


@dataclass(frozen=True)
class DiscreteLinearisation:
    """δZ_{k+1} = A_k δZ_k + B_k u_k along a plan (nondimensional: ℓ, rad, H₀).

    Attributes:
        A: (K, n+2, n+2) transitions of the feedback intervals.
        B: (K, n+2, 2) their input matrices for a correction u held in the plan's body frame.
        h: (K,) interval lengths (τ).
    """

    A: np.ndarray
    B: np.ndarray
    h: np.ndarray


def lab_jacobians(model: SwimmerModel) -> ca.Function:
    """(Z, H_lab, θ_ref) → (∂f/∂Z, ∂f/∂H_lab · r_{θ_ref}) with f = ``model.dynamics_lab``."""
    Z = ca.SX.sym("Z", model.nx)
    H = ca.SX.sym("H_lab", 2)
    th = ca.SX.sym("theta_ref")
    f = model.dynamics_lab(Z, H)
    r = ca.horzcat(rotate_sym(ca.DM([1.0, 0.0]), th), rotate_sym(ca.DM([0.0, 1.0]), th))  # r_θ by its columns
    return ca.Function("lab_jacobians", [Z, H, th], [ca.jacobian(f, Z), ca.jacobian(f, H) @ r], ["Z", "H_lab", "theta_ref"], ["A", "B"])


def substep_fractions(substeps: int, spread: float = SUBSTEP_SPREAD) -> np.ndarray:
    """Sub-step lengths as fractions of an interval: geometric from shortest to longest,
    longest/shortest = ``spread``, summing to 1."""
    n = int(substeps)
    w = float(spread) ** (np.arange(n) / max(n - 1, 1))
    return w / w.sum()


def discretise(
    plan: Solution,
    grid: FeedbackGrid,
    model: SwimmerModel | None = None,
    substeps: int = DEFAULT_SUBSTEPS,
    spread: float = SUBSTEP_SPREAD,
    jacobians: ca.Function | None = None,
) -> DiscreteLinearisation:
    """(A_k, B_k) of every feedback interval (exponential midpoint rule, see module doc);
    ``jacobians``: :func:`lab_jacobians` of ``model`` if already built."""
    model = build_model(plan.params) if model is None else model
    jac = lab_jacobians(model) if jacobians is None else jacobians
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
    sc = plan.params.scales
    nx, K, S = model.nx, grid.n, int(substeps)
    w = substep_fractions(S, spread)
    mids = np.cumsum(w) - 0.5 * w
    h_s = np.diff(grid.t_s)
    t_mid = (grid.t_s[:-1, None] + mids[None, :] * h_s[:, None]).ravel()
    Zq = plan.sample(t_mid)
    Zq[:, :2] /= sc.length_um
    th = Zq[:, 2]
    Hl = body_to_lab(np.repeat(grid.H_mT / sc.field_mT, S, axis=0), th)
    A, B = jac.map(K * S)(Zq.T, Hl.T, th.reshape(1, -1))
    A = np.asarray(A).reshape(nx, K * S, nx).transpose(1, 0, 2)
    B = np.asarray(B).reshape(nx, K * S, 2).transpose(1, 0, 2)
    dl = (w[None, :] * (h_s / sc.time_s)[:, None]).ravel()[:, None, None]
    aug = np.zeros((K * S, nx + 2, nx + 2))
    aug[:, :nx, :nx] = A * dl
    aug[:, :nx, nx:] = B * dl
    E = expm_batch(aug).reshape(K, S, nx + 2, nx + 2)
    Phi = E[:, 0]
    for j in range(1, S):
        Phi = E[:, j] @ Phi
    return DiscreteLinearisation(A=Phi[:, :nx, :nx].copy(), B=Phi[:, :nx, nx:].copy(), h=h_s / sc.time_s)


def transition_growth(A: np.ndarray, h_tau: np.ndarray, tau_s: float) -> Sensitivity:
    """The one growth measure (:func:`ocp.verdict.growth_of_transitions`) of
    δZ_{k+1} = A_k δZ_k on consecutive intervals of lengths ``h_tau`` (τ) from t = 0;
    ``tau_s`` is τ (s): the Sensitivity's times are in s."""
    t_s = np.concatenate([[0.0], np.cumsum(np.asarray(h_tau, dtype=float))]) * tau_s
    return growth_of_transitions(A, t_s, tau_s)


def growth_rate_per_tau(sens: Sensitivity, tau_s: float) -> float:
    """ln G / (t − s) (1/τ): the mean rate at which errors grow between the s and t where they
    grow most (ln 10 / rate is the tenfold time); 0 when G ≤ 1."""
    span = (sens.to_s - sens.from_s) / tau_s
    return math.log(sens.growth_factor) / span if sens.growth_factor > 1.0 and span > 0 else 0.0


__all__ = [
    "DEFAULT_SUBSTEPS",
    "SUBSTEP_SPREAD",
    "DiscreteLinearisation",
    "discretise",
    "growth_rate_per_tau",
    "lab_jacobians",
    "substep_fractions",
    "transition_growth",
]
