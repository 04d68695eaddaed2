"""Extension points: a second arm model from another folder runs through load, run and replay."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

from pneumarm.adapters.viewer import replay_html
from pneumarm.errors import ParameterError
from pneumarm.experiment.run import available_motions, run_motion
from pneumarm.model.loader import load_model, models_root

MOTION = """format = "pneumarm-motion"
version = 1
model = "{model}"
description = "One short lift move."

[[step]]
kind = "move"
label = "up"
duration_s = 0.5
targets = {{ lift_mm = 60.0 }}
"""


def copied_arm(tmp_path: Path, supply_pressure: float) -> Path:
    """The shipped mm2_arm copied to ``tmp_path/my_arm`` with another lift supply pressure [Pa]."""
    folder = tmp_path / "my_arm"
    shutil.copytree(models_root() / "mm2_arm", folder)
    toml = folder / "pneumatics.toml"
    text = toml.read_text()
    section = text.index("[actuators.lift]")
    changed, count = re.subn(r"supply_pressure = [0-9.e]+", f"supply_pressure = {supply_pressure!r}",
                             text[section:], count=1)
    assert count == 1
    toml.write_text(text[:section] + changed)
    return folder


def test_a_model_from_another_folder_loads_runs_and_replays(tmp_path: Path) -> None:
    shipped = load_model("mm2_arm")
    folder = copied_arm(tmp_path, 4.5e5)
    model = load_model(folder)
    assert model.name == "my_arm" and model.folder == folder
    assert model.parameters["lift"].supply_pressure == 4.5e5 != shipped.parameters["lift"].supply_pressure
    motion = tmp_path / "lift.toml"
    motion.write_text(MOTION.format(model=folder.as_posix()))
    result = run_motion(motion, tmp_path / "run", progress=None, plots=False)
    assert result.recording.status == "ok"
    assert result.model.parameters["lift"].supply_pressure == 4.5e5
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["model"] == str(folder.resolve())  # not a shipped model: named by its folder
    html, replayed = replay_html(tmp_path / "run")
    assert "<html" in html.lower()
    assert replayed.frames > 1 and replayed.scene.model.nq == model.model.nq


def test_a_motion_name_shipped_by_two_models_is_an_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    for model in ("arm_a", "arm_b"):
        (tmp_path / model / "motions").mkdir(parents=True)
        (tmp_path / model / "motions" / "wave.toml").write_text("")
    monkeypatch.setattr("pneumarm.experiment.run.models_root", lambda: tmp_path)
    with pytest.raises(ParameterError, match="motion 'wave' is shipped twice"):
        available_motions()
    (tmp_path / "arm_b" / "motions" / "wave.toml").rename(tmp_path / "arm_b" / "motions" / "wave_b.toml")
    assert available_motions() == {"wave": tmp_path / "arm_a" / "motions" / "wave.toml",
                                   "wave_b": tmp_path / "arm_b" / "motions" / "wave_b.toml"}
