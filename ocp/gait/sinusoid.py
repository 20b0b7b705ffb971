"""The baseline every gait is compared with: the classic actuation of flexible magnetic
swimmers, a static lab-frame field plus a perpendicular sinusoid,

    H_lab(t) = (Bx, By sin(2πt/P)),   Bx = Hmax cos β,  By = Hmax sin β,

so that its peak |H| is exactly Hmax (the same disc bound as the gaits). From rest the swimmer
first turns until its net moment lies roughly along the static field, then swims steadily:
the motion becomes periodic in the lab frame (Δθ = 0 per cycle). :func:`steady_orbit`
finds that orbit by CVODES re-simulation of the continuous field (``models.simulate``),
cycle after cycle until the cycle-end state repeats; :func:`best_sinusoid` searches the
amplitude ratio β and the period P for the largest steady speed.

Energy per cycle, exactly: ∫₀ᴾ (Bx² + By² sin²(2πt/P)) dt = (Bx² + By²/2) P.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from models.frames import rotation
from models.simulate import simulate_nd
from models.swimmer import SwimmerModel
from models.validation import positive_number, real_number
from ocp.interrupts import check_stop

BATCH_CYCLES: int = 40
"""Cycles simulated per CVODES call while looking for the steady orbit."""
MAX_CYCLES: int = 4000
"""Give up (converged = False) after this many cycles."""
STEADY_RTOL: float = 1e-7
"""The orbit is steady when the cycle-end shape and heading repeat to this (rad) and the
per-cycle displacement to this fraction, over the last STEADY_WINDOW cycles."""
STEADY_WINDOW: int = 5
"""Cycles over which steadiness is judged."""
WAVEFORMS: tuple[str, ...] = ("sine", "square")
"""Waveforms of :func:`steady_orbit` (the baseline is the sine)."""
TRANSIENT_RTOL: float = 0.01
"""The transient from rest ends when every later cycle's displacement is within this
fraction of the steady one (the gaits' verification criterion)."""
SEARCH_BETAS_RAD: tuple[float, ...] = (0.9, 1.1, 1.25, 1.35, 1.45, 1.52)
"""Amplitude ratios β = atan(By/Bx) of the coarse search (rad); measured at 50 and 200 mT,
the best lies near 1.3–1.4 rad and the speed falls off on both sides."""
SEARCH_PERIODS_TAU: tuple[float, ...] = (1.0, 2.0, 4.0, 6.0, 8.0, 12.0, 16.0)
"""Periods of the coarse search (τ)."""


def sinusoid_field(Bx: float, By: float, period: float) -> Callable[[ca.SX], ca.SX]:
    """t ↦ (Bx, By sin(2πt/P)) written with CasADi operations (any consistent units)."""
    return lambda t: ca.vertcat(Bx, By * ca.sin(2 * math.pi * t / period))


@dataclass(frozen=True)
class SinusoidOrbit:
    """The steady swimming of one sinusoid (physical units).

    Attributes:
        hmax_mT, beta_rad, period_s: the field (peak |H| = hmax_mT).
        speed_um_per_s: steady mean speed of the tracked point.
        heading_rad: lab direction of travel on the orbit (the static field is along +x).
        theta_cycle_start_rad: S1's heading at the cycle starts (t = kP) on the orbit.
        direction_start_frame_rad: direction of travel in the frame of S1 at a cycle start
            (the gaits' direction_rad).
        energy_mT2_s: energy per cycle (exact).
        transient_cycles: cycles until the per-cycle displacement stays within
            TRANSIENT_RTOL of the steady one (from rest; from the given start otherwise).
        cycles: cycles simulated; converged: whether the orbit was found steady.
        alpha_start_rad: the shape at the cycle starts on the orbit.
        state_nd: the nondimensional state at the last cycle start (for continuation).
    """

    hmax_mT: float
    beta_rad: float
    period_s: float
    speed_um_per_s: float
    heading_rad: float
    theta_cycle_start_rad: float
    direction_start_frame_rad: float
    energy_mT2_s: float
    transient_cycles: int
    cycles: int
    converged: bool
    alpha_start_rad: tuple[float, ...]
    state_nd: tuple[float, ...]
    from_rest: bool
    waveform: str = "sine"

    @property
    def energy_per_distance_mT2_s_per_um(self) -> float:
        """Energy per unit distance (mT²·s/μm)."""
        d = self.speed_um_per_s * self.period_s
        return self.energy_mT2_s / d if d > 0 else math.inf

    @property
    def Bx_mT(self) -> float:
        """Static component (mT)."""
        return self.hmax_mT * math.cos(self.beta_rad)

    @property
    def By_mT(self) -> float:
        """Amplitude of the oscillating component (mT)."""
        return self.hmax_mT * math.sin(self.beta_rad)

    def start_frame_samples(self, n: int, time_s: float, field_mT: float) -> np.ndarray:
        """(n, 2) nondimensional field of one cycle on n equal intervals, each the mean of
        the sinusoid over it (its projection on piecewise-constant fields), written in the
        frame of S1 at the cycle start (r_{−θ} of the lab field)."""
        P = self.period_s / time_s
        bx, by = self.Bx_mT / field_mT, self.By_mT / field_mT
        edges = np.linspace(0.0, P, int(n) + 1)
        if self.waveform == "square":  # the mean of sign(sin) over each interval
            pos = np.clip(np.minimum(edges[1:], P / 2) - edges[:-1], 0.0, None)
            hy = by * (2 * pos - np.diff(edges)) / np.diff(edges)
        else:
            w = 2 * math.pi / P
            hy = by * (np.cos(w * edges[:-1]) - np.cos(w * edges[1:])) / (w * np.diff(edges))
        lab = np.column_stack([np.full(int(n), bx), hy])
        return lab @ rotation(self.theta_cycle_start_rad)  # rows r_{−θ} h = r_θᵀ h

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record."""
        return {
            "field": "H_lab = (Hmax cos(beta), Hmax sin(beta) sin(2 pi t / P))" if self.waveform == "sine"
            else "H_lab = (Hmax cos(beta), Hmax sin(beta) sign(sin(2 pi t / P)))",
            "hmax_mT": self.hmax_mT,
            "beta_rad": self.beta_rad,
            "Bx_mT": self.Bx_mT,
            "By_mT": self.By_mT,
            "period_s": self.period_s,
            "speed_um_per_s": self.speed_um_per_s,
            "heading_rad": self.heading_rad,
            "theta_cycle_start_rad": self.theta_cycle_start_rad,
            "direction_start_frame_rad": self.direction_start_frame_rad,
            "energy_mT2_s": self.energy_mT2_s,
            "energy_per_distance_mT2_s_per_um": self.energy_per_distance_mT2_s_per_um,
            "transient_cycles": self.transient_cycles,
            "transient_s": self.transient_cycles * self.period_s,
            "transient_from_rest": self.from_rest,
            "cycles_simulated": self.cycles,
            "converged": self.converged,
            "alpha_start_rad": list(self.alpha_start_rad),
        }


def steady_orbit(
    model: SwimmerModel,
    hmax_mT: float,
    beta_rad: float,
    period_s: float,
    start_nd: Sequence[float] | None = None,
    waveform: str = "sine",
) -> SinusoidOrbit:
    """The steady orbit of the sinusoid (β, P) under peak |H| = hmax_mT.

    CVODES (``models.simulate.simulate_nd``, the continuous field) from ``start_nd`` (default:
    the rest shape at the origin, θ = 0), BATCH_CYCLES cycles at a time with output at cycle
    ends, until STEADY_WINDOW consecutive cycles repeat (see STEADY_RTOL) or MAX_CYCLES.
    ``waveform="square"`` replaces sin(2πt/P) by its sign: the field then keeps |H| = Hmax and
    flips between (Bx, ±By) every half period (not a baseline: the optimal strokes have this
    bang-bang character, which makes it a good start for them, see :mod:`ocp.gait.solver`).
    """
    if waveform not in WAVEFORMS:
        raise ValueError(f"waveform must be one of {WAVEFORMS}, got {waveform!r}")
    sc = model.params.scales
    hmax = positive_number("hmax_mT", hmax_mT) / sc.field_mT
    beta = real_number("beta_rad", beta_rad)
    P = positive_number("period_s", period_s) / sc.time_s
    bx, by = hmax * math.cos(beta), hmax * math.sin(beta)
    square = waveform == "square"
    fld = sinusoid_field(bx, by, P)
    halves = np.array([[bx, by], [bx, -by]] * BATCH_CYCLES)
    from_rest = start_nd is None
    z = model.rest_state_nd.copy() if start_nd is None else np.asarray(start_nd, dtype=float).copy()
    z[:2] = 0.0
    ends = [z]
    converged = False
    while len(ends) - 1 < MAX_CYCLES:
        check_stop("the search of the sinusoid baseline")
        if square:  # piecewise constant: one output per half period, cycle ends kept
            t = np.arange(2 * BATCH_CYCLES + 1) * (P / 2)
            res = simulate_nd(model, ends[-1], t, halves, frame="lab", kind="pwc")
            Z_ends = res.Z[2::2]
        else:
            t = np.arange(BATCH_CYCLES + 1) * P  # the field is P-periodic: each batch restarts at phase 0
            res = simulate_nd(model, ends[-1], t, fld, frame="lab")
            Z_ends = res.Z[1:]
        check_stop("the search of the sinusoid baseline")  # a failure caused by a stop request is no result
        if not res.success:
            break
        ends.extend(Z_ends)
        if _steady(np.asarray(ends)):
            converged = True
            break
    energy = (1.0 if square else math.cos(beta) ** 2 + 0.5 * math.sin(beta) ** 2) * hmax**2 * P
    return _orbit(model, np.asarray(ends), float(hmax_mT), beta, P, energy, converged, from_rest, waveform)


def _steady(E: np.ndarray) -> bool:
    """The cycle-end states E repeat over the last STEADY_WINDOW cycles (see STEADY_RTOL)."""
    if len(E) <= STEADY_WINDOW + 2:
        return False
    tail = E[-(STEADY_WINDOW + 1) :]
    step = np.linalg.norm(np.diff(tail[:, :2], axis=0), axis=1)
    same_shape = np.max(np.abs(np.diff(tail[:, 2:], axis=0))) <= STEADY_RTOL
    same_step = np.ptp(step) <= STEADY_RTOL * max(np.max(step), 1e-300)
    return bool(same_shape and same_step)


def _orbit(model: SwimmerModel, E: np.ndarray, hmax_mT: float, beta: float, P: float, energy: float, converged: bool,
           from_rest: bool, waveform: str) -> SinusoidOrbit:
    """The orbit record of the cycle-end states E (nondimensional; P in τ, energy in H₀²τ)."""
    sc = model.params.scales
    dp = np.diff(E[:, :2], axis=0)
    step = np.linalg.norm(dp, axis=1)
    v = float(step[-1]) / P
    last = dp[-1]
    heading = math.atan2(last[1], last[0])
    theta0 = float(E[-2, 2])
    dev = np.linalg.norm(dp - last, axis=1) / max(float(step[-1]), 1e-300)
    bad = np.nonzero(dev > TRANSIENT_RTOL)[0]
    transient = 0 if bad.size == 0 else int(bad[-1]) + 1
    return SinusoidOrbit(
        hmax_mT=hmax_mT,
        beta_rad=beta,
        period_s=P * sc.time_s,
        speed_um_per_s=v * sc.velocity_um_per_s,
        heading_rad=heading,
        theta_cycle_start_rad=theta0,
        direction_start_frame_rad=math.atan2(math.sin(heading - theta0), math.cos(heading - theta0)),
        energy_mT2_s=energy * sc.energy_mT2_s,
        transient_cycles=transient,
        cycles=len(E) - 1,
        converged=converged,
        alpha_start_rad=tuple(float(a) for a in E[-2, 3:]),
        state_nd=tuple(float(a) for a in E[-1]),
        from_rest=from_rest,
        waveform=waveform,
    )


@dataclass(frozen=True)
class SinusoidSearch:
    """The small search of :func:`best_sinusoid`: the best orbit (re-run from rest, so its
    transient is the one from rest) and every (β, P) tried, with its steady speed."""

    best: SinusoidOrbit
    table: tuple[dict[str, float], ...]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record."""
        return {"best": self.best.to_dict(), "search": list(self.table)}


def best_sinusoid(
    model: SwimmerModel,
    hmax_mT: float,
    betas_rad: Sequence[float] = SEARCH_BETAS_RAD,
    periods_tau: Sequence[float] = SEARCH_PERIODS_TAU,
    refine: bool = True,
    progress: Callable[[str], None] | None = None,
) -> SinusoidSearch:
    """The largest steady speed over the grid β × P, then (``refine``) over a 3 × 3 grid of
    half the spacing around the best; each orbit continues from the previous one's state
    (the orbits change little between neighbours), the best is re-run from rest."""
    tau = model.params.scales.time_s
    rows: list[dict[str, float]] = []
    orbits: dict[tuple[float, float], SinusoidOrbit] = {}

    def run(points: Sequence[tuple[float, float]]) -> None:
        state = None
        for beta, P in points:
            if (beta, P) in orbits:
                continue
            o = steady_orbit(model, hmax_mT, beta, P * tau, start_nd=state)
            orbits[(beta, P)] = o
            state = o.state_nd if o.converged else None
            rows.append({"beta_rad": beta, "period_tau": P, "speed_um_per_s": o.speed_um_per_s,
                         "energy_per_distance_mT2_s_per_um": o.energy_per_distance_mT2_s_per_um, "converged": o.converged})
            if progress is not None:
                progress(f"sinusoid beta={beta:.3f} P={P:.3g} tau: {o.speed_um_per_s:.4g} um/s")

    betas, periods = sorted(float(b) for b in betas_rad), sorted(float(p) for p in periods_tau)
    run([(b, p) for b in betas for p in periods])
    (b0, p0), _ = max(orbits.items(), key=lambda kv: kv[1].speed_um_per_s if kv[1].converged else -1.0)
    if refine:
        db = _half_spacing(betas, b0)
        dp = _half_spacing(periods, p0)
        run([(b0 + i * db, p0 + j * dp) for i in (-1, 0, 1) for j in (-1, 0, 1) if p0 + j * dp > 0 and 0 < b0 + i * db <= math.pi / 2])
        (b0, p0), _ = max(orbits.items(), key=lambda kv: kv[1].speed_um_per_s if kv[1].converged else -1.0)
    best = steady_orbit(model, hmax_mT, b0, p0 * tau)
    return SinusoidSearch(best=best, table=tuple(rows))


def _half_spacing(values: Sequence[float], at: float) -> float:
    """Half the distance from ``at`` to its nearest neighbour in ``values``."""
    others = [abs(v - at) for v in values if v != at]
    return 0.5 * min(others) if others else 0.1 * abs(at)


__all__ = ["SinusoidOrbit", "SinusoidSearch", "best_sinusoid", "steady_orbit", "sinusoid_field"]
