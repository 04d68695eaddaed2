"""PWM sampling: the latched modulator of the paper (Fig 2) and the natural comparator."""

from __future__ import annotations

import numpy as np
import pytest

from pneumarm.control.protocol import Measurement, Plant, Reference
from pneumarm.errors import ParameterError
from pneumarm.model.loader import load_model, replace_parameter
from pneumarm.physics.pwm import latch_duties
from pneumarm.simulation.simulator import Simulator

DT = 1e-4  # s, the single axis's physics step


class SteppedDuty:
    """Open-loop duty that changes every control period: 0.9, 0.1, 0.9, ... (seeded jitter)."""

    name = "stepped_duty"

    def reset(self, plant: Plant, measurement: Measurement, reference: Reference, hold_preset: bool) -> None:
        self.rng = np.random.default_rng(3)
        self.history: list[tuple[float, float]] = []

    def compute(self, time: float, reference: Reference, measurement: Measurement, duty: np.ndarray) -> None:
        duty[:] = self.rng.uniform(0.05, 0.95)
        self.history.append((time, float(duty[0])))


def run_stepped(sampling: str, period: float, control_period: float = 1e-3, duration: float = 0.2,
                integrator: str | None = None) -> tuple[list[tuple[float, float]], int, list[float]]:
    """The controller's duties, the simulator's switch count and data.ctrl after each period."""
    model = replace_parameter(load_model("single_axis"), "extend", pwm_period=period, pwm_sampling=sampling)
    controller = SteppedDuty()
    ctrl = []
    with Simulator(model, controller, control_period=control_period, integrator=integrator) as sim:
        sim.reset({"extend": 0.1})
        for _ in range(round(duration / control_period)):
            sim.step()
            ctrl.append(float(sim.data.ctrl[0]))
        return controller.history, int(sim.switches[0]), ctrl


def open_states(history: list[tuple[float, float]], sampling: str, period: float, control_period: float,
                duration: float) -> np.ndarray:
    """The valve state per physics step as the paper's modulator (or the comparator) defines it."""
    steps = round(duration / DT)
    per_control = round(control_period / DT)
    per_carrier = round(period / DT)
    out = np.zeros(steps)
    latched = 0.0
    for k in range(steps):
        running = history[k // per_control][1]
        if k % per_carrier == 0:
            latched = running
        duty = latched if sampling == "latched" else running
        out[k] = (k % per_carrier) < duty * per_carrier
    return out


def switch_count(states: np.ndarray) -> int:
    return int(np.count_nonzero(np.diff(np.concatenate([[0.0], states]))))


@pytest.mark.parametrize("period", [0.005, 0.020, 0.0025, 0.100])
def test_latched_valve_opens_once_per_carrier_period_for_the_duty_read_at_its_start(period: float) -> None:
    duration = 0.4
    history, switches, ctrl = run_stepped("latched", period, duration=duration)
    per_carrier = round(period / DT)
    expected = open_states(history, "latched", period, 1e-3, duration)
    # Every carrier period: one opening of ceil(duty * steps) steps at its start, then closed.
    for start in range(0, expected.size, per_carrier):
        window = expected[start:start + per_carrier]
        duty = history[start // 10][1]
        assert window.sum() == np.ceil(duty * per_carrier - 1e-9)
        assert np.all(np.diff(window) <= 0)  # open first, then exhausting
    # The simulator counted exactly the switches of that modulator.
    assert switches == switch_count(expected)
    # data.ctrl (the duty the valve sees) only took values the controller gave at carrier starts.
    assert set(ctrl) <= {history[s // 10][1] for s in range(0, expected.size, per_carrier)}


def test_natural_sampling_follows_the_running_duty_and_switches_more() -> None:
    history, natural, ctrl = run_stepped("natural", 0.020)
    assert natural == switch_count(open_states(history, "natural", 0.020, 1e-3, 0.2))
    assert ctrl == [d for _, d in history]
    _, latched, _ = run_stepped("latched", 0.020)
    assert latched <= 2 * round(0.2 / 0.020)  # at most one opening and one closing per period
    assert natural > 2 * latched


def test_control_period_longer_than_the_carrier_latches_every_carrier_start() -> None:
    # 5 ms control period, 2 ms carrier: carrier periods start inside control periods.
    history, switches, _ = run_stepped("latched", 0.002, control_period=0.005)
    assert switches == switch_count(open_states(history, "latched", 0.002, 0.005, 0.2))
    assert switches == 2 * round(0.2 / 0.002)  # duties in (0.05, 0.95): open and close each period


def test_rk4_sees_one_duty_per_carrier_period() -> None:
    """RK4 evaluates the callback at t + dt/2 and t + dt: ctrl only changes between mj_step calls."""
    history, switches, ctrl = run_stepped("latched", 0.020, duration=0.1, integrator="rk4")
    by_period = np.array(ctrl).reshape(5, 20)
    assert np.all(by_period == by_period[:, :1])  # constant through each carrier period
    assert by_period[:, 0].tolist() == [history[20 * k][1] for k in range(5)]
    assert switches == switch_count(open_states(history, "latched", 0.020, 1e-3, 0.1))


def test_latch_kernel_reports_the_next_carrier_start() -> None:
    carrier = np.array([200, 50, 200], dtype=np.int64)
    latched = np.array([True, True, False])
    duty, seen = np.array([0.3, 0.6, 0.9]), np.zeros(3)
    assert latch_duties(130, carrier, latched, duty, seen) == 20  # joint 1: 130 -> 150
    assert seen.tolist() == [0.0, 0.0, 0.9]  # only the natural valve followed
    assert latch_duties(200, carrier, latched, duty, seen) == 50
    assert seen.tolist() == [0.3, 0.6, 0.9]
    assert latch_duties(7, np.array([200], dtype=np.int64), np.array([False]), duty[:1], seen[:1]) > 10**12


def test_pwm_sampling_is_validated_and_settable_from_the_command_line() -> None:
    from pneumarm.cli import parse_assignments

    with pytest.raises(ParameterError, match="pwm_sampling.*'latched', 'natural'"):
        replace_parameter(load_model("single_axis"), "extend", pwm_sampling="sampled")
    arm = load_model("mm2_arm")
    assert {p.pwm_sampling for p in arm.parameters.values()} == {"latched"}
    model, *_ = parse_assignments(["pwm_sampling=natural", "lift.pwm_sampling=latched"], arm)
    assert {j: p.pwm_sampling for j, p in model.parameters.items()} == {
        j: ("latched" if j == "lift" else "natural") for j in arm.joints}
