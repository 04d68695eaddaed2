"""Stick-slip from MuJoCo's frictionloss (plus the stiction excess in the actuator bias)."""

from __future__ import annotations

import dataclasses

import pytest
from conftest import blocked
from test_bridge import ConstantDuty

from pneumarm.model.loader import PneumaticModel
from pneumarm.simulation.simulator import Simulator


def pressure_for_force(params, force: float) -> float:
    """Chamber-1 pressure [Pa] whose piston force is ``force`` [N] (eq 5)."""
    return (force + params.regulated_displacement * (params.regulated_pressure - params.atmospheric_pressure)) \
        / params.controlled_displacement + params.atmospheric_pressure


@pytest.mark.parametrize("force", [15.0, -15.0, 17.0])
def test_load_below_stiction_creeps_less_than_10_um_in_10_s(single_axis: PneumaticModel, force: float) -> None:
    params = blocked(single_axis.parameters["extend"])  # plugged valve: the force stays constant
    model = single_axis.with_parameters(extend=params)
    with Simulator(model, ConstantDuty()) as sim:
        sim.reset({"extend": 0.1}, {"extend": pressure_for_force(params, force)})
        sim.run(10.0, record=False)
        assert abs(sim.joint_positions()[0] - 0.1) < 1e-5


@pytest.mark.parametrize("stiction", [17.78, 25.0])
def test_load_above_stiction_slides_with_coulomb_friction(single_axis: PneumaticModel, stiction: float) -> None:
    params = dataclasses.replace(blocked(single_axis.parameters["extend"]), stiction_friction=stiction)
    model = single_axis.with_parameters(extend=params)
    mass = 6.5
    with Simulator(model, ConstantDuty(), control_period=1e-4) as sim:
        sim.reset({"extend": 0.1}, {"extend": pressure_for_force(params, 40.0)})
        for _ in range(20):  # 2 ms: past the stiction fade-out speed, travel ~7 um (force change < 0.1 %)
            sim.step()
        v0, t0 = sim.data.qvel[0], sim.time
        for _ in range(10):
            sim.step()
        acceleration = (sim.data.qvel[0] - v0) / (sim.time - t0)
    assert acceleration == pytest.approx((40.0 - params.coulomb_friction) / mass, rel=0.02)


def test_stiction_above_coulomb_holds_a_load_between_them(single_axis: PneumaticModel) -> None:
    params = dataclasses.replace(blocked(single_axis.parameters["extend"]), stiction_friction=25.0)
    model = single_axis.with_parameters(extend=params)
    with Simulator(model, ConstantDuty()) as sim:
        sim.reset({"extend": 0.1}, {"extend": pressure_for_force(params, 22.0)})  # Fc < 22 N < Fs
        sim.run(2.0, record=False)
        assert abs(sim.joint_positions()[0] - 0.1) < 1e-5
