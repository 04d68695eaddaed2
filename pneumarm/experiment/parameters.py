"""Every settable key of a model by its path, with unit, current value, default and allowed range.

The keys are the paths of ``pneumatics.toml`` without the table names ``actuators`` and
``controllers`` (docs/parameters.md):

- ``<joint>.<field>`` and ``<joint>.valve.<field>``: the joint's :class:`ActuatorParameters` and
  its valve model, whatever valve model it uses; a pair (``<joint>.valve.fill_discharge``) is
  set whole as ``0.5,0.001`` or by element as ``<joint>.valve.fill_discharge.0``;
- ``controller.<joint>.<setting>``: the controller's per-joint settings (the cascade's
  :class:`CascadeSettings`, or the controller's ``SETTINGS``);
- ``controller.<option>``: the controller's keyword options (booleans and numbers);
- ``pwm_sampling``: every joint's ``pwm_sampling`` at once;
- the run's settings (``control_period``, ``timestep``, ...) and ``sensors.<setting>``;
- ``scene.<body>.mass``: the mass of a body of the MJCF in [kg];
- ``supplies.<name>.<field>``: a shared supply's reservoir and regulator (``[supplies.<name>]``).

The keys are found by walking the dataclasses (:func:`pneumarm.actuator.parameter_paths.field_paths`),
so a field added to any of them, or a new nested dataclass inside one, is a key with no change
here. A key's "default" is the value it takes when the parameter file (or, for the run's settings
and controller options, the command line) does not give it: the dataclass's or constructor's
default, ``"required"`` for a field the parameter file must give, and ``"MJCF"`` for a body mass.
"""

from __future__ import annotations

import dataclasses
import difflib
import inspect
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import mujoco

from pneumarm.actuator.parameter_paths import FieldPath, field_paths, type_name
from pneumarm.model.joint_kind import JointKind

if TYPE_CHECKING:
    from pneumarm.model.loader import PneumaticModel

__all__ = ["Parameter", "controller_options", "parameter_table", "parameters", "suggest"]


@dataclass(frozen=True)
class Parameter:
    """One ``--set`` key of a model.

    Attributes:
        key: Its path, e.g. ``extend.valve.fill_area``.
        kind: Value type: "float", "int", "bool", "str" or "tuple[float, float]".
        unit: SI unit ("-": dimensionless, "?": not declared).
        value: Current value.
        default: Default (see the module docstring), ``"required"`` or ``"MJCF"``.
        allowed: Allowed values, as text (bounds on other keys resolved to numbers).
        description: One line.
        section: What it sets: "actuator", "controller", "option", "all_joints", "run", "scene" or "supply".
        joint: The joint (or body for "scene", supply name for "supply") it belongs to, if any.
        field: Its path inside the section's object (``valve.fill_area``).
        label: The quantity and its unit for plot axes, e.g. "omega_n of extend [rad/s]".
        low, high: Numeric bounds (None: unbounded), bounds on other keys resolved; whether a
            bound itself is allowed is in ``allowed``.
    """

    key: str
    kind: str
    unit: str
    value: Any
    default: Any
    allowed: str
    description: str
    section: str
    joint: str | None = None
    field: str = ""
    label: str = ""
    low: float | None = None
    high: float | None = None

    def as_dict(self) -> dict[str, Any]:
        """The key for JSON: key, unit, value, default, allowed, low, high, description, type."""
        def plain(x: Any) -> Any:
            return list(x) if isinstance(x, tuple) else x

        return {"key": self.key, "unit": self.unit, "value": plain(self.value), "default": plain(self.default),
                "allowed": self.allowed, "low": self.low, "high": self.high, "description": self.description,
                "type": self.kind}


def controller_options(name: str) -> dict[str, str]:
    """The ``--set controller.<option>`` options of a registered controller: name -> type.

    They are the controller's keyword-only constructor arguments of type bool, int or float.

    Raises:
        ParameterError: for an unknown controller (the message lists the registered ones).
    """
    return {name: kind for name, (kind, _) in _option_signature(name).items()}


def _option_signature(name: str) -> dict[str, tuple[str, Any]]:
    from pneumarm.control.registry import resolve_controller

    found = {}
    for p in inspect.signature(resolve_controller(name).__init__).parameters.values():
        kind = type_name(p.annotation).replace(" | None", "")
        if p.kind is inspect.Parameter.KEYWORD_ONLY and kind in ("bool", "float", "int"):
            found[p.name] = (kind, p.default)
    return found


def _units(kind: JointKind | None) -> dict[str, str]:
    if kind is None:
        return {"q": "m or rad", "F": "N or N m"}
    return {"q": kind.si_unit, "F": "N" if kind is JointKind.SLIDE else "N m"}


def _label(found: FieldPath, joint: str | None, unit: str) -> str:
    """"omega_n of extend [rad/s]": the field's label (or name in words), its joint and unit."""
    parts = [{"sensors": "sensor"}.get(p, p).replace("_", " ") for p in found.path.split(".")]
    label = found.spec.label if found.spec is not None else ""
    if parts[-1].isdigit():  # an element of a pair: "valve fill discharge Ca"
        index = parts.pop()
        name = " ".join([*parts, label or f"[{index}]"])
    else:
        name = " ".join([*parts[:-1], label or parts[-1]])
    return f"{name}{f' of {joint}' if joint else ''} [{unit}]"


def _entry(key: str, found: FieldPath, section: str, joint: str | None, kind: JointKind | None
           ) -> Parameter:
    unit = found.unit.format(**_units(kind))
    low, high = (None, None) if found.spec is None or found.spec.items else found.spec.bounds(found.owner)
    return Parameter(key=key, kind=found.kind, unit=unit, value=found.value, default=found.default,
                     allowed=found.allowed(), description=found.description, section=section, joint=joint,
                     field=found.path, label=_label(found, joint, unit), low=low, high=high)


def parameters(model: PneumaticModel, controller: str | None = None, run: dict[str, Any] | None = None,
               cascades: dict[str, Any] | None = None, options: dict[str, Any] | None = None
               ) -> dict[str, Parameter]:
    """Every ``--set`` key of ``model`` with ``controller``, by key, in a stable order.

    Args:
        model: The model (its parameters are the current values).
        controller: The controller whose settings and options are listed (None: the model's
            default, :func:`pneumarm.control.registry.default_controller`).
        run: Run settings in effect (default: RunSettings' defaults).
        cascades: Per-joint controller settings in effect (default: the model's).
        options: Controller options in effect (default: the model's shipped cascade options,
            then the constructor's defaults).
    """
    from pneumarm.actuator.parameters import CascadeSettings
    from pneumarm.control.registry import controller_settings, default_controller, resolve_controller, settings_class
    from pneumarm.experiment.run import RunSettings, cascade_options

    controller = controller or default_controller(model)
    found: dict[str, Parameter] = {}
    kinds = dict(zip(model.joints, model.joint_kinds))
    for joint, params in model.parameters.items():
        for f in field_paths(params):
            found[f"{joint}.{f.path}"] = _entry(f"{joint}.{f.path}", f, "actuator", joint, kinds.get(joint))
        if model.supplies:  # a name, not a number: one of the model's supplies, or '' (a fixed supply)
            names = ", ".join(repr(n) for n in (*model.supplies, ""))
            found[f"{joint}.supply"] = dataclasses.replace(found[f"{joint}.supply"], allowed=f"one of {names}")
        else:  # nothing to join
            del found[f"{joint}.supply"]
    for name, supply in model.supplies.items():
        for f in field_paths(supply):
            key = f"supplies.{name}.{f.path}"
            found[key] = dataclasses.replace(_entry(key, f, "supply", name, None),
                                             label=_label(f, None, f.unit).replace(" [", f" of supply {name} [", 1))
    controller_class = resolve_controller(controller)
    declared = settings_class(controller_class)  # None: the controller takes no per-joint settings
    if cascades is None:
        cascades = dict(model.cascades) if declared in (None, CascadeSettings) else controller_settings(
            controller_class, model)
    joints = () if declared is None else tuple(cascades) if declared is CascadeSettings else tuple(model.joints)
    for joint in joints:
        settings = cascades[joint] if joint in cascades else declared()  # type: ignore[misc]
        for f in field_paths(settings):
            key = f"controller.{joint}.{f.path}"
            found[key] = _entry(key, f, "controller", joint, kinds.get(joint))
    shipped = cascade_options(model) if controller == "pwm_cascade" else {}
    for name, (kind, default) in _option_signature(controller).items():
        current = (options or {}).get(name, shipped.get(name, default))
        found[f"controller.{name}"] = Parameter(
            key=f"controller.{name}", kind=kind, unit="?", value=current,
            default=None if default is inspect.Parameter.empty else default,
            allowed="true or false" if kind == "bool" else "?",
            description=f"keyword option of controller {controller!r}", section="option", field=name,
            label=f"{name.replace('_', ' ')} (controller option)")
    samplings = {p.pwm_sampling for p in model.parameters.values()}
    sampling = next(f for f in field_paths(next(iter(model.parameters.values()))) if f.path == "pwm_sampling")
    found["pwm_sampling"] = dataclasses.replace(
        _entry("pwm_sampling", sampling, "all_joints", None, None),
        value=samplings.pop() if len(samplings) == 1 else "mixed",
        description=sampling.description + ", on every joint", label="PWM sampling (every joint)")
    for f in field_paths(RunSettings(**(run or {}))):
        found[f.path] = _entry(f.path, f, "run", None, None)
    m = model.model
    for body in range(1, m.nbody):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, body)
        if name and m.body_mass[body] > 0.0:
            key = f"scene.{name}.mass"
            found[key] = Parameter(key=key, kind="float", unit="kg", value=float(m.body_mass[body]), default="MJCF",
                                   allowed="> 0", low=0.0,
                                   description=f"mass of body {name!r} (its inertia scales along)",
                                   section="scene", joint=name, field="mass", label=f"mass of {name} [kg]")
    return found


def suggest(key: str, keys: list[str], count: int = 3) -> list[str]:
    """The keys nearest to ``key``.

    Those ending in its last part (``fill_area`` -> ``extend.valve.fill_area``), else the most
    similar spellings.
    """
    last = key.rsplit(".", 1)[-1]
    close = difflib.get_close_matches(key, keys, n=count, cutoff=0.6)
    same_end = [k for k in keys if k.rsplit(".", 1)[-1] == last and k != key]
    same_end.sort(key=lambda k: -difflib.SequenceMatcher(None, key, k).ratio())
    return (same_end or close)[:count]  # the same name elsewhere beats a similar spelling


def _text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, tuple):
        return ",".join(_text(x) for x in value)
    return "-" if value is None else str(value)


def parameter_table(found: dict[str, Parameter]) -> str:
    """The keys as an aligned text table: key, unit, value, default, allowed, description."""
    header = ("key", "unit", "value", "default", "allowed", "description")
    rows = [header] + [(p.key, p.unit, _text(p.value), _text(p.default), p.allowed, p.description)
                       for p in found.values()]
    widths = [max(len(r[i]) for r in rows) for i in range(len(header) - 1)]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths)) + "  " + r[-1] for r in rows)
