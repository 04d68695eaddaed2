"""Finding and loading the models shipped in ``models/``: MJCF plus ``pneumatics.toml``.

A model is a folder ``models/<name>/`` (or any folder of one's own) with the MJCF (named by
``mjcf`` in ``pneumatics.toml``, else ``scene.xml``, else the folder's one ``*.xml``:
:func:`~pneumarm.model.mjcf.mjcf_path`), a ``pneumatics.toml`` with one actuator table per
pneumatic joint, and optionally ``motions/``. A variant folder names the model it changes
(``base = "mm2_arm"``) and holds only the tables it changes (:mod:`pneumarm.model.folder`).
:func:`load_model` compiles the MJCF, checks that every pneumatic actuator is declared as a
user actuator with the right activation size, and writes the parameters into the compiled model.
"""

from __future__ import annotations

import copy
import dataclasses
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from pneumarm.actuator import activation
from pneumarm.actuator.activation import DYN_P_REF, DYN_T_REF
from pneumarm.actuator.bridge import pack_parameters, pack_supply, pack_user
from pneumarm.actuator.parameters import (
    ActuatorParameters,
    CascadeSettings,
    ParameterFile,
    check_supplies,
    load_parameter_file,
)
from pneumarm.actuator.supply import Supply
from pneumarm.errors import ParameterError
from pneumarm.model.folder import CONTROLLER_KEY, PARAMETER_FILE, model_document, models_root
from pneumarm.model.joint_kind import JointKind, JointSpec
from pneumarm.model.mjcf import describe_mujoco_error, mjcf_path
from pneumarm.model.preflight import check_stroke_volumes

_LOG = logging.getLogger(__name__)  # a child of the CLI's "pneumarm" logger: -v shows it

__all__ = ["PneumaticModel", "available_models", "chamber2_reference", "compiled_layout", "declared_controller",
           "load_model", "mjcf_path",
           "model_folder", "models_root", "replace_parameter", "reservoir_name", "with_body_masses"]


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
        circuits: The valve circuit by joint order (``paper`` unless ``[actuators.<joint>.circuit]`` says).
        chamber2_parameters: Chamber 2's actuator parameters by joint, for the circuits with two
            pressures (:meth:`ActuatorParameters.chamber2`).
        chamber2_actuator_ids, chamber2_pressure_addresses, chamber2_mass_addresses: Chamber 2's
            actuator, the index of p2 and of its supply-mass integral in ``data.act``, by joint
            order; -1 where chamber 2 is regulated (the paper's circuit).
        supplies: The shared supplies declared (``[supplies.<name>]``), by name.
        reservoirs: Act address of the reservoir block ([m_delivered, m_drawn, p_r]) of each supply that
            has members, by name (a supply without members adds no reservoir).
        reservoir_ids: Actuator index of each of those reservoirs, by name.
        supply_addresses: Per joint (joint order), the act address of its reservoir's p_r, or -1
            for a joint on a fixed supply.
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
    circuits: tuple[str, ...] = ()
    chamber2_parameters: dict[str, ActuatorParameters] = dataclasses.field(default_factory=dict)
    chamber2_actuator_ids: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    chamber2_pressure_addresses: np.ndarray = dataclasses.field(
        default_factory=lambda: np.zeros(0, dtype=np.int64))
    chamber2_mass_addresses: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    @property
    def two_pressures(self) -> bool:
        """True if any joint's circuit gives chamber 2 a pressure state."""
        return bool(np.any(self.chamber2_actuator_ids >= 0))
    supplies: dict[str, Supply] = field(default_factory=dict)
    reservoirs: dict[str, int] = field(default_factory=dict)
    reservoir_ids: dict[str, int] = field(default_factory=dict)
    supply_addresses: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    def supply_members(self, supply: str) -> tuple[str, ...]:
        """The joints (joint order) whose valves the supply ``supply`` feeds."""
        return tuple(j for j in self.joints if self.parameters[j].supply == supply)

    def joint_limits(self, joint: str) -> tuple[float, float]:
        """Range of ``joint`` in [m] or [rad]."""
        jid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, joint)
        low, high = self.model.jnt_range[jid]
        return float(low), float(high)

    @property
    def controller(self) -> str | None:
        """The controller runs use when none is named (``controller = "..."`` in pneumatics.toml), or None."""
        controller = self.extra.get(CONTROLLER_KEY)
        return controller if isinstance(controller, str) else None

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

    def set_chamber2_reference_state(self, joint: str, pressure: float, temperature: float) -> None:
        """Set (p20, T20) of the polytropic law of ``joint``'s chamber 2 ([Pa], [K]; two-pressure circuits)."""
        i = self.chamber2_actuator_ids[self.joints.index(joint)]
        if i < 0:
            raise ParameterError(f"joint {joint!r}: circuit {self.parameters[joint].circuit.kind!r} has no "
                                 "chamber-2 state")
        self.model.actuator_dynprm[i, DYN_P_REF] = pressure
        self.model.actuator_dynprm[i, DYN_T_REF] = temperature

    def with_parameters(self, **changes: ActuatorParameters) -> PneumaticModel:
        """A freshly compiled copy with some joints' parameters replaced."""
        return self.with_changes(parameters=changes)

    def with_changes(self, parameters: dict[str, ActuatorParameters] | None = None,
                     supplies: dict[str, Supply] | None = None) -> PneumaticModel:
        """A freshly compiled copy with some joints' parameters and some supplies replaced or added.

        The joints and supplies are checked together (a member's ps1 against its set point).
        """
        return _configure(self.name, self.folder, {**self.parameters, **(parameters or {})}, self.cascades,
                          self.extra, {**self.supplies, **(supplies or {})})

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
        # Chamber-2 actuators and reservoirs are packed from several joints' parameters at once
        # (_configure): a model with either is compiled afresh.
        if self.reservoirs or self.two_pressures or any(
                compiled_layout(parameters[j]) != compiled_layout(self.parameters[j]) for j in changes):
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
    return (params.thermal_model, params.leakage.active, params.valve_dynamics.active, params.activation_size,
            params.circuit.kind, params.supply)


def _compile(mjcf: Path, parameters: dict[str, ActuatorParameters], supplies: dict[str, Supply]) -> mujoco.MjModel:
    """Compile ``mjcf`` through ``mujoco.MjSpec`` with the pneumatic actuators' extension room.

    The MJCF declares no pneumarm specifics beyond the base actdim: the user rows
    (``nuser_actuator``), the activation blocks of the extensions (leakage, valve dynamics), chamber
    2's actuators of the two-pressure circuits and the reservoir actuators of the shared supplies
    that have members are added here. A model without extensions compiles to exactly what
    ``MjModel.from_xml_path`` gives.
    """
    if not mjcf.is_file():
        raise ParameterError(f"{mjcf}: no such MJCF file")
    try:
        return _compile_spec(mjcf, parameters, supplies)
    except ParameterError:
        raise
    except ValueError as error:  # MuJoCo's parse and compile errors: file, line, element
        raise ParameterError(describe_mujoco_error(mjcf, error)) from None


def chamber2_reference(model: mujoco.MjModel, joint_id: int, params: ActuatorParameters) -> float:
    """Where chamber 2 of ``params``' joint holds only its dead volume, in [m] or [rad].

    The circuit's ``reference_position``, else the end of the joint's range farther from chamber
    1's reference position (chamber 2 is smallest where chamber 1 is largest).

    Raises:
        ParameterError: for an unlimited joint without ``circuit.reference_position``.
    """
    given = params.circuit.reference_position
    if given is not None:
        return float(given)
    if not model.jnt_limited[joint_id]:
        raise ParameterError(f"ActuatorParameters[{params.joint}].circuit.reference_position: required for the "
                             f"unlimited joint {params.joint!r} (circuit {params.circuit.kind!r})")
    low, high = (float(x) for x in model.jnt_range[joint_id])
    q_ref = params.reference_position
    return high if abs(high - q_ref) >= abs(low - q_ref) else low


def _chamber2_parameters(model: mujoco.MjModel, parameters: dict[str, ActuatorParameters]
                         ) -> dict[str, ActuatorParameters]:
    """Chamber 2's actuator parameters by joint, for the joints whose circuit has two pressures."""
    out = {}
    for joint, params in parameters.items():
        if params.circuit.two_pressures:
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint)
            if jid < 0:
                raise ParameterError(f"ActuatorParameters[{joint}]: the MJCF has no joint {joint!r}")
            out[joint] = params.chamber2(chamber2_reference(model, jid, params))
    return out


def _chamber2_act(params: ActuatorParameters) -> np.ndarray:
    """A keyframe's act block of chamber 2's actuator: zero masses, (T2 = Ts,) spool centred, p2 at reset."""
    act = np.zeros(params.activation_size)
    if params.thermal_model == "energy":
        act[activation.TEMPERATURE] = params.supply_temperature
    act[-1] = params.chamber2_initial_pressure
    return act


def reservoir_name(supply: str) -> str:
    """The MuJoCo actuator name of supply ``supply``'s reservoir."""
    return f"supply_{supply}"


def _active_supplies(parameters: dict[str, ActuatorParameters], supplies: dict[str, Supply]) -> list[str]:
    """The supplies with at least one member, in declaration order."""
    return [name for name in supplies if any(p.supply == name for p in parameters.values())]


def _add_reservoirs(spec: mujoco.MjSpec, parameters: dict[str, ActuatorParameters],
                    supplies: dict[str, Supply]) -> None:
    """Append a forceless actuator per supply with members: its act holds [m_delivered, m_drawn, p_r].

    Appended after every actuator of the MJCF, so MuJoCo evaluates its act_dyn after its
    members' in each pass (the reservoir sums their supply-mass rates). Fixed gain 0, no bias
    and gear 0 on a member's joint: it exerts nothing and MuJoCo never calls the gain and bias
    callbacks for it. Keyframes get m_delivered = 0 and p_r = p_set.
    """
    for name in _active_supplies(parameters, supplies):
        actuator_name = reservoir_name(name)
        if spec.actuator(actuator_name) is not None:
            raise ParameterError(f"supplies.{name}: the MJCF already has an actuator {actuator_name!r}, the name "
                                 "of this supply's reservoir; rename one of them")
        member = next(j for j, p in parameters.items() if p.supply == name)
        reservoir = spec.add_actuator()
        reservoir.name = actuator_name
        reservoir.dyntype = mujoco.mjtDyn.mjDYN_USER
        reservoir.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        reservoir.gainprm = np.zeros(10)
        reservoir.biastype = mujoco.mjtBias.mjBIAS_NONE
        reservoir.actdim = activation.RESERVOIR_SIZE
        reservoir.trntype = mujoco.mjtTrn.mjTRN_JOINT
        reservoir.target = member
        reservoir.gear = np.zeros(6)
        start = np.zeros(activation.RESERVOIR_SIZE)
        start[activation.RESERVOIR_PRESSURE] = supplies[name].set_pressure
        for key in spec.keys:
            if len(key.act) > 0:
                key.act = np.concatenate([np.asarray(key.act, dtype=float), start])


def _compile_spec(mjcf: Path, parameters: dict[str, ActuatorParameters], supplies: dict[str, Supply]
                  ) -> mujoco.MjModel:
    spec = mujoco.MjSpec.from_file(str(mjcf))
    if spec.nuser_actuator < activation.USER_SIZE:
        spec.nuser_actuator = activation.USER_SIZE
    grown = {}
    for joint, params in parameters.items():
        actuator = spec.actuator(joint)
        # Only a declared base actdim grows; anything else is reported by _configure's check.
        if actuator is not None and params.activation_size != activation.activation_size(params.thermal_model) \
                and actuator.actdim == activation.activation_size(params.thermal_model):
            grown[joint] = params.activation_size
    two = [joint for joint, params in parameters.items() if params.circuit.two_pressures]
    if not grown and not two:
        _add_reservoirs(spec, parameters, supplies)
        return spec.compile()
    # The keyframes' act vectors follow the actuator order: move each actuator's values to its
    # new address, p1 to its new last slot, and start the inserted blocks at zero; chamber 2's
    # actuators come last, so their blocks are appended.
    before = spec.compile()
    chambers2 = _chamber2_parameters(before, parameters)
    sizes = before.actuator_actnum.copy()
    for joint, size in grown.items():
        spec.actuator(joint).actdim = size
        sizes[mujoco.mj_name2id(before, mujoco.mjtObj.mjOBJ_ACTUATOR, joint)] = size
    appended = []
    for joint in two:
        first = spec.actuator(joint)
        if first is None:
            continue  # reported by _configure
        first.ctrlrange = np.array([-1.0, 1.0])  # a signed valve command
        second = spec.add_actuator(name=joint + activation.CHAMBER2_SUFFIX, target=joint,
                                   trntype=mujoco.mjtTrn.mjTRN_JOINT)
        second.dyntype = mujoco.mjtDyn.mjDYN_USER
        second.gaintype = mujoco.mjtGain.mjGAIN_USER
        second.biastype = mujoco.mjtBias.mjBIAS_USER
        second.actdim = chambers2[joint].activation_size
        second.gear = -np.asarray(first.gear)
        second.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        second.ctrlrange = np.array([-1.0, 1.0])
        appended.append(_chamber2_act(chambers2[joint]))
    addresses = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    for k, key in enumerate(spec.keys):
        if len(key.ctrl) > 0:
            key.ctrl = np.concatenate([np.asarray(key.ctrl), np.zeros(len(appended))])
        if len(key.act) == 0:
            continue
        act = np.zeros(int(sizes.sum()))
        for i in range(before.nu):
            start, count = before.actuator_actadr[i], before.actuator_actnum[i]
            if count > 0:
                old = before.key_act[k, start:start + count]
                act[addresses[i]:addresses[i] + count - 1] = old[:-1]
                act[addresses[i] + sizes[i] - 1] = old[-1]
        key.act = np.concatenate([act, *appended])
    _add_reservoirs(spec, parameters, supplies)
    return spec.compile()


def _pack_actuator(model: mujoco.MjModel, aid: int, jid: int, params: ActuatorParameters, mjcf_name: str,
                   joint: str) -> None:
    """Check the chamber volumes and write ``params`` into actuator ``aid``'s rows and its joint's friction."""
    gear = float(model.actuator_gear[aid, 0])
    if gear not in (1.0, -1.0):
        raise ParameterError(f"{mjcf_name}: actuator {joint!r}: gear = {gear!r}: must be 1 or -1")
    check_stroke_volumes(model, jid, params, gear)
    dyn, gain, bias = pack_parameters(params.chamber1(), gear, params.atmospheric_pressure, params.supply_temperature)
    model.actuator_dynprm[aid], model.actuator_gainprm[aid], model.actuator_biasprm[aid] = dyn, gain, bias
    model.actuator_user[aid, :activation.USER_SIZE] = pack_user(params)
    # The break-away level: MuJoCo's stick-slip holds up to s Fs (the per-run friction scale s).
    model.dof_frictionloss[model.jnt_dofadr[jid]] = params.friction.scale * params.stiction_friction


def _configure(name: str, folder: Path, parameters: dict[str, ActuatorParameters],
               cascades: dict[str, CascadeSettings], extra: dict[str, object],
               supplies: dict[str, Supply] | None = None) -> PneumaticModel:
    mjcf = mjcf_path(folder)
    supplies = dict(supplies or {})
    check_supplies(parameters, supplies, mjcf.name)
    started = time.perf_counter()
    model = _compile(mjcf, parameters, supplies)
    _LOG.debug("model %s: compiled %s in %.0f ms (%d pneumatic joints, %d actuators, time step %g s, %s)", name,
               mjcf, 1e3 * (time.perf_counter() - started), len(parameters), model.nu, model.opt.timestep,
               mujoco.mjtIntegrator(model.opt.integrator).name)
    user = mujoco.mjtDyn.mjDYN_USER
    rows = []
    chambers2: dict[str, ActuatorParameters] = {}
    second_ids: dict[str, int] = {}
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
        if params.circuit.two_pressures:
            gear = float(model.actuator_gear[aid, 0])
            second = params.chamber2(chamber2_reference(model, jid, params))
            chambers2[joint] = second
            aid2 = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, second.joint)
            check_stroke_volumes(model, jid, second, -gear)
            dyn, gain, bias = pack_parameters(second, -gear, second.chamber2_initial_pressure,
                                              second.supply_temperature)
            model.actuator_dynprm[aid2], model.actuator_gainprm[aid2], model.actuator_biasprm[aid2] = dyn, gain, bias
            model.actuator_user[aid2, :activation.USER_SIZE] = pack_user(second)
            if params.leakage.seal > 0.0:
                _couple_seal(model, aid, aid2)
            second_ids[joint] = aid2
        rows.append((aid, jid, joint))
    rows.sort()
    joints = tuple(r[2] for r in rows)
    aids = np.array([r[0] for r in rows], dtype=np.int64)
    jids = np.array([r[1] for r in rows], dtype=np.int64)
    act_start = model.actuator_actadr[aids].astype(np.int64)
    act_end = act_start + np.array([parameters[j].activation_size - 1 for j in joints], dtype=np.int64)
    kinds = tuple(JointKind.of_mujoco(int(model.jnt_type[j]), f"{mjcf.name}: joint of actuator") for j in jids)
    aids2 = np.array([second_ids.get(j, -1) for j in joints], dtype=np.int64)
    start2 = np.where(aids2 >= 0, model.actuator_actadr[np.maximum(aids2, 0)], -1).astype(np.int64)
    end2 = np.where(aids2 >= 0, start2 + model.actuator_actnum[np.maximum(aids2, 0)] - 1, -1).astype(np.int64)
    reservoirs, reservoir_ids = _configure_reservoirs(model, parameters, supplies)
    supply_addresses = np.array([reservoirs[parameters[j].supply] + activation.RESERVOIR_PRESSURE
                                 if parameters[j].supply else -1 for j in joints], dtype=np.int64)
    return PneumaticModel(
        name=name, folder=folder, model=model, joints=joints,
        parameters={j: parameters[j] for j in joints}, cascades=cascades,
        actuator_ids=aids, joint_ids=jids,
        qpos_addresses=model.jnt_qposadr[jids].astype(np.int64),
        dof_addresses=model.jnt_dofadr[jids].astype(np.int64),
        pressure_addresses=act_end, mass_addresses=act_start + activation.SUPPLY_MASS,
        gears=model.actuator_gear[aids, 0].copy(), joint_kinds=kinds, extra=extra, supplies=supplies,
        reservoirs=reservoirs, reservoir_ids=reservoir_ids, supply_addresses=supply_addresses,
        circuits=tuple(parameters[j].circuit.kind for j in joints), chamber2_parameters=chambers2,
        chamber2_actuator_ids=aids2, chamber2_pressure_addresses=end2,
        chamber2_mass_addresses=np.where(aids2 >= 0, start2 + activation.SUPPLY_MASS, -1).astype(np.int64))


def _couple_seal(model: mujoco.MjModel, chamber1: int, chamber2: int) -> None:
    """Point the seal leak of chamber-1 actuator ``chamber1`` at chamber-2 actuator ``chamber2``'s state, and back.

    Each reads the other's state through the other's actuator index (docs/physics.md, "Leakage").
    """
    user = model.actuator_user
    user[chamber1, activation.USER_SEAL] = activation.SEAL_TO_PEER
    user[chamber1, activation.USER_SEAL_PEER] = chamber2
    user[chamber2, activation.USER_SEAL] = activation.SEAL_FROM_PEER
    user[chamber2, activation.USER_SEAL_PEER] = chamber1


def _configure_reservoirs(model: mujoco.MjModel, parameters: dict[str, ActuatorParameters],
                          supplies: dict[str, Supply]) -> tuple[dict[str, int], dict[str, int]]:
    """Pack each reservoir's parameters and point its members' user rows at its pressure.

    Returns:
        The act address of each reservoir's block and its actuator index, by supply name.
    """
    addresses, ids = {}, {}
    for name in _active_supplies(parameters, supplies):
        rid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, reservoir_name(name))
        members = [j for j, p in parameters.items() if p.supply == name]
        first = parameters[members[0]]
        model.actuator_dynprm[rid] = pack_supply(supplies[name], first.gas_constant, first.supply_temperature)
        adr = int(model.actuator_actadr[rid])
        # A two-pressure member's chamber-2 valve draws from the reservoir too.
        chambers = [*members, *(j + activation.CHAMBER2_SUFFIX for j in members
                                if parameters[j].circuit.two_pressures)]
        for joint in chambers:
            aid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, joint)
            if aid > rid:  # the reservoir sums act_dot of the actuators evaluated before it
                raise ParameterError(f"supplies.{name}: actuator {joint!r} comes after the reservoir")
            model.actuator_user[aid, activation.USER_SUPPLY] = activation.SUPPLY_MEMBER
            model.actuator_user[aid, activation.USER_SUPPLY_ACT] = adr + activation.RESERVOIR_PRESSURE
            model.actuator_user[aid, activation.USER_SUPPLY_ACTUATOR] = rid
        addresses[name], ids[name] = adr, rid
    return addresses, ids


def load_model(name: str | Path, **overrides: ActuatorParameters) -> PneumaticModel:
    """Compile model ``name`` (a shipped model's name or a model folder) with its parameters.

    Args:
        name: Model name as listed by :func:`available_models`, or a model folder.
        **overrides: Replacement :class:`ActuatorParameters` by joint name.
    """
    folder = model_folder(name)
    toml = folder / PARAMETER_FILE
    # A variant's document is its base's with its own tables merged on top (pneumarm.model.folder).
    document = model_document(folder)
    _check_controller(toml, document)
    file: ParameterFile = load_parameter_file(toml, document)
    parameters = dict(file.actuators)
    for joint, params in overrides.items():
        if joint not in parameters:
            raise ParameterError(f"overrides: joint {joint!r} has no actuator; allowed: {sorted(parameters)}")
        parameters[joint] = params
    gripper = file.extra.get("gripper")
    if gripper is not None and gripper not in parameters:
        raise ParameterError(f"{folder / 'pneumatics.toml'}: gripper = {gripper!r}: must be one of "
                             f"{sorted(parameters)}")
    return _configure(folder.name, folder, parameters, dict(file.cascades), dict(file.extra), dict(file.supplies))


def _check_controller(toml: Path, document: dict[str, Any]) -> str | None:
    """The ``controller`` a model's document declares (None: none), checked to be a name."""
    controller = document.get(CONTROLLER_KEY)
    if controller is not None and (not isinstance(controller, str) or not controller.strip()):
        raise ParameterError(f"{toml}: {CONTROLLER_KEY} = {controller!r}: must be the name of the controller runs use "
                             "when none is given: a registered name (pneumarm list) or 'package.module:Class'")
    return controller


def declared_controller(name: str | Path) -> str | None:
    """The controller model ``name`` declares for runs that name none (``controller = "..."``), or None.

    Reads the model's ``pneumatics.toml`` (a variant's merged over its base's) without compiling it.

    Raises:
        ParameterError: for an unknown model, a bad ``base`` or a ``controller`` that is no name.
    """
    folder = model_folder(name)
    return _check_controller(folder / PARAMETER_FILE, model_document(folder))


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
