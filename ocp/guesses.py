"""Initial guesses of the collocation NLP: rest, a Solution resampled, the explicit method.

Every guess is a decision vector of a :class:`ocp.collocation.Transcription`
(nondimensional, in its layout).
"""

from __future__ import annotations

import numpy as np

from ocp.collocation import Transcription
from ocp.problem import Problem
from ocp.solution import Solution


def rest_guess(tr: Transcription) -> np.ndarray:
    """Every state at Z0, every field zero (a decision vector of ``tr``)."""
    lay = tr.layout
    z0 = tr.problem.initial_state_nd
    return lay.pack(np.tile(z0, (lay.K, 1)), np.tile(z0, (lay.Ne * lay.d, 1)), np.zeros((lay.N, 2)))


def _solution_fields_at(sol: Solution, t_s: np.ndarray) -> np.ndarray:
    """Body-frame field (mT) of ``sol`` at times t_s (step or linear, as its control says)."""
    if sol.control == "piecewise_constant":
        k = np.clip(np.searchsorted(sol.t, t_s, side="right") - 1, 0, len(sol.t) - 1)
        return sol.H[k]
    return np.column_stack([np.interp(t_s, sol.t, sol.H[:, i]) for i in range(2)])


def guess_from_solution(tr: Transcription, sol: Solution) -> np.ndarray:
    """Resample ``sol`` onto the grid of ``tr`` (a decision vector).

    Up to the last finite time of ``sol`` its states (collocation polynomial when it has
    one) and fields are used; afterwards the shape and orientation are held, the tracked
    point continues along the reference path (shifted to where ``sol`` stopped) and the
    field is zero.
    """
    prob, lay = tr.problem, tr.layout
    sc = prob.params.scales
    finite = np.all(np.isfinite(sol.Z), axis=1) & np.all(np.isfinite(sol.H), axis=1)
    if not np.any(finite):
        return rest_guess(tr)
    t_stop = float(sol.t[np.nonzero(finite)[0].max()])
    good = sol if np.all(finite) else _truncated(sol, finite)

    def states_at(t_nd: np.ndarray) -> np.ndarray:
        t_s = t_nd * sc.time_s
        inside = t_s <= t_stop
        Z = np.empty((t_nd.size, lay.nx))
        if np.any(inside):
            Zs = good.sample(t_s[inside])
            Zs[:, :2] /= sc.length_um
            Z[inside] = Zs
        if np.any(~inside):
            last = good.sample(np.array([t_stop]))[0]
            last[:2] /= sc.length_um
            Z[~inside] = last
            if prob.path is not None:
                pr = prob.path.sample(t_s[~inside]) - prob.path.sample(np.array([t_stop]))[0]
                Z[~inside, :2] += pr / sc.length_um
        return Z

    Xm = states_at(tr.mesh)
    Xc = states_at(tr.t_colloc)
    theta_guess = Xm[0, 2]
    Xm[0] = prob.initial_state_nd
    if prob.free_orientation:
        Xm[0, 2] = theta_guess
    hk = prob.T_s / tr.grid.N
    t_mid = (np.arange(tr.grid.N) + 0.5) * hk
    H = np.zeros((tr.grid.N, 2))
    inside = t_mid <= t_stop
    H[inside] = _solution_fields_at(good, t_mid[inside]) / sc.field_mT
    lim = np.pi - prob.alpha_margin_rad
    Xm[:, 3:] = np.clip(Xm[:, 3:], -lim, lim)
    Xc[:, 3:] = np.clip(Xc[:, 3:], -lim, lim)
    return lay.pack(Xm, Xc, H / tr.field_scale)


def _truncated(sol: Solution, keep: np.ndarray) -> Solution:
    """``sol`` restricted to its rows up to the last one where ``keep`` holds."""
    last = int(np.nonzero(keep)[0].max()) + 1
    return Solution(
        method=sol.method,
        params=sol.params,
        t=sol.t[:last],
        Z=sol.Z[:last],
        H=sol.H[:last],
        D=sol.D[:last] if len(sol.D) == len(sol.t) else sol.D,
        status=sol.status,
        success=sol.success,
        control=sol.control,
        path=sol.path,
        T_s=sol.T_s,
        collocation=None,
    )


def explicit_guess(problem: Problem) -> Solution:
    """The explicit method's Solution for the problem's path and start."""
    from ocp import explicit

    if problem.path is None:
        raise ValueError("init='explicit' needs a path (point mode has none)")
    # the Problem's model: no second derivation of the swimmer for the guess
    return explicit.track(problem.model, problem.path, problem.T_s, Z0=problem.initial_state)


__all__ = ["explicit_guess", "guess_from_solution", "rest_guess"]
