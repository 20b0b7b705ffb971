"""The sparse assembly of a collocation NLP from per-element blocks, shared by every
transcription (the tracking NLP of :mod:`ocp.collocation`, the gait cycle of
:mod:`ocp.gait.transcription`).

The constraints of one element are a small SX Function of the element's own unknowns v (its
start state, collocation states, end state, field, and anything else it needs); its Jacobian
and the Hessian of its Lagrangian are derived once, symbolically, per element, mapped over
the elements, and summed into the global sparse matrices through constant 0/1 assembly
matrices (:func:`assembly_matrix`), with the few global terms (objective, coupling
constraints) beside them. Here:

* :class:`Layout`: where each unknown sits in the decision vector w;
* :func:`element_index_map`: the position in w of each element's v;
* :func:`element_defects`: the collocation rows of one element;
* :func:`triplets`, :func:`assembly_matrix`: sparsity patterns and their summation matrices;
* :func:`assemble`: the MX constraints, the sparse Jacobian and the upper Hessian of the
  Lagrangian, for nlpsol's ``jac_g``/``hess_lag`` options.

Nondimensional (ℓ, τ, H₀) like the NLPs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

FIELD_COMPONENTS: int = 2
"""Unknowns of the field per control interval (H∥, H⊥ or Hx, Hy)."""
MAP_PARALLELIZATION: tuple[str, int] = ("serial", 1)
"""How the element Functions are mapped over the elements: measured, 'thread' with 2 threads
was slower on 2 cores."""


@dataclass(frozen=True)
class Layout:
    """Where each unknown sits in the decision vector w (the one place it is written).

    In the canonical order w = [ Xm ; Xc ; U ], each block stored row-major:

    * Xm, shape (K, nx), K = n_elements + 1: the state at each element boundary t_e
      (Xm[0] is Z0; only θ(0) is free when the orientation is free);
    * Xc, shape (Ne, d, nx), Ne = n_elements: the state at collocation point j of
      element e, time t_e + τ_j h_e;
    * U, shape (N, 2): the body-frame field (H∥, H⊥) on control interval k, divided by
      the field scale (H = field_scale · U, units H₀).

    ``position`` (None for the canonical order) puts canonical entry i at w[position[i]]:
    the stage order of :func:`stage_order` (for fatrop) is such a layout. States are
    nondimensional (x, y in ℓ; θ, α in rad).
    """

    nx: int
    K: int
    Ne: int
    d: int
    N: int
    position: np.ndarray | None = field(default=None, compare=False, repr=False)

    @property
    def n_w(self) -> int:
        """Length of w."""
        return self.K * self.nx + self.Ne * self.d * self.nx + 2 * self.N

    def _slices(self) -> tuple[slice, slice, slice]:
        a = self.K * self.nx
        b = a + self.Ne * self.d * self.nx
        return slice(0, a), slice(a, b), slice(b, b + 2 * self.N)

    def canonical(self, w: Any) -> Any:
        """w in the canonical order (numpy or CasADi)."""
        if self.position is None:
            return w
        if isinstance(w, (ca.SX, ca.MX, ca.DM)):
            return w[self.position.tolist()]
        return np.asarray(w, dtype=float).ravel()[self.position]

    def unpack(self, w: Any) -> tuple[Any, Any, Any]:
        """(Xm (K, nx), Xc (Ne·d, nx), U (N, 2)) from w, numpy or CasADi alike.

        For CasADi input the same shapes are returned as SX/DM matrices (row r of Xc is
        collocation point r % d of element r // d).
        """
        sm, sc, su = self._slices()
        w = self.canonical(w)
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
        flat = np.concatenate([np.ravel(Xm), np.ravel(Xc), np.ravel(U)])
        if self.position is None:
            return flat
        out = np.empty_like(flat)
        out[self.position] = flat
        return out




def triplets(sp: ca.Sparsity) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the nonzeros of ``sp``, in CasADi's nonzero order."""
    r, c = sp.get_triplet()
    return np.asarray(r, dtype=np.int64), np.asarray(c, dtype=np.int64)


def assembly_matrix(nrow: int, ncol: int, rows: np.ndarray, cols: np.ndarray) -> tuple[ca.Sparsity, ca.DM]:
    """Global sparsity of the triplets (rows, cols) and the 0/1 matrix summing each
    triplet's value into its nonzero (duplicates add up)."""
    keys = cols.astype(np.int64) * nrow + rows.astype(np.int64)
    uniq, where = np.unique(keys, return_inverse=True)
    sp = ca.Sparsity.triplet(nrow, ncol, (uniq % nrow).tolist(), (uniq // nrow).tolist())
    ntrip = rows.size
    A = ca.DM(ca.Sparsity.triplet(uniq.size, ntrip, where.tolist(), list(range(ntrip))), 1.0)
    return sp, A


def element_index_map(lay: Layout, control_of_element: np.ndarray, extra: Sequence[int] = ()) -> np.ndarray:
    """V_idx (nv, Ne): the canonical index in w of each element's
    v = [X_start, X_1..X_d, X_end, U, *extra] (see :class:`Layout`): element e's start and
    end states are mesh states e and e+1, its field the one of control interval
    ``control_of_element[e]``; ``extra`` are indices shared by every element (e.g. a free
    period appended to w)."""
    nx, d, Ne, K = lay.nx, lay.d, lay.Ne, lay.K
    nu = FIELD_COMPONENTS
    e_idx = np.arange(Ne)
    base_c, base_u = K * nx, K * nx + Ne * d * nx
    nv = nx * (d + 2) + nu + len(extra)
    V_idx = np.empty((nv, Ne), dtype=np.int64)
    V_idx[0:nx] = e_idx[None, :] * nx + np.arange(nx)[:, None]
    for j in range(d):
        V_idx[nx * (1 + j) : nx * (2 + j)] = base_c + (e_idx[None, :] * d + j) * nx + np.arange(nx)[:, None]
    V_idx[nx * (d + 1) : nx * (d + 2)] = (e_idx[None, :] + 1) * nx + np.arange(nx)[:, None]
    ctrl = np.asarray(control_of_element, dtype=np.int64)
    V_idx[nx * (d + 2) : nx * (d + 2) + nu] = base_u + ctrl[None, :] * nu + np.arange(nu)[:, None]
    for i, idx in enumerate(extra):
        V_idx[nx * (d + 2) + nu + i] = int(idx)
    return V_idx


def element_defects(Xs: Any, Xc: list[Any], Xe: Any, Cm: np.ndarray, Dm: np.ndarray,
                    residual: Callable[[Any, Any], Any], h: Any) -> list[Any]:
    """The collocation rows of one element of length ``h`` (τ): the model's residual at each
    collocation state with the derivative of the element polynomial (``Cm``, from
    ``ca.collocation_coeff``), then the continuity defect ``Xe - Σ Dm_r X_r``."""
    d = len(Xc)
    parts = []
    for j in range(d):
        zdot = Cm[0, j] * Xs
        for r in range(d):
            zdot = zdot + Cm[r + 1, j] * Xc[r]
        parts.append(residual(Xc[j], zdot / h))
    x_end = Dm[0] * Xs
    for r in range(d):
        x_end = x_end + Dm[r + 1] * Xc[r]
    parts.append(Xe - x_end)
    return parts



@dataclass(frozen=True)
class ElementBlocks:
    """One element's constraints and derivatives, as mapped over the elements.

    Attributes:
        c, J, H: Functions (v, q) → c, (v, q) → the Jacobian's nonzeros, (v, q, λ) → the
            nonzeros of the upper Hessian of λᵀc.
        J_triplets, H_triplets: (rows, cols) of those nonzeros in the element's (c, v).
        nc: constraint rows of one element.
        c_nlp: the Function giving the NLP's own ``g`` (default ``c``; e.g. the interpreted
            one beside a compiled ``c``).
    """

    c: ca.Function
    J: ca.Function
    H: ca.Function
    J_triplets: tuple[np.ndarray, np.ndarray]
    H_triplets: tuple[np.ndarray, np.ndarray]
    nc: int
    c_nlp: ca.Function | None = None


@dataclass(frozen=True)
class GlobalBlocks:
    """The global rows (objective and coupling constraints), as MX of (x, p).

    Attributes:
        g: (x, p) → the global rows; J: (x, p) → their Jacobian's nonzeros; H: (x, p, σ,
            λ_glob) → the nonzeros of the upper Hessian of σf + λ_globᵀg.
        J_triplets, H_triplets: (rows, cols) of those nonzeros (rows of g_glob, entries of w).
        ng: number of global rows.
    """

    g: Callable[[ca.MX, ca.MX], ca.MX]
    J: Callable[[ca.MX, ca.MX], ca.MX]
    H: Callable[[ca.MX, ca.MX, ca.MX, ca.MX], ca.MX]
    J_triplets: tuple[np.ndarray, np.ndarray]
    H_triplets: tuple[np.ndarray, np.ndarray]
    ng: int


@dataclass(frozen=True)
class Assembled:
    """The assembled NLP pieces (MX; rows in ``row_order`` when one was given).

    Attributes:
        x, p, lam_f, lam_g: the symbols (decision vector, parameters, objective multiplier,
            constraint multipliers in the NLP's row order).
        g: the constraints for the NLP (``c_nlp``), g_fast: the same from ``c``.
        jac: the sparse Jacobian of g.
        hess: the sparse upper Hessian of the Lagrangian.
        H_nz, hess_rows, hess_cols: its nonzeros before summation and their (row ≤ col) places.
        Vx, lam_el, lam_canonical: each element's v (nv, Ne), element multipliers (nc, Ne)
            and the multipliers in the canonical order.
        ng_el: element rows.
    """

    x: ca.MX
    p: ca.MX
    lam_f: ca.MX
    lam_g: ca.MX
    g: ca.MX
    g_fast: ca.MX
    jac: ca.MX
    hess: ca.MX
    H_nz: ca.MX
    hess_rows: np.ndarray
    hess_cols: np.ndarray
    Vx: ca.MX
    lam_el: ca.MX
    lam_canonical: ca.MX
    ng_el: int

    def jac_g(self) -> ca.Function:
        """nlpsol's ``jac_g`` option: (x, p) → (g, ∂g/∂x)."""
        return ca.Function("jac_g", [self.x, self.p], [self.g_fast, self.jac], ["x", "p"], ["g", "jac_g_x"])

    def hess_lag(self) -> ca.Function:
        """nlpsol's ``hess_lag`` option: (x, p, λ_f, λ_g) → the upper Hessian of the Lagrangian."""
        return ca.Function("hess_lag", [self.x, self.p, self.lam_f, self.lam_g], [self.hess],
                           ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])


def assemble(n_w: int, n_p: int, V_idx: np.ndarray, Q: np.ndarray, el: ElementBlocks, gl: GlobalBlocks,
             row_order: np.ndarray | None = None) -> Assembled:
    """Element blocks mapped over the elements (element e's v at ``V_idx[:, e]`` in w, its
    constant data ``Q[:, e]``) and the global rows after them, summed into the sparse
    Jacobian and upper Hessian of the Lagrangian; rows placed at their position in
    ``row_order`` (the canonical order, element rows then global rows, when None)."""
    nv, Ne = V_idx.shape
    nc = el.nc
    e_idx = np.arange(Ne)
    Jr, Jc = el.J_triplets
    Hr, Hc = el.H_triplets
    Jgr, Jgc = gl.J_triplets
    Hgr, Hgc = gl.H_triplets
    ng_el = nc * Ne
    ng = ng_el + gl.ng
    row_pos = np.arange(ng) if row_order is None else np.argsort(row_order)
    x = ca.MX.sym("x", n_w)
    p = ca.MX.sym("p", n_p, 1)
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", ng)
    Vx = ca.reshape(x[V_idx.T.ravel().tolist()], nv, Ne)
    Qd = ca.DM(Q)
    par = MAP_PARALLELIZATION

    def ordered(expr: ca.MX) -> ca.MX:
        return expr if row_order is None else expr[row_order.tolist()]

    c_nlp = el.c_nlp if el.c_nlp is not None else el.c
    g_mx = ordered(ca.vertcat(ca.vec(c_nlp.map(Ne, *par)(Vx, Qd)), gl.g(x, p)))
    g_fast = ordered(ca.vertcat(ca.vec(el.c.map(Ne, *par)(Vx, Qd)), gl.g(x, p))) if el.c is not c_nlp else g_mx
    # Jacobian: element rows e·nc + r, columns V_idx[c, e]
    rows = row_pos[np.concatenate([(e_idx[None, :] * nc + Jr[:, None]).ravel(order="F"), ng_el + Jgr])]
    cols = np.concatenate([V_idx[Jc, :].ravel(order="F"), Jgc])
    spJ, AJ = assembly_matrix(ng, n_w, rows, cols)
    J_nz = ca.vertcat(ca.vec(el.J.map(Ne, *par)(Vx, Qd)), gl.J(x, p))
    J_mx = ca.MX(spJ, ca.mtimes(AJ, J_nz))
    # Hessian (upper triangle): local (i, j) → global (min, max) of V_idx
    gi, gj = V_idx[Hr, :], V_idx[Hc, :]
    hi = np.concatenate([gi.ravel(order="F"), Hgr])
    hj = np.concatenate([gj.ravel(order="F"), Hgc])
    h_rows, h_cols = np.minimum(hi, hj), np.maximum(hi, hj)
    spH, AH = assembly_matrix(n_w, n_w, h_rows, h_cols)
    lam_can = lam_g if row_order is None else lam_g[row_pos.tolist()]  # canonical order
    lam_el = ca.reshape(lam_can[0:ng_el], nc, Ne)
    H_nz = ca.vertcat(ca.vec(el.H.map(Ne, *par)(Vx, Qd, lam_el)), gl.H(x, p, lam_f, lam_can[ng_el:]))
    return Assembled(x=x, p=p, lam_f=lam_f, lam_g=lam_g, g=g_mx, g_fast=g_fast, jac=J_mx, hess=ca.MX(spH, ca.mtimes(AH, H_nz)),
                     H_nz=H_nz, hess_rows=h_rows, hess_cols=h_cols, Vx=Vx, lam_el=lam_el, lam_canonical=lam_can, ng_el=ng_el)


__all__ = [
    "Assembled",
    "ElementBlocks",
    "FIELD_COMPONENTS",
    "GlobalBlocks",
    "Layout",
    "assemble",
    "assembly_matrix",
    "element_defects",
    "element_index_map",
    "triplets",
]
