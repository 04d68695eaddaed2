"""Finding controllers by name, by import path, or through installed packages' entry points.

A controller is named in one of three ways wherever pneumarm takes one (``run``, ``view``,
``sweep``, ``list``, :mod:`pneumarm.study`):

- a registered name, e.g. ``"pwm_cascade"``: a controller declared in the entry-point group
  :data:`ENTRY_POINT_GROUP` (``pneumarm.controllers``) by any installed distribution, pneumarm's
  own included (see ``[project.entry-points."pneumarm.controllers"]`` in its ``pyproject.toml``),
  or one added at run time with :func:`register_controller`;
- an import path ``package.module:Class``, imported on demand.

A third-party package adds a controller to every command by declaring, in its own
``pyproject.toml``::

    [project.entry-points."pneumarm.controllers"]
    my_controller = "my_package.module:MyController"

Options are checked against the class's constructor before anything runs, so a misspelt option
is refused with the list of the options the class accepts.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import sys
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from pneumarm.control.protocol import Controller
from pneumarm.errors import ParameterError

if TYPE_CHECKING:
    from pneumarm.model.loader import PneumaticModel

__all__ = ["DEFAULT_CONTROLLER", "ENTRY_POINT_GROUP", "SETTINGS_TABLE", "available_controllers", "check_options",
           "controller_options", "controller_settings", "default_controller", "make_controller", "register_controller",
           "resolve_controller", "settings_class"]

SETTINGS_TABLE = "controller_settings"
"""Top-level table of a model's ``pneumatics.toml`` holding per-joint settings of any controller:
``[controller_settings.<controller name>.<joint>]``. (The PWM cascade's are ``[controllers.<joint>]``.)"""

DEFAULT_CONTROLLER = "pwm_cascade"
"""The controller a run uses when none is named and its model declares none: the paper's PWM cascade."""

ENTRY_POINT_GROUP = "pneumarm.controllers"
"""Entry-point group through which installed packages register controllers."""


_SCANNED: dict[tuple[str, ...], dict[str, metadata.EntryPoint]] = {}


def _entry_points() -> dict[str, metadata.EntryPoint]:
    # Scanning every installed distribution takes tens of ms and a study resolves its
    # controllers for every case: scan once per import path (a changed sys.path rescans).
    key = tuple(sys.path)
    if key not in _SCANNED:
        _SCANNED[key] = _scan_entry_points()
    return _SCANNED[key]


def _scan_entry_points() -> dict[str, metadata.EntryPoint]:
    points: dict[str, metadata.EntryPoint] = {}
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        if ep.name in points and points[ep.name].value != ep.value:
            # Two installed packages claim one name: refuse rather than pick one silently.
            raise ParameterError(f"controller name {ep.name!r} is registered twice in {ENTRY_POINT_GROUP!r}: "
                                 f"{points[ep.name].value!r} and {ep.value!r}; uninstall one")
        points[ep.name] = ep
    return points


_RUNTIME: dict[str, type[Controller]] = {}
"""Controllers registered in this process by :func:`register_controller`."""


def register_controller(cls: type[Controller], name: str | None = None) -> None:
    """Make ``cls`` available by ``name`` (default ``cls.name``) in this process.

    A class registered this way exists only in the process that registered it: for a study with
    several workers or on Ray, name it by import path or declare an entry point instead.

    Raises:
        ParameterError: if the name is empty or already taken by another class.
    """
    key = name if name is not None else getattr(cls, "name", "")
    if not isinstance(key, str) or not key:
        raise ParameterError(f"controller name = {key!r}: must be a non-empty string (give name= or cls.name)")
    known = _RUNTIME.get(key)
    points = _entry_points()
    if key in points:
        raise ParameterError(f"controller name {key!r}: already registered as {points[key].value!r}")
    if known is not None and known is not cls:
        raise ParameterError(f"controller name {key!r}: already registered as "
                             f"{known.__module__}:{known.__qualname__!r}")
    _RUNTIME[key] = cls


def _runtime_registry() -> dict[str, type[Controller]]:
    return dict(_RUNTIME)


def available_controllers() -> dict[str, str]:
    """Registered controller names, each with where it comes from (``module:Class``)."""
    names = {name: ep.value for name, ep in _entry_points().items()}
    for name, cls in _runtime_registry().items():
        names.setdefault(name, f"{cls.__module__}:{cls.__qualname__}")
    return dict(sorted(names.items()))


def _import_path(spec: str) -> object:
    module_name, _, attribute = spec.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as error:
        raise ParameterError(f"controller = {spec!r}: cannot import module {module_name!r} ({error})") from None
    target: object = module
    for part in attribute.split("."):
        if not hasattr(target, part):
            raise ParameterError(f"controller = {spec!r}: module {module_name!r} has no attribute {attribute!r}")
        target = getattr(target, part)
    return target


def resolve_controller(spec: str) -> type[Controller]:
    """The controller class named by ``spec``: a registered name or ``package.module:Class``.

    Raises:
        ParameterError: for an unknown name (listing the registered ones), a module that does not
            import, or an object that is not a class with ``reset`` and ``compute``.
    """
    if not isinstance(spec, str) or not spec:
        raise ParameterError(f"controller = {spec!r}: must be a registered name or 'package.module:Class'")
    cls: object
    if ":" in spec:
        cls = _import_path(spec)
    else:
        points = _entry_points()
        if spec in points:
            try:
                cls = points[spec].load()
            except Exception as error:  # a broken third-party package: say which
                raise ParameterError(f"controller = {spec!r}: entry point {points[spec].value!r} "
                                     f"failed to load ({type(error).__name__}: {error})") from None
        else:
            registry = _runtime_registry()
            if spec not in registry:
                raise ParameterError(f"controller = {spec!r}: must be one of {sorted(available_controllers())} "
                                     "or an import path 'package.module:Class'")
            cls = registry[spec]
    if not inspect.isclass(cls) or not all(callable(getattr(cls, m, None)) for m in ("reset", "compute")):
        raise ParameterError(f"controller = {spec!r}: {cls!r} must be a class with reset() and compute() "
                             "(pneumarm.control.protocol.Controller)")
    return cast("type[Controller]", cls)  # checked above: a class with the protocol's methods


def default_controller(model: PneumaticModel | str | Path) -> str:
    """The controller a run on ``model`` uses when none is named.

    The model's own (``controller = "..."`` at the top of its ``pneumatics.toml``, a variant's
    from its base unless it gives one), else :data:`DEFAULT_CONTROLLER`, the paper's cascade.

    Args:
        model: A loaded model, or a model's name or folder (its file is read, not compiled).

    Raises:
        ParameterError: naming the model's ``pneumatics.toml`` if the controller it declares is
            no registered name or importable class.
    """
    from pneumarm.model.loader import declared_controller, model_folder

    if isinstance(model, (str, Path)):
        declared, folder = declared_controller(model), model_folder(model)
    else:
        declared, folder = model.controller, model.folder
    if declared is None:
        return DEFAULT_CONTROLLER
    try:
        resolve_controller(declared)
    except ParameterError as error:
        reason = str(error).removeprefix(f"controller = {declared!r}: ")
        raise ParameterError(f"{folder / 'pneumatics.toml'}: controller = {declared!r}: {reason}") from None
    return declared


def controller_options(cls: type[Controller]) -> tuple[str, ...]:
    """Keyword options of a controller class's constructor (all of them if it takes ``**kwargs``)."""
    parameters = inspect.signature(cls).parameters.values()
    return tuple(p.name for p in parameters
                 if p.kind in (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY))


def _takes_any_keyword(cls: type[Controller]) -> bool:
    return any(p.kind is inspect.Parameter.VAR_KEYWORD for p in inspect.signature(cls).parameters.values())


def check_options(spec: str, options: dict[str, Any]) -> type[Controller]:
    """Resolve ``spec`` and check that its constructor accepts every name in ``options``.

    Returns:
        The controller class.

    Raises:
        ParameterError: naming the unknown option and the options the class accepts.
    """
    cls = resolve_controller(spec)
    if not _takes_any_keyword(cls):
        allowed = controller_options(cls)
        for name in options:
            if name not in allowed:
                raise ParameterError(f"controller {spec!r}: option {name!r}: must be one of {list(allowed)}")
    return cls


def make_controller(spec: str, **options: Any) -> Controller:
    """Instantiate the controller named by ``spec`` with keyword ``options``.

    Raises:
        ParameterError: for an unknown controller or option (see :func:`check_options`), or
            when the constructor rejects a value (its message is kept).
    """
    factory: Callable[..., Controller] = check_options(spec, options)
    try:
        return factory(**options)
    except ParameterError:
        raise
    except (TypeError, ValueError) as error:
        raise ParameterError(f"controller {spec!r}: {error}") from None


def make_configured_controller(spec: str, options: dict[str, Any], cascades: dict[str, Any],
                               model_cascades: dict[str, Any]) -> Controller:
    """Instantiate ``spec`` with ``options`` and, if it takes them, the per-joint ``cascades``.

    The ``controller.<joint>.<setting>`` keys of ``--set`` give per-joint
    :class:`pneumarm.actuator.parameters.CascadeSettings`; they reach a controller through its ``settings``
    constructor argument (the PWM cascade's).

    Args:
        spec: Registered name or import path.
        options: Constructor keyword options.
        cascades: Per-joint settings after ``--set`` changes.
        model_cascades: The model's shipped settings (to tell whether any were changed).

    Raises:
        ParameterError: if settings were changed for a controller that does not take ``settings``.
    """
    cls = check_options(spec, options)
    if "settings" in controller_options(cls) and "settings" not in options:
        options = {**options, "settings": cascades}
    elif cascades != model_cascades:
        changed = sorted(j for j in cascades if cascades[j] != model_cascades.get(j))
        raise ParameterError(f"controller {spec!r}: takes no per-joint settings, so controller.<joint>.<setting> "
                             f"(changed for {changed}) cannot apply; its options: {list(controller_options(cls))}")
    return make_controller(spec, **options)


def settings_class(cls: type[Controller]) -> type[Any] | None:
    """The frozen dataclass of per-joint settings a controller class declares (``SETTINGS``), or None.

    A controller that declares one takes ``settings: dict[str, SETTINGS]`` (by joint) in its
    constructor; the model's parameter file and ``--set controller.<joint>.<setting>`` fill it.
    """
    declared = getattr(cls, "SETTINGS", None)
    return declared if isinstance(declared, type) and dataclasses.is_dataclass(declared) else None


def controller_settings(cls: type[Controller], model: PneumaticModel) -> dict[str, Any]:
    """Per-joint settings of controller class ``cls`` from ``model``'s parameter file, by joint.

    The PWM cascade's (``SETTINGS`` is :class:`~pneumarm.actuator.parameters.CascadeSettings`) are the
    model's ``[controllers.<joint>]`` tables; any other controller's are its
    ``[controller_settings.<cls.name>.<joint>]`` tables, built into ``cls.SETTINGS``. Joints
    without a table get none (the controller's defaults apply).

    Raises:
        ParameterError: for a table naming a joint without an actuator, or a setting the
            dataclass does not have or rejects (the message names the table).
    """
    from pneumarm.actuator.parameters import CascadeSettings

    declared = settings_class(cls)
    if declared is None:
        return {}
    if declared is CascadeSettings:
        return dict(model.cascades)
    name = getattr(cls, "name", cls.__name__)
    where = f"{model.folder / 'pneumatics.toml'}: [{SETTINGS_TABLE}.{name}]"
    section = model.extra.get(SETTINGS_TABLE, {})
    tables = section.get(name, {}) if isinstance(section, dict) else None
    if not isinstance(tables, dict):
        raise ParameterError(f"{where}: must be a table of per-joint tables")
    unknown = sorted(set(tables) - set(model.joints))
    if unknown:
        raise ParameterError(f"{where}: names joints without actuators: {unknown}; allowed: {list(model.joints)}")
    fields = {f.name for f in dataclasses.fields(declared)}
    settings = {}
    for joint, table in tables.items():
        for key in table:
            if key not in fields:
                raise ParameterError(f"{where}.{joint}: {key!r}: must be one of {sorted(fields)}")
        try:
            settings[joint] = declared(**table)
        except (TypeError, ValueError) as error:
            raise ParameterError(f"{where}.{joint}: {error}") from None
    return settings
