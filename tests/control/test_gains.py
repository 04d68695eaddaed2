"""The gain-design helper (eqs 10-17) and the holding duty."""

from __future__ import annotations

import numpy as np
import pytest
from test_bridge import ConstantDuty

from pneumarm.actuator.parameters import ActuatorParameters
from pneumarm.control.gains import (
    CARRIER_PHASE_BUDGET,
    hold_duty,
    operating_pressure,
    outer_loop_gains,
    pressure_loop_gain,
    simplified_model,
    suggested_carrier_period,
    suggested_integral_gain,
    valve_flows,
)
from pneumarm.errors import ParameterError
from pneumarm.model.loader import PneumaticModel
from pneumarm.simulation.simulator import Simulator


def test_outer_loop_gains_of_the_paper() -> None:
    assert outer_loop_gains(15.0, 1.0) == (225.0, 30.0)  # docs/physics.md: k_x = 225 1/s^2, k_v = 30 1/s


def test_operating_pressure_matches_physics_notes(extend_parameters: ActuatorParameters) -> None:
    assert operating_pressure(extend_parameters) == pytest.approx(182.3e3, rel=1e-3)
    breakaway = operating_pressure(extend_parameters, mean_friction=extend_parameters.stiction_friction)
    assert breakaway == pytest.approx(204.8e3, rel=1e-3)


def test_hold_duty_balances_the_mean_flow(extend_parameters: ActuatorParameters) -> None:
    p = operating_pressure(extend_parameters)
    duty = hold_duty(extend_parameters, p)
    fill, exhaust = valve_flows(extend_parameters, p)
    assert 0 < duty < 1
    assert duty * fill + (1 - duty) * exhaust == pytest.approx(0.0, abs=1e-15)


def period_means(model: PneumaticModel, duty: float, pressure: float) -> np.ndarray:
    with Simulator(model, ConstantDuty(duty)) as sim:
        sim.reset({"extend": 0.1}, {"extend": pressure})
        rec = sim.run(1.0)
    return rec.signal("pressure", "extend").reshape(50, 20).mean(axis=1)  # per 20 ms carrier period


def test_hold_duty_holds_the_pressure_open_loop(single_axis: PneumaticModel) -> None:
    params = single_axis.parameters["extend"]
    p = operating_pressure(params)
    duty = hold_duty(params, p)
    # Each period's mean stays within 2 % (half the PWM ripple lifts the mean by ~1.5 %) ...
    assert np.all(np.abs(period_means(single_axis, duty, p) - p) < 0.02 * p)
    # ... while a duty off by 0.05 walks out of that band within the second.
    assert np.abs(period_means(single_axis, duty + 0.05, p)[-1] - p) > 0.02 * p


def test_simplified_model_linearises_the_valve_flow(extend_parameters: ActuatorParameters) -> None:
    model = simplified_model(extend_parameters, 0.1)
    p = model.pressure
    fill, exhaust = valve_flows(extend_parameters, p)
    area_fill, area_exhaust = extend_parameters.valve.fill_area, extend_parameters.valve.exhaust_area
    assert -model.k1_fill * p + model.k2_fill * area_fill == pytest.approx(fill, rel=1e-9)
    assert -model.k1_exhaust * p - model.k2_exhaust * area_exhaust == pytest.approx(exhaust, rel=1e-9)
    dp = 1e3
    fill_up, exhaust_up = valve_flows(extend_parameters, p + dp)
    assert exhaust_up - exhaust == pytest.approx(-model.k1_exhaust * dp, rel=2e-2)
    assert model.volume == pytest.approx(2.0e-5 + 7.92e-4 * 0.1)
    # At the operating pressure the fill port is choked (p1/ps1 < 0.528): k1_fill is ~0.
    assert model.k1_fill < 1e-2 * model.k1_exhaust
    assert model.tau_exhaust == pytest.approx(model.k3 / model.k1_exhaust)


def test_pressure_loop_gain_designs_the_papers_integral_gain(single_axis: PneumaticModel) -> None:
    params = single_axis.parameters["extend"]
    settings = single_axis.cascades["extend"]
    gain = pressure_loop_gain(params, 0.1, settings.pwm_band)
    assert 1 / gain == pytest.approx(0.042, abs=0.002)  # ~42 ms inner-loop time constant at mid-stroke
    assert suggested_integral_gain(gain) == pytest.approx(settings.integral_gain, abs=0.1)  # 6 1/s
    assert settings.natural_frequency < gain  # outer loop slower than the inner loop


def test_suggested_carrier_period_keeps_the_latched_delay_within_the_phase_budget() -> None:
    # T_c <= 0.24 / g, rounded down to the 1-2-5 series.
    assert suggested_carrier_period(23.9) == pytest.approx(0.010)
    assert suggested_carrier_period(24.1) == pytest.approx(0.005)
    assert suggested_carrier_period(5.0) == pytest.approx(0.020)
    for gain in (1.0, 12.0, 24.0, 47.0, 200.0):
        assert gain * suggested_carrier_period(gain) / 2.0 <= CARRIER_PHASE_BUDGET + 1e-12
    with pytest.raises(ParameterError, match="loop_gain"):
        suggested_carrier_period(0.0)
    with pytest.raises(ParameterError, match="loop_gain"):
        suggested_carrier_period(1000.0)


def test_simplified_model_takes_the_gear_into_the_chamber_volume() -> None:
    from pneumarm.model.loader import load_model

    arm = load_model("mm2_arm")
    gripper = arm.gripper
    assert gripper is not None
    index = arm.joints.index(gripper)
    gear = float(arm.gears[index])
    assert gear == -1.0  # chamber 1 closes the fingers: it grows as the opening q falls
    params = arm.parameters[gripper]
    low, high = arm.joint_limits(gripper)
    volumes = [simplified_model(params, q, gear=gear).volume for q in np.linspace(low, high, 5)]
    assert volumes == sorted(volumes, reverse=True) and volumes[-1] > 0.0
    q = 0.5 * (low + high)
    expected = params.dead_volume + params.controlled_displacement * (params.reference_position - q)
    model = simplified_model(params, q, gear=gear)
    assert model.volume == pytest.approx(expected, rel=1e-12)
    assert model.k3 == pytest.approx(expected / (params.polytropic_exponent * params.gas_constant
                                                 * params.supply_temperature), rel=1e-12)
    # Without the gear the same position gives another (here smaller) volume: the bug this guards.
    assert simplified_model(params, q).volume < 0.9 * expected
