"""Adaptive integration of the swimmer under a given field (CasADi CVODES).

The field can be a function of time (built from CasADi operations, so that it can be
traced symbolically), or samples on the output grid, piecewise constant (the row at
t_k is applied on [t_k, t_{k+1})) or piecewise linear. It is given in S1's frame
("body": H∥, H⊥) or in the lab frame ("lab": Hx, Hy). All inputs and outputs of
:func:`simulate` are physical (s, μm, rad, mT); :func:`simulate_nd` is the same in
nondimensional units for ``ocp``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import casadi as ca
import numpy as np

from models.params import SwimmerParams
from models.swimmer import SwimmerModel, as_model

Frame = Literal["body", "lab"]
FieldKind = Literal["pwc", "pwl"]

DEFAULT_RTOL: float = 1e-10
"""Relative tolerance of CVODES."""
DEFAULT_ATOL: float = 1e-12
"""Absolute tolerance of CVODES (nondimensional states: ℓ and rad)."""
MAX_NUM_STEPS: int = 200_000
"""CVODES steps allowed between two output times."""


@dataclass(frozen=True)
class SimulationResult:
    """A simulated trajectory.

    Attributes:
        t: output times (s for :func:`simulate`, τ for :func:`simulate_nd`).
        Z: states at ``t``, shape (len(t), n+2); rows after a failure are NaN.
        success: True when the whole grid was integrated.
        status: "completed" or "integrator_failed".
        message: the integrator's message on failure, "" otherwise.
        t_fail: the last time reached on failure (same unit as ``t``), else None.
    """

    t: np.ndarray
    Z: np.ndarray
    success: bool
    status: str
    message: str = ""
    t_fail: float | None = None


def time_grid(t: np.ndarray) -> np.ndarray:
    """``t`` as a flat float array of at least 2 finite, strictly increasing times, or a
    ValueError naming the first bad pair."""
    grid = np.asarray(t, dtype=float).ravel()
    if grid.size < 2:
        raise ValueError(f"t must have at least 2 times, got {grid.size}")
    if not np.all(np.isfinite(grid)):
        raise ValueError(f"t must be finite, got {grid}")
    if np.any(np.diff(grid) <= 0):
        k = int(np.argmax(np.diff(grid) <= 0))
        raise ValueError(f"t must be strictly increasing; t[{k}]={grid[k]} >= t[{k + 1}]={grid[k + 1]}")
    return grid


def field_samples(H: np.ndarray, n_times: int, kind: FieldKind) -> np.ndarray:
    """Field rows (K, 2) checked for a grid of ``n_times`` times: K = n_times − 1 for "pwc"
    (a last row given at the final time is dropped), n_times for "pwl"; a ValueError
    names a bad shape or a non-finite entry."""
    arr = np.asarray(H, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"field samples must have shape (K, 2), got {arr.shape}")
    need = n_times - 1 if kind == "pwc" else n_times
    if kind == "pwc" and arr.shape[0] == n_times:
        arr = arr[:-1]  # the last row would apply after the final time
    if arr.shape[0] != need:
        raise ValueError(f"{kind} field needs {need} samples for {n_times} times, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("field samples contain NaN or inf")
    return arr


def ode_function(model: SwimmerModel, frame: Frame = "body", field_fn: Callable | None = None) -> ca.Function:
    """The simulator's right-hand side (t, Z, u) → Ż, nondimensional.

    Without ``field_fn`` the field is H = u[0:2] + t·u[2:4] (piecewise constant or
    linear samples through u); with it, H = field_fn(t) and u is unused.
    """
    Z = ca.SX.sym("Z", model.nx)
    t = ca.SX.sym("t")
    u = ca.SX.sym("u", 4)
    H = u[0:2] + t * u[2:4] if field_fn is None else field_fn(t)
    dyn = model.dynamics if frame == "body" else model.dynamics_lab
    return ca.Function("ode", [t, Z, u], [dyn(Z, H)], ["t", "Z", "u"], ["Zdot"])


def _interval_integrator(
    model: SwimmerModel, frame: Frame, field_fn: Callable | None, rtol: float, atol: float
) -> ca.Function:
    """CVODES over one output interval, rescaled to s ∈ [0, 1].

    Parameters p = (t_k, h_k, u): the interval's start, its length and the field
    samples of :func:`ode_function`. One call per interval, chained with ``mapaccum``,
    restarts the integrator at every field discontinuity (a single multi-output
    CVODES call across piecewise-constant inputs fails at tight tolerances).
    """
    Z = ca.SX.sym("Z", model.nx)
    s = ca.SX.sym("s")
    p = ca.SX.sym("p", 6)
    ode = ode_function(model, frame, field_fn)
    t = p[0] + s * p[1]
    dae = {"x": Z, "t": s, "p": p, "ode": p[1] * ode(t, Z, p[2:6])}
    opts = {"abstol": atol, "reltol": rtol, "max_num_steps": MAX_NUM_STEPS}
    return ca.integrator("sim", "cvodes", dae, 0.0, 1.0, opts)


RUN_FRACTION_DIGITS: int = 13
"""Output times inside a run of one field, as fractions of the run, are rounded to this many
digits to share one integrator between runs of the same pattern (a control interval's
elements and collocation points repeat from interval to interval)."""


def _constant_runs(H: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs [a, b) of consecutive identical rows of H (piecewise-constant samples)."""
    change = np.nonzero(np.any(H[1:] != H[:-1], axis=1))[0] + 1
    edges = np.concatenate([[0], change, [H.shape[0]]])
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]


def _integrate_runs(model: SwimmerModel, frame: Frame, z0: np.ndarray, grid: np.ndarray, H: np.ndarray,
                    runs: list[tuple[int, int]], rtol: float, atol: float) -> np.ndarray:
    """The states at grid[1:] under piecewise-constant H, one CVODES call per run of one
    field with the run's times as output times (restarted only where the field jumps:
    2.5x less time than a restart at every output time for a collocation plan's
    re-simulation, the same trajectory to the integration tolerance). RuntimeError when
    the integrator fails."""
    Z = ca.SX.sym("Z", model.nx)
    s = ca.SX.sym("s")
    p = ca.SX.sym("p", 4)
    dyn = model.dynamics if frame == "body" else model.dynamics_lab
    dae = {"x": Z, "t": s, "p": p, "ode": p[1] * dyn(Z, p[2:4])}
    opts = {"abstol": atol, "reltol": rtol, "max_num_steps": MAX_NUM_STEPS}
    integrators: dict[tuple[float, ...], ca.Function] = {}
    out = np.empty((grid.size - 1, model.nx))
    z = z0
    for a, b in runs:
        t0, length = grid[a], grid[b] - grid[a]
        fr = np.round((grid[a + 1 : b + 1] - t0) / length, RUN_FRACTION_DIGITS)
        fr[-1] = 1.0
        key = tuple(fr.tolist())
        if key not in integrators:
            integrators[key] = ca.integrator("run", "cvodes", dae, 0.0, list(key), opts)
        res = np.array(integrators[key](x0=z, p=[t0, length, H[a, 0], H[a, 1]])["xf"]).T
        out[a:b] = res
        z = res[-1]
    return out


def simulate_nd(
    model: SwimmerModel,
    Z0: np.ndarray,
    t: np.ndarray,
    field: Callable | np.ndarray,
    *,
    frame: Frame = "body",
    kind: FieldKind = "pwc",
    rtol: float = DEFAULT_RTOL,
    atol: float = DEFAULT_ATOL,
) -> SimulationResult:
    """Integrate the nondimensional swimmer (t in τ, Z in ℓ and rad, H in H₀).

    ``field`` is either a callable t ↦ 2-vector written with CasADi operations
    (t in τ), or samples (see module doc). Integrator failure is reported in the
    result, with the trajectory up to the last output time reached.
    """
    if frame not in ("body", "lab"):
        raise ValueError(f"frame must be 'body' or 'lab', got {frame!r}")
    if kind not in ("pwc", "pwl"):
        raise ValueError(f"kind must be 'pwc' or 'pwl', got {kind!r}")
    grid = time_grid(t)
    z0 = np.asarray(Z0, dtype=float).ravel()
    if z0.shape != (model.nx,):
        raise ValueError(f"Z0 must have {model.nx} entries, got {z0.shape[0]}")
    if not np.all(np.isfinite(z0)):
        raise ValueError(f"Z0 must be finite, got {z0}")
    K = grid.size - 1
    h = np.diff(grid)
    if callable(field):
        field_fn = _checked_field_fn(field)
        U = np.zeros((K, 4))
    else:
        field_fn = None
        H = field_samples(field, grid.size, kind)
        if kind == "pwc":
            U = np.hstack([H, np.zeros_like(H)])
        else:
            slope = np.diff(H, axis=0) / h[:, None]
            U = np.hstack([H[:-1] - grid[:-1, None] * slope, slope])
    P = np.column_stack([grid[:-1], h, U])
    out = np.full((grid.size, model.nx), np.nan)
    out[0] = z0
    if field_fn is None and kind == "pwc":
        runs = _constant_runs(H)
        if len(runs) < K:  # output times inside runs of one field: one CVODES call per run
            try:
                out[1:] = _integrate_runs(model, frame, z0, grid, H, runs, rtol, atol)
                return SimulationResult(grid, out, True, "completed")
            except RuntimeError:
                pass  # the restart at every output time below says where it fails
    F = _interval_integrator(model, frame, field_fn, rtol, atol)
    try:
        out[1:] = np.array(F.mapaccum(K)(x0=z0, p=P.T)["xf"]).T
        return SimulationResult(grid, out, True, "completed")
    except RuntimeError as err:
        text = str(err).strip()
        message = text.splitlines()[-1] if text else "integrator failed"
    # Failure: step through the grid to keep what was computed.
    z = z0
    for k in range(K):
        try:
            z = np.array(F(x0=z, p=P[k])["xf"]).ravel()
        except RuntimeError:
            return SimulationResult(grid, out, False, "integrator_failed", message, float(grid[k]))
        out[k + 1] = z
    # Every interval went through when restarted one by one: a complete trajectory.
    return SimulationResult(grid, out, True, "completed", f"completed interval by interval after: {message}")


def simulate_steps(
    model: SwimmerModel,
    Z_starts: np.ndarray,
    t_starts: np.ndarray,
    h: np.ndarray | float,
    H: np.ndarray,
    *,
    frame: Frame = "body",
    rtol: float = DEFAULT_RTOL,
    atol: float = DEFAULT_ATOL,
) -> np.ndarray:
    """Independent steps, nondimensional: from each state Z_starts[k] at t_starts[k] (τ),
    integrate over h[k] (τ) under the constant field H[k] (H₀), all in one mapped CVODES
    call; the end states (K, n+2), NaN rows where the integrator failed.

    One-step checks of a plan use it: each step starts from the plan's own state, so the
    steps' errors are local, not accumulated."""
    Zs = np.atleast_2d(np.asarray(Z_starts, dtype=float))
    K = Zs.shape[0]
    if Zs.shape[1] != model.nx:
        raise ValueError(f"Z_starts must have {model.nx} columns, got {Zs.shape}")
    t0 = np.asarray(t_starts, dtype=float).ravel()
    hk = np.broadcast_to(np.asarray(h, dtype=float), (K,)).astype(float)
    Hk = np.asarray(H, dtype=float).reshape(K, 2)
    for name, arr in (("Z_starts", Zs), ("t_starts", t0), ("h", hk), ("H", Hk)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be finite")
    if t0.size != K or np.any(hk <= 0):
        raise ValueError(f"t_starts must have {K} entries and h must be positive")
    F = _interval_integrator(model, frame, None, rtol, atol)
    P = np.column_stack([t0, hk, Hk, np.zeros((K, 2))])
    try:
        return np.array(F.map(K)(x0=Zs.T, p=P.T)["xf"]).T
    except RuntimeError:
        out = np.full((K, model.nx), np.nan)
        for k in range(K):
            try:
                out[k] = np.array(F(x0=Zs[k], p=P[k])["xf"]).ravel()
            except RuntimeError:
                pass
        return out


def _checked_field_fn(field: Callable) -> Callable:
    t = ca.SX.sym("t")
    try:
        H = ca.vertcat(*field(t)) if isinstance(field(t), (list, tuple)) else field(t)
    except Exception as err:  # the user's callable, not ours
        raise ValueError(
            f"field callable must accept a CasADi symbol and use CasADi operations "
            f"(casadi.sin, not numpy.sin): {err}"
        ) from None
    if H.shape != (2, 1):
        raise ValueError(f"field callable must return 2 components, got shape {H.shape}")
    return ca.Function("field", [t], [H])


def simulate(
    params: SwimmerParams | SwimmerModel,
    Z0: np.ndarray,
    t: np.ndarray,
    field: Callable | np.ndarray,
    *,
    frame: Frame = "body",
    kind: FieldKind = "pwc",
    rtol: float = DEFAULT_RTOL,
    atol: float = DEFAULT_ATOL,
) -> SimulationResult:
    """Integrate the swimmer in physical units.

    Args:
        params: the swimmer (or its already built model).
        Z0: initial state (x μm, y μm, θ rad, α rad …).
        t: output times in s, strictly increasing.
        field: mT; a callable of t in s built from CasADi operations, or samples
            of shape (len(t)−1 or len(t), 2) for "pwc", (len(t), 2) for "pwl".
        frame: "body" (H∥, H⊥ in S1's frame) or "lab" (Hx, Hy).
        kind: "pwc" (piecewise constant) or "pwl" (piecewise linear) samples.

    Returns:
        SimulationResult with t in s and Z in μm and rad.
    """
    model = as_model(params, "params")
    sc = model.params.scales
    z0 = np.asarray(Z0, dtype=float).ravel().copy()
    if z0.shape == (model.nx,):
        z0[:2] /= sc.length_um
    grid = time_grid(t) / sc.time_s
    if callable(field):
        user = field

        def field_nd(tn: ca.SX) -> ca.SX:
            h = user(tn * sc.time_s)
            h = ca.vertcat(*h) if isinstance(h, (list, tuple)) else h
            return h / sc.field_mT

        fld: Callable | np.ndarray = field_nd
    else:
        fld = np.asarray(field, dtype=float) / sc.field_mT
    res = simulate_nd(model, z0, grid, fld, frame=frame, kind=kind, rtol=rtol, atol=atol)
    Z = res.Z.copy()
    Z[:, :2] *= sc.length_um
    t_fail = None if res.t_fail is None else res.t_fail * sc.time_s
    return SimulationResult(res.t * sc.time_s, Z, res.success, res.status, res.message, t_fail)


def elastic_energy_nd(params: SwimmerParams, alpha: np.ndarray) -> np.ndarray:
    """½ Σ κ_j (α_j − α_j^rest)² in κ₁·rad² (nondimensional), per row of ``alpha``."""
    a = np.atleast_2d(alpha)
    k = np.asarray(params.stiffness_nd)
    rest = np.asarray(params.rest_angles_rad)
    return 0.5 * np.sum(k * (a - rest) ** 2, axis=1)


__all__ = [
    "SimulationResult",
    "elastic_energy_nd",
    "field_samples",
    "ode_function",
    "simulate",
    "simulate_nd",
    "simulate_steps",
    "time_grid",
]
