"""A model folder's ``pneumatics.toml`` as a document, with the model it is a variant of merged in.

A folder may be a *variant* of another model: ``base = "mm2_arm"`` at the top level of its
``pneumatics.toml`` names a shipped model, or a model folder given relative to the variant's
folder (``base = "../my_arm"``). The variant's document is then the base's (itself resolved
the same way: a variant of a variant) with the variant's own tables deep-merged on top: a key
the variant gives replaces the base's, a table it gives merges into the base's table key by key.
The MJCF is the base's unless the variant's folder holds one (:func:`pneumarm.model.mjcf.mjcf_path`),
so a variant folder needs nothing but its ``pneumatics.toml``.

``base`` is read from the file itself, never from the merged document: a variant names its
own base. A base that is no model, or a chain of bases that comes back to a folder it passed,
is a :class:`~pneumarm.errors.ParameterError` naming the file and the key.
"""

from __future__ import annotations

import copy
import functools
import tomllib
from pathlib import Path
from typing import Any

from pneumarm.errors import ParameterError

__all__ = ["BASE_KEY", "CONTROLLER_KEY", "PARAMETER_FILE", "base_folder", "deep_merge", "model_document",
           "models_root", "own_document", "variant_chain"]

PARAMETER_FILE = "pneumatics.toml"
"""The file that makes a folder a model folder."""
BASE_KEY = "base"
"""The top-level key of ``pneumatics.toml`` naming the model a folder is a variant of."""
CONTROLLER_KEY = "controller"
"""The top-level key of ``pneumatics.toml`` naming the controller a run uses when none is given."""


def models_root() -> Path:
    """The folder holding the shipped models (inside the wheel, or the source checkout)."""
    package = Path(__file__).resolve().parents[1]  # the pneumarm package folder
    for candidate in (package / "models", package.parent / "models"):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError("no models folder found next to the pneumarm package")


def own_document(folder: str | Path) -> dict[str, Any]:
    """The folder's ``pneumatics.toml`` as written (no base merged in); a fresh copy.

    Raises:
        ParameterError: if the file is no valid UTF-8 TOML, or is missing.
    """
    toml = Path(folder) / PARAMETER_FILE
    try:
        stat = toml.stat()
    except OSError:
        raise ParameterError(f"{toml}: no such file; a model folder holds its {PARAMETER_FILE}") from None
    # A study recompiles per case and asks again: parse a file once per version of it.
    return copy.deepcopy(_parse(toml, (stat.st_ino, stat.st_mtime_ns, stat.st_size)))


@functools.lru_cache(maxsize=64)
def _parse(toml: Path, _version: tuple[int, int, int]) -> dict[str, Any]:
    try:
        with toml.open("rb") as stream:
            return tomllib.load(stream)
    except tomllib.TOMLDecodeError as error:
        raise ParameterError(f"{toml}: not valid TOML: {error}") from None
    except UnicodeDecodeError as error:
        raise ParameterError(f"{toml}: not a UTF-8 text file (byte {error.start}: {error.reason})") from None


def base_folder(folder: str | Path) -> Path | None:
    """The folder of the model ``folder`` is a variant of (its ``base``), or None if it is none.

    A relative path to a model folder (resolved against ``folder``) is taken first, then a
    shipped model's name.

    Raises:
        ParameterError: naming the file and the key, for a ``base`` that is not a non-empty
            string, an absolute path, or names neither a model folder nor a shipped model.
    """
    folder = Path(folder)
    value = own_document(folder).get(BASE_KEY)
    if value is None:
        return None
    where = f"{folder / PARAMETER_FILE}: {BASE_KEY} = {value!r}"
    if not isinstance(value, str) or not value.strip():
        raise ParameterError(f"{where}: must be a shipped model's name (e.g. {BASE_KEY} = \"mm2_arm\") or a model "
                             "folder relative to this one")
    if Path(value).is_absolute():
        raise ParameterError(f"{where}: must be relative to the model folder (a copied folder must still find "
                             f"it), e.g. {BASE_KEY} = \"../{Path(value).name}\"")
    relative = folder / value
    if (relative / PARAMETER_FILE).is_file():
        return relative
    shipped = models_root() / value
    if Path(value).name == value and (shipped / PARAMETER_FILE).is_file():
        return shipped
    names = sorted(p.parent.name for p in models_root().glob(f"*/{PARAMETER_FILE}"))
    raise ParameterError(f"{where}: must be one of the shipped models {names} or a model folder relative to "
                         f"{folder} (a folder holding a {PARAMETER_FILE})")


def variant_chain(folder: str | Path) -> tuple[Path, ...]:
    """``folder``, then the model it is a variant of, then that one's base, ... down to a model with no base.

    Raises:
        ParameterError: for a bad ``base`` (:func:`base_folder`) or a cycle, naming the file
            whose ``base`` closes it and the whole chain.
    """
    chain = [Path(folder)]
    seen = [chain[0].resolve()]
    while (base := base_folder(chain[-1])) is not None:
        if base.resolve() in seen:
            path = " -> ".join(str(p) for p in [*chain, base])
            raise ParameterError(f"{chain[-1] / PARAMETER_FILE}: {BASE_KEY} = {own_document(chain[-1])[BASE_KEY]!r}: "
                                 f"the bases form a cycle ({path}); a chain of variants must end at a model "
                                 f"with no {BASE_KEY}")
        chain.append(base)
        seen.append(base.resolve())
    return tuple(chain)


def deep_merge(base: dict[str, Any], variant: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``variant`` merged on top: a key of ``variant`` replaces ``base``'s, tables merge recursively.

    Neither argument is changed.
    """
    merged = copy.deepcopy(base)
    for key, value in variant.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = deep_merge(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def model_document(folder: str | Path) -> dict[str, Any]:
    """The model's ``pneumatics.toml`` document: its own, merged over its bases' (without ``base``).

    A folder with no ``base`` gives its file's document as it is.

    Raises:
        ParameterError: for a file that is no valid TOML, a bad ``base`` or a cycle of bases.
    """
    document: dict[str, Any] = {}
    for member in reversed(variant_chain(folder)):
        own = own_document(member)
        own.pop(BASE_KEY, None)
        document = deep_merge(document, own)
    return document
