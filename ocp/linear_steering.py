"""Minimum-energy steering of the linearised swimmer at rest, and its check on the nonlinear
model. (The linearisation itself, A, B and the Kalman rank rule, is :mod:`models.linearize`;
the controllability study built on both is :mod:`ocp.controllability`.)

Everything is built on :func:`models.linearize.linearise` (CasADi Jacobians of the one
model at the equilibrium O = (0, 0, 0, rest angles), H = 0); A and B are never derived
here. Inside, quantities are nondimensional (ℓ, τ, H₀; see :mod:`models.units`); the
public functions take and return physical units unless their name ends in ``_nd``:
positions in μm, times in s, fields in mT (body frame: H∥, H⊥), energies ∫|H|² dt in
mT²·s, Gramians in μm²/(mT²·s).

The steering problem (from rest, horizon T, N intervals of length h = T/N, field
constant on each interval, "zero-order hold"):

    minimise    Σ_k |H_k|² h
    subject to  x_{k+1} = Ad x_k + Bd H_k,  x_0 = 0,  Π₂ x_N = δp,  (optionally |H_k| ≤ Hmax)

with the exact discretisation expm([[A, B], [0, 0]] h) = [[Ad, Bd], [0, I]]. Since
x_N = Σ_k Φ_k H_k with Φ_k = Ad^{N−1−k} Bd, the unconstrained optimum is
H_k = Φ_kᵀ Π₂ᵀ (h W)⁻¹ δp with the discrete Gramian

    W = (1/h) Π₂ (Σ_{k=0}^{N−1} Ad^{N−1−k} Bd Bdᵀ (Ad^{N−1−k})ᵀ) Π₂ᵀ,

and the least energy is δpᵀ W⁻¹ δp (the 1/h turns the sum of squares of the *values*
H_k into the energy Σ|H_k|² h). :func:`discrete_gramian` computes W by the Stein
recursion P ← Ad P Adᵀ + Bd Bdᵀ, a code path independent of the convex solver.

The Π₂ Kalman test (paper, Theorem 1; :func:`models.linearize.pi2_rank`) counts a singular
value of the column-normalised Π₂K as zero below KALMAN_RANK_RTOL·max(1, σ₁). For the Table
values σ₂ ≈ 0.128·|α0| for small α0, computed accurately down to |α0| ~ 1e-12, while at
α0 = 0 σ₂ is 0 (≈ 1e-17 when the rest frame is rotated, so the zero is not structural):
with rtol = 1e-9, |α0| below ≈ 8e-9 rad is declared uncontrollable. The same tolerance
decides the rank of the discrete Gramian (ratio of its singular values) before any steering
problem is solved: an unreachable target is an :class:`UnreachableTargetError`.

The convex problem is solved for the unit target δp/|δp| (and Hmax/|δp|) and scaled
back: the problem is positively homogeneous in (δp, Hmax), and the solver's absolute
tolerances then act on O(1) numbers whatever the size of δp.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import cvxpy as cp
import numpy as np
import scipy.linalg

from models.linearize import KALMAN_RANK_RTOL, Linearisation, linearise
from models.params import SwimmerParams
from models.swimmer import SwimmerModel, as_model
from ocp.interrupts import check_stop
from ocp.solution import D_along, Solution
from ocp.verdict import resimulate_fields_nd

SOLVER: str = "CLARABEL"
"""The conic solver behind cvxpy."""
SOLVER_TOL: float = 1e-10
"""Clarabel's feasibility and (absolute and relative) duality-gap tolerances, on the
unit-target problem (nondimensional, entries O(1)); the default 1e-8 would leave the
dynamics residual at the edge of the 1e-8 required of the result."""
SOLVER_MAX_ITER: int = 200
"""Clarabel iteration limit (it converges in 10–30 on these problems)."""
REACH_RTOL: float = KALMAN_RANK_RTOL
"""A target counts as having a component along an unreachable direction when that
component exceeds this fraction of |δp| (the same scale as the rank decision)."""


class UnreachableTargetError(ValueError):
    """The target has a component along a direction the linearised swimmer cannot reach."""


# ---------------------------------------------------------------------------------------
# discretisation and Gramians
# ---------------------------------------------------------------------------------------
def zoh(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation over a step h (same time unit as A):
    expm([[A, B], [0, 0]] h) = [[Ad, Bd], [0, I]]."""
    if not (h > 0 and math.isfinite(h)):
        raise ValueError(f"h must be a positive finite step, got {h!r}")
    n, m = B.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = A
    aug[:n, n:] = B
    E = scipy.linalg.expm(aug * h)
    return E[:n, :n], E[:n, n:]


def discrete_gramian_nd(A: np.ndarray, B: np.ndarray, T: float, N: int) -> np.ndarray:
    """W = (1/h) Π₂ Σ_k Ad^{N−1−k} Bd Bdᵀ (Ad^{N−1−k})ᵀ Π₂ᵀ, h = T/N (nondimensional,
    ℓ²/(H₀²τ)), by the Stein recursion P_{j+1} = Ad P_j Adᵀ + Bd Bdᵀ, P_0 = 0."""
    h = T / N
    Ad, Bd = zoh(A, B, h)
    P = np.zeros_like(A)
    BBt = Bd @ Bd.T
    for _ in range(N):
        P = Ad @ P @ Ad.T + BBt
    return P[:2, :2] / h


def continuous_gramian_nd(A: np.ndarray, B: np.ndarray, T: float) -> np.ndarray:
    """Π₂ ∫₀ᵀ e^{As} B Bᵀ e^{Aᵀs} ds Π₂ᵀ, the N → ∞ limit of :func:`discrete_gramian_nd`
    (nondimensional). Van Loan's expm([[−A, BBᵀ], [0, Aᵀ]] t) on a short t = T/2^k (where
    e^{−At} cannot overflow), then doubling: W(2t) = W(t) + e^{At} W(t) e^{Aᵀt}."""
    if not (T > 0 and math.isfinite(T)):
        raise ValueError(f"T must be a positive finite time, got {T!r}")
    n = A.shape[0]
    rate = max(float(np.max(np.abs(np.linalg.eigvals(A)))), 1.0)
    k = max(0, math.ceil(math.log2(T * rate)))
    t = T / 2**k
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = B @ B.T
    M[n:, n:] = A.T
    E = scipy.linalg.expm(M * t)
    W = E[n:, n:].T @ E[:n, n:]
    Phi = E[n:, n:].T  # e^{At}
    for _ in range(k):
        W = W + Phi @ W @ Phi.T
        Phi = Phi @ Phi
    return 0.5 * (W + W.T)[:2, :2]


def gramian_energy_nd(W: np.ndarray, target: np.ndarray) -> float:
    """δpᵀ W⁻¹ δp (nondimensional); W⁺ when W is singular and δp lies in its range.

    Eigenvalues of W are squared singular values of the reachability map, hence the
    squared rank tolerance for "zero"."""
    w, V = np.linalg.eigh(0.5 * (W + W.T))
    c = V.T @ target
    keep = w > KALMAN_RANK_RTOL**2 * w.max()
    return float(np.sum(c[keep] ** 2 / w[keep]))


def _check_horizon(T_s: float, N: int) -> None:
    if isinstance(T_s, bool) or not isinstance(T_s, (int, float, np.integer, np.floating)) or not (
        math.isfinite(T_s) and T_s > 0
    ):
        raise ValueError(f"T_s must be a positive finite time in s, got {T_s!r}")
    if isinstance(N, bool) or not isinstance(N, (int, np.integer)) or N < 1:
        raise ValueError(f"N must be a positive integer, got {N!r}")


def _check_target(target_um: Any) -> np.ndarray:
    try:
        tgt = np.asarray(target_um, dtype=float).ravel()
    except (TypeError, ValueError):
        raise ValueError(f"target_um must be 2 numbers (μm), got {target_um!r}") from None
    if tgt.shape != (2,) or not np.all(np.isfinite(tgt)):
        raise ValueError(f"target_um must be 2 finite numbers (μm), got {target_um!r}")
    if not np.any(tgt):
        raise ValueError("target_um must be nonzero: from rest, δp = 0 is reached by H = 0")
    return tgt


def gramian(swimmer: SwimmerParams | SwimmerModel | Linearisation, T_s: float, N: int) -> np.ndarray:
    """The discrete Gramian W in μm²/(mT²·s) (least energy to reach δp: δpᵀ W⁻¹ δp in mT²·s)."""
    _check_horizon(T_s, N)
    lin = swimmer if isinstance(swimmer, Linearisation) else linearise(swimmer)
    sc = lin.params.scales
    W = discrete_gramian_nd(lin.A, lin.B, T_s / sc.time_s, int(N))
    return W * sc.length_um**2 / sc.energy_mT2_s


def reachable_ellipse_um(W_um2_per_mT2_s: np.ndarray, energy_mT2_s: float = 1.0, n_points: int = 200) -> np.ndarray:
    """Boundary (n_points, 2) in μm of {δp : δpᵀ W⁻¹ δp ≤ energy}: √energy · W^{1/2} · unit circle."""
    if not (energy_mT2_s > 0 and math.isfinite(energy_mT2_s)):
        raise ValueError(f"energy_mT2_s must be positive, got {energy_mT2_s!r}")
    w, V = np.linalg.eigh(0.5 * (W_um2_per_mT2_s + W_um2_per_mT2_s.T))
    phi = np.linspace(0.0, 2.0 * math.pi, n_points)
    circle = np.vstack([np.cos(phi), np.sin(phi)])
    return (V @ np.diag(np.sqrt(np.clip(w, 0.0, None) * energy_mT2_s)) @ circle).T


# ---------------------------------------------------------------------------------------
# minimum-energy steering
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SteeringResult:
    """Minimum-energy steering of the linearised swimmer from rest.

    Attributes:
        status: "optimal", "infeasible" (e.g. |H| ≤ Hmax too tight) or "solver_error".
        success: True when the convex solver found the optimum.
        message: what happened, in words.
        target_um: δp (μm), lab frame (the swimmer at rest lies along +x).
        T_s, N, Hmax_mT: horizon (s), number of field intervals, field bound (mT) or None.
        t_s: (N+1,) interval ends (s).
        H_mT: (N, 2) body-frame field (H∥, H⊥) in mT, constant on [t_k, t_{k+1}); NaN on failure.
        x_nd: (N+1, n+2) linear state deviations from rest, nondimensional (ℓ, rad).
        H_nd: (N, 2) the field in H₀.
        energy_mT2_s: Σ|H_k|² h of the returned field (mT²·s).
        gramian_energy_mT2_s: δpᵀ W⁻¹ δp without the field bound (second code path).
        dynamics_residual: max_k |x_{k+1} − Ad x_k − Bd H_k|∞ / |δp| (both in ℓ).
        terminal_residual: |Π₂ x_N − δp| / |δp|.
        solve_time_s: wall time of the convex solve; solver_iterations: Clarabel's count.
    """

    status: str
    success: bool
    message: str
    target_um: np.ndarray
    T_s: float
    N: int
    Hmax_mT: float | None
    t_s: np.ndarray
    H_mT: np.ndarray
    x_nd: np.ndarray
    H_nd: np.ndarray
    energy_mT2_s: float
    gramian_energy_mT2_s: float
    dynamics_residual: float = float("nan")
    terminal_residual: float = float("nan")
    solve_time_s: float = float("nan")
    solver_iterations: int = -1
    stats: dict[str, Any] = field(default_factory=dict)

    @property
    def max_field_mT(self) -> float:
        """max_k |H_k| (mT)."""
        return float(np.max(np.linalg.norm(self.H_mT, axis=1)))


def _unreachable_check(lin: Linearisation, W_nd: np.ndarray, unit: np.ndarray, target_um: np.ndarray, T_s: float, N: int) -> None:
    """Raise :class:`UnreachableTargetError` when ``unit`` leaves the reachable subspace."""
    w, V = np.linalg.eigh(0.5 * (W_nd + W_nd.T))
    ratio = math.sqrt(max(w[0], 0.0) / w[1]) if w[1] > 0 else 0.0
    if ratio > KALMAN_RANK_RTOL:
        return
    v = V[:, 0]
    comp = float(v @ unit)
    if abs(comp) <= REACH_RTOL:
        return
    alpha0 = lin.params.rest_angles_rad[-1]
    along_axis = abs(v[0]) > abs(v[1])
    where = "along the swimmer's axis (+x at rest)" if along_axis else f"along ({v[0]:.3g}, {v[1]:.3g})"
    head = (
        f"target_um={tuple(float(t) for t in target_um)} is not reachable by the linearised swimmer "
        f"(rest angles {lin.params.rest_angles_rad} rad, alpha0={alpha0:g}): its component "
        f"{comp * float(np.linalg.norm(target_um)):.3g} μm {where} "
    )
    gram = f"discrete Gramian (T={T_s:g} s, N={N}) singular-value ratio {ratio:.2e} <= {KALMAN_RANK_RTOL:g}"
    if lin.pi2_rank < 2:
        raise UnreachableTargetError(
            head + "cannot be reached in any time. "
            f"Pi_2 Kalman rank is {lin.pi2_rank} < 2 (singular values {lin.pi2_singular_values}); {gram}. "
            "For alpha0 = 0 the first row of the Kalman matrix is zero (paper, Remark after Theorem 3); "
            "use a bent swimmer (alpha0 != 0) or a target across the axis."
        )
    raise UnreachableTargetError(
        head + f"cannot be reached with N={N} constant-field intervals although the Pi_2 Kalman rank is 2: "
        f"{gram}; use more intervals."
    )


@dataclass(frozen=True)
class _Setup:
    """A checked steering problem, discretised: the linearisation, the step and its ZOH
    matrices, the discrete Gramian, the target (μm, and in ℓ with its norm and direction)."""

    lin: Linearisation
    T_s: float
    N: int
    h: float
    Ad: np.ndarray
    Bd: np.ndarray
    W_nd: np.ndarray
    target_um: np.ndarray
    target_nd: np.ndarray
    scale: float

    @property
    def unit(self) -> np.ndarray:
        """δp/|δp| (nondimensional): the problem is solved for it and scaled back."""
        return self.target_nd / self.scale


def _setup(swimmer: SwimmerParams | SwimmerModel | Linearisation, target_um: Any, T_s: float, N: int) -> _Setup:
    """Check the arguments, discretise, and reject an unreachable target before any solve."""
    _check_horizon(T_s, N)
    N = int(N)
    tgt = _check_target(target_um)
    lin = swimmer if isinstance(swimmer, Linearisation) else linearise(swimmer)
    sc = lin.params.scales
    T = T_s / sc.time_s
    h = T / N
    Ad, Bd = zoh(lin.A, lin.B, h)
    W_nd = discrete_gramian_nd(lin.A, lin.B, T, N)
    tgt_nd = tgt / sc.length_um
    setup = _Setup(lin, float(T_s), N, h, Ad, Bd, W_nd, tgt, tgt_nd, float(np.linalg.norm(tgt_nd)))
    _unreachable_check(lin, W_nd, setup.unit, tgt, T_s, N)
    return setup


def _dynamics(st: _Setup, X: cp.Variable, U: cp.Variable) -> list[Any]:
    """From rest, the exact ZOH steps, the unit target at the end."""
    return [X[0] == 0, X[1:] == X[:-1] @ st.Ad.T + U @ st.Bd.T, X[st.N, :2] == st.unit]


def _solve_qp(st: _Setup, hmax_unit: float | None) -> tuple[str, str, float, int, cp.Variable, cp.Variable, cp.Problem]:
    """The convex problem on the unit target (cvxpy, Clarabel): its status, the solver's
    error text, wall time (s), iterations and the variables."""
    X = cp.Variable((st.N + 1, st.lin.nx))
    U = cp.Variable((st.N, 2))
    cons = _dynamics(st, X, U)
    if hmax_unit is not None:
        cons.append(cp.norm(U, 2, axis=1) <= hmax_unit)
    prob = cp.Problem(cp.Minimize(st.h * cp.sum_squares(U)), cons)
    t0 = time.perf_counter()
    try:
        prob.solve(solver=SOLVER, tol_feas=SOLVER_TOL, tol_gap_abs=SOLVER_TOL, tol_gap_rel=SOLVER_TOL, max_iter=SOLVER_MAX_ITER)
        raw, err = str(prob.status), ""
    except cp.error.SolverError as exc:
        raw, err = "solver_error", str(exc)
    wall = time.perf_counter() - t0
    iters = int(prob.solver_stats.num_iters) if prob.solver_stats and prob.solver_stats.num_iters is not None else -1
    return raw, err, wall, iters, X, U, prob


def _failure(st: _Setup, raw: str, err: str, Hmax_mT: float | None, peak_free_mT: float, common: dict[str, Any]) -> SteeringResult:
    """The result of a steering problem the solver did not solve: "infeasible" or "solver_error"."""
    nan_H = np.full((st.N, 2), np.nan)
    nan_x = np.full((st.N + 1, st.lin.nx), np.nan)
    if raw in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
        if Hmax_mT is not None:
            msg = (
                f"no field with |H| <= Hmax_mT={Hmax_mT:g} mT reaches target_um={tuple(float(v) for v in st.target_um)} "
                f"in T={st.T_s:g} s (N={st.N}); the unbounded optimum peaks at {peak_free_mT:.4g} mT (solver status {raw})"
            )
        else:
            msg = f"the solver reports the steering problem infeasible (status {raw}) although the Gramian is regular"
        return SteeringResult("infeasible", False, msg, H_mT=nan_H, x_nd=nan_x, H_nd=nan_H, energy_mT2_s=float("nan"), **common)
    msg = f"convex solve failed: status {raw}{': ' + err if err else ''}"
    return SteeringResult("solver_error", False, msg, H_mT=nan_H, x_nd=nan_x, H_nd=nan_H, energy_mT2_s=float("nan"), **common)


def steer_min_energy(
    swimmer: SwimmerParams | SwimmerModel | Linearisation,
    target_um: Any,
    T_s: float,
    N: int,
    Hmax_mT: float | None = None,
) -> SteeringResult:
    """Least-energy piecewise-constant field moving the linearised (x, y) from rest by δp.

    Args:
        swimmer: the swimmer (or its :class:`models.linearize.Linearisation`).
        target_um: δp = (x, y) in μm, lab frame; the swimmer starts at rest at the origin along +x.
        T_s: horizon in s. N: number of equal field intervals.
        Hmax_mT: optional bound |H_k| ≤ Hmax (mT), a second-order cone per interval.

    Returns:
        A :class:`SteeringResult`; an infeasible bound or a solver failure is reported in it.

    Raises:
        UnreachableTargetError: when the Gramian is singular and δp has a component along
            its null direction (α0 = 0: the swimmer's axis), detected before any solve.
        ValueError: for bad arguments.
    """
    if Hmax_mT is not None and not (
        isinstance(Hmax_mT, (int, float, np.floating)) and math.isfinite(Hmax_mT) and Hmax_mT > 0
    ):
        raise ValueError(f"Hmax_mT must be a positive number (mT) or None, got {Hmax_mT!r}")
    st = _setup(swimmer, target_um, T_s, N)
    sc = st.lin.params.scales
    hmax_unit = None if Hmax_mT is None else float(Hmax_mT) / sc.field_mT / st.scale
    raw, err, wall, iters, X, U, prob = _solve_qp(st, hmax_unit)
    common = dict(
        target_um=st.target_um, T_s=st.T_s, N=st.N, Hmax_mT=None if Hmax_mT is None else float(Hmax_mT),
        t_s=np.linspace(0.0, T_s, st.N + 1), gramian_energy_mT2_s=gramian_energy_nd(st.W_nd, st.target_nd) * sc.energy_mT2_s,
        solve_time_s=wall, solver_iterations=iters,
    )
    peak_free = _unconstrained_peak_mT(st.Ad, st.Bd, st.W_nd, st.target_nd, st.h, st.N) * sc.field_mT
    if raw != cp.OPTIMAL or U.value is None:
        return _failure(st, raw, err, Hmax_mT, peak_free, common)
    H_nd = np.asarray(U.value) * st.scale
    x_nd = np.asarray(X.value) * st.scale
    energy = float(st.h * np.sum(H_nd**2)) * sc.energy_mT2_s
    dyn_res = float(np.max(np.abs(x_nd[1:] - x_nd[:-1] @ st.Ad.T - H_nd @ st.Bd.T))) / st.scale
    term_res = float(np.linalg.norm(x_nd[st.N, :2] - st.target_nd)) / st.scale
    bound = "" if Hmax_mT is None else f", |H| <= {Hmax_mT:g} mT"
    msg = f"optimal: energy {energy:.6g} mT^2 s, max |H| {np.max(np.linalg.norm(H_nd, axis=1)) * sc.field_mT:.4g} mT{bound}"
    return SteeringResult(
        "optimal", True, msg, H_mT=H_nd * sc.field_mT, x_nd=x_nd, H_nd=H_nd, energy_mT2_s=energy,
        dynamics_residual=dyn_res, terminal_residual=term_res,
        stats={"objective_unit": float(prob.value), "hmax_unit": hmax_unit, "unconstrained_peak_mT": peak_free},
        **common,
    )


def min_peak_field_mT(
    swimmer: SwimmerParams | SwimmerModel | Linearisation, target_um: Any, T_s: float, N: int
) -> float:
    """The least bound Hmax (mT) for which steering to δp in T on N intervals is feasible:
    min_H max_k |H_k| subject to the same linear dynamics (a second-order cone program),
    to about 1e-7 relative (see the comment at the solve)."""
    st = _setup(swimmer, target_um, T_s, N)
    X = cp.Variable((st.N + 1, st.lin.nx))
    U = cp.Variable((st.N, 2))
    peak = cp.Variable()
    prob = cp.Problem(cp.Minimize(peak), [*_dynamics(st, X, U), cp.norm(U, 2, axis=1) <= peak])
    with warnings.catch_warnings():
        # min-max problems are dual degenerate: Clarabel stalls near 1e-8 and says
        # "AlmostSolved" (optimal_inaccurate); the value is then good to ~1e-7 relative.
        warnings.simplefilter("ignore", UserWarning)
        prob.solve(solver=SOLVER, max_iter=SOLVER_MAX_ITER)
    if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or peak.value is None:
        raise RuntimeError(f"min-peak problem not solved: status {prob.status}")
    return float(peak.value) * st.scale * st.lin.params.scales.field_mT


def _unconstrained_peak_mT(Ad: np.ndarray, Bd: np.ndarray, W_nd: np.ndarray, tgt_nd: np.ndarray, h: float, N: int) -> float:
    """max_k |H_k| (units H₀) of the closed-form unconstrained optimum H_k = Φ_kᵀ Π₂ᵀ (hW)⁻¹ δp."""
    w, V = np.linalg.eigh(0.5 * (W_nd + W_nd.T))
    keep = w > KALMAN_RANK_RTOL**2 * w.max()
    lam = V[:, keep] @ ((V[:, keep].T @ tgt_nd) / w[keep]) / h
    peak = 0.0
    row = np.zeros((2, Ad.shape[0]))
    row[:, :2] = np.eye(2)
    # Π₂ Ad^{j}, j = N−1−k, built backwards from Π₂.
    for _ in range(N):
        Hk = (row @ Bd).T @ lam
        peak = max(peak, float(np.linalg.norm(Hk)))
        row = row @ Ad
    return peak


# ---------------------------------------------------------------------------------------
# the linear-optimal field on the nonlinear model
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class NonlinearCheck:
    """The linear-optimal field applied to the nonlinear model (CVODES).

    Attributes:
        steering: the linear solution applied.
        Z: (N+1, n+2) nonlinear states at t_s, physical (μm, rad).
        final_um: nonlinear end position (μm). error_um: |final − δp| (μm).
        success: the integration completed.
    """

    steering: SteeringResult
    Z: np.ndarray
    final_um: np.ndarray
    error_um: float
    success: bool
    message: str


def apply_to_nonlinear(model: SwimmerModel, steering: SteeringResult) -> NonlinearCheck:
    """Re-simulate the piecewise-constant body-frame field of ``steering`` from rest."""
    sc = model.params.scales
    if not steering.success:
        raise ValueError(f"steering has status {steering.status!r}: nothing to apply ({steering.message})")
    t_nd = steering.t_s / sc.time_s
    sim = resimulate_fields_nd(model, model.rest_state_nd, t_nd, steering.H_nd, frame="body", kind="pwc")
    Z = sim.Z.copy()
    Z[:, :2] *= sc.length_um
    final = Z[-1, :2]
    err = float(np.linalg.norm(final - steering.target_um)) if sim.success else float("nan")
    return NonlinearCheck(steering, Z, final, err, bool(sim.success), sim.message)


@dataclass(frozen=True)
class ErrorSweep:
    """Nonlinear end-point error of the linear-optimal field against |δp|.

    Attributes:
        direction: unit direction of δp (lab frame).
        magnitudes_um: |δp| (μm). errors_um: |p_nonlinear(T) − δp| (μm).
        energies_mT2_s: linear optimal energies. slope, intercept: least-squares fit of
            log10(error) = slope·log10(|δp|) + intercept (μm).
    """

    direction: np.ndarray
    magnitudes_um: np.ndarray
    errors_um: np.ndarray
    energies_mT2_s: np.ndarray
    slope: float
    intercept: float
    T_s: float
    N: int

    def summary(self) -> dict[str, Any]:
        """JSON-ready figures: direction, fitted slope and intercept, errors, the miss
        relative to |δp|, energies."""
        return {
            "direction": self.direction,
            "slope": self.slope,
            "intercept_log10_um": self.intercept,
            "errors_um": self.errors_um,
            "relative_miss": self.errors_um / self.magnitudes_um,
            "energies_mT2_s": self.energies_mT2_s,
        }


def fit_loglog_slope(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Least-squares slope and intercept of log10(y) against log10(x)."""
    lx, ly = np.log10(np.asarray(x, float)), np.log10(np.asarray(y, float))
    if lx.size < 2 or not (np.all(np.isfinite(lx)) and np.all(np.isfinite(ly))):
        raise ValueError("fit_loglog_slope needs at least 2 positive finite points")
    slope, intercept = np.polyfit(lx, ly, 1)
    return float(slope), float(intercept)


def error_sweep(
    swimmer: SwimmerParams | SwimmerModel,
    direction: Any,
    magnitudes_um: np.ndarray,
    T_s: float,
    N: int,
) -> ErrorSweep:
    """Steer to δp = m·direction for each magnitude m (μm), re-simulate, fit the log-log slope."""
    model = as_model(swimmer)
    lin = linearise(model)
    d = _check_target(direction)
    d = d / np.linalg.norm(d)
    mags = np.asarray(magnitudes_um, dtype=float).ravel()
    if mags.size < 2 or np.any(~np.isfinite(mags)) or np.any(mags <= 0):
        raise ValueError(f"magnitudes_um must be at least 2 positive numbers, got {magnitudes_um!r}")
    errs, ens = np.zeros(mags.size), np.zeros(mags.size)
    for i, m in enumerate(mags):
        check_stop("the error sweep")
        st = steer_min_energy(lin, m * d, T_s, N)
        if not st.success:
            raise RuntimeError(f"steering to |δp|={m:g} μm failed: {st.message}")
        chk = apply_to_nonlinear(model, st)
        check_stop("the error sweep")  # a re-simulation cut by a stop request is not a failure
        if not chk.success:
            raise RuntimeError(f"re-simulation at |δp|={m:g} μm failed: {chk.message}")
        errs[i], ens[i] = chk.error_um, st.energy_mT2_s
    slope, icpt = fit_loglog_slope(mags, errs)
    return ErrorSweep(d, mags, errs, ens, slope, icpt, float(T_s), int(N))


def linear_warm_start(
    swimmer: SwimmerParams | SwimmerModel,
    target_um: Any,
    T_s: float,
    N: int,
    Hmax_mT: float | None = None,
) -> Solution:
    """The linear-optimal field as a :class:`Solution` (method "linear", piecewise constant).

    Z is the nonlinear re-simulation of that field from rest (μm, rad) at the N+1 grid
    times; H (mT, body frame) has N+1 rows, the last repeating the final interval's value
    (it is not applied). ``stats`` holds the linear prediction and the nonlinear miss.
    """
    model = as_model(swimmer)
    st = steer_min_energy(linearise(model), target_um, T_s, N, Hmax_mT)
    if not st.success:
        raise ValueError(f"no linear warm start for target_um={tuple(float(v) for v in st.target_um)}: {st.message}")
    chk = apply_to_nonlinear(model, st)
    check_stop("the linear warm start")  # a re-simulation cut by a stop request is not a result
    H = np.vstack([st.H_mT, st.H_mT[-1:]])
    Z = chk.Z
    D = np.full(Z.shape[0], np.nan)
    ok = np.all(np.isfinite(Z), axis=1)
    if np.any(ok):
        D[ok] = D_along(model, Z[ok])
    stats = {
        "target_um": st.target_um,
        "final_position_um": chk.final_um,
        "final_error_um": chk.error_um,
        "gramian_energy_mT2_s": st.gramian_energy_mT2_s,
        "qp_status": st.status,
        "qp_solve_time_s": st.solve_time_s,
        "qp_iterations": st.solver_iterations,
        "T_s": st.T_s,
        "N": st.N,
        "Hmax_mT": st.Hmax_mT,
    }
    return Solution(
        method="linear",
        params=model.params,
        t=st.t_s.copy(),
        Z=Z,
        H=H,
        D=D,
        status="completed" if chk.success else "integrator_failed",
        success=bool(chk.success),
        control="piecewise_constant",
        p_ref=None,
        energy_mT2_s=st.energy_mT2_s,
        stats=stats,
    )


__all__ = [
    "SOLVER",
    "SteeringResult",
    "NonlinearCheck",
    "ErrorSweep",
    "UnreachableTargetError",
    "zoh",
    "discrete_gramian_nd",
    "continuous_gramian_nd",
    "gramian_energy_nd",
    "gramian",
    "reachable_ellipse_um",
    "steer_min_energy",
    "min_peak_field_mT",
    "apply_to_nonlinear",
    "error_sweep",
    "fit_loglog_slope",
    "linear_warm_start",
]
