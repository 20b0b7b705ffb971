"""The stepping machinery of :mod:`models.propagate`: one substep as a CasADi Function, run
over thousands of substeps per compiled call, and the stiffness bound that sizes substeps.

* **Scheme.** One substep of the explicit 8th-order Runge–Kutta solution of Dormand and
  Prince (DOP853, 12 stages; the tableau of :class:`scipy.integrate.DOP853`) on the model's
  own CasADi right-hand side (``dynamics`` for a field in S1's frame, ``dynamics_lab`` for
  a lab field; nothing of the physics is written here). Its stability region holds the
  disc |hλ| ≤ 5.9 of the left half-plane (``STABILITY_RADIUS``).
* **Field.** A substep's column q = (h, H, Ḣ, reset, z₀): the field at stage i is
  H + c_i h Ḣ (piecewise constant: Ḣ = 0; piecewise linear between samples: the slope);
  with reset = 1 the substep starts from z₀ instead of the carried state (independent steps
  from given states in the same call).
* **Chunks.** ``mapaccum`` of the substep over ``CHUNK_SUBSTEPS`` (and
  ``SMALL_CHUNK_SUBSTEPS`` for a remainder) columns: one call carries the state through a
  whole chunk and returns the state after every substep. Both sizes are compiled into one
  shared library with the on-disk cache of :mod:`models.compile`, or run on CasADi's
  interpreter when compiling is not asked or fails.
* **Stiffness.** The largest |eigenvalue| of ∂Ż/∂Z grows linearly with |H| (the magnetic
  torques stiffen the shape and, in the lab frame, the heading): ρ(H) ≤ ρ₀ + ρ₁|H|, with ρ₀
  and ρ₁ measured on the model's own Jacobian over a grid of shapes and field directions.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Literal

import casadi as ca
import numpy as np
from scipy.integrate import DOP853

from models.compile import JitFunctions, c_source, compiled_or_interpreted, is_cached
from models.params import SwimmerParams
from models.swimmer import SwimmerModel

Frame = Literal["body", "lab"]

ORDER: int = int(DOP853.order)
"""Order of the scheme's solution (8): the step-doubling estimate divides by 2^ORDER − 1."""
STABILITY_RADIUS: float = 5.9
"""|hλ| within which the scheme is stable in every direction of the left half-plane: its
stability function |R(z)| = |1 + z bᵀ(I − zA)⁻¹1|, from the tableau, stays ≤ 1 up to |z| = 5.96
on the imaginary axis, 6.27–6.77 in between and 6.39 on the negative real axis."""
HEAD_ROWS: int = 6
"""Rows of a substep's column before z₀: h, H (2), Ḣ (2), reset; the column has HEAD_ROWS + nx."""
CHUNK_SUBSTEPS: int = 8192
"""Substeps per compiled call: 40 ms compiled (4.9 μs a substep), 0.35 s interpreted (42 μs),
so a call stays well under a second and a callback between calls stays responsive."""
SMALL_CHUNK_SUBSTEPS: int = 256
"""Substeps per call for what is left after the full chunks (a chunk is padded with empty
substeps: at most this many are wasted)."""
JIT_COMPILER: str = "gcc"
"""C compiler of the stepping Functions (looked up on PATH)."""
JIT_FLAGS: tuple[str, ...] = ("-O1", "-shared", "-fPIC")
"""Compiler flags. Measured on the three-link chunk (7.5k operations a substep): -O0 11.0 μs a
substep (0.4 s to compile), -O1 4.9 μs (1.0 s), -O2 4.8 μs (1.4 s), -O3 5.4 μs (1.4 s)."""
STIFFNESS_SHAPE_LIMIT_RAD: float = 2.9
"""The shape grid of the stiffness bound covers |α_i| ≤ this (rad): the feasible shapes, short of
the folded ones at ±π where segments overlap."""
STIFFNESS_GRID: int = 11
"""Points per shape angle of the stiffness grid."""
STIFFNESS_DIRECTIONS: int = 6
"""Field directions of the stiffness grid (evenly spaced over the circle)."""
STIFFNESS_PROBES: tuple[float, ...] = (1.0, 10.0, 100.0, 1000.0)
"""Field magnitudes (H₀) at which ρ₁ is measured: the slope (ρ − ρ₀)/|H| rises towards its
asymptote with |H|; 1000 H₀ (5e5 mT) lies beyond any field a plan applies."""
STIFFNESS_MARGIN: float = 1.1
"""Factor on the measured ρ₀ and ρ₁ for shapes between the grid points."""


@dataclass(frozen=True)
class ModelKey:
    """Hashable by the swimmer's parameters (its Functions are derived from them alone),
    carrying the model that builds the stepping Functions the first time."""

    params: SwimmerParams
    model: SwimmerModel = field(compare=False, hash=False)


def key_of(model: SwimmerModel) -> ModelKey:
    """The cache key of a model's stepping Functions."""
    return ModelKey(model.params, model)


def substep_function(model: SwimmerModel, frame: Frame) -> ca.Function:
    """One DOP853 substep (z, q) → z⁺ (see the module docstring for q), nondimensional."""
    nx = model.nx
    dyn = model.dynamics if frame == "body" else model.dynamics_lab
    A, B, C = DOP853.A, DOP853.B, DOP853.C
    z = ca.SX.sym("z", nx)
    q = ca.SX.sym("q", HEAD_ROWS + nx)
    h, H0, dH = q[0], q[1:3], q[3:5]
    x = ca.if_else(q[5], q[HEAD_ROWS:], z)
    ks: list[ca.SX] = []
    for i in range(B.size):
        xi = x
        for j in range(i):
            if A[i, j] != 0.0:
                xi = xi + (h * float(A[i, j])) * ks[j]
        ks.append(dyn(xi, H0 + (float(C[i]) * h) * dH))
    out = x
    for i in range(B.size):
        if B[i] != 0.0:
            out = out + (h * float(B[i])) * ks[i]
    return ca.Function(f"dop853_{frame}", [z, q], [out], ["z", "q"], ["z_next"])


def _chunk_name(frame: Frame, size: int) -> str:
    return f"dop853_{frame}_x{size}"


@functools.lru_cache(maxsize=16)
def _interpreted(key: ModelKey, frame: Frame) -> dict[int, ca.Function]:
    step = substep_function(key.model, frame)
    return {n: step.mapaccum(_chunk_name(frame, n), n) for n in (CHUNK_SUBSTEPS, SMALL_CHUNK_SUBSTEPS)}


@functools.lru_cache(maxsize=16)
def _source(key: ModelKey, frame: Frame) -> str:
    return c_source(list(_interpreted(key, frame).values()), _library(frame))


def _library(frame: Frame) -> str:
    """The library's name (its file name adds the hash of its source: one per swimmer)."""
    return f"dop853_{frame}"


def is_compiled_cached(model: SwimmerModel, frame: Frame) -> bool:
    """True when the compiled chunk Functions of (model, frame) are in the on-disk cache."""
    key = key_of(model)
    return is_cached({_library(frame): _source(key, frame)}, JIT_COMPILER, JIT_FLAGS)


@functools.lru_cache(maxsize=16)
def _compiled(key: ModelKey, frame: Frame) -> JitFunctions:
    """Compiled once per process (a failure too: not retried in the same process)."""
    return compiled_or_interpreted(_library(frame), list(_interpreted(key, frame).values()), JIT_COMPILER, JIT_FLAGS)


def clear_caches() -> None:
    """Forget the stepping Functions and stiffness bounds built (and libraries loaded) in this
    process: the next run builds them as a fresh process would (benchmarks measure both)."""
    for f in (_interpreted, _source, _compiled, _stiffness):
        f.cache_clear()


@dataclass(frozen=True)
class ChunkFunctions:
    """The chunk Functions of one model and frame, by chunk size.

    Attributes:
        by_size: chunk size → Function (z, Q (HEAD_ROWS + nx, size)) → states after each substep.
        compiled: True when they run compiled code.
        note: "compiled", "loaded from the cache", "not asked", or why compiling failed.
    """

    by_size: dict[int, ca.Function]
    compiled: bool
    note: str


def chunk_functions(model: SwimmerModel, frame: Frame, jit: bool) -> ChunkFunctions:
    """The chunk Functions, compiled when ``jit`` (falling back to the interpreter, with the
    reason, when no compiler works), memoised per process."""
    key = key_of(model)
    interp = _interpreted(key, frame)
    if not jit:
        return ChunkFunctions(interp, False, "not asked")
    res = _compiled(key, frame)
    if not res.compiled:
        return ChunkFunctions(interp, False, res.note)
    by_size = {n: res.functions[_chunk_name(frame, n)] for n in interp}
    return ChunkFunctions(by_size, True, res.note)


@dataclass(frozen=True)
class Stiffness:
    """ρ(H) = rho0 + rho1·|H| bounds the spectral radius of ∂Ż/∂Z (1/τ, |H| in H₀)."""

    rho0: float
    rho1: float

    def rate(self, H_abs: np.ndarray) -> np.ndarray:
        """The bound at field magnitudes ``H_abs`` (H₀), in 1/τ."""
        return self.rho0 + self.rho1 * np.asarray(H_abs, dtype=float)


@functools.lru_cache(maxsize=64)
def _stiffness(key: ModelKey, frame: Frame) -> Stiffness:
    model = key.model
    dyn = model.dynamics if frame == "body" else model.dynamics_lab
    Z = ca.SX.sym("Z", model.nx)
    H = ca.SX.sym("H", 2)
    jac = ca.Function("stiffness_jacobian", [Z, H], [ca.jacobian(dyn(Z, H), Z)])
    a = np.linspace(-STIFFNESS_SHAPE_LIMIT_RAD, STIFFNESS_SHAPE_LIMIT_RAD, STIFFNESS_GRID)
    shapes = np.array(np.meshgrid(*([a] * model.params.n_joints), indexing="ij")).reshape(model.params.n_joints, -1).T
    phi = 2.0 * math.pi * np.arange(STIFFNESS_DIRECTIONS) / STIFFNESS_DIRECTIONS
    dirs = np.column_stack([np.cos(phi), np.sin(phi)])
    mags = np.array((0.0, *STIFFNESS_PROBES))
    n_s, n_d, n_m = shapes.shape[0], dirs.shape[0], mags.size
    Zs = np.zeros((n_m, n_d, n_s, model.nx))
    Zs[..., 3:] = shapes[None, None]
    Hs = np.broadcast_to(mags[:, None, None, None] * dirs[None, :, None, :], (n_m, n_d, n_s, 2))
    N = n_m * n_d * n_s
    J = np.array(jac.map(N)(Zs.reshape(N, -1).T, Hs.reshape(N, 2).T)).reshape(model.nx, N, model.nx).transpose(1, 0, 2)
    rho = np.max(np.abs(np.linalg.eigvals(J)), axis=1).reshape(n_m, n_d * n_s)
    rho0 = float(np.max(rho[0]))
    rho1 = float(np.max((rho[1:] - rho0) / mags[1:, None]))
    return Stiffness(STIFFNESS_MARGIN * rho0, STIFFNESS_MARGIN * max(rho1, 0.0))


def stiffness(model: SwimmerModel, frame: Frame) -> Stiffness:
    """The stiffness bound of (model, frame), measured once per process."""
    return _stiffness(key_of(model), frame)


def call_chunk(funcs: ChunkFunctions, z: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """The states (nx, m) after each of the m = Q.shape[1] ≤ CHUNK_SUBSTEPS substeps, from z:
    one full chunk, or small chunks for fewer substeps (the last padded with empty
    substeps, h = 0, whose states are dropped)."""
    n = Q.shape[1]
    if n == CHUNK_SUBSTEPS:
        return np.asarray(funcs.by_size[CHUNK_SUBSTEPS](z, Q))
    if n > CHUNK_SUBSTEPS:
        raise ValueError(f"a chunk holds at most {CHUNK_SUBSTEPS} substeps, got {n}")
    out = np.empty((z.size, n))
    small = funcs.by_size[SMALL_CHUNK_SUBSTEPS]
    for a in range(0, n, SMALL_CHUNK_SUBSTEPS):
        b = min(a + SMALL_CHUNK_SUBSTEPS, n)
        cols = Q[:, a:b]
        if b - a < SMALL_CHUNK_SUBSTEPS:
            cols = np.hstack([cols, np.zeros((Q.shape[0], SMALL_CHUNK_SUBSTEPS - (b - a)))])
        out[:, a:b] = np.asarray(small(z, cols))[:, : b - a]
        z = out[:, b - 1]
    return out


__all__ = [
    "CHUNK_SUBSTEPS",
    "HEAD_ROWS",
    "JIT_COMPILER",
    "JIT_FLAGS",
    "ORDER",
    "SMALL_CHUNK_SUBSTEPS",
    "STABILITY_RADIUS",
    "ChunkFunctions",
    "Stiffness",
    "call_chunk",
    "chunk_functions",
    "clear_caches",
    "is_compiled_cached",
    "key_of",
    "stiffness",
    "substep_function",
]
