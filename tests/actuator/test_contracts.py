"""Contracts defined once: the activation layout, eq 5's force, and every model's stability."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from pneumarm.actuator import activation
from pneumarm.control.protocol import Measurement, Plant, Reference
from pneumarm.model.loader import PneumaticModel, available_models, load_model
from pneumarm.simulation.simulator import Simulator


def test_the_activation_layout_is_what_the_kernel_integrates() -> None:
    model = load_model("single_axis")
    thermal_model = model.parameters["extend"].thermal_model
    params = model.parameters["extend"]
    assert params.activation_size == activation.activation_size(thermal_model) == model.model.actuator_actnum[0]
    start = int(model.model.actuator_actadr[0])
    assert model.pressure_addresses[0] == start + activation.pressure_slot(thermal_model)
    assert model.mass_addresses[0] == start + activation.SUPPLY_MASS
    with Simulator(model, Hold(0.0), control_period=1e-3) as sim:
        sim.reset(pressures={"extend": 2.5e5})
        act = sim.data.act
        assert act[start + activation.NET_MASS] == act[start + activation.SUPPLY_MASS] == 0.0
        assert act[model.pressure_addresses[0]] == 2.5e5
        for _ in range(50):
            sim.step()
        # Exhausting (duty 0): chamber 1 loses mass and p1 falls.
        assert act[start + activation.NET_MASS] < 0.0
        assert act[model.pressure_addresses[0]] < 2.5e5


def test_energy_model_layout_has_the_temperature_slot() -> None:
    assert activation.activation_size("energy") == 4 and activation.pressure_slot("energy") == 3
    assert activation.TEMPERATURE == 2 and activation.pressure_slot("polytropic") == 2


class Hold:
    """A constant duty on every joint."""

    name = "hold"

    def __init__(self, duty: float) -> None:
        self.duty = duty

    def reset(self, plant: Plant, measurement: Measurement, reference: Reference, hold_preset: bool) -> None:
        pass

    def compute(self, time: float, reference: Reference, measurement: Measurement, duty: np.ndarray) -> None:
        duty[:] = self.duty


def test_piston_force_is_the_force_mujoco_applies_at_rest(single_axis: PneumaticModel) -> None:
    params = single_axis.parameters["extend"]
    with Simulator(single_axis, Hold(0.5), control_period=1e-3) as sim:
        sim.reset(pressures={"extend": 3.0e5})
        sim.data.qvel[:] = 0.0  # at rest: the stiction-excess term tanh(v / v_s) is zero
        mujoco.mj_forward(sim.model, sim.data)
        applied = float(sim.data.actuator_force[single_axis.actuator_ids[0]])
    assert applied == pytest.approx(params.piston_force(3.0e5), rel=1e-12)
    assert params.piston_force(3.0e5) == pytest.approx(params.controlled_displacement * 3.0e5
                                                       - params.holding_force_offset(), rel=1e-12)


class NoisyValves:
    """Seeded random valve duties, a new draw each control period."""

    name = "noisy_valves"

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def reset(self, plant: Plant, measurement: Measurement, reference: Reference, hold_preset: bool) -> None:
        pass

    def compute(self, time: float, reference: Reference, measurement: Measurement, duty: np.ndarray) -> None:
        duty[:] = self.rng.uniform(0.0, 1.0, duty.shape)


class NoisyValveCommands(NoisyValves):
    """Seeded random commands of every valve of a joint, each over its circuit's range."""

    name = "noisy_valve_commands"
    valve_commands = True

    def reset(self, plant: Plant, measurement: Measurement, reference: Reference, hold_preset: bool) -> None:
        from pneumarm.control.protocol import COMMAND_RANGES

        self.ranges = np.array([COMMAND_RANGES[c] for c in plant.circuits])

    def compute(self, time: float, reference: Reference, measurement: Measurement, duty: np.ndarray) -> None:
        low, high = self.ranges[:, :1], self.ranges[:, 1:]
        duty[:] = low + (high - low) * self.rng.uniform(0.0, 1.0, duty.shape)


@pytest.mark.parametrize("name", available_models())
def test_every_model_is_stable_under_noisy_valve_commands(name: str) -> None:
    """One simulated second of random duties: no MuJoCo warning, no NaN, pressures in range."""
    model = load_model(name)
    noisy = NoisyValveCommands if model.two_pressures else NoisyValves  # a closed-centre arm: every valve
    with Simulator(model, noisy(seed=20261215), control_period=1e-3) as sim:
        sim.reset()
        recording = sim.run(1.0)
        assert sim.warnings == []
        state = np.concatenate([sim.data.qpos, sim.data.qvel, sim.data.act])
    assert recording.status == "ok" and np.isfinite(state).all()
    for joint in model.joints:
        params = model.parameters[joint]
        pressure = recording.signal("pressure", joint)
        assert np.isfinite(pressure).all()
        assert pressure.min() > 0.9 * params.atmospheric_pressure and pressure.max() < 1.1 * params.supply_pressure


def test_joint_kinds_are_an_enum_that_reads_as_the_text() -> None:
    from pneumarm.errors import ParameterError
    from pneumarm.model.joint_kind import JointKind, display_unit, format_position

    arm = load_model("mm2_arm")
    kinds = dict(zip(arm.joints, arm.joint_kinds))
    assert kinds["extend"] is JointKind.SLIDE and kinds["base_yaw"] is JointKind.HINGE
    assert kinds["extend"] == "slide" and JointKind("hinge") is JointKind.HINGE  # the MJCF/run-file words
    assert (JointKind.SLIDE.si_unit, JointKind.HINGE.si_unit) == ("m", "rad")
    assert display_unit(JointKind.SLIDE) == display_unit("m") == (1e3, "mm")
    assert display_unit("hinge") == display_unit("rad") == pytest.approx((57.29577951308232, "deg"))
    with pytest.raises(ParameterError, match="must be a slide or hinge joint"):
        JointKind.of_mujoco(int(mujoco.mjtJoint.mjJNT_FREE))
    with pytest.raises(ParameterError, match="joint kind = 'ball'"):
        display_unit("ball")
    assert format_position(5e-4, JointKind.SLIDE) == "0.500 mm" and format_position(math.pi, "rad", 1) == "180.0 deg"
    assert JointKind.of_urdf("prismatic") is JointKind.SLIDE
    assert JointKind.of_urdf("revolute") is JointKind.of_urdf("continuous") is JointKind.HINGE
    with pytest.raises(ParameterError, match="wrist: type = 'fixed': must be a prismatic, revolute or continuous"):
        JointKind.of_urdf("fixed", "wrist")


def test_the_parameter_slots_are_where_the_kernel_reads_them(single_axis: PneumaticModel) -> None:
    from pneumarm.actuator.bridge import pack_parameters

    params = single_axis.parameters["extend"]
    dyn, gain, bias = pack_parameters(params, -1.0, 2.0e5, 300.0)
    assert dyn[activation.DYN_TAG] == activation.PNEUMATIC_TAG
    assert (dyn[activation.DYN_D1], dyn[activation.DYN_V0]) == (params.controlled_displacement, params.dead_volume)
    assert dyn[activation.DYN_LREF] == -params.reference_position
    assert (dyn[activation.DYN_P_REF], dyn[activation.DYN_T_REF]) == (2.0e5, 300.0)
    assert gain[activation.GAIN_VALVE] == params.valve.code()
    valve_slots = gain[activation.GAIN_VALVE_FIRST:activation.GAIN_VALVE_FIRST + activation.VALVE_SLOTS]
    assert np.array_equal(valve_slots, params.valve.packed())
    assert (gain[activation.GAIN_PS1], gain[activation.GAIN_TS], gain[activation.GAIN_PERIOD]) == (
        params.supply_pressure, params.supply_temperature, params.pwm_period)
    assert (bias[activation.BIAS_D2], bias[activation.BIAS_PS2], bias[activation.BIAS_P4]) == (
        params.regulated_displacement, params.regulated_pressure, params.atmospheric_pressure)
    assert activation.GAIN_PERIOD < 10  # MuJoCo's mjNGAIN


def test_the_gain_design_sees_the_chamber_volume_of_a_reversed_gear() -> None:
    """The gripper's chamber 1 grows as q falls (gear -1): the gain design and the kernel agree on V1."""
    from pneumarm.control.gains import pressure_loop_gain, simplified_model
    from pneumarm.physics import pneumatics as phys

    arm = load_model("mm2_arm")
    j = arm.joints.index("gripper")
    gear = float(arm.gears[j])
    assert gear == -1.0
    params, aid = arm.parameters["gripper"], int(arm.actuator_ids[j])
    dyn = arm.model.actuator_dynprm[aid]
    low, high = arm.model.jnt_range[int(arm.joint_ids[j])]
    for q in (low, 0.5 * (low + high), high):
        kernel = phys.chamber_volume(gear * q, dyn[activation.DYN_LREF], dyn[activation.DYN_D1], dyn[activation.DYN_V0])
        assert simplified_model(params, q, gear=gear).volume == pytest.approx(kernel, rel=1e-12)
    # The volume grows towards the closed end (low q) and the inner loop is slower in the larger chamber.
    assert simplified_model(params, low, gear=gear).volume > simplified_model(params, high, gear=gear).volume
    band = arm.cascades["gripper"].pwm_band if "gripper" in arm.cascades else 3.0e4
    assert pressure_loop_gain(params, low, band, gear=gear) < pressure_loop_gain(params, high, band, gear=gear)


def test_the_operating_pressure_is_where_eq_5_carries_the_load(single_axis: PneumaticModel) -> None:
    from pneumarm.control.gains import operating_pressure

    params = single_axis.parameters["extend"]
    for load in (0.0, 25.0, -10.0):
        assert params.piston_force(operating_pressure(params, external_force=load)) == pytest.approx(load, abs=1e-9)
