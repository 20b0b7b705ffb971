"""Why a collocation solve failed, with numbers a user can act on.

When Ipopt declares a problem infeasible, stalls, or the wall budget runs out, the
Solution's best iterate says which constraint stays violated: :func:`violations` splits the
violation of an iterate by constraint family (collocation defects, D ≥ δ, the tube, exact
tracking or the target, |H| ≤ Hmax, the joint limits, the rest shape at T) and finds where
each is largest (time, and the reference point there). :func:`relaxations` then solves the
problem again on a coarse grid with one bound loosened at a time (a larger ε, a longer T, a
larger Hmax, a smaller δ), each capped in iterations and time: a loosened problem that
solves quickly says what to change. :func:`summarise` puts both in one line.

Physical units in the report: μm, s, mT, D in D₀, angles in rad.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any

import casadi as ca
import numpy as np

from ocp.collocation import Grid, Transcription
from ocp.nlp import IpoptOptions
from ocp.paths import SpeedProfile
from ocp.problem import Problem

RELAX_N: int = 20
"""Control intervals of the coarse grid the loosened problems are solved on."""
RELAX_MAX_ITER: int = 300
"""Ipopt iterations allowed to one loosened problem (a quick verdict, not a solution)."""
RELAX_WALL_S: float = 20.0
"""Wall time allowed to one loosened problem (s)."""
DIAGNOSIS_WALL_S: float = 60.0
"""Wall time allowed to all the loosened problems together (s): the diagnosis is given even
when the command's own budget is spent, within this much more time."""
RELAX_FACTOR: float = 2.0
"""How much each bound is loosened: ε and Hmax multiplied, δ divided by it; T by
RELAX_T_FACTOR."""
RELAX_T_FACTOR: float = 1.5
"""The horizon's factor in the loosened problem: the same path run on a clock this much slower
(``ocp.paths.SpeedProfile``, uniform), over this much longer a horizon."""
FEASIBLE_TOL: float = 1e-6
"""A family whose largest violation is below this (nondimensional) is satisfied."""


FAMILY_PHRASES: Mapping[str, str] = MappingProxyType({
    "dynamics": "the collocation equations (the swimmer's dynamics) are off by",
    "D >= delta": "D falls below delta by",
    "tube": "the tube is left by",
    "exact": "exact tracking misses the path by",
    "target": "the end misses the target by",
    "|H| <= Hmax": "the field exceeds Hmax by",
    "joint limit": "a joint angle passes its limit by",
    "start": "the start state is off by",
    "rest at end": "the end shape misses the rest shape by",
})
"""How each constraint family's violation is said (followed by the amount and its unit)."""


@dataclass(frozen=True)
class Violation:
    """The largest violation of one constraint family at an iterate.

    Attributes:
        family: "dynamics", "D >= delta", "tube", "exact", "target", "|H| <= Hmax",
            "joint limit", "start", "rest at end".
        amount: how much it is violated, in ``unit``.
        unit: "um", "rad", "D0", "mT", "l or rad" (a collocation defect).
        t_s: where in time (s), NaN when the family has no time.
        where_um: the reference point at that time (μm), None without a path.
        raw: the nondimensional violation of the row (what Ipopt measures).
    """

    family: str
    amount: float
    unit: str
    t_s: float
    where_um: tuple[float, float] | None
    raw: float

    def text(self) -> str:
        """"the tube is left by 0.31 um at t = 6.8e-04 s (path point (1.2, 3.4) um)"."""
        at = "" if math.isnan(self.t_s) else f" at t = {self.t_s:.3g} s"
        where = "" if self.where_um is None else f" (path point ({self.where_um[0]:.3g}, {self.where_um[1]:.3g}) um)"
        phrase = FAMILY_PHRASES.get(self.family, f"{self.family} is violated by")
        return f"{phrase} {self.amount:.3g} {self.unit}{at}{where}"


@dataclass(frozen=True)
class Diagnosis:
    """What a failed solve's iterate violates and which loosened problem solves.

    Attributes:
        violations: every violated family, largest first (by its nondimensional violation).
        relaxations: one row per loosened problem: {"change", "status", "iterations",
            "wall_s", "solved"}.
        text: one line (the worst violation and what solves).
    """

    violations: tuple[Violation, ...]
    relaxations: tuple[dict[str, Any], ...] = ()
    text: str = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {
            "violations": [{**v.__dict__, "text": v.text()} for v in self.violations],
            "relaxations": [dict(r) for r in self.relaxations],
            "text": self.text,
        }


@dataclass
class _Rows:
    """Row and bound violations of an iterate, with their family and time."""

    family: list[str] = field(default_factory=list)
    raw: list[float] = field(default_factory=list)
    index: list[int] = field(default_factory=list)


def _row_violation(g: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.maximum(np.maximum(lo - g, g - hi), 0.0)


def _element_family(tr: Transcription, k: int) -> str:
    lay = tr.element_layout
    r = k % lay["nc"]
    if r < lay["n_dyn"]:
        return "dynamics"
    if r < lay["n_dyn"] + lay["nD"]:
        return "D >= delta"
    return "tube"


def _element_time_s(tr: Transcription, k: int) -> float:
    e = k // tr.element_layout["nc"]
    return float(tr.mesh[min(e, len(tr.mesh) - 1)] * tr.problem.params.scales.time_s)


def _amount(tr: Transcription, family: str, raw: float, g: float) -> tuple[float, str]:
    """The violation in the unit a user thinks in."""
    sc = tr.problem.params.scales
    p = tr.problem
    if family == "tube":  # row: |p − p_ref|² ≤ ε² (ℓ²)
        return math.sqrt(max(g, 0.0)) * sc.length_um - float(p.eps_um), "um"
    if family == "|H| <= Hmax":  # row: |U|² ≤ (Hmax/H₀/fs)²
        return math.sqrt(max(g, 0.0)) * tr.field_scale * sc.field_mT - float(p.hmax_mT), "mT"
    if family == "D >= delta":
        return raw, "D0"
    if family in ("exact", "target"):
        return raw * sc.length_um, "um"
    if family in ("joint limit", "rest at end"):
        return raw, "rad"
    return raw, "(state units: l, rad)"


def violations(tr: Transcription, x: np.ndarray) -> tuple[Violation, ...]:
    """The violated families of iterate ``x`` of ``tr`` (canonical decision vector order of
    ``tr``), largest first."""
    g_c = tr.g_canonical(_g_of(tr, x))
    lo, hi = tr.g_canonical(tr.lbg), tr.g_canonical(tr.ubg)
    viol = _row_violation(g_c, lo, hi)
    best: dict[str, tuple[float, int]] = {}
    el = tr.g_blocks["elements"]
    for k in np.nonzero(viol[el] > FEASIBLE_TOL)[0]:
        fam = _element_family(tr, int(k))
        if fam not in best or viol[k] > best[fam][0]:
            best[fam] = (float(viol[k]), int(k))
    names = {"exact": "exact", "point": "target", "hmax": "|H| <= Hmax"}
    for name, sl in tr.g_blocks.items():
        if name == "elements":
            continue
        part = viol[sl]
        if part.size and part.max() > FEASIBLE_TOL:
            j = int(np.argmax(part))
            best[names.get(name, name)] = (float(part[j]), sl.start + j)
    out = [_violation_of(tr, fam, raw, k, g_c) for fam, (raw, k) in best.items()]
    out += _bound_violations(tr, x)
    return tuple(sorted(out, key=lambda v: -v.raw))


def _g_of(tr: Transcription, x: np.ndarray) -> np.ndarray:
    f = ca.Function("g_of", [tr.nlp["x"]], [tr.nlp["g"]])
    return np.asarray(f(x), dtype=float).ravel()


def _violation_of(tr: Transcription, fam: str, raw: float, k: int, g_c: np.ndarray) -> Violation:
    el = tr.g_blocks["elements"]
    if k < el.stop:
        t_s = _element_time_s(tr, k)
    elif fam == "|H| <= Hmax":
        j = k - tr.g_blocks["hmax"].start
        t_s = (j + 0.5) * tr.problem.T_s / tr.grid.N
    else:
        t_s = float(tr.problem.T_s)
    amount, unit = _amount(tr, fam, raw, float(g_c[k]))
    where = None
    if tr.problem.path is not None and math.isfinite(t_s):
        p = tr.problem.path.sample(np.array([t_s]))[0]
        where = (float(p[0]), float(p[1]))
    return Violation(fam, float(amount), unit, float(t_s), where, float(raw))


def _bound_violations(tr: Transcription, x: np.ndarray) -> list[Violation]:
    """Joint limits, the start state and the rest shape at T (bounds on w)."""
    lay = tr.layout
    xc = lay.canonical(np.asarray(x, dtype=float))
    lo, hi = lay.canonical(tr.lbx), lay.canonical(tr.ubx)
    viol = np.maximum(np.maximum(lo - xc, xc - hi), 0.0)
    if viol.max(initial=0.0) <= FEASIBLE_TOL:
        return []
    Xm_v, Xc_v, _ = lay.unpack(viol)
    out = []
    mesh_t = tr.mesh * tr.problem.params.scales.time_s
    for name, block, times in (("joint limit", Xm_v[1:-1], mesh_t[1:-1]), ("joint limit", Xc_v, None),
                               ("start", Xm_v[:1], mesh_t[:1]), ("rest at end", Xm_v[-1:], mesh_t[-1:])):
        if block.size == 0 or block.max() <= FEASIBLE_TOL:
            continue
        i, j = np.unravel_index(int(np.argmax(block)), block.shape)
        t_s = float(times[i]) if times is not None else float(tr.t_colloc[i] * tr.problem.params.scales.time_s)
        raw = float(block[i, j])
        out.append(Violation(name, raw, "rad" if j >= 2 else "l", t_s, None, raw))
    return out


def _loosened(problem: Problem) -> list[tuple[str, Problem]]:
    """The loosened problems: ε, T, Hmax, δ one at a time (those that apply)."""
    out: list[tuple[str, Problem]] = []
    same = {"params": problem.model}  # the swimmer already built
    if problem.mode == "tube":
        out.append((f"eps {problem.eps_um:g} -> {problem.eps_um * RELAX_FACTOR:g} um",
                    replace(problem, eps_um=problem.eps_um * RELAX_FACTOR, **same)))
    if problem.path is not None:
        slower = SpeedProfile(path=problem.path, kind="uniform", rate=1.0 / RELAX_T_FACTOR)
        out.append((f"T {problem.T_s:.4g} -> {problem.T_s * RELAX_T_FACTOR:.4g} s (the path run {RELAX_T_FACTOR:g}x slower)",
                    replace(problem, path=slower, T_s=problem.T_s * RELAX_T_FACTOR, **same)))
    else:
        out.append((f"T {problem.T_s:.4g} -> {problem.T_s * RELAX_T_FACTOR:.4g} s",
                    replace(problem, T_s=problem.T_s * RELAX_T_FACTOR, **same)))
    if problem.hmax_mT is not None:
        out.append((f"Hmax {problem.hmax_mT:g} -> {problem.hmax_mT * RELAX_FACTOR:g} mT",
                    replace(problem, hmax_mT=problem.hmax_mT * RELAX_FACTOR, **same)))
    if problem.delta > 0:
        out.append((f"delta {problem.delta:g} -> {problem.delta / RELAX_FACTOR:g} D0",
                    replace(problem, delta=problem.delta / RELAX_FACTOR, **same)))
    return out


SolveCoarse = Callable[[Problem, Grid, IpoptOptions], Any]
"""Solves a problem on a grid from rest with those options, unjudged; returns a Solution
(``ocp.solver.solve`` hands itself in: this module does not import the solver)."""


def relaxations(problem: Problem, grid: Grid, solve: SolveCoarse, wall_s: float = DIAGNOSIS_WALL_S) -> tuple[dict[str, Any], ...]:
    """Solve the problem as it is and each loosened one on a coarse grid (RELAX_N intervals,
    from rest, RELAX_MAX_ITER iterations, RELAX_WALL_S each, ``wall_s`` in all): which solve."""
    coarse = replace(grid, N=min(grid.N, RELAX_N), counts=None)
    deadline = time.monotonic() + wall_s
    rows: list[dict[str, Any]] = []
    for change, prob in [("as posed", problem), *_loosened(problem)]:
        left = deadline - time.monotonic()
        if left <= 1.0:
            rows.append({"change": change, "status": "not tried: diagnosis time spent", "solved": False})
            continue
        ip = IpoptOptions(max_iter=RELAX_MAX_ITER, max_wall_time_s=min(RELAX_WALL_S, left))
        t0 = time.perf_counter()
        try:
            sol = solve(prob, coarse, ip)
        except ValueError as err:  # a loosened problem the Problem rejects
            rows.append({"change": change, "status": f"not posed: {err}", "solved": False})
            continue
        rows.append({"change": change, "status": sol.status, "iterations": sol.stats.get("iterations"),
                     "wall_s": time.perf_counter() - t0, "solved": bool(sol.success),
                     "energy_mT2_s": sol.energy_mT2_s if sol.success else None})
        if sol.status == "interrupted":
            break
    return tuple(rows)


def summarise(vs: tuple[Violation, ...] | list[Violation], rows: tuple[dict[str, Any], ...]) -> Diagnosis:
    """The Diagnosis of violations ``vs`` (largest first) and loosened solves ``rows``; one line."""
    vs = tuple(vs)
    head = vs[0].text() if vs else "the iterate satisfies every constraint (to 1e-6): the solver stopped on optimality, not feasibility"
    solved = [r["change"] for r in rows if r.get("solved") and r["change"] != "as posed"]
    as_posed = next((r for r in rows if r["change"] == "as posed"), None)
    tail = ""
    if rows:
        coarse = f"on {RELAX_N} intervals the problem as posed {'solves' if as_posed and as_posed['solved'] else 'does not solve'}"
        tail = f"; {coarse}; " + (f"it solves with {' or '.join(solved)}" if solved else "no single loosening tried solves it")
    return Diagnosis(vs, rows, head + tail)


__all__ = ["DIAGNOSIS_WALL_S", "Diagnosis", "SolveCoarse", "Violation", "relaxations", "summarise", "violations"]
