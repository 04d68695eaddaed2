"""``KEY=VALUE`` assignments of ``--set``, ``--controller-option`` and study grids, checked and applied.

One parser for every place that takes them (``pneumarm run``, ``view``, ``sweep`` and
:mod:`pneumarm.study`). The keys are those of :mod:`pneumarm.experiment.parameters`: every
actuator and valve parameter by its path in ``pneumatics.toml``, controller settings per joint,
the controller's options, sensors, the run's settings and body masses.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Any

from pneumarm.errors import ParameterError
from pneumarm.experiment.parameters import controller_options

if TYPE_CHECKING:
    from pneumarm.model.loader import PneumaticModel

__all__ = ["CONTROLLER_OPTIONS", "controller_options", "number_or_text", "parse_assignments", "parse_options"]

_LOG = logging.getLogger(__name__)  # under the CLI's "pneumarm" logger: -v shows each change


CONTROLLER_OPTIONS = ("friction_feedforward", "model_feedforward", "inertia_feedforward", "bias_feedforward",
                      "velocity_lead", "dead_band", "saturation_handling", "load_compensation", "supply_compensation",
                      "friction_adaptation")
"""Keyword options of the shipped controllers settable with ``--set controller.<option>=VALUE``."""


def number_or_text(text: str) -> Any:
    """A number if ``text`` reads as one, ``true``/``false`` as booleans, else the text itself."""
    if text in ("true", "false"):
        return text == "true"
    try:
        return float(text)
    except ValueError:
        return text


def _unknown(key: str, known: dict[str, Any], model: PneumaticModel, controller: str, settable: tuple[str, ...]
             ) -> ParameterError:
    """The error for a key no parameter has: the nearest keys and where to find them all."""
    from pneumarm.control.registry import default_controller as model_default
    from pneumarm.experiment.parameters import suggest

    parts = key.split(".")
    if len(parts) == 2 and parts[0] == "controller" and parts[1] in CONTROLLER_OPTIONS + settable:
        listed = ", ".join(sorted(p.field for p in known.values() if p.section == "option")) or "(none)"
        if parts[1] in settable:
            fields = "|".join(sorted({p.field for p in known.values() if p.section == "controller"}))
            return ParameterError(f"--set {key!r}: a joint's setting is controller.{parts[1]}.<{fields}>; "
                                  f"options of controller {controller!r}: {listed}")
        return ParameterError(f"--set {key!r}: {parts[1]!r} is not an option of controller {controller!r}; "
                              f"its options: {listed}")
    if len(parts) == 3 and parts[0] == "controller" and parts[1] in model.joints and not any(
            p.section == "controller" for p in known.values()):
        listed = ", ".join(sorted(p.field for p in known.values() if p.section == "option")) or "(none)"
        return ParameterError(f"--set {key!r}: controller {controller!r} takes no per-joint settings "
                              f"(controller.<joint>.<setting>); its options: {listed}")
    if len(parts) == 3 and parts[0] in model.joints and parts[1:] == ["valve", "model"]:
        return ParameterError(f"--set {key!r}: the valve model is chosen in pneumatics.toml "
                              f"([actuators.{parts[0]}.valve] model = ...), with the fields it needs")
    near = suggest(key, list(known))
    hint = f"did you mean {' or '.join([', '.join(near[:-1]), near[-1]] if len(near) > 1 else near)}? " if near else ""
    listing = f"pneumarm list --parameters {model.name}" + (
        "" if controller == model_default(model) else f" --controller {controller}")
    return ParameterError(f"--set {key!r}: no such key; {hint}(every key: {listing})")


def parse_assignments(assignments: list[str], model: PneumaticModel, controller: str | None = None, *,
                      recompile: bool = True
                      ) -> tuple[PneumaticModel, dict[str, Any], dict[str, Any], dict[str, Any]]:
    """Apply ``--set`` assignments; return (model, run settings, cascade settings, controller options).

    A key is any key of :func:`pneumarm.experiment.parameters.parameters` (``pneumarm list
    --parameters MODEL`` prints them), e.g. (SI values):
        ``<joint>.<actuator parameter>=VALUE``      e.g. ``extend.supply_pressure=4e5``
        ``<joint>.valve.<valve parameter>=VALUE``   e.g. ``extend.valve.fill_area=2.2e-6``
        ``<joint>.valve.<pair>=A,B`` or ``.0=A``    e.g. ``extend.valve.fill_discharge=0.5,0.001``
        ``controller.<joint>.<setting>=VALUE``      e.g. ``controller.extend.natural_frequency=10``
        ``controller.<option>=VALUE``               e.g. ``controller.bias_feedforward=false``
        ``sensors.<setting>=VALUE``                 e.g. ``sensors.position_noise=1e-5``
        ``control_period|timestep|integrator|settle_time|...=VALUE``
        ``pwm_sampling=latched|natural``            on every joint (``<joint>.pwm_sampling`` on one)
        ``scene.<body>.mass=VALUE``                 e.g. ``scene.object.mass=0.6`` (a payload), in [kg]
        ``supplies.<name>.<field>=VALUE``           e.g. ``supplies.line.volume=5e-4``
        ``<joint>.supply=NAME``                     e.g. ``lift.supply=line`` (the joint draws from it)

    Values are parsed by the type of their target: booleans only ``true``/``false``, integers
    only integers, numbers only numbers. The changes of one joint (or one settings object) are
    applied together with :func:`dataclasses.replace` at every nesting level, so their
    validation sees them all at once.

    ``controller`` names the controller whose settings and options the keys reach (None: the
    model's default, :func:`pneumarm.control.registry.default_controller`).

    ``recompile=False`` sets actuator parameters and body masses on a copy of ``model``'s
    compiled model instead of compiling the MJCF again, where the change allows it
    (:meth:`~pneumarm.model.loader.PneumaticModel.repacked`); the same model, bit for
    bit, when ``model`` is as loaded.

    Raises:
        ParameterError: naming the assignment and what it must be; for an unknown key, the
            nearest keys.
    """
    from pneumarm.actuator.parameter_paths import parse_text, replace_paths
    from pneumarm.actuator.parameters import CascadeSettings
    from pneumarm.control.registry import controller_settings, default_controller, resolve_controller, settings_class
    from pneumarm.experiment.parameters import parameters
    from pneumarm.experiment.run import RunSettings
    from pneumarm.simulation.sensors import SensorSettings

    controller = controller or default_controller(model)
    controller_class = resolve_controller(controller)
    declared = settings_class(controller_class) or CascadeSettings
    cascades = dict(model.cascades) if declared is CascadeSettings else controller_settings(controller_class, model)
    known = parameters(model, controller, cascades=cascades)
    settable = tuple(cascades) if declared is CascadeSettings else tuple(model.joints)
    run: dict[str, Any] = {}
    sensors: dict[str, Any] = {}
    joint_changes: dict[str, dict[str, Any]] = {}
    setting_changes: dict[str, dict[str, Any]] = {}
    options: dict[str, Any] = {}
    masses: dict[str, Any] = {}
    supply_changes: dict[str, dict[str, Any]] = {}
    for item in assignments:
        key, sep, text = item.partition("=")
        if not sep:
            raise ParameterError(f"--set {item!r}: must be PARAM=VALUE")
        target = known.get(key)
        if target is None:
            parts = key.split(".")
            if len(parts) == 3 and parts[0] == "scene" and parts[2] == "mass":
                masses[parts[1]] = parse_text(text, "float", key)  # a body without mass: with_body_masses says why
                continue
            raise _unknown(key, known, model, controller, settable)
        value = parse_text(text, target.kind, key, len(target.value) if isinstance(target.value, tuple) else 2)
        _LOG.debug("--set %s = %r (was %r)", key, value, target.value)
        if target.section == "actuator":
            joint_changes.setdefault(str(target.joint), {})[target.field] = value
        elif target.section == "all_joints":  # a model-wide choice: set it on every joint
            for joint in model.parameters:
                joint_changes.setdefault(joint, {})[target.field] = value
        elif target.section == "controller":
            setting_changes.setdefault(str(target.joint), {})[target.field] = value
        elif target.section == "option":
            options[target.field] = value
        elif target.section == "run" and target.field.startswith("sensors."):
            sensors[target.field.partition(".")[2]] = value
        elif target.section == "run":
            run[target.field] = value
        elif target.section == "supply":
            supply_changes.setdefault(str(target.joint), {})[target.field] = value
        else:  # scene
            masses[str(target.joint)] = value
    for joint, changes in setting_changes.items():
        cascades[joint] = replace_paths(cascades[joint] if joint in cascades else declared(), changes)
    if joint_changes or supply_changes:
        replaced = {}
        for joint, changes in joint_changes.items():
            try:
                replaced[joint] = replace_paths(model.parameters[joint], changes)
            except ParameterError as error:  # a valve's message does not name its joint
                raise (error if f"[{joint}]" in str(error) else ParameterError(f"joint {joint!r}: {error}")) from None
        supplies = {}
        for name, changes in supply_changes.items():
            try:
                supplies[name] = replace_paths(model.supplies[name], changes)
            except ParameterError as error:
                raise ParameterError(f"supplies.{name}: {error}") from None
        # Together: a member's supply_pressure and its supply's set point are checked as a pair.
        if recompile or supplies:
            model = model.with_changes(parameters=replaced, supplies=supplies)
        else:
            model = model.repacked(**replaced)
    if masses:
        from pneumarm.model.loader import with_body_masses

        model = with_body_masses(model, masses, recompile=recompile)
    if sensors:
        run["sensors"] = SensorSettings(**sensors)
    RunSettings(**run)  # their ranges checked now, naming the setting
    return model, run, cascades, options


def parse_options(assignments: list[str]) -> dict[str, Any]:
    """Controller constructor options from ``--controller-option NAME=VALUE`` items.

    The names are checked later, against the controller's constructor
    (:mod:`pneumarm.control.registry`). A value with commas is a list
    (``load_compensation=lift,extend``).
    """
    options: dict[str, Any] = {}
    for item in assignments:
        name, sep, text = item.partition("=")
        if not sep or not name.isidentifier():
            raise ParameterError(f"--controller-option {item!r}: must be NAME=VALUE with NAME a keyword "
                                 "of the controller's constructor")
        options[name] = [number_or_text(part) for part in text.split(",")] if "," in text else number_or_text(text)
    return options
