"""Joint kinds: prismatic ("slide", positions in m) and revolute ("hinge", in rad), and their display.

:class:`JointKind` is a ``str`` enum, so ``JointKind.SLIDE == "slide"``: the values are the
words of the MJCF, the motion format and the run files, and code that compares with the text
keeps working. Displays (tables, plots, the viewer's readout) show slides in mm and hinges in
degrees; :func:`display_unit` gives that scale and unit, from the kind or from an SI unit.
"""

from __future__ import annotations

import enum
import math

import mujoco

from pneumarm.errors import ParameterError

__all__ = ["JointKind", "display_unit"]


class JointKind(enum.StrEnum):
    """The kind of a pneumatic joint."""

    SLIDE = "slide"
    """Prismatic: positions in [m], forces in [N]."""
    HINGE = "hinge"
    """Revolute: positions in [rad], torques in [N m]."""

    @classmethod
    def of_mujoco(cls, joint_type: int, where: str = "joint") -> JointKind:
        """The kind of a MuJoCo joint type (``mjJNT_SLIDE`` or ``mjJNT_HINGE``).

        Raises:
            ParameterError: for a free or ball joint (``where`` names it).
        """
        if joint_type == int(mujoco.mjtJoint.mjJNT_SLIDE):
            return cls.SLIDE
        if joint_type == int(mujoco.mjtJoint.mjJNT_HINGE):
            return cls.HINGE
        raise ParameterError(f"{where}: type = {joint_type}: must be a slide or hinge joint")

    @property
    def si_unit(self) -> str:
        """SI unit of a position: "m" or "rad"."""
        return "m" if self is JointKind.SLIDE else "rad"


def display_unit(kind_or_unit: str) -> tuple[float, str]:
    """(scale, unit) that shows a position given in SI: (1e3, "mm") for slides, (180/pi, "deg") for hinges.

    Args:
        kind_or_unit: A joint kind ("slide", "hinge"; "prismatic"/"revolute" as URDF says) or the
            SI unit of the value ("m", "rad").
    """
    if kind_or_unit in ("slide", "prismatic", "m"):
        return 1e3, "mm"
    if kind_or_unit in ("hinge", "revolute", "continuous", "rad"):
        return 180.0 / math.pi, "deg"
    raise ParameterError(f"joint kind = {kind_or_unit!r}: must be 'slide' or 'hinge' (or the unit 'm' or 'rad')")
