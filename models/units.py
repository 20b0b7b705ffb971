"""Units, stated once for the whole project.

Public (numpy-facing) API and files use physical units:

=============  =====================  ==========================================
quantity       unit                   note
=============  =====================  ==========================================
length         μm                     positions x, y; segment length ℓ
time           s                      t, horizon T
angle          rad                    θ, α_i
field          mT                     H∥, H⊥, Hx, Hy (a flux density, B = μ0 H)
drag coeff.    N·s·m⁻²                ξ, η (force per length per velocity)
magnetization  A·μm²                  M_i (torque = M_i e_i × H, in N·m with H in T)
stiffness      N·μm                   κ_j (torque per radian)
=============  =====================  ==========================================

Inside ``models`` and ``ocp`` every quantity is nondimensional, with the scales

* length  ℓ,
* time    τ = η ℓ³ / κ₁                (κ₁: stiffness of the first joint),
* field   H₀ = κ₁ / M₁                  (M₁: magnetization of the first segment),
* D       D₀ = (M₁ / (η ℓ²))²          (so that D/D₀ is the determinant of the
                                        nondimensional F₁, F₂ position block).

For the paper's Table (ℓ = 10 μm, η = 12.4e-3 N·s·m⁻², κ = 8.3e-7 N·μm,
M₁ = 1.6 A·μm²): τ ≈ 14.94 μs and H₀ ≈ 518.75 mT.
"""

from __future__ import annotations

from dataclasses import dataclass

# SI conversion factors (named so that no bare powers of ten appear in code).
UM_PER_M: float = 1.0e6
"""Micrometres per metre."""
MT_PER_T: float = 1.0e3
"""Millitesla per tesla."""


@dataclass(frozen=True)
class Scales:
    """The nondimensionalisation scales of one swimmer, in physical units.

    Attributes:
        length_um: ℓ in μm.
        time_s: τ = η ℓ³ / κ₁ in s.
        field_mT: H₀ = κ₁ / M₁ in mT.
        D_scale: D₀ = (M₁/(η ℓ²))² in (μm·s⁻¹·mT⁻¹)².
    """

    length_um: float
    time_s: float
    field_mT: float

    @property
    def velocity_um_per_s(self) -> float:
        """ℓ/τ in μm/s."""
        return self.length_um / self.time_s

    @property
    def rate_per_s(self) -> float:
        """1/τ in 1/s (angular rates)."""
        return 1.0 / self.time_s

    @property
    def D_scale(self) -> float:
        """D₀ in (μm·s⁻¹·mT⁻¹)²: F₁, F₂ position entries scale as ℓ/(τ H₀)."""
        return (self.velocity_um_per_s / self.field_mT) ** 2

    @property
    def energy_mT2_s(self) -> float:
        """H₀² τ in mT²·s: scale of the field energy ∫|H|² dt."""
        return self.field_mT**2 * self.time_s


def scales_from_table_units(
    length_um: float, eta_N_s_per_m2: float, stiffness_N_um: float, magnetization_A_um2: float
) -> Scales:
    """Scales from parameters in the Table's units (μm, N·s·m⁻², N·μm, A·μm²)."""
    ell_m = length_um / UM_PER_M
    kappa_N_m = stiffness_N_um / UM_PER_M
    mag_A_m2 = magnetization_A_um2 / UM_PER_M**2
    tau = eta_N_s_per_m2 * (ell_m * ell_m * ell_m) / kappa_N_m  # products overflow to inf, ** raises
    field_T = kappa_N_m / mag_A_m2
    return Scales(length_um=length_um, time_s=tau, field_mT=field_T * MT_PER_T)
