"""The valve-dynamics table: listed by `pneumarm list --parameters`, settable with --set, read from the file."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pneumarm.cli import main
from pneumarm.errors import ParameterError
from pneumarm.model.loader import load_model

KEYS = ("extend.valve_dynamics.opening_dead_time", "extend.valve_dynamics.closing_dead_time",
        "extend.valve_dynamics.opening_time", "extend.valve_dynamics.closing_time", "extend.valve_dynamics.law",
        "extend.valve_dynamics.closed_leakage")


def listed(capsys: pytest.CaptureFixture[str], *arguments: str) -> dict[str, dict[str, object]]:
    assert main(["list", "--parameters", "single_axis", "--json", *arguments]) == 0
    return {row["key"]: row for row in json.loads(capsys.readouterr().out)}


def test_every_key_is_listed_settable_and_checked(capsys: pytest.CaptureFixture[str]) -> None:
    rows = listed(capsys)
    assert set(KEYS) <= set(rows)
    assert rows["extend.valve_dynamics.opening_dead_time"]["unit"] == "s"
    assert rows["extend.valve_dynamics.closed_leakage"]["value"] == 0.0
    assert rows["extend.valve_dynamics.law"]["value"] == "linear"
    rows = listed(capsys, "--set", "extend.valve_dynamics.opening_dead_time=5e-3",
                  "--set", "extend.valve_dynamics.law=lag")
    assert rows["extend.valve_dynamics.opening_dead_time"]["value"] == 5e-3
    assert rows["extend.valve_dynamics.law"]["value"] == "lag"
    assert main(["list", "--parameters", "single_axis", "--set", "extend.valve_dynamics.closed_leakage=1"]) == 2
    assert "ValveDynamics.closed_leakage = 1.0: must be in [0, 1)" in capsys.readouterr().err


def test_a_run_with_valve_dynamics_writes_its_results(tmp_path: Path) -> None:
    assert main(["run", "step_25mm", "--out", str(tmp_path / "run"), "--set",
                 "extend.valve_dynamics.opening_dead_time=5e-3", "--set", "extend.valve_dynamics.closing_time=3e-3",
                 "--set", "extend.valve_dynamics.closed_leakage=1e-3"]) == 0
    assert (tmp_path / "run" / "summary.json").is_file()


def test_the_table_is_read_from_pneumatics_toml(tmp_path: Path) -> None:
    source = load_model("single_axis").folder
    folder = tmp_path / "single_axis"
    folder.mkdir()
    (folder / "single_axis.xml").write_text((source / "single_axis.xml").read_text())
    toml = (source / "pneumatics.toml").read_text()
    table = '[actuators.extend.valve_dynamics]\nopening_dead_time = 4e-3\nlaw = "lag"\n\n[actuators.extend.valve]'
    (folder / "pneumatics.toml").write_text(toml.replace("[actuators.extend.valve]", table, 1))
    params = load_model(folder).parameters["extend"]
    assert params.valve_dynamics.opening_dead_time == 4e-3 and params.valve_dynamics.law == "lag"
    (folder / "pneumatics.toml").write_text(toml.replace(
        "[actuators.extend.valve]", "[actuators.extend.valve_dynamics]\ndead = 1.0\n\n[actuators.extend.valve]", 1))
    with pytest.raises(ParameterError, match=r"\[actuators.extend\].valve_dynamics: unknown key\(s\) \['dead'\]"):
        load_model(folder)
