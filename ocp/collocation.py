"""Direct collocation of a :class:`ocp.problem.Problem` into an NLP (CasADi SX).

The horizon [0, T] is cut into N control intervals of equal length T/N, on each of which
the field H is constant (piecewise-constant control). Each control interval is cut into
``elements`` collocation elements whose lengths grow geometrically by ``grading``, so the
first element after a field jump is the shortest: after a jump the shape relaxes with time
constants 0.04–0.18 τ (Table values), and all of a step's net motion happens inside that
transient. On each element the state is a polynomial of degree d through the element's
start and d collocation points (Radau or Legendre, coefficients from
``casadi.collocation_points`` / ``casadi.collocation_coeff``).

The dynamics enter in the implicit residual form of :mod:`models.swimmer`,

    model.residual(Z_j, Π'(t_j), H) = M(α_j) R_{−θ_j} Π'(t_j) − Y(α_j, H) = 0

at every collocation point (no symbolic inverse of M). Everything is nondimensional
(ℓ, τ, H₀, D₀), fields are further divided by ``Transcription.field_scale`` so that the
decision variables are O(1).

Structure, for speed: the constraints of one element are a small SX Function (its
Jacobian and the Hessian of its Lagrangian are derived once, symbolically, per element),
mapped over all elements; the global sparse Jacobian and Hessian are sums of those
element blocks through constant 0/1 assembly matrices, handed to Ipopt through nlpsol's
``jac_g``/``hess_lag``/``grad_f`` options. Letting CasADi differentiate the whole SX NLP
instead took 14 s to build at N = 100 and 65 ms per Hessian.
"""

from __future__ import annotations

import functools
import logging
import math
import time
from dataclasses import dataclass, field, fields
from typing import Any

import casadi as ca
import numpy as np

from ocp import jit as jitcache
from ocp.assembly import (
    MAP_PARALLELIZATION,
    ElementBlocks,
    GlobalBlocks,
    Layout,
    assemble,
    assembly_matrix,
    element_defects,
    element_index_map,
    triplets,
)
from ocp.grid import Grid
from ocp.problem import Problem
from ocp.solution import Solution, D_along

JIT_COMPILER: str = "gcc"
"""C compiler used by jit=True (looked up on PATH; without it the build falls back to
CasADi's interpreter with a one-line notice)."""
JIT_FLAGS: tuple[str, ...] = ("-O0", "-shared", "-fPIC")
"""Compiler flags for jit=True. Measured on the benchmark element Functions: -O1 runs the
Hessian ~1.6x faster than -O0 but takes ~6x longer to compile (20 s against 3 s)."""
FIELD_SCALE_FLOOR: float = 1e-3
"""Smallest field scale (units H₀) used to normalise the field variables."""
D_SCALE_FLOOR: float = 1e-6
"""Smallest D (units D₀) used in the field-scale estimate."""
POINT_MODE_FIELD_SCALE: float = 1e-2
"""Field scale (units H₀) when there is no path to estimate one from."""


@dataclass(frozen=True)
class CollocationData:
    """The collocation coefficients and the time grid of one (problem, grid).

    Attributes:
        tau: the d collocation points in (0, 1].
        C, Dc, B: collocation derivative, continuity and quadrature coefficients.
        mesh: element boundaries (τ), h: element lengths (τ), t_colloc: (Ne·d,) times (τ).
    """

    tau: np.ndarray
    C: np.ndarray
    Dc: np.ndarray
    B: np.ndarray
    mesh: np.ndarray
    h: np.ndarray
    t_colloc: np.ndarray


ORDERS: tuple[str, ...] = ("canonical", "stage")
"""Orders of the decision vector and the constraints: "canonical" (:class:`Layout`'s blocks,
element rows then global rows) or "stage" (:func:`stage_order`, for fatrop)."""


@dataclass(frozen=True)
class Transcription(CollocationData):
    """The NLP of one (problem, grid).

    Attributes:
        problem, grid, layout: what was transcribed and how w is laid out.
        nlp: {"x", "f", "g"} MX expressions of w.
        derivatives: {"grad_f", "jac_g", "hess_lag"}: the assembled derivative
            Functions, passed to nlpsol (Ipopt's signatures).
        element_functions: {"c", "J", "H"}: one element's constraints, their Jacobian
            nonzeros and the nonzeros of the upper Hessian of λᵀc.
        element_layout: per-element constraint rows (n_dyn residual+continuity rows,
            nD D rows, then d tube rows in tube mode), nc rows in all.
        lbx, ubx, lbg, ubg: bounds (numpy), in the transcription's order.
        tau, C, Dc, B, mesh, h, t_colloc: see :class:`CollocationData`.
        field_scale: H = field_scale · U (units H₀).
        p_ref_colloc, p_ref_mesh: the reference at collocation and mesh times (ℓ) or None.
        g_blocks: name → slice of the constraints in the canonical row order (element
            rows, then exact/point/hmax), for diagnostics and multipliers.
        energy_function, tracking_function: the Functions w → the two terms of the
            objective (energy ∫|H|²dt, penalty w∫|p − p_ref|²dt), nondimensional.
        order: "canonical" or "stage" (see ORDERS).
        row_order: None (canonical), or the canonical row of each row of g (stage order).
        stage_derivatives: in stage order, fatrop's {"nlp_grad_f", "nlp_jac_g",
            "nlp_hess_l"} (full symmetric Hessian and the gradient of the Lagrangian),
            None otherwise.
        build_time_s: wall time to build the expressions.
    """

    problem: Problem
    grid: Grid
    layout: Layout
    nlp: dict[str, ca.MX]
    derivatives: dict[str, ca.Function]
    element_functions: dict[str, ca.Function]
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    field_scale: float
    p_ref_colloc: np.ndarray | None
    p_ref_mesh: np.ndarray | None
    g_blocks: dict[str, slice]
    element_layout: dict[str, Any]
    energy_function: ca.Function
    tracking_function: ca.Function
    order: str = "canonical"
    row_order: np.ndarray | None = field(default=None, repr=False)
    stage_derivatives: dict[str, ca.Function] | None = field(default=None, repr=False)
    build_time_s: float = 0.0

    @property
    def control_of_element(self) -> np.ndarray:
        """Control-interval index of each element."""
        return np.repeat(np.arange(self.grid.N), self.grid.per_interval)

    def g_canonical(self, v: np.ndarray) -> np.ndarray:
        """A vector over the rows of g (values, bounds, multipliers) in the canonical row order."""
        v = np.asarray(v, dtype=float).ravel()
        if self.row_order is None:
            return v
        out = np.empty_like(v)
        out[self.row_order] = v
        return out

    def g_ordered(self, v_canonical: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`g_canonical`."""
        v = np.asarray(v_canonical, dtype=float).ravel()
        return v if self.row_order is None else v[self.row_order]

    def fields(self, w: np.ndarray) -> np.ndarray:
        """H per control interval (N, 2), units H₀."""
        return self.layout.unpack(w)[2] * self.field_scale

    def objective_parts(self, w: np.ndarray) -> tuple[float, float]:
        """(energy ∫|H|²dt, tracking term w∫|p − p_ref|²dt), nondimensional."""
        return float(self.energy_function(w)), float(self.tracking_function(w))

    def solution_from(
        self, x_opt: np.ndarray, stats: dict[str, Any] | None = None, *, status: str = "unknown", success: bool = False
    ) -> Solution:
        """A physical-units :class:`Solution` on the mesh from a decision vector, with the
        status and success the solver decided (not judged: see :mod:`ocp.verdict`)."""
        prob, lay = self.problem, self.layout
        sc = prob.params.scales
        Xm, Xc, U = lay.unpack(x_opt)
        H = U * self.field_scale
        He = H[self.control_of_element]  # field on each element
        H_rows = np.vstack([He, He[-1:]])  # row k applied on [t_k, t_{k+1}); last repeats
        Z = Xm.copy()
        Z[:, :2] *= sc.length_um
        Xc3 = Xc.reshape(lay.Ne, lay.d, lay.nx)
        tau_full = np.concatenate([[0.0], self.tau])
        coll = np.concatenate([Xm[:-1, None, :], Xc3], axis=1)  # element start + points
        energy, track = (float(v) for v in self.objective_parts(x_opt))
        p_ref = None
        if prob.path is not None:
            p_ref = prob.path.sample(self.mesh * sc.time_s)
        out_stats = dict(stats or {})
        out_stats.update(
            {
                "energy_nd": energy,
                "tracking_term_nd": track,
                "grid": self.grid.to_dict(),
                "mode": prob.mode,
                "H_control_mT": (H * sc.field_mT).tolist(),
            }
        )
        return Solution(
            method="ocp",
            params=prob.params,
            t=self.mesh * sc.time_s,
            Z=Z,
            H=H_rows * sc.field_mT,
            D=D_along(prob.model, Z),
            status=status,
            success=bool(success),
            control="piecewise_constant",
            p_ref=p_ref,
            path=prob.path,
            T_s=prob.T_s,
            energy_mT2_s=energy * sc.energy_mT2_s,
            stats=out_stats,
            collocation={"tau": tau_full.tolist(), "Xc": coll.tolist(), "scheme": self.grid.scheme},
        )


def field_scale_for(problem: Problem) -> float:
    """A typical field (units H₀): path speed / √D at the rest shape, or the floor.

    |Ṗ| ≈ |[F1 F2] H| and det[F1 F2] = D, so |H| ~ |v_ref| / √D.
    """
    if problem.path is None:
        return POINT_MODE_FIELD_SCALE
    pf = problem.path.functions(problem.params.scales)
    t = np.linspace(0.0, problem.T_nd, 64)
    v = np.array(pf.v.map(t.size)(t.reshape(1, -1)))
    speed = float(np.mean(np.linalg.norm(v, axis=0)))
    d_rest = float(problem.model.D(np.asarray(problem.params.rest_angles_rad)))
    return max(FIELD_SCALE_FLOOR, speed / math.sqrt(max(d_rest, problem.delta, D_SCALE_FLOOR)))


def _collocation(problem: Problem, grid: Grid) -> CollocationData:
    d = grid.degree
    tau = np.asarray(ca.collocation_points(d, grid.scheme), dtype=float)
    Cm, Dm, Bm = (np.asarray(v, dtype=float) for v in ca.collocation_coeff(list(tau)))
    mesh = grid.mesh(problem.T_nd)
    h = np.diff(mesh)
    t_colloc = (mesh[:-1, None] + tau[None, :] * h[:, None]).ravel()
    return CollocationData(tau, Cm, Dm.ravel(), Bm.ravel(), mesh, h, t_colloc)


# ---- one element's constraints (memoised per swimmer, degree, scheme, mode, field scale) --
ELEMENT_CACHE_SIZE: int = 32
"""Element Function sets kept per process (one per swimmer, degree, scheme, tube or not,
and field scale)."""
ELEMENT_NAMES: tuple[str, ...] = ("elem_c", "elem_J", "elem_H", "elem_JTlam")
"""The element Functions: constraints, Jacobian nonzeros, upper-Hessian nonzeros of λᵀc, and
Jᵀλ (the element's part of the gradient of the Lagrangian, for fatrop)."""


@dataclass(frozen=True)
class _SwimmerKey:
    """Hashable by the swimmer's parameters (its Functions are derived from them alone),
    carrying the model that builds the element Functions the first time."""

    params: Any
    model: Any = field(compare=False, hash=False)


@dataclass(frozen=True)
class _ElementConstraints:
    """One element's constraints as SX Functions of v = [X_start, X_1..X_d, X_end, U] and
    q = [h, p_ref at the d points], with the sparsity of their derivatives."""

    functions: dict[str, ca.Function]  # elem_c, elem_J, elem_H (interpreted SX Functions)
    symbols: tuple[ca.SX, ca.SX, ca.SX, ca.SX]  # v, q, λ and the element Jacobian (for elem_JTlam)
    J_triplets: tuple[np.ndarray, np.ndarray]
    H_triplets: tuple[np.ndarray, np.ndarray]
    nv: int
    nq: int
    nc: int
    n_dyn: int
    nD: int


@functools.lru_cache(maxsize=ELEMENT_CACHE_SIZE)
def _element_constraints(key: _SwimmerKey, degree: int, scheme: str, tube: bool, fs: float) -> _ElementConstraints:
    """Collocation residuals, continuity, D(α_j) and the tube of one element.

    They depend on the swimmer, the degree, the scheme, whether there is a tube and the
    field scale ``fs`` (a constant of the expressions, as it always was: a parameter
    instead changes the rounding of the products, and one regression scenario, bad_line,
    is sensitive enough to end in another local optimum): the element length and the
    reference enter through q, so one set of Functions (and its compiled code) serves
    every N and grid of a problem: the levels of a cascade, the rounds of a refinement."""
    model = key.model
    nx, d = model.nx, degree
    legendre = scheme == "legendre"
    tau = np.asarray(ca.collocation_points(d, scheme), dtype=float)
    Cm, Dm, _ = (np.asarray(v, dtype=float) for v in ca.collocation_coeff(list(tau)))
    Dm = Dm.ravel()
    nv = nx * (d + 2) + 2
    nq = 1 + 2 * d
    v = ca.SX.sym("v", nv)
    q = ca.SX.sym("q", nq)
    Xs = v[0:nx]
    Xc_e = [v[nx * (1 + j) : nx * (2 + j)] for j in range(d)]
    Xe = v[nx * (d + 1) : nx * (d + 2)]
    He_sym = fs * v[nx * (d + 2) :]
    parts_e = element_defects(Xs, Xc_e, Xe, Cm, Dm, lambda Z, Zdot: model.residual(Z, Zdot, He_sym), q[0])
    n_dyn = nx * (d + 1)
    D_args = [Xc_e[j][3:] for j in range(d)] + ([Xe[3:]] if legendre else [])
    parts_e += [model.D(a) for a in D_args]
    if tube:
        parts_e += [ca.sumsqr(Xc_e[j][0:2] - q[1 + 2 * j : 3 + 2 * j]) for j in range(d)]
    c_e = ca.vertcat(*parts_e)
    nc = c_e.numel()
    lam_e = ca.SX.sym("lam", nc)
    J_e = ca.jacobian(c_e, v)
    H_e = ca.triu(ca.hessian(ca.dot(lam_e, c_e), v)[0])
    # common subexpressions merged (the same values, bit for bit): on the benchmark grid
    # 18 % fewer instructions in the Hessian, 36 % in the Jacobian, 33 % in c
    funs = {
        "elem_c": ca.Function("elem_c", [v, q], [ca.cse(c_e)]),
        "elem_J": ca.Function("elem_J", [v, q], [ca.cse(ca.vertcat(*J_e.nonzeros()))]),
        "elem_H": ca.Function("elem_H", [v, q, lam_e], [ca.cse(ca.vertcat(*H_e.nonzeros()))]),
    }
    return _ElementConstraints(funs, (v, q, lam_e, J_e), triplets(J_e.sparsity()), triplets(H_e.sparsity()),
                               nv, nq, nc, n_dyn, len(D_args))


@functools.lru_cache(maxsize=ELEMENT_CACHE_SIZE)
def _element_function(key: _SwimmerKey, degree: int, scheme: str, tube: bool, fs: float, name: str) -> ca.Function:
    """One element Function by name: those of :func:`_element_constraints`, and elem_JTlam
    (Jᵀλ, only the stage order needs it), built on first use."""
    el = _element_constraints(key, degree, scheme, tube, fs)
    if name in el.functions:
        return el.functions[name]
    v, q, lam_e, J_e = el.symbols
    return ca.Function("elem_JTlam", [v, q, lam_e], [ca.cse(ca.mtimes(J_e.T, lam_e))])


@functools.lru_cache(maxsize=ELEMENT_CACHE_SIZE)
def _element_sources(key: _SwimmerKey, degree: int, scheme: str, tube: bool, fs: float, names: tuple[str, ...]) -> tuple[tuple[str, str], ...]:
    """The C sources of the named element Functions (memoised with them)."""
    return tuple((n, jitcache.c_source(_element_function(key, degree, scheme, tube, fs, n))) for n in names)


@functools.lru_cache(maxsize=ELEMENT_CACHE_SIZE)
def _element_compiled(key: _SwimmerKey, degree: int, scheme: str, tube: bool, fs: float, names: tuple[str, ...],
                      compiler: str, flags: tuple[str, ...]) -> jitcache.Compiled:
    """The named element Functions compiled (on-disk cache of :mod:`ocp.jit`), memoised per
    process; a failure is memoised too (not retried in the same process)."""
    return jitcache.compile_functions(dict(_element_sources(key, degree, scheme, tube, fs, names)), compiler, flags)


def clear_element_cache() -> None:
    """Forget the element Functions built (and loaded) in this process: the next
    transcription builds them as a fresh process would (benchmarks measure both)."""
    for f in (_element_constraints, _element_function, _element_sources, _element_compiled):
        f.cache_clear()


def element_functions_cached(problem: Problem, grid: Grid, names: tuple[str, ...] = ELEMENT_NAMES[:3]) -> bool:
    """True when the compiled element Functions of (problem, grid) are in the on-disk cache
    (then jit costs only loading them)."""
    key = _SwimmerKey(problem.params, problem.model)
    srcs = dict(_element_sources(key, grid.degree, grid.scheme, problem.mode == "tube", field_scale_for(problem), names))
    return jitcache.is_cached(srcs, JIT_COMPILER, JIT_FLAGS)


def _element_functions(problem: Problem, grid: Grid, fs: float, use_jit: bool, names: tuple[str, ...]
                       ) -> tuple[_ElementConstraints, dict[str, ca.Function]]:
    """The element constraints and the Functions to evaluate (compiled when ``use_jit`` and
    compiling works; otherwise interpreted, after a one-line notice)."""
    key = _SwimmerKey(problem.params, problem.model)
    tube = problem.mode == "tube"
    el = _element_constraints(key, grid.degree, grid.scheme, tube, fs)
    funs = {n: _element_function(key, grid.degree, grid.scheme, tube, fs, n) for n in names}
    if use_jit:
        res = _element_compiled(key, grid.degree, grid.scheme, tube, fs, names, JIT_COMPILER, JIT_FLAGS)
        if res.functions is None:
            logging.getLogger(__name__).warning("jit: %s; using CasADi's interpreter instead", res.failure)
        else:
            funs = dict(res.functions)
    return el, funs


def _global_row_counts(problem: Problem, grid: Grid) -> dict[str, int]:
    """Rows of each global block, in their canonical order."""
    out = {}
    if problem.mode == "exact":
        out["exact"] = 2 * grid.N
    elif problem.mode == "point":
        out["point"] = 2
    if problem.hmax_mT is not None:
        out["hmax"] = grid.N
    return out


def stage_order(problem: Problem, grid: Grid, nx: int, nc: int, n_dyn: int) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """The stage order of the variables and constraints, as fatrop's structure detection
    reads an optimal-control NLP.

    Variables stage by stage, [x_0, u_0, x_1, u_1, …, x_N]: x_k the state at the start of
    control interval k; u_k = (H_k, then for each element of the interval its collocation
    states and, from the second element on, the state at its start). Constraints stage by
    stage: first the nx gap-closing rows x_{k+1} − x_end(x_k, u_k) (the continuity rows of
    the interval's last element, +1 on x_{k+1}), then every other row of the interval
    (collocation residuals, inner continuity, D, tube, |H| ≤ Hmax) and the exact-mode row
    on x_k; the rows on x_N (exact, point) last. Radau only: Legendre's D row at an element
    end depends on x_{k+1}.

    Returns (order_x, order_g, nu): order_x[i] is the canonical variable at w[i], order_g[i]
    the canonical row of g's row i, nu[k] the controls of stage k."""
    if grid.scheme != "radau":
        raise ValueError(f"the stage order needs scheme 'radau' (Legendre's D row at an element end couples two stages), got {grid.scheme!r}")
    N, d = grid.N, grid.degree
    cnt = grid.per_interval
    ends = np.cumsum(cnt)
    starts = ends - cnt
    Ne = int(ends[-1])
    K = Ne + 1
    base_c, base_u = K * nx, K * nx + Ne * d * nx
    glob = _global_row_counts(problem, grid)
    goff: dict[str, int] = {}
    off = Ne * nc
    for name, n in glob.items():
        goff[name] = off
        off += n
    xs: list[np.ndarray] = []
    gs: list[np.ndarray] = []
    nu: list[int] = []
    ar_nx = np.arange(nx)
    for k in range(N):
        e0, e1 = int(starts[k]), int(ends[k])
        xs.append(e0 * nx + ar_nx)
        u = [base_u + 2 * k + np.arange(2)]
        for e in range(e0, e1):
            u.append(base_c + e * d * nx + np.arange(d * nx))
            if e > e0:
                u.append(e * nx + ar_nx)
        nu.append(int(sum(a.size for a in u)))
        xs += u
        last = e1 - 1
        gap = last * nc + d * nx + ar_nx
        gs.append(gap)
        for e in range(e0, e1):
            rows = e * nc + np.arange(nc)
            if e == last:
                rows = rows[(rows < gap[0]) | (rows > gap[-1])]
            gs.append(rows)
        if "exact" in goff and k >= 1:
            gs.append(goff["exact"] + 2 * (k - 1) + np.arange(2))
        if "hmax" in goff:
            gs.append(np.array([goff["hmax"] + k]))
    xs.append((K - 1) * nx + ar_nx)
    nu.append(0)
    if "exact" in goff:
        gs.append(goff["exact"] + 2 * (N - 1) + np.arange(2))
    if "point" in goff:
        gs.append(goff["point"] + np.arange(2))
    return np.concatenate(xs), np.concatenate(gs), nu


@dataclass(frozen=True)
class _GlobalTerms:
    """The objective and the few constraints coupling many elements, SX of w, with their
    derivative Functions and sparsity."""

    ws: ca.SX
    energy: ca.SX
    track: ca.SX
    blocks: list[tuple[str, ca.SX, np.ndarray, np.ndarray]]  # (name, g, lbg, ubg)
    f: ca.Function
    grad_f: ca.Function
    g: ca.Function
    J: ca.Function
    H: ca.Function
    JTlam: ca.Function
    J_triplets: tuple[np.ndarray, np.ndarray]
    H_triplets: tuple[np.ndarray, np.ndarray]
    ng: int


def _global_terms(problem: Problem, grid: Grid, lay: Layout, co: CollocationData, fs: float,
                  p_ref_c: np.ndarray | None, p_ref_m: np.ndarray | None) -> _GlobalTerms:
    """Objective (energy, penalty), exact/point conditions and |H| ≤ Hmax."""
    sc = problem.params.scales
    K = lay.K
    ws = ca.SX.sym("w", lay.n_w)
    Xm, Xc, U = lay.unpack(ws)
    hk = problem.T_nd / grid.N
    energy = hk * fs**2 * ca.sumsqr(U)
    track = ca.SX(0)
    if problem.mode == "penalty":
        quad = np.kron(co.h, co.B)  # h_e B_j, element-major like the rows of Xc
        err2 = ca.sum2((Xc[:, 0:2] - ca.DM(p_ref_c)) ** 2)
        track = problem.weight * ca.dot(err2, ca.DM(quad))
    f_expr = energy + track
    glob: list[tuple[str, ca.SX, np.ndarray, np.ndarray]] = []
    if problem.mode == "exact":
        ends = np.cumsum(grid.per_interval).tolist()  # mesh index of each control end
        g_ex = ca.vec((Xm[ends, 0:2] - ca.DM(p_ref_m[ends])).T)
        glob.append(("exact", g_ex, np.zeros(g_ex.numel()), np.zeros(g_ex.numel())))
    elif problem.mode == "point":
        target = np.asarray(problem.target_um) / sc.length_um
        g_pt = (Xm[K - 1, 0:2] - ca.DM(target).T).T
        glob.append(("point", g_pt, np.zeros(2), np.zeros(2)))
    if problem.hmax_mT is not None:
        hmax = problem.hmax_mT / sc.field_mT / fs
        g_h = ca.sum2(U**2)
        glob.append(("hmax", g_h, np.full(grid.N, -np.inf), np.full(grid.N, hmax**2)))
    g_glob = ca.vertcat(*[b[1] for b in glob]) if glob else ca.SX(0, 1)
    ng_glob = g_glob.numel()
    lam_glob = ca.SX.sym("lam_glob", ng_glob)
    sigma = ca.SX.sym("sigma")
    Jg = ca.jacobian(g_glob, ws)
    Hg = ca.triu(ca.hessian(sigma * f_expr + ca.dot(lam_glob, g_glob), ws)[0])
    grad_f = ca.gradient(f_expr, ws)
    return _GlobalTerms(
        ws=ws,
        energy=energy,
        track=track,
        blocks=glob,
        f=ca.Function("f", [ws], [f_expr]),
        grad_f=ca.Function("gradf", [ws], [f_expr, grad_f]),
        g=ca.Function("g_glob", [ws], [g_glob]),
        J=ca.Function("J_glob", [ws], [ca.vertcat(*Jg.nonzeros()) if Jg.nnz() else ca.SX(0, 1)]),
        H=ca.Function("H_glob", [ws, sigma, lam_glob], [ca.vertcat(*Hg.nonzeros()) if Hg.nnz() else ca.SX(0, 1)]),
        JTlam=ca.Function("JTlam_glob", [ws, sigma, lam_glob], [sigma * grad_f + ca.mtimes(Jg.T, lam_glob)]),
        J_triplets=triplets(Jg.sparsity()),
        H_triplets=triplets(Hg.sparsity()),
        ng=ng_glob,
    )


@dataclass(frozen=True)
class _Assembled:
    nlp: dict[str, ca.MX]
    derivatives: dict[str, ca.Function]
    stage_derivatives: dict[str, ca.Function] | None


def _assemble(lay: Layout, el: _ElementConstraints, funs: dict[str, ca.Function], gl: _GlobalTerms,
              V_idx: np.ndarray, Q: np.ndarray, row_order: np.ndarray | None) -> _Assembled:
    """The MX NLP {x, f, g} and its derivatives (grad_f, jac_g, hess_lag; with a stage
    order also fatrop's): element blocks mapped over the elements and summed into the
    global sparse matrices (:func:`ocp.assembly.assemble`). ``V_idx`` holds positions in w;
    rows are placed at their position in ``row_order`` (canonical when None)."""
    blocks = ElementBlocks(c=funs["elem_c"], J=funs["elem_J"], H=funs["elem_H"], J_triplets=el.J_triplets,
                           H_triplets=el.H_triplets, nc=el.nc, c_nlp=el.functions["elem_c"])
    glob = GlobalBlocks(g=lambda x, p: gl.g(x), J=lambda x, p: gl.J(x), H=lambda x, p, s, lam: gl.H(x, s, lam),
                        J_triplets=gl.J_triplets, H_triplets=gl.H_triplets, ng=gl.ng)
    a = assemble(lay.n_w, 0, V_idx, Q, blocks, glob, row_order)
    x, p, lam_f, lam_g = a.x, a.p, a.lam_f, a.lam_g
    grad_f = ca.Function("grad_f", [x, p], list(gl.grad_f(x)), ["x", "p"], ["f", "grad_f_x"])
    nlp = {"x": x, "f": gl.f(x), "g": a.g}
    stage = None
    if row_order is not None:
        # fatrop's signatures: the full symmetric Hessian (each off-diagonal triplet
        # mirrored) and the gradient of the Lagrangian σ∇f + Jᵀλ (element parts summed)
        rows, cols = a.hess_rows, a.hess_cols
        off = rows != cols
        spS, AS = assembly_matrix(lay.n_w, lay.n_w, np.concatenate([rows, cols[off]]), np.concatenate([cols, rows[off]]))
        S_nz = ca.vertcat(a.H_nz, a.H_nz[np.nonzero(off)[0].tolist()])
        gv = V_idx.ravel(order="F")  # element e's v entries, element-major, like JTl
        spL, AL = assembly_matrix(lay.n_w, 1, gv, np.zeros_like(gv))
        JTl = ca.vec(funs["elem_JTlam"].map(lay.Ne, *MAP_PARALLELIZATION)(a.Vx, ca.DM(Q), a.lam_el))
        grad_L = ca.densify(ca.MX(spL, ca.mtimes(AL, JTl))) + gl.JTlam(x, lam_f, a.lam_canonical[a.ng_el:])
        stage = {
            "nlp_grad_f": ca.Function("nlp_grad_f", [x, p], [gl.grad_f(x)[1]], ["x", "p"], ["grad_f_x"]),
            "nlp_jac_g": ca.Function("nlp_jac_g", [x, p], [a.g_fast, a.jac], ["x", "p"], ["g", "jac_g_x"]),
            "nlp_hess_l": ca.Function(
                "nlp_hess_l", [x, p, lam_f, lam_g], [grad_L, ca.MX(spS, ca.mtimes(AS, S_nz))],
                ["x", "p", "lam_f", "lam_g"], ["grad_gamma_x", "hess_gamma_x_x"],
            ),
        }
    return _Assembled(nlp, {"grad_f": grad_f, "jac_g": a.jac_g(), "hess_lag": a.hess_lag()}, stage)


def _bounds(problem: Problem, grid: Grid, lay: Layout, el: _ElementConstraints, gl: _GlobalTerms
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, slice]]:
    """lbx, ubx (in w's order), lbg, ubg (canonical rows) and the names of the blocks of g."""
    sc = problem.params.scales
    nx, d, Ne, K = lay.nx, lay.d, lay.Ne, lay.K
    tube = problem.mode == "tube"
    lbg_parts = [np.zeros(el.n_dyn), np.full(el.nD, problem.delta)]
    ubg_parts = [np.zeros(el.n_dyn), np.full(el.nD, np.inf)]
    eps2 = (problem.eps_um / sc.length_um) ** 2 if tube else 0.0
    if tube:
        lbg_parts.append(np.full(d, -np.inf))
        ubg_parts.append(np.full(d, eps2))
    lbg = np.concatenate([np.tile(np.concatenate(lbg_parts), Ne)] + [b[2] for b in gl.blocks])
    ubg = np.concatenate([np.tile(np.concatenate(ubg_parts), Ne)] + [b[3] for b in gl.blocks])
    ng_el = el.nc * Ne
    g_blocks = {"elements": slice(0, ng_el)}
    off = ng_el
    for name, expr, _, _ in gl.blocks:
        g_blocks[name] = slice(off, off + expr.numel())
        off += expr.numel()
    lim = math.pi - problem.alpha_margin_rad
    lo_m = np.full((K, nx), -np.inf)
    hi_m = np.full((K, nx), np.inf)
    lo_m[:, 3:], hi_m[:, 3:] = -lim, lim
    z0 = problem.initial_state_nd
    lo_m[0], hi_m[0] = z0, z0
    if problem.free_orientation:
        lo_m[0, 2], hi_m[0, 2] = -np.inf, np.inf
    if problem.rest_at_end:
        rest = np.asarray(problem.params.rest_angles_rad)
        lo_m[-1, 3:], hi_m[-1, 3:] = rest, rest
    lo_c = np.full((Ne * d, nx), -np.inf)
    hi_c = np.full((Ne * d, nx), np.inf)
    lo_c[:, 3:], hi_c[:, 3:] = -lim, lim
    lo_u = np.full((grid.N, 2), -np.inf)
    hi_u = np.full((grid.N, 2), np.inf)
    return lay.pack(lo_m, lo_c, lo_u), lay.pack(hi_m, hi_c, hi_u), lbg, ubg, g_blocks


def transcribe(problem: Problem, grid: Grid = Grid(), *, jit: bool = False, order: str = "canonical") -> Transcription:
    """Build the NLP of ``problem`` on ``grid`` (see :class:`Layout` for w).

    The constraints of each element (collocation residuals, continuity, D(α_j), the
    tube) are one small SX Function of the element's own unknowns, mapped over the
    elements; its Jacobian and the Hessian of its Lagrangian are taken per element and
    summed into the global sparse matrices, so evaluation and build costs grow linearly
    in the number of elements. The element Functions depend on the swimmer, degree,
    scheme, mode and field scale only and are built once per process for each (and, with
    ``jit``, compiled once per machine: the on-disk cache of :mod:`ocp.jit`). The few global
    terms (objective, exact/point conditions, |H| ≤ Hmax) are SX of w. ``jit`` compiles
    the element Functions with JIT_COMPILER (on the benchmark grid 6x less time in
    function evaluations; bit-identical values); without a working compiler it logs one
    warning line and builds without jit. ``order="stage"`` lays w and g out stage by
    stage (:func:`stage_order`) and adds fatrop's derivative Functions.

    Steps: the collocation grid and coefficients, one element's constraints, the index
    map of every element's unknowns in w, the global terms, the assembly, the bounds.
    """
    if order not in ORDERS:
        raise ValueError(f"order must be one of {ORDERS}, got {order!r}")
    t_start = time.perf_counter()
    nx = problem.model.nx
    co = _collocation(problem, grid)
    fs = field_scale_for(problem)
    p_ref_c = p_ref_m = None
    if problem.path is not None:
        pf = problem.path.functions(problem.params.scales)
        p_ref_c = np.array(pf.p.map(co.t_colloc.size)(co.t_colloc.reshape(1, -1))).T  # Ne·d × 2
        p_ref_m = np.array(pf.p.map(co.mesh.size)(co.mesh.reshape(1, -1))).T  # K × 2
    names = ELEMENT_NAMES if order == "stage" else ELEMENT_NAMES[:3]
    el, funs = _element_functions(problem, grid, fs, jit, names)
    order_x = order_g = None
    position = None
    if order == "stage":
        order_x, order_g, _ = stage_order(problem, grid, nx, el.nc, el.n_dyn)
        position = np.argsort(order_x)
    lay = Layout(nx=nx, K=grid.n_elements + 1, Ne=grid.n_elements, d=grid.degree, N=grid.N, position=position)
    V_idx = element_index_map(lay, np.repeat(np.arange(grid.N), grid.per_interval))
    if position is not None:
        V_idx = position[V_idx]
    Q = np.zeros((el.nq, lay.Ne))
    Q[0] = co.h
    if p_ref_c is not None:
        Q[1:] = p_ref_c.reshape(lay.Ne, 2 * grid.degree).T
    gl = _global_terms(problem, grid, lay, co, fs, p_ref_c, p_ref_m)
    asm = _assemble(lay, el, funs, gl, V_idx, Q, order_g)
    lbx, ubx, lbg, ubg, g_blocks = _bounds(problem, grid, lay, el, gl)
    if order_g is not None:
        lbg, ubg = lbg[order_g], ubg[order_g]
    return Transcription(
        problem=problem,
        grid=grid,
        layout=lay,
        nlp=asm.nlp,
        derivatives=asm.derivatives,
        element_functions={"c": funs["elem_c"], "J": funs["elem_J"], "H": funs["elem_H"]},
        lbx=lbx,
        ubx=ubx,
        lbg=lbg,
        ubg=ubg,
        **{f.name: getattr(co, f.name) for f in fields(CollocationData)},
        field_scale=fs,
        p_ref_colloc=p_ref_c,
        p_ref_mesh=p_ref_m,
        g_blocks=g_blocks,
        element_layout={"n_dyn": el.n_dyn, "nD": el.nD, "nc": el.nc, "tube": problem.mode == "tube"},
        energy_function=ca.Function("energy", [gl.ws], [gl.energy]),
        tracking_function=ca.Function("track", [gl.ws], [gl.track]),
        order=order,
        row_order=order_g,
        stage_derivatives=asm.stage_derivatives,
        build_time_s=time.perf_counter() - t_start,
    )
