"""The cascade's dead-time compensation: the pulse that delivers the duty's open time through a slow valve."""

from __future__ import annotations

import dataclasses
import json
from typing import Any

import numpy as np
import pytest
from pneumarm_controllers import PwmCascadeController
from pneumarm_controllers.pwm_cascade import (
    COMP_LEAD,
    COMP_LONGEST,
    COMP_RUN_DELIVERED,
    COMP_RUN_OPEN,
    COMP_RUN_SHUT,
    COMP_SHORTEST,
    _compensate_dead_time,
    dead_time_table,
    delivered_open_time,
)

from pneumarm.actuator.parameters import ActuatorParameters, ValveDynamics
from pneumarm.errors import ParameterError
from pneumarm.model.loader import PneumaticModel, load_model
from pneumarm.physics import spool
from pneumarm.simulation.simulator import Simulator

TYPICAL = ValveDynamics(opening_dead_time=5e-3, closing_dead_time=5e-3, opening_time=3e-3, closing_time=3e-3)
SKEWED = ValveDynamics(opening_dead_time=5e-3, closing_dead_time=2e-3, opening_time=3e-3, closing_time=1e-3)


def joint(dynamics: ValveDynamics, period: float = 0.020) -> ActuatorParameters:
    params = load_model("single_axis").parameters["extend"]
    return dataclasses.replace(params, valve_dynamics=dynamics, pwm_period=period)


def test_the_delivered_open_time_follows_the_stroke_law() -> None:
    """Linear law, a pulse w >= t_do: the spool moves for m = w - t_do + t_dc and delivers
    m - T_o/2 + T_c/2 for a full stroke (m >= T_o), m^2/(2 T_o) + (m/T_o)^2 T_c/2 for a partial one."""
    symmetric, skewed = joint(TYPICAL), joint(SKEWED)
    assert delivered_open_time(symmetric, 4.9e-3) == 0.0  # shorter than the dead time
    for width in (5.5e-3, 8e-3, 12e-3):
        assert delivered_open_time(symmetric, width) == pytest.approx(width, rel=1e-9)
        m = width - 5e-3 + 2e-3
        full = m - 1.5e-3 + 0.5e-3 if m >= 3e-3 else m * m / 6e-3 + (m / 3e-3) ** 2 * 0.5e-3
        assert delivered_open_time(skewed, width) == pytest.approx(full, rel=1e-9)
    assert delivered_open_time(skewed, 5.5e-3) == pytest.approx(2.5e-3 ** 2 / 6e-3 + (2.5 / 3) ** 2 * 0.5e-3,
                                                                rel=1e-9)
    table = dead_time_table([skewed])
    assert table[COMP_LEAD, 0] == pytest.approx(5e-3 - 2e-3 + 1e-3, rel=1e-9)  # a full stroke's w - delivered
    # The shortest pulse keeps 5 % of the period beyond the dead time: 6 ms, m = 3 ms, a full stroke.
    assert table[COMP_SHORTEST, 0] == pytest.approx(3e-3 - 1.5e-3 + 0.5e-3, rel=1e-9)
    assert table[COMP_LONGEST, 0] == pytest.approx(0.020 - 3e-3 - 4e-3, rel=1e-9)  # a 3 ms gap
    arm = dead_time_table([joint(TYPICAL, 0.005)])
    assert arm[COMP_LONGEST, 0] < arm[COMP_SHORTEST, 0]  # no pulse fits 5 ms: whole periods
    assert arm[COMP_RUN_OPEN, 0] == 2 and arm[COMP_RUN_SHUT, 0] == 2
    assert arm[COMP_RUN_DELIVERED, 0] == pytest.approx(0.010, rel=1e-9)


def delivered_duty(params: ActuatorParameters, duty: float, periods: int, compensate: bool) -> float:
    """Mean spool opening over ``periods`` carrier periods of a constant controller duty."""
    period, dynamics = params.pwm_period, params.valve_dynamics
    table = dead_time_table([params])
    carry, held, command, run = np.zeros(1), np.zeros(1), np.zeros(1), np.full(1, 1e9)
    law = spool.LAW_LAG if dynamics.law == "lag" else spool.LAW_LINEAR
    times = (dynamics.opening_dead_time, dynamics.closing_dead_time, dynamics.opening_time, dynamics.closing_time)
    state, total, step = (0.0, 0.0, 0.0), 0.0, period / 200
    for k in range(periods * 200):
        time = k * step
        if k % 200 == 0:
            command[0] = duty
            if compensate:
                _compensate_dead_time(time, command, table, carry, held, run)
        *state, mean = spool.advance(*state, time, step, command[0], period, True, law, *times)
        total += mean * step
    return total / (periods * period)


@pytest.mark.parametrize("dynamics, period", [(TYPICAL, 0.020), (TYPICAL, 0.005), (SKEWED, 0.020)],
                         ids=["20ms", "arm_5ms", "skewed"])
def test_the_compensated_pulses_deliver_the_duty(dynamics: ValveDynamics, period: float) -> None:
    params = joint(dynamics, period)
    periods = 400
    table = dead_time_table([params])
    # Error diffusion: the open time still carried (at most a period, or two shortest runs in
    # whole-period mode) and the dead time's delay at the window's end, spread over the window.
    bound = (max(period, 2.0 * table[COMP_RUN_DELIVERED, 0]) + dynamics.opening_dead_time) / (periods * period)
    for duty in (0.05, 0.2, 0.37, 0.5, 0.8, 0.93):
        compensated = delivered_duty(params, duty, periods, True)
        assert abs(compensated - duty) <= bound, duty
    # Without it a 0.2 duty passes nothing (4 ms < 5 ms) on the 20 ms carrier, nothing below 1 on 5 ms.
    assert delivered_duty(params, 0.2 if period == 0.020 else 0.8, 50, False) == (
        0.0 if dynamics is TYPICAL or period == 0.005 else pytest.approx(0.2, abs=0.2))


def cascade_run(model: PneumaticModel, compiled: bool, compensation: bool, sampling: str) -> dict[str, np.ndarray]:
    params = {j: dataclasses.replace(p, pwm_sampling=sampling) for j, p in model.parameters.items()}
    model = model.with_parameters(**params)
    with Simulator(model, PwmCascadeController(dead_time_compensation=compensation)) as sim:
        sim.reset({"extend": 0.0}, reference={"extend": 0.025})
        return sim.run(0.4, compiled=compiled).columns()


@pytest.mark.parametrize("sampling", ["latched", "natural"])
def test_compiled_and_python_loops_are_identical(single_axis: PneumaticModel, sampling: str) -> None:
    model = single_axis.with_parameters(extend=dataclasses.replace(single_axis.parameters["extend"],
                                                                   valve_dynamics=SKEWED))
    compiled, python = (cascade_run(model, c, True, sampling) for c in (True, False))
    for key in compiled:
        assert np.array_equal(compiled[key], python[key], equal_nan=True), key
    plain = cascade_run(model, True, False, sampling)
    assert not np.array_equal(plain["extend.duty"], compiled["extend.duty"])  # it acts


def test_joints_without_valve_dynamics_are_untouched(single_axis: PneumaticModel) -> None:
    on, off = (cascade_run(single_axis, True, c, "latched") for c in (True, False))
    for key in on:
        assert np.array_equal(on[key], off[key], equal_nan=True), key
    with pytest.raises(ParameterError, match="dead_time_compensation = 'yes'"):
        PwmCascadeController(dead_time_compensation="yes")  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def slow_valve_checks(tmp_path_factory: pytest.TempPathFactory) -> dict[bool, dict[str, Any]]:
    """pick_and_place with 5 ms dead time and 3 ms travel on every valve of the arm, without and
    with the compensation: {compensated: the summary's check} (docs/physics.md, "Valve dynamics")."""
    from pneumarm.cli import main

    sets = [f"--set={j}.valve_dynamics.{field}={value}" for j in load_model("mm2_arm").joints
            for field, value in (("opening_dead_time", 5e-3), ("closing_dead_time", 5e-3), ("opening_time", 3e-3),
                                 ("closing_time", 3e-3))]
    checks = {}
    for compensated in (False, True):
        out = tmp_path_factory.mktemp(f"compensated_{compensated}")
        options = ["--controller-option", "dead_time_compensation=true"] if compensated else []
        main(["run", "pick_and_place", "--out", str(out), "--overwrite", "--check", "-q", *sets, *options])
        checks[compensated] = json.loads((out / "summary.json").read_text())["check"]
    return checks


HINGES = ("base_yaw", "wrist_roll")


@pytest.mark.slow
def test_the_compensation_brings_the_hinges_into_spec_with_slow_valves(slow_valve_checks) -> None:
    without, compensated = slow_valve_checks[False], slow_valve_checks[True]
    assert not without["passed"]
    assert any(h in failure for failure in without["failures"] for h in HINGES)  # tens of degrees off
    assert not [failure for failure in compensated["failures"] for h in HINGES if h in failure]
    assert len(compensated["failures"]) < len(without["failures"])


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="with exact valve edges (the arm's default) the compensated run still "
                   "misses on the slide joints: the extend's hold during the first lift ends 0.76 mm off and "
                   "the last lift 1.25 mm; the converged reference (0.05 ms) misses too (extend 1.07 mm), and "
                   "the former pass at 0.2 ms with 'step' edges came from their rounded-up duty "
                   "(docs/physics.md, \"Valve dynamics\")")
def test_pick_and_place_passes_its_check_with_slow_valves_when_compensated(slow_valve_checks) -> None:
    assert slow_valve_checks[True]["passed"], slow_valve_checks[True]["failures"]
