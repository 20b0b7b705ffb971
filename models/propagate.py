"""Fast propagation of the swimmer under sampled fields, with its own error estimate.

The field is given as rows on output/switch times t_0 < … < t_K, in S1's frame ("body":
H∥, H⊥) or in the lab ("lab": Hx, Hy), piecewise constant (row k applied on [t_k, t_{k+1}))
or piecewise linear between the rows. The states at every t_k come from an explicit
8th-order Runge–Kutta scheme (:mod:`models.stepping`: DOP853 on the model's own CasADi
right-hand side) with a fixed number of substeps per interval, thousands of substeps per
compiled call:

* **Substeps follow the local stiffness.** Interval k gets n_k = ⌈h_k ρ(|H_k|)/COARSE_STEP_RATE⌉
  substeps, ρ the stiffness bound of the model (the Jacobian's spectral radius grows
  linearly with |H|), so an interval with a 1e5 mT field is cut as finely as its shape
  relaxation needs and stays stable, and a weak-field interval is not over-resolved.
  Field switches are interval ends, so no substep straddles one.
* **Error estimate by step doubling.** The whole horizon is integrated with n_k and 2n_k
  substeps; the global error of the finer run is estimated by Richardson's rule,
  ERROR_SAFETY·|Z_2n − Z_n|/(2^8 − 1), at every output time. Above the tolerance the
  substeps are doubled again (the last run becomes the coarse one) up to MAX_REFINEMENTS
  times. The estimate carries the propagation of errors along the trajectory (both runs
  see the same amplification), which a sum of local error estimates would not.
* **Chunks.** The horizon is cut into calls of at most ``CHUNK_SUBSTEPS`` substeps; an
  optional callback ``on_chunk(done, total)`` runs between calls (progress, Ctrl-C: an
  exception it raises propagates unchanged).
* **Failure.** A non-finite state or one beyond BLOWUP_LIMIT stops the run cleanly: status
  "integrator_failed", the last good time in ``t_fail``, NaN rows after it.

CVODES (:mod:`models.simulate`) stays the reference; tests/test_propagate.py compares both.
:func:`propagate_nd` works in ℓ, τ, H₀; :func:`propagate` in μm, s, mT; :func:`propagate_steps`
integrates many independent steps from given states.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from dataclasses import field as dc_field
from typing import Any, Literal

import numpy as np

from models.params import SwimmerParams
from models.simulate import field_samples, time_grid
from models.stepping import (
    CHUNK_SUBSTEPS,
    HEAD_ROWS,
    ORDER,
    ChunkFunctions,
    Frame,
    call_chunk,
    chunk_functions,
    is_compiled_cached,
    stiffness,
)
from models.swimmer import SwimmerModel, as_model
from models.validation import positive_number

FieldKind = Literal["pwc", "pwl"]
Jit = bool | Literal["auto"]
ChunkCallback = Callable[[int, int], Any]

SCHEME: str = "DOP853 (8th order), substeps from the local stiffness, error by step doubling"
"""What judged a trajectory, as recorded in results."""
PROPAGATOR: str = "models.propagate"
"""The propagator's name in records (beside "cvodes")."""
ABOVE_TOLERANCE: str = "above_tolerance"
"""Status of a run integrated to its end whose error estimate stayed above its tolerance."""
DEFAULT_TOL: float = 1e-4
"""Default bound on the estimated global error of the state (ℓ and rad): a tenth of the
verdict's re-simulation tolerance, 1e-3 ℓ, so the propagator's own error cannot flip a verdict."""
COARSE_STEP_RATE: float = 5.0
"""ρ·h of a coarse substep (ρ the stiffness bound, 1/τ): inside the scheme's stability disc
|hλ| ≤ 5.9, with room for shapes stiffer than the bound's grid (a coarse run that goes unstable
anyway shows as a large estimate and is refined). On the 10 ℓ line (50 mT, 0.22 τ intervals,
ρ ≤ 37/τ) it gives 2 coarse and 4 fine substeps an interval; the runs there are 3e4 below the
tolerance, so the rate is set by stability, not accuracy. 4.0 gave 3 coarse substeps there,
50 % more work for nothing."""
ERROR_SAFETY: float = 4.0
"""Factor on Richardson's estimate (so, in effect, the rule for order 6 instead of 8). On large
nonlinear transients (strong fields, shapes relaxing from a fold) halving the substep divides the
error by 85–300 instead of 2^8 at ρh ≈ 1–5, and pointwise by as little as 70, so the plain
estimate fell short of the true error by up to 3× (measured against CVODES at rtol 1e-13 on the
strong-field cases of tests/test_propagate.py); on smooth runs it is 1.5–1.7× above it, so with
the factor the estimate is 1.7–19× the true error (≈ 6× typically)."""
MAX_REFINEMENTS: int = 3
"""Doublings beyond the first pair before giving up on the tolerance (8× the first fine run)."""
MAX_SUBSTEPS_PER_PASS: int = 20_000_000
"""Substeps of one pass over the horizon at most (≈ 100 s compiled, 4.9 μs a substep): a field
beyond it (e.g. 1e9 mT for a τ) is left to CVODES, and the run reports where it stopped."""
BLOWUP_LIMIT: float = 1e8
"""A state entry beyond this (ℓ or rad) is a numerical blow-up: no plan moves 1e8 body lengths."""
JIT_AUTO_MIN_SUBSTEPS: int = 30_000
"""With jit="auto", compile (≈ 1 s once, then cached on disk) only when a run has at least this
many substeps: interpreted 42 μs against 4.9 μs compiled, compiling pays from ≈ 27 000."""
JIT_AUTO_CACHE_MIN_SUBSTEPS: int = 2_000
"""With jit="auto", a shorter run does not even look for a compiled library in the cache:
generating the C source to find its key (≈ 50 ms) costs more than interpreting it (≤ 84 ms)."""


@dataclass(frozen=True)
class PropagationResult:
    """A propagated trajectory (the fields of :class:`models.simulate.SimulationResult` first).

    Attributes:
        t: output times (s for :func:`propagate`, τ for :func:`propagate_nd`).
        Z: states at ``t`` (μm and rad, or ℓ and rad); rows after a failure are NaN.
        success: True when the whole grid was integrated within the tolerance.
        status: "completed", "above_tolerance" (integrated, but the error estimate stayed
            above ``tol``) or "integrator_failed".
        message: why, when not "completed"; "" otherwise.
        t_fail: the last good time on failure (unit of ``t``), else None.
        error_estimate: largest estimated global error over the states and times (ℓ and rad).
        error_point: the same for the tracked point (x, y): ℓ, or μm for :func:`propagate`.
        error_per_time: the estimate (ℓ and rad, largest entry) at every output time.
        tol: the tolerance asked for (ℓ and rad).
        propagator, scheme: what computed it (:data:`PROPAGATOR`, :data:`SCHEME`).
        jit: True when the compiled Functions ran; jit_note says how or why not.
        stats: substep statistics: "substeps" of the returned run, per interval "min"/"max",
            substep lengths "h_min"/"h_max" (τ), "passes" (substeps of every run),
            "refinements", "stiffness" (ρ₀ 1/τ, ρ₁ 1/(τ·H₀)).
    """

    t: np.ndarray
    Z: np.ndarray
    success: bool
    status: str
    message: str = ""
    t_fail: float | None = None
    error_estimate: float = float("nan")
    error_point: float = float("nan")
    error_per_time: np.ndarray = dc_field(default_factory=lambda: np.zeros(0))
    tol: float = DEFAULT_TOL
    propagator: str = PROPAGATOR
    scheme: str = SCHEME
    jit: bool = False
    jit_note: str = ""
    stats: dict[str, Any] = dc_field(default_factory=dict)

    def record(self) -> dict[str, Any]:
        """What judged a trajectory, for a verdict or a results file (JSON-ready)."""
        return {
            "propagator": self.propagator,
            "scheme": self.scheme,
            "error_estimate": self.error_estimate,
            "error_point": self.error_point,
            "tol": self.tol,
            "status": self.status,
            "jit": self.jit,
            "substeps": self.stats.get("substeps"),
        }


@dataclass(frozen=True)
class _Intervals:
    """Per interval (K of them): length h (τ), field at its start H (K, 2) and slope dH (K, 2)
    (H₀, H₀/τ), coarse substeps n, start states Z0 (K, nx) and reset flags."""

    h: np.ndarray
    H: np.ndarray
    dH: np.ndarray
    n: np.ndarray
    Z0: np.ndarray
    reset: np.ndarray


@dataclass(frozen=True)
class _Pass:
    """One run over the intervals: the state at every interval end (K, nx), NaN from the first
    bad one (its index ``bad``, or None), and the substeps it took."""

    Z: np.ndarray
    bad: int | None
    substeps: int


def _coarse_substeps(model: SwimmerModel, frame: Frame, h: np.ndarray, H_abs: np.ndarray) -> np.ndarray:
    """n_k = ⌈h_k ρ(|H_k|)/COARSE_STEP_RATE⌉ ≥ 1, as floats (a huge field must not overflow)."""
    rate = stiffness(model, frame).rate(H_abs)
    return np.maximum(1.0, np.ceil(h * rate / COARSE_STEP_RATE))


def _columns(iv: _Intervals, mult: int, a: int, b: int, cum: np.ndarray) -> np.ndarray:
    """The substep columns a … b−1 of the run with mult·n_k substeps per interval."""
    j = np.arange(a, b)
    k = np.searchsorted(cum, j, side="right") - 1
    local = j - cum[k]
    n = iv.n[k] * mult
    hs = iv.h[k] / n
    nx = iv.Z0.shape[1]
    Q = np.empty((HEAD_ROWS + nx, j.size))
    Q[0] = hs
    Q[1:3] = (iv.H[k] + (local * hs)[:, None] * iv.dH[k]).T
    Q[3:5] = iv.dH[k].T
    Q[5] = (local == 0) & iv.reset[k]
    Q[HEAD_ROWS:] = iv.Z0[k].T
    return Q


def _bad_rows(Z: np.ndarray) -> np.ndarray:
    """Rows (…, nx) that are non-finite or beyond BLOWUP_LIMIT."""
    return ~np.all(np.isfinite(Z) & (np.abs(Z) <= BLOWUP_LIMIT), axis=-1)


def _sweep(funcs: ChunkFunctions, iv: _Intervals, mult: int, z0: np.ndarray, *, stop_on_bad: bool,
           progress: Callable[[int], None]) -> _Pass:
    """One run with mult·n_k substeps per interval, chunk by chunk; the states at interval
    ends. With ``stop_on_bad`` (one trajectory) it stops after the chunk where a state goes
    bad; otherwise (independent steps) bad steps are NaN and the others carry on."""
    n = (iv.n * mult).astype(np.int64)
    cum = np.concatenate([[0], np.cumsum(n)])
    ends = cum[1:] - 1
    total = int(cum[-1])
    K, nx = n.size, z0.size
    out = np.full((K, nx), np.nan)
    z = z0
    bad: int | None = None
    for a in range(0, total, CHUNK_SUBSTEPS):
        b = min(a + CHUNK_SUBSTEPS, total)
        states = call_chunk(funcs, z, _columns(iv, mult, a, b, cum))
        z = states[:, -1]
        k0, k1 = np.searchsorted(ends, a), np.searchsorted(ends, b)
        out[k0:k1] = states[:, ends[k0:k1] - a].T
        progress(b - a)
        if stop_on_bad and bool(_bad_rows(states.T).any()):
            rows = np.nonzero(_bad_rows(out[k0:k1]))[0]
            # else the bad state is inside the interval the chunk ends in (its end not reached)
            bad = int(k0 + rows[0]) if rows.size else min(k1, K - 1)
            out[bad:] = np.nan
            return _Pass(out, bad, b)
    if not stop_on_bad:
        out[_bad_rows(out)] = np.nan
    return _Pass(out, bad, total)


def _estimate(fine: np.ndarray, coarse: np.ndarray) -> np.ndarray:
    """ERROR_SAFETY·|fine − coarse|/(2^ORDER − 1), per entry; inf where only the coarse run
    failed (no estimate), NaN where the fine one did."""
    est = ERROR_SAFETY * np.abs(fine - coarse) / (2.0**ORDER - 1.0)
    return np.where(np.isnan(coarse) & ~np.isnan(fine), np.inf, est)


def _use_jit(jit: Jit, model: SwimmerModel, frame: Frame, substeps: float) -> bool:
    if jit == "auto":
        if substeps < JIT_AUTO_CACHE_MIN_SUBSTEPS:
            return False
        return substeps >= JIT_AUTO_MIN_SUBSTEPS or is_compiled_cached(model, frame)
    return bool(jit)


def _check_common(frame: str, tol: float, jit: Any, on_chunk: Any) -> float:
    if frame not in ("body", "lab"):
        raise ValueError(f"frame must be 'body' or 'lab', got {frame!r}")
    if jit not in (True, False, "auto"):
        raise ValueError(f"jit must be True, False or 'auto', got {jit!r}")
    if on_chunk is not None and not callable(on_chunk):
        raise ValueError(f"on_chunk must be callable or None, got {on_chunk!r}")
    return positive_number("tol", tol)


class _Progress:
    """Counts substeps for ``on_chunk(done, total)``; ``total`` grows when a run is added."""

    def __init__(self, on_chunk: ChunkCallback | None, total: int) -> None:
        self.on_chunk, self.done, self.total = on_chunk, 0, total

    def add_run(self, substeps: int) -> None:
        self.total += substeps

    def __call__(self, substeps: int) -> None:
        self.done += substeps
        if self.on_chunk is not None:
            self.on_chunk(self.done, max(self.total, self.done))


def _intervals(model: SwimmerModel, frame: Frame, grid: np.ndarray, H: np.ndarray, kind: FieldKind) -> _Intervals:
    h = np.diff(grid)
    K = h.size
    if kind == "pwc":
        H0, dH = H, np.zeros_like(H)
        H_abs = np.linalg.norm(H, axis=1)
    else:
        H0, dH = H[:-1], np.diff(H, axis=0) / h[:, None]
        H_abs = np.maximum(np.linalg.norm(H[:-1], axis=1), np.linalg.norm(H[1:], axis=1))
    n = _coarse_substeps(model, frame, h, H_abs)
    return _Intervals(h, H0, dH, n, np.zeros((K, model.nx)), np.zeros(K, dtype=bool))


def _budget_cut(n: np.ndarray) -> int:
    """How many leading intervals the first pair of runs can afford (MAX_SUBSTEPS_PER_PASS)."""
    over = np.nonzero(np.cumsum(2.0 * n) > MAX_SUBSTEPS_PER_PASS)[0]
    return int(over[0]) if over.size else n.size


def _select(iv: _Intervals, rows: slice | np.ndarray) -> _Intervals:
    """The intervals ``rows`` of ``iv`` (leading ones of a trajectory, or some steps)."""
    return _Intervals(iv.h[rows], iv.H[rows], iv.dH[rows], iv.n[rows], iv.Z0[rows], iv.reset[rows])


@dataclass(frozen=True)
class _Outcome:
    """What :func:`_refine` ends with: the finest run, its estimate per interval end (K, nx),
    the substeps of every run, and why it stopped short of the tolerance ("" if it did not)."""

    fine: _Pass
    est: np.ndarray
    passes: list[int]
    note: str

    @property
    def refinements(self) -> int:
        """Doublings beyond the first pair of runs."""
        return len(self.passes) - 2


def _refine(funcs: ChunkFunctions, iv: _Intervals, z0: np.ndarray, tol: float, prog: _Progress) -> _Outcome:
    """Runs with n, 2n, 4n … substeps until the estimate of the finest is ≤ tol, or the
    refinements or the substep budget run out."""
    coarse = _sweep(funcs, iv, 1, z0, stop_on_bad=True, progress=prog)
    mult, passes = 2, [coarse.substeps]
    while True:
        fine = _sweep(funcs, iv, mult, z0, stop_on_bad=True, progress=prog)
        passes.append(fine.substeps)
        est = _estimate(fine.Z, coarse.Z)
        if fine.bad is None and coarse.bad is None and float(np.max(est, initial=0.0)) <= tol:
            return _Outcome(fine, est, passes, "")
        next_total = 2 * mult * float(iv.n.sum())
        if len(passes) - 2 >= MAX_REFINEMENTS:
            return _Outcome(fine, est, passes, f"after {MAX_REFINEMENTS} refinements")
        if next_total > MAX_SUBSTEPS_PER_PASS:
            return _Outcome(fine, est, passes, f"the next run would exceed {MAX_SUBSTEPS_PER_PASS} substeps")
        coarse, mult = fine, 2 * mult
        prog.add_run(int(next_total))


def _result_nd(grid: np.ndarray, z0: np.ndarray, K: int, out: _Outcome, tol: float, budget_note: str,
               funcs: ChunkFunctions, stats: dict[str, Any]) -> PropagationResult:
    """The result record of a run over the first K intervals of ``grid`` (all of them unless
    the substep budget cut the horizon, as ``budget_note`` says)."""
    Z = np.full((grid.size, z0.size), np.nan)
    Z[0] = z0
    Z[1 : K + 1] = out.fine.Z
    err = np.zeros(grid.size)
    err[1 : K + 1] = np.max(out.est, axis=1, initial=0.0)
    point = np.zeros(grid.size)
    point[1 : K + 1] = np.hypot(out.est[:, 0], out.est[:, 1])
    bad = out.fine.bad if out.fine.bad is not None else (K if K < grid.size - 1 else None)
    status, message, t_fail = "completed", "", None
    if bad is not None:
        Z[bad + 1 :] = np.nan
        err[bad + 1 :] = point[bad + 1 :] = np.nan
        status, t_fail = "integrator_failed", float(grid[bad])
        message = budget_note or f"non-finite or blown-up state (beyond {BLOWUP_LIMIT:g}) after t = {grid[bad]:.6g}"
    estimate = float(np.max(err[~np.isnan(err)], initial=0.0))
    if status == "completed" and estimate > tol:
        status, message = ABOVE_TOLERANCE, f"error estimate {estimate:.3g} above tol {tol:.3g} {out.note}"
    return PropagationResult(
        grid, Z, status == "completed", status, message, t_fail, estimate,
        float(np.max(point[~np.isnan(point)], initial=0.0)), err, tol,
        jit=funcs.compiled, jit_note=funcs.note, stats=stats,
    )


def _checked_state(model: SwimmerModel, Z0: np.ndarray) -> np.ndarray:
    z0 = np.asarray(Z0, dtype=float).ravel()
    if z0.shape != (model.nx,):
        raise ValueError(f"Z0 must have {model.nx} entries, got {z0.shape[0]}")
    if not np.all(np.isfinite(z0)):
        raise ValueError(f"Z0 must be finite, got {z0}")
    return z0


def propagate_nd(
    model: SwimmerModel,
    Z0: np.ndarray,
    t: np.ndarray,
    H: np.ndarray,
    *,
    frame: Frame = "body",
    kind: FieldKind = "pwc",
    tol: float = DEFAULT_TOL,
    jit: Jit = "auto",
    on_chunk: ChunkCallback | None = None,
) -> PropagationResult:
    """Propagate the nondimensional swimmer (t in τ, Z in ℓ and rad, H in H₀).

    Args:
        model: the swimmer's Functions (``dynamics`` or ``dynamics_lab`` are integrated).
        Z0: the state at t[0].
        t: output and switch times, strictly increasing.
        H: field rows: (K, 2) or (K+1, 2) for "pwc" (row k on [t_k, t_{k+1})), (K+1, 2) for
            "pwl" (linear between the rows), in the frame ``frame``.
        tol: bound on the estimated global error of the state (ℓ and rad).
        jit: compile the stepping Functions (True), not (False), or "auto": when the run is
            long enough to pay for a compile or the library is already in the disk cache.
        on_chunk: called as on_chunk(done, total) (substeps) between compiled calls; what it
            raises propagates.
    """
    tol = _check_common(frame, tol, jit, on_chunk)
    if kind not in ("pwc", "pwl"):
        raise ValueError(f"kind must be 'pwc' or 'pwl', got {kind!r}")
    grid = time_grid(t)
    z0 = _checked_state(model, Z0)
    iv = _intervals(model, frame, grid, field_samples(H, grid.size, kind), kind)
    K = _budget_cut(iv.n)
    budget_note = ""
    if K < iv.n.size:
        budget_note = f"the field after t = {grid[K]:.6g} needs more than {MAX_SUBSTEPS_PER_PASS} substeps a run"
        iv = _select(iv, slice(0, K))
    funcs = chunk_functions(model, frame, _use_jit(jit, model, frame, 3.0 * float(iv.n.sum())))
    if K == 0:
        out = _Outcome(_Pass(np.zeros((0, model.nx)), None, 0), np.zeros((0, model.nx)), [], "")
    else:
        out = _refine(funcs, iv, z0, tol, _Progress(on_chunk, int(3 * iv.n.sum())))
    fine_mult = 2 ** (out.refinements + 1)
    st = stiffness(model, frame)
    stats: dict[str, Any] = {
        "substeps": int(out.fine.substeps),
        "min": int(iv.n.min() * fine_mult) if K else 0,
        "max": int(iv.n.max() * fine_mult) if K else 0,
        "h_min": float(np.min(iv.h / (iv.n * fine_mult))) if K else 0.0,
        "h_max": float(np.max(iv.h / (iv.n * fine_mult))) if K else 0.0,
        "passes": out.passes,
        "refinements": max(out.refinements, 0),
        "stiffness": [st.rho0, st.rho1],
    }
    return _result_nd(grid, z0, K, out, tol, budget_note, funcs, stats)


def propagate(
    params: SwimmerParams | SwimmerModel,
    Z0: np.ndarray,
    t: np.ndarray,
    H: np.ndarray,
    *,
    frame: Frame = "body",
    kind: FieldKind = "pwc",
    tol: float = DEFAULT_TOL,
    jit: Jit = "auto",
    on_chunk: ChunkCallback | None = None,
) -> PropagationResult:
    """:func:`propagate_nd` in physical units: Z0 (x μm, y μm, θ rad, α rad …), t in s, H in mT
    (rows as for :func:`propagate_nd`); the result has t and t_fail in s, Z in μm and rad, and
    ``error_point`` in μm (``error_estimate`` and ``tol`` stay in ℓ and rad)."""
    model = as_model(params, "params")
    sc = model.params.scales
    z0 = np.asarray(Z0, dtype=float).ravel().copy()
    if z0.shape == (model.nx,):
        z0[:2] /= sc.length_um
    grid = time_grid(t) / sc.time_s
    Hn = np.asarray(H, dtype=float) / sc.field_mT
    res = propagate_nd(model, z0, grid, Hn, frame=frame, kind=kind, tol=tol, jit=jit, on_chunk=on_chunk)
    Z = res.Z.copy()
    Z[:, :2] *= sc.length_um
    t_fail = None if res.t_fail is None else res.t_fail * sc.time_s
    return PropagationResult(
        res.t * sc.time_s, Z, res.success, res.status, res.message, t_fail, res.error_estimate,
        res.error_point * sc.length_um, res.error_per_time, res.tol, res.propagator, res.scheme,
        res.jit, res.jit_note, res.stats,
    )


@dataclass(frozen=True)
class StepsResult:
    """Independent steps (:func:`propagate_steps`), nondimensional.

    Attributes:
        Z: the end state of every step (K, nx); NaN rows where a step blew up.
        error: the estimated error of each end state (K,), ℓ and rad (largest entry).
        success: True when every step is finite and within ``tol``.
        tol: the tolerance asked for; jit, jit_note and stats as in :class:`PropagationResult`.
    """

    Z: np.ndarray
    error: np.ndarray
    success: bool
    tol: float
    jit: bool
    jit_note: str
    stats: dict[str, Any]


def propagate_steps(
    model: SwimmerModel,
    Z_starts: np.ndarray,
    h: np.ndarray | float,
    H: np.ndarray,
    *,
    frame: Frame = "body",
    tol: float = DEFAULT_TOL,
    jit: Jit = "auto",
) -> StepsResult:
    """Independent steps, nondimensional: from each state Z_starts[k] over h[k] (τ) under the
    constant field H[k] (H₀, in ``frame``), all in the same compiled calls (the analogue of
    :func:`models.simulate.simulate_steps`; the dynamics do not depend on time, so no start
    times). Each step is refined by itself until its estimate is ≤ tol."""
    tol = _check_common(frame, tol, jit, None)
    Zs = np.atleast_2d(np.asarray(Z_starts, dtype=float))
    K = Zs.shape[0]
    if Zs.shape[1] != model.nx:
        raise ValueError(f"Z_starts must have {model.nx} columns, got shape {Zs.shape}")
    hk = np.asarray(h, dtype=float).ravel()
    if hk.size == 1:
        hk = np.full(K, float(hk[0]))
    if hk.shape != (K,):
        raise ValueError(f"h must be one length or {K} of them, got shape {np.shape(h)}")
    Hk = np.asarray(H, dtype=float)
    if Hk.shape != (K, 2):
        raise ValueError(f"H must have shape ({K}, 2), got {Hk.shape}")
    for name, arr in (("Z_starts", Zs), ("h", hk), ("H", Hk)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be finite")
    if np.any(hk <= 0):
        raise ValueError(f"h must be positive, got {hk[hk <= 0][0]!r}")
    n = _coarse_substeps(model, frame, hk, np.linalg.norm(Hk, axis=1))
    if 2.0 * float(n.sum()) > MAX_SUBSTEPS_PER_PASS:
        raise ValueError(f"the steps need {2.0 * float(n.sum()):.3g} substeps, more than {MAX_SUBSTEPS_PER_PASS}")
    iv = _Intervals(hk, Hk, np.zeros_like(Hk), n, Zs, np.ones(K, dtype=bool))
    funcs = chunk_functions(model, frame, _use_jit(jit, model, frame, 3.0 * float(n.sum())))
    quiet = _Progress(None, 0)
    coarse = _sweep(funcs, iv, 1, Zs[0], stop_on_bad=False, progress=quiet).Z
    Z = _sweep(funcs, iv, 2, Zs[0], stop_on_bad=False, progress=quiet).Z
    err = np.max(_estimate(Z, coarse), axis=1)
    mult = np.full(K, 2, dtype=np.int64)
    for _ in range(MAX_REFINEMENTS):
        todo = np.nonzero(~(err <= tol))[0]  # above tol, or no estimate (NaN, inf)
        if todo.size == 0 or 2.0 * float(np.sum(mult[todo] * n[todo])) > MAX_SUBSTEPS_PER_PASS:
            break
        sub = _select(iv, todo)
        sub = _Intervals(sub.h, sub.H, sub.dH, sub.n * mult[todo], sub.Z0, sub.reset)
        finer = _sweep(funcs, sub, 2, Zs[0], stop_on_bad=False, progress=quiet).Z
        err[todo] = np.max(_estimate(finer, Z[todo]), axis=1)
        Z[todo] = finer
        mult[todo] *= 2
    stats = {"substeps": int(np.sum(mult * n)), "min": int(np.min(mult * n)), "max": int(np.max(mult * n)),
             "h_min": float(np.min(hk / (mult * n))), "h_max": float(np.max(hk / (mult * n))),
             "refined_steps": int(np.count_nonzero(mult > 2))}
    return StepsResult(Z, err, bool(np.all(err <= tol)), tol, funcs.compiled, funcs.note, stats)


__all__ = [
    "DEFAULT_TOL",
    "PROPAGATOR",
    "SCHEME",
    "PropagationResult",
    "StepsResult",
    "propagate",
    "propagate_nd",
    "propagate_steps",
]
