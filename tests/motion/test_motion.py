"""Motion format validation, minimum-jerk profiles and trajectory sampling."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

import pneumarm.motion.script
import pneumarm.motion.trajectory
from pneumarm.errors import ParameterError
from pneumarm.motion.script import (
    GripStep,
    HoldStep,
    JointSpec,
    Motion,
    MotionError,
    MoveStep,
    ReleaseStep,
    load_motion,
    parse_motion,
)
from pneumarm.motion.trajectory import Trajectory, minimum_jerk

ROOT = Path(__file__).resolve().parents[2]
BAD = Path(__file__).resolve().parents[1] / "data" / "motions"
ARM_MOTIONS = ROOT / "models" / "mm2_arm" / "motions"
SINGLE_AXIS_MOTIONS = ROOT / "models" / "single_axis" / "motions"

# The arm's joint table as the task specifies it (the MJCF is checked separately when present).
ARM_JOINTS = (
    JointSpec(name="base_yaw", kind="hinge", lower=math.radians(-150.0), upper=math.radians(150.0)),
    JointSpec(name="lift", kind="slide", lower=0.0, upper=0.15),
    JointSpec(name="extend", kind="slide", lower=0.0, upper=0.20),
    JointSpec(name="wrist_roll", kind="hinge", lower=math.radians(-90.0), upper=math.radians(90.0)),
    JointSpec(name="gripper", kind="slide", lower=0.0, upper=0.04),
)
ARM_GRIPPER = "gripper"
SINGLE_AXIS_JOINTS = (JointSpec(name="extend", kind="slide", lower=0.0, upper=0.20),)
ARM_START = {"base_yaw": 0.1, "lift": 0.08, "extend": 0.07, "wrist_roll": 0.2}
# Shipped targets keep this distance from the joint ends (task requirement).
SLIDE_MARGIN = 0.005  # [m]
HINGE_MARGIN = math.radians(5.0)  # [rad]
# Absolute round-off allowed when comparing sampled values computed along different paths.
ROUND_OFF = 1e-12


def header(model: str = "mm2_arm") -> dict:
    return {"format": "pneumarm-motion", "version": 1, "model": model}


def arm_motion(*steps: dict, source: str = "test.toml") -> Motion:
    return parse_motion({**header(), "step": list(steps)}, source, ARM_JOINTS, ARM_GRIPPER, "mm2_arm")


# ---------------------------------------------------------------------------------------------
# Validation: one bad file per rule. (file, step number or None, field, further text expected)
BAD_FILES = [
    ("format_wrong.toml", None, "format", "'pneumarm-motion'"),
    ("format_missing.toml", None, "format", "missing"),
    ("version_unsupported.toml", None, "version", "reads version 1"),
    ("version_missing.toml", None, "version", "missing"),
    ("version_string.toml", None, "version", "integer"),
    ("model_mismatch.toml", None, "model", "not for 'mm2_arm'"),
    ("model_missing.toml", None, "model", "missing"),
    ("description_not_string.toml", None, "description", "string"),
    ("top_unknown_key.toml", None, "steps", "description, format, model, step"),
    ("steps_missing.toml", None, "step", "at least one step"),
    ("step_not_table.toml", 1, "[[step]]", "not int"),
    ("invalid_toml.toml", None, "not valid TOML", "line"),
    ("step_kind_unknown.toml", 2, "kind", "'move', 'hold', 'grip', 'release'"),
    ("step_kind_missing.toml", 2, "kind", "missing"),
    ("step_unknown_key.toml", 2, "force_N", "duration_ms, duration_s, kind, label"),
    ("label_not_string.toml", 2, "label", "string"),
    ("duration_zero.toml", 2, "duration_s", "> 0"),
    ("duration_negative.toml", 3, "duration_ms", "> 0"),
    ("duration_missing.toml", 1, "duration_s", "missing"),
    ("duration_both.toml", 1, "duration_ms", "give one"),
    ("duration_string.toml", 2, "duration_s", "number, not str"),
    ("duration_inf.toml", 2, "duration_s", "finite"),
    ("force_bool.toml", 3, "force_N", "number, not bool"),
    ("force_zero.toml", 2, "force_N", "> 0"),
    ("force_missing.toml", 2, "force_N", "missing"),
    ("force_nan.toml", 2, "force_N", "finite"),
    ("target_unknown_joint.toml", 1, "targets.elbow_deg",
     "base_yaw, base_yaw_deg, lift, lift_mm, extend, extend_mm, wrist_roll, wrist_roll_deg"),
    ("target_out_of_range_deg.toml", 3, "targets.base_yaw_deg", "[-150, 150] deg"),
    ("target_out_of_range_mm.toml", 2, "targets.lift_mm", "[0, 150] mm"),
    ("target_out_of_range_si.toml", 1, "targets.extend", "[0, 0.2] m"),
    ("target_mm_on_hinge.toml", 1, "targets.base_yaw_mm", "base_yaw_deg"),
    ("target_deg_on_slide.toml", 2, "targets.lift_deg", "lift_mm"),
    ("target_gripper.toml", 2, "targets.gripper_mm", "'grip' and 'release'"),
    ("target_twice.toml", 1, "targets.lift_mm", "already targeted as targets.lift"),
    ("target_string.toml", 1, "targets.extend_mm", "number, not str"),
    ("target_nan.toml", 2, "targets.lift", "finite"),
    ("targets_empty.toml", 1, "targets", "at least one joint"),
    ("targets_missing.toml", 2, "targets", "missing"),
    ("targets_not_table.toml", 1, "targets", "table"),
]


@pytest.mark.parametrize(("name", "step", "field", "detail"), BAD_FILES, ids=[row[0] for row in BAD_FILES])
def test_bad_file_is_rejected_naming_file_step_and_field(name, step, field, detail):
    path = BAD / name
    with pytest.raises(MotionError) as caught:
        load_motion(path, ARM_JOINTS, ARM_GRIPPER, model_name="mm2_arm")
    message = str(caught.value)
    assert message.startswith(str(path) + ": ")
    if step is None:
        assert ": step " not in message
    else:
        assert f": step {step} " in message or message.startswith(f"{path}: step {step}:")
    assert field in message
    assert detail in message


def test_every_bad_file_is_in_the_table():
    assert sorted(p.name for p in BAD.glob("*.toml")) == sorted(
        [row[0] for row in BAD_FILES] + ["grip_without_gripper.toml"])


def test_grip_on_a_model_without_gripper_is_rejected():
    path = BAD / "grip_without_gripper.toml"
    expected = r"step 2 \(grip\): kind = 'grip': this model has no gripper"
    with pytest.raises(MotionError, match=expected) as caught:
        load_motion(path, SINGLE_AXIS_JOINTS, None, "single_axis")
    assert str(path) in str(caught.value)


def test_step_message_names_kind_and_number():
    with pytest.raises(MotionError) as caught:
        load_motion(BAD / "target_out_of_range_deg.toml", ARM_JOINTS, ARM_GRIPPER)
    assert "step 3 (move): targets.base_yaw_deg = 170.0: outside the range [-150, 150] deg of " \
           "joint 'base_yaw'" in str(caught.value)


def test_missing_file_is_a_motion_error(tmp_path):
    with pytest.raises(MotionError, match="cannot read motion file"):
        load_motion(tmp_path / "absent.toml", ARM_JOINTS, ARM_GRIPPER)


def test_motion_error_is_a_parameter_error():
    assert issubclass(MotionError, ParameterError)
    assert issubclass(MotionError, ValueError)


def test_model_is_not_checked_without_model_name():
    motion = load_motion(BAD / "model_mismatch.toml", ARM_JOINTS, ARM_GRIPPER)
    assert motion.model == "single_axis"


def test_limits_are_inclusive_in_the_unit_written():
    motion = arm_motion({"kind": "move", "duration_s": 1.0,
                         "targets": {"base_yaw_deg": 150.0, "wrist_roll_deg": -90.0, "lift_mm": 150}})
    targets = motion.steps[0].targets
    assert targets["base_yaw"] == pytest.approx(math.radians(150.0))
    with pytest.raises(MotionError, match=r"base_yaw_deg = 150.001"):
        arm_motion({"kind": "move", "duration_s": 1.0, "targets": {"base_yaw_deg": 150.001}})
    with pytest.raises(MotionError, match=r"lift_mm = 150.01"):
        arm_motion({"kind": "move", "duration_s": 1.0, "targets": {"lift_mm": 150.01}})


def test_gripper_name_without_suffix_is_rejected_as_target():
    with pytest.raises(MotionError, match=r"step 1 \(move\): targets.gripper: the gripper 'gripper'"):
        arm_motion({"kind": "move", "duration_s": 1.0, "targets": {"gripper": 0.01}})


def test_gripper_need_not_be_in_the_joint_table():
    joints = tuple(spec for spec in ARM_JOINTS if spec.name != ARM_GRIPPER)
    motion = parse_motion({**header(), "step": [{"kind": "grip", "duration_s": 0.4, "force_N": 5}]},
                          "x.toml", joints, "fingers")
    assert motion.steps == (GripStep(duration=0.4, force=5.0),)


def test_bad_joint_table_is_rejected():
    with pytest.raises(ParameterError, match="listed twice"):
        parse_motion({**header(), "step": []}, "x.toml", ARM_JOINTS + ARM_JOINTS[:1], ARM_GRIPPER)


# ---------------------------------------------------------------------------------------------
# Parsing: unit conversions and the returned dataclasses
def test_unit_conversions():
    motion = arm_motion(
        {"kind": "move", "duration_ms": 1500,
         "targets": {"base_yaw_deg": 30, "extend_mm": 120, "lift": 0.05, "wrist_roll": -0.5}},
        {"kind": "hold", "duration_s": 2},
        {"kind": "grip", "duration_ms": 400, "force_N": 20},
        {"kind": "release", "duration_s": 0.25, "label": "open"},
    )
    move, hold, grip, release = motion.steps
    assert isinstance(move, MoveStep)
    assert move.duration == 1.5
    assert move.targets == {"base_yaw": math.radians(30.0), "extend": 0.12, "lift": 0.05, "wrist_roll": -0.5}
    assert all(type(value) is float for value in move.targets.values())
    assert hold == HoldStep(duration=2.0)
    assert grip == GripStep(duration=0.4, force=20.0)
    assert release == ReleaseStep(duration=0.25, label="open")
    assert motion.duration == pytest.approx(1.5 + 2.0 + 0.4 + 0.25, abs=ROUND_OFF)
    assert motion.moved_joints == ("base_yaw", "extend", "lift", "wrist_roll")
    assert motion.source == "test.toml"


def test_step_dataclasses_validate_and_are_frozen():
    with pytest.raises(ParameterError, match=r"MoveStep.duration = -1"):
        MoveStep(duration=-1.0, targets={"lift": 0.1})
    with pytest.raises(ParameterError, match="MoveStep.targets"):
        MoveStep(duration=1.0, targets={})
    with pytest.raises(ParameterError, match=r"GripStep.force = 0"):
        GripStep(duration=1.0, force=0.0)
    with pytest.raises(ParameterError, match="Motion.steps"):
        Motion(model="mm2_arm", steps=())
    with pytest.raises(ParameterError, match=r"JointSpec\[lift\].kind = 'prismatic'"):
        JointSpec(name="lift", kind="prismatic", lower=0.0, upper=0.1)
    with pytest.raises(ParameterError, match=r"JointSpec\[lift\].upper = 0.0: must be > lower"):
        JointSpec(name="lift", kind="slide", lower=0.0, upper=0.0)
    step = MoveStep(duration=1.0, targets={"lift": 0.1})
    with pytest.raises(dataclasses.FrozenInstanceError):
        step.duration = 2.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        step.targets["lift"] = 0.2  # type: ignore[index]


def test_unlimited_joint_accepts_any_finite_target():
    joints = (JointSpec(name="spin", kind="hinge", lower=-math.inf, upper=math.inf),)
    move = {"kind": "move", "duration_s": 1, "targets": {"spin_deg": 720}}
    motion = parse_motion({**header(), "step": [move]}, "x.toml", joints, None)
    assert motion.steps[0].targets["spin"] == pytest.approx(4.0 * math.pi)


# ---------------------------------------------------------------------------------------------
# Shipped motions
ARM_FILES = ["pick_and_place.toml", "step_base_yaw.toml", "step_lift.toml", "step_extend.toml",
             "step_wrist_roll.toml", "coordinated.toml"]


def assert_targets_keep_margin(motion: Motion, joints: tuple[JointSpec, ...]) -> None:
    specs = {spec.name: spec for spec in joints}
    for number, step in enumerate(motion.steps, start=1):
        for name, target in getattr(step, "targets", {}).items():
            spec = specs[name]
            margin = SLIDE_MARGIN if spec.kind == "slide" else HINGE_MARGIN
            assert spec.lower + margin - ROUND_OFF <= target <= spec.upper - margin + ROUND_OFF, (
                f"{motion.source}: step {number}: {name} = {target} is within {margin} of a limit")


@pytest.mark.parametrize("name", ARM_FILES)
def test_shipped_arm_motion_loads_and_keeps_margin(name):
    path = ARM_MOTIONS / name
    motion = load_motion(path, ARM_JOINTS, ARM_GRIPPER, "mm2_arm")
    assert motion.description
    assert_targets_keep_margin(motion, ARM_JOINTS)
    Trajectory(motion, ARM_START)


def test_all_shipped_arm_motions_are_tested():
    assert sorted(p.name for p in ARM_MOTIONS.glob("*.toml")) == sorted(ARM_FILES)


def test_step_motions_move_one_joint_and_hold_long_enough():
    # Holds of >= 2 s after each step so settling can be measured.
    for joint in ("base_yaw", "lift", "extend", "wrist_roll"):
        motion = load_motion(ARM_MOTIONS / f"step_{joint}.toml", ARM_JOINTS, ARM_GRIPPER, "mm2_arm")
        assert motion.moved_joints == (joint,)
        kinds = [step.kind for step in motion.steps]
        assert kinds == ["move", "hold"] * (len(kinds) // 2)
        assert all(step.duration >= 2.0 for step in motion.steps if isinstance(step, HoldStep))


def test_coordinated_moves_name_every_arm_joint():
    motion = load_motion(ARM_MOTIONS / "coordinated.toml", ARM_JOINTS, ARM_GRIPPER, "mm2_arm")
    moves = [step for step in motion.steps if isinstance(step, MoveStep)]
    assert len(moves) >= 2
    assert all(set(step.targets) == set(ARM_START) for step in moves)


def test_pick_and_place_grips_then_releases():
    motion = load_motion(ARM_MOTIONS / "pick_and_place.toml", ARM_JOINTS, ARM_GRIPPER, "mm2_arm")
    grips = [step for step in motion.steps if isinstance(step, GripStep)]
    assert [step.force for step in grips] == [20.0]
    kinds = [step.kind for step in motion.steps]
    assert kinds.index("grip") < len(kinds) - 1 - kinds[::-1].index("release")


def test_single_axis_step_motion():
    motion = load_motion(SINGLE_AXIS_MOTIONS / "step_25mm.toml", SINGLE_AXIS_JOINTS, None, "single_axis")
    assert_targets_keep_margin(motion, SINGLE_AXIS_JOINTS)
    targets = [step.targets["extend"] for step in motion.steps if isinstance(step, MoveStep)]
    assert targets == pytest.approx([0.100, 0.125, 0.100], abs=ROUND_OFF)
    assert all(step.duration >= 2.0 for step in motion.steps if isinstance(step, HoldStep))


def joint_specs_from_mjcf(path: Path, names: tuple[str, ...]) -> tuple[JointSpec, ...]:
    mujoco = pytest.importorskip("mujoco")
    model = mujoco.MjModel.from_xml_path(str(path))
    kinds = {int(mujoco.mjtJoint.mjJNT_SLIDE): "slide", int(mujoco.mjtJoint.mjJNT_HINGE): "hinge"}
    specs = []
    for name in names:
        joint = model.joint(name)
        lower, upper = (model.jnt_range[joint.id] if model.jnt_limited[joint.id] else (-math.inf, math.inf))
        specs.append(JointSpec(name=name, kind=kinds[int(model.jnt_type[joint.id])],
                               lower=float(lower), upper=float(upper)))
    return tuple(specs)


def test_single_axis_motion_fits_the_mjcf_joint():
    joints = joint_specs_from_mjcf(ROOT / "models" / "single_axis" / "single_axis.xml", ("extend",))
    motion = load_motion(SINGLE_AXIS_MOTIONS / "step_25mm.toml", joints, None, "single_axis")
    assert_targets_keep_margin(motion, joints)


def test_arm_motions_fit_the_mjcf_joints():
    path = ROOT / "models" / "mm2_arm" / "mm2_arm.xml"
    if not path.exists():
        pytest.skip("models/mm2_arm/mm2_arm.xml is not there yet")
    joints = joint_specs_from_mjcf(path, tuple(ARM_START))
    for name in ARM_FILES:
        assert_targets_keep_margin(load_motion(ARM_MOTIONS / name, joints, ARM_GRIPPER, "mm2_arm"), joints)


# ---------------------------------------------------------------------------------------------
# Minimum jerk
@pytest.mark.parametrize(("duration", "x0", "x1"), [(1.0, 0.0, 1.0), (0.4, 0.12, 0.05), (2.5, -1.2, 0.7)])
def test_minimum_jerk_boundary_conditions_and_peaks(duration, x0, x1):
    dx = x1 - x0
    assert minimum_jerk(0.0, duration, x0, x1) == (x0, 0.0, 0.0)
    x, velocity, acceleration = minimum_jerk(duration, duration, x0, x1)
    assert x == pytest.approx(x1, abs=ROUND_OFF)
    assert velocity == pytest.approx(0.0, abs=ROUND_OFF)
    assert acceleration == pytest.approx(0.0, abs=ROUND_OFF)
    # Closed forms: v(T/2) = 1.875 dx / T; |a| peaks at s = (3 -+ sqrt 3) / 6 with 10/sqrt(3) dx / T^2.
    assert minimum_jerk(duration / 2, duration, x0, x1)[1] == pytest.approx(1.875 * dx / duration)
    s_peak = (3.0 - math.sqrt(3.0)) / 6.0
    assert minimum_jerk(s_peak * duration, duration, x0, x1)[2] == pytest.approx(
        10.0 / math.sqrt(3.0) * dx / duration**2)
    t = np.linspace(0.0, duration, 2001)
    x, velocity, acceleration = minimum_jerk(t, duration, x0, x1)
    assert np.max(np.abs(velocity)) == pytest.approx(1.875 * abs(dx) / duration)
    assert np.max(np.abs(acceleration)) <= 10.0 / math.sqrt(3.0) * abs(dx) / duration**2 * (1 + 1e-12)
    assert np.all(np.diff(x) * np.sign(dx) >= 0.0)  # monotonic


def test_minimum_jerk_holds_outside_its_interval_and_broadcasts():
    assert minimum_jerk(-1.0, 2.0, 0.1, 0.3) == (0.1, 0.0, 0.0)
    assert minimum_jerk(5.0, 2.0, 0.1, 0.3) == pytest.approx((0.3, 0.0, 0.0), abs=ROUND_OFF)
    x, velocity, acceleration = minimum_jerk(np.array([0.0, 1.0]), 2.0, np.zeros((3, 1)), np.ones((3, 1)))
    assert x.shape == velocity.shape == acceleration.shape == (3, 2)
    assert x[:, 1] == pytest.approx(0.5)


@pytest.mark.parametrize("duration", [0.0, -1.0, math.nan, math.inf])
def test_minimum_jerk_rejects_bad_duration(duration):
    with pytest.raises(ParameterError, match="minimum_jerk.duration"):
        minimum_jerk(0.1, duration, 0.0, 1.0)


# ---------------------------------------------------------------------------------------------
# Trajectory
@pytest.fixture(scope="module")
def pick_trajectory() -> Trajectory:
    motion = load_motion(ARM_MOTIONS / "pick_and_place.toml", ARM_JOINTS, ARM_GRIPPER, "mm2_arm")
    return Trajectory(motion, ARM_START)


@pytest.fixture(scope="module")
def coordinated_trajectory() -> Trajectory:
    motion = load_motion(ARM_MOTIONS / "coordinated.toml", ARM_JOINTS, ARM_GRIPPER, "mm2_arm")
    return Trajectory(motion, ARM_START)


def test_trajectory_joints_follow_start_positions_order(pick_trajectory):
    assert pick_trajectory.joints == tuple(ARM_START)
    assert pick_trajectory.start_positions == ARM_START
    assert pick_trajectory.duration == pytest.approx(pick_trajectory.segments[-1].t_end)


def test_segments_are_contiguous_and_report_targets(pick_trajectory):
    segments = pick_trajectory.segments
    assert segments[0].t_start == 0.0
    for before, after in zip(segments, segments[1:], strict=False):
        assert after.t_start == before.t_end
        assert after.start == before.targets
    motion = load_motion(ARM_MOTIONS / "pick_and_place.toml", ARM_JOINTS, ARM_GRIPPER, "mm2_arm")
    for segment, step in zip(segments, motion.steps, strict=True):
        assert segment.kind == step.kind
        assert segment.label == step.label
        assert segment.number == segment.index + 1
        assert segment.duration == pytest.approx(step.duration, abs=ROUND_OFF)
        if isinstance(step, MoveStep):
            assert segment.moved == tuple(step.targets)
            assert {name: segment.targets[name] for name in segment.moved} == step.targets
        else:
            assert segment.moved == ()
            assert segment.targets == segment.start
        unmoved = set(pick_trajectory.joints) - set(segment.moved)
        assert all(segment.targets[name] == segment.start[name] for name in unmoved)


def test_sample_reaches_each_segment_target(pick_trajectory):
    for segment in pick_trajectory.segments:
        x, velocity, acceleration = pick_trajectory.sample(segment.t_end)
        assert x == pytest.approx([segment.targets[name] for name in pick_trajectory.joints], abs=ROUND_OFF)
        assert velocity == pytest.approx(0.0, abs=ROUND_OFF)
        assert acceleration == pytest.approx(0.0, abs=ROUND_OFF)


def test_sampling_is_continuous_across_segment_boundaries(pick_trajectory):
    epsilon = 1e-9  # [s]
    # Over epsilon, x, v and a change by at most (peak v, a, jerk) * epsilon: all below 1e-6.
    for segment in pick_trajectory.segments[1:]:
        left = pick_trajectory.sample(segment.t_start - epsilon)
        right = pick_trajectory.sample(segment.t_start + epsilon)
        for a, b in zip(left, right, strict=True):
            assert a == pytest.approx(b, abs=1e-6)


def test_velocity_and_acceleration_match_finite_differences(pick_trajectory):
    step = 1e-5  # [s]
    boundaries = [segment.t_start for segment in pick_trajectory.segments] + [pick_trajectory.duration]
    times = np.concatenate([np.linspace(-0.5, pick_trajectory.duration + 0.5, 1201), boundaries])
    for t in times:
        x_minus, v_minus, _ = pick_trajectory.sample(t - step)
        x_plus, v_plus, _ = pick_trajectory.sample(t + step)
        _, velocity, acceleration = pick_trajectory.sample(t)
        # Central differences err by h^2/6 times the next derivative (<= 1e-9 here); at a segment
        # boundary the jerk (<= 60 dx / T^3, ~5 rad/s^3 here) jumps, so the acceleration
        # estimate errs by up to jerk * h ~ 5e-5.
        np.testing.assert_allclose((x_plus - x_minus) / (2 * step), velocity, atol=1e-8)
        np.testing.assert_allclose((v_plus - v_minus) / (2 * step), acceleration, atol=1e-4)


def test_all_joints_of_a_move_arrive_together(coordinated_trajectory):
    for segment in coordinated_trajectory.segments:
        if segment.kind != "move":
            continue
        columns = [coordinated_trajectory.joints.index(name) for name in segment.moved]
        start = np.array([segment.start[name] for name in segment.moved])
        change = np.array([segment.targets[name] for name in segment.moved]) - start
        assert np.all(np.abs(change) > 0.0)
        for t in np.linspace(segment.t_start, segment.t_end, 51):
            x, _, _ = coordinated_trajectory.sample(t)
            progress = (x[columns] - start) / change
            assert progress == pytest.approx(progress[0], abs=1e-9)
        x, velocity, _ = coordinated_trajectory.sample(segment.t_end - 1e-3)
        assert np.all(np.abs(x[columns] - (start + change)) > 0.0)
        assert np.all(np.abs(velocity[columns]) > 0.0)


def test_joints_not_named_hold_their_last_target():
    motion = load_motion(ARM_MOTIONS / "step_lift.toml", ARM_JOINTS, ARM_GRIPPER, "mm2_arm")
    trajectory = Trajectory(motion, {**ARM_START, "gripper": 0.02, "extra": 0.3})
    lift = trajectory.joints.index("lift")
    others = [i for i, name in enumerate(trajectory.joints) if name != "lift"]
    held = np.array([trajectory.start_positions[trajectory.joints[i]] for i in others])
    for t in np.linspace(0.0, trajectory.duration, 301):
        x, velocity, acceleration = trajectory.sample(t)
        assert np.array_equal(x[others], held)
        assert not np.any(velocity[others]) and not np.any(acceleration[others])
    # During each hold the moved joint stays at the target of the preceding move.
    for segment in trajectory.segments:
        if segment.kind == "hold":
            for t in np.linspace(segment.t_start, segment.t_end, 11):
                x, velocity, _ = trajectory.sample(t)
                assert x[lift] == pytest.approx(segment.start["lift"], abs=ROUND_OFF)
                assert velocity[lift] == 0.0


def test_trajectory_holds_before_start_and_after_end(pick_trajectory):
    x, velocity, acceleration = pick_trajectory.sample(-1.0)
    assert x.tolist() == list(ARM_START.values())
    assert not velocity.any() and not acceleration.any()
    x, velocity, acceleration = pick_trajectory.sample(pick_trajectory.duration + 10.0)
    assert x.tolist() == list(pick_trajectory.final_positions.values())
    assert not velocity.any() and not acceleration.any()


def test_sample_into_matches_sample_and_sample_returns_new_arrays(pick_trajectory):
    n = len(pick_trajectory.joints)
    out = (np.empty(n), np.empty(n), np.empty(n))
    first = pick_trajectory.sample(1.3)
    second = pick_trajectory.sample(1.3)
    assert all(a is not b for a, b in zip(first, second, strict=True))
    for t in (0.0, 1.3, 4.0, 8.2, pick_trajectory.duration):
        pick_trajectory.sample_into(t, *out)
        for a, b in zip(out, pick_trajectory.sample(t), strict=True):
            assert np.array_equal(a, b)


def test_moves_follow_minimum_jerk(pick_trajectory):
    segment = next(s for s in pick_trajectory.segments if s.kind == "move")
    column = pick_trajectory.joints.index("base_yaw")
    for fraction in (0.1, 0.5, 0.9):
        t = segment.t_start + fraction * segment.duration
        expected = minimum_jerk(t - segment.t_start, segment.duration,
                                segment.start["base_yaw"], segment.targets["base_yaw"])
        sampled = [array[column] for array in pick_trajectory.sample(t)]
        assert sampled == pytest.approx(expected, abs=ROUND_OFF)


def test_gripper_command(pick_trajectory):
    grip = next(s for s in pick_trajectory.segments if s.kind == "grip")
    release = [s for s in pick_trajectory.segments if s.kind == "release"][-1]
    assert pick_trajectory.gripper_command(-1.0) == ("open", 0.0)
    assert pick_trajectory.gripper_command(grip.t_start - 1e-6) == ("open", 0.0)
    assert pick_trajectory.gripper_command(grip.t_start) == ("grip", 20.0)
    assert pick_trajectory.gripper_command(release.t_start - 1e-6) == ("grip", 20.0)
    assert pick_trajectory.gripper_command(release.t_start) == ("open", 0.0)
    assert pick_trajectory.gripper_command(pick_trajectory.duration + 1.0) == ("open", 0.0)
    for segment in pick_trajectory.segments:
        mid = 0.5 * (segment.t_start + segment.t_end)
        assert pick_trajectory.gripper_command(mid) == (segment.gripper_mode, segment.grip_force)


def test_trajectory_rejects_bad_start_positions_and_times():
    motion = load_motion(ARM_MOTIONS / "coordinated.toml", ARM_JOINTS, ARM_GRIPPER, "mm2_arm")
    expected = r"moves joint\(s\) \['wrist_roll'\] that have no start position"
    with pytest.raises(ParameterError, match=expected):
        Trajectory(motion, {name: 0.0 for name in ("base_yaw", "lift", "extend")})
    with pytest.raises(ParameterError, match=r"start_positions\[lift\] = nan"):
        Trajectory(motion, {**ARM_START, "lift": math.nan})
    trajectory = Trajectory(motion, ARM_START)
    with pytest.raises(ParameterError, match="finite"):
        trajectory.sample(math.nan)


def test_segment_at(pick_trajectory):
    segments = pick_trajectory.segments
    assert pick_trajectory.segment_at(-1.0) is segments[0]
    assert pick_trajectory.segment_at(segments[3].t_start) is segments[3]
    assert pick_trajectory.segment_at(pick_trajectory.duration + 1.0) is segments[-1]


@pytest.mark.parametrize("module", [pneumarm.motion.script, pneumarm.motion.trajectory])
def test_public_names_exist(module):
    for name in module.__all__:
        assert hasattr(module, name), name
