"""The one verdict: what a re-simulation says of a result, in one record for every kind.

A result is a result only if re-simulation agrees. Every kind of result the product computes
carries the same record, :class:`Verdict`:

* a plan (``ocp.solution.Solution`` of any method: explicit tracking, collocation, linear):
  judged by :func:`ocp.judge.judge` (kind "plan": its fields re-simulated from its initial
  state stay within a tolerance of the plan, the tube, the target);
* a gait (``ocp.gait``): kind "gait", with the kind-specific state "open-loop stable",
  "needs heading feedback" or "rejected";
* a long move (``ocp.longrange``): kind "move", state "followed" or "not followed".

Every record has ``verified`` (bool), ``verdict`` (its text: "verified", "unverified: …" or
"solver failed: …", as ``Solution.verdict`` has it), ``failed_check``, ``hint``, the numbers
behind it, which propagator re-simulated and its error estimate, and ``details`` (the
kind-specific figures, JSON-ready); it saves and loads itself (:meth:`Verdict.to_dict`,
:meth:`Verdict.from_dict`).

Two measures are defined here once, for every kind:

* re-simulation: :func:`resimulate_fields` (physical units) / :func:`resimulate_fields_nd`,
  the one entry point by which a saved or planned field is replayed on the model, body or lab
  frame, piecewise constant or linear (the compiled propagator of :mod:`models.propagate`,
  with its own error estimate; CVODES in :mod:`models.simulate` is its reference);
* open-loop growth: :func:`growth_of_transitions`, G = max_{s ≤ t} ‖Φ(t, s)‖₂ from the
  transition matrices of the linearisation along the result (see GROWTH_WARN).

Units: physical at the boundary (μm, s, mT); growth in the nondimensional state norm
(positions in ℓ, angles in rad).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np

from models.propagate import DEFAULT_TOL, PROPAGATOR, PropagationResult, propagate, propagate_nd, propagate_steps
from models.simulate import FieldKind, Frame
from models.swimmer import SwimmerModel
from ocp.interrupts import check_stop

DEFAULT_TOL_ELL: float = 1e-3
"""Default tolerance of the verdict (units ℓ), also the default of ``Problem.resim_tol_um``:
the default collocation grid was chosen as the cheapest whose re-simulated error on the
benchmark problem stays below it."""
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
GROWTH_MAX_BLOCKS: int = 200
"""At most this many start and end times for the growth factor (the cost is quadratic in it)."""
FIELD_FINITE_MT: float = 1e12
"""Fields beyond this (mT) are not re-simulated: an iterate that exploded, not a plan."""

VERDICT_KINDS: tuple[str, ...] = ("plan", "gait", "move")
"""What a Verdict judges: a Solution's plan, a periodic gait, a long move."""
RESIM_PROPAGATOR: str = PROPAGATOR
"""The propagator behind :func:`resimulate_fields` (recorded in every Verdict): the compiled
DOP853 of :mod:`models.propagate` (CVODES, :mod:`models.simulate`, is its reference in the tests)."""
RESIM_TOL: float = DEFAULT_TOL
"""Bound on the propagator's own estimated error (ℓ and rad): 1e-4, a tenth of the verdict's
default tolerance DEFAULT_TOL_ELL, so the re-simulation's error never decides a verdict."""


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
    """Whether a result's fields, re-simulated, do what it claims (any kind: see the module doc).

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
        resim: the re-simulated trajectory (a Solution of method "resim"), None when not
            re-simulated (not saved by :meth:`to_dict`: a Solution saves it beside itself).
        resim_status: the integrator's status, or why there was no re-simulation.
        sensitivity: the open-loop growth along the plan, None when not computed.
        kind: one of VERDICT_KINDS.
        state: the kind-specific state ("" for a plan; a gait's "open-loop stable", "needs
            heading feedback" or "rejected"; a move's "followed" or "not followed").
        details: kind-specific figures (JSON-ready).
        propagator, propagator_error_um: what re-simulated, and its own error estimate (μm;
            NaN where none was computed).
    """

    verified: bool
    reason: str
    failed_check: str
    hint: str
    tol_um: float = math.nan
    max_deviation_um: float = math.nan
    t_max_deviation_s: float = math.nan
    max_state_deviation: float = math.nan
    tube_um: float | None = None
    path_distance_um: float | None = None
    t_path_distance_s: float | None = None
    target_um: tuple[float, float] | None = None
    end_miss_um: float | None = None
    resim: Any = None
    resim_status: str = ""
    sensitivity: Sensitivity | None = None
    kind: str = "plan"
    state: str = ""
    details: Mapping[str, Any] = field(default_factory=dict)
    propagator: str = RESIM_PROPAGATOR
    propagator_error_um: float = math.nan

    @property
    def verdict(self) -> str:
        """The verdict's text ("verified", "unverified: …", "solver failed: …"): ``reason``."""
        return self.reason

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record (everything but the re-simulated trajectory)."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("resim", "sensitivity", "details")}
        out["target_um"] = None if self.target_um is None else list(self.target_um)
        out["sensitivity"] = None if self.sensitivity is None else asdict(self.sensitivity)
        out["details"] = dict(self.details)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "Verdict":
        """The record written by :meth:`to_dict` (unknown keys ignored, missing ones default;
        null numbers read back as NaN)."""
        known = {f.name: f for f in fields(cls)}
        kw: dict[str, Any] = {}
        for key, value in data.items():
            if key not in known or key == "resim":
                continue
            if key == "sensitivity":
                value = None if value is None else Sensitivity(**{k: (math.nan if v is None else v) for k, v in value.items()})
            elif key == "target_um":
                value = None if value is None else tuple(value)
            elif key == "details":
                value = dict(value or {})
            elif value is None and known[key].default is not None and isinstance(known[key].default, float):
                value = math.nan
            kw[key] = value
        return cls(**kw)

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
            "resim_propagator": self.propagator,
            "resim_propagator_error_um": self.propagator_error_um,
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


# ---- the one re-simulation entry point ---------------------------------------------------
def resimulate_fields_nd(model: SwimmerModel, Z0: np.ndarray, t: np.ndarray, H: np.ndarray, *, frame: Frame = "body",
                         kind: FieldKind = "pwc", tol: float = RESIM_TOL) -> PropagationResult:
    """Replay field samples ``H`` (H₀) on ``model`` from ``Z0`` (ℓ, rad) at the times ``t`` (τ):
    piecewise constant (row k on [t_k, t_{k+1})) or linear, in S1's frame or the lab frame;
    the states at ``t``, with the propagator's own error estimate (``error_point``, ℓ). A
    failed integration, or one whose error estimate stays above ``tol``, is reported (success
    False, the status and message say which), not raised.

    The one propagator (:func:`models.propagate.propagate_nd`, compiled where it pays), in
    chunks of its compiled calls with a stop request honoured between them
    (:func:`ocp.interrupts.check_stop`)."""
    return propagate_nd(model, Z0, t, H, frame=frame, kind=kind, tol=tol, on_chunk=_stop_between_chunks)


def _stop_between_chunks(done: int, total: int) -> None:
    check_stop("a re-simulation")


def resimulate_fields(model: SwimmerModel, Z0: np.ndarray, t_s: np.ndarray, H_mT: np.ndarray, *, frame: Frame = "body",
                      kind: FieldKind = "pwc", tol: float = RESIM_TOL) -> PropagationResult:
    """:func:`resimulate_fields_nd` in physical units: Z0 in μm and rad, t in s, H in mT; the
    result's ``error_point`` in μm."""
    return propagate(model, Z0, t_s, H_mT, frame=frame, kind=kind, tol=tol, on_chunk=_stop_between_chunks)


def resimulate_steps_nd(model: SwimmerModel, Z_starts: np.ndarray, h: np.ndarray | float, H: np.ndarray, *,
                        frame: Frame = "body", tol: float = RESIM_TOL) -> np.ndarray:
    """Independent one-interval replays from given states (ℓ, rad) over h (τ) under constant
    fields H (H₀): the end states (K, nx), NaN rows where a step failed. One-step checks of a
    plan (:mod:`ocp.refine`) use them: each step starts from the plan's own state."""
    check_stop("a re-simulation")
    return propagate_steps(model, Z_starts, h, H, frame=frame, tol=tol).Z


# ---- the one open-loop growth measure ------------------------------------------------------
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


def growth_of_transitions(Phi: np.ndarray, t: np.ndarray, tau_s: float, threshold: float = GROWTH_WARN,
                          max_blocks: int = GROWTH_MAX_BLOCKS) -> Sensitivity:
    """G = max_{s ≤ t} ‖Φ(t, s)‖₂ from the transition matrices Φ_k of consecutive intervals
    [t_k, t_{k+1}] (nondimensional states), where it is reached, and a warning when G >
    ``threshold`` (see GROWTH_WARN); ``tau_s`` is τ (s), for the warning's wording.

    s and t run over ``t``, or over ``max_blocks`` evenly spread of them on longer grids
    (the growth inside one block is then not resolved). Φ(t, s) for every start s is
    accumulated forward at once: O(K²) small products and norms."""
    Phi, t = _blocks(np.asarray(Phi, dtype=float), np.asarray(t, dtype=float), max_blocks)
    n = Phi.shape[1]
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
            f"{t[t_best]:.4g} s (tenfold every {tenfold / tau_s:.3g} tau); this plan cannot be "
            "executed without feedback"
        )
    return Sensitivity(best, float(t[s_best]), float(t[t_best]), tenfold, float(threshold), warning)


__all__ = [
    "DEFAULT_TOL_ELL",
    "FIELD_FINITE_MT",
    "GROWTH_WARN",
    "RESIM_PROPAGATOR",
    "RESIM_TOL",
    "resimulate_steps_nd",
    "SAME_TIME_REL",
    "Sensitivity",
    "VERDICT_KINDS",
    "Verdict",
    "growth_of_transitions",
    "resimulate_fields",
    "resimulate_fields_nd",
]
