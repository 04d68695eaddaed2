"""The meshcat viewer: server handling, the arm's scene, live updates and replays of recorded runs."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from html.parser import HTMLParser
from pathlib import Path

import mujoco
import numpy as np
import pytest
import yourdfpy

from pneumarm.adapters.viewer import (
    ArmScene,
    FramePacer,
    LiveViewer,
    MeshcatSession,
    ViewerError,
    animation_frame_indices,
    decode_static_html,
    export_html,
    load_run,
    open_live_viewer,
    pressure_color,
    replay,
)
from pneumarm.adapters.viewer._models import model_files, pressure_ranges
from pneumarm.adapters.viewer.scene import PRESSURE_STOPS, VALVE_CLOSED_COLOR, VALVE_OPEN_COLOR
from pneumarm.adapters.viewer.server import meshcat_geometry
from pneumarm.errors import ParameterError
from pneumarm.simulation.recording import SIGNALS, Recording, TimeseriesWriter

MODEL = "mm2_arm"
POSE_TOLERANCE = 1e-9  # yourdfpy and MuJoCo compose the same float64 transforms (seen: 5e-16)
ERROR_DEADLINE_S = 3.0  # "an error within a few seconds"
SESSION_CYCLES = 20
BROWSER_CONNECTIONS = 700  # meshcat's own server blocked after about 534


@pytest.fixture(scope="module")
def arm():
    return model_files(MODEL)


@pytest.fixture(scope="module")
def scene_model(arm) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(arm.mjcf))


@pytest.fixture(scope="module")
def ranges(arm) -> dict[str, tuple[float, float]]:
    return pressure_ranges(arm.pneumatics)


@pytest.fixture
def session():
    with MeshcatSession() as s:
        yield s


# --- helpers --------------------------------------------------------------------------------------
def joint_qpos_address(model: mujoco.MjModel, name: str) -> int:
    return int(model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)])


def apply_mimic(model: mujoco.MjModel, urdf_path: Path, qpos: np.ndarray) -> None:
    """Set each URDF mimic joint of ``qpos`` to multiplier * leader + offset."""
    for joint in yourdfpy.URDF.load(str(urdf_path), load_meshes=False).robot.joints:
        if joint.mimic is not None:
            leader = qpos[joint_qpos_address(model, joint.mimic.joint)]
            qpos[joint_qpos_address(model, joint.name)] = joint.mimic.multiplier * leader + joint.mimic.offset


def random_qpos(model: mujoco.MjModel, urdf_path: Path, rng: np.random.Generator) -> np.ndarray:
    """A full qpos: limited joints uniform in range, free joints at a random pose near qpos0."""
    qpos = model.qpos0.copy()
    for j in range(model.njnt):
        address = int(model.jnt_qposadr[j])
        if int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_FREE):
            qpos[address:address + 3] += rng.uniform(-0.1, 0.1, 3)
            quaternion = rng.normal(size=4)
            qpos[address + 3:address + 7] = quaternion / np.linalg.norm(quaternion)
        else:
            low, high = model.jnt_range[j] if model.jnt_limited[j] else (-np.pi, np.pi)
            qpos[address] = rng.uniform(low, high)
    apply_mimic(model, urdf_path, qpos)
    return qpos


def body_pose(data: mujoco.MjData, model: mujoco.MjModel, name: str) -> np.ndarray:
    index = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
    pose = np.eye(4)
    pose[:3, :3] = data.xmat[index].reshape(3, 3)
    pose[:3, 3] = data.xpos[index]
    return pose


def assert_pose(actual, expected) -> None:
    np.testing.assert_allclose(np.asarray(actual), np.asarray(expected), rtol=0, atol=POSE_TOLERANCE)


def mujoco_poses(model: mujoco.MjModel, qpos: np.ndarray) -> mujoco.MjData:
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    return data


def sent_transforms(commands: list[dict]) -> dict[str, np.ndarray]:
    """The last transform the server holds per path (meshcat sends column-major 4x4)."""
    return {c["path"]: np.array(c["matrix"], dtype=np.float64).reshape(4, 4).T
            for c in commands if c["type"] == "set_transform"}


def sent_colors(commands: list[dict]) -> dict[str, list[float]]:
    return {c["path"]: c["value"] for c in commands
            if c["type"] == "set_property" and c["property"] == "color"}


def write_synthetic_run(folder: Path, model_name: str = MODEL, duration: float = 2.0, rate: float = 100.0,
                        seed: int = 20261213) -> Path:
    """A recorded-run folder: smooth random joint trajectories, pressures, valves, commands."""
    files = model_files(model_name)
    model = mujoco.MjModel.from_xml_path(str(files.mjcf))
    joints = tuple(pressure_ranges(files.pneumatics))
    rng = np.random.default_rng(seed)
    time_s = np.arange(round(duration * rate) + 1) / rate
    qpos = np.tile(model.qpos0, (len(time_s), 1))
    columns: dict[str, np.ndarray] = {}
    for joint in joints:
        index = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint)
        low, high = model.jnt_range[index]
        middle, amplitude = (low + high) / 2.0, 0.4 * (high - low)
        frequency, phase = rng.uniform(0.2, 0.8), rng.uniform(0.0, 2.0 * np.pi)
        position = middle + amplitude * np.sin(2.0 * np.pi * frequency * time_s + phase)
        qpos[:, model.jnt_qposadr[index]] = position
        columns[f"{joint}.position"] = position
        columns[f"{joint}.velocity"] = np.gradient(position, time_s)
        columns[f"{joint}.command"] = middle + amplitude * np.sin(
            2.0 * np.pi * frequency * (time_s + 0.2) + phase)
        columns[f"{joint}.pressure"] = 101300.0 + (500000.0 - 101300.0) * (
            0.5 + 0.5 * np.sin(2.0 * np.pi * rng.uniform(0.5, 2.0) * time_s + phase))
        duty = 0.5 + 0.5 * np.sin(2.0 * np.pi * frequency * time_s)
        columns[f"{joint}.duty"] = duty
        columns[f"{joint}.valve"] = (np.sin(2.0 * np.pi * 5.0 * time_s + phase) > 0.0).astype(np.float64)
    for row in qpos:
        apply_mimic(model, files.urdf, row)
    free = [j for j in range(model.njnt) if int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_FREE)]
    for j in free:  # the object slides a little along x
        qpos[:, model.jnt_qposadr[j]] += 0.05 * time_s / duration
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "summary.json").write_text(json.dumps({"format": "pneumarm-run", "version": 2, "model": model_name,
                                                     "motion": "synthetic", "joints": list(joints),
                                                     "status": "ok"}))
    write_timeseries(folder / "timeseries.parquet", joints, time_s, columns, qpos, model=model_name)
    return folder


def write_timeseries(path: Path, joints: tuple[str, ...], time_s: np.ndarray, columns: dict[str, np.ndarray],
                     qpos: np.ndarray, **metadata: object) -> None:
    """A time series file in pneumarm's format from named columns (missing signals are zero)."""
    data = np.zeros((len(time_s), len(SIGNALS), len(joints)))
    for s, name in enumerate(SIGNALS):
        for j, joint in enumerate(joints):
            data[:, s, j] = columns.get(f"{joint}.{name}", 0.0)
    writer = TimeseriesWriter(path, joints, qpos.shape[1], **metadata)
    writer.write(time_s, data, qpos)
    writer.close()


def listening_sockets(pid: int) -> list[tuple[str, int]]:
    """(address, port) of the TCP sockets in LISTEN state held by process ``pid`` (Linux /proc)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    found = []
    for table, width in (("tcp", 8), ("tcp6", 32)):
        for line in Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]:
            fields = line.split()
            local, state, inode = fields[1], fields[3], fields[9]
            if state != "0A" or inode not in inodes:  # 0A: TCP_LISTEN
                continue
            address_hex, port_hex = local.split(":")
            if width == 8:
                address = socket.inet_ntop(socket.AF_INET, bytes.fromhex(address_hex)[::-1])
            else:
                words = bytes.fromhex(address_hex)
                ordered = b"".join(words[i:i + 4][::-1] for i in range(0, 16, 4))
                address = socket.inet_ntop(socket.AF_INET6, ordered)
            found.append((address, int(port_hex, 16)))
    return found


def system_listeners() -> set[int]:
    """Ports of every TCP socket in LISTEN state in this network namespace."""
    ports = set()
    for table in ("tcp", "tcp6"):
        for line in Path(f"/proc/net/{table}").read_text().splitlines()[1:]:
            fields = line.split()
            if fields[3] == "0A":
                ports.add(int(fields[1].split(":")[1], 16))
    return ports


def port_is_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        # Servers bind with SO_REUSEADDR, so connections in TIME_WAIT do not keep a port taken.
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind(("127.0.0.1", port))
        except OSError:
            return False
        return True


def child_pids() -> set[int]:
    """Live (not zombie) children of this process, from /proc."""
    children = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == os.getpid() and fields[0] != "Z":
            children.add(int(stat.parent.name))
    return children


class _References(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.found: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.found += [f"<{tag} {name}={value}>" for name, value in attrs
                       if name in ("src", "href", "srcset", "data", "action") and value]


def external_references(html: str) -> list[str]:
    """Every src/href-like attribute of the page's tags (script bodies are not parsed as tags)."""
    parser = _References()
    parser.feed(html)
    return parser.found


def port_of(url: str) -> int:
    return int(url.rsplit(":", 1)[1].split("/")[0])


# --- server ---------------------------------------------------------------------------------------
def test_public_names_exist():
    import pneumarm.adapters.render
    import pneumarm.adapters.viewer

    for module in (pneumarm.adapters.viewer, pneumarm.adapters.render):
        assert all(hasattr(module, name) for name in module.__all__)


def test_import_raises_no_deprecation_warning():
    command = [sys.executable, "-W", "error::DeprecationWarning", "-c", "import pneumarm.adapters.viewer"]
    result = subprocess.run(command, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr


def test_servers_listen_on_loopback_only(session):
    listeners = listening_sockets(session.pid)
    assert {port for _, port in listeners} == {port_of(session.web_url), port_of(session.zmq_url)}
    assert all(address == "127.0.0.1" for address, _ in listeners), listeners
    assert session.web_url.startswith("http://127.0.0.1:")


def test_twenty_sessions_leave_no_process_and_no_port():
    before = child_pids()
    used_ports = set()
    pids = []
    for _ in range(SESSION_CYCLES):
        with MeshcatSession() as s:
            s.visualizer["probe"].set_transform(np.eye(4))
            pids.append(s.pid)
            used_ports |= {port_of(s.web_url), port_of(s.zmq_url)}
    assert child_pids() - before == set()
    assert not any(Path(f"/proc/{pid}").exists() for pid in pids)
    # Other programs on the machine (another test run) may take the freed ports at once: only this
    # process and its children must hold none of them, and the ports nobody else took are free.
    ours = {port for pid in (os.getpid(), *child_pids()) for _, port in listening_sockets(pid)}
    assert not used_ports & ours
    foreign = system_listeners()
    assert all(port_is_free(port) for port in used_ports - foreign)


def test_many_browser_connections_do_not_block_the_server(session):
    # meshcat's own server writes a line per connection into a pipe nobody reads and blocks after
    # ~534 of them; this one's output goes to /dev/null.
    import asyncio

    from tornado.websocket import websocket_connect

    session.visualizer["probe"].set_object(meshcat_geometry.Box([0.1, 0.1, 0.1]))
    url = session.web_url.replace("http://", "ws://").removesuffix("static/")

    async def connect_many(count: int) -> None:
        for _ in range(count):
            connection = await websocket_connect(url)
            await connection.read_message()  # the scene, sent to every new browser
            connection.close()

    asyncio.run(asyncio.wait_for(connect_many(BROWSER_CONNECTIONS), timeout=60))
    start = time.monotonic()
    session.visualizer["probe"].set_transform(np.eye(4))
    assert time.monotonic() - start < 1.0


def test_close_is_idempotent_and_visualizer_close_stops_the_server():
    s = MeshcatSession()
    s.visualizer.close()  # meshcat's own Visualizer.close() raises AttributeError
    assert s.closed and s.process.poll() is not None
    s.close()
    with pytest.raises(ViewerError, match="closed"):
        s.visualizer["x"].set_transform(np.eye(4))


def test_dead_server_gives_an_error_within_seconds():
    with MeshcatSession(timeout_s=1.0) as s:
        s.process.kill()
        s.process.wait()
        start = time.monotonic()
        with pytest.raises(ViewerError, match="exited"):
            s.visualizer["x"].set_transform(np.eye(4))
        assert time.monotonic() - start < ERROR_DEADLINE_S


def test_hung_server_gives_an_error_within_seconds():
    with MeshcatSession(timeout_s=1.0) as s:
        os.kill(s.pid, signal.SIGSTOP)
        try:
            start = time.monotonic()
            with pytest.raises(ViewerError, match="did not answer"):
                s.visualizer["x"].set_transform(np.eye(4))
            assert time.monotonic() - start < ERROR_DEADLINE_S
        finally:
            os.kill(s.pid, signal.SIGCONT)
        s.visualizer["x"].set_transform(np.eye(4))  # a fresh socket works again


def test_missing_server_gives_an_error_within_seconds():
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        free_port = probe.getsockname()[1]
    start = time.monotonic()
    with pytest.raises(ViewerError, match="did not answer"):
        MeshcatSession(zmq_url=f"tcp://127.0.0.1:{free_port}", timeout_s=1.0)
    assert time.monotonic() - start < ERROR_DEADLINE_S


@pytest.mark.parametrize("how", ["SIGKILL", "SIGTERM"])
def test_server_dies_with_its_parent(how):
    program = textwrap.dedent("""
        import time
        from pneumarm.adapters.viewer import MeshcatSession
        s = MeshcatSession()
        print(s.pid, flush=True)
        time.sleep(60)
    """)
    parent = subprocess.Popen([sys.executable, "-c", program], stdout=subprocess.PIPE, text=True)
    try:
        server = int(parent.stdout.readline())
        assert Path(f"/proc/{server}").exists()
        parent.send_signal(getattr(signal, how))
        parent.wait(timeout=10)
        deadline = time.monotonic() + ERROR_DEADLINE_S
        while Path(f"/proc/{server}").exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not Path(f"/proc/{server}").exists()
    finally:
        parent.kill()
        parent.wait()


def test_float32_arrays_are_sent_as_float64(session):
    session.visualizer["f32"].set_transform(np.eye(4, dtype=np.float32) * np.float32(2.0))
    assert np.array_equal(sent_transforms(session.scene_commands())["/meshcat/f32"], 2.0 * np.eye(4))


# --- scene ----------------------------------------------------------------------------------------
def test_scene_poses_equal_mujoco_body_poses(session, arm, scene_model, ranges):
    scene = ArmScene(session.visualizer, arm.urdf, mjcf=arm.mjcf, pressure_ranges=ranges)
    rng = np.random.default_rng(7)
    links = [n for n in scene.link_names if mujoco.mj_name2id(scene_model, mujoco.mjtObj.mjOBJ_BODY, n) >= 0]
    assert set(links) == set(scene.link_names)  # every URDF link is a body of the scene
    for trial in range(25):
        qpos = random_qpos(scene_model, arm.urdf, rng)
        data = mujoco_poses(scene_model, qpos)
        returned = scene.set_configuration(qpos)
        sent = sent_transforms(session.scene_commands()) if trial < 3 else None
        for link in links:
            expected = body_pose(data, scene_model, link)
            assert_pose(returned[link], expected)
            if sent is not None:
                assert_pose(sent[scene.link_path(link)], expected)
        if sent is not None:
            for body in scene.world_bodies:
                np.testing.assert_allclose(sent[f"/meshcat/pneumarm_world/{body}"],
                                           body_pose(data, scene_model, body), rtol=0, atol=POSE_TOLERANCE)


def test_scene_poses_equal_yourdfpy_forward_kinematics(session, arm, scene_model):
    scene = ArmScene(session.visualizer, arm.urdf)
    urdf = yourdfpy.URDF.load(str(arm.urdf), load_meshes=False)
    rng = np.random.default_rng(10)
    for _ in range(10):
        qpos = random_qpos(scene_model, arm.urdf, rng)
        configuration = {j: float(qpos[joint_qpos_address(scene_model, j)]) for j in scene.actuated_joints}
        urdf.update_cfg(configuration)
        poses = scene.link_poses(configuration)
        for link in scene.link_names:
            expected = urdf.get_transform(link, urdf.base_link)
            np.testing.assert_allclose(poses[link], expected, rtol=0, atol=1e-12)


def test_small_motions_are_tracked_to_mujoco_precision(session, arm, scene_model):
    scene = ArmScene(session.visualizer, arm.urdf, mjcf=arm.mjcf)
    qpos = scene_model.qpos0.copy()
    for step in range(5):  # steps far below trimesh's 1e-8 edge tolerance
        qpos[joint_qpos_address(scene_model, "extend")] = 0.1 + step * 3e-9
        qpos[joint_qpos_address(scene_model, "base_yaw")] = 0.2 + step * 3e-9
        data = mujoco_poses(scene_model, qpos)
        poses = scene.set_configuration(qpos)
        for link in scene.link_names:
            np.testing.assert_allclose(poses[link], body_pose(data, scene_model, link), rtol=0, atol=1e-12)


def test_joint_mapping_input_matches_mujoco_with_mimic(session, arm, scene_model):
    scene = ArmScene(session.visualizer, arm.urdf, mjcf=arm.mjcf)
    rng = np.random.default_rng(8)
    qpos = random_qpos(scene_model, arm.urdf, rng)
    by_name = {j: float(qpos[joint_qpos_address(scene_model, j)]) for j in scene.actuated_joints}
    data = mujoco_poses(scene_model, qpos)
    poses = scene.set_configuration(by_name)  # mimic joints follow their leader
    for link in scene.link_names:
        assert_pose(poses[link], body_pose(data, scene_model, link))


def test_scene_tree_holds_every_link_and_the_scene_objects(session, arm, ranges):
    scene = ArmScene(session.visualizer, arm.urdf, mjcf=arm.mjcf, pressure_ranges=ranges)
    commands = session.scene_commands()
    objects = {c["path"] for c in commands if c["type"] == "set_object"}
    transforms = sent_transforms(commands)
    urdf = yourdfpy.URDF.load(str(arm.urdf), load_meshes=False)
    for name, link in urdf.link_map.items():
        assert scene.link_path(name) in transforms
        for visual in link.visuals:
            assert f"{scene.link_path(name)}/{visual.name}" in objects
    assert {"table", "object"} <= set(scene.world_bodies)
    assert "/meshcat/pneumarm_world/object/object" in objects
    assert "/meshcat/pneumarm_world/table/table_top" in objects
    for joint in ranges:
        link = scene.actuator_visuals[joint][0][0]
        assert f"/meshcat/pneumarm/{link}/valve_{joint}" in objects
    assert scene.tool_links[0] == "gripper_body"
    for link in scene.tool_links:
        for visual in urdf.link_map[link].visuals:
            assert f"/meshcat/pneumarm_target/{link}/{visual.name}" in objects


def test_actuator_visuals_follow_the_naming_rule(session, arm, ranges):
    scene = ArmScene(session.visualizer, arm.urdf, mjcf=arm.mjcf, pressure_ranges=ranges)
    assert scene.actuator_visuals == {
        "base_yaw": (("base", "yaw_vane_housing"),),
        "lift": (("turret", "lift_cylinder"),),
        "extend": (("lift_carriage", "extend_barrel"),),
        "wrist_roll": (("extend_slide", "wrist_vane_housing"),),
        "gripper": (("gripper_body", "gripper_housing"),),
    }
    with pytest.raises(ParameterError, match="must be one of"):
        ArmScene(session.visualizer, arm.urdf, pressure_ranges=ranges,
                 actuator_visuals={"lift": ["turret/nope"]})
    with pytest.raises(ParameterError, match="supply > atmospheric"):
        ArmScene(session.visualizer, arm.urdf, pressure_ranges={"lift": (5e5, 1e5)})


def test_pressure_colour_runs_from_blue_at_atmosphere_to_red_at_supply():
    blue, red = pressure_color(101300.0, 101300.0, 5e5), pressure_color(5e5, 101300.0, 5e5)
    assert blue[2] > 0.9 > blue[0] and red[0] > 0.9 > red[2]
    low, high = 101300.0, 5e5
    for (f0, *c0), (f1, *c1) in zip(PRESSURE_STOPS[:-1], PRESSURE_STOPS[1:], strict=True):
        np.testing.assert_allclose(pressure_color(low + f0 * (high - low), low, high), c0, atol=1e-12)
        halfway = pressure_color(low + (f0 + f1) / 2 * (high - low), low, high)
        np.testing.assert_allclose(halfway, (np.array(c0) + np.array(c1)) / 2.0, atol=1e-12)  # linear between stops
    # Holding pressures a quarter of the range apart get clearly different colours (not one purple).
    assert np.abs(np.subtract(pressure_color(2.0e5, low, high), pressure_color(3.0e5, low, high))).max() > 0.3
    assert pressure_color(2e6, low, high) == red  # the display saturates


# --- live view ------------------------------------------------------------------------------------
class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)
        self.now += seconds


def test_pacer_holds_frames_to_the_wall_clock():
    clock = FakeClock()
    pacer = FramePacer(speed=1.0, clock=clock, sleep=clock.sleep)
    assert all(pacer.wait(k / 30.0) for k in range(31))
    assert clock.now - 100.0 == pytest.approx(1.0)
    clock2 = FakeClock()
    fast = FramePacer(speed=4.0, clock=clock2, sleep=clock2.sleep)
    for k in range(31):
        fast.wait(k / 30.0)
    assert clock2.now - 100.0 == pytest.approx(0.25)


def test_pacer_drops_late_frames_and_follows_a_slow_simulation():
    clock = FakeClock()
    pacer = FramePacer(speed=1.0, max_lag_s=0.05, max_gap_s=0.25, clock=clock, sleep=clock.sleep)
    assert pacer.wait(0.0)
    clock.now += 0.2  # drawing took 0.2 s: frames due before now - max_lag are dropped
    shown = [pacer.wait(k / 30.0) for k in range(1, 7)]
    assert shown == [False, False, False, False, True, True]
    assert pacer.dropped == 4
    slow = FakeClock()
    pacer = FramePacer(speed=1.0, clock=slow, sleep=slow.sleep)
    results = []
    for k in range(20):  # the simulation needs 0.1 s of wall time per 1/30 s frame
        results.append(pacer.wait(k / 30.0))
        slow.now += 0.1
    assert sum(results) >= 7  # it shows a frame at least every max_gap_s
    assert FramePacer(speed=float("inf")).wait(1e6)
    with pytest.raises(ParameterError, match="speed"):
        FramePacer(speed=0.0)


def test_live_update_sends_pose_pressure_valve_and_target(arm, scene_model, ranges):
    with LiveViewer(MODEL, speed=float("inf")) as viewer:
        rng = np.random.default_rng(9)
        qpos = random_qpos(scene_model, arm.urdf, rng)
        pressures = dict(zip(ranges, np.linspace(101300.0, 5e5, len(ranges)), strict=True))
        valves = {j: k % 2 == 0 for k, j in enumerate(ranges)}
        targets = {"base_yaw": 0.3, "extend": 0.15, "wrist_roll": -0.4}
        assert viewer.update(0.5, qpos, pressures, valves, targets)
        commands = viewer.session.scene_commands()
        transforms, colors = sent_transforms(commands), sent_colors(commands)
        data = mujoco_poses(scene_model, qpos)
        for link in viewer.scene.link_names:
            assert_pose(transforms[viewer.scene.link_path(link)], body_pose(data, scene_model, link))
        for joint, pressure in pressures.items():
            for link, visual in viewer.scene.actuator_visuals[joint]:
                np.testing.assert_allclose(colors[f"/meshcat/pneumarm/{link}/{visual}"][:3],
                                           pressure_color(pressure, *ranges[joint]), atol=1e-12)
            link = viewer.scene.actuator_visuals[joint][0][0]
            lamp = VALVE_OPEN_COLOR if valves[joint] else VALVE_CLOSED_COLOR
            np.testing.assert_allclose(colors[f"/meshcat/pneumarm/{link}/valve_{joint}"][:3], lamp)
        target_qpos = qpos.copy()
        for joint, value in targets.items():
            target_qpos[joint_qpos_address(scene_model, joint)] = value
        target_data = mujoco_poses(scene_model, target_qpos)
        for link in viewer.scene.tool_links:
            np.testing.assert_allclose(transforms[f"/meshcat/pneumarm_target/{link}"],
                                       body_pose(target_data, scene_model, link), rtol=0, atol=POSE_TOLERANCE)
        with pytest.raises(ParameterError, match="must be one of"):
            viewer.update(0.6, qpos, {"elbow": 2e5})


def test_live_viewer_observes_a_running_simulator_in_real_time(scene_model):
    from pneumarm_controllers import make_controller

    from pneumarm.simulation.simulator import Simulator

    duration = 0.3  # [s] simulated, shown in real time
    with open_live_viewer(MODEL) as viewer, Simulator(MODEL, make_controller("pwm_cascade")) as simulator:
        observed = []

        def observer(sim) -> None:
            state = (sim.data.qpos.copy(), dict(zip(sim.joints, sim.chamber_pressures(), strict=True)))
            if viewer.observe(sim):
                observed.append(state)

        start = time.monotonic()
        simulator.run(duration, observer=observer)
        elapsed = time.monotonic() - start
        commands = viewer.session.scene_commands()
    assert len(observed) == viewer.pacer.shown >= 9 - viewer.pacer.dropped
    assert elapsed >= duration - 2.0 / 30.0  # the last frame is due one frame before the end
    qpos, pressures = observed[-1]
    data = mujoco_poses(scene_model, qpos)
    transforms, colors = sent_transforms(commands), sent_colors(commands)
    for link in viewer.scene.link_names:
        assert_pose(transforms[viewer.scene.link_path(link)], body_pose(data, scene_model, link))
    link, visual = viewer.scene.actuator_visuals["lift"][0]
    expected = pressure_color(pressures["lift"], *viewer.scene.pressure_ranges["lift"])
    np.testing.assert_allclose(colors[f"/meshcat/pneumarm/{link}/{visual}"][:3], expected, atol=1 / 255)


def test_live_viewer_accepts_a_urdf_path_and_closes_its_server(arm):
    viewer = LiveViewer(arm.urdf, speed=float("inf"))
    pid = viewer.session.pid
    viewer.update(0.0, {"base_yaw": 0.2})
    viewer.close()
    assert not Path(f"/proc/{pid}").exists()


# --- replay ---------------------------------------------------------------------------------------
def test_frame_indices_subsample_to_the_frame_rate():
    time_s = np.arange(1001) / 1000.0  # 1 s at 1 kHz
    indices = animation_frame_indices(time_s, 30)
    assert len(indices) == 31 and indices[0] == 0 and indices[-1] == 1000
    np.testing.assert_allclose(time_s[indices], np.floor(np.arange(31) / 30 * 1000 + 1e-6) / 1000)


def test_replay_animation_frames_equal_the_simulated_poses(tmp_path, arm, scene_model, session):
    run = load_run(write_synthetic_run(tmp_path / "run"))
    loaded = replay(run.folder, session=session, fps=30)
    indices = animation_frame_indices(run.time, 30)
    assert loaded.frames == len(indices) == 61
    animation = next(c for c in session.scene_commands() if c["type"] == "set_animation")
    clips = {a["path"]: a["clip"] for a in animation["animations"]}
    assert all(clip["fps"] == 30 for clip in clips.values())
    for frame in (0, 17, loaded.frames - 1):
        data = mujoco_poses(scene_model, run.qpos[indices[frame]])
        for link in loaded.scene.link_names:
            tracks = {t["name"]: t["keys"] for t in clips[loaded.scene.link_path(link)]["tracks"]}
            assert len(tracks[".position"]) == loaded.frames
            key = tracks[".position"][frame]
            assert key["time"] == frame
            assert_pose(key["value"], data.xpos[scene_model.body(link).id])
            x, y, z, w = tracks[".quaternion"][frame]["value"]
            expected = data.xquat[scene_model.body(link).id]
            assert min(np.abs(np.array([w, x, y, z]) - expected).max(),
                       np.abs(np.array([w, x, y, z]) + expected).max()) < POSE_TOLERANCE
        joint = "extend"
        link, visual = loaded.scene.actuator_visuals[joint][0]
        color = clips[f"/meshcat/pneumarm/{link}/{visual}/<object>"]["tracks"][0]
        assert color["name"] == ".material.color"
        pressure = run.pressure[joint][indices[frame]]
        expected_color = pressure_color(pressure, *loaded.scene.pressure_ranges[joint])
        np.testing.assert_allclose(color["keys"][frame]["value"], expected_color)
    # Animations come after every object, so that their tracks bind to the objects they animate.
    order = [c["type"] for c in session.scene_commands()]
    assert order.index("set_animation") > max(i for i, t in enumerate(order) if t == "set_object")


def test_export_html_is_self_contained_and_holds_every_frame(tmp_path):
    run_dir = write_synthetic_run(tmp_path / "run", duration=1.0)
    html_path = tmp_path / "replay.html"
    exported = export_html(run_dir, html_path, fps=30)
    html = html_path.read_text(encoding="utf-8")
    assert exported.frames == 31 and exported.session.closed
    assert external_references(html) == []
    commands = decode_static_html(html)
    animation = next(c for c in commands if c["type"] == "set_animation")
    lengths = {len(t["keys"]) for a in animation["animations"] for t in a["clip"]["tracks"]}
    assert lengths == {exported.frames}
    assert any(c["type"] == "set_object" and c["path"].endswith("/base/pedestal") for c in commands)


def test_replay_with_wait_serves_until_interrupted(tmp_path):
    run_dir = write_synthetic_run(tmp_path / "run", duration=0.5)
    program = textwrap.dedent(f"""
        from pneumarm.adapters.viewer import replay
        loaded = replay({str(run_dir)!r}, wait=True)
        print("closed", loaded.session.closed, loaded.session.pid, flush=True)
    """)
    process = subprocess.Popen([sys.executable, "-c", program], stdout=subprocess.PIPE, text=True)
    try:
        banner = process.stdout.readline()
        assert "(16 frames at 30 fps): http://127.0.0.1:" in banner
        process.send_signal(signal.SIGINT)
        output, _ = process.communicate(timeout=30)  # a child that ignores the signal fails, not hangs
        closed, state, pid = output.split()
        assert process.returncode == 0
        assert state == "True" and not Path(f"/proc/{pid}").exists()
    finally:
        process.kill()
        process.wait()


def test_bad_run_folders_are_reported(tmp_path):
    with pytest.raises(ParameterError, match="summary.json"):
        load_run(tmp_path)
    run_dir = write_synthetic_run(tmp_path / "run", duration=0.2)
    recorded = Recording.open(run_dir / "timeseries.parquet")
    columns = recorded.columns()
    write_timeseries(run_dir / "timeseries.parquet", recorded.joints, recorded.times, columns, recorded.qpos[:, :5])
    with pytest.raises(ParameterError, match="nq"):
        replay(run_dir)


# --- overlay and notebook ---------------------------------------------------------------------------
def hud_commands(commands: list[dict]) -> dict[str, dict]:
    return {c["kind"]: c["data"] for c in commands if c["type"] == "pneumarm_hud"}


def test_live_overlay_commands_carry_the_readout(ranges):
    with LiveViewer(MODEL, speed=float("inf"), motion="demo") as viewer:
        pressures = dict.fromkeys(ranges, 2.5e5)
        qpos = viewer.scene.model.qpos0.copy()
        qpos[joint_qpos_address(viewer.scene.model, "base_yaw")] = 0.5
        viewer.update(0.75, qpos, pressures, {j: j == "lift" for j in ranges}, {"base_yaw": 0.6})
        hud = hud_commands(viewer.session.scene_commands())
        page = viewer.session.static_html()
    assert hud["layout"]["title"] == "pneumarm · mm2_arm: demo"
    assert [j["name"] for j in hud["layout"]["joints"]] == list(ranges)
    assert {j["name"]: j["unit"] for j in hud["layout"]["joints"]}["extend"] == "mm"
    assert sorted(r["high_kpa"] for r in hud["layout"]["ranges"]) == sorted({ranges[j][1] / 1e3 for j in ranges})
    state = hud["state"]
    assert state["time"] == 0.75
    row = state["rows"]["base_yaw"]
    assert row["position"] == pytest.approx(np.degrees(0.5)) and row["error"] == pytest.approx(np.degrees(0.1))
    assert row["pressure_kpa"] == 250.0 and row["valve"] is False and state["rows"]["lift"]["valve"] is True
    assert state["rows"]["extend"]["error"] is None  # no target: no error
    assert "<title>pneumarm · mm2_arm: demo</title>" in page and "pneumarm-hud" in page


def test_move_goals_hold_each_move_target():
    from pneumarm.adapters.viewer.replay import move_goals

    time_s = np.arange(0.0, 3.0, 0.1)
    command = {"lift": np.linspace(0.0, 0.3, len(time_s)), "extend": np.where(time_s > 2.0, np.nan, 0.1)}
    moves = [{"t_start_s": 1.0, "t_end_s": 2.0, "joints": {"lift": {"target": 0.25}}},
             {"t_start_s": 1.5, "t_end_s": 2.5, "joints": {"extend": {"target": 0.2}}}, {"no": "move"}]
    goals = move_goals(time_s, command, moves)
    during = (time_s >= 1.0 - 1e-9) & (time_s < 2.0 - 1e-9)
    np.testing.assert_array_equal(goals["lift"][during], 0.25)
    np.testing.assert_array_equal(goals["lift"][~during], command["lift"][~during])
    assert np.isnan(goals["extend"][time_s > 2.05]).all()  # not position-controlled stays so
    np.testing.assert_array_equal(goals["extend"][(time_s >= 1.5 - 1e-9) & (time_s <= 2.0)], 0.2)


def test_a_run_in_memory_shows_inline_as_a_self_contained_iframe(scene_model):
    import html as html_module

    from pneumarm_controllers import make_controller

    from pneumarm.adapters.viewer import RecordedRun, embed_html
    from pneumarm.simulation.recording import SIGNALS
    from pneumarm.simulation.simulator import Simulator

    with Simulator(MODEL, make_controller("pwm_cascade")) as simulator:
        recording = simulator.run(0.3)
    run = RecordedRun.from_recording(recording, {"model": MODEL, "motion": "hold"})
    np.testing.assert_array_equal(run.pressure["lift"], recording.data[: recording.size, SIGNALS.index("pressure"), 1])
    snippet = run._repr_html_()
    assert snippet.startswith("<iframe srcdoc=\"") and embed_html(run).startswith("<iframe srcdoc=\"")
    page = html_module.unescape(snippet.split('srcdoc="', 1)[1].split('" style=', 1)[0])
    assert page.startswith("<!DOCTYPE html>") and "<title>pneumarm · mm2_arm: hold (replay)</title>" in page
    assert external_references(page) == []
    commands = decode_static_html(page)
    hud = hud_commands(commands)
    indices = animation_frame_indices(run.time, 30)
    timeline = hud["timeline"]
    assert len(timeline["time"]) == len(indices) == 9
    np.testing.assert_allclose(timeline["time"], run.time[indices])
    np.testing.assert_allclose(timeline["rows"]["lift"]["pressure_kpa"], run.pressure["lift"][indices] / 1e3,
                               atol=0.005)
    lift = scene_model.joint("lift").qposadr[0]
    np.testing.assert_allclose(timeline["rows"]["lift"]["position"], run.qpos[indices, lift] * 1e3, atol=1e-4)
    assert any(c["type"] == "set_animation" for c in commands)
    with pytest.raises(ParameterError, match="model"):
        RecordedRun.from_recording(recording, {})
    # A run_motion result displays the same way (its summary names the model and motion).
    from pneumarm.experiment.run import RunResult

    result = RunResult(motion=None, model=None, trajectory=None, recording=recording,
                       summary={"model": MODEL, "motion": "hold", "moves": []}, out=None)
    inline = html_module.unescape(result._repr_html_())
    assert "<title>pneumarm · mm2_arm: hold (replay)</title>" in inline


def test_live_view_ghost_shows_the_target_of_the_move_in_progress(scene_model):
    from pneumarm.experiment.run import run_motion

    class Recorder(LiveViewer):
        def __init__(self) -> None:
            super().__init__(MODEL, speed=float("inf"), motion="step_lift")
            self.frames: list[tuple[float, dict, dict]] = []

        def update(self, time, qpos_by_joint, pressures=None, valve_open=None, targets=None, goals=None):
            self.frames.append((time, dict(targets or {}), dict(goals or {})))
            return super().update(time, qpos_by_joint, pressures, valve_open, targets, goals)

    with Recorder() as viewer:
        result = run_motion("step_lift", observer=viewer, progress=None, plots=False)
    moves = [m for m in result.summary["moves"] if "lift" in m["joints"]]
    assert moves
    move = moves[0]
    start, end = move["t_start_s"], move["t_end_s"]
    middle = [(x, g) for t, x, g in viewer.frames if start + 0.25 * (end - start) < t < start + 0.75 * (end - start)]
    assert middle
    target = move["joints"]["lift"]["target"]
    step = abs(target - middle[0][0]["lift"])
    for commanded, goal in middle:  # the ghost is at the move's end, the readout's x_d on the way there
        assert goal["lift"] == pytest.approx(target)
        assert abs(commanded["lift"] - target) > 0.05 * step > 0


def test_a_circuit_joint_has_a_lamp_per_valve(session, arm, ranges):
    """closed_center_53 on extend: one spool lamp; four_22 on lift: a fill and a vent lamp per chamber."""
    from pneumarm.adapters.viewer.scene import VALVE_EXHAUST_COLOR, valve_color

    four = ("chamber1_fill", "chamber1_vent", "chamber2_fill", "chamber2_vent")
    scene = ArmScene(session.visualizer, arm.urdf, mjcf=arm.mjcf, pressure_ranges=ranges,
                     valves={"extend": ("spool",), "lift": four})
    objects = {c["path"] for c in session.scene_commands() if c["type"] == "set_object"}
    lamps = {path for path in objects if "/valve_" in path}
    extend_link, lift_link = scene.actuator_visuals["extend"][0][0], scene.actuator_visuals["lift"][0][0]
    assert f"/meshcat/pneumarm/{extend_link}/valve_extend_spool" in lamps
    assert {f"/meshcat/pneumarm/{lift_link}/valve_lift_{v}" for v in four} <= lamps
    assert f"/meshcat/pneumarm/{extend_link}/valve_extend" not in lamps  # no paper lamp for a circuit joint
    others = [j for j in ranges if j not in ("extend", "lift")]
    assert len(lamps) == 1 + 4 + len(others)
    transforms = sent_transforms(session.scene_commands())
    rows = {tuple(np.round(transforms[f"/meshcat/pneumarm/{lift_link}/valve_lift_{v}"][:3, 3], 9)) for v in four}
    assert len(rows) == 4  # side by side, not on top of each other
    colors = scene.pneumatic_colors({}, {"extend": True}, {"extend": {"spool": -1.0},
                                                           "lift": {"chamber1_vent": 1.0, "chamber2_fill": 1.0}})
    np.testing.assert_allclose(colors[f"pneumarm/{extend_link}/valve_extend_spool"], VALVE_EXHAUST_COLOR)
    np.testing.assert_allclose(colors[f"pneumarm/{lift_link}/valve_lift_chamber1_vent"], VALVE_EXHAUST_COLOR)
    np.testing.assert_allclose(colors[f"pneumarm/{lift_link}/valve_lift_chamber2_fill"], VALVE_OPEN_COLOR)
    assert f"pneumarm/{extend_link}/valve_extend" not in colors
    np.testing.assert_allclose(valve_color("spool", 0.0), VALVE_CLOSED_COLOR)
    np.testing.assert_allclose(valve_color("chamber1", 0.0), VALVE_CLOSED_COLOR)  # a 3-way valve at exhaust
    np.testing.assert_allclose(valve_color("servo", 0.5), (np.add(VALVE_CLOSED_COLOR, VALVE_OPEN_COLOR)) / 2)
    with pytest.raises(ParameterError, match="valve 'spool' must be one of"):
        scene.pneumatic_colors({}, {}, {"lift": {"spool": 1.0}})
    with pytest.raises(ParameterError, match="valves"):
        ArmScene(session.visualizer, arm.urdf, pressure_ranges=ranges, valves={"elbow": ("spool",)})


def test_a_replay_animates_every_valve_and_reads_chamber_2(tmp_path, session):
    """A run with four 2/2 valves on lift: each valve's lamp is keyed from its column; p2 goes to the readout."""
    import dataclasses

    from pneumarm.adapters.viewer.replay import _send_overlay
    from pneumarm.adapters.viewer.scene import valve_color

    run = load_run(write_synthetic_run(tmp_path / "run", duration=1.0))
    t = run.time
    four = {"chamber1_fill": (np.sin(9 * t) > 0.3) * 1.0, "chamber1_vent": (np.sin(9 * t) < -0.3) * 1.0,
            "chamber2_fill": (np.cos(7 * t) > 0.3) * 1.0, "chamber2_vent": (np.cos(7 * t) < -0.3) * 1.0}
    circuit = dataclasses.replace(run, valves={"lift": four}, pressure2={"lift": 3e5 + 1e5 * np.sin(t)})
    loaded = replay(circuit, session=session, fps=30)
    animation = next(c for c in session.scene_commands() if c["type"] == "set_animation")
    clips = {a["path"]: a["clip"] for a in animation["animations"]}
    link = loaded.scene.actuator_visuals["lift"][0][0]
    indices = animation_frame_indices(t, 30)
    for valve, states in four.items():
        keys = clips[f"/meshcat/pneumarm/{link}/valve_lift_{valve}/<object>"]["tracks"][0]["keys"]
        for frame in (0, 11, len(indices) - 1):
            np.testing.assert_allclose(keys[frame]["value"], valve_color(valve, states[indices[frame]]))
    assert f"/meshcat/pneumarm/{link}/valve_lift/<object>" not in clips
    sent: list = []
    from pneumarm.adapters.viewer import hud

    original = hud.send_timeline
    try:
        hud.send_timeline = lambda visualizer, fps, times, series: sent.append(series)
        _send_overlay(session, loaded.scene, circuit, indices, 30.0, MODEL)
    finally:
        hud.send_timeline = original
    (series,) = sent
    np.testing.assert_allclose(series["lift"]["pressure2_kpa"], np.round(circuit.pressure2["lift"][indices] / 1e3, 2))
    assert "pressure2_kpa" not in series["extend"] and "valve_text" not in series["extend"]
    expected = [hud.valve_text({valve: float(states[i]) for valve, states in four.items()}) for i in indices]
    assert list(series["lift"]["valve_text"]) == expected and len(set(expected)) > 2


def test_the_valve_readout_says_where_each_chamber_is_connected():
    from pneumarm.adapters.viewer.hud import valve_text

    assert valve_text({"spool": 1.0}) == "supply / exhaust"
    assert valve_text({"spool": -1.0}) == "exhaust / supply"
    assert valve_text({"spool": 0.0}) == "closed"
    assert valve_text({"chamber1": 1.0, "chamber2": 0.0}) == "supply / exhaust"
    assert valve_text({"chamber1_fill": 0.0, "chamber1_vent": 1.0, "chamber2_fill": 0.0,
                       "chamber2_vent": 0.0}) == "exhaust / closed"
    assert valve_text(dict.fromkeys(("chamber1_fill", "chamber1_vent", "chamber2_fill", "chamber2_vent"), 0.0)) == \
        "closed"
    assert valve_text({"servo": -0.25}) == "spool -0.25"


class _LiftValves:
    """Open loop on mm2_arm with four 2/2 valves on lift: lift's chambers switch between fill and vent."""

    name = "lift_valves"
    valve_commands = True

    def reset(self, plant, measurement, reference, hold_preset) -> None:
        self.lift = plant.joints.index("lift")

    def compute(self, time, reference, measurement, command) -> None:
        command[:] = 0.5
        sign = 1.0 if np.sin(2 * np.pi * 7.0 * time) > 0 else -1.0
        command[self.lift] = (0.8 * sign, -0.6 * sign)


def test_live_viewer_lights_each_valve_of_a_circuit_the_run_chose(monkeypatch):
    """The model files say paper; the run sets four_22 on lift: the viewer swaps in a lamp per valve."""
    import dataclasses

    from pneumarm.actuator.parameters import Circuit
    from pneumarm.adapters.viewer import hud
    from pneumarm.adapters.viewer.scene import valve_color
    from pneumarm.model.loader import load_model
    from pneumarm.simulation.simulator import Simulator

    model = load_model(MODEL)
    model = model.with_parameters(lift=dataclasses.replace(model.parameters["lift"], circuit=Circuit(kind="four_22")))
    sent_rows: list = []
    with LiveViewer(MODEL, speed=float("inf")) as viewer, Simulator(model, _LiftValves()) as simulator:
        link = viewer.scene.actuator_visuals["lift"][0][0]
        before = {c["path"] for c in viewer.session.scene_commands() if c["type"] == "set_object"}
        assert f"/meshcat/pneumarm/{link}/valve_lift" in before
        observed = []

        def observer(sim) -> None:
            observed.append((sim.valve_states(), float(sim.chamber2_pressures()[sim.joints.index("lift")])))
            viewer.observe(sim)

        monkeypatch.setattr(hud, "send_state", lambda visualizer, t, rows: sent_rows.append(rows))
        simulator.run(0.2, observer=observer, observer_period=0.01)
        commands = viewer.session.scene_commands()
    objects = {c["path"] for c in commands if c["type"] == "set_object"}
    four = ("chamber1_fill", "chamber1_vent", "chamber2_fill", "chamber2_vent")
    assert {f"/meshcat/pneumarm/{link}/valve_lift_{v}" for v in four} <= objects
    assert f"/meshcat/pneumarm/{link}/valve_lift" not in objects
    assert viewer.scene.valves == {"lift": four}
    states, p2 = observed[-1]
    assert set(states) == {"lift"} and set(states["lift"]) == set(four)
    colors = sent_colors(commands)
    for valve, state in states["lift"].items():
        np.testing.assert_allclose(colors[f"/meshcat/pneumarm/{link}/valve_lift_{valve}"][:3],
                                   valve_color(valve, state), atol=1 / 255)
    seen = {tuple(sorted(s["lift"].items())) for s, _ in observed}
    assert len(seen) > 1  # the lamps changed during the run
    assert sent_rows[-1]["lift"]["pressure2_kpa"] == pytest.approx(p2 / 1e3)
    assert "pressure2_kpa" not in sent_rows[-1]["extend"]
    assert sent_rows[-1]["lift"]["valve_text"] == hud.valve_text(states["lift"])
