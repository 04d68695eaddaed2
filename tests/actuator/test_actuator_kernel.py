"""The actuator kernel against an independent transcription of docs/physics.md (eqs 1-5).

The reference below is written from the notes alone (it does not call :mod:`pneumarm.physics.pneumatics`),
so any departure of the kernel from the corrected equations shows up as a mismatch. The states
cover both valve positions, both flow directions through each port, choked and subsonic flow,
a moving piston and both thermal models; Cb != 0 on both ports (the paper's valve), so the
pressure dependence of the discharge coefficients is exercised. These tests run in a fraction of a
second and are the selection the mutation run uses (scripts/mutation.py).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from pneumarm.actuator.bridge import actuator_bias, actuator_derivatives, pack_parameters
from pneumarm.actuator.parameters import ActuatorParameters, Iso6358Valve, OrificeValve
from pneumarm.model.loader import load_model

PARAMS = load_model("single_axis").parameters["extend"]
REL = 1e-12


def reference_orifice(p_up: float, t_up: float, p_down: float, area: float, ca: float, cb: float,
                      gamma: float, gas_constant: float) -> float:
    """Eq 4 as corrected: Cd A p_up K / sqrt(T_up) N(p_down/p_up), Cd = Ca - Cb p_down/p_up [kg/s]."""
    r = p_down / p_up
    rc = (2 / (gamma + 1)) ** (gamma / (gamma - 1))
    k = math.sqrt(gamma / gas_constant * (2 / (gamma + 1)) ** ((gamma + 1) / (gamma - 1)))
    kn = math.sqrt(rc ** (2 / gamma) - rc ** ((gamma + 1) / gamma))
    n = 1.0 if r <= rc else math.sqrt(r ** (2 / gamma) - r ** ((gamma + 1) / gamma)) / kn
    return (ca - cb * r) * area * p_up * k / math.sqrt(t_up) * n


def reference_iso(p_up: float, t_up: float, p_down: float, conductance: float, b: float) -> float:
    """ISO 6358: C rho0 p_up sqrt(T0/T_up) [sqrt(1 - ((r - b)/(1 - b))^2) above b] [kg/s]."""
    r = p_down / p_up
    choked = conductance * 1.185 * p_up * math.sqrt(293.15 / t_up)
    return choked if r <= b else choked * math.sqrt(1 - ((r - b) / (1 - b)) ** 2)


def reference_mass_flow(params: ActuatorParameters, is_open: bool, p1: float, t1: float) -> float:
    """Net mass flow into chamber 1: open = supply port (ps1, Ts), closed = exhaust port (p4)."""
    valve, g, gas = params.valve, params.heat_capacity_ratio, params.gas_constant
    ps, ts, p4 = params.supply_pressure, params.supply_temperature, params.atmospheric_pressure
    other = ps if is_open else p4

    def port(p_up: float, t_up: float, p_down: float) -> float:
        if isinstance(valve, Iso6358Valve):
            c, b = ((valve.fill_conductance, valve.fill_critical_ratio) if is_open
                    else (valve.exhaust_conductance, valve.exhaust_critical_ratio))
            return reference_iso(p_up, t_up, p_down, c, b)
        area, (ca, cb) = ((valve.fill_area, valve.fill_discharge) if is_open
                          else (valve.exhaust_area, valve.exhaust_discharge))
        return reference_orifice(p_up, t_up, p_down, area, ca, cb, g, gas)

    if other >= p1:  # into the chamber, upstream gas at Ts (supply, or ambient air drawn back)
        return port(other, ts, p1)
    return -port(p1, t1, other)  # out of the chamber: upstream is the chamber gas at T1


def reference_rates(params: ActuatorParameters, p_ref: float, t_ref: float, act: np.ndarray, x: float,
                    v: float, is_open: bool) -> np.ndarray:
    """d(act)/dt from docs/physics.md: eq 1-3 (polytropic) or the first-law balance (energy)."""
    gas, n, ts = params.gas_constant, params.polytropic_exponent, params.supply_temperature
    energy = params.thermal_model == "energy"
    p1 = act[-1]
    t1 = act[2] if energy else t_ref * (p1 / p_ref) ** ((n - 1) / n)
    d1, d2 = params.controlled_displacement, params.regulated_displacement
    volume = params.dead_volume + d1 * (x - params.reference_position)
    mdot = reference_mass_flow(params, is_open, p1, t1)
    accumulator = -params.regulated_pressure * d2 * v / (gas * ts)  # p2 V2 / (R Ts) kept at ps2
    out = [mdot, (mdot if is_open else 0.0) + accumulator]
    if energy:
        g = params.heat_capacity_ratio
        t_flow = ts if mdot > 0 else t1
        heat = params.wall_heat_conductance * (ts - t1)
        p_dot = (g * gas * t_flow * mdot + (g - 1) * heat - g * p1 * d1 * v) / volume
        t_dot = t1 * (p_dot / p1 + d1 * v / volume - gas * t1 * mdot / (p1 * volume))
        out += [t_dot, p_dot]
    else:
        out.append(n * (gas * t1 * mdot - p1 * d1 * v) / volume)
    return np.array(out)


def kernel_rates(params: ActuatorParameters, p_ref: float, t_ref: float, act: np.ndarray, x: float,
                 v: float, duty: float, time: float) -> np.ndarray:
    dyn, gain, bias = pack_parameters(params, 1.0, p_ref, t_ref)
    out = np.full(act.size, np.nan)
    actuator_derivatives(dyn, gain, bias, act.copy(), x, v, duty, time, out)
    return out


PRESSURES = [0.8 * PARAMS.atmospheric_pressure, 101.3e3, 150e3, 185e3, 191e3, 250e3, 360e3, 372e3, 400e3]
"""p1 in [Pa]: reverse flow on each port, subsonic and choked exhaust (choked above 191.7 kPa),
choked and subsonic filling (subsonic above 196 kPa), equal pressures."""


def variants() -> list[tuple[str, ActuatorParameters]]:
    iso = Iso6358Valve(fill_conductance=8e-9, fill_critical_ratio=0.35, exhaust_conductance=1.6e-8,
                       exhaust_critical_ratio=0.42)
    return [("paper", PARAMS),
            ("isothermal", dataclasses.replace(PARAMS, polytropic_exponent=1.0)),
            ("n=1.2, gamma=1.3", dataclasses.replace(PARAMS, polytropic_exponent=1.2, heat_capacity_ratio=1.3,
                                                     gas_constant=296.8, supply_temperature=280.0)),
            ("energy", dataclasses.replace(PARAMS, thermal_model="energy", wall_heat_conductance=0.4)),
            # A name built at run time, as a parameter file gives it (not the interned literal).
            ("energy (read)", dataclasses.replace(PARAMS, thermal_model="".join(["ener", "gy"]),
                                                  wall_heat_conductance=0.4)),
            ("iso6358", dataclasses.replace(PARAMS, valve=iso))]


@pytest.mark.parametrize(("name", "params"), variants(), ids=[n for n, _ in variants()])
def test_kernel_matches_the_corrected_equations(name: str, params: ActuatorParameters) -> None:
    # Reference state at the end protocol's (p4, Ts): T1 differs from Ts wherever p1 != p4, so the
    # upstream temperature of each flow direction matters.
    p_ref, t_ref = params.atmospheric_pressure, params.supply_temperature
    period = params.pwm_period
    checked = 0
    for p1 in PRESSURES:
        for x, v in ((0.0, 0.0), (0.1, 0.35), (0.17, -0.6)):
            for duty, time, is_open in ((1.0, 0.0, True), (0.0, 0.0, False), (0.5, 0.3 * period, True),
                                        (0.5, 0.7 * period, False)):
                energy = params.thermal_model == "energy"
                act = np.array([1e-5, 2e-5, 330.0, p1] if energy else [1e-5, 2e-5, p1])
                expected = reference_rates(params, p_ref, t_ref, act, x, v, is_open)
                got = kernel_rates(params, p_ref, t_ref, act, x, v, duty, time)
                np.testing.assert_allclose(got, expected, rtol=REL, atol=1e-300,
                                           err_msg=f"{name}: p1 = {p1}, x = {x}, v = {v}, open = {is_open}")
                checked += 1
    assert checked == len(PRESSURES) * 3 * 4


def test_kernel_uses_the_polytropic_reference_state() -> None:
    """(p10, T10) sets T1 only: filling still enters at Ts, whatever T10 is."""
    for p_ref, t_ref in ((101.3e3, 293.15), (182.3e3, 300.0), (250e3, 330.0)):
        for p1 in (150e3, 250e3, 380e3):
            for duty in (0.0, 1.0):
                act = np.array([0.0, 0.0, p1])
                got = kernel_rates(PARAMS, p_ref, t_ref, act, 0.1, 0.2, duty, 0.0)
                expected = reference_rates(PARAMS, p_ref, t_ref, act, 0.1, 0.2, duty == 1.0)
                np.testing.assert_allclose(got, expected, rtol=REL, err_msg=f"{p_ref}, {t_ref}, {p1}, {duty}")
    hot = kernel_rates(PARAMS, 101.3e3, 330.0, np.array([0.0, 0.0, 250e3]), 0.1, 0.2, 0.0, 0.0)
    cold = kernel_rates(PARAMS, 101.3e3, 293.15, np.array([0.0, 0.0, 250e3]), 0.1, 0.2, 0.0, 0.0)
    assert hot[2] != cold[2]


def test_exhaust_chokes_and_its_discharge_coefficient_uses_p4_over_p1() -> None:
    """Choked exhaust (p4/p1 <= r_c): mdot = -Cd2 Av2 p1 K / sqrt(T1), Cd2 = Ca2 - Cb2 p4/p1."""
    valve = PARAMS.valve
    assert isinstance(valve, OrificeValve)
    ca, cb = valve.exhaust_discharge
    p4, ts = PARAMS.atmospheric_pressure, PARAMS.supply_temperature
    k = math.sqrt(1.4 / 287.05 * (2 / 2.4) ** 6)
    for p1 in (200e3, 280e3, 370e3):
        t1 = ts * (p1 / p4) ** (0.4 / 1.4)
        expected = -(ca - cb * p4 / p1) * valve.exhaust_area * p1 * k / math.sqrt(t1)
        got = kernel_rates(PARAMS, p4, ts, np.array([0.0, 0.0, p1]), 0.1, 0.0, 0.0, 0.0)[0]
        assert got == pytest.approx(expected, rel=1e-12)


def test_fill_discharge_coefficient_falls_with_chamber_pressure() -> None:
    """Cd1 = Ca1 - Cb1 p1/ps1: with a large Cb1 the choked fill flow falls linearly with p1."""
    strong = dataclasses.replace(PARAMS, valve=dataclasses.replace(PARAMS.valve, fill_discharge=(0.5, 0.3)))
    ps, ts = strong.supply_pressure, strong.supply_temperature
    k = math.sqrt(1.4 / 287.05 * (2 / 2.4) ** 6)
    flows = []
    for p1 in (110e3, 150e3, 190e3):  # all below r_c ps1 = 196 kPa: choked
        flows.append(kernel_rates(strong, 101.3e3, ts, np.array([0.0, 0.0, p1]), 0.1, 0.0, 1.0, 0.0)[0])
        assert flows[-1] == pytest.approx((0.5 - 0.3 * p1 / ps) * 2.0e-6 * ps * k / math.sqrt(ts), rel=1e-12)
    assert flows[0] > flows[1] > flows[2]


@pytest.mark.parametrize("excess", [0.0, 0.5, 4.0, 30.0])
def test_bias_force_is_eq5_offset_plus_the_stiction_excess(excess: float) -> None:
    params = dataclasses.replace(PARAMS, stiction_friction=PARAMS.coulomb_friction + excess, stiction_velocity=2e-4)
    dyn, _, bias = pack_parameters(params, 1.0, 101.3e3, 293.15)
    offset = -params.controlled_displacement * params.atmospheric_pressure \
        - params.regulated_displacement * (params.regulated_pressure - params.atmospheric_pressure)
    for v in (-1e-3, -1e-4, 0.0, 5e-5, 0.3):
        assert actuator_bias(dyn, bias, v) == pytest.approx(offset + excess * math.tanh(v / 2e-4), rel=1e-14)
    assert offset == pytest.approx(-PARAMS.holding_force_offset(), rel=1e-15)  # -F0 of eq 13


def test_gear_reverses_the_chamber_volume() -> None:
    """A gear of -1 (gripper): chamber 1 grows as q falls; the kernel sees length = gear q."""
    params = dataclasses.replace(PARAMS, reference_position=0.03)
    dyn, gain, bias = pack_parameters(params, -1.0, 101.3e3, 293.15)
    out = np.zeros(3)
    actuator_derivatives(dyn, gain, bias, np.array([0.0, 0.0, 200e3]), -0.01, 0.2, 0.0, 0.0, out)
    flipped = dataclasses.replace(PARAMS, reference_position=-0.03)
    expected = reference_rates(flipped, 101.3e3, 293.15, np.array([0.0, 0.0, 200e3]), -0.01, 0.2, False)
    np.testing.assert_allclose(out, expected, rtol=REL)


def test_kernel_stays_defined_where_an_integrator_stage_overshoots() -> None:
    """RK4 stages can probe p1 <= 0, T1 <= 0 or a position behind the stop: the rates stay finite.

    The guards clamp p1 and T1 to 1 (Pa, K) and the volume to 1e-3 V0, so air flows back into
    an "emptied" chamber (positive dp/dt) instead of the state sticking at zero or dividing by it.
    """
    p4, ts = PARAMS.atmospheric_pressure, PARAMS.supply_temperature
    for p1 in (-50.0, 0.0):
        rates = kernel_rates(PARAMS, p4, ts, np.array([0.0, 0.0, p1]), 0.1, 0.0, 0.0, 0.0)
        clamped = reference_rates(PARAMS, p4, ts, np.array([0.0, 0.0, 1.0]), 0.1, 0.0, False)
        np.testing.assert_allclose(rates, clamped, rtol=REL)
        assert rates[2] > 0.0 and rates[0] > 0.0
    energy = dataclasses.replace(PARAMS, thermal_model="energy")
    for t1 in (-5.0, 0.0):
        rates = kernel_rates(energy, p4, ts, np.array([0.0, 0.0, t1, 250e3]), 0.1, 0.0, 0.0, 0.0)
        clamped = reference_rates(energy, p4, ts, np.array([0.0, 0.0, 1.0, 250e3]), 0.1, 0.0, False)
        assert np.all(np.isfinite(rates))
        np.testing.assert_allclose(rates, clamped, rtol=REL)
    # Behind the retracted stop the chamber keeps 1e-3 of its dead volume.
    behind = kernel_rates(PARAMS, p4, ts, np.array([0.0, 0.0, 200e3]), -1.0, -0.1, 0.0, 0.0)
    params = dataclasses.replace(PARAMS, dead_volume=1e-3 * PARAMS.dead_volume)
    np.testing.assert_allclose(behind, reference_rates(params, p4, ts, np.array([0.0, 0.0, 200e3]), 0.0, -0.1, False),
                               rtol=REL)
