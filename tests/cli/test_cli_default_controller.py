"""The CLI without --controller: the model's own controller; mm2_arm_hold against mm2_arm on pick_and_place."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from pneumarm.cli import main
from pneumarm.simulation.progress import configure_logging

SHORT_MOVE = """format = "pneumarm-motion"
version = 1
model = "mm2_arm_hold"
[[step]]
kind = "move"
duration_s = 0.3
targets = { extend_mm = 30.0 }
[[step]]
kind = "hold"
duration_s = 0.7
"""


@pytest.fixture(autouse=True)
def _default_logging():
    yield
    configure_logging(0)


def _summary(folder: Path) -> dict[str, Any]:
    return json.loads((folder / "summary.json").read_text())  # type: ignore[no-any-return]


def test_a_controller_named_on_the_command_line_wins(tmp_path: Path) -> None:
    motion = tmp_path / "short.toml"
    motion.write_text(SHORT_MOVE)
    assert main(["-q", "run", str(motion), "--out", str(tmp_path / "own")]) == 0
    assert _summary(tmp_path / "own")["controller"] == "hold"
    assert main(["-q", "run", str(motion), "--controller", "two_pressure_cascade", "--out",
                 str(tmp_path / "named")]) == 0
    assert _summary(tmp_path / "named")["controller"] == "two_pressure_cascade"


def test_the_papers_cascade_on_closed_centres_is_refused_before_anything_is_written(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cascade"
    assert main(["run", "pick_and_place", "--model", "mm2_arm_hold", "--controller", "pwm_cascade",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "controller 'pwm_cascade' writes one duty per joint" in err
    assert "lift 'closed_center_53'" in err and "the model's own is 'hold' (drop --controller)" in err
    assert not out.exists()


@pytest.mark.slow
def test_the_holding_arm_switches_its_valves_ten_times_less_on_pick_and_place(tmp_path: Path) -> None:
    """mm2_arm_hold (closed centres, hold by default) against mm2_arm (the paper's circuit and cascade)."""
    assert main(["-q", "run", "pick_and_place", "--check", "--out", str(tmp_path / "arm")]) == 0
    assert main(["-q", "run", "pick_and_place", "--model", "mm2_arm_hold", "--check",
                 "--out", str(tmp_path / "hold")]) == 0  # exit 0 with --check: the check passed
    arm, hold = _summary(tmp_path / "arm"), _summary(tmp_path / "hold")
    assert (arm["controller"], hold["controller"]) == ("pwm_cascade", "hold")
    assert hold["check"]["passed"] and hold["model"] == "mm2_arm_hold"
    switches = {name: sum(s["valve_switches"].values()) for name, s in (("arm", arm), ("hold", hold))}
    assert switches["hold"] <= 3000, switches
    assert switches["arm"] >= 10 * switches["hold"], switches
    assert hold["air_consumed_total_kg"] < arm["air_consumed_total_kg"]  # the closed centres trap the air


def test_compare_finds_a_variants_run_folder_again(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A run names its variant (its folder); compare of the run folder loads that variant again."""
    folder = tmp_path / "strong_axis"
    folder.mkdir()
    (folder / "pneumatics.toml").write_text('base = "single_axis"\n[actuators.extend]\nsupply_pressure = 4.5e5\n')
    run = tmp_path / "run"
    assert main(["-q", "run", "step_25mm", "--model", str(folder), "--out", str(run)]) == 0
    assert _summary(run)["model"] == str(folder.resolve())
    assert main(["-q", "compare", str(run), "--out", str(tmp_path / "cmp"), "--no-plots"]) == 0
    comparison = json.loads((tmp_path / "cmp" / "comparison.json").read_text())
    assert comparison["model"] == "strong_axis"
    assert "position RMS 0.000 mm" in capsys.readouterr().out  # the same model: the same run
