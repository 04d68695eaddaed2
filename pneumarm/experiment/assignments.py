"""``KEY=VALUE`` assignments of ``--set``, ``--controller-option`` and study grids, checked and applied.

One parser for every place that takes them (``pneumarm run``, ``view``, ``sweep`` and
:mod:`pneumarm.study`): model parameters per joint, controller settings per joint, the
controller's options, sensors, the time step and PWM sampling.
"""

from __future__ import annotations

import dataclasses
import inspect
from typing import TYPE_CHECKING, Any

from pneumarm.errors import ParameterError

if TYPE_CHECKING:
    from pneumarm.model.loader import PneumaticModel

__all__ = ["CONTROLLER_OPTIONS", "controller_options", "number_or_text", "parse_assignments", "parse_options"]


CONTROLLER_OPTIONS = ("friction_feedforward", "model_feedforward", "inertia_feedforward", "bias_feedforward",
                      "velocity_lead", "dead_band", "saturation_handling", "load_compensation")
"""Keyword options of the shipped controllers settable with ``--set controller.<option>=VALUE``."""


def number_or_text(text: str) -> Any:
    """A number if ``text`` reads as one, ``true``/``false`` as booleans, else the text itself."""
    if text in ("true", "false"):
        return text == "true"
    try:
        return float(text)
    except ValueError:
        return text


def _typed(text: str, kind: str, key: str) -> Any:
    """``text`` as a value of the annotated type ``kind``.

    Booleans only ``true``/``false``, integers only integers, real numbers only numbers; strings
    as written.
    """
    kind = kind.replace(" | None", "")
    if kind == "bool":
        if text not in ("true", "false"):
            raise ParameterError(f"--set {key}={text!r}: must be true or false")
        return text == "true"
    if kind == "int":
        try:
            return int(text, 10)
        except ValueError:
            raise ParameterError(f"--set {key}={text!r}: must be an integer") from None
    if kind == "float":
        try:
            return float(text)
        except ValueError:
            raise ParameterError(f"--set {key}={text!r}: must be a number (SI units)") from None
    return text


def _type_name(annotation: Any) -> str:
    """An annotation as text ("float", "bool | None"), whether or not it was postponed."""
    return annotation if isinstance(annotation, str) else getattr(annotation, "__name__", str(annotation))


def _field_types(cls: Any) -> dict[str, str]:
    return {f.name: _type_name(f.type) for f in dataclasses.fields(cls)}


def controller_options(name: str) -> dict[str, str]:
    """The ``--set controller.<option>`` options of a registered controller: name -> type.

    They are the controller's keyword-only constructor arguments of type bool or float.

    Raises:
        ParameterError: for an unknown controller (the message lists the registered ones).
    """
    from pneumarm.control.registry import resolve_controller

    parameters = inspect.signature(resolve_controller(name).__init__).parameters.values()
    return {p.name: _type_name(p.annotation).replace(" | None", "") for p in parameters
            if p.kind is inspect.Parameter.KEYWORD_ONLY
            and _type_name(p.annotation).replace(" | None", "") in ("bool", "float", "int")}


def parse_assignments(assignments: list[str], model: PneumaticModel, controller: str = "pwm_cascade"
                      ) -> tuple[PneumaticModel, dict[str, Any], dict[str, Any], dict[str, Any]]:
    """Apply ``--set`` assignments; return (model, run settings, cascade settings, controller options).

    Accepted forms (SI values):
        ``<joint>.<actuator parameter>=VALUE``      e.g. ``extend.supply_pressure=4e5``
        ``controller.<joint>.<setting>=VALUE``      e.g. ``controller.extend.natural_frequency=10``
        ``controller.<option>=VALUE``               e.g. ``controller.bias_feedforward=false``
        ``sensors.<setting>=VALUE``                 e.g. ``sensors.position_noise=1e-5``
        ``control_period|timestep|integrator|settle_time=VALUE``
        ``pwm_sampling=latched|natural``            on every joint (``<joint>.pwm_sampling`` on one)
        ``scene.<body>.mass=VALUE``                 e.g. ``scene.object.mass=0.6`` (a payload), in [kg]

    Values are parsed by the type of their target: booleans only ``true``/``false``, integers
    only integers, numbers only numbers; ``controller.<option>`` must be an option of
    ``controller`` (see :func:`controller_options`).

    Raises:
        ParameterError: naming the assignment and what it must be.
    """
    from pneumarm.actuator.parameters import ActuatorParameters, CascadeSettings
    from pneumarm.control.registry import controller_settings, resolve_controller, settings_class
    from pneumarm.experiment.run import RunSettings
    from pneumarm.simulation.sensors import SensorSettings

    # controller.<joint>.<setting> sets a field of the controller's per-joint settings dataclass
    # (its SETTINGS; the PWM cascade's CascadeSettings, also the default for controllers without).
    controller_class = resolve_controller(controller)
    declared = settings_class(controller_class) or CascadeSettings
    actuator_fields = {f.name for f in dataclasses.fields(ActuatorParameters)} - {"joint", "valve"}
    cascade_fields = {f.name for f in dataclasses.fields(declared)}
    run_fields = {f.name for f in dataclasses.fields(RunSettings)} - {"sensors", "native"}
    sensor_fields = {f.name for f in dataclasses.fields(SensorSettings)}
    types = {**_field_types(RunSettings), **{f"sensors.{k}": t for k, t in _field_types(SensorSettings).items()},
             **{f"cascade.{k}": t for k, t in _field_types(declared).items()},
             **{f"actuator.{k}": t for k, t in _field_types(ActuatorParameters).items()}}
    option_types = controller_options(controller)
    run: dict[str, Any] = {}
    sensors: dict[str, Any] = {}
    cascades = dict(model.cascades) if declared is CascadeSettings else controller_settings(controller_class, model)
    settable = tuple(cascades) if declared is CascadeSettings else tuple(model.joints)
    changes: dict[str, dict[str, Any]] = {}
    options: dict[str, Any] = {}
    masses: dict[str, Any] = {}
    for item in assignments:
        key, sep, text = item.partition("=")
        if not sep:
            raise ParameterError(f"--set {item!r}: must be PARAM=VALUE")
        parts = key.split(".")
        if len(parts) == 1 and key in run_fields:
            run[key] = _typed(text, types[key], key)
        elif key == "pwm_sampling":  # a model-wide choice: set it on every joint
            for joint in model.parameters:
                changes.setdefault(joint, {})[key] = _typed(text, types[f"actuator.{key}"], key)
        elif len(parts) == 2 and parts[0] == "sensors" and parts[1] in sensor_fields:
            sensors[parts[1]] = _typed(text, types[key], key)
        elif len(parts) == 2 and parts[0] == "controller" and parts[1] in option_types:
            options[parts[1]] = _typed(text, option_types[parts[1]], key)
        elif len(parts) == 2 and parts[0] == "controller" and parts[1] in CONTROLLER_OPTIONS + settable:
            listed = ", ".join(sorted(option_types)) or "(none)"
            if parts[1] in settable:
                raise ParameterError(f"--set {key!r}: a joint's setting is controller.{parts[1]}.<"
                                     f"{'|'.join(sorted(cascade_fields))}>; options of controller {controller!r}: "
                                     f"{listed}")
            raise ParameterError(f"--set {key!r}: {parts[1]!r} is not an option of controller {controller!r}; its "
                                 f"options: {listed}")
        elif len(parts) == 3 and parts[0] == "controller" and parts[1] in settable and parts[2] in cascade_fields:
            value = _typed(text, types[f"cascade.{parts[2]}"], key)
            current = cascades[parts[1]] if parts[1] in cascades else declared()
            cascades[parts[1]] = dataclasses.replace(current, **{parts[2]: value})
        elif len(parts) == 2 and parts[0] in model.parameters and parts[1] in actuator_fields:
            changes.setdefault(parts[0], {})[parts[1]] = _typed(text, types[f"actuator.{parts[1]}"], key)
        elif len(parts) == 3 and parts[0] == "scene" and parts[2] == "mass":
            masses[parts[1]] = _typed(text, "float", key)
        else:
            raise ParameterError(
                f"--set {key!r}: must be one of {sorted(run_fields)}, pwm_sampling, "
                f"sensors.<{'|'.join(sorted(sensor_fields))}>, "
                f"controller.<joint>.<{'|'.join(sorted(cascade_fields))}>, "
                f"controller.<{'|'.join(sorted(option_types))}> (options of controller {controller!r}), "
                f"scene.<body>.mass, or <joint>.<actuator parameter> "
                f"with joint in {list(model.joints)}")
    if changes:
        model = model.with_parameters(**{j: dataclasses.replace(model.parameters[j], **c)
                                         for j, c in changes.items()})
    if masses:
        from pneumarm.model.loader import with_body_masses

        model = with_body_masses(model, masses)
    if sensors:
        run["sensors"] = SensorSettings(**sensors)
    return model, run, cascades, options


def parse_options(assignments: list[str]) -> dict[str, Any]:
    """Controller constructor options from ``--controller-option NAME=VALUE`` items.

    The names are checked later, against the controller's constructor
    (:mod:`pneumarm.control.registry`).
    """
    options: dict[str, Any] = {}
    for item in assignments:
        name, sep, text = item.partition("=")
        if not sep or not name.isidentifier():
            raise ParameterError(f"--controller-option {item!r}: must be NAME=VALUE with NAME a keyword "
                                 "of the controller's constructor")
        options[name] = number_or_text(text)
    return options
