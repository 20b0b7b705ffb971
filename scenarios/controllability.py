"""Local partial controllability at rest, numerically: ``python -m scenarios controllability``.

The study's settings are chosen here, the numbers computed by :mod:`ocp.controllability`
and :mod:`ocp.linear_steering`; this module draws and writes them into ``OUT/``
(``results/controllability/`` by default), a folder assembled aside and swapped in whole
(:func:`scenarios.staging.staged_run`; Ctrl-C keeps what was computed, marked "interrupted"):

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
from collections.abc import Callable
from pathlib import Path as FsPath
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from models.linearize import KALMAN_RANK_RTOL, linearise
from models.params import SwimmerParams
from models.swimmer import build_model
from ocp import controllability as study
from ocp import linear_steering
from ocp.collocation import Grid
from ocp.solution import Solution
from scenarios.figures import save_figure
from scenarios.progress import progress as progress_bar
from scenarios.staging import SUMMARY_FILE, StagedRun, staged_run

ALPHA0_RAD: float = math.pi / 4
"""Rest angle of the studied swimmer (rad), the project's default."""
HORIZON_TAU: float = 10.0
"""Steering horizon in τ (≈ 0.15 ms for the Table): many shape relaxation times."""
N_INTERVALS: int = 100
"""Field intervals of the linear steering (h = 0.1 τ, comparable to the relaxation times)."""
KALMAN_ALPHA0_STEP_DEG: float = 1.0
"""Step of the α0 sweep of the Kalman test (degrees), 0 included."""
KALMAN_CHUNKS: int = 20
"""Pieces the α0 sweep is computed in (one progress step each)."""
KALMAN_TABLE_DEG: tuple[float, ...] = (-170.0, -120.0, -90.0, -45.0, -10.0, -1.0, 0.0, 1.0, 10.0, 45.0, 90.0, 120.0, 170.0)
"""Rest angles (degrees) of the Kalman table in summary.json."""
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
BOUND_TARGET_UM: tuple[float, float] = (0.1, 0.1)
"""Target (μm) of the field-bound example and of the continuous-limit table."""
CONVERGENCE_N: tuple[int, ...] = (25, 50, 100, 200, 400, 800)
"""Field intervals of the convergence of the discrete energy to the continuous one."""
ELLIPSE_ALPHA0_RAD: tuple[float, ...] = (math.pi / 8, math.pi / 4, math.pi / 2, 3 * math.pi / 4)
"""Rest angles of the reachable-set figure (left panel)."""
ELLIPSE_HORIZONS_TAU: tuple[float, ...] = (0.2, 1.0, 10.0, 100.0)
"""Horizons (τ) of the reachable-set figure (right panel)."""
ELLIPSE_CURVE_TAU: tuple[float, float, int] = (1e-2, 1e2, 41)
"""The continuous semi-axes' curve: horizons from, to (τ) and how many, log-spaced."""
UNIT_ENERGY_MT2_S: float = 1.0
"""Energy budget of the reachable sets (mT²·s)."""
HMAX_FRACTION: float = 0.5
"""The field bound of the constrained example, as a fraction between the least feasible
bound (0) and the unconstrained optimum's peak (1)."""
OCP_TARGETS_UM: tuple[tuple[float, float], ...] = ((0.1, 0.1), (1.0, 1.0))
"""Targets (μm) of the warm-start comparison: one in the linear regime, one beyond it."""
OCP_STARTS: tuple[str, ...] = ("rest", "linear", "cascade")
"""Starts of the warm-start comparison ("linear": the linear-optimal field)."""
OCP_N: int = 50
"""Control intervals of the point-to-point optimal control (the linear guess uses the same)."""
LIMIT_TARGETS_UM: tuple[float, ...] = (0.3, 0.1, 0.03, 0.01, 0.003)
"""|δp|/√2 (μm) of targets (s, s) on which the nonlinear optimum is compared with the QP's."""
WARM_START_STEM: str = "linear_warm_start"
"""File stem of the saved linear-optimal field (the first warm-start target's)."""
OUT_NAME: str = "controllability"
"""The study's folder under the results root."""


# ---- the Kalman test ----------------------------------------------------------------------
def kalman_figure(sweep: study.KalmanSweep) -> Figure:
    """σ₁, σ₂ of the scaled Π₂K and the normalised paper sub-determinant against α0."""
    sv, rank, nonzero = sweep.singular_values, sweep.rank, sweep.nonzero
    deg = np.degrees(sweep.alpha0_rad)
    subdet = sweep.sub_determinant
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
    return fig


def _kalman(out: FsPath, progress: bool) -> dict[str, Any]:
    chunks = np.array_split(study.alpha0_grid(KALMAN_ALPHA0_STEP_DEG), KALMAN_CHUNKS)
    sweep = study.join_sweeps([study.kalman_sweep(c) for c in progress_bar(chunks, len(chunks), "Kalman sweep", progress)])
    save_figure(out, "kalman.png", kalman_figure(sweep))
    return study.kalman_summary(sweep, KALMAN_ALPHA0_STEP_DEG, KALMAN_TABLE_DEG)


# ---- energies and reachable sets --------------------------------------------------------------
def _energies(params: SwimmerParams) -> dict[str, Any]:
    lin = linearise(params)
    T_s = HORIZON_TAU * params.scales.time_s
    return {
        "table": study.energy_table(lin, ENERGY_TARGETS_UM, ENERGY_HORIZONS_TAU, N_INTERVALS),
        "field_bound": study.field_bound_example(lin, BOUND_TARGET_UM, T_s, N_INTERVALS, HMAX_FRACTION),
        "continuous_limit": study.continuous_limit(lin, BOUND_TARGET_UM, HORIZON_TAU, CONVERGENCE_N),
    }


def _ellipse_panel(ax: Any, sets: list[study.ReachableSet]) -> None:
    for rs in sets:
        ax.plot(rs.boundary_um[:, 0], rs.boundary_um[:, 1], label=f"α0 = {math.degrees(rs.alpha0_rad):.1f}°")
    ax.set_title(f"reachable set for {UNIT_ENERGY_MT2_S:g} mT²·s, T = {HORIZON_TAU:g} τ, N = {N_INTERVALS}")
    ax.plot([0.0], [0.0], "k+")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("δx (μm)  [swimmer at rest along +x]")
    ax.set_ylabel("δy (μm)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)


def _horizon_panel(ax: Any, params: SwimmerParams, by_T: list[dict[str, Any]]) -> None:
    T_grid = np.logspace(math.log10(ELLIPSE_CURVE_TAU[0]), math.log10(ELLIPSE_CURVE_TAU[1]), ELLIPSE_CURVE_TAU[2])
    cont = study.continuous_semi_axes_um(linearise(params), T_grid, UNIT_ENERGY_MT2_S)
    ax.loglog(T_grid, cont[:, 1], "-", color="C0", label="major semi-axis, continuous")
    ax.loglog(T_grid, cont[:, 0], "-", color="C1", label="minor semi-axis, continuous")
    for row in by_T:
        ax.loglog([row["T_tau"], row["T_tau"]], row["semi_axes_um"][::-1], "ks", mfc="none")
    ax.plot([], [], "ks", mfc="none", label=f"ZOH, N = {N_INTERVALS}")
    ax.set_xlabel("T (τ)")
    ax.set_ylabel(f"semi-axis (μm) for {UNIT_ENERGY_MT2_S:g} mT²·s")
    ax.set_title(f"α0 = {math.degrees(params.rest_angles_rad[-1]):.0f}°: ellipse size against the horizon")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)


def _ellipses(out: FsPath, params: SwimmerParams) -> dict[str, Any]:
    T_s = HORIZON_TAU * params.scales.time_s
    linear_limit_um = SWEEP_MAX_ELL * params.length_um
    sets = [study.reachable_set(SwimmerParams.paper(a0), T_s, N_INTERVALS, UNIT_ENERGY_MT2_S) for a0 in ELLIPSE_ALPHA0_RAD]
    by_T = [study.horizon_semi_axes(params, T_tau, N_INTERVALS, UNIT_ENERGY_MT2_S) for T_tau in ELLIPSE_HORIZONS_TAU]
    fig, axes = plt.subplots(1, 2, figsize=(11.5, 5))
    _ellipse_panel(axes[0], sets)
    _horizon_panel(axes[1], params, by_T)
    fig.suptitle(
        "Linearised reachable sets {δp : δpᵀW⁻¹δp ≤ E} (Gramian ellipses; size ∝ √E; "
        f"the linearisation holds for |δp| ≲ {linear_limit_um:g} μm)",
        fontsize=10,
    )
    fig.tight_layout()
    save_figure(out, "reachable_sets.png", fig)
    by_alpha0 = [
        {
            "alpha0_rad": a0,
            "T_s": rs.T_s,
            "N": rs.N,
            "semi_axes_um": rs.semi_axes_um,
            "major_axis_direction": rs.major_axis_direction,
            "W_um2_per_mT2_s": rs.W_um2_per_mT2_s,
            # the energy that reaches the edge of the linear regime along the cheapest direction
            "energy_for_major_semi_axis_at_linear_limit_mT2_s": rs.energy_to_reach_mT2_s(linear_limit_um),
        }
        for a0, rs in zip(ELLIPSE_ALPHA0_RAD, sets)
    ]
    return {"energy_mT2_s": UNIT_ENERGY_MT2_S, "by_alpha0": by_alpha0, "by_T": by_T}


# ---- the nonlinear model ------------------------------------------------------------------------
def error_figure(sweeps: list[linear_steering.ErrorSweep], T_s: float) -> Figure:
    """The nonlinear miss of the linear-optimal field against |δp|, with the fitted slopes."""
    fig, ax = plt.subplots(figsize=(6.5, 5))
    for sw in sweeps:
        lbl = f"δp ∥ ({sw.direction[0]:.2f}, {sw.direction[1]:.2f}): slope {sw.slope:.3f}"
        (line,) = ax.loglog(sw.magnitudes_um, sw.errors_um, "o", label=lbl)
        ax.loglog(sw.magnitudes_um, 10 ** (sw.intercept + sw.slope * np.log10(sw.magnitudes_um)), "-", color=line.get_color(), lw=0.8)
    mags = sweeps[0].magnitudes_um
    ax.loglog(mags, sweeps[0].errors_um[0] * (mags / mags[0]) ** 2, "k:", label="slope 2")
    ax.set_xlabel("|δp| (μm)")
    ax.set_ylabel("|p_nonlinear(T) − δp| (μm)")
    ax.set_title(f"linear-optimal field on the nonlinear model\nT = {HORIZON_TAU:g} τ = {T_s * 1e6:.3g} μs, N = {N_INTERVALS}")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def _error_sweep(out: FsPath, params: SwimmerParams, progress: bool) -> dict[str, Any]:
    model = build_model(params)
    mags = np.logspace(math.log10(SWEEP_MIN_ELL), math.log10(SWEEP_MAX_ELL), SWEEP_POINTS) * params.length_um
    T_s = HORIZON_TAU * params.scales.time_s
    sweeps = [linear_steering.error_sweep(model, d, mags, T_s, N_INTERVALS)
              for d in progress_bar(SWEEP_DIRECTIONS, len(SWEEP_DIRECTIONS), "error sweep", progress)]
    save_figure(out, "error_vs_target.png", error_figure(sweeps, T_s))
    return {"T_s": T_s, "T_tau": HORIZON_TAU, "N": N_INTERVALS, "magnitudes_um": mags,
            "sweeps": [sw.summary() for sw in sweeps]}


def _warm_starts(out: FsPath, params: SwimmerParams, progress: bool) -> dict[str, Any]:
    T_s = HORIZON_TAU * params.scales.time_s
    jobs = [(tgt, init) for tgt in OCP_TARGETS_UM for init in OCP_STARTS]
    guesses: dict[tuple[float, float], Solution] = {}
    rows = []
    for tgt, init in progress_bar(jobs, len(jobs), "point-to-point solves", progress):
        if init == "linear" and tgt not in guesses:
            guesses[tgt] = linear_steering.linear_warm_start(params, tgt, T_s, OCP_N)
        rows.append(study.point_to_point_row(params, tgt, T_s, OCP_N, init, guesses[tgt] if init == "linear" else None))
    guesses[OCP_TARGETS_UM[0]].save(out / WARM_START_STEM)
    grid = Grid(N=OCP_N)
    return {"T_s": T_s, "grid": {"N": grid.N, "degree": grid.degree, "scheme": grid.scheme, "elements": grid.elements},
            "rows": rows}


def energy_gap_figure(mags: np.ndarray, gaps: np.ndarray, slope: float, icpt: float) -> Figure:
    """|E_ocp/E_linear − 1| against |δp|, log-log, with the fitted slope."""
    fig, ax = plt.subplots(figsize=(6, 4.5))
    ax.loglog(mags, gaps, "o", label=f"|E_ocp / E_linear − 1|, slope {slope:.2f}")
    ax.loglog(mags, 10 ** (icpt + slope * np.log10(mags)), "-", lw=0.8)
    ax.set_xlabel("|δp| (μm)")
    ax.set_ylabel("relative energy gap")
    ax.set_title(f"nonlinear optimum vs linear QP, same grid (N = {OCP_N}, T = {HORIZON_TAU:g} τ)", fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def _energy_limit(out: FsPath, params: SwimmerParams, progress: bool) -> dict[str, Any]:
    """Point-to-point optimal energy against the linear QP's on the same field grid."""
    T_s = HORIZON_TAU * params.scales.time_s
    rows = [study.energy_gap_row(params, (s, s), T_s, OCP_N)
            for s in progress_bar(LIMIT_TARGETS_UM, len(LIMIT_TARGETS_UM), "energy limit", progress)]
    mags, gaps, slope, icpt = study.energy_gap_fit(rows)
    save_figure(out, "energy_gap_vs_target.png", energy_gap_figure(mags, gaps, slope, icpt))
    return {"T_s": T_s, "N": OCP_N, "rows": rows, "gap_slope": slope}


# ---- entry point ------------------------------------------------------------------------
def _parts(params: SwimmerParams, run: StagedRun, progress: bool) -> list[tuple[str, Callable[[], dict[str, Any]]]]:
    """The study's parts in order: (summary key, what computes it and draws its figure)."""
    out = run.dir
    return [
        ("structure", lambda: study.rest_structure(params)),
        ("kalman", lambda: _kalman(out, progress)),
        ("energies", lambda: _energies(params)),
        ("reachable_sets", lambda: _ellipses(out, params)),
        ("error_sweep", lambda: _error_sweep(out, params, progress)),
        ("warm_start_comparison", lambda: _warm_starts(out, params, progress)),
        ("ocp_vs_linear_energy", lambda: _energy_limit(out, params, progress)),
    ]


def run(out_dir: FsPath, progress: bool = True) -> dict[str, Any]:
    """Compute everything, write ``out_dir`` (figures, summary.json, the warm start); return
    the summary ("status": "completed", or "interrupted" with the parts done so far)."""
    params = SwimmerParams.paper(ALPHA0_RAD)
    sc = params.scales
    timings: dict[str, float] = {}
    summary: dict[str, Any] = {
        "swimmer": params.to_dict(),
        "scales": {"length_um": sc.length_um, "time_s": sc.time_s, "field_mT": sc.field_mT, "energy_mT2_s": sc.energy_mT2_s},
        "horizon": {"T_tau": HORIZON_TAU, "T_s": HORIZON_TAU * sc.time_s, "N": N_INTERVALS},
        "solver": linear_steering.SOLVER,
    }
    with staged_run(out_dir, summary) as staged:
        staged.on_stop(lambda: summary.update(timings_s=timings, files=_files(staged.dir)))
        for name, part in _parts(params, staged, progress):
            staged.enter(name)
            t0 = time.perf_counter()
            summary[name] = part()
            timings[name] = time.perf_counter() - t0
        summary["timings_s"] = timings
        summary["files"] = _files(staged.dir)
        summary["status"] = "completed"
    return summary


def _files(folder: FsPath) -> list[str]:
    """The run's files (summary.json included: it is written last)."""
    return sorted({p.name for p in folder.iterdir() if not p.name.startswith(".")} | {SUMMARY_FILE})


__all__ = ["OUT_NAME", "run"]
