"""Tests of ocp.problem and ocp.solver: validation, the D sign claim, and the properties
required of the optimal-control solver (exact mode against the explicit method,
re-simulation at the default grid, tube energies, the rescue of an aligning path; the
defect through a second code path is in tests/test_collocation.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from models.params import SwimmerParams
from ocp import explicit
from ocp.collocation import Grid
from ocp.paths import Circle, Line
from ocp.problem import Problem
from ocp.solution import Solution
from ocp.solver import IpoptOptions, solve
from ocp.verdict import DEFAULT_TOL_ELL

RESIM_TOL_ELL = DEFAULT_TOL_ELL
"""Largest acceptable re-simulated position error (ℓ): the verdict's default tolerance."""


# ---- validation ----------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"T_s": 0.0}, "T_s"),
        ({"T_s": -1.0}, "T_s"),
        ({"T_s": "1e-3"}, "T_s"),
        ({"mode": "tube", "eps_um": 0.0}, "eps_um"),
        ({"mode": "tube"}, "eps_um"),
        ({"hmax_mT": -5.0}, "hmax_mT"),
        ({"hmax_mT": 0.0}, "hmax_mT"),
        ({"delta": -0.1}, "delta"),
        ({"delta": 50.0}, "largest D reachable"),
        ({"mode": "banana"}, "mode"),
        ({"mode": "exact", "Z0": (1.0, 0.0, 0.0, 0.0, math.pi / 4)}, "off the path"),
        ({"alpha_margin_rad": 4.0}, "alpha_margin_rad"),
        ({"mode": "penalty", "weight": 0.0}, "weight"),
        ({"resim_tol_um": 0.0}, "resim_tol_um"),
        ({"resim_tol_um": float("nan")}, "resim_tol_um"),
    ],
)
def test_problem_rejects_bad_values(paper_params: SwimmerParams, line_path, kwargs: dict, field: str) -> None:
    base = {"T_s": 1e-3}
    base.update(kwargs)
    with pytest.raises(ValueError, match=field) as err:
        Problem(paper_params, line_path, **base)
    assert "\n" not in str(err.value)


def test_problem_hands_down_a_built_model(paper_model, line_path) -> None:
    # a Problem given the model uses it (no second derivation of the swimmer)
    prob = Problem(paper_model, line_path, 1e-3)
    assert prob.model is paper_model and prob.params == paper_model.params


def test_point_mode_needs_target(paper_params: SwimmerParams) -> None:
    with pytest.raises(ValueError, match="target_um"):
        Problem(paper_params, None, 1e-4, mode="point")


def test_D_keeps_one_sign_away_from_the_origin(paper_params: SwimmerParams, paper_model) -> None:
    # The claim behind writing D ≥ δ without |D|: on the allowed box, D ≥ 0 with D = 0
    # only at the straight shape α = 0. Checked on a grid (model.D, the symbolic inverse).
    lim = math.pi - 0.1
    a = np.linspace(-lim, lim, 121)
    A1, A2 = np.meshgrid(a, a)
    D = np.array(paper_model.D.map(A1.size)(np.vstack([A1.ravel(), A2.ravel()]))).ravel()
    r = np.hypot(A1.ravel(), A2.ravel())
    assert D.min() >= -1e-12
    assert D[r > 0.1].min() > 0


# ---- exact mode reproduces the explicit method -----------------------------------------
def test_exact_mode_reproduces_explicit_fields(line_problem, paper_model) -> None:
    prob = line_problem("exact")
    path, T = prob.path, prob.T_s
    # Independent truth: the explicit method (CVODES on the closed loop, rtol 1e-10),
    # densely sampled; its field averaged over each control interval is what a
    # piecewise-constant field must converge to.
    ex = explicit.track(paper_model, path, T, options=explicit.ExplicitOptions(n_out=20001))
    assert ex.status == "completed"
    gaps = []
    Ns = (50, 100, 200)
    for N in Ns:
        sol = solve(prob, Grid(N=N, degree=3, elements=1, grading=1.0))
        assert sol.status == "Solve_Succeeded"
        Hc = np.asarray(sol.stats["H_control_mT"])
        edges = np.linspace(0.0, T, N + 1)
        Hbar = np.empty((N, 2))
        spread = 0.0  # Σ_k ∫ |H − Hbar_k|² dt over the control intervals (mT²·s)
        for k in range(N):
            tt = np.linspace(edges[k], edges[k + 1], 41)
            Hk = np.column_stack([np.interp(tt, ex.t, ex.H[:, i]) for i in range(2)])
            Hbar[k] = np.trapezoid(Hk, tt, axis=0) / (edges[k + 1] - edges[k])
            spread += float(np.trapezoid(np.sum((Hk - Hbar[k]) ** 2, axis=1), tt))
        gaps.append(float(np.abs(Hc - Hbar).max() / np.abs(ex.H).max()))
        # The energies agree as far as the fields do: ∫|H|² = Σ_k (|Hbar_k|² h + ∫|H − Hbar_k|²)
        # and ||Hbar_k|² − |Hc_k|²| ≤ |Hbar_k − Hc_k| (|Hbar_k| + |Hc_k|), so
        # |E_explicit − E_ocp| ≤ spread + Σ_k h |Hbar_k − Hc_k| (|Hbar_k| + |Hc_k|); a factor
        # 1.01 covers the 41-point quadrature of the interval means (relative error ~1e-3 of
        # the spread, which is itself O(h²)) and the explicit method's rtol 1e-8.
        h = T / N
        dH = np.linalg.norm(Hbar - Hc, axis=1)
        bound = spread + h * float(np.sum(dH * (np.linalg.norm(Hbar, axis=1) + np.linalg.norm(Hc, axis=1))))
        assert abs(sol.energy_mT2_s - ex.energy_mT2_s) <= 1.01 * bound, (N, sol.energy_mT2_s, ex.energy_mT2_s, bound)
    rates = np.log2(np.array(gaps[:-1]) / np.array(gaps[1:]))
    print(f"exact vs explicit: N={Ns} gap={gaps} rate={rates}")
    assert gaps[-1] <= 1e-3  # required: ≤ 1e-3 relative at N = 200
    assert np.all(rates > 1.5)  # measured ≈ 2 (piecewise-constant vs its interval mean)


# ---- re-simulation at the default grid, error falling with N ---------------------------
def test_resimulation_within_tolerance_at_default_grid(paper_params: SwimmerParams) -> None:
    sc = paper_params.scales
    T = 20 * sc.time_s
    # a small circle (the benchmark's shape, a fifth of its horizon), penalty mode
    path = Circle(radius_um=0.04 * sc.length_um, period_s=T)
    prob = Problem(paper_params, path, T, mode="penalty", weight=10.0, Z0=(0, 0, 0, 0, math.pi / 4))
    default = Grid()
    errs, Ns = [], (25, 50, default.N)
    for N in Ns:
        sol = solve(prob, Grid(N=N, degree=default.degree, elements=default.elements, grading=default.grading))
        assert sol.success, sol.status
        errs.append(sol.stats["resim_error_ell"])
    order = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    print(f"re-simulation error (ℓ): N={Ns} err={errs} observed order={order}")
    assert errs[-1] <= RESIM_TOL_ELL
    assert errs[-1] < errs[0]


# ---- tube energies below exact tracking, tending to it ---------------------------------
def test_tube_energy_below_exact_and_tending_to_it(paper_params: SwimmerParams, line_problem, line_path) -> None:
    grid = Grid(N=20)
    exact = solve(line_problem("exact"), grid)
    assert exact.status == "Solve_Succeeded"
    ell = paper_params.scales.length_um
    path = line_path
    # how far the exact solution strays from the path between control ends: any tube
    # wider than this contains it, so the tube optimum can only be cheaper
    t_c = np.linspace(0.0, exact.t[-1], 2001)
    stray = float(np.max(np.linalg.norm(exact.sample(t_c)[:, :2] - path.sample(t_c), axis=1))) / ell
    eps_ell = (0.02, 0.005, 0.00125)
    assert stray < min(eps_ell)
    energies = []
    for eps in eps_ell:
        sol = solve(line_problem("tube", eps_um=eps * ell), grid)
        assert sol.status == "Solve_Succeeded"
        energies.append(sol.energy_mT2_s)
    E0 = exact.energy_mT2_s
    print(f"tube: eps={eps_ell} ℓ, E/E_exact={[e / E0 for e in energies]}, exact stray {stray:.2e} ℓ")
    assert all(e <= E0 * (1 + 1e-6) for e in energies)
    # nested feasible sets: a narrower tube needs more energy, strictly here since the
    # tube constraint is active at the optimum (the optimum of a wider tube leaves it)
    assert energies[0] < energies[1] < energies[2]
    # the limit at the other end: once ε exceeds the path's length L, staying at rest
    # (H = 0, p(t) = p_ref(0)) is feasible and optimal, so the optimum is 0 up to Ipopt's
    # tolerance: the objective's gradient 2·h·fs²·U vanishes to tol, hence |U| ≲ tol and
    # the objective (∝ |U|²) is far below tol
    L_ell = path.length(exact.t[-1]) / ell
    wide = solve(line_problem("tube", eps_um=1.25 * L_ell * ell), grid)
    assert wide.status == "Solve_Succeeded"
    assert wide.stats["objective"] <= IpoptOptions().tol


# ---- rescue a path where exact tracking stops ------------------------------------------
def test_tube_rescues_a_line_where_the_swimmer_aligns(paper_params: SwimmerParams, paper_model) -> None:
    sc = paper_params.scales
    ell = sc.length_um
    T = 16 * sc.time_s
    # backwards along −x (away from the body) at 0.005 ℓ/τ: the explicit method stops
    # with "alignment" (D → 0) at t ≈ 14 τ
    path = Line(direction_rad=math.pi, speed_um_per_s=0.005 * ell / sc.time_s)
    ex = explicit.track(paper_model, path, T)
    assert ex.status == "alignment" and ex.t[-1] < T
    L = path.length(T)
    eps = 0.25 * L
    prob = Problem(paper_params, path, T, mode="tube", eps_um=eps)
    sol = solve(prob, Grid(N=16))
    print(
        f"rescue: explicit stops at {ex.t[-1] / sc.time_s:.2f} τ ({ex.status}); tube eps={eps / ell:.3f} ℓ: "
        f"{sol.status}, {sol.stats['iterations']} it, E={sol.energy_mT2_s / sc.energy_mT2_s:.3f} H0²τ, "
        f"max|H|={sol.max_field_mT:.1f} mT, min D={sol.min_D:.3f}, resim={sol.stats['resim_error_ell']:.2e} ℓ"
    )
    assert sol.status == "Solve_Succeeded"
    assert np.isfinite(sol.max_field_mT) and sol.max_field_mT < 10 * sc.field_mT
    # D ≥ δ at every collocation point (Ipopt's bound tolerance below δ at most)
    Xc = np.asarray(sol.collocation["Xc"])
    D_c = np.array(paper_model.D.map(Xc.shape[0] * Xc.shape[1])(Xc.reshape(-1, Xc.shape[2])[:, 3:].T)).ravel()
    assert D_c.min() >= prob.delta - IpoptOptions().constr_viol_tol
    # end within ε of the path's end (the tube holds at the last Radau point, t = T);
    # the constraint is on the squared distance, hence the tolerance under the root
    end_gap = np.linalg.norm(sol.Z[-1, :2] - path.sample(np.array([T]))[0]) / ell
    assert end_gap <= math.sqrt((eps / ell) ** 2 + IpoptOptions().constr_viol_tol)
    assert sol.stats["resim_error_ell"] <= RESIM_TOL_ELL


# ---- failures, warm starts, progress ---------------------------------------------------
def test_failed_solve_returns_last_iterate_and_saves(line_problem, tmp_path) -> None:
    prob = line_problem("penalty")
    sol = solve(prob, Grid(N=10), ipopt=IpoptOptions(max_iter=2))
    assert not sol.success
    assert sol.status == "Maximum_Iterations_Exceeded"
    assert sol.stats["iterations"] == 2
    back = Solution.load(sol.save(tmp_path / "failed")[0].with_suffix(""))
    assert back.status == sol.status and not back.success
    np.testing.assert_allclose(back.Z, sol.Z, rtol=1e-11, atol=1e-12)


def test_warm_starts_reach_the_same_optimum(line_problem) -> None:
    prob = line_problem("penalty")
    grid = Grid(N=20)
    runs = {kind: solve(prob, grid, init=kind) for kind in ("rest", "explicit", "cascade")}
    runs["solution"] = solve(prob, grid, init=runs["rest"])
    its = {k: s.stats["iterations"] for k, s in runs.items()}
    print(f"warm starts, iterations: {its} (cascade N/2 solve: {runs['cascade'].stats['init_iterations']})")
    ref = runs["rest"].stats["objective"]
    for kind, sol in runs.items():
        assert sol.success, (kind, sol.status)
        # same local optimum: objectives agree to Ipopt's tolerance (relative 1e-6)
        assert abs(sol.stats["objective"] - ref) <= 1e-6 * abs(ref), kind
    # No claim on which start is fastest: an interior-point method restarts its barrier
    # at mu_init whatever the primal guess, so even a start at the optimum pays.


def test_progress_callback_reports(line_problem) -> None:
    seen: list[dict] = []
    solve(line_problem("penalty"), Grid(N=10), progress=seen.append)
    assert seen and seen[0]["iteration"] == 0
    assert all(np.isfinite(s["objective"]) for s in seen)
