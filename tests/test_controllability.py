"""Tests of ocp.controllability (the numerics of the controllability study) and of the study's
run, scenarios/controllability.py.

Truths: the paper (Theorem 3 and its Remark; the closed-form sub-determinant and its zero);
exact interpolation on piecewise-linear data; a controllability Gramian by quadrature of the
matrix exponential for the full Kalman rank; the zero-order-hold drift of the linear system
under a constant field for the static gain; minimisation over nested sets (a piecewise-
constant field is an L² field; a bounded problem's feasible set is inside the free one's);
the QP against the Gramian formula (two code paths); and definitions stated in the code.
"""

from __future__ import annotations

import json
import math
from pathlib import Path as FsPath

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
from scipy.optimize import brentq

from models.linearize import KALMAN_RANK_RTOL, linearise
from models.params import SwimmerParams
from ocp import controllability as C
from ocp import linear_steering as L

HORIZON_TAU: float = 10.0
"""Steering horizon in τ, as the study's."""
N_INTERVALS: int = 40
"""Field intervals of the QP checks (h = 0.25 τ)."""
TARGET_UM: tuple[float, float] = (0.1, 0.1)
"""A small target (μm), 1e-2 ℓ: deep in the linear regime."""
ENERGY_RTOL: float = 1e-6
"""QP energy against the Gramian formula (the figure required of the steering)."""
EXACT_RTOL: float = 1e-12
"""Two evaluations of the same closed form: round-off only."""


def _paper_subdeterminant(alpha0: float, p: SwimmerParams) -> float:
    """Equation (determinant_sub) of the paper, in the model's units (ℓ = η = κ = 1)."""
    xi = p.drag_ratio
    eta = 1.0
    M3 = p.magnetization_nd[2]
    Xi = eta**2 + 19 * eta * xi + 7 * xi**2 - (eta**2 - 8 * eta * xi + 7 * xi**2) * math.cos(2 * alpha0)
    num = 108 * M3**2 * (-9 * eta * xi * (19 * eta + 54 * xi) * math.cos(alpha0) - 2 * Xi * (eta + 2 * xi))
    num *= math.sin(alpha0) ** 3
    den = eta**2 * (eta**2 + 34 * eta * xi + 28 * xi**2 - (eta**2 - 11 * eta * xi + 28 * xi**2) * math.cos(2 * alpha0)) ** 2
    return num / den


@pytest.fixture(scope="module")
def lin(paper_model):
    """The linearisation of the Table swimmer (α0 = π/4) at rest."""
    return linearise(paper_model)


# ---- the Π₂ Kalman test across α0 ------------------------------------------------------------
def test_kalman_rank_two_for_bent_and_deficient_for_straight(paper_params):
    bent_angles = np.array([-3.0, -2.0, -1.7872722, -1.0, -0.3, -1e-3, 1e-3, 0.3, math.pi / 4, 1.7872722, 2.5, 3.1])
    sweep = C.kalman_sweep(np.concatenate([bent_angles, [0.0]]))
    # Truth: Theorem 3 of the paper (α0 ≠ 0 ⇒ Π₂ rank 2) and its Remark (α0 = 0 ⇒ rank < 2).
    assert np.all(sweep.rank[:-1] == 2)
    assert sweep.rank[-1] < 2
    # Independent check of the Kalman data: the paper's closed-form determinant of its 2×2
    # sub-block (first columns of B and AB). The model's elastic sign is the physical one,
    # opposite to the paper's literal Y (models/swimmer.py), which flips A and so this
    # determinant. Agreement to 1e-9 of the determinant's scale over the sweep (it vanishes
    # at ±1.787 rad, where only an absolute comparison makes sense): round-off through A·B.
    refs = np.array([-_paper_subdeterminant(float(a), paper_params) for a in bent_angles])
    assert np.allclose(sweep.sub_determinant[:-1], refs, rtol=1e-9, atol=1e-9 * np.abs(refs).max())
    assert sweep.sub_determinant[-1] == 0.0


def test_subdeterminant_zeros_interpolate_and_skip_the_straight_swimmer():
    """On data linear between the grid points the interpolated zeros are exact; the sign
    change across α0 = 0 (the straight swimmer, left out) is not a zero."""
    alphas = np.round(np.linspace(-3.0, 3.0, 61), 12)
    root = 1.93
    f = np.sign(alphas) * (np.abs(alphas) - root)  # linear on each side, jumps at 0
    sv = np.column_stack([np.ones_like(alphas), 0.1 + np.abs(alphas)])
    sweep = C.KalmanSweep(alphas, sv, np.full(alphas.size, 2), KALMAN_RANK_RTOL, f)
    zeros = C.subdeterminant_zeros(sweep)
    assert [z["alpha0_deg"] for z in zeros] == pytest.approx([-math.degrees(root), math.degrees(root)], rel=EXACT_RTOL)
    nearest = 0.1 + 1.9  # σ₂ at the grid point nearest to |α0| = 1.93
    assert [z["sigma2_nearby"] for z in zeros] == pytest.approx([nearest, nearest], rel=EXACT_RTOL)


def test_subdeterminant_zero_of_the_model_is_the_papers(paper_params):
    """The zero near ±102.4° found on a 1° grid is the paper's closed form's root, within the
    linear-interpolation error h²/8·|f''/f'| (h = 1°; f'' and f' of the closed form at the
    root, by central differences), with a factor 2 for f'' varying over the interval."""
    deg = np.array([-105.0, -104.0, -103.0, -102.0, -101.0, -100.0, 100.0, 101.0, 102.0, 103.0, 104.0, 105.0])
    zeros = C.subdeterminant_zeros(C.kalman_sweep(np.radians(deg)))

    def f(a: float) -> float:
        return _paper_subdeterminant(a, paper_params)

    root = brentq(f, math.radians(100.0), math.radians(105.0), xtol=1e-14)
    d = 1e-4
    f1 = (f(root + d) - f(root - d)) / (2 * d)
    f2 = (f(root + d) - 2 * f(root) + f(root - d)) / d**2
    bound_deg = math.degrees(math.radians(1.0) ** 2 / 8 * abs(f2 / f1))
    assert len(zeros) == 2
    for z, expected in zip(zeros, (-math.degrees(root), math.degrees(root))):
        assert abs(z["alpha0_deg"] - expected) <= 2 * bound_deg
        assert z["rank_nearby"] == 2  # where the proof's block is singular the rank stays 2


def test_kalman_summary_of_a_coarse_sweep():
    step = 30.0
    grid = C.alpha0_grid(step)
    assert grid.size == 11 and np.sum(grid == 0.0) == 1  # −150° … 150°, the straight swimmer included
    sweep = C.join_sweeps([C.kalman_sweep(c) for c in np.array_split(grid, 3)])
    np.testing.assert_array_equal(sweep.alpha0_rad, grid)
    s = C.kalman_summary(sweep, step, (-91.0, 0.0, 44.0))
    # Truth: Theorem 3 and its Remark, as above
    assert s["rank2_for_all_nonzero_alpha0"] and s["rank_at_alpha0_0"] < 2
    assert s["sigma2_at_alpha0_0"] < KALMAN_RANK_RTOL and s["n_alpha0"] == 11
    nz = sweep.nonzero
    assert s["min_sigma2_nonzero"] == sweep.singular_values[nz, 1].min()
    assert [r["alpha0_deg"] for r in s["table"]] == pytest.approx([-90.0, 0.0, 30.0], abs=1e-12)  # nearest points


# ---- the full linearisation at rest -------------------------------------------------------
def test_rest_structure_rank_and_static_gain(paper_params, lin):
    rs = C.rest_structure(paper_params)
    # the rank against the controllability Gramian's, by quadrature of e^{As} B Bᵀ e^{Aᵀs}
    # over 10 τ (its range is the reachable subspace), on the same relative threshold
    A, B = lin.A, lin.B
    W, _ = scipy.integrate.quad_vec(lambda s: scipy.linalg.expm(A * s) @ B @ B.T @ scipy.linalg.expm(A.T * s), 0.0,
                                    HORIZON_TAU, epsrel=1e-10)
    w = np.linalg.svd(W, compute_uv=False)
    assert rs["full_kalman_rank"] == int(np.sum(np.sqrt(w / w[0]) > KALMAN_RANK_RTOL ** 0.5))
    assert rs["pi2_rank"] == 2
    # the static gain: the drift rate of (x, y, θ) under a constant field once the shape has
    # relaxed, from the exact discretisation over 50 τ and 100 τ (relaxation times ≤ 0.18 τ)
    H = np.array([0.3, -0.7])
    Ad1, Bd1 = L.zoh(A, B, 50.0)
    Ad2, Bd2 = L.zoh(A, B, 100.0)
    rate = ((Bd2 @ H)[:3] - (Bd1 @ H)[:3]) / 50.0
    np.testing.assert_allclose(np.asarray(rs["static_gain_xy_theta_nd"]) @ H, rate, rtol=1e-9, atol=1e-12)


# ---- minimum energies -----------------------------------------------------------------------
def test_energy_table_and_the_continuous_limit(lin):
    rows = C.energy_table(lin, [TARGET_UM, (0.0, 0.1)], (2.0, 10.0), N_INTERVALS)
    assert len(rows) == 4 and all(r["status"] == "optimal" for r in rows)
    for r in rows:
        # the QP against the Gramian formula (two code paths)
        assert abs(r["qp_vs_gramian_rel"]) <= ENERGY_RTOL
        # piecewise-constant fields are L² fields: the continuous minimum is below
        assert r["continuous_energy_mT2_s"] < r["energy_mT2_s"]
        assert r["dynamics_residual"] <= 1e-8
    # in continuous time a longer horizon cannot cost more (H = 0 keeps the swimmer at rest, then
    # the shorter move is one of its options); not so on N intervals, whose length changes with T
    by = {(r["target_um"], r["T_tau"]): r["continuous_energy_mT2_s"] for r in rows}
    assert by[(TARGET_UM, 10.0)] <= by[(TARGET_UM, 2.0)]
    cl = C.continuous_limit(lin, TARGET_UM, HORIZON_TAU, (25, 50, 100, 200))
    excess = [d["excess_over_continuous"] for d in cl["discrete"]]
    assert all(a > b > 0 for a, b in zip(excess, excess[1:]))
    # the zero-order hold of a smooth optimal field: error O(h²), the next term one order up
    assert cl["observed_orders"] == pytest.approx([2.0] * 3, abs=0.1)


def test_field_bound_example(lin):
    T_s = HORIZON_TAU * lin.params.scales.time_s
    fb = C.field_bound_example(lin, TARGET_UM, T_s, N_INTERVALS, 0.5)
    assert fb["least_feasible_Hmax_mT"] < fb["Hmax_mT"] < fb["free_max_field_mT"]
    assert fb["Hmax_mT"] == pytest.approx(0.5 * (fb["least_feasible_Hmax_mT"] + fb["free_max_field_mT"]), rel=EXACT_RTOL)
    assert fb["bounded_status"] == "optimal"
    assert fb["bounded_max_field_mT"] <= fb["Hmax_mT"] * (1 + 1e-8)  # on the bound within the solver's tolerance
    assert fb["bounded_energy_mT2_s"] > fb["free_energy_mT2_s"] * (1 + 1e-6)  # a subset, and the bound is active
    assert fb["below_least_bound_status"] == "infeasible" and "Hmax_mT" in fb["below_least_bound_message"]


# ---- reachable sets ---------------------------------------------------------------------------
def test_reachable_set_boundary_semi_axes_and_energy(paper_params, lin):
    T_s = HORIZON_TAU * paper_params.scales.time_s
    E = 2.0
    rs = C.reachable_set(paper_params, T_s, N_INTERVALS, E)
    Winv = np.linalg.inv(rs.W_um2_per_mT2_s)
    q = np.einsum("ni,ij,nj->n", rs.boundary_um, Winv, rs.boundary_um)
    np.testing.assert_allclose(q, E, rtol=1e-9)  # on the ellipse δpᵀW⁻¹δp = E
    assert rs.semi_axes_um[0] < rs.semi_axes_um[1]
    np.testing.assert_allclose(np.max(np.linalg.norm(rs.boundary_um, axis=1)), rs.semi_axes_um[1], rtol=1e-3)
    # the energy to reach a distance along the cheapest direction against the QP's (two paths)
    d_um = 0.2
    qp = L.steer_min_energy(paper_params, d_um * rs.major_axis_direction, T_s, N_INTERVALS)
    assert rs.energy_to_reach_mT2_s(d_um) == pytest.approx(qp.energy_mT2_s, rel=ENERGY_RTOL)
    # N intervals reach less than any L² field: the discrete semi-axes are the smaller ones;
    # both ways of computing the continuous semi-axes agree
    row = C.horizon_semi_axes(paper_params, HORIZON_TAU, N_INTERVALS, E)
    assert np.all(row["semi_axes_um"] < row["semi_axes_continuous_um"])
    cont = C.continuous_semi_axes_um(lin, np.array([HORIZON_TAU]), E)[0]
    np.testing.assert_allclose(cont, row["semi_axes_continuous_um"], rtol=1e-10)


# ---- the nonlinear model -----------------------------------------------------------------------
def test_point_to_point_rows_and_the_energy_gap(paper_params):
    T_s = HORIZON_TAU * paper_params.scales.time_s
    n = 20
    guess = L.linear_warm_start(paper_params, TARGET_UM, T_s, n)
    rest = C.point_to_point_row(paper_params, TARGET_UM, T_s, n, "rest")
    warm = C.point_to_point_row(paper_params, TARGET_UM, T_s, n, "linear", guess)
    assert rest["status"] == warm["status"] == "Solve_Succeeded"
    # deep in the linear regime the problem is a small perturbation of a strictly convex QP:
    # one optimum, reached from both starts to Ipopt's tolerance
    assert warm["energy_mT2_s"] == pytest.approx(rest["energy_mT2_s"], rel=1e-6)
    assert warm["linear_energy_mT2_s"] == guess.energy_mT2_s and "linear_energy_mT2_s" not in rest
    gap = C.energy_gap_row(paper_params, TARGET_UM, T_s, n)
    assert gap["ocp_energy_mT2_s"] == pytest.approx(warm["energy_mT2_s"], rel=1e-6)  # the same problem and start
    assert gap["relative_gap"] == pytest.approx(gap["ocp_energy_mT2_s"] / gap["linear_energy_mT2_s"] - 1.0, rel=EXACT_RTOL)
    assert gap["magnitude_um"] == pytest.approx(math.hypot(*TARGET_UM), rel=EXACT_RTOL)
    # the fit on rows whose gap is exactly c·|δp|: slope 1, intercept log10 c
    rows = [{"magnitude_um": m, "relative_gap": -0.3 * m} for m in (0.01, 0.1, 1.0)]
    mags, gaps, slope, icpt = C.energy_gap_fit(rows)
    assert slope == pytest.approx(1.0, rel=1e-12) and icpt == pytest.approx(math.log10(0.3), rel=1e-12)
    np.testing.assert_allclose(gaps, 0.3 * mags, rtol=1e-15)


# ---- the study's run ---------------------------------------------------------------------------
SMALL_STUDY = {
    "KALMAN_ALPHA0_STEP_DEG": 60.0,
    "KALMAN_CHUNKS": 2,
    "N_INTERVALS": 20,
    "SWEEP_POINTS": 3,
    "SWEEP_DIRECTIONS": ((0.0, 1.0),),
    "ENERGY_TARGETS_UM": ((0.1, 0.1),),
    "ENERGY_HORIZONS_TAU": (10.0,),
    "CONVERGENCE_N": (25, 50),
    "ELLIPSE_ALPHA0_RAD": (math.pi / 4,),
    "ELLIPSE_HORIZONS_TAU": (10.0,),
    "OCP_TARGETS_UM": ((0.1, 0.1),),
    "OCP_STARTS": ("rest", "linear"),
    "OCP_N": 10,
    "LIMIT_TARGETS_UM": (0.1, 0.03),
}
"""The study on coarse settings (a few seconds): the files and the summary, not the figures' values."""
STUDY_FILES = ["energy_gap_vs_target.png", "error_vs_target.png", "kalman.png", "linear_warm_start.csv",
               "linear_warm_start.json", "reachable_sets.png", "summary.json"]


@pytest.fixture
def small_study(monkeypatch: pytest.MonkeyPatch):
    from scenarios import controllability

    for name, value in SMALL_STUDY.items():
        monkeypatch.setattr(controllability, name, value)
    return controllability


def test_study_run_writes_its_folder_whole(tmp_path: FsPath, small_study) -> None:
    out = tmp_path / "controllability"
    out.mkdir()
    (out / "stale.txt").write_text("from an earlier run")
    summary = small_study.run(out, progress=False)
    assert summary["status"] == "completed"
    assert sorted(p.name for p in out.iterdir()) == STUDY_FILES  # replaced whole, nothing hidden left
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    saved = json.loads((out / "summary.json").read_text())
    assert saved["files"] == STUDY_FILES
    parts = ["structure", "kalman", "energies", "reachable_sets", "error_sweep", "warm_start_comparison",
             "ocp_vs_linear_energy"]
    assert set(parts) <= set(saved) and list(saved["timings_s"]) == parts
    assert saved["kalman"]["rank2_for_all_nonzero_alpha0"]
    assert [r["init"] for r in saved["warm_start_comparison"]["rows"]] == ["rest", "linear"]


def test_study_run_stopped_keeps_what_was_computed(tmp_path: FsPath, small_study, monkeypatch) -> None:
    def stopped(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(small_study, "_error_sweep", stopped)
    out = tmp_path / "controllability"
    summary = small_study.run(out, progress=False)
    assert summary["status"] == "interrupted" and summary["interrupted_during"] == "error_sweep"
    saved = json.loads((out / "summary.json").read_text())
    assert saved["status"] == "interrupted" and "reachable_sets" in saved and "error_sweep" not in saved
    assert sorted(saved["files"]) == ["kalman.png", "reachable_sets.png", "summary.json"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
