"""Study files: a versioned TOML format (``docs/study-format.md``), read into a :class:`Study`.

Every field is checked before anything runs; messages name the file, the field and the
allowed values, e.g. ``"fig8.toml: grid.controller.extend.natural_frequency = []: must list
at least one value"``. Relative motion paths are resolved against the file's folder first.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from pneumarm.errors import ParameterError
from pneumarm.study.spec import Study, value_text

__all__ = ["FORMAT", "VERSION", "StudyFileError", "declared_model", "find_study", "is_study_file", "load_study",
           "shipped_studies"]

FORMAT = "pneumarm-study"
VERSION = 1
_KEYS = ("format", "version", "description", "target", "targets", "controllers", "grid", "random", "samples",
         "seed", "repeat", "set", "controller_options", "model")


class StudyFileError(ParameterError):
    """A study file is invalid (the message names the file and the field)."""


def _read(path: Path) -> dict[str, Any]:
    try:
        with path.open("rb") as stream:
            return tomllib.load(stream)
    except (OSError, tomllib.TOMLDecodeError) as error:
        raise StudyFileError(f"{path}: {error}") from None


def shipped_studies() -> dict[str, Path]:
    """Shipped study files by name (``models/<model>/studies/<name>.toml``)."""
    from pneumarm.model.loader import models_root

    return {p.stem: p for p in sorted(models_root().glob("*/studies/*.toml"))}


def find_study(name: str | Path) -> Path | None:
    """The study file ``name`` names (a path, or a shipped study's name), or None if it names none."""
    if is_study_file(name):
        return Path(name)
    return shipped_studies().get(str(name))


def is_study_file(path: str | Path) -> bool:
    """Whether ``path`` is a TOML file whose ``format`` is ``"pneumarm-study"``."""
    path = Path(path)
    if path.suffix != ".toml" or not path.is_file():
        return False
    try:
        return _read(path).get("format") == FORMAT
    except StudyFileError:
        return False


def _table(where: str, name: str, value: Any) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise StudyFileError(f"{where}: {name} = {value!r}: must be a table")
    return value


def _scalar(where: str, field: str, value: Any) -> Any:
    if isinstance(value, (bool, int, float, str)):
        return value
    raise StudyFileError(f"{where}: {field} = {value!r}: must be a number, boolean or string")


def declared_model(path: str | Path, document: dict[str, Any] | None = None) -> str | None:
    """The ``model`` a study file names (None if it names none).

    Raises:
        StudyFileError: if it is not a non-empty string.
    """
    path = Path(path)
    model = (_read(path) if document is None else document).get("model")
    if model is not None and (not isinstance(model, str) or not model):
        raise StudyFileError(f"{path.name}: model = {model!r}: must be a shipped model's name or a model folder "
                             "(relative to the study file)")
    return model


def load_study(path: str | Path) -> Study:
    """Read and validate a study file.

    Raises:
        StudyFileError: naming the file and the field for any invalid entry.
    """
    path = Path(path)
    doc = _read(path)
    where = path.name
    unknown = sorted(set(doc) - set(_KEYS))
    if unknown:
        raise StudyFileError(f"{where}: unknown keys {unknown}: allowed {list(_KEYS)}")
    if doc.get("format") != FORMAT:
        raise StudyFileError(f"{where}: format = {doc.get('format')!r}: must be {FORMAT!r}")
    if doc.get("version") != VERSION or isinstance(doc.get("version"), bool):
        raise StudyFileError(f"{where}: version = {doc.get('version')!r}: must be {VERSION}")
    if ("target" in doc) == ("targets" in doc):
        raise StudyFileError(f"{where}: give exactly one of target = \"...\" or targets = [...]")
    targets = [doc["target"]] if "target" in doc else doc["targets"]
    if not isinstance(targets, list) or not targets or not all(isinstance(t, str) and t for t in targets):
        raise StudyFileError(f"{where}: targets = {targets!r}: must be one or more step:START:SIZE_M, motion "
                             "names or motion files")
    controllers = doc.get("controllers", [])  # none: each target's model's own
    if isinstance(controllers, str):
        controllers = [controllers]
    if not isinstance(controllers, list) or ("controllers" in doc and not controllers) or not all(
            isinstance(c, str) for c in controllers):
        raise StudyFileError(f"{where}: controllers = {controllers!r}: must be a list of controller names or "
                             "import paths 'package.module:Class'")
    grid = {}
    for key, values in _table(where, "grid", doc.get("grid", {})).items():
        values = values if isinstance(values, list) else [values]
        grid[key] = [_scalar(where, f"grid.{key}", v) for v in values]
    random = {}
    for key, bounds in _table(where, "random", doc.get("random", {})).items():
        if (not isinstance(bounds, list) or len(bounds) != 2
                or not all(isinstance(b, (int, float)) and not isinstance(b, bool) for b in bounds)):
            raise StudyFileError(f"{where}: random.{key} = {bounds!r}: must be [LOW, HIGH]")
        random[key] = (float(bounds[0]), float(bounds[1]))
    fixed = [f"{key}={value_text(_scalar(where, f'set.{key}', value))}"
             for key, value in _table(where, "set", doc.get("set", {})).items()]
    options: dict[str, Any] = {}
    for k, v in _table(where, "controller_options", doc.get("controller_options", {})).items():
        # [controller_options.<controller>]: options of that controller only
        options[k] = ({n: _scalar(where, f"controller_options.{k}.{n}", x) for n, x in v.items()}
                      if isinstance(v, dict) else _scalar(where, f"controller_options.{k}", v))
    numbers: dict[str, Any] = {}
    for name, default in (("samples", 0), ("seed", 0), ("repeat", 1)):
        value = doc.get(name, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise StudyFileError(f"{where}: {name} = {value!r}: must be an integer")
        numbers[name] = value
    description = doc.get("description", "")
    if not isinstance(description, str):
        raise StudyFileError(f"{where}: description = {description!r}: must be a string")
    model = declared_model(path, doc)
    if model is None:  # a study in a model folder's studies/ runs there (a copied folder's on the copy)
        from pneumarm.experiment.motion_model import home_folder, model_reference

        home = home_folder(path, "studies")
        model = None if home is None else model_reference(home)
    try:
        return Study(targets=targets, controllers=controllers, grid=grid, random=random, set=fixed,
                     controller_options=options, description=description, base=path.parent, model=model,
                     **numbers)
    except ParameterError as error:
        raise StudyFileError(f"{where}: {error}") from None
