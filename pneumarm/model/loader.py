"""Finding and loading the models shipped in ``models/``: MJCF plus ``pneumatics.toml``.

A model is a folder ``models/<name>/`` (or any folder of one's own) with the MJCF (named by
``mjcf`` in ``pneumatics.toml``, else ``scene.xml``, else the folder's one ``*.xml``:
:func:`~pneumarm.model.mjcf.mjcf_path`), a ``pneumatics.toml`` with one actuator table per
pneumatic joint, and optionally ``motions/``. :func:`load_model` compiles the MJCF, checks that every pneumatic
actuator is declared as a user actuator with the right activation size, and writes the
parameters into the compiled model.
"""

from __future__ import annotations

import copy
import dataclasses
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from pneumarm.actuator import activation
from pneumarm.actuator.activation import DYN_P_REF, DYN_T_REF
from pneumarm.actuator.bridge import pack_parameters, pack_user
from pneumarm.actuator.parameters import ActuatorParameters, CascadeSettings, ParameterFile, load_parameter_file
from pneumarm.errors import ParameterError
from pneumarm.model.joint_kind import JointKind, JointSpec
from pneumarm.model.mjcf import describe_mujoco_error, mjcf_path
from pneumarm.model.preflight import check_stroke_volumes

__all__ = ["PneumaticModel", "available_models", "compiled_layout", "load_model", "mjcf_path", "model_folder",
           "models_root", "replace_parameter", "with_body_masses"]


def models_root() -> Path:
    """The folder holding the shipped models (inside the wheel, or the source checkout)."""
    package = Path(__file__).resolve().parents[1]  # the pneumarm package folder
    for candidate in (package / "models", package.parent / "models"):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError("no models folder found next to the pneumarm package")


def available_models() -> list[str]:
    """Names of the shipped models (folders of ``models/`` with a ``pneumatics.toml``)."""
    return sorted(p.parent.name for p in models_root().glob("*/pneumatics.toml"))


def model_folder(name: str | Path) -> Path:
    """The folder of a model given by name (``"mm2_arm"``) or path.

    Raises:
        ParameterError: if there is no such model; the message lists the available ones.
    """
    path = Path(name)
    if path.is_dir() and (path / "pneumatics.toml").is_file():
        return path
    folder = models_root() / str(name)
    if not (folder / "pneumatics.toml").is_file():
        if path.is_dir():
            raise ParameterError(f"model = {str(name)!r}: the folder has no pneumatics.toml; a model folder holds "
                                 "its MJCF and a pneumatics.toml (see models/README.md)")
        raise ParameterError(f"model = {str(name)!r}: must be one of {available_models()} or a model folder")
    return folder


@dataclass(frozen=True)
class PneumaticModel:
    """A compiled MuJoCo model with its pneumatic actuators configured.

    Attributes:
        name: Model name (its folder name).
        folder: The model folder.
        model: The compiled ``mujoco.MjModel`` (owned: each load compiles a fresh copy).
        joints: Pneumatic joint names, in actuator order.
        parameters: Actuator parameters by joint name.
        cascades: Shipped controller settings by joint name.
        actuator_ids, joint_ids, qpos_addresses, dof_addresses: Indices by joint order.
        pressure_addresses: Index of p1 in ``data.act`` by joint order.
        mass_addresses: Index of the supply-mass integral in ``data.act``.
        gears: Actuator gear (+1 or -1) by joint order.
        joint_kinds: "slide" or "hinge" by joint order.
        extra: Other top-level entries of pneumatics.toml (e.g. ``gripper``).
    """

    name: str
    folder: Path
    model: mujoco.MjModel
    joints: tuple[str, ...]
    parameters: dict[str, ActuatorParameters]
    cascades: dict[str, CascadeSettings]
    actuator_ids: np.ndarray
    joint_ids: np.ndarray
    qpos_addresses: np.ndarray
    dof_addresses: np.ndarray
    pressure_addresses: np.ndarray
    mass_addresses: np.ndarray
    gears: np.ndarray
    joint_kinds: tuple[JointKind, ...]
    extra: dict[str, object]

    def joint_limits(self, joint: str) -> tuple[float, float]:
        """Range of ``joint`` in [m] or [rad]."""
        jid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, joint)
        low, high = self.model.jnt_range[jid]
        return float(low), float(high)

    @property
    def gripper(self) -> str | None:
        """The joint commanded by grip/release steps (``gripper = "..."`` in pneumatics.toml)."""
        gripper = self.extra.get("gripper")
        return gripper if isinstance(gripper, str) else None

    def joint_specs(self) -> list[JointSpec]:
        """Name, kind and limits of every slide and hinge joint, for validating motions."""
        m = self.model
        specs = []
        for jid in range(m.njnt):
            jtype = int(m.jnt_type[jid])
            if jtype not in (int(mujoco.mjtJoint.mjJNT_SLIDE), int(mujoco.mjtJoint.mjJNT_HINGE)):
                continue
            kind = JointKind.of_mujoco(jtype)
            low, high = (m.jnt_range[jid] if m.jnt_limited[jid] else (-np.inf, np.inf))
            specs.append(JointSpec(name=mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, jid), kind=kind,
                                   lower=float(low), upper=float(high)))
        return specs

    def set_reference_state(self, joint: str, pressure: float, temperature: float) -> None:
        """Set (p10, T10) of the polytropic law of ``joint``'s chamber 1 ([Pa], [K])."""
        i = self.actuator_ids[self.joints.index(joint)]
        self.model.actuator_dynprm[i, DYN_P_REF] = pressure
        self.model.actuator_dynprm[i, DYN_T_REF] = temperature

    def with_parameters(self, **changes: ActuatorParameters) -> PneumaticModel:
        """A freshly compiled copy with some joints' parameters replaced."""
        parameters = {**self.parameters, **changes}
        return _configure(self.name, self.folder, parameters, self.cascades, self.extra)

    def repacked(self, **changes: ActuatorParameters) -> PneumaticModel:
        """A copy of this compiled model with some joints' parameters replaced, without a compile.

        When every change keeps the compiled layout (:func:`compiled_layout`: the activation
        blocks), the compiled model is copied (``mj_copyModel``) and the changed actuators'
        rows are packed into the copy; a change of layout (leakage switched on or off, another
        thermal model) is compiled afresh (:meth:`with_parameters`). On a model as loaded both
        give the same arrays, bit for bit (tested); re-packing skips the compile (about 50 ms
        on the arm). Unlike :meth:`with_parameters`, whatever was changed on this compiled
        model since it was loaded (masses, a reference state) is kept.
        """
        unknown = [j for j in changes if j not in self.joints]
        if unknown:
            raise ParameterError(f"joint = {unknown[0]!r}: must be one of {list(self.joints)}")
        parameters = {**self.parameters, **changes}
        if any(compiled_layout(parameters[j]) != compiled_layout(self.parameters[j]) for j in changes):
            return self.with_parameters(**changes)
        model = copy.copy(self.model)  # mj_copyModel
        mjcf_name = mjcf_path(self.folder).name
        for joint in changes:
            i = self.joints.index(joint)
            _pack_actuator(model, int(self.actuator_ids[i]), int(self.joint_ids[i]), parameters[joint], mjcf_name,
                           joint)
        return dataclasses.replace(self, model=model, parameters={j: parameters[j] for j in self.joints})


def compiled_layout(params: ActuatorParameters) -> tuple[object, ...]:
    """What of an actuator's parameters the compiled MjModel's structure depends on (:func:`_compile_spec`).

    Every other parameter is packed into the actuator's rows (``actuator_dynprm``, ``gainprm``,
    ``biasprm``, ``user``) and its joint's ``dof_frictionloss`` after compiling, so it can be
    set on a compiled copy (:meth:`PneumaticModel.repacked`); a change of this layout needs a
    compile.
    """
    return (params.thermal_model, params.leakage.active, params.activation_size)


def _compile(mjcf: Path, parameters: dict[str, ActuatorParameters]) -> mujoco.MjModel:
    """Compile ``mjcf`` through ``mujoco.MjSpec`` with the pneumatic actuators' extension room.

    The MJCF declares no pneumarm specifics beyond the base actdim: the user rows
    (``nuser_actuator``) and the activation blocks of the extensions (leakage) are added here.
    A model without extensions compiles to exactly what ``MjModel.from_xml_path`` gives.
    """
    if not mjcf.is_file():
        raise ParameterError(f"{mjcf}: no such MJCF file")
    try:
        return _compile_spec(mjcf, parameters)
    except ValueError as error:  # MuJoCo's parse and compile errors: file, line, element
        raise ParameterError(describe_mujoco_error(mjcf, error)) from None


def _compile_spec(mjcf: Path, parameters: dict[str, ActuatorParameters]) -> mujoco.MjModel:
    spec = mujoco.MjSpec.from_file(str(mjcf))
    if spec.nuser_actuator < activation.USER_SIZE:
        spec.nuser_actuator = activation.USER_SIZE
    grown = {}
    for joint, params in parameters.items():
        actuator = spec.actuator(joint)
        # Only a declared base actdim grows; anything else is reported by _configure's check.
        if actuator is not None and params.leakage.active \
                and actuator.actdim == activation.activation_size(params.thermal_model):
            grown[joint] = params.activation_size
    if not grown:
        return spec.compile()
    # The keyframes' act vectors follow the actuator order: move each actuator's values to its
    # new address, p1 to its new last slot, and start the inserted blocks at zero.
    before = spec.compile()
    sizes = before.actuator_actnum.copy()
    for joint, size in grown.items():
        spec.actuator(joint).actdim = size
        sizes[mujoco.mj_name2id(before, mujoco.mjtObj.mjOBJ_ACTUATOR, joint)] = size
    addresses = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    for k, key in enumerate(spec.keys):
        if len(key.act) == 0:
            continue
        act = np.zeros(int(sizes.sum()))
        for i in range(before.nu):
            start, count = before.actuator_actadr[i], before.actuator_actnum[i]
            if count > 0:
                old = before.key_act[k, start:start + count]
                act[addresses[i]:addresses[i] + count - 1] = old[:-1]
                act[addresses[i] + sizes[i] - 1] = old[-1]
        key.act = act
    return spec.compile()


def _pack_actuator(model: mujoco.MjModel, aid: int, jid: int, params: ActuatorParameters, mjcf_name: str,
                   joint: str) -> None:
    """Check the chamber volumes and write ``params`` into actuator ``aid``'s rows and its joint's friction."""
    gear = float(model.actuator_gear[aid, 0])
    if gear not in (1.0, -1.0):
        raise ParameterError(f"{mjcf_name}: actuator {joint!r}: gear = {gear!r}: must be 1 or -1")
    check_stroke_volumes(model, jid, params, gear)
    dyn, gain, bias = pack_parameters(params, gear, params.atmospheric_pressure, params.supply_temperature)
    model.actuator_dynprm[aid], model.actuator_gainprm[aid], model.actuator_biasprm[aid] = dyn, gain, bias
    model.actuator_user[aid, :activation.USER_SIZE] = pack_user(params)
    # The break-away level: MuJoCo's stick-slip holds up to s Fs (the per-run friction scale s).
    model.dof_frictionloss[model.jnt_dofadr[jid]] = params.friction.scale * params.stiction_friction


def _configure(name: str, folder: Path, parameters: dict[str, ActuatorParameters],
               cascades: dict[str, CascadeSettings], extra: dict[str, object]) -> PneumaticModel:
    mjcf = mjcf_path(folder)
    model = _compile(mjcf, parameters)
    user = mujoco.mjtDyn.mjDYN_USER
    rows = []
    for joint, params in parameters.items():
        aid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, joint)
        where = f"{mjcf.name}: actuator {joint!r}"
        if aid < 0:
            raise ParameterError(f"{where}: missing; pneumatics.toml names it")
        if (model.actuator_dyntype[aid] != user or model.actuator_gaintype[aid] != mujoco.mjtGain.mjGAIN_USER
                or model.actuator_biastype[aid] != mujoco.mjtBias.mjBIAS_USER):
            raise ParameterError(f"{where}: dyntype, gaintype and biastype must all be 'user'")
        if model.actuator_actnum[aid] != params.activation_size:
            raise ParameterError(f"{where}: actdim = {model.actuator_actnum[aid]}: must be "
                                 f"{activation.activation_size(params.thermal_model)} for thermal_model "
                                 f"{params.thermal_model!r}")
        jid = int(model.actuator_trnid[aid, 0])
        if (model.actuator_trntype[aid] != mujoco.mjtTrn.mjTRN_JOINT
                or mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, jid) != joint):
            raise ParameterError(f"{where}: must drive joint {joint!r} directly")
        _pack_actuator(model, aid, jid, params, mjcf.name, joint)
        rows.append((aid, jid, joint))
    rows.sort()
    joints = tuple(r[2] for r in rows)
    aids = np.array([r[0] for r in rows], dtype=np.int64)
    jids = np.array([r[1] for r in rows], dtype=np.int64)
    act_start = model.actuator_actadr[aids].astype(np.int64)
    act_end = act_start + np.array([parameters[j].activation_size - 1 for j in joints], dtype=np.int64)
    kinds = tuple(JointKind.of_mujoco(int(model.jnt_type[j]), f"{mjcf.name}: joint of actuator") for j in jids)
    return PneumaticModel(
        name=name, folder=folder, model=model, joints=joints,
        parameters={j: parameters[j] for j in joints}, cascades=cascades,
        actuator_ids=aids, joint_ids=jids,
        qpos_addresses=model.jnt_qposadr[jids].astype(np.int64),
        dof_addresses=model.jnt_dofadr[jids].astype(np.int64),
        pressure_addresses=act_end, mass_addresses=act_start + activation.SUPPLY_MASS,
        gears=model.actuator_gear[aids, 0].copy(), joint_kinds=kinds, extra=extra)


def load_model(name: str | Path, **overrides: ActuatorParameters) -> PneumaticModel:
    """Compile model ``name`` (a shipped model's name or a model folder) with its parameters.

    Args:
        name: Model name as listed by :func:`available_models`, or a model folder.
        **overrides: Replacement :class:`ActuatorParameters` by joint name.
    """
    folder = model_folder(name)
    try:
        file: ParameterFile = load_parameter_file(folder / "pneumatics.toml")
    except tomllib.TOMLDecodeError as error:
        raise ParameterError(f"{folder / 'pneumatics.toml'}: not valid TOML: {error}") from None
    parameters = dict(file.actuators)
    for joint, params in overrides.items():
        if joint not in parameters:
            raise ParameterError(f"overrides: joint {joint!r} has no actuator; allowed: {sorted(parameters)}")
        parameters[joint] = params
    gripper = file.extra.get("gripper")
    if gripper is not None and gripper not in parameters:
        raise ParameterError(f"{folder / 'pneumatics.toml'}: gripper = {gripper!r}: must be one of "
                             f"{sorted(parameters)}")
    return _configure(folder.name, folder, parameters, dict(file.cascades), dict(file.extra))


def replace_parameter(model: PneumaticModel, joint: str, **changes: Any) -> PneumaticModel:
    """Recompile ``model`` with ``dataclasses.replace`` applied to one joint's parameters."""
    if joint not in model.parameters:
        raise ParameterError(f"joint = {joint!r}: must be one of {list(model.joints)}")
    return model.with_parameters(**{joint: dataclasses.replace(model.parameters[joint], **changes)})


def with_body_masses(model: PneumaticModel, masses: dict[str, object], *, recompile: bool = True) -> PneumaticModel:
    """A copy with the mass of some bodies changed (a payload, a heavier link).

    Each body keeps its shape and centre of mass: its rotational inertia scales with its mass
    (uniform density), and MuJoCo's derived constants are recomputed (``mj_setConst``), so the
    result equals compiling the MJCF with those masses.

    Args:
        model: The model to copy.
        masses: New mass by MJCF body name in [kg], > 0.
        recompile: True: start from a fresh compile of the MJCF; False: from a copy of
            ``model``'s compiled model (the same on an unmodified model, without the compile).

    Raises:
        ParameterError: for an unknown body (listing the bodies) or a mass that is not > 0.
    """
    changed = model.with_parameters() if recompile else model.repacked()
    m = changed.model
    for body, mass in masses.items():
        bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
        if bid <= 0:
            names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(1, m.nbody)]
            raise ParameterError(f"scene.{body}.mass: no body {body!r}; bodies: {names}")
        if isinstance(mass, bool) or not isinstance(mass, (int, float)) or not 0.0 < mass < float("inf"):
            raise ParameterError(f"scene.{body}.mass = {mass!r} kg: must be a finite number > 0")
        if m.body_mass[bid] <= 0.0:
            raise ParameterError(f"scene.{body}.mass: body {body!r} is massless in the MJCF, so it has no "
                                 "inertia to scale; give it an <inertial> first")
        m.body_inertia[bid] *= float(mass) / m.body_mass[bid]
        m.body_mass[bid] = float(mass)
    mujoco.mj_setConst(m, mujoco.MjData(m))
    return changed
