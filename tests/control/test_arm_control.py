"""The five-DOF arm under per-joint PWM cascades: accuracy, grasp, determinism, coexistence."""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest
from pneumarm_controllers import PwmCascadeController
from test_bridge import ConstantDuty

from pneumarm.experiment.run import RunResult, RunSettings, cascade_options, run_motion
from pneumarm.model.loader import load_model
from pneumarm.simulation.sensors import SensorSettings
from pneumarm.simulation.simulator import Simulator

# The arm's positioning specification (the requirements of the five-DOF arm).
PRISMATIC_TOLERANCE = 0.5e-3            # m
REVOLUTE_TOLERANCE = math.radians(0.2)  # rad
REST_AFTER_MOVE = 2.0                   # s
PLACE_TOLERANCE = 5e-3                  # m, object to place target at the end
SLIP_TOLERANCE = 2e-3                   # m, object motion in the tool frame while carried
HOLD_DRIFT = 0.1e-3                     # m, lift drift over 5 s under gravity with valves running


def check_accuracy(result: RunResult) -> None:
    moves = result.summary["moves"]
    assert moves
    for move in moves:
        for joint, r in move["joints"].items():
            tolerance = PRISMATIC_TOLERANCE if r["unit"] == "m" else REVOLUTE_TOLERANCE
            where = f"step {move['step']} ({move['label']}), {joint}"
            assert abs(r["error"]) <= tolerance, where
            assert r["passed"], where
            assert r["rest_s"] is not None and r["rest_s"] <= REST_AFTER_MOVE, where
    assert result.summary["check"]["passed"], result.summary["check"]["failures"]


@pytest.fixture(scope="module")
def pick_and_place() -> RunResult:
    return run_motion("pick_and_place", None, progress=None)


def object_and_tool(model: mujoco.MjModel, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    tool = data.site("tool")
    return data.body("object").xpos.copy(), tool.xpos.copy(), tool.xmat.reshape(3, 3).copy()


def test_pick_and_place_reaches_every_waypoint(pick_and_place: RunResult) -> None:
    check_accuracy(pick_and_place)
    moved = {j for move in pick_and_place.summary["moves"] for j in move["joints"]}
    assert moved == {"base_yaw", "lift", "extend", "wrist_roll"}


def test_object_ends_at_the_place_target(pick_and_place: RunResult) -> None:
    model = pick_and_place.model.model
    rec = pick_and_place.recording
    obj, _, _ = object_and_tool(model, rec.qpos[rec.size - 1])
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    assert np.linalg.norm(obj - data.site("place_target").xpos) <= PLACE_TOLERANCE
    start, _, _ = object_and_tool(model, rec.qpos[0])
    assert np.linalg.norm(obj - start) > 0.3  # it really was carried


def test_object_does_not_slip_in_the_gripper(pick_and_place: RunResult) -> None:
    segments = pick_and_place.trajectory.segments
    grip = next(s for s in segments if s.kind == "grip")
    release = next(s for s in segments if s.kind == "release" and s.t_start > grip.t_start)
    rec = pick_and_place.recording
    model = pick_and_place.model.model
    inside = np.flatnonzero((rec.times >= grip.t_end) & (rec.times <= release.t_start))
    relative = []
    for k in inside[::20]:
        obj, tool, rotation = object_and_tool(model, rec.qpos[k])
        relative.append(rotation.T @ (obj - tool))
    relative = np.array(relative)
    assert np.max(np.linalg.norm(relative - relative[0], axis=1)) < SLIP_TOLERANCE
    obj_grip, _, _ = object_and_tool(model, rec.qpos[inside[0]])
    obj_release, _, _ = object_and_tool(model, rec.qpos[inside[-1]])
    assert obj_release[2] - obj_grip[2] > -0.02 and np.linalg.norm(obj_release - obj_grip) > 0.3


@pytest.mark.parametrize("motion", ["step_base_yaw", "step_lift", "step_extend", "step_wrist_roll", "coordinated"])
def test_single_joint_steps_and_coordinated_moves_are_accurate(motion: str) -> None:
    check_accuracy(run_motion(motion, None, progress=None))


def test_lift_holds_under_gravity_with_valves_running() -> None:
    model = load_model("mm2_arm")
    with Simulator(model, PwmCascadeController()) as sim:
        sim.reset(hold_preset=True)
        sim.run(1.0, record=False)  # settle from the keyframe
        lift = model.joints.index("lift")
        start = sim.joint_positions()[lift]
        rec = sim.run(5.0)
    drift = np.abs(rec.signal("position", "lift") - start)
    assert drift.max() < HOLD_DRIFT
    assert rec.switches[lift] > 100  # the valve really is switching (PWM at 50 Hz)


def test_one_second_of_random_valve_commands_is_clean() -> None:
    model = load_model("mm2_arm")
    with Simulator(model, ConstantDuty(random_seed=11)) as sim:
        sim.reset()
        rec = sim.run(1.0)
        assert not sim.data.warning.number.any(), sim.data.warning.number
    assert np.isfinite(rec.qpos[: rec.size]).all() and np.isfinite(rec.data[: rec.size]).all()


def test_same_seed_same_time_series() -> None:
    sensors = SensorSettings(position_noise=2e-5, velocity_noise=1e-3, pressure_noise=200.0, seed=5)
    settings = RunSettings(sensors=sensors)
    first = run_motion("step_lift", None, settings=settings, progress=None).recording
    second = run_motion("step_lift", None, settings=settings, progress=None).recording
    np.testing.assert_array_equal(first.data[: first.size], second.data[: second.size])
    np.testing.assert_array_equal(first.qpos[: first.size], second.qpos[: second.size])
    other = run_motion("step_lift", None, progress=None,
                       settings=RunSettings(sensors=dataclasses.replace(sensors, seed=6))).recording
    assert not np.array_equal(first.data[: first.size], other.data[: other.size])


def test_testbed_and_arm_stepped_alternately_match_running_alone() -> None:
    def start(name: str) -> Simulator:
        sim = Simulator(load_model(name), PwmCascadeController())
        sim.reset(hold_preset=True)
        sim.reference.position[sim.joints.index("extend")] += 0.02
        return sim

    def trace(sim: Simulator) -> tuple[float, ...]:
        sim.step()
        return (*sim.joint_positions(), *sim.chamber_pressures())

    alone = {}
    for name in ("single_axis", "mm2_arm"):
        sim = start(name)
        alone[name] = np.array([trace(sim) for _ in range(400)])
        sim.close()
    a, b = start("single_axis"), start("mm2_arm")
    together = {"single_axis": [], "mm2_arm": []}
    for _ in range(400):
        together["single_axis"].append(trace(a))
        together["mm2_arm"].append(trace(b))
    a.close()
    b.close()
    for name in alone:
        np.testing.assert_array_equal(np.array(together[name]), alone[name])


def test_model_feedforward_halves_the_yaw_tracking_error(pick_and_place: RunResult) -> None:
    """Decentralised control (inertia and gravity frozen at the start, as in the paper) still meets
    the waypoint spec, but tracks the yaw swing, whose inertia grows with reach and payload, worse."""
    # The arm's shipped cascade options (beyond the paper) in both runs; only the feedforward differs.
    options = cascade_options(pick_and_place.model)
    decentralised = run_motion("pick_and_place", None,
                               controller=PwmCascadeController(model_feedforward=False, **options), progress=None)
    check_accuracy(decentralised)

    def peak_yaw_error(result: RunResult) -> float:
        rec = result.recording
        return float(np.nanmax(np.abs(rec.signal("command", "base_yaw") - rec.signal("position", "base_yaw"))))

    assert peak_yaw_error(pick_and_place) < 0.7 * peak_yaw_error(decentralised)
