"""The two-pressure cascade and the hold controller on every circuit of the single axis."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pneumarm_controllers import HoldController, PwmCascadeController, TwoPressureCascadeController

from pneumarm.actuator.parameters import Circuit
from pneumarm.control.protocol import Measurement, Plant, Reference
from pneumarm.model.loader import PneumaticModel
from pneumarm.simulation.simulator import Simulator


def with_circuit(model: PneumaticModel, kind: str) -> PneumaticModel:
    return model.with_parameters(extend=dataclasses.replace(model.parameters["extend"], circuit=Circuit(kind=kind)))


def step(t: float, reference: Reference) -> None:
    reference.position[0] = 0.05 if t < 1.0 else 0.15


def run(model: PneumaticModel, controller: object, duration: float = 2.0) -> tuple[np.ndarray, np.ndarray, int]:
    with Simulator(model, controller) as sim:  # type: ignore[arg-type]
        rec = sim.run(duration, step, compiled=False)
        assert rec.status == "ok", rec.failure
        return rec.signal("position", "extend"), rec.signal("pressure", "extend"), int(rec.switches.sum())


def test_on_the_paper_circuit_the_two_pressure_cascade_is_the_paper_cascade(single_axis: PneumaticModel) -> None:
    """With p2 = ps2 its pressure-difference error is the paper's p_c - p1: the same run bit for bit."""
    x_paper, p_paper, n_paper = run(single_axis, PwmCascadeController())
    x_two, p_two, n_two = run(single_axis, TwoPressureCascadeController())
    assert np.array_equal(x_paper, x_two) and np.array_equal(p_paper, p_two) and n_paper == n_two


@pytest.mark.parametrize("kind", ["two_3way", "closed_center_53", "four_22", "proportional_53"])
def test_the_two_pressure_cascade_settles_a_step_on_every_circuit(single_axis: PneumaticModel, kind: str) -> None:
    x, _, _ = run(with_circuit(single_axis, kind), TwoPressureCascadeController())
    assert abs(x[-1] - 0.15) < 5e-4  # the paper's accuracy on this axis (docs/physics.md)


@pytest.mark.parametrize("kind", ["closed_center_53", "four_22"])
def test_the_hold_controller_switches_less_and_holds_within_its_band(single_axis: PneumaticModel, kind: str) -> None:
    model = with_circuit(single_axis, kind)
    _, _, cascade = run(model, TwoPressureCascadeController())
    # The axis' cascade ends in stick-slip about 0.2 mm off: a hold band of the 0.5 mm spec.
    hold = HoldController(hold_band=5e-4, release_band=1e-3)
    x, _, switches = run(model, hold)
    assert switches < cascade
    assert abs(x[-1] - 0.15) <= hold.release_band
    assert hold.holding[0]  # it ends holding, valves closed


class HeldChamber2:
    """The paper's cascade on chamber 1's valve; chamber 2's 3-way valve held at ps2 by a PI loop (h = 2 kPa)."""

    name = "held_chamber2"
    valve_commands = True

    def __init__(self) -> None:
        self.inner = PwmCascadeController()

    def filter_cutoffs(self, plant: Plant) -> dict[str, float]:
        return self.inner.filter_cutoffs(plant)

    def reset(self, plant: Plant, measurement: Measurement, reference: Reference, hold_preset: bool) -> None:
        self.inner.reset(plant, measurement, reference, hold_preset)
        self.duty = np.zeros(1)
        self.ps2 = plant.parameters["extend"].regulated_pressure
        self.integral, self.period = 0.0, plant.control_period

    def compute(self, time: float, reference: Reference, measurement: Measurement, command: np.ndarray) -> None:
        self.inner.compute(time, reference, measurement, self.duty)
        command[:, 0] = self.duty
        error = self.ps2 - float(measurement.pressure2_raw[0])
        self.integral += error * self.period
        command[0, 1] = min(max(0.5 + (error + 50.0 * self.integral) / 4000.0, 0.0), 1.0)


def test_two_3way_with_chamber_2_held_at_ps2_reaches_the_paper_accuracy(single_axis: PneumaticModel) -> None:
    """The paper's claim side by side: same end accuracy; the move differs (chamber 2's valve saturates)."""
    x_paper, _, _ = run(single_axis, PwmCascadeController())
    x_two, _, _ = run(with_circuit(single_axis, "two_3way"), HeldChamber2())
    assert abs(x_paper[-1] - 0.15) < 5e-4 and abs(x_two[-1] - 0.15) < 5e-4
    # At rest (the last 0.2 s before the second step) both hold the set point alike. During a move
    # chamber 2's 3-way valve cannot pass the D2 v flow (about 7e-4 kg/s at 0.5 m/s against its
    # 5e-4 kg/s choked exhaust), so the trajectories part by about 1 cm then (docs/physics.md,
    # "Valve circuits").
    assert np.max(np.abs(x_two[800:1000] - x_paper[800:1000])) < 5e-4
    assert np.max(np.abs(x_two - x_paper)) > 1e-3


@pytest.mark.slow
def test_the_arm_on_closed_centres_holds_pick_and_place_with_far_fewer_switches() -> None:
    """Every joint closed_center_53 with the hold controller: the check passes, with a fraction of the
    paper cascade's switches and air (README, "Valve circuits: one pressure or two")."""
    from pneumarm.experiment.run import run_motion
    from pneumarm.model.loader import load_model
    arm = load_model("mm2_arm")
    paper = run_motion("pick_and_place", None, progress=None, plots=False)
    # Closed centres on the paper's 20 ms carrier (the arm's 5-10 ms carriers triple the moves' switching).
    changes = {j: dataclasses.replace(p, circuit=Circuit(kind="closed_center_53"), pwm_period=0.02)
               for j, p in arm.parameters.items()}
    held = run_motion("pick_and_place", None, model=arm.with_parameters(**changes), controller=HoldController(),
                      progress=None, plots=False)
    assert paper.summary["check"]["passed"] and held.summary["check"]["passed"], held.summary["check"]
    switches = {name: sum(r.summary["valve_switches"].values()) for name, r in (("paper", paper), ("held", held))}
    assert switches["held"] <= 3000 and switches["held"] * 10 < switches["paper"], switches
    assert held.summary["air_consumed_total_kg"] * 5 < paper.summary["air_consumed_total_kg"]
    assert held.summary["valves"]["wrist_roll"]["spool"]["switches"] == 0  # it only holds: never switches


@pytest.mark.parametrize("kind", ["closed_center_53", "two_3way"])
def test_the_two_pressure_controllers_run_on_a_sagging_shared_supply_with_a_seal_leak(
        single_axis: PneumaticModel, kind: str) -> None:
    """Both chambers' valves on a small reservoir and a seal leak between the chambers: the step still settles.

    Measurement.supply is min(ps1, p_r), the pressure feeding both valves of the joint.
    """
    from pneumarm.actuator.parameters import Leakage
    from pneumarm.actuator.supply import Supply

    params = dataclasses.replace(single_axis.parameters["extend"], circuit=Circuit(kind=kind), supply="line",
                                 leakage=Leakage(seal=1e-11, atmosphere=3e-13))
    model = single_axis.with_changes(parameters={"extend": params},
                                     supplies={"line": Supply(volume=3e-5, set_pressure=400e3, flow_limit=3e-4)})
    controller = HoldController(hold_band=5e-4, release_band=1e-3) if kind == "closed_center_53" \
        else TwoPressureCascadeController()
    with Simulator(model, controller) as sim:  # type: ignore[arg-type]
        rec = sim.run(2.0, step, compiled=False)
        assert rec.status == "ok", rec.failure
        reservoir = rec.signal("supply", "extend")  # the recorded p_r
        assert np.min(reservoir) < params.supply_pressure  # the line sagged below ps1 and fed both valves
        assert np.all(sim.measurement.supply <= params.supply_pressure)
        assert abs(rec.signal("position", "extend")[-1] - 0.15) < 1e-3
