"""The N-link magnetic swimmer of the paper, derived once, as CasADi Functions.

Geometry (Section II of the paper). The state is Z = (x, y, θ, α_1, …, α_{n−1}):
(x, y) is the free end of S1 (the tracked point), θ the angle of S1 to the x axis,
α_j the angle from S_j to S_{j+1}. Segment S_i points along e_i, at the absolute
angle θ + φ_i with φ_i = α_1 + … + α_{i−1} (φ_1 = 0); it runs from its joint x_i to
x_{i+1} = x_i + ℓ e_i, with x_1 = (x, y).

Forces. Resistive Force Theory drag per unit length f = −ξ u∥ e∥ − η u⊥ e⊥; the
velocity along a segment is affine in arclength, so the force and torque integrals
are exact polynomials in ℓ (written below for one segment, used in a loop).
Magnetic torque on S_i: M_i e_i × H with H = H∥ e_1∥ + H⊥ e_1⊥ (the paper's form).
Spring j pulls S_{j+1} back: torque −κ_j (α_j − α_j^rest) e_z.

Balance (no inertia), one row per generalised coordinate, in the paper's row order:
total force (2 rows, S1 frame); total torque about x_1; for j = 1 … n−1 the torque
about x_{j+1} of the segments beyond joint j. Drag is linear in the body velocity
V = (R_{−θ}(ẋ, ẏ), θ̇, α̇): drag = M(α) V, with M symmetric negative definite
(dissipation), so det M < 0 for the 3-link swimmer as the paper states. Hence

    M(α) R_{−θ} Ż = Y(α, H),   Y = −(magnetic + elastic torques)
                               Y_θ   = −Σ_i M_i (cos φ_i H⊥ − sin φ_i H∥)
                               Y_αj  = −Σ_{i>j} M_i (cos φ_i H⊥ − sin φ_i H∥)
                                       + κ_j (α_j − α_j^rest).

Relation to the paper: M and the magnetic part of Y are the paper's. The paper's Y
carries the elastic term as −κ(α − α^rest); with a drag matrix M (det M < 0) that
sign makes the rest shape unstable. The physical sign is +κ(α − α^rest), so
F0 = +κ(α_1 X_4 + (α_2 − α_0) X_5) = −F0(paper), while F1 and F2 are the paper's.

Everything here is nondimensional: lengths in ℓ, time in τ = ηℓ³/κ_1, field in
H_0 = κ_1/M_1 (see :mod:`models.units`). :class:`Swimmer` converts to physical units.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from models.params import SwimmerParams
from models.units import UM_PER_M


def _perp(v: ca.SX) -> ca.SX:
    """Rotate a planar vector by +π/2."""
    return ca.vertcat(-v[1], v[0])


def _cross(a: ca.SX, b: ca.SX) -> ca.SX:
    """z component of a × b for planar vectors."""
    return a[0] * b[1] - a[1] * b[0]


def segment_drag(
    joint: ca.SX, joint_velocity: ca.SX, angle: ca.SX, rate: ca.SX, xi_ratio: float
) -> tuple[ca.SX, ca.SX, ca.SX]:
    """RFT drag on one segment of unit length, integrated in closed form.

    Args:
        joint: position of the segment's start (2-vector, units of ℓ).
        joint_velocity: velocity of that point (units of ℓ/τ).
        angle: absolute angle of the segment (rad).
        rate: its angular velocity (1/τ).
        xi_ratio: ξ/η (the perpendicular drag η is the unit).

    Returns:
        (force, torque about the origin, torque about ``joint``), nondimensional
        (force in ηℓ²/τ, torque in ηℓ³/τ).
    """
    e = ca.vertcat(ca.cos(angle), ca.sin(angle))
    n = _perp(e)
    u_par = ca.dot(joint_velocity, e)  # constant along the segment
    u_perp0 = ca.dot(joint_velocity, n)  # u⊥(s) = u_perp0 + s·rate, s ∈ [0, 1]
    # ∫₀¹ f ds with f = −ξ u∥ e − η u⊥(s) n
    force = -xi_ratio * u_par * e - (u_perp0 + rate / 2) * n
    # ∫₀¹ s e × f ds = −∫₀¹ s u⊥(s) ds
    torque_about_joint = -(u_perp0 / 2 + rate / 3)
    torque_about_origin = _cross(joint, force) + torque_about_joint
    return force, torque_about_origin, torque_about_joint


def _segment_angles(alpha: ca.SX, n_links: int) -> list[ca.SX]:
    """Relative angles φ_i of the segments to S1 (φ_1 = 0)."""
    phis = [ca.SX(0)]
    for j in range(n_links - 1):
        phis.append(phis[-1] + alpha[j])
    return phis


def drag_rows(
    alpha: ca.SX, velocity: ca.SX, xi_ratio: float, n_links: int, theta: ca.SX | float = 0.0
) -> ca.SX:
    """Generalised drag forces, linear in ``velocity``, in the paper's row order.

    ``velocity`` is (ẋ, ẏ, θ̇, α̇_1, …) in the frame rotated by ``theta``; with
    theta = 0 this is the body frame of S1 and the rows are M(α) V.
    """
    phis = _segment_angles(alpha, n_links)
    joint = ca.SX.zeros(2)
    joint_vel = velocity[0:2]
    rate = velocity[2]
    forces, torques_origin, torques_joint, joints = [], [], [], []
    for i in range(n_links):
        angle = theta + phis[i]
        if i > 0:
            rate = rate + velocity[2 + i]
        f, t0, tj = segment_drag(joint, joint_vel, angle, rate, xi_ratio)
        forces.append(f)
        torques_origin.append(t0)
        torques_joint.append(tj)
        joints.append(joint)
        e = ca.vertcat(ca.cos(angle), ca.sin(angle))
        joint = joint + e
        joint_vel = joint_vel + rate * _perp(e)
    rows = [sum(forces[1:], forces[0]), sum(torques_origin[1:], torques_origin[0])]
    for j in range(1, n_links):
        # torque about joint x_{j+1} (0-based joints[j]) of segments j … n−1
        tq = ca.SX(0)
        for i in range(j, n_links):
            tq = tq + _cross(joints[i] - joints[j], forces[i]) + torques_joint[i]
        rows.append(tq)
    return ca.vertcat(*rows)


def magnetic_elastic_rhs(alpha: ca.SX, H: ca.SX, params: SwimmerParams) -> ca.SX:
    """Y(α, H) = −(magnetic + elastic generalised torques), nondimensional."""
    n = params.n_links
    m = params.magnetization_nd
    k = params.stiffness_nd
    rest = params.rest_angles_rad
    phis = _segment_angles(alpha, n)
    # z torque of the field on segment i: M_i e_i × H, e_i at angle φ_i in S1's frame
    tm = [m[i] * (ca.cos(phis[i]) * H[1] - ca.sin(phis[i]) * H[0]) for i in range(n)]
    rows = [ca.SX(0), ca.SX(0), -sum(tm[1:], tm[0])]
    for j in range(1, n):
        tail = tm[j]
        for i in range(j + 1, n):
            tail = tail + tm[i]
        rows.append(-tail + k[j - 1] * (alpha[j - 1] - rest[j - 1]))
    return ca.vertcat(*rows)


def _D_schur(M: ca.SX, Y1: ca.SX) -> ca.SX:
    """D = det [[F1x, F2x], [F1y, F2y]] through the Schur complement of M.

    With M = [[A, B], [Bᵀ, C]] (A the 2×2 force block) and Y1 = ∂Y/∂H, whose force rows
    vanish, the position rows of M⁻¹ Y1 are −P⁻¹ B C⁻¹ Y1' with P = A − B C⁻¹ Bᵀ and Y1'
    the torque rows, so D = det(B C⁻¹ Y1') / det P (the signs cancel in the 2×2
    determinant). The same number as the determinant of F1, F2 from M⁻¹ (checked in
    tests/test_model.py) with about half the operations in its Hessian, which matters
    for the D ≥ δ constraint of the collocation.
    """
    n = M.shape[0]
    A, B, C = M[0:2, 0:2], M[0:2, 2:n], M[2:n, 2:n]
    Ci = ca.inv(C)
    return ca.det(B @ Ci @ Y1[2:n, :]) / ca.det(A - B @ Ci @ B.T)


def rotation(theta: ca.SX) -> ca.SX:
    """r_θ: body-frame components to lab-frame components."""
    c, s = ca.cos(theta), ca.sin(theta)
    return ca.vertcat(ca.horzcat(c, -s), ca.horzcat(s, c))


@dataclass(frozen=True)
class SwimmerModel:
    """The nondimensional CasADi Functions of one swimmer (the single source of truth).

    Attributes:
        params: the physical parameters.
        M: α → M(α), the (n+2)×(n+2) drag matrix in the body frame.
        Y: (α, H) → Y(α, H), H = (H∥, H⊥) in S1's frame.
        F: α → (F0, F1, F2), body-frame vector fields: V = F0 + H∥ F1 + H⊥ F2.
        D: α → det [[F1x, F2x], [F1y, F2y]].
        dynamics: (Z, H) → Ż in the lab frame, H in S1's frame.
        dynamics_lab: (Z, H_lab) → Ż, H = (Hx, Hy) in the lab frame.
        residual: (Z, Ż, H) → M(α) R_{−θ} Ż − Y(α, H), the implicit form.
        field_to_lab: (θ, H) → (Hx, Hy).
    """

    params: SwimmerParams
    M: ca.Function
    Y: ca.Function
    F: ca.Function
    D: ca.Function
    dynamics: ca.Function
    dynamics_lab: ca.Function
    residual: ca.Function
    field_to_lab: ca.Function

    @property
    def nx(self) -> int:
        """State dimension n + 2."""
        return self.params.n_states

    @property
    def rest_state_nd(self) -> np.ndarray:
        """The equilibrium O = (0, 0, 0, rest angles), nondimensional."""
        return np.array([0.0, 0.0, 0.0, *self.params.rest_angles_rad])


def build_model(params: SwimmerParams) -> SwimmerModel:
    """Derive the swimmer's Functions (SX) from its parameters."""
    n = params.n_links
    nx = params.n_states
    alpha = ca.SX.sym("alpha", n - 1)
    vel = ca.SX.sym("V", nx)
    H = ca.SX.sym("H", 2)
    Z = ca.SX.sym("Z", nx)
    Zdot = ca.SX.sym("Zdot", nx)

    M_expr = ca.jacobian(drag_rows(alpha, vel, params.drag_ratio, n), vel)
    M_expr = ca.substitute(M_expr, vel, ca.DM.zeros(nx))  # linear: no V left, make it explicit
    Y_expr = magnetic_elastic_rhs(alpha, H, params)
    Y0 = ca.substitute(Y_expr, H, ca.DM.zeros(2))
    Y1 = ca.jacobian(Y_expr, H)  # Y is affine in H
    Minv = ca.inv(M_expr)
    F0 = ca.simplify(Minv @ Y0)
    F1 = Minv @ Y1[:, 0]
    F2 = Minv @ Y1[:, 1]
    D_expr = _D_schur(M_expr, Y1)

    M_fun = ca.Function("M", [alpha], [M_expr], ["alpha"], ["M"])
    Y_fun = ca.Function("Y", [alpha, H], [Y_expr], ["alpha", "H"], ["Y"])
    F_fun = ca.Function("F", [alpha], [F0, F1, F2], ["alpha"], ["F0", "F1", "F2"])
    D_fun = ca.Function("D", [alpha], [D_expr], ["alpha"], ["D"])

    a_of_Z = Z[3:]
    f0, f1, f2 = F_fun(a_of_Z)
    V = f0 + H[0] * f1 + H[1] * f2
    R = rotation(Z[2])
    Zdot_expr = ca.vertcat(R @ V[0:2], V[2:])
    dyn = ca.Function("dynamics", [Z, H], [Zdot_expr], ["Z", "H"], ["Zdot"])
    H_lab = ca.SX.sym("H_lab", 2)
    H_body = R.T @ H_lab
    dyn_lab = ca.Function(
        "dynamics_lab", [Z, H_lab], [dyn(Z, H_body)], ["Z", "H_lab"], ["Zdot"]
    )
    body_vel = ca.vertcat(R.T @ Zdot[0:2], Zdot[2:])
    res = ca.Function(
        "residual",
        [Z, Zdot, H],
        [M_fun(a_of_Z) @ body_vel - Y_fun(a_of_Z, H)],
        ["Z", "Zdot", "H"],
        ["res"],
    )
    th = ca.SX.sym("theta")
    to_lab = ca.Function("field_to_lab", [th, H], [rotation(th) @ H], ["theta", "H"], ["H_lab"])
    return SwimmerModel(params, M_fun, Y_fun, F_fun, D_fun, dyn, dyn_lab, res, to_lab)


def as_model(swimmer: "SwimmerParams | SwimmerModel", name: str = "swimmer") -> SwimmerModel:
    """The model of ``swimmer``: built from parameters, or passed through if already built;
    anything else is a ValueError naming the argument ``name``."""
    if isinstance(swimmer, SwimmerModel):
        return swimmer
    if isinstance(swimmer, SwimmerParams):
        return build_model(swimmer)
    raise ValueError(f"{name} must be SwimmerParams or SwimmerModel, got {type(swimmer).__name__}")


def joint_positions(params: SwimmerParams, Z: np.ndarray) -> np.ndarray:
    """Joint positions in μm of states Z (physical: x, y μm; angles rad).

    Args:
        params: the swimmer (segment length ℓ, number of links).
        Z: one state (n+2,) or several (K, n+2).

    Returns:
        (n+1, 2) for one state or (K, n+1, 2): the free end of S1 (x, y) first, then
        each joint, then the free end of the last segment.
    """
    z = np.asarray(Z, dtype=float)
    single = z.ndim == 1
    z = np.atleast_2d(z)
    if z.shape[1] != params.n_states:
        raise ValueError(f"Z must have {params.n_states} columns, got {z.shape[1]}")
    angles = z[:, 2:3] + np.concatenate([np.zeros((z.shape[0], 1)), np.cumsum(z[:, 3:], axis=1)], axis=1)
    steps = params.length_um * np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    pts = np.concatenate([z[:, None, 0:2], z[:, None, 0:2] + np.cumsum(steps, axis=1)], axis=1)
    return pts[0] if single else pts


class Swimmer:
    """Numpy-facing view of :class:`SwimmerModel` in physical units.

    States Z are (x μm, y μm, θ rad, α rad …), fields H are (H∥, H⊥) in mT in S1's
    frame, times in s. Every method evaluates the model's CasADi Functions.
    """

    def __init__(self, params: SwimmerParams | None = None) -> None:
        self.params = SwimmerParams.paper() if params is None else params
        self.model = build_model(self.params)
        self.scales = self.params.scales

    def _alpha(self, alpha: tuple[float, ...]) -> np.ndarray:
        a = np.asarray(alpha, dtype=float).ravel()
        if a.shape != (self.params.n_joints,):
            raise ValueError(f"expected {self.params.n_joints} shape angles, got {a.shape[0]}")
        return a

    def _Z_nd(self, Z: np.ndarray) -> np.ndarray:
        z = np.asarray(Z, dtype=float).ravel().copy()
        if z.shape != (self.model.nx,):
            raise ValueError(f"Z must have {self.model.nx} entries, got {z.shape[0]}")
        z[:2] /= self.scales.length_um
        return z

    def _rate_scale(self) -> np.ndarray:
        """Physical/nondimensional factor per entry of Ż or of a body velocity."""
        s = np.full(self.model.nx, self.scales.rate_per_s)
        s[:2] = self.scales.velocity_um_per_s
        return s

    def rhs(self, Z: np.ndarray, H: np.ndarray) -> np.ndarray:
        """Ż (μm/s, rad/s) at state Z under the body-frame field H (mT)."""
        h = np.asarray(H, dtype=float).ravel() / self.scales.field_mT
        zdot = np.array(self.model.dynamics(self._Z_nd(Z), h)).ravel()
        return zdot * self._rate_scale()

    def D(self, alpha1: float, alpha2: float, *more: float) -> float:
        """D(α) in (μm·s⁻¹·mT⁻¹)²."""
        a = self._alpha((alpha1, alpha2, *more))
        return float(self.model.D(a)) * self.scales.D_scale

    def M(self, alpha1: float, alpha2: float, *more: float) -> np.ndarray:
        """M(α) mapping body velocities (μm/s, rad/s) to drag (N, N·μm)."""
        a = self._alpha((alpha1, alpha2, *more))
        nx = self.model.nx
        ell_m = self.params.length_um / UM_PER_M
        rot = np.arange(nx) >= 2  # torque rows / angular-rate columns
        power = 1 + rot[:, None].astype(int) + rot[None, :].astype(int)
        M_si = np.array(self.model.M(a)) * self.params.eta_N_s_per_m2 * ell_m**power
        row = np.where(rot, UM_PER_M, 1.0)  # N·m → N·μm
        col = np.where(rot, 1.0, 1.0 / UM_PER_M)  # per m/s → per μm/s
        return M_si * row[:, None] * col[None, :]

    def F(self, alpha1: float, alpha2: float, *more: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(F0, F1, F2) body-frame: F0 in (μm/s, rad/s), F1 and F2 per mT."""
        a = self._alpha((alpha1, alpha2, *more))
        s = self._rate_scale()
        f0, f1, f2 = (np.array(v).ravel() for v in self.model.F(a))
        return f0 * s, f1 * s / self.scales.field_mT, f2 * s / self.scales.field_mT
