"""Scripted motions: a versioned TOML format, parsed and validated against a joint table.

A motion file is a list of steps (``move``, ``hold``, ``grip``, ``release``) written for one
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
    "GripStep",
    "HoldStep",
    "JointSpec",
    "Motion",
    "MotionError",
    "MoveStep",
    "ReleaseStep",
    "Step",
    "load_motion",
    "parse_motion",
]

_FORMAT = "pneumarm-motion"
_VERSION = 1
_JOINT_KINDS = ("slide", "hinge")
_TOP_LEVEL_KEYS = ("format", "version", "model", "description", "step")
_COMMON_STEP_KEYS = ("kind", "label", "duration_s", "duration_ms")
_STEP_KEYS = {
    "move": _COMMON_STEP_KEYS + ("targets",),
    "hold": _COMMON_STEP_KEYS,
    "grip": _COMMON_STEP_KEYS + ("force_N",),
    "release": _COMMON_STEP_KEYS,
}
_SI_UNIT = {"slide": "m", "hinge": "rad"}
# Target key suffix -> (joint kind it applies to, unit as written, conversion to SI).
_UNIT_SUFFIXES: dict[str, tuple[str, str, Any]] = {
    "_mm": ("slide", "mm", lambda value: value / 1000.0),
    "_deg": ("hinge", "deg", math.radians),
}
# Relative tolerance of the limit check, so a limit written in another unit than the joint
# table's (150 deg vs 2.6179938779914944 rad) is not rejected for a round-off.
_LIMIT_TOLERANCE = 1e-9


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


@dataclass(frozen=True, kw_only=True)
class MoveStep:
    """Move the named joints to their targets together along a minimum-jerk profile.

    Attributes:
        duration: Move duration in [s]; every named joint arrives at its target at its end.
        targets: Target position by joint name in [m] (slide) or [rad] (hinge). Joints not
            named hold their previous target.
        label: Free text naming the step in reports.
    """

    kind: ClassVar[str] = "move"
    duration: float
    targets: Mapping[str, float]
    label: str = ""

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


Step = MoveStep | HoldStep | GripStep | ReleaseStep
_STEP_TYPES = (MoveStep, HoldStep, GripStep, ReleaseStep)


@dataclass(frozen=True, kw_only=True)
class Motion:
    """A validated scripted motion, in SI units.

    Attributes:
        model: Name of the model the motion is written for (a folder under ``models/``).
        steps: The steps, in order.
        description: Free text describing the motion.
        source: Where the motion came from (the file path as given), for messages.
    """

    model: str
    steps: tuple[Step, ...]
    description: str = ""
    source: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.model, str) or not self.model:
            raise ParameterError(f"Motion.model = {self.model!r}: must be a non-empty model name")
        steps = tuple(self.steps)
        if not steps:
            raise ParameterError("Motion.steps = (): must hold at least one step")
        for number, step in enumerate(steps, start=1):
            if not isinstance(step, _STEP_TYPES):
                raise ParameterError(f"Motion.steps[{number - 1}] = {step!r}: must be a MoveStep, "
                                     "HoldStep, GripStep or ReleaseStep")
        object.__setattr__(self, "steps", steps)
        for name in ("description", "source"):
            if not isinstance(getattr(self, name), str):
                raise ParameterError(f"Motion.{name} = {getattr(self, name)!r}: must be a string")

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
        if model_name is not None and model != model_name:
            raise self.fail(f"model = {model!r}: this motion is written for model {model!r}, "
                            f"not for {model_name!r}")
        description = self.string("description", document.get("description", ""))
        return model, description

    def duration(self, table: Mapping[str, Any]) -> float:
        given = [key for key in ("duration_s", "duration_ms") if key in table]
        if not given:
            raise self.fail("missing key 'duration_s' (or 'duration_ms')")
        if len(given) == 2:
            raise self.fail("both duration_s and duration_ms given: give one")
        field = given[0]
        duration = self.number(field, table[field])
        if duration <= 0.0:
            raise self.fail(f"{field} = {table[field]!r}: must be > 0")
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
                return MoveStep(duration=duration, targets=self.targets(table["targets"]), label=label)
            if kind == "hold":
                return HoldStep(duration=duration, label=label)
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
    steps = reader.steps(document)
    return Motion(model=model, description=description, steps=steps, source=str(source))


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
