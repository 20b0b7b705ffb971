"""The record of one stroke: :class:`Gait` (physical units).

A *gait* is one period P of a field that is fixed in the lab (the coils make it), written in
the frame of S1 at the cycle start (the *start frame*: the lab frame when the cycle starts at
θ = 0), piecewise constant on N control intervals, with the periodic shape it drives and the
rigid motion g = (Δx, Δy, Δθ) of the tracked point and of S1's heading over one cycle, in the
start frame. By the invariance of the paper's Remark 1, a cycle started at the pose
(x, y, θ) with the lab field r_θ H_start(t) moves the pose to (x, y) + r_θ (Δx, Δy),
θ + Δθ, provided it starts from the gait's start shape.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from models.frames import rotation
from models.params import SwimmerParams
from models.swimmer import build_model
from models.validation import nonnegative_number, positive_number, real_number
from ocp.gait.problem import GAIT_NAME_PATTERN, optional_tuple
from ocp.gait.verify import resimulate_cycles
from ocp.solution import Solution
from ocp.verdict import Verdict


def readonly_rows(a: Any, shape_tail: tuple[int, ...], name: str) -> np.ndarray:
    """``a`` as a read-only float array of shape (K+1, *shape_tail), finite (ValueError naming ``name``)."""
    arr = np.array(a, dtype=float)
    if arr.ndim != 1 + len(shape_tail) or arr.shape[1:] != shape_tail:
        raise ValueError(f"{name} must have shape (K+1, {', '.join(map(str, shape_tail))}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Gait:
    """One stroke (physical units; see the module doc for the frames).

    Attributes:
        name: a file name.
        params: the swimmer.
        hmax_mT: the bound it was optimised under (mT).
        period_s: P (s).
        t_s: (K+1,) sample times over one cycle, 0 … P.
        H_start_mT: (K+1, 2) field in the start frame (mT), piecewise constant: row k is
            applied on [t_k, t_{k+1}); the last row repeats the one before.
        alpha_start_rad: the shape at the cycle start (and, periodic, at its end).
        g: (Δx μm, Δy μm, Δθ rad) over one cycle, in the start frame, from the CVODES
            re-simulation of one cycle from the start state.
        energy_mT2_s: ∫|H|² dt over one cycle (exact for the piecewise-constant field).
        Z: (K+1, n+2) states at ``t_s`` over one cycle from the start state (CVODES), or None.
        status: Ipopt's return status of the solve ("" when not from a solve).
        verified: True only when the re-simulation checks of :mod:`ocp.gait.verify` passed.
        verification: the figures of those checks (see :func:`ocp.gait.verify.verify_gait`).
        judgement: the verdict record (:class:`ocp.verdict.Verdict`, kind "gait") built from
            them (None for a gait that was not solved here, e.g. one made by hand).
        problem: the GaitProblem's description (JSON-ready).
        stats: solver statistics (iterations, times, objective, grid).
    """

    name: str
    params: SwimmerParams
    hmax_mT: float
    period_s: float
    t_s: np.ndarray
    H_start_mT: np.ndarray
    alpha_start_rad: tuple[float, ...]
    g: tuple[float, float, float]
    energy_mT2_s: float
    Z: np.ndarray | None = None
    status: str = ""
    verified: bool = False
    verification: Mapping[str, Any] = field(default_factory=dict)
    problem: Mapping[str, Any] = field(default_factory=dict)
    stats: Mapping[str, Any] = field(default_factory=dict)
    judgement: Verdict | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        if self.judgement is not None and bool(self.judgement.verified) != bool(self.verified):
            raise ValueError(f"gait {self.name!r}: verified={self.verified!r} but its judgement says {self.judgement.reason!r}")
        if not isinstance(self.name, str) or not GAIT_NAME_PATTERN.match(self.name):
            raise ValueError(f"gait name must be a file name (letters, digits, _ . + -), got {self.name!r}")
        if not isinstance(self.params, SwimmerParams):
            raise ValueError(f"params must be a SwimmerParams, got {type(self.params).__name__}")
        object.__setattr__(self, "hmax_mT", positive_number("hmax_mT", self.hmax_mT))
        object.__setattr__(self, "period_s", positive_number("period_s", self.period_s))
        t = np.array(self.t_s, dtype=float).ravel()
        if t.size < 2 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise ValueError("t_s must be at least 2 finite, strictly increasing times")
        if abs(t[0]) > 0 or not math.isclose(t[-1], self.period_s, rel_tol=1e-9):
            raise ValueError(f"t_s must run from 0 to period_s={self.period_s!r}, got {t[0]!r} … {t[-1]!r}")
        t.setflags(write=False)
        object.__setattr__(self, "t_s", t)
        H = readonly_rows(self.H_start_mT, (2,), "H_start_mT")
        if H.shape[0] != t.size:
            raise ValueError(f"H_start_mT must have {t.size} rows (one per time), got {H.shape[0]}")
        object.__setattr__(self, "H_start_mT", H)
        a = optional_tuple("alpha_start_rad", self.alpha_start_rad, self.params.n_joints)
        object.__setattr__(self, "alpha_start_rad", a)
        object.__setattr__(self, "g", optional_tuple("g", self.g, 3))
        object.__setattr__(self, "energy_mT2_s", nonnegative_number("energy_mT2_s", self.energy_mT2_s))
        if self.Z is not None:
            Z = readonly_rows(self.Z, (self.params.n_states,), "Z")
            if Z.shape[0] != t.size:
                raise ValueError(f"Z must have {t.size} rows (one per time), got {Z.shape[0]}")
            object.__setattr__(self, "Z", Z)

    # ---- derived figures ---------------------------------------------------------------
    @property
    def verdict(self) -> str:
        """The verdict's text ("verified", "unverified: …", "solver failed: …")."""
        if self.judgement is not None:
            return self.judgement.reason
        return "verified" if self.verified else "unverified: no verdict record"

    @property
    def n_intervals(self) -> int:
        """Number of piecewise-constant field intervals K."""
        return int(self.t_s.size - 1)

    @property
    def distance_um(self) -> float:
        """|(Δx, Δy)| per cycle (μm)."""
        return float(math.hypot(self.g[0], self.g[1]))

    @property
    def speed_um_per_s(self) -> float:
        """Mean speed of the tracked point, |(Δx, Δy)|/P (μm/s)."""
        return self.distance_um / self.period_s

    @property
    def direction_rad(self) -> float:
        """atan2(Δy, Δx): the direction of travel in the start frame (rad)."""
        return float(math.atan2(self.g[1], self.g[0]))

    @property
    def turn_rad(self) -> float:
        """Δθ per cycle (rad)."""
        return float(self.g[2])

    @property
    def turn_rate_rad_per_s(self) -> float:
        """Δθ/P (rad/s)."""
        return self.turn_rad / self.period_s

    @property
    def energy_per_distance_mT2_s_per_um(self) -> float:
        """Energy per unit distance (mT²·s/μm); inf for a gait that does not move."""
        d = self.distance_um
        return self.energy_mT2_s / d if d > 0 else math.inf

    @property
    def max_field_mT(self) -> float:
        """max_k |H_k| (mT)."""
        return float(np.max(np.linalg.norm(self.H_start_mT[:-1], axis=1)))

    def lab_field_mT(self, theta_rad: float = 0.0) -> np.ndarray:
        """The field rows (mT) of a cycle started at heading ``theta_rad``: r_θ H_start."""
        return self.H_start_mT @ rotation(real_number("theta_rad", theta_rad)).T

    def start_state(self, x_um: float = 0.0, y_um: float = 0.0, theta_rad: float = 0.0) -> np.ndarray:
        """(x, y, θ, α_start) (μm, rad): where a cycle of this gait starts."""
        return np.array([x_um, y_um, theta_rad, *self.alpha_start_rad], dtype=float)

    def compose(self, pose: tuple[float, float, float]) -> tuple[float, float, float]:
        """The pose (x μm, y μm, θ rad) after one cycle started at ``pose`` (Remark 1)."""
        x, y, th = (real_number(f"pose[{i}]", v) for i, v in enumerate(pose))
        dx, dy = rotation(th) @ np.array(self.g[:2])
        return (x + float(dx), y + float(dy), th + self.turn_rad)

    def simulate_cycles(self, cycles: int, Z0: Any = None, heading_rad: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Re-simulate ``cycles`` repetitions with CVODES, the open-loop lab field
        r_{φ + kΔθ} H_start in cycle k (φ = ``heading_rad``, the heading the first cycle is
        planned for), from Z0 (physical; default the gait's start state at the origin with
        θ = φ); returns (t s, Z) at every field switch. Raises ValueError if CVODES fails."""
        phi = real_number("heading_rad", heading_rad)
        if Z0 is None:
            Z0 = self.start_state(theta_rad=phi)
        if isinstance(cycles, bool) or not isinstance(cycles, (int, np.integer)) or cycles < 1:
            raise ValueError(f"cycles must be a positive integer, got {cycles!r}")
        sc = self.params.scales
        z0 = np.array(Z0, dtype=float).ravel()
        if z0.shape != (self.params.n_states,):
            raise ValueError(f"Z0 must have {self.params.n_states} entries, got {z0.shape[0]}")
        z0 = z0.copy()
        z0[:2] /= sc.length_um
        model = build_model(self.params)
        t_cycle = self.t_s / sc.time_s
        H = self.H_start_mT[:-1] @ rotation(phi).T / sc.field_mT
        Z, ok, msg = resimulate_cycles(model, t_cycle, H, self.turn_rad, z0, int(cycles))
        if not ok:
            raise ValueError(f"gait {self.name!r}: CVODES failed: {msg}")
        Z = Z.copy()
        Z[:, :2] *= sc.length_um
        t = np.concatenate([[0.0]] + [k * self.period_s + self.t_s[1:] for k in range(int(cycles))])
        return t, Z

    def summary(self) -> dict[str, Any]:
        """The figures of merit (JSON-ready)."""
        return {
            "name": self.name,
            "period_s": self.period_s,
            "period_tau": self.period_s / self.params.scales.time_s,
            "speed_um_per_s": self.speed_um_per_s,
            "direction_rad": self.direction_rad,
            "turn_rad": self.turn_rad,
            "turn_rate_rad_per_s": self.turn_rate_rad_per_s,
            "distance_um": self.distance_um,
            "energy_mT2_s": self.energy_mT2_s,
            "energy_per_distance_mT2_s_per_um": self.energy_per_distance_mT2_s_per_um,
            "max_field_mT": self.max_field_mT,
            "hmax_mT": self.hmax_mT,
            "verified": bool(self.verified),
        }

    def solution(self) -> Solution:
        """One cycle from the start state as a :class:`Solution` (method "gait"): body-frame
        rows r_{−θ(t_k)} H_start,k (so that ``H_lab`` gives the start-frame rows back)."""
        if self.Z is None:
            raise ValueError(f"gait {self.name!r} has no states Z (not re-simulated)")
        H_body = np.einsum("kji,kj->ki", rotation(self.Z[:, 2]), self.H_start_mT)  # r_{−θ} H = r_θᵀ H
        model_free_D = self.verification.get("D_cycle") if self.verification else None
        D = np.asarray(model_free_D, dtype=float) if model_free_D is not None else np.full(self.t_s.size, np.nan)
        return Solution(
            method="gait",
            params=self.params,
            t=np.array(self.t_s),
            Z=np.array(self.Z),
            H=H_body,
            D=D,
            status=self.status or ("verified" if self.verified else "unverified"),
            success=bool(self.verified),
            control="piecewise_constant",
            energy_mT2_s=self.energy_mT2_s,
            stats={"gait": self.summary()},
            field_frame="lab",  # the start-frame rows are what a coil applies (from heading 0: the lab)
        )

    def to_dict(self) -> dict[str, Any]:
        """The library.json entry (everything but the per-sample columns of the CSV)."""
        return {
            **self.summary(),
            "file": f"{self.name}.csv",
            "alpha_start_rad": list(self.alpha_start_rad),
            "g": {"dx_um": self.g[0], "dy_um": self.g[1], "dtheta_rad": self.g[2]},
            "n_intervals": self.n_intervals,
            "status": self.status,
            "verification": {k: v for k, v in dict(self.verification).items() if k != "D_cycle"},
            "D_cycle": None if not self.verification else self.verification.get("D_cycle"),
            "problem": dict(self.problem),
            "stats": dict(self.stats),
            "judgement": None if self.judgement is None else self.judgement.to_dict(),
        }


__all__ = ["Gait", "readonly_rows"]
