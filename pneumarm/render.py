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

from pneumarm.errors import ParameterError  # noqa: E402

__all__ = ["DEFAULT_CAMERA_AZIMUTH", "DEFAULT_CAMERA_DISTANCE", "DEFAULT_CAMERA_ELEVATION",
           "OffscreenRenderer", "RenderError", "default_camera", "render_still", "render_video",
           "video_frame_indices"]

DEFAULT_CAMERA_DISTANCE = 1.2
"""Least distance of the default free camera from the arm's centre in [m]."""
DEFAULT_CAMERA_AZIMUTH = 70.0
"""Azimuth of the default free camera in [deg] (MuJoCo's convention: 0 looks along +x)."""
DEFAULT_CAMERA_ELEVATION = -20.0
"""Elevation of the default free camera in [deg] (negative: looking down)."""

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

    Raises:
        RenderError: if no OpenGL context can be created.
    """

    def __init__(self, model: mujoco.MjModel, width: int = 640, height: int = 480) -> None:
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
            visual = model.vis.global_
            saved = (visual.offwidth, visual.offheight)
            visual.offwidth, visual.offheight = max(saved[0], self.width), max(saved[1], self.height)
            try:
                self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
            finally:
                visual.offwidth, visual.offheight = saved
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
               scene_option: mujoco.MjvOption | None = None, *, shadows: bool = True) -> np.ndarray:
        """An RGB image (height, width, 3) of ``data`` (its kinematics already computed), uint8.

        Args:
            data: The state to draw.
            camera: The view.
            scene_option: Visualisation options (visible geom groups, ...); default MuJoCo's.
            shadows: Draw shadows (about 2/3 of the time of a frame in software OpenGL).
        """
        if self._context is None:
            raise RenderError("the renderer is closed")
        self._gl.make_current()
        option = mujoco.MjvOption() if scene_option is None else scene_option
        mujoco.mjv_updateScene(self.model, data, option, None, camera, mujoco.mjtCatBit.mjCAT_ALL.value,
                               self._scene)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = bool(shadows)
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


def _arm_geoms(model: mujoco.MjModel) -> list[int]:
    """Visible geoms of the kinematic trees that hold a hinge or slide joint (the arm, not the furniture)."""
    moving = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    roots = {int(model.body_rootid[model.jnt_bodyid[j]]) for j in range(model.njnt)
             if int(model.jnt_type[j]) in moving}
    return [g for g in range(model.ngeom)
            if int(model.body_rootid[model.geom_bodyid[g]]) in roots and model.geom_group[g] <= 2
            and model.geom_rgba[g][3] > 0.0]


def default_camera(model: mujoco.MjModel, data: mujoco.MjData) -> mujoco.MjvCamera:
    """A free camera that frames the arm, for models without a camera of their own.

    It looks at the centre of the bounding box of the arm's geoms (all geoms but planes if no
    body has a hinge or slide joint) from azimuth ``DEFAULT_CAMERA_AZIMUTH`` and elevation
    ``DEFAULT_CAMERA_ELEVATION``, at ``DEFAULT_CAMERA_DISTANCE`` or, for an arm too large for
    that, at the distance where the arm's bounding sphere fills the vertical field of view.
    """
    camera = mujoco.MjvCamera()
    mujoco.mjv_defaultFreeCamera(model, camera)
    geoms = _arm_geoms(model) or [g for g in range(model.ngeom)
                                  if int(model.geom_type[g]) != int(mujoco.mjtGeom.mjGEOM_PLANE)]
    camera.distance = DEFAULT_CAMERA_DISTANCE
    if geoms:
        radius = model.geom_rbound[geoms][:, None]
        centres = data.geom_xpos[geoms]
        lookat = ((centres - radius).min(axis=0) + (centres + radius).max(axis=0)) / 2.0
        camera.lookat[:] = lookat
        extent = float(np.max(np.linalg.norm(centres - lookat, axis=1) + radius[:, 0]))
        half_fov = math.radians(float(model.vis.global_.fovy)) / 2.0
        camera.distance = max(DEFAULT_CAMERA_DISTANCE, extent / math.sin(half_fov))
    camera.azimuth = DEFAULT_CAMERA_AZIMUTH
    camera.elevation = DEFAULT_CAMERA_ELEVATION
    return camera


def _camera(model: mujoco.MjModel, data: mujoco.MjData,
            camera: str | int | mujoco.MjvCamera | None) -> mujoco.MjvCamera:
    if isinstance(camera, mujoco.MjvCamera):
        return camera
    if camera is None:
        if model.ncam == 0:
            return default_camera(model, data)
        camera = 0
    if isinstance(camera, str):
        index = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if index < 0:
            names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]
            raise ParameterError(f"camera = {camera!r}: must be one of {names} or None (free camera)")
        camera = index
    if not 0 <= int(camera) < model.ncam:
        raise ParameterError(f"camera = {camera!r}: must be a camera id in [0, {model.ncam})")
    fixed = mujoco.MjvCamera()
    fixed.type = mujoco.mjtCamera.mjCAMERA_FIXED
    fixed.fixedcamid = int(camera)
    return fixed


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
                 path: str | Path, width: int = 640, height: int = 480,
                 camera: str | int | mujoco.MjvCamera | None = None, *,
                 scene_option: mujoco.MjvOption | None = None, shadows: bool = True) -> Path:
    """Write a PNG of the model in one configuration.

    Args:
        model: The compiled model.
        data_or_qpos: An ``MjData`` whose kinematics are computed (e.g. after ``mj_step``), or a
            full ``qpos`` vector.
        path: The PNG file to write.
        width: Image width in [px].
        height: Image height in [px].
        camera: A camera name or id of the model, an ``MjvCamera``, or None: the model's first
            camera, else :func:`default_camera`.
        scene_option: Visualisation options (e.g. visible geom groups).
        shadows: Draw shadows.

    Returns:
        The path written.
    """
    if isinstance(data_or_qpos, mujoco.MjData):
        data = data_or_qpos
    else:
        data = _posed_data(model, np.asarray(data_or_qpos))
    with OffscreenRenderer(model, width, height) as renderer:
        image = renderer.render(data, _camera(model, data, camera), scene_option, shadows=shadows)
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


def render_video(model: mujoco.MjModel, times: np.ndarray | Sequence[float], qpos_frames: np.ndarray,
                 path: str | Path, fps: float = 30, width: int = 640, height: int = 480,
                 camera: str | int | mujoco.MjvCamera | None = None, *,
                 scene_option: mujoco.MjvOption | None = None, shadows: bool = False) -> Path:
    """Write an H.264 MP4 of a trajectory, ``round(duration * fps)`` frames long.

    Args:
        model: The compiled model.
        times: Sample times in [s], shape (N,), not decreasing.
        qpos_frames: Full ``qpos`` per sample, shape (N, nq); subsampled to ``fps``.
        path: The MP4 file to write.
        fps: Frame rate in [1/s].
        width: Image width in [px] (even: H.264 with 4:2:0 chroma).
        height: Image height in [px] (even).
        camera: As for :func:`render_still`; the default free camera is aimed at the first frame.
        scene_option: Visualisation options (e.g. visible geom groups).
        shadows: Draw shadows. Off by default: in software OpenGL (no GPU) a 640x480 frame of
            the mm2_arm scene takes about 0.2 s with shadows and 0.08 s without.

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
    data = _posed_data(model, qpos_frames[indices[0]])
    view = _camera(model, data, camera)
    writer = imageio_ffmpeg.write_frames(str(path), (width, height), fps=fps, codec="libx264",
                                         pix_fmt_out="yuv420p", macro_block_size=2,
                                         ffmpeg_log_level="error")
    writer.send(None)
    try:
        with OffscreenRenderer(model, width, height) as renderer:
            for index in indices:
                _posed_data(model, qpos_frames[index], data)
                writer.send(np.ascontiguousarray(renderer.render(data, view, scene_option, shadows=shadows)))
    finally:
        writer.close()
    return path
