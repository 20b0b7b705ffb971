"""The cycle-scale model on SE(2) and its optimal-control problem (CasADi + Ipopt).

**Model.** X_k = (x_k, y_k, θ_k) is the pose at the start of cycle k (the tracked point, ℓ,
and S1's heading, rad). A cycle of the family (:mod:`ocp.longrange.family`) with controls
u_k = (s_k, a_k) (steer, amplitude), its field rotated to the heading θ_k, moves the pose by the family's rigid
motion g(u_k) = (gx, gy, gθ) in the swimmer's frame at the cycle start (Remark 1):

    X_{k+1} = X_k ⊕ g(u_k) = (p_k + r_{θ_k} (gx, gy),  θ_k + gθ).

Within the cycle the tracked point stays in a band of half-width w(u_k) (the stroke's
wiggle) about its centre m_k = p_k + r_{θ_k} c(u_k).

**Problem** (K cycles of period P, so T = K·P; nondimensional)::

    min  Σ_k E(u_k) + ρ E_ref Σ_k |û_k − û_{k−1}|²        (energy; smooth transitions)
    s.t. X_{k+1} = X_k ⊕ g(u_k),   X_0 = (path start, θ_0)   (θ_0 fixed or free)
         |m_k − c(σ_k)|² ≤ (ε_p − w(u_k))²,   w(u_k) ≤ ε_p    (the band inside the tube)
         0 ≤ σ_0 ≤ σ_1 ≤ … ≤ σ_{K−1} ≤ S                   (progress along the curve)
         |p_K − c(S)|² ≤ ε_end²                            (ends at the path's end)
         −1 ≤ s_k ≤ 1,  0 ≤ a_k ≤ a_max

c(σ) is the path's position at its own time σ (a decision per cycle: the distance is to the
path as a curve, not to a schedule); û = (s, a) the controls, in [−1, 1] × [0, 1];
E_ref the energy of one full-amplitude straight cycle, so ρ is dimensionless. ε_p is the
tube less a margin for what the cycle model does not see (see :mod:`ocp.longrange.planner`).
The minimum-time variant maximises progress Σ σ_k first (:meth:`CycleNLP`, objective
"progress"), and the schedule is then cut at the first cycle that reaches the end.

For the correction loop the same NLP is re-solved over a short window with the initial pose
as a bound, the previous control and a nominal terminal pose as parameters, a terminal cost
w_T |X_M − X_nom|², and cycles past the end idle (a = 0, which moves nothing).

The per-cycle terms are one SX Function mapped over the cycles (the NLP grows linearly in
K: a 10 ℓ move is 10³–10⁴ cycles, a few variables each).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from models.frames import compose, compose_sym, rotate
from ocp.interrupts import StopRequested
from ocp.longrange.family import OUTPUTS, GaitFamily
from ocp.nlp import ACCEPTED_STATUSES, IpoptOptions, IterationCallback, build_ipopt, run_nlp

NX: int = 3
"""Pose (x, y, θ)."""
NU: int = 2
"""Controls (s, a): steer and amplitude."""
CYCLE_IPOPT: IpoptOptions = IpoptOptions(tol=1e-8, constr_viol_tol=1e-9, max_iter=150, max_wall_time_s=300.0)
"""Ipopt options of the full cycle-scale plan. On a family blended from several strokes the
energy is flat near its optimum and Ipopt's dual infeasibility stalls (seen on the steering
library: within 1 % of the final objective after ~50 iterations, not converged after 500);
a feasible iterate at the cap is used as the plan (see :attr:`CycleSolution.feasible`)."""
WINDOW_IPOPT: IpoptOptions = IpoptOptions(tol=1e-8, constr_viol_tol=1e-9, max_iter=100, max_wall_time_s=20.0)
"""Ipopt options of the correction's re-plans (warm-started: a few to tens of iterations;
a re-plan that ends neither converged nor feasible keeps the previous controls)."""
FEASIBILITY_TOL: float = 1e-7
"""Largest constraint violation of a usable iterate (nondimensional: ℓ, rad, and ℓ² on the
band rows, where the tube's ε_p² is ~1e-2 ℓ²: a violation of 1e-7 moves the band edge by
~1e-6 ℓ, far inside the planner's margin)."""
OBJECTIVES: tuple[str, ...] = ("energy", "progress")
PROGRESS_ENERGY_WEIGHT: float = 1e-4
"""Weight of the energy (and smoothness) beside progress in the "progress" objective: enough
to pick, among the fastest schedules, a smooth one of little energy."""


def rollout(family: GaitFamily, X0: np.ndarray, U: np.ndarray) -> np.ndarray:
    """Poses (K+1, 3) of the cycle model from X0 under the controls U (K, 2), nondimensional."""
    figs = family.evaluate(U[:, 0], U[:, 1]) if len(U) else np.zeros((0, len(OUTPUTS)))
    X = np.empty((len(U) + 1, NX))
    X[0] = X0
    for k in range(len(U)):
        X[k + 1] = compose(X[k], figs[k, 0:3])
    return X


@dataclass(frozen=True)
class CycleSolution:
    """A solved cycle-scale problem (nondimensional).

    Attributes:
        X: (K+1, 3) poses at the cycle starts (ℓ, ℓ, rad), the last after the last cycle.
        U: (K, 2) controls (steer s, amplitude a).
        sigma: (K,) path times (τ) of the band centres.
        status: Ipopt's return status; success: an accepted one.
        iterations, objective, cpu_s, wall_s: Ipopt's figures.
        max_violation: the largest violation of a constraint row or bound at the returned
            point; feasible: it is at most FEASIBILITY_TOL (a usable plan, optimal or not).
    """

    X: np.ndarray
    U: np.ndarray
    sigma: np.ndarray
    status: str
    success: bool
    iterations: int
    objective: float
    cpu_s: float
    wall_s: float
    max_violation: float = math.inf

    @property
    def feasible(self) -> bool:
        """The returned point satisfies every constraint to FEASIBILITY_TOL."""
        return bool(self.max_violation <= FEASIBILITY_TOL)

    @property
    def usable(self) -> bool:
        """Converged, or stopped at a cap on a feasible point."""
        return self.success or self.feasible

    @property
    def K(self) -> int:
        """Number of cycles."""
        return int(self.U.shape[0])


PARAMETERS: tuple[str, ...] = (
    "s_prev", "a_prev", "w_prev_s", "w_prev_a", "x_nom", "y_nom", "theta_nom", "w_T",
    "c_energy", "rho", "eps_plan", "c_progress", "w_track",
)
"""The NLP's scalar parameters, in order (see :class:`CycleNLP`); the reference poses of the
tracking term follow them in the parameter vector."""


class CycleNLP:
    """The cycle-scale NLP for K cycles, built once and solved for any bounds and parameters.

    Decision vector w = [X (K+1)×3 row-major; U K×2; σ̂ K] with σ̂ = σ/S ∈ [0, 1].
    Parameters (:data:`PARAMETERS`): the control before the first cycle and the weights of
    the step from it (the full plan starts from rest: a_prev = 0, so the amplitude ramps up);
    a nominal terminal pose and its weight; the weights of energy, smoothness ρ and progress;
    the plan's tube ε_p; the weight w_track of the tracking term
    w_track·E_ref·Σ_{k≥1} (|p_k − p_ref,k|² + (θ_k − θ_ref,k)²) (ℓ², rad²), whose reference poses
    X_ref (K+1 rows) follow the scalars in the parameter vector (the correction's re-plans
    follow the nominal plan with it; the full plan has w_track = 0). Constraint rows: per cycle [dynamics (3), band (1), wiggle (1)], the
    K−1 progress rows σ̂_{k+1} − σ̂_k ≥ 0, the end row |p_K − c(S)|², and the open-loop growth
    row Σ_k log μ(u_k) (the family's heading multiplier per cycle, see
    :mod:`ocp.longrange.family`) ≤ a budget.
    """

    def __init__(self, family: GaitFamily, path_p: ca.Function, S: float, K: int, ipopt: IpoptOptions = CYCLE_IPOPT) -> None:
        if K < 1:
            raise ValueError(f"the move needs at least one cycle, got K = {K}")
        t0 = time.perf_counter()
        self.family, self.K, self.S = family, int(K), float(S)
        self.ipopt = ipopt
        fam = family.casadi_function()
        self.E_ref = float(family.energy_exact(0.0, 1.0))
        ix = {name: i for i, name in enumerate(PARAMETERS)}
        self._ix = ix
        # ---- one cycle: v = [X_k, u_k, σ̂_k, X_{k+1}], q = [ε_p]
        v = ca.SX.sym("v", 2 * NX + NU + 1)
        q = ca.SX.sym("q", 1)
        Xk, uk, sk, Xn = v[0:NX], v[NX : NX + NU], v[NX + NU], v[NX + NU + 1 :]
        f = fam(uk)
        nxt = compose_sym(Xk, f[0:3])  # X_k ⊕ g(u_k)
        centre = compose_sym(Xk, ca.vertcat(f[5], f[6], 0.0))[0:2]  # p_k + r_θk c(u_k)
        gap = centre - path_p(sk * self.S)
        radius = q[0] - f[4]
        cyc = ca.Function("cycle", [v, q], [ca.vertcat(Xn - nxt, ca.sumsqr(gap) - radius**2, f[4] - q[0])])
        per_u = ca.Function("cycle_energy_growth", [uk], [ca.vertcat(f[3], f[OUTPUTS.index("log_growth")])])
        # ---- the NLP
        n_w = (K + 1) * NX + K * NU + K
        w = ca.MX.sym("w", n_w)
        p = ca.MX.sym("p", len(PARAMETERS) + (K + 1) * NX)
        X_ref = ca.reshape(p[len(PARAMETERS) :], NX, K + 1)
        X = ca.reshape(w[0 : (K + 1) * NX], NX, K + 1)
        U = ca.reshape(w[(K + 1) * NX : (K + 1) * NX + K * NU], NU, K)
        Sg = w[(K + 1) * NX + K * NU :].T
        V = ca.vertcat(X[:, 0:K], U, Sg, X[:, 1 : K + 1])
        G_cyc = cyc.map(K)(V, ca.repmat(p[ix["eps_plan"]], 1, K))
        EG = per_u.map(K)(U)
        dU = U[:, 1:] - U[:, :-1]
        smooth = (
            ca.sumsqr(dU)
            + p[ix["w_prev_s"]] * (U[0, 0] - p[ix["s_prev"]]) ** 2
            + p[ix["w_prev_a"]] * (U[1, 0] - p[ix["a_prev"]]) ** 2
        )
        term = X[:, K] - p[ix["x_nom"] : ix["theta_nom"] + 1]
        progress = ca.sum2(1.0 - Sg)
        f_obj = (
            p[ix["c_energy"]] * (ca.sum2(EG[0, :]) + p[ix["rho"]] * self.E_ref * smooth)
            + p[ix["w_T"]] * self.E_ref * ca.sumsqr(term)
            + p[ix["c_progress"]] * self.E_ref * progress
            + p[ix["w_track"]] * self.E_ref * ca.sumsqr(X[:, 1:] - X_ref[:, 1:])
        )
        end_gap = X[0:2, K] - path_p(self.S)
        g = ca.vertcat(ca.vec(G_cyc), (Sg[1:] - Sg[:-1]).T, ca.sumsqr(end_gap), ca.sum2(EG[1, :]))
        self.log: Callable[[str], None] | None = None
        self.callback = IterationCallback(n_w, int(g.numel()), report=self._report, keep_best_feasible=True,
                                          feasibility_tol=FEASIBILITY_TOL, name="cycles_iteration")
        self.solver = build_ipopt("cycles", {"x": w, "p": p, "f": f_obj, "g": g}, ipopt, self.callback)
        self.n_w, self.ng = n_w, int(g.numel())
        self.build_wall_s = time.perf_counter() - t0

    # ---- index helpers ---------------------------------------------------------------------
    def pack(self, X: np.ndarray, U: np.ndarray, sigma_hat: np.ndarray) -> np.ndarray:
        """w from (X, U, σ̂)."""
        return np.concatenate([np.ravel(X), np.ravel(U), np.ravel(sigma_hat)])

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(X, U, σ̂) from w."""
        K = self.K
        a = (K + 1) * NX
        b = a + K * NU
        return w[0:a].reshape(K + 1, NX), w[a:b].reshape(K, NU), w[b:]

    def _report(self, info: dict[str, float]) -> None:
        """Ipopt's progress (every PROGRESS_EVERY iterations) to ``self.log``, when set."""
        if self.log is not None:
            self.log(f"cycle-scale plan: Ipopt iteration {info['iteration']:.0f}, objective {info['objective']:.6g}, "
                     f"constraint violation {info['constraint_violation']:.3g}, {info['elapsed_s']:.1f} s")

    def bounds(self, X0: np.ndarray, theta_guess: float, *, theta_free: bool, eps_end: float | None, a_max: float,
               log_growth_budget: float, idle_from: int | None, sigma_min: float) -> tuple[np.ndarray, ...]:
        """(lbx, ubx, lbg, ubg) of a solve (see :meth:`solve`)."""
        K = self.K
        lbX = np.full((K + 1, NX), -np.inf)
        ubX = np.full((K + 1, NX), np.inf)
        lbX[0], ubX[0] = X0, X0
        if theta_free:  # within half a turn of the guess (the heading is an angle: no need to wander)
            lbX[0, 2], ubX[0, 2] = theta_guess - math.pi, theta_guess + math.pi
        lbU = np.tile([-1.0, 0.0], (K, 1))
        ubU = np.tile([1.0, a_max], (K, 1))
        if idle_from is not None and idle_from < K:
            lbU[idle_from:] = 0.0
            ubU[idle_from:] = 0.0
        s_lo = min(max(sigma_min / self.S, 0.0), 1.0)
        lbS, ubS = np.full(K, s_lo), np.ones(K)
        per_l = np.concatenate([np.zeros(NX), [-np.inf, -np.inf]])
        per_u = np.concatenate([np.zeros(NX), [0.0, 0.0]])
        lbg = np.concatenate([np.tile(per_l, K), np.zeros(K - 1), [-np.inf, -np.inf]])
        ubg = np.concatenate([np.tile(per_u, K), np.full(K - 1, np.inf), [np.inf if eps_end is None else eps_end**2, log_growth_budget]])
        return self.pack(lbX, lbU, lbS), self.pack(ubX, ubU, ubS), lbg, ubg

    def parameters(self, *, objective: str, eps_plan: float, smoothness: float, u_prev: np.ndarray, w_prev: tuple[float, float],
                   X_nom: np.ndarray | None, w_T: float, X_ref: np.ndarray | None, w_track: float) -> np.ndarray:
        """The parameter vector of a solve (see :meth:`solve`)."""
        if objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
        c_energy, c_progress = (1.0, 0.0) if objective == "energy" else (PROGRESS_ENERGY_WEIGHT, 1.0)
        values = {
            "s_prev": u_prev[0], "a_prev": u_prev[1], "w_prev_s": w_prev[0], "w_prev_a": w_prev[1],
            "x_nom": 0.0, "y_nom": 0.0, "theta_nom": 0.0, "w_T": w_T, "c_energy": c_energy, "rho": smoothness,
            "eps_plan": eps_plan, "c_progress": c_progress, "w_track": w_track,
        }
        if X_nom is not None:
            values.update({"x_nom": X_nom[0], "y_nom": X_nom[1], "theta_nom": X_nom[2]})
        X_ref = np.zeros((self.K + 1, NX)) if X_ref is None else np.asarray(X_ref, dtype=float)
        if X_ref.shape != (self.K + 1, NX):
            raise ValueError(f"X_ref must have shape {(self.K + 1, NX)}, got {X_ref.shape}")
        return np.concatenate([[values[k] for k in PARAMETERS], X_ref.ravel()]).astype(float)  # pose-major, as w

    def solve(
        self,
        guess: tuple[np.ndarray, np.ndarray, np.ndarray],
        X0: np.ndarray,
        *,
        theta_free: bool,
        eps_plan: float,
        eps_end: float | None,
        a_max: float,
        smoothness: float,
        log_growth_budget: float = math.inf,
        objective: str = "energy",
        u_prev: np.ndarray = np.zeros(2),
        w_prev: tuple[float, float] = (0.0, 1.0),
        X_nom: np.ndarray | None = None,
        w_T: float = 0.0,
        idle_from: int | None = None,
        sigma_min: float = 0.0,
        X_ref: np.ndarray | None = None,
        w_track: float = 0.0,
        log: Callable[[str], None] | None = None,
    ) -> CycleSolution:
        """Solve from ``guess`` = (X, U, σ) (σ in τ); X0 the start pose (θ free if asked);
        the step from ``u_prev`` weighted by ``w_prev`` (steer, amplitude; the default starts
        from rest, a = 0); cycles from ``idle_from`` on are idle (a = 0); ``eps_end`` None
        drops the end row; Σ log μ ≤ ``log_growth_budget``; ``X_ref`` (K+1, 3) the poses the
        tracking term of weight ``w_track`` pulls towards; ``log`` gets Ipopt's progress.

        Through :func:`ocp.nlp.run_nlp`: a stop request stops Ipopt and raises StopRequested
        (its iterate is never returned as a plan). At an iteration cap on an infeasible
        iterate, the best feasible iterate seen is returned."""
        p = self.parameters(objective=objective, eps_plan=eps_plan, smoothness=smoothness, u_prev=u_prev, w_prev=w_prev,
                            X_nom=X_nom, w_T=w_T, X_ref=X_ref, w_track=w_track)
        lbx, ubx, lbg, ubg = self.bounds(X0, float(guess[0][0, 2]), theta_free=theta_free, eps_end=eps_end, a_max=a_max,
                                         log_growth_budget=log_growth_budget, idle_from=idle_from, sigma_min=sigma_min)
        X, U, sig = guess
        x0 = np.clip(self.pack(X, U, np.asarray(sig) / self.S), lbx, ubx)
        self.log = log
        try:
            run = run_nlp(self.solver, x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, callback=self.callback)
        finally:
            self.log = None
        if run.interrupted:
            raise StopRequested(f"stop requested during a cycle-scale solve ({run.iterations} Ipopt iterations)")
        status, xo, fo, viol = run.return_status, run.x, run.f, run.max_violation
        if status not in ACCEPTED_STATUSES and viol > FEASIBILITY_TOL and run.best_feasible is not None:
            fo, xo, viol = run.best_feasible  # stopped at a cap on an infeasible iterate: the best feasible one seen
        Xo, Uo, So = self.unpack(xo)
        return CycleSolution(
            X=Xo, U=Uo, sigma=So * self.S, status=status, success=status in ACCEPTED_STATUSES, iterations=run.iterations,
            objective=fo, cpu_s=run.cpu_s, wall_s=run.wall_s, max_violation=viol,
        )


def initial_guess(
    family: GaitFamily, curve_t: np.ndarray, curve_p: np.ndarray, tangent: np.ndarray, curvature: np.ndarray,
    K: int, a: float, X0: np.ndarray, theta_free: bool, length: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A guess (X, U, σ) for K cycles at amplitude ``a`` (nondimensional): uniform progress
    along the curve (samples ``curve_t`` τ, ``curve_p`` ℓ, tangent angles, curvature 1/ℓ),
    each cycle's turn chosen so that its turn per distance matches the curvature, the
    heading such that the chord follows the tangent."""
    s_frac = (np.arange(K) + 0.5) / K
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(curve_p, axis=0), axis=1))])
    sig = np.interp(s_frac * arc[-1], arc, curve_t)
    kap = np.interp(sig, curve_t, curvature)
    grid = np.linspace(-1.0, 1.0, 201)
    figs = family.evaluate(grid, np.full(grid.size, a))
    dist = np.hypot(figs[:, 0], figs[:, 1])
    turn_per_dist = figs[:, 2] / np.maximum(dist, 1e-300)
    order = np.argsort(turn_per_dist)
    lam = np.interp(kap, turn_per_dist[order], grid[order])
    U = np.column_stack([lam, np.full(K, a)])
    F = family.evaluate(U[:, 0], U[:, 1])
    chord_dir = np.arctan2(F[:, 1], F[:, 0])
    phi = np.interp(sig, curve_t, tangent)
    theta = phi - chord_dir - 0.5 * F[:, 2]
    X = np.empty((K + 1, NX))
    X[:K, 2] = theta
    X[K, 2] = theta[-1] + F[-1, 2]
    pts = np.column_stack([np.interp(sig, curve_t, curve_p[:, 0]), np.interp(sig, curve_t, curve_p[:, 1])])
    X[:K, 0:2] = pts - rotate(F[:, 5:7], theta)  # the band centre r_θ c(u) on the curve
    X[K, 0:2] = curve_p[-1]
    X[0, 0:2] = X0[0:2]
    if not theta_free:
        X[0, 2] = X0[2]
    return X, U, sig


__all__ = ["CYCLE_IPOPT", "FEASIBILITY_TOL", "PARAMETERS", "WINDOW_IPOPT", "CycleNLP", "CycleSolution", "initial_guess", "rollout"]
