"""Local partial controllability at rest, numerically: ``python -m scenarios controllability``.

Writes ``OUT/`` (``results/controllability/`` by default):

* ``kalman.png``: the two singular values of the scaled Π₂ Kalman matrix across α0 ∈ (−π, π),
  with the rank tolerance and the paper's 2×2 sub-determinant;
* ``reachable_sets.png``: the linearisation's reachable set for unit energy (1 mT²·s), the
  Gramian's ellipse, for a few α0 and horizons T;
* ``error_vs_target.png``: the end-point miss of the linear-optimal field on the nonlinear
  model against |δp|, log-log, with the fitted slopes;
* ``energy_gap_vs_target.png``: the point-to-point optimal energy (nonlinear model,
  ocp.solver) against the linear QP's on the same field grid, as |δp| → 0;
* ``linear_warm_start.csv``/``.json``: the linear-optimal field as a Solution;
* ``summary.json``: the figures behind every plot (slopes, energies, ranks, singular
  values, the warm-start comparison with the point-to-point optimal control, timings).
"""

from __future__ import annotations

import math
import time
from pathlib import Path as FsPath
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from models.linearize import KALMAN_RANK_RTOL, kalman_matrix, linearise
from models.params import SwimmerParams
from models.swimmer import build_model
from ocp import linear
from ocp.collocation import Grid
from ocp.files import atomic_write, atomic_write_text, to_json
from ocp.problem import Problem
from ocp.solver import solve
from scenarios.progress import progress as progress_bar

ALPHA0_RAD: float = math.pi / 4
"""Rest angle of the studied swimmer (rad), the project's default."""
HORIZON_TAU: float = 10.0
"""Steering horizon in τ (≈ 0.15 ms for the Table): many shape relaxation times."""
N_INTERVALS: int = 100
"""Field intervals of the linear steering (h = 0.1 τ, comparable to the relaxation times)."""
KALMAN_ALPHA0_STEP_DEG: float = 1.0
"""Step of the α0 sweep of the Kalman test (degrees), 0 included."""
SWEEP_MIN_ELL: float = 1e-4
"""Smallest |δp| of the error sweep (units ℓ): the miss (~1e-8 ℓ) stays ≫ CVODES' ~1e-10 ℓ."""
SWEEP_MAX_ELL: float = 3e-2
"""Largest |δp| (units ℓ): the miss is then ~15–20 % of |δp|, the edge of the linear regime."""
SWEEP_POINTS: int = 10
"""Magnitudes in the error sweep."""
SWEEP_DIRECTIONS: tuple[tuple[float, float], ...] = ((1.0, 0.0), (0.0, 1.0), (1.0, 1.0))
"""Directions of δp (lab frame; the swimmer at rest lies along +x)."""
ENERGY_TARGETS_UM: tuple[tuple[float, float], ...] = ((0.1, 0.0), (0.0, 0.1), (0.1, 0.1), (0.1, -0.1), (1.0, 1.0))
"""Targets (μm) of the energy table."""
ENERGY_HORIZONS_TAU: tuple[float, ...] = (2.0, 10.0, 50.0)
"""Horizons (τ) of the energy table."""
ELLIPSE_ALPHA0_RAD: tuple[float, ...] = (math.pi / 8, math.pi / 4, math.pi / 2, 3 * math.pi / 4)
"""Rest angles of the reachable-set figure (left panel)."""
ELLIPSE_HORIZONS_TAU: tuple[float, ...] = (0.2, 1.0, 10.0, 100.0)
"""Horizons (τ) of the reachable-set figure (right panel)."""
UNIT_ENERGY_MT2_S: float = 1.0
"""Energy budget of the reachable sets (mT²·s)."""
HMAX_FRACTION: float = 0.5
"""The field bound of the constrained example, as a fraction between the least feasible
bound (0) and the unconstrained optimum's peak (1)."""
OCP_TARGETS_UM: tuple[tuple[float, float], ...] = ((0.1, 0.1), (1.0, 1.0))
"""Targets (μm) of the warm-start comparison: one in the linear regime, one beyond it."""
OCP_N: int = 50
"""Control intervals of the point-to-point optimal control (the linear guess uses the same)."""
LIMIT_TARGETS_UM: tuple[float, ...] = (0.3, 0.1, 0.03, 0.01, 0.003)
"""|δp|/√2 (μm) of targets (s, s) on which the nonlinear optimum is compared with the QP's."""
FIGURE_DPI: int = 110
"""Resolution of the PNG figures."""


def _save_figure(fig: Any, path: FsPath) -> None:
    """savefig atomically (ocp.files.atomic_write), then close the figure."""
    try:
        atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=FIGURE_DPI))
    finally:
        plt.close(fig)


# ---- parts ------------------------------------------------------------------------------
def _kalman(out: FsPath, progress: bool) -> dict[str, Any]:
    n = int(round(360 / KALMAN_ALPHA0_STEP_DEG))
    alphas = np.linspace(-math.pi, math.pi, n + 1)[1:-1]
    chunks = np.array_split(alphas, 20)
    parts = [linear.kalman_sweep(c) for c in progress_bar(chunks, len(chunks), "Kalman sweep", progress)]
    sv = np.vstack([p.singular_values for p in parts])
    rank = np.concatenate([p.rank for p in parts])
    subdet = np.concatenate([p.sub_determinant for p in parts])
    nonzero = alphas != 0.0
    deg = np.degrees(alphas)

    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    ax.semilogy(deg, sv[:, 0], label="σ₁ (scaled Π₂K)")
    ax.semilogy(deg[nonzero], sv[nonzero, 1], label="σ₂ (scaled Π₂K)")
    ax.semilogy(deg, np.abs(subdet) / np.abs(subdet).max(), ":", color="gray", label="|paper's 2×2 sub-det| (normalised)")
    ax.axhline(KALMAN_RANK_RTOL, color="k", lw=0.8, ls="--", label=f"rank tolerance {KALMAN_RANK_RTOL:g}·max(1, σ₁)")
    zero = np.nonzero(~nonzero)[0]
    if zero.size:
        ax.plot([0.0], [KALMAN_RANK_RTOL], "rv", ms=8, label=f"α0 = 0: σ₂ = {sv[zero[0], 1]:.1e}, rank {rank[zero[0]]}")
    ax.set_xlabel("α0 (deg)")
    ax.set_ylabel("singular value (columns of K normalised)")
    ax.set_title("Π₂ Kalman test at rest (Table values)")
    ax.set_ylim(1e-10, 2.0)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    _save_figure(fig, out / "kalman.png")

    # zeros of the paper's sub-determinant away from α0 = 0 (linear interpolation between
    # sweep points of opposite sign): there its proof's 2×2 block is singular
    a_nz, s_nz = alphas[nonzero], subdet[nonzero]
    roots = []
    for i in np.nonzero(np.sign(s_nz[:-1]) * np.sign(s_nz[1:]) < 0)[0]:
        if a_nz[i] < 0.0 < a_nz[i + 1]:
            continue  # the crossing at α0 = 0 itself
        a = a_nz[i] - s_nz[i] * (a_nz[i + 1] - a_nz[i]) / (s_nz[i + 1] - s_nz[i])
        j = int(np.argmin(np.abs(alphas - a)))
        roots.append({"alpha0_deg": float(np.degrees(a)), "sigma2_nearby": float(sv[j, 1]), "rank_nearby": int(rank[j])})
    pick = [-170.0, -120.0, -90.0, -45.0, -10.0, -1.0, 0.0, 1.0, 10.0, 45.0, 90.0, 120.0, 170.0]
    table = []
    for d in pick:
        i = int(np.argmin(np.abs(deg - d)))
        table.append({"alpha0_deg": float(deg[i]), "sigma1": sv[i, 0], "sigma2": sv[i, 1], "rank": int(rank[i])})
    return {
        "rtol": KALMAN_RANK_RTOL,
        "alpha0_step_deg": KALMAN_ALPHA0_STEP_DEG,
        "n_alpha0": int(alphas.size),
        "rank2_for_all_nonzero_alpha0": bool(np.all(rank[nonzero] == 2)),
        "rank_at_alpha0_0": int(rank[~nonzero][0]) if zero.size else None,
        "sigma2_at_alpha0_0": float(sv[~nonzero, 1][0]) if zero.size else None,
        "min_sigma2_nonzero": float(sv[nonzero, 1].min()),
        "min_sigma2_nonzero_at_deg": float(deg[nonzero][np.argmin(sv[nonzero, 1])]),
        "paper_subdeterminant_zeros": roots,
        "table": table,
    }


def _structure(params: SwimmerParams) -> dict[str, Any]:
    """The full linearisation at rest: how many of the 5 states a field can move."""
    lin = linearise(params)
    K = kalman_matrix(lin.A, lin.B)
    Kn = K / np.linalg.norm(K, axis=0)
    s = np.linalg.svd(Kn, compute_uv=False)
    rank = int(np.sum(s > KALMAN_RANK_RTOL * max(1.0, float(s[0]))))
    # static gain of (x, y, θ) under a constant field once the shape has relaxed: with
    # A = [[0, C], [0, Q]], d/dt[(x, y, θ) − C Q⁻¹ α] = (B_top − C Q⁻¹ B_shape) H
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


def _energies(params: SwimmerParams) -> dict[str, Any]:
    lin = linearise(params)
    sc = params.scales
    rows = []
    for T_tau in ENERGY_HORIZONS_TAU:
        T_s = T_tau * sc.time_s
        Wc = linear.continuous_gramian_nd(lin.A, lin.B, T_tau)
        for tgt in ENERGY_TARGETS_UM:
            st = linear.steer_min_energy(lin, tgt, T_s, N_INTERVALS)
            e_cont = linear.gramian_energy_nd(Wc, np.asarray(tgt) / sc.length_um) * sc.energy_mT2_s
            rows.append(
                {
                    "target_um": tgt,
                    "T_tau": T_tau,
                    "T_s": T_s,
                    "N": N_INTERVALS,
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
    # the field bound: least feasible bound, and a bound half-way to the free peak
    T_s = HORIZON_TAU * sc.time_s
    tgt = (0.1, 0.1)
    free = linear.steer_min_energy(lin, tgt, T_s, N_INTERVALS)
    hmin = linear.min_peak_field_mT(lin, tgt, T_s, N_INTERVALS)
    hmax = hmin + HMAX_FRACTION * (free.max_field_mT - hmin)
    bounded = linear.steer_min_energy(lin, tgt, T_s, N_INTERVALS, Hmax_mT=hmax)
    tight = linear.steer_min_energy(lin, tgt, T_s, N_INTERVALS, Hmax_mT=0.9 * hmin)
    # convergence of the discrete energy to the continuous one
    conv = []
    Wc = linear.continuous_gramian_nd(lin.A, lin.B, HORIZON_TAU)
    e_c = linear.gramian_energy_nd(Wc, np.asarray(tgt) / sc.length_um) * sc.energy_mT2_s
    for N in (25, 50, 100, 200, 400, 800):
        Wd = linear.discrete_gramian_nd(lin.A, lin.B, HORIZON_TAU, N)
        e_d = linear.gramian_energy_nd(Wd, np.asarray(tgt) / sc.length_um) * sc.energy_mT2_s
        conv.append({"N": N, "energy_mT2_s": e_d, "excess_over_continuous": e_d / e_c - 1.0})
    orders = [math.log2(a["excess_over_continuous"] / b["excess_over_continuous"]) for a, b in zip(conv, conv[1:])]
    return {
        "table": rows,
        "field_bound": {
            "target_um": tgt,
            "T_s": T_s,
            "N": N_INTERVALS,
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
        },
        "continuous_limit": {"target_um": tgt, "T_s": T_s, "energy_mT2_s": e_c, "discrete": conv, "observed_orders": orders},
    }


def _ellipses(out: FsPath, params: SwimmerParams) -> dict[str, Any]:
    sc = params.scales
    fig, axes = plt.subplots(1, 2, figsize=(11.5, 5))
    semi_axes: dict[str, Any] = {"energy_mT2_s": UNIT_ENERGY_MT2_S, "by_alpha0": [], "by_T": []}
    T_s = HORIZON_TAU * sc.time_s
    linear_limit_um = SWEEP_MAX_ELL * sc.length_um
    for a0 in ELLIPSE_ALPHA0_RAD:
        p = SwimmerParams.paper(a0)
        W = linear.gramian(p, T_s, N_INTERVALS)
        pts = linear.reachable_ellipse_um(W, UNIT_ENERGY_MT2_S)
        axes[0].plot(pts[:, 0], pts[:, 1], label=f"α0 = {math.degrees(a0):.1f}°")
        w, V = np.linalg.eigh(W)
        semi = np.sqrt(w * UNIT_ENERGY_MT2_S)
        semi_axes["by_alpha0"].append(
            {
                "alpha0_rad": a0,
                "T_s": T_s,
                "N": N_INTERVALS,
                "semi_axes_um": semi,
                "major_axis_direction": V[:, 1],
                "W_um2_per_mT2_s": W,
                # by linearity the set scales with √E: the energy that reaches the edge of
                # the linear regime along the cheapest direction
                "energy_for_major_semi_axis_at_linear_limit_mT2_s": UNIT_ENERGY_MT2_S * (linear_limit_um / semi[1]) ** 2,
            }
        )
    axes[0].set_title(f"reachable set for {UNIT_ENERGY_MT2_S:g} mT²·s, T = {HORIZON_TAU:g} τ, N = {N_INTERVALS}")
    axes[0].plot([0.0], [0.0], "k+")
    axes[0].set_aspect("equal", adjustable="datalim")
    axes[0].set_xlabel("δx (μm)  [swimmer at rest along +x]")
    axes[0].set_ylabel("δy (μm)")
    axes[0].grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    # semi-axes against T: continuous Gramian (any N) and the N-interval ZOH one
    lin = linearise(params)
    T_grid = np.logspace(-2, 2, 41)
    cont = np.array([np.sqrt(np.linalg.eigvalsh(linear.continuous_gramian_nd(lin.A, lin.B, t))) for t in T_grid])
    cont *= sc.length_um / math.sqrt(sc.energy_mT2_s) * math.sqrt(UNIT_ENERGY_MT2_S)
    axes[1].loglog(T_grid, cont[:, 1], "-", color="C0", label="major semi-axis, continuous")
    axes[1].loglog(T_grid, cont[:, 0], "-", color="C1", label="minor semi-axis, continuous")
    for T_tau in ELLIPSE_HORIZONS_TAU:
        Ts = T_tau * sc.time_s
        W = linear.gramian(params, Ts, N_INTERVALS)
        semi = np.sqrt(np.linalg.eigvalsh(W) * UNIT_ENERGY_MT2_S)
        axes[1].loglog([T_tau, T_tau], semi[::-1], "ks", mfc="none")
        Wc = linear.continuous_gramian_nd(lin.A, lin.B, T_tau) * sc.length_um**2 / sc.energy_mT2_s
        semi_axes["by_T"].append(
            {
                "alpha0_rad": params.rest_angles_rad[-1],
                "T_s": Ts,
                "T_tau": T_tau,
                "N": N_INTERVALS,
                "semi_axes_um": semi,
                "semi_axes_continuous_um": np.sqrt(np.linalg.eigvalsh(Wc) * UNIT_ENERGY_MT2_S),
            }
        )
    axes[1].plot([], [], "ks", mfc="none", label=f"ZOH, N = {N_INTERVALS}")
    axes[1].set_xlabel("T (τ)")
    axes[1].set_ylabel(f"semi-axis (μm) for {UNIT_ENERGY_MT2_S:g} mT²·s")
    axes[1].set_title(f"α0 = {math.degrees(params.rest_angles_rad[-1]):.0f}°: ellipse size against the horizon")
    axes[1].grid(alpha=0.3, which="both")
    axes[1].legend(fontsize=8)
    fig.suptitle(
        "Linearised reachable sets {δp : δpᵀW⁻¹δp ≤ E} (Gramian ellipses; size ∝ √E; "
        f"the linearisation holds for |δp| ≲ {linear_limit_um:g} μm)",
        fontsize=10,
    )
    fig.tight_layout()
    _save_figure(fig, out / "reachable_sets.png")
    return semi_axes


def _error_sweep(out: FsPath, params: SwimmerParams, progress: bool) -> dict[str, Any]:
    model = build_model(params)
    sc = params.scales
    mags = np.logspace(math.log10(SWEEP_MIN_ELL), math.log10(SWEEP_MAX_ELL), SWEEP_POINTS) * sc.length_um
    T_s = HORIZON_TAU * sc.time_s
    sweeps = []
    for d in progress_bar(SWEEP_DIRECTIONS, len(SWEEP_DIRECTIONS), "error sweep", progress):
        sweeps.append(linear.error_sweep(model, d, mags, T_s, N_INTERVALS))
    fig, ax = plt.subplots(figsize=(6.5, 5))
    for sw in sweeps:
        lbl = f"δp ∥ ({sw.direction[0]:.2f}, {sw.direction[1]:.2f}): slope {sw.slope:.3f}"
        (line,) = ax.loglog(sw.magnitudes_um, sw.errors_um, "o", label=lbl)
        ax.loglog(sw.magnitudes_um, 10 ** (sw.intercept + sw.slope * np.log10(sw.magnitudes_um)), "-", color=line.get_color(), lw=0.8)
    ref = sweeps[0].errors_um[0] * (mags / mags[0]) ** 2
    ax.loglog(mags, ref, "k:", label="slope 2")
    ax.set_xlabel("|δp| (μm)")
    ax.set_ylabel("|p_nonlinear(T) − δp| (μm)")
    ax.set_title(f"linear-optimal field on the nonlinear model\nT = {HORIZON_TAU:g} τ = {T_s * 1e6:.3g} μs, N = {N_INTERVALS}")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    _save_figure(fig, out / "error_vs_target.png")
    return {
        "T_s": T_s,
        "T_tau": HORIZON_TAU,
        "N": N_INTERVALS,
        "magnitudes_um": mags,
        "sweeps": [
            {
                "direction": sw.direction,
                "slope": sw.slope,
                "intercept_log10_um": sw.intercept,
                "errors_um": sw.errors_um,
                "relative_miss": sw.errors_um / sw.magnitudes_um,
                "energies_mT2_s": sw.energies_mT2_s,
            }
            for sw in sweeps
        ],
    }


def _warm_starts(out: FsPath, params: SwimmerParams, progress: bool) -> dict[str, Any]:
    sc = params.scales
    T_s = HORIZON_TAU * sc.time_s
    grid = Grid(N=OCP_N)
    rows = []
    jobs = [(tgt, init) for tgt in OCP_TARGETS_UM for init in ("rest", "linear", "cascade")]
    guesses: dict[tuple[float, float], Any] = {}
    for tgt, init in progress_bar(jobs, len(jobs), "point-to-point solves", progress):
        prob = Problem(params, None, T_s, mode="point", target_um=tgt)
        if init == "linear":
            if tgt not in guesses:
                guesses[tgt] = linear.linear_warm_start(params, tgt, T_s, OCP_N)
            guess: Any = guesses[tgt]
        else:
            guess = init
        t0 = time.perf_counter()
        sol = solve(prob, grid, init=guess)
        total = time.perf_counter() - t0
        st = sol.stats
        row = {
            "target_um": tgt,
            "init": init,
            "status": sol.status,
            "iterations": st.get("iterations"),
            "coarse_iterations": st.get("init_iterations"),
            "energy_mT2_s": sol.energy_mT2_s,
            "resim_error_um": st.get("resim_error_um"),
            "ipopt_wall_time_s": st.get("wall_time_s"),
            "total_time_s": total,
        }
        if init == "linear":
            g = guesses[tgt]
            row["linear_energy_mT2_s"] = g.energy_mT2_s
            row["linear_final_error_um"] = g.stats["final_error_um"]
        rows.append(row)
    first = guesses[OCP_TARGETS_UM[0]]
    first.save(out / "linear_warm_start")
    return {"T_s": T_s, "grid": {"N": grid.N, "degree": grid.degree, "scheme": grid.scheme, "elements": grid.elements}, "rows": rows}


def _energy_limit(out: FsPath, params: SwimmerParams, progress: bool) -> dict[str, Any]:
    """Point-to-point optimal energy against the linear QP's on the same field grid."""
    sc = params.scales
    T_s = HORIZON_TAU * sc.time_s
    grid = Grid(N=OCP_N)
    rows = []
    for s in progress_bar(LIMIT_TARGETS_UM, len(LIMIT_TARGETS_UM), "energy limit", progress):
        tgt = (s, s)
        guess = linear.linear_warm_start(params, tgt, T_s, OCP_N)
        sol = solve(Problem(params, None, T_s, mode="point", target_um=tgt), grid, init=guess)
        rows.append(
            {
                "target_um": tgt,
                "magnitude_um": math.hypot(s, s),
                "ocp_status": sol.status,
                "ocp_iterations": sol.stats.get("iterations"),
                "ocp_energy_mT2_s": sol.energy_mT2_s,
                "ocp_resim_error_um": sol.stats.get("resim_error_um"),
                "linear_energy_mT2_s": guess.energy_mT2_s,
                "relative_gap": sol.energy_mT2_s / guess.energy_mT2_s - 1.0,
            }
        )
    mags = np.array([r["magnitude_um"] for r in rows])
    gaps = np.abs([r["relative_gap"] for r in rows])
    slope, icpt = linear.fit_loglog_slope(mags, gaps)
    fig, ax = plt.subplots(figsize=(6, 4.5))
    ax.loglog(mags, gaps, "o", label=f"|E_ocp / E_linear − 1|, slope {slope:.2f}")
    ax.loglog(mags, 10 ** (icpt + slope * np.log10(mags)), "-", lw=0.8)
    ax.set_xlabel("|δp| (μm)")
    ax.set_ylabel("relative energy gap")
    ax.set_title(f"nonlinear optimum vs linear QP, same grid (N = {OCP_N}, T = {HORIZON_TAU:g} τ)", fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    _save_figure(fig, out / "energy_gap_vs_target.png")
    return {"T_s": T_s, "N": OCP_N, "rows": rows, "gap_slope": slope}


# ---- entry point ------------------------------------------------------------------------
def run(out_dir: FsPath, progress: bool = True) -> dict[str, Any]:
    """Compute everything, write ``out_dir`` (figures, summary.json, the warm start); return the summary."""
    out = FsPath(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    params = SwimmerParams.paper(ALPHA0_RAD)
    sc = params.scales
    timings: dict[str, float] = {}
    summary: dict[str, Any] = {
        "swimmer": params.to_dict(),
        "scales": {"length_um": sc.length_um, "time_s": sc.time_s, "field_mT": sc.field_mT, "energy_mT2_s": sc.energy_mT2_s},
        "horizon": {"T_tau": HORIZON_TAU, "T_s": HORIZON_TAU * sc.time_s, "N": N_INTERVALS},
        "solver": linear.SOLVER,
    }
    for name, part in (
        ("structure", lambda: _structure(params)),
        ("kalman", lambda: _kalman(out, progress)),
        ("energies", lambda: _energies(params)),
        ("reachable_sets", lambda: _ellipses(out, params)),
        ("error_sweep", lambda: _error_sweep(out, params, progress)),
    ):
        t0 = time.perf_counter()
        summary[name] = part()
        timings[name] = time.perf_counter() - t0
    t0 = time.perf_counter()
    summary["warm_start_comparison"] = _warm_starts(out, params, progress)
    timings["warm_start_comparison"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    summary["ocp_vs_linear_energy"] = _energy_limit(out, params, progress)
    timings["ocp_vs_linear_energy"] = time.perf_counter() - t0
    summary["timings_s"] = timings
    summary["files"] = sorted({p.name for p in out.iterdir() if not p.name.startswith(".")} | {"summary.json"})
    atomic_write_text(out / "summary.json", to_json(summary))
    return summary


__all__ = ["run"]
