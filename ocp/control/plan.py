"""The reference a feedback law follows: a plan's control grid, its feedback grid, its bounds.

A plan is a piecewise-constant :class:`ocp.solution.Solution` (from :func:`ocp.solver.solve`,
or :func:`resimulated_plan`). Its *feedback grid* is its control grid, optionally cut into
``per_interval`` equal parts (the plan's field is constant on each); a measurement arrives at
each grid time t_k and the controller sets the field on [t_k, t_{k+1}).

**Actuation.** Coils set the lab-frame field. Executing a plan plays back
H_lab(t) = r_{θ_ref(t)} (H_k + u_k) on [t_k, t_{k+1}): the plan's body-frame field H_k plus a
correction u_k, both turned with the plan's heading θ_ref(t) (its collocation polynomial
between grid points). A swimmer that follows the plan sees exactly the plan's body-frame
field; one whose heading is off by δθ sees it turned by −δθ. The executed field is projected
onto the disc |H| ≤ Hmax (:func:`saturate`), Hmax the problem's bound, else
HMAX_PLAN_FACTOR times the plan's largest field (:func:`default_hmax_mT`).

Units: physical (s, μm, rad, mT).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from models.params import SwimmerParams
from models.swimmer import SwimmerModel, build_model
from ocp.collocation import Grid
from ocp.interrupts import check_stop
from ocp.solution import D_along, Solution
from ocp.verdict import resimulate_fields

RESIM_ELEMENTS: int = 16
"""Mesh intervals per control interval of :func:`resimulated_plan`."""
RESIM_GRADING: float = 1.3
"""Ratio of consecutive mesh-interval lengths of :func:`resimulated_plan` (shortest after
the field jump, where the shape's transient is)."""
RESIM_DEGREE: int = 4
"""Radau points per mesh interval stored by :func:`resimulated_plan` (interpolation degree)."""
RESIM_CHUNK_INTERVALS: int = 8
"""Control intervals re-simulated per CVODES call by :func:`resimulated_plan` (a stop request
is honoured between two calls; 8 intervals of 16 graded elements take well under a second)."""
HMAX_PLAN_FACTOR: float = 2.0
"""Default field bound: this many times the plan's largest field when the problem has none
(coils sized for the plan with 100 % headroom)."""


@dataclass(frozen=True)
class FeedbackGrid:
    """Times, planned states and planned fields where feedback acts (physical units).

    Attributes:
        t_s: (K+1,) times (s).
        Z: (K+1, n+2) planned states at ``t_s`` (μm, rad).
        H_mT: (K, 2) planned body-frame field on [t_k, t_{k+1}) (mT).
    """

    t_s: np.ndarray
    Z: np.ndarray
    H_mT: np.ndarray

    @property
    def n(self) -> int:
        """Number of feedback intervals K."""
        return len(self.H_mT)


def control_grid(plan: Solution) -> tuple[np.ndarray, np.ndarray]:
    """The plan's control times (s, (N+1,)) and fields (mT, (N, 2)).

    A collocation plan has ``stats["grid"]`` (N control intervals of ``elements`` mesh
    intervals each); any other piecewise-constant Solution has one control interval per row.
    """
    if not isinstance(plan, Solution):
        raise ValueError(f"plan must be an ocp.solution.Solution, got {type(plan).__name__}")
    if plan.control != "piecewise_constant":
        raise ValueError(f"plan must have piecewise-constant fields, got control={plan.control!r}")
    if len(plan.t) < 2 or not (np.all(np.isfinite(plan.Z)) and np.all(np.isfinite(plan.H))):
        raise ValueError("plan must have at least 2 times and finite states and fields")
    grid = plan.stats.get("grid") if isinstance(plan.stats, dict) else None
    step = int(grid["elements"]) if grid and "elements" in grid else 1
    if (len(plan.t) - 1) % step:
        step = 1
    idx = np.arange(0, len(plan.t), step)
    return plan.t[idx].copy(), plan.H[idx[:-1]].copy()


def with_array_collocation(plan: Solution) -> Solution:
    """``plan`` with its collocation data as numpy arrays (a Solution read from a file or
    built by the collocation holds nested lists, which ``Solution.sample`` converts on every
    call); the same object when there is nothing to convert."""
    coll = plan.collocation
    if coll is None or (isinstance(coll.get("Xc"), np.ndarray) and isinstance(coll.get("tau"), np.ndarray)):
        return plan
    new = dict(coll)
    new["Xc"] = np.asarray(coll["Xc"], dtype=float)
    new["tau"] = np.asarray(coll["tau"], dtype=float)
    return replace(plan, collocation=new)


def _resimulated_states(model: SwimmerModel, Z0: np.ndarray, t_c: np.ndarray, H_c: np.ndarray, t_all: np.ndarray) -> np.ndarray:
    """States (μm, rad) at ``t_all`` under the control fields, re-simulated RESIM_CHUNK_INTERVALS
    control intervals per call (each call starts from the end of the previous one)."""
    out = np.empty((t_all.size, model.nx))
    out[0] = Z0
    for c0 in range(0, len(H_c), RESIM_CHUNK_INTERVALS):
        check_stop("re-simulating a plan")
        c1 = min(c0 + RESIM_CHUNK_INTERVALS, len(H_c))
        i0, i1 = (int(np.searchsorted(t_all, t_c[c])) for c in (c0, c1))
        t = t_all[i0 : i1 + 1]
        ctrl_of = np.clip(np.searchsorted(t_c, t[:-1], side="right") - 1, 0, len(H_c) - 1)
        res = resimulate_fields(model, out[i0], t, H_c[ctrl_of], frame="body", kind="pwc")
        if not res.success:
            check_stop("re-simulating a plan")  # a failure caused by a stop is no result
            raise ValueError(f"the fields cannot be re-simulated: {res.status} at t = {res.t_fail} s ({res.message})")
        out[i0 + 1 : i1 + 1] = res.Z[1:]
    return out


def resimulated_plan(
    params: SwimmerParams,
    Z0: np.ndarray,
    t_ctrl_s: np.ndarray,
    H_ctrl_mT: np.ndarray,
    *,
    elements: int = RESIM_ELEMENTS,
    grading: float = RESIM_GRADING,
    model: SwimmerModel | None = None,
) -> Solution:
    """The trajectory of piecewise-constant body-frame fields (mT, one row per control
    interval of ``t_ctrl_s``) from Z0, re-simulated (:func:`ocp.verdict.resimulate_fields`),
    as a plan: each control interval cut into ``elements`` mesh intervals (lengths growing by
    ``grading`` from the field jump, as in :class:`ocp.collocation.Grid`), the states at the
    mesh times and at the Radau points of each mesh interval stored as its collocation data,
    so that ``Solution.sample`` interpolates re-simulated states (a reference for feedback
    whose states are the model's own trajectory, not a collocation approximation of it)."""
    model = build_model(params) if model is None else model
    t_c = np.asarray(t_ctrl_s, dtype=float).ravel()
    H_c = np.asarray(H_ctrl_mT, dtype=float).reshape(-1, 2)
    if len(H_c) != len(t_c) - 1:
        raise ValueError(f"need one field row per control interval: {len(t_c) - 1} intervals, {len(H_c)} rows")
    m = int(elements)
    frac = np.concatenate([[0.0], np.cumsum(Grid(elements=m, grading=grading).element_fractions())[:-1]])
    mesh = np.concatenate([(t_c[:-1, None] + frac[None, :] * np.diff(t_c)[:, None]).ravel(), t_c[-1:]])
    tau = np.asarray(ca.collocation_points(RESIM_DEGREE, "radau"), dtype=float)
    h = np.diff(mesh)
    t_pts = (mesh[:-1, None] + tau[None, :] * h[:, None]).ravel()
    t_all = np.unique(np.concatenate([mesh, t_pts]))
    Z_all = _resimulated_states(model, np.asarray(Z0, dtype=float), t_c, H_c, t_all)
    idx_mesh = np.searchsorted(t_all, mesh)
    idx_pts = np.searchsorted(t_all, t_pts).reshape(len(h), len(tau))
    Znd = Z_all.copy()
    Znd[:, :2] /= params.scales.length_um
    Xc = np.concatenate([Znd[idx_mesh[:-1], None, :], Znd[idx_pts]], axis=1)
    Z = Z_all[idx_mesh]
    H_rows = np.repeat(H_c, m, axis=0)
    H_rows = np.vstack([H_rows, H_rows[-1:]])
    return Solution(
        method="resimulated",
        params=params,
        t=mesh,
        Z=Z,
        H=H_rows,
        D=D_along(model, Z),
        status="completed",
        success=True,
        control="piecewise_constant",
        energy_mT2_s=float(np.sum(np.sum(H_c**2, axis=1) * np.diff(t_c))),
        stats={"grid": {"N": len(H_c), "elements": m}},
        collocation={"tau": np.concatenate([[0.0], tau]), "Xc": Xc, "scheme": "radau"},
    )


def feedback_grid(plan: Solution, per_interval: int = 1) -> FeedbackGrid:
    """The plan's control grid with each interval cut into ``per_interval`` equal parts."""
    if isinstance(per_interval, bool) or not isinstance(per_interval, (int, np.integer)) or per_interval < 1:
        raise ValueError(f"per_interval must be a positive integer, got {per_interval!r}")
    t_c, H_c = control_grid(plan)
    m = int(per_interval)
    frac = np.arange(m) / m
    t = np.concatenate([(t_c[:-1, None] + frac[None, :] * np.diff(t_c)[:, None]).ravel(), t_c[-1:]])
    return FeedbackGrid(t_s=t, Z=plan.sample(t), H_mT=np.repeat(H_c, m, axis=0))


def plan_eps_um(plan: Solution) -> float | None:
    """The plan's tube radius (μm) if it records one."""
    eps = plan.stats.get("eps_um") if isinstance(plan.stats, dict) else None
    return float(eps) if eps else None


def default_hmax_mT(plan: Solution, problem_hmax_mT: float | None = None) -> float:
    """The field bound of an execution: the problem's, else HMAX_PLAN_FACTOR × the plan's max."""
    if problem_hmax_mT is not None:
        return float(problem_hmax_mT)
    return HMAX_PLAN_FACTOR * float(plan.max_field_mT)


def saturate(H_mT: np.ndarray, hmax_mT: float) -> tuple[np.ndarray, bool]:
    """``H`` projected onto the disc |H| ≤ Hmax; and whether it had to be."""
    mag = float(np.hypot(H_mT[0], H_mT[1]))
    if mag <= hmax_mT:
        return H_mT, False
    return H_mT * (hmax_mT / mag), True


__all__ = [
    "HMAX_PLAN_FACTOR",
    "FeedbackGrid",
    "control_grid",
    "default_hmax_mT",
    "feedback_grid",
    "plan_eps_um",
    "resimulated_plan",
    "saturate",
    "with_array_collocation",
]
