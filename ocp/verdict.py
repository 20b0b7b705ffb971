"""The verdict: a Solution is verified only if its fields, re-simulated, do what it claims.

Every method's Solution (explicit tracking, collocation, and whatever else produces a
Solution) is judged here, by one function, :func:`judge`:

1. a Solution whose method failed (``success`` False) is "solver failed: <status>";
2. otherwise its fields are re-simulated with :func:`models.simulate` (CVODES, rtol
   1e-10) from its initial state (:func:`resimulate`), on its own times and, for a
   collocation Solution, at every collocation point too;
3. it is verified when the re-simulated tracked point stays within ``tol_um`` of the
   planned one at every such time, and, where asked, within ``tube_um + tol_um`` of the
   path (tube mode) and within ``tol_um`` of a target at the end (point mode);
   otherwise "unverified: re-simulation leaves the plan by X um at t = Y s" (or the tube,
   or the target), with a hint of what to try.

The verdict also carries the open-loop sensitivity of the plan (:func:`open_loop_growth`):
how much a small state error can grow along it, from the linearisation along the planned
trajectory (``models.linearize.jacobian_function``). A plan whose errors grow more than
GROWTH_WARN-fold cannot be executed open loop, however well it re-simulates: that is a
warning, not a failed check, since the re-simulation is the check of the plan itself.

Units: physical at the boundary (μm, s); the sensitivity is measured in the
nondimensional state norm (positions in ℓ, angles in rad), where 1 ℓ of position and
1 rad of angle weigh the same.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from models.linearize import jacobian_function
from models.params import SwimmerParams
from models.simulate import simulate
from models.swimmer import SwimmerModel, as_model
from ocp.solution import D_along, Solution

if TYPE_CHECKING:
    from ocp.problem import Problem

DEFAULT_TOL_ELL: float = 1e-3
"""Default tolerance of the verdict (units ℓ), also the default of ``Problem.resim_tol_um``:
the default collocation grid was chosen as the cheapest whose re-simulated error on the
benchmark problem stays below it."""
RESIM_RTOL: float = 1e-10
"""CVODES relative tolerance of the re-simulation."""
RESIM_ATOL: float = 1e-12
"""CVODES absolute tolerance of the re-simulation (ℓ, rad): the integration error is
orders of magnitude below any tolerance the verdict is asked for."""
SAME_TIME_REL: float = 1e-12
"""Times closer than this fraction of max(τ, T) are one re-simulation output time (a Radau
element's last collocation point and the next element's start)."""
GROWTH_WARN: float = 10.0
"""Open-loop growth factor above which a plan is reported as not executable open loop.

The growth factor is G = max over s ≤ t of ‖Φ(t, s)‖₂, the largest amplification of a
small state error made at s by the time t, in the nondimensional norm. G ≥ 1 always: an
error in x or y is carried unchanged (translation invariance). An error δθ in the heading
turns the rest of the trajectory about the tracked point, moving it by up to r·δθ, r the
largest distance travelled, so rigid motion alone gives G ≤ 1 + r/ℓ ≈ 2 on paths within
one body length; shape errors relax within 0.04–0.18 τ. Measured on the committed
scenarios' plans: G = 1.6 to 3.8. A growth of ten is amplification by the dynamics, not
geometry: an error at the verdict's own tolerance (1e-3 ℓ) reaches 1e-2 ℓ = 0.1 μm, a
fifth of the committed tubes and the size of the smallest compared ones (0.05–0.1 μm),
so the plan's claim does not survive the errors a real execution cannot avoid (initial
state, field calibration) without feedback. The open-loop unstable plans measured grow by
5e3 (radius-5 μm circle in 100 τ) to 7e24 (α0 = 0.1 circle): the threshold sits a factor
2.6 above the largest stable growth and over two decades below the smallest unstable one."""
EXPM_TAYLOR_DEGREE: int = 12
"""Degree of the Taylor polynomial of :func:`expm_batch` (on matrices scaled to 1-norm ≤ 1/2:
remainder ≤ 0.5¹³/13! · e^{0.5} ≈ 3e-14, relative)."""
EXPM_SCALED_NORM: float = 0.5
"""1-norm the matrices are scaled down to before the Taylor polynomial of :func:`expm_batch`."""
GROWTH_MAX_BLOCKS: int = 200
"""At most this many start and end times for the growth factor (the cost is quadratic in it)."""
FIELD_FINITE_MT: float = 1e12
"""Fields beyond this (mT) are not re-simulated: an iterate that exploded, not a plan."""


@dataclass(frozen=True)
class Sensitivity:
    """Open-loop growth of small state errors along a plan (see GROWTH_WARN).

    Attributes:
        growth_factor: G = max_{s ≤ t} ‖Φ(t, s)‖₂ (nondimensional ℓ and rad).
        from_s, to_s: the s and t (s) where it is reached.
        tenfold_time_s: (to_s − from_s)/log10(G): the time errors take to grow tenfold
            at that average rate (inf when G ≤ 1).
        threshold: GROWTH_WARN, the value above which ``warning`` is set.
        warning: "" or one sentence saying the plan cannot be executed open loop.
    """

    growth_factor: float
    from_s: float
    to_s: float
    tenfold_time_s: float
    threshold: float
    warning: str


@dataclass(frozen=True)
class Verdict:
    """Whether a Solution's fields, re-simulated, do what it claims.

    Attributes:
        verified: True when every check passed.
        reason: "verified", "unverified: …" (which check, by how much, where) or
            "solver failed: <status>" — the text of ``Solution.verdict``.
        failed_check: "" (verified), "solver", "integrator", "plan", "tube" or "target".
        hint: what to try when not verified ("" otherwise).
        tol_um: the tolerance used (μm).
        max_deviation_um: max |p_resim − p_plan| over the re-simulation's times (μm).
        t_max_deviation_s: where (s).
        max_state_deviation: max over times and states of |Z_resim − Z_plan|
            (nondimensional: ℓ and rad).
        tube_um, path_distance_um, t_path_distance_s: the tube asked for (μm), the largest
            distance of the re-simulated point from the path (μm) and where (s); None
            when no tube was asked for.
        target_um, end_miss_um: the target asked for (μm) and the re-simulated end's
            distance from it (μm); None when no target was asked for.
        resim: the re-simulated trajectory (method "resim"), None when not re-simulated.
        resim_status: the integrator's status, or why there was no re-simulation.
        sensitivity: the open-loop growth along the plan, None when not computed.
    """

    verified: bool
    reason: str
    failed_check: str
    hint: str
    tol_um: float
    max_deviation_um: float = math.nan
    t_max_deviation_s: float = math.nan
    max_state_deviation: float = math.nan
    tube_um: float | None = None
    path_distance_um: float | None = None
    t_path_distance_s: float | None = None
    target_um: tuple[float, float] | None = None
    end_miss_um: float | None = None
    resim: Solution | None = None
    resim_status: str = ""
    sensitivity: Sensitivity | None = None

    def figures(self, length_um: float) -> dict[str, Any]:
        """The verdict's numbers as Solution.stats entries (``length_um``: ℓ, for the ℓ ones)."""
        out: dict[str, Any] = {
            "resim_error_um": self.max_deviation_um,
            "resim_error_ell": self.max_deviation_um / length_um,
            "resim_error_t_s": self.t_max_deviation_s,
            "resim_state_error_max": self.max_state_deviation,
            "resim_path_distance_um": self.path_distance_um,
            "resim_end_miss_um": self.end_miss_um,
            "resim_tol_um": self.tol_um,
            "verdict_tube_um": self.tube_um,
            "verdict_target_um": self.target_um,
            "resim_status": self.resim_status,
            "verdict_check": self.failed_check,
            "verdict_hint": self.hint,
        }
        s = self.sensitivity
        if s is not None:
            out.update(
                {
                    "open_loop_growth": s.growth_factor,
                    "open_loop_growth_from_s": s.from_s,
                    "open_loop_growth_to_s": s.to_s,
                    "open_loop_tenfold_time_s": s.tenfold_time_s,
                    "open_loop_growth_threshold": s.threshold,
                    "open_loop_warning": s.warning,
                }
            )
        return out


# ---- re-simulation ------------------------------------------------------------------------
def comparison_times(sol: Solution) -> np.ndarray:
    """The times (s) at which a Solution is re-simulated and compared: its own, and for a
    collocation Solution every collocation point as well."""
    t = np.asarray(sol.t, dtype=float)
    if sol.collocation is None or len(t) < 2:
        return t
    tau = np.asarray(sol.collocation["tau"], dtype=float)[1:]
    inner = (t[:-1, None] + tau[None, :] * np.diff(t)[:, None]).ravel()
    u = np.sort(np.concatenate([t, inner]), kind="stable")
    span = max(sol.params.scales.time_s, float(t[-1] - t[0]))
    keep = np.concatenate([[True], np.diff(u) > SAME_TIME_REL * span])
    return u[keep]


def _fields_on(sol: Solution, u: np.ndarray) -> np.ndarray:
    """The Solution's body-frame field (mT) for a re-simulation on times ``u``: for a
    piecewise-constant control the row applied on each [u_i, u_{i+1}) (plus the last
    row repeated), for a continuous one the values at ``u`` (piecewise linear)."""
    if sol.control == "piecewise_constant":
        k = np.clip(np.searchsorted(sol.t, u, side="right") - 1, 0, len(sol.t) - 2)
        return sol.H[k]
    return np.column_stack([np.interp(u, sol.t, sol.H[:, i]) for i in range(2)])


def _energy(u: np.ndarray, H: np.ndarray, control: str) -> float:
    """∫|H|² dt (mT²·s) of samples on ``u`` read as ``control`` says."""
    sq = np.sum(H**2, axis=1)
    if control == "piecewise_constant":
        return float(np.sum(sq[:-1] * np.diff(u)))
    return float(np.sum(0.5 * (sq[1:] + sq[:-1]) * np.diff(u)))


def resimulate(sol: Solution, model: SwimmerModel | None = None) -> Solution:
    """The Solution's fields re-simulated with CVODES from its initial state, on
    :func:`comparison_times` (a Solution of method "resim"; its status is the
    integrator's, and rows after an integrator failure are NaN)."""
    m = as_model(sol.params if model is None else model, "model")
    u = comparison_times(sol)
    H = _fields_on(sol, u)
    kind = "pwc" if sol.control == "piecewise_constant" else "pwl"
    res = simulate(m, sol.Z[0], u, H, frame="body", kind=kind, rtol=RESIM_RTOL, atol=RESIM_ATOL)
    p_ref = sol.path.sample(u) if sol.path is not None else None
    stats: dict[str, Any] = {"of": sol.method, "rtol": RESIM_RTOL, "atol": RESIM_ATOL, "integrator": "cvodes"}
    if res.message:
        stats["message"] = res.message
    if res.t_fail is not None:
        stats["t_fail_s"] = res.t_fail
    return Solution(
        method="resim",
        params=m.params,
        t=u,
        Z=res.Z,
        H=H,
        D=D_along(m, res.Z),
        status=res.status,
        success=bool(res.success),
        control=sol.control,
        p_ref=p_ref,
        path=sol.path,
        T_s=sol.T_s,
        energy_mT2_s=_energy(u, H, sol.control),
        stats=stats,
    )


def deviation_um(sol: Solution, resim: Solution) -> tuple[float, float]:
    """The largest distance (μm) between the re-simulated and the planned tracked point on
    the re-simulation's times, and where (s); (inf, t_fail) when the integration failed."""
    if not resim.success:
        return math.inf, float(resim.stats.get("t_fail_s", math.nan))
    plan = sol.sample(resim.t)
    dev = np.linalg.norm(resim.Z[:, :2] - plan[:, :2], axis=1)
    k = int(np.argmax(dev))
    return float(dev[k]), float(resim.t[k])


# ---- open-loop sensitivity -----------------------------------------------------------------
def expm_batch(M: np.ndarray) -> np.ndarray:
    """e^M for a stack of square matrices (..., n, n), by scaling and squaring: a degree
    EXPM_TAYLOR_DEGREE Taylor polynomial of M/2^s (1-norm ≤ EXPM_SCALED_NORM), squared s
    times. One vectorised call for the whole stack: scipy.linalg.expm takes one matrix at
    a time (tests/test_verdict.py compares the two)."""
    M = np.asarray(M, dtype=float)
    n = M.shape[-1]
    if M.size == 0:
        return M.copy()
    norm = float(np.max(np.abs(M).sum(axis=-2)))
    s = max(0, math.ceil(math.log2(norm / EXPM_SCALED_NORM))) if norm > 0 else 0
    X = M / 2.0**s
    eye = np.eye(n)
    E = eye + X / EXPM_TAYLOR_DEGREE
    for k in range(EXPM_TAYLOR_DEGREE - 1, 0, -1):  # Horner: I + X/1 (I + X/2 (I + …))
        E = eye + np.matmul(X, E) / k
    for _ in range(s):
        E = np.matmul(E, E)
    return E


def _transition_matrices(sol: Solution, model: SwimmerModel) -> tuple[np.ndarray, np.ndarray]:
    """Φ over each interval of ``sol.t`` (nondimensional), from the linearisation along the
    plan: on every sub-interval of :func:`comparison_times` the Jacobian A = ∂Ż/∂Z is
    averaged over its two ends (the field of the interval held) and exponentiated, and
    the sub-interval matrices are multiplied up to each interval of ``sol.t``."""
    sc = sol.params.scales
    u = comparison_times(sol)
    Z = sol.sample(u) if sol.collocation is not None else np.asarray(sol.Z, dtype=float)
    Z = Z.copy()
    Z[:, :2] /= sc.length_um
    H = _fields_on(sol, u) / sc.field_mT
    n, nx = u.size - 1, model.nx
    # sub-interval i holds the field H[i]: A at both of its ends with that field
    Zs = np.concatenate([Z[:-1], Z[1:]])
    Hs = np.concatenate([H[:-1], H[:-1]])
    A = np.array(jacobian_function(model).map(2 * n)(Zs.T, Hs.T)[0]).reshape(nx, 2 * n, nx).transpose(1, 0, 2)
    dt = np.diff(u) / sc.time_s
    Phi_sub = expm_batch(0.5 * (A[:n] + A[n:]) * dt[:, None, None])
    owner = np.clip(np.searchsorted(sol.t, u[:-1], side="right") - 1, 0, len(sol.t) - 2)
    Phi = np.repeat(np.eye(model.nx)[None], len(sol.t) - 1, axis=0)
    for i, k in enumerate(owner):
        Phi[k] = Phi_sub[i] @ Phi[k]
    return Phi, np.asarray(sol.t, dtype=float)


def _blocks(Phi: np.ndarray, t: np.ndarray, max_blocks: int) -> tuple[np.ndarray, np.ndarray]:
    """The interval matrices multiplied into at most ``max_blocks`` consecutive blocks, and
    the block boundaries (a subset of ``t``)."""
    K = Phi.shape[0]
    if K <= max_blocks:
        return Phi, t
    edges = np.unique(np.linspace(0, K, max_blocks + 1).round().astype(int))
    out = np.empty((edges.size - 1, *Phi.shape[1:]))
    for b in range(edges.size - 1):
        P = np.eye(Phi.shape[1])
        for k in range(edges[b], edges[b + 1]):
            P = Phi[k] @ P
        out[b] = P
    return out, t[edges]


def open_loop_growth(sol: Solution, model: SwimmerModel | None = None, threshold: float = GROWTH_WARN) -> Sensitivity:
    """G = max_{s ≤ t} ‖Φ(t, s)‖₂ along the plan, where it is reached, and a warning when
    G > ``threshold`` (see GROWTH_WARN).

    s and t run over the Solution's times, or over GROWTH_MAX_BLOCKS evenly spread of them
    on longer grids (the growth inside one block, a few τ at most, is then not resolved:
    on a plan whose errors grow it is a small part of the whole). Φ(t, s) for every start
    s is accumulated forward at once, so the cost is O(K²) 5×5 products and norms."""
    m = as_model(sol.params if model is None else model, "model")
    Phi, t = _blocks(*_transition_matrices(sol, m), GROWTH_MAX_BLOCKS)
    n = m.nx
    best, s_best, t_best = 1.0, 0, 0
    P = np.zeros((0, n, n))  # Φ(t_k, t_s) for every start s ≤ k
    for k in range(Phi.shape[0]):
        P = np.concatenate([P, np.eye(n)[None]], axis=0)
        P = np.matmul(Phi[k], P)
        with np.errstate(over="ignore", invalid="ignore"):
            norms = np.linalg.norm(P, ord=2, axis=(1, 2)) if np.all(np.isfinite(P)) else np.full(P.shape[0], np.inf)
        j = int(np.argmax(norms))
        if norms[j] > best:
            best, s_best, t_best = float(norms[j]), j, k + 1
    span = float(t[t_best] - t[s_best])
    tenfold = span / math.log10(best) if best > 1.0 else math.inf
    warning = ""
    if best > threshold:
        warning = (
            f"open-loop unstable: a small state error grows {best:.3g}-fold between t = {t[s_best]:.4g} s and "
            f"{t[t_best]:.4g} s (tenfold every {tenfold / sol.params.scales.time_s:.3g} tau); this plan cannot be "
            "executed without feedback"
        )
    return Sensitivity(best, float(t[s_best]), float(t[t_best]), tenfold, float(threshold), warning)


# ---- the verdict ---------------------------------------------------------------------------
def _checks_of(problem: "Problem") -> dict[str, Any]:
    """tol_um, tube_um and target_um of a Problem's mode."""
    return {
        "tol_um": problem.resim_tolerance_um,
        "tube_um": problem.eps_um if problem.mode == "tube" else None,
        "target_um": problem.target_um if problem.mode == "point" else None,
    }


def _unverified_hint(check: str, sens: Sensitivity | None, sol: Solution) -> str:
    tau_s = sol.params.scales.time_s
    if sens is not None and sens.warning:
        return (
            f"the plan is open-loop unstable (a small error grows {sens.growth_factor:.2g}-fold, tenfold every "
            f"{sens.tenfold_time_s / tau_s:.3g} tau): a finer grid will not help; try a shorter horizon, a slower or "
            "different path, a wider tube or another swimmer (rest angle), or execute it with feedback"
        )
    if check == "integrator":
        return "CVODES could not follow these fields; check the plan's field magnitude, try another --init or a finer grid"
    if sol.control != "piecewise_constant":
        return (
            f"the field is replayed piecewise linearly between its {len(sol.t)} samples: more samples "
            "(ExplicitOptions.n_out for the explicit method) bring the replay closer"
        )
    return (
        "the grid is too coarse for these fields (discretisation error): try a larger --N or --elements, "
        "or a higher --degree"
    )


def judge(
    sol: Solution,
    problem: "Problem | None" = None,
    *,
    tol_um: float | None = None,
    tube_um: float | None = None,
    target_um: tuple[float, float] | None = None,
    model: SwimmerModel | None = None,
    sensitivity: bool = True,
) -> Verdict:
    """The verdict on ``sol`` (see the module docstring).

    Args:
        sol: any Solution (its ``path`` is the tube's reference).
        problem: optional; supplies tol_um (its resim_tol), tube_um (tube mode) and
            target_um (point mode) where they are not given, and its model.
        tol_um: tolerance (μm); default DEFAULT_TOL_ELL·ℓ.
        tube_um: check the re-simulated point stays within tube_um + tol_um of the path.
        target_um: check the re-simulated end is within tol_um of this point (μm).
        model: the swimmer's model, if already built (saves building it again).
        sensitivity: also compute the open-loop growth (:func:`open_loop_growth`).
    """
    if not isinstance(sol, Solution):
        raise ValueError(f"sol must be an ocp.solution.Solution, got {type(sol).__name__}")
    if problem is not None:
        checks = _checks_of(problem)
        tol_um = checks["tol_um"] if tol_um is None else tol_um
        tube_um = checks["tube_um"] if tube_um is None else tube_um
        target_um = checks["target_um"] if target_um is None else target_um
        model = problem.model if model is None else model
    params: SwimmerParams = sol.params
    ell = params.length_um
    tol = DEFAULT_TOL_ELL * ell if tol_um is None else float(tol_um)
    if not (math.isfinite(tol) and tol > 0):
        raise ValueError(f"tol_um must be positive and finite, got {tol_um!r}")
    if tube_um is not None and sol.path is None and sol.p_ref is None:
        raise ValueError("tube_um needs a Solution with a path (or p_ref) to measure the tube from")
    base = {"tol_um": tol, "tube_um": tube_um, "target_um": None if target_um is None else tuple(target_um)}
    if not sol.success:
        return Verdict(False, f"solver failed: {sol.status}", "solver", sol.stats.get("hint", "") or "", **base,
                       resim_status=f"skipped: {sol.status}")
    finite = np.all(np.isfinite(sol.Z)) and np.all(np.isfinite(sol.H)) and np.max(np.abs(sol.H)) < FIELD_FINITE_MT
    if not finite:
        return Verdict(False, "unverified: the plan's states or fields are not finite", "plan",
                       "the solver returned a non-finite plan; try another --init", **base, resim_status="skipped: not finite")
    m = as_model(params if model is None else model, "model")
    rs = resimulate(sol, m)
    sens = open_loop_growth(sol, m) if sensitivity else None
    if not rs.success:
        t_fail = rs.stats.get("t_fail_s", math.nan)
        reason = f"unverified: the re-simulation failed at t = {t_fail:.4g} s ({rs.stats.get('message', rs.status)})"
        return Verdict(False, reason, "integrator", _unverified_hint("integrator", sens, sol), **base, resim=rs,
                       resim_status=rs.status, sensitivity=sens)
    max_dev, t_dev = deviation_um(sol, rs)
    state_dev = np.abs(rs.Z - sol.sample(rs.t))
    state_dev[:, :2] /= ell
    fig: dict[str, Any] = {
        "max_deviation_um": max_dev,
        "t_max_deviation_s": t_dev,
        "max_state_deviation": float(np.max(state_dev)),
        "resim": rs,
        "resim_status": rs.status,
        "sensitivity": sens,
    }
    failures: list[tuple[str, str]] = []
    if max_dev > tol:
        failures.append(("plan", f"re-simulation leaves the plan by {max_dev:.3g} um at t = {t_dev:.4g} s "
                                 f"(tolerance {tol:.3g} um)"))
    if tube_um is not None:
        ref = rs.p_ref if rs.p_ref is not None else np.column_stack(
            [np.interp(rs.t, sol.t, sol.p_ref[:, i]) for i in range(2)])
        dist = np.linalg.norm(rs.Z[:, :2] - ref, axis=1)
        j = int(np.argmax(dist))
        fig["path_distance_um"], fig["t_path_distance_s"] = float(dist[j]), float(rs.t[j])
        if dist[j] > tube_um + tol:
            failures.append(("tube", f"re-simulation leaves the tube of {tube_um:.3g} um by {dist[j] - tube_um:.3g} um "
                                     f"at t = {rs.t[j]:.4g} s (tolerance {tol:.3g} um)"))
    if target_um is not None:
        miss = float(np.linalg.norm(rs.Z[-1, :2] - np.asarray(target_um, dtype=float)))
        fig["end_miss_um"] = miss
        if miss > tol:
            failures.append(("target", f"re-simulation ends {miss:.3g} um from the target (tolerance {tol:.3g} um)"))
    if not failures:
        return Verdict(True, "verified", "", "", **base, **fig)
    check = failures[0][0]
    reason = "unverified: " + "; ".join(text for _, text in failures)
    return Verdict(False, reason, check, _unverified_hint(check, sens, sol), **base, **fig)


def with_verdict(sol: Solution, verdict: Verdict) -> Solution:
    """``sol`` with the verdict's outcome: verified, verdict (its reason), the
    re-simulation, and the verdict's numbers added to stats."""
    stats = {**sol.stats, **verdict.figures(sol.params.length_um)}
    return replace(sol, verified=verdict.verified, verdict=verdict.reason, resim=verdict.resim, stats=stats)


__all__ = [
    "DEFAULT_TOL_ELL",
    "GROWTH_WARN",
    "Sensitivity",
    "Verdict",
    "comparison_times",
    "deviation_um",
    "expm_batch",
    "judge",
    "open_loop_growth",
    "resimulate",
    "with_verdict",
]
