"""A pneumatics.toml fragment as --set assignments: nested tables, key and type checks naming the file."""

from __future__ import annotations

from pathlib import Path

import pytest

from pneumarm.errors import ParameterError
from pneumarm.experiment.assignments import parse_assignments
from pneumarm.experiment.parameter_file import fragment_assignments, read_fragment
from pneumarm.experiment.parameters import parameters
from pneumarm.model.loader import PneumaticModel, load_model

FIT = (Path(__file__).resolve().parents[1] / "data" / "params" / "fit.toml").read_text()


@pytest.fixture(scope="module")
def model() -> PneumaticModel:
    return load_model("single_axis")


def write(tmp_path: Path, text: str, name: str = "fit.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_nested_tables_become_keys_with_their_tables(tmp_path: Path) -> None:
    entries = read_fragment(write(tmp_path, FIT))
    assert [(e.key, e.table) for e in entries] == [
        ("extend.dead_volume", "[actuators.extend]"), ("extend.valve.model", "[actuators.extend.valve]"),
        ("extend.valve.fill_area", "[actuators.extend.valve]"),
        ("extend.valve.fill_discharge", "[actuators.extend.valve]"),
        ("extend.friction.scale", "[actuators.extend.friction]"),
        ("controller.extend.natural_frequency", "[controllers.extend]")]


def test_a_fragment_changes_the_compiled_models_values(tmp_path: Path, model: PneumaticModel) -> None:
    items = fragment_assignments([write(tmp_path, FIT)], model)
    assert "extend.valve.fill_area=2.3e-06" in items and not any(i.startswith("extend.valve.model") for i in items)
    changed, _, cascades, _ = parse_assignments(items, model)
    values = {k: p.value for k, p in parameters(changed, cascades=cascades).items()}
    assert values["extend.dead_volume"] == 2.4e-5 and values["extend.valve.fill_area"] == 2.3e-6
    assert values["extend.valve.fill_discharge"] == (0.55, 0.002) and values["extend.friction.scale"] == 1.2
    assert values["controller.extend.natural_frequency"] == 12.0
    shipped = {k: p.value for k, p in parameters(model).items()}
    assert shipped["extend.valve.fill_area"] == 2.0e-6  # the model itself is untouched


def test_later_files_and_set_override_earlier_ones(tmp_path: Path, model: PneumaticModel) -> None:
    first = write(tmp_path, FIT)
    second = write(tmp_path, "[actuators.extend.valve]\nfill_area = 2.5e-6\n", "second.toml")
    items = fragment_assignments([first, second], model) + ["extend.valve.fill_discharge.0=0.6"]
    changed, _, _, _ = parse_assignments(items, model)
    assert changed.parameters["extend"].valve.fill_area == 2.5e-6
    assert changed.parameters["extend"].valve.fill_discharge == (0.6, 0.002)


@pytest.mark.parametrize(("text", "message"), [
    ("[actuators.extend.valve]\nfil_area = 2e-6\n",
     "[actuators.extend.valve] fil_area = 2e-06: --set 'extend.valve.fil_area': no such key; did you mean "
     "extend.valve.fill_area"),
    ("[actuators.extnd]\ndead_volume = 2e-5\n", "[actuators.extnd] dead_volume = 2e-05: --set 'extnd.dead_volume': "
                                                "no such key; did you mean extend.dead_volume"),
    ("[actuators.extend.valve]\nfill_area = \"2e-6\"\n",
     "[actuators.extend.valve] fill_area = '2e-6': must be a number (SI units)"),
    ("[actuators.extend.valve]\nfill_discharge = [0.5]\n", "must be a list of 2 numbers"),
    ("[actuators.extend]\npwm_sampling = 1\n", "pwm_sampling = 1: must be a string"),
    ("[controllers.extend]\nnatural_frequency = true\n", "must be a number"),
    ("[actuators.extend.valve]\nmodel = \"iso6358\"\n", "has valve model 'orifice'; a parameter file sets its "
                                                       "fields and cannot change the model"),
    ("schema = 2\n", "schema = 2: must be 1"),
    ("gripper = \"extend\"\n",
     "a parameter file holds only [actuators.<joint>], [controllers.<joint>] and [supplies.<name>]"),
    ("[actuators.extend\n", "not valid TOML"),
    ("[actuators.extend.valve]\nfill_area = -1.0\n", "OrificeValve.fill_area = -1.0: must be >= 0"),
])
def test_bad_fragments_are_refused_naming_the_file(tmp_path: Path, model: PneumaticModel, text: str,
                                                   message: str) -> None:
    path = write(tmp_path, text, "bad.toml")
    with pytest.raises(ParameterError, match="bad.toml") as error:
        fragment_assignments([path], model)
    assert message in str(error.value)


def test_a_range_is_checked_with_the_files_before(tmp_path: Path, model: PneumaticModel) -> None:
    lower = write(tmp_path, "[actuators.extend]\nregulated_pressure = 1.5e5\n", "lower.toml")
    supply = write(tmp_path, "[actuators.extend]\nsupply_pressure = 2e5\n", "supply.toml")
    assert fragment_assignments([lower, supply], model)[-1] == "extend.supply_pressure=200000.0"
    with pytest.raises(ParameterError, match="--params .*supply.toml"):
        fragment_assignments([supply], model)  # below the shipped 209 kPa regulated
