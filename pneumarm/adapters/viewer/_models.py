"""Where a model's files are: the URDF (geometry), the MJCF scene and the pneumatic parameters."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from pneumarm.actuator.parameters import load_parameter_file
from pneumarm.errors import ParameterError
from pneumarm.model.folder import PARAMETER_FILE, model_document, variant_chain
from pneumarm.model.loader import mjcf_path, models_root

__all__ = ["ModelFiles", "model_files", "pressure_ranges"]


@dataclass(frozen=True, kw_only=True)
class ModelFiles:
    """The files of one model.

    Attributes:
        name: Model name (its folder name).
        urdf: The URDF: link geometry and kinematics.
        mjcf: The MJCF scene (:func:`~pneumarm.model.mjcf.mjcf_path`; in a folder without
            ``pneumatics.toml``, else the URDF's ``.xml`` twin), None if there is none.
        pneumatics: The ``pneumatics.toml`` with the actuator parameters, None if there is none.
    """

    name: str
    urdf: Path
    mjcf: Path | None
    pneumatics: Path | None


def _available() -> list[str]:
    root = models_root()
    if not root.is_dir():
        return []
    return sorted(folder.name for folder in root.iterdir() if folder.is_dir() and _own_urdf(folder) is not None)


def _own_urdf(folder: Path) -> Path | None:
    """The URDF of a model folder: ``<folder name>.urdf``, else its one ``*.urdf`` (None: none, or several).

    A variant (``base`` in its ``pneumatics.toml``) without one of its own has its base's.
    """
    chain = variant_chain(folder) if (folder / PARAMETER_FILE).is_file() else (folder,)
    for member in chain:
        named = member / f"{member.name}.urdf"
        if named.is_file():
            return named
        found = sorted(member.glob("*.urdf")) if member.is_dir() else []
        if len(found) == 1:
            return found[0]
        if found:
            return None
    return None


def model_files(model: str | Path) -> ModelFiles:
    """The files of ``model``: a model name (``"mm2_arm"``), a model folder, or a URDF path.

    Raises:
        ParameterError: if no URDF is found; the message lists the models that have one.
    """
    path = Path(model)
    if path.suffix == ".urdf":
        if not path.is_file():
            raise ParameterError(f"model = {str(model)!r}: no such URDF file")
        folder, urdf = path.parent, path
    else:
        folder = path if path.is_dir() else models_root() / str(model)
        own = _own_urdf(folder) if folder.is_dir() else None
        if own is None:
            raise ParameterError(f"model = {str(model)!r}: must be one of {_available()}, a model "
                                 "folder holding one URDF (or a variant of one), or a URDF path")
        urdf = own
    try:
        mjcf: Path | None = mjcf_path(folder)
    except ParameterError:
        if (folder / "pneumatics.toml").is_file():
            raise  # a model folder whose MJCF cannot be told: the same message as loading it
        mjcf = None  # a folder of URDFs only: the URDF's twin, if any
    if mjcf is None and urdf.with_suffix(".xml").is_file():
        mjcf = urdf.with_suffix(".xml")
    pneumatics = folder / "pneumatics.toml"
    return ModelFiles(name=folder.name, urdf=urdf, mjcf=mjcf,
                      pneumatics=pneumatics if pneumatics.is_file() else None)


def pressure_ranges(pneumatics_toml: Path) -> dict[str, tuple[float, float]]:
    """(atmospheric, supply) pressure in [Pa] per pneumatic joint, from a ``pneumatics.toml``."""
    # A variant's parameters are its base's with its own tables merged on top.
    actuators = load_parameter_file(pneumatics_toml, model_document(pneumatics_toml.parent)).actuators
    return {joint: (p.atmospheric_pressure, p.supply_pressure) for joint, p in actuators.items()}
