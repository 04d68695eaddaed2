"""Offscreen pictures of a MuJoCo model: PNG stills and MP4 videos, with no display.

MuJoCo picks its OpenGL backend from ``MUJOCO_GL`` once, when ``mujoco`` is first imported, and
picks GLFW (which needs a display) when the variable is unset. So that pictures work on a headless
machine whatever imported ``mujoco`` first, this module sets ``MUJOCO_GL=egl`` if it is unset and
renders through its own :class:`OffscreenRenderer` (MuJoCo's ``MjrContext`` in the backend named by
``MUJOCO_GL``: ``egl``, ``osmesa`` or ``glfw``) rather than ``mujoco.Renderer``, whose context class
was fixed at that first import. Viewer and plotting code stay outside the simulation core: nothing
in the core imports this module.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

if not os.environ.get("MUJOCO_GL"):
    os.environ["MUJOCO_GL"] = "egl"

import imageio.v3 as iio  # noqa: E402 - MUJOCO_GL must be set before mujoco is imported
import imageio_ffmpeg  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from pneumarm.adapters.framing import CAMERA_PRESETS, CameraView, fit_view, resolve_view  # noqa: E402
from pneumarm.errors import ParameterError  # noqa: E402

__all__ = ["CAMERA_PRESETS", "DEFAULT_CAMERA_AZIMUTH", "DEFAULT_CAMERA_DISTANCE", "DEFAULT_CAMERA_ELEVATION",
           "CameraView", "OffscreenRenderer", "RenderError", "default_camera", "parse_size", "render_still",
           "render_video", "resolve_view", "scene_points", "video_frame_indices"]

DEFAULT_CAMERA_DISTANCE = 0.3
"""Least distance of the default free camera from the centre of what it frames in [m]."""
DEFAULT_CAMERA_AZIMUTH = CAMERA_PRESETS["default"][0]
"""Azimuth of the default free camera in [deg] (MuJoCo's convention: 0 looks along +x)."""
DEFAULT_CAMERA_ELEVATION = CAMERA_PRESETS["default"][1]
"""Elevation of the default free camera in [deg] (negative: looking down)."""
FRAME_MARGIN = 0.88
"""Share of the half field of view the framed geometry may fill (a small border stays free)."""

_BACKENDS = ("egl", "osmesa", "glfw")


class RenderError(RuntimeError):
    """No offscreen OpenGL context could be made (missing libraries or an unusable backend)."""


def _gl_context_class() -> Any:
    backend = os.environ.get("MUJOCO_GL", "egl").lower().strip() or "egl"
    if backend not in _BACKENDS:
        raise RenderError(f"MUJOCO_GL = {backend!r}: offscreen rendering needs one of {list(_BACKENDS)}")
    try:
        if backend == "egl":
            from mujoco.egl import GLContext
        elif backend == "osmesa":
            from mujoco.osmesa import GLContext
        else:
            from mujoco.glfw import GLContext
    except Exception as error:  # ImportError, OSError (library not found), AttributeError (symbol)
        raise RenderError(_hint(backend, error)) from error
    return GLContext


def _hint(backend: str, error: BaseException) -> str:
    return (f"cannot create an offscreen OpenGL context with MUJOCO_GL={backend!r}: "
            f"{type(error).__name__}: {error}. On Debian/Ubuntu install libegl1, libegl-mesa0 and "
            "libgl1-mesa-dri for MUJOCO_GL=egl, or libosmesa6 for MUJOCO_GL=osmesa, and set MUJOCO_GL "
            "before Python starts if another library loaded PyOpenGL for a different platform.")


class OffscreenRenderer:
    """Renders RGB images of a model into an offscreen framebuffer.

    Args:
        model: The compiled model.
        width: Image width in [px].
        height: Image height in [px].
        samples: Multisampling (anti-aliasing) samples per pixel, 0 for none; None: the model's
            ``visual/quality/offsamples``. In software OpenGL 4 samples cost about 3x the time of 0.

    Raises:
        RenderError: if no OpenGL context can be created.
    """

    def __init__(self, model: mujoco.MjModel, width: int = 640, height: int = 480, *,
                 samples: int | None = None) -> None:
        if samples is not None and not (isinstance(samples, int | np.integer) and 0 <= samples <= 16):
            raise ParameterError(f"OffscreenRenderer.samples = {samples!r}: must be an integer in [0, 16] or None")
        for name, value in (("width", width), ("height", height)):
            if not (isinstance(value, int | np.integer) and value > 0):
                raise ParameterError(f"OffscreenRenderer.{name} = {value!r} px: must be a positive integer")
        self.model = model
        self.width, self.height = int(width), int(height)
        self._gl: Any = None
        self._context: mujoco.MjrContext | None = None
        context_class = _gl_context_class()
        try:
            self._gl = context_class(self.width, self.height)
            self._gl.make_current()
            # The framebuffer is sized from the model when the context is made: grow it if needed.
            visual, quality = model.vis.global_, model.vis.quality
            saved = (visual.offwidth, visual.offheight, quality.offsamples)
            visual.offwidth, visual.offheight = max(saved[0], self.width), max(saved[1], self.height)
            if samples is not None:
                quality.offsamples = int(samples)
            try:
                self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
            finally:
                visual.offwidth, visual.offheight, quality.offsamples = saved
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._context)
        except RenderError:
            self.close()
            raise
        except Exception as error:
            self.close()
            raise RenderError(_hint(os.environ.get("MUJOCO_GL", "egl"), error)) from error
        self._scene = mujoco.MjvScene(model, maxgeom=10000)
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)

    def render(self, data: mujoco.MjData, camera: mujoco.MjvCamera,
               scene_option: mujoco.MjvOption | None = None, *, shadows: bool = True,
               reflections: bool = True) -> np.ndarray:
        """An RGB image (height, width, 3) of ``data`` (its kinematics already computed), uint8.

        Args:
            data: The state to draw.
            camera: The view.
            scene_option: Visualisation options (visible geom groups, ...); default MuJoCo's.
            shadows: Draw shadows (about 2/3 of the time of a frame in software OpenGL).
            reflections: Draw reflections in reflective materials (the floor): the scene is drawn
                once more for them.
        """
        if self._context is None:
            raise RenderError("the renderer is closed")
        self._gl.make_current()
        option = mujoco.MjvOption() if scene_option is None else scene_option
        mujoco.mjv_updateScene(self.model, data, option, None, camera, mujoco.mjtCatBit.mjCAT_ALL.value,
                               self._scene)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = bool(shadows)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = bool(reflections)
        mujoco.mjr_render(self._rect, self._scene, self._context)
        pixels = np.empty((self.height, self.width, 3), dtype=np.uint8)
        mujoco.mjr_readPixels(pixels, None, self._rect, self._context)
        return np.flipud(pixels).copy()

    def close(self) -> None:
        """Free the OpenGL resources (idempotent)."""
        if self._context is not None and self._gl is not None:
            self._gl.make_current()
            self._context.free()
        self._context = None
        if self._gl is not None:
            self._gl.free()
        self._gl = None

    def __enter__(self) -> OffscreenRenderer:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001 - nothing can be reported from a finaliser
            pass


def _framed_geoms(model: mujoco.MjModel) -> list[int]:
    """Visible geoms (groups 0-2, not transparent) other than planes: the arm and the furniture."""
    plane = int(mujoco.mjtGeom.mjGEOM_PLANE)
    return [g for g in range(model.ngeom)
            if int(model.geom_type[g]) != plane and model.geom_group[g] <= 2 and model.geom_rgba[g][3] > 0.0]


def scene_points(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """Corners of the bounding boxes of the framed geoms in the world at ``data`` [m], shape (N, 3).

    ``data`` must have its kinematics computed. The boxes are MuJoCo's ``geom_aabb`` (in each
    geom's frame), so a long thin geom (a mast) counts by its ends, not by a bounding sphere.
    """
    geoms = _framed_geoms(model)
    if not geoms:
        return np.zeros((0, 3))
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)
    aabb = np.asarray(model.geom_aabb[geoms], dtype=np.float64)
    local = aabb[:, None, :3] + signs[None, :, :] * aabb[:, None, 3:]  # (G, 8, 3)
    rotation = np.asarray(data.geom_xmat[geoms], dtype=np.float64).reshape(-1, 3, 3)
    world = np.einsum("gij,gkj->gki", rotation, local) + np.asarray(data.geom_xpos[geoms])[:, None, :]
    return world.reshape(-1, 3)


def default_camera(model: mujoco.MjModel, data: mujoco.MjData, view: CameraView | None = None, *,
                   aspect: float = 4.0 / 3.0, points: np.ndarray | None = None) -> mujoco.MjvCamera:
    """A free camera that frames the arm and the scene's furniture, computed from the model's extent.

    The camera looks along ``view`` (default: the ``"default"`` preset) at the centre of the
    bounding box of ``points`` (default: :func:`scene_points` at ``data``), from the least
    distance at which all of them are in view (:func:`pneumarm.adapters.framing.fit_view` with the model's
    vertical field of view), unless ``view.distance`` fixes it.

    Args:
        model: The compiled model.
        data: The state (kinematics computed).
        view: Direction and optional distance.
        aspect: Image width over height.
        points: World points in [m], shape (N, 3), that must be in view (e.g. over a video).
    """
    view = resolve_view() if view is None else view
    camera = mujoco.MjvCamera()
    mujoco.mjv_defaultFreeCamera(model, camera)
    points = scene_points(model, data) if points is None else np.asarray(points, dtype=np.float64)
    if len(points):
        lookat, distance = fit_view(points, view.azimuth, view.elevation, float(model.vis.global_.fovy),
                                    aspect=aspect, margin=FRAME_MARGIN)
        camera.lookat[:] = lookat
        camera.distance = max(DEFAULT_CAMERA_DISTANCE, distance)
    if view.distance is not None:
        camera.distance = view.distance
    camera.azimuth = view.azimuth
    camera.elevation = view.elevation
    return camera


Camera = str | int | CameraView | mujoco.MjvCamera | None
"""A view: a camera name or id of the model, a preset name (:data:`CAMERA_PRESETS`), a
:class:`CameraView`, an ``MjvCamera``, or None (the model's first camera, else the default view)."""


def _camera(model: mujoco.MjModel, data: mujoco.MjData, camera: Camera, aspect: float,
            points: np.ndarray | None = None) -> mujoco.MjvCamera:
    if isinstance(camera, mujoco.MjvCamera):
        return camera
    if isinstance(camera, CameraView):
        return default_camera(model, data, camera, aspect=aspect, points=points)
    if camera is None:
        if model.ncam == 0:
            return default_camera(model, data, aspect=aspect, points=points)
        camera = 0
    if isinstance(camera, str):
        index = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if index < 0 and camera in CAMERA_PRESETS:
            return default_camera(model, data, resolve_view(camera), aspect=aspect, points=points)
        if index < 0:
            names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]
            raise ParameterError(f"camera = {camera!r}: must be one of the model's cameras {names}, a preset "
                                 f"{sorted(CAMERA_PRESETS)}, or None (free camera)")
        camera = index
    if not 0 <= int(camera) < model.ncam:
        raise ParameterError(f"camera = {camera!r}: must be a camera id in [0, {model.ncam})")
    fixed = mujoco.MjvCamera()
    fixed.type = mujoco.mjtCamera.mjCAMERA_FIXED
    fixed.fixedcamid = int(camera)
    return fixed


def parse_size(text: str) -> tuple[int, int]:
    """``"WIDTHxHEIGHT"`` in [px] as a pair of positive integers.

    Raises:
        ParameterError: if the text is not of that form.
    """
    width, sep, height = str(text).lower().partition("x")
    if not (sep and width.isdigit() and height.isdigit() and int(width) > 0 and int(height) > 0):
        raise ParameterError(f"size = {text!r}: must be WIDTHxHEIGHT in pixels, e.g. 1280x720")
    return int(width), int(height)


def _posed_data(model: mujoco.MjModel, qpos: np.ndarray, data: mujoco.MjData | None = None) -> mujoco.MjData:
    """``data`` (or new data) at ``qpos`` with positions, cameras and lights computed.

    Only position stages run (not ``mj_forward``): actuator callbacks are never called.
    """
    data = mujoco.MjData(model) if data is None else data
    vector = np.asarray(qpos, dtype=np.float64)
    if vector.shape != (model.nq,):
        raise ParameterError(f"qpos: shape {vector.shape} must be ({model.nq},), the model's nq")
    data.qpos[:] = vector
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    mujoco.mj_camlight(model, data)
    return data


def render_still(model: mujoco.MjModel, data_or_qpos: mujoco.MjData | np.ndarray | Sequence[float],
                 path: str | Path, width: int = 640, height: int = 480, camera: Camera = None, *,
                 scene_option: mujoco.MjvOption | None = None, shadows: bool = True, reflections: bool = True,
                 samples: int | None = None) -> Path:
    """Write a PNG of the model in one configuration.

    Args:
        model: The compiled model.
        data_or_qpos: An ``MjData`` whose kinematics are computed (e.g. after ``mj_step``), or a
            full ``qpos`` vector.
        path: The PNG file to write.
        width: Image width in [px].
        height: Image height in [px].
        camera: A camera name or id of the model, a preset name (:data:`CAMERA_PRESETS`), a
            :class:`CameraView` (preset direction with overrides: :func:`resolve_view`), an
            ``MjvCamera``, or None: the model's first camera, else :func:`default_camera`.
        scene_option: Visualisation options (e.g. visible geom groups).
        shadows: Draw shadows.
        reflections: Draw reflections (the floor).
        samples: Anti-aliasing samples per pixel (None: the model's).

    Returns:
        The path written.
    """
    if isinstance(data_or_qpos, mujoco.MjData):
        data = data_or_qpos
    else:
        data = _posed_data(model, np.asarray(data_or_qpos))
    with OffscreenRenderer(model, width, height, samples=samples) as renderer:
        view = _camera(model, data, camera, aspect=width / height)
        image = renderer.render(data, view, scene_option, shadows=shadows, reflections=reflections)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(path, image, extension=".png")
    return path


def video_frame_indices(times: np.ndarray, fps: float) -> np.ndarray:
    """Sample shown in each video frame: the last at or before ``times[0] + k / fps``.

    A video of ``round(duration * fps)`` frames (at least one) lasts the run's duration.
    """
    if not fps > 0.0:
        raise ParameterError(f"fps = {fps!r}: must be > 0")
    times = np.asarray(times, dtype=np.float64)
    if times.ndim != 1 or len(times) == 0:
        raise ParameterError(f"times: shape {times.shape} must be (N,) with N >= 1")
    if np.any(np.diff(times) < 0.0):
        raise ParameterError("times: must not decrease")
    count = max(1, round(float(times[-1] - times[0]) * fps))
    frame_times = times[0] + np.arange(count) / fps
    # Half a microsecond of slack: a frame time equal to a sample time, up to rounding, shows it.
    indices = np.searchsorted(times, frame_times + 5e-7, side="right") - 1
    return np.clip(indices, 0, len(times) - 1)


VIDEO_SAMPLES = 0
"""Default anti-aliasing samples of video frames: none (4 samples triple a frame's time in software)."""
_FRAMING_FRAMES = 40  # frames of a video whose poses the default camera keeps in view


def render_video(model: mujoco.MjModel, times: np.ndarray | Sequence[float], qpos_frames: np.ndarray,
                 path: str | Path, fps: float = 30, width: int = 640, height: int = 480, camera: Camera = None, *,
                 scene_option: mujoco.MjvOption | None = None, shadows: bool = False, reflections: bool = False,
                 samples: int | None = VIDEO_SAMPLES, preset: str = "veryfast") -> Path:
    """Write an H.264 MP4 of a trajectory, ``round(duration * fps)`` frames long.

    Args:
        model: The compiled model.
        times: Sample times in [s], shape (N,), not decreasing.
        qpos_frames: Full ``qpos`` per sample, shape (N, nq); subsampled to ``fps``.
        path: The MP4 file to write.
        fps: Frame rate in [1/s].
        width: Image width in [px] (even: H.264 with 4:2:0 chroma).
        height: Image height in [px] (even).
        camera: As for :func:`render_still`; a free camera (the default, or a preset) keeps the
            arm in view over the whole video (its poses at up to 40 frames spread over it).
        scene_option: Visualisation options (e.g. visible geom groups).
        shadows: Draw shadows. Off by default, as are reflections and anti-aliasing: in software
            OpenGL (no GPU) they multiply a frame's time (``scripts/bench_render.py`` measures it).
        reflections: Draw reflections (the floor).
        samples: Anti-aliasing samples per pixel (None: the model's ``offsamples``).
        preset: The x264 speed preset (``ultrafast`` ... ``veryslow``).

    Returns:
        The path written.
    """
    qpos_frames = np.asarray(qpos_frames, dtype=np.float64)
    indices = video_frame_indices(np.asarray(times), fps)
    if qpos_frames.ndim != 2 or qpos_frames.shape != (len(np.asarray(times)), model.nq):
        raise ParameterError(f"qpos_frames: shape {qpos_frames.shape} must be (len(times), nq) = "
                             f"({len(np.asarray(times))}, {model.nq})")
    for name, value in (("width", width), ("height", height)):
        if value % 2:
            raise ParameterError(f"{name} = {value!r} px: must be even for an H.264 video")
    if not math.isfinite(fps):
        raise ParameterError(f"fps = {fps!r}: must be finite")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = mujoco.MjData(model)
    framed = indices[np.unique(np.linspace(0, len(indices) - 1, min(len(indices), _FRAMING_FRAMES)).astype(int))]
    points = np.concatenate([scene_points(model, _posed_data(model, qpos_frames[i], data)) for i in framed])
    _posed_data(model, qpos_frames[indices[0]], data)
    view = _camera(model, data, camera, aspect=width / height, points=points)
    writer = imageio_ffmpeg.write_frames(str(path), (width, height), fps=fps, codec="libx264",
                                         pix_fmt_out="yuv420p", macro_block_size=2,
                                         ffmpeg_log_level="error", output_params=["-preset", preset])
    writer.send(None)
    try:
        with OffscreenRenderer(model, width, height, samples=samples) as renderer:
            for index in indices:
                _posed_data(model, qpos_frames[index], data)
                frame = renderer.render(data, view, scene_option, shadows=shadows, reflections=reflections)
                writer.send(np.ascontiguousarray(frame))
    finally:
        writer.close()
    return path
