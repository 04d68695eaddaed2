"""The velocity/pressure filters belong to the controller: its settings set their cut-off."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from pneumarm_controllers.on_off import OnOffController
from pneumarm_controllers.pwm_cascade import PwmCascadeController

from pneumarm.cli import parse_assignments
from pneumarm.control.protocol import NO_FILTER, Reference
from pneumarm.control.registry import make_configured_controller
from pneumarm.errors import ParameterError
from pneumarm.model.loader import PneumaticModel
from pneumarm.simulation.sensors import low_pass_coefficient
from pneumarm.simulation.simulator import Simulator

PERIOD = 1e-3


def filtered_velocity(model: PneumaticModel, controller: object) -> tuple[np.ndarray, np.ndarray, float]:
    """Filtered and raw extend velocities over a 0.1 s move, and the front end's coefficient."""
    with Simulator(model, controller, control_period=PERIOD) as sim:  # type: ignore[arg-type]
        sim.reset(positions={"extend": 0.02})
        filtered, raw = [], []
        for _ in range(100):
            sim.step(Reference.hold(np.array([0.05])))
            filtered.append(sim.measurement.velocity[0])
            raw.append(sim.measurement.velocity_raw[0])
        return np.array(filtered), np.array(raw), float(sim.sensors.coefficient[0])


def test_cascade_settings_set_the_filter_through_the_api(single_axis: PneumaticModel) -> None:
    shipped = single_axis.cascades["extend"]
    slow = {"extend": dataclasses.replace(shipped, filter_cutoff=2.0)}
    fast_v, fast_raw, fast_a = filtered_velocity(single_axis, PwmCascadeController())
    slow_v, slow_raw, slow_a = filtered_velocity(single_axis, PwmCascadeController(settings=slow))
    assert fast_a == pytest.approx(low_pass_coefficient(shipped.filter_cutoff, PERIOD), rel=1e-12)
    assert slow_a == pytest.approx(low_pass_coefficient(2.0, PERIOD), rel=1e-12)
    # At 2 Hz the filter (tau = 80 ms) lags the raw velocity far more than at 40 Hz (4 ms).
    lag_fast = np.abs(fast_v - fast_raw).mean()
    lag_slow = np.abs(slow_v - slow_raw).mean()
    assert lag_slow > 3 * lag_fast
    # The slow filter's first output is the coefficient times the first raw sample (it starts at rest).
    assert slow_v[0] == pytest.approx(slow_a * slow_raw[0], rel=1e-9, abs=1e-12)


def test_set_controller_joint_filter_cutoff_reaches_the_sensor_front_end(single_axis: PneumaticModel) -> None:
    model, _, cascades, options = parse_assignments(["controller.extend.filter_cutoff=2"], single_axis)
    controller = make_configured_controller("pwm_cascade", options, cascades, model.cascades)
    with Simulator(model, controller, control_period=PERIOD) as sim:
        assert sim.sensors.coefficient[0] == pytest.approx(1.0 - math.exp(-2.0 * math.pi * 2.0 * PERIOD))


def test_a_controller_that_declares_no_filters_keeps_the_models_shipped_cutoff(single_axis: PneumaticModel) -> None:
    with Simulator(single_axis, OnOffController(), control_period=PERIOD) as sim:
        shipped = single_axis.cascades["extend"].filter_cutoff
        assert sim.sensors.coefficient[0] == pytest.approx(low_pass_coefficient(shipped, PERIOD))


class Unfiltered(OnOffController):
    def filter_cutoffs(self, plant: object) -> dict[str, float]:
        return {}


class BadCutoff(OnOffController):
    def filter_cutoffs(self, plant: object) -> dict[str, float]:
        return {"extend": -1.0}


def test_a_declared_filter_cutoff_is_checked(single_axis: PneumaticModel) -> None:
    with Simulator(single_axis, Unfiltered(), control_period=PERIOD) as sim:
        assert sim.sensors.coefficient[0] == pytest.approx(low_pass_coefficient(NO_FILTER, PERIOD))
        assert sim.sensors.coefficient[0] == pytest.approx(1.0)
    with pytest.raises(ParameterError, match="filter_cutoffs.extend"):
        Simulator(single_axis, BadCutoff(), control_period=PERIOD)
