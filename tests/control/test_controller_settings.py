"""Per-joint settings of any registered controller: declared by the controller, read from the
parameter file, changed with ``--set controller.<joint>.<setting>``."""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from pneumarm.control.protocol import Measurement, Plant, Reference
from pneumarm.control.registry import controller_settings, make_configured_controller, make_controller
from pneumarm.errors import ParameterError
from pneumarm.experiment.assignments import parse_assignments
from pneumarm.model.loader import load_model, models_root
from pneumarm.simulation.simulator import Simulator

SPEC = "test_controller_settings:Proportional"


@dataclass(frozen=True, kw_only=True)
class ProportionalSettings:
    """Duty = 0.5 + gain * (x_d - x), per joint."""

    gain: float = 10.0
    """Duty per metre of position error [1/m]."""


class Proportional:
    """A test-only controller with per-joint settings."""

    name = "proportional"
    SETTINGS = ProportionalSettings

    def __init__(self, settings: dict[str, ProportionalSettings] | None = None) -> None:
        self.settings = dict(settings or {})

    def reset(self, plant: Plant, measurement: Measurement, reference: Reference, hold_preset: bool) -> None:
        self.gains = np.array([self.settings.get(j, ProportionalSettings()).gain for j in plant.joints])

    def compute(self, time: float, reference: Reference, measurement: Measurement, duty: np.ndarray) -> None:
        duty[:] = np.clip(0.5 + self.gains * (reference.position - measurement.position), 0.0, 1.0)


def model_with_settings(tmp_path: Path, table: str) -> Path:
    folder = tmp_path / "single_axis"
    shutil.copytree(models_root() / "single_axis", folder)
    with (folder / "pneumatics.toml").open("a") as stream:
        stream.write(table)
    return folder


def test_the_parameter_file_and_set_reach_the_controllers_settings(tmp_path: Path) -> None:
    model = load_model(model_with_settings(tmp_path, "\n[controller_settings.proportional.extend]\ngain = 2.5\n"))
    from_file = controller_settings(Proportional, model)
    assert from_file == {"extend": ProportionalSettings(gain=2.5)}
    model, _, settings, options = parse_assignments(["controller.extend.gain=4"], model, SPEC)
    controller = make_configured_controller(SPEC, options, settings, model.cascades)
    assert controller.settings == {"extend": ProportionalSettings(gain=4.0)}
    # ... and the controller runs with it: duty 0.5 + 4 * 0.05 = 0.7 on the first period.
    with Simulator(model, controller, control_period=1e-3) as sim:
        sim.reset(positions={"extend": 0.05})
        sim.step(Reference.hold(np.array([0.1])))
        assert sim.duty[0] == pytest.approx(0.5 + 4.0 * (0.1 - sim.measurement.position[0]), rel=1e-9)
    # Through the API: the same settings from the file.
    api = make_controller(SPEC, settings=controller_settings(Proportional, model))
    assert api.settings == {"extend": ProportionalSettings(gain=2.5)}


def test_a_joint_without_a_table_is_set_from_the_defaults(single_axis: object) -> None:
    model, _, settings, _ = parse_assignments(["controller.extend.gain=3"], single_axis, SPEC)
    assert settings == {"extend": ProportionalSettings(gain=3.0)}


def test_bad_controller_settings_are_refused(tmp_path: Path) -> None:
    model = load_model(model_with_settings(tmp_path, "\n[controller_settings.proportional.extend]\ngian = 2.5\n"))
    with pytest.raises(ParameterError, match=r"proportional\]\.extend: 'gian': must be one of \['gain'\]"):
        controller_settings(Proportional, model)
    with pytest.raises(ParameterError, match="controller.extend"):
        parse_assignments(["controller.extend.natural_frequency=3"], load_model("single_axis"), SPEC)


def test_the_pwm_cascade_keeps_its_controllers_tables() -> None:
    from pneumarm_controllers.pwm_cascade import PwmCascadeController

    model = load_model("single_axis")
    assert controller_settings(PwmCascadeController, model) == model.cascades


@pytest.mark.parametrize("spec, owner", [("pwm_cascade", "PwmCascadeController"),
                                         ("two_pressure_cascade", "TwoPressureCascadeController"),
                                         ("hold", "HoldController")])
def test_cascade_settings_missing_a_joint_name_the_controller_and_joints(spec: str, owner: str) -> None:
    model = load_model("mm2_arm")
    partial = {j: model.cascades[j] for j in ("lift", "extend")}
    controller = make_controller(spec, settings=partial)
    with pytest.raises(ParameterError, match=rf"{owner}\.settings: no settings for joints "
                                            r"\['base_yaw', 'wrist_roll', 'gripper'\]"):
        Simulator(model, controller).reset()
