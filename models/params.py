"""Swimmer parameters: the physical description of an N-link magnetic swimmer.

All fields are in the paper's Table units (see :mod:`models.units`). The number of
links is ``len(magnetization_A_um2)``; there is one joint (stiffness, rest angle)
between consecutive links.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from models.units import Scales, scales_from_table_units
from models.validation import real_number

# The paper's Table (Section IV), in the Table's units.
TABLE_LENGTH_UM: float = 10.0
TABLE_ETA_N_S_PER_M2: float = 12.4e-3
TABLE_XI_N_S_PER_M2: float = 6.2e-3
TABLE_MAGNETIZATION_A_UM2: tuple[float, float, float] = (1.6, 2.4, 3.2)
TABLE_STIFFNESS_N_UM: float = 8.3e-7
DEFAULT_ALPHA0_RAD: float = math.pi / 4
"""Rest angle of the second joint when none is given (the paper leaves α0 open)."""
RATIO_RANGE: float = 1e50
"""Largest ratio allowed between two drag coefficients, two magnetisations or two
stiffnesses (the nondimensional model's parameters ξ/η, M_i/M₁, κ_j/κ₁). D is quadratic
in the magnetisations and M⁻¹ holds products of up to four drag terms, so ratios within
1e±50 keep every product within 1e±200, inside a double's range (1e±308); beyond it the
model's values overflow to inf or NaN."""
DRAG_RATIO_RANGE: float = 1e8
"""Largest ratio ξ/η (or η/ξ) allowed. For ξ ≫ η the products of drag terms in D cancel
down to O(η/ξ), and D's rounding error grows like (ξ/η)·eps: measured on the Table swimmer,
D is good to 1.5e-6 at ξ/η = 1e9, to 1e-3 at 8e11, and has no correct digit at 8e16 (its
sign wrong; −inf at 8e21). Within 1e±8 D keeps about seven digits (RFT's ratio is ~0.5)."""


class AlignedRestWarning(UserWarning):
    """All rest angles are zero: the linearised swimmer is not Π₂-controllable."""


def _as_float_tuple(name: str, value: Any) -> tuple[float, ...]:
    try:
        items = tuple(value)
    except TypeError:
        raise ValueError(f"{name} must be a sequence of numbers, got {value!r}") from None
    return tuple(real_number(f"{name}[{i}]", v) for i, v in enumerate(items))


@dataclass(frozen=True)
class SwimmerParams:
    """An N-link magnetic swimmer (Table units).

    Attributes:
        length_um: segment length ℓ (μm), the same for every segment.
        eta_N_s_per_m2: perpendicular drag coefficient η (N·s·m⁻²).
        xi_N_s_per_m2: parallel drag coefficient ξ (N·s·m⁻²).
        magnetization_A_um2: magnetic moment M_i of each segment (A·μm²); its
            length is the number of links. M₁ must be non-zero (it sets H₀).
        stiffness_N_um: torsional stiffness κ_j of each joint (N·μm).
        rest_angles_rad: rest angle of each joint (rad), in (−π, π).
    """

    length_um: float = TABLE_LENGTH_UM
    eta_N_s_per_m2: float = TABLE_ETA_N_S_PER_M2
    xi_N_s_per_m2: float = TABLE_XI_N_S_PER_M2
    magnetization_A_um2: tuple[float, ...] = TABLE_MAGNETIZATION_A_UM2
    stiffness_N_um: tuple[float, ...] = (TABLE_STIFFNESS_N_UM, TABLE_STIFFNESS_N_UM)
    rest_angles_rad: tuple[float, ...] = (0.0, DEFAULT_ALPHA0_RAD)

    def __post_init__(self) -> None:
        for name in ("length_um", "eta_N_s_per_m2", "xi_N_s_per_m2"):
            value = real_number(name, getattr(self, name))
            if value <= 0:
                raise ValueError(f"{name} must be positive, got {value!r}")
            object.__setattr__(self, name, value)
        mags = _as_float_tuple("magnetization_A_um2", self.magnetization_A_um2)
        kappas = _as_float_tuple("stiffness_N_um", self.stiffness_N_um)
        rests = _as_float_tuple("rest_angles_rad", self.rest_angles_rad)
        if len(mags) < 2:
            raise ValueError(
                f"magnetization_A_um2 must have at least 2 entries (one per link), got {mags!r}"
            )
        if mags[0] == 0.0:
            raise ValueError("magnetization_A_um2[0] must be non-zero (it sets the field scale), got 0.0")
        n_joints = len(mags) - 1
        if len(kappas) != n_joints:
            raise ValueError(
                f"stiffness_N_um must have {n_joints} entries (one per joint of a "
                f"{len(mags)}-link swimmer), got {len(kappas)}: {kappas!r}"
            )
        if len(rests) != n_joints:
            raise ValueError(
                f"rest_angles_rad must have {n_joints} entries (one per joint of a "
                f"{len(mags)}-link swimmer), got {len(rests)}: {rests!r}"
            )
        for j, k in enumerate(kappas):
            if k <= 0:
                raise ValueError(f"stiffness_N_um[{j}] must be positive, got {k!r}")
        for j, a in enumerate(rests):
            if not -math.pi < a < math.pi:
                raise ValueError(f"rest_angles_rad[{j}] must lie in (-pi, pi), got {a!r}")
        object.__setattr__(self, "magnetization_A_um2", mags)
        object.__setattr__(self, "stiffness_N_um", kappas)
        object.__setattr__(self, "rest_angles_rad", rests)
        self._check_scales()
        self._check_ratios()
        if all(a == 0.0 for a in rests):
            warnings.warn(
                "all rest angles are zero (straight swimmer): the linearised system at rest "
                "is not Pi_2-controllable (paper, Remark after Theorem 3)",
                AlignedRestWarning,
                stacklevel=3,
            )

    def _check_scales(self) -> None:
        """ValueError unless every nondimensionalisation scale is a positive finite number
        (extreme but valid-looking values, e.g. length_um = 5e104, overflow τ = ηℓ³/κ)."""
        sc = self.scales
        values = {}
        for name, attr in (
            ("time tau (s)", "time_s"),
            ("field H0 (mT)", "field_mT"),
            ("velocity l/tau (um/s)", "velocity_um_per_s"),
            ("energy H0^2 tau (mT^2 s)", "energy_mT2_s"),
            ("D0", "D_scale"),
        ):
            try:
                values[name] = float(getattr(sc, attr))
            except (ZeroDivisionError, OverflowError):  # Python floats raise where numpy gives inf
                values[name] = math.inf
        bad = {k: v for k, v in values.items() if not (math.isfinite(v) and v > 0)}
        if bad:
            name, value = next(iter(bad.items()))
            raise ValueError(
                f"swimmer parameters give a scale out of floating-point range: {name} = {value!r} "
                f"(length_um={self.length_um!r}, eta_N_s_per_m2={self.eta_N_s_per_m2!r}, "
                f"magnetization_A_um2[0]={self.magnetization_A_um2[0]!r}, stiffness_N_um[0]={self.stiffness_N_um[0]!r})"
            )

    def _check_ratios(self) -> None:
        """ValueError when a nondimensional ratio leaves 1e±50 (RATIO_RANGE), or ξ/η leaves
        1e±8 (DRAG_RATIO_RANGE)."""
        ratios = {"xi_N_s_per_m2 / eta_N_s_per_m2": self.drag_ratio}
        ratios.update({f"magnetization_A_um2[{i}] / [0]": r for i, r in enumerate(self.magnetization_nd) if i and r})
        ratios.update({f"stiffness_N_um[{j}] / [0]": r for j, r in enumerate(self.stiffness_nd) if j})
        for name, r in ratios.items():
            bound = DRAG_RATIO_RANGE if name.startswith("xi_") else RATIO_RANGE
            if not (1.0 / bound <= abs(r) <= bound):
                why = "D would lose its digits to cancellation" if bound == DRAG_RATIO_RANGE else "the model's values would overflow"
                raise ValueError(f"the ratio {name} = {r!r} leaves [{1.0 / bound:g}, {bound:g}]: {why}")

    @classmethod
    def paper(cls, alpha0: float = DEFAULT_ALPHA0_RAD) -> "SwimmerParams":
        """The paper's Table values with rest angles (0, α0) (α0 in rad)."""
        a0 = real_number("alpha0", alpha0)
        if not -math.pi < a0 < math.pi:
            raise ValueError(f"alpha0 must lie in (-pi, pi), got {alpha0!r}")
        return cls(rest_angles_rad=(0.0, a0))

    @property
    def n_links(self) -> int:
        """Number of rigid segments."""
        return len(self.magnetization_A_um2)

    @property
    def n_joints(self) -> int:
        """Number of elastic joints (n_links − 1)."""
        return self.n_links - 1

    @property
    def n_states(self) -> int:
        """Length of the state Z = (x, y, θ, α_1, …, α_{n−1})."""
        return 3 + self.n_joints

    @property
    def scales(self) -> Scales:
        """Nondimensionalisation scales (ℓ, τ = ηℓ³/κ₁, H₀ = κ₁/M₁)."""
        return scales_from_table_units(
            self.length_um, self.eta_N_s_per_m2, self.stiffness_N_um[0], self.magnetization_A_um2[0]
        )

    @property
    def drag_ratio(self) -> float:
        """ξ/η (nondimensional parallel drag)."""
        return self.xi_N_s_per_m2 / self.eta_N_s_per_m2

    @property
    def magnetization_nd(self) -> tuple[float, ...]:
        """M_i/M₁."""
        m1 = self.magnetization_A_um2[0]
        return tuple(m / m1 for m in self.magnetization_A_um2)

    @property
    def stiffness_nd(self) -> tuple[float, ...]:
        """κ_j/κ₁."""
        k1 = self.stiffness_N_um[0]
        return tuple(k / k1 for k in self.stiffness_N_um)

    def rest_state(self, x_um: float = 0.0, y_um: float = 0.0, theta_rad: float = 0.0) -> list[float]:
        """The equilibrium Z = (x, y, θ, rest angles) in physical units (μm, rad)."""
        return [float(x_um), float(y_um), float(theta_rad), *self.rest_angles_rad]

    def to_dict(self) -> dict[str, Any]:
        """The parameters with the keys used in result files (Table units)."""
        return {
            "length_um": self.length_um,
            "eta_N_s_per_m2": self.eta_N_s_per_m2,
            "xi_N_s_per_m2": self.xi_N_s_per_m2,
            "magnetization_A_um2": list(self.magnetization_A_um2),
            "stiffness_N_um": list(self.stiffness_N_um),
            "rest_angles_rad": list(self.rest_angles_rad),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "SwimmerParams":
        """Inverse of :meth:`to_dict`; unknown keys are a ValueError naming them."""
        if not isinstance(data, Mapping):
            raise ValueError(f"swimmer parameters must be a mapping of field to value, got {data!r}")
        allowed = {
            "length_um",
            "eta_N_s_per_m2",
            "xi_N_s_per_m2",
            "magnetization_A_um2",
            "stiffness_N_um",
            "rest_angles_rad",
        }
        unknown = set(data) - allowed
        if unknown:
            raise ValueError(f"unknown swimmer parameter(s) {sorted(unknown)}; allowed: {sorted(allowed)}")
        return cls(**data)
