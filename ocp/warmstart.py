"""Primal-dual warm starts between collocation grids: the multipliers of one solve, in a
form that does not depend on its grid, and their values on another grid.

In this transcription each constraint multiplier approximates the adjoint of the
continuous problem times the weight its row carries, so it is carried between grids as a
*density* in time and re-weighted on the new grid:

| rows / bounds | weight | carried as |
| --- | --- | --- |
| collocation residual at point j of element e | h_e B_j | λ/(h_e B_j) at the collocation time |
| D(α) ≥ δ, tube, α bounds at collocation points | h_e B_j | the same |
| D at a Legendre element's end | h_e | λ/h_e at the element end |
| continuity X_end − x_end(X_s, X_c) | 1 (≈ the costate at the element end) | λ at the element end |
| α bounds at element boundaries | (h_{e−1} + h_e)/2 | density at the boundary |
| exact mode p(t_k) = p_ref, \\|H\\|² ≤ Hmax² (per control interval) | T/N | λ·N/T at t_k (interval end or middle) |
| fixed Z0, point target, rest shape at T | 1 | copied |

Densities are interpolated linearly in time (held constant beyond their first and last
times). Mapping a solve's multipliers onto its own grid returns them to rounding
(tests/test_warmstart.py), and Ipopt started there with ``IpoptOptions.warm`` stops at
once. Everything here is nondimensional (times in τ); the multipliers of a Solution are a
dict of numpy arrays (``Solution.multipliers``, not written to its files).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ocp.collocation import Transcription


@dataclass(frozen=True)
class WarmStart:
    """A primal-dual start of one transcription (in its own order of w and g), with the
    barrier parameter Ipopt should start from (nondimensional)."""

    x0: np.ndarray
    lam_g0: np.ndarray
    lam_x0: np.ndarray
    mu_init: float


def _interp(t_old: np.ndarray, y_old: np.ndarray, t_new: np.ndarray) -> np.ndarray:
    """Piecewise-linear interpolation of each column of y_old (len(t_old), m) at t_new."""
    y = np.asarray(y_old, dtype=float).reshape(len(t_old), -1)
    if len(t_old) == 1:
        return np.repeat(y, len(t_new), axis=0)
    return np.column_stack([np.interp(t_new, t_old, y[:, i]) for i in range(y.shape[1])])


def _mesh_weights(tr: Transcription) -> np.ndarray:
    """Weight of the bounds at each element boundary (see the module table); 1 where a
    bound is a point condition (Z0, the rest shape at T)."""
    w = np.zeros(tr.mesh.size)
    w[1:] += tr.h / 2
    w[:-1] += tr.h / 2
    w[0] = 1.0
    if tr.problem.rest_at_end:
        w[-1] = 1.0
    return w


def _control_times(tr: Transcription) -> tuple[np.ndarray, np.ndarray, float]:
    hk = tr.problem.T_nd / tr.grid.N
    ends = (np.arange(tr.grid.N) + 1) * hk
    return ends, ends - hk / 2, hk


def densities(tr: Transcription, lam_g: np.ndarray, lam_x: np.ndarray) -> dict[str, Any]:
    """The multipliers of a solve on ``tr`` (its own order of g and w) as densities in time."""
    lay = tr.layout
    d, nx, Ne = lay.d, lay.nx, lay.Ne
    el = tr.element_layout
    nc, n_dyn, nD = el["nc"], el["n_dyn"], el["nD"]
    lg = tr.g_canonical(lam_g)
    L = lg[: Ne * nc].reshape(Ne, nc)
    hB = tr.h[:, None] * tr.B[None, :]  # (Ne, d)
    out: dict[str, Any] = {
        "scheme": tr.grid.scheme,
        "t_colloc": tr.t_colloc.copy(),
        "t_end": tr.mesh[1:].copy(),
        "t_mesh": tr.mesh.copy(),
        "residual": (L[:, : d * nx].reshape(Ne, d, nx) / hB[:, :, None]).reshape(Ne * d, nx),
        "continuity": L[:, d * nx : n_dyn].copy(),
        "D": (L[:, n_dyn : n_dyn + d] / hB).ravel(),
        "D_end": L[:, n_dyn + d] / tr.h if nD > d else None,
        "tube": (L[:, n_dyn + nD :] / hB).ravel() if el["tube"] else None,
    }
    ends, mids, hk = _control_times(tr)
    out["t_control_end"], out["t_control_mid"] = ends, mids
    for name, sl in tr.g_blocks.items():
        if name == "exact":
            out["exact"] = lg[sl].reshape(-1, 2) / hk
        elif name == "hmax":
            out["hmax"] = lg[sl] / hk
        elif name == "point":
            out["point"] = lg[sl].copy()
    Xm, Xc, _ = lay.unpack(lam_x)
    out["bound_mesh"] = Xm / _mesh_weights(tr)[:, None]
    out["bound_colloc"] = (Xc.reshape(Ne, d, nx) / hB[:, :, None]).reshape(Ne * d, nx)
    return out


def multipliers_for(tr: Transcription, dens: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """(lam_g0, lam_x0) on ``tr`` (its own order) from :func:`densities` of another solve.

    Rows the other solve did not have (a tube, a block of another mode) start at zero."""
    lay = tr.layout
    d, nx, Ne = lay.d, lay.nx, lay.Ne
    el = tr.element_layout
    nc, n_dyn, nD = el["nc"], el["n_dyn"], el["nD"]
    hB = tr.h[:, None] * tr.B[None, :]
    tc, te = tr.t_colloc, tr.mesh[1:]
    L = np.zeros((Ne, nc))
    L[:, : d * nx] = (_interp(dens["t_colloc"], dens["residual"], tc).reshape(Ne, d, nx) * hB[:, :, None]).reshape(Ne, -1)
    L[:, d * nx : n_dyn] = _interp(dens["t_end"], dens["continuity"], te)
    L[:, n_dyn : n_dyn + d] = _interp(dens["t_colloc"], dens["D"], tc).reshape(Ne, d) * hB
    if nD > d and dens.get("D_end") is not None:
        L[:, n_dyn + d] = np.interp(te, dens["t_end"], dens["D_end"]) * tr.h
    if el["tube"] and dens.get("tube") is not None:
        L[:, n_dyn + nD :] = _interp(dens["t_colloc"], dens["tube"], tc).reshape(Ne, d) * hB
    parts = [L.ravel()]
    ends, mids, hk = _control_times(tr)
    for name, sl in tr.g_blocks.items():
        n = sl.stop - sl.start
        if name == "elements":
            continue
        if name == "exact" and dens.get("exact") is not None:
            parts.append((_interp(dens["t_control_end"], dens["exact"], ends) * hk).ravel())
        elif name == "hmax" and dens.get("hmax") is not None:
            parts.append(np.interp(mids, dens["t_control_mid"], dens["hmax"]) * hk)
        elif name == "point" and dens.get("point") is not None:
            parts.append(np.asarray(dens["point"], dtype=float).copy())
        else:
            parts.append(np.zeros(n))
    lam_g0 = tr.g_ordered(np.concatenate(parts))
    bm = np.asarray(dens["bound_mesh"], dtype=float)
    tm = np.asarray(dens["t_mesh"], dtype=float)
    # the first row (Z0) and, with a rest shape at T, the last are point conditions:
    # copied; the densities in between are interpolated without them
    inner = slice(1, bm.shape[0] - 1 if tr.problem.rest_at_end else bm.shape[0])
    if bm[inner].shape[0] >= 1:
        Xm = _interp(tm[inner], bm[inner], tr.mesh) * _mesh_weights(tr)[:, None]
    else:
        Xm = np.zeros((tr.mesh.size, nx))
    Xm[0] = bm[0]
    if tr.problem.rest_at_end:
        Xm[-1] = bm[-1]
    Xc = (_interp(dens["t_colloc"], dens["bound_colloc"], tc).reshape(Ne, d, nx) * hB[:, :, None]).reshape(Ne * d, nx)
    lam_x0 = lay.pack(Xm, Xc, np.zeros((lay.N, 2)))
    return lam_g0, lam_x0


__all__ = ["WarmStart", "densities", "multipliers_for"]
