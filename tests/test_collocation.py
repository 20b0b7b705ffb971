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


# ---- non-uniform grids: per-interval element counts ------------------------------------
def test_counts_grid_reproduces_the_uniform_grid(line_problem) -> None:
    # Truth: a uniform grid written as counts (with_counts keeps each interval's stretch)
    # is the same NLP: the same mesh (to rounding of grading^(1/(m-1)), 1e-14 of T) and the
    # same constraint values and derivatives at any point (second code path: the counts
    # index map against the uniform one).
    for elements, grading in ((2, 4.0), (3, 3.0)):
        g = Grid(N=5, degree=3, elements=elements, grading=grading)
        gc = g.with_counts((elements,) * g.N)
        assert gc.counts == (elements,) * 5 and gc.n_elements == g.n_elements
        np.testing.assert_allclose(gc.mesh(7.0), g.mesh(7.0), rtol=0, atol=1e-14 * 7.0)
        prob = line_problem("exact")
        a, b = transcribe(prob, g), transcribe(prob, gc)
        rng = np.random.default_rng(3)
        x = rest_guess(a) + 1e-2 * rng.standard_normal(a.layout.n_w)
        for fa, fb in zip(a.derivatives["jac_g"](x, []), b.derivatives["jac_g"](x, [])):
            np.testing.assert_allclose(np.asarray(ca.densify(fb)), np.asarray(ca.densify(fa)), rtol=1e-12, atol=1e-12)


def test_counts_grid_mesh_and_layout() -> None:
    g = Grid(N=3, degree=2, elements=1, grading=4.0, counts=(1, 3, 2))
    mesh = g.mesh(3.0)
    assert g.n_elements == 6 and mesh.size == 7
    # control boundaries stay at k T/N; inside an interval the last element is `grading`
    # times the first (consecutive ratio grading^(1/(c-1)))
    np.testing.assert_allclose(mesh[[0, 1, 4, 6]], [0.0, 1.0, 2.0, 3.0], atol=1e-15)
    h = np.diff(mesh)
    np.testing.assert_allclose(h[3] / h[1], 4.0, rtol=1e-12)
    np.testing.assert_allclose(h[5] / h[4], 4.0, rtol=1e-12)
    assert Grid.from_dict(g.to_dict()) == g


@pytest.mark.parametrize("counts", [(1, 2), (1, 0, 2), (1, 2.5, 1), (True, 1, 1)])
def test_counts_grid_rejects_bad_counts(counts) -> None:
    with pytest.raises(ValueError, match="counts"):
        Grid(N=3, counts=counts)


# ---- the stage order (fatrop) ---------------------------------------------------------
@pytest.mark.parametrize("mode", ["tube", "exact"])
def test_stage_order_is_the_same_nlp_permuted(line_problem, paper_params, mode: str) -> None:
    # Truth: the canonical transcription (second code path). The stage-ordered one holds
    # the same rows and unknowns in another order, and fatrop's Functions are the full
    # symmetric Hessian (upper triangle mirrored) and σ∇f + Jᵀλ of the same NLP.
    kw = {"eps_um": 0.05 * paper_params.length_um} if mode == "tube" else {}
    prob = line_problem(mode, hmax_mT=200.0, **kw)
    g = Grid(N=4, degree=3, elements=1, grading=1.0).with_counts((1, 2, 3, 1))
    a, b = transcribe(prob, g), transcribe(prob, g, order="stage")
    rng = np.random.default_rng(5)
    x = rest_guess(a) + 1e-2 * rng.standard_normal(a.layout.n_w)
    lam = rng.standard_normal(a.lbg.size)
    xs, lams, pos = b.layout.pack(*a.layout.unpack(x)), b.g_ordered(lam), b.layout.position
    ga, Ja = a.derivatives["jac_g"](x, [])
    gb, Jb = b.derivatives["jac_g"](xs, [])
    np.testing.assert_array_equal(b.g_canonical(np.asarray(gb)), np.asarray(ga).ravel())
    Jb_can = np.asarray(ca.densify(Jb))[np.argsort(b.row_order)][:, pos]
    np.testing.assert_array_equal(Jb_can, np.asarray(ca.densify(Ja)))
    Ha = np.asarray(ca.densify(a.derivatives["hess_lag"](x, [], 0.7, lam)))
    full = Ha + np.triu(Ha, 1).T
    grad_L, Hs = b.stage_derivatives["nlp_hess_l"](xs, [], 0.7, lams)
    np.testing.assert_allclose(np.asarray(ca.densify(Hs))[np.ix_(pos, pos)], full, rtol=1e-13, atol=1e-13)
    gf = np.asarray(a.derivatives["grad_f"](x, [])[1]).ravel()
    np.testing.assert_allclose(np.asarray(grad_L).ravel()[pos], 0.7 * gf + np.asarray(ca.densify(Ja)).T @ lam, rtol=1e-11, atol=1e-11)
    np.testing.assert_array_equal(b.lbx[pos], a.lbx)


def test_stage_order_needs_radau(line_problem) -> None:
    with pytest.raises(ValueError, match="radau"):
        transcribe(line_problem("exact"), Grid(N=2, degree=2, scheme="legendre"), order="stage")


def test_fatrop_reaches_ipopts_optimum(line_problem, paper_params) -> None:
    # Truth: the same NLP solved by a second solver (Ipopt); both stop at tol 1e-8 on the
    # same local optimum, so the objectives agree to well within 1e-6 relative.
    prob = line_problem("penalty")
    a = solve(prob, Grid(N=10, degree=3, elements=1), init="rest")
    b = solve(prob, Grid(N=10, degree=3, elements=1), init="rest", solver="fatrop")
    assert a.success and b.success, (a.status, b.status)
    assert b.stats["solver"] == "fatrop"
    assert b.stats["objective"] == pytest.approx(a.stats["objective"], rel=1e-6)


def test_element_functions_are_built_once(line_problem) -> None:
    prob = line_problem("penalty")
    a, b = transcribe(prob, Grid(N=3)), transcribe(prob, Grid(N=7))
    assert a.element_functions["H"] is b.element_functions["H"]
