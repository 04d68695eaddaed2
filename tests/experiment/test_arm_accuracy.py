"""The arm over its workspace: capability check, honest per-move results, contacts, --check.

Regression motions of the issue live in tests/data/arm/: fast wide moves, a fast payload
lowering and fingers driven into the table.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from pneumarm.cli import main
from pneumarm.errors import ParameterError
from pneumarm.experiment.run import RunResult, run_motion
from pneumarm.motion.script import Motion, grip, hold, move, release
from pneumarm.testing import assert_check_passed, assert_moves_within, random_arm_motion, simulate

DATA = Path(__file__).parents[1] / "data" / "arm"
PLACE_TOLERANCE = 5e-3  # m


def test_fast_wide_moves_are_refused_before_simulating() -> None:
    with pytest.raises(ParameterError) as caught:
        run_motion(DATA / "fast_wide.toml", None, progress=None)
    message = str(caught.value)
    assert "step 1 (move 'wide start pose')" in message
    assert "joint 'base_yaw'" in message
    assert "shortest feasible duration 1.4" in message


def test_fast_wide_moves_time_scaled_end_in_spec() -> None:
    result = simulate(DATA / "fast_wide.toml", time_scale=True)
    scaled = result.summary["time_scaled"]
    assert [s["step"] for s in scaled] == [1, 3, 5]
    assert all(s["scaled_s"] > s["written_s"] for s in scaled)
    assert_check_passed(result)
    # The yaw no longer cycles in the hold after the 125 deg swing: at rest within the band.
    move = next(m for m in result.summary["moves"] if m["step"] == 5)
    assert move["joints"]["base_yaw"]["rest_s"] is not None


def test_payload_lowered_fast_is_refused_then_in_spec_when_scaled() -> None:
    with pytest.raises(ParameterError, match=r"step 11 \(move 'lower the block at full speed'\): joint 'lift'"):
        run_motion(DATA / "payload_lower.toml", None, progress=None)
    result = simulate(DATA / "payload_lower.toml", time_scale=True)
    lowering = next(m for m in result.summary["moves"] if m["step"] == 11)
    lift = lowering["joints"]["lift"]
    assert lift["passed"] and abs(lift["error"]) <= 0.5e-3, lift
    assert_check_passed(result)


def test_fingers_on_the_table_are_reported_and_fail_the_check() -> None:
    result = simulate(DATA / "on_table.toml")
    contacts = result.summary["contacts"]
    assert contacts and all(not c["allowed"] for c in contacts)
    assert {c["body2"] for c in contacts} | {c["body1"] for c in contacts} >= {"table"}
    assert max(c["peak_force_N"] for c in contacts) > 10.0
    assert not result.summary["check"]["passed"]
    assert any("contact" in f for f in result.summary["check"]["failures"])
    allowed = simulate(dataclasses.replace(result.motion, allow_contacts=("table",)))
    assert allowed.summary["contacts"] and all(c["allowed"] for c in allowed.summary["contacts"])


def test_check_exit_codes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", str(DATA / "fast_wide.toml"), "--out", str(tmp_path / "a"), "--check"]) == 2
    assert "shortest feasible duration" in capsys.readouterr().err
    motion = tmp_path / "short.toml"
    motion.write_text('format = "pneumarm-motion"\nversion = 1\nmodel = "mm2_arm"\n'
                      '[[step]]\nkind = "move"\nduration_s = 1.0\ntargets = { extend_mm = 60 }\n'
                      '[[step]]\nkind = "hold"\nduration_s = 1.0\n')
    assert main(["run", str(motion), "--out", str(tmp_path / "b"), "--check"]) == 0
    assert "check: passed" in capsys.readouterr().out
    # The same move with a tolerance below what the arm achieves fails, naming the step.
    motion.write_text(motion.read_text().replace("targets = { extend_mm = 60 }",
                                                 "targets = { extend_mm = 60 }\ntolerance_mm = 1e-4"))
    assert main(["run", str(motion), "--out", str(tmp_path / "c"), "--check"]) == 1
    out = capsys.readouterr().out
    assert "check: FAILED" in out and "step 1 extend" in out
    assert "legend:" in out


def test_move_report_is_flat_and_judged_in_its_own_window() -> None:
    motion = Motion(model="mm2_arm", steps=(
        move(1.5, wrist_roll_deg=30.0), hold(1.0),
        move(2.0, base_yaw_deg=40.0), hold(1.0),
        move(0.6, lift_mm=100.05), hold(1.0)))  # a 0.05 mm move: below resolution for a percentage
    result = simulate(motion)
    moves = {m["step"]: m for m in result.summary["moves"]}
    wrist = moves[1]["joints"]["wrist_roll"]
    assert wrist["judged_at_s"] == pytest.approx(2.5, abs=2e-3)  # before the yaw move starts
    for move_record in moves.values():
        for record in move_record["joints"].values():
            assert all(isinstance(value, (int, float, str, bool)) or value is None for value in record.values())
            assert record["settle_s"] is None or record["settle_s"] >= 0.0
    assert moves[5]["joints"]["lift"]["overshoot_pct"] is None
    # The yaw swing's effect on the holding wrist is reported as a disturbance of that move.
    assert moves[3]["disturbance"]["wrist_roll"]["peak_deviation"] >= 0.0
    assert set(moves[3]["disturbance"]) == {"lift", "extend", "wrist_roll"}


def _object_position(model: mujoco.MjModel, qpos: np.ndarray) -> np.ndarray:
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    return data.body("object").xpos.copy()


def test_payload_at_full_extension_through_a_90_deg_swing_is_placed_back() -> None:
    motion = Motion(model="mm2_arm", time_scaling=True, steps=(
        release(0.5), move(1.0, lift_mm=140.0), hold(0.3), move(1.5, extend_mm=100.0), hold(0.5),
        move(1.5, lift_mm=50.0), hold(0.5), grip(20.0, 0.6), move(1.5, lift_mm=140.0), hold(0.3),
        move(1.5, extend_mm=200.0, label="full extension"), hold(0.3),
        move(2.5, base_yaw_deg=90.0, label="swing 90 deg"), hold(1.0),
        move(2.5, base_yaw_deg=0.0, label="swing back"), hold(0.3), move(1.5, extend_mm=100.0),
        hold(0.5), move(1.5, lift_mm=51.0), hold(0.5), release(0.6), move(1.0, lift_mm=140.0), hold(0.5)))
    result = simulate(motion)
    rec = result.recording
    start = _object_position(result.model.model, rec.qpos[0])
    swing = next(s for s in result.trajectory.segments if s.label == "swing 90 deg")
    mid = _object_position(result.model.model, rec.qpos[int(np.searchsorted(rec.times, swing.t_end))])
    assert np.linalg.norm(mid - start) > 0.5  # really carried out at full extension
    end = _object_position(result.model.model, rec.qpos[rec.size - 1])
    assert np.linalg.norm(end - start) <= PLACE_TOLERANCE
    assert_moves_within(result)


def _check_generated(seed: int) -> None:
    motion = random_arm_motion(seed)
    try:
        result: RunResult = simulate(motion)
    except ParameterError as error:
        assert "shortest feasible duration" in str(error)
        # Stretched to the feasibility bound, every move ends in spec.
        result = simulate(motion, time_scale=True)
        assert result.summary["time_scaled"]
    assert_check_passed(result)
    # No sustained limit cycle at the end of any hold: the load is still within a fraction of its band.
    for move_record in result.summary["moves"]:
        for joint, record in move_record["joints"].items():
            assert record["ripple"] <= 0.25 * record["tolerance"], (move_record["step"], joint, record["ripple"])


@pytest.mark.parametrize("seed", [1, 2])
def test_generated_motions_quick(seed: int) -> None:
    _check_generated(seed)


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(3, 15))
def test_generated_motions_family(seed: int) -> None:
    _check_generated(seed)


def test_python_motion_errors_name_the_step() -> None:
    with pytest.raises(ParameterError, match=r"step 2 \(move\): targets.lift = 0.3: outside the range"):
        run_motion(Motion(model="mm2_arm", steps=(hold(0.1), move(1.0, lift=0.3))), None, progress=None)
    with pytest.raises(ParameterError, match="gripper"):
        run_motion(Motion(model="mm2_arm", steps=(move(1.0, gripper=0.01),)), None, progress=None)
    assert math.isclose(move(1.0, base_yaw_deg=90).targets["base_yaw"], math.pi / 2)
