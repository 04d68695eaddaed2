"""Friction adaptation and load estimate of the two-pressure controllers: the paper cascade's laws on the force
both chambers make."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pneumarm_controllers import HoldController, TwoPressureCascadeController

from pneumarm.actuator.parameters import Circuit
from pneumarm.control.protocol import MODE_FORCE, Reference
from pneumarm.errors import ParameterError
from pneumarm.model.loader import PneumaticModel, load_model
from pneumarm.simulation.simulator import Simulator

ROOT = Path(__file__).resolve().parents[2]
JOINTS = ("base_yaw", "lift", "extend", "wrist_roll", "gripper")


def valve_pairs(scale: float = 1.0) -> PneumaticModel:
    """The paper's single axis on a four_22 valve pair, every friction force scaled by ``scale``."""
    model = load_model("single_axis")
    params = model.parameters["extend"]
    return model.with_parameters(extend=dataclasses.replace(
        params, circuit=Circuit(kind="four_22"), friction=dataclasses.replace(params.friction, scale=scale)))


def run(model: PneumaticModel, controller: HoldController | TwoPressureCascadeController, start: float,
        target: float, duration: float) -> dict[str, np.ndarray]:
    """From rest at ``start`` [m], the chambers' forces in balance (p2 at ps2), towards ``target`` [m]."""
    q = model.parameters["extend"]
    balanced = q.atmospheric_pressure + (q.regulated_displacement / q.controlled_displacement
                                         * (q.regulated_pressure - q.atmospheric_pressure))
    with Simulator(model, controller) as sim:
        sim.reset({"extend": start}, {"extend": balanced, "extend.chamber2": q.regulated_pressure},
                  reference={"extend": target})
        return sim.run(duration).columns()


def test_bad_values_are_refused() -> None:
    with pytest.raises(ParameterError, match="HoldController.friction_adaptation = ''"):
        HoldController(friction_adaptation="")
    with pytest.raises(ParameterError, match="TwoPressureCascadeController.friction_adaptation = 1"):
        TwoPressureCascadeController(friction_adaptation=1)  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match=r"HoldController.friction_adaptation: unknown joints \['elbow'\]"):
        run(valve_pairs(), HoldController(friction_adaptation=["elbow"]), 0.0, 0.0, 0.01)


@pytest.mark.parametrize("option", ["friction_adaptation", "load_compensation"])
@pytest.mark.parametrize("controller", [HoldController, TwoPressureCascadeController])
def test_off_or_on_no_joint_is_bit_identical_to_neither(controller: type[HoldController], option: str) -> None:
    model = valve_pairs(1.3)
    reference = run(model, controller(), 0.0, 4e-3, 0.6)
    for value in (False, ()):
        adapted = run(model, controller(**{option: value}), 0.0, 4e-3, 0.6)
        for key in reference:
            assert np.array_equal(reference[key], adapted[key], equal_nan=True), (value, key)


def test_one_joint_name_is_that_joint() -> None:
    """``--controller-option load_compensation=lift`` hands the constructor a string, not a list."""
    assert HoldController(load_compensation="extend").load_compensation == ("extend",)
    with pytest.raises(ParameterError, match=r"HoldController.load_compensation: unknown joints \['lift'\]"):
        run(valve_pairs(), HoldController(load_compensation="lift"), 0.0, 0.0, 0.01)


def test_a_holding_joint_does_not_learn_from_standing_still() -> None:
    """Valves closed outside eq 18's dead band (0.35 mm off, delta 0.25 mm): still, but not stuck on friction.

    The same offset with the hold's band below it is a joint stuck on its friction: there the estimate ramps.
    """
    model, offset = valve_pairs(), 3.5e-4
    holding = HoldController(friction_adaptation=True, hold_band=4e-4, release_band=1e-3)
    held = run(model, holding, 0.05 - offset, 0.05, 0.5)
    assert not np.any(held["extend.valve"] != 0.0)  # closed throughout: it held
    np.testing.assert_array_equal(holding.friction_estimate, holding.alpha_fc)
    pushing = HoldController(friction_adaptation=True)
    run(model, pushing, 0.05 - offset, 0.05, 0.5)
    assert not np.array_equal(pushing.friction_estimate, pushing.alpha_fc)


def test_a_holding_joint_does_not_estimate_a_load_and_a_release_restores_the_estimate_before_the_grip() -> None:
    """Outside eq 18's band at rest the load estimate integrates the position error, not while the valves hold."""
    model, offset = valve_pairs(), 3.5e-4
    holding = HoldController(load_compensation=True, hold_band=4e-4, release_band=1e-3)
    run(model, holding, 0.05 - offset, 0.05, 0.5)
    assert holding.load[0] == 0.0
    pushing = HoldController(load_compensation=True)
    run(model, pushing, 0.05 - offset, 0.05, 0.5)
    assert pushing.load[0] != 0.0  # not held: the error outside the band is integrated
    before = pushing.load.copy()
    grip = Reference.hold(np.array([0.05]))
    grip.mode[0] = MODE_FORCE
    pushing._track_grip(grip)
    pushing.load[0] += 5.0  # what a payload would add while gripped
    pushing._track_grip(Reference.hold(np.array([0.05])))
    np.testing.assert_array_equal(pushing.load, before)


@pytest.fixture(scope="module")
def slow_valve_checks(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, bool], dict[str, Any]]:
    """pick_and_place on mm2_arm_hold with four_22 on every joint, 5 ms + 3 ms valves, seal leaks, the shared line
    and friction x0.7 / x1.0, compensated, without and with the adaptation: {(scale, adapted): the check}."""
    from pneumarm.cli import main

    folder = ROOT / "models" / "mm2_arm_hold" / "params"
    pairs = [arg for j in JOINTS for arg in ("--set", f"{j}.circuit.kind=four_22")]
    checks = {}
    for scale, adapted in (("0_7", False), ("0_7", True), ("1_0", True)):
        out = tmp_path_factory.mktemp(f"{scale}_{adapted}")
        main(["run", "pick_and_place", "--model", "mm2_arm_hold", "--out", str(out), "--overwrite", "--check", "-q",
              "--params", str(folder / "slow_valves.toml"),
              "--params", str(folder / f"imperfect_friction_{scale}.toml"),
              "--controller-option", "dead_time_compensation=true",
              "--controller-option", f"friction_adaptation={str(adapted).lower()}", *pairs])
        checks[scale, adapted] = json.loads((out / "summary.json").read_text())["check"]
    return checks


@pytest.mark.slow
def test_less_friction_hunts_without_the_adaptation_and_passes_with_it(slow_valve_checks) -> None:
    """At 0.7 Fc the fixed eq-18 step pushes the extend through its dead band and it hunts +-2 mm at 100 mm
    (docs/physics.md, "Control that copes with friction that varies"); the adaptation steps it down."""
    assert not slow_valve_checks["0_7", False]["passed"]
    assert slow_valve_checks["0_7", True]["passed"], slow_valve_checks["0_7", True]["failures"]
    assert slow_valve_checks["1_0", True]["passed"], slow_valve_checks["1_0", True]["failures"]
