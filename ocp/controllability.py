"""Local controllability at rest, numerically: the figures of ``python -m scenarios
controllability`` (the command only chooses the settings, draws and writes them).

* the Π₂ Kalman test across the rest angle α0 (:func:`kalman_sweep`), the zeros of the
  paper's 2×2 sub-determinant (:func:`subdeterminant_zeros`) and a summary table;
* the structure of the full linearisation at rest (:func:`rest_structure`): how many of the
  five states a field can move, and the static gain of (x, y, θ) once the shape has relaxed;
* minimum energies against the target and the horizon, the field-bound example, and the
  convergence of the zero-order-hold energy to the continuous one (:func:`energy_table`,
  :func:`field_bound_example`, :func:`continuous_limit`);
* the reachable sets for a given energy, Gramian ellipses (:func:`reachable_set`,
  :func:`continuous_semi_axes_um`, :func:`horizon_semi_axes`);
* the point-to-point optimal control of the nonlinear model from the rest, cascade and
  linear-optimal starts, and its energy against the linear one as |δp| → 0
  (:func:`point_to_point_row`, :func:`energy_gap_row`, :func:`energy_gap_fit`).

Units as in :mod:`ocp.linear_steering`: μm, s, mT, mT²·s at the boundary; A and B (and the
Gramians with ``_nd``) nondimensional. The rank rule is :func:`models.linearize.scaled_rank`.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from models.linearize import KALMAN_RANK_RTOL, Linearisation, kalman_matrix, linearise, pi2_rank, scaled_rank
from models.params import AlignedRestWarning, SwimmerParams
from models.swimmer import build_model
from ocp import linear_steering as ls
from ocp.collocation import Grid
from ocp.interrupts import check_stop
from ocp.problem import Problem
from ocp.solution import Solution
from ocp.solver import solve


# ---- the Π₂ Kalman test across α0 -----------------------------------------------------------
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

    @property
    def nonzero(self) -> np.ndarray:
        """The entries with α0 ≠ 0 (the bent swimmers)."""
        return self.alpha0_rad != 0.0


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


def alpha0_grid(step_deg: float) -> np.ndarray:
    """Rest angles (rad) from −180° to 180° by ``step_deg`` (a divisor of 360), ends excluded."""
    n = int(round(360 / step_deg))
    return np.linspace(-math.pi, math.pi, n + 1)[1:-1]


def join_sweeps(parts: Sequence[KalmanSweep]) -> KalmanSweep:
    """Sweeps of consecutive pieces of a grid (one per call, for progress) as one sweep."""
    if not parts:
        raise ValueError("join_sweeps needs at least one sweep")
    return KalmanSweep(
        np.concatenate([p.alpha0_rad for p in parts]),
        np.vstack([p.singular_values for p in parts]),
        np.concatenate([p.rank for p in parts]),
        parts[0].rtol,
        np.concatenate([p.sub_determinant for p in parts]),
    )


def subdeterminant_zeros(sweep: KalmanSweep) -> list[dict[str, Any]]:
    """Zeros of the paper's sub-determinant away from α0 = 0 (linear interpolation between
    sweep points of opposite sign; there its proof's 2×2 block is singular), each with σ₂
    and the rank at the nearest sweep point."""
    alphas, nonzero = sweep.alpha0_rad, sweep.nonzero
    a_nz, s_nz = alphas[nonzero], sweep.sub_determinant[nonzero]
    roots = []
    for i in np.nonzero(np.sign(s_nz[:-1]) * np.sign(s_nz[1:]) < 0)[0]:
        if a_nz[i] < 0.0 < a_nz[i + 1]:
            continue  # the crossing at α0 = 0 itself
        a = a_nz[i] - s_nz[i] * (a_nz[i + 1] - a_nz[i]) / (s_nz[i + 1] - s_nz[i])
        j = int(np.argmin(np.abs(alphas - a)))
        roots.append({"alpha0_deg": float(np.degrees(a)), "sigma2_nearby": float(sweep.singular_values[j, 1]),
                      "rank_nearby": int(sweep.rank[j])})
    return roots


def kalman_summary(sweep: KalmanSweep, step_deg: float, table_deg: Iterable[float]) -> dict[str, Any]:
    """The sweep's figures: rank 2 for every bent swimmer, the straight one's rank and σ₂,
    the least σ₂ and where, the sub-determinant's zeros, and a table at the sweep points
    nearest to ``table_deg``."""
    sv, rank, nonzero = sweep.singular_values, sweep.rank, sweep.nonzero
    deg = np.degrees(sweep.alpha0_rad)
    zero = np.nonzero(~nonzero)[0]
    table = []
    for d in table_deg:
        i = int(np.argmin(np.abs(deg - d)))
        table.append({"alpha0_deg": float(deg[i]), "sigma1": sv[i, 0], "sigma2": sv[i, 1], "rank": int(rank[i])})
    return {
        "rtol": sweep.rtol,
        "alpha0_step_deg": step_deg,
        "n_alpha0": int(sweep.alpha0_rad.size),
        "rank2_for_all_nonzero_alpha0": bool(np.all(rank[nonzero] == 2)),
        "rank_at_alpha0_0": int(rank[~nonzero][0]) if zero.size else None,
        "sigma2_at_alpha0_0": float(sv[~nonzero, 1][0]) if zero.size else None,
        "min_sigma2_nonzero": float(sv[nonzero, 1].min()),
        "min_sigma2_nonzero_at_deg": float(deg[nonzero][np.argmin(sv[nonzero, 1])]),
        "paper_subdeterminant_zeros": subdeterminant_zeros(sweep),
        "table": table,
    }


# ---- the full linearisation at rest -----------------------------------------------------
def rest_structure(params: SwimmerParams) -> dict[str, Any]:
    """The full linearisation at rest: how many of the 5 states a field can move (the Kalman
    rank of all rows, :func:`models.linearize.scaled_rank`), and the static gain of (x, y, θ)
    under a constant field once the shape has relaxed (nondimensional)."""
    lin = linearise(params)
    rank, s = scaled_rank(kalman_matrix(lin.A, lin.B))
    # with A = [[0, C], [0, Q]], d/dt[(x, y, θ) − C Q⁻¹ α] = (B_top − C Q⁻¹ B_shape) H
    C, Q = lin.A[:3, 3:], lin.A[3:, 3:]
    gain = lin.B[:3] - C @ np.linalg.solve(Q, lin.B[3:])
    gs = np.linalg.svd(gain, compute_uv=False)
    return {
        "A_nd": lin.A,
        "B_nd": lin.B,
        "pi2_rank": lin.pi2_rank,
        "pi2_singular_values": lin.pi2_singular_values,
        "full_kalman_singular_values_scaled": s,
        "full_kalman_rank": rank,
        "static_gain_xy_theta_nd": gain,
        "static_gain_singular_values_nd": gs,
    }


# ---- minimum energies -------------------------------------------------------------------
def energy_table(lin: Linearisation, targets_um: Iterable[tuple[float, float]], horizons_tau: Iterable[float],
                 N: int) -> list[dict[str, Any]]:
    """Per horizon (τ) and target (μm): the QP's least energy on N intervals against the
    discrete Gramian's and the continuous one (mT²·s), peak field, residual, solve time."""
    sc = lin.params.scales
    rows = []
    targets = list(targets_um)
    for T_tau in horizons_tau:
        T_s = T_tau * sc.time_s
        Wc = ls.continuous_gramian_nd(lin.A, lin.B, T_tau)
        for tgt in targets:
            st = ls.steer_min_energy(lin, tgt, T_s, N)
            e_cont = ls.gramian_energy_nd(Wc, np.asarray(tgt) / sc.length_um) * sc.energy_mT2_s
            rows.append(
                {
                    "target_um": tgt,
                    "T_tau": T_tau,
                    "T_s": T_s,
                    "N": N,
                    "status": st.status,
                    "energy_mT2_s": st.energy_mT2_s,
                    "gramian_energy_mT2_s": st.gramian_energy_mT2_s,
                    "qp_vs_gramian_rel": st.energy_mT2_s / st.gramian_energy_mT2_s - 1.0,
                    "continuous_energy_mT2_s": e_cont,
                    "max_field_mT": st.max_field_mT,
                    "dynamics_residual": st.dynamics_residual,
                    "qp_solve_time_s": st.solve_time_s,
                }
            )
    return rows


def field_bound_example(lin: Linearisation, target_um: tuple[float, float], T_s: float, N: int,
                        fraction: float) -> dict[str, Any]:
    """The field bound: the least feasible bound, the QP under a bound ``fraction`` of the way
    from it to the free optimum's peak, and under 0.9 times the least bound (infeasible)."""
    free = ls.steer_min_energy(lin, target_um, T_s, N)
    hmin = ls.min_peak_field_mT(lin, target_um, T_s, N)
    hmax = hmin + fraction * (free.max_field_mT - hmin)
    bounded = ls.steer_min_energy(lin, target_um, T_s, N, Hmax_mT=hmax)
    tight = ls.steer_min_energy(lin, target_um, T_s, N, Hmax_mT=0.9 * hmin)
    return {
        "target_um": target_um,
        "T_s": T_s,
        "N": N,
        "free_energy_mT2_s": free.energy_mT2_s,
        "free_max_field_mT": free.max_field_mT,
        "least_feasible_Hmax_mT": hmin,
        "Hmax_mT": hmax,
        "bounded_status": bounded.status,
        "bounded_energy_mT2_s": bounded.energy_mT2_s,
        "bounded_max_field_mT": bounded.max_field_mT,
        "bounded_solver_iterations": bounded.solver_iterations,
        "below_least_bound_status": tight.status,
        "below_least_bound_message": tight.message,
    }


def continuous_limit(lin: Linearisation, target_um: tuple[float, float], T_tau: float,
                     Ns: Iterable[int]) -> dict[str, Any]:
    """The least energy on N intervals (discrete Gramian) against the continuous one for each
    N, its excess and the observed order of convergence between successive N."""
    sc = lin.params.scales
    tgt = np.asarray(target_um) / sc.length_um
    Wc = ls.continuous_gramian_nd(lin.A, lin.B, T_tau)
    e_c = ls.gramian_energy_nd(Wc, tgt) * sc.energy_mT2_s
    conv = []
    for N in Ns:
        Wd = ls.discrete_gramian_nd(lin.A, lin.B, T_tau, N)
        e_d = ls.gramian_energy_nd(Wd, tgt) * sc.energy_mT2_s
        conv.append({"N": N, "energy_mT2_s": e_d, "excess_over_continuous": e_d / e_c - 1.0})
    orders = [math.log2(a["excess_over_continuous"] / b["excess_over_continuous"]) for a, b in zip(conv, conv[1:])]
    return {"target_um": target_um, "T_s": T_tau * sc.time_s, "energy_mT2_s": e_c, "discrete": conv,
            "observed_orders": orders}


# ---- reachable sets ---------------------------------------------------------------------
@dataclass(frozen=True)
class ReachableSet:
    """{δp : δpᵀ W⁻¹ δp ≤ E} of the linearisation from rest in T on N intervals.

    Attributes:
        alpha0_rad: the swimmer's last rest angle. T_s, N, energy_mT2_s: horizon, intervals, E.
        W_um2_per_mT2_s: the discrete Gramian. boundary_um: (n, 2) points of the ellipse.
        semi_axes_um: (minor, major) semi-axes, √(E·eig W). major_axis_direction: unit vector.
    """

    alpha0_rad: float
    T_s: float
    N: int
    energy_mT2_s: float
    W_um2_per_mT2_s: np.ndarray
    boundary_um: np.ndarray
    semi_axes_um: np.ndarray
    major_axis_direction: np.ndarray

    def energy_to_reach_mT2_s(self, distance_um: float) -> float:
        """The energy whose set reaches ``distance_um`` along the cheapest direction (the set
        scales with √E, by linearity)."""
        return self.energy_mT2_s * (distance_um / self.semi_axes_um[1]) ** 2


def reachable_set(params: SwimmerParams, T_s: float, N: int, energy_mT2_s: float) -> ReachableSet:
    """The reachable set for ``energy_mT2_s`` (see :class:`ReachableSet`)."""
    W = ls.gramian(params, T_s, N)
    pts = ls.reachable_ellipse_um(W, energy_mT2_s)
    w, V = np.linalg.eigh(W)
    semi = np.sqrt(w * energy_mT2_s)
    return ReachableSet(params.rest_angles_rad[-1], T_s, N, energy_mT2_s, W, pts, semi, V[:, 1])


def continuous_semi_axes_um(lin: Linearisation, T_tau: np.ndarray, energy_mT2_s: float) -> np.ndarray:
    """(len(T_tau), 2) semi-axes (minor, major, μm) of the continuous-time reachable set for
    ``energy_mT2_s`` at each horizon (τ): the N → ∞ limit of :func:`reachable_set`."""
    sc = lin.params.scales
    cont = np.array([np.sqrt(np.linalg.eigvalsh(ls.continuous_gramian_nd(lin.A, lin.B, t))) for t in T_tau])
    return cont * (sc.length_um / math.sqrt(sc.energy_mT2_s) * math.sqrt(energy_mT2_s))


def horizon_semi_axes(params: SwimmerParams, T_tau: float, N: int, energy_mT2_s: float) -> dict[str, Any]:
    """At one horizon (τ): the semi-axes (μm) of the N-interval set and of the continuous one."""
    sc = params.scales
    Ts = T_tau * sc.time_s
    semi = np.sqrt(np.linalg.eigvalsh(ls.gramian(params, Ts, N)) * energy_mT2_s)
    lin = linearise(params)
    Wc = ls.continuous_gramian_nd(lin.A, lin.B, T_tau) * sc.length_um**2 / sc.energy_mT2_s
    return {
        "alpha0_rad": params.rest_angles_rad[-1],
        "T_s": Ts,
        "T_tau": T_tau,
        "N": N,
        "semi_axes_um": semi,
        "semi_axes_continuous_um": np.sqrt(np.linalg.eigvalsh(Wc) * energy_mT2_s),
    }


# ---- the nonlinear model: point-to-point optimal control ----------------------------------
def point_to_point_row(params: SwimmerParams, target_um: tuple[float, float], T_s: float, N: int, init: str,
                       guess: Solution | None = None) -> dict[str, Any]:
    """The point-to-point optimal control to ``target_um`` in ``T_s`` on N intervals from
    ``init`` ("rest", "cascade"; or the linear-optimal ``guess``, labelled ``init``): status,
    iterations, energy, re-simulated error, times; with a guess, its energy and miss too."""
    prob = Problem(params, None, T_s, mode="point", target_um=target_um)
    t0 = time.perf_counter()
    sol = solve(prob, Grid(N=N), init=guess if guess is not None else init)
    total = time.perf_counter() - t0
    check_stop("the point-to-point solves")  # an interrupted solve is not a row
    st = sol.stats
    row = {
        "target_um": target_um,
        "init": init,
        "status": sol.status,
        "iterations": st.get("iterations"),
        "coarse_iterations": st.get("init_iterations"),
        "energy_mT2_s": sol.energy_mT2_s,
        "resim_error_um": st.get("resim_error_um"),
        "ipopt_wall_time_s": st.get("wall_time_s"),
        "total_time_s": total,
    }
    if guess is not None:
        row["linear_energy_mT2_s"] = guess.energy_mT2_s
        row["linear_final_error_um"] = guess.stats["final_error_um"]
    return row


def energy_gap_row(params: SwimmerParams, target_um: tuple[float, float], T_s: float, N: int) -> dict[str, Any]:
    """The nonlinear point-to-point optimum (from the linear-optimal start) against the linear
    QP on the same field grid: both energies and their relative gap."""
    guess = ls.linear_warm_start(params, target_um, T_s, N)
    sol = solve(Problem(params, None, T_s, mode="point", target_um=target_um), Grid(N=N), init=guess)
    check_stop("the energy-gap solves")  # an interrupted solve is not a row
    return {
        "target_um": target_um,
        "magnitude_um": math.hypot(*target_um),
        "ocp_status": sol.status,
        "ocp_iterations": sol.stats.get("iterations"),
        "ocp_energy_mT2_s": sol.energy_mT2_s,
        "ocp_resim_error_um": sol.stats.get("resim_error_um"),
        "linear_energy_mT2_s": guess.energy_mT2_s,
        "relative_gap": sol.energy_mT2_s / guess.energy_mT2_s - 1.0,
    }


def energy_gap_fit(rows: Sequence[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray, float, float]:
    """|δp| (μm), |relative gap| and the log-log slope and intercept of the gap against |δp|."""
    mags = np.array([r["magnitude_um"] for r in rows])
    gaps = np.abs([r["relative_gap"] for r in rows])
    slope, icpt = ls.fit_loglog_slope(mags, gaps)
    return mags, gaps, slope, icpt


__all__ = [
    "KalmanSweep",
    "ReachableSet",
    "alpha0_grid",
    "continuous_limit",
    "continuous_semi_axes_um",
    "energy_gap_fit",
    "energy_gap_row",
    "energy_table",
    "field_bound_example",
    "horizon_semi_axes",
    "join_sweeps",
    "kalman_summary",
    "kalman_sweep",
    "point_to_point_row",
    "reachable_set",
    "rest_structure",
    "subdeterminant_zeros",
]
