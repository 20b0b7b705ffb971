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

import logging
import math
import os
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass, fields
from typing import Any

import casadi as ca
import numpy as np

from ocp.problem import Problem
from ocp.solution import Solution, D_along

SCHEMES: tuple[str, ...] = ("radau", "legendre")
MAX_DEGREE: int = 9
"""Highest degree casadi.collocation_points supplies."""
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


MAX_GRADING: float = 1e3
"""Largest ratio of consecutive element lengths: beyond it the shortest elements of a control
interval fall towards round-off of the interval (found by fuzzing: 9e15 gave zero-length ones)."""


@dataclass(frozen=True)
class Grid:
    """The collocation grid.

    The default (Radau, degree 4, two elements per control interval, the first a fifth
    of it) was chosen by re-simulation: on the benchmark problem (100 τ circle, penalty
    mode, N = 100) its re-simulated position error is 4e-4 ℓ, against 8e-3 ℓ for the
    textbook Radau degree 3 with one element (tests/test_ocp.py checks that the error
    falls with N and stays below the verdict's default tolerance, 1e-3 ℓ, at N = 100).

    Attributes:
        N: number of control intervals (fields constant on each), ≥ 1.
        degree: collocation polynomial degree d, 1 … 9.
        scheme: "radau" (stiffly accurate, L-stable) or "legendre".
        elements: collocation elements per control interval, ≥ 1.
        grading: ratio of consecutive element lengths inside a control interval (≥ 1;
            1 is uniform; > 1 puts the shortest element right after the field jump).
    """

    N: int = 100
    degree: int = 4
    scheme: str = "radau"
    elements: int = 2
    grading: float = 4.0

    def __post_init__(self) -> None:
        for name in ("N", "degree", "elements"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
            object.__setattr__(self, name, int(v))
        if self.degree > MAX_DEGREE:
            raise ValueError(f"degree must be at most {MAX_DEGREE}, got {self.degree!r}")
        if self.scheme not in SCHEMES:
            raise ValueError(f"scheme must be one of {SCHEMES}, got {self.scheme!r}")
        if isinstance(self.grading, bool) or not isinstance(self.grading, (int, float, np.integer, np.floating)):
            raise ValueError(f"grading must be a finite number >= 1, got {self.grading!r}")
        g = float(self.grading)
        if not math.isfinite(g) or g < 1.0 or g > MAX_GRADING:
            raise ValueError(f"grading must be a number in [1, {MAX_GRADING:g}], got {self.grading!r}")
        object.__setattr__(self, "grading", g)

    @property
    def n_elements(self) -> int:
        """Total number of collocation elements N·elements."""
        return self.N * self.elements

    def element_fractions(self) -> np.ndarray:
        """Element lengths inside one control interval, as fractions summing to 1."""
        w = self.grading ** np.arange(self.elements)
        return w / w.sum()

    def mesh(self, T: float) -> np.ndarray:
        """Element boundaries (N·elements + 1,) on [0, T] (T in any unit)."""
        h = T / self.N
        local = np.concatenate([[0.0], np.cumsum(self.element_fractions())])[:-1]
        starts = (np.arange(self.N)[:, None] * h + local[None, :] * h).ravel()
        return np.concatenate([starts, [T]])

    def halved(self) -> "Grid":
        """The same grid with N/2 control intervals (at least 1)."""
        return Grid(max(1, self.N // 2), self.degree, self.scheme, self.elements, self.grading)


@dataclass(frozen=True)
class Layout:
    """Where each unknown sits in the decision vector w (the one place it is written).

    w = [ Xm ; Xc ; U ], each block stored row-major:

    * Xm, shape (K, nx), K = N·elements + 1: the state at each element boundary t_e
      (Xm[0] is Z0; only θ(0) is free when the orientation is free);
    * Xc, shape (Ne, d, nx), Ne = N·elements: the state at collocation point j of
      element e, time t_e + τ_j h_e;
    * U, shape (N, 2): the body-frame field (H∥, H⊥) on control interval k, divided by
      the field scale (H = field_scale · U, units H₀).

    Element e belongs to control interval e // elements. States are nondimensional
    (x, y in ℓ; θ, α in rad).
    """

    nx: int
    K: int
    Ne: int
    d: int
    N: int

    @property
    def n_w(self) -> int:
        """Length of w."""
        return self.K * self.nx + self.Ne * self.d * self.nx + 2 * self.N

    def _slices(self) -> tuple[slice, slice, slice]:
        a = self.K * self.nx
        b = a + self.Ne * self.d * self.nx
        return slice(0, a), slice(a, b), slice(b, b + 2 * self.N)

    def unpack(self, w: Any) -> tuple[Any, Any, Any]:
        """(Xm (K, nx), Xc (Ne·d, nx), U (N, 2)) from w, numpy or CasADi alike.

        For CasADi input the same shapes are returned as SX/DM matrices (row r of Xc is
        collocation point r % d of element r // d).
        """
        sm, sc, su = self._slices()
        if isinstance(w, (ca.SX, ca.MX, ca.DM)):
            # column-major reshape of a row-major block: (nx, K) then transpose
            return (
                ca.reshape(w[sm], self.nx, self.K).T,
                ca.reshape(w[sc], self.nx, self.Ne * self.d).T,
                ca.reshape(w[su], 2, self.N).T,
            )
        arr = np.asarray(w, dtype=float).ravel()
        return (
            arr[sm].reshape(self.K, self.nx),
            arr[sc].reshape(self.Ne * self.d, self.nx),
            arr[su].reshape(self.N, 2),
        )

    def pack(self, Xm: np.ndarray, Xc: np.ndarray, U: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`unpack` for numpy arrays."""
        return np.concatenate([np.ravel(Xm), np.ravel(Xc), np.ravel(U)])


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


@dataclass(frozen=True)
class Transcription(CollocationData):
    """The NLP of one (problem, grid).

    Attributes:
        problem, grid, layout: what was transcribed and how w is laid out.
        nlp: {"x", "f", "g"} MX expressions of w.
        derivatives: {"grad_f", "jac_g", "hess_lag"}: the assembled derivative
            Functions, passed to nlpsol.
        element_functions: {"c", "J", "H"}: one element's constraints, their Jacobian
            nonzeros and the nonzeros of the upper Hessian of λᵀc.
        element_layout: per-element constraint rows (n_dyn residual+continuity rows,
            nD D rows, then d tube rows in tube mode), nc rows in all.
        lbx, ubx, lbg, ubg: bounds (numpy).
        tau, C, Dc, B, mesh, h, t_colloc: see :class:`CollocationData`.
        field_scale: H = field_scale · U (units H₀).
        p_ref_colloc, p_ref_mesh: the reference at collocation and mesh times (ℓ) or None.
        g_blocks: name → slice of g, for diagnostics.
        energy_function, tracking_function: the Functions w → the two terms of the
            objective (energy ∫|H|²dt, penalty w∫|p − p_ref|²dt), nondimensional.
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
    build_time_s: float = 0.0

    @property
    def control_of_element(self) -> np.ndarray:
        """Control-interval index of each element."""
        return np.arange(self.layout.Ne) // self.grid.elements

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
                "grid": {
                    "N": self.grid.N,
                    "degree": self.grid.degree,
                    "scheme": self.grid.scheme,
                    "elements": self.grid.elements,
                    "grading": self.grid.grading,
                },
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


def _assembly(nrow: int, ncol: int, rows: np.ndarray, cols: np.ndarray) -> tuple[ca.Sparsity, ca.DM]:
    """Global sparsity of the triplets (rows, cols) and the 0/1 matrix summing each
    triplet's value into its nonzero (duplicates add up)."""
    keys = cols.astype(np.int64) * nrow + rows.astype(np.int64)
    uniq, where = np.unique(keys, return_inverse=True)
    sp = ca.Sparsity.triplet(nrow, ncol, (uniq % nrow).tolist(), (uniq // nrow).tolist())
    ntrip = rows.size
    A = ca.DM(ca.Sparsity.triplet(uniq.size, ntrip, where.tolist(), list(range(ntrip))), 1.0)
    return sp, A


def _jit_compile(funs: dict[str, ca.Function]) -> dict[str, ca.Function] | None:
    """The same Functions compiled to C by JIT_COMPILER (one compiler process per
    Function, run in parallel), or None, after a one-line notice, when there is no
    compiler or compiling fails (the caller then keeps the interpreted Functions).
    The compiled Functions have no derivatives: they serve the hand-assembled jac_g and
    hess_lag only."""
    log = logging.getLogger(__name__)
    cc = shutil.which(JIT_COMPILER)
    if cc is None:
        log.warning("jit: no C compiler %r on PATH; using CasADi's interpreter instead", JIT_COMPILER)
        return None
    out: dict[str, ca.Function] = {}
    with tempfile.TemporaryDirectory(prefix="ocp_jit_") as tmp:
        jobs = []
        for name, f in funs.items():
            cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
            cg.add(f)
            cg.generate(tmp + os.sep)
            src, lib = os.path.join(tmp, f"{name}.c"), os.path.join(tmp, f"{name}.so")
            cmd = [cc, *JIT_FLAGS, src, "-o", lib, "-lm"]
            jobs.append((name, lib, subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)))
        failed = ""
        for name, lib, proc in jobs:
            _, err = proc.communicate()
            if proc.returncode != 0:
                failed = failed or f"{name}: {err.strip().splitlines()[-1] if err.strip() else proc.returncode}"
            elif not failed:
                out[name] = ca.external(name, lib)  # loaded now, so the file may go
        if failed:
            log.warning("jit: compiling failed (%s); using CasADi's interpreter instead", failed)
            return None
    return out


def _triplets(sp: ca.Sparsity) -> tuple[np.ndarray, np.ndarray]:
    r, c = sp.get_triplet()
    return np.asarray(r, dtype=np.int64), np.asarray(c, dtype=np.int64)


def _collocation(problem: Problem, grid: Grid) -> CollocationData:
    d = grid.degree
    tau = np.asarray(ca.collocation_points(d, grid.scheme), dtype=float)
    Cm, Dm, Bm = (np.asarray(v, dtype=float) for v in ca.collocation_coeff(list(tau)))
    mesh = grid.mesh(problem.T_nd)
    h = np.diff(mesh)
    t_colloc = (mesh[:-1, None] + tau[None, :] * h[:, None]).ravel()
    return CollocationData(tau, Cm, Dm.ravel(), Bm.ravel(), mesh, h, t_colloc)


@dataclass(frozen=True)
class _ElementConstraints:
    """One element's constraints as SX Functions of v = [X_start, X_1..X_d, X_end, U] and
    q = [h, p_ref at the d points], with the sparsity of their derivatives."""

    functions: dict[str, ca.Function]  # "elem_c", "elem_J", "elem_H" (maybe compiled)
    c_sx: ca.Function  # elem_c, interpreted: it keeps its derivatives
    J_triplets: tuple[np.ndarray, np.ndarray]
    H_triplets: tuple[np.ndarray, np.ndarray]
    nv: int
    nc: int
    n_dyn: int
    nD: int


def _element_constraints(problem: Problem, grid: Grid, co: CollocationData, fs: float, jit: bool) -> _ElementConstraints:
    """Collocation residuals, continuity, D(α_j) and the tube of one element."""
    model = problem.model
    nx, d = model.nx, grid.degree
    legendre = grid.scheme == "legendre"
    Cm, Dm = co.C, co.Dc
    nv = nx * (d + 2) + 2
    v = ca.SX.sym("v", nv)
    q = ca.SX.sym("q", 1 + 2 * d)
    Xs = v[0:nx]
    Xc_e = [v[nx * (1 + j) : nx * (2 + j)] for j in range(d)]
    Xe = v[nx * (d + 1) : nx * (d + 2)]
    He_sym = fs * v[nx * (d + 2) :]
    parts_e = []
    for j in range(d):
        zdot = Cm[0, j] * Xs
        for r in range(d):
            zdot = zdot + Cm[r + 1, j] * Xc_e[r]
        parts_e.append(model.residual(Xc_e[j], zdot / q[0], He_sym))
    x_end = Dm[0] * Xs
    for r in range(d):
        x_end = x_end + Dm[r + 1] * Xc_e[r]
    parts_e.append(Xe - x_end)
    n_dyn = nx * (d + 1)
    D_args = [Xc_e[j][3:] for j in range(d)] + ([Xe[3:]] if legendre else [])
    parts_e += [model.D(a) for a in D_args]
    if problem.mode == "tube":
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
    c_sx = funs["elem_c"]
    if jit:
        funs = _jit_compile(funs) or funs
    return _ElementConstraints(funs, c_sx, _triplets(J_e.sparsity()), _triplets(H_e.sparsity()), nv, nc, n_dyn, len(D_args))


def _element_index_map(lay: Layout, grid: Grid, nv: int) -> np.ndarray:
    """V_idx (nv, Ne): where each element's v sits in w (see :class:`Layout`)."""
    nx, d, Ne, K, m = lay.nx, lay.d, lay.Ne, lay.K, grid.elements
    e_idx = np.arange(Ne)
    base_c, base_u = K * nx, K * nx + Ne * d * nx
    V_idx = np.empty((nv, Ne), dtype=np.int64)
    V_idx[0:nx] = e_idx[None, :] * nx + np.arange(nx)[:, None]
    for j in range(d):
        V_idx[nx * (1 + j) : nx * (2 + j)] = base_c + (e_idx[None, :] * d + j) * nx + np.arange(nx)[:, None]
    V_idx[nx * (d + 1) : nx * (d + 2)] = (e_idx[None, :] + 1) * nx + np.arange(nx)[:, None]
    V_idx[nx * (d + 2) :] = base_u + (e_idx[None, :] // m) * 2 + np.arange(2)[:, None]
    return V_idx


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
    J_triplets: tuple[np.ndarray, np.ndarray]
    H_triplets: tuple[np.ndarray, np.ndarray]
    ng: int


def _global_terms(problem: Problem, grid: Grid, lay: Layout, co: CollocationData, fs: float,
                  p_ref_c: np.ndarray | None, p_ref_m: np.ndarray | None) -> _GlobalTerms:
    """Objective (energy, penalty), exact/point conditions and |H| ≤ Hmax."""
    sc = problem.params.scales
    m, K = grid.elements, lay.K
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
        ends = (np.arange(1, grid.N + 1) * m).tolist()  # mesh index of each control end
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
    return _GlobalTerms(
        ws=ws,
        energy=energy,
        track=track,
        blocks=glob,
        f=ca.Function("f", [ws], [f_expr]),
        grad_f=ca.Function("gradf", [ws], [f_expr, ca.gradient(f_expr, ws)]),
        g=ca.Function("g_glob", [ws], [g_glob]),
        J=ca.Function("J_glob", [ws], [ca.vertcat(*Jg.nonzeros()) if Jg.nnz() else ca.SX(0, 1)]),
        H=ca.Function("H_glob", [ws, sigma, lam_glob], [ca.vertcat(*Hg.nonzeros()) if Hg.nnz() else ca.SX(0, 1)]),
        J_triplets=_triplets(Jg.sparsity()),
        H_triplets=_triplets(Hg.sparsity()),
        ng=ng_glob,
    )


def _assemble(lay: Layout, el: _ElementConstraints, gl: _GlobalTerms, V_idx: np.ndarray, Q: np.ndarray
              ) -> tuple[dict[str, ca.MX], dict[str, ca.Function]]:
    """The MX NLP {x, f, g} and its derivatives (grad_f, jac_g, hess_lag): element blocks
    mapped over the elements and summed into the global sparse matrices."""
    Ne, nc, nv = lay.Ne, el.nc, el.nv
    e_idx = np.arange(Ne)
    f_c, f_J, f_H = el.functions["elem_c"], el.functions["elem_J"], el.functions["elem_H"]
    Jr, Jc = el.J_triplets
    Hr, Hc = el.H_triplets
    Jgr, Jgc = gl.J_triplets
    Hgr, Hgc = gl.H_triplets
    ng_el = nc * Ne
    ng = ng_el + gl.ng
    x = ca.MX.sym("x", lay.n_w)
    p = ca.MX.sym("p", 0, 1)
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", ng)
    Vx = ca.reshape(x[V_idx.T.ravel().tolist()], nv, Ne)
    Qd = ca.DM(Q)
    par = ("serial", 1)  # measured: 'thread' with 2 threads was slower on 2 cores
    g_mx = ca.vertcat(ca.vec(el.c_sx.map(Ne, *par)(Vx, Qd)), gl.g(x))
    g_fast = ca.vertcat(ca.vec(f_c.map(Ne, *par)(Vx, Qd)), gl.g(x)) if f_c is not el.c_sx else g_mx
    # Jacobian: element rows e·nc + r, columns V_idx[c, e]
    rows = np.concatenate([(e_idx[None, :] * nc + Jr[:, None]).ravel(order="F"), ng_el + Jgr])
    cols = np.concatenate([V_idx[Jc, :].ravel(order="F"), Jgc])
    spJ, AJ = _assembly(ng, lay.n_w, rows, cols)
    J_nz = ca.vertcat(ca.vec(f_J.map(Ne, *par)(Vx, Qd)), gl.J(x))
    jac_g = ca.Function("jac_g", [x, p], [g_fast, ca.MX(spJ, ca.mtimes(AJ, J_nz))], ["x", "p"], ["g", "jac_g_x"])
    # Hessian (upper triangle): local (i, j) → global (min, max) of V_idx
    gi, gj = V_idx[Hr, :], V_idx[Hc, :]
    rows = np.concatenate([np.minimum(gi, gj).ravel(order="F"), np.minimum(Hgr, Hgc)])
    cols = np.concatenate([np.maximum(gi, gj).ravel(order="F"), np.maximum(Hgr, Hgc)])
    spH, AH = _assembly(lay.n_w, lay.n_w, rows, cols)
    lam_el = ca.reshape(lam_g[0:ng_el], nc, Ne)
    H_nz = ca.vertcat(ca.vec(f_H.map(Ne, *par)(Vx, Qd, lam_el)), gl.H(x, lam_f, lam_g[ng_el:]))
    hess_lag = ca.Function(
        "hess_lag", [x, p, lam_f, lam_g], [ca.MX(spH, ca.mtimes(AH, H_nz))], ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]
    )
    grad_f = ca.Function("grad_f", [x, p], list(gl.grad_f(x)), ["x", "p"], ["f", "grad_f_x"])
    nlp = {"x": x, "f": gl.f(x), "g": g_mx}
    return nlp, {"grad_f": grad_f, "jac_g": jac_g, "hess_lag": hess_lag}


def _bounds(problem: Problem, grid: Grid, lay: Layout, el: _ElementConstraints, gl: _GlobalTerms
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, slice]]:
    """lbx, ubx, lbg, ubg and the names of the blocks of g."""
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


def transcribe(problem: Problem, grid: Grid = Grid(), *, jit: bool = False) -> Transcription:
    """Build the NLP of ``problem`` on ``grid`` (see :class:`Layout` for w).

    The constraints of each element (collocation residuals, continuity, D(α_j), the
    tube) are one small SX Function of the element's own unknowns, mapped over the
    elements; its Jacobian and the Hessian of its Lagrangian are taken per element and
    summed into the global sparse matrices, so evaluation and build costs grow linearly
    in the number of elements. The few global terms (objective, exact/point conditions,
    |H| ≤ Hmax) are SX of w. ``jit`` compiles the element Functions with JIT_COMPILER
    (on the benchmark grid 6x less time in function evaluations, 2-3 s more to build;
    bit-identical values); without a working compiler it logs one warning line and
    builds without jit. Every element Function has its common subexpressions merged.

    Steps: the collocation grid and coefficients, one element's constraints, the index
    map of every element's unknowns in w, the global terms, the assembly, the bounds.
    """
    t_start = time.perf_counter()
    lay = Layout(nx=problem.model.nx, K=grid.n_elements + 1, Ne=grid.n_elements, d=grid.degree, N=grid.N)
    co = _collocation(problem, grid)
    fs = field_scale_for(problem)
    p_ref_c = p_ref_m = None
    if problem.path is not None:
        pf = problem.path.functions(problem.params.scales)
        p_ref_c = np.array(pf.p.map(co.t_colloc.size)(co.t_colloc.reshape(1, -1))).T  # Ne·d × 2
        p_ref_m = np.array(pf.p.map(co.mesh.size)(co.mesh.reshape(1, -1))).T  # K × 2
    el = _element_constraints(problem, grid, co, fs, jit)
    V_idx = _element_index_map(lay, grid, el.nv)
    Q = np.zeros((1 + 2 * grid.degree, lay.Ne))
    Q[0] = co.h
    if p_ref_c is not None:
        Q[1:] = p_ref_c.reshape(lay.Ne, 2 * grid.degree).T
    gl = _global_terms(problem, grid, lay, co, fs, p_ref_c, p_ref_m)
    nlp, derivatives = _assemble(lay, el, gl, V_idx, Q)
    lbx, ubx, lbg, ubg, g_blocks = _bounds(problem, grid, lay, el, gl)
    return Transcription(
        problem=problem,
        grid=grid,
        layout=lay,
        nlp=nlp,
        derivatives=derivatives,
        element_functions={"c": el.functions["elem_c"], "J": el.functions["elem_J"], "H": el.functions["elem_H"]},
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
        build_time_s=time.perf_counter() - t_start,
    )
