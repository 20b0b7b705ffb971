"""The two-scale planner of long moves: plan on the cycle scale, synthesise, correct, verify.

:func:`plan_long_move` takes a fitted stroke family (:mod:`ocp.longrange.family`), a path and
a horizon, and

1. checks that the move is possible at all (:mod:`ocp.longrange.feasibility`): the family is
   used only under the bound of the library it was built from; the mean speed the path needs
   against the fastest verified straight stroke under the bound (when the strokes at hand are
   given), and against the fastest cycle of the family whose band fits the tube; a
   :class:`LongRangeInfeasible` error names the speeds and what would do;
2. plans the cycles on the cycle-scale model (:mod:`ocp.longrange.cycles`): K = ⌊T/P⌋
   cycles at least energy (mode "fixed_T"), or the fewest cycles (mode "min_time": most
   progress first, cut where the end is reached, then least energy at that K);
3. synthesises the lab field of the plan (:mod:`ocp.longrange.synthesis`) and, optionally,
   re-simulates it uncorrected (what the cycle model alone achieves);
4. corrects it window by window on the re-simulated dynamics (:mod:`ocp.longrange.correction`);
5. re-simulates the final field once over the whole horizon from the rest shape at the path's
   start (:mod:`ocp.longrange.verify`): followed only if the tracked point stays within ε of
   the path as a curve at every sample and ends within ε of its end; the verdict is the
   product's one record (:class:`ocp.verdict.Verdict`, kind "move").

Stopping: the whole planner runs inside the stop guard (:mod:`ocp.interrupts`); a stop
request stops the cycle-scale Ipopt (its iterate is never used as a plan), the correction
between cycles and the re-simulations between chunks, and is raised as
:class:`LongRangeStopped` naming the phase and carrying what was computed.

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
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from models.frames import lab_to_body
from models.swimmer import SwimmerModel, as_model
from models.validation import positive_number
from ocp.files import jsonable
from ocp.interrupts import StopRequested, stop_on_signals
from ocp.longrange.correction import Correction, correct
from ocp.longrange.curve import Curve
from ocp.longrange.cycles import WINDOW_IPOPT, CycleNLP, CycleSolution, initial_guess
from ocp.longrange.family import OUTPUTS, GaitFamily, band
from ocp.longrange.feasibility import (
    BOUND_RTOL, Build, LongRangeInfeasible, Pace, Stroke, family_stroke, fastest_within, guess_amplitude, pace,
    speed_infeasible, tube_infeasible,
)
from ocp.longrange.result import METHOD, LongRangeResult, LongRangeSettings, LongRangeStopped
from ocp.longrange.synthesis import cycle_fields, energy, time_grid
from ocp.longrange.verify import MoveCheck, check_move, chunk_size, move_verdict, plan_failed_verdict, resimulate_lab
from ocp.paths import Path, PathFunctions
from ocp.solution import D_along, Solution

MIN_TIME_OVERSHOOT: float = 1.3
"""The progress problem of the minimum-time mode gets this many times the cycles the path
needs at the fastest straight cycle whose band fits the tube (a curved path may need more;
the progress solve is retried once with twice the cycles)."""
MIN_TIME_SLACK: float = 0.05
"""The minimum-time plan gets this fraction more cycles than the fewest that reach the end:
a plan at the edge of feasibility leaves the correction's re-plans no room (they were seen to
fail when the first window drifted)."""
MIN_TIME_RETRIES: int = 3
"""Extra attempts when the least-energy solve at the minimum K fails."""
MIN_TIME_RETRY_GROWTH: float = 1.03
"""Each extra attempt of the minimum-time mode has this many times the cycles of the one before."""
REACHED_RTOL: float = 1e-6
"""A cycle of the progress schedule has reached the path's end when its path time is within
this fraction of the horizon S of S (and its pose within ε_end of the end)."""
PERTURBATION_RAD: float = 1e-6
"""Heading perturbation (rad) of the robustness re-simulation: far above CVODES's tolerance
(1e-10), far below any heading error that matters."""
END_FRACTION: float = 0.25
"""The plan ends within this fraction of its tube ε_p of the path's end (the final point is
not widened by the stroke's wiggle, and a plan may not save energy by stopping short)."""
GUESS_SAMPLES: int = 4000
"""At most about this many samples of the curve for the initial guess."""
PLAN_ONLY_FIGURES: tuple[str, ...] = ("wiggle_per_cycle_um", "controls", "theta_anchor_rad", "nominal_controls", "nominal_poses")
"""The per-cycle figures kept out of the Solution's stats (they are in the result's figures)."""


@dataclass
class _Move:
    """What every step of the planner needs (nondimensional unless the name says): S is the
    path's horizon (τ: the curve is its points on [0, S]), T_s the move's (s; in mode
    "min_time" the plan's)."""

    family: GaitFamily
    model: SwimmerModel
    settings: LongRangeSettings
    path: Path
    curve: Curve
    pf: PathFunctions
    S: float
    T_s: float
    hmax: float
    a_max: float
    say: Callable[[str], None]
    figures: dict[str, Any]
    phase: str = "planning"
    cpu0: float = 0.0
    wall0: float = 0.0

    @property
    def L(self) -> float:
        """ℓ (μm)."""
        return self.model.params.scales.length_um

    @property
    def tau(self) -> float:
        """τ (s)."""
        return self.model.params.scales.time_s

    @property
    def eps_p(self) -> float:
        """The plan's tube (ℓ)."""
        return self.settings.eps_um / self.L * (1.0 - self.settings.margin)

    @property
    def log_G(self) -> float:
        """The growth budget log(max_growth)."""
        return math.log(self.settings.max_growth) if math.isfinite(self.settings.max_growth) else math.inf

    def X0(self) -> np.ndarray:
        """The start pose (ℓ, ℓ, rad): the path's start, θ0 as asked (0 when free)."""
        start = self.curve.points[0] / self.L
        return np.array([start[0], start[1], 0.0 if self.settings.theta0_rad is None else self.settings.theta0_rad])

    def common(self) -> dict[str, Any]:
        """The settings every cycle-scale solve of the full plan shares."""
        return dict(theta_free=self.settings.theta0_rad is None, eps_plan=self.eps_p, eps_end=END_FRACTION * self.eps_p,
                    a_max=self.a_max, smoothness=self.settings.smoothness, log_growth_budget=self.log_G)


def _setup(family: GaitFamily, path: Path, T_s: float, settings: LongRangeSettings, model: SwimmerModel | None,
           progress: Callable[[str], None] | None) -> _Move:
    """Validate the input and gather what every step needs."""
    if not isinstance(family, GaitFamily):
        raise ValueError(f"family must be a GaitFamily, got {type(family).__name__}")
    if not isinstance(path, Path):
        raise ValueError(f"path must be an ocp.paths.Path, got {type(path).__name__}")
    if not isinstance(settings, LongRangeSettings):
        raise ValueError(f"settings must be a LongRangeSettings, got {type(settings).__name__}")
    T_s = positive_number("T_s", T_s)
    m = as_model(family.params if model is None else model, "model")
    if m.params != family.params:
        raise ValueError("model is not the family's swimmer")
    path.check_finite(T_s)
    hmax = family.hmax_mT if settings.hmax_mT is None else settings.hmax_mT
    if hmax > family.hmax_mT * (1 + BOUND_RTOL):
        raise ValueError(f"hmax_mT={hmax:g} exceeds the gait library's bound {family.hmax_mT:g} mT: build a library under it")
    curve = Curve.from_path(path, T_s)
    sc = m.params.scales
    mv = _Move(family, m, settings, path, curve, path.functions(sc), T_s / sc.time_s, T_s, hmax, min(1.0, hmax / family.hmax_mT),
               progress if progress is not None else (lambda _s: None), {}, cpu0=time.process_time(), wall0=time.perf_counter())
    mv.figures.update({"hmax_mT": hmax, "a_max": mv.a_max, "length_um": curve.length_um, "period_s": family.period * sc.time_s})
    return mv


def _check(mv: _Move, strokes: Sequence[Stroke], build: Build | None) -> tuple[int, Pace]:
    """Step 1 (module doc): the number of cycles to plan and the family's pace, or
    LongRangeInfeasible."""
    st, fam, f = mv.settings, mv.family, mv.figures
    P_s = fam.period * mv.tau
    fixed = st.mode == "fixed_T"
    K = int(math.floor(mv.S / fam.period * (1 + 1e-12)))
    v_req = mv.curve.length_um / (max(K, 1) * P_s) if fixed else math.nan  # while the cycles run
    if mv.hmax < fam.hmax_mT * (1 - BOUND_RTOL):  # the family's strokes are not for this bound
        raise speed_infeasible(v_need=v_req, length_um=mv.curve.length_um, T_s=mv.T_s if fixed else None, hmax_mT=mv.hmax,
                               strokes=strokes, figures=f, refused_mT=fam.hmax_mT, estimate=family_stroke(fam), build=build,
                               built_mT=[fam.hmax_mT])
    p = pace(fam, mv.a_max, mv.eps_p)
    v_max = p.d_any * mv.L / P_s
    f.update({"speed_max_um_per_s": v_max, "straight_amplitude": p.a_str, "speed_max_straight_um_per_s": p.d_str * mv.L / P_s})
    if not fixed:
        if p.d_any <= 0:
            raise tube_infeasible(st.eps_um, mv.hmax, math.inf, v_max, fam, f, p.grid)
        # the fastest straight cycle whose band fits sets the pace (turning cycles of the
        # family swim further per cycle but cannot be repeated along a path that does not
        # turn as they do: on a 100 um line at 200 mT, cycles of 2.1 um gave 64 cycles
        # where ~340 are needed)
        length = mv.curve.length_um / mv.L
        return int(math.ceil(MIN_TIME_OVERSHOOT * length / (p.d_str if p.d_str > 0 else p.d_any))) + 2, p
    f["speed_needed_um_per_s"] = v_req
    best = fastest_within(strokes, mv.hmax)
    if best is not None:  # a verified straight stroke under the bound is at hand: it sets the pace
        f["speed_available_um_per_s"] = best.speed_um_per_s
        if v_req > best.speed_um_per_s:
            raise speed_infeasible(v_need=v_req, length_um=mv.curve.length_um, T_s=mv.T_s, hmax_mT=mv.hmax, strokes=strokes,
                                   figures=f, estimate=family_stroke(fam), build=build, built_mT=[fam.hmax_mT])
    if K < 1 or mv.curve.length_um / mv.L / max(K, 1) > p.d_any:
        raise tube_infeasible(st.eps_um, mv.hmax, v_req, v_max, fam, f, p.grid)
    return K, p


Guess = tuple[np.ndarray, np.ndarray, np.ndarray]


def _guesser(mv: _Move, p: Pace, K: int) -> Callable[[int], Guess]:
    """guess_of(K): the initial guess of K cycles (uniform progress, turns matched to the curvature)."""
    curve, L, tau = mv.curve, mv.L, mv.tau
    stride = max(1, curve.t.size // GUESS_SAMPLES)
    t_curve, p_curve = curve.t[::stride] / tau, curve.points[::stride] / L
    tangent, kappa = curve.tangent_angle(t_curve * tau), curve.curvature(t_curve * tau) * L
    length = curve.length_um / L
    a_guess = guess_amplitude(p, length / K, mv.eps_p, p.a_str) if mv.settings.mode == "fixed_T" else p.a_str
    X0, free = mv.X0(), mv.settings.theta0_rad is None
    return lambda k: initial_guess(mv.family, t_curve, p_curve, tangent, kappa, k, a_guess, X0, free, length)


def _min_time(mv: _Move, K: int, guess_of: Callable[[int], Guess], p: Pace) -> tuple[CycleSolution, CycleNLP, Guess, float]:
    """Mode "min_time": most progress first, cut where the end is reached, then least energy."""
    fam, S, X0, common = mv.family, mv.S, mv.X0(), mv.common()
    end = mv.pf.p(S).full().ravel()
    nlp, guess = CycleNLP(fam, mv.pf.p, S, K), guess_of(K)
    for _ in range(2):  # turning cycles are slower than the bound: one retry with twice the cycles
        prog = nlp.solve(guess, X0, objective="progress", log=mv.say, **common)
        dist_end = np.linalg.norm(prog.X[:, 0:2] - end, axis=1)
        reached = np.nonzero((dist_end <= common["eps_end"]) & (np.concatenate([[0.0], prog.sigma]) >= S * (1 - REACHED_RTOL)))[0]
        if prog.usable and reached.size:
            break
        K *= 2
        nlp, guess = CycleNLP(fam, mv.pf.p, S, K), guess_of(K)
    if not prog.usable or reached.size == 0:
        raise LongRangeInfeasible(
            f"min_time: no schedule of {prog.K} cycles reaches the path's end (progress solve: {prog.status}); "
            f"no cycle covers more than {p.d_any * mv.L:.3g} um of it", mv.figures)
    K = int(math.ceil(reached[0] * (1 + MIN_TIME_SLACK)))
    mv.figures["min_time_progress"] = {"status": prog.status, "iterations": prog.iterations, "cycles_tried": prog.K, "cpu_s": prog.cpu_s}
    build_s = nlp.build_wall_s
    for _ in range(MIN_TIME_RETRIES + 1):
        nlp = CycleNLP(fam, mv.pf.p, S, K)
        build_s += nlp.build_wall_s
        # the progress schedule cut where it reached the end, or (it reached the end only in
        # its last cycles) a fresh guess of K cycles
        guess = (prog.X[: K + 1], prog.U[:K], prog.sigma[:K]) if K <= prog.K else guess_of(K)
        plan = nlp.solve(guess, X0, objective="energy", log=mv.say, **common)
        if plan.usable:
            break
        K = int(math.ceil(K * MIN_TIME_RETRY_GROWTH))
    mv.T_s = K * fam.period * mv.tau
    return plan, nlp, guess, build_s


def _growth_obstacle(mv: _Move, nlp: CycleNLP, plan: CycleSolution, guess: Guess) -> None:
    """Was the growth budget what made the plan infeasible? The same problem without it tells
    (LongRangeInfeasible when it has a feasible point)."""
    start = (plan.X, plan.U, plan.sigma) if mv.settings.mode == "fixed_T" else guess
    free = nlp.solve(start, mv.X0(), objective="energy", **{**mv.common(), "log_growth_budget": math.inf})
    if not free.usable:
        return
    log_mu = mv.family.evaluate(free.U[:, 0], free.U[:, 1])[:, OUTPUTS.index("log_growth")]
    mu, G = np.exp(log_mu), float(np.exp(np.sum(log_mu)))
    mv.figures.update({"plan_growth_unbounded": G, "multiplier_min": float(mu.min())})
    raise LongRangeInfeasible(
        f"infeasible open loop: the plans that stay in the tube repeat strokes that multiply a heading error by "
        f"{mu.min():.4g}-{mu.max():.4g} per cycle, {G:.3g} over the {free.K} cycles (limit max_growth = "
        f"{mv.settings.max_growth:g}): the field could not be executed, nor re-simulated, without feedback on the "
        "heading; a shorter move, strokes that lock onto the field, or a larger max_growth if the growth is accepted",
        mv.figures)


def _plan(mv: _Move, K: int, p: Pace) -> CycleSolution:
    """Step 2 (module doc): the nominal cycle-scale plan, its figures in ``mv.figures``."""
    fam, st, f = mv.family, mv.settings, mv.figures
    guess_of = _guesser(mv, p, K)
    mv.say(f"cycle-scale plan: {K} cycles of {fam.period * mv.tau:.4g} s, tube {st.eps_um:g} um (plan {mv.eps_p * mv.L:.3g} um), "
           f"a <= {mv.a_max:.3g} ...")
    if st.mode == "fixed_T":
        nlp, guess = CycleNLP(fam, mv.pf.p, mv.S, K), guess_of(K)
        plan = nlp.solve(guess, mv.X0(), objective="energy", log=mv.say, **mv.common())
        build_s = nlp.build_wall_s
    else:
        plan, nlp, guess, build_s = _min_time(mv, K, guess_of, p)
    if not plan.usable and math.isfinite(mv.log_G) and float(np.max(p.grid[:, 4])) > 0:  # else no plan can exceed the budget
        _growth_obstacle(mv, nlp, plan, guess)
    f["plan_source"] = "cycle-scale solve"
    if not plan.usable and st.mode == "fixed_T":
        # the full solve found no feasible point (seen on hundreds of cycles under a shared
        # machine's caps): the guess (uniform progress along the curve, each cycle's turn
        # matched to the curvature) is the nominal, and the correction's windowed re-plans,
        # which keep the band in the tube, do the planning
        mv.say(f"plan: {plan.status} without a feasible point; the correction re-plans from the initial guess")
        f["plan_solve_status"] = plan.status
        Xg, Ug, sg = guess
        plan = CycleSolution(X=np.asarray(Xg, dtype=float), U=np.asarray(Ug, dtype=float), sigma=np.asarray(sg, dtype=float),
                             status=f"initial guess ({plan.status})", success=False, iterations=plan.iterations,
                             objective=math.nan, cpu_s=plan.cpu_s, wall_s=plan.wall_s, max_violation=0.0)
        f["plan_source"] = "initial guess"
    H_nom = cycle_fields(fam, plan.U, plan.X[:-1, 2])
    t_nd = time_grid(fam, plan.K, mv.T_s / mv.tau)
    f.update({"plan_status": plan.status, "plan_converged": plan.success, "plan_max_violation": plan.max_violation,
              "plan_iterations": plan.iterations, "plan_cpu_s": plan.cpu_s, "plan_build_wall_s": build_s,
              "theta0_rad": float(plan.X[0, 2]), "T_s": mv.T_s, "cycles": plan.K,
              "plan_energy_mT2_s": energy(t_nd[: plan.K * fam.n_intervals + 1], H_nom) * fam.params.scales.energy_mT2_s,
              "nominal_controls": plan.U.tolist(), "nominal_poses": (plan.X * np.array([mv.L, mv.L, 1.0])).tolist()})
    f["planning_cpu_s"] = time.process_time() - mv.cpu0
    f["planning_wall_s"] = time.perf_counter() - mv.wall0
    mv.say(f"plan: {plan.status} in {plan.iterations} iterations; {f['planning_wall_s']:.2f} s planning (wall)")
    return plan


def _open_loop(mv: _Move, plan: CycleSolution, Z0: np.ndarray, t_nd: np.ndarray) -> tuple[MoveCheck, np.ndarray]:
    """Step 3 (diagnostic): the uncorrected plan's field, re-simulated."""
    mv.phase = "open-loop re-simulation"
    c0, w0 = time.process_time(), time.perf_counter()
    H_nom = cycle_fields(mv.family, plan.U, plan.X[:-1, 2])
    rows = np.vstack([H_nom, np.zeros((len(t_nd) - 1 - H_nom.shape[0], 2))])
    t_s = t_nd * mv.tau
    res = resimulate_lab(mv.model, _phys(Z0, mv.L), t_s, rows * mv.model.params.scales.field_mT,
                         chunk=chunk_size(mv.family.n_intervals), label="uncorrected plan re-simulated", progress=mv.say)
    chk = check_move(mv.model, mv.curve, t_s, res.Z, res.success, mv.settings.eps_um, mv.settings.delta)
    mv.figures.update({"open_loop_max_distance_um": chk.max_distance_um, "open_loop_end_distance_um": chk.end_distance_um,
                       "open_loop_cpu_s": time.process_time() - c0, "open_loop_wall_s": time.perf_counter() - w0})
    mv.say(f"uncorrected plan re-simulated: max distance {chk.max_distance_um:.3g} um, end {chk.end_distance_um:.3g} um")
    return chk, res.Z[:, 0:2].copy()


def _correct(mv: _Move, plan: CycleSolution, Z0: np.ndarray, t_nd: np.ndarray) -> Correction:
    """Step 4: the correction loop."""
    mv.phase = "correction"
    st, L = mv.settings, mv.L
    mpc = CycleNLP(mv.family, mv.pf.p, mv.S, min(st.window.horizon, plan.K), ipopt=WINDOW_IPOPT)
    eps_rp = st.eps_um / L * (1.0 - 0.5 * st.margin)
    mv.figures["replan_eps_um"] = eps_rp * L
    corr = correct(mv.family, mv.model, plan, mpc, Z0, t_nd, settings=st.window, eps_plan=mv.eps_p, eps_end=END_FRACTION * mv.eps_p,
                   eps_replan=eps_rp, a_max=mv.a_max, smoothness=st.smoothness, log_growth_budget=mv.log_G, progress=mv.say)
    mv.figures.update({"drift": corr.drift_summary(L), "correction_loop_cpu_s": corr.cpu_s,
                       "correction_replan_cpu_s": corr.replan_cpu_s, "correction_simulate_cpu_s": corr.simulate_cpu_s})
    return corr


def _growth_check(mv: _Move, Z0: np.ndarray, t_s: np.ndarray, H_mT: np.ndarray, Z: np.ndarray) -> None:
    """The final field re-simulated from a heading perturbed by PERTURBATION_RAD: how much the
    heading error grows, how far the tracked point moves."""
    mv.phase = "robustness re-simulation"
    c2 = time.process_time()
    Zp0 = _phys(Z0, mv.L)
    Zp0[2] += PERTURBATION_RAD
    pert = resimulate_lab(mv.model, Zp0, t_s, H_mT, chunk=chunk_size(mv.family.n_intervals), label="robustness re-simulation",
                          progress=mv.say)
    ok = np.all(np.isfinite(pert.Z), axis=1)
    f = mv.figures
    f["heading_growth_measured"] = float(np.max(np.abs(pert.Z[ok, 2] - Z[ok, 2])) / PERTURBATION_RAD) if np.any(ok) else math.inf
    f["perturbed_max_deviation_um"] = float(np.max(np.linalg.norm(pert.Z[ok, 0:2] - Z[ok, 0:2], axis=1))) if np.any(ok) else math.inf
    f["growth_check_cpu_s"] = time.process_time() - c2
    mv.say(f"robustness: a heading error of {PERTURBATION_RAD:g} rad at the start grows {f['heading_growth_measured']:.3g}-fold "
           f"(the tracked point moves by up to {f['perturbed_max_deviation_um']:.3g} um)")


def _run(mv: _Move, strokes: Sequence[Stroke], build: Build | None) -> LongRangeResult:
    """Steps 1-5 of the module doc."""
    st, fam, f = mv.settings, mv.family, mv.figures
    K, p = _check(mv, strokes, build)
    plan = _plan(mv, K, p)
    Z0 = np.array([*mv.X0()[0:2], float(plan.X[0, 2]), *fam.params.rest_angles_rad])
    t_nd = time_grid(fam, plan.K, mv.T_s / mv.tau)
    t_s = t_nd * mv.tau
    if not plan.usable:
        return LongRangeResult("plan_failed", None, None, plan, None, None, fam, st, mv.curve, f, judgement=plan_failed_verdict(plan.status))
    open_loop, open_loop_xy = _open_loop(mv, plan, Z0, t_nd) if st.open_loop_check else (None, None)
    c0, w0 = time.process_time(), time.perf_counter()
    corr = _correct(mv, plan, Z0, t_nd)
    mv.phase = "verification"  # step 5: one re-simulation of the final field over the whole horizon
    c1, w1 = time.process_time(), time.perf_counter()
    H_mT = corr.H_lab * fam.params.scales.field_mT
    res = resimulate_lab(mv.model, _phys(Z0, mv.L), t_s, H_mT, chunk=chunk_size(fam.n_intervals),
                         label="verification: the final field re-simulated", progress=mv.say)
    chk = check_move(mv.model, mv.curve, t_s, res.Z, res.success, st.eps_um, st.delta)
    f.update({"verification_cpu_s": time.process_time() - c1, "verification_wall_s": time.perf_counter() - w1,
              "correction_cpu_s": time.process_time() - c0, "correction_wall_s": time.perf_counter() - w0,
              "cpu_time_s": time.process_time() - mv.cpu0, "wall_time_s": time.perf_counter() - mv.wall0})
    f["plan_growth"] = float(np.exp(np.sum(fam.evaluate(corr.U[:, 0], corr.U[:, 1])[:, OUTPUTS.index("log_growth")])))
    if st.growth_check and res.success:
        _growth_check(mv, Z0, t_s, H_mT, res.Z)
    return _finish(mv, plan, corr, res.Z, chk, H_mT, t_s, open_loop, open_loop_xy)


def _finish(mv: _Move, plan: CycleSolution, corr: Correction, Z: np.ndarray, chk: MoveCheck, H_mT: np.ndarray, t_s: np.ndarray,
            open_loop: MoveCheck | None, open_loop_xy: np.ndarray | None) -> LongRangeResult:
    """The figures of the final re-simulation, the Solution, the verdict record."""
    f, fam, L = mv.figures, mv.family, mv.L
    Zw = _phys(corr.Z, L)
    both = np.all(np.isfinite(Zw), axis=1) & np.all(np.isfinite(Z), axis=1)
    f["windowed_vs_final_um"] = float(np.max(np.linalg.norm(Zw[both, 0:2] - Z[both, 0:2], axis=1))) if np.any(both) else None
    wig = _stroke_wiggle(Z, fam.n_intervals, plan.K)
    f.update({"wiggle_um": float(np.nanmax(wig)) if wig.size else 0.0, "wiggle_median_um": float(np.nanmedian(wig)) if wig.size else 0.0,
              "wiggle_per_cycle_um": wig.tolist(), "mean_speed_um_per_s": mv.curve.length_um / mv.T_s, "t_s_end": float(t_s[-1]),
              "controls": corr.U.tolist(), "theta_anchor_rad": corr.theta_anchor.tolist()})
    verdict = move_verdict(chk, mv.curve, mv.settings.eps_um, mv.settings.delta,
                           {"windowed_vs_final_um": f["windowed_vs_final_um"], "wiggle_um": f["wiggle_um"]})
    stats = {"longrange": {k: v for k, v in f.items() if k not in PLAN_ONLY_FIGURES}, "field_frame": "lab",
             "settings": mv.settings.to_dict()}
    sol = _solution(mv, t_s, Z, H_mT, chk, verdict, stats)
    mv.say(f"verdict: {'followed' if chk.followed else 'NOT followed'}; max distance {chk.max_distance_um:.3g} um, "
           f"end {chk.end_distance_um:.3g} um, stroke wiggle {f['wiggle_um']:.3g} um")
    return LongRangeResult("followed" if chk.followed else "not_followed", sol, chk, plan, corr, open_loop, fam, mv.settings,
                           mv.curve, f, open_loop_xy, judgement=verdict)


def plan_long_move(
    family: GaitFamily,
    path: Path,
    T_s: float,
    settings: LongRangeSettings = LongRangeSettings(),
    model: SwimmerModel | None = None,
    progress: Callable[[str], None] | None = None,
    strokes: Sequence[Stroke] = (),
    build: Build | None = None,
) -> LongRangeResult:
    """Plan, correct and verify the move along ``path`` over [0, T_s] (see the module doc).

    In mode "min_time" T_s only delimits the curve (the path's points on [0, T_s]); the
    horizon is the plan's. ``strokes`` are the verified straight strokes at hand (of the
    family's library and of libraries for other bounds, :func:`ocp.longrange.feasibility.straight_strokes`):
    the speed available under the bound and the bounds that would do are taken from them;
    ``build`` gives the command that builds a library for a bound (for the messages).

    Raises :class:`LongRangeInfeasible` when the move cannot be made under the bound and
    tube, :class:`LongRangeStopped` on a stop request (Ctrl-C, SIGTERM), ValueError on bad input.
    """
    mv = _setup(family, path, T_s, settings, model, progress)
    with stop_on_signals():
        try:
            return _run(mv, strokes, build)
        except LongRangeStopped:
            raise
        except StopRequested as err:
            raise LongRangeStopped(f"{err} (the long move's {mv.phase})", mv.phase, jsonable(dict(mv.figures))) from None


def _solution(mv: _Move, t_s: np.ndarray, Z: np.ndarray, H_lab_mT: np.ndarray, chk: MoveCheck, verdict: Any,
              stats: dict[str, Any]) -> Solution:
    """The Solution of the move: the lab rows (the last repeated, the row convention of ocp.csv)
    and their body-frame values r_{−θ(t_k)} H_lab at the rows' times."""
    rows = np.vstack([H_lab_mT, H_lab_mT[-1:]])
    return Solution(
        method=METHOD, params=mv.model.params, t=t_s, Z=Z, H=lab_to_body(rows, Z[:, 2]), D=D_along(mv.model, Z),
        status="followed" if chk.followed else "not_followed", success=chk.followed, control="piecewise_constant",
        p_ref=chk.nearest_um, path=mv.path, T_s=mv.T_s, energy_mT2_s=energy(t_s, H_lab_mT), verified=chk.followed,
        verdict=verdict.reason, judgement=verdict, stats=stats, field_frame="lab",
    )


def _stroke_wiggle(Z: np.ndarray, n: int, K: int) -> np.ndarray:
    """Band half-width (units of Z's positions) of the re-simulated tracked point in each
    cycle about its chord."""
    out = np.zeros(K)
    for k in range(K):
        seg = Z[k * n : (k + 1) * n + 1, 0:2]
        if not np.all(np.isfinite(seg)):
            out[k] = np.nan
            continue
        q = lab_to_body(seg - seg[0], Z[k * n, 2])  # start frame: r_{−θ} (p − p_k)
        out[k] = band(q, q[-1])[0]
    return out


def _phys(Z: np.ndarray, L: float) -> np.ndarray:
    """A state (or rows of states) with the positions scaled by L (ℓ → μm)."""
    z = np.array(Z, dtype=float)
    z[..., 0:2] *= L
    return z


__all__ = ["END_FRACTION", "LongRangeInfeasible", "LongRangeResult", "LongRangeSettings", "LongRangeStopped", "PERTURBATION_RAD",
           "plan_long_move"]
