"""The paper's explicit tracking method (Section III): exact path following.

At each instant the body-frame field (H∥, H⊥) solves the 2×2 system

    [[F1x, F2x], [F1y, F2y]] (H∥, H⊥)ᵀ = −(F0x, F0y)ᵀ + r_{−θ} (f′, g′)ᵀ,

whose determinant is D(α), so that (ẋ, ẏ) = (f′, g′) and the tracked point (the free
end of S1) stays on the path. The closed loop Ż = dynamics(Z, H(t, Z)) is integrated
by CVODES (BDF with the exact Jacobian; right-hand side, Jacobian and event margins are
CasADi Functions built from the model's ``dynamics`` and ``D``, evaluated inside CasADi),
with terminal events:

* ``alignment``:  D(α) falls below ``D_min`` (the straight shape, where H blows up);
* ``field_bound``: |H| exceeds ``H_max_mT``;
* ``folding``:    |α_i| reaches ``alpha_limit_rad`` (segments would overlap at π).

How a run goes (:func:`_integrate`):

1. one CVODES call over [0, T] gives the state on a check grid (the output grid,
   refined until its spacing is at most :data:`EVENT_CHECK_STEP_TAU`), where the stop
   margins are evaluated;
2. if one is ≤ 0, the crossing lies after the last check time before it and a
   safeguarded Newton iteration on the time locates it (:func:`_event_time`, each
   iterate integrated by CVODES from a state before the crossing);
3. the output grid on [0, t_stop] is then integrated once more, ending at the located
   stop state.

A crossing that starts and ends between two check times is not seen (as with any event
detection on a discrete set of times). Past a stop the integration has no meaning, but
step 1 runs to T and Newton iterates may overshoot: there the closed loop is switched off
(:func:`_stop_gate`, exactly 1 wherever every margin is ≥ 0, so the reported trajectory
is the model's closed loop unchanged), which freezes the state instead of letting the
field blow up. If CVODES fails, the run reports ``integrator_failed`` with the trajectory
up to the last check time it reached.

The energy ∫|H|² dt is an extra state of the same integration (so it is under the
integrator's error control). Everything inside is nondimensional (ℓ, τ, H₀, D₀);
:func:`track` takes and returns physical units.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np

from models.params import SwimmerParams
from models.swimmer import SwimmerModel, as_model
from models.validation import real_number
from ocp.paths import Path, PathFunctions
from ocp.solution import Solution

STATUSES: tuple[str, ...] = ("completed", "alignment", "field_bound", "folding", "integrator_failed")
"""Possible values of ``Solution.status`` for explicit tracking."""
METHODS: tuple[str, ...] = ("BDF", "adams")
"""CVODES linear multistep methods accepted by :class:`ExplicitOptions` (BDF: stiff)."""
START_TOLERANCE_ELL: float = 1e-9
"""Largest distance (in ℓ) between a given Z0's (x, y) and the path's start."""
EVENT_CHECK_STEP_TAU: float = 0.25
"""Largest spacing (τ) of the times at which the stop margins are checked; the output
grid is refined by an integer factor until its spacing is at most this. (The default
output grid of a 100 τ scenario already has this spacing.)"""
DENSE_REL_FIELD_STEP: float = 0.1
"""Largest relative change of the field between two output samples: where the field changes
faster (approaching an alignment stop |H| grows like 1/D, to 1e5 mT), the output interval is
cut in DENSE_SUBDIVISIONS until it does not (at most DENSE_MAX_ROUNDS times), so the sampled
field, replayed piecewise linearly, reproduces the run to the verdict's tolerance."""
DENSE_FIELD_FLOOR: float = 1.0
"""The relative change is measured against the larger of the two samples' |H| and this
fraction of the run's median |H|: a field small against the run's typical field (starting from
rest, crossing zero) is not "changing fast". Measured with DENSE_REL_FIELD_STEP: rescue_line's
sampled field, replayed, leaves its run by 0.0185 μm with uniform samples, by 1.5e-4 μm with 84
samples added in its last 2 % before the alignment stop; circle and complex get none."""
DENSE_SUBDIVISIONS: int = 8
"""Pieces an output interval whose field changes too fast is cut into."""
DENSE_MAX_ROUNDS: int = 6
"""Rounds of cutting (each cut interval may be cut again): at most 8⁶ pieces per interval."""
MAX_STEPS_PER_OUTPUT: int = 10_000
"""CVODES steps allowed between two output times of one integrator call (at most a check
interval). The hardest stop measured, alignment at D_min = 1e-15 on a straight line away
from the body, needs between 2 000 and 5 000; the limit keeps a hopeless run (D_min so
small that the field outgrows double precision) failing in seconds."""
ROOT_MAX_ITER: int = 60
"""Iterations allowed to the safeguarded Newton search for an event time."""
ROOT_TIME_RTOL: float = 1e-14
"""The event search stops when its bracket or Newton step is below this times max(1, t)
(τ): a few rounding units of t; below it the margin is noise from the integration."""
ROOT_MARGIN_RTOL: float = 1e-10
"""… or when the margin is below this times its threshold: far below the stop's own
accuracy, set by the integration's phase error (~rtol·t in time; on the registry's
alignment stops it moves D by ~1e-6 of D_min)."""
GATE_D_FRACTION: float = 0.1
"""Past ``D_min`` the closed loop is switched off by D = (1 − this)·D_min (so D stays above
it and the field bounded)."""
GATE_FIELD_FRACTION: float = 0.5
"""Past ``H_max`` the closed loop is switched off by |H| = (1 + this)·H_max."""
GATE_ALPHA_RAD: float = 0.05
"""Past ``alpha_limit`` the closed loop is switched off within this angle (rad)."""


@dataclass(frozen=True)
class ExplicitOptions:
    """Stopping rules and integrator settings of :func:`track`.

    Attributes:
        D_min: stop ("alignment") when D(α) falls below it (units D₀; D(0, π/4) ≈ 3.6).
        H_max_mT: stop ("field_bound") when |H| exceeds it (mT); inf (default) for no bound.
        alpha_limit_rad: stop ("folding") when some |α_i| reaches it (rad, in (0, π]).
        rtol: relative tolerance of the integrator. The default (with ``atol``) keeps the
            tracking error below 1e-9 ℓ and the energy within 1e-7 relative on every
            registry scenario (against CVODES at rtol 1e-12).
        atol: absolute tolerance (nondimensional states: ℓ, rad; energy in H₀²τ).
        n_out: number of output samples, evenly spaced on [0, t_stop], plus those added where
            the field changes fast (DENSE_REL_FIELD_STEP: before an alignment stop). The default is the
            field's sampling: replayed piecewise linearly (as the verdict re-simulates it),
            2001 samples re-simulate within 0.4e-3 ℓ of the closed loop on every registry
            scenario that completes, 401 samples were 2e-3 to 7.6e-3 ℓ off on circle and complex.
        max_step_tau: largest step of the integrator (τ); inf for no limit.
        method: CVODES's multistep method, "BDF" (stiff, default) or "adams".
    """

    D_min: float = 1e-3
    H_max_mT: float = math.inf
    alpha_limit_rad: float = math.pi
    rtol: float = 1e-10
    atol: float = 1e-12
    n_out: int = 2001
    max_step_tau: float = math.inf
    method: str = "BDF"

    def __post_init__(self) -> None:
        d_min = real_number("D_min", self.D_min, allow_inf=True)
        if not (math.isfinite(d_min) and d_min > 0):
            raise ValueError(f"D_min must be positive and finite, got {self.D_min!r}")
        h_max = real_number("H_max_mT", self.H_max_mT, allow_inf=True)
        if math.isnan(h_max) or h_max <= 0:
            raise ValueError(f"H_max_mT must be positive, got {self.H_max_mT!r}")
        a_lim = real_number("alpha_limit_rad", self.alpha_limit_rad, allow_inf=True)
        if not 0 < a_lim <= math.pi:
            raise ValueError(f"alpha_limit_rad must lie in (0, pi], got {self.alpha_limit_rad!r}")
        for name in ("rtol", "atol"):
            v = real_number(name, getattr(self, name), allow_inf=True)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive and finite, got {getattr(self, name)!r}")
            object.__setattr__(self, name, v)
        if isinstance(self.n_out, bool) or not isinstance(self.n_out, (int, np.integer)) or self.n_out < 2:
            raise ValueError(f"n_out must be an integer >= 2, got {self.n_out!r}")
        max_step = real_number("max_step_tau", self.max_step_tau, allow_inf=True)
        if math.isnan(max_step) or max_step <= 0:
            raise ValueError(f"max_step_tau must be positive (inf for no limit), got {self.max_step_tau!r}")
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        object.__setattr__(self, "D_min", d_min)
        object.__setattr__(self, "H_max_mT", h_max)
        object.__setattr__(self, "alpha_limit_rad", a_lim)
        object.__setattr__(self, "n_out", int(self.n_out))
        object.__setattr__(self, "max_step_tau", max_step)


def _closed_loop_exprs(
    model: SwimmerModel, path_functions: PathFunctions, t: ca.SX, Z: ca.SX
) -> tuple[ca.SX, ca.SX, ca.SX]:
    """The feedback field H [H₀] at (t, Z), Ż under it, and det B, from the model's dynamics.

    The dynamics are affine in H: Ż = A(Z) + B(Z) H, and their position rows are
    r_θ (F0 + [F1 F2] H) restricted to (x, y), so B_xy = r_θ [F1 F2]_xy and det B_xy = D.
    Asking (ẋ, ẏ) = p′(t) is the paper's 2×2 system turned into the lab frame; it is solved
    by Cramer's rule. A and B come from one evaluation of ``model.dynamics`` (its Jacobian in
    H and its value at H = 0 share that evaluation's nodes), so the model is evaluated once
    per right-hand side.
    """
    h = ca.SX.sym("h", 2)
    Zdot_h = model.dynamics(Z, h)
    B = ca.jacobian(Zdot_h, h)[0:2, :]
    b = path_functions.v(t) - ca.substitute(Zdot_h[0:2], h, ca.SX.zeros(2))
    det_B = B[0, 0] * B[1, 1] - B[0, 1] * B[1, 0]
    H = ca.vertcat(b[0] * B[1, 1] - B[0, 1] * b[1], B[0, 0] * b[1] - B[1, 0] * b[0]) / det_B
    return H, ca.substitute(Zdot_h, h, H), det_B


def explicit_field(model: SwimmerModel, path_functions: PathFunctions) -> ca.Function:
    """The tracking feedback (t [τ], Z [nondim]) → H = (H∥, H⊥) [H₀], body frame.

    Solves the paper's 2×2 system [[F1x, F2x], [F1y, F2y]] H = −(F0x, F0y) + r_{−θ}(f′, g′),
    whose determinant is D, written with the model's dynamics (see
    :func:`_closed_loop_exprs`); singular where D = 0.
    """
    t = ca.SX.sym("t")
    Z = ca.SX.sym("Z", model.nx)
    H, _, _ = _closed_loop_exprs(model, path_functions, t, Z)
    return ca.Function("explicit_field", [t, Z], [H], ["t", "Z"], ["H"])


# ---- the closed loop and its stop margins -------------------------------------------------
@dataclass(frozen=True)
class _Event:
    """One stop rule: margin = sign·(level − threshold), positive while running; the
    closed loop is switched off once the margin is below −gate_width."""

    name: str
    row: int  # row of the level in _ClosedLoop.levels
    sign: float
    threshold: float
    gate_width: float


_UNSCALED: tuple[float, float] = (0.0, 1.0)
"""Interval parameters p that make the rescaled time s the time t itself."""


@dataclass(frozen=True)
class _ClosedLoop:
    """CasADi objects of the closed loop on the augmented state X = (Z, energy).

    Everything is written in the rescaled time s ∈ [0, 1] of an interval p = (t_a, L)
    (τ): t = t_a + s·L. ``dae`` is the closed loop for CVODES, dX/ds = L·gate·Ẋ;
    ``levels`` are the stopped quantities (D, |H| if bounded, |α_i|); the methods below
    take times t (p = (0, 1)).
    """

    dae: dict[str, ca.SX]
    levels_fn: ca.Function  # (s, X, p) → levels
    output_fn: ca.Function  # (s, X, p) → (H, D)
    events: tuple[_Event, ...]
    exprs: dict[str, ca.SX]  # s, X, p, the levels g and the closed loop Ẋ, for level_rates

    def levels(self, t: np.ndarray, X: np.ndarray) -> np.ndarray:
        """Levels (rows) at times t (τ) and states X (one row each)."""
        return _evaluate(self.levels_fn, t, X)[0]

    def margins(self, t: np.ndarray, X: np.ndarray) -> np.ndarray:
        """Margins (one row per event, one column per time) at times t and states X."""
        lv = self.levels(t, X)
        return np.vstack([e.sign * (lv[e.row] - e.threshold) for e in self.events])

    def outputs(self, t: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fields H (rows, H₀) and D (D₀) at times t and states X."""
        H, D = _evaluate(self.output_fn, t, X)
        return H.T, D.ravel()

    @cached_property
    def _level_rates_fn(self) -> ca.Function:
        e = self.exprs
        g_dot = ca.jtimes(e["g"], e["X"], e["Xdot"]) + ca.jacobian(e["g"], e["s"]) / e["p"][1]
        return ca.Function("level_rates", [e["s"], e["X"], e["p"]], [e["g"], g_dot])

    def level_rate(self, k: int, t: float, x: np.ndarray) -> tuple[float, float]:
        """Margin k and its time derivative along the closed loop at (t, x)."""
        ev = self.events[k]
        g, g_dot = self._level_rates_fn(t, x, _UNSCALED)
        return ev.sign * (float(g[ev.row]) - ev.threshold), ev.sign * float(g_dot[ev.row])


def _evaluate(fn: ca.Function, t: np.ndarray, X: np.ndarray) -> list[np.ndarray]:
    """Outputs of ``fn`` (s, X, p) at times t (τ, p = (0, 1)) and states X (one row each),
    one column per time (a single call; mapped only for several times)."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    X = np.atleast_2d(X)
    f = fn if t.size == 1 else fn.map(t.size)
    return [np.array(v) for v in f.call([ca.DM(t.reshape(1, -1)), ca.DM(X.T), ca.DM(np.array(_UNSCALED)[:, None])])]


def _stop_gate(margins: list[ca.SX], widths: list[float]) -> ca.SX:
    """1 while every margin is ≥ 0, then 1 − u² with u = −margin/width (C¹ where the
    margin crosses 0, so the integrator sees a smooth right-hand side at the stop), 0
    from u = 1 on: switches the closed loop off past a stop. Its slope at u = 1 makes the
    state settle exponentially rather than algebraically (fewer steps after a stop)."""
    gate = ca.SX(1)
    for m, w in zip(margins, widths):
        u = ca.fmin(ca.fmax(-m / w, 0.0), 1.0)
        gate = gate * (1 - u * u)
    return gate


def _closed_loop(model: SwimmerModel, pf: PathFunctions, options: ExplicitOptions, H_max_nd: float) -> _ClosedLoop:
    nx = model.nx
    s = ca.SX.sym("s")
    p = ca.SX.sym("p", 2)  # (start time, length) of the integrated interval, τ
    X = ca.SX.sym("X", nx + 1)
    Z = X[:nx]
    alpha = Z[3:]
    H, Zdot, det_B = _closed_loop_exprs(model, pf, p[0] + s * p[1], Z)
    Xdot = ca.vertcat(Zdot, ca.sumsqr(H))

    events = [_Event("alignment", 0, 1.0, options.D_min, GATE_D_FRACTION * options.D_min)]
    levels, gate_levels = [model.D(alpha)], [det_B]  # the gate uses det B (= D) of the rhs
    if math.isfinite(H_max_nd):
        events.append(_Event("field_bound", len(levels), -1.0, H_max_nd, GATE_FIELD_FRACTION * H_max_nd))
        levels.append(ca.norm_2(H))
        gate_levels.append(levels[-1])
    for j in range(model.params.n_joints):
        events.append(_Event("folding", len(levels), -1.0, options.alpha_limit_rad, GATE_ALPHA_RAD))
        levels.append(ca.fabs(alpha[j]))
        gate_levels.append(levels[-1])
    gate = _stop_gate([e.sign * (g - e.threshold) for e, g in zip(events, gate_levels)], [e.gate_width for e in events])
    g = ca.vertcat(*levels)
    return _ClosedLoop(
        dae={"t": s, "x": X, "p": p, "ode": p[1] * gate * Xdot},
        levels_fn=ca.Function("levels", [s, X, p], [g]),
        output_fn=ca.Function("outputs", [s, X, p], [H, levels[0]]),
        events=tuple(events),
        exprs={"s": s, "X": X, "p": p, "g": g, "Xdot": Xdot},
    )


def _initial_state(model: SwimmerModel, path: Path, theta0_rad: float, Z0: Any) -> np.ndarray:
    """Nondimensional Z0 on the path's start (rest shape unless Z0 is given)."""
    sc = model.params.scales
    start_um = path.start()
    if Z0 is None:
        z = np.array(model.params.rest_state(start_um[0], start_um[1], real_number("theta0_rad", theta0_rad)), dtype=float)
        if not math.isfinite(z[2]):
            raise ValueError(f"theta0_rad must be finite, got {theta0_rad!r}")
    else:
        z = np.asarray(Z0, dtype=float).ravel().copy()
        if z.shape != (model.nx,):
            raise ValueError(f"Z0 must have {model.nx} entries, got {z.shape[0]}")
        if not np.all(np.isfinite(z)):
            raise ValueError(f"Z0 must be finite, got {z}")
        dist_um = float(np.hypot(*(z[:2] - start_um)))
        if dist_um > START_TOLERANCE_ELL * sc.length_um:
            raise ValueError(
                f"Z0 starts off the path: its (x, y) = ({z[0]:g}, {z[1]:g}) μm is {dist_um:.6g} μm "
                f"from the path start ({start_um[0]:g}, {start_um[1]:g}) μm"
            )
    z[:2] /= sc.length_um
    return z


# ---- integration with events ----------------------------------------------------------------
class _Integrator:
    """CVODES on the closed loop over [t_a, t_a + L] (any t_a, L), returning the state at
    ``n_grid`` evenly spaced times after t_a; counts calls, steps and evaluations.

    One integrator serves every call of a run (pass 1, the event search, the final
    pass), so it is built once. The step limit is set for the longest call (L = T), so
    shorter calls respect it with room to spare.
    """

    def __init__(self, loop: _ClosedLoop, n_grid: int, T: float, options: ExplicitOptions) -> None:
        opts: dict[str, Any] = {
            "abstol": options.atol,
            "reltol": options.rtol,
            "max_num_steps": MAX_STEPS_PER_OUTPUT,
            "linear_multistep_method": options.method.lower(),
            "disable_internal_warnings": True,  # failures are reported in the Solution instead
        }
        if math.isfinite(options.max_step_tau):
            opts["max_step_size"] = options.max_step_tau / T  # in s = (t − t_a)/L with L ≤ T
        grid = list(np.arange(1, n_grid + 1) / n_grid)
        self.F = ca.integrator("explicit_closed_loop", "cvodes", loop.dae, 0.0, grid, opts)
        self.n_grid = n_grid
        self.counts = {"calls": 0, "n_rhs": 0, "n_jac": 0, "n_steps": 0}

    def __call__(self, x_a: np.ndarray, t_a: float, L: float) -> np.ndarray:
        """States (n_grid, nx+1) at t_a + L·k/n_grid, k = 1 … n_grid; RuntimeError on failure."""
        self.counts["calls"] += 1
        try:
            out = self.F(x0=x_a, p=[t_a, L])["xf"]
        finally:
            st = self.F.stats()
            self.counts["n_rhs"] += int(st.get("nfevals", 0))
            self.counts["n_jac"] += int(st.get("n_call_jacF", 0))
            self.counts["n_steps"] += int(st.get("nsteps", 0))
        return np.array(out).T


@dataclass(frozen=True)
class _Run:
    """What the integration found, nondimensional: output times and states, the stop."""

    t: np.ndarray  # (n,) τ
    X: np.ndarray  # (n, nx+1)
    status: str
    t_stop: float
    message: str
    counts: dict[str, int]
    outputs: tuple[np.ndarray, np.ndarray] | None = None  # (H, D) at t when already evaluated


def _first_stop(margins: np.ndarray) -> int | None:
    """Index of the first column whose margins are not all positive (NaN counts as stopped)."""
    bad = ~np.all(margins > 0, axis=0)
    return int(np.argmax(bad)) if np.any(bad) else None


def _first_nonpositive(margin_of: Any, n: int) -> tuple[int, float, float | None]:
    """The first of ``n`` rows whose margin is not > 0 (given the last one is not), its
    margin and that of the row before it (None for row 0). ``margin_of(rows)`` evaluates
    the margin on an index array; two passes (every √n-th row, then the rows of the
    interval found) keep the CasADi calls few and small."""
    stride = max(1, math.isqrt(n))
    coarse = np.unique(np.append(np.arange(stride - 1, n, stride), n - 1))
    m_coarse = margin_of(coarse)
    j = int(np.argmax(~(m_coarse > 0)))
    start = int(coarse[j - 1]) + 1 if j > 0 else 0
    m_fine = margin_of(np.arange(start, coarse[j] + 1))
    i = int(np.argmax(~(m_fine > 0)))
    before = float(m_fine[i - 1]) if i > 0 else (float(m_coarse[j - 1]) if j > 0 else None)
    return start + i, float(m_fine[i]), before


def _event_time(
    loop: _ClosedLoop, step: _Integrator, k: int, t_a: float, x_a: np.ndarray, t_b: float
) -> tuple[float, np.ndarray, float]:
    """Where margin ``k`` first reaches 0 in (t_a, t_b], given it is > 0 at t_a and ≤ 0 (or
    not finite) at t_b. Returns the time, the state there and the margin there.

    A safeguarded Newton iteration on the time: the next time is the Newton step from the
    latest iterate (the margin's rate from ``level_rates``), else the midpoint of the
    bracket. Each iterate is integrated by CVODES from the latest time known to lie
    before the crossing (so iterates from below cost only the gap they close); when an
    iterate lands past the crossing, the integrator's own output grid over that
    integration narrows the bracket to the first of its intervals where the margin
    reaches 0 (:func:`_first_nonpositive`). A failed integration counts as "past the
    crossing"."""
    m_a, r_a = loop.level_rate(k, t_a, x_a)
    lo = (t_a, x_a, m_a)  # latest time known before the crossing (margin > 0)
    t_hi = t_b  # earliest time known past it
    cur = (t_a, m_a, r_a)  # the iterate the next Newton step starts from
    best = lo
    for _ in range(ROOT_MAX_ITER):
        tol = ROOT_TIME_RTOL * max(1.0, abs(cur[0]))
        t = cur[0] - cur[1] / cur[2] if cur[2] != 0 and math.isfinite(cur[2]) else math.nan
        if math.isfinite(t) and abs(t - cur[0]) <= tol:
            break  # the latest iterate is the crossing to within the time tolerance
        if not lo[0] < t < t_hi:
            t = 0.5 * (lo[0] + t_hi)
        try:
            Xs = step(lo[1], lo[0], t - lo[0])
            m, r = loop.level_rate(k, t, Xs[-1])
        except RuntimeError:
            Xs, m, r = None, math.nan, math.nan
        if m > 0:
            lo = (t, Xs[-1], m)
            cur = (t, m, r)
        elif Xs is None:
            t_hi = t
            cur = (lo[0], lo[2], loop.level_rate(k, lo[0], lo[1])[1])
        else:  # past the crossing: narrow the bracket to one interval of this integration's grid
            ts = lo[0] + (t - lo[0]) * np.arange(1, step.n_grid + 1) / step.n_grid
            i, m_hi, m_before = _first_nonpositive(lambda rows: loop.margins(ts[rows], Xs[rows])[k], step.n_grid)
            t_hi = float(ts[i])
            if math.isfinite(m_hi) and abs(m_hi) < abs(best[2]):
                best = (t_hi, Xs[i], m_hi)
            if m_before is not None:
                lo = (float(ts[i - 1]), Xs[i - 1], m_before)
            cur = (lo[0], lo[2], loop.level_rate(k, lo[0], lo[1])[1])
        if abs(lo[2]) < abs(best[2]):
            best = lo
        if t_hi - lo[0] <= tol or abs(best[2]) <= ROOT_MARGIN_RTOL * abs(loop.events[k].threshold):
            break
    return best


def _first_pass(step: _Integrator, x0: np.ndarray, T: float) -> tuple[float, np.ndarray | None, str]:
    """Pass 1 over [0, T]: (L, states on the check grid of [0, L], failure message). On
    failure, L is the longest check-grid prefix that integrates, found by bisection (None
    states when not even the first check interval does)."""
    try:
        return T, step(x0, 0.0, T), ""
    except RuntimeError as err:
        message = _last_line(err)
    K = step.n_grid
    lo, hi, Xs = 0, K, None
    while hi - lo > 1:
        mid = (lo + hi) // 2
        try:
            Xs, lo = step(x0, 0.0, T * mid / K), mid
        except RuntimeError:
            hi = mid
    return T * lo / K, Xs, message


def _integrate(loop: _ClosedLoop, x0: np.ndarray, T: float, options: ExplicitOptions) -> _Run:
    """The closed loop from x0 over [0, T] (τ) with its stops; see the module doc."""
    m0 = loop.margins(0.0, x0)[:, 0]
    if not np.all(m0 > 0):  # already stopped: no integration (an event is a crossing)
        k = int(np.argmax(~(m0 > 0)))
        counts = {"calls": 0, "n_rhs": 0, "n_jac": 0, "n_steps": 0}
        return _Run(np.array([0.0]), x0[None, :], loop.events[k].name, 0.0, "stop condition holds at t = 0", counts)
    if not np.all(np.isfinite(loop.outputs(0.0, x0)[0])):
        raise ValueError(f"the feedback is not finite at the start state Z0 = {x0[:-1].tolist()} (nondimensional)")
    n_out = options.n_out
    refine = max(1, math.ceil(T / ((n_out - 1) * EVENT_CHECK_STEP_TAU)))
    step = _Integrator(loop, (n_out - 1) * refine, T, options)  # check grid: output grid refined

    L, Xs, message = _first_pass(step, x0, T)
    if Xs is None:
        return _Run(np.array([0.0]), x0[None, :], "integrator_failed", 0.0, message, step.counts)
    ts = L * np.arange(1, step.n_grid + 1) / step.n_grid
    margins = loop.margins(ts, Xs)
    j = _first_stop(margins)
    if j is None:
        t_out = np.concatenate([[0.0], ts[refine - 1 :: refine]])
        X_out = np.vstack([x0, Xs[refine - 1 :: refine]])
        return _Run(t_out, X_out, "integrator_failed" if message else "completed", L, message, step.counts)

    # the crossing lies in (t_a, t_b]: locate it for every margin that stopped, keep the first
    t_a, x_a = (0.0, x0) if j == 0 else (ts[j - 1], Xs[j - 1])
    found = [(*_event_time(loop, step, k, t_a, x_a, ts[j]), k) for k in range(len(loop.events)) if not margins[k, j] > 0]
    t_stop, x_stop, _, k = min(found, key=lambda r: r[0])
    name = loop.events[k].name
    message = f"termination event: {name} at t = {t_stop:.12g} τ"

    # final pass: the output grid over [0, t_stop]
    try:
        Xf = step(x0, 0.0, t_stop)
    except RuntimeError as err:  # not seen; keep pass 1 up to the bracket and the stop state
        t_out = np.concatenate([[0.0], ts[:j], [t_stop]])
        return _Run(t_out, np.vstack([x0, Xs[:j], x_stop]), name, t_stop, f"{message}; final pass failed: {_last_line(err)}", step.counts)
    t_out = np.linspace(0.0, t_stop, n_out)
    X_out = np.vstack([x0, Xf[refine - 1 :: refine]])
    X_out[-1] = x_stop  # the located stop state (the final pass ends there to the integrator's tolerance)
    t_out, X_out, outputs = _densified(loop, options, T, t_out, X_out, step.counts)
    return _Run(t_out, X_out, name, t_stop, message, step.counts, outputs)


def _densified(loop: _ClosedLoop, options: ExplicitOptions, T: float, t: np.ndarray, X: np.ndarray,
               counts: dict[str, int]) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """The output samples with every interval whose field changes by more than
    DENSE_REL_FIELD_STEP cut into DENSE_SUBDIVISIONS (from its start state: the closed loop
    integrated again over it), DENSE_MAX_ROUNDS times at most; and the outputs (H, D) at the
    samples (each sample evaluated once)."""
    H, D = loop.outputs(t, X)
    floor = DENSE_FIELD_FLOOR * float(np.median(np.linalg.norm(H, axis=1)))
    sub = None
    for _ in range(DENSE_MAX_ROUNDS):
        size = np.linalg.norm(H, axis=1)
        step = np.linalg.norm(np.diff(H, axis=0), axis=1) / np.maximum(np.maximum(size[:-1], size[1:]), max(floor, 1e-300))
        fast = np.nonzero(step > DENSE_REL_FIELD_STEP)[0]
        if fast.size == 0:
            break
        sub = sub or _Integrator(loop, DENSE_SUBDIVISIONS, T, options)
        t_add, X_add = [], []
        for k in fast:
            try:
                Xs = sub(X[k], float(t[k]), float(t[k + 1] - t[k]))
            except RuntimeError:  # cannot be cut further (not seen): keep the interval as it is
                continue
            t_add.append(t[k] + (t[k + 1] - t[k]) * np.arange(1, DENSE_SUBDIVISIONS) / DENSE_SUBDIVISIONS)
            X_add.append(Xs[:-1])
        if not t_add:
            break
        tn, Xn = np.concatenate(t_add), np.vstack(X_add)
        Hn, Dn = loop.outputs(tn, Xn)
        order = np.argsort(np.concatenate([t, tn]), kind="stable")
        t, X = np.concatenate([t, tn])[order], np.vstack([X, Xn])[order]
        H, D = np.vstack([H, Hn])[order], np.concatenate([D, Dn])[order]
    if sub is not None:
        for key, value in sub.counts.items():
            counts[key] += value
    return t, X, (H, D)


def _last_line(err: Exception) -> str:
    text = str(err).strip()
    return text.splitlines()[-1] if text else "integrator failed"


# ---- the Solution ---------------------------------------------------------------------------
def _solution(model: SwimmerModel, loop: _ClosedLoop, path: Path, run: _Run, T_s: float, z0: np.ndarray,
              options: ExplicitOptions, wall_s: float) -> Solution:
    """The run in physical units as a Solution, with its statistics."""
    sc = model.params.scales
    ts, X = run.t, run.X
    Hs, D = loop.outputs(ts, X) if run.outputs is None else run.outputs
    Z_phys = X[:, : model.nx].copy()
    Z_phys[:, :2] *= sc.length_um
    t_phys = ts * sc.time_s
    sol = Solution(
        method="explicit",
        params=model.params,
        t=t_phys,
        Z=Z_phys,
        H=Hs * sc.field_mT,
        D=D,
        status=run.status,
        success=run.status == "completed",
        control="continuous",
        p_ref=path.sample(t_phys),
        path=path,
        T_s=T_s,
        energy_mT2_s=float(X[-1, -1]) * sc.energy_mT2_s,
        stats={},
    )
    sol.stats.update(
        {
            "t_stop_s": run.t_stop * sc.time_s,
            "t_stop_tau": run.t_stop,
            "event": None if run.status in ("completed", "integrator_failed") else run.status,
            "message": run.message,
            "wall_time_s": wall_s,
            "n_rhs": run.counts["n_rhs"],
            "n_jac": run.counts["n_jac"],
            "n_steps": run.counts["n_steps"],
            "integrator_calls": run.counts["calls"],
            "integrator": f"cvodes ({options.method})",
            "rtol": options.rtol,
            "atol": options.atol,
            "energy_quadrature": "integrated state",
            "D_stop": float(D[-1]),
            "max_abs_alpha_rad": float(np.max(np.abs(Z_phys[:, 3:]))),
            "theta0_rad": float(z0[2]),
            "options": {
                "D_min": options.D_min,
                "H_max_mT": options.H_max_mT,
                "alpha_limit_rad": options.alpha_limit_rad,
                "n_out": options.n_out,
                "max_step_tau": options.max_step_tau,
            },
        }
    )
    return sol


def track(
    params_or_model: SwimmerParams | SwimmerModel,
    path: Path,
    T_s: float,
    theta0_rad: float = 0.0,
    options: ExplicitOptions = ExplicitOptions(),
    Z0: np.ndarray | None = None,
) -> Solution:
    """Follow ``path`` exactly over [0, T_s] with the explicit feedback.

    Args:
        params_or_model: the swimmer.
        path: the reference for the free end of S1 (μm, s).
        T_s: horizon (s).
        theta0_rad: initial orientation of S1 (rad); the swimmer starts at rest
            shape on the path's start. Ignored when ``Z0`` is given.
        options: stopping rules and integrator settings.
        Z0: initial state (x μm, y μm, θ rad, α rad …); its (x, y) must be the
            path's start (a ValueError gives the distance otherwise).

    Returns:
        A Solution (method "explicit", control "continuous") on ``options.n_out``
        times spread over [0, t_stop]; ``status`` is one of :data:`STATUSES`.
        ``energy_mT2_s`` is ∫|H|² dt from the integrated quadrature state.
    """
    model = as_model(params_or_model, "params_or_model")
    if not isinstance(path, Path):
        raise ValueError(f"path must be a Path, got {path!r}")
    if not isinstance(options, ExplicitOptions):
        raise ValueError(f"options must be ExplicitOptions, got {options!r}")
    T = real_number("T_s", T_s)
    if not (math.isfinite(T) and T > 0):
        raise ValueError(f"T_s must be positive and finite, got {T_s!r}")
    path.check_finite(T)
    sc = model.params.scales
    z0 = _initial_state(model, path, theta0_rad, Z0)
    loop = _closed_loop(model, path.functions(sc), options, options.H_max_mT / sc.field_mT)
    x0 = np.append(z0, 0.0)
    wall0 = time.perf_counter()
    run = _integrate(loop, x0, T / sc.time_s, options)
    wall = time.perf_counter() - wall0
    return _solution(model, loop, path, run, T, z0, options, wall)


__all__ = ["ExplicitOptions", "explicit_field", "track", "STATUSES", "METHODS"]
