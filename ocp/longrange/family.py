"""The planner's strokes: a smooth two-parameter family spanned by a gait library.

Which gaits. The largest group of the library's verified gaits that share one period and
field grid and turn both ways (in the Table library: the straight stroke and the turning
ones, ``left-R*``/``right-R*``, which all have the reference gait's period), sorted by their
turn per cycle. Gaits of other periods (the direction fan, the efficient stroke) are left
out: the swimmer's heading is free (Remark 1), so travelling at an angle to S1 buys nothing
a turn cannot, and only fields on the same grid can be blended sample by sample.

The two controls of a cycle:

* the *steer* s ∈ [−1, 1]: the start-frame field is the convex combination Σ_i B_i(ξ) H_i
  of the n gaits' fields with the clamped cubic B-spline weights B_i of ξ = (s + 1)/2 ·
  (n − 3) (knots at the integers): B_i ≥ 0, Σ B_i = 1, twice continuously differentiable in
  s; s = −1 is exactly the most right-turning gait, s = +1 the most left-turning one;
* the *amplitude* a ∈ [0, 1]: the field is a times the blend.

Why this family: a convex combination of fields inside the disc |H| ≤ Hmax stays inside it,
and so does a·H for a ≤ 1, so every member obeys the coils' bound by construction (rotating
it to the swimmer's heading keeps |H|). Smooth weights make every figure of the cycle a
smooth function of s (linear weights, tried first, leave kinks at every gait of the library,
where a polynomial fit of the cycle's motion was off by 6–10 %). The steer turns the
swimmer; the amplitude sets the energy (∝ a² exactly), the stroke's sideways wiggle of the
tracked point (about ∝ a), and the speed, which is what lets a plan slow down for a fixed
horizon or fit the stroke inside a narrow tube. The period is not a control: it stays the one
the blended gaits share (another period would need other optimal gaits).

What a cycle of the family does is *measured*, not assumed: at each node (s, a) of a grid
(:data:`STEER_NODE_SPACING` in ξ, amplitudes :data:`AMPLITUDE_NODES`), the steady cycle is
found by CVODES (``models.simulate``): one cycle from the start frame (pose 0), its end shape
taken as the next start shape, until the start shape repeats (the cycle map contracts about
fifty-fold per cycle). That is how the planner applies strokes: each cycle's field rotated to
the heading at its start. At each node: the rigid motion g = (Δx, Δy, Δθ), the start shape,
the band of the tracked point within the cycle (its half-width across the chord, the
*wiggle*, and its centre), and the open-loop multiplier μ of the cycle (how much a heading
error grows per cycle when the field is held fixed in the lab, as an executed plan is). At
a = 0 nothing moves (exact zeros; μ = 1, the heading is neutral without a field).

The smooth family the cycle-scale optimisation sees is the tensor-product cubic B-spline
interpolating those nodes (CasADi's ``interpolant``, "bspline": twice differentiable, exact
at the nodes). The energy per cycle is exact: a² times the blend's quadratic form, tabulated
finely in s. The interpolation error is measured at off-node points (``stats``): it is part
of what the correction loop removes (see :mod:`ocp.longrange.correction`).

Nondimensional inside (ℓ, τ, H₀, see :mod:`models.units`).
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path as FsPath
from typing import Any

import casadi as ca
import numpy as np
from scipy.interpolate import BSpline

from models.params import SwimmerParams
from models.simulate import simulate_nd
from models.swimmer import SwimmerModel, as_model
from ocp.files import atomic_write_text, to_json
from ocp.interrupts import check_stop, stop_on_signals
from ocp.progress import Progress

AMPLITUDE_NODES: tuple[float, ...] = (0.25, 0.5, 0.75, 1.0)
"""Amplitudes a at which the family is measured (a = 0, no field, is the exact zero)."""
STEER_NODE_SPACING: float = 0.5
"""Spacing of the measured nodes in the blend coordinate ξ (units: one library gait)."""
CHECK_POINTS: tuple[tuple[float, float], ...] = ((-0.83, 0.4), (-0.31, 0.9), (0.12, 0.6), (0.47, 0.85), (0.78, 0.3))
"""Off-node (s, a) at which the interpolation is checked against CVODES."""
ENERGY_SAMPLES: int = 401
"""Samples in s of the exact energy per cycle (its spline is exact to their resolution)."""
SPLINE_DEGREE: int = 3
"""Degree of the B-spline weights (cubic: twice differentiable in s)."""
ORBIT_TOL_RAD: float = 1e-8
"""The steady cycle is found when the start shape repeats to this (rad)."""
ORBIT_MAX_CYCLES: int = 12
"""Cycles allowed to reach the steady cycle at one node."""
PERIOD_RTOL: float = 1e-9
"""Gaits whose periods agree to this fraction share a period."""
FAMILY_FORMAT_VERSION: int = 3
OUTPUTS: tuple[str, ...] = ("dx", "dy", "dtheta", "energy", "wiggle", "cx", "cy", "log_growth")
"""Figures of one cycle, nondimensional: rigid motion (ℓ, ℓ, rad) in the start frame, energy
∫|H|²dt (H₀²τ), the wiggle (ℓ) and the band's centre (ℓ, ℓ) in the start frame, and log μ,
μ the open-loop multiplier of the cycle (see :func:`open_loop_multiplier`)."""
MEASURED: tuple[str, ...] = ("dx", "dy", "dtheta", "wiggle", "cx", "cy", "log_growth")
"""The figures measured by CVODES at the nodes (the energy is exact)."""


def library_digest(library: Any) -> str:
    """A short digest of a library's gaits (names, fields, periods)."""
    h = hashlib.sha256()
    for g in library.gaits:
        h.update(g.name.encode())
        h.update(np.asarray(g.H_start_mT, dtype=float).tobytes())
        h.update(np.float64(g.period_s).tobytes())
    return h.hexdigest()[:16]


def family_gaits(library: Any) -> list[Any]:
    """The gaits the family blends: the largest group of verified gaits with one period and
    field grid that turns both ways (ties: the group of the fastest gait), sorted by turn;
    ValueError when there is none."""
    gaits = [g for g in library.gaits if getattr(g, "verified", True)]
    if not gaits:
        raise ValueError("the gait library has no verified gaits")
    groups: list[list[Any]] = []
    for g in sorted(gaits, key=lambda g: -g.speed_um_per_s):
        for grp in groups:
            r = grp[0]
            if g.n_intervals == r.n_intervals and np.allclose(g.t_s, r.t_s, rtol=PERIOD_RTOL, atol=0.0):
                grp.append(g)
                break
        else:
            groups.append([g])
    steering = [grp for grp in groups if min(g.turn_rad for g in grp) < 0 < max(g.turn_rad for g in grp)]
    if not steering:
        raise ValueError(
            "the gait library needs gaits of one period that turn both ways to steer; its gaits: "
            f"{[(g.name, round(g.turn_rad, 5), g.period_s) for g in gaits]}"
        )
    best = max(steering, key=len)
    best.sort(key=lambda g: g.turn_rad)
    if len(best) < SPLINE_DEGREE + 1:
        raise ValueError(f"the family needs at least {SPLINE_DEGREE + 1} gaits of one period, got {[g.name for g in best]}")
    return best


def _knots(n: int) -> np.ndarray:
    """Clamped uniform knots of n cubic B-splines on ξ ∈ [0, n − 3]."""
    inner = np.arange(0, n - SPLINE_DEGREE + 1, dtype=float)
    return np.concatenate([np.zeros(SPLINE_DEGREE), inner, np.full(SPLINE_DEGREE, inner[-1])])


def blend_weights(n: int, s: np.ndarray) -> np.ndarray:
    """B-spline weights (len(s), n) of the steer s ∈ [−1, 1]: non-negative, summing to 1."""
    xi_max = float(n - SPLINE_DEGREE)
    xi = (np.clip(np.atleast_1d(np.asarray(s, dtype=float)), -1.0, 1.0) + 1.0) / 2.0 * xi_max
    W = BSpline(_knots(n), np.eye(n), SPLINE_DEGREE, extrapolate=False)(xi)
    W = np.nan_to_num(W)
    return W / W.sum(axis=1, keepdims=True)


@dataclass(frozen=True)
class CycleFigures:
    """What one steady cycle of the family does (nondimensional; see :data:`OUTPUTS`)."""

    g: np.ndarray  # (3,) Δx, Δy (ℓ), Δθ (rad) in the start frame
    alpha_start: np.ndarray  # start shape (rad)
    energy: float  # H₀² τ
    wiggle: float  # ℓ
    centre: np.ndarray  # (2,) ℓ, start frame
    cycles: int  # cycles simulated to reach the steady cycle
    converged: bool
    multiplier: float = 1.0  # open-loop multiplier μ per cycle

    def row(self) -> list[float]:
        """The figures in the order of :data:`OUTPUTS`."""
        return [float(self.g[0]), float(self.g[1]), float(self.g[2]), self.energy, self.wiggle, float(self.centre[0]),
                float(self.centre[1]), math.log(max(self.multiplier, 1e-300))]


def band(q: np.ndarray, chord: np.ndarray) -> tuple[float, np.ndarray]:
    """The band of the points ``q`` (start frame, q[0] = 0) across the chord direction:
    (half-width, centre). The centre lies halfway along the chord, in the middle of the band."""
    d = float(np.linalg.norm(chord))
    if d == 0.0:
        return 0.0, np.zeros(2)
    n = np.array([-chord[1], chord[0]]) / d
    lat = q @ n
    lo, hi = float(np.min(lat)), float(np.max(lat))
    return 0.5 * (hi - lo), 0.5 * np.asarray(chord) + 0.5 * (hi + lo) * n


def steady_cycle(
    model: SwimmerModel, t_cycle: np.ndarray, H_start: np.ndarray, alpha_guess: np.ndarray
) -> tuple[CycleFigures, np.ndarray]:
    """The steady cycle of the start-frame field ``H_start`` (nondimensional rows on the
    switch times ``t_cycle``), each cycle started from the start frame (pose 0) in the end
    shape of the one before, by CVODES; returns its figures and its states (switch times)."""
    alpha = np.asarray(alpha_guess, dtype=float).copy()
    Z = None
    converged = False
    k = 0
    for k in range(1, ORBIT_MAX_CYCLES + 1):
        res = simulate_nd(model, np.concatenate([[0.0, 0.0, 0.0], alpha]), t_cycle, H_start, frame="lab", kind="pwc")
        if not res.success:
            check_stop("the family fit")  # a failure a stop signal caused is no finding
            raise ValueError(f"CVODES failed on a cycle of the family: {res.message}")
        Z = res.Z
        step = float(np.max(np.abs(Z[-1, 3:] - alpha)))
        alpha = Z[-1, 3:].copy()
        if step <= ORBIT_TOL_RAD:
            converged = True
            break
    assert Z is not None
    g = Z[-1, 0:3].copy()
    energy = float(np.sum(np.diff(t_cycle) * np.sum(H_start**2, axis=1)))
    w, c = band(Z[:, 0:2], g[0:2])
    mu = open_loop_multiplier(model, t_cycle, H_start, Z[0], Z[-1])
    return CycleFigures(g, Z[0, 3:].copy(), energy, w, c, k, converged, mu), Z


MULTIPLIER_STEP: float = 1e-6
"""Perturbation (rad) of the heading and shape for the finite-difference multiplier: ~1e4
times CVODES's tolerance (1e-10), so the difference quotients are good to ~1e-4."""


def open_loop_multiplier(model: SwimmerModel, t_cycle: np.ndarray, H_start: np.ndarray, z_start: np.ndarray, z_end: np.ndarray) -> float:
    """μ: the spectral radius of the one-cycle map of (θ − θ_planned, α) under the field held
    fixed in the lab (how a planned field is executed): a heading or shape error at a cycle
    start is multiplied by up to μ per cycle. The shape modes contract fast; the heading
    mode sets μ (< 1: the swimmer locks onto the field; > 1: errors grow, the stroke cannot
    be repeated open loop for long). By forward differences with CVODES."""
    nj = z_start.size - 3
    J = np.zeros((1 + nj, 1 + nj))
    for j in range(1 + nj):
        zp = np.array(z_start, dtype=float)
        zp[2 + j] += MULTIPLIER_STEP
        res = simulate_nd(model, zp, t_cycle, H_start, frame="lab", kind="pwc")
        if not res.success:
            check_stop("the family fit")  # a failure a stop signal caused is no finding
            return math.inf
        J[:, j] = (res.Z[-1, 2:] - z_end[2:]) / MULTIPLIER_STEP
    return float(np.max(np.abs(np.linalg.eigvals(J))))


@dataclass(frozen=True, eq=False)
class GaitFamily:
    """The measured family and its smooth interpolant (nondimensional; see the module doc).

    Attributes:
        params: the swimmer.
        hmax_mT: the library's bound (a = 1 reaches it).
        names: the blended gaits, by increasing turn.
        turns: their turns per cycle (rad).
        t_cycle: (n+1,) switch times over one cycle (τ); the period is the last.
        H_start: (n_gaits, n, 2) start-frame fields (H₀), row k on [t_k, t_{k+1}).
        alpha_start: (n_gaits, n_joints) the gaits' start shapes (rad).
        s_nodes, a_nodes: the measured grid (a_nodes starts with 0).
        table: (len(s_nodes), len(a_nodes), len(OUTPUTS)) the figures at the nodes.
        alpha_nodes: (len(s_nodes), len(a_nodes), n_joints) the steady start shapes.
        energy_s, energy_unit: the exact energy per cycle at a = 1 (H₀²τ) on the samples s.
        digest: :func:`library_digest` of the library it was built from.
        stats: interpolation checks and timings (JSON-ready).
    """

    params: SwimmerParams
    hmax_mT: float
    names: tuple[str, ...]
    turns: np.ndarray
    t_cycle: np.ndarray
    H_start: np.ndarray
    alpha_start: np.ndarray
    s_nodes: np.ndarray
    a_nodes: np.ndarray
    table: np.ndarray
    alpha_nodes: np.ndarray
    energy_s: np.ndarray
    energy_unit: np.ndarray
    digest: str
    stats: dict[str, Any] = field(default_factory=dict)

    # ---- the fields ---------------------------------------------------------------------
    @property
    def period(self) -> float:
        """P (τ)."""
        return float(self.t_cycle[-1])

    @property
    def n_intervals(self) -> int:
        """Field intervals per cycle."""
        return int(self.t_cycle.size - 1)

    def weights(self, s: float) -> np.ndarray:
        """The blend weights (n_gaits,) of steer s."""
        return blend_weights(len(self.names), np.array([s]))[0]

    def field_start(self, s: float, a: float) -> np.ndarray:
        """Start-frame field rows (n, 2) of the cycle (s, a), units H₀."""
        return float(a) * np.einsum("i,ikj->kj", self.weights(s), self.H_start)

    def alpha_guess(self, s: float, a: float) -> np.ndarray:
        """A guess of the steady start shape: the blend of the gaits' start shapes, its
        excursion from rest scaled by a."""
        rest = np.asarray(self.params.rest_angles_rad, dtype=float)
        return rest + float(a) * (self.weights(s) @ self.alpha_start - rest)

    def energy_exact(self, s: float, a: float) -> float:
        """∫|H|²dt over one cycle (H₀²τ), exactly."""
        H = self.field_start(s, a)
        return float(np.sum(np.diff(self.t_cycle) * np.sum(H**2, axis=1)))

    # ---- the smooth family -----------------------------------------------------------------
    def casadi_function(self) -> ca.Function:
        """u = (s, a) ↦ the figures of :data:`OUTPUTS`, an SX Function: the cubic B-spline
        interpolant of the measured nodes; the energy a²·e(s), e the exact energy's spline."""
        m = [OUTPUTS.index(k) for k in MEASURED]
        vals = self.table[:, :, m].transpose(1, 0, 2).reshape(-1)
        interp = ca.interpolant("family_nodes", "bspline", [self.s_nodes.tolist(), self.a_nodes.tolist()], vals.tolist())
        e = ca.interpolant("family_energy", "bspline", [self.energy_s.tolist()], self.energy_unit.tolist())
        u = ca.SX.sym("u", 2)
        f = interp(u)
        out = ca.vertcat(f[0], f[1], f[2], u[1] ** 2 * e(u[0]), f[3], f[4], f[5], f[6])
        return ca.Function("family", [u], [out], ["u"], ["figures"])

    def evaluate(self, s: Any, a: Any) -> np.ndarray:
        """The family's figures (len, len(OUTPUTS)) at (s, a), numpy (through the interpolant)."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        a = np.broadcast_to(np.atleast_1d(np.asarray(a, dtype=float)), s.shape)
        f = self._numeric
        return np.array(f.map(s.size)(np.vstack([s, a]))).T

    @property
    def _numeric(self) -> ca.Function:
        cached = self.__dict__.get("_fn")
        if cached is None:
            cached = self.casadi_function()
            object.__setattr__(self, "_fn", cached)
        return cached

    def figures_at(self, s: float, a: float, model: SwimmerModel | None = None) -> CycleFigures:
        """The measured figures of the cycle (s, a) (CVODES), for checks of the interpolant."""
        m = as_model(self.params if model is None else model, "model")
        fig, _ = steady_cycle(m, self.t_cycle, self.field_start(s, a), self.alpha_guess(s, a))
        return fig

    def straight_steer(self, a: float) -> float | None:
        """The steer whose cycle does not turn at amplitude a (bisection on the interpolant),
        or None when every cycle at that amplitude turns the same way."""
        lo, hi = -1.0, 1.0
        f = lambda s: float(self.evaluate(s, a)[0, 2])  # noqa: E731
        if f(lo) > 0 or f(hi) < 0:
            return None
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            if f(mid) > 0:
                hi = mid
            else:
                lo = mid
        return 0.5 * (lo + hi)

    # ---- files -----------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (family.json)."""
        return {
            "format_version": FAMILY_FORMAT_VERSION,
            "params": self.params.to_dict(),
            "hmax_mT": self.hmax_mT,
            "digest": self.digest,
            "units": "nondimensional: lengths in l, times in tau, fields in H0, energies in H0^2 tau",
            "names": list(self.names),
            "turns_rad": self.turns,
            "t_cycle_tau": self.t_cycle,
            "H_start_H0": self.H_start,
            "alpha_start_rad": self.alpha_start,
            "s_nodes": self.s_nodes,
            "a_nodes": self.a_nodes,
            "outputs": list(OUTPUTS),
            "table": self.table,
            "alpha_nodes_rad": self.alpha_nodes,
            "energy_s": self.energy_s,
            "energy_unit_H0sq_tau": self.energy_unit,
            "stats": self.stats,
        }

    def save(self, path: str | FsPath) -> None:
        """Write family.json atomically."""
        atomic_write_text(path, to_json(self.to_dict()))

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "GaitFamily":
        """Inverse of :meth:`to_dict`."""
        if d.get("format_version") != FAMILY_FORMAT_VERSION:
            raise ValueError(f"family file format {d.get('format_version')!r}, expected {FAMILY_FORMAT_VERSION}")
        arr = lambda k: np.asarray(d[k], dtype=float)  # noqa: E731
        return cls(
            params=SwimmerParams.from_dict(d["params"]),
            hmax_mT=float(d["hmax_mT"]),
            names=tuple(d["names"]),
            turns=arr("turns_rad"),
            t_cycle=arr("t_cycle_tau"),
            H_start=arr("H_start_H0"),
            alpha_start=arr("alpha_start_rad"),
            s_nodes=arr("s_nodes"),
            a_nodes=arr("a_nodes"),
            table=arr("table"),
            alpha_nodes=arr("alpha_nodes_rad"),
            energy_s=arr("energy_s"),
            energy_unit=arr("energy_unit_H0sq_tau"),
            digest=str(d["digest"]),
            stats=dict(d.get("stats") or {}),
        )

    @classmethod
    def load(cls, path: str | FsPath) -> "GaitFamily":
        """Read family.json."""
        return cls.from_dict(json.loads(FsPath(path).read_text(encoding="utf-8")))


def _measure_nodes(fam: GaitFamily, m: SwimmerModel, progress: Callable[[str], None] | None) -> tuple[np.ndarray, np.ndarray, list[int], list]:
    """The steady cycle at every node (s, a > 0) of ``fam``'s grid (CVODES): the table of
    figures, the start shapes, the cycles simulated per node and the unconverged nodes. A
    stop request is honoured between nodes."""
    s_nodes, a_nodes, params = fam.s_nodes, fam.a_nodes, fam.params
    rest = np.asarray(params.rest_angles_rad, dtype=float)
    table = np.zeros((s_nodes.size, a_nodes.size, len(OUTPUTS)))
    alpha_nodes = np.tile(rest, (s_nodes.size, a_nodes.size, 1))
    cycles: list[int] = []
    unconverged: list[tuple[float, float]] = []
    meter = Progress("family: steer nodes measured", s_nodes.size, None)
    for i, s in enumerate(s_nodes):
        alpha = fam.alpha_guess(s, 1.0)
        for j in range(a_nodes.size - 1, 0, -1):  # from full amplitude down
            check_stop("the family fit")
            a = float(a_nodes[j])
            fig, _ = steady_cycle(m, fam.t_cycle, fam.field_start(s, a), alpha)
            table[i, j] = fig.row()
            alpha_nodes[i, j] = fig.alpha_start
            alpha = rest + (fig.alpha_start - rest) * float(a_nodes[j - 1]) / a  # guess for the next amplitude down
            cycles.append(fig.cycles)
            if not fig.converged:
                unconverged.append((float(s), a))
        if progress is not None:
            progress(f"{meter.line(i + 1)} ({sum(cycles)} cycles so far)")
    return table, alpha_nodes, cycles, unconverged


def fit_family(
    library: Any,
    model: SwimmerModel | SwimmerParams | None = None,
    amplitudes: Sequence[float] = AMPLITUDE_NODES,
    spacing: float = STEER_NODE_SPACING,
    check_points: Sequence[tuple[float, float]] = CHECK_POINTS,
    progress: Callable[[str], None] | None = None,
) -> GaitFamily:
    """Measure the family's cycles on the node grid (CVODES), interpolate, check it off the
    nodes (see the module doc). A stop request (Ctrl-C, SIGTERM) raises StopRequested between
    two cycle measurements; ``progress`` gets a line per steer node with the time left.

    ``library`` is an ``ocp.gait.GaitLibrary`` (anything with ``params``, ``hmax_mT`` and
    ``gaits`` of that contract)."""
    cpu0, t0 = time.process_time(), time.perf_counter()
    params = library.params
    m = as_model(params if model is None else model, "model")
    if m.params != params:
        raise ValueError("model is not the library's swimmer")
    gaits = family_gaits(library)
    sc = params.scales
    n = len(gaits)
    t_cycle = np.asarray(gaits[0].t_s, dtype=float) / sc.time_s
    H = np.stack([np.asarray(g.H_start_mT, dtype=float)[:-1] / sc.field_mT for g in gaits])
    alphas = np.array([g.alpha_start_rad for g in gaits], dtype=float)
    amps = sorted({float(a) for a in amplitudes if 0 < float(a) <= 1.0})
    if not amps or amps[-1] != 1.0 or len(amps) < SPLINE_DEGREE:
        raise ValueError(f"amplitudes must lie in (0, 1], include 1 and number at least {SPLINE_DEGREE}, got {list(amplitudes)!r}")
    xi_max = float(n - SPLINE_DEGREE)
    n_xi = int(round(xi_max / spacing)) + 1
    s_nodes = np.linspace(-1.0, 1.0, max(n_xi, SPLINE_DEGREE + 1))
    a_nodes = np.array([0.0, *amps])
    e_s = np.linspace(-1.0, 1.0, ENERGY_SAMPLES)
    fam = GaitFamily(params, float(library.hmax_mT), tuple(g.name for g in gaits), np.array([g.turn_rad for g in gaits]),
                     t_cycle, H, alphas, s_nodes, a_nodes, np.zeros((0, 0, len(OUTPUTS))), np.zeros((0, 0, params.n_joints)),
                     e_s, np.zeros(e_s.size), library_digest(library))
    e_unit = np.array([fam.energy_exact(s, 1.0) for s in e_s])
    with stop_on_signals():
        table, alpha_nodes, cycles, unconverged = _measure_nodes(fam, m, progress)
        fam = replace(fam, table=table, alpha_nodes=alpha_nodes, energy_unit=e_unit)
        checks = []
        for s, a in check_points:
            check_stop("the family fit")
            meas = fam.figures_at(s, a, m)
            checks.append({"s": s, "a": a, "measured": meas.row(), "interpolated": fam.evaluate(s, a)[0].tolist()})
            cycles.append(meas.cycles)
    scale = np.max(np.abs(table), axis=(0, 1))
    scale[scale == 0] = 1.0
    err = np.array([np.abs(np.array(c["measured"]) - np.array(c["interpolated"])) for c in checks]) if checks else np.zeros((1, len(OUTPUTS)))
    stats = {
        "gaits": list(fam.names),
        "nodes": int(s_nodes.size * (a_nodes.size - 1)),
        "cycles_simulated": int(sum(cycles)),
        "max_cycles_at_a_node": int(max(cycles)),
        "unconverged_nodes": unconverged,
        "checks": checks,
        "check_error_max": {k: float(np.max(err[:, i])) for i, k in enumerate(OUTPUTS)},
        "multiplier_range": [float(np.exp(np.min(table[:, 1:, -1]))), float(np.exp(np.max(table[:, 1:, -1])))],
        "check_error_rel": {k: float(np.max(err[:, i]) / scale[i]) for i, k in enumerate(OUTPUTS)},
        "cpu_s": time.process_time() - cpu0,
        "wall_s": time.perf_counter() - t0,
    }
    return replace(fam, stats=stats)


__all__ = [
    "AMPLITUDE_NODES", "open_loop_multiplier", "CycleFigures", "GaitFamily", "OUTPUTS", "band", "blend_weights", "family_gaits", "fit_family",
    "library_digest", "steady_cycle",
]
