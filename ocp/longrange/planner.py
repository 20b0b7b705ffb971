"""The two-scale planner of long moves: plan on the cycle scale, synthesise, correct, verify.

:func:`plan_long_move` takes a fitted stroke family (:mod:`ocp.longrange.family`), a path and
a horizon, and

1. checks that the move is possible at all: the fastest straight cycle of the family under
   the bound, whose band fits the tube, against the mean speed the path needs (a
   :class:`LongRangeInfeasible` error names both speeds and the bound that would do);
2. plans the cycles on the cycle-scale model (:mod:`ocp.longrange.cycles`): K = ⌊T/P⌋
   cycles at least energy (mode "fixed_T"), or the fewest cycles (mode "min_time": most
   progress first, cut where the end is reached, then least energy at that K);
3. synthesises the lab field of the plan (:mod:`ocp.longrange.synthesis`) and, optionally,
   re-simulates it uncorrected (what the cycle model alone achieves);
4. corrects it window by window on the re-simulated dynamics (:mod:`ocp.longrange.correction`);
5. re-simulates the final field once over the whole horizon from the rest shape at the path's
   start (:mod:`ocp.longrange.verify`): followed only if the tracked point stays within ε of
   the path as a curve at every sample and ends within ε of its end.

The tube the plan uses is ε_p = (1 − margin)·ε: the margin is room for what the cycle model
does not see (transients, interpolation). The correction's re-plans get half of it back
(their bands stay within (1 − margin/2)·ε): a least-energy nominal rides the edge of its
tube, and a re-plan that starts off the plan in the same tube may have no feasible point.
(Measured on the 100 μm line with fields rotated to the measured heading: the wider tube
took the end from 23.6 to 15.9 μm short; with the plan's headings, the committed setting,
no 50 mT move needed a re-plan, so the choice is not measured there.) The verdict uses ε
itself.

Physical units at the boundary (μm, s, mT, rad); nondimensional inside.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from models.swimmer import SwimmerModel, as_model
from models.validation import positive_number, real_number
from ocp.longrange.correction import Correction, WindowSettings, correct
from ocp.longrange.curve import Curve
from ocp.longrange.cycles import WINDOW_IPOPT, CycleNLP, CycleSolution, initial_guess
from ocp.longrange.family import OUTPUTS, GaitFamily, band
from ocp.longrange.synthesis import cycle_fields, energy, rotation, time_grid
from ocp.longrange.verify import MoveCheck, check_move, resimulate_lab
from ocp.paths import Path
from ocp.problem import DEFAULT_DELTA
from ocp.solution import D_along, Solution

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
MIN_TIME_OVERSHOOT: float = 1.3
"""The progress problem of the minimum-time mode gets this many times the cycles the path
needs at the fastest straight cycle whose band fits the tube (a curved path may need more;
the progress solve is retried once with twice the cycles)."""
MIN_TIME_SLACK: float = 0.05
"""The minimum-time plan gets this fraction more cycles than the fewest that reach the end:
a plan at the edge of feasibility leaves the correction's re-plans no room (they were seen to
fail when the first window drifted)."""
MIN_TIME_RETRIES: int = 3
"""Extra attempts (each with 3 % more cycles) when the least-energy solve at the minimum K fails."""
METHOD: str = "longrange"
"""``Solution.method`` of the planner's result."""
DEFAULT_MAX_GROWTH: float = 10.0
"""Largest open-loop amplification of a heading error over the whole move that a plan may
have (the product of its cycles' multipliers μ): the shared verdict's threshold, above which
a plan cannot be executed open loop however well it re-simulates."""
PERTURBATION_RAD: float = 1e-6
"""Heading perturbation (rad) of the robustness re-simulation: far above CVODES's tolerance
(1e-10), far below any heading error that matters."""
END_FRACTION: float = 0.25
"""The plan ends within this fraction of its tube ε_p of the path's end (the final point is
not widened by the stroke's wiggle, and a plan may not save energy by stopping short)."""
STRAIGHT_AMPLITUDES: int = 41
"""Amplitudes searched for the straight cycles of the feasibility check."""


class LongRangeInfeasible(ValueError):
    """The move cannot be done under the bound and tube asked for; the message names the
    mean speed the path needs and the fastest the stroke family allows."""

    def __init__(self, message: str, figures: dict[str, Any]) -> None:
        super().__init__(message)
        self.figures = figures


@dataclass(frozen=True)
class LongRangeSettings:
    """How to plan a long move (physical units).

    Attributes:
        eps_um: the tube: the tracked point must stay within ε of the path (μm).
        hmax_mT: bound on |H| (mT); None for the library's. At most the library's: amplitudes
            are limited to hmax/Hmax_library.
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
        check: the verdict of the final re-simulation.
        plan: the nominal cycle-scale plan (nondimensional).
        correction: the loop's record, or None when the plan failed.
        open_loop: the uncorrected plan's re-simulation check, or None (and open_loop_xy
            its tracked point, μm).
        family: the stroke family used.
        settings: what was asked.
        figures: everything else worth keeping (speeds, wiggle, timings), JSON-ready.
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

    @property
    def followed(self) -> bool:
        """The final re-simulation stays within ε and ends within ε of the path's end."""
        return self.status == "followed"

    def summary(self) -> dict[str, Any]:
        """The entry ``methods.longrange`` of summary.json."""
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
        }
        out.update({k: self.figures.get(k) for k in (
            "hmax_mT", "wiggle_um", "wiggle_median_um", "planning_wall_s", "planning_cpu_s", "correction_wall_s",
            "correction_cpu_s", "verification_wall_s", "verification_cpu_s", "wall_time_s", "cpu_time_s",
            "speed_needed_um_per_s", "speed_max_um_per_s", "mean_speed_um_per_s", "theta0_rad",
            "plan_status", "plan_source", "plan_solve_status", "plan_converged", "plan_max_violation", "plan_iterations", "plan_energy_mT2_s", "open_loop_max_distance_um", "open_loop_end_distance_um",
            "drift", "windowed_vs_final_um", "t_s_end", "length_um", "plan_growth", "heading_growth_measured",
            "perturbed_max_deviation_um",
        )})
        return out


def _stroke_wiggle(Z: np.ndarray, n: int, K: int, length_um: float) -> np.ndarray:
    """Band half-width (μm) of the re-simulated tracked point in each cycle about its chord."""
    out = np.zeros(K)
    for k in range(K):
        seg = Z[k * n : (k + 1) * n + 1, 0:2]
        if not np.all(np.isfinite(seg)):
            out[k] = np.nan
            continue
        th = Z[k * n, 2]
        q = (seg - seg[0]) @ rotation(th)  # start frame: r_{−θ} (p − p_k)
        out[k] = band(q, q[-1])[0]
    return out * length_um


def _solution(model: SwimmerModel, t_s: np.ndarray, Z: np.ndarray, H_lab_mT: np.ndarray, curve: Curve, chk: MoveCheck,
              T_s: float, path: Path, stats: dict[str, Any]) -> Solution:
    rows = np.vstack([H_lab_mT, H_lab_mT[-1:]])  # the last row repeats (row convention of ocp.csv)
    th = Z[:, 2]
    H_body = np.einsum("kji,kj->ki", rotation(th), rows)  # r_{−θ} H_lab
    return Solution(
        method=METHOD,
        params=model.params,
        t=t_s,
        Z=Z,
        H=H_body,
        D=D_along(model, Z),
        status="followed" if chk.followed else "not_followed",
        success=chk.followed,
        control="piecewise_constant",
        p_ref=chk.nearest_um,
        path=path,
        T_s=T_s,
        energy_mT2_s=energy(t_s, H_lab_mT),
        verified=chk.followed,
        verdict="verified" if chk.followed else f"unverified: {chk.reason}",
        stats=stats,
        field_frame="lab",
    )


def plan_long_move(
    family: GaitFamily,
    path: Path,
    T_s: float,
    settings: LongRangeSettings = LongRangeSettings(),
    model: SwimmerModel | None = None,
    progress: Callable[[str], None] | None = None,
) -> LongRangeResult:
    """Plan, correct and verify the move along ``path`` over [0, T_s] (see the module doc).

    In mode "min_time" T_s only delimits the curve (the path's points on [0, T_s]); the
    horizon is the plan's. Raises :class:`LongRangeInfeasible` when the family cannot make
    the move under the bound and tube, ValueError on bad input.
    """
    say = progress if progress is not None else (lambda _s: None)
    if not isinstance(family, GaitFamily):
        raise ValueError(f"family must be a GaitFamily, got {type(family).__name__}")
    if not isinstance(path, Path):
        raise ValueError(f"path must be an ocp.paths.Path, got {type(path).__name__}")
    if not isinstance(settings, LongRangeSettings):
        raise ValueError(f"settings must be a LongRangeSettings, got {type(settings).__name__}")
    T_s = positive_number("T_s", T_s)
    m = as_model(family.params if model is None else model, "model")
    params = m.params
    if params != family.params:
        raise ValueError("model is not the family's swimmer")
    path.check_finite(T_s)
    sc = params.scales
    L, tau = sc.length_um, sc.time_s
    t_start_cpu, t_start = time.process_time(), time.perf_counter()
    hmax = family.hmax_mT if settings.hmax_mT is None else settings.hmax_mT
    if hmax > family.hmax_mT * (1 + 1e-9):
        raise ValueError(f"hmax_mT={hmax:g} exceeds the gait library's bound {family.hmax_mT:g} mT: build a library under it")
    a_max = min(1.0, hmax / family.hmax_mT)
    curve = Curve.from_path(path, T_s)
    length = curve.length_um / L
    S = T_s / tau
    pf = path.functions(sc)
    eps = settings.eps_um / L
    eps_p = eps * (1.0 - settings.margin)
    P = family.period
    grid = _cycle_grid(family, a_max)
    fits = grid[:, 3] <= eps_p
    d_any = float(np.max(grid[fits, 2])) if np.any(fits) else 0.0
    straight = _straight_cycles(family, a_max)
    sfits = straight[:, 2] <= eps_p
    a_str = float(straight[sfits][np.argmax(straight[sfits, 1]), 0]) if np.any(sfits) else a_max
    d_str = float(np.max(straight[sfits, 1])) if np.any(sfits) else 0.0  # ℓ per cycle
    v_max = d_any * L / (P * tau)
    log_G = math.log(settings.max_growth) if math.isfinite(settings.max_growth) else math.inf
    figures: dict[str, Any] = {"hmax_mT": hmax, "a_max": a_max, "length_um": curve.length_um, "period_s": P * tau,
                               "speed_max_um_per_s": v_max, "straight_amplitude": a_str,
                               "speed_max_straight_um_per_s": d_str * L / (P * tau)}
    # ---- 1. is the move possible? (no cycle covers more than d_any of the path)
    if settings.mode == "fixed_T":
        K = int(math.floor(S / P * (1 + 1e-12)))
        v_req = curve.length_um / (max(K, 1) * P * tau)  # while the cycles run (the rest of T has no room for one)
        figures["speed_needed_um_per_s"] = v_req
        if K < 1 or length / max(K, 1) > d_any:
            _infeasible(settings, hmax, v_req, v_max, family, L, figures, grid)
    else:
        if d_any <= 0:
            _infeasible(settings, hmax, float("inf"), v_max, family, L, figures, grid)
        # the fastest straight cycle whose band fits sets the pace (turning cycles of the
        # family swim further per cycle but cannot be repeated along a path that does not
        # turn as they do: on a 100 um line at 200 mT, cycles of 2.1 um gave 64 cycles
        # where ~340 are needed)
        K = int(math.ceil(MIN_TIME_OVERSHOOT * length / (d_str if d_str > 0 else d_any))) + 2
    # ---- 2. the cycle-scale plan
    theta_free = settings.theta0_rad is None
    start = curve.points[0] / L
    X0 = np.array([start[0], start[1], 0.0 if theta_free else settings.theta0_rad])
    t_curve = curve.t[:: max(1, curve.t.size // 4000)] / tau
    p_curve = curve.points[:: max(1, curve.t.size // 4000)] / L
    tangent = curve.tangent_angle(t_curve * tau)
    kappa = curve.curvature(t_curve * tau) * L
    need = length / K
    a_guess = _amplitude_for(straight, grid, need, eps_p, a_str) if settings.mode == "fixed_T" else a_str

    def guess_of(K: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return initial_guess(family, t_curve, p_curve, tangent, kappa, K, a_guess, X0, theta_free, length)

    guess = guess_of(K)
    eps_end = END_FRACTION * eps_p
    common = dict(theta_free=theta_free, eps_plan=eps_p, eps_end=eps_end, a_max=a_max, smoothness=settings.smoothness,
                  log_growth_budget=log_G)
    say(f"cycle-scale plan: {K} cycles of {P * tau:.4g} s, tube {settings.eps_um:g} um (plan {eps_p * L:.3g} um), "
        f"a <= {a_max:.3g} ...")
    nlp = CycleNLP(family, pf.p, S, K)
    if settings.mode == "fixed_T":
        plan = nlp.solve(guess, X0, objective="energy", **common)
        build_s = nlp.build_wall_s
    else:
        end = pf.p(S).full().ravel()
        for _ in range(2):  # turning cycles are slower than the bound: one retry with twice the cycles
            prog = nlp.solve(guess, X0, objective="progress", **common)
            dist_end = np.linalg.norm(prog.X[:, 0:2] - end, axis=1)
            reached = np.nonzero((dist_end <= eps_end) & (np.concatenate([[0.0], prog.sigma]) >= S * (1 - 1e-6)))[0]
            if prog.usable and reached.size:
                break
            K *= 2
            nlp = CycleNLP(family, pf.p, S, K)
            guess = guess_of(K)
        if not prog.usable or reached.size == 0:
            raise LongRangeInfeasible(
                f"min_time: no schedule of {K} cycles reaches the path's end (progress solve: {prog.status}); "
                f"no cycle covers more than {d_any * L:.3g} um of it", figures)
        K = int(math.ceil(reached[0] * (1 + MIN_TIME_SLACK)))
        figures["min_time_progress"] = {"status": prog.status, "iterations": prog.iterations, "cycles_tried": prog.K, "cpu_s": prog.cpu_s}
        build_s = nlp.build_wall_s
        plan = None
        for attempt in range(MIN_TIME_RETRIES + 1):
            nlp = CycleNLP(family, pf.p, S, K)
            build_s += nlp.build_wall_s
            if K <= prog.K:  # the progress schedule cut where it reached the end
                g = (prog.X[: K + 1], prog.U[:K], prog.sigma[:K])
            else:  # it reached the end only in its last cycles: a fresh guess of K cycles
                g = guess_of(K)
            plan = nlp.solve(g, X0, objective="energy", **common)
            if plan.usable:
                break
            K = int(math.ceil(K * 1.03))
        assert plan is not None
        T_s = K * P * tau
    if not plan.usable and math.isfinite(log_G) and float(np.max(grid[:, 4])) > 0:  # else no plan can exceed the budget
        # was the growth budget the obstacle? the same problem without it tells
        free = nlp.solve((plan.X, plan.U, plan.sigma) if settings.mode == "fixed_T" else guess, X0, objective="energy",
                         **{**common, "log_growth_budget": math.inf})
        if free.usable:
            G = float(np.exp(np.sum(family.evaluate(free.U[:, 0], free.U[:, 1])[:, OUTPUTS.index("log_growth")])))
            mu = np.exp(family.evaluate(free.U[:, 0], free.U[:, 1])[:, OUTPUTS.index("log_growth")])
            figures.update({"plan_growth_unbounded": G, "multiplier_min": float(mu.min())})
            raise LongRangeInfeasible(
                f"infeasible open loop: the plans that stay in the tube repeat strokes that multiply a heading error by "
                f"{mu.min():.4g}-{mu.max():.4g} per cycle, {G:.3g} over the {free.K} cycles (limit max_growth = "
                f"{settings.max_growth:g}): the field could not be executed, nor re-simulated, without feedback on the "
                "heading; a shorter move, strokes that lock onto the field, or a larger max_growth if the growth is accepted",
                figures)
    plan_source = "cycle-scale solve"
    if not plan.usable and settings.mode == "fixed_T":
        # the full solve found no feasible point (seen on hundreds of cycles under a shared
        # machine's caps): the guess (uniform progress along the curve, each cycle's turn
        # matched to the curvature) is the nominal, and the correction's windowed re-plans,
        # which keep the band in the tube, do the planning
        say(f"plan: {plan.status} without a feasible point; the correction re-plans from the initial guess")
        figures["plan_solve_status"] = plan.status
        Xg, Ug, sg = guess
        plan = CycleSolution(X=np.asarray(Xg, dtype=float), U=np.asarray(Ug, dtype=float), sigma=np.asarray(sg, dtype=float),
                             status=f"initial guess ({plan.status})", success=False, iterations=plan.iterations,
                             objective=math.nan, cpu_s=plan.cpu_s, wall_s=plan.wall_s, max_violation=0.0)
        plan_source = "initial guess"
    figures["plan_source"] = plan_source
    theta0 = float(plan.X[0, 2])
    H_nom = cycle_fields(family, plan.U, plan.X[:-1, 2])
    t_nd = time_grid(family, plan.K, T_s / tau)
    figures.update({"plan_status": plan.status, "plan_converged": plan.success, "plan_max_violation": plan.max_violation,
                    "plan_iterations": plan.iterations, "plan_cpu_s": plan.cpu_s,
                    "plan_build_wall_s": build_s, "theta0_rad": theta0, "T_s": T_s, "cycles": plan.K,
                    "plan_energy_mT2_s": energy(t_nd[: plan.K * family.n_intervals + 1], H_nom) * sc.energy_mT2_s})
    figures["planning_cpu_s"] = time.process_time() - t_start_cpu
    figures["planning_wall_s"] = time.perf_counter() - t_start
    say(f"plan: {plan.status} in {plan.iterations} iterations; {figures['planning_wall_s']:.2f} s planning (wall)")
    Z0 = np.array([X0[0], X0[1], theta0, *params.rest_angles_rad])
    t_s = t_nd * tau
    if not plan.usable:
        return LongRangeResult("plan_failed", None, None, plan, None, None, family, settings, curve, figures)
    # ---- 3. the uncorrected plan, re-simulated (diagnostic)
    open_loop = None
    open_loop_xy = None
    if settings.open_loop_check:
        c0, w0 = time.process_time(), time.perf_counter()
        rows = np.vstack([H_nom, np.zeros((len(t_nd) - 1 - H_nom.shape[0], 2))])
        res = resimulate_lab(m, _phys(Z0, L), t_s, rows * sc.field_mT)
        open_loop = check_move(m, curve, t_s, res.Z, res.success, settings.eps_um, settings.delta)
        open_loop_xy = res.Z[:, 0:2].copy()
        figures.update({"open_loop_max_distance_um": open_loop.max_distance_um, "open_loop_end_distance_um": open_loop.end_distance_um,
                        "open_loop_cpu_s": time.process_time() - c0, "open_loop_wall_s": time.perf_counter() - w0})
        say(f"uncorrected plan re-simulated: max distance {open_loop.max_distance_um:.3g} um, end {open_loop.end_distance_um:.3g} um")
    # ---- 4. correction
    c0, w0 = time.process_time(), time.perf_counter()
    M = min(settings.window.horizon, plan.K)
    mpc = CycleNLP(family, pf.p, S, M, ipopt=WINDOW_IPOPT)
    eps_rp = eps * (1.0 - 0.5 * settings.margin)
    figures["replan_eps_um"] = eps_rp * L
    corr = correct(family, m, plan, mpc, Z0, t_nd, settings=settings.window, eps_plan=eps_p, eps_end=eps_end, eps_replan=eps_rp, a_max=a_max,
                   smoothness=settings.smoothness, log_growth_budget=log_G, progress=say)
    figures["drift"] = corr.drift_summary(L)
    figures["correction_loop_cpu_s"] = corr.cpu_s
    figures["correction_replan_cpu_s"] = corr.replan_cpu_s
    figures["correction_simulate_cpu_s"] = corr.simulate_cpu_s
    # ---- 5. the verdict: one re-simulation of the final field over the whole horizon
    c1, w1 = time.process_time(), time.perf_counter()
    H_mT = corr.H_lab * sc.field_mT
    res = resimulate_lab(m, _phys(Z0, L), t_s, H_mT)
    chk = check_move(m, curve, t_s, res.Z, res.success, settings.eps_um, settings.delta)
    figures["verification_cpu_s"] = time.process_time() - c1
    figures["verification_wall_s"] = time.perf_counter() - w1
    figures["correction_cpu_s"] = time.process_time() - c0
    figures["correction_wall_s"] = time.perf_counter() - w0
    figures["cpu_time_s"] = time.process_time() - t_start_cpu
    figures["wall_time_s"] = time.perf_counter() - t_start
    U_applied = corr.U
    figures["plan_growth"] = float(np.exp(np.sum(family.evaluate(U_applied[:, 0], U_applied[:, 1])[:, OUTPUTS.index("log_growth")])))
    if settings.growth_check and res.success:
        c2 = time.process_time()
        Zp0 = _phys(Z0, L)
        Zp0[2] += PERTURBATION_RAD
        pert = resimulate_lab(m, Zp0, t_s, H_mT)
        ok = np.all(np.isfinite(pert.Z), axis=1)
        dth = np.abs(pert.Z[ok, 2] - res.Z[ok, 2])
        figures["heading_growth_measured"] = float(np.max(dth) / PERTURBATION_RAD) if np.any(ok) else math.inf
        figures["perturbed_max_deviation_um"] = float(np.max(np.linalg.norm(pert.Z[ok, 0:2] - res.Z[ok, 0:2], axis=1))) if np.any(ok) else math.inf
        figures["growth_check_cpu_s"] = time.process_time() - c2
        say(f"robustness: a heading error of {PERTURBATION_RAD:g} rad at the start grows {figures['heading_growth_measured']:.3g}-fold "
            f"(the tracked point moves by up to {figures['perturbed_max_deviation_um']:.3g} um)")
    Zw = _phys_rows(corr.Z, L)
    both = np.all(np.isfinite(Zw), axis=1) & np.all(np.isfinite(res.Z), axis=1)
    figures["windowed_vs_final_um"] = float(np.max(np.linalg.norm(Zw[both, 0:2] - res.Z[both, 0:2], axis=1))) if np.any(both) else None
    n = family.n_intervals
    wig = _stroke_wiggle(res.Z, n, plan.K, 1.0)
    figures["wiggle_um"] = float(np.nanmax(wig)) if wig.size else 0.0
    figures["wiggle_median_um"] = float(np.nanmedian(wig)) if wig.size else 0.0
    figures["wiggle_per_cycle_um"] = wig.tolist()
    figures["mean_speed_um_per_s"] = curve.length_um / T_s
    figures["t_s_end"] = float(t_s[-1])
    figures["controls"] = corr.U.tolist()
    figures["theta_anchor_rad"] = corr.theta_anchor.tolist()
    figures["nominal_controls"] = plan.U.tolist()
    figures["nominal_poses"] = (plan.X * np.array([L, L, 1.0])).tolist()
    stats = {"longrange": {k: v for k, v in figures.items() if k not in ("wiggle_per_cycle_um", "controls", "theta_anchor_rad", "nominal_controls", "nominal_poses")},
             "field_frame": "lab", "settings": settings.to_dict()}
    sol = _solution(m, t_s, res.Z, H_mT, curve, chk, T_s, path, stats)
    say(f"verdict: {'followed' if chk.followed else 'NOT followed'}; max distance {chk.max_distance_um:.3g} um, "
        f"end {chk.end_distance_um:.3g} um, stroke wiggle {figures['wiggle_um']:.3g} um")
    return LongRangeResult("followed" if chk.followed else "not_followed", sol, chk, plan, corr, open_loop, family, settings, curve,
                           figures, open_loop_xy)


def _phys(Z: np.ndarray, L: float) -> np.ndarray:
    z = np.array(Z, dtype=float)
    z[0:2] *= L
    return z


def _phys_rows(Z: np.ndarray, L: float) -> np.ndarray:
    z = np.array(Z, dtype=float)
    z[:, 0:2] *= L
    return z


def _straight_cycles(family: GaitFamily, a_max: float) -> np.ndarray:
    """Rows (amplitude, distance ℓ, wiggle ℓ, log μ, steer) of the family's cycles that do
    not turn, on STRAIGHT_AMPLITUDES amplitudes up to a_max (none where every cycle turns)."""
    rows = []
    for a in np.linspace(0.0, a_max, STRAIGHT_AMPLITUDES)[1:]:
        s = family.straight_steer(float(a))
        if s is None:
            continue
        f = family.evaluate(s, a)[0]
        rows.append([a, math.hypot(f[0], f[1]), f[OUTPUTS.index("wiggle")], f[OUTPUTS.index("log_growth")], s])
    return np.array(rows) if rows else np.zeros((0, 5))


def _cycle_grid(family: GaitFamily, a_max: float, n: int = STRAIGHT_AMPLITUDES) -> np.ndarray:
    """Rows (amplitude, steer, distance ℓ, wiggle ℓ, log μ, turn rad) of the family on an
    n × n grid of (a ≤ a_max, s)."""
    A, Sg = np.meshgrid(np.linspace(0.0, a_max, n)[1:], np.linspace(-1.0, 1.0, n), indexing="ij")
    f = family.evaluate(Sg.ravel(), A.ravel())
    return np.column_stack([A.ravel(), Sg.ravel(), np.hypot(f[:, 0], f[:, 1]), f[:, OUTPUTS.index("wiggle")],
                            f[:, OUTPUTS.index("log_growth")], f[:, 2]])


def _amplitude_for(straight: np.ndarray, grid: np.ndarray, need: float, eps_p: float, fallback: float) -> float:
    """A guess of the amplitude: the smallest of a straight cycle that covers 1.05·``need``
    (ℓ per cycle) with its band in the tube, else that of the least turning such cycle."""
    ok = (straight[:, 1] >= 1.05 * need) & (straight[:, 2] <= eps_p)
    if np.any(ok):
        return float(straight[ok, 0].min())
    ok = (grid[:, 2] >= 1.05 * need) & (grid[:, 3] <= eps_p)
    return float(grid[ok][np.argmin(np.abs(grid[ok, 5])), 0]) if np.any(ok) else float(fallback)


def _infeasible(settings: LongRangeSettings, hmax: float, v_req: float, v_max: float, family: GaitFamily, L: float,
                figures: dict[str, Any], grid: np.ndarray) -> None:
    """Raise :class:`LongRangeInfeasible` with the speeds and what would do."""
    per_cycle = L / (family.period * family.params.scales.time_s)
    v_free = float(np.max(grid[:, 2])) * per_cycle if grid.size else 0.0
    figures.update({"speed_needed_um_per_s": v_req, "speed_max_um_per_s": v_max, "speed_max_any_tube_um_per_s": v_free})
    if v_free >= v_req > v_max:
        w = float(np.min(grid[grid[:, 2] * per_cycle >= v_req, 3])) * L
        hint = (f"the bound allows {v_free:.4g} um/s, but only with strokes whose wiggle ({w:.3g} um) does not fit the "
                f"tube: a larger eps or a longer T would do")
    elif v_free > 0 and math.isfinite(v_req):
        hint = f"about Hmax = {hmax * math.sqrt(v_req / v_free):.3g} mT would be needed (speed grows like the field squared), or a longer T"
    else:
        hint = "a larger Hmax or eps"
    raise LongRangeInfeasible(
        f"infeasible: the path ({figures['length_um']:.4g} um) needs a mean speed of {v_req:.4g} um/s; under |H| <= {hmax:g} mT "
        f"no stroke of the gait family whose wiggle fits the tube eps = {settings.eps_um:g} um swims faster than {v_max:.4g} um/s; {hint}",
        figures,
    )


__all__ = ["LONGRANGE_MODES", "LongRangeInfeasible", "LongRangeResult", "LongRangeSettings", "METHOD", "plan_long_move"]
