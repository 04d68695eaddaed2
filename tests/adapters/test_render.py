"""Offscreen pictures: a PNG in which the arm is visible, an MP4 of the promised length."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import imageio.v2 as imageio_v2
import imageio.v3 as iio
import mujoco
import numpy as np
import pytest

from pneumarm.adapters.framing import fit_view, view_direction
from pneumarm.adapters.render import (
    CAMERA_PRESETS,
    DEFAULT_CAMERA_DISTANCE,
    CameraView,
    OffscreenRenderer,
    RenderError,
    default_camera,
    parse_size,
    render_still,
    render_video,
    resolve_view,
    video_frame_indices,
)
from pneumarm.adapters.viewer._models import model_files
from pneumarm.errors import ParameterError

ARM_PIXEL_SHARE = 0.03  # the arm fills about a tenth of the default view; hiding it must change >= 3 %
ARM_GEOM_GROUP = 1  # mm2_arm.xml draws the arm with class "visual" geoms, group 1


@pytest.fixture(scope="module")
def scene_model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(model_files("mm2_arm").mjcf))


@pytest.fixture(scope="module")
def home(scene_model) -> np.ndarray:
    data = mujoco.MjData(scene_model)
    mujoco.mj_resetDataKeyframe(scene_model, data, scene_model.key("home").id)
    return data.qpos.copy()


def test_still_shows_the_arm(tmp_path, scene_model, home):
    path = render_still(scene_model, home, tmp_path / "still.png")
    image = iio.imread(path)
    assert image.shape == (480, 640, 3) and image.dtype == np.uint8
    without_arm = mujoco.MjvOption()
    without_arm.geomgroup[ARM_GEOM_GROUP] = 0
    background = iio.imread(render_still(scene_model, home, tmp_path / "background.png",
                                         scene_option=without_arm))
    changed = np.abs(image.astype(np.int32) - background.astype(np.int32)).sum(axis=2) > 60
    assert changed.mean() > ARM_PIXEL_SHARE
    # The arm's orange parts (turret flange, carriage, tooling plate: rgba 0.9 0.45 0.1) are in view.
    red, green, blue = (image[..., k].astype(np.int32) for k in range(3))
    orange = (red > 150) & (green > 0.35 * red) & (green < 0.7 * red) & (blue < 0.35 * red)
    assert (orange & changed).sum() > 500


def test_still_from_data_and_from_qpos_are_the_same(tmp_path, scene_model, home):
    data = mujoco.MjData(scene_model)
    data.qpos[:] = home
    mujoco.mj_forward(scene_model, data)
    from_data = iio.imread(render_still(scene_model, data, tmp_path / "a.png", 320, 240))
    from_qpos = iio.imread(render_still(scene_model, home, tmp_path / "b.png", 320, 240))
    assert from_data.shape == (240, 320, 3)
    assert np.abs(from_data.astype(np.int32) - from_qpos.astype(np.int32)).max() <= 2


def test_video_has_the_promised_number_of_frames(tmp_path, scene_model, home):
    times = np.arange(1001) / 1000.0  # 1 s sampled at 1 kHz
    qpos = np.tile(home, (len(times), 1))
    qpos[:, scene_model.joint("base_yaw").qposadr[0]] = 0.5 * np.sin(2.0 * np.pi * times)
    fps = 24
    path = render_video(scene_model, times, qpos, tmp_path / "run.mp4", fps=fps, width=320, height=240)
    promised = round((times[-1] - times[0]) * fps)
    reader = imageio_v2.get_reader(path)
    try:
        frames = [frame for frame in reader]
        assert reader.get_meta_data()["fps"] == pytest.approx(fps)
    finally:
        reader.close()
    assert len(frames) == promised == len(video_frame_indices(times, fps))
    assert frames[0].shape == (240, 320, 3)
    moved = np.abs(frames[0].astype(np.int32) - frames[len(frames) // 4].astype(np.int32))
    assert moved.max() > 50  # the turret turns


def test_video_frame_indices_cover_the_run():
    times = np.linspace(0.0, 2.0, 2001)
    indices = video_frame_indices(times, 30)
    assert len(indices) == 60 and indices[0] == 0
    np.testing.assert_allclose(times[indices], np.arange(60) / 30, atol=1e-3)
    assert len(video_frame_indices(np.array([0.0]), 30)) == 1
    with pytest.raises(ParameterError, match="decrease"):
        video_frame_indices(np.array([0.0, 1.0, 0.5]), 30)


def test_default_camera_frames_the_arm(scene_model, home):
    assert scene_model.ncam == 0
    data = mujoco.MjData(scene_model)
    data.qpos[:] = home
    mujoco.mj_kinematics(scene_model, data)
    camera = default_camera(scene_model, data)
    base = data.xpos[scene_model.body("base").id]
    table = data.xpos[scene_model.body("table").id]
    low, high = np.minimum(base, table) - 0.3, np.maximum(base, table) + 0.6
    assert np.all(camera.lookat >= low) and np.all(camera.lookat <= high)
    assert DEFAULT_CAMERA_DISTANCE <= camera.distance < 3.0
    assert (camera.azimuth, camera.elevation) == CAMERA_PRESETS["default"]


def arm_mask(scene_model, qpos, tmp_path, camera=None, size=(320, 240)) -> np.ndarray:
    """Pixels that change when the arm's visual geoms are hidden (no shadows or reflections of it)."""
    plain = {"samples": 0, "shadows": False, "reflections": False}
    shown = iio.imread(render_still(scene_model, qpos, tmp_path / "a.png", *size, camera, **plain))
    without_arm = mujoco.MjvOption()
    without_arm.geomgroup[ARM_GEOM_GROUP] = 0
    hidden = iio.imread(render_still(scene_model, qpos, tmp_path / "b.png", *size, camera,
                                     scene_option=without_arm, **plain))
    return np.abs(shown.astype(np.int32) - hidden.astype(np.int32)).sum(axis=2) > 60


@pytest.mark.parametrize("camera", [None, "front", "side", "top", "back"])
def test_the_still_frames_the_whole_arm(tmp_path, scene_model, home, camera):
    mask = arm_mask(scene_model, home, tmp_path, camera)
    rows, columns = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    assert mask.mean() > 0.02
    # The arm, top of the mast included, stays clear of every edge of the picture.
    assert rows[0] > 2 and rows[-1] < mask.shape[0] - 3, (rows[0], rows[-1])
    assert columns[0] > 2 and columns[-1] < mask.shape[1] - 3, (columns[0], columns[-1])


def test_camera_options_turn_the_view(tmp_path, scene_model, home):
    front = iio.imread(render_still(scene_model, home, tmp_path / "f.png", 160, 120, "front", samples=0))
    turned = resolve_view("front", azimuth=CAMERA_PRESETS["front"][0] + 90.0)
    side = iio.imread(render_still(scene_model, home, tmp_path / "s.png", 160, 120, turned, samples=0))
    assert np.abs(front.astype(np.int32) - side.astype(np.int32)).mean() > 10
    data = mujoco.MjData(scene_model)
    data.qpos[:] = home
    mujoco.mj_kinematics(scene_model, data)
    assert default_camera(scene_model, data, resolve_view(distance=4.0)).distance == 4.0
    with pytest.raises(ParameterError, match="must be one of .*'front'"):
        resolve_view("overhead")
    with pytest.raises(ParameterError, match="elevation"):
        CameraView(azimuth=0.0, elevation=90.0)
    with pytest.raises(ParameterError, match="distance"):
        resolve_view(distance=-1.0)
    assert parse_size("1280x720") == (1280, 720)
    for bad in ("1280", "0x10", "axb", "12x-3"):
        with pytest.raises(ParameterError, match="WIDTHxHEIGHT"):
            parse_size(bad)


def test_fit_view_puts_every_point_inside_the_frustum_and_is_tight():
    rng = np.random.default_rng(3)
    for _ in range(20):
        points = rng.normal(size=(50, 3)) * rng.uniform(0.1, 2.0, 3) + rng.uniform(-1, 1, 3)
        azimuth, elevation = rng.uniform(-180, 180), rng.uniform(-80, 80)
        fov, aspect, margin = rng.uniform(30, 90), rng.uniform(0.5, 2.0), rng.uniform(0.5, 1.0)
        lookat, distance = fit_view(points, azimuth, elevation, fov, aspect=aspect, margin=margin)
        forward = view_direction(azimuth, elevation)
        right = np.cross(forward, [0, 0, 1])
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        offsets = points - (lookat - distance * forward)  # from the camera
        depth = offsets @ forward
        assert np.all(depth > 0)
        u = np.abs(offsets @ right) / depth / (np.tan(np.radians(fov) / 2) * margin * aspect)
        v = np.abs(offsets @ up) / depth / (np.tan(np.radians(fov) / 2) * margin)
        worst = np.maximum(u, v)
        assert worst.max() <= 1 + 1e-9  # all in view
        assert worst.max() > 0.999  # and no farther than needed
    with pytest.raises(ParameterError, match="points"):
        fit_view(np.zeros((0, 3)), 0, 0, 45)


def test_bad_requests_are_reported(tmp_path, scene_model, home):
    with pytest.raises(ParameterError, match="must be one of"):
        render_still(scene_model, home, tmp_path / "x.png", camera="overhead")
    with pytest.raises(ParameterError, match="nq"):
        render_still(scene_model, home[:3], tmp_path / "x.png")
    with pytest.raises(ParameterError, match="even"):
        render_video(scene_model, [0.0, 1.0], np.tile(home, (2, 1)), tmp_path / "x.mp4", width=321)
    renderer = OffscreenRenderer(scene_model, 64, 48)
    renderer.close()
    renderer.close()
    with pytest.raises(RenderError, match="closed"):
        renderer.render(mujoco.MjData(scene_model), mujoco.MjvCamera())


def test_unusable_gl_backend_gives_a_clear_error():
    # PyOpenGL told to use OSMesa while MuJoCo is asked for EGL: the EGL context cannot load.
    program = textwrap.dedent("""
        import pneumarm.adapters.render
        import mujoco
        try:
            pneumarm.adapters.render.OffscreenRenderer(mujoco.MjModel.from_xml_string("<mujoco/>"), 32, 32)
        except pneumarm.adapters.render.RenderError as error:
            print("RenderError:", error)
    """)
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    env["PYOPENGL_PLATFORM"] = "osmesa"
    result = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True, env=env,
                            timeout=60)
    assert "RenderError: cannot create an offscreen OpenGL context with MUJOCO_GL='egl'" in result.stdout, (
        result.stdout + result.stderr)
    assert "libegl1" in result.stdout


def test_cli_picture_options(tmp_path, capsys):
    from pneumarm.cli import main

    out = tmp_path / "run"
    assert main(["run", "step_wrist_roll", "--out", str(out), "--still", "end.png", "--camera", "top",
                 "--elevation", "-80", "--size", "320x240"]) == 0
    assert iio.imread(out / "end.png").shape == (240, 320, 3)
    # Bad picture options are reported before the simulation runs (no results written; the
    # output folder itself is made and proven writable first, so it may exist, empty).
    for options in (["--camera", "overhead"], ["--size", "320"], ["--elevation", "95"]):
        bad = tmp_path / "bad"
        assert main(["run", "step_wrist_roll", "--out", str(bad), "--still", "x.png", *options]) == 2
        assert not bad.exists() or not any(bad.iterdir())
    assert "must be a preset" in capsys.readouterr().err
