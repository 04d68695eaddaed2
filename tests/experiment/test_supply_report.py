"""A run on a shared supply: the summary's supplies entry, the supply signal and the --set keys."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pneumarm.errors import ParameterError
from pneumarm.experiment.assignments import parse_assignments
from pneumarm.experiment.parameters import parameters
from pneumarm.experiment.run import run_motion
from pneumarm.model.loader import load_model

MOTION = """format = "pneumarm-motion"
version = 1
model = "mm2_arm"

[[step]]
kind = "move"
duration_s = 0.6
targets = { lift_mm = 60.0, extend_mm = 60.0 }

[[step]]
kind = "hold"
duration_s = 0.2
"""

ON_LINE = [f"{j}.supply=line" for j in ("base_yaw", "lift", "extend", "wrist_roll", "gripper")]


def _run(tmp_path: Path, assignments: list[str], name: str):
    model, *_ = parse_assignments(assignments, load_model("mm2_arm"))
    motion = tmp_path / "motion.toml"
    motion.write_text(MOTION)
    return run_motion(motion, tmp_path / name, model=model, progress=None)


def test_a_run_on_a_shared_supply_reports_its_sag_and_air(tmp_path: Path) -> None:
    result = _run(tmp_path, [*ON_LINE, "supplies.line.volume=5e-5", "supplies.line.flow_limit=1e-3",
                             "supplies.line.set_pressure=5e5"], "line")
    summary = result.summary
    line = summary["supplies"]["line"]
    assert line["members"] == list(result.model.joints)
    rec = result.recording
    supply = np.asarray(rec.signal("supply", "lift"))
    assert np.array_equal(supply, np.asarray(rec.signal("supply", "gripper")))  # one reservoir
    assert line["min_pressure_Pa"] == float(supply.min()) < 5e5
    assert line["sag_Pa"] == pytest.approx(5e5 - line["min_pressure_Pa"])
    # The reservoir's balance: what its members drew is what it lost plus what it was given.
    params = result.model.parameters["lift"]
    stored = 5e-5 / (params.gas_constant * params.supply_temperature)
    end = float(supply[-1])  # the last sample is one control period before the end: a loose check
    assert line["delivered_kg"] - line["drawn_kg"] == pytest.approx(stored * (end - 5e5), rel=0.05, abs=2e-7)
    assert line["drawn_kg"] >= line["members_air_kg"] == pytest.approx(summary["air_consumed_total_kg"])
    assert (tmp_path / "line" / "pressures.png").is_file()


def test_fixed_supplies_report_no_supplies_and_record_ps1(tmp_path: Path) -> None:
    result = _run(tmp_path, [], "fixed")
    assert result.summary["supplies"] == {}
    model = result.model
    for joint in model.joints:
        assert np.all(np.asarray(result.recording.signal("supply", joint)) == model.parameters[joint].supply_pressure)


def test_supply_keys_are_listed_and_set_together() -> None:
    model = load_model("mm2_arm")
    keys = parameters(model)
    assert {"supplies.line.volume", "supplies.line.set_pressure", "supplies.line.flow_limit", "supplies.line.band",
            "lift.supply"} <= set(keys)
    assert keys["supplies.line.volume"].unit == "m^3" and keys["lift.supply"].allowed == "one of 'line', ''"
    # A member's ps1 and its supply's set point change together: checked as a pair.
    changed, *_ = parse_assignments(["lift.supply=line", "lift.supply_pressure=6.5e5",
                                     "supplies.line.set_pressure=7e5"], model)
    assert changed.supplies["line"].set_pressure == 7e5 and changed.reservoirs
    with pytest.raises(ParameterError, match="must be <= set_pressure"):
        parse_assignments(["lift.supply=line", "lift.supply_pressure=6.5e5"], model)
    assert "extend.supply" not in parameters(load_model("single_axis"))  # no supplies: nothing to join


def test_the_shipped_fragment_puts_every_joint_on_the_line() -> None:
    from pneumarm.experiment.parameter_file import fragment_assignments

    model = load_model("mm2_arm")
    fragment = model.folder / "params" / "shared_supply.toml"
    items = fragment_assignments([fragment], model)
    shared, *_ = parse_assignments([*items, "supplies.line.volume=2e-4"], model)
    assert shared.supply_members("line") == shared.joints and shared.supplies["line"].volume == 2e-4
    assert shared.model.nu == len(shared.joints) + 1
