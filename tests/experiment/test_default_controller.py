"""A model's own controller (``controller = "..."`` in pneumatics.toml): used wherever none is named."""

from __future__ import annotations

from pathlib import Path

import pytest

from pneumarm.control.registry import DEFAULT_CONTROLLER, default_controller
from pneumarm.errors import ParameterError
from pneumarm.experiment.assignments import parse_assignments
from pneumarm.experiment.parameters import parameters
from pneumarm.experiment.run import model_controller, run_motion
from pneumarm.model.loader import load_model
from pneumarm.simulation.progress import configure_logging

HOLD = load_model("mm2_arm_hold")
ARM = load_model("mm2_arm")

SHORT_MOVE = """format = "pneumarm-motion"
version = 1
model = "{model}"
[[step]]
kind = "move"
duration_s = 0.3
targets = {{ extend_mm = 30.0 }}
[[step]]
kind = "hold"
duration_s = 0.7
"""


@pytest.fixture(autouse=True)
def _fresh_logging():  # type: ignore[no-untyped-def]
    configure_logging(0)  # a handler on this test's stderr, not on one an earlier test closed
    yield
    configure_logging(0)


def variant(folder: Path, text: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "pneumatics.toml").write_text(text)
    return folder


def test_the_model_names_its_controller_else_the_papers_cascade() -> None:
    assert default_controller(HOLD) == default_controller("mm2_arm_hold") == "hold"
    assert default_controller(ARM) == default_controller("single_axis") == DEFAULT_CONTROLLER == "pwm_cascade"
    assert model_controller(HOLD).name == "hold" and model_controller(ARM).name == "pwm_cascade"
    assert model_controller(HOLD, "two_pressure_cascade").name == "two_pressure_cascade"


@pytest.mark.parametrize(("value", "match"), [
    ('"no_such_controller"', r"pneumatics.toml: controller = 'no_such_controller': must be one of \[.*'hold'"),
    ('"no_such_module:Thing"', r"pneumatics.toml: controller = 'no_such_module:Thing': cannot import"),
    ("3", r"pneumatics.toml: controller = 3: must be the name of the controller"),
])
def test_a_bad_controller_names_the_file(tmp_path: Path, value: str, match: str) -> None:
    folder = variant(tmp_path / "bad", f'base = "mm2_arm"\ncontroller = {value}\n')
    with pytest.raises(ParameterError, match=match):
        default_controller(load_model(folder) if value != "3" else folder)


def test_keys_without_a_controller_are_those_of_the_models_own() -> None:
    assert "controller.hold_band" in parameters(HOLD) and "controller.hold_band" not in parameters(ARM)
    assert "controller.saturation_handling" in parameters(ARM)
    options = parse_assignments(["controller.hold_band=3e-4"], HOLD)[3]
    assert options == {"hold_band": 3e-4}
    with pytest.raises(ParameterError, match=r"--set 'controller.hold_band': .*no such key"):
        parse_assignments(["controller.hold_band=3e-4"], ARM)
    # Naming another controller still reaches its keys.
    assert parse_assignments(["controller.hold_band=3e-4"], ARM, "hold")[3] == {"hold_band": 3e-4}


def test_a_run_without_a_controller_uses_the_models_and_records_it(tmp_path: Path) -> None:
    motion = tmp_path / "short.toml"
    motion.write_text(SHORT_MOVE.format(model="mm2_arm_hold"))
    result = run_motion(motion, tmp_path / "run", model=HOLD)
    assert result.summary["controller"] == "hold" and result.summary["model"] == "mm2_arm_hold"
    assert "spool" in result.summary["valves"]["extend"]  # the closed-centre valve ran


def test_a_study_without_controllers_runs_each_target_with_its_models_own(tmp_path: Path) -> None:
    from pneumarm.study import Study
    from pneumarm.study.spec import expand
    from pneumarm.study.studyfile import load_study

    motion = tmp_path / "short.toml"
    motion.write_text(SHORT_MOVE.format(model="mm2_arm_hold"))
    cases = expand(Study(targets=[str(motion), "step:mid:0.025"]))
    assert [(c.target.model, c.controller) for c in cases] == [("mm2_arm_hold", "hold"),
                                                               ("single_axis", "pwm_cascade")]
    assert {c.controller for c in expand(Study(targets=["step:mid:0.025"], model="mm2_arm_hold"))} == {"hold"}
    named = expand(Study(targets=[str(motion)], controllers=["two_pressure_cascade"]))
    assert [c.controller for c in named] == ["two_pressure_cascade"]  # a named one wins
    study = tmp_path / "study.toml"
    study.write_text(f'format = "pneumarm-study"\nversion = 1\ntarget = "{motion}"\n')
    assert load_study(study).controllers == ()
    study.write_text(f'format = "pneumarm-study"\nversion = 1\ntarget = "{motion}"\ncontrollers = []\n')
    with pytest.raises(ParameterError, match="controllers = \\[\\]: must be a list"):
        load_study(study)
