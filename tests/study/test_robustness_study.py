"""The shipped robustness study (models/mm2_arm/studies/robustness.toml) and its summary script."""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import pytest

from pneumarm.model.loader import models_root
from pneumarm.study import Study, load, load_study, run_study
from pneumarm.study.spec import expand

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
import robustness_table  # noqa: E402

STUDY = models_root() / "mm2_arm" / "studies" / "robustness.toml"
JOINTS = ("base_yaw", "lift", "extend", "wrist_roll", "gripper")
# A short move of the extension and a hold: the study's axes on a motion of a few seconds (a
# file: the cases go to worker processes).
SHORT = """format = "pneumarm-motion"
version = 1
model = "mm2_arm"
description = "extend 0 -> 60 mm and hold"

[[step]]
kind = "move"
duration_s = 1.0
targets = { extend_mm = 60.0 }

[[step]]
kind = "hold"
duration_s = 1.5
"""


@pytest.fixture
def short(tmp_path: Path) -> Path:
    path = tmp_path / "short.toml"
    path.write_text(SHORT)
    return path


# Every valve's opening and closing dead time, set together (as the study draws them).
DEAD_TIMES = ( ",".join(f"{j}.valve_dynamics.{w}_dead_time" for j in JOINTS for w in ("opening", "closing")))


def test_the_study_file_draws_every_axis_on_every_valve_and_joint_for_both_controllers() -> None:
    study = load_study(STUDY)
    cases = expand(study)
    assert study.samples >= 200 and len(cases) == study.samples * 2 >= 400
    assert {c.controller for c in cases} == {"pwm_cascade", "sliding_mode"}
    # dead-time compensation for the cascade only (sliding mode has no such option)
    assert {c.controller_options for c in cases if c.controller == "pwm_cascade"} == {
        (("dead_time_compensation", True), ("supply_compensation", True))}
    assert {c.controller_options for c in cases if c.controller == "sliding_mode"} == {()}
    first = dict(cases[0].parameters)
    dead = {first[f"{j}.valve_dynamics.{w}_dead_time"] for j in JOINTS for w in ("opening", "closing")}
    assert len(dead) == 1 and 0.0 <= dead.pop() <= 10e-3
    assert len({first[f"{j}.friction.scale"] for j in JOINTS}) == 1
    assert len({first[f"{j}.leakage.seal"] for j in JOINTS}) == 1
    # every joint on the shared line, its reservoir and flow limit drawn
    assert all(f"{j}.supply=line" in cases[0].assignments for j in JOINTS)
    assert 1e-4 <= first["supplies.line.volume"] <= 1e-3 and 1e-3 <= first["supplies.line.flow_limit"] <= 4e-3
    draws = [dict(c.parameters)["extend.valve_dynamics.opening_dead_time"] for c in cases]
    assert min(draws) < 0.1e-3 and max(draws) > 9.9e-3  # a Latin hypercube covers the range
    assert all(f"{j}.valve_dynamics.{w}_time=0.003" in cases[0].assignments for j in JOINTS
               for w in ("opening", "closing"))


def test_the_uncompensated_study_draws_the_same_cases_for_the_cascade_alone() -> None:
    compensated = load_study(STUDY)
    uncompensated = load_study(STUDY.with_name("robustness_uncompensated.toml"))
    assert uncompensated.controllers == ("pwm_cascade",) and uncompensated.controller_options == {}
    for field in ("random", "samples", "seed", "set", "targets", "grid"):
        assert getattr(uncompensated, field) == getattr(compensated, field), field
    same = [c for c in expand(compensated) if c.controller == "pwm_cascade"]
    assert [c.parameters for c in expand(uncompensated)] == [c.parameters for c in same]


def test_per_controller_options_must_name_a_controller_of_the_study() -> None:
    from pneumarm.errors import ParameterError

    with pytest.raises(ParameterError, match=r"controller_options\['on_off'\].*one of the study's controllers"):
        Study(targets=["step:mid:0.025"], controllers=["pwm_cascade"], controller_options={"on_off": {"x": 1}})
    shared = expand(Study(targets=["step:mid:0.025"], controllers=["pwm_cascade", "on_off"],
                          controller_options={"friction_feedforward": True,
                                              "pwm_cascade": {"friction_feedforward": False}}))
    assert [c.controller_options for c in shared] == [(("friction_feedforward", False),),
                                                      (("friction_feedforward", True),)]


@pytest.mark.slow
def test_the_study_runs_and_its_table_and_plots_follow_the_check(tmp_path: Path, short: Path) -> None:
    study = dataclasses.replace(load_study(STUDY), targets=(str(short),), samples=2)
    run = run_study(study, tmp_path / "study", workers=2)
    assert run.cases == 4 and run.failures == 0
    table = load(tmp_path / "study")
    cases = table.drop_duplicates("case_id")
    assert cases["check_passed"].dtype == bool and (cases["check_failures"] == 0).tolist() == list(
        cases["check_passed"])
    rows = robustness_table.robustness_summary(tmp_path / "study")
    assert [r["controller"] for r in rows] == [
        "pwm_cascade dead_time_compensation=true supply_compensation=true", "sliding_mode"]
    for r in rows:
        mine = cases[cases["controller"] == r["controller"].split()[0]]
        assert r["cases"] == 2 and r["passed"] == mine["check_passed"].mean()
        assert r["switches_worst"] == mine["valve_switches"].max()
        assert math.isclose(r["air_g_median"], mine["air_consumed_kg"].median() * 1e3)
        worst = table[(table["controller"] == r["controller"].split()[0]) & (table["unit"] == "m")]["error"].abs().max()
        assert math.isclose(r["slide_mm_worst"], worst * 1e3)
        assert math.isclose(r["supply_kpa_worst"], mine["supply_min_pressure_Pa"].min() * 1e-3)  # on the line
    text = robustness_table.markdown(rows)
    assert "| pwm_cascade dead_time_compensation=true supply_compensation=true | 2 |" in text
    assert "| sliding_mode | 2 |" in text and "lowest supply kPa" in text
    plots = robustness_table.write_plots(tmp_path / "study", out=tmp_path / "plots")
    assert {p.name for p in plots} == {"robustness_check.png", "robustness_errors.png"}
    assert all(p.stat().st_size > 0 for p in plots)


@pytest.mark.slow
def test_the_check_column_fails_a_10_ms_dead_time_without_compensation_and_passes_the_instant_valve(
        tmp_path: Path, short: Path) -> None:
    base = load_study(STUDY)
    study = Study(targets=[str(short)], controllers=["pwm_cascade"], grid={DEAD_TIMES: [0.0, 10e-3]},
                  set=base.set, controller_options={"dead_time_compensation": False})
    run_study(study, tmp_path / "study", workers=2, plots=False)
    cases = load(tmp_path / "study").drop_duplicates("case_id")
    passed = dict(zip(cases["extend.valve_dynamics.opening_dead_time"], cases["check_passed"]))
    assert passed == {0.0: True, 10e-3: False}


def test_the_friction_adaptation_study_draws_the_same_cases_with_the_adaptation_on() -> None:
    compensated = load_study(STUDY)
    adapted = load_study(STUDY.with_name("robustness_friction_adaptation.toml"))
    assert adapted.controllers == ("pwm_cascade",)
    assert adapted.controller_options == {"pwm_cascade": {**compensated.controller_options["pwm_cascade"],
                                                          "friction_adaptation": True}}
    for field in ("random", "samples", "seed", "set", "targets", "grid"):
        assert getattr(adapted, field) == getattr(compensated, field), field
    same = [c for c in expand(compensated) if c.controller == "pwm_cascade"]
    assert [c.parameters for c in expand(adapted)] == [c.parameters for c in same]
