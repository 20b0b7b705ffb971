"""The linearised swimmer at rest: Π₂ Kalman test, minimum-energy steering, nonlinear check.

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

The Π₂ Kalman test (paper, Theorem 1): rank of the first two rows of K = (B, AB, …, A⁴B).
The blocks A^k B scale like the relaxation rates (≈ 5–30 per τ) to the power k, so the
columns of K are normalised to unit length first and a singular value of Π₂K counts as
zero below KALMAN_RANK_RTOL·max(1, σ₁) (see :data:`models.linearize.KALMAN_RANK_RTOL`).
For the Table values σ₂ ≈ 0.128·|α0| for small α0, computed accurately down to
|α0| ~ 1e-12, while at α0 = 0 σ₂ is 0 (≈ 1e-17 when the rest frame is rotated, so the
zero is not structural): with rtol = 1e-9, |α0| below ≈ 8e-9 rad is declared
uncontrollable. The same tolerance decides the rank of the discrete Gramian (ratio of
its singular values) before any steering problem is solved.

The convex problem is solved for the unit target δp/|δp| (and Hmax/|δp|) and scaled
back: the problem is positively homogeneous in (δp, Hmax), and the solver's absolute
tolerances then act on O(1) numbers whatever the size of δp.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field, replace
from typing import Any

import cvxpy as cp
import numpy as np
import scipy.linalg

from models.linearize import KALMAN_RANK_RTOL, Linearisation, kalman_matrix, linearise, pi2_rank
from models.params import AlignedRestWarning, SwimmerParams
from models.simulate import simulate_nd
from models.swimmer import SwimmerModel, as_model, build_model
from ocp.solution import D_along, Solution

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
# the linearisation and the Kalman test
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class KalmanSweep:
    """The Π₂ Kalman test across rest angles α0 (last joint), rest angles otherwise fixed.

    Attributes:
        alpha0_rad: the rest angles tried (rad).
        singular_values: (n, 2) singular values of Π₂K on unit-normalised columns of K
            (dimensionless, see :data:`models.linearize.KALMAN_RANK_RTOL`).
        rank: (n,) the rank decided with ``rtol``.
        rtol: the relative tolerance used.
        sub_determinant: (n,) det of the 2×2 block (first two entries of the first
            columns of B and AB) used in the paper's proof, nondimensional (ℓ²/(τ³H₀²)).
    """

    alpha0_rad: np.ndarray
    singular_values: np.ndarray
    rank: np.ndarray
    rtol: float
    sub_determinant: np.ndarray


def _with_alpha0(base: SwimmerParams, alpha0: float) -> SwimmerParams:
    rests = (*base.rest_angles_rad[:-1], float(alpha0))
    with warnings.catch_warnings():
        # α0 = 0 is part of the sweep on purpose: its rank is the answer, not a warning.
        warnings.simplefilter("ignore", AlignedRestWarning)
        return replace(base, rest_angles_rad=rests)


def kalman_sweep(
    alpha0_rad: np.ndarray, base: SwimmerParams | None = None, rtol: float = KALMAN_RANK_RTOL
) -> KalmanSweep:
    """Π₂ rank and singular values at rest for each α0 (rad, in (−π, π)).

    ``base`` (default: the paper's Table) supplies everything but the last rest angle.
    """
    a0 = np.atleast_1d(np.asarray(alpha0_rad, dtype=float))
    bad = ~np.isfinite(a0) | (np.abs(a0) >= math.pi)
    if np.any(bad):
        raise ValueError(f"alpha0_rad must lie in (-pi, pi), got {a0[bad][0]!r}")
    if not (isinstance(rtol, float) and 0.0 < rtol < 1.0):
        raise ValueError(f"rtol must be a float in (0, 1), got {rtol!r}")
    base = SwimmerParams.paper() if base is None else base
    svs = np.zeros((a0.size, 2))
    ranks = np.zeros(a0.size, dtype=int)
    subdet = np.zeros(a0.size)
    for i, a in enumerate(a0):
        lin = linearise(build_model(_with_alpha0(base, a)))
        ranks[i], svs[i] = pi2_rank(kalman_matrix(lin.A, lin.B), rtol)
        AB = lin.A @ lin.B
        subdet[i] = lin.B[0, 0] * AB[1, 0] - lin.B[1, 0] * AB[0, 0]
    return KalmanSweep(a0, svs, ranks, rtol, subdet)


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
    _check_horizon(T_s, N)
    N = int(N)
    tgt = _check_target(target_um)
    if Hmax_mT is not None and not (
        isinstance(Hmax_mT, (int, float, np.floating)) and math.isfinite(Hmax_mT) and Hmax_mT > 0
    ):
        raise ValueError(f"Hmax_mT must be a positive number (mT) or None, got {Hmax_mT!r}")
    lin = swimmer if isinstance(swimmer, Linearisation) else linearise(swimmer)
    sc = lin.params.scales
    T = T_s / sc.time_s
    h = T / N
    Ad, Bd = zoh(lin.A, lin.B, h)
    W_nd = discrete_gramian_nd(lin.A, lin.B, T, N)
    tgt_nd = tgt / sc.length_um
    scale = float(np.linalg.norm(tgt_nd))
    unit = tgt_nd / scale
    _unreachable_check(lin, W_nd, unit, tgt, T_s, N)
    gram_energy = gramian_energy_nd(W_nd, tgt_nd) * sc.energy_mT2_s
    t_s = np.linspace(0.0, T_s, N + 1)

    nx = lin.nx
    X = cp.Variable((N + 1, nx))
    U = cp.Variable((N, 2))
    cons = [X[0] == 0, X[1:] == X[:-1] @ Ad.T + U @ Bd.T, X[N, :2] == unit]
    hmax_unit = None
    if Hmax_mT is not None:
        hmax_unit = float(Hmax_mT) / sc.field_mT / scale
        cons.append(cp.norm(U, 2, axis=1) <= hmax_unit)
    prob = cp.Problem(cp.Minimize(h * cp.sum_squares(U)), cons)
    t0 = time.perf_counter()
    try:
        prob.solve(
            solver=SOLVER,
            tol_feas=SOLVER_TOL,
            tol_gap_abs=SOLVER_TOL,
            tol_gap_rel=SOLVER_TOL,
            max_iter=SOLVER_MAX_ITER,
        )
        raw = str(prob.status)
        err = ""
    except cp.error.SolverError as exc:
        raw, err = "solver_error", str(exc)
    wall = time.perf_counter() - t0
    iters = int(prob.solver_stats.num_iters) if prob.solver_stats and prob.solver_stats.num_iters is not None else -1
    nan_H = np.full((N, 2), np.nan)
    nan_x = np.full((N + 1, nx), np.nan)
    common = dict(
        target_um=tgt, T_s=float(T_s), N=N, Hmax_mT=None if Hmax_mT is None else float(Hmax_mT), t_s=t_s,
        gramian_energy_mT2_s=gram_energy, solve_time_s=wall, solver_iterations=iters,
    )
    peak_free = _unconstrained_peak_mT(Ad, Bd, W_nd, tgt_nd, h, N) * sc.field_mT
    if raw in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
        if Hmax_mT is not None:
            msg = (
                f"no field with |H| <= Hmax_mT={Hmax_mT:g} mT reaches target_um={tuple(float(v) for v in tgt)} in T={T_s:g} s "
                f"(N={N}); the unbounded optimum peaks at {peak_free:.4g} mT (solver status {raw})"
            )
        else:
            msg = f"the solver reports the steering problem infeasible (status {raw}) although the Gramian is regular"
        return SteeringResult("infeasible", False, msg, H_mT=nan_H, x_nd=nan_x, H_nd=nan_H,
                              energy_mT2_s=float("nan"), **common)
    if raw not in (cp.OPTIMAL,) or U.value is None:
        msg = f"convex solve failed: status {raw}{': ' + err if err else ''}"
        return SteeringResult("solver_error", False, msg, H_mT=nan_H, x_nd=nan_x, H_nd=nan_H,
                              energy_mT2_s=float("nan"), **common)
    H_nd = np.asarray(U.value) * scale
    x_nd = np.asarray(X.value) * scale
    energy = float(h * np.sum(H_nd**2)) * sc.energy_mT2_s
    dyn_res = float(np.max(np.abs(x_nd[1:] - x_nd[:-1] @ Ad.T - H_nd @ Bd.T))) / scale
    term_res = float(np.linalg.norm(x_nd[N, :2] - tgt_nd)) / scale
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
    _check_horizon(T_s, N)
    N = int(N)
    tgt = _check_target(target_um)
    lin = swimmer if isinstance(swimmer, Linearisation) else linearise(swimmer)
    sc = lin.params.scales
    h = T_s / sc.time_s / N
    Ad, Bd = zoh(lin.A, lin.B, h)
    W_nd = discrete_gramian_nd(lin.A, lin.B, T_s / sc.time_s, N)
    tgt_nd = tgt / sc.length_um
    scale = float(np.linalg.norm(tgt_nd))
    _unreachable_check(lin, W_nd, tgt_nd / scale, tgt, T_s, N)
    X = cp.Variable((N + 1, lin.nx))
    U = cp.Variable((N, 2))
    peak = cp.Variable()
    cons = [X[0] == 0, X[1:] == X[:-1] @ Ad.T + U @ Bd.T, X[N, :2] == tgt_nd / scale, cp.norm(U, 2, axis=1) <= peak]
    prob = cp.Problem(cp.Minimize(peak), cons)
    with warnings.catch_warnings():
        # min-max problems are dual degenerate: Clarabel stalls near 1e-8 and says
        # "AlmostSolved" (optimal_inaccurate); the value is then good to ~1e-7 relative.
        warnings.simplefilter("ignore", UserWarning)
        prob.solve(solver=SOLVER, max_iter=SOLVER_MAX_ITER)
    if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or peak.value is None:
        raise RuntimeError(f"min-peak problem not solved: status {prob.status}")
    return float(peak.value) * scale * sc.field_mT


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
    sim = simulate_nd(model, model.rest_state_nd, t_nd, steering.H_nd, frame="body", kind="pwc")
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
        st = steer_min_energy(lin, m * d, T_s, N)
        if not st.success:
            raise RuntimeError(f"steering to |δp|={m:g} μm failed: {st.message}")
        chk = apply_to_nonlinear(model, st)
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
    "KalmanSweep",
    "SteeringResult",
    "NonlinearCheck",
    "ErrorSweep",
    "UnreachableTargetError",
    "kalman_sweep",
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
