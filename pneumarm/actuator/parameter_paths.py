"""Fields of nested parameter dataclasses by dotted path: listed, parsed from text, replaced.

A path names a field inside a frozen dataclass the way a TOML table nests it: ``supply_pressure``,
``valve.fill_area``, ``valve.fill_discharge`` (a pair, set as ``0.5,0.001``) or one element of a
pair, ``valve.fill_discharge.0``. Any dataclass-valued field is walked into (a valve model, the
run's sensor settings), so a new field, or a new nested dataclass, is a new path with no change
here; its unit, range and description come from its ``field(metadata=spec(...))``
(:mod:`pneumarm._validate`), and fields without one are listed with an unknown unit and range.
:func:`replace_paths` applies values with :func:`dataclasses.replace` at every level, so every
level's ``__post_init__`` validates the result.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from pneumarm._validate import Spec, declared
from pneumarm.errors import ParameterError

__all__ = ["REQUIRED", "FieldPath", "field_paths", "parse_text", "replace_paths", "type_name"]

REQUIRED = "required"
"""The default of a field that has none: the parameter file must give it."""


def type_name(annotation: Any) -> str:
    """An annotation as text ("float", "bool | None"), whether or not it was postponed."""
    return annotation if isinstance(annotation, str) else getattr(annotation, "__name__", str(annotation))


@dataclass(frozen=True)
class FieldPath:
    """One settable field inside a dataclass object.

    Attributes:
        path: Dotted path from the root object (``valve.fill_discharge.0``).
        kind: Value type: "float", "int", "bool", "str" or "tuple[float, float]"
            (" | None" removed: a path always takes a value).
        spec: The field's declared unit, range and description (None: undeclared).
        value: Its current value.
        default: The dataclass default, or :data:`REQUIRED`.
        owner: The dataclass object holding the field (bounds that refer to other fields are
            resolved against it).
    """

    path: str
    kind: str
    spec: Spec | None
    value: Any
    default: Any
    owner: Any

    @property
    def unit(self) -> str:
        return "?" if self.spec is None else self.spec.unit

    @property
    def description(self) -> str:
        return "" if self.spec is None else self.spec.doc

    def allowed(self) -> str:
        """The allowed values as text, bounds on other fields resolved against the current values."""
        if self.spec is None:
            return "?"
        return self.spec.allowed(self.owner)


def _default(field: dataclasses.Field[Any]) -> Any:
    if field.default is not dataclasses.MISSING:
        return field.default
    if field.default_factory is not dataclasses.MISSING:
        return field.default_factory()
    return REQUIRED


def field_paths(obj: Any, prefix: str = "") -> list[FieldPath]:
    """Every settable field of dataclass instance ``obj`` and of the dataclasses inside it, in field order.

    A tuple field is listed as a whole and by element (``<path>.0``, ...). Fields declared with
    ``settable=False`` and ``init=False`` fields are left out, and so is an undeclared field
    holding None (an optional table not given, e.g. ``circuit.valve``).
    """
    found: list[FieldPath] = []
    for field in dataclasses.fields(obj):
        spec = declared(field)
        if not field.init or (spec is not None and not spec.settable):
            continue
        value = getattr(obj, field.name)
        if value is None and spec is None:  # an optional table the file does not give (a chamber-2 valve)
            continue
        path = f"{prefix}{field.name}"
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            found.extend(field_paths(value, path + "."))
            continue
        kind = type_name(field.type).replace(" | None", "")
        default = _default(field)
        found.append(FieldPath(path=path, kind=kind, spec=spec, value=value, default=default, owner=obj))
        if isinstance(value, tuple):
            items = spec.items if spec is not None else ()
            for i, element in enumerate(value):
                item_default = default[i] if isinstance(default, tuple) and i < len(default) else default
                found.append(FieldPath(path=f"{path}.{i}", kind=_element_kind(kind, i),
                                       spec=items[i] if i < len(items) else None, value=element,
                                       default=item_default, owner=obj))
    return found


def _element_kind(kind: str, index: int) -> str:
    inner = kind[kind.find("[") + 1:kind.rfind("]")] if "[" in kind else "float"
    parts = [p.strip() for p in inner.split(",")]
    return parts[index] if index < len(parts) else parts[-1]


def parse_text(text: str, kind: str, key: str, length: int = 2) -> Any:
    """``text`` as a value of type ``kind`` for ``--set key=text``.

    Booleans only ``true``/``false``, integers only integers, real numbers only numbers,
    tuples as ``length`` comma-separated numbers; strings as written.

    Raises:
        ParameterError: naming the assignment and what it must be.
    """
    if kind.startswith("tuple"):
        items = text.split(",")
        if len(items) != length:
            raise ParameterError(f"--set {key}={text!r}: must be {length} numbers separated by commas "
                                 f"(or set one with {key}.0=...)")
        return tuple(parse_text(item.strip(), _element_kind(kind, i), key) for i, item in enumerate(items))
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


def replace_paths(obj: Any, changes: Mapping[str, Any]) -> Any:
    """``obj`` with the fields at the given dotted paths replaced, one :func:`dataclasses.replace` per level.

    Changes of one object are applied together (so two fields whose ranges depend on each other
    can change at once); a whole tuple is applied before changes of its elements.

    Raises:
        ParameterError: from the validation of any level, or for a path ``obj`` has no field at.
    """
    direct: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    for path, value in changes.items():
        head, _, rest = path.partition(".")
        if not any(f.name == head for f in dataclasses.fields(obj)):
            raise ParameterError(f"{type(obj).__qualname__} has no field {head!r} (path {path!r})")
        if rest:
            nested.setdefault(head, {})[rest] = value
        else:
            direct[head] = value
    for head, inner in nested.items():
        current = direct.get(head, getattr(obj, head))
        if isinstance(current, tuple):
            items = list(current)
            for index, value in inner.items():
                if not index.isdigit() or int(index) >= len(items):
                    raise ParameterError(f"{head}.{index}: {head} has elements 0 to {len(items) - 1}")
                items[int(index)] = value
            direct[head] = tuple(items)
        else:
            direct[head] = replace_paths(current, inner)
    return dataclasses.replace(obj, **direct)
