"""A study's model: every target on it, from the API, a study file's `model` key or the model folder it lies in."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from pneumarm.errors import ParameterError
from pneumarm.model.loader import models_root
from pneumarm.motion.script import Motion, MoveStep
from pneumarm.study import Study, load_study
from pneumarm.study.execute import validate_target
from pneumarm.study.spec import expand
from pneumarm.study.studyfile import StudyFileError, shipped_studies


@pytest.fixture
def my_axis(tmp_path: Path) -> Path:
    folder = tmp_path / "my_axis"
    shutil.copytree(models_root() / "single_axis", folder)
    return folder


def test_study_model_moves_every_target_and_changes_their_keys(my_axis: Path) -> None:
    own = expand(Study(targets=["step:mid:0.025", "step_25mm"]))
    moved = expand(Study(targets=["step:mid:0.025", "step_25mm"], model=my_axis))
    assert [c.target.model for c in own] == ["single_axis", "single_axis"]
    assert [c.target.model for c in moved] == [str(my_axis.resolve())] * 2
    assert all(c.target.retargeted for c in moved) and not any(c.target.retargeted for c in own)
    assert not {c.key for c in own} & {c.key for c in moved}


def test_study_model_equal_to_a_targets_own_leaves_it_as_it_is() -> None:
    own = expand(Study(targets=["step:mid:0.025", "step_extend"]))
    named = expand(Study(targets=["step:mid:0.025", "step_extend"], model="single_axis"))
    assert [c.key for c in own][:1] == [c.key for c in named][:1]  # the step already runs on single_axis
    assert named[1].target.model == "single_axis" and named[1].target.retargeted  # the arm's motion moved
    validate_target(named[1].target)  # step_extend needs only the joint extend


def test_a_retargeted_motion_is_checked_against_the_models_joints() -> None:
    (case,) = expand(Study(targets=["step_lift"], model="single_axis"))
    with pytest.raises(ParameterError, match=r"targets.lift_mm: unknown joint"):
        validate_target(case.target)


def test_a_python_motion_is_checked_against_the_study_model() -> None:
    motion = Motion(model="mm2_arm", steps=(MoveStep(duration=1.0, targets={"lift": 0.05}),))
    (case,) = expand(Study(targets=[motion], model="single_axis"))
    with pytest.raises(ParameterError, match=r"lift"):
        validate_target(case.target)


@pytest.mark.parametrize("model", [3, ""])
def test_study_model_must_name_a_model(model: object) -> None:
    with pytest.raises(ParameterError, match=r"Study.model = .*: must be a model name or a model folder"):
        Study(targets=["step:mid:0.025"], model=model)  # type: ignore[arg-type]


def test_an_unknown_study_model_is_refused_naming_the_models() -> None:
    with pytest.raises(ParameterError,
                       match=r"model = 'nothere': must be one of \['mm2_arm', 'mm2_arm_hold', 'single_axis'\]"):
        expand(Study(targets=["step:mid:0.025"], model="nothere"))


def test_a_study_file_model_is_relative_to_the_file(my_axis: Path, tmp_path: Path) -> None:
    path = tmp_path / "studies" / "s.toml"
    path.parent.mkdir()
    path.write_text('format = "pneumarm-study"\nversion = 1\nmodel = "../my_axis"\ntargets = ["step:mid:0.025"]\n')
    assert {c.target.model for c in expand(load_study(path))} == {str(my_axis.resolve())}
    path.write_text('format = "pneumarm-study"\nversion = 1\nmodel = 1\ntargets = ["step:mid:0.025"]\n')
    with pytest.raises(StudyFileError, match=r"s.toml: model = 1: must be a shipped model's name or a model folder"):
        load_study(path)


def test_a_study_in_a_copied_model_folder_runs_on_the_copy(my_axis: Path) -> None:
    cases = expand(load_study(my_axis / "studies" / "fig8.toml"))
    assert {c.target.model for c in cases} == {str(my_axis.resolve())}


def test_the_shipped_studies_keep_their_models_and_case_keys() -> None:
    for name, path in shipped_studies().items():
        study = load_study(path)
        assert study.model == path.parent.parent.name, name
        cases = expand(study)
        assert not any(c.target.retargeted for c in cases)  # the targets' own models are the folder's
        assert {c.target.model for c in cases} == {path.parent.parent.name}


def test_a_motion_of_a_copied_folder_is_a_target_on_the_copy(my_axis: Path) -> None:
    (case,) = expand(Study(targets=[str(my_axis / "motions" / "step_25mm.toml")]))
    assert case.target.model == str(my_axis.resolve()) and not case.target.retargeted
    validate_target(case.target)  # it says model = "single_axis", yet it runs on its folder's model
