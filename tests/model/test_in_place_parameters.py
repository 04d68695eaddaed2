"""Parameters and body masses set on a compiled copy (no compile) give the model a compile gives, bit for bit."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from pneumarm.actuator.parameters import Friction, Leakage
from pneumarm.experiment.assignments import parse_assignments
from pneumarm.model.loader import PneumaticModel, compiled_layout, load_model, with_body_masses


def saved(model: PneumaticModel) -> bytes:
    """Every array of the compiled model (MuJoCo's own binary format)."""
    buffer = np.zeros(mujoco.mj_sizeModel(model.model), dtype=np.uint8)
    mujoco.mj_saveModel(model.model, None, buffer)
    return buffer.tobytes()


def assert_same_model(a: PneumaticModel, b: PneumaticModel) -> None:
    assert saved(a) == saved(b)
    assert a.parameters == b.parameters and a.joints == b.joints
    for name in ("actuator_ids", "joint_ids", "pressure_addresses", "mass_addresses", "gears"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


@pytest.fixture(scope="module")
def arm() -> PneumaticModel:
    return load_model("mm2_arm")


def changed(model: PneumaticModel) -> dict[str, object]:
    """Changes of valve, friction, supply and PWM on two joints (none alters the compiled layout)."""
    extend, lift = model.parameters["extend"], model.parameters["lift"]
    valve = dataclasses.replace(lift.valve, fill_area=lift.valve.fill_area * 0.8)
    return {"extend": dataclasses.replace(extend, supply_pressure=4.5e5, coulomb_friction=extend.coulomb_friction * 0.7,
                                          friction=Friction(scale=1.2)),
            "lift": dataclasses.replace(lift, valve=valve, pwm_sampling="natural")}


def test_actuator_parameters_set_in_place_equal_a_fresh_compile(arm: PneumaticModel) -> None:
    changes = changed(arm)
    in_place = arm.repacked(**changes)
    assert in_place.model is not arm.model
    assert_same_model(in_place, arm.with_parameters(**changes))
    assert_same_model(in_place, load_model("mm2_arm", **changes))
    assert saved(in_place) != saved(arm)  # the changes are there
    assert_same_model(arm, load_model("mm2_arm"))  # and the original is untouched


def test_a_change_of_layout_is_compiled_and_equals_a_fresh_load(arm: PneumaticModel) -> None:
    leaky = dataclasses.replace(arm.parameters["extend"], leakage=Leakage(seal=1e-11))
    assert compiled_layout(leaky) != compiled_layout(arm.parameters["extend"])
    model = arm.repacked(extend=leaky)
    assert model.model.nu == arm.model.nu and model.model.na > arm.model.na  # the leakage block was inserted
    assert_same_model(model, load_model("mm2_arm", extend=leaky))
    # and back: a leak-free joint on the grown model is compiled too
    assert_same_model(model.repacked(extend=arm.parameters["extend"]), arm)


def test_body_masses_set_on_a_copy_equal_a_fresh_compile(arm: PneumaticModel) -> None:
    masses = {"object": 0.6}
    assert_same_model(with_body_masses(arm, masses, recompile=False), with_body_masses(arm, masses))


def test_assignments_set_in_place_equal_a_fresh_compile(arm: PneumaticModel) -> None:
    items = ["extend.supply_pressure=4.2e5", "lift.valve.fill_area=1.5e-6", "scene.object.mass=0.45",
             "extend.friction.scale=0.9", "sensors.position_noise=2e-5", "controller.lift.natural_frequency=12"]
    fresh = parse_assignments(items, load_model("mm2_arm"))
    in_place = parse_assignments(items, arm, recompile=False)
    assert_same_model(in_place[0], fresh[0])
    assert in_place[1:] == fresh[1:]


def test_a_chamber_volume_refused_on_a_compile_is_refused_in_place(arm: PneumaticModel) -> None:
    from pneumarm.errors import ParameterError

    with pytest.raises(ParameterError) as compiled:
        parse_assignments(["extend.reference_position=0.19"], arm)
    with pytest.raises(ParameterError) as in_place:
        parse_assignments(["extend.reference_position=0.19"], arm, recompile=False)
    assert str(in_place.value) == str(compiled.value)
    assert "chamber 1 volume" in str(in_place.value)  # refused by the pack's stroke-volume check


def test_an_unknown_joint_is_refused_naming_the_joints(arm: PneumaticModel) -> None:
    from pneumarm.errors import ParameterError

    with pytest.raises(ParameterError, match=r"joint = 'elbow': must be one of \['"):
        arm.repacked(elbow=arm.parameters["extend"])
