"""The closed loop: MuJoCo physics with pneumatic actuators, sampled sensors and a controller.

Data flow per control period: true joint state -> :class:`SensorFrontEnd` (A/D, noise,
filters) -> ``controller.compute`` -> PWM duty in ``data.ctrl`` -> ``mj_step`` for
``control_period / timestep`` physics steps, during which the actuator callbacks integrate the
valve flow and chamber pressures (:mod:`pneumarm.bridge`).
"""

from __future__ import annotations

import math
import time as wallclock
from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np
from numba import njit

from pneumarm import _validate as v
from pneumarm.bridge import CallbackDispatcher
from pneumarm.control import MODE_POSITION, Controller, Measurement, Plant, Reference
from pneumarm.errors import ParameterError, SimulationError
from pneumarm.models import PneumaticModel, load_model
from pneumarm.pwm import count_valve_switches, valve_states
from pneumarm.recording import SIGNALS, Recording, TimeseriesWriter
from pneumarm.sensors import SensorFrontEnd, SensorSettings, gather

__all__ = ["INTEGRATORS", "MAX_CONTROL_PERIODS", "Simulator", "control_periods"]

INTEGRATORS = {"euler": mujoco.mjtIntegrator.mjINT_EULER, "rk4": mujoco.mjtIntegrator.mjINT_RK4,
               "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
               "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT}

_COMMAND, _POSITION, _VELOCITY, _PRESSURE, _DUTY, _VALVE, _AIR = (SIGNALS.index(s) for s in SIGNALS)

ReferenceSource = Callable[[float, Reference], None]
"""Fills the reference for the given time in [s]."""
Observer = Callable[["Simulator"], None]


class Simulator:
    """A pneumatic model, its MuJoCo data and a controller, stepped per control period.

    Use as a context manager (or call :meth:`close`): it owns a share of the process-global
    actuator callbacks while open.
    """

    def __init__(self, model: PneumaticModel | str, controller: Controller, *,
                 control_period: float = 1e-3, timestep: float | None = None,
                 integrator: str | None = None, sensors: SensorSettings | None = None,
                 native: bool = True) -> None:
        """Create the simulator.

        Args:
            model: A loaded :class:`PneumaticModel` or a model name (each simulator should own
                its model: parameters are written into it at reset).
            controller: Any object implementing :class:`pneumarm.control.Controller`.
            control_period: Controller sample period in [s]; an integer multiple of the step.
            timestep: Physics step in [s] (default: the MJCF's).
            integrator: "euler", "rk4", "implicitfast" or "implicit" (default: the MJCF's).
            sensors: A/D and noise settings (default ideal).
            native: Use the compiled callbacks (False: Python callbacks, for debugging).

        Raises:
            ParameterError: for a control or PWM period that is not an integer multiple of the
                physics step, or an unknown integrator.
        """
        self.pneumatic = load_model(model) if isinstance(model, str) else model
        self.model = self.pneumatic.model
        if timestep is not None:
            self.model.opt.timestep = v.positive("Simulator", "timestep", timestep)
        if integrator is not None:
            v.one_of("Simulator", "integrator", integrator, tuple(INTEGRATORS))
            self.model.opt.integrator = INTEGRATORS[integrator]
        self.timestep = float(self.model.opt.timestep)
        v.positive("Simulator", "control_period", control_period)
        self.substeps = v.integer_multiple("Simulator", "control_period", control_period,
                                           "timestep", self.timestep)
        for joint, params in self.pneumatic.parameters.items():
            v.integer_multiple(f"ActuatorParameters[{joint}]", "pwm_period", params.pwm_period,
                               "timestep", self.timestep)
        self.control_period = control_period
        self.controller = controller
        self.native = native
        p = self.pneumatic
        self.joints = p.joints
        self.plant = Plant(joints=p.joints, parameters=p.parameters, cascades=p.cascades,
                           gears=p.gears, control_period=control_period, joint_kinds=p.joint_kinds)
        n = len(p.joints)
        cutoffs = np.array([p.cascades[j].filter_cutoff if j in p.cascades else 1e9 for j in p.joints])
        self.sensors = SensorFrontEnd(sensors or SensorSettings(), cutoffs, control_period)
        self.measurement = Measurement(*(np.zeros(n) for _ in range(7)))
        self.reference = Reference.hold(np.zeros(n))
        self.duty = np.zeros(n)
        self._periods = np.array([p.parameters[j].pwm_period for j in p.joints])
        self._valve_state = np.zeros(n, dtype=bool)
        self._switches = np.zeros(n, dtype=np.int64)
        self._madr = _diagonal_addresses(self.model, p.dof_addresses)
        self._contiguous = bool(np.array_equal(p.actuator_ids, np.arange(n)))
        self.data = mujoco.MjData(self.model)
        self._closed = False
        CallbackDispatcher.acquire(native=native)
        self.reset()

    # --- lifecycle ---------------------------------------------------------------------------
    def close(self) -> None:
        """Release the actuator callbacks (idempotent)."""
        if not self._closed:
            self._closed = True
            CallbackDispatcher.release()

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
            pressures: Chamber-1 pressures in [Pa] by pneumatic joint name.
            keyframe: Keyframe to start from (None: MuJoCo's defaults; act then starts at p4).
            hold_preset: Ask the controller to start as if holding this state.
            reference: Initial reference positions (default: the initial positions).
        """
        m, d, p = self.model, self.data, self.pneumatic
        key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, keyframe) if keyframe else -1
        if keyframe and key < 0:
            raise ParameterError(f"Simulator.reset.keyframe = {keyframe!r}: the model has no such keyframe")
        if key >= 0:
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
        for joint, value in (pressures or {}).items():
            if joint not in p.joints:
                raise ParameterError(f"Simulator.reset.pressures: {joint!r} is not a pneumatic joint; "
                                     f"allowed: {list(p.joints)}")
            params = p.parameters[joint]
            v.in_range(f"Simulator.reset.pressures[{joint!r}]", "pressure", value,
                       0.5 * params.atmospheric_pressure, 2.0 * params.supply_pressure)
            d.act[p.pressure_addresses[p.joints.index(joint)]] = value
        for j, joint in enumerate(p.joints):
            params = p.parameters[joint]
            adr = p.pressure_addresses[j]
            d.act[adr - 2 - (params.thermal_model == "energy"): adr] = 0.0
            if params.thermal_model == "energy":
                d.act[adr - 1] = params.supply_temperature
            p.set_reference_state(joint, float(d.act[adr]), params.supply_temperature)
        d.ctrl[:] = 0.0
        mujoco.mj_forward(m, d)
        self._tick = 0
        self._switches[:] = 0
        self._valve_state[:] = False
        self._sense(initial=True)
        start = {j: float(d.qpos[a]) for j, a in zip(p.joints, p.qpos_addresses)}
        start.update(reference or {})
        self.reference = Reference.hold(np.array([start[j] for j in p.joints]))
        self.controller.reset(self.plant, self.measurement, self.reference, hold_preset)

    @property
    def time(self) -> float:
        """Simulation time in [s]."""
        return float(self.data.time)

    def joint_positions(self) -> np.ndarray:
        """True positions of the pneumatic joints in [m] or [rad]."""
        return self.data.qpos[self.pneumatic.qpos_addresses].copy()

    def chamber_pressures(self) -> np.ndarray:
        """True chamber-1 pressures in [Pa]."""
        return self.data.act[self.pneumatic.pressure_addresses].copy()

    def air_consumed(self) -> np.ndarray:
        """Mass drawn from the supplies since reset, per joint, in [kg]."""
        return self.data.act[self.pneumatic.mass_addresses].copy()

    @property
    def switches(self) -> np.ndarray:
        """Valve switch count per joint since reset."""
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

    def step(self, reference: Reference | None = None) -> None:
        """Advance one control period: sense, control, apply the duties, integrate."""
        if self._closed or mujoco.get_mjcb_act_dyn() is None:
            # Without the callbacks MuJoCo would silently apply force = act (p1 in Pa as newtons).
            raise RuntimeError("pneumatic actuator callbacks are not installed: the simulator is closed "
                               "or something removed MuJoCo's actuator callbacks")
        d = self.data
        if reference is not None:
            self.reference = reference
        if self._tick:
            self._sense()
        self.controller.compute(d.time, self.reference, self.measurement, self.duty)
        if self._contiguous:
            d.ctrl[: len(self.duty)] = self.duty
        else:
            d.ctrl[self.pneumatic.actuator_ids] = self.duty
        count_valve_switches(d.time, self.timestep, self.substeps, self.duty, self._periods,
                             self._valve_state, self._switches)
        mujoco.mj_step(self.model, d, nstep=self.substeps)
        self._tick += 1
        if d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number:
            raise SimulationError(f"MuJoCo diverged (bad qacc) at t = {d.time:.4f} s")

    def run(self, duration: float, reference: ReferenceSource | None = None, *,
            record: bool = True, record_period: float | None = None, record_to: str | Path | None = None,
            progress: Callable[[float, float], None] | None = None,
            observer: Observer | None = None, observer_period: float = 1.0 / 30.0) -> Recording:
        """Simulate ``duration`` [s] and return the recorded samples.

        Args:
            duration: Simulated time in [s]; at least one control period, at most
                :data:`MAX_CONTROL_PERIODS` of them.
            reference: Called each period to fill ``self.reference`` for the current time;
                default: hold the reference set at reset.
            record: Keep time series (False: only an empty recording is returned).
            record_period: Time between samples in [s], an integer multiple of the control
                period (default: every control period).
            record_to: Stream the samples to this Parquet file as the run goes (memory stays
                flat; see ``docs/run-format.md``) instead of keeping them in memory.
            progress: Called about once a second of wall time with (simulated, total) [s].
            observer: Called every ``observer_period`` [s] of simulated time (e.g. a live view).

        A KeyboardInterrupt stops the run early (``status`` "interrupted"), a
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
        if record and record_to is not None:
            writer = TimeseriesWriter(record_to, self.joints, self.model.nq, model=self.pneumatic.name,
                                      control_period_s=self.control_period,
                                      record_period_s=every * self.control_period)
        rec = Recording(self.joints, samples, self.model.nq, writer=writer)
        rec.record_period = every * self.control_period
        rec.start_switches = self._switches.copy()
        d, p = self.data, self.pneumatic
        next_report = wallclock.monotonic() + 1.0
        observe_every = max(1, round(observer_period / self.control_period))
        ref = self.reference
        t_start = rec.start_time = rec.end_time = d.time
        try:
            try:
                for k in range(ticks):
                    if reference is not None:
                        reference(d.time, ref)
                    sample = record and k % every == 0
                    if sample:
                        i = rec.claim()
                        rec._time[i] = d.time
                        rec._qpos[i] = d.qpos
                        row = rec._data[i]
                        _record_state(row, d.qpos, d.qvel, d.act, ref.position, ref.mode, p.qpos_addresses,
                                      p.dof_addresses, p.pressure_addresses, p.mass_addresses)
                    self.step(ref)
                    rec.end_time = d.time
                    if sample:
                        row[_DUTY] = self.duty
                        valve_states(rec._time[i], self.duty, self._periods, row[_VALVE])
                        rec.commit()
                    if observer is not None and k % observe_every == 0:
                        observer(self)
                    if progress is not None and wallclock.monotonic() >= next_report:
                        progress(d.time - t_start, duration)
                        next_report = wallclock.monotonic() + 1.0
            except KeyboardInterrupt:
                rec.status = "interrupted"
            except SimulationError as error:
                rec.status = "diverged"
                rec.failure = str(error)
        except BaseException:
            rec.abandon()
            raise
        rec.switches = self._switches - rec.start_switches
        try:
            rec.finish()
        except BaseException:
            rec.abandon()
            raise
        return rec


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
                  mass_index: np.ndarray) -> None:
    """Fill one recording row (signals x joints) with the state at the start of a control period.

    The command is NaN while a joint is not position-controlled (a gripper gripping or venting).
    """
    for j in range(qpos_index.shape[0]):
        row[_COMMAND, j] = command[j] if mode[j] == MODE_POSITION else np.nan
        row[_POSITION, j] = qpos[qpos_index[j]]
        row[_VELOCITY, j] = qvel[dof_index[j]]
        row[_PRESSURE, j] = act[pressure_index[j]]
        row[_AIR, j] = act[mass_index[j]]


def _diagonal_addresses(model: mujoco.MjModel, dofs: np.ndarray) -> np.ndarray:
    """Indices of the diagonal entries M[i, i] in MuJoCo's CSR mass matrix ``data.M``."""
    out = []
    for i in dofs:
        start, count = model.M_rowadr[i], model.M_rownnz[i]
        columns = model.M_colind[start:start + count]
        out.append(start + int(np.flatnonzero(columns == i)[0]))
    return np.array(out, dtype=np.int64)
