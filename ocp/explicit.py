"""The paper's explicit tracking method (Section III): exact path following.

At each instant the body-frame field (H∥, H⊥) solves the 2×2 system

    [[F1x, F2x], [F1y, F2y]] (H∥, H⊥)ᵀ = −(F0x, F0y)ᵀ + r_{−θ} (f′, g′)ᵀ,

whose determinant is D(α), so that (ẋ, ẏ) = (f′, g′) and the tracked point (the free
end of S1) stays on the path. The closed loop Ż = dynamics(Z, H(t, Z)) is integrated
with a stiff adaptive integrator (scipy's Radau or BDF, with the CasADi Jacobian) with
terminal events:

* ``alignment``:  D(α) falls below ``D_min`` (the straight shape, where H blows up);
* ``field_bound``: |H| exceeds ``H_max_mT``;
* ``folding``:    |α_i| reaches ``alpha_limit_rad`` (segments would overlap at π).

The energy ∫|H|² dt is an extra quadrature state of the same integration (so it is
under the integrator's error control). Everything inside is nondimensional (ℓ, τ,
H₀, D₀); :func:`track` takes and returns physical units.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from models.params import SwimmerParams
from models.swimmer import SwimmerModel, as_model
from models.validation import real_number
from ocp.paths import Path, PathFunctions
from ocp.solution import D_along, Solution

STATUSES: tuple[str, ...] = ("completed", "alignment", "field_bound", "folding", "integrator_failed")
"""Possible values of ``Solution.status`` for explicit tracking."""
METHODS: tuple[str, ...] = ("Radau", "BDF")
"""scipy stiff integrators accepted by :class:`ExplicitOptions`."""
START_TOLERANCE_ELL: float = 1e-9
"""Largest distance (in ℓ) between a given Z0's (x, y) and the path's start."""



@dataclass(frozen=True)
class ExplicitOptions:
    """Stopping rules and integrator settings of :func:`track`.

    Attributes:
        D_min: stop ("alignment") when D(α) falls below it (units D₀; D(0, π/4) ≈ 3.6).
        H_max_mT: stop ("field_bound") when |H| exceeds it (mT); inf (default) for no bound.
        alpha_limit_rad: stop ("folding") when some |α_i| reaches it (rad, in (0, π]).
        rtol: relative tolerance of the integrator.
        atol: absolute tolerance (nondimensional states: ℓ, rad; energy in H₀²τ).
        n_out: number of output samples, evenly spaced on [0, t_stop].
        max_step_tau: largest step of the integrator (τ); inf for no limit.
        method: "Radau" or "BDF".
    """

    D_min: float = 1e-3
    H_max_mT: float = math.inf
    alpha_limit_rad: float = math.pi
    rtol: float = 1e-8
    atol: float = 1e-10
    n_out: int = 401
    max_step_tau: float = math.inf
    method: str = "Radau"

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


def explicit_field(model: SwimmerModel, path_functions: PathFunctions) -> ca.Function:
    """The tracking feedback (t [τ], Z [nondim]) → H = (H∥, H⊥) [H₀], body frame.

    Solves the paper's 2×2 system by Cramer's rule with the model's F = (F0, F1, F2)
    and its determinant D (the singular shapes are where D = 0).
    """
    t = ca.SX.sym("t")
    Z = ca.SX.sym("Z", model.nx)
    alpha = Z[3:]
    F0, F1, F2 = model.F(alpha)
    D = model.D(alpha)
    v_lab = path_functions.v(t)
    v_body = model.field_to_lab(-Z[2], v_lab)  # r_{−θ} (f′, g′): lab → S1's frame
    b = v_body - F0[0:2]
    H_par = (b[0] * F2[1] - F2[0] * b[1]) / D
    H_perp = (F1[0] * b[1] - F1[1] * b[0]) / D
    return ca.Function("explicit_field", [t, Z], [ca.vertcat(H_par, H_perp)], ["t", "Z"], ["H"])


@dataclass(frozen=True)
class _ClosedLoop:
    """CasADi Functions of the closed loop on the augmented state (Z, energy)."""

    rhs_events: ca.Function
    jac: ca.Function
    H: ca.Function


def _closed_loop(model: SwimmerModel, pf: PathFunctions, alpha_limit: float) -> _ClosedLoop:
    t = ca.SX.sym("t")
    X = ca.SX.sym("X", model.nx + 1)
    Z = X[: model.nx]
    feedback = explicit_field(model, pf)
    H = feedback(t, Z)
    xdot = ca.vertcat(model.dynamics(Z, H), ca.sumsqr(H))
    jac = ca.Function("closed_loop_jac", [t, X], [ca.jacobian(xdot, X)])
    Hf = ca.Function("H", [t, X], [H])
    alpha = Z[3:]
    ev = ca.vertcat(model.D(alpha), ca.norm_2(H), alpha_limit - ca.fabs(alpha))
    rhs_events = ca.Function("closed_loop", [t, X], [xdot, ev])
    return _ClosedLoop(rhs_events, jac, Hf)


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


@dataclass(frozen=True)
class _Run:
    """What the integration found, nondimensional: output times and states, the stop."""

    t: np.ndarray  # (n,) τ
    X: np.ndarray  # (n, nx+1)
    status: str
    t_stop: float
    message: str
    n_rhs: int
    n_jac: int


def _integrate(loop: _ClosedLoop, x0: np.ndarray, T_nd: float, options: ExplicitOptions, H_max_nd: float, nj: int) -> _Run:
    """The closed loop from x0 over [0, T_nd] (τ) with its terminal events (scipy)."""
    # One CasADi call gives Ż and the event values at (t, x); the events are asked at
    # points where Ż was just evaluated, so the last result is kept (local to this call).
    last: dict[str, Any] = {"key": None}

    def evaluate(t: float, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = (t, x.tobytes())
        if last["key"] != key:
            xdot, ev = loop.rhs_events(t, x)
            ev = np.asarray(ev).ravel()
            last["key"] = key
            last["xdot"] = np.asarray(xdot).ravel()
            last["margins"] = np.concatenate([[ev[0] - options.D_min, H_max_nd - ev[1]], ev[2:]])
        return last["xdot"], last["margins"]

    def make_event(k: int):
        def event(t: float, x: np.ndarray) -> float:
            return float(evaluate(t, x)[1][k])

        event.terminal = True
        event.direction = -1.0
        return event

    events = [make_event(k) for k in range(2 + nj)]
    event_name = ["alignment", "field_bound", *(["folding"] * nj)]

    def fun(t: float, x: np.ndarray) -> np.ndarray:
        return evaluate(t, x)[0].copy()

    def jac(t: float, x: np.ndarray) -> np.ndarray:
        return np.array(loop.jac(t, x))

    xdot0, m0 = evaluate(0.0, x0)
    if not np.any(m0 <= 0) and not np.all(np.isfinite(xdot0)):
        raise ValueError(f"the feedback is not finite at the start state Z0 = {x0[:-1].tolist()} (nondimensional)")
    if np.any(m0 <= 0):
        # Already at a stop: no integration (an event is a sign change, not a value).
        k = int(np.argmax(m0 <= 0))
        return _Run(np.array([0.0]), x0[None, :], event_name[k], 0.0, "stop condition holds at t = 0", 0, 0)
    with np.errstate(all="ignore"):
        res = solve_ivp(
            fun,
            (0.0, T_nd),
            x0,
            method=options.method,
            jac=jac,
            events=events,
            rtol=options.rtol,
            atol=options.atol,
            max_step=options.max_step_tau,
            dense_output=True,
        )
    nfev, njev, message = int(res.nfev), int(res.njev), str(res.message)
    if res.status == 1:
        k = next(i for i, te in enumerate(res.t_events) if len(te))
        status = event_name[k]
        t_stop = float(res.t_events[k][0])
        x_stop = np.asarray(res.y_events[k][0], dtype=float)
    elif res.status == 0:
        status, t_stop, x_stop = "completed", float(res.t[-1]), res.y[:, -1]
    else:
        status, t_stop, x_stop = "integrator_failed", float(res.t[-1]), res.y[:, -1]
    if t_stop <= 0.0:
        ts, X = np.array([0.0]), x0[None, :]
    elif res.sol is None:  # no dense output: the two end states only
        ts, X = np.array([0.0, t_stop]), np.vstack([x0, x_stop])
    else:
        ts = np.linspace(0.0, t_stop, options.n_out)
        X = res.sol(ts).T
        X[0], X[-1] = x0, x_stop  # exact end points (the dense output interpolates)
    return _Run(ts, X, status, t_stop, message, nfev, njev)


def _solution(model: SwimmerModel, loop: _ClosedLoop, path: Path, run: _Run, T_s: float, z0: np.ndarray,
              options: ExplicitOptions, wall_s: float) -> Solution:
    """The run in physical units as a Solution, with its statistics."""
    sc = model.params.scales
    ts, X = run.t, run.X
    Hs = np.array(loop.H.map(ts.size)(ts.reshape(1, -1), X.T)).T
    Z_phys = X[:, : model.nx].copy()
    Z_phys[:, :2] *= sc.length_um
    t_phys = ts * sc.time_s
    D = D_along(model, Z_phys)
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
        energy_mT2_s=float(X[-1, -1]) * sc.energy_mT2_s,
        stats={},
    )
    sol.stats.update(
        {
            "t_stop_s": run.t_stop * sc.time_s,
            "t_stop_tau": run.t_stop,
            "T_s": T_s,
            "event": None if run.status in ("completed", "integrator_failed") else run.status,
            "message": run.message,
            "wall_time_s": wall_s,
            "n_rhs": run.n_rhs,
            "n_jac": run.n_jac,
            "integrator": options.method,
            "rtol": options.rtol,
            "atol": options.atol,
            "energy_quadrature": "integrated state",
            "D_stop": float(D[-1]),
            "max_abs_alpha_rad": float(np.max(np.abs(Z_phys[:, 3:]))),
            "theta0_rad": float(z0[2]),
            "path": path.to_dict(),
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
    loop = _closed_loop(model, path.functions(sc), options.alpha_limit_rad)
    x0 = np.append(z0, 0.0)
    wall0 = time.perf_counter()
    run = _integrate(loop, x0, T / sc.time_s, options, options.H_max_mT / sc.field_mT, model.params.n_joints)
    wall = time.perf_counter() - wall0
    return _solution(model, loop, path, run, T, z0, options, wall)


__all__ = ["ExplicitOptions", "explicit_field", "track", "STATUSES", "METHODS"]
