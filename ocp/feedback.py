"""Feedback around a planned trajectory: time-varying LQR (TVLQR) and receding-horizon
re-planning (MPC).

A plan is a piecewise-constant :class:`ocp.solution.Solution` (from :func:`ocp.solver.solve`).
Its *feedback grid* is its control grid, optionally cut into ``per_interval`` equal parts
(the plan's field is constant on each); a measurement arrives at each grid time t_k and the
controller sets the field on [t_k, t_{k+1}).

**Actuation.** Coils set the lab-frame field. Executing a plan plays back
H_lab(t) = r_{θ_ref(t)} (H_k + u_k) on [t_k, t_{k+1}): the plan's body-frame field H_k plus a
correction u_k, both turned with the plan's heading θ_ref(t) (its collocation polynomial
between grid points). A swimmer that follows the plan sees exactly the plan's body-frame
field; one whose heading is off by δθ sees it turned by −δθ, and the linearisation below
includes that (it differentiates ``SwimmerModel.dynamics_lab`` at a fixed lab field).

**Linearisation and discretisation.** On each interval A(t) = ∂f/∂Z and
B(t) = ∂f/∂H_lab · r_{θ_ref(t)}, f = ``dynamics_lab``, are CasADi Jacobians of the model's
own Function at the plan's states. The interval's transition (A_k, B_k) is the product of
exp([[A, B], [0, 0]] δ_j) over ``substeps`` sub-steps whose lengths grow geometrically from
the interval's start (where the shape's transient after a field jump lives; longest/shortest
= SUBSTEP_SPREAD), A and B taken at each sub-step's midpoint: the exponential midpoint
rule, second order in δ_j, exact for
the stiff shape modes of a frozen A (checked against CVODES forward sensitivities in
``tests/test_feedback.py``).

**Riccati.** Finite-horizon, discrete, with the running cost sampled on the grid:
J = Σ_k (δZ_kᵀ Q δZ_k + u_kᵀ R u_k) h_k + δZ_Kᵀ Q_f δZ_K (nondimensional: δZ in ℓ and rad,
u in H₀, h in τ); u_k = K_k δZ_k with K_k = −(R h_k + B_kᵀ P_{k+1} B_k)⁻¹ B_kᵀ P_{k+1} A_k
and P_k = Q h_k + A_kᵀ P_{k+1} (A_k + B_k K_k). The weights (:class:`LqrWeights`) follow
Bryson's rule: a position error of the tube radius ε, an angle error of ``angle_rad`` and a
field correction of u_s cost the same, with u_s a fraction (``field_fraction``, 20 %) of the
plan's RMS field: a parameter error of X % calls for corrections of order X % of the plan's
field, so those of the default 10 % mismatch are cheap next to an ε error. A Riccati
solution stabilises the linearisation whatever the weights (if it is stabilisable); the
weights set how hard it tracks. Their measured effect is small (see the README).

**Saturation.** The executed field is projected onto the disc |H| ≤ Hmax.

**MPC.** :class:`MpcController` re-solves the steering problem with the product's
:func:`ocp.solver.solve` every ``replan_every_tau`` from the measured state, over a window
of ``window_tau`` (the path shifted in time with :class:`ocp.paths.TimeShift`), in a
tightened tube (``tube_fraction`` of ε) and within the coils' bound |H| ≤ Hmax, primal
warm-started from the previous plan shifted
to the new start; between re-plans a TVLQR around the current plan runs at every
measurement. Ipopt's multipliers cannot be passed to ``solve`` today (see the README); a
re-plan whose solve fails keeps the previous plan.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any

import casadi as ca
import numpy as np

from models.params import SwimmerParams
from models.simulate import simulate
from models.swimmer import SwimmerModel, build_model, rotation
from models.validation import positive_number
from ocp.collocation import Grid
from ocp.paths import TimeShift
from ocp.problem import Problem
from ocp.solution import D_along, Solution
from ocp.solver import INTERRUPTED_STATUS, IpoptOptions, solve

DEFAULT_SUBSTEPS: int = 8
"""Sub-steps per feedback interval of the exponential midpoint discretisation: 3e-4 largest
error in the O(1) entries of A_k, B_k against CVODES sensitivities on the test circle plan,
second order in the sub-step (tests/test_feedback.py)."""
SUBSTEP_SPREAD: float = 8.0
"""Ratio of the longest to the shortest sub-step (the shortest right after the field jump);
consecutive lengths grow geometrically, so refining keeps the same family of meshes."""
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
RESIM_ELEMENTS: int = 16
"""Mesh intervals per control interval of :func:`resimulated_plan`."""
RESIM_GRADING: float = 1.3
"""Ratio of consecutive mesh-interval lengths of :func:`resimulated_plan` (shortest after
the field jump, where the shape's transient is)."""
RESIM_DEGREE: int = 4
"""Radau points per mesh interval stored by :func:`resimulated_plan` (interpolation degree)."""
EXPM_SCALED_NORM: float = 0.5
"""Matrices are scaled by 2^-s to this ∞-norm before the Taylor series of exp."""
EXPM_TAYLOR_DEGREE: int = 12
"""Taylor degree of exp after scaling: remainder ≤ 0.5¹³/13! ≈ 2e-14."""
DEFAULT_REPLAN_EVERY_TAU: float = 25.0
"""Time between two MPC re-plans (τ): three re-plans over a 100 τ scenario."""
DEFAULT_WINDOW_TAU: float = 30.0
"""Horizon of an MPC re-plan (τ): longer than the re-plan period, so a plan never runs out."""
DEFAULT_MPC_MAX_ITER: int = 80
"""Ipopt iteration cap of a re-plan; warm-started re-plans take 10-40 iterations, one that
needs more keeps the previous plan."""
DEFAULT_RETURN_TAU: float = 10.0
"""Time (τ) in which a re-plan's reference rejoins the path from the measured position."""
DEFAULT_TUBE_FRACTION: float = 0.5
"""Fraction of the tube radius used by the re-plans (the rest is the margin for execution
error; TVLQR deviations from the plan under 10 % mismatch reach about half the circle's tube)."""
START_INSIDE_FRACTION: float = 0.9
"""A re-plan's start is kept this fraction of the tube radius from the path (see
MpcController._start_offset)."""
HMAX_PLAN_FACTOR: float = 2.0
"""Default field bound: this many times the plan's largest field when the problem has none
(coils sized for the plan with 100 % headroom)."""


# ---- the plan's feedback grid -------------------------------------------------------------
@dataclass(frozen=True)
class FeedbackGrid:
    """Times, planned states and planned fields where feedback acts (physical units).

    Attributes:
        t_s: (K+1,) times (s).
        Z: (K+1, n+2) planned states at ``t_s`` (μm, rad).
        H_mT: (K, 2) planned body-frame field on [t_k, t_{k+1}) (mT).
    """

    t_s: np.ndarray
    Z: np.ndarray
    H_mT: np.ndarray

    @property
    def n(self) -> int:
        """Number of feedback intervals K."""
        return len(self.H_mT)


def control_grid(plan: Solution) -> tuple[np.ndarray, np.ndarray]:
    """The plan's control times (s, (N+1,)) and fields (mT, (N, 2)).

    A collocation plan has ``stats["grid"]`` (N control intervals of ``elements`` mesh
    intervals each); any other piecewise-constant Solution has one control interval per row.
    """
    if not isinstance(plan, Solution):
        raise ValueError(f"plan must be an ocp.solution.Solution, got {type(plan).__name__}")
    if plan.control != "piecewise_constant":
        raise ValueError(f"plan must have piecewise-constant fields, got control={plan.control!r}")
    if len(plan.t) < 2 or not (np.all(np.isfinite(plan.Z)) and np.all(np.isfinite(plan.H))):
        raise ValueError("plan must have at least 2 times and finite states and fields")
    grid = plan.stats.get("grid") if isinstance(plan.stats, dict) else None
    step = int(grid["elements"]) if grid and "elements" in grid else 1
    if (len(plan.t) - 1) % step:
        step = 1
    idx = np.arange(0, len(plan.t), step)
    return plan.t[idx].copy(), plan.H[idx[:-1]].copy()


def with_array_collocation(plan: Solution) -> Solution:
    """``plan`` with its collocation data as numpy arrays (a Solution read from a file or
    built by the collocation holds nested lists, which ``Solution.sample`` converts on every
    call); the same object when there is nothing to convert."""
    coll = plan.collocation
    if coll is None or (isinstance(coll.get("Xc"), np.ndarray) and isinstance(coll.get("tau"), np.ndarray)):
        return plan
    new = dict(coll)
    new["Xc"] = np.asarray(coll["Xc"], dtype=float)
    new["tau"] = np.asarray(coll["tau"], dtype=float)
    return replace(plan, collocation=new)


def resimulated_plan(
    params: SwimmerParams,
    Z0: np.ndarray,
    t_ctrl_s: np.ndarray,
    H_ctrl_mT: np.ndarray,
    *,
    elements: int = RESIM_ELEMENTS,
    grading: float = RESIM_GRADING,
    model: SwimmerModel | None = None,
) -> Solution:
    """The trajectory of piecewise-constant body-frame fields (mT, one row per control
    interval of ``t_ctrl_s``) from Z0, integrated by ``models.simulate`` (CVODES), as a plan:
    each control interval cut into ``elements`` mesh intervals (lengths growing by ``grading``
    from the field jump, as in :class:`ocp.collocation.Grid`), the states at the mesh times
    and at the Radau points of each mesh interval stored as its collocation data, so that
    ``Solution.sample`` interpolates CVODES states (a reference for feedback whose states are
    the model's own trajectory, not a collocation approximation of it)."""
    model = build_model(params) if model is None else model
    t_c = np.asarray(t_ctrl_s, dtype=float).ravel()
    H_c = np.asarray(H_ctrl_mT, dtype=float).reshape(-1, 2)
    if len(H_c) != len(t_c) - 1:
        raise ValueError(f"need one field row per control interval: {len(t_c) - 1} intervals, {len(H_c)} rows")
    m = int(elements)
    frac = np.concatenate([[0.0], np.cumsum(Grid(elements=m, grading=grading).element_fractions())[:-1]])
    mesh = np.concatenate([(t_c[:-1, None] + frac[None, :] * np.diff(t_c)[:, None]).ravel(), t_c[-1:]])
    tau = np.asarray(ca.collocation_points(RESIM_DEGREE, "radau"), dtype=float)
    h = np.diff(mesh)
    t_pts = (mesh[:-1, None] + tau[None, :] * h[:, None]).ravel()
    t_all = np.unique(np.concatenate([mesh, t_pts]))
    ctrl_of = np.clip(np.searchsorted(t_c, t_all[:-1], side="right") - 1, 0, len(H_c) - 1)
    res = simulate(model, Z0, t_all, H_c[ctrl_of], frame="body", kind="pwc")
    if not res.success:
        raise ValueError(f"the fields cannot be re-simulated: {res.status} at t = {res.t_fail} s ({res.message})")
    idx_mesh = np.searchsorted(t_all, mesh)
    idx_pts = np.searchsorted(t_all, t_pts).reshape(len(h), len(tau))
    sc = params.scales
    Znd = res.Z.copy()
    Znd[:, :2] /= sc.length_um
    Xc = np.concatenate([Znd[idx_mesh[:-1], None, :], Znd[idx_pts]], axis=1)
    Z = res.Z[idx_mesh]
    H_rows = np.repeat(H_c, m, axis=0)
    H_rows = np.vstack([H_rows, H_rows[-1:]])
    return Solution(
        method="resimulated",
        params=params,
        t=mesh,
        Z=Z,
        H=H_rows,
        D=D_along(model, Z),
        status="completed",
        success=True,
        control="piecewise_constant",
        energy_mT2_s=float(np.sum(np.sum(H_c**2, axis=1) * np.diff(t_c))),
        stats={"grid": {"N": len(H_c), "elements": m}},
        collocation={"tau": np.concatenate([[0.0], tau]), "Xc": Xc, "scheme": "radau"},
    )


def feedback_grid(plan: Solution, per_interval: int = 1) -> FeedbackGrid:
    """The plan's control grid with each interval cut into ``per_interval`` equal parts."""
    if isinstance(per_interval, bool) or not isinstance(per_interval, (int, np.integer)) or per_interval < 1:
        raise ValueError(f"per_interval must be a positive integer, got {per_interval!r}")
    t_c, H_c = control_grid(plan)
    m = int(per_interval)
    frac = np.arange(m) / m
    t = np.concatenate([(t_c[:-1, None] + frac[None, :] * np.diff(t_c)[:, None]).ravel(), t_c[-1:]])
    return FeedbackGrid(t_s=t, Z=plan.sample(t), H_mT=np.repeat(H_c, m, axis=0))


# ---- linearisation along the plan ----------------------------------------------------------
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
    return ca.Function(
        "lab_jacobians", [Z, H, th], [ca.jacobian(f, Z), ca.jacobian(f, H) @ rotation(th)], ["Z", "H_lab", "theta_ref"], ["A", "B"]
    )


def expm_batch(X: np.ndarray) -> np.ndarray:
    """exp of each matrix of a stack (n, m, m): scaling and squaring with a Taylor series."""
    X = np.asarray(X, dtype=float)
    norm = np.max(np.sum(np.abs(X), axis=2), axis=1)
    s = np.maximum(0, np.ceil(np.log2(np.maximum(norm, 1e-300) / EXPM_SCALED_NORM))).astype(int)
    Y = X / (2.0 ** s)[:, None, None]
    eye = np.broadcast_to(np.eye(X.shape[1]), X.shape)
    E = eye.copy()
    term = eye.copy()
    for j in range(1, EXPM_TAYLOR_DEGREE + 1):
        term = term @ Y / j
        E = E + term
    for r in range(int(s.max(initial=0))):
        sel = s > r
        E[sel] = E[sel] @ E[sel]
    return E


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
    Hb = np.repeat(grid.H_mT / sc.field_mT, S, axis=0)
    c, s = np.cos(th), np.sin(th)
    Hl = np.column_stack([c * Hb[:, 0] - s * Hb[:, 1], s * Hb[:, 0] + c * Hb[:, 1]])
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


def growth_rate_per_tau(A: np.ndarray, h: np.ndarray) -> float:
    """Largest finite-time Lyapunov exponent (1/τ) of δZ_{k+1} = A_k δZ_k over the whole grid
    (QR iteration, no overflow): ln 10 / rate is the time for errors to grow tenfold."""
    Q = np.eye(A.shape[1])
    log_r = np.zeros(A.shape[1])
    for Ak in A:
        Q, R = np.linalg.qr(Ak @ Q)
        d = np.abs(np.diag(R))
        log_r += np.log(np.maximum(d, 1e-300))
    return float(np.max(log_r) / np.sum(h))


# ---- weights and Riccati ------------------------------------------------------------------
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


def plan_eps_um(plan: Solution) -> float | None:
    """The plan's tube radius (μm) if it records one."""
    eps = plan.stats.get("eps_um") if isinstance(plan.stats, dict) else None
    return float(eps) if eps else None


def default_hmax_mT(plan: Solution, problem_hmax_mT: float | None = None) -> float:
    """The field bound of an execution: the problem's, else HMAX_PLAN_FACTOR × the plan's max."""
    if problem_hmax_mT is not None:
        return float(problem_hmax_mT)
    return HMAX_PLAN_FACTOR * float(plan.max_field_mT)


def saturate(H_mT: np.ndarray, hmax_mT: float) -> tuple[np.ndarray, bool]:
    """``H`` projected onto the disc |H| ≤ Hmax; and whether it had to be."""
    mag = float(np.hypot(H_mT[0], H_mT[1]))
    if mag <= hmax_mT:
        return H_mT, False
    return H_mT * (hmax_mT / mag), True


# ---- TVLQR --------------------------------------------------------------------------------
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
        info: weights used, growth rates open and closed loop (1/τ), build time (s).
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

    ``hmax_mT`` bounds the executed field (default :func:`default_hmax_mT`); ``eps_um`` is
    the tube radius for the weights when the plan does not record one; ``jacobians`` is
    :func:`lab_jacobians` of ``model`` if already built; ``diagnose`` adds the open- and
    closed-loop growth rates (1/τ) of the linearisation to ``info``.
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
        info["growth_open_per_tau"] = growth_rate_per_tau(lin.A, lin.h)
        info["growth_closed_per_tau"] = growth_rate_per_tau(lin.A + lin.B @ gains, lin.h)
    return Tvlqr(plan=plan, grid=grid, gains=gains, lin=lin, hmax_mT=hmax, t0_s=float(t0_s), info=info)


# ---- MPC ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class MpcSettings:
    """Receding-horizon re-planning.

    Attributes:
        replan_every_tau: time between re-plans (τ), rounded to whole feedback intervals.
        window_tau: horizon of each re-plan (τ), cut at the end of the scenario.
        max_iter: Ipopt iteration limit of a re-plan.
        return_tau: a start outside the tube would make the re-plan infeasible; its
            reference then starts offset towards the measured position and rejoins the path
            within this time (τ) (:class:`ocp.paths.TimeShift`, see
            ``MpcController._start_offset``).
        tube_fraction: re-plans use this fraction of the scenario's tube radius, keeping the
            rest as a margin for execution error (constraint tightening: an energy-optimal
            plan rides its tube's boundary, so a plan in the full tube leaves no margin).
        replan_at_start: re-plan at t = 0 from the measured start too (else the first
            period follows the nominal plan).
    """

    replan_every_tau: float = DEFAULT_REPLAN_EVERY_TAU
    window_tau: float = DEFAULT_WINDOW_TAU
    max_iter: int = DEFAULT_MPC_MAX_ITER
    return_tau: float = DEFAULT_RETURN_TAU
    tube_fraction: float = DEFAULT_TUBE_FRACTION
    replan_at_start: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "replan_every_tau", positive_number("replan_every_tau", self.replan_every_tau))
        object.__setattr__(self, "window_tau", positive_number("window_tau", self.window_tau))
        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, (int, np.integer)) or self.max_iter < 1:
            raise ValueError(f"max_iter must be a positive integer, got {self.max_iter!r}")
        object.__setattr__(self, "return_tau", positive_number("return_tau", self.return_tau))
        f = positive_number("tube_fraction", self.tube_fraction)
        if f > 1:
            raise ValueError(f"tube_fraction must lie in (0, 1], got {self.tube_fraction!r}")
        object.__setattr__(self, "tube_fraction", f)
        if not isinstance(self.replan_at_start, (bool, np.bool_)):
            raise ValueError(f"replan_at_start must be a bool, got {self.replan_at_start!r}")


@dataclass(frozen=True)
class ReplanRecord:
    """One re-plan: when, how it went, what it cost.

    Attributes:
        t_s: execution-clock time of the re-plan (s).
        status: Ipopt's status (or "error: ..." for a re-plan that could not be stated).
        accepted: whether its plan replaced the previous one.
        iterations: Ipopt iterations.
        wall_s, cpu_s: wall and CPU time of the whole re-plan (transcription, solve,
            re-simulation, new TVLQR gains).
        solve_wall_s: wall time of the Ipopt call alone.
        resim_error_um: the window plan's open-loop re-simulation error (μm).
    """

    t_s: float
    status: str
    accepted: bool
    iterations: int
    wall_s: float
    cpu_s: float
    solve_wall_s: float
    resim_error_um: float


def shifted(sol: Solution, t_shift_s: float) -> Solution:
    """The part of ``sol`` from its mesh time nearest ``t_shift_s`` on, with that time as 0."""
    e0 = int(np.argmin(np.abs(sol.t - t_shift_s)))
    e0 = min(e0, len(sol.t) - 2)
    coll = None
    if sol.collocation is not None:
        coll = dict(sol.collocation)
        coll["Xc"] = np.asarray(sol.collocation["Xc"])[e0:].tolist()
    return Solution(
        method=sol.method,
        params=sol.params,
        t=sol.t[e0:] - sol.t[e0],
        Z=sol.Z[e0:].copy(),
        H=sol.H[e0:].copy(),
        D=sol.D[e0:].copy() if len(sol.D) == len(sol.t) else sol.D,
        status=sol.status,
        success=sol.success,
        control=sol.control,
        p_ref=None if sol.p_ref is None else sol.p_ref[e0:].copy(),
        energy_mT2_s=float("nan"),
        stats={k: v for k, v in sol.stats.items() if k in ("grid", "eps_um", "mode")},
        collocation=coll,
    )


class MpcController:
    """Re-planning every ``replan_every`` intervals, TVLQR around the current plan in between.

    Stateful (one per execution): :meth:`command` is called once per feedback interval, in
    order. ``records`` holds one :class:`ReplanRecord` per re-plan.
    """

    name = "mpc"

    def __init__(
        self,
        problem: Problem,
        grid: Grid,
        plan: Solution,
        settings: MpcSettings = MpcSettings(),
        weights: LqrWeights = LqrWeights(),
        *,
        hmax_mT: float | None = None,
        per_interval: int = 1,
        model: SwimmerModel | None = None,
        nominal: Tvlqr | None = None,
    ) -> None:
        if not isinstance(problem, Problem):
            raise ValueError(f"problem must be an ocp.problem.Problem, got {type(problem).__name__}")
        if not isinstance(settings, MpcSettings):
            raise ValueError(f"settings must be an MpcSettings, got {type(settings).__name__}")
        self.problem = problem
        self.grid = grid
        self.settings = settings
        self.weights = weights
        self.per_interval = int(per_interval)
        self.model = problem.model if model is None else model
        self.jacobians = lab_jacobians(self.model)
        self.eps_um = problem.eps_um if problem.mode == "tube" else plan_eps_um(plan)
        self.hmax_mT = default_hmax_mT(plan, problem.hmax_mT) if hmax_mT is None else float(hmax_mT)
        self.nominal = nominal if nominal is not None else tvlqr(
            plan, weights, hmax_mT=self.hmax_mT, per_interval=self.per_interval, model=self.model, eps_um=self.eps_um,
            jacobians=self.jacobians,
        )
        self.clock = self.nominal.grid.t_s
        sc = problem.params.scales
        self.control_h_s = problem.T_s / grid.N
        h_ctrl_tau = self.control_h_s / sc.time_s
        every_ctrl = max(1, int(round(settings.replan_every_tau / h_ctrl_tau)))
        self.window_ctrl = max(every_ctrl, int(round(settings.window_tau / h_ctrl_tau)))
        self.replan_every = every_ctrl * self.per_interval  # in feedback intervals
        self.current = self.nominal
        self.k_start = 0
        self.records: list[ReplanRecord] = []

    def _start_offset(self, t0: float, Z_meas: np.ndarray) -> tuple[float, float]:
        """Offset (μm) of the re-plan's reference start from the path: the part of the gap
        beyond START_INSIDE_FRACTION of the tube radius (zero for a start well inside the
        tube, so the re-plan's tube is the scenario's; otherwise the start sits just inside
        the re-plan's tube, which closes back onto the scenario's within ``return_tau``)."""
        pb = self.problem
        if pb.mode != "tube" or pb.eps_um is None:
            return (0.0, 0.0)
        gap = Z_meas[:2] - pb.path.sample(np.array([t0]))[0]
        dist = float(np.linalg.norm(gap))
        inside = START_INSIDE_FRACTION * self.settings.tube_fraction * pb.eps_um
        if dist <= inside:
            return (0.0, 0.0)
        off = gap * (dist - inside) / dist
        return (float(off[0]), float(off[1]))

    def _replan(self, k: int, Z_meas: np.ndarray) -> None:
        t0 = float(self.clock[k])
        wall0, cpu0 = time.perf_counter(), time.process_time()
        pb = self.problem
        sc = pb.params.scales
        n_ctrl = int(round((pb.T_s - t0) / self.control_h_s))
        n_win = min(self.window_ctrl, n_ctrl)
        try:
            path = None
            if pb.path is not None:
                path = TimeShift(pb.path, t0, self._start_offset(t0, Z_meas), min(self.settings.return_tau * sc.time_s, n_win * self.control_h_s))
            last = n_win == n_ctrl
            kw: dict[str, Any] = {"hmax_mT": self.hmax_mT}  # a plan beyond the coils is no plan
            if pb.mode == "tube" and pb.eps_um is not None:
                kw["eps_um"] = self.settings.tube_fraction * pb.eps_um
            window = replace(
                pb,
                **kw,
                path=path,
                T_s=n_win * self.control_h_s,
                Z0=tuple(float(v) for v in Z_meas),
                theta0_rad=float(Z_meas[2]),
                rest_at_end=pb.rest_at_end and last,
            )
        except ValueError as err:
            self.records.append(ReplanRecord(t0, f"error: {err}", False, 0, time.perf_counter() - wall0, time.process_time() - cpu0, 0.0, float("nan")))
            return
        init = shifted(self.current.plan, t0 - self.current.t0_s)
        ipopt = replace(IpoptOptions(), max_iter=self.settings.max_iter)
        sol = solve(window, replace(self.grid, N=n_win), init=init, ipopt=ipopt)
        if sol.status == INTERRUPTED_STATUS:  # solve turned Ctrl-C into a status: stop the run
            raise KeyboardInterrupt
        accepted = sol.success
        if accepted:
            self.current = tvlqr(
                sol, self.weights, hmax_mT=self.hmax_mT, per_interval=self.per_interval, model=self.model,
                eps_um=self.eps_um, t0_s=t0, jacobians=self.jacobians,
            )
            self.k_start = k
        self.records.append(
            ReplanRecord(
                t_s=t0,
                status=sol.status,
                accepted=accepted,
                iterations=int(sol.stats.get("iterations", -1)),
                wall_s=time.perf_counter() - wall0,
                cpu_s=time.process_time() - cpu0,
                solve_wall_s=float(sol.stats.get("wall_time_s", float("nan"))),
                resim_error_um=float(sol.stats.get("resim_error_um", float("nan"))),
            )
        )

    def command(self, k: int, Z_meas: np.ndarray) -> tuple[np.ndarray, bool]:
        """The field on interval k (body frame of the current plan, mT) and saturation flag."""
        if k % self.replan_every == 0 and (k > 0 or self.settings.replan_at_start):
            self._replan(k, np.asarray(Z_meas, dtype=float))
        j = k - self.k_start
        if j >= self.current.grid.n:  # the window ran out (re-plans failed): back to the plan
            self.current, self.k_start, j = self.nominal, 0, k
        return self.current.command(j, Z_meas)

    def theta_ref(self, t_clock_s: np.ndarray) -> np.ndarray:
        """Heading of the current reference (rad) at execution-clock times."""
        return self.current.theta_ref(t_clock_s)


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
    "DiscreteLinearisation",
    "FeedbackGrid",
    "LqrWeights",
    "MpcController",
    "MpcSettings",
    "OpenLoopController",
    "ReplanRecord",
    "Tvlqr",
    "TvlqrController",
    "control_grid",
    "discretise",
    "expm_batch",
    "feedback_grid",
    "growth_rate_per_tau",
    "lab_jacobians",
    "resimulated_plan",
    "riccati",
    "saturate",
    "shifted",
    "tvlqr",
]
