"""Model variants: ``base = ...`` in pneumatics.toml, the base's MJCF and document with the variant's merged on top."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from pneumarm.errors import ParameterError
from pneumarm.experiment.motion_model import model_reference
from pneumarm.model.folder import deep_merge, model_document, variant_chain
from pneumarm.model.loader import available_models, load_model, models_root
from pneumarm.model.mjcf import mjcf_path

ARM = load_model("mm2_arm")


def variant(folder: Path, text: str) -> Path:
    """A model folder holding nothing but ``text`` as its pneumatics.toml."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "pneumatics.toml").write_text(text)
    return folder


def test_deep_merge_replaces_keys_and_merges_tables_recursively() -> None:
    base = {"a": 1, "t": {"x": 1, "y": {"p": 1, "q": 2}, "l": [1, 2]}, "s": {"k": 1}}
    over = {"a": 2, "t": {"y": {"q": 3}, "l": [3], "z": 4}, "s": 5}
    merged = deep_merge(base, over)
    assert merged == {"a": 2, "t": {"x": 1, "y": {"p": 1, "q": 3}, "l": [3], "z": 4}, "s": 5}
    assert base["t"] == {"x": 1, "y": {"p": 1, "q": 2}, "l": [1, 2]} and over["t"]["y"] == {"q": 3}  # unchanged


def test_a_variant_is_its_base_with_its_own_keys_on_top(tmp_path: Path) -> None:
    folder = variant(tmp_path / "strong_arm", """base = "mm2_arm"
[actuators.extend]
supply_pressure = 600.0e3
[actuators.extend.valve]
fill_area = 2.0e-7
[actuators.lift.circuit]
kind = "four_22"
[controllers.extend]
natural_frequency = 12.0
""")
    model = load_model(folder)
    assert (model.name, model.folder) == ("strong_arm", folder)
    assert mjcf_path(folder) == models_root() / "mm2_arm" / "scene.xml"  # the base's MJCF, not a copy
    extend, base_extend = model.parameters["extend"], ARM.parameters["extend"]
    assert extend.supply_pressure == 600.0e3
    assert extend.valve.fill_area == 2.0e-7
    # Everything else of the changed tables is the base's: tables merge key by key.
    assert extend.valve == dataclasses.replace(base_extend.valve, fill_area=2.0e-7)
    assert dataclasses.replace(extend, supply_pressure=base_extend.supply_pressure,
                               valve=base_extend.valve) == base_extend
    assert model.parameters["lift"].circuit.kind == "four_22"
    assert model.cascades["extend"] == dataclasses.replace(ARM.cascades["extend"], natural_frequency=12.0)
    for joint in ("base_yaw", "wrist_roll", "gripper"):
        assert model.parameters[joint] == ARM.parameters[joint] and model.cascades[joint] == ARM.cascades[joint]
    assert model.supplies == ARM.supplies and model.gripper == ARM.gripper
    assert "base" not in model.extra  # the variant's own key, not a parameter


def test_a_variant_changing_nothing_compiles_to_its_base_bit_for_bit(tmp_path: Path) -> None:
    model = load_model(variant(tmp_path / "same", 'base = "mm2_arm"\n'))
    for name in ("actuator_dynprm", "actuator_gainprm", "actuator_biasprm", "actuator_user", "dof_frictionloss",
                 "body_mass", "key_act", "key_qpos"):
        np.testing.assert_array_equal(getattr(model.model, name), getattr(ARM.model, name), err_msg=name)
    # Recompiling (a study case, --set) finds the MJCF through the base again.
    again = model.with_parameters(extend=dataclasses.replace(model.parameters["extend"], supply_pressure=4.5e5))
    assert again.name == "same" and again.parameters["extend"].supply_pressure == 4.5e5
    repacked = model.repacked(extend=again.parameters["extend"])
    np.testing.assert_array_equal(repacked.model.actuator_dynprm, again.model.actuator_dynprm)


def test_a_variant_of_a_variant_and_a_relative_base(tmp_path: Path) -> None:
    first = variant(tmp_path / "first", 'base = "mm2_arm"\n[actuators.extend]\nsupply_pressure = 450.0e3\n')
    second = variant(tmp_path / "nested" / "second", 'base = "../../first"\ncontroller = "hold"\n'
                     "[actuators.lift]\nsupply_pressure = 420.0e3\n")
    assert variant_chain(second) == (second, second / "../../first", models_root() / "mm2_arm")
    model = load_model(second)
    assert model.parameters["extend"].supply_pressure == 450.0e3  # from its base
    assert model.parameters["lift"].supply_pressure == 420.0e3  # its own
    assert model.parameters["base_yaw"] == ARM.parameters["base_yaw"]  # from the base's base
    assert model.controller == "hold" and load_model(first).controller is None
    assert mjcf_path(second) == models_root() / "mm2_arm" / "scene.xml"
    assert "base" not in model_document(second)


def test_a_variant_with_its_own_mjcf_uses_it(tmp_path: Path) -> None:
    folder = variant(tmp_path / "own_scene", 'base = "single_axis"\n')
    (folder / "scene.xml").write_text((models_root() / "single_axis" / "single_axis.xml").read_text())
    assert mjcf_path(folder) == folder / "scene.xml"
    assert load_model(folder).joints == ("extend",)


def test_a_run_folder_names_a_variant_so_that_it_is_found_again(tmp_path: Path) -> None:
    assert "mm2_arm_hold" in available_models()
    shipped = load_model("mm2_arm_hold")
    assert model_reference(shipped.folder) == "mm2_arm_hold"
    own = variant(tmp_path / "mine", 'base = "mm2_arm_hold"\n')
    reference = model_reference(own)
    assert reference == str(own.resolve())
    again = load_model(reference)
    assert again.parameters == shipped.parameters and again.controller == "hold"


@pytest.mark.parametrize(("text", "match"), [
    ('base = "no_such_arm"\n', r"base = 'no_such_arm': must be one of the shipped models \[.*'mm2_arm'.*\] or a "
                               r"model folder relative to"),
    ("base = 3\n", r"base = 3: must be a shipped model's name"),
    ('base = ""\n', r"base = '': must be a shipped model's name"),
    ('base = "/opt/arm"\n', r"base = '/opt/arm': must be relative to the model folder"),
])
def test_a_bad_base_names_the_file_and_the_key(tmp_path: Path, text: str, match: str) -> None:
    folder = variant(tmp_path / "bad", text)
    with pytest.raises(ParameterError, match=match) as error:
        load_model(folder)
    assert str(error.value).startswith(str(folder / "pneumatics.toml"))


def test_a_cycle_of_bases_is_refused(tmp_path: Path) -> None:
    variant(tmp_path / "a", 'base = "../b"\n')
    variant(tmp_path / "b", 'base = "../c"\n')
    variant(tmp_path / "c", 'base = "../a"\n')
    with pytest.raises(ParameterError, match=r"c/pneumatics.toml: base = '../a': the bases form a cycle "
                                             r"\(.*a -> .*b -> .*c -> .*a\)"):
        load_model(tmp_path / "a")
    variant(tmp_path / "self", 'base = "../self"\n')
    with pytest.raises(ParameterError, match="the bases form a cycle"):
        mjcf_path(tmp_path / "self")


def test_a_bad_base_is_exit_code_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from pneumarm.cli import main

    folder = variant(tmp_path / "bad", 'base = "no_such_arm"\n')
    assert main(["list", "--parameters", str(folder)]) == 2
    assert "pneumatics.toml: base = 'no_such_arm'" in capsys.readouterr().err


def test_list_parameters_of_the_variant_shows_the_merged_keys(capsys: pytest.CaptureFixture[str]) -> None:
    from pneumarm.cli import main

    assert main(["list", "--parameters", "mm2_arm_hold", "--json"]) == 0
    import json

    rows = {row["key"]: row for row in json.loads(capsys.readouterr().out)}
    assert rows["lift.circuit.kind"]["value"] == "closed_center_53"
    assert rows["lift.pwm_period"]["value"] == 0.02
    assert rows["lift.supply_pressure"]["value"] == ARM.parameters["lift"].supply_pressure  # the base's
    assert "controller.hold_band" in rows  # the options of the model's own controller


def test_an_edit_of_the_base_reaches_its_variant(tmp_path: Path) -> None:
    """The parsed files are cached per file version: a variant reads its base's file as it is now."""
    import shutil

    base = tmp_path / "my_axis"
    shutil.copytree(models_root() / "single_axis", base)
    folder = variant(tmp_path / "my_variant", 'base = "../my_axis"\n')
    before = load_model(folder).parameters["extend"].supply_pressure
    toml = base / "pneumatics.toml"
    text = toml.read_text()
    assert before == 372.0e3 and text.count("supply_pressure = 372.0e3") == 1
    toml.write_text(text.replace("supply_pressure = 372.0e3", "supply_pressure = 4.4e5"))
    assert load_model(folder).parameters["extend"].supply_pressure == 4.4e5 != before
