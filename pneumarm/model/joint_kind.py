"""Joint kinds: prismatic ("slide", positions in m) and revolute ("hinge", in rad), and their display.

:class:`JointKind` is a ``str`` enum, so ``JointKind.SLIDE == "slide"``: the values are the
words of the MJCF, the motion format and the run files, and code that compares with the text
keeps working. Displays (tables, plots, the viewer's readout) show slides in mm and hinges in
degrees; :func:`display_unit` gives that scale and unit, from the kind or from an SI unit.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from pneumarm import _validate as v
from pneumarm.errors import ParameterError

__all__ = ["JointKind", "JointSpec", "display_unit", "format_position"]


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
        import mujoco  # here: the motion format uses the kinds without loading MuJoCo

        if joint_type == int(mujoco.mjtJoint.mjJNT_SLIDE):
            return cls.SLIDE
        if joint_type == int(mujoco.mjtJoint.mjJNT_HINGE):
            return cls.HINGE
        raise ParameterError(f"{where}: type = {joint_type}: must be a slide or hinge joint")

    @classmethod
    def of_urdf(cls, joint_type: str, where: str = "joint") -> JointKind:
        """The kind of a moving URDF joint (``prismatic``; ``revolute`` or ``continuous``).

        Raises:
            ParameterError: for any other type (``where`` names the joint).
        """
        if joint_type == "prismatic":
            return cls.SLIDE
        if joint_type in ("revolute", "continuous"):
            return cls.HINGE
        raise ParameterError(f"{where}: type = {joint_type!r}: must be a prismatic, revolute or continuous joint")

    @property
    def si_unit(self) -> str:
        """SI unit of a position: "m" or "rad"."""
        return "m" if self is JointKind.SLIDE else "rad"


def display_unit(kind_or_unit: str) -> tuple[float, str]:
    """(scale, unit) that shows a position given in SI: (1e3, "mm") for slides, (180/pi, "deg") for hinges.

    Args:
        kind_or_unit: A joint kind (:class:`JointKind` or its text, "slide" or "hinge") or the SI
            unit of the value ("m", "rad", as the run summary's ``unit`` entries give it).
    """
    if kind_or_unit in (JointKind.SLIDE, JointKind.SLIDE.si_unit):
        return 1e3, "mm"
    if kind_or_unit in (JointKind.HINGE, JointKind.HINGE.si_unit):
        return 180.0 / math.pi, "deg"
    raise ParameterError(f"joint kind = {kind_or_unit!r}: must be 'slide' or 'hinge' (or the unit 'm' or 'rad')")


def format_position(value: float, kind_or_unit: str, digits: int = 3) -> str:
    """A position, error or tolerance given in SI ([m] or [rad]) as display text: ``"0.500 mm"``, ``"0.200 deg"``.

    Args:
        value: The value in [m] or [rad].
        kind_or_unit: As for :func:`display_unit`.
        digits: Digits after the decimal point.
    """
    scale, unit = display_unit(kind_or_unit)
    return f"{value * scale:.{digits}f} {unit}"


@dataclass(frozen=True, kw_only=True)
class JointSpec:
    """One position-controlled joint a motion may name, as the caller's model defines it.

    Attributes:
        name: MJCF joint name.
        kind: :class:`~pneumarm.model.joint_kind.JointKind` (or its text ``"slide"``, ``"hinge"``):
            prismatic, positions in [m], or revolute, in [rad].
        lower: Lower position limit in [m] or [rad]; ``-inf`` for an unlimited joint.
        upper: Upper position limit in [m] or [rad], > ``lower``; ``inf`` for an unlimited joint.
    """

    name: str
    kind: JointKind
    lower: float
    upper: float

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ParameterError(f"JointSpec.name = {self.name!r}: must be a non-empty joint name")
        owner = f"JointSpec[{self.name}]"
        object.__setattr__(self, "kind", JointKind(v.one_of(owner, "kind", self.kind, tuple(JointKind))))
        for name in ("lower", "upper"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value):
                raise ParameterError(f"{owner}.{name} = {value!r}: must be a real number (+-inf allowed)")
            object.__setattr__(self, name, float(value))
        if not self.lower < self.upper:
            raise ParameterError(f"{owner}.upper = {self.upper!r}: must be > lower ({self.lower:g})")

    @property
    def unit(self) -> str:
        """SI unit of the joint position: ``"m"`` or ``"rad"``."""
        return self.kind.si_unit
