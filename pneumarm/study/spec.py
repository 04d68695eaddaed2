"""A study's definition and the cases it expands to.

A :class:`Study` says what to run (targets), with which controllers, over which parameters:
``grid`` keys combine as a Cartesian product, ``random`` keys are drawn uniformly between their
bounds (seeded; a Latin hypercube when there are several), and every case is repeated
``repeat`` times with sensor-noise seeds ``seed``, ``seed + 1``, ... (Monte Carlo). A key is
anything ``pneumarm run --set`` accepts; ``"k1,k2"`` sets several keys to the same value (e.g.
one shop-air supply for several joints). ``params`` names ``pneumatics.toml`` fragments
(:mod:`pneumarm.experiment.parameter_file`) applied before ``set``. :func:`expand` lists the
cases in a fixed order, each with a key that hashes its whole definition (the parameter files'
contents included) and the package version, so a rerun recognises the cases it has already
finished.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pneumarm.errors import ParameterError
from pneumarm.study.target import Target, parse_target

__all__ = ["Case", "Study", "expand", "params_assignments", "params_path", "value_text"]

_SEED_KEY = "sensors.seed"


def value_text(value: Any) -> str:
    """A value as ``--set`` text: booleans as true/false, floats round-tripping exactly."""
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, str):
        return value
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):  # NumPy scalars too: repr(np.float64(1.5)) is not "1.5"
        return repr(float(value))
    raise ParameterError(f"value {value!r}: must be a number, a boolean or a string")


def parse_value(key: str, text: str) -> Any:
    """The value ``--set`` parses from ``text`` (as stored in the table's parameter column)."""
    from pneumarm.experiment.assignments import number_or_text

    value = number_or_text(text)
    if key.endswith("seed") and isinstance(value, float) and value.is_integer():
        return int(value)
    return value


def _keys(key: str, where: str) -> tuple[str, ...]:
    keys = tuple(k.strip() for k in key.split(","))
    if not all(keys) or any("=" in k or " " in k for k in keys):
        raise ParameterError(f"{where} key {key!r}: must be a --set key or several joined by commas "
                             "(e.g. extend.supply_pressure or lift.supply_pressure,base_yaw.supply_pressure)")
    return keys


@dataclass(frozen=True, kw_only=True)
class Study:
    """What a study runs (validated on construction; keys and values are checked by the runner).

    Attributes:
        targets: Step protocols ``step:START:SIZE_M``, motion names or files, or Motion objects.
        controllers: Controller names or import paths ``package.module:Class``; none (the
            default): each target's model's own (:func:`pneumarm.control.registry.default_controller`:
            its ``controller`` key, else the PWM cascade).
        grid: Swept key -> its values (a Cartesian product over keys).
        random: Key -> (low, high) bounds of uniform draws.
        samples: Number of random draws (required with ``random``).
        seed: Seed of the random draws and of the sensor noise (repeat r uses seed + r).
        repeat: Runs of every case with different sensor-noise seeds.
        set: Fixed ``KEY=VALUE`` assignments applied to every case (before the swept ones).
        params: Parameter files (``pneumatics.toml`` fragments, ``pneumarm sweep --params``)
            applied to every case in order, before ``set`` (which, like a swept key, overrides
            them). Their contents are part of every case's key; a relative path is resolved
            against ``base`` first.
        controller_options: Constructor options of the controllers: ``name -> value`` for every
            controller, ``controller -> {name: value}`` for that controller only (it wins over a
            shared one of the same name), e.g. an option only one of the compared controllers has.
        description: Free text.
        base: Folder against which relative motion paths (and ``model``) are resolved first (a
            study file's).
        model: The model every target runs on (a shipped model's name or a model folder), or
            None: each target runs on its own (a motion on the one it runs on, a step protocol
            on ``single_axis``). Another model needs the joints the targets use.
    """

    targets: Sequence[Any]
    controllers: Sequence[str] = ()
    grid: Mapping[str, Sequence[Any]] = field(default_factory=dict)
    random: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    samples: int = 0
    seed: int = 0
    repeat: int = 1
    set: Sequence[str] = ()
    params: Sequence[str | Path] = ()
    controller_options: Mapping[str, Any] = field(default_factory=dict)
    description: str = ""
    base: Path | None = None
    model: str | Path | None = None

    def __post_init__(self) -> None:
        targets = tuple(self.targets) if not isinstance(self.targets, str) else (self.targets,)
        if not targets:
            raise ParameterError("Study.targets = (): must name at least one target")
        controllers = (self.controllers,) if isinstance(self.controllers, str) else tuple(self.controllers)
        if not all(isinstance(c, str) and c for c in controllers):
            raise ParameterError(f"Study.controllers = {self.controllers!r}: must be one or more controller names "
                                 "or import paths")
        if len(set(controllers)) != len(controllers):
            raise ParameterError(f"Study.controllers = {list(controllers)}: names a controller twice")
        object.__setattr__(self, "targets", targets)
        object.__setattr__(self, "controllers", controllers)
        for name in ("samples", "seed", "repeat"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < (1 if name == "repeat" else 0):
                raise ParameterError(f"Study.{name} = {value!r}: must be an integer >= "
                                     f"{1 if name == 'repeat' else 0}")
        grid = {}
        for key, values in dict(self.grid).items():
            _keys(key, "grid")
            values = (values,) if isinstance(values, (str, int, float)) else tuple(values)
            if not values:
                raise ParameterError(f"Study.grid[{key!r}] = []: must list at least one value")
            texts = tuple(value_text(v) for v in values)
            if len(set(texts)) != len(texts):
                raise ParameterError(f"Study.grid[{key!r}] = {list(texts)}: lists a value twice")
            grid[key] = texts
        random = {}
        for key, bounds in dict(self.random).items():
            _keys(key, "random")
            try:
                low, high = (float(b) for b in bounds)
            except (TypeError, ValueError):
                raise ParameterError(f"Study.random[{key!r}] = {bounds!r}: must be (LOW, HIGH)") from None
            if not (math.isfinite(low) and math.isfinite(high) and low < high):
                raise ParameterError(f"Study.random[{key!r}] = ({low!r}, {high!r}): must be finite with LOW < HIGH")
            random[key] = (low, high)
        if random and self.samples < 1:
            raise ParameterError(f"Study.samples = {self.samples}: must be >= 1 with random keys {list(random)}")
        if self.samples and not random:
            raise ParameterError(f"Study.samples = {self.samples}: random draws need at least one random key")
        object.__setattr__(self, "grid", grid)
        object.__setattr__(self, "random", random)
        fixed = tuple(self.set)
        for item in fixed:
            if not isinstance(item, str) or "=" not in item:
                raise ParameterError(f"Study.set item {item!r}: must be KEY=VALUE")
        object.__setattr__(self, "set", fixed)
        files = (self.params,) if isinstance(self.params, (str, Path)) else tuple(self.params)
        if not all(isinstance(f, (str, Path)) and str(f) for f in files):
            raise ParameterError(f"Study.params = {self.params!r}: must be paths of parameter files (.toml)")
        object.__setattr__(self, "params", files)
        swept = [k for group in (*grid, *random) for k in _keys(group, "swept")]
        duplicated = sorted({k for k in swept if swept.count(k) > 1}
                            | {k for k in swept if k in {i.partition("=")[0] for i in fixed}})
        if duplicated:
            raise ParameterError(f"Study: keys {duplicated} are given more than once (grid, random, set)")
        if self.repeat > 1 and (_SEED_KEY in swept or any(i.startswith(_SEED_KEY + "=") for i in fixed)):
            raise ParameterError(f"Study.repeat = {self.repeat}: repeats draw their own {_SEED_KEY}; do not set it")
        options = {}
        for name, value in dict(self.controller_options).items():
            if isinstance(value, Mapping):
                if controllers and name not in controllers:  # none named: the models' own, not known here
                    raise ParameterError(f"Study.controller_options[{name!r}]: a table of options must be named "
                                         f"after one of the study's controllers {list(controllers)}")
                value = dict(value)
            options[name] = value
        object.__setattr__(self, "controller_options", options)
        if not isinstance(self.description, str):
            raise ParameterError(f"Study.description = {self.description!r}: must be a string")
        if self.model is not None and (not isinstance(self.model, (str, Path)) or not str(self.model)):
            raise ParameterError(f"Study.model = {self.model!r}: must be a model name or a model folder")

    @property
    def dimensions(self) -> tuple[str, ...]:
        """The swept dimensions as written (``"k1,k2"`` for linked keys), grid then random."""
        return (*self.grid, *self.random)


@dataclass(frozen=True)
class Case:
    """One run of a study.

    Attributes:
        number: Position in the study (1-based).
        target: What it runs.
        controller: Controller name or import path.
        controller_options: Constructor options, sorted by name.
        assignments: ``KEY=VALUE`` items in the order they apply (parameter files, fixed, swept,
            seed).
        parameters: Swept key -> value, as the table's columns show them.
        repeat: Repeat index (0-based).
        seed: Sensor-noise seed in effect (None if the study sets it).
        key: Hash of the definition and the package version.
    """

    number: int
    target: Target
    controller: str
    controller_options: tuple[tuple[str, Any], ...]
    assignments: tuple[str, ...]
    parameters: tuple[tuple[str, Any], ...]
    repeat: int
    seed: int | None
    key: str


def params_path(path: str | Path, base: Path | None) -> Path:
    """A study's parameter file: relative to ``base`` first (a study file's folder), else as written."""
    candidate = base / path if base is not None and not Path(path).is_absolute() else None
    return candidate if candidate is not None and candidate.is_file() else Path(path)


def params_assignments(study: Study) -> list[tuple[Path, list[str]]]:
    """Each of the study's parameter files with its ``--set`` items (checked against each model by the runner)."""
    from pneumarm.experiment.parameter_file import read_fragment

    found = []
    for path in study.params:
        resolved = params_path(path, study.base)
        found.append((resolved, [e.assignment for e in read_fragment(resolved)  # the valve model: the runner checks it
                                 if e.key.split(".")[1:] != ["valve", "model"]]))
    return found


def _random_points(study: Study) -> list[tuple[float, ...]]:
    if not study.random:
        return [()]
    rng = np.random.default_rng(study.seed)
    bounds = np.array(list(study.random.values()))
    if len(bounds) == 1:
        unit = rng.uniform(size=(study.samples, 1))
    else:
        from scipy.stats import qmc

        unit = qmc.LatinHypercube(d=len(bounds), seed=rng).random(study.samples)
    points = bounds[:, 0] + unit * (bounds[:, 1] - bounds[:, 0])
    return [tuple(float(x) for x in row) for row in points]


def _case_key(target: Target, controller: str, options: tuple[tuple[str, Any], ...],
              assignments: tuple[str, ...]) -> str:
    from pneumarm import __version__

    text = json.dumps([target.fingerprint, controller, [[k, repr(v)] for k, v in options], list(assignments),
                       __version__])
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def study_model_folder(model: str | Path, base: Path | None) -> Path:
    """The folder of a study's ``model``: a folder relative to ``base`` first, else as written.

    Raises:
        ParameterError: if it names neither a shipped model nor a model folder.
    """
    from pneumarm.model.loader import model_folder

    candidate = base / model if base is not None and not Path(model).is_absolute() else None
    if candidate is not None and (candidate / "pneumatics.toml").is_file():
        return model_folder(candidate)
    return model_folder(model)


def _on_study_model(targets: list[Target], model: str | Path, base: Path | None) -> list[Target]:
    """Every target on the study's model (a target already on it is left as it is: same case keys)."""
    from pneumarm.experiment.motion_model import model_reference
    from pneumarm.model.loader import model_folder
    from pneumarm.study.target import on_model

    folder = study_model_folder(model, base).resolve()
    reference = model_reference(folder)
    moved = []
    for target in targets:
        try:
            own = model_folder(target.model).resolve()
        except ParameterError:  # a Python motion naming a model that is not there: the study's decides
            own = None
        moved.append(target if own == folder else on_model(target, reference))
    return moved


def _own_controller(model: str) -> str:
    """The controller a target on ``model`` runs with when the study names none: the model's own."""
    from pneumarm.control.registry import default_controller

    return default_controller(model)


def expand(study: Study) -> list[Case]:
    """The study's cases: targets x controllers x grid x random draws x repeats, in that order.

    A study that names no controllers runs each target with its model's own.

    Raises:
        ParameterError: for an unknown target or a parameter file that is not a fragment of a
            ``pneumatics.toml`` (keys and values are checked by the runner).
    """
    targets = [parse_target(t, study.base) for t in study.targets]
    if study.model is not None:
        targets = _on_study_model(targets, study.model, study.base)
    shared = {k: v for k, v in study.controller_options.items() if not isinstance(v, Mapping)}
    fixed = [item for _, items in params_assignments(study) for item in items] + list(study.set)
    grid_axes = [[(key, text) for text in texts] for key, texts in study.grid.items()]
    random_keys = list(study.random)
    seeded = any(i.startswith(_SEED_KEY + "=") for i in study.set) or any(
        _SEED_KEY in _keys(k, "swept") for k in study.dimensions)
    cases: list[Case] = []
    pairs = (itertools.product(targets, study.controllers) if study.controllers
             else ((target, _own_controller(target.model)) for target in targets))
    for target, controller in pairs:
        own = study.controller_options.get(controller)
        options = tuple(sorted({**shared, **(own if isinstance(own, Mapping) else {})}.items()))
        for grid_point in itertools.product(*grid_axes):
            for draw in _random_points(study):
                swept = list(grid_point) + [(k, repr(x)) for k, x in zip(random_keys, draw)]
                for r in range(study.repeat):
                    items = list(fixed)
                    parameters = []
                    for group, text in swept:
                        for key in _keys(group, "swept"):
                            items.append(f"{key}={text}")
                            parameters.append((key, parse_value(key, text)))
                    seed = None if seeded else study.seed + r
                    if seed is not None:
                        items.append(f"{_SEED_KEY}={seed}")
                    assignments = tuple(items)
                    cases.append(Case(number=len(cases) + 1, target=target, controller=controller,
                                      controller_options=options, assignments=assignments,
                                      parameters=tuple(parameters), repeat=r, seed=seed,
                                      key=_case_key(target, controller, options, assignments)))
    return cases
