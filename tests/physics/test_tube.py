"""The tube's flow law: compressible Poiseuille when laminar, Blasius when turbulent, continuous between."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneumarm.physics.tube import CRITICAL_REYNOLDS as TUBE_CRITICAL_REYNOLDS
from pneumarm.physics.tube import tube_coefficients, tube_mass_flow, tube_pressure_drop

R, T, MU = 287.05, 293.15, 1.81e-5
L, D = 0.5, 4e-3


def reynolds(flow: float) -> float:
    return 4.0 * abs(flow) / (math.pi * D * MU)


def test_the_laws_meet_where_the_friction_factors_cross() -> None:
    assert 64.0 / TUBE_CRITICAL_REYNOLDS == pytest.approx(0.316 * TUBE_CRITICAL_REYNOLDS ** -0.25, rel=1e-12)
    assert TUBE_CRITICAL_REYNOLDS == pytest.approx(1189.4, abs=0.1)


def test_laminar_flow_is_compressible_poiseuille() -> None:
    a, b, x = tube_coefficients(L, D, MU, R)
    for p_in, p_out in ((101.3e3 + 20.0, 101.3e3), (200e3 + 30.0, 200e3), (400e3, 400e3 - 15.0)):
        flow = tube_mass_flow(p_in, p_out, T, T, a, b, x)
        poiseuille = math.pi * D ** 4 * (p_in ** 2 - p_out ** 2) / (256.0 * MU * L * R * T)
        assert reynolds(flow) < TUBE_CRITICAL_REYNOLDS
        assert flow == pytest.approx(poiseuille, rel=1e-9)


def test_turbulent_flow_follows_blasius_through_darcy() -> None:
    a, b, x = tube_coefficients(L, D, MU, R)
    p_in, p_out = 400e3, 300e3
    flow = tube_mass_flow(p_in, p_out, T, T, a, b, x)
    re = reynolds(flow)
    assert re > TUBE_CRITICAL_REYNOLDS
    area = math.pi * D ** 2 / 4.0
    darcy = 0.316 * re ** -0.25 * (L / D) * R * T * (flow / area) ** 2
    assert darcy == pytest.approx(p_in ** 2 - p_out ** 2, rel=1e-9)


def test_the_law_is_continuous_monotone_odd_and_inverted_by_the_drop() -> None:
    a, b, x = tube_coefficients(L, D, MU, R)
    p_out = 200e3
    # Around the crossover: the flow just below and above the switch agree.
    p_switch = math.sqrt(p_out ** 2 + x * T)
    below = tube_mass_flow(p_switch * (1 - 1e-12), p_out, T, T, a, b, x)
    above = tube_mass_flow(p_switch * (1 + 1e-12), p_out, T, T, a, b, x)
    assert reynolds(below) == pytest.approx(TUBE_CRITICAL_REYNOLDS, rel=1e-6)
    assert above == pytest.approx(below, rel=1e-9)
    pressures = np.linspace(50e3, 600e3, 2001)
    flows = np.array([tube_mass_flow(p, p_out, T, T, a, b, x) for p in pressures])
    assert np.all(np.diff(flows) > 0.0)
    assert tube_mass_flow(p_out, p_out, T, T, a, b, x) == 0.0
    for p_in in (210e3, 350e3):
        forward = tube_mass_flow(p_in, p_out, T, T, a, b, x)
        assert tube_mass_flow(p_out, p_in, T, T, a, b, x) == -forward
        drop = tube_pressure_drop(forward, T, a, b, x)
        assert drop == pytest.approx(p_in ** 2 - p_out ** 2, rel=1e-12)
        assert tube_pressure_drop(-forward, T, a, b, x) == -drop
