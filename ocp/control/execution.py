"""One execution of a plan on a swimmer that is not the nominal one.

:func:`execute` plays a controller (open loop or TVLQR from :mod:`ocp.control.tvlqr`, MPC
from :mod:`ocp.control.mpc`) against a *true* swimmer (:mod:`ocp.control.truth`: perturbed
parameters, Brownian motion):

* **Initial state error.** The tracked point starts ``initial_position_um`` away from the
  plan's start in a uniformly random direction; θ and the shape angles get Gaussian errors
  of standard deviation ``initial_angle_rad``.
* **Measurements.** (x, y, θ, α…) at every feedback time t_k with Gaussian noise
  (``noise_position_um``, ``noise_angle_rad``); the controller sees only those.
* **Stepping.** Each feedback interval is cut into n equal steps of at most
  ``max_step_tau`` (:func:`ocp.control.truth.true_swimmer`), one CasADi call per interval; a
  stop request is honoured between two intervals.

Everything is seeded: draw ``seed`` spawns four independent streams (parameters, initial
error, measurements, thermal noise) from ``numpy.random.SeedSequence(seed)``, so the same
seed gives the same swimmer, start and noise under every controller (paired comparisons).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from models.frames import body_to_lab
from models.params import SwimmerParams
from models.validation import nonnegative_number, positive_number
from ocp.control.plan import FeedbackGrid
from ocp.control.truth import DEFAULT_MAX_STEP_TAU, DEFAULT_TEMPERATURE_K, TrueSwimmer, perturbed_params, true_swimmer
from ocp.interrupts import check_stop
from ocp.paths import Path

DEFAULT_MISMATCH_PCT: float = 10.0
"""Half-width X of the uniform parameter error (%)."""
DEFAULT_INITIAL_POSITION_UM: float = 0.1
"""Distance of the true start from the plan's start (μm)."""
DEFAULT_INITIAL_ANGLE_RAD: float = 0.02
"""Standard deviation of the initial θ and shape errors (rad)."""
DEFAULT_NOISE_POSITION_UM: float = 0.05
"""Standard deviation of the measured x and y (μm): sub-pixel centroiding of a 10 μm body."""
DEFAULT_NOISE_ANGLE_RAD: float = 0.01
"""Standard deviation of the measured angles (rad): ~√2 σ_xy / ℓ for segment end points."""
STREAMS: tuple[str, ...] = ("params", "initial", "measurement", "thermal")
"""The independent random streams of one draw, in spawn order."""


# ---- one execution ------------------------------------------------------------------------
@dataclass(frozen=True)
class ExecutionSettings:
    """What differs between the plan and the world (physical units; see module doc).

    Attributes:
        mismatch_pct: X, the half-width of the parameter errors (%).
        initial_position_um: distance of the true start from the plan's (μm).
        initial_angle_rad: σ of the initial θ and shape errors (rad).
        noise_position_um: σ of the measured x, y (μm).
        noise_angle_rad: σ of the measured angles (rad).
        temperature_K: fluid temperature (K); 0 switches Brownian motion off.
        max_step_tau: largest integration step (τ).
    """

    mismatch_pct: float = DEFAULT_MISMATCH_PCT
    initial_position_um: float = DEFAULT_INITIAL_POSITION_UM
    initial_angle_rad: float = DEFAULT_INITIAL_ANGLE_RAD
    noise_position_um: float = DEFAULT_NOISE_POSITION_UM
    noise_angle_rad: float = DEFAULT_NOISE_ANGLE_RAD
    temperature_K: float = DEFAULT_TEMPERATURE_K
    max_step_tau: float = DEFAULT_MAX_STEP_TAU

    def __post_init__(self) -> None:
        for name in ("mismatch_pct", "initial_position_um", "initial_angle_rad", "noise_position_um", "noise_angle_rad", "temperature_K"):
            object.__setattr__(self, name, nonnegative_number(name, getattr(self, name)))
        if self.mismatch_pct >= 100:
            raise ValueError(f"mismatch_pct must be below 100, got {self.mismatch_pct!r}")
        object.__setattr__(self, "max_step_tau", positive_number("max_step_tau", self.max_step_tau))

    @classmethod
    def ideal(cls) -> "ExecutionSettings":
        """No model error, no initial error, no measurement noise, no Brownian motion."""
        return cls(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def to_dict(self) -> dict[str, float]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


class Controller(Protocol):
    """What :func:`execute` needs of a controller (:mod:`ocp.control.tvlqr`,
    :mod:`ocp.control.mpc`); an optional attribute ``frame`` ("lab", the default, or "body")
    says how its field is applied."""

    name: str

    def command(self, k: int, Z_meas: np.ndarray) -> tuple[np.ndarray, bool]:
        """Body-frame field (mT) of the current reference on interval k; saturated?"""

    def theta_ref(self, t_clock_s: np.ndarray) -> np.ndarray:
        """The current reference's heading (rad) at execution-clock times (s)."""


@dataclass(frozen=True)
class Execution:
    """One executed run (physical units).

    Attributes:
        method: the controller's name.
        seed: the draw.
        params: the true swimmer.
        status: "completed", "diverged" (non-finite state) or "folded" (|α_i| ≥ π).
        t_s: (M,) times of the true trajectory (every integration step).
        Z: (M, n+2) true states.
        t_meas_s: (K,) measurement times; Z_meas: (K, n+2) measured states.
        H_mT: (K, 2) applied field in the reference's body frame (its magnitude is the
            applied |H|); saturated: (K,) whether the bound cut it.
        energy_mT2_s: ∫|H|² dt of the applied field.
        wall_s, cpu_s: time of the run.
        extra: controller-specific records (MPC re-plans).
    """

    method: str
    seed: int
    params: SwimmerParams
    status: str
    t_s: np.ndarray
    Z: np.ndarray
    t_meas_s: np.ndarray
    Z_meas: np.ndarray
    H_mT: np.ndarray
    saturated: np.ndarray
    energy_mT2_s: float
    wall_s: float
    cpu_s: float
    extra: dict[str, Any] = field(default_factory=dict)

    def tracking_error_um(self, path: Path) -> np.ndarray:
        """|p − p_ref(t)| (μm) at every time of the true trajectory."""
        return np.linalg.norm(self.Z[:, :2] - path.sample(self.t_s), axis=1)


def draw_streams(seed: int) -> dict[str, np.random.Generator]:
    """The independent generators of one draw (:data:`STREAMS`)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    children = np.random.SeedSequence(int(seed)).spawn(len(STREAMS))
    return {name: np.random.default_rng(c) for name, c in zip(STREAMS, children)}


def steps_per_interval(grid: FeedbackGrid, params: SwimmerParams, max_step_tau: float) -> int:
    """n: equal steps of at most ``max_step_tau`` in the longest feedback interval."""
    h = float(np.max(np.diff(grid.t_s))) / params.scales.time_s
    return max(1, int(math.ceil(h / max_step_tau - 1e-9)))


def true_start(Z_plan0: np.ndarray, settings: ExecutionSettings, rng: np.random.Generator) -> np.ndarray:
    """The true start (μm, rad): ``initial_position_um`` from the plan's start in a uniformly
    random direction, θ and the shape off by N(0, ``initial_angle_rad``²)."""
    z = np.asarray(Z_plan0, dtype=float).copy()
    phi = rng.uniform(0.0, 2.0 * math.pi)
    z[:2] += settings.initial_position_um * np.array([math.cos(phi), math.sin(phi)])
    z[2:] += settings.initial_angle_rad * rng.standard_normal(z.size - 2)
    return z


def field_stages(controller: Controller, frame: str, H_mT: np.ndarray, ts: np.ndarray, field_mT: float) -> np.ndarray:
    """The RK4 stages (6, n) of a body-frame field H (mT) held on one interval: at each step's
    start, middle and end ``ts`` (2n+1 times, s), in units of H₀ = ``field_mT``, turned with
    the reference heading (``frame`` "lab": the coils) or as it is ("body")."""
    hb = np.asarray(H_mT, dtype=float) / field_mT
    if frame == "lab":
        Hl = body_to_lab(hb, controller.theta_ref(ts)).T
    else:
        Hl = np.repeat(hb[:, None], ts.size, axis=1)
    return np.vstack([Hl[:, 0:-1:2], Hl[:, 1::2], Hl[:, 2::2]])


def execute(
    grid: FeedbackGrid,
    nominal: SwimmerParams,
    controller: Controller,
    settings: ExecutionSettings = ExecutionSettings(),
    seed: int = 0,
    *,
    swimmer: TrueSwimmer | None = None,
) -> Execution:
    """Run ``controller`` on a true swimmer drawn from ``seed`` along ``grid`` (the nominal
    plan's feedback grid: its times, its start state). ``swimmer`` overrides the drawn true
    swimmer (it must use ``nominal``'s units and the grid's step count)."""
    if not isinstance(settings, ExecutionSettings):
        raise ValueError(f"settings must be an ExecutionSettings, got {type(settings).__name__}")
    wall0, cpu0 = time.perf_counter(), time.process_time()
    rng = draw_streams(seed)
    sc = nominal.scales
    nx = nominal.n_states
    n = steps_per_interval(grid, nominal, settings.max_step_tau)
    true_params = perturbed_params(nominal, rng["params"], settings.mismatch_pct)
    frame = getattr(controller, "frame", "lab")
    if swimmer is None:
        swimmer = true_swimmer(true_params, nominal, n, settings.temperature_K, frame)
    elif swimmer.n_steps != n or swimmer.frame != frame:
        raise ValueError(f"swimmer: {swimmer.n_steps} steps per interval in frame {swimmer.frame!r}, the run needs {n} in {frame!r}")
    z = true_start(grid.Z[0], settings, rng["initial"])
    sigma = np.full(nx, settings.noise_angle_rad)
    sigma[:2] = settings.noise_position_um
    K = grid.n
    times, states = [grid.t_s[:1]], [z[None, :]]
    Zm = np.empty((K, nx))
    H = np.full((K, 2), np.nan)
    sat = np.zeros(K, dtype=bool)
    status = "completed"
    frac = np.arange(2 * n + 1) / (2 * n)
    for k in range(K):
        check_stop("an execution")
        Zm[k] = z + sigma * rng["measurement"].standard_normal(nx)
        H[k], sat[k] = controller.command(k, Zm[k])
        t0, t1 = grid.t_s[k], grid.t_s[k + 1]
        ts = t0 + frac * (t1 - t0)
        stages = field_stages(controller, frame, H[k], ts, sc.field_mT)
        xi = rng["thermal"].standard_normal((nx, n)) if swimmer.thermal > 0 else np.zeros((nx, n))
        znd = z.copy()
        znd[:2] /= sc.length_um
        out = np.array(swimmer.interval(znd, stages, xi, (t1 - t0) / sc.time_s / n)).T
        out[:, :2] *= sc.length_um
        times.append(ts[2::2])
        states.append(out)
        z = out[-1].copy()
        if not np.all(np.isfinite(out)):
            status = "diverged"
            break
        if np.any(np.abs(out[:, 3:]) >= math.pi):
            status = "folded"
            break
    last = k + 1
    Hk = H[:last]
    records = getattr(controller, "records", None)
    return Execution(
        method=getattr(controller, "name", type(controller).__name__),
        seed=int(seed),
        params=true_params,
        status=status,
        t_s=np.concatenate(times),
        Z=np.concatenate(states),
        t_meas_s=grid.t_s[:last].copy(),
        Z_meas=Zm[:last],
        H_mT=Hk,
        saturated=sat[:last],
        energy_mT2_s=float(np.sum(np.sum(Hk**2, axis=1) * np.diff(grid.t_s)[:last])),
        wall_s=time.perf_counter() - wall0,
        cpu_s=time.process_time() - cpu0,
        extra={} if records is None else {"replans": list(records)},
    )


__all__ = [
    "Controller",
    "Execution",
    "ExecutionSettings",
    "draw_streams",
    "execute",
    "field_stages",
    "steps_per_interval",
    "true_start",
]
