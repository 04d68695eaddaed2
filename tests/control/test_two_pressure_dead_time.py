"""Dead-time compensation of the two-pressure controllers: signed commands (the closed-centre spool, each chamber's
2/2 valve pair) through slow valves."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from pneumarm_controllers import HoldController
from pneumarm_controllers.pwm_cascade import COMP_ON, COMP_SHORTEST
from test_valve_dynamics import TYPICAL

from pneumarm.actuator.parameters import Circuit
from pneumarm.cli import main
from pneumarm.errors import ParameterError
from pneumarm.model.loader import PneumaticModel
from pneumarm.physics import spool
from pneumarm.simulation.simulator import Simulator

ROOT = Path(__file__).resolve().parents[2]


def closed_centre(model: PneumaticModel, kind: str = "closed_center_53") -> PneumaticModel:
    params = dataclasses.replace(model.parameters["extend"], circuit=Circuit(kind=kind), valve_dynamics=TYPICAL)
    return model.with_parameters(extend=params)


def compensated_controller(model: PneumaticModel) -> HoldController:
    """A compensated HoldController reset on ``model`` (the Simulator resets it)."""
    controller = HoldController(dead_time_compensation=True)
    with Simulator(model, controller) as sim:
        sim.reset({"extend": 0.1})
    return controller


def delivered(controller: HoldController, signals: np.ndarray, period: float,
              control_period: float, column: int = 0) -> tuple[float, float, np.ndarray]:
    """Feed the signed commands (one per control period, in command ``column``) through the compensation and
    the spool law.

    Returns (fill open time [s], exhaust open time [s], the commands the valve got).
    """
    state = (0.0, 0.0, 0.0)
    fill = vent = 0.0
    sent = np.zeros(len(signals))
    for k, u in enumerate(signals):
        command = np.zeros((1, 2))
        command[0, column] = u
        controller._compensate(k * control_period, command)
        sent[k] = command[0, column]
        *state, f, v = spool.advance_centred(*state, k * control_period, control_period, sent[k], period, True,
                                             spool.LAW_LINEAR, TYPICAL.opening_dead_time, TYPICAL.closing_dead_time,
                                             TYPICAL.opening_time, TYPICAL.closing_time)
        fill += f * control_period
        vent += v * control_period
    return fill, vent, sent


def test_bad_option_is_refused() -> None:
    with pytest.raises(ParameterError, match=r"HoldController.dead_time_compensation = 'yes': must be true or false"):
        HoldController(dead_time_compensation="yes")  # type: ignore[arg-type]


@pytest.mark.parametrize(("kind", "column"), [("closed_center_53", 0), ("four_22", 0), ("four_22", 1)])
@pytest.mark.parametrize("signal", [0.12, 0.2, -0.2, 0.5, -0.73])
def test_the_mean_open_time_follows_the_command_on_its_side(single_axis: PneumaticModel, signal: float, kind: str,
                                                            column: int) -> None:
    """Below the shortest pulse (0.2 of 20 ms = 4 ms against a 5 ms dead time) too: error diffusion delivers it.
    four_22: each chamber's valve pair (command column) on its own."""
    model = closed_centre(single_axis, kind)
    controller = compensated_controller(model)
    period, control_period = model.parameters["extend"].pwm_period, controller.period
    periods = 200
    steps = round(periods * period / control_period)
    fill, vent, sent = delivered(controller, np.full(steps, signal), period, control_period, column)
    wanted = abs(signal) * period * periods
    got, other = (fill, vent) if signal > 0.0 else (vent, fill)
    assert other == 0.0  # never the other port
    # Within what one period may still carry and the dead time's delay at the end.
    assert abs(got - wanted) <= controller.dead_times[0, COMP_SHORTEST, 0] + TYPICAL.opening_dead_time
    if abs(signal) < 0.25:  # the plain PWM would pass nothing: every pulse shorter than the dead time
        assert np.all(np.abs(sent[sent != 0.0]) * period > TYPICAL.opening_dead_time)


def test_a_command_on_the_other_side_drops_what_was_owed_to_the_first(single_axis: PneumaticModel) -> None:
    """After a reversal the compensation starts afresh: the same pulses as a controller that never saw +u."""
    model = closed_centre(single_axis)
    period = model.parameters["extend"].pwm_period
    reversed_, fresh = compensated_controller(model), compensated_controller(model)
    per_period = round(period / reversed_.period)
    before = np.full(7 * per_period + per_period // 2, 0.13)  # leaves a carry of a part pulse
    after = np.full(6 * per_period, -0.13)
    _, _, sent = delivered(reversed_, np.concatenate([before, after]), period, reversed_.period)
    assert reversed_.carry[0, 0] != 0.0
    _, _, sent_fresh = delivered(fresh, np.concatenate([np.zeros(len(before)), after]), period, fresh.period)
    tail = slice(math.ceil(len(before) / per_period) * per_period, None)  # from the first carrier start on -u
    np.testing.assert_array_equal(sent[tail], sent_fresh[tail])


def test_a_closed_centre_spool_has_no_second_column_to_compensate(single_axis: PneumaticModel) -> None:
    """Chamber 2 of a closed-centre spool is the spool's mirror (no valve of its own); four_22's has its own."""
    spool_only = compensated_controller(closed_centre(single_axis))
    pairs = compensated_controller(closed_centre(single_axis, "four_22"))
    assert spool_only.dead_times[0, COMP_ON, 0] == 1.0 and spool_only.dead_times[1, COMP_ON, 0] == 0.0
    np.testing.assert_array_equal(pairs.dead_times[1], pairs.dead_times[0])


def test_joints_without_valve_dynamics_are_untouched(single_axis: PneumaticModel) -> None:
    params = dataclasses.replace(single_axis.parameters["extend"], circuit=Circuit(kind="closed_center_53"))
    model = single_axis.with_parameters(extend=params)
    runs = []
    for on in (False, True):
        with Simulator(model, HoldController(dead_time_compensation=on)) as sim:
            sim.reset({"extend": 0.02})
            sim.reference.position[0] = 0.1
            sim.run(1.0, record=False)
            runs.append(sim.data.act.copy())
    np.testing.assert_array_equal(runs[0], runs[1])


@pytest.mark.slow
def test_the_arm_that_holds_passes_pick_and_place_with_slow_valves_only_when_compensated(tmp_path: Path) -> None:
    """5 ms dead time + 3 ms travel on every closed-centre spool (models/mm2_arm_hold/params/slow_valves.toml)."""
    fragment = ROOT / "models" / "mm2_arm_hold" / "params" / "slow_valves.toml"
    outcomes = {}
    for on in (False, True):
        out = tmp_path / f"compensated_{on}"
        options = ["--controller-option", "dead_time_compensation=true"] if on else []
        code = main(["run", "pick_and_place", "--model", "mm2_arm_hold", "--check", "--out", str(out), "--params",
                     str(fragment), *options])
        outcomes[on] = (code, json.loads((out / "summary.json").read_text())["check"]["passed"])
    assert outcomes == {False: (1, False), True: (0, True)}


@pytest.mark.parametrize("kind", ["closed_center_53", "four_22"])
def test_a_compensated_hold_settles_a_step_through_slow_valves(kind: str, tmp_path: Path) -> None:
    """The single axis' 25 mm steps (step_25mm --check) through 5 ms + 3 ms valves, compensated, on either
    closed circuit: in tolerance, and with fewer switches than uncompensated (the pulses the valve swallows)."""
    dynamics = [f"--set=extend.valve_dynamics.{key}={value!r}" for key, value in dataclasses.asdict(TYPICAL).items()
                if key != "law"]
    switches = {}
    for on in (False, True):
        out = tmp_path / f"{kind}_{on}"
        code = main(["run", "step_25mm", "--controller", "hold", f"--set=extend.circuit.kind={kind}", *dynamics,
                     "--controller-option", f"dead_time_compensation={str(on).lower()}", "--check", "--out", str(out)])
        summary = json.loads((out / "summary.json").read_text())
        switches[on] = summary["valve_switches"]["extend"]
        if on:
            assert code == 0 and summary["check"]["passed"]
    assert switches[True] < switches[False]
