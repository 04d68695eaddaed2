"""Camera framing shared by the offscreen renderer and the meshcat viewer: presets and a frustum fit.

Directions follow MuJoCo's free camera: the camera looks along
``(cos(el) cos(az), cos(el) sin(az), sin(el))`` in the world frame (z up), so azimuth 0 looks along
+x and a negative elevation looks down. :func:`fit_view` places the camera on that line through
the centre of a point set at the least distance where every point lies inside the view frustum.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from pneumarm.errors import ParameterError

__all__ = ["CAMERA_PRESETS", "CameraView", "fit_view", "resolve_view", "view_direction"]

_CENTRING_ROUNDS = 3

CAMERA_PRESETS: Mapping[str, tuple[float, float]] = {
    "default": (-30.0, -25.0),
    "front": (90.0, -12.0),
    "back": (-90.0, -12.0),
    "side": (0.0, -12.0),
    "top": (90.0, -89.0),
}
"""(azimuth, elevation) in [deg] per preset name. "front" looks along +y (from the -y side),
"side" along +x (from the -x side), "top" straight down; "default" is a three-quarter view from
above, from the side opposite the mm2_arm's table (the arm in front of its workspace)."""


@dataclass(frozen=True, kw_only=True)
class CameraView:
    """A view direction and, optionally, a fixed distance.

    Attributes:
        azimuth: Azimuth in [deg] (0 looks along +x).
        elevation: Elevation in [deg], in [-89.9, 89.9] (negative looks down).
        distance: Distance from the centre of the framed points in [m]; None: fitted.
    """

    azimuth: float
    elevation: float
    distance: float | None = None

    def __post_init__(self) -> None:
        if not math.isfinite(self.azimuth):
            raise ParameterError(f"CameraView.azimuth = {self.azimuth!r} deg: must be finite")
        if not (math.isfinite(self.elevation) and -89.9 <= self.elevation <= 89.9):
            raise ParameterError(f"CameraView.elevation = {self.elevation!r} deg: must be in [-89.9, 89.9]")
        if self.distance is not None and not (math.isfinite(self.distance) and self.distance > 0.0):
            raise ParameterError(f"CameraView.distance = {self.distance!r} m: must be finite and > 0")


def resolve_view(preset: str | None = None, *, azimuth: float | None = None, elevation: float | None = None,
                 distance: float | None = None) -> CameraView:
    """A :class:`CameraView` from a preset name with optional overrides.

    Raises:
        ParameterError: for an unknown preset (the message lists them) or a bad angle or distance.
    """
    name = "default" if preset is None else preset
    if name not in CAMERA_PRESETS:
        raise ParameterError(f"camera = {preset!r}: must be one of {sorted(CAMERA_PRESETS)}")
    base_azimuth, base_elevation = CAMERA_PRESETS[name]
    return CameraView(azimuth=base_azimuth if azimuth is None else float(azimuth),
                      elevation=base_elevation if elevation is None else float(elevation),
                      distance=None if distance is None else float(distance))


def view_direction(azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """Unit vector the camera looks along (world frame, z up)."""
    azimuth, elevation = math.radians(azimuth_deg), math.radians(elevation_deg)
    return np.array([math.cos(elevation) * math.cos(azimuth), math.cos(elevation) * math.sin(azimuth),
                     math.sin(elevation)])


def fit_view(points: np.ndarray, azimuth_deg: float, elevation_deg: float, fov_deg: float, *,
             aspect: float = 4.0 / 3.0, margin: float = 0.9) -> tuple[np.ndarray, float]:
    """Look-at point and least camera distance that show every point of ``points``.

    The camera looks along :func:`view_direction`; a point at offset (x right, y up, z along the
    view) from the look-at point is in view when ``|y| <= margin tan(fov/2) (d + z)`` and
    ``|x| <= aspect`` times that, which gives the distance ``d`` in closed form. The look-at point
    starts at the centre of the points' bounding box and is moved (a few rounds) so that the
    points' image is centred in the frame.

    Args:
        points: World points in [m], shape (N, 3), N >= 1.
        azimuth_deg: View azimuth in [deg].
        elevation_deg: View elevation in [deg].
        fov_deg: Vertical field of view in [deg], in (0, 180).
        aspect: Width over height of the image.
        margin: Share of the half field of view the points may fill, in (0, 1].

    Returns:
        ``(lookat, distance)``: the centre in [m], shape (3,), and the distance in [m].
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise ParameterError(f"points: shape {points.shape} must be (N, 3) with N >= 1")
    if not 0.0 < fov_deg < 180.0:
        raise ParameterError(f"fov_deg = {fov_deg!r}: must be in (0, 180)")
    if not (aspect > 0.0 and 0.0 < margin <= 1.0):
        raise ParameterError(f"aspect = {aspect!r}, margin = {margin!r}: must be > 0 and in (0, 1]")
    forward = view_direction(azimuth_deg, elevation_deg)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    tan_v = margin * math.tan(math.radians(fov_deg) / 2.0)
    tan_h = tan_v * aspect
    centre = (points.min(axis=0) + points.max(axis=0)) / 2.0
    for _ in range(_CENTRING_ROUNDS):
        offsets = points - centre
        x, y, z = offsets @ right, offsets @ up, offsets @ forward
        distance = float(np.max(np.maximum(np.abs(y) / tan_v, np.abs(x) / tan_h) - z))
        # Never inside the points: at least a little in front of the nearest one.
        distance = max(distance, float(np.max(-z)) + 1e-3)
        # Perspective makes near parts look larger: move the look-at point so that the image of
        # the points is centred, then fit the distance again.
        u, w = x / (distance + z), y / (distance + z)
        shift = (u.max() + u.min()) / 2.0 * right + (w.max() + w.min()) / 2.0 * up
        centre = centre + distance * shift
    offsets = points - centre
    x, y, z = offsets @ right, offsets @ up, offsets @ forward
    distance = float(np.max(np.maximum(np.abs(y) / tan_v, np.abs(x) / tan_h) - z))
    return centre, max(distance, float(np.max(-z)) + 1e-3)
