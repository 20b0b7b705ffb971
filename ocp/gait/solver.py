"""Solving gait problems: :class:`GaitSolver` (one swimmer, one grid, one NLP per objective kind).

Solve orchestration: a free direction as a short sequence of fixed ones, several starts
(multi-start), the refinement of a gait whose first cycle disagrees with its prediction, and
the verification of what is returned (:mod:`ocp.gait.verify`). Every NLP goes through the one
Ipopt call site (:func:`ocp.nlp.run_nlp`, the NLPs of :mod:`ocp.gait.transcription`), and
Ipopt's status is decided by :func:`ocp.solver.ipopt_outcome`. A stop request (Ctrl-C,
SIGTERM) during a solve or a verification raises :class:`ocp.interrupts.StopRequested` at the
next safe point: an interrupted solve is never returned as a gait (so never "rejected").
Nondimensional inside (ℓ, τ, H₀); gaits and problems in physical units.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from models.params import SwimmerParams
from models.swimmer import SwimmerModel, as_model
from models.validation import positive_number
from ocp.gait.guess import CycleGuess, resample_pwc
from ocp.gait.problem import GaitProblem
from ocp.gait.record import Gait
from ocp.gait.transcription import GaitNLP, build_gait_nlp
from ocp.gait.verify import (
    ONE_CYCLE_TOL,
    VERIFY_CYCLES,
    VERIFY_RTOL,
    gait_judgement,
    per_cycle_motion,
    resimulate_cycles,
    verify_gait,
)
from ocp.grid import Grid
from ocp.interrupts import StopRequested, check_stop, stop_on_signals
from ocp.nlp import IpoptOptions, NlpRun, run_nlp
from ocp.solution import D_along
from ocp.solver import ipopt_outcome
from models.simulate import simulate_nd
from ocp.verdict import Verdict

DEFAULT_GAIT_GRID: Grid = Grid(N=40, degree=4, scheme="radau", elements=2, grading=4.0)
"""Grid of one cycle: 40 piecewise-constant field intervals, each cut into two Radau
elements (degree 4), the first a fifth of the interval (the product's default element
layout: the shape's fast transient follows every field jump). See the README for the
measured effect of N on speed, solve time and re-simulated error."""
POSITION_LIMIT_ELL: float = 2.0
"""Bound on |x|, |y| within a cycle (ℓ): strokes move the tracked point by a fraction of ℓ
per cycle; the bound only keeps Ipopt's iterates away from meaningless regions."""
HEADING_LIMIT_RAD: float = math.pi
"""Bound on |θ| − |Δθ| within a cycle (rad): no gait turns the swimmer round within a cycle
(without it, iterates were seen to wander through whole turns and diverge)."""
MULTISTART_KEEP: int = 3
"""Starts of a multi-start solve taken on to the free period (the best by objective)."""
FREE_DIRECTION_TOL_RAD: float = 0.01
"""A free direction is settled when the optimum's direction of travel moves by less (rad);
the speed is then settled to far better than the verification's 1 % (it is stationary)."""
FREE_DIRECTION_MAX_SOLVES: int = 4
"""Most fixed-direction solves spent on a free direction."""
GAIT_MAX_ITER: int = 500
"""Ipopt iteration limit of a gait solve (they converge in 10–100 iterations when they do)."""
REFINE_FACTOR: int = 2
"""A gait whose verification fails is re-solved with this many times more field intervals."""


class GaitSolver:
    """Gait problems of one swimmer on one grid: the NLP of each objective kind is built once
    (on first use) and reused for every gait of that kind, only bounds and the direction
    changing between solves.

    Args:
        swimmer: the swimmer (parameters or its built model).
        grid: the collocation grid of one cycle (N field intervals).
        ipopt: Ipopt options (the product's, from :mod:`ocp.solver`).
        hmax_mT: the bound the NLPs are scaled for (fields are divided by it); every
            problem solved here must have this bound.
        log: where verifications announce themselves (None: nowhere).
    """

    def __init__(
        self,
        swimmer: SwimmerParams | SwimmerModel,
        hmax_mT: float,
        grid: Grid = DEFAULT_GAIT_GRID,
        ipopt: IpoptOptions = IpoptOptions(max_iter=GAIT_MAX_ITER),
        log: Callable[[str], None] | None = None,
    ) -> None:
        self.model = as_model(swimmer, "swimmer")
        self.params = self.model.params
        if not isinstance(grid, Grid):
            raise ValueError(f"grid must be an ocp.grid.Grid, got {type(grid).__name__}")
        if not isinstance(ipopt, IpoptOptions):
            raise ValueError(f"ipopt must be an ocp.nlp.IpoptOptions, got {type(ipopt).__name__}")
        self.grid = grid
        self.ipopt = ipopt
        self.hmax_mT = positive_number("hmax_mT", hmax_mT)
        self.log = log
        self._nlps: dict[str, GaitNLP] = {}

    def nlp(self, kind: str) -> GaitNLP:
        """The NLP of ``kind`` on this grid (built on first use)."""
        if kind not in self._nlps:
            fs = self.hmax_mT / self.params.scales.field_mT
            self._nlps[kind] = build_gait_nlp(self.model, self.grid, kind, fs, self.ipopt)
            check_stop("building a gait NLP")
        return self._nlps[kind]

    @property
    def build_time_s(self) -> float:
        """Wall time spent building this solver's NLPs (s)."""
        return float(sum(n.build_time_s for n in self._nlps.values()))

    # ---- bounds and guesses ---------------------------------------------------------------
    def _bounds(self, problem: GaitProblem, nlp: GaitNLP) -> tuple[np.ndarray, ...]:
        sc = self.params.scales
        lay = nlp.layout
        nx, K = lay.nx, lay.K
        lim = math.pi - problem.alpha_margin_rad
        turn = abs(problem.g[2]) if problem.mode == "primitive" else abs(problem.turn_rad)  # type: ignore[index]
        pose_lo = np.array([-POSITION_LIMIT_ELL, -POSITION_LIMIT_ELL, -(HEADING_LIMIT_RAD + turn)])
        lo_m = np.full((K, nx), -np.inf)
        hi_m = np.full((K, nx), np.inf)
        lo_m[:, 0:3], hi_m[:, 0:3] = pose_lo, -pose_lo
        lo_m[:, 3:], hi_m[:, 3:] = -lim, lim
        lo_m[0, 0:3] = hi_m[0, 0:3] = 0.0
        if problem.mode == "primitive":
            gx, gy, gth = problem.g  # type: ignore[misc]
            end = np.array([gx / sc.length_um, gy / sc.length_um, gth])
            lo_m[K - 1, 0:3] = hi_m[K - 1, 0:3] = end
        else:
            lo_m[K - 1, 2] = hi_m[K - 1, 2] = problem.turn_rad
        lo_c = np.full((lay.Ne * lay.d, nx), -np.inf)
        hi_c = np.full((lay.Ne * lay.d, nx), np.inf)
        lo_c[:, 0:3], hi_c[:, 0:3] = pose_lo, -pose_lo
        lo_c[:, 3:], hi_c[:, 3:] = -lim, lim
        # no box on U: it would be redundant with the disc and active with it wherever the
        # optimal field lies on an axis, and Ipopt then needs hundreds of iterations
        lo_u = np.full((lay.N, 2), -np.inf)
        hi_u = np.full((lay.N, 2), np.inf)
        if problem.free_period:
            p_lo, p_hi = (b / sc.time_s for b in problem.period_bounds_s)  # type: ignore[union-attr]
        else:
            p_lo = p_hi = problem.period_s / sc.time_s  # type: ignore[operator]
        lbx = np.concatenate([lay.pack(lo_m, lo_c, lo_u), [p_lo]])
        ubx = np.concatenate([lay.pack(hi_m, hi_c, hi_u), [p_hi]])
        per_elem_lo = np.concatenate([np.zeros(nlp.n_dyn), np.full(nlp.nD, problem.delta)])
        per_elem_hi = np.concatenate([np.zeros(nlp.n_dyn), np.full(nlp.nD, np.inf)])
        lbg = np.full(nlp.ng, -np.inf)
        ubg = np.full(nlp.ng, np.inf)
        lbg[nlp.g_slices["elements"]] = np.tile(per_elem_lo, lay.Ne)
        ubg[nlp.g_slices["elements"]] = np.tile(per_elem_hi, lay.Ne)
        lbg[nlp.g_slices["periodic"]] = ubg[nlp.g_slices["periodic"]] = 0.0
        ubg[nlp.g_slices["hmax"]] = (problem.hmax_mT / self.hmax_mT) ** 2
        if "speed_floor" in nlp.g_slices:
            lbg[nlp.g_slices["speed_floor"]] = problem.min_speed_um_per_s / sc.velocity_um_per_s  # type: ignore[operator]
        return lbx, ubx, lbg, ubg

    def _guess(self, problem: GaitProblem, nlp: GaitNLP, guess: CycleGuess, lbx: np.ndarray, ubx: np.ndarray) -> np.ndarray:
        """Decision vector from a guess: its field resampled onto the grid, the period put
        into the bounds, the states of one cycle simulated at the field switches (CVODES,
        models.simulate: a start, not a check, kept on the integrator the committed libraries
        were built with; see :meth:`_guess_direction`) and interpolated linearly onto the mesh
        and collocation points."""
        lay = nlp.layout
        N = lay.N
        P = float(np.clip(guess.period, lbx[-1], ubx[-1]))
        H = resample_pwc(np.asarray(guess.H_start, dtype=float), N)
        hmax_nd = problem.hmax_mT / self.params.scales.field_mT
        norms = np.linalg.norm(H, axis=1)
        H = H * np.minimum(1.0, hmax_nd / np.maximum(norms, 1e-300))[:, None]
        z0 = np.concatenate([[0.0, 0.0, 0.0], guess.alpha_start])
        t_ctrl = np.linspace(0.0, P, N + 1)
        res = simulate_nd(self.model, z0, t_ctrl, H, frame="lab", kind="pwc")
        check_stop("the initial guess of a gait")  # a failure caused by a stop request is no result
        Zc = res.Z if res.success else np.tile(z0, (N + 1, 1))
        s_mesh = nlp.s_mesh
        s_col = (s_mesh[:-1, None] + nlp.tau[None, :] * np.diff(s_mesh)[:, None]).ravel()
        s_ctrl = np.linspace(0.0, 1.0, N + 1)

        def at(s: np.ndarray) -> np.ndarray:
            return np.column_stack([np.interp(s, s_ctrl, Zc[:, i]) for i in range(lay.nx)])

        Xm, Xc = at(s_mesh), at(s_col)
        Xm[0, 0:3] = 0.0
        w = np.concatenate([lay.pack(Xm, Xc, H / nlp.field_scale), [P]])
        return np.clip(w, lbx, ubx)

    def collocated_motion(self, gait: Gait) -> tuple[np.ndarray, str]:
        """The rigid motion (Δx ℓ, Δy ℓ, Δθ rad; nondimensional) that this solver's
        collocation gives for ``gait``'s own field, period and start shape, with the
        periodicity not imposed: the states are then the solution of a square system, which
        Ipopt solves (its status is returned too). Comparing grids that differ only in the
        elements per field interval gives the discretisation error of the states for the same
        field (how the tests derive their tolerances)."""
        if gait.n_intervals != self.grid.N or not np.allclose(np.diff(gait.t_s), gait.t_s[1], rtol=1e-9, atol=0.0):
            raise ValueError(f"gait {gait.name!r} has {gait.n_intervals} field intervals; this grid has N = {self.grid.N} equal ones")
        probe = GaitProblem(self.params, self.hmax_mT, mode="primitive", g=(0.0, 0.0, 0.0), period_s=gait.period_s, delta=0.0)
        nlp = self.nlp(probe.kind)
        lbx, ubx, lbg, ubg = self._bounds(probe, nlp)
        lay = nlp.layout
        guess = CycleGuess.from_gait(gait)
        x0 = self._guess(probe, nlp, guess, lbx, ubx)
        lo_m, lo_c, _ = lay.unpack(lbx[: lay.n_w])
        hi_m, hi_c, _ = lay.unpack(ubx[: lay.n_w])
        lo_m, hi_m = lo_m.copy(), hi_m.copy()
        lo_m[-1, 0:3], hi_m[-1, 0:3] = -np.inf, np.inf
        lo_m[0, 3:] = hi_m[0, 3:] = np.asarray(gait.alpha_start_rad)
        lo_m[1:, 3:], hi_m[1:, 3:] = -np.inf, np.inf
        U = guess.H_start / nlp.field_scale
        lbx = np.concatenate([lay.pack(lo_m, np.full_like(lo_c, -np.inf), U), lbx[-1:]])
        ubx = np.concatenate([lay.pack(hi_m, np.full_like(hi_c, np.inf), U), ubx[-1:]])
        lbg, ubg = lbg.copy(), ubg.copy()
        for name in ("periodic", "hmax"):
            lbg[nlp.g_slices[name]], ubg[nlp.g_slices[name]] = -np.inf, np.inf
        per_elem = np.concatenate([np.zeros(nlp.n_dyn), np.full(nlp.nD, -np.inf)])
        lbg[nlp.g_slices["elements"]] = np.tile(per_elem, lay.Ne)
        run = run_nlp(nlp.solver, x0=np.clip(x0, lbx, ubx), p=np.array([1.0, 0.0, 1.0]), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg,
                      callback=nlp.callback)
        _raise_if_interrupted(run, "a collocated re-simulation of a gait")
        return np.asarray(nlp.end_pose(run.x), dtype=float).ravel(), run.return_status

    # ---- solve --------------------------------------------------------------------------------
    def solve(
        self,
        problem: GaitProblem,
        init: Gait | CycleGuess | Sequence[Gait | CycleGuess],
        *,
        verify: bool = True,
        cycles: int = VERIFY_CYCLES,
        refine: bool = True,
    ) -> Gait:
        """Solve ``problem`` from ``init``, re-simulate, verify; a :class:`Gait`.

        The returned gait's ``verified`` is True only when :func:`verify_gait` passed (with
        ``verify``); when it fails because the very first re-simulated cycle disagrees (grid
        error) and ``refine`` is set, the problem is solved again on a grid with REFINE_FACTOR
        times more field intervals, warm-started from the first optimum, and that result is
        returned (verified or not; ``stats["refined_from"]`` says why).

        A free direction (speed and efficiency modes) is solved as a short sequence of fixed
        directions (see :meth:`_solve_free_direction`). With a sequence of initial guesses
        the problem is solved from each (see :meth:`_multistart`) and the best verified kept.
        """
        if not isinstance(problem, GaitProblem):
            raise ValueError(f"problem must be a GaitProblem, got {type(problem).__name__}")
        if problem.params != self.params:
            raise ValueError("problem.params is not the swimmer this GaitSolver was built for")
        if problem.hmax_mT > self.hmax_mT * (1 + 1e-12):
            raise ValueError(f"problem.hmax_mT={problem.hmax_mT!r} exceeds the solver's hmax_mT={self.hmax_mT!r}")
        guesses: list[CycleGuess] | None = None
        if isinstance(init, (list, tuple)):
            guesses = [CycleGuess.from_gait(i) if isinstance(i, Gait) else i for i in init]
            if not guesses or not all(isinstance(gu, CycleGuess) for gu in guesses):
                raise ValueError("init must be a Gait, a CycleGuess or a non-empty sequence of them")
            guess = guesses[0]
        else:
            guess = CycleGuess.from_gait(init) if isinstance(init, Gait) else init
            if not isinstance(guess, CycleGuess):
                raise ValueError(f"init must be a Gait, a CycleGuess or a sequence of them, got {type(init).__name__}")
        with stop_on_signals():  # Ctrl-C or SIGTERM: StopRequested at the next safe point, never a failed gait
            if guesses is not None:
                gait = self._multistart(problem, guesses, verify=verify, cycles=cycles)
            else:
                gait = self._solve_any(problem, guess, verify=verify, cycles=cycles)
            first_cycle = (gait.verification.get("from_start") or {}).get("cycle_error", [0.0])[0]
            if verify and refine and not gait.verified and gait.stats.get("success") and first_cycle > VERIFY_RTOL:
                # the first cycle already disagrees: grid error, which a finer grid reduces (a gait
                # whose error grows over the cycles is open-loop unstable: no grid fixes that)
                finer = GaitSolver(self.model, self.hmax_mT, replace(self.grid, N=self.grid.N * REFINE_FACTOR), self.ipopt,
                                   self.log)
                second = finer._solve_once(problem, CycleGuess.from_gait(gait), verify=True, cycles=cycles)
                stats = dict(second.stats)
                stats["refined_from"] = {"N": self.grid.N, "reason": gait.verification.get("reason", ""), "status": gait.status}
                gait = replace(second, stats=stats)
        return gait

    def _solve_free_direction(
        self, problem: GaitProblem, guess: CycleGuess, *, verify: bool, cycles: int, period_first: bool = True
    ) -> Gait:
        """A free direction as a short sequence of fixed ones (objectives linear in Δp).

        φ₀ is the direction the guess travels in its first cycle (CVODES); with
        ``period_first`` (and a free period) the first solve keeps the guess's period, which
        from a weak guess converges where a free period wanders. Then φ_{k+1} is the direction
        of travel of the optimum at φ_k, until they agree to FREE_DIRECTION_TOL_RAD or after
        FREE_DIRECTION_MAX_SOLVES solves. At that fixed point the lateral part of the motion
        is zero: the best progress over directions is stationary there (its derivative in φ
        is the lateral part, by the envelope theorem). Objectives in |Δp| itself have a
        stationary point at Δp = 0, where Ipopt was seen to stop, even from good guesses.
        The optimum is nearly degenerate in φ (a phase shift of the cycle rotates the start
        frame), so the speed is settled long before the direction.
        """
        phi = self._guess_direction(guess)
        history: list[dict[str, Any]] = []
        current: CycleGuess = guess
        gait: Gait | None = None
        for k in range(FREE_DIRECTION_MAX_SOLVES):
            sub = replace(problem, direction_rad=phi)
            if k == 0 and period_first and sub.free_period:
                lo, hi = sub.period_bounds_s  # type: ignore[misc]
                P = float(np.clip(guess.period * self.params.scales.time_s, lo, hi))
                sub = replace(sub, period_s=P, period_bounds_s=None)
            result = self._solve_once(sub, current, verify=False, cycles=cycles)
            history.append({"direction_rad": phi, "status": result.status, "iterations": result.stats.get("iterations"),
                            "speed_um_per_s": result.speed_um_per_s, "period_s": result.period_s})
            if not result.stats.get("success"):
                if gait is None:
                    gait = result
                break
            gait = result
            new_phi = result.direction_rad
            settled = abs(math.remainder(new_phi - phi, 2 * math.pi)) <= FREE_DIRECTION_TOL_RAD
            if settled and sub.free_period == problem.free_period:
                break
            phi, current = new_phi, CycleGuess.from_gait(result)
        assert gait is not None
        if verify and gait.stats.get("success"):
            gait = self.verified(gait, problem.delta, cycles)
        return replace(gait, problem=problem.to_dict(), stats={**dict(gait.stats), "free_direction": history})

    def _multistart(self, problem: GaitProblem, guesses: list[CycleGuess], *, verify: bool, cycles: int) -> Gait:
        """Every guess solved (at its own period when the problem's is free), the
        MULTISTART_KEEP best of those solved again as the problem states (free period), and
        the best of these by objective that passes verification returned (or the best, when
        none does or ``verify`` is off). The problem has local optima at several periods
        under strong fields, and which one a single start reaches was seen to depend on small
        details of the start (a sinusoid and the same sinusoid with a square wave, 10 % apart
        in period, ended 10 × apart in speed); several starts make the fastest gait found a
        property of the problem rather than of one start."""
        table: list[dict[str, Any]] = []
        first: list[Gait] = []
        for k, guess in enumerate(guesses):
            sub = problem
            if problem.free_period:
                lo, hi = problem.period_bounds_s  # type: ignore[misc]
                P = float(np.clip(guess.period * self.params.scales.time_s, lo, hi))
                sub = replace(problem, period_s=P, period_bounds_s=None)
            g = self._solve_any(sub, guess, verify=False, cycles=cycles)
            table.append({"start": k, "period_s": sub.period_s, "stage": "start", "status": g.status,
                          "objective": g.stats.get("objective"), "speed_um_per_s": g.speed_um_per_s})
            if g.stats.get("success"):
                first.append(replace(g, stats={**dict(g.stats), "start": k}))
        if not first:
            return self._solve_any(problem, guesses[0], verify=verify, cycles=cycles)
        first.sort(key=lambda g: g.stats["objective"])
        finals: list[Gait] = []
        for g in first[:MULTISTART_KEEP]:
            f = self._solve_any(problem, CycleGuess.from_gait(g), verify=False, cycles=cycles) if problem.free_period else g
            if not f.stats.get("success") or f.stats["objective"] > g.stats["objective"]:
                f = replace(g, problem=problem.to_dict())  # freeing the period did not improve it
            table.append({"start": g.stats["start"], "period_s": f.period_s, "stage": "final", "status": f.status,
                          "objective": f.stats.get("objective"), "speed_um_per_s": f.speed_um_per_s})
            finals.append(f)
        finals.sort(key=lambda g: g.stats["objective"])
        chosen = finals[0]
        if verify:
            for f in finals:
                v = self.verified(f, problem.delta, cycles)
                if v.verified:
                    chosen = v
                    break
                if f is finals[0]:
                    chosen = v  # none verifies: report the best, unverified, with its reason
        return replace(chosen, stats={**dict(chosen.stats), "multistart": table})

    def _solve_any(self, problem: GaitProblem, guess: CycleGuess, *, verify: bool, cycles: int) -> Gait:
        """One start: a free direction as fixed ones, else the problem as stated."""
        if problem.mode != "primitive" and problem.direction_rad is None:
            return self._solve_free_direction(problem, guess, verify=verify, cycles=cycles)
        return self._solve_once(problem, guess, verify=verify, cycles=cycles)

    def verified(self, gait: Gait, delta: float, cycles: int = VERIFY_CYCLES) -> Gait:
        """``gait`` with :func:`ocp.gait.verify.verify_gait` run on its field (nondimensional
        inputs from the gait itself; the predicted g is the collocation's, in ``stats``) and
        its verdict record."""
        sc = self.params.scales
        guess = CycleGuess.from_gait(gait)
        g_col = np.array(gait.stats["g_collocation"], dtype=float)
        g_col[:2] /= sc.length_um
        with stop_on_signals():
            ver = verify_gait(self.model, guess.H_start, guess.period, guess.alpha_start, g_col, delta, cycles, log=self.log,
                              label=gait.name)
        ver.pop("Z_cycle", None)
        ver["D_cycle"] = (gait.verification or {}).get("D_cycle")
        success = bool(gait.stats.get("success"))
        return replace(gait, verification=ver, verified=bool(success and ver["verified"]),
                       judgement=self._judgement(gait.stats, ver, g_col))

    def _judgement(self, stats: Mapping[str, Any], ver: Mapping[str, Any] | None, g_nd: np.ndarray) -> Verdict:
        """The verdict record of a solve (``stats``) and its verification (None: not run)."""
        return gait_judgement(ver, solved=bool(stats.get("success")), status=str(stats.get("return_status", "")),
                              hint=str(stats.get("hint", "")), distance_ell=float(math.hypot(g_nd[0], g_nd[1])),
                              turn_rad=float(g_nd[2]), length_um=self.params.length_um)

    def _guess_direction(self, guess: CycleGuess) -> float:
        """Direction of travel (start frame, rad) of one cycle of the guess, by CVODES
        (models.simulate): a start, not a check of a plan. The free-direction solve is so
        sensitive to its first direction (the optimum is nearly degenerate in it) that a 1e-8
        change sends Ipopt to another optimum on the test gait, so the start stays the one the
        committed libraries were built from."""
        n = guess.H_start.shape[0]
        z0 = np.concatenate([[0.0, 0.0, 0.0], guess.alpha_start])
        res = simulate_nd(self.model, z0, np.linspace(0.0, guess.period, n + 1), guess.H_start, frame="lab", kind="pwc")
        Z, ok, msg = res.Z, bool(res.success), res.message
        if not ok:
            raise ValueError(f"the initial guess cannot be simulated ({msg}); give one with a field CVODES can follow")
        return float(math.atan2(Z[-1, 1], Z[-1, 0]))

    def _solve_once(self, problem: GaitProblem, guess: CycleGuess, *, verify: bool, cycles: int) -> Gait:
        """One Ipopt solve of ``problem`` from ``guess`` on this grid, then the one-cycle
        re-simulation of its optimum (and, with ``verify``, its verification). A stop request
        during the solve raises StopRequested: an interrupted solve is never a gait."""
        sc = self.params.scales
        nlp = self.nlp(problem.kind)
        lbx, ubx, lbg, ubg = self._bounds(problem, nlp)
        cpu0, t0 = time.process_time(), time.perf_counter()
        x0 = self._guess(problem, nlp, guess, lbx, ubx)
        phi = 0.0 if problem.direction_rad is None else problem.direction_rad
        p = np.array([math.cos(phi), math.sin(phi), (problem.hmax_mT / sc.field_mT) ** 2])
        run = run_nlp(nlp.solver, x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, callback=nlp.callback)
        _raise_if_interrupted(run, f"the solve of gait {problem.label!r}")
        outcome = ipopt_outcome(run.return_status)
        w = run.x
        Xm, _, _ = nlp.layout.unpack(w[: nlp.layout.n_w])
        g_col = np.asarray(nlp.end_pose(w), dtype=float).ravel()
        stats: dict[str, Any] = {
            "iterations": run.iterations,
            "objective": run.f,
            "return_status": outcome.return_status,
            "success": outcome.success,
            "hint": outcome.hint,
            "constraint_violation": float(np.max(np.concatenate([[0.0], lbg - run.g, run.g - ubg]))),
            "solve_wall_s": time.perf_counter() - t0,
            "solve_cpu_s": time.process_time() - cpu0,
            "build_time_s": nlp.build_time_s,
            "grid": {"N": self.grid.N, "degree": self.grid.degree, "scheme": self.grid.scheme, "elements": self.grid.elements,
                     "grading": self.grid.grading},
            "g_collocation": [g_col[0] * sc.length_um, g_col[1] * sc.length_um, g_col[2]],
            "alpha_end_collocation": Xm[-1, 3:].tolist(),
        }
        gait = self._gait_from(problem, nlp, w, stats, verify=verify, cycles=cycles)
        stats["total_wall_s"] = time.perf_counter() - t0
        stats["total_cpu_s"] = time.process_time() - cpu0
        return gait

    def _gait_from(self, problem: GaitProblem, nlp: GaitNLP, w: np.ndarray, stats: dict[str, Any], *, verify: bool,
                   cycles: int) -> Gait:
        """The Gait of an NLP point ``w``: its field, start shape and period, g from the
        one-cycle re-simulation (the collocation's when it fails), the verification when
        asked, and the verdict record (``stats`` gains the one-cycle errors)."""
        sc = self.params.scales
        lay = nlp.layout
        Xm, _, U = lay.unpack(w[: lay.n_w])
        P = float(w[-1])
        H = U * nlp.field_scale
        g_col = np.asarray(nlp.end_pose(w), dtype=float).ravel()
        alpha0 = Xm[0, 3:].copy()
        finite = bool(np.all(np.isfinite(w)))
        ver: dict[str, Any] = {}
        Z_cycle = None
        g_out = (g_col[0] * sc.length_um, g_col[1] * sc.length_um, float(g_col[2]))
        if finite and verify:
            ver = verify_gait(self.model, H, P, alpha0, g_col, problem.delta, cycles, log=self.log, label=problem.label)
            Z_cycle = ver.pop("Z_cycle", None)
        elif finite:
            z_start = np.concatenate([[0.0, 0.0, 0.0], alpha0])
            Z_one, ok, _ = resimulate_cycles(self.model, np.linspace(0.0, P, lay.N + 1), H, float(g_col[2]), z_start, 1,
                                             tol=ONE_CYCLE_TOL)
            Z_cycle = Z_one if ok else None
        Z_phys = None
        if Z_cycle is not None:
            g_sim = per_cycle_motion(Z_cycle, lay.N)[0]
            stats["one_cycle_resim_error_ell"] = float(np.linalg.norm(g_sim[:2] - g_col[:2]))
            stats["one_cycle_resim_turn_error_rad"] = float(abs(g_sim[2] - g_col[2]))
            g_out = (float(g_sim[0] * sc.length_um), float(g_sim[1] * sc.length_um), float(g_sim[2]))
            Z_phys = np.array(Z_cycle)
            Z_phys[:, :2] *= sc.length_um
            ver["D_cycle"] = D_along(self.model, Z_phys).tolist()
        H_rows = np.vstack([H, H[-1:]]) * sc.field_mT
        success = bool(stats["success"])
        return Gait(
            name=problem.label,
            params=self.params,
            hmax_mT=problem.hmax_mT,
            period_s=P * sc.time_s,
            t_s=np.linspace(0.0, P, lay.N + 1) * sc.time_s,
            H_start_mT=H_rows if finite else np.zeros_like(H_rows),
            alpha_start_rad=tuple(alpha0.tolist()) if finite else tuple(self.params.rest_angles_rad),
            g=g_out if finite else (0.0, 0.0, 0.0),
            energy_mT2_s=float(nlp.energy(w)) * sc.energy_mT2_s if finite else 0.0,
            Z=Z_phys,
            status=str(stats["return_status"]),
            verified=bool(success and ver.get("verified", False)),
            verification=ver,
            problem=problem.to_dict(),
            stats=stats,
            judgement=self._judgement(stats, ver if (finite and verify) else None, g_col),
        )


def _raise_if_interrupted(run: NlpRun, what: str) -> None:
    """StopRequested when ``run`` was stopped by a stop request: its outcome is no result
    (checked before the outcome is interpreted)."""
    check_stop(what)
    if run.interrupted:
        raise StopRequested(f"stopped during {what}")


__all__ = ["DEFAULT_GAIT_GRID", "GAIT_MAX_ITER", "GaitSolver", "REFINE_FACTOR"]
