"""The closed loop as compiled code: many control periods per call, bit-identical to the Python loop.

:meth:`pneumarm.simulation.simulator.Simulator.run` hands whole chunks of control periods (up to
:data:`CHUNK_PERIODS`) to :func:`_run_chunk`, a numba function that per period samples the
run's contact monitor (MuJoCo's contacts read at their struct offsets, the monitor's own rule
:func:`pneumarm.simulation.contacts.is_expected`, the C ``mj_contactForce``), senses (A/D, noise, faults,
filters, mass-matrix diagonal and bias forces), calls the controller's compiled kernel, checks
its duties, latches the PWM duties at carrier starts, counts valve switchings, calls MuJoCo's C
``mj_step`` directly (the function of the library the ``mujoco`` package loaded; no Python in
between), runs the health check and records the sample. The arithmetic is the Python path's
own: the same numba kernels in the same order, so recordings and contact events are equal bit
for bit (``tests/simulation/test_native_loop.py``).

Python still does, between chunks: the reference samples of the chunk (from a
:class:`~pneumarm.motion.trajectory.MotionReference` vectorised over the chunk's times, or a
:class:`TimeReference`), the sensor noise draws (the same generators, in the same order), the
scripted faults (chunks end at fault times), merging the chunk's unexpected contacts into the
monitor's events, writing full recording chunks, progress and Ctrl-C (held while a chunk runs;
the run stops after it with a valid partial recording).

A controller opts in with a method ``native_kernel()`` returning a :class:`NativeKernel`
(``docs/native-loop.md``). Without it, or with an observer, or a reference callable that is
not a :class:`TimeReference` (it may read the simulator's state each period), the run goes
through the Python loop unchanged.
"""

from __future__ import annotations

import contextlib
import ctypes
import glob
import hashlib
import logging
import os
import types as pytypes
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import cache
from typing import TYPE_CHECKING, Any, Protocol

import mujoco
import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core.dispatcher import Dispatcher
from numba.extending import intrinsic

from pneumarm.actuator import struct_layout as _layout
from pneumarm.actuator.struct_layout import load_i32 as _load_i32
from pneumarm.actuator.struct_layout import load_i64 as _load_i64
from pneumarm.control.protocol import MODE_FORCE, MODE_POSITION, MODE_VENT, Controller, Measurement, Reference
from pneumarm.errors import ControllerError, ParameterError, SimulationError
from pneumarm.motion.trajectory import MotionReference, minimum_jerk_profile
from pneumarm.physics.pwm import count_valve_switches, latch_duties, valve_states
from pneumarm.simulation import health
from pneumarm.simulation.contacts import ContactMonitor, is_expected
from pneumarm.simulation.sensors import SensorFrontEnd, _quantise_and_filter, _sensor_faults, gather, sense_supply

_LOG = logging.getLogger(__name__)  # -v shows which loop a run takes and why

if TYPE_CHECKING:
    from pneumarm.model.loader import PneumaticModel

__all__ = ["CHUNK_PERIODS", "NativeKernel", "SimulatorState", "TimeReference", "mj_step_address", "plan"]

CHUNK_PERIODS = 500
"""Most control periods per compiled call (0.5 s at 1 kHz): Ctrl-C and progress wait at most
this long, and the per-chunk Python work (references, noise, bookkeeping) is spread over it."""

CONTACT_HITS = 4 * CHUNK_PERIODS
"""Unexpected contacts a chunk holds before it hands them to the contact monitor (it ends early
when full; the buffer grows if one state alone has more contacts)."""

# Status codes of a chunk (result[0]).
DONE, BAD_DUTY, UNHEALTHY, TIME_DRIFT, NO_ROOM = range(5)
_COMMAND, _POSITION, _VELOCITY, _PRESSURE, _DUTY, _VALVE, _AIR, _SUPPLY = range(8)


@dataclass(frozen=True)
class NativeKernel:
    """A controller's compiled per-period law and the arrays it works on.

    Attributes:
        kernel: A numba ``@njit`` function ``kernel(time, x_d, v_d, a_d, mode, force, position,
            velocity, pressure, velocity_raw, pressure_raw, inertia, bias_force, duty, state)``
            that does exactly what the controller's ``compute`` does (arrays as in
            :class:`~pneumarm.control.protocol.Reference` and :class:`~pneumarm.control.protocol.Measurement`;
            it writes ``duty``).
        state: A tuple of arrays (and numbers) passed as ``state``; arrays are the controller's
            own, updated in place.
        finish: Called after each chunk (e.g. to copy flags kept in arrays back into Python
            attributes); None if nothing to do.
    """

    kernel: Any
    state: tuple[Any, ...]
    finish: Callable[[], None] | None = None


class TimeReference:
    """A reference that depends on time only, so the native loop may sample it ahead of time.

    Wrap a ``(t, ref) -> None`` callable that reads nothing but ``t`` (and its own constants)
    and writes ``ref``: the native loop calls it for each period of a chunk before the chunk
    runs. A callable that reads the simulator's state must not be wrapped (it then runs
    through the Python loop, once per period). A subclass may override :meth:`sample_many` to
    fill a whole chunk at once (a call per period costs a few microseconds of Python), with
    exactly the values the calls would give (e.g. :class:`pneumarm.experiment.scenarios.StepReference`).
    """

    def __init__(self, function: Callable[[float, Reference], None]) -> None:
        self.function = function

    def __call__(self, t: float, ref: Reference) -> None:
        self.function(t, ref)

    def sample_many(self, times: np.ndarray, ref: Reference, out: tuple[np.ndarray, ...]) -> None:
        """Fill the rows of ``out`` (position, velocity, acceleration, mode, force) for ``times``.

        On entry every row holds ``ref`` as it was before the first of ``times``.
        """
        for k, t in enumerate(times):
            self.function(float(t), ref)
            for row, source in zip(out, (ref.position, ref.velocity, ref.acceleration, ref.mode, ref.force)):
                row[k] = source


# --- MuJoCo's mj_step from compiled code ------------------------------------------------------

def _library_candidates() -> list[str]:
    folder = os.path.dirname(mujoco.__file__)
    names: list[str] = []
    for pattern in ("libmujoco.so*", "libmujoco*.dylib", "mujoco.dll"):
        names += sorted(glob.glob(os.path.join(folder, pattern)))
    return names


_USER_CALLBACKS = ("control", "passive", "sensor", "contactfilter", "time")
"""MuJoCo's global callbacks a user may install; the library checks below run without them."""


@contextlib.contextmanager
def _without_user_callbacks() -> Iterator[None]:
    """Uninstall the user's MuJoCo callbacks for a moment (restored after).

    The checks compile and step small models of their own; MuJoCo refuses to compile a model
    while a Python callback is installed, and a user's callback has no business with them.
    """
    installed = {name: getattr(mujoco, f"get_mjcb_{name}")() for name in _USER_CALLBACKS}
    for name in _USER_CALLBACKS:
        getattr(mujoco, f"set_mjcb_{name}")(None)
    try:
        yield
    finally:
        for name, callback in installed.items():
            getattr(mujoco, f"set_mjcb_{name}")(callback)


@cache
def _library() -> Any:
    """The MuJoCo library the ``mujoco`` package uses, as a ``ctypes`` library (None: not found)."""
    with _without_user_callbacks():
        return _verified_library()


def _verified_library() -> Any:
    """The first candidate library whose ``mj_step`` is the ``mujoco`` package's.

    Verified by stepping a small model through its ``mj_step`` and through ``mujoco.mj_step``
    and comparing the states bit for bit.
    """
    for path in _library_candidates():
        try:
            library = ctypes.CDLL(path)
            function = library.mj_step
        except (OSError, AttributeError):
            continue
        function.argtypes = (ctypes.c_void_p, ctypes.c_void_p)
        function.restype = None
        xml = """<mujoco><option timestep="0.002"/><worldbody><body><joint type="hinge" axis="0 1 0"/>
          <geom type="capsule" size=".02" fromto="0 0 0 .3 0 0" mass="1"/></body></worldbody></mujoco>"""
        model = mujoco.MjModel.from_xml_string(xml)
        ours, theirs = mujoco.MjData(model), mujoco.MjData(model)
        for data in (ours, theirs):
            data.qpos[0] = 0.7
        for _ in range(50):
            function(model._address, ours._address)
        mujoco.mj_step(model, theirs, nstep=50)
        same = np.array_equal(ours.qpos, theirs.qpos) and np.array_equal(ours.qvel, theirs.qvel)
        if same and ours.time == theirs.time:
            return library
    return None


def _address(function: Any) -> int:
    return int(ctypes.cast(function, ctypes.c_void_p).value or 0)


@cache
def mj_step_address() -> int:
    """Address of the C ``mj_step`` of the MuJoCo library the ``mujoco`` package uses (0: none)."""
    library = _library()
    return _address(library.mj_step) if library is not None else 0


@cache
def contact_layout() -> np.ndarray:
    """Byte offsets to read contacts natively.

    [mjData.ncon, mjData.contact, sizeof(mjContact), mjContact.geom1, mjContact.geom2].
    """
    return np.array([_layout.field_offset("mjData", "ncon"), _layout.field_offset("mjData", "contact"),
                     ctypes.sizeof(_layout._named_structure("mjContact")),
                     _layout.field_offset("mjContact", "geom1"), _layout.field_offset("mjContact", "geom2")],
                    dtype=np.int64)


@cache
def mj_contact_force_address() -> int:
    """Address of the C ``mj_contactForce`` of that library (0: none, or contacts cannot be read).

    Verified on a box resting on a plane: the contacts read at :func:`contact_layout` and the
    forces computed through the address equal those of the ``mujoco`` package bit for bit.
    """
    library = _library()
    if library is None:
        return 0
    try:
        function = library.mj_contactForce
    except AttributeError:
        return 0
    function.argtypes = (ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p)
    function.restype = None
    with _without_user_callbacks():
        return _verified_contact_force(function)


def _verified_contact_force(function: Any) -> int:
    """The address of ``function`` if it is the package's ``mj_contactForce`` (see the caller), else 0."""
    model = mujoco.MjModel.from_xml_string("""<mujoco><worldbody><geom type="plane" size="1 1 .1"/>
      <body pos="0 0 .1"><freejoint/><geom type="box" size=".1 .1 .1" mass="1"/></body></worldbody></mujoco>""")
    data = mujoco.MjData(model)
    mujoco.mj_step(model, data, nstep=20)
    ncon_at, contact_at, size, geom1_at, geom2_at = (int(x) for x in contact_layout())
    ncon = ctypes.c_int.from_address(data._address + ncon_at).value
    base = ctypes.c_void_p.from_address(data._address + contact_at).value or 0
    if ncon != data.ncon or ncon < 1:
        return 0
    ours, theirs = np.zeros(6), np.zeros(6)
    for i in range(ncon):
        g1 = ctypes.c_int.from_address(base + i * size + geom1_at).value
        g2 = ctypes.c_int.from_address(base + i * size + geom2_at).value
        function(model._address, data._address, i, ours.ctypes.data)
        mujoco.mj_contactForce(model, data, i, theirs)
        contact = data.contact[i]
        if (g1, g2) != (contact.geom1, contact.geom2) or not np.array_equal(ours, theirs) or not ours.any():
            return 0
    return _address(function)


def _call_step_typing(typingctx: Any, function: Any, model: Any, data: Any) -> Any:
    """Call the C function ``void f(const mjModel*, mjData*)`` at address ``function``."""
    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        pointer = ir.IntType(8).as_pointer()
        kind = ir.FunctionType(ir.VoidType(), [pointer, pointer])
        target = builder.inttoptr(args[0], kind.as_pointer())
        builder.call(target, [builder.inttoptr(args[1], pointer), builder.inttoptr(args[2], pointer)])
        return context.get_dummy_value()
    return types.void(types.intp, types.intp, types.intp), codegen


_call_step: Any = intrinsic(_call_step_typing)  # typed Any: mypy cannot see an intrinsic's call


def _call_contact_force_typing(typingctx: Any, function: Any, model: Any, data: Any, index: Any, result: Any) -> Any:
    """Call ``void mj_contactForce(const mjModel*, const mjData*, int id, mjtNum result[6])`` at ``function``."""
    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        pointer = ir.IntType(8).as_pointer()
        kind = ir.FunctionType(ir.VoidType(), [pointer, pointer, ir.IntType(32), pointer])
        target = builder.inttoptr(args[0], kind.as_pointer())
        builder.call(target, [builder.inttoptr(args[1], pointer), builder.inttoptr(args[2], pointer),
                              builder.trunc(args[3], ir.IntType(32)), builder.inttoptr(args[4], pointer)])
        return context.get_dummy_value()
    return types.void(types.intp, types.intp, types.intp, types.intp, types.intp), codegen


_call_contact_force: Any = intrinsic(_call_contact_force_typing)






# --- the chunk ------------------------------------------------------------------------------------

@njit(cache=True)
def _sense(qpos: np.ndarray, qvel: np.ndarray, act: np.ndarray, mass: np.ndarray, qfrc_bias: np.ndarray,
           index: tuple[np.ndarray, ...], meas: tuple[np.ndarray, ...], sensing: tuple[Any, ...],
           draws: np.ndarray, fault_draws: np.ndarray) -> None:
    """One sample of :meth:`pneumarm.simulation.sensors.SensorFrontEnd.update` plus the model gathers."""
    qpos_index, dof_index, pressure_index, madr = index
    position, velocity, pressure, velocity_raw, pressure_raw, inertia, bias_force = meas[:7]
    coefficient, steps, noise, noisy, faulty, held, fault_noise = sensing
    gather(qpos, qpos_index, position)
    gather(qvel, dof_index, velocity_raw)
    gather(act, pressure_index, pressure_raw)
    if faulty:
        _sensor_faults(position, velocity_raw, pressure_raw, held, fault_noise, fault_draws)
    if noisy:
        for j in range(position.shape[0]):
            position[j] += noise[0] * draws[0, j]
        for j in range(position.shape[0]):
            velocity_raw[j] += noise[1] * draws[1, j]
        for j in range(position.shape[0]):
            pressure_raw[j] += noise[2] * draws[2, j]
    _quantise_and_filter(position, velocity_raw, pressure_raw, velocity, pressure, coefficient,
                         steps[0], steps[1], steps[2])
    gather(mass, madr, inertia)
    gather(qfrc_bias, dof_index, bias_force)


@njit(cache=True)
def _scan_contacts(model: int, data: int, time: float, contacts: tuple[Any, ...]) -> bool:
    """:meth:`pneumarm.simulation.contacts.ContactMonitor.sample` up to the events, appended to a buffer.

    Each unexpected contact of the present state goes to the buffer: its geoms, the time [s] and
    the magnitude of its normal force [N].

    Returns False, and appends nothing, if the buffer has no room for every contact of the state
    (``hits[1]`` = their number).
    """
    _, layout, function, geom_body, arm, finger, free, tool, xpos, site_xpos, force, geoms, values, hits = contacts
    ncon = _load_i32(data + layout[0])
    if hits[0] + ncon > geoms.shape[0]:
        hits[1] = ncon
        return False
    base = _load_i64(data + layout[1])
    for i in range(ncon):
        address = base + i * layout[2]
        g1 = _load_i32(address + layout[3])
        g2 = _load_i32(address + layout[4])
        if is_expected(geom_body[g1], geom_body[g2], arm, finger, free, tool, xpos, site_xpos):
            continue
        _call_contact_force(function, model, data, i, force.ctypes.data)
        h = hits[0]
        geoms[h, 0] = g1
        geoms[h, 1] = g2
        values[h, 0] = time
        values[h, 1] = abs(force[0])
        hits[0] = h + 1
    return True


_KERNEL: Any = None
"""Placeholder: each compiled chunk loop sees its own controller kernel under this name."""


@cache
def chunk_function(kernel: Any, nogil: bool = False) -> Any:
    """The compiled chunk loop for one controller kernel, cached on disk.

    ``nogil``: the loop releases the GIL while it runs, so threads step several simulators at
    once (:mod:`pneumarm.adapters.gym_vector_env`); a separate compiled loop, with its own key.

    The kernel is a global of the loop (``_KERNEL``), not an argument nor a closure variable:
    numba's on-disk cache key of a function that takes or closes over a dispatcher differs in
    every process (it would compile again each time, several seconds). The key includes the
    closure variable ``key`` (the kernel's qualified name, its file's time stamp and its
    bytecode), so that two kernels, or an edited kernel and its earlier version, never share a
    cache entry.
    """
    function = kernel.py_func
    # numba does not notice a change in a function called from another file: name the kernel's
    # file state and bytecode in the key, so an edited kernel gets a fresh loop.
    source = function.__code__.co_filename
    stamp = os.stat(source).st_mtime_ns if os.path.exists(source) else 0
    digest = hashlib.sha256(function.__code__.co_code + repr(function.__code__.co_consts).encode()).hexdigest()[:16]
    key = f"{function.__module__}.{function.__qualname__}:{stamp}:{digest}" + (":nogil" if nogil else "")
    template = _chunk_template(key)
    loop = pytypes.FunctionType(template.__code__, {**template.__globals__, "_KERNEL": kernel},
                                    template.__name__, template.__defaults__, template.__closure__)
    loop.__qualname__ = template.__qualname__
    return njit(cache=True, nogil=nogil)(loop)


def _chunk_template(key: str) -> Any:
    """The chunk loop's Python source (compiled by :func:`chunk_function`)."""
    def _run_chunk(step_function: int, model: int, data: int, state: Any, periods: int,
                   times: np.ndarray, refs: tuple[np.ndarray, ...], mujoco_arrays: tuple[np.ndarray, ...],
                   clock: np.ndarray, index: tuple[np.ndarray, ...], meas: tuple[np.ndarray, ...],
                   sensing: tuple[Any, ...], draws: np.ndarray, fault_draws: np.ndarray, pwm: tuple[np.ndarray, ...],
                   counters: np.ndarray, settings: tuple[Any, ...], limits: tuple[np.ndarray, ...],
                   recording: tuple[np.ndarray, np.ndarray, np.ndarray], record: tuple[int, int, int, int],
                   contacts: tuple[Any, ...], result: np.ndarray, failure: np.ndarray) -> None:
        """Run up to ``periods`` control periods; see :meth:`pneumarm.simulation.simulator.Simulator.step`.

        ``counters`` = [tick, physics step, noise draws used, fault draws used]; ``result`` =
        [status, periods done, samples written, index]; ``failure`` = [value, end time, health code];
        ``contacts``: see :func:`_scan_contacts` (its first item False: no contact monitor).
        """
        ref_x, ref_v, ref_a, ref_mode, ref_force = refs
        qpos, qvel, act, ctrl, mass, qfrc_bias, qacc_smooth, warnings, warnings_before = mujoco_arrays
        (duty, valve_duty, applied, carrier_steps, latched, stuck, carrier, valve_state, switches, actuators, exact,
         period_switches) = pwm
        substeps, timestep, min_advance, contiguous, fault_noisy = settings
        pressure_index, pressure_low, pressure_high, limit_index, limit_low, limit_high = limits
        rec_time, rec_data, rec_qpos = recording
        recording_on, every, k_first, row_first = record
        qpos_index, dof_index, pressure_addr, mass_index, madr, supply_index, supply_fixed = index
        sense_index = (qpos_index, dof_index, pressure_addr, madr)
        position, velocity, pressure, velocity_raw, pressure_raw, inertia, bias_force, supply = meas
        n = duty.shape[0] + 0 * len(key)  # key: the kernel's name, part of numba's cache key
        rows = 0
        result[0] = DONE
        result[1] = 0
        result[2] = 0
        failure[1] = clock[0]
        for k in range(periods):
            if clock[0] != times[k]:
                result[0] = TIME_DRIFT
                return
            if contacts[0] and not _scan_contacts(model, data, clock[0], contacts):
                result[0] = NO_ROOM
                return
            row = -1
            if recording_on and (k_first + k) % every == 0:
                row = row_first + rows
                rec_time[row] = clock[0]
                for i in range(qpos.shape[0]):
                    rec_qpos[row, i] = qpos[i]
                for j in range(n):
                    rec_data[row, _COMMAND, j] = ref_x[k, j] if ref_mode[k, j] == MODE_POSITION else np.nan
                    rec_data[row, _POSITION, j] = qpos[qpos_index[j]]
                    rec_data[row, _VELOCITY, j] = qvel[dof_index[j]]
                    rec_data[row, _PRESSURE, j] = act[pressure_addr[j]]
                    rec_data[row, _AIR, j] = act[mass_index[j]]
                    rec_data[row, _SUPPLY, j] = act[supply_index[j]] if supply_index[j] >= 0 else supply_fixed[j]
            if counters[0]:
                _sense(qpos, qvel, act, mass, qfrc_bias, sense_index, meas, sensing, draws[counters[2]],
                       fault_draws[counters[3]])
                sense_supply(act, supply_index, supply_fixed, supply)
                counters[2] += 1
                if fault_noisy:
                    counters[3] += 1
            _KERNEL(clock[0], ref_x[k], ref_v[k], ref_a[k], ref_mode[k], ref_force[k], position, velocity, pressure,
                   velocity_raw, pressure_raw, inertia, bias_force, duty, state)
            bad = health.check_duties(duty)
            if bad >= 0:
                result[0] = BAD_DUTY
                result[3] = bad
                failure[0] = duty[bad]
                return
            time_before = clock[0]
            remaining = substeps
            while remaining:
                chunk = min(remaining, latch_duties(counters[1], carrier_steps, latched, duty, valve_duty))
                for j in range(n):
                    if stuck[j] >= 0.0:
                        valve_duty[j] = stuck[j]
                if remaining == substeps:
                    for j in range(n):
                        applied[j] = valve_duty[j]
                if contiguous:
                    for j in range(n):
                        ctrl[j] = valve_duty[j]
                else:
                    for j in range(n):
                        ctrl[actuators[j]] = valve_duty[j]
                count_valve_switches(clock[0], timestep, chunk, valve_duty, carrier, valve_state, switches, exact)
                for _ in range(chunk):
                    _call_step(step_function, model, data)
                counters[1] += chunk
                remaining -= chunk
            for j in range(n):
                period_switches[k, j] = switches[j]
            counters[0] += 1
            code, where, value = health.check_state(
                time_before, clock[0], min_advance, qpos, qvel, act, qacc_smooth, warnings, warnings_before,
                pressure_index, pressure_low, pressure_high, limit_index, limit_low, limit_high)
            if code != health.OK:
                result[0] = UNHEALTHY
                result[3] = where
                failure[0] = value
                failure[2] = code
                return
            failure[1] = clock[0]
            if row >= 0:
                for j in range(n):
                    rec_data[row, _DUTY, j] = applied[j]
                valve_states(rec_time[row], applied, carrier, rec_data[row, _VALVE])
                rows += 1
            result[1] = k + 1
            result[2] = rows

    return _run_chunk


@njit(cache=True)
def _accumulate(start: float, timestep: float, substeps: int, out: np.ndarray) -> None:
    """out[k] = time after k * substeps additions of ``timestep`` (MuJoCo's ``time += timestep``)."""
    t = start
    for k in range(out.shape[0]):
        out[k] = t
        for _ in range(substeps):
            t += timestep


# --- references ---------------------------------------------------------------------------------

_jerk_profile: Any = njit(cache=True, inline="always")(minimum_jerk_profile)  # the one definition


@njit(cache=True)
def _sample_trajectory(times: np.ndarray, starts: np.ndarray, rates: np.ndarray, begin: np.ndarray,
                       change: np.ndarray, initial: np.ndarray, final: np.ndarray, duration: float,
                       out_x: np.ndarray, out_v: np.ndarray, out_a: np.ndarray) -> None:
    """:meth:`pneumarm.motion.trajectory.Trajectory.sample_into` for many times, same arithmetic."""
    for k in range(times.shape[0]):
        t = times[k]
        segment = np.searchsorted(starts, t, side="right") - 1
        if segment < 0 or t >= duration:
            for j in range(out_x.shape[1]):
                out_x[k, j] = initial[j] if segment < 0 else final[j]
                out_v[k, j] = 0.0
                out_a[k, j] = 0.0
            continue
        rate = rates[segment]
        s = (t - starts[segment]) * rate
        p, dp, ddp = _jerk_profile(s)
        velocity_scale = dp * rate
        acceleration_scale = ddp * rate * rate
        for j in range(out_x.shape[1]):
            out_x[k, j] = change[segment, j] * p + begin[segment, j]
            out_v[k, j] = change[segment, j] * velocity_scale
            out_a[k, j] = change[segment, j] * acceleration_scale


class _MotionSampler:
    """Vectorised samples of a :class:`pneumarm.motion.trajectory.MotionReference` (trajectory and gripper)."""

    def __init__(self, reference: Any) -> None:
        trajectory = reference.trajectory
        self.starts = np.array(trajectory._t_starts, dtype=float)
        self.rates = np.array(trajectory._inverse_durations, dtype=float)
        self.begin = np.array(trajectory._begin, dtype=float)
        self.change = np.array(trajectory._change, dtype=float)
        self.initial = np.array(trajectory._initial, dtype=float)
        self.final = np.array(trajectory._final, dtype=float)
        self.duration = float(trajectory.duration)
        self.gripper = int(reference.gripper)
        self.grip_times = np.array(trajectory._gripper_times, dtype=float)
        commands = trajectory._gripper_commands
        self.grip_modes = np.array([MODE_FORCE if mode == "grip" else MODE_VENT for mode, _ in commands],
                                   dtype=np.int64)
        self.grip_forces = np.array([force for _, force in commands], dtype=float)
        if not commands:  # never gripped: open all along (a command that is never reached)
            self.grip_times, self.grip_modes, self.grip_forces = np.array([np.inf]), np.array([MODE_VENT]), np.zeros(1)

    def sample_many(self, times: np.ndarray, ref: Reference, out: tuple[np.ndarray, ...]) -> None:
        x, v, a, mode, force = out
        _sample_trajectory(times, self.starts, self.rates, self.begin, self.change, self.initial, self.final,
                           self.duration, x, v, a)
        if self.gripper >= 0:
            k = np.searchsorted(self.grip_times, times, side="right") - 1
            known = k >= 0
            mode[:, self.gripper] = np.where(known, self.grip_modes[np.maximum(k, 0)], MODE_VENT)
            # As MotionReference: the grip force acts towards negative travel (-0.0 when open).
            force[:, self.gripper] = -np.where(known, self.grip_forces[np.maximum(k, 0)], 0.0)


def _sampler(reference: Any) -> Any:
    """An object with ``sample_many`` for ``reference``, or None if it cannot be sampled ahead."""
    if reference is None or isinstance(reference, TimeReference):
        return reference
    if type(reference) is MotionReference:
        return _MotionSampler(reference)
    return None


# --- the driver -----------------------------------------------------------------------------------

class SimulatorState(Protocol):
    """What the compiled loop reads and advances of the simulator that drives it.

    :class:`pneumarm.simulation.simulator.Simulator` has this shape (mypy checks it where the
    simulator calls :func:`plan`). The simulator imports this module, so this module names it by
    its shape instead of importing it.
    """

    pneumatic: PneumaticModel
    model: mujoco.MjModel
    data: mujoco.MjData
    controller: Controller
    native: bool
    joints: tuple[str, ...]
    timestep: float
    substeps: int
    sensors: SensorFrontEnd
    measurement: Measurement
    reference: Reference
    health_limits: health.HealthLimits
    duty: np.ndarray
    valve_duty: np.ndarray
    applied_duty: np.ndarray
    warnings: list[str]
    native_periods: int
    _tick: int
    _physics_step: int
    _next_fault: float
    _min_advance: float
    _contiguous: bool
    _madr: np.ndarray
    _supply_fixed: np.ndarray
    _warning_counts: np.ndarray
    _warnings_before: np.ndarray
    _periods: np.ndarray
    _carrier_steps: np.ndarray
    _latched: np.ndarray
    _stuck: np.ndarray
    _valve_state: np.ndarray
    _switches: np.ndarray
    _exact_edges: np.ndarray


class NativeRun:
    """Runs a simulator's control periods in compiled chunks (built by :func:`plan`)."""

    def __init__(self, sim: SimulatorState, sampler: Any, step_function: int, monitor: ContactMonitor | None = None,
                 contact_force: int = 0) -> None:
        self.sim = sim
        self.sampler = sampler
        self.step_function = step_function
        self.monitor = monitor
        self._contact_force = contact_force
        d, p = sim.data, sim.pneumatic
        self.clock = np.ctypeslib.as_array(
            (ctypes.c_double * 1).from_address(d._address + _layout.field_offset("mjData", "time")))
        if self.clock[0] != d.time:
            raise RuntimeError("mjData.time: offset check failed")
        self.mujoco_arrays = (d.qpos, d.qvel, d.act, d.ctrl, d.M, d.qfrc_bias, d.qacc_smooth, sim._warning_counts,
                              sim._warnings_before)
        self.index = (np.asarray(p.qpos_addresses, dtype=np.int64), np.asarray(p.dof_addresses, dtype=np.int64),
                      np.asarray(p.pressure_addresses, dtype=np.int64), np.asarray(p.mass_addresses, dtype=np.int64),
                      sim._madr, np.asarray(p.supply_addresses, dtype=np.int64), sim._supply_fixed)
        m = sim.measurement
        self.meas = (m.position, m.velocity, m.pressure, m.velocity_raw, m.pressure_raw, m.inertia, m.bias_force,
                     m.supply)
        h = sim.health_limits
        self.limits = (h.pressure_index, h.pressure_low, h.pressure_high, h.limit_index, h.limit_low, h.limit_high)
        self.counters = np.zeros(4, dtype=np.int64)
        self.result = np.zeros(4, dtype=np.int64)
        self.failure = np.zeros(3)
        n = len(sim.joints)
        self.refs = tuple(np.zeros((CHUNK_PERIODS, n)) for _ in range(3)) + (
            np.zeros((CHUNK_PERIODS, n), dtype=np.int64), np.zeros((CHUNK_PERIODS, n)))
        self.times = np.zeros(CHUNK_PERIODS)
        self.period_switches = np.zeros((CHUNK_PERIODS, n), dtype=np.int64)
        """Running switch counts after each period of a chunk (for the recording's :class:`SwitchLog`)."""
        self._no_draws = np.zeros((1, 3, n))
        self.contacts = self._contact_buffers(CONTACT_HITS if monitor is not None else 0)
        self.nogil = False
        """True: the chunk runs without the GIL (threads may step other simulators meanwhile)."""

    def _contact_buffers(self, capacity: int) -> tuple[Any, ...]:
        """The contact monitor's part of the chunk's arguments, with room for ``capacity`` hits."""
        d, monitor = self.sim.data, self.monitor
        if monitor is None:  # the same types, so one compiled loop serves runs with and without
            nothing = np.zeros(0, dtype=bool)
            tables: tuple[Any, ...] = (np.zeros(0, dtype=np.int64), nothing, nothing, nothing, -1)
        else:
            tables = (monitor.geom_body, monitor.arm, monitor.finger, monitor.free, int(monitor.tool))
        return (monitor is not None, contact_layout(), self._contact_force, *tables, d.xpos, d.site_xpos,
                np.zeros(6), np.zeros((capacity, 2), dtype=np.int64), np.zeros((capacity, 2)),
                np.zeros(2, dtype=np.int64))

    def _hand_back_contacts(self, done: int) -> bool:
        """Give the chunk's unexpected contacts to the monitor, in order; True if the buffer must grow."""
        if self.monitor is None:
            return False
        geoms, values, hits = self.contacts[-3:]
        for h in range(int(hits[0])):
            self.monitor.add(int(geoms[h, 0]), int(geoms[h, 1]), float(values[h, 0]), float(values[h, 1]))
        hits[0] = 0
        if int(self.result[0]) == NO_ROOM and done == 0:  # one state has more contacts than the buffer holds
            self.contacts = self._contact_buffers(max(2 * len(geoms), 2 * int(hits[1])))
            return True
        return False

    def period_times(self, periods: int) -> np.ndarray:
        """Start times of the next ``periods`` control periods as MuJoCo will accumulate them."""
        out = self.times[:periods]
        _accumulate(float(self.clock[0]), self.sim.timestep, self.sim.substeps, out)
        return out

    def chunk(self, first: int, periods: int, every: int, rec: Any, record: bool) -> tuple[int, int, str]:
        """Run up to ``periods`` control periods (global index of the first: ``first``).

        Returns:
            ``(periods done, samples written, status)`` with status "ok", "drift" (stop using the
            native loop), "room" (nothing done: the contact buffer was too small and has grown; call
            again) or a raised error.
        """
        sim = self.sim
        times = self.period_times(periods)
        if times[-1] >= sim._next_fault:  # stop before the period in which a fault is due
            periods = int(np.searchsorted(times, sim._next_fault, side="left"))
            times = times[:periods]
            if periods == 0:
                return 0, 0, "ok"
        refs = tuple(r[:periods] for r in self.refs)
        ref = sim.reference
        for r, source in zip(refs, (ref.position, ref.velocity, ref.acceleration, ref.mode, ref.force)):
            r[:] = source
        if self.sampler is not None:
            self.sampler.sample_many(times, ref, refs)
        sensors = sim.sensors
        s = sensors.settings
        tick = sim._tick
        sensed = periods - (1 if tick == 0 else 0)
        n = len(sim.joints)
        noise_state = sensors._rng.bit_generator.state if s.noisy else None
        draws = sensors._rng.standard_normal((max(sensed, 1), 3, n)) if s.noisy and sensed else self._no_draws
        fault_state = sensors._fault_rng.bit_generator.state if sensors._fault_noisy else None
        if sensors._faulty and sensors._fault_noisy and sensed:
            fault_draws = sensors._fault_rng.standard_normal((sensed, 3, n))
        else:
            fault_draws = sensors._draws[None]
        kernel = sim.controller.native_kernel()  # type: ignore[attr-defined]
        sensing = (sensors.coefficient, np.array([s.position_resolution, s.velocity_resolution, s.pressure_resolution]),
                   np.array([s.position_noise, s.velocity_noise, s.pressure_noise]), s.noisy, sensors._faulty,
                   sensors._held, sensors._fault_noise)
        pwm = (sim.duty, sim.valve_duty, sim.applied_duty, sim._carrier_steps, sim._latched, sim._stuck,
               sim._periods, sim._valve_state, sim._switches, np.asarray(sim.pneumatic.actuator_ids, dtype=np.int64),
               sim._exact_edges, self.period_switches)
        settings = (sim.substeps, sim.timestep, sim._min_advance, sim._contiguous,
                    bool(sensors._faulty and sensors._fault_noisy))
        offset = (-first) % every  # the chunk's first sampled period
        if record and offset < periods:
            row = rec.claim()
            recording = (rec._time, rec._data, rec._qpos)
            room = len(rec._time) - row
            # Samples at global periods first + k with (first + k) % every == 0 must fit the buffer.
            periods = min(periods, offset + (room - 1) * every + 1)
            refs = tuple(r[:periods] for r in refs)
        else:
            row = 0
            recording = (self.times[:0], np.zeros((0, 7, n)), np.zeros((0, sim.model.nq)))
        self.counters[:] = (tick, sim._physics_step, 0, 0)
        sampling = int(record and offset < periods)
        loop = chunk_function(kernel.kernel, self.nogil)
        loop(self.step_function, sim.model._address, sim.data._address, kernel.state, periods,
                   times, refs, self.mujoco_arrays, self.clock, self.index, self.meas, sensing, draws, fault_draws,
                   pwm, self.counters, settings, self.limits, recording, (sampling, every, first, row),
                   self.contacts, self.result, self.failure)
        if kernel.finish is not None:
            kernel.finish()
        sim._tick = int(self.counters[0])
        sim._physics_step = int(self.counters[1])
        done, rows, status = int(self.result[1]), int(self.result[2]), int(self.result[0])
        grow = self._hand_back_contacts(done)
        used, fault_used = int(self.counters[2]), int(self.counters[3])
        if noise_state is not None and used < sensed:  # stopped early: leave the generator where Python would
            sensors._rng.bit_generator.state = noise_state
            if used:
                sensors._rng.standard_normal((used, 3, n))
        if fault_state is not None and fault_used < sensed and sensors._faulty:
            sensors._fault_rng.bit_generator.state = fault_state
            if fault_used:
                sensors._fault_rng.standard_normal((fault_used, 3, n))
        if fault_used and sensors._fault_noisy:
            sensors._draws[:] = fault_draws[fault_used - 1]
        last = done - 1 if status in (DONE, TIME_DRIFT, NO_ROOM) else done
        if last >= 0 and self.sampler is not None:
            for r, target in zip(refs, (ref.position, ref.velocity, ref.acceleration, ref.mode, ref.force)):
                target[:] = r[min(last, periods - 1)]
        rec.size += rows
        rec._fill += rows
        if rec.switch_log is not None:
            rec.switch_log.periods_done(first, self.period_switches[:done])
        sim.native_periods += done
        rec.end_time = float(self.failure[1])
        if status == BAD_DUTY:
            j = int(self.result[3])
            raise _controller_error(sim, j, float(self.failure[0]))
        if status == UNHEALTHY:
            sim.warnings.extend(health.WarningLog.drain())
            raise SimulationError(health.failure_message(int(self.failure[2]), int(self.result[3]),
                                                         float(self.failure[0]), float(self.clock[0]),
                                                         sim.health_limits, sim.model, sim.timestep, sim.warnings))
        return done, rows, "drift" if status == TIME_DRIFT else "room" if grow else "ok"


def _controller_error(sim: SimulatorState, joint: int, value: float) -> Exception:
    name = getattr(sim.controller, "name", type(sim.controller).__name__)
    return ControllerError(f"controller {name!r} returned duty = {value!r} for joint {sim.joints[joint]!r} at "
                           f"t = {sim.data.time:.6f} s: must be a finite number in [0, 1]")


def plan(sim: SimulatorState, reference: Any, observer: Any,
         contacts: ContactMonitor | None = None) -> NativeRun | None:
    """A native driver for this run, or None when the run must go through the Python loop (logged at debug level)."""
    name = getattr(sim.controller, "name", type(sim.controller).__name__)

    def python_loop(reason: str) -> NativeRun | None:
        _LOG.debug("closed loop: Python (%s)", reason)
        return None

    if observer is not None or not sim.native:
        return python_loop("an observer watches the run" if observer is not None else "native = False")
    if not getattr(sim, "_one_valve_per_joint", True) or getattr(sim, "valve_commands", False):
        # Valve circuits beyond the paper's run in the Python loop (docs/native-loop.md).
        return python_loop("a valve circuit with more than one valve per joint")
    if not callable(getattr(sim.controller, "native_kernel", None)):
        return python_loop(f"controller {name!r} has no native_kernel()")
    kernel = sim.controller.native_kernel()  # type: ignore[attr-defined]
    if kernel is None:
        return python_loop(f"controller {name!r} returned no native kernel for these settings")
    if not isinstance(kernel, NativeKernel) or not isinstance(kernel.kernel, Dispatcher):
        raise ParameterError(f"controller {name!r}: "
                             f"native_kernel() = {kernel!r}: must return a NativeKernel whose kernel is a numba "
                             "@njit function (docs/native-loop.md), or None")
    sampler = _sampler(reference)
    if reference is not None and sampler is None:
        return python_loop(f"the reference {type(reference).__name__} cannot be sampled natively")
    address = mj_step_address()
    contact_force = mj_contact_force_address() if contacts is not None else 0
    if not address or (contacts is not None and not contact_force):
        return python_loop("MuJoCo's C entry points were not found")
    _LOG.debug("closed loop: compiled (controller %r)", name)
    return NativeRun(sim, sampler, address, contacts, contact_force)

