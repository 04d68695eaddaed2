"""Model checks of the five-DOF MM2-type arm (models/mm2_arm).

Structural checks run without the pneumatic callbacks: MuJoCo then applies force = act[-1] for
each user actuator, which these tests use to apply known forces (or zero force).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
import yourdfpy

from pneumarm.actuator.parameters import load_parameter_file
from pneumarm.control.gains import pressure_loop_gain, suggested_carrier_period, suggested_integral_gain
from pneumarm.model.loader import load_model
from pneumarm.model.preflight import raised_time_constants

ROOT = Path(__file__).resolve().parents[2]
MODEL_DIR = ROOT / "models" / "mm2_arm"
ACTUATED = ("base_yaw", "lift", "extend", "wrist_roll", "gripper")
GEARS = {"base_yaw": 1, "lift": 1, "extend": 1, "wrist_roll": 1, "gripper": -1}  # README: directions
HOME_POSE = {"base_yaw": 0.0, "lift": 0.10, "extend": 0.0, "wrist_roll": 0.0, "gripper": 0.03,
             "gripper_mirror": 0.03}
# Where the README says the box starts and should be placed (box centre, world frame [m]) and the
# joint positions that put the tool frame (centre between the pads) there.
OBJECT_START = (0.61, 0.0, 0.62)
PICK_POSE = {"base_yaw": 0.0, "lift": 0.05, "extend": 0.10, "wrist_roll": 0.0}
PLACE_POSE = {"base_yaw": math.pi / 3, "lift": 0.05, "extend": 0.10, "wrist_roll": 0.0}
GRASP_OPENING = 0.010  # gripper joint (finger opening) where the 50 mm box touches both pads [m]

FK_TOLERANCE = 1e-9  # URDF vs MJCF frames, both exact up to rounding [m] and [-]
FK_SAMPLES = 50
SLIP_TOLERANCE = 5e-4  # box displacement in the tool frame during a brisk move [m]


def _load_build_script():
    path = ROOT / "scripts" / "build_arm_models.py"
    spec = importlib.util.spec_from_file_location("build_arm_models", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up here
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def scene() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(MODEL_DIR / "scene.xml"))


@pytest.fixture(scope="session")
def robot() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(MODEL_DIR / "mm2_arm.xml"))


@pytest.fixture(scope="session")
def urdf() -> yourdfpy.URDF:
    return yourdfpy.URDF.load(str(MODEL_DIR / "mm2_arm.urdf"), load_meshes=False,
                              build_collision_scene_graph=False, load_collision_meshes=False)


@pytest.fixture(scope="session")
def pneumatics():
    return load_parameter_file(MODEL_DIR / "pneumatics.toml")


@pytest.fixture(scope="session")
def build_script():
    return _load_build_script()


def _no_pneumatic_callbacks() -> None:
    installed = [name for name in ("act_dyn", "act_gain", "act_bias")
                 if getattr(mujoco, f"get_mjcb_{name}")() is not None]
    if installed:
        pytest.fail(f"mjcb_{installed} left installed by an earlier test; these checks need none")


def _set_pose(model: mujoco.MjModel, data: mujoco.MjData, pose: dict[str, float]) -> None:
    for name, value in pose.items():
        data.joint(name).qpos[0] = value
    if "gripper" in pose:
        data.joint("gripper_mirror").qpos[0] = pose["gripper"]
    mujoco.mj_kinematics(model, data)


def _force_index(model: mujoco.MjModel, actuator: str) -> int:
    """Index in act of the element that MuJoCo uses as force when no callback is installed."""
    return int(model.actuator(actuator).actadr[0] + model.actuator(actuator).actnum[0] - 1)


# ------------------------------------------------------------------------- structure, names


def test_scene_steps_without_warning(scene):
    _no_pneumatic_callbacks()
    data = mujoco.MjData(scene)
    mujoco.mj_resetDataKeyframe(scene, data, scene.key("home").id)
    data.act[:] = 0.0  # without callbacks force = act: keep the actuators quiet
    for _ in range(100):
        mujoco.mj_step(scene, data)
    assert not data.warning.number.any(), data.warning.number
    assert np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all()


def test_options(scene):
    # 0.25 ms with exact valve edges (the single axis uses 0.1 ms): the largest step of the arm
    # ladder whose move metrics match the converged reference over 64 seeds (scripts/convergence.py).
    assert scene.opt.timestep == 2.5e-4
    assert scene.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER


def test_constraint_time_constants_hold_at_the_step(scene):
    # MuJoCo raises a solref time constant below 2 dt to 2 dt without a word: every constraint of
    # the arm (stick-slip, limits, contacts, the finger mirror) keeps the one its model states.
    assert raised_time_constants(scene) == []


@pytest.mark.parametrize("kind, count", [
    (mujoco.mjtObj.mjOBJ_BODY, "nbody"), (mujoco.mjtObj.mjOBJ_JOINT, "njnt"),
    (mujoco.mjtObj.mjOBJ_GEOM, "ngeom"), (mujoco.mjtObj.mjOBJ_ACTUATOR, "nu"),
    (mujoco.mjtObj.mjOBJ_SITE, "nsite"), (mujoco.mjtObj.mjOBJ_SENSOR, "nsensor"),
    (mujoco.mjtObj.mjOBJ_EQUALITY, "neq"), (mujoco.mjtObj.mjOBJ_KEY, "nkey"),
])
def test_every_element_is_named(scene, kind, count):
    names = [mujoco.mj_id2name(scene, kind, i) for i in range(getattr(scene, count))]
    assert all(names), f"unnamed {kind.name}: ids {[i for i, n in enumerate(names) if not n]}"
    assert len(set(names)) == len(names)


def test_sensors_cover_every_joint_and_actuator(robot):
    sensors = {robot.sensor(i).name: robot.sensor(i) for i in range(robot.nsensor)}
    for j in range(robot.njnt):
        joint = robot.joint(j).name
        assert sensors[f"{joint}_position"].type[0] == mujoco.mjtSensor.mjSENS_JOINTPOS
        assert sensors[f"{joint}_velocity"].type[0] == mujoco.mjtSensor.mjSENS_JOINTVEL
        assert sensors[f"{joint}_position"].objid[0] == j
    for name in ACTUATED:
        assert sensors[f"{name}_force"].type[0] == mujoco.mjtSensor.mjSENS_ACTUATORFRC
        assert sensors[f"{name}_force"].objid[0] == robot.actuator(name).id


def test_actuators_are_pneumatic(robot):
    assert tuple(robot.actuator(i).name for i in range(robot.nu)) == ACTUATED
    for name in ACTUATED:
        actuator = robot.actuator(name)
        assert robot.joint(actuator.trnid[0]).name == name
        assert actuator.trntype[0] == mujoco.mjtTrn.mjTRN_JOINT
        assert actuator.dyntype[0] == mujoco.mjtDyn.mjDYN_USER
        assert actuator.gaintype[0] == mujoco.mjtGain.mjGAIN_USER
        assert actuator.biastype[0] == mujoco.mjtBias.mjBIAS_USER
        assert actuator.actnum[0] == 3
        np.testing.assert_array_equal(actuator.ctrlrange, [0.0, 1.0])
        assert actuator.ctrllimited[0]
        np.testing.assert_array_equal(actuator.gear, [GEARS[name], 0, 0, 0, 0, 0])


def test_joints_are_limited_near_rigid_and_frictionless_in_the_file(robot):
    for j in range(robot.njnt):
        joint = robot.joint(j)
        assert joint.limited[0], joint.name
        assert joint.frictionloss[0] == 0.0, f"{joint.name}: frictionloss comes from pneumatics.toml"
        # 2 dt: the stiffest MuJoCo keeps
        np.testing.assert_array_equal(robot.dof_solref[joint.dofadr[0]], [2.0 * robot.opt.timestep, 1.0])


def test_only_fingers_and_scene_collide(scene):
    robot_bodies = {"base", "turret", "lift_carriage", "extend_slide", "gripper_body", "finger_left",
                    "finger_right", "tool"}
    colliding = [scene.geom(g).name for g in range(scene.ngeom)
                 if scene.geom_contype[g] or scene.geom_conaffinity[g]]
    robot_colliding = {name for name in colliding
                       if scene.body(scene.geom_bodyid[scene.geom(name).id]).name in robot_bodies}
    assert robot_colliding == {"finger_left_pad", "finger_right_pad"}
    assert {"object", "table_top", "floor"} <= set(colliding)


def test_home_keyframe(scene, pneumatics, build_script):
    key = scene.key("home")
    data = mujoco.MjData(scene)
    mujoco.mj_resetDataKeyframe(scene, data, key.id)
    for name, value in HOME_POSE.items():
        assert data.joint(name).qpos[0] == value, name
    mujoco.mj_kinematics(scene, data)
    np.testing.assert_allclose(data.body("object").xpos, OBJECT_START, atol=1e-12)
    for name in ACTUATED:
        params = pneumatics.actuators[name]
        actuator = scene.actuator(name)
        act = data.act[actuator.actadr[0]:actuator.actadr[0] + actuator.actnum[0]]
        assert act[0] == 0.0 and act[1] == 0.0
        hold = build_script.holding_pressure(params, build_script.static_load(name))
        assert abs(act[2] - hold) <= 0.5, name
        assert params.atmospheric_pressure <= act[2] <= params.supply_pressure


# -------------------------------------------------------------------- URDF versus MJCF


def test_generated_files_are_current(build_script):
    pneumatics = load_parameter_file(MODEL_DIR / "pneumatics.toml").actuators
    assert (MODEL_DIR / "mm2_arm.urdf").read_text(encoding="utf-8") == build_script.urdf_text(pneumatics), \
        "mm2_arm.urdf is out of date: run scripts/build_arm_models.py"
    assert (MODEL_DIR / "mm2_arm.xml").read_text(encoding="utf-8") == build_script.mjcf_text(pneumatics), \
        "mm2_arm.xml is out of date: run scripts/build_arm_models.py"


def test_joints_agree(robot, urdf):
    movable = {name: joint for name, joint in urdf.joint_map.items() if joint.type != "fixed"}
    assert set(movable) == {robot.joint(j).name for j in range(robot.njnt)}
    kinds = {"revolute": mujoco.mjtJoint.mjJNT_HINGE, "prismatic": mujoco.mjtJoint.mjJNT_SLIDE}
    for name, joint in movable.items():
        mj = robot.joint(name)
        assert mj.type[0] == kinds[joint.type], name
        axis = np.asarray(joint.axis, dtype=float)
        np.testing.assert_allclose(mj.axis, axis / np.linalg.norm(axis), atol=1e-15, err_msg=name)
        np.testing.assert_array_equal(mj.range, [joint.limit.lower, joint.limit.upper], err_msg=name)
        assert robot.body(mj.bodyid[0]).name == joint.child
        assert robot.body(robot.body(mj.bodyid[0]).parentid[0]).name == joint.parent
        np.testing.assert_array_equal(mj.pos, [0.0, 0.0, 0.0])  # joint at the child-frame origin


def test_fixed_links_are_fixed_bodies(robot, urdf):
    for name, joint in urdf.joint_map.items():
        if joint.type == "fixed":
            body = robot.body(joint.child)
            assert body.jntnum[0] == 0, name
            parent = robot.body(body.parentid[0]).name
            assert parent == joint.parent


def test_mimic_is_the_equality_constraint(robot, urdf):
    mimics = {name: joint.mimic for name, joint in urdf.joint_map.items() if joint.mimic is not None}
    assert set(mimics) == {"gripper_mirror"}
    assert robot.neq == 1
    equality = robot.equality(0)
    assert equality.type[0] == mujoco.mjtEq.mjEQ_JOINT
    assert robot.joint(equality.obj1id[0]).name == "gripper_mirror"
    assert robot.joint(equality.obj2id[0]).name == mimics["gripper_mirror"].joint
    mimic = mimics["gripper_mirror"]
    np.testing.assert_array_equal(equality.data[:5], [mimic.offset, mimic.multiplier, 0.0, 0.0, 0.0])


def test_masses_and_inertias_agree(robot, urdf):
    for name, link in urdf.link_map.items():
        body = robot.body(name)
        if link.inertial is None:
            assert body.mass[0] == 0.0, name
            continue
        assert body.mass[0] == link.inertial.mass, name
        np.testing.assert_allclose(body.ipos, link.inertial.origin[:3, 3], atol=1e-15, err_msg=name)
        rotation = np.zeros(9)
        mujoco.mju_quat2Mat(rotation, body.iquat)
        rotation = rotation.reshape(3, 3)
        tensor = rotation @ np.diag(body.inertia) @ rotation.T
        np.testing.assert_allclose(tensor, link.inertial.inertia, atol=1e-12, err_msg=name)


def test_extend_axis_carries_the_papers_moving_mass(robot):
    assert robot.body_subtreemass[robot.body("extend_slide").id] == pytest.approx(6.5, abs=1e-12)


def test_forward_kinematics_agree(robot, urdf):
    rng = np.random.default_rng(20240611)
    data = mujoco.MjData(robot)
    actuated = list(urdf.actuated_joint_names)
    limits = np.array([[urdf.joint_map[n].limit.lower, urdf.joint_map[n].limit.upper] for n in actuated])
    mimics = {name: joint.mimic for name, joint in urdf.joint_map.items() if joint.mimic is not None}
    for _ in range(FK_SAMPLES):
        cfg = rng.uniform(limits[:, 0], limits[:, 1]).astype(float)
        urdf.update_cfg(cfg)
        for name, value in zip(actuated, cfg, strict=True):
            data.joint(name).qpos[0] = value
        for name, mimic in mimics.items():
            data.joint(name).qpos[0] = mimic.multiplier * cfg[actuated.index(mimic.joint)] + mimic.offset
        mujoco.mj_kinematics(robot, data)
        for link in urdf.link_map:
            transform = urdf.get_transform(frame_to=link, frame_from=urdf.base_link)
            body = data.body(link)
            np.testing.assert_allclose(body.xpos, transform[:3, 3], atol=FK_TOLERANCE, err_msg=link)
            np.testing.assert_allclose(body.xmat.reshape(3, 3), transform[:3, :3], atol=FK_TOLERANCE,
                                       err_msg=link)
            quat = np.zeros(4)
            mujoco.mju_mat2Quat(quat, transform[:3, :3].flatten())
            assert min(np.abs(body.xquat - quat).max(), np.abs(body.xquat + quat).max()) < FK_TOLERANCE


def test_shapes_agree(robot, urdf):
    along = {0: np.array([1.0, 0.0, 0.0]), 1: np.array([0.0, 1.0, 0.0]), 2: np.array([0.0, 0.0, 1.0])}
    seen = 0
    for name, link in urdf.link_map.items():
        for shape in [*link.visuals, *link.collisions]:
            geom = robot.geom(shape.name)
            assert robot.body(geom.bodyid[0]).name == name, shape.name
            np.testing.assert_allclose(geom.pos, shape.origin[:3, 3], atol=1e-15, err_msg=shape.name)
            rotation = np.zeros(9)
            mujoco.mju_quat2Mat(rotation, geom.quat)
            z_mjcf = rotation.reshape(3, 3)[:, 2]
            z_urdf = shape.origin[:3, 2]
            if shape.geometry.box is not None:
                assert geom.type[0] == mujoco.mjtGeom.mjGEOM_BOX
                np.testing.assert_allclose(2.0 * geom.size, shape.geometry.box.size, atol=1e-15)
                np.testing.assert_allclose(rotation.reshape(3, 3), shape.origin[:3, :3], atol=1e-15)
            else:
                cylinder = shape.geometry.cylinder
                assert geom.type[0] == mujoco.mjtGeom.mjGEOM_CYLINDER
                np.testing.assert_allclose(geom.size[:2], [cylinder.radius, 0.5 * cylinder.length],
                                           atol=1e-15)
                assert abs(abs(z_mjcf @ z_urdf) - 1.0) < 1e-12, shape.name
                assert any(abs(abs(z_mjcf @ axis) - 1.0) < 1e-12 for axis in along.values())
            seen += 1
    assert seen == sum(1 for g in range(robot.ngeom) if robot.geom(g).name)


# ---------------------------------------------------------------------------- pneumatics


def test_pneumatics_file_names_the_actuated_joints(robot, pneumatics):
    names = {robot.actuator(i).name for i in range(robot.nu)}
    assert set(pneumatics.actuators) == names == set(ACTUATED)
    assert set(pneumatics.cascades) == names
    for name, params in pneumatics.actuators.items():
        assert params.activation_size == robot.actuator(name).actnum[0]
        # chamber 1 holds only its dead volume at the end it pushes away from
        low, high = robot.joint(name).range
        assert params.reference_position == (low if GEARS[name] > 0 else high), name


def test_the_loader_accepts_the_model():
    model = load_model("mm2_arm")
    assert model.joints == ACTUATED
    assert model.gripper == "gripper"
    assert tuple(model.gears) == tuple(GEARS[name] for name in ACTUATED)


def test_extend_is_the_papers_actuator(pneumatics):
    paper = load_parameter_file(ROOT / "models" / "single_axis" / "pneumatics.toml")
    # The same hardware; only the carrier and the edge placement differ: the arm's carrier comes
    # from its own design rule (pneumarm.control.gains.suggested_carrier_period) and its step from
    # the convergence study (exact edges), the paper's claims are measured at 20 ms, "step" edges.
    arm = pneumatics.actuators["extend"]
    assert (arm.pwm_edges, paper.actuators["extend"].pwm_edges) == ("exact", "step")
    assert arm == dataclasses.replace(paper.actuators["extend"], pwm_period=arm.pwm_period, pwm_edges="exact")
    assert pneumatics.cascades["extend"] == paper.cascades["extend"]


def test_actuator_sizing(robot, pneumatics, build_script):
    """Design rules of README.md: hold inside the band, grip 10-40 N, pressure loops like the paper's."""
    gains = {}
    for name, params in pneumatics.actuators.items():
        joint = robot.joint(name)
        load = build_script.static_load(name)
        hold = build_script.holding_pressure(params, load)
        band = params.supply_pressure - params.atmospheric_pressure
        share = (hold - params.atmospheric_pressure) / band  # where the hold sits in the PWM band
        assert 0.15 < share < 0.85, name
        if name == "lift":  # holds the arm against gravity with margin both ways
            assert 0.4 < share < 0.6
        assert params.atmospheric_pressure < params.regulated_pressure < params.supply_pressure
        gains[name] = pressure_loop_gain(params, float(np.mean(joint.range)), pneumatics.cascades[name].pwm_band,
                                         load, GEARS[name])
        capacity = params.controlled_displacement * band
        assert 0.01 * capacity < params.coulomb_friction < 0.15 * capacity, name
        assert pneumatics.cascades[name].natural_frequency < 0.7 * gains[name], name
        # Designed with the gain helper: the PI zero at a quarter of the loop gain, rounded.
        assert pneumatics.cascades[name].integral_gain == pytest.approx(suggested_integral_gain(gains[name]),
                                                                          abs=0.6), name
        # The latched PWM's carrier from the same loop gain (its T_c / 2 delay within the budget).
        assert params.pwm_period == pytest.approx(suggested_carrier_period(gains[name])), name
    for name, gain in gains.items():
        assert 0.5 * gains["extend"] < gain < 2.0 * gains["extend"], (name, gain)
    gripper = pneumatics.actuators["gripper"]
    grip = (gripper.controlled_displacement * (gripper.supply_pressure - gripper.atmospheric_pressure)
            - gripper.regulated_displacement * (gripper.regulated_pressure - gripper.atmospheric_pressure))
    assert 10.0 < grip < 40.0
    carried = robot.body_subtreemass[robot.body("lift_carriage").id]
    assert build_script.static_load("lift") == pytest.approx(carried * -robot.opt.gravity[2])


# ------------------------------------------------------------------------------ the task


def test_object_and_target_are_reachable(scene):
    data = mujoco.MjData(scene)
    _set_pose(scene, data, PICK_POSE)
    np.testing.assert_allclose(data.site("tool").xpos, OBJECT_START, atol=1e-12)
    _set_pose(scene, data, PLACE_POSE)
    np.testing.assert_allclose(data.site("tool").xpos, data.site("place_target").xpos, atol=1e-12)
    for name, value in {**PICK_POSE, **PLACE_POSE}.items():
        low, high = scene.joint(name).range
        assert low <= value <= high


def test_object_rests_on_the_table(scene):
    _no_pneumatic_callbacks()
    data = mujoco.MjData(scene)
    mujoco.mj_resetDataKeyframe(scene, data, scene.key("home").id)
    data.act[:] = 0.0
    data.act[_force_index(scene, "lift")] = -scene.opt.gravity[2] * scene.body_subtreemass[
        scene.body("lift_carriage").id]
    mujoco.mj_step(scene, data, nstep=round(0.2 / scene.opt.timestep))
    np.testing.assert_allclose(data.body("object").xpos, OBJECT_START, atol=2e-5)
    assert not data.warning.number.any()


@pytest.mark.parametrize("grip", [10.0, 30.0])
def test_grip_holds_the_box_through_a_brisk_move(scene, grip):
    """Close on the box with a constant grip force, then lift at 3 m/s^2 and swing the yaw."""
    _no_pneumatic_callbacks()
    data = mujoco.MjData(scene)
    mujoco.mj_resetDataKeyframe(scene, data, scene.key("home").id)
    _set_pose(scene, data, {**PICK_POSE, "gripper": GRASP_OPENING + 0.005})
    data.act[:] = 0.0
    gravity = -scene.opt.gravity[2]
    carried = scene.body_subtreemass[scene.body("lift_carriage").id]
    box = scene.body_mass[scene.body("object").id]
    lift, yaw = _force_index(scene, "lift"), _force_index(scene, "base_yaw")
    data.act[lift] = carried * gravity
    data.act[_force_index(scene, "gripper")] = grip  # chamber-1 force: closes (gear -1)
    mujoco.mj_step(scene, data, nstep=round(0.2 / scene.opt.timestep))  # close and settle, 0.2 s
    assert data.joint("gripper").qpos[0] == pytest.approx(GRASP_OPENING, abs=1e-4)
    assert data.joint("gripper_mirror").qpos[0] == pytest.approx(data.joint("gripper").qpos[0], abs=1e-5)

    def box_in_tool_frame():
        tool = data.site("tool")
        return tool.xmat.reshape(3, 3).T @ (data.body("object").xpos - tool.xpos)

    start = box_in_tool_frame()
    for sign in (1.0, -1.0):  # accelerate for 0.15 s, brake for 0.15 s
        data.act[lift] = (carried + box) * (gravity + sign * 3.0)
        data.act[yaw] = sign * 10.0
        mujoco.mj_step(scene, data, nstep=round(0.15 / scene.opt.timestep))
    assert data.body("object").xpos[2] > OBJECT_START[2] + 0.05  # lifted clear of the table
    assert np.linalg.norm(box_in_tool_frame() - start) < SLIP_TOLERANCE
    assert not data.warning.number.any()


def test_noisy_forces_stay_stable(scene, pneumatics):
    """Half a second of random forces within each actuator's capacity: no warning, no NaN."""
    _no_pneumatic_callbacks()
    rng = np.random.default_rng(7)
    data = mujoco.MjData(scene)
    mujoco.mj_resetDataKeyframe(scene, data, scene.key("home").id)
    data.act[:] = 0.0
    index = [_force_index(scene, name) for name in ACTUATED]
    capacity = np.array([p.controlled_displacement * (p.supply_pressure - p.atmospheric_pressure)
                         for p in (pneumatics.actuators[n] for n in ACTUATED)])
    for _ in range(50):
        data.act[index] = rng.uniform(-capacity, capacity)
        for _ in range(100):
            mujoco.mj_step(scene, data)
        assert not data.warning.number.any()
    assert np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all()
