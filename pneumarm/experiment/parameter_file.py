"""``--params FILE.toml``: a fragment of a ``pneumatics.toml`` applied over a model's parameters.

A fragment has the shape of a model's ``pneumatics.toml`` with any subset of its keys:
``[actuators.<joint>]`` tables with their nested ``valve``, ``leakage``, ``friction``, ``valve_dynamics``, ``tube`` and
``circuit`` tables, ``[controllers.<joint>]`` tables and ``[supplies.<name>]`` tables of the model's
declared shared supplies; ``schema = 1`` may be given. Each value becomes the
``--set`` assignment of its path (``extend.valve.fill_area=...``,
``controller.extend.natural_frequency=...``; docs/parameters.md), so it goes through the same
keys, parsing and validation as ``--set``. ``valve.model`` may only repeat the model's own valve
model: a fragment sets the fields of a valve, it does not swap the valve.

What the TOML value's type says is checked against the key's type (a quoted ``"2e-6"`` is no
number), and every message names the file and the TOML table the key came from.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pneumarm.errors import ParameterError

if TYPE_CHECKING:
    from pneumarm.model.loader import PneumaticModel

__all__ = ["FragmentEntry", "fragment_assignments", "read_fragment"]

_TABLES = {"actuators": "", "controllers": "controller.", "supplies": "supplies."}  # TOML table -> key prefix


@dataclass(frozen=True)
class FragmentEntry:
    """One value of a fragment.

    Attributes:
        key: Its ``--set`` key, e.g. ``extend.valve.fill_area``.
        value: The value as TOML gives it.
        table: The TOML table it stands in, e.g. ``[actuators.extend.valve]``.
        name: Its name in that table, e.g. ``fill_area``.
        file: The fragment's path.
    """

    key: str
    value: Any
    table: str
    name: str
    file: Path

    @property
    def where(self) -> str:
        """``fit.toml: [actuators.extend.valve] fill_area = 2e-06``: the entry as an error names it."""
        return f"{self.file}: {self.table} {self.name} = {self.value!r}"

    @property
    def assignment(self) -> str:
        """The entry as a ``--set`` item, ``KEY=VALUE``, the value exactly as TOML gives it."""
        return f"{self.key}={_text(self.value)}"


def _text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)  # round-trips exactly
    if isinstance(value, list):
        return ",".join(_text(x) for x in value)
    return str(value)


def _flatten(table: dict[str, Any], key: str, toml: str, file: Path) -> list[FragmentEntry]:
    found = []
    for name, value in table.items():
        if isinstance(value, dict):
            found.extend(_flatten(value, f"{key}.{name}", f"{toml}.{name}", file))
        else:
            found.append(FragmentEntry(key=f"{key}.{name}", value=value, table=f"[{toml}]", name=name, file=file))
    return found


def read_fragment(path: str | Path) -> list[FragmentEntry]:
    """The values of fragment ``path`` in file order (not yet checked against a model).

    Raises:
        ParameterError: naming the file, for a file that cannot be read or is not TOML, a
            ``schema`` other than 1, or anything but ``[actuators.<joint>]`` and
            ``[controllers.<joint>]`` tables.
    """
    path = Path(path)
    try:
        with path.open("rb") as stream:
            document = tomllib.load(stream)
    except OSError as error:
        raise ParameterError(f"--params {path}: cannot be read: {error.strerror or error}") from None
    except tomllib.TOMLDecodeError as error:
        raise ParameterError(f"--params {path}: not valid TOML: {error}") from None
    if "schema" in document and (document["schema"] != 1 or isinstance(document["schema"], bool)):
        raise ParameterError(f"{path}: schema = {document['schema']!r}: must be 1 (or left out)")
    other = sorted(set(document) - {"schema", *_TABLES})
    if other:
        raise ParameterError(f"{path}: {other}: a parameter file holds only [actuators.<joint>], "
                             "[controllers.<joint>] and [supplies.<name>] tables (and schema = 1); set anything "
                             "else with --set")
    entries = []
    for name, prefix in _TABLES.items():
        tables = document.get(name, {})
        if not isinstance(tables, dict):
            raise ParameterError(f"{path}: {name} = {tables!r}: must be [{name}.<joint>] tables")
        for joint, table in tables.items():
            if not isinstance(table, dict):
                raise ParameterError(f"{path}: {name}.{joint} = {table!r}: must be a [{name}.{joint}] table")
            entries.extend(_flatten(table, f"{prefix}{joint}", f"{name}.{joint}", path))
    return entries


def _type_error(entry: FragmentEntry, kind: str, length: int) -> str | None:
    """What is wrong with the TOML type of ``entry.value`` for a key of type ``kind`` (None: nothing)."""
    value = entry.value

    def number(x: Any) -> bool:
        return isinstance(x, (int, float)) and not isinstance(x, bool)

    if kind.startswith("tuple"):
        ok = isinstance(value, list) and len(value) == length and all(number(x) for x in value)
        return None if ok else f"must be a list of {length} numbers"
    wanted = {"float": (number(value), "a number (SI units)"),
              "int": (isinstance(value, int) and not isinstance(value, bool), "an integer"),
              "bool": (isinstance(value, bool), "true or false"),
              "str": (isinstance(value, str), "a string")}.get(kind)
    if wanted is None or wanted[0]:
        return None
    return f"must be {wanted[1]}"


def _checked(entries: list[FragmentEntry], model: PneumaticModel, controller: str | None) -> list[str]:
    """The entries' assignments, each key and type checked against the model's keys."""
    from pneumarm.experiment.assignments import parse_assignments
    from pneumarm.experiment.parameters import parameters

    known = parameters(model, controller)
    items = []
    for entry in entries:
        joint, _, rest = entry.key.partition(".")
        if rest == "valve.model" and joint in model.parameters:
            current = model.parameters[joint].valve.kind
            if entry.value != current:
                raise ParameterError(f"{entry.where}: joint {joint!r} of model {model.name!r} has valve model "
                                     f"{current!r}; a parameter file sets its fields and cannot change the model "
                                     "(choose the valve model in the model's pneumatics.toml)")
            continue  # the model's own valve model: nothing to set
        target = known.get(entry.key)
        if target is None:
            try:
                parse_assignments([entry.assignment], model, controller)
            except ParameterError as error:  # the message --set gives: the nearest keys
                raise ParameterError(f"{entry.where}: {error}") from None
            raise ParameterError(f"{entry.where}: {entry.key!r} is no parameter of a model's pneumatics.toml")
        problem = _type_error(entry, target.kind, len(target.value) if isinstance(target.value, tuple) else 2)
        if problem is not None:
            raise ParameterError(f"{entry.where}: {problem} (key {entry.key}, {target.unit})")
        items.append(entry.assignment)
    return items


def fragment_assignments(paths: list[str | Path] | tuple[str | Path, ...], model: PneumaticModel,
                         controller: str | None = None) -> list[str]:
    """The ``--set`` assignments of the fragments ``paths``, in order, checked against ``model``.

    Later files override earlier ones (their assignments come later); ``--set`` items appended
    after them override all. Each file is validated with the files before it, through
    :func:`pneumarm.experiment.assignments.parse_assignments`, so a value out of range is
    refused naming that file.

    Args:
        paths: The fragments (``--params``), in the order they apply.
        model: The model they apply to (their keys, types and valve models are its).
        controller: The controller whose per-joint settings ``[controllers.<joint>]`` sets
            (None: the model's default).

    Raises:
        ParameterError: naming the file (and the table and key) for an unreadable or non-TOML
            file, an unknown key (with the nearest keys), a value of the wrong type or out of
            range, or another valve model.
    """
    from pneumarm.experiment.assignments import parse_assignments

    items: list[str] = []
    for path in paths:
        own = _checked(read_fragment(path), model, controller)
        try:
            parse_assignments(items + own, model, controller)
        except ParameterError as error:
            raise ParameterError(f"--params {path}: {error}") from None
        items.extend(own)
    return items
