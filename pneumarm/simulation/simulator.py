"""The closed loop: MuJoCo physics with pneumatic actuators, sampled sensors and a controller.

Data flow per control period: true joint state -> :class:`SensorFrontEnd` (A/D, noise,
filters) -> ``controller.compute`` -> PWM duty -> the duty the valve sees in ``data.ctrl``
(latched at carrier starts or followed, :func:`pneumarm.physics.pwm.latch_duties`) -> ``mj_step`` for
``control_period / timestep`` physics steps, during which the actuator callbacks integrate the
valve flow and chamber pressures (:mod:`pneumarm.actuator.bridge`).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time as wallclock
from collections.abc import Callable, Iterable
from pathlib import Path

import mujoco
import numpy as np
from numba import njit

from pneumarm import _validate as v
from pneumarm.actuator import activation
from pneumarm.actuator.bridge import GAIN_PS1, CallbackDispatcher
from pneumarm.control.protocol import (
    CHAMBER2_COMMANDED,
    COMMAND_RANGES,
    MODE_POSITION,
    Controller,
    Measurement,
    Plant,
    Reference,
    commands_valves,
    filter_cutoffs,
)
from pneumarm.errors import ControllerError, ParameterError, SimulationError
from pneumarm.model.loader import PneumaticModel, load_model
from pneumarm.model.preflight import check_timestep, raised_time_constants
from pneumarm.motion.script import FaultStep
from pneumarm.physics.pwm import count_valve_switches, latch_duties, valve_is_open, valve_states
from pneumarm.simulation import health, native_loop
from pneumarm.simulation.contacts import ContactMonitor
from pneumarm.simulation.interrupts import held
from pneumarm.simulation.recording import SIGNALS, Recording, TimeseriesWriter, circuit_signals
from pneumarm.simulation.sensors import SensorFrontEnd, SensorSettings, gather, low_pass_coefficient, sense_supply
from pneumarm.simulation.valve_life import SwitchLog

__all__ = ["INTEGRATORS", "MAX_CONTROL_PERIODS", "Simulator", "control_periods"]

INTEGRATORS = {"euler": mujoco.mjtIntegrator.mjINT_EULER, "rk4": mujoco.mjtIntegrator.mjINT_RK4,
               "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
               "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT}

_COMMAND, _POSITION, _VELOCITY, _PRESSURE, _DUTY, _VALVE, _AIR, _SUPPLY = (SIGNALS.index(s) for s in SIGNALS)

ReferenceSource = Callable[[float, Reference], None]
"""Fills the reference for the given time in [s]."""
Observer = Callable[["Simulator"], None]


class Simulator:
    """A pneumatic model, its MuJoCo data and a controller, stepped per control period.

    Use as a context manager (or call :meth:`close`): it owns a share of the process-global
    actuator callbacks (and of MuJoCo's warning handler) while open.

    Each simulator steps its own copy of the compiled model (:attr:`model`, also
    ``pneumatic.model``), so simulators built from one :class:`PneumaticModel` never share a
    time step, a reference state or a fault.

    After every control period :meth:`step` checks the controller's duties and the state
    (:mod:`pneumarm.simulation.health`) and raises :class:`~pneumarm.errors.ControllerError` or
    :class:`~pneumarm.errors.SimulationError` on the first failure. MuJoCo's own warnings are
    collected in :attr:`warnings` instead of being printed.
    """

    def __init__(self, model: PneumaticModel | str, controller: Controller, *,
                 control_period: float = 1e-3, timestep: float | None = None,
                 integrator: str | None = None, sensors: SensorSettings | None = None,
                 native: bool = True, pressure_tolerance: float = health.PRESSURE_TOLERANCE) -> None:
        """Create the simulator.

        Args:
            model: A loaded :class:`PneumaticModel` or a model name (the simulator copies the
                compiled model: parameters are written into its copy at reset).
            controller: Any object implementing :class:`pneumarm.control.protocol.Controller`.
            control_period: Controller sample period in [s]; an integer multiple of the step.
            timestep: Physics step in [s] (default: the MJCF's).
            integrator: "euler", "rk4", "implicitfast" or "implicit" (default: the MJCF's).
            sensors: A/D and noise settings (default ideal).
            native: Use the compiled callbacks (False: Python callbacks, for debugging).
            pressure_tolerance: How far a chamber pressure may leave [p_atm, p_supply] before the
                health monitor stops the run, as a fraction of p_supply - p_atm, in (0, 1] [-].

        Raises:
            ParameterError: for a control or PWM period that is not an integer multiple of the
                physics step, an unknown integrator, a time step too large for the stiffest
                chamber (:func:`pneumarm.model.preflight.check_timestep`), exact PWM edges
                (``pwm_edges = "exact"``) with RK4, or a keyframe without the chamber state.
        """
        loaded = load_model(model) if isinstance(model, str) else model
        # Own copy: reset writes the reference state into the model, faults change its supplies.
        self.pneumatic = dataclasses.replace(loaded, model=copy.deepcopy(loaded.model))
        self.model = self.pneumatic.model
        if timestep is not None:
            self.model.opt.timestep = v.positive("Simulator", "timestep", timestep)
        if integrator is not None:
            v.one_of("Simulator", "integrator", integrator, tuple(INTEGRATORS))
            self.model.opt.integrator = INTEGRATORS[integrator]
        self.timestep = float(self.model.opt.timestep)
        self.integrator = next(name for name, value in INTEGRATORS.items() if value == self.model.opt.integrator)
        v.in_range("Simulator", "pressure_tolerance", pressure_tolerance, 0.0, 1.0, low_open=True)
        check_timestep(self.pneumatic, self.model, self.timestep, self.integrator, pressure_tolerance)
        _check_pwm_edges(self.pneumatic, self.integrator)
        _check_spools(self.pneumatic, self.timestep)
        v.positive("Simulator", "control_period", control_period)
        self.substeps = v.integer_multiple("Simulator", "control_period", control_period,
                                           "timestep", self.timestep)
        carrier_steps = {joint: v.integer_multiple(f"ActuatorParameters[{joint}]", "pwm_period",
                                                   params.pwm_period, "timestep", self.timestep)
                         for joint, params in self.pneumatic.parameters.items()}
        self.control_period = control_period
        self.controller = controller
        self.native = native
        p = self.pneumatic
        self.joints = p.joints
        circuits = p.circuits or tuple("paper" for _ in p.joints)
        references2 = np.array([p.chamber2_parameters[j].reference_position if j in p.chamber2_parameters
                                else math.nan for j in p.joints])
        self.plant = Plant(joints=p.joints, parameters=p.parameters, cascades=p.cascades,
                           gears=p.gears, control_period=control_period, joint_kinds=p.joint_kinds,
                           circuits=circuits, chamber2_reference=references2)
        n = len(p.joints)
        self.valve_commands = commands_valves(controller)
        if not self.valve_commands:
            for joint, circuit in zip(p.joints, circuits):
                if circuit != "paper":
                    raise ParameterError(
                        f"controller {getattr(controller, 'name', type(controller).__name__)!r} writes one duty per "
                        f"joint (the paper's circuit); joint {joint!r} has circuit {circuit!r}: use a controller "
                        "that commands every valve (valve_commands = True, docs/controllers.md)")
        # The filters belong to the controller (the paper's Fig 3): it declares their cut-offs.
        self.sensors = SensorFrontEnd(sensors or SensorSettings(), filter_cutoffs(controller, self.plant),
                                      control_period)
        self.measurement = Measurement(*(np.zeros(n) for _ in range(10)))
        self.reference = Reference.hold(np.zeros(n))
        self.duty = np.zeros(n)
        # Every valve command of every joint (valve_commands controllers): (joints, 2).
        self.command = np.zeros((n, 2))
        self._setup_chambers(control_period)
        # The controller writes ``duty``; ``valve_duty`` is what each valve sees now (latched:
        # read at its last carrier start) and ``applied_duty`` what it saw at the start of the
        # last control period (recorded, with the valve state it implies).
        self.applied_duty = np.zeros(n)
        # Per chamber actuator (chamber 1 of every joint, then chamber 2 of the two-pressure ones).
        owners = [*range(n), *self._chamber2_joints]
        self._periods = np.array([p.parameters[p.joints[j]].pwm_period for j in owners])
        self._carrier_steps = np.array([carrier_steps[p.joints[j]] for j in owners], dtype=np.int64)
        self._latched = np.array([p.parameters[p.joints[j]].pwm_sampling == "latched" for j in owners])
        self._exact_edges = np.array([p.parameters[p.joints[j]].pwm_edges == "exact" for j in owners])
        self.valve_duty = np.zeros(len(owners))
        self.applied_command = np.zeros(len(owners))
        """The command each chamber's valve saw at the start of the last control period (chamber 1 of
        every joint, then chamber 2 of the two-pressure ones), recorded with the valve states."""
        # Per valve (valve_names): what it switches on, from the chamber commands.
        self._valve_periods = self._periods[self._valve_source]
        self._valve_exact = self._exact_edges[self._valve_source]
        self._valve_level = np.zeros(len(self._valve_source))
        self._valve_state = np.zeros(len(self._valve_source), dtype=bool)
        self._spool_side = np.zeros(len(self._valve_source))  # a 5/3 spool's last open side (+1, -1)
        self._switches = np.zeros(len(self._valve_source), dtype=np.int64)
        self._madr = _diagonal_addresses(self.model, p.dof_addresses)
        # Each valve's fixed supply ps1 as the faults set it (recorded for joints without a reservoir).
        self._supply_fixed = np.array([p.parameters[j].supply_pressure for j in p.joints])
        self._contiguous = bool(np.array_equal(self._chamber_ids, np.arange(len(owners))))
        self.data = mujoco.MjData(self.model)
        self.health_limits = health.HealthLimits.of(self.pneumatic, pressure_tolerance)
        self._warning_counts = self.data.warning.number  # a live view of d.warning[i].number
        # Views of the state for the per-period check (each d.<field> access builds a new view).
        self._state = (self.data.qpos, self.data.qvel, self.data.act, self.data.qacc_smooth)
        self._warnings_before = np.zeros_like(self._warning_counts)
        self._min_advance = health.TIME_ADVANCE * self.substeps * self.timestep
        self.warnings: list[str] = raised_time_constants(self.model)
        """MuJoCo's warning messages raised while stepping this simulator, in order, after the
        constraints whose time constants MuJoCo raises at this step (``raised_time_constants``)."""
        self.native_periods = 0
        """Control periods of the last :meth:`run` that ran as compiled code."""
        self.fault_events: list[dict[str, object]] = []
        """Faults applied since reset: time [s], joint, fault and its settings, in order."""
        self._fault_queue: list[tuple[float, int, FaultStep]] = []
        self._next_fault = math.inf
        self._stuck = np.full(n, -1.0)  # duty a stuck valve sees (1 open, 0 closed); -1: free
        self._any_stuck = False
        self._closed = False
        CallbackDispatcher.acquire(native=native)
        health.WarningLog.acquire()
        try:
            self.reset()
        except BaseException:
            self.close()
            raise

    def _setup_chambers(self, control_period: float) -> None:
        """The chamber actuators, the valves and their commands of each joint's circuit (docs/physics.md)."""
        p = self.pneumatic
        n = len(p.joints)
        ids2 = p.chamber2_actuator_ids if len(p.chamber2_actuator_ids) else np.full(n, -1, dtype=np.int64)
        self._chamber2_joints = [j for j in range(n) if ids2[j] >= 0]
        self._chamber_ids = np.concatenate([p.actuator_ids, ids2[self._chamber2_joints]]).astype(np.int64)
        self._tied = np.array([p.parameters[p.joints[j]].circuit.tied for j in self._chamber2_joints], dtype=bool)
        self._chamber_command = np.zeros(len(self._chamber_ids))
        names, source, how = [], [], []
        for j, joint in enumerate(p.joints):
            second = n + self._chamber2_joints.index(j) if j in self._chamber2_joints else -1
            for name, chamber, level in _VALVES[self.plant.circuit(j)]:
                names.append((joint, name))
                source.append(j if chamber == 0 else second)
                how.append(level)
        self.valve_names: tuple[tuple[str, str], ...] = tuple(names)
        """(joint, valve) of every valve, in the order of the per-valve switch counts."""
        self._valve_source = np.array(source, dtype=np.int64)
        self._valve_how = np.array(how, dtype=np.int64)
        self._valve_joint = np.array([p.joints.index(joint) for joint, _ in names], dtype=np.int64)
        # The paper's circuit everywhere: each valve sees its chamber's duty as it is.
        self._one_valve_per_joint = bool(not self._chamber2_joints
                                         and np.array_equal(self._valve_source, np.arange(n))
                                         and not np.any(self._valve_how))
        cutoffs = filter_cutoffs(self.controller, self.plant)
        self._p2_coefficient = np.array([low_pass_coefficient(c, control_period) for c in cutoffs])
        self._p2_regulated = np.array([p.parameters[j].regulated_pressure for j in p.joints])
        self._p2_address = np.array(p.chamber2_pressure_addresses if len(p.chamber2_pressure_addresses)
                                    else np.full(n, -1), dtype=np.int64)
        self._mass2_address = np.array(p.chamber2_mass_addresses if len(p.chamber2_mass_addresses)
                                       else np.full(n, -1), dtype=np.int64)
        # The recording's circuit columns: per joint beyond the paper's circuit, {signal: column}.
        self._circuit_columns: list[tuple[int, dict[str, int]]] = []
        self._spool_address = np.full(n, -1, dtype=np.int64)
        first = 0
        for j in self._chamber2_joints:
            signals = circuit_signals(self.plant.circuit(j))
            self._circuit_columns.append((j, {name: first + k for k, name in enumerate(signals)}))
            first += len(signals)
            params = p.parameters[p.joints[j]]
            if params.circuit.proportional:
                start = int(p.pressure_addresses[j]) - (params.activation_size - 1)
                self._spool_address[j] = start + activation.spool_slot(params.thermal_model, params.leakage.active)

    # --- lifecycle ---------------------------------------------------------------------------
    def close(self) -> None:
        """Release the actuator callbacks (idempotent)."""
        if not self._closed:
            self._closed = True
            CallbackDispatcher.release()
            health.WarningLog.release()

    def __enter__(self) -> Simulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        if not getattr(self, "_closed", True):
            self.close()

    # --- state ---------------------------------------------------------------------------------
    def reset(self, positions: dict[str, float] | None = None, pressures: dict[str, float] | None = None,
              *, keyframe: str | None = "home", hold_preset: bool = False,
              reference: dict[str, float] | None = None) -> None:
        """Reset to a keyframe, then override joint positions and chamber-1 pressures.

        The initial chamber state is the reference state (p10, T10 = Ts) of the polytropic law.

        Args:
            positions: Joint positions in [m] or [rad] by joint name.
            pressures: Chamber-1 pressures in [Pa] by pneumatic joint name; ``"<joint>.chamber2"``:
                chamber 2's of a two-pressure circuit.
            keyframe: Keyframe to start from (None: MuJoCo's defaults; act then starts at p4).
            hold_preset: Ask the controller to start as if holding this state.
            reference: Initial reference positions (default: the initial positions).
        """
        m, d, p = self.model, self.data, self.pneumatic
        key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, keyframe) if keyframe else -1
        if keyframe and key < 0:
            raise ParameterError(f"Simulator.reset.keyframe = {keyframe!r}: the model has no such keyframe")
        if key >= 0:
            self._check_keyframe(key, keyframe or "")
            mujoco.mj_resetDataKeyframe(m, d, key)
        else:
            mujoco.mj_resetData(m, d)
            for j, joint in enumerate(p.joints):
                d.act[p.pressure_addresses[j]] = p.parameters[joint].atmospheric_pressure
        for joint, value in (positions or {}).items():
            jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, joint)
            if jid < 0:
                raise ParameterError(f"Simulator.reset.positions: unknown joint {joint!r}")
            low, high = m.jnt_range[jid]
            if m.jnt_limited[jid] and not low <= value <= high:
                raise ParameterError(f"Simulator.reset.positions[{joint!r}] = {value!r}: must be in "
                                     f"[{low:g}, {high:g}]")
            d.qpos[m.jnt_qposadr[jid]] = value
        second = {joint: value for joint, value in (pressures or {}).items()
                  if joint.endswith(activation.CHAMBER2_SUFFIX)
                  and joint.removesuffix(activation.CHAMBER2_SUFFIX) in p.chamber2_parameters}
        for joint, value in (pressures or {}).items():
            if joint in second:
                continue
            if joint not in p.joints:
                allowed = [*p.joints, *(j + activation.CHAMBER2_SUFFIX for j in p.chamber2_parameters)]
                raise ParameterError(f"Simulator.reset.pressures: {joint!r} is not a pneumatic joint (or the "
                                     f"chamber 2 of one with two pressures); allowed: {allowed}")
            params = p.parameters[joint]
            v.in_range(f"Simulator.reset.pressures[{joint!r}]", "pressure", value,
                       0.5 * params.atmospheric_pressure, 2.0 * params.supply_pressure)
            d.act[p.pressure_addresses[p.joints.index(joint)]] = value
        for j, joint in enumerate(p.joints):
            params = p.parameters[joint]
            adr = p.pressure_addresses[j]
            start = adr - (params.activation_size - 1)  # p1 is the last slot
            d.act[start + activation.NET_MASS] = d.act[start + activation.SUPPLY_MASS] = 0.0
            if params.leakage.active:
                block = start + activation.leakage_slot(params.thermal_model)
                d.act[block:block + activation.LEAKAGE_SLOTS] = 0.0
            if params.spool_dynamics.active:  # the valve de-energised and at rest in its exhaust position
                block = start + activation.valve_dynamics_slot(params.thermal_model, params.leakage.active)
                d.act[block:block + activation.VALVE_DYNAMICS_SLOTS] = 0.0
            if params.thermal_model == "energy":
                d.act[start + activation.TEMPERATURE] = params.supply_temperature
            if params.circuit.proportional:
                d.act[start + activation.spool_slot(params.thermal_model, params.leakage.active)] = 0.0
            p.set_reference_state(joint, float(d.act[adr]), params.supply_temperature)
            if j in self._chamber2_joints:
                adr2 = int(p.chamber2_pressure_addresses[j])
                chamber2 = p.chamber2_parameters[joint]
                start2 = adr2 - (chamber2.activation_size - 1)
                d.act[start2:adr2] = 0.0  # masses and the spool
                if key < 0 or not m.key_act[key].any():
                    d.act[adr2] = chamber2.chamber2_initial_pressure
                given = second.get(joint + activation.CHAMBER2_SUFFIX)
                if given is not None:
                    v.in_range(f"Simulator.reset.pressures[{joint + activation.CHAMBER2_SUFFIX!r}]", "pressure",
                               given, 0.5 * params.atmospheric_pressure, 2.0 * params.supply_pressure)
                    d.act[adr2] = given
                if chamber2.thermal_model == "energy":
                    d.act[start2 + activation.TEMPERATURE] = chamber2.supply_temperature
                p.set_chamber2_reference_state(joint, float(d.act[adr2]), chamber2.supply_temperature)
        for name, adr in p.reservoirs.items():  # a shared supply starts full, at its set point
            d.act[adr:adr + activation.RESERVOIR_SIZE] = 0.0
            d.act[adr + activation.RESERVOIR_PRESSURE] = p.supplies[name].set_pressure
        d.ctrl[:] = 0.0
        self.valve_duty[:] = 0.0
        self.command[:] = 0.0
        self.applied_duty[:] = 0.0
        self.applied_command[:] = 0.0
        self._clear_faults()
        mujoco.mj_forward(m, d)
        self.warnings.extend(health.WarningLog.drain())
        self._warnings_before[:] = self._warning_counts
        self._tick = 0
        self._physics_step = round(d.time / self.timestep)
        self._switches[:] = 0
        self._valve_state[:] = False
        self._spool_side[:] = 0.0
        self._sense(initial=True)
        start = {j: float(d.qpos[a]) for j, a in zip(p.joints, p.qpos_addresses)}
        start.update(reference or {})
        self.reference = Reference.hold(np.array([start[j] for j in p.joints]))
        self.controller.reset(self.plant, self.measurement, self.reference, hold_preset)

    def _check_keyframe(self, key: int, name: str) -> None:
        """Refuse a keyframe whose act does not hold a plausible chamber pressure per joint."""
        m, p = self.model, self.pneumatic
        for j, joint in enumerate(p.joints):
            pressure = float(m.key_act[key, p.pressure_addresses[j]])
            params = p.parameters[joint]
            low, high = 0.5 * params.atmospheric_pressure, 2.0 * params.supply_pressure
            if not low <= pressure <= high:
                missing = " (the keyframe has no act: MuJoCo fills it with zeros)" if not m.key_act[key].any() else ""
                raise ParameterError(
                    f"{p.name}: keyframe {name!r}: act[{p.pressure_addresses[j]}] (chamber-1 pressure of joint "
                    f"{joint!r}) = {pressure:g} Pa{missing}: must be in [{low:g}, {high:g}] Pa; give the "
                    f"keyframe an act with [net mass, supply mass, (T1,) p1] per pneumatic actuator, "
                    f"e.g. p1 = atmospheric_pressure = {params.atmospheric_pressure:g} Pa")

    # --- faults --------------------------------------------------------------------------------
    def _clear_faults(self) -> None:
        p = self.pneumatic
        for j, joint in enumerate(p.joints):
            self.model.actuator_gainprm[p.actuator_ids[j], GAIN_PS1] = p.parameters[joint].supply_pressure
            if j in self._chamber2_joints:
                self.model.actuator_gainprm[p.chamber2_actuator_ids[j], GAIN_PS1] = p.parameters[joint].supply_pressure
            self._supply_fixed[j] = p.parameters[joint].supply_pressure
        self._stuck.fill(-1.0)
        self._any_stuck = False
        self._fault_queue = []
        self._next_fault = math.inf
        self.fault_events = []

    def schedule_faults(self, faults: Iterable[tuple[float, int, FaultStep]]) -> None:
        """Apply each fault when simulated time reaches its start (``Trajectory.faults``).

        Args:
            faults: ``(start time in [s], step number, FaultStep)``; cleared by :meth:`reset`.

        Raises:
            ParameterError: for a joint that is not pneumatic or a supply drop outside
                [atmospheric_pressure, supply_pressure] of the joint.
        """
        for start, number, fault in faults:
            self._check_fault(fault, number)
            self._fault_queue.append((float(start), number, fault))
        self._fault_queue.sort(key=lambda item: item[0])
        self._next_fault = self._fault_queue[0][0] - 1e-6 * self.control_period if self._fault_queue else math.inf

    def inject_fault(self, fault: FaultStep) -> None:
        """Apply ``fault`` now (see :class:`pneumarm.motion.script.FaultStep`)."""
        self._check_fault(fault, 0)
        self._apply_fault(fault, 0)

    def _check_fault(self, fault: FaultStep, number: int) -> None:
        where = f"fault (step {number})" if number else "fault"
        if fault.joint not in self.joints:
            raise ParameterError(f"{where}.joint = {fault.joint!r}: must be a pneumatic joint: {list(self.joints)}")
        params = self.pneumatic.parameters[fault.joint]
        if fault.fault == "supply_drop" and fault.pressure is not None:
            v.in_range(f"{where}[{fault.joint}]", "pressure", fault.pressure, params.atmospheric_pressure,
                       params.supply_pressure)

    def _apply_due_faults(self) -> None:
        # Time accumulates as k * timestep: allow round-off so a fault lands on its own period.
        slack = 1e-6 * self.control_period
        while self._fault_queue and self._fault_queue[0][0] - slack <= self.data.time:
            _, number, fault = self._fault_queue.pop(0)
            self._apply_fault(fault, number)
        self._next_fault = self._fault_queue[0][0] - slack if self._fault_queue else math.inf

    def _apply_fault(self, fault: FaultStep, number: int) -> None:
        j = self.joints.index(fault.joint)
        params = self.pneumatic.parameters[fault.joint]
        aid = self.pneumatic.actuator_ids[j]
        event: dict[str, object] = {"t_s": float(self.data.time), "step": number, "joint": fault.joint,
                                    "fault": fault.fault}
        if fault.fault in ("supply_drop", "supply_restore"):
            pressure = params.supply_pressure if fault.fault == "supply_restore" else (
                fault.pressure if fault.pressure is not None else params.atmospheric_pressure)
            # The valve reads its supply from the model (gainprm), which this simulator owns.
            self.model.actuator_gainprm[aid, GAIN_PS1] = pressure
            if j in self._chamber2_joints:  # both chambers' valves draw from the joint's supply
                self.model.actuator_gainprm[self.pneumatic.chamber2_actuator_ids[j], GAIN_PS1] = pressure
            self._supply_fixed[j] = pressure
            event["supply_pressure_Pa"] = pressure
        elif fault.fault.startswith("valve_"):
            self._stuck[j] = {"valve_stuck_open": 1.0, "valve_stuck_closed": 0.0}.get(fault.fault, -1.0)
            self._any_stuck = bool(np.any(self._stuck >= 0.0))
        else:
            assert fault.sensor is not None
            self.sensors.set_fault(fault.sensor, j, fault.fault, self.measurement, fault.noise or 0.0)
            event["sensor"] = fault.sensor
            if fault.noise is not None:
                event["noise"] = fault.noise
        self.fault_events.append(event)

    @property
    def time(self) -> float:
        """Simulation time in [s]."""
        return float(self.data.time)

    def joint_positions(self) -> np.ndarray:
        """True positions of the pneumatic joints in [m] or [rad]."""
        return np.array(self.data.qpos[self.pneumatic.qpos_addresses])

    def chamber_pressures(self) -> np.ndarray:
        """True chamber-1 pressures in [Pa]."""
        return np.array(self.data.act[self.pneumatic.pressure_addresses])

    def chamber2_pressures(self) -> np.ndarray:
        """True chamber-2 pressures in [Pa] (the regulated pressure where chamber 2 is regulated)."""
        return np.where(self._p2_address >= 0, self.data.act[np.maximum(self._p2_address, 0)], self._p2_regulated)

    def air_consumed(self) -> np.ndarray:
        """Mass drawn from the supplies since reset, per joint (both chambers), in [kg]."""
        air = np.array(self.data.act[self.pneumatic.mass_addresses])
        for j in self._chamber2_joints:
            air[j] += self.data.act[self._mass2_address[j]]
        return air

    def set_fixed_supplies(self, pressures: np.ndarray) -> None:
        """Set every valve's fixed supply ps1 now, per joint in [Pa] (a measured log's supply; what a fault sets).

        The kernel reads it from the model's ``gainprm`` and the recording and ``Measurement.supply``
        from here; a shared supply's member is fed min(ps1, p_r).
        """
        self.model.actuator_gainprm[self.pneumatic.actuator_ids, GAIN_PS1] = pressures
        self._supply_fixed[:] = pressures

    def supply_pressures(self) -> dict[str, float]:
        """Pressure p_r of each shared supply's reservoir in [Pa], by supply name (supplies with members)."""
        return {name: float(self.data.act[adr + activation.RESERVOIR_PRESSURE])
                for name, adr in self.pneumatic.reservoirs.items()}

    def air_drawn(self) -> dict[str, float]:
        """Mass each shared supply's members took from its reservoir since reset in [kg], by supply name."""
        return {name: float(self.data.act[adr + activation.RESERVOIR_DRAWN])
                for name, adr in self.pneumatic.reservoirs.items()}

    def air_delivered(self) -> dict[str, float]:
        """Mass each shared supply's regulator delivered into its reservoir since reset in [kg], by supply name."""
        return {name: float(self.data.act[adr + activation.RESERVOIR_DELIVERED])
                for name, adr in self.pneumatic.reservoirs.items()}

    @property
    def switches(self) -> np.ndarray:
        """Valve switch count per joint (all its valves) since reset."""
        if self._one_valve_per_joint:
            return self._switches.copy()
        return np.bincount(self._valve_joint, self._switches, len(self.joints)).astype(np.int64)

    @property
    def valve_switches(self) -> np.ndarray:
        """Switch count per valve (:attr:`valve_names`) since reset."""
        return self._switches.copy()

    # --- stepping ------------------------------------------------------------------------------
    def _sense(self, initial: bool = False) -> None:
        d, p, meas = self.data, self.pneumatic, self.measurement
        if initial:
            self.sensors.reset(d.qpos[p.qpos_addresses], d.qvel[p.dof_addresses],
                               d.act[p.pressure_addresses], meas)
        else:
            self.sensors.update(d.qpos, d.qvel, d.act, p.qpos_addresses, p.dof_addresses,
                                p.pressure_addresses, meas)
        gather(d.M, self._madr, meas.inertia)
        gather(d.qfrc_bias, p.dof_addresses, meas.bias_force)
        if initial:
            meas.pressure2_raw[:] = self._p2_regulated
            meas.pressure2[:] = self._p2_regulated
        for j in self._chamber2_joints:
            sample = float(d.act[self._p2_address[j]])
            meas.pressure2_raw[j] = sample
            meas.pressure2[j] = sample if initial else meas.pressure2[j] + self._p2_coefficient[j] * (
                sample - meas.pressure2[j])
        sense_supply(d.act, p.supply_addresses, self._supply_fixed, meas.supply)

    def step(self, reference: Reference | None = None) -> None:
        """Advance one control period: sense, control, apply the duties, integrate, check health.

        Raises:
            ControllerError: if the controller returned a duty that is not a finite number in [0, 1].
            SimulationError: if the state after the period fails a health check
                (:func:`pneumarm.simulation.health.check_state`); the message names the check, the joint,
                the time and the value.
        """
        if self._closed or mujoco.get_mjcb_act_dyn() is None:
            # Without the callbacks MuJoCo would silently apply force = act (p1 in Pa as newtons).
            raise RuntimeError("pneumatic actuator callbacks are not installed: the simulator is closed "
                               "or something removed MuJoCo's actuator callbacks")
        d = self.data
        if reference is not None:
            self.reference = reference
        if d.time >= self._next_fault:
            self._apply_due_faults()
        if self._tick:
            self._sense()
        if self.valve_commands:
            self.controller.compute(d.time, self.reference, self.measurement, self.command)
            self._check_commands()
            commanded = self._chamber_command
        else:
            self.controller.compute(d.time, self.reference, self.measurement, self.duty)
            commanded = self.duty
            bad = health.check_duties(self.duty)
            if bad >= 0:
                raise ControllerError(
                    f"controller {getattr(self.controller, 'name', type(self.controller).__name__)!r} returned "
                    f"duty = {float(self.duty[bad])!r} for joint {self.joints[bad]!r} at t = {d.time:.6f} s: must "
                    "be a finite number in [0, 1]")
        time_before = d.time
        # data.ctrl holds the duty the valve sees. With latched sampling it changes only at a
        # carrier start, so the physics steps are split there; between writes it is constant,
        # so no integrator stage (RK4 probes t + dt/2 and t + dt) can see a new duty mid-step.
        remaining = self.substeps
        while remaining:
            chunk = min(remaining, latch_duties(self._physics_step, self._carrier_steps, self._latched,
                                                commanded, self.valve_duty))
            n = len(self.joints)
            if self._any_stuck:  # a stuck valve ignores the modulator; the recording shows what it sees
                np.copyto(self.valve_duty[:n], self._stuck, where=self._stuck >= 0.0)
            if remaining == self.substeps:
                self.applied_duty[:] = self.valve_duty[:n]
                self.applied_command[:] = self.valve_duty
            if self._contiguous:
                d.ctrl[: len(self.valve_duty)] = self.valve_duty
            else:
                d.ctrl[self._chamber_ids] = self.valve_duty
            if self._one_valve_per_joint:
                count_valve_switches(d.time, self.timestep, chunk, self.valve_duty, self._periods,
                                     self._valve_state, self._switches, self._exact_edges)
            else:
                _valve_levels(self.valve_duty, self._valve_source, self._valve_how, self._valve_level)
                _count_spool_reversals(d.time, self.valve_duty, self._valve_source, self._valve_how,
                                       self._valve_level, self._valve_periods, self._valve_state, self._spool_side,
                                       self._switches)
                count_valve_switches(d.time, self.timestep, chunk, self._valve_level, self._valve_periods,
                                     self._valve_state, self._switches, self._valve_exact)
            mujoco.mj_step(self.model, d, nstep=chunk)
            self._physics_step += chunk
            remaining -= chunk
        self._tick += 1
        h = self.health_limits
        qpos, qvel, act, qacc_smooth = self._state
        code, index, value = health.check_state(
            time_before, d.time, self._min_advance, qpos, qvel, act, qacc_smooth, self._warning_counts,
            self._warnings_before, h.pressure_index, h.pressure_low, h.pressure_high, h.limit_index,
            h.limit_low, h.limit_high)
        if code != health.OK:
            self.warnings.extend(health.WarningLog.drain())
            raise SimulationError(health.failure_message(code, index, value, d.time, h, self.model,
                                                         self.timestep, self.warnings))

    def _record_circuit_state(self, extra: np.ndarray) -> None:
        """The state part of a sample's circuit columns (recording.circuit_signals): p2, a spool's position."""
        act = self.data.act
        for j, column in self._circuit_columns:
            extra[column["pressure2"]] = act[self._p2_address[j]]
            if "valve_servo" in column:
                extra[column["valve_servo"]] = min(max(float(act[self._spool_address[j]]), -1.0), 1.0)

    def _record_valves(self, time: float, row: np.ndarray, extra: np.ndarray, commands: np.ndarray) -> None:
        """The commands and valve states of a sample's circuit columns at ``time`` [s] (the period's start).

        ``commands``: the command each chamber's valve sees (``applied_command``'s layout).

        Each chamber's port at ``time`` (+1 supply, 0 closed, -1 exhaust) follows the kernel's rule
        (``bridge._valve_positions``): the PWM holds the commanded side for |u| of the carrier
        period, the rest position otherwise. The ``valve`` signal is 1 while chamber 1 is on the
        supply, as for the paper's valve.
        """
        n = len(self.joints)
        for j, column in self._circuit_columns:
            circuit = self.plant.circuit(j)
            u1, u2 = commands[j], commands[n + self._chamber2_joints.index(j)]
            if "duty2" in column:
                extra[column["duty2"]] = u2
            if circuit == "proportional_53":  # no PWM: the spool's position opens the paths
                x = extra[column["valve_servo"]]
                row[_VALVE, j] = 1.0 if x > self.pneumatic.parameters[self.joints[j]].circuit.overlap else 0.0
                continue
            rest = -1.0 if circuit == "two_3way" else 0.0
            period = self._periods[j]
            port1 = math.copysign(1.0, u1) if valve_is_open(time, abs(u1), period) else rest
            port2 = math.copysign(1.0, u2) if valve_is_open(time, abs(u2), period) else rest
            row[_VALVE, j] = 1.0 if port1 > 0.0 else 0.0
            if circuit == "two_3way":
                extra[column["valve_chamber1"]] = 1.0 if port1 > 0.0 else 0.0
                extra[column["valve_chamber2"]] = 1.0 if port2 > 0.0 else 0.0
            elif circuit == "closed_center_53":
                extra[column["valve_spool"]] = port1
            else:  # four_22
                for chamber, port in (("chamber1", port1), ("chamber2", port2)):
                    extra[column[f"valve_{chamber}_fill"]] = 1.0 if port > 0.0 else 0.0
                    extra[column[f"valve_{chamber}_vent"]] = 1.0 if port < 0.0 else 0.0

    def valve_states(self) -> dict[str, dict[str, float]]:
        """Each valve's state now, by joint and valve, of the joints with a circuit beyond the paper's.

        The values of the recording's ``valve_<valve>`` columns (docs/run-format.md) for the commands
        the valves see now; empty when every joint has the paper's circuit.
        """
        if not self._chamber2_joints:
            return {}
        extra = np.zeros(sum(len(column) for _, column in self._circuit_columns))
        self._record_circuit_state(extra)
        self._record_valves(self.data.time, np.zeros((len(SIGNALS), len(self.joints))), extra, self.valve_duty)
        return {self.joints[j]: {name.removeprefix("valve_"): float(extra[k]) for name, k in column.items()
                                 if name.startswith("valve_")} for j, column in self._circuit_columns}

    def _check_commands(self) -> None:
        """Refuse a valve command outside its circuit's range; fill the chamber commands from the valid ones."""
        command, n = self.command, len(self.joints)
        for j in range(n):
            circuit = self.plant.circuit(j)
            low, high = COMMAND_RANGES[circuit]
            for column in (0, 1) if circuit in CHAMBER2_COMMANDED else (0,):
                value = float(command[j, column])
                if not low <= value <= high:  # NaN fails too
                    raise ControllerError(
                        f"controller {getattr(self.controller, 'name', type(self.controller).__name__)!r} returned "
                        f"command[{j}, {column}] = {value!r} for joint {self.joints[j]!r} (circuit {circuit!r}) at "
                        f"t = {self.data.time:.6f} s: must be a finite number in [{low:g}, {high:g}]")
        self._chamber_command[:n] = command[:, 0]
        for k, j in enumerate(self._chamber2_joints):
            self._chamber_command[n + k] = -command[j, 0] if self._tied[k] else command[j, 1]

    def run(self, duration: float, reference: ReferenceSource | None = None, *,
            contacts: ContactMonitor | None = None, record: bool = True, record_period: float | None = None,
            record_to: str | Path | None = None,
            progress: Callable[[float, float], None] | None = None,
            observer: Observer | None = None, observer_period: float = 1.0 / 30.0,
            compiled: bool = True) -> Recording:
        """Simulate ``duration`` [s] and return the recorded samples.

        Args:
            duration: Simulated time in [s]; at least one control period, at most
                :data:`MAX_CONTROL_PERIODS` of them.
            reference: Called each period to fill ``self.reference`` for the current time;
                default: hold the reference set at reset.
            contacts: Sampled at the start of each period, after the reference (the run's
                unexpected contacts end up in ``contacts.events``).
            record: Keep time series (False: only an empty recording is returned).
            record_period: Time between samples in [s], an integer multiple of the control
                period (default: every control period).
            record_to: Stream the samples to this Parquet file as the run goes (memory stays
                flat; see ``docs/run-format.md``) instead of keeping them in memory.
            progress: Called about once a second of wall time with (simulated, total) [s].
            observer: Called every ``observer_period`` [s] of simulated time (e.g. a live view).
            compiled: Run chunks of control periods as compiled code (:mod:`pneumarm.simulation.native_loop`)
                when the controller has a ``native_kernel`` and the reference is None, a
                :class:`~pneumarm.motion.trajectory.MotionReference` or a
                :class:`~pneumarm.simulation.native_loop.TimeReference`, and there is no observer (the
                contact monitor is sampled inside the compiled loop); the results, and the
                contact events, are the same bit for bit. False: always the Python loop.

        A KeyboardInterrupt (Ctrl-C; SIGTERM and SIGHUP within
        :func:`~pneumarm.simulation.interrupts.interrupt_on_signals`) stops the run early
        (``status`` "interrupted"), a
        :class:`SimulationError` too (``status`` "diverged", ``failure`` its message); either
        way the samples so far are returned (and written to ``record_to``).

        Raises:
            ParameterError: for a duration outside its range, a record period that is not a
                multiple of the control period, or an in-memory recording too large to hold.
        """
        ticks = control_periods(duration, self.control_period)
        every = 1 if record_period is None else v.integer_multiple(
            "Simulator.run", "record_period", record_period, "control_period", self.control_period)
        samples = -(-ticks // every) if record else 0
        writer = None
        circuits = dict(zip(self.joints, self.plant.circuits))
        if record and record_to is not None:
            writer = TimeseriesWriter(record_to, self.joints, self.model.nq, circuits=circuits,
                                      model=self.pneumatic.name, control_period_s=self.control_period,
                                      record_period_s=every * self.control_period)
        rec = Recording(self.joints, samples, self.model.nq, writer=writer, circuits=circuits)
        rec.record_period = every * self.control_period
        rec.start_switches = self._switches.copy()
        log = rec.switch_log = SwitchLog(self.control_period, ticks, rec.start_switches)
        d, p = self.data, self.pneumatic
        next_report = wallclock.monotonic() + 1.0
        observe_every = max(1, round(observer_period / self.control_period))
        ref = self.reference
        t_start = rec.start_time = rec.end_time = d.time
        fast = native_loop.plan(self, reference, observer, contacts) if compiled else None
        self.native_periods = 0
        k = 0
        try:
            try:
                while k < ticks:
                    if fast is not None:
                        if self._closed or mujoco.get_mjcb_act_dyn() is None:
                            self.step()  # raises the same error as the Python loop
                        if d.time >= self._next_fault:
                            self._apply_due_faults()
                        # Ctrl-C (SIGTERM, SIGHUP) is held while a chunk runs, raised after its bookkeeping.
                        with held():
                            done, _, how = fast.chunk(k, min(ticks - k, native_loop.CHUNK_PERIODS), every,
                                                      rec, record)
                            k += done
                        if how == "drift" or (not done and how != "room"):  # continue in the Python loop
                            fast = None
                        if progress is not None and wallclock.monotonic() >= next_report:
                            progress(d.time - t_start, duration)
                            next_report = wallclock.monotonic() + 1.0
                        continue
                    if reference is not None:
                        reference(d.time, ref)
                    if contacts is not None:
                        contacts.sample(d)
                    sample = record and k % every == 0
                    if sample and d.time >= self._next_fault:
                        # Faults due now before the sample: it records the supply the period runs on,
                        # as the compiled loop does (it applies them before its chunk).
                        self._apply_due_faults()
                    if sample:
                        i = rec.claim()
                        rec._time[i] = d.time
                        rec._qpos[i] = d.qpos
                        row = rec._data[i]
                        _record_state(row, d.qpos, d.qvel, d.act, ref.position, ref.mode, p.qpos_addresses,
                                      p.dof_addresses, p.pressure_addresses, p.mass_addresses, p.supply_addresses,
                                      self._supply_fixed)
                        for j in self._chamber2_joints:  # the joint's air: both chambers'
                            row[_AIR, j] += d.act[self._mass2_address[j]]
                        if self._chamber2_joints:
                            self._record_circuit_state(rec._extra[i])
                    self.step(ref)
                    rec.end_time = d.time
                    log.period_done(k, self._switches)
                    if sample:
                        row[_DUTY] = self.applied_duty
                        valve_states(rec._time[i], self.applied_duty, self._periods, row[_VALVE])
                        if self._chamber2_joints:
                            self._record_valves(rec._time[i], row, rec._extra[i], self.applied_command)
                        rec.commit()
                    if observer is not None and k % observe_every == 0:
                        observer(self)
                    if progress is not None and wallclock.monotonic() >= next_report:
                        progress(d.time - t_start, duration)
                        next_report = wallclock.monotonic() + 1.0
                    k += 1
            except KeyboardInterrupt:
                rec.status = "interrupted"
            except SimulationError as error:
                rec.status = "diverged"
                rec.failure = str(error)
        except BaseException:
            rec.abandon()
            raise
        per_valve = self._switches - rec.start_switches
        peaks = log.peak_rate(per_valve, rec.end_time - rec.start_time)
        if self._one_valve_per_joint:
            rec.switches, rec.peak_switch_rate = per_valve, peaks
        else:
            n = len(self.joints)
            rec.start_switches = np.bincount(self._valve_joint, rec.start_switches, n).astype(np.int64)
            rec.switches = np.bincount(self._valve_joint, per_valve, n).astype(np.int64)
            rec.peak_switch_rate = np.array([max((peaks[i] for i in range(len(peaks)) if self._valve_joint[i] == j),
                                                 default=0.0) for j in range(n)])
            rec.valve_switches = {f"{joint}.{name}": (int(per_valve[i]), float(peaks[i]))
                                  for i, (joint, name) in enumerate(self.valve_names)}
        rec.switch_log = None  # its rows are no longer needed
        try:
            rec.finish()
        except BaseException:
            rec.abandon()
            raise
        return rec


# The valves of each circuit: (name, chamber 0 or 1, what it switches on: _LEVEL |u|, _FILL max(u, 0),
# _VENT max(-u, 0), _SERVO never: a proportional spool moves continuously; _SPOOL |u| like _LEVEL,
# and a reversal from one side straight to the other counts as the two switchings it is, through
# the centre: one solenoid off, the other on).
_LEVEL, _FILL, _VENT, _SERVO, _SPOOL = 0, 1, 2, 3, 4
_VALVES = {
    "paper": (("valve", 0, _LEVEL),),
    "two_3way": (("chamber1", 0, _LEVEL), ("chamber2", 1, _LEVEL)),
    "closed_center_53": (("spool", 0, _SPOOL),),
    "four_22": (("chamber1_fill", 0, _FILL), ("chamber1_vent", 0, _VENT), ("chamber2_fill", 1, _FILL),
                ("chamber2_vent", 1, _VENT)),
    "proportional_53": (("servo", 0, _SERVO),),
}


@njit(cache=True)
def _valve_levels(chamber_duty: np.ndarray, source: np.ndarray, how: np.ndarray, level: np.ndarray) -> None:
    """The PWM level each valve switches on, from the signed commands its chambers see."""
    for i in range(source.shape[0]):
        u = chamber_duty[source[i]]
        if how[i] == _LEVEL or how[i] == _SPOOL:
            level[i] = abs(u)
        elif how[i] == _FILL:
            level[i] = max(u, 0.0)
        elif how[i] == _VENT:
            level[i] = max(-u, 0.0)
        else:
            level[i] = 0.0


@njit(cache=True)
def _count_spool_reversals(time: float, chamber_duty: np.ndarray, source: np.ndarray, how: np.ndarray,
                           level: np.ndarray, period: np.ndarray, state: np.ndarray, side: np.ndarray,
                           switches: np.ndarray) -> None:
    """Add the two switchings of each 5/3 spool that goes from one side straight to the other at ``time`` [s].

    The PWM on |u| sees such a spool open before and after; ``side`` holds each spool's last
    open side (+1, -1; 0 before it first opened) and is updated.
    """
    for i in range(source.shape[0]):
        if how[i] != _SPOOL:
            continue
        u = chamber_duty[source[i]]
        now = 1.0 if u > 0.0 else -1.0 if u < 0.0 else 0.0
        if now != 0.0 and valve_is_open(time, level[i], period[i]):
            if state[i] and side[i] == -now:
                switches[i] += 2
            side[i] = now


MAX_CONTROL_PERIODS = 10**9
"""Most control periods one run may take (11.6 simulated days at 1 kHz; at the arm's real-time
factor of about 15 that is most of a wall-clock day)."""


def control_periods(duration: float, control_period: float) -> int:
    """Number of control periods in ``duration`` [s] (rounded down).

    Raises:
        ParameterError: if ``duration`` is shorter than one control period or longer than
            :data:`MAX_CONTROL_PERIODS` of them.
    """
    v.positive("Simulator.run", "duration", duration)
    ratio = duration / control_period
    if ratio > MAX_CONTROL_PERIODS:
        raise ParameterError(f"Simulator.run.duration = {duration!r} s: must be <= "
                             f"{MAX_CONTROL_PERIODS * control_period:g} s ({MAX_CONTROL_PERIODS:.0e} control "
                             f"periods of {control_period:g} s)")
    ticks = int(math.floor(ratio + 1e-9))
    if ticks < 1:
        raise ParameterError(f"Simulator.run.duration = {duration!r} s: must be >= control_period "
                             f"({control_period:g} s)")
    return ticks


@njit(cache=True)
def _record_state(row: np.ndarray, qpos: np.ndarray, qvel: np.ndarray, act: np.ndarray, command: np.ndarray,
                  mode: np.ndarray, qpos_index: np.ndarray, dof_index: np.ndarray, pressure_index: np.ndarray,
                  mass_index: np.ndarray, supply_index: np.ndarray, supply_fixed: np.ndarray) -> None:
    """Fill one recording row (signals x joints) with the state at the start of a control period.

    The command is NaN while a joint is not position-controlled (a gripper gripping or venting);
    the supply is the reservoir's pressure (``supply_index`` >= 0) or the fixed ``supply_fixed``.
    """
    for j in range(qpos_index.shape[0]):
        row[_COMMAND, j] = command[j] if mode[j] == MODE_POSITION else np.nan
        row[_POSITION, j] = qpos[qpos_index[j]]
        row[_VELOCITY, j] = qvel[dof_index[j]]
        row[_PRESSURE, j] = act[pressure_index[j]]
        row[_AIR, j] = act[mass_index[j]]
        row[_SUPPLY, j] = act[supply_index[j]] if supply_index[j] >= 0 else supply_fixed[j]


def _check_pwm_edges(pneumatic: PneumaticModel, integrator: str) -> None:
    """Refuse exact PWM edges and valve dynamics with RK4: its stages do not hold one act_dot over the step.

    The kernel sees only a stage's time, and RK4's last stage (t + dt) and the next step's first
    (also t + dt) stand for different parts of time, so no open fraction is right for both.
    """
    if integrator != "rk4":
        return
    for joint in pneumatic.joints:
        if pneumatic.parameters[joint].spool_dynamics.active:
            what = "valve_dynamics" if pneumatic.parameters[joint].valve_dynamics.active else "tube (its delay)"
            raise ParameterError(
                f"ActuatorParameters[{joint}].{what}: the spool moves by one update per step, which "
                f"needs an integrator that holds the activation rate over the step (euler, implicit, "
                f"implicitfast), not {integrator!r} (docs/physics.md, \"Valve dynamics\")")
        if pneumatic.parameters[joint].pwm_edges == "exact":
            raise ParameterError(
                f"ActuatorParameters[{joint}].pwm_edges = 'exact': needs an integrator that holds the "
                f"activation rate over the step (euler, implicit, implicitfast), not {integrator!r}; "
                "use pwm_edges = 'step' with rk4 (docs/physics.md, \"Exact PWM edges\")")


def _check_spools(pneumatic: PneumaticModel, timestep: float) -> None:
    """Refuse a time step over which a proportional spool's lag would overshoot its command.

    Euler advances x by 2 pi f_b dt (u - x): a factor above 1 steps past u (and above 2 diverges).
    """
    for joint in pneumatic.joints:
        circuit = pneumatic.parameters[joint].circuit
        if circuit.proportional and 2.0 * math.pi * circuit.spool_bandwidth * timestep > 1.0:
            raise ParameterError(
                f"ActuatorParameters[{joint}].circuit.spool_bandwidth = {circuit.spool_bandwidth!r} Hz: with the "
                f"time step {timestep:g} s it must be <= {1.0 / (2.0 * math.pi * timestep):g} Hz "
                "(2 pi f_b dt <= 1, so the spool's Euler step does not overshoot its command); or shorten the step")


def _diagonal_addresses(model: mujoco.MjModel, dofs: np.ndarray) -> np.ndarray:
    """Indices of the diagonal entries M[i, i] in MuJoCo's CSR mass matrix ``data.M``."""
    out = []
    for i in dofs:
        start, count = model.M_rowadr[i], model.M_rownnz[i]
        columns = model.M_colind[start:start + count]
        out.append(start + int(np.flatnonzero(columns == i)[0]))
    return np.array(out, dtype=np.int64)
