"""What a long move is asked (:class:`LongRangeSettings`) and what it gives (:class:`LongRangeResult`).

A result carries the move's verdict as the product's one verdict record
(:class:`ocp.verdict.Verdict`, kind "move", state "followed" or "not followed"), exposed as
``verified``, ``verdict`` (its text) and ``judgement`` like a Solution. A stop request
honoured inside the planner is a :class:`LongRangeStopped` (a StopRequested: every Ctrl-C
handler sees it) that says which phase it stopped and what was computed so far.

Physical units (μm, s, mT, rad).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from models.validation import positive_number, real_number
from ocp.interrupts import StopRequested
from ocp.longrange.correction import Correction, WindowSettings
from ocp.longrange.curve import Curve
from ocp.longrange.cycles import CycleSolution
from ocp.longrange.family import GaitFamily
from ocp.longrange.verify import MoveCheck
from ocp.problem import DEFAULT_DELTA
from ocp.solution import Solution
from ocp.verdict import Verdict

LONGRANGE_MODES: tuple[str, ...] = ("fixed_T", "min_time")
DEFAULT_MARGIN: float = 0.2
"""Fraction of ε kept free in the plan (the plan's tube is (1 − margin)·ε)."""
DEFAULT_SMOOTHNESS: float = 100.0
"""ρ: weight of |Δu|² per cycle against one full-amplitude cycle's energy. The cycle model is exact
for a repeated cycle; a change of controls between cycles starts the next one off its steady
shape (a transient the model does not see), so changes are made to cost: a step of 0.1 in
the steer or amplitude costs as much as one full-amplitude cycle. With ρ = 1 the plans
alternated between cycles and Ipopt needed hundreds of iterations on a 10 l line; with 100 it
converges in tens."""
DEFAULT_MAX_GROWTH: float = 10.0
"""Largest open-loop amplification of a heading error over the whole move that a plan may
have (the product of its cycles' multipliers μ): the shared verdict's threshold, above which
a plan cannot be executed open loop however well it re-simulates."""
METHOD: str = "longrange"
"""``Solution.method`` of the planner's result."""
SUMMARY_FIGURES: tuple[str, ...] = (
    "hmax_mT", "wiggle_um", "wiggle_median_um", "planning_wall_s", "planning_cpu_s", "correction_wall_s",
    "correction_cpu_s", "verification_wall_s", "verification_cpu_s", "wall_time_s", "cpu_time_s",
    "speed_needed_um_per_s", "speed_max_um_per_s", "speed_available_um_per_s", "mean_speed_um_per_s", "theta0_rad",
    "plan_status", "plan_source", "plan_solve_status", "plan_converged", "plan_max_violation", "plan_iterations",
    "plan_energy_mT2_s", "open_loop_max_distance_um", "open_loop_end_distance_um", "drift", "windowed_vs_final_um",
    "t_s_end", "length_um", "plan_growth", "heading_growth_measured", "perturbed_max_deviation_um",
)
"""The planner's figures copied into :meth:`LongRangeResult.summary`."""


class LongRangeStopped(StopRequested):
    """A stop request (Ctrl-C, SIGTERM) honoured inside the planner.

    Attributes:
        phase: what was running ("planning", "open-loop re-simulation", "correction",
            "verification", "robustness re-simulation").
        figures: what was computed so far (JSON-ready: the plan's figures, and once the
            cycle-scale plan is done its controls and poses).
    """

    def __init__(self, message: str, phase: str, figures: dict[str, Any]) -> None:
        super().__init__(message)
        self.phase = phase
        self.figures = figures


@dataclass(frozen=True)
class LongRangeSettings:
    """How to plan a long move (physical units).

    Attributes:
        eps_um: the tube: the tracked point must stay within ε of the path (μm).
        hmax_mT: bound on |H| (mT); None for the library's. Not below the library's: a
            family is used only under the bound its strokes were optimised for (see
            :mod:`ocp.longrange.feasibility`).
        mode: "fixed_T" (the scenario's horizon, least energy) or "min_time".
        theta0_rad: S1's heading at the start (rad), or None to let the plan choose it.
        margin: the plan's tube is (1 − margin)·ε.
        smoothness: ρ of :mod:`ocp.longrange.cycles`.
        window: the correction's receding horizon.
        delta: D ≥ δ is checked on the re-simulation (units D₀).
        open_loop_check: also re-simulate the uncorrected plan (a whole extra re-simulation).
        max_growth: bound on the plan's open-loop amplification Π μ(u_k) of a heading error.
        growth_check: re-simulate the final field once more from a heading perturbed by
            PERTURBATION_RAD and report how much the heading error grew (a whole extra
            re-simulation).
    """

    eps_um: float = 2.0
    hmax_mT: float | None = None
    mode: str = "fixed_T"
    theta0_rad: float | None = None
    margin: float = DEFAULT_MARGIN
    smoothness: float = DEFAULT_SMOOTHNESS
    window: WindowSettings = WindowSettings()
    delta: float = DEFAULT_DELTA
    open_loop_check: bool = True
    max_growth: float = DEFAULT_MAX_GROWTH
    growth_check: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "eps_um", positive_number("eps_um", self.eps_um))
        if self.hmax_mT is not None:
            object.__setattr__(self, "hmax_mT", positive_number("hmax_mT", self.hmax_mT))
        if self.mode not in LONGRANGE_MODES:
            raise ValueError(f"mode must be one of {LONGRANGE_MODES}, got {self.mode!r}")
        if self.theta0_rad is not None:
            object.__setattr__(self, "theta0_rad", real_number("theta0_rad", self.theta0_rad))
        m = real_number("margin", self.margin)
        if not 0 <= m < 1:
            raise ValueError(f"margin must lie in [0, 1), got {self.margin!r}")
        if real_number("smoothness", self.smoothness) < 0:
            raise ValueError(f"smoothness must be non-negative, got {self.smoothness!r}")
        if not isinstance(self.window, WindowSettings):
            raise ValueError(f"window must be a WindowSettings, got {type(self.window).__name__}")
        if real_number("delta", self.delta) < 0:
            raise ValueError(f"delta must be non-negative, got {self.delta!r}")
        if real_number("max_growth", self.max_growth, allow_inf=True) < 1:
            raise ValueError(f"max_growth must be at least 1, got {self.max_growth!r}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {
            "eps_um": self.eps_um, "hmax_mT": self.hmax_mT, "mode": self.mode, "theta0_rad": self.theta0_rad,
            "margin": self.margin, "smoothness": self.smoothness, "window_cycles": self.window.window,
            "horizon_cycles": self.window.horizon, "terminal_weight": self.window.terminal_weight,
            "track_weight": self.window.track_weight, "anchor": self.window.anchor,
            "replan_threshold": self.window.replan_threshold,
            "delta": self.delta, "open_loop_check": self.open_loop_check, "max_growth": self.max_growth,
            "growth_check": self.growth_check,
        }


@dataclass
class LongRangeResult:
    """A planned, corrected and verified long move.

    Attributes:
        status: "followed", "not_followed" or "plan_failed".
        solution: the final field and its re-simulated trajectory (method "longrange"):
            times at every field switch (s), the re-simulated states, the lab field (Hx, Hy)
            applied piecewise constant (row k on [t_k, t_{k+1})) and its body-frame value
            H = r_{−θ(t_k)} (Hx, Hy) at the row's time; ``p_ref`` holds the nearest points of
            the path as a curve (so ``tracking_error_um`` is the distance to the curve).
        check: the figures of the final re-simulation against the path (None when the plan failed).
        plan: the nominal cycle-scale plan (nondimensional).
        correction: the loop's record, or None when the plan failed.
        open_loop: the uncorrected plan's re-simulation check, or None (and open_loop_xy
            its tracked point, μm).
        family: the stroke family used.
        settings: what was asked.
        curve: the path as a curve.
        figures: everything else worth keeping (speeds, wiggle, timings), JSON-ready.
        judgement: the move's verdict record (kind "move").
    """

    status: str
    solution: Solution | None
    check: MoveCheck | None
    plan: CycleSolution
    correction: Correction | None
    open_loop: MoveCheck | None
    family: GaitFamily
    settings: LongRangeSettings
    curve: Curve
    figures: dict[str, Any] = field(default_factory=dict)
    open_loop_xy: np.ndarray | None = None
    judgement: Verdict | None = None

    @property
    def followed(self) -> bool:
        """The final re-simulation stays within ε and ends within ε of the path's end."""
        return self.status == "followed"

    @property
    def verified(self) -> bool:
        """The verdict record says verified (the move was followed)."""
        return self.judgement is not None and self.judgement.verified

    @property
    def verdict(self) -> str:
        """The verdict's text: "verified", "unverified: …" or "solver failed: …"."""
        return "" if self.judgement is None else self.judgement.reason

    def summary(self) -> dict[str, Any]:
        """The entry ``methods.longrange`` of summary.json (the keys it always had, the
        verdict's text and its whole record, ``judgement``)."""
        sol, chk = self.solution, self.check
        out: dict[str, Any] = {
            "method": METHOD,
            "status": self.status,
            "success": self.followed,
            "verified": self.followed,
            "T_s": self.figures.get("T_s"),
            "cycles": self.plan.K,
            "energy_mT2_s": None if sol is None else sol.energy_mT2_s,
            "max_field_mT": None if sol is None else sol.max_field_mT,
            "max_distance_um": None if chk is None else chk.max_distance_um,
            "end_distance_um": None if chk is None else chk.end_distance_um,
            "min_D": None if chk is None else chk.min_D,
            "eps_um": self.settings.eps_um,
            "reason": "" if chk is None else chk.reason,
            "verdict": self.verdict,
            "judgement": None if self.judgement is None else self.judgement.to_dict(),
        }
        out.update({k: self.figures.get(k) for k in SUMMARY_FIGURES})
        return out


__all__ = [
    "DEFAULT_MARGIN", "DEFAULT_MAX_GROWTH", "DEFAULT_SMOOTHNESS", "LONGRANGE_MODES", "LongRangeResult", "LongRangeSettings",
    "LongRangeStopped", "METHOD", "SUMMARY_FIGURES",
]
