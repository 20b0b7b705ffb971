"""The periodic NLP of one cycle (a gait), on collocation's public assembly.

Decision vector w = [Layout(Xm, Xc, U); P] (:class:`ocp.assembly.Layout`, time normalised by
P): U is the start-frame field divided by ``field_scale`` (= Hmax, so |U| ≤ 1), P the period
(τ). The constraints of each element (collocation residuals with the element length P·Δs,
continuity, D at the collocation points) are one SX Function of the element's unknowns and P,
mapped over the elements; their Jacobian and Lagrangian Hessian are taken per element and
summed into the global sparse matrices by :func:`ocp.assembly.assemble` (as the tracking NLP
of :mod:`ocp.collocation` does). The global terms (objective, periodicity, |H| ≤ Hmax, the
speed floor) are SX of w. NLP parameter p = (cos φ, sin φ, s): the direction φ (unused by the
free and primitive kinds) and the objective's scale s = (Hmax/H₀)² of the problem solved:
the progress per cycle grows like the field squared, so speed/s and energy/s are O(0.1–1) at
any bound. Built with :func:`ocp.nlp.build_ipopt` and the one iteration callback.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from models.swimmer import SwimmerModel
from ocp.assembly import ElementBlocks, GlobalBlocks, Layout, assemble, element_defects, element_index_map, triplets
from ocp.grid import Grid
from ocp.nlp import IpoptOptions, IterationCallback, build_ipopt

GAIT_KINDS: tuple[str, ...] = ("speed_direction", "speed_free", "efficiency_direction", "efficiency_free", "primitive")
"""Objective forms of the gait NLP (:attr:`ocp.gait.problem.GaitProblem.kind`)."""
N_PARAMETERS: int = 3
"""NLP parameters: cos φ, sin φ and the objective scale (Hmax/H₀)²."""


@dataclass(frozen=True)
class GaitNLP:
    """One built NLP (a kind of objective on a grid) and its index maps.

    Attributes:
        kind: one of GAIT_KINDS.
        solver: the Ipopt nlpsol; callback: its iteration callback (progress, stop requests).
        layout: where the states and fields sit in w (P is the last entry, ``n_w - 1``).
        n_w, ng: sizes of w and g.
        nc, n_dyn, nD: rows of one element: all, residual + continuity, D rows.
        g_slices: name → rows of g ("elements", "periodic", "hmax", "speed_floor").
        s_mesh: element boundaries as fractions of the period; tau: collocation points.
        field_scale: H = field_scale · U (units H₀).
        build_time_s: wall time of the build (s).
        energy, end_pose: Functions of w: ∫|H|²dt (H₀²τ) and (x, y, θ) at the cycle end.
    """

    kind: str
    solver: ca.Function
    callback: IterationCallback
    layout: Layout
    n_w: int
    nc: int
    n_dyn: int
    nD: int
    g_slices: dict[str, slice]
    ng: int
    s_mesh: np.ndarray
    tau: np.ndarray
    field_scale: float
    build_time_s: float
    energy: ca.Function
    end_pose: ca.Function


def lab_residual(model: SwimmerModel) -> ca.Function:
    """(Z, Ż, H_start) → model.residual(Z, Ż, r_{−θ} H_start): the field fixed in the start frame."""
    Z = ca.SX.sym("Z", model.nx)
    Zd = ca.SX.sym("Zdot", model.nx)
    H = ca.SX.sym("H", 2)
    return ca.Function("residual_lab", [Z, Zd, H], [model.residual(Z, Zd, model.field_to_lab(-Z[2], H))])


def _element_blocks(model: SwimmerModel, grid: Grid, field_scale: float) -> tuple[ElementBlocks, int, int]:
    """One element's constraints, v = [X_start, X_1..X_d, X_end, U, P], q = [Δs]: the
    collocation rows with element length P·Δs and D at the collocation points (and at the
    element end for Legendre); (blocks, n_dyn, nD)."""
    nx, d = model.nx, grid.degree
    tau = np.asarray(ca.collocation_points(d, grid.scheme), dtype=float)
    Cm, Dm, _ = (np.asarray(v, dtype=float) for v in ca.collocation_coeff(list(tau)))
    Dm = Dm.ravel()
    res_lab = lab_residual(model)
    nv = nx * (d + 2) + 3
    v = ca.SX.sym("v", nv)
    q = ca.SX.sym("q", 1)
    Xs = v[0:nx]
    Xc_e = [v[nx * (1 + j) : nx * (2 + j)] for j in range(d)]
    Xe = v[nx * (d + 1) : nx * (d + 2)]
    He = field_scale * v[nx * (d + 2) : nx * (d + 2) + 2]
    h = v[nv - 1] * q[0]
    parts = element_defects(Xs, Xc_e, Xe, Cm, Dm, lambda Z, Zdot: res_lab(Z, Zdot, He), h)
    D_args = [Xc_e[j][3:] for j in range(d)] + ([Xe[3:]] if grid.scheme == "legendre" else [])
    parts += [model.D(a) for a in D_args]
    c_e = ca.vertcat(*parts)
    lam_e = ca.SX.sym("lam", c_e.numel())
    J_e = ca.jacobian(c_e, v)
    H_e = ca.triu(ca.hessian(ca.dot(lam_e, c_e), v)[0])
    blocks = ElementBlocks(
        c=ca.Function("gait_elem_c", [v, q], [ca.cse(c_e)]),
        J=ca.Function("gait_elem_J", [v, q], [ca.cse(ca.vertcat(*J_e.nonzeros()))]),
        H=ca.Function("gait_elem_H", [v, q, lam_e], [ca.cse(ca.vertcat(*H_e.nonzeros()))]),
        J_triplets=triplets(J_e.sparsity()), H_triplets=triplets(H_e.sparsity()), nc=c_e.numel(),
    )
    return blocks, nx * (d + 1), len(D_args)


def _objective(kind: str, Xm: ca.SX, P: ca.SX, energy: ca.SX, ps: ca.SX, K: int) -> tuple[ca.SX, list[tuple[str, ca.SX]]]:
    """The objective of ``kind`` and its kind-specific global rows (the speed floor)."""
    dx, dy = Xm[K - 1, 0], Xm[K - 1, 1]
    along = ps[0] * dx + ps[1] * dy
    dist2 = dx**2 + dy**2
    v2 = ps[2]  # (Hmax/H₀)² of the problem: progress per cycle grows like the field squared
    if kind == "speed_direction":
        return -along / P / v2, []
    if kind == "speed_free":
        return -dist2 / P**2 / v2**2, []
    if kind == "efficiency_direction":
        return energy / along, [("speed_floor", along / P)]
    if kind == "efficiency_free":
        return energy / ca.sqrt(dist2), [("speed_floor", ca.sqrt(dist2) / P)]
    if kind == "primitive":
        return energy / v2, []
    raise ValueError(f"unknown gait NLP kind {kind!r} (known: {GAIT_KINDS})")


def _global_blocks(lay: Layout, n_w: int, kind: str, field_scale: float
                   ) -> tuple[GlobalBlocks, list[tuple[str, ca.SX]], ca.Function, ca.SX, ca.SX, ca.SX]:
    """The global rows (periodicity, |H|², the kind's own), the objective with its gradient
    and the SX symbols; (blocks, the named rows, grad_f (w, p) → (f, ∇f), w, energy, end pose)."""
    ws = ca.SX.sym("w", n_w)
    ps = ca.SX.sym("p", N_PARAMETERS)
    K = lay.K
    Xm, _, U = lay.unpack(ws[0 : lay.n_w])
    P = ws[n_w - 1]
    energy = P / lay.N * field_scale**2 * ca.sumsqr(U)
    f_expr, own = _objective(kind, Xm, P, energy, ps, K)
    glob: list[tuple[str, ca.SX]] = [("periodic", (Xm[K - 1, 3:] - Xm[0, 3:]).T), ("hmax", ca.sum2(U**2))] + own
    g_glob = ca.vertcat(*[b[1] for b in glob])
    lam_glob = ca.SX.sym("lam_glob", g_glob.numel())
    sigma = ca.SX.sym("sigma")
    Jg = ca.jacobian(g_glob, ws)
    Hg = ca.triu(ca.hessian(sigma * f_expr + ca.dot(lam_glob, g_glob), ws)[0])
    gg_fun = ca.Function("g_glob", [ws, ps], [g_glob])
    Jg_fun = ca.Function("J_glob", [ws, ps], [ca.vertcat(*Jg.nonzeros())])
    Hg_fun = ca.Function("H_glob", [ws, ps, sigma, lam_glob], [ca.vertcat(*Hg.nonzeros())])
    blocks = GlobalBlocks(g=lambda x, p: gg_fun(x, p), J=lambda x, p: Jg_fun(x, p), H=lambda x, p, s, lam: Hg_fun(x, p, s, lam),
                          J_triplets=triplets(Jg.sparsity()), H_triplets=triplets(Hg.sparsity()), ng=g_glob.numel())
    gradf_fun = ca.Function("gradf", [ws, ps], [f_expr, ca.gradient(f_expr, ws)])
    return blocks, glob, gradf_fun, ws, energy, Xm[K - 1, 0:3].T


def build_gait_nlp(model: SwimmerModel, grid: Grid, kind: str, field_scale: float, ipopt: IpoptOptions) -> GaitNLP:
    """The periodic NLP of one cycle of objective ``kind`` on ``grid`` (see the module doc)."""
    t0 = time.perf_counter()
    if kind not in GAIT_KINDS:
        raise ValueError(f"unknown gait NLP kind {kind!r} (known: {GAIT_KINDS})")
    nx, Ne, N = model.nx, grid.n_elements, grid.N
    lay = Layout(nx=nx, K=Ne + 1, Ne=Ne, d=grid.degree, N=N)
    n_w = lay.n_w + 1
    fs = float(field_scale)
    el, n_dyn, nD = _element_blocks(model, grid, fs)
    s_mesh = grid.mesh(1.0)
    V_idx = element_index_map(lay, np.repeat(np.arange(N), grid.per_interval), extra=(n_w - 1,))  # v's last entry: P
    gl, glob, gradf_fun, ws, energy, end_pose = _global_blocks(lay, n_w, kind, fs)
    asm = assemble(n_w, N_PARAMETERS, V_idx, np.diff(s_mesh).reshape(1, -1), el, gl)
    x, p = asm.x, asm.p
    f_x, gf_x = gradf_fun(x, p)
    grad_f = ca.Function("grad_f", [x, p], [f_x, gf_x], ["x", "p"], ["f", "grad_f_x"])
    callback = IterationCallback(n_w, asm.ng_el + gl.ng, name=f"gait_{kind}_iteration")
    solver = build_ipopt(f"gait_{kind}", {"x": x, "p": p, "f": f_x, "g": asm.g}, ipopt, callback,
                         extra={"grad_f": grad_f, "jac_g": asm.jac_g(), "hess_lag": asm.hess_lag()})
    g_slices = {"elements": slice(0, asm.ng_el)}
    off = asm.ng_el
    for name, expr in glob:
        g_slices[name] = slice(off, off + expr.numel())
        off += expr.numel()
    return GaitNLP(
        kind=kind, solver=solver, callback=callback, layout=lay, n_w=n_w, nc=el.nc, n_dyn=n_dyn, nD=nD, g_slices=g_slices,
        ng=asm.ng_el + gl.ng, s_mesh=s_mesh, tau=np.asarray(ca.collocation_points(grid.degree, grid.scheme), dtype=float),
        field_scale=fs, build_time_s=time.perf_counter() - t0, energy=ca.Function("energy", [ws], [energy]),
        end_pose=ca.Function("end_pose", [ws], [end_pose]),
    )


__all__ = ["GAIT_KINDS", "GaitNLP", "N_PARAMETERS", "build_gait_nlp", "lab_residual"]
