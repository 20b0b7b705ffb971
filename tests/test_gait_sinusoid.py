"""Tests of ocp.gait.sinusoid, the baseline every gait is compared with.

Truths: the steady orbit is the same whether reached from rest or continued from another
orbit (two CVODES paths to one attractor), and the energy per cycle has a closed form,
(Bx² + By²/2) P, checked against a quadrature of the field.
"""

from __future__ import annotations

import numpy as np
import pytest

from models.swimmer import SwimmerModel
from ocp.gait import SinusoidOrbit, steady_orbit

BETA_STEP_RAD = 0.1
"""The other orbit's amplitude ratio differs from the test sinusoid's by this (rad)."""


def test_sinusoid_orbit_is_the_same_from_rest_and_from_another_orbit(paper_model: SwimmerModel, gait_orbit: SinusoidOrbit) -> None:
    orbit = gait_orbit
    other = steady_orbit(paper_model, orbit.hmax_mT, orbit.beta_rad + BETA_STEP_RAD, orbit.period_s)
    again = steady_orbit(paper_model, orbit.hmax_mT, orbit.beta_rad, orbit.period_s, start_nd=other.state_nd)
    assert orbit.converged and again.converged
    assert again.speed_um_per_s == pytest.approx(orbit.speed_um_per_s, rel=1e-6)
    assert again.theta_cycle_start_rad == pytest.approx(orbit.theta_cycle_start_rad, abs=1e-6)
    # energy per cycle, closed form (Bx² + By²/2) P against a quadrature of the field
    t = np.linspace(0.0, orbit.period_s, 20001)
    H2 = orbit.Bx_mT**2 + (orbit.By_mT * np.sin(2 * np.pi * t / orbit.period_s)) ** 2
    assert orbit.energy_mT2_s == pytest.approx(np.trapezoid(H2, t), rel=1e-7)
