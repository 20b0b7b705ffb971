"""Tests of ocp.collocation: the grid, the decision-vector layout, the D formula used in
the NLP, and the collocation defect recomputed through a second code path."""

from __future__ import annotations

import logging
import shutil
import math

import casadi as ca
import numpy as np
import pytest

from models.params import SwimmerParams
import ocp.collocation as colloc
from ocp.collocation import Grid, transcribe
from ocp.problem import Problem
from ocp.solver import IpoptOptions, rest_guess, solve


# ---- grid and layout ---------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs",
    [{"N": 0}, {"degree": 0}, {"degree": 10}, {"scheme": "gauss"}, {"elements": 0}, {"grading": 0.5}, {"N": 2.5},
     {"N": 5.0}],
)
def test_grid_rejects_bad_values(kwargs: dict) -> None:
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        Grid(**kwargs)


def test_mesh_is_graded_towards_each_control_start() -> None:
    g = Grid(N=3, elements=3, grading=4.0)
    mesh = g.mesh(6.0)
    h = np.diff(mesh)
    # control boundaries at 0, 2, 4, 6 exactly; elements 1:4:16 inside each
    np.testing.assert_allclose(mesh[:: g.elements], [0.0, 2.0, 4.0, 6.0], atol=1e-14)
    np.testing.assert_allclose(h[:3] / h[0], [1.0, 4.0, 16.0], rtol=1e-12)
    np.testing.assert_allclose(h.reshape(3, 3).sum(axis=1), 2.0, rtol=1e-12)


def test_layout_unpacks_numpy_and_casadi_alike(line_problem) -> None:
    tr = transcribe(line_problem("exact"), Grid(N=3, degree=2, elements=2))
    lay = tr.layout
    w = np.arange(lay.n_w, dtype=float)
    for a, b in zip(lay.unpack(w), lay.unpack(ca.DM(w))):
        np.testing.assert_array_equal(a, np.asarray(b))
    np.testing.assert_array_equal(lay.pack(*lay.unpack(w)), w)


# ---- the collocation defect through a second code path ------------------------------
def _lagrange_derivative_matrix(nodes: np.ndarray) -> np.ndarray:
    """Dm[r, j] = ℓ_r'(nodes[j]) for the Lagrange basis on ``nodes`` (numpy, barycentric)."""
    n = nodes.size
    w = np.array([1.0 / np.prod([nodes[r] - nodes[k] for k in range(n) if k != r]) for r in range(n)])
    Dm = np.zeros((n, n))
    for j in range(n):
        for r in range(n):
            if r != j:
                Dm[r, j] = (w[r] / w[j]) / (nodes[j] - nodes[r])
        Dm[j, j] = -np.sum(Dm[:, j])
    return Dm


def test_collocation_defect_through_explicit_dynamics(paper_params: SwimmerParams, paper_model, line_problem) -> None:
    prob = line_problem("exact")
    grid = Grid(N=20)
    ipopt = IpoptOptions()
    sol = solve(prob, grid, ipopt=ipopt)
    assert sol.status == "Solve_Succeeded"
    viol = sol.stats["constraint_violation"]
    assert viol <= ipopt.constr_viol_tol
    tau = np.asarray(sol.collocation["tau"])  # [0, τ_1 … τ_d]
    Xc = np.asarray(sol.collocation["Xc"])  # (Ne, d+1, nx) nondimensional
    Dm = _lagrange_derivative_matrix(tau)
    t_nd = sol.t / paper_params.scales.time_s
    h = np.diff(t_nd)
    H_nd = sol.H[:-1] / paper_params.scales.field_mT  # field on each element
    worst = 0.0
    for e in range(Xc.shape[0]):
        zdot_poly = (Dm.T @ Xc[e]) / h[e]  # (d+1, nx): derivative at every node
        for j in range(1, tau.size):
            z = Xc[e, j]
            f = np.array(paper_model.dynamics(z, H_nd[e])).ravel()  # explicit form: M⁻¹ Y
            Minv_norm = np.linalg.norm(np.linalg.inv(np.array(paper_model.M(z[3:]))), 2)
            # The NLP holds M R_{-θ} Ż_poly − Y = r with |r|∞ ≤ viol, so
            # |Ż_poly − f|₂ = |M⁻¹ r|₂ ≤ ‖M⁻¹‖₂ √nx viol (plus round-off).
            bound = Minv_norm * math.sqrt(z.size) * viol + 1e-11
            err = float(np.linalg.norm(zdot_poly[j] - f))
            worst = max(worst, err / bound)
            assert err <= bound, (e, j, err, bound)
    print(f"defect via explicit dynamics: worst err/bound = {worst:.3g}, Ipopt violation {viol:.2e}")


# ---- point-to-point ------------------------------------------------------------------
def test_point_to_point_small_move(paper_params: SwimmerParams) -> None:
    sc = paper_params.scales
    target = (0.02 * sc.length_um, 0.01 * sc.length_um)  # 0.022 ℓ away
    prob = Problem(paper_params, None, 10 * sc.time_s, mode="point", target_um=target)
    sol = solve(prob, Grid(N=20))
    assert sol.success, sol.status
    # the end condition is an equality of the NLP: within Ipopt's constraint tolerance
    assert np.linalg.norm(sol.Z[-1, :2] - np.array(target)) / sc.length_um <= IpoptOptions().constr_viol_tol
    assert sol.stats["resim_error_ell"] <= 1e-3
    assert sol.energy_mT2_s > 0


# ---- jit: compiled element Functions against the interpreted ones ---------------------
JIT_RTOL = 1e-12
"""The generated C performs the interpreter's operations in the same order (measured: 0.0
difference); 1e-12 relative leaves room for floating-point contraction by the compiler."""


def test_jit_derivatives_match_interpreter(paper_params, line_problem) -> None:
    prob = line_problem("tube", eps_um=0.05 * paper_params.scales.length_um)
    g = Grid(N=4, degree=2, elements=2)
    tr0, tr1 = transcribe(prob, g), transcribe(prob, g, jit=True)
    # without a compiler jit falls back to the interpreter and this would compare it with itself
    if shutil.which(colloc.JIT_COMPILER) is None:
        pytest.skip(f"no C compiler {colloc.JIT_COMPILER!r} on PATH")
    assert not tr1.element_functions["H"].is_a("SXFunction")
    rng = np.random.default_rng(0)
    x = rest_guess(tr0) + 1e-2 * rng.standard_normal(tr0.layout.n_w)
    lam = rng.standard_normal(tr0.lbg.size)
    for k, args in [("jac_g", (x, [])), ("hess_lag", (x, [], 0.7, lam))]:
        a, b = tr0.derivatives[k](*args), tr1.derivatives[k](*args)
        a, b = (a if isinstance(a, tuple) else (a,)), (b if isinstance(b, tuple) else (b,))
        for u, w in zip(a, b):
            np.testing.assert_allclose(np.asarray(w), np.asarray(u), rtol=JIT_RTOL, atol=0)


def test_jit_without_compiler_falls_back(line_problem, monkeypatch, caplog) -> None:
    monkeypatch.setattr(colloc, "JIT_COMPILER", "no-such-compiler-xyz")
    with caplog.at_level(logging.WARNING, logger="ocp.collocation"):
        tr = transcribe(line_problem("exact"), Grid(N=2, degree=2, elements=1), jit=True)
    assert tr.element_functions["H"].is_a("SXFunction")
    assert any("no C compiler" in r.getMessage() for r in caplog.records)


def test_jit_compile_failure_falls_back(line_problem, monkeypatch, caplog) -> None:
    monkeypatch.setattr(colloc, "JIT_FLAGS", ("-this-flag-does-not-exist",))
    with caplog.at_level(logging.WARNING, logger="ocp.collocation"):
        tr = transcribe(line_problem("exact"), Grid(N=2, degree=2, elements=1), jit=True)
    assert tr.element_functions["H"].is_a("SXFunction")
    assert any("compiling failed" in r.getMessage() for r in caplog.records)
