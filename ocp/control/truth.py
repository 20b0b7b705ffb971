"""The true swimmer of an execution: perturbed parameters, Brownian motion, its stepping.

* **Model error.** The true swimmer is the same model (:func:`models.swimmer.build_model`)
  built from perturbed parameters (:func:`perturbed_params`): each of η, ξ, κ_j and M_i
  multiplied by 1 + X·u with u uniform on [−1, 1] (X = ``mismatch_pct``/100); ℓ and the rest
  angles are kept.
* **Thermal noise.** Brownian motion of the whole state (rigid part and shape) at
  ``temperature_K``, with the mobility of the same drag matrix M (below).

**The stochastic model.** Drag is linear in the body-frame velocity V: drag = M(α) V, with
M symmetric negative definite. The generalised mobility is G = −M⁻¹ (body frame), in the lab
coordinates Z = (x, y, θ, α) it is G_lab = R G Rᵀ, R = blockdiag(r_θ, I). The overdamped
Langevin equation, in Itô form, is

    dZ = [f(Z, H) + k_B T ∇·G_lab] dt + √(2 k_B T) S(Z) dW,   S Sᵀ = G_lab,

with f the model's deterministic right-hand side (``SwimmerModel.dynamics_lab``, which is
G_lab times the magnetic and elastic generalised forces) and (∇·G)_i = Σ_j ∂G_ij/∂Z_j.
The divergence term ("spurious drift") is what makes exp(−U/k_B T) dZ the equilibrium
density when G depends on the state, as it does through α and θ: with it the Itô equation
is the physical one; a Stratonovich reading of the same noise term would need a different
drift. In nondimensional units (ℓ, τ = ηℓ³/κ₁) the diffusion matrix is Θ·G_nd with the
thermal number Θ = k_B T/κ₁ (positions: D τ/ℓ² = Θ G_nd, angles: D τ = Θ G_nd); for the
Table swimmer at 300 K, Θ ≈ 5.0e-9 (see :func:`diffusion_coefficients` and the README for
the coefficients: the tracked point diffuses by ~0.01 μm over a 100 τ plan, against tubes
of 0.5–1.5 μm).

**Stepping** (:func:`true_swimmer`). A step is the deterministic flow of f over dt by the
classical 4-stage Runge–Kutta rule (the lab field at the stage times), followed by the
Euler–Maruyama increment of the thermal part evaluated at the step's start (drift Θ∇·G dt,
noise √(2Θ dt) S ξ). With the noise off this is RK4 on the model's own Function, checked
against CVODES in ``tests/test_control_execution.py``: fourth order, far below the plan's
own re-simulation error at the default step 0.01 τ (a pure Euler drift was first order,
1e-3 ℓ at 0.006 τ). The step is a CasADi Function of the true model's Functions, mapped over
the n steps of an interval (one call per interval).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from models.frames import rotate_sym
from models.params import SwimmerParams
from models.swimmer import SwimmerModel, build_model
from models.units import UM_PER_M
from models.validation import nonnegative_number

BOLTZMANN_J_PER_K: float = 1.380649e-23
"""Boltzmann's constant k_B (J/K, exact in SI)."""
DEFAULT_TEMPERATURE_K: float = 300.0
"""Temperature of the fluid (K)."""
DEFAULT_MAX_STEP_TAU: float = 0.01
"""Largest step of the stochastic stepping (τ): RK4 error 6e-7 ℓ on the circle plan."""
FRAMES: tuple[str, ...] = ("lab", "body")
"""Frames in which a controller's field can be applied (see :func:`true_swimmer`)."""


# ---- thermal noise ------------------------------------------------------------------------
def thermal_number(params: SwimmerParams, temperature_K: float = DEFAULT_TEMPERATURE_K) -> float:
    """Θ = k_B T / κ₁ (nondimensional): the diffusion matrix is Θ·G_nd in units ℓ, τ."""
    T = nonnegative_number("temperature_K", temperature_K)
    kappa_N_m = params.stiffness_N_um[0] / UM_PER_M
    return BOLTZMANN_J_PER_K * T / kappa_N_m


def _cholesky_lower(A: ca.SX) -> list[list[Any]]:
    """L with L Lᵀ = A for a symmetric positive definite SX matrix (as nested lists)."""
    n = A.shape[0]
    L: list[list[Any]] = [[ca.SX(0) for _ in range(n)] for _ in range(n)]
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s = s - L[j][k] ** 2
        L[j][j] = ca.sqrt(s)
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s = s - L[i][k] * L[j][k]
            L[i][j] = s / L[j][j]
    return L


def _lower_inverse(L: list[list[Any]]) -> ca.SX:
    """L⁻¹ of a lower-triangular matrix given as nested lists (forward substitution)."""
    n = len(L)
    X = [[ca.SX(0) for _ in range(n)] for _ in range(n)]
    for j in range(n):
        X[j][j] = 1.0 / L[j][j]
        for i in range(j + 1, n):
            s = ca.SX(0)
            for k in range(j, i):
                s = s + L[i][k] * X[k][j]
            X[i][j] = -s / L[i][i]
    return ca.vertcat(*[ca.horzcat(*row) for row in X])


def mobility_function(model: SwimmerModel) -> ca.Function:
    """Z → (G_lab, S_lab, div): the lab-frame mobility G_lab = R (−M⁻¹) Rᵀ, a factor
    S_lab (S Sᵀ = G_lab, from the Cholesky factor of −M) and (∇·G_lab)_i = Σ_j ∂G_ij/∂Z_j,
    nondimensional (the model's units)."""
    nx = model.nx
    Z = ca.SX.sym("Z", nx)
    M = model.M(Z[3:])
    L = _cholesky_lower(-M)
    S_body = _lower_inverse(L).T  # S Sᵀ = L⁻ᵀ L⁻¹ = (−M)⁻¹
    # S_lab = R S_body, R = blockdiag(r_θ, I): the position rows turned by θ, column by column
    turned = ca.horzcat(*[rotate_sym(S_body[0:2, j], Z[2]) for j in range(nx)])
    S_lab = ca.vertcat(turned, S_body[2:, :])
    G_lab = S_lab @ S_lab.T
    div = ca.SX.zeros(nx)
    for j in range(nx):
        div = div + ca.jacobian(G_lab[:, j], Z)[:, j]
    return ca.Function("mobility", [Z], [G_lab, S_lab, div], ["Z"], ["G_lab", "S_lab", "div"])


def diffusion_coefficients(
    params: SwimmerParams, temperature_K: float = DEFAULT_TEMPERATURE_K, alpha_rad: tuple[float, ...] | None = None
) -> dict[str, Any]:
    """Brownian diffusion of the swimmer at shape α (default: its rest shape), physical units.

    ``short_time``: D = k_B T G (joints free, times ≪ the shape relaxation), the 3×3 rigid
    block (x, y in S1's frame, tracked point; θ): μm²/s on the position block, rad²/s for θ,
    μm·rad/s mixed; also the shape block (rad²/s). ``long_time``: the shape equilibrated
    (times ≫ the shape relaxation, ≪ the rotational time): D = k_B T (−M_rr)⁻¹, the rigid body
    with its shape frozen (the Schur complement of G on the shape block). Also Θ, the
    rotational decorrelation time 1/D_θθ (s) and the spurious drift k_B T ∇·G at α (μm/s,
    rad/s).
    """
    model = build_model(params)
    sc = params.scales
    alpha = np.asarray(params.rest_angles_rad if alpha_rad is None else alpha_rad, dtype=float)
    theta = thermal_number(params, temperature_K)
    M = np.array(model.M(alpha))
    G = np.linalg.inv(-M)
    nx = model.nx
    rigid = slice(0, 3)

    def to_phys(D_nd: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        r = np.where(rows < 2, sc.length_um, 1.0)
        c = np.where(cols < 2, sc.length_um, 1.0)
        return D_nd * r[:, None] * c[None, :] / sc.time_s

    idx = np.arange(nx)
    D_short = to_phys(theta * G, idx, idx)
    S = np.linalg.inv(-M[rigid, rigid])
    D_long = to_phys(theta * S, idx[rigid], idx[rigid])
    _, _, div = mobility_function(model)(np.concatenate([[0.0, 0.0, 0.0], alpha]))
    drift = theta * np.asarray(div).ravel() / sc.time_s
    drift[:2] *= sc.length_um
    return {
        "temperature_K": float(temperature_K),
        "thermal_number": theta,
        "alpha_rad": alpha.tolist(),
        "short_time": {
            "D_xx_um2_per_s": D_short[0, 0],
            "D_yy_um2_per_s": D_short[1, 1],
            "D_xy_um2_per_s": D_short[0, 1],
            "D_theta_rad2_per_s": D_short[2, 2],
            "D_shape_rad2_per_s": D_short[3:, 3:].tolist(),
            "matrix": D_short.tolist(),
        },
        "long_time": {
            "D_xx_um2_per_s": D_long[0, 0],
            "D_yy_um2_per_s": D_long[1, 1],
            "D_xy_um2_per_s": D_long[0, 1],
            "D_theta_rad2_per_s": D_long[2, 2],
            "matrix": D_long.tolist(),
        },
        "rotational_time_s": 1.0 / D_long[2, 2],
        "spurious_drift": {"position_um_per_s": drift[:2].tolist(), "angles_rad_per_s": drift[2:].tolist()},
        "equipartition_shape_rad2": (theta / np.asarray(params.stiffness_nd)).tolist(),
    }


# ---- the true swimmer -----------------------------------------------------------------------
def perturbed_params(nominal: SwimmerParams, rng: np.random.Generator, mismatch_pct: float) -> SwimmerParams:
    """η, ξ, each κ_j and each M_i times 1 + X·u, u ~ U(−1, 1) (X = mismatch_pct/100)."""
    x = nonnegative_number("mismatch_pct", mismatch_pct) / 100.0
    if x >= 1:
        raise ValueError(f"mismatch_pct must be below 100, got {mismatch_pct!r}")
    nj, nl = nominal.n_joints, nominal.n_links
    u = rng.uniform(-1.0, 1.0, size=2 + nj + nl)
    f = 1.0 + x * u
    return SwimmerParams(
        length_um=nominal.length_um,
        eta_N_s_per_m2=nominal.eta_N_s_per_m2 * f[0],
        xi_N_s_per_m2=nominal.xi_N_s_per_m2 * f[1],
        stiffness_N_um=tuple(k * g for k, g in zip(nominal.stiffness_N_um, f[2 : 2 + nj])),
        magnetization_A_um2=tuple(m * g for m, g in zip(nominal.magnetization_A_um2, f[2 + nj :])),
        rest_angles_rad=nominal.rest_angles_rad,
    )


@dataclass(frozen=True)
class TrueSwimmer:
    """The stepping of a (true) swimmer in the *nominal* swimmer's units.

    Field in units of the nominal H₀, time in the nominal τ, lengths in ℓ (the same for
    both). ``interval`` maps (Z, H stages (6, n): lab field at each step's start, middle and
    end, ξ (n+2, n) standard normal, dt) to the states after each of the n steps (n+2, n).

    Attributes:
        params: the true parameters.
        nominal: the parameters whose units are used.
        thermal: Θ of the true swimmer expressed in nominal time (0: no Brownian motion).
        n_steps: steps per interval.
        interval: the CasADi Function above.
        frame: "lab" or "body": the frame of the field stages (see :func:`true_swimmer`).
    """

    params: SwimmerParams
    nominal: SwimmerParams
    thermal: float
    n_steps: int
    interval: ca.Function
    frame: str = "lab"


def true_swimmer(
    params: SwimmerParams,
    nominal: SwimmerParams,
    n_steps: int,
    temperature_K: float = DEFAULT_TEMPERATURE_K,
    frame: str = "lab",
) -> TrueSwimmer:
    """Build the stepping Functions of ``params`` in the units of ``nominal`` (see module doc).

    ``frame`` is that of the field stages: "lab" (coils; ``dynamics_lab``) or "body" (the
    field turned with the swimmer's true heading at every instant; ``dynamics``).
    """
    if frame not in FRAMES:
        raise ValueError(f"frame must be one of {FRAMES}, got {frame!r}")
    model = build_model(params)
    sn, st = nominal.scales, params.scales
    c_t = sn.time_s / st.time_s  # true-τ per nominal-τ
    c_H = sn.field_mT / st.field_mT  # true-H₀ per nominal-H₀
    nx = model.nx
    Z = ca.SX.sym("Z", nx)
    Hs = ca.SX.sym("H", 6)
    xi = ca.SX.sym("xi", nx)
    dt = ca.SX.sym("dt")

    dyn = model.dynamics_lab if frame == "lab" else model.dynamics

    def f(z: ca.SX, h: ca.SX) -> ca.SX:
        return c_t * dyn(z, c_H * h)

    k1 = f(Z, Hs[0:2])
    k2 = f(Z + 0.5 * dt * k1, Hs[2:4])
    k3 = f(Z + 0.5 * dt * k2, Hs[2:4])
    k4 = f(Z + dt * k3, Hs[4:6])
    Z_next = Z + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    theta = c_t * thermal_number(params, temperature_K)
    if theta > 0:
        _, S_lab, div = mobility_function(model)(Z)
        Z_next = Z_next + theta * div * dt + ca.sqrt(2.0 * theta * dt) * (S_lab @ xi)
    step = ca.Function("step", [Z, Hs, xi, dt], [Z_next], {"cse": True})
    n = int(n_steps)
    acc = step.mapaccum("steps", n)
    Zi = ca.MX.sym("Z", nx)
    Hi = ca.MX.sym("H", 6, n)
    Xi = ca.MX.sym("xi", nx, n)
    dti = ca.MX.sym("dt")
    out = acc(Zi, Hi, Xi, ca.repmat(dti, 1, n))
    interval = ca.Function("interval", [Zi, Hi, Xi, dti], [out], ["Z", "H_stages", "xi", "dt"], ["Z_steps"])
    return TrueSwimmer(params=params, nominal=nominal, thermal=theta, n_steps=n, interval=interval, frame=frame)


__all__ = [
    "BOLTZMANN_J_PER_K",
    "DEFAULT_MAX_STEP_TAU",
    "DEFAULT_TEMPERATURE_K",
    "FRAMES",
    "TrueSwimmer",
    "diffusion_coefficients",
    "mobility_function",
    "perturbed_params",
    "thermal_number",
    "true_swimmer",
]
