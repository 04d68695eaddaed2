"""The single-axis testbed: MJCF checks, and its viewer URDF agrees with the MJCF."""

from __future__ import annotations

import mujoco
import numpy as np
import yourdfpy
from test_bridge import ConstantDuty

from pneumarm.model.loader import load_model
from pneumarm.simulation.simulator import Simulator


def test_mjcf_is_named_and_has_home() -> None:
    model = load_model("single_axis").model
    for kind, count in ((mujoco.mjtObj.mjOBJ_BODY, model.nbody), (mujoco.mjtObj.mjOBJ_JOINT, model.njnt),
                        (mujoco.mjtObj.mjOBJ_ACTUATOR, model.nu), (mujoco.mjtObj.mjOBJ_SITE, model.nsite),
                        (mujoco.mjtObj.mjOBJ_SENSOR, model.nsensor)):
        for i in range(1 if kind == mujoco.mjtObj.mjOBJ_BODY else 0, count):  # body 0 is the world
            assert mujoco.mj_id2name(model, kind, i), (kind, i)
    assert model.key("home").id == 0


def test_one_second_of_random_valve_commands_is_clean() -> None:
    with Simulator(load_model("single_axis"), ConstantDuty(random_seed=3)) as sim:
        sim.reset()
        rec = sim.run(1.0)
        assert not sim.data.warning.number.any(), sim.data.warning.number
    assert np.isfinite(rec.data[: rec.size]).all()
    assert np.ptp(rec.signal("position", "extend")) > 1e-3  # the random valve really moved it


def test_urdf_matches_mjcf_kinematics(rng: np.random.Generator) -> None:
    pneumatic = load_model("single_axis")
    model = pneumatic.model
    urdf = yourdfpy.URDF.load(str(pneumatic.folder / "single_axis.urdf"))
    joint = urdf.joint_map["extend"]
    assert joint.type == "prismatic"
    np.testing.assert_array_equal(joint.axis, model.jnt_axis[model.joint("extend").id])
    assert (joint.limit.lower, joint.limit.upper) == tuple(model.jnt_range[model.joint("extend").id])
    assert urdf.link_map["carriage"].inertial.mass == model.body("carriage").mass[0]
    data = mujoco.MjData(model)
    for x in rng.uniform(0.0, 0.2, 20):
        urdf.update_cfg({"extend": float(x)})
        data.qpos[0] = x
        mujoco.mj_kinematics(model, data)
        for body in ("cylinder_barrel", "carriage"):
            pose = urdf.get_transform(body, "world")
            np.testing.assert_allclose(pose[:3, 3], data.body(body).xpos, atol=1e-9)
            np.testing.assert_allclose(pose[:3, :3], data.body(body).xmat.reshape(3, 3), atol=1e-9)
