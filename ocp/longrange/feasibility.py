"""Is a long move possible? The speed the path needs against what the strokes allow.

Checked before any optimisation, so that an impossible move fails in seconds with numbers:

1. **Strokes that respect the bound.** The speed available under a bound Hmax is the speed
   of the fastest *verified straight* stroke whose largest field is within Hmax: a gait of
   a library (:class:`Stroke`, :func:`straight_strokes`), verified by re-simulation, whose
   problem asked no turn. A stroke optimised under a larger bound and scaled down to a
   smaller one is neither optimal nor verified there (the swimmer's speed is not linear in
   the field: the fastest straight gait makes 1601 um/s at 50 mT and 20 659 at 200 mT), so a
   stroke family is used only under the bound of the library it was built from: a smaller
   bound is refused, and so is, in mode "fixed_T", a path whose mean speed exceeds the
   fastest verified straight stroke under the bound (when the strokes at hand include one). The message names the speed needed, the
   speed available, the horizon T and the bound Hmax that would do (from the libraries at
   hand, else an estimate) and, when no library exists for the bound, the command that
   builds one.
2. **Strokes that fit the tube** (:class:`Pace`): the family's cycles whose band (the
   stroke's wiggle) fits the plan's tube (1 − margin)·ε, on a grid of (amplitude, steer); a
   path that needs more distance per cycle than the farthest of them is refused with the
   speeds and what would do (:func:`tube_infeasible`).

Physical units in the messages and figures (μm, s, mT); ℓ per cycle inside :class:`Pace`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ocp.longrange.family import OUTPUTS, GaitFamily

STRAIGHT_TURN_RAD: float = 1e-4
"""A gait without a problem record counts as straight when it turns less than this per cycle
(rad): the straight gaits of the libraries turn 1e-7 to 2e-5 rad per cycle (Ipopt's and the
re-simulation's tolerance on Δθ = 0), the gentlest turning ones (radius 5 ℓ) 4e-3 rad."""
BOUND_RTOL: float = 1e-9
"""Relative slack on a field bound (mT): an optimal stroke saturates its bound to Ipopt's
tolerance (max|H| = 49.99999997 mT under 50 mT)."""
SPEED_EXPONENT: float = 2.0
"""The estimate of the bound a speed needs assumes the speed grows like Hmax to this power
(the sinusoid does over 25–200 mT; the optimal gaits slightly slower, so the estimate is a
lower bound)."""
STRAIGHT_AMPLITUDES: int = 41
"""Amplitudes searched for the straight cycles of the tube check."""
GUESS_MARGIN: float = 1.05
"""The guess of the amplitude covers this many times the distance per cycle needed."""

Build = Callable[[float], str]
"""The command that builds a gait library for a bound (mT), as text."""


class LongRangeInfeasible(ValueError):
    """The move cannot be done under the bound and tube asked for; the message names the
    mean speed the path needs, the fastest the strokes allow and what would do."""

    def __init__(self, message: str, figures: dict[str, Any]) -> None:
        super().__init__(message)
        self.figures = figures


@dataclass(frozen=True)
class Stroke:
    """A verified straight stroke of a gait library (physical units).

    Attributes:
        library: the library's name (its folder, e.g. ``steering_50mT``).
        gait: the gait's name.
        hmax_mT: the bound the library was built under (mT).
        max_field_mT: the stroke's largest field (mT).
        speed_um_per_s: its mean speed (μm/s).
        period_s: its period (s).
    """

    library: str
    gait: str
    hmax_mT: float
    max_field_mT: float
    speed_um_per_s: float
    period_s: float

    def within(self, hmax_mT: float) -> bool:
        """Its field respects the bound ``hmax_mT`` (to BOUND_RTOL)."""
        return self.max_field_mT <= hmax_mT * (1.0 + BOUND_RTOL)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {"library": self.library, "gait": self.gait, "hmax_mT": self.hmax_mT, "max_field_mT": self.max_field_mT,
                "speed_um_per_s": self.speed_um_per_s, "period_s": self.period_s}


def is_straight(gait: Any) -> bool:
    """The gait's problem asked no turn (Δθ = 0), or, without a problem record, it turns
    less than STRAIGHT_TURN_RAD per cycle."""
    problem = getattr(gait, "problem", None) or {}
    asked = problem.get("turn_rad") if isinstance(problem, dict) else None
    if asked is not None:
        return float(asked) == 0.0
    return abs(float(gait.turn_rad)) <= STRAIGHT_TURN_RAD


def straight_strokes(library: Any, name: str) -> list[Stroke]:
    """The verified straight gaits of ``library`` (an ``ocp.gait.GaitLibrary``: ``hmax_mT``
    and ``gaits`` with ``verified``, ``speed_um_per_s``, ``max_field_mT``, ``period_s``),
    named ``name``, fastest first."""
    out = [Stroke(name, g.name, float(library.hmax_mT), float(g.max_field_mT), float(g.speed_um_per_s), float(g.period_s))
           for g in library.gaits if getattr(g, "verified", False) and is_straight(g)]
    return sorted(out, key=lambda s: -s.speed_um_per_s)


def fastest_within(strokes: Iterable[Stroke], hmax_mT: float) -> Stroke | None:
    """The fastest of ``strokes`` whose field respects ``hmax_mT`` (None when none does)."""
    ok = [s for s in strokes if s.within(hmax_mT)]
    return max(ok, key=lambda s: s.speed_um_per_s) if ok else None


def family_stroke(family: GaitFamily) -> Stroke | None:
    """The family's straight cycle at full amplitude as a Stroke (interpolated between nodes
    measured by CVODES, not a verified gait: used only to estimate the bound a speed needs)."""
    s = family.straight_steer(1.0)
    if s is None:
        return None
    sc = family.params.scales
    f = family.evaluate(s, 1.0)[0]
    P_s = family.period * sc.time_s
    H = family.field_start(s, 1.0) * sc.field_mT
    return Stroke("the stroke family", "straight cycle", family.hmax_mT, float(np.max(np.linalg.norm(H, axis=1))),
                  math.hypot(f[0], f[1]) * sc.length_um / P_s, P_s)


def _options(v_need: float, length_um: float, hmax: float, strokes: Sequence[Stroke], available: Stroke | None,
             estimate: Stroke | None, build: Build | None, built_mT: Sequence[float]) -> str:
    """": allow T >= X s or Hmax >= Y mT (...)" and how to build a library, as text."""
    allow = []
    if available is not None and available.speed_um_per_s > 0 and length_um > 0:
        allow.append(f"T >= {length_um / available.speed_um_per_s:.4g} s")
    faster = [s for s in strokes if s.speed_um_per_s >= v_need]
    if faster:
        s = min(faster, key=lambda s: (s.hmax_mT, -s.speed_um_per_s))
        allow.append(f"Hmax >= {s.hmax_mT:g} mT ({s.library}'s {s.gait!r} makes {s.speed_um_per_s:.4g} um/s)")
    text = f": allow {' or '.join(allow)}" if allow else ""
    if not faster:
        ref = max(list(strokes) + ([estimate] if estimate is not None else []), key=lambda s: s.speed_um_per_s, default=None)
        if ref is not None and ref.speed_um_per_s > 0 and math.isfinite(v_need):
            h = ref.hmax_mT * (v_need / ref.speed_um_per_s) ** (1.0 / SPEED_EXPONENT)
            text += (f"; about Hmax = {h:.3g} mT would be needed (from {ref.library}'s {ref.gait!r}, "
                     f"{ref.speed_um_per_s:.4g} um/s at {ref.hmax_mT:g} mT, speed growing about like the field squared)")
            if build is not None:
                text += f"; build one for it with: {build(math.ceil(h))}"
    if build is not None and not any(math.isclose(h, hmax, rel_tol=BOUND_RTOL) for h in built_mT):
        text += f"; build a library for {hmax:g} mT with: {build(hmax)}"
    return text


def speed_infeasible(*, v_need: float, length_um: float, T_s: float | None, hmax_mT: float, strokes: Sequence[Stroke],
                     figures: dict[str, Any], refused_mT: float | None = None, estimate: Stroke | None = None,
                     build: Build | None = None, built_mT: Sequence[float] = (), prefix: str = "infeasible") -> LongRangeInfeasible:
    """The error of check 1 of the module doc: the speed needed (``v_need`` μm/s, NaN when the
    horizon is free), the fastest verified straight stroke under ``hmax_mT`` among
    ``strokes``, what would do; ``refused_mT`` the bound of a library not used under the
    smaller one; ``estimate`` a stroke to extrapolate the bound from when no known stroke is
    fast enough; ``build`` the command that builds a library for a bound, offered for
    ``hmax_mT`` unless it is among ``built_mT`` (the bounds of the libraries at hand, besides
    those of ``strokes``)."""
    available = fastest_within(strokes, hmax_mT)
    v_avail = 0.0 if available is None else available.speed_um_per_s
    figures.update({"speed_needed_um_per_s": v_need if math.isfinite(v_need) else None, "speed_available_um_per_s": v_avail,
                    "speed_max_um_per_s": v_avail, "stroke_available": None if available is None else available.to_dict()})
    where = f"{length_um:.4g} um" + ("" if T_s is None else f" in {T_s:.4g} s")
    text = f"{prefix}: the path ({where})"
    text += f" needs a mean speed of {v_need:.4g} um/s" if math.isfinite(v_need) else " is to be swum in the least time"
    if refused_mT is not None:
        text += (f"; the stroke family comes from a gait library built for |H| <= {refused_mT:g} mT and is not used under "
                 f"{hmax_mT:g} mT (its strokes scaled down are neither optimal nor verified there)")
    if available is None:
        text += (f"; the fastest verified stroke under {hmax_mT:g} mT makes 0 um/s (no library at hand has a verified "
                 f"straight stroke within {hmax_mT:g} mT)")
    else:
        text += (f"; the fastest verified stroke under {hmax_mT:g} mT makes {v_avail:.4g} um/s "
                 f"({available.library}'s {available.gait!r})")
    built = [*built_mT, *(s.hmax_mT for s in strokes)]
    return LongRangeInfeasible(text + _options(v_need, length_um, hmax_mT, strokes, available, estimate, build, built), figures)


# ---- check 2: strokes that fit the tube ----------------------------------------------------
@dataclass(frozen=True)
class Pace:
    """What the family's cycles do under an amplitude cap, in a tube (ℓ per cycle).

    Attributes:
        grid: rows (amplitude, steer, distance, wiggle, log μ, turn rad) on a grid of (a, s).
        straight: rows (amplitude, distance, wiggle, log μ, steer) of the cycles that do not turn.
        d_any: the farthest cycle whose band fits the tube (0 when none).
        d_str: the farthest straight cycle whose band fits (0 when none).
        a_str: its amplitude (the cap when none).
    """

    grid: np.ndarray
    straight: np.ndarray
    d_any: float
    d_str: float
    a_str: float


def straight_cycles(family: GaitFamily, a_max: float) -> np.ndarray:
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


def cycle_grid(family: GaitFamily, a_max: float, n: int = STRAIGHT_AMPLITUDES) -> np.ndarray:
    """Rows (amplitude, steer, distance ℓ, wiggle ℓ, log μ, turn rad) of the family on an
    n × n grid of (a ≤ a_max, s)."""
    A, Sg = np.meshgrid(np.linspace(0.0, a_max, n)[1:], np.linspace(-1.0, 1.0, n), indexing="ij")
    f = family.evaluate(Sg.ravel(), A.ravel())
    return np.column_stack([A.ravel(), Sg.ravel(), np.hypot(f[:, 0], f[:, 1]), f[:, OUTPUTS.index("wiggle")],
                            f[:, OUTPUTS.index("log_growth")], f[:, 2]])


def pace(family: GaitFamily, a_max: float, eps_plan: float) -> Pace:
    """The :class:`Pace` of ``family`` under the cap ``a_max`` in the plan's tube ``eps_plan`` (ℓ)."""
    grid = cycle_grid(family, a_max)
    fits = grid[:, 3] <= eps_plan
    straight = straight_cycles(family, a_max)
    sfits = straight[:, 2] <= eps_plan
    return Pace(
        grid=grid,
        straight=straight,
        d_any=float(np.max(grid[fits, 2])) if np.any(fits) else 0.0,
        d_str=float(np.max(straight[sfits, 1])) if np.any(sfits) else 0.0,
        a_str=float(straight[sfits][np.argmax(straight[sfits, 1]), 0]) if np.any(sfits) else a_max,
    )


def guess_amplitude(p: Pace, need: float, eps_plan: float, fallback: float) -> float:
    """A guess of the amplitude: the smallest of a straight cycle that covers
    GUESS_MARGIN·``need`` (ℓ per cycle) with its band in the tube, else that of the least
    turning such cycle."""
    straight, grid = p.straight, p.grid
    ok = (straight[:, 1] >= GUESS_MARGIN * need) & (straight[:, 2] <= eps_plan)
    if np.any(ok):
        return float(straight[ok, 0].min())
    ok = (grid[:, 2] >= GUESS_MARGIN * need) & (grid[:, 3] <= eps_plan)
    return float(grid[ok][np.argmin(np.abs(grid[ok, 5])), 0]) if np.any(ok) else float(fallback)


def tube_infeasible(eps_um: float, hmax: float, v_req: float, v_max: float, family: GaitFamily, figures: dict[str, Any],
                    grid: np.ndarray) -> LongRangeInfeasible:
    """The error of check 2: the speed needed, the fastest whose band fits, what would do."""
    L = family.params.scales.length_um
    per_cycle = L / (family.period * family.params.scales.time_s)
    v_free = float(np.max(grid[:, 2])) * per_cycle if grid.size else 0.0
    figures.update({"speed_needed_um_per_s": v_req, "speed_max_um_per_s": v_max, "speed_max_any_tube_um_per_s": v_free})
    if v_free >= v_req > v_max:
        w = float(np.min(grid[grid[:, 2] * per_cycle >= v_req, 3])) * L
        hint = (f"the bound allows {v_free:.4g} um/s, but only with strokes whose wiggle ({w:.3g} um) does not fit the "
                f"tube: a larger eps or a longer T would do")
    elif v_free > 0 and math.isfinite(v_req):
        hint = (f"about Hmax = {hmax * math.sqrt(v_req / v_free):.3g} mT would be needed (speed grows like the field "
                "squared), or a longer T")
    else:
        hint = "a larger Hmax or eps"
    return LongRangeInfeasible(
        f"infeasible: the path ({figures['length_um']:.4g} um) needs a mean speed of {v_req:.4g} um/s; under |H| <= {hmax:g} mT "
        f"no stroke of the gait family whose wiggle fits the tube eps = {eps_um:g} um swims faster than {v_max:.4g} um/s; {hint}",
        figures,
    )


__all__ = [
    "BOUND_RTOL", "Build", "LongRangeInfeasible", "Pace", "STRAIGHT_TURN_RAD", "Stroke", "cycle_grid", "family_stroke",
    "fastest_within", "guess_amplitude", "is_straight", "pace", "speed_infeasible", "straight_cycles", "straight_strokes",
    "tube_infeasible",
]
