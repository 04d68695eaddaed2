"""Scripted motions: a versioned TOML format, parsed and validated against a joint table.

A motion file is a list of steps (``move``, ``hold``, ``grip``, ``release``, ``fault``) written for one
model; ``docs/motion-format.md`` specifies the format completely. :func:`load_motion` reads a
file and :func:`parse_motion` an already parsed document. Both check every field against the
caller's :class:`JointSpec` table before any simulation and raise :class:`MotionError` with a
message that names the file, the step number (1-based) and the field. Everything they return is
in SI units: positions in [m] (slide joints) or [rad] (hinge joints), durations in [s], forces
in [N].

The module is pure: it never reads MuJoCo. The caller builds the joint table (from the
compiled model, typically) and names the gripper joint, which only ``grip`` and ``release``
steps command.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from pneumarm import _validate as v
from pneumarm.errors import ParameterError

__all__ = [
    "DEFAULT_TOLERANCE",
    "FAULTS",
    "FaultStep",
    "GripStep",
    "HoldStep",
    "JointSpec",
    "Motion",
    "MotionError",
    "MoveStep",
    "ReleaseStep",
    "Step",
    "load_motion",
    "check_motion",
    "grip",
    "hold",
    "move",
    "parse_motion",
    "release",
]

_FORMAT = "pneumarm-motion"
_VERSION = 1
_JOINT_KINDS = ("slide", "hinge")
_TOLERANCE_KEYS = ("tolerance_mm", "tolerance_deg", "tolerances")
_TOP_LEVEL_KEYS = ("format", "version", "model", "description", "step") + _TOLERANCE_KEYS + (
    "allow_contacts", "time_scaling")
_COMMON_STEP_KEYS = ("kind", "label", "duration_s", "duration_ms")
_STEP_KEYS = {
    "move": _COMMON_STEP_KEYS + ("targets",) + _TOLERANCE_KEYS,
    "hold": _COMMON_STEP_KEYS,
    "grip": _COMMON_STEP_KEYS + ("force_N",),
    "release": _COMMON_STEP_KEYS,
    "fault": _COMMON_STEP_KEYS + ("joint", "fault", "pressure_Pa", "sensor", "noise"),
}
FAULTS = ("supply_drop", "supply_restore", "valve_stuck_open", "valve_stuck_closed", "valve_free",
          "sensor_freeze", "sensor_noise", "sensor_restore")
"""Fault kinds of a ``fault`` step (docs/motion-format.md)."""
SENSORS = ("position", "velocity", "pressure")
"""Sensor channels a sensor fault applies to."""
_SI_UNIT = {"slide": "m", "hinge": "rad"}
# Target key suffix -> (joint kind it applies to, unit as written, conversion to SI).
_UNIT_SUFFIXES: dict[str, tuple[str, str, Any]] = {
    "_mm": ("slide", "mm", lambda value: value / 1000.0),
    "_deg": ("hinge", "deg", math.radians),
}
# Relative tolerance of the limit check, so a limit written in another unit than the joint
# table's (150 deg vs 2.6179938779914944 rad) is not rejected for a round-off.
_LIMIT_TOLERANCE = 1e-9
DEFAULT_TOLERANCE = types.MappingProxyType({"slide": 0.5e-3, "hinge": math.radians(0.2)})
"""Positioning tolerance of a move by joint kind when the motion gives none: 0.5 mm, 0.2 deg."""


class MotionError(ParameterError):
    """A motion file or document is invalid.

    The message names the source (file), the step number (1-based, as counted in the file)
    and the field, e.g. ``"pick.toml: step 3 (move): targets.lift_mm = 180: outside the
    range [0, 150] mm of joint 'lift'"``.
    """


@dataclass(frozen=True, kw_only=True)
class JointSpec:
    """One position-controlled joint a motion may name, as the caller's model defines it.

    Attributes:
        name: MJCF joint name.
        kind: ``"slide"`` (prismatic, positions in [m]) or ``"hinge"`` (revolute, in [rad]).
        lower: Lower position limit in [m] or [rad]; ``-inf`` for an unlimited joint.
        upper: Upper position limit in [m] or [rad], > ``lower``; ``inf`` for an unlimited joint.
    """

    name: str
    kind: str
    lower: float
    upper: float

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ParameterError(f"JointSpec.name = {self.name!r}: must be a non-empty joint name")
        owner = f"JointSpec[{self.name}]"
        v.one_of(owner, "kind", self.kind, _JOINT_KINDS)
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
        return _SI_UNIT[self.kind]


def _check_duration(owner: str, duration: float) -> float:
    return v.positive(owner, "duration", duration)


def _check_label(owner: str, label: str) -> None:
    if not isinstance(label, str):
        raise ParameterError(f"{owner}.label = {label!r}: must be a string")


def _tolerance_map(owner: str, tolerances: Any) -> Mapping[str, float]:
    if not isinstance(tolerances, Mapping):
        raise ParameterError(f"{owner}.tolerances = {tolerances!r}: must map joint names to tolerances")
    checked = {}
    for name, value in tolerances.items():
        if not isinstance(name, str) or not name:
            raise ParameterError(f"{owner}.tolerances: key {name!r} must be a joint name")
        checked[name] = v.positive(owner, f"tolerances[{name}]", value)
    return types.MappingProxyType(checked)


@dataclass(frozen=True, kw_only=True)
class MoveStep:
    """Move the named joints to their targets together along a minimum-jerk profile.

    Attributes:
        duration: Move duration in [s]; every named joint arrives at its target at its end.
        targets: Target position by joint name in [m] (slide) or [rad] (hinge). Joints not
            named hold their previous target.
        label: Free text naming the step in reports.
        tolerances: Positioning tolerance of this move by joint name in [m] or [rad] (> 0);
            a joint not listed takes the motion's tolerance (:meth:`Motion.tolerance`).
    """

    kind: ClassVar[str] = "move"
    duration: float
    targets: Mapping[str, float]
    label: str = ""
    tolerances: Mapping[str, float] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        owner = "MoveStep"
        object.__setattr__(self, "duration", _check_duration(owner, self.duration))
        _check_label(owner, self.label)
        if not isinstance(self.targets, Mapping) or not self.targets:
            raise ParameterError(f"{owner}.targets = {self.targets!r}: must map at least one joint name "
                                 "to a position")
        targets = {}
        for name, position in self.targets.items():
            if not isinstance(name, str) or not name:
                raise ParameterError(f"{owner}.targets: key {name!r} must be a joint name")
            targets[name] = v.finite(owner, f"targets[{name}]", position)
        object.__setattr__(self, "targets", types.MappingProxyType(targets))
        object.__setattr__(self, "tolerances", _tolerance_map(owner, self.tolerances))


@dataclass(frozen=True, kw_only=True)
class HoldStep:
    """Hold every joint at its last target and keep the gripper as it is.

    Attributes:
        duration: Hold duration in [s].
        label: Free text naming the step in reports.
    """

    kind: ClassVar[str] = "hold"
    duration: float
    label: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "duration", _check_duration("HoldStep", self.duration))
        _check_label("HoldStep", self.label)


@dataclass(frozen=True, kw_only=True)
class GripStep:
    """Close the gripper by pressure with a given force; the joints hold.

    Attributes:
        duration: Time allotted to closing in [s]; the grip command starts at the step's start.
        force: Grip force the gripper actuator is commanded to in [N], > 0.
        label: Free text naming the step in reports.
    """

    kind: ClassVar[str] = "grip"
    duration: float
    force: float
    label: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "duration", _check_duration("GripStep", self.duration))
        object.__setattr__(self, "force", v.positive("GripStep", "force", self.force))
        _check_label("GripStep", self.label)


@dataclass(frozen=True, kw_only=True)
class ReleaseStep:
    """Open the gripper; the joints hold.

    Attributes:
        duration: Time allotted to opening in [s]; the open command starts at the step's start.
        label: Free text naming the step in reports.
    """

    kind: ClassVar[str] = "release"
    duration: float
    label: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "duration", _check_duration("ReleaseStep", self.duration))
        _check_label("ReleaseStep", self.label)


@dataclass(frozen=True, kw_only=True)
class FaultStep:
    """Inject (or clear) a fault on one joint from the step's start; the joints hold meanwhile.

    Attributes:
        joint: The pneumatic joint the fault concerns (the gripper too).
        fault: One of :data:`FAULTS`.
        duration: Time the step takes in [s]; 0 (the default) makes the fault start together
            with the next step (e.g. a supply lost during a move).
        pressure: ``supply_drop``: the supply pressure after the drop in [Pa] (absolute);
            None: atmospheric (the supply is lost).
        sensor: Sensor faults: "position", "velocity" or "pressure".
        noise: ``sensor_noise``: standard deviation of the added white noise in the sensor's
            SI unit ([m] or [rad], [m/s] or [rad/s], [Pa]), > 0.
        label: Free text naming the step in reports.
    """

    kind: ClassVar[str] = "fault"
    joint: str
    fault: str
    duration: float = 0.0
    pressure: float | None = None
    sensor: str | None = None
    noise: float | None = None
    label: str = ""

    def __post_init__(self) -> None:
        owner = "FaultStep"
        object.__setattr__(self, "duration", v.non_negative(owner, "duration", self.duration))
        _check_label(owner, self.label)
        if not isinstance(self.joint, str) or not self.joint:
            raise ParameterError(f"{owner}.joint = {self.joint!r}: must be a joint name")
        v.one_of(owner, "fault", self.fault, FAULTS)
        needs_sensor = self.fault.startswith("sensor_")
        if needs_sensor:
            v.one_of(owner, "sensor", self.sensor, SENSORS)
        elif self.sensor is not None:
            raise ParameterError(f"{owner}.sensor = {self.sensor!r}: only sensor faults name a sensor")
        if self.fault == "sensor_noise":
            object.__setattr__(self, "noise", v.positive(owner, "noise", self.noise))
        elif self.noise is not None:
            raise ParameterError(f"{owner}.noise = {self.noise!r}: only a sensor_noise fault has a noise")
        if self.pressure is not None:
            if self.fault != "supply_drop":
                raise ParameterError(f"{owner}.pressure = {self.pressure!r}: only a supply_drop fault has a pressure")
            object.__setattr__(self, "pressure", v.positive(owner, "pressure", self.pressure))


Step = MoveStep | HoldStep | GripStep | ReleaseStep | FaultStep
_STEP_TYPES = (MoveStep, HoldStep, GripStep, ReleaseStep, FaultStep)


@dataclass(frozen=True, kw_only=True)
class Motion:
    """A validated scripted motion, in SI units.

    Attributes:
        model: Name of the model the motion is written for (a folder under ``models/``).
        steps: The steps, in order.
        description: Free text describing the motion.
        source: Where the motion came from (the file path as given), for messages.
        tolerances: Positioning tolerance by joint name in [m] or [rad] (> 0) for every move
            that gives none; a joint not listed takes ``slide_tolerance``/``hinge_tolerance``.
        slide_tolerance: Default tolerance of slide joints in [m] (0.5 mm).
        hinge_tolerance: Default tolerance of hinge joints in [rad] (0.2 deg).
        allow_contacts: Geom or body names whose contacts with the arm are expected (``"*"``:
            every contact); any other contact of an arm link counts as a failure.
        time_scaling: Stretch moves the arm cannot make in time to their shortest feasible
            duration instead of refusing the motion (:mod:`pneumarm.motion.capability`).
    """

    model: str
    steps: tuple[Step, ...]
    description: str = ""
    source: str = ""
    tolerances: Mapping[str, float] = dataclasses.field(default_factory=dict)
    slide_tolerance: float = DEFAULT_TOLERANCE["slide"]
    hinge_tolerance: float = DEFAULT_TOLERANCE["hinge"]
    allow_contacts: tuple[str, ...] = ()
    time_scaling: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.model, str) or not self.model:
            raise ParameterError(f"Motion.model = {self.model!r}: must be a non-empty model name")
        steps = tuple(self.steps)
        if not steps:
            raise ParameterError("Motion.steps = (): must hold at least one step")
        for number, step in enumerate(steps, start=1):
            if not isinstance(step, _STEP_TYPES):
                raise ParameterError(f"Motion.steps[{number - 1}] = {step!r}: must be a MoveStep, "
                                     "HoldStep, GripStep, ReleaseStep or FaultStep")
        object.__setattr__(self, "steps", steps)
        for name in ("description", "source"):
            if not isinstance(getattr(self, name), str):
                raise ParameterError(f"Motion.{name} = {getattr(self, name)!r}: must be a string")
        object.__setattr__(self, "tolerances", _tolerance_map("Motion", self.tolerances))
        v.positive("Motion", "slide_tolerance", self.slide_tolerance)
        v.positive("Motion", "hinge_tolerance", self.hinge_tolerance)
        contacts = (self.allow_contacts,) if isinstance(self.allow_contacts, str) else tuple(self.allow_contacts)
        if not all(isinstance(name, str) and name for name in contacts):
            raise ParameterError(f"Motion.allow_contacts = {self.allow_contacts!r}: must be geom or body names "
                                 "(or '*')")
        object.__setattr__(self, "allow_contacts", contacts)
        if not isinstance(self.time_scaling, bool):
            raise ParameterError(f"Motion.time_scaling = {self.time_scaling!r}: must be true or false")

    def tolerance(self, joint: str, kind: str, step: Step | None = None) -> float:
        """Positioning tolerance of ``joint`` (``kind`` "slide" or "hinge") in a move, in [m] or [rad].

        The step's own value wins, then the motion's value for the joint, then its default for
        the joint kind.
        """
        if isinstance(step, MoveStep) and joint in step.tolerances:
            return step.tolerances[joint]
        if joint in self.tolerances:
            return self.tolerances[joint]
        return self.slide_tolerance if kind == "slide" else self.hinge_tolerance

    @property
    def duration(self) -> float:
        """Total duration of all steps in [s]."""
        return math.fsum(step.duration for step in self.steps)

    @property
    def moved_joints(self) -> tuple[str, ...]:
        """Names of the joints that any move names, in order of first appearance."""
        names: dict[str, None] = {}
        for step in self.steps:
            if isinstance(step, MoveStep):
                names.update(dict.fromkeys(step.targets))
        return tuple(names)


class _Reader:
    """Validates one document, formatting each error with the source, step and field."""

    def __init__(self, source: str, joints: Sequence[JointSpec], gripper: str | None) -> None:
        self.source = source
        self.gripper = gripper
        self.joints: dict[str, JointSpec] = {}
        for spec in joints:
            if not isinstance(spec, JointSpec):
                raise ParameterError(f"joints: {spec!r} is not a JointSpec")
            if spec.name in self.joints:
                raise ParameterError(f"joints: joint {spec.name!r} is listed twice")
            if spec.name != gripper:
                self.joints[spec.name] = spec
        self.step_number = 0
        self.step_kind = ""

    def fail(self, problem: str) -> MotionError:
        where = self.source
        if self.step_number:
            kind = f" ({self.step_kind})" if self.step_kind else ""
            where = f"{where}: step {self.step_number}{kind}"
        return MotionError(f"{where}: {problem}")

    def number(self, field: str, value: Any) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(f"{field} = {value!r}: must be a number, not {type(value).__name__}")
        try:
            number = float(value)
        except OverflowError:
            number = math.inf
        if not math.isfinite(number):
            raise self.fail(f"{field} = {value!r}: must be a finite number")
        return number

    def string(self, field: str, value: Any) -> str:
        if not isinstance(value, str):
            raise self.fail(f"{field} = {value!r}: must be a string, not {type(value).__name__}")
        return value

    def unknown_keys(self, table: Mapping[str, Any], allowed: Sequence[str], what: str) -> None:
        unknown = [key for key in table if key not in allowed]
        if unknown:
            names = ", ".join(repr(key) for key in unknown)
            raise self.fail(f"unknown key {names}; allowed keys {what}: {', '.join(sorted(allowed))}")

    def header(self, document: Mapping[str, Any], model_name: str | None) -> tuple[str, str]:
        self.unknown_keys(document, _TOP_LEVEL_KEYS, "at the top level")
        if "format" not in document:
            raise self.fail(f"missing key 'format'; a motion file starts with format = {_FORMAT!r}")
        if document["format"] != _FORMAT:
            raise self.fail(f"format = {document['format']!r}: must be {_FORMAT!r}")
        if "version" not in document:
            raise self.fail(f"missing key 'version'; this pneumarm reads version = {_VERSION}")
        version = document["version"]
        if isinstance(version, bool) or not isinstance(version, int):
            raise self.fail(f"version = {version!r}: must be an integer, not {type(version).__name__}")
        if version != _VERSION:
            raise self.fail(f"version = {version!r}: unsupported; this pneumarm reads version {_VERSION}")
        if "model" not in document:
            raise self.fail("missing key 'model' (the model folder name the motion is written for)")
        model = self.string("model", document["model"])
        if not model:
            raise self.fail("model = '': must name a model")
        # A model outside the shipped ones is named by its folder path; the folder name is the model's.
        if model_name is not None and model != model_name and Path(model).name != model_name:
            raise self.fail(f"model = {model!r}: this motion is written for model {model!r}, "
                            f"not for {model_name!r}")
        description = self.string("description", document.get("description", ""))
        return model, description

    def duration(self, table: Mapping[str, Any]) -> float:
        given = [key for key in ("duration_s", "duration_ms") if key in table]
        if not given and table.get("kind") == "fault":
            return 0.0  # a fault takes no time unless it says so
        if not given:
            raise self.fail("missing key 'duration_s' (or 'duration_ms')")
        if len(given) == 2:
            raise self.fail("both duration_s and duration_ms given: give one")
        field = given[0]
        duration = self.number(field, table[field])
        if duration < 0.0 or (duration == 0.0 and table.get("kind") != "fault"):
            raise self.fail(f"{field} = {table[field]!r}: must be > 0" + (" (>= 0 for a fault)"
                                                                          if table.get("kind") == "fault" else ""))
        return duration / 1000.0 if field == "duration_ms" else duration

    def valid_target_keys(self) -> str:
        keys = []
        for name, spec in self.joints.items():
            keys.append(name)
            keys.extend(name + suffix for suffix, (kind, _, _) in _UNIT_SUFFIXES.items()
                        if kind == spec.kind)
        return ", ".join(keys) if keys else "(none: the joint table is empty)"

    def resolve(self, key: str) -> tuple[JointSpec, str, Any]:
        """Joint, unit as written and conversion to SI of one target key."""
        if key in self.joints:
            spec = self.joints[key]
            return spec, spec.unit, float
        for suffix, (kind, unit, to_si) in _UNIT_SUFFIXES.items():
            base = key.removesuffix(suffix)
            if base == key or base not in self.joints:
                continue
            spec = self.joints[base]
            if spec.kind != kind:
                hint = "".join(f" or {base}{other} ({other_unit})"
                               for other, (other_kind, other_unit, _) in _UNIT_SUFFIXES.items()
                               if other_kind == spec.kind)
                raise self.fail(f"targets.{key}: the {suffix} suffix is for {kind} joints, but "
                                f"{base!r} is a {spec.kind} joint: write {base} ({spec.unit}){hint}")
            return spec, unit, to_si
        bases = {key.removesuffix(suffix) for suffix in _UNIT_SUFFIXES} | {key}
        if self.gripper is not None and self.gripper in bases:
            raise self.fail(f"targets.{key}: the gripper {self.gripper!r} is commanded only by "
                            "'grip' and 'release' steps, not by move targets")
        raise self.fail(f"targets.{key}: unknown joint; valid target keys: {self.valid_target_keys()}")

    def targets(self, value: Any) -> dict[str, float]:
        if not isinstance(value, Mapping):
            raise self.fail(f"targets = {value!r}: must be a table of joint targets, "
                            f"not {type(value).__name__}")
        if not value:
            raise self.fail("targets = {}: must name at least one joint (use kind = 'hold' to wait)")
        targets: dict[str, float] = {}
        written: dict[str, str] = {}
        for key, raw in value.items():
            if not isinstance(key, str):
                raise self.fail(f"targets: key {key!r} must be a joint name")
            spec, unit, to_si = self.resolve(key)
            if spec.name in targets:
                raise self.fail(f"targets.{key}: joint {spec.name!r} is already targeted as "
                                f"targets.{written[spec.name]}")
            position = to_si(self.number(f"targets.{key}", raw))
            span = spec.upper - spec.lower
            tolerance = _LIMIT_TOLERANCE * max(1.0, span) if math.isfinite(span) else 0.0
            if not spec.lower - tolerance <= position <= spec.upper + tolerance:
                lower, upper = (_in_unit(limit, unit) for limit in (spec.lower, spec.upper))
                raise self.fail(f"targets.{key} = {raw!r}: outside the range [{lower:g}, {upper:g}] "
                                f"{unit} of joint {spec.name!r}")
            targets[spec.name] = position
            written[spec.name] = key
        return targets

    def tolerances(self, table: Mapping[str, Any], joints: Sequence[str] | None = None) -> dict[str, float]:
        """Per-joint tolerances in SI from ``tolerance_mm``/``tolerance_deg`` and ``tolerances``.

        The kind-wide values apply to ``joints``, or are kept under the keys "slide"/"hinge"
        when ``joints`` is None.
        """
        out: dict[str, float] = {}
        for key, kind, to_si in (("tolerance_mm", "slide", lambda x: x / 1000.0),
                                 ("tolerance_deg", "hinge", math.radians)):
            if key not in table:
                continue
            value = self.number(key, table[key])
            if value <= 0.0:
                raise self.fail(f"{key} = {table[key]!r}: must be > 0")
            if joints is None:
                out[kind] = to_si(value)
            else:
                out.update({name: to_si(value) for name in joints if self.joints[name].kind == kind})
        given = table.get("tolerances", {})
        if not isinstance(given, Mapping):
            raise self.fail(f"tolerances = {given!r}: must be a table of joint tolerances, "
                            f"not {type(given).__name__}")
        for key, raw in given.items():
            spec, _, to_si = self.resolve(str(key))
            value = self.number(f"tolerances.{key}", raw)
            if value <= 0.0:
                raise self.fail(f"tolerances.{key} = {raw!r}: must be > 0")
            out[spec.name] = to_si(value)
        return out

    def step(self, number: int, table: Any) -> Step:
        self.step_number, self.step_kind = number, ""
        if not isinstance(table, Mapping):
            raise self.fail(f"must be a table ([[step]]), not {type(table).__name__}")
        if "kind" not in table:
            raise self.fail(f"missing key 'kind'; must be one of {_quoted(_STEP_KEYS)}")
        kind = table["kind"]
        if not isinstance(kind, str) or kind not in _STEP_KEYS:
            raise self.fail(f"kind = {kind!r}: unknown step kind; must be one of {_quoted(_STEP_KEYS)}")
        self.step_kind = kind
        self.unknown_keys(table, _STEP_KEYS[kind], f"for a {kind} step")
        duration = self.duration(table)
        label = self.string("label", table.get("label", ""))
        try:
            if kind == "move":
                if "targets" not in table:
                    raise self.fail("missing key 'targets' (a table of joint targets)")
                targets = self.targets(table["targets"])
                return MoveStep(duration=duration, targets=targets, label=label,
                                tolerances=self.tolerances(table, tuple(targets)))
            if kind == "hold":
                return HoldStep(duration=duration, label=label)
            if kind == "fault":
                return self.fault_step(table, duration, label)
            if self.gripper is None:
                raise self.fail(f"kind = {kind!r}: this model has no gripper")
            if kind == "release":
                return ReleaseStep(duration=duration, label=label)
            if "force_N" not in table:
                raise self.fail("missing key 'force_N' (the grip force in N)")
            force = self.number("force_N", table["force_N"])
            if force <= 0.0:
                raise self.fail(f"force_N = {table['force_N']!r}: must be > 0")
            return GripStep(duration=duration, force=force, label=label)
        except MotionError:
            raise
        except ParameterError as error:  # a dataclass check the reader does not repeat
            raise self.fail(str(error)) from None

    def fault_step(self, table: Mapping[str, Any], duration: float, label: str) -> FaultStep:
        for key in ("joint", "fault"):
            if key not in table:
                hint = f"; must be one of {_quoted(FAULTS)}" if key == "fault" else ""
                raise self.fail(f"missing key {key!r}{hint}")
        joint = self.string("joint", table["joint"])
        if joint not in self.joints and joint != self.gripper:
            names = list(self.joints) + ([self.gripper] if self.gripper else [])
            raise self.fail(f"joint = {joint!r}: unknown joint; must be one of {_quoted(names)}")
        fault = self.string("fault", table["fault"])
        if fault not in FAULTS:
            raise self.fail(f"fault = {fault!r}: unknown fault; must be one of {_quoted(FAULTS)}")
        sensor = table.get("sensor")
        if fault.startswith("sensor_"):
            if sensor is None:
                raise self.fail(f"missing key 'sensor' (one of {_quoted(SENSORS)}) for a {fault} fault")
            if sensor not in SENSORS:
                raise self.fail(f"sensor = {sensor!r}: must be one of {_quoted(SENSORS)}")
        elif sensor is not None:
            raise self.fail(f"sensor = {sensor!r}: only the sensor_* faults name a sensor")
        noise = None
        if fault == "sensor_noise":
            if "noise" not in table:
                raise self.fail("missing key 'noise' (standard deviation in the sensor's SI unit)")
            noise = self.number("noise", table["noise"])
            if noise <= 0.0:
                raise self.fail(f"noise = {table['noise']!r}: must be > 0")
        elif "noise" in table:
            raise self.fail("noise: only a sensor_noise fault has a noise")
        pressure = None
        if "pressure_Pa" in table:
            if fault != "supply_drop":
                raise self.fail("pressure_Pa: only a supply_drop fault has a pressure")
            pressure = self.number("pressure_Pa", table["pressure_Pa"])
            if pressure <= 0.0:
                raise self.fail(f"pressure_Pa = {table['pressure_Pa']!r}: must be > 0 (absolute)")
        return FaultStep(joint=joint, fault=fault, duration=duration, pressure=pressure, sensor=sensor,
                         noise=noise, label=label)

    def steps(self, document: Mapping[str, Any]) -> tuple[Step, ...]:
        tables = document.get("step")
        if tables is None:
            raise self.fail("missing [[step]] tables; a motion needs at least one step")
        if not isinstance(tables, list) or not tables:
            raise self.fail(f"step = {tables!r}: must be a non-empty array of [[step]] tables")
        steps = tuple(self.step(number, table) for number, table in enumerate(tables, start=1))
        self.step_number = 0
        return steps


def _in_unit(si_value: float, unit: str) -> float:
    if unit == "mm":
        return si_value * 1000.0
    if unit == "deg":
        return math.degrees(si_value)
    return si_value


def _quoted(names: Mapping[str, Any] | Sequence[str]) -> str:
    return ", ".join(repr(name) for name in names)


def parse_motion(document: Mapping[str, Any], source: str, joints: Sequence[JointSpec],
                 gripper: str | None, model_name: str | None = None) -> Motion:
    """Validate a parsed motion document and convert it to SI units.

    Args:
        document: The document, as :func:`tomllib.load` returns it.
        source: Where the document came from (a file name), used in every message.
        joints: The model's joint table. A joint listed here other than ``gripper`` may be
            a move target.
        gripper: Name of the gripper joint, commanded only by ``grip`` and ``release`` steps
            (never a move target), or None for a model without a gripper (where ``grip`` and
            ``release`` are errors).
        model_name: If given, the document's ``model`` must equal it.

    Returns:
        The validated motion.

    Raises:
        MotionError: naming ``source``, the step number (1-based) and the field of the first
            invalid entry.
        ParameterError: if ``joints`` itself is invalid (a duplicate name, not a JointSpec).
    """
    if gripper is not None and (not isinstance(gripper, str) or not gripper):
        raise ParameterError(f"gripper = {gripper!r}: must be a joint name or None")
    reader = _Reader(str(source), joints, gripper)
    if not isinstance(document, Mapping):
        raise reader.fail(f"must be a table of keys, not {type(document).__name__}")
    model, description = reader.header(document, model_name)
    tolerances = reader.tolerances(document)
    contacts = document.get("allow_contacts", ())
    if isinstance(contacts, bool):
        contacts = ("*",) if contacts else ()
    if isinstance(contacts, str) or not isinstance(contacts, list | tuple) or not all(
            isinstance(name, str) and name for name in contacts):
        raise reader.fail(f"allow_contacts = {contacts!r}: must be true, false or a list of geom or body names")
    scaling = document.get("time_scaling", False)
    if not isinstance(scaling, bool):
        raise reader.fail(f"time_scaling = {scaling!r}: must be true or false")
    steps = reader.steps(document)
    defaults = {kind: tolerances.pop(kind) for kind in ("slide", "hinge") if kind in tolerances}
    return Motion(model=model, description=description, steps=steps, source=str(source),
                  tolerances=tolerances, slide_tolerance=defaults.get("slide", DEFAULT_TOLERANCE["slide"]),
                  hinge_tolerance=defaults.get("hinge", DEFAULT_TOLERANCE["hinge"]),
                  allow_contacts=tuple(contacts), time_scaling=scaling)


def load_motion(path: str | Path, joints: Sequence[JointSpec], gripper: str | None,
                model_name: str | None = None) -> Motion:
    """Read and validate a motion file (see ``docs/motion-format.md``).

    Args:
        path: The TOML file.
        joints: The model's joint table (see :func:`parse_motion`).
        gripper: Name of the gripper joint, or None for a model without a gripper.
        model_name: If given, the file's ``model`` must equal it.

    Returns:
        The validated motion, in SI units, with ``source`` set to ``path`` as given.

    Raises:
        MotionError: if the file cannot be read, is not valid TOML, or any entry is invalid;
            the message names the file, the step number (1-based) and the field.
    """
    source = str(path)
    try:
        with Path(path).open("rb") as stream:
            document = tomllib.load(stream)
    except OSError as error:
        raise MotionError(f"{source}: cannot read motion file: {error.strerror or error}") from None
    except UnicodeDecodeError as error:
        raise MotionError(f"{source}: not a UTF-8 text file (byte {error.start}: {error.reason}); TOML files "
                          "must be UTF-8") from None
    except tomllib.TOMLDecodeError as error:
        raise MotionError(f"{source}: not valid TOML: {error}") from None
    return parse_motion(document, source, joints, gripper, model_name)


# --- motions built in Python ------------------------------------------------------------------

def _si_targets(owner: str, written: Mapping[str, float]) -> dict[str, float]:
    """Targets keyed like a motion file (``lift_mm``, ``base_yaw_deg``, ``lift``) in SI units."""
    out: dict[str, float] = {}
    for key, value in written.items():
        name, to_si = key, float
        for suffix, (_, _, convert) in _UNIT_SUFFIXES.items():
            if key.endswith(suffix) and len(key) > len(suffix):
                name, to_si = key.removesuffix(suffix), convert
        if name in out:
            raise ParameterError(f"{owner}: joint {name!r} is given twice")
        out[name] = to_si(v.finite(owner, key, value))
    return out


def move(duration_s: float, *, label: str = "", tolerances: Mapping[str, float] | None = None,
         **targets: float) -> MoveStep:
    """A move step written as in a motion file: ``move(1.5, lift_mm=50, base_yaw_deg=30)``.

    Args:
        duration_s: Move duration in [s].
        label: Name of the step in reports.
        tolerances: Tolerances keyed like the targets (``{"lift_mm": 1.0}``; SI without suffix).
        **targets: Targets by joint name in SI ([m], [rad]) or with a ``_mm``/``_deg`` suffix.
    """
    return MoveStep(duration=duration_s, targets=_si_targets("move", targets), label=label,
                    tolerances=_si_targets("move.tolerances", tolerances or {}))


def hold(duration_s: float, *, label: str = "") -> HoldStep:
    """A hold step of ``duration_s`` [s]."""
    return HoldStep(duration=duration_s, label=label)


def grip(force_N: float, duration_s: float, *, label: str = "") -> GripStep:  # noqa: N803 (unit suffix)
    """A grip step closing the gripper with ``force_N`` [N] over ``duration_s`` [s]."""
    return GripStep(duration=duration_s, force=force_N, label=label)


def release(duration_s: float, *, label: str = "") -> ReleaseStep:
    """A release step opening the gripper over ``duration_s`` [s]."""
    return ReleaseStep(duration=duration_s, label=label)


def check_motion(motion: Motion, joints: Sequence[JointSpec], gripper: str | None,
                 model_name: str | None = None) -> Motion:
    """Validate a :class:`Motion` built in Python against a model's joint table, like a file.

    Raises:
        MotionError: naming the step (1-based) and the field of the first invalid entry:
            a model mismatch, an unknown joint or the gripper as a target or tolerance key,
            a target outside the joint limits, grip or release on a model without a gripper.
    """
    if not isinstance(motion, Motion):
        raise ParameterError(f"motion = {motion!r}: must be a Motion")
    reader = _Reader(motion.source or "<motion>", joints, gripper)
    if model_name is not None and motion.model != model_name:
        raise reader.fail(f"model = {motion.model!r}: this motion is written for model {motion.model!r}, "
                          f"not for {model_name!r}")

    def known(name: str, field: str) -> JointSpec:
        if name in reader.joints:
            return reader.joints[name]
        if gripper is not None and name == gripper:
            raise reader.fail(f"{field}: the gripper {gripper!r} is commanded only by grip and release steps")
        raise reader.fail(f"{field}: unknown joint; valid joints: {', '.join(reader.joints)}")

    for name in motion.tolerances:
        known(name, f"tolerances.{name}")
    for number, step in enumerate(motion.steps, start=1):
        reader.step_number, reader.step_kind = number, step.kind
        if isinstance(step, (GripStep, ReleaseStep)) and gripper is None:
            raise reader.fail(f"kind = {step.kind!r}: this model has no gripper")
        if not isinstance(step, MoveStep):
            continue
        for name, position in step.targets.items():
            spec = known(name, f"targets.{name}")
            span = spec.upper - spec.lower
            slack = _LIMIT_TOLERANCE * max(1.0, span) if math.isfinite(span) else 0.0
            if not spec.lower - slack <= position <= spec.upper + slack:
                raise reader.fail(f"targets.{name} = {position!r}: outside the range [{spec.lower:g}, "
                                  f"{spec.upper:g}] {spec.unit} of joint {name!r}")
        for name in step.tolerances:
            known(name, f"tolerances.{name}")
    return motion
