"""A model folder's MJCF: which file it is, and compiling it with MuJoCo's errors made readable.

The MJCF of a model folder is, in this order: the file named by ``mjcf = "file.xml"`` at the
top level of its ``pneumatics.toml`` (relative to the folder, inside it), else ``scene.xml``,
else the one ``*.xml`` in the folder; a variant folder that holds none (``base = ...``,
:mod:`pneumarm.model.folder`) takes its base's. The folder's name plays no part, so a copy of a
model under another name finds the same MJCF.

MuJoCo reports a bad MJCF as a ``ValueError`` whose text gives, depending on the stage that
failed, the element's tag (XML schema), its name and id (compiler) and a line number (0 when
the element comes from an included file); :func:`compile_mjcf` turns it into a
:class:`~pneumarm.errors.ParameterError` that names the file, the line and the element first
and keeps MuJoCo's own message.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import mujoco

from pneumarm.errors import ParameterError
from pneumarm.model.folder import PARAMETER_FILE, own_document, variant_chain

__all__ = ["MJCF_KEY", "SCENE", "compile_mjcf", "describe_mujoco_error", "mjcf_path"]

MJCF_KEY = "mjcf"
"""The top-level key of ``pneumatics.toml`` that names the folder's MJCF."""
SCENE = "scene.xml"
"""The MJCF taken when ``pneumatics.toml`` names none (before the folder's one ``*.xml``)."""

# "Element name 'barrel', id 0, line 29" (compiler) and "Element 'geom', line 4" (XML schema).
_COMPILER_ELEMENT = re.compile(r"\n\s*Element name '(?P<name>[^']*)', id (?P<id>\d+), line (?P<line>\d+)\s*$")
_SCHEMA_ELEMENT = re.compile(r"\n\s*Element '(?P<tag>[^']*)', line (?P<line>\d+)\s*$")
# tinyxml2: "XML parse error 14:\nError=XML_ERROR_MISMATCHED_ELEMENT ... Line number=4: XMLElement name=geom"
_PARSE_ERROR = re.compile(r"Line number=(?P<line>\d+)(?::\s*XMLElement name=(?P<tag>[\w:.-]+))?")


def _declared(folder: Path) -> str | None:
    """The ``mjcf`` value of the folder's own ``pneumatics.toml`` (None if there is no file or no key)."""
    if not (folder / PARAMETER_FILE).is_file():
        return None
    value = own_document(folder).get(MJCF_KEY)
    if value is None:
        return None
    if not isinstance(value, str) or not value.strip():
        raise ParameterError(f"{folder / PARAMETER_FILE}: {MJCF_KEY} = {value!r}: must be the MJCF's file name, "
                             f"relative to the model folder (e.g. {MJCF_KEY} = \"my_arm.xml\")")
    return value


def _own_mjcf(folder: Path) -> Path | None:
    """The MJCF the folder itself holds (``mjcf``, ``scene.xml``, its one ``*.xml``), None if it holds none."""
    declared = _declared(folder)
    if declared is not None:
        where = f"{folder / PARAMETER_FILE}: {MJCF_KEY} = {declared!r}"
        relative = Path(declared)
        # Judged on the path as written (no symlinks followed): a folder copied elsewhere must still hold it.
        if relative.is_absolute() or os.path.normpath(relative).split(os.sep)[0] == os.pardir:
            raise ParameterError(f"{where}: must be a file inside the model folder, given relative to it "
                                 f"(e.g. {MJCF_KEY} = \"{relative.name}\")")
        path = folder / relative
        if not path.is_file():
            found = sorted(p.name for p in folder.glob("*.xml"))
            raise ParameterError(f"{where}: no such file in {folder}; the folder's MJCF files: {found}")
        return path
    scene = folder / SCENE
    if scene.is_file():
        return scene
    candidates = sorted(folder.glob("*.xml"))
    if len(candidates) == 1:
        return candidates[0]
    if not candidates:
        return None
    names = [p.name for p in candidates]
    raise ParameterError(f"model folder {folder}: holds several MJCF files {names} and no {SCENE}: name the "
                         f"model's at the top of pneumatics.toml, e.g. {MJCF_KEY} = \"{names[0]}\"")


def mjcf_path(folder: str | Path) -> Path:
    """The MJCF of a model folder: ``mjcf`` of ``pneumatics.toml``, else ``scene.xml``, else the one ``*.xml``.

    A variant folder (``base`` in its ``pneumatics.toml``, :mod:`pneumarm.model.folder`) that
    holds no MJCF takes its base's, found the same way.

    Raises:
        ParameterError: if the ``mjcf`` key is not a relative path to a file inside the folder,
            or, without the key and without ``scene.xml``, the folder holds no ``*.xml`` (and
            has no base that does) or several (the message lists them and shows the key that
            picks one); for a bad ``base``.
    """
    folder = Path(folder)
    chain = variant_chain(folder) if (folder / PARAMETER_FILE).is_file() else (folder,)
    for member in chain:
        found = _own_mjcf(member)
        if found is not None:
            return found
    if len(chain) > 1:
        raise ParameterError(f"model folder {folder}: neither it nor its bases {[str(p) for p in chain[1:]]} "
                             "hold an MJCF (*.xml)")
    raise ParameterError(f"model folder {folder}: holds no MJCF (*.xml); put the model's MJCF there")


def _compiled_element(path: Path, line: int, name: str, number: str) -> str:
    """The element the compiler names, with its tag when the line of ``path`` it gives shows it."""
    tag = ""
    if line > 0:
        try:
            text = path.read_text(errors="replace").splitlines()[line - 1]
        except (OSError, IndexError):
            text = ""
        tags = re.findall(r"<(\w+)\b[^>]*", text)
        named = [t for t in re.finditer(r"<(\w+)\b[^<>]*?\bname\s*=\s*[\"']([^\"']*)[\"']", text)
                 if t[2] == name]
        if named:
            tag = named[0][1]
        elif len(tags) == 1 and not name:
            tag = tags[0]
    if tag:
        return f"<{tag} name={name!r}>" if name else f"<{tag}> (id {number})"
    return f"element {name!r} (id {number})" if name else f"unnamed element (id {number})"


def describe_mujoco_error(path: Path, error: ValueError) -> str:
    """MuJoCo's message about the MJCF ``path`` led by the file, the line and the element it names.

    ``"my_axis/single_axis.xml: line 29: <geom name='barrel'>: MuJoCo: size 0 must be positive in
    geom"``. A line MuJoCo gives as 0 (an element from an included file) is left out, as is what
    it does not name.
    """
    text = "\n" + str(error).strip()
    line, element = 0, ""
    if (match := _COMPILER_ELEMENT.search(text)) is not None:
        text, line = text[: match.start()], int(match["line"])
        element = _compiled_element(path, line, match["name"], match["id"])
    elif (match := _SCHEMA_ELEMENT.search(text)) is not None:
        text, line, element = text[: match.start()], int(match["line"]), f"<{match['tag']}>"
    elif (match := _PARSE_ERROR.search(text)) is not None:
        line, element = int(match["line"]), f"<{match['tag']}>" if match["tag"] else ""
    location = []
    if line > 0:
        location.append(f"line {line}")
    elif match is not None and match.re is not _PARSE_ERROR:
        location.append("no line given (e.g. an element of an included file)")
    if element:
        location.append(element)
    message = " ".join(text.strip().split())  # MuJoCo's lines joined: one readable message
    for prefix in ("Error: ", "XML Error: "):
        message = message.removeprefix(prefix)
    return ": ".join([str(path), *location, f"MuJoCo: {message}"])


def compile_mjcf(path: str | Path) -> mujoco.MjModel:
    """Compile the MJCF ``path`` (``MjModel.from_xml_path``).

    Raises:
        ParameterError: for a file MuJoCo cannot read, parse or compile; the message names the
            file, the line and the element where MuJoCo gives them, then MuJoCo's own message.
    """
    path = Path(path)
    if not path.is_file():
        raise ParameterError(f"{path}: no such MJCF file")
    try:
        return mujoco.MjModel.from_xml_path(str(path))
    except ValueError as error:
        raise ParameterError(describe_mujoco_error(path, error)) from None
