"""Replay a measured log through the model: model + parameters + log -> simulated signals.

:func:`replay_log` is a pure function of its inputs (it writes no file and keeps no state
between calls), so a fit may call it many times. Three modes:

- ``open``: the logged valve duties drive the valves (no controller). The duty is held from
  each logged sample to the next (zero-order hold on the replay's control grid); a latched PWM
  valve then reads, at each carrier start, the last logged duty at or before it, as the
  original valve read the controller's duty. That is exact for a pneumarm run and for a logger
  sampling synchronously with the controller; a logger that is not synchronous moves each latch
  by up to one logging period.
- ``pressure``: as ``open``, with the measured position (and the velocity from its centred
  difference over :data:`VELOCITY_WINDOW`) imposed on the joints at the start of every control
  period: the chamber pressures then follow the measured motion, without the drift of the
  open-loop position.
- ``closed``: the logged reference (``command``) drives the given controller; the reference is
  the position held from each sample (its velocity and acceleration are zero, as a step
  command's are).

A log of valve states (``valve``, 1 supply, 0 exhaust) instead of duties: for a latched PWM
valve each carrier period's duty is estimated from its samples (:func:`carrier_duties`; the
log's first sample must fall on a carrier start); for a natural one the valve follows the state
held from each sample (duty 0 or 1), each switching on the sample after it happened.

A logged supply pressure, if any, is applied to the valve as it goes (held from each sample).
The replay starts at rest at the log's first position and chamber-1 pressure (the model's
keyframe ``home`` for everything else). Missing samples are bridged: inputs are held from
the last valid sample, the measured position is interpolated linearly.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numba import njit

from pneumarm import _validate as v
from pneumarm.control.protocol import Controller, Measurement, Plant, Reference
from pneumarm.errors import ParameterError, SimulationError
from pneumarm.experiment.measured_log import MeasuredLog
from pneumarm.model.loader import PneumaticModel
from pneumarm.simulation.native_loop import NativeKernel
from pneumarm.simulation.sensors import SensorSettings
from pneumarm.simulation.simulator import Simulator, control_periods

__all__ = ["MODES", "VELOCITY_WINDOW", "Replay", "carrier_duties", "held", "interpolated", "replay_log"]

MODES = ("open", "pressure", "closed")
VELOCITY_WINDOW = 5e-3
"""Width in [s] of the centred difference that gives the imposed velocity in ``pressure`` mode
(a 1 kHz logger's position noise divided by one period would swamp it)."""

_GUARD = 1e-3
"""Fraction of a control period by which a grid time may fall short of a sample's time and still
take that sample. A run's times are accumulated step by step (d.time += dt), so they drift from
k*dt by rounding: 1e-12 s after 2.6 s of 0.1 ms steps (that much already moved one latched duty
of step_25mm by a carrier period under a guard of 1e-9 periods), up to ~1e-6 s after 1000 s.
1e-3 of a period (1 us at 1 kHz) covers that and is far below any logger's own timing."""


@dataclass(frozen=True, kw_only=True)
class Replay:
    """Simulated signals of a replayed log.

    Attributes:
        mode: "open", "pressure" or "closed".
        time: The replay's grid in the log's time base in [s]: the log's first time plus k
            control periods.
        signals: ``signals[name][joint]`` on the grid, for name in ``position`` (m or rad),
            ``velocity`` (m/s or rad/s), ``p1`` (Pa), ``duty`` (the duty the valve saw) and
            ``command`` (the reference, closed loop only).
    """

    mode: str
    time: np.ndarray
    signals: Mapping[str, Mapping[str, np.ndarray]]

    def at(self, name: str, joint: str, times: np.ndarray) -> np.ndarray:
        """A simulated signal at ``times`` [s] (linear between grid points; exact on them)."""
        return np.asarray(np.interp(times, self.time, self.signals[name][joint]), dtype=float)


def held(time: np.ndarray, values: np.ndarray, grid: np.ndarray, period: float) -> np.ndarray:
    """``values`` sampled at ``time`` and held to the next valid sample, read at ``grid`` [s].

    NaN samples are skipped (the last valid value holds); before the first valid sample the
    first one is used.
    """
    valid = np.isfinite(values)
    t, x = time[valid], values[valid]
    index = np.searchsorted(t, grid + _GUARD * period, side="right") - 1
    return np.asarray(x[np.clip(index, 0, x.size - 1)])


def interpolated(time: np.ndarray, values: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """``values`` sampled at ``time``, linear between valid samples, read at ``grid`` [s]."""
    valid = np.isfinite(values)
    return np.asarray(np.interp(grid, time[valid], values[valid]), dtype=float)


@njit(cache=True)
def _logged_duty(time: float, x_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray, mode: np.ndarray,
                 force: np.ndarray, position: np.ndarray, velocity: np.ndarray, pressure: np.ndarray,
                 velocity_raw: np.ndarray, pressure_raw: np.ndarray, inertia: np.ndarray, bias_force: np.ndarray,
                 duty: np.ndarray, state: tuple[np.ndarray, float]) -> None:
    """The duties of the grid point at ``time`` [s] (a native-loop kernel, ``docs/native-loop.md``)."""
    table, per_second = state
    k = min(int(time * per_second + 0.5), table.shape[0] - 1)
    for j in range(duty.shape[0]):
        duty[j] = table[k, j]


def carrier_duties(time: np.ndarray, state: np.ndarray, period: float, grid: np.ndarray) -> np.ndarray:
    """The duty of each carrier period of a latched PWM valve from its logged states, read at ``grid``.

    The valve opens at a carrier start (``time`` 0 is one) and closes once; its closing edge is
    put half-way between the last open and the first closed sample of the period (unbiased to
    within half a sample). A period that starts closed has duty 0, one that never closes 1.

    Args:
        time: Sample times from the replay's start in [s].
        state: Valve states per sample (1 supply, 0 exhaust; NaN: missing).
        period: Carrier period in [s].
        grid: Times to read the duties at in [s].
    """
    valid = np.isfinite(state)
    t, is_open = time[valid], state[valid] >= 0.5
    carriers = int(np.floor(t[-1] / period + _GUARD)) + 1
    starts = np.searchsorted(t, np.arange(carriers) * period - _GUARD * period)
    duty = np.zeros(carriers)
    for c in range(carriers):
        first, last = starts[c], starts[c + 1] if c + 1 < carriers else t.size
        if first >= last or not is_open[first]:
            continue
        closed = np.flatnonzero(~is_open[first:last])
        if not closed.size:
            duty[c] = 1.0
            continue
        i = first + int(closed[0])
        duty[c] = min(max((0.5 * (t[i - 1] + t[i]) - c * period) / period, 0.0), 1.0)
    return np.asarray(duty[np.clip(np.floor(grid / period + _GUARD).astype(int), 0, carriers - 1)])


class _LoggedDuty:
    """A controller that writes the logged duties of the grid point at the period's start."""

    name = "logged_duty"

    def __init__(self, duties: np.ndarray, control_period: float) -> None:
        self.duties = np.ascontiguousarray(duties, dtype=float)  # (grid points, joints)
        self.per_second = 1.0 / control_period

    def reset(self, plant: Plant, measurement: Measurement, reference: Reference, hold_preset: bool) -> None:
        pass

    def compute(self, time: float, reference: Reference, measurement: Measurement, duty: np.ndarray) -> None:
        _logged_duty(time, reference.position, reference.velocity, reference.acceleration, reference.mode,
                     reference.force, measurement.position, measurement.velocity, measurement.pressure,
                     measurement.velocity_raw, measurement.pressure_raw, measurement.inertia,
                     measurement.bias_force, duty, (self.duties, self.per_second))

    def native_kernel(self) -> NativeKernel:
        return NativeKernel(_logged_duty, (self.duties, self.per_second))

    def filter_cutoffs(self, plant: Plant) -> dict[str, float]:
        return {}


def replay_log(model: PneumaticModel, log: MeasuredLog, *, mode: str = "open", controller: Controller | None = None,
               control_period: float = 1e-3, timestep: float | None = None, integrator: str | None = None,
               sensors: SensorSettings | None = None, hold_preset: bool = True) -> Replay:
    """Replay ``log`` through ``model`` (see the module's docstring for the modes).

    Args:
        model: The model with the parameters to try.
        log: The measured log (:func:`pneumarm.experiment.measured_log.read_log` for the same joints).
        mode: "open", "pressure" or "closed".
        controller: The controller of a closed-loop replay (required then, unused otherwise).
        control_period: Control period (and grid) of the replay in [s].
        timestep: Physics step in [s] (default: the model's).
        integrator: MuJoCo integrator (default: the model's).
        sensors: Sensor settings of a closed-loop replay (default ideal).
        hold_preset: Closed loop: start the controller as if holding the initial state.

    Raises:
        ParameterError: for an unknown mode, a log of other joints, a log without the duties
            (open, pressure) or the command (closed), or no controller for a closed loop.
        SimulationError: if the replay becomes physically invalid.
    """
    v.one_of("replay_log", "mode", mode, MODES)
    if tuple(log.joints) != tuple(model.joints):
        raise ParameterError(f"replay_log: log {log.source!r} has joints {list(log.joints)}; the model "
                             f"{model.name!r} has {list(model.joints)}")
    if mode == "closed" and controller is None:
        raise ParameterError("replay_log: mode = 'closed' needs a controller")
    joints = model.joints
    # A log of valve states (no duty) is replayed with each state held per sample, the valve
    # following it (natural sampling): its edges fall on the replay's grid.
    by_state = mode != "closed" and not all(log.has("duty", j) for j in joints) \
        and all(log.has("valve", j) for j in joints)
    needed = "command" if mode == "closed" else "valve" if by_state else "duty"
    for joint in joints:
        log.signal(needed, joint)  # raises naming the missing column
    natural = by_state and any(model.parameters[j].pwm_sampling == "natural" for j in joints)
    if natural:
        model = model.with_parameters(**{j: dataclasses.replace(model.parameters[j], pwm_sampling="natural")
                                         for j in joints})
    ticks = control_periods(log.duration + _GUARD * control_period, control_period)
    grid = np.arange(ticks + 1) * control_period  # replay time, from 0
    logged = log.time - log.time[0]
    n = len(joints)

    def on_grid(name: str) -> np.ndarray | None:
        if not all(log.has(name, j) for j in joints):
            return None
        return np.column_stack([held(logged, log.signal(name, j), grid, control_period) for j in joints])

    supply = on_grid("supply")
    duties = on_grid("duty") if mode != "closed" and not by_state else None
    if by_state:
        duties = np.column_stack([
            held(logged, log.signal("valve", j), grid, control_period) if natural
            else carrier_duties(logged, log.signal("valve", j), model.parameters[j].pwm_period, grid)
            for j in joints])
    commands = on_grid("command") if mode == "closed" else None
    imposed = None
    if mode == "pressure":
        half = 0.5 * VELOCITY_WINDOW
        x = np.column_stack([interpolated(logged, log.signal("position", j), grid) for j in joints])
        xv = np.column_stack([(interpolated(logged, log.signal("position", j), grid + half)
                               - interpolated(logged, log.signal("position", j), grid - half)) / VELOCITY_WINDOW
                              for j in joints])
        imposed = (x, xv)
    start_x = {j: float(interpolated(logged, log.signal("position", j), grid[:1])[0]) for j in joints}
    start_p = {j: float(interpolated(logged, log.signal("p1", j), grid[:1])[0]) for j in joints if log.has("p1", j)}
    driver: Controller = controller if mode == "closed" else _LoggedDuty(duties, control_period)  # type: ignore[arg-type, assignment]
    out = {name: np.empty((ticks + 1, n)) for name in ("position", "velocity", "p1", "duty")}
    times = np.empty(ticks + 1)
    if commands is not None:
        out["command"] = commands
    with Simulator(model, driver, control_period=control_period, timestep=timestep, integrator=integrator,
                   sensors=sensors) as sim:
        reference = None
        if commands is not None:
            sim.reset(start_x, start_p, hold_preset=hold_preset, reference=dict(zip(joints, commands[0])))
            reference = Reference.hold(commands[0])
        else:
            sim.reset(start_x, start_p)
        d, p = sim.data, sim.pneumatic
        if mode == "open" and supply is None:
            # Nothing to change between periods: the compiled loop (the same numbers, bit for bit).
            rec = sim.run((ticks + 1) * control_period, progress=None)
            if rec.status == "interrupted":
                raise KeyboardInterrupt
            if rec.status == "diverged":
                raise SimulationError(f"replay of {log.source!r}: {rec.failure}")
            recorded = {"position": rec.signal("position"), "velocity": rec.signal("velocity"),
                       "p1": rec.signal("pressure"), "duty": rec.signal("duty")}
            return Replay(mode=mode, time=rec.times - rec.times[0] + log.time[0],
                          signals={name: {j: np.ascontiguousarray(values[:, i]) for i, j in enumerate(joints)}
                                   for name, values in recorded.items()})
        for k in range(ticks + 1):
            if imposed is not None:
                d.qpos[p.qpos_addresses] = imposed[0][k]
                d.qvel[p.dof_addresses] = imposed[1][k]
            times[k] = d.time  # as a run records it (accumulated steps), so its samples match exactly
            out["position"][k] = d.qpos[p.qpos_addresses]
            out["velocity"][k] = d.qvel[p.dof_addresses]
            out["p1"][k] = d.act[p.pressure_addresses]
            if k == ticks:
                out["duty"][k] = sim.valve_duty
                break
            if supply is not None:
                sim.set_fixed_supplies(supply[k])
            if reference is not None and commands is not None:
                reference.position[:] = commands[k]
            sim.step(reference)
            out["duty"][k] = sim.applied_duty
    signals = {name: {j: np.ascontiguousarray(values[:, i]) for i, j in enumerate(joints)}
               for name, values in out.items()}
    return Replay(mode=mode, time=times - times[0] + log.time[0], signals=signals)
