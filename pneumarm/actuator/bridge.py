"""Pneumatic actuators as MuJoCo user actuators: parameter packing and the actuator callbacks.

A pneumatic actuator is a MuJoCo ``<general>`` actuator with ``dyntype``, ``gaintype`` and
``biastype`` set to ``user``. Its chamber state lives in the actuator's activation and is
integrated by MuJoCo's own integrator (Euler, RK4, implicitfast)::

    act = [m_net, m_supply, (T1,) p1]       (slots defined in pneumarm.actuator.activation)

``ctrl`` is the PWM duty of the valve. The ``mjcb_act_dyn`` callback evaluates the valve state
(PWM carrier against the duty at ``d.time``), the valve mass flow and the chamber ODE and writes
``act_dot``; the gain callback returns D1 and the bias callback -D1 p4 - D2 (ps2 - p4) (plus the
stiction excess, see below), so MuJoCo's actuator force is ``gain * p1 + bias`` = eq 5.

Every parameter is read from the model the callback is handed (``actuator_dynprm``,
``actuator_gainprm``, ``actuator_biasprm``), tagged so that foreign user actuators are left
alone; one process-global dispatcher therefore serves any number of models correctly.

Friction: MuJoCo's joint ``frictionloss`` (set to the stiction Fs) gives exact stick-slip in
the constraint solver, for coupled multibody joints too. When Fs > Fc the bias adds
(Fs - Fc) tanh(v / v_s) along the motion, so sliding friction is Fc and break-away is Fs.

The callbacks are numba ``cfunc``s reached through ctypes function pointers (native speed, no
GIL); ``native=False`` installs Python callables that run the same kernel, for debugging.
"""

from __future__ import annotations

import math
import threading
from typing import Any

import mujoco
import numpy as np
from llvmlite import ir
from numba import carray, cfunc, njit, types
from numba.extending import intrinsic

from pneumarm.actuator import struct_layout as _layout
from pneumarm.actuator.activation import NET_MASS, SUPPLY_MASS, TEMPERATURE
from pneumarm.actuator.parameters import ActuatorParameters, Iso6358Valve
from pneumarm.errors import ParameterError
from pneumarm.physics import pneumatics as phys
from pneumarm.physics.pwm import valve_is_open

__all__ = ["CallbackDispatcher", "PNEUMATIC_TAG", "actuator_derivatives", "pack_parameters"]

PNEUMATIC_TAG = 7.3716e17
"""Marker in ``actuator_dynprm[:, 0]`` that identifies a pneumarm actuator."""

# Parameter slots. dynprm: chamber 1 and gas; gainprm: valve, supply, PWM; biasprm: chamber 2,
# heat transfer, friction, flow constants.
DYN_TAG, DYN_THERMAL, DYN_D1, DYN_V0, DYN_LREF, DYN_N, DYN_GAMMA, DYN_R, DYN_P_REF, DYN_T_REF = range(10)
GAIN_VALVE, GAIN_FILL_A, GAIN_FILL_B, GAIN_FILL_C, GAIN_EXH_A, GAIN_EXH_B, GAIN_EXH_C, GAIN_PS1, \
    GAIN_TS, GAIN_PERIOD = range(10)
BIAS_D2, BIAS_PS2, BIAS_P4, BIAS_HA, BIAS_STICTION_EXCESS, BIAS_STICTION_VELOCITY, BIAS_RC, BIAS_KN, \
    BIAS_K = range(9)
# BIAS_RC, BIAS_KN, BIAS_K: r_c, k_n and K of eq 4, derived from gamma and R once at packing.
THERMAL_POLYTROPIC, THERMAL_ENERGY = 0.0, 1.0
VALVE_ORIFICE, VALVE_ISO6358 = 0.0, 1.0


def pack_parameters(params: ActuatorParameters, gear: float, reference_pressure: float,
                    reference_temperature: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (dynprm, gainprm, biasprm) rows for one actuator.

    Args:
        params: The actuator's parameters.
        gear: The actuator's transmission gear (+1 or -1): chamber-1 volume grows with
            ``gear * q``.
        reference_pressure: p10 of the polytropic law (the initial chamber pressure) in [Pa].
        reference_temperature: T10 of the polytropic law in [K].
    """
    dyn = np.zeros(10)
    gain = np.zeros(10)
    bias = np.zeros(10)
    dyn[DYN_TAG] = PNEUMATIC_TAG
    dyn[DYN_THERMAL] = THERMAL_ENERGY if params.thermal_model == "energy" else THERMAL_POLYTROPIC
    dyn[DYN_D1] = params.controlled_displacement
    dyn[DYN_V0] = params.dead_volume
    dyn[DYN_LREF] = gear * params.reference_position
    dyn[DYN_N] = params.polytropic_exponent
    dyn[DYN_GAMMA] = params.heat_capacity_ratio
    dyn[DYN_R] = params.gas_constant
    dyn[DYN_P_REF] = reference_pressure
    dyn[DYN_T_REF] = reference_temperature
    valve = params.valve
    if isinstance(valve, Iso6358Valve):
        gain[GAIN_VALVE] = VALVE_ISO6358
        gain[GAIN_FILL_A:GAIN_FILL_C + 1] = (valve.fill_conductance, valve.fill_critical_ratio, 0.0)
        gain[GAIN_EXH_A:GAIN_EXH_C + 1] = (valve.exhaust_conductance, valve.exhaust_critical_ratio, 0.0)
    else:
        gain[GAIN_VALVE] = VALVE_ORIFICE
        gain[GAIN_FILL_A:GAIN_FILL_C + 1] = (valve.fill_area, *valve.fill_discharge)
        gain[GAIN_EXH_A:GAIN_EXH_C + 1] = (valve.exhaust_area, *valve.exhaust_discharge)
    gain[GAIN_PS1] = params.supply_pressure
    gain[GAIN_TS] = params.supply_temperature
    gain[GAIN_PERIOD] = params.pwm_period
    bias[BIAS_D2] = params.regulated_displacement
    bias[BIAS_PS2] = params.regulated_pressure
    bias[BIAS_P4] = params.atmospheric_pressure
    bias[BIAS_HA] = params.wall_heat_conductance
    bias[BIAS_STICTION_EXCESS] = params.stiction_friction - params.coulomb_friction
    bias[BIAS_STICTION_VELOCITY] = params.stiction_velocity
    rc = phys.critical_pressure_ratio(params.heat_capacity_ratio)
    bias[BIAS_RC] = rc
    bias[BIAS_KN] = phys.flow_normaliser(params.heat_capacity_ratio, rc)
    bias[BIAS_K] = phys.flow_constant(params.heat_capacity_ratio, params.gas_constant)
    return dyn, gain, bias


@njit(cache=True)
def _port_flow(gain: np.ndarray, bias: np.ndarray, first: int, p_a: float, t_a: float, p_b: float,
               t_b: float, gamma: float) -> float:
    if gain[GAIN_VALVE] == VALVE_ISO6358:
        return phys.iso6358_mass_flow(p_a, t_a, p_b, t_b, gain[first], gain[first + 1])
    return phys.orifice_mass_flow_of(p_a, t_a, p_b, t_b, gain[first], gain[first + 1], gain[first + 2],
                                     gamma, bias[BIAS_RC], bias[BIAS_KN], bias[BIAS_K])


@njit(cache=True)
def actuator_derivatives(dyn: np.ndarray, gain: np.ndarray, bias: np.ndarray, act: np.ndarray,
                         length: float, velocity: float, duty: float, time: float,
                         act_dot: np.ndarray) -> None:
    """Write d(act)/dt of one pneumatic actuator into ``act_dot``.

    Args:
        dyn, gain, bias: The actuator's parameter rows (see :func:`pack_parameters`).
        act: Its activation (layout: :mod:`pneumarm.actuator.activation`).
        length: Actuator length gear*q in [m] or [rad].
        velocity: Actuator velocity in [m/s] or [rad/s].
        duty: PWM duty command in [0, 1].
        time: Simulation time in [s] (sets the PWM carrier phase).
        act_dot: Output, same layout as ``act``.
    """
    energy = dyn[DYN_THERMAL] == THERMAL_ENERGY
    last = act.shape[0] - 1
    # RK4 stages may probe beyond the physical range: keep the gas law defined.
    p1 = max(act[last], 1.0)
    gamma = dyn[DYN_GAMMA]
    gas_constant = dyn[DYN_R]
    ts = gain[GAIN_TS]
    if energy:
        t1 = max(act[TEMPERATURE], 1.0)
    else:
        t1 = phys.polytropic_temperature(p1, dyn[DYN_P_REF], dyn[DYN_T_REF], dyn[DYN_N])
    d1 = dyn[DYN_D1]
    v0 = dyn[DYN_V0]
    volume = max(phys.chamber_volume(length, dyn[DYN_LREF], d1, v0), 1e-3 * v0)
    volume_rate = d1 * velocity
    if valve_is_open(time, duty, gain[GAIN_PERIOD]):
        mdot = _port_flow(gain, bias, GAIN_FILL_A, gain[GAIN_PS1], ts, p1, t1, gamma)
        supply_flow = mdot
    else:
        mdot = -_port_flow(gain, bias, GAIN_EXH_A, p1, t1, bias[BIAS_P4], ts, gamma)
        supply_flow = 0.0
    # Chamber 2 is held at ps2 by an accumulator at Ts: it takes ps2 dV2/(R Ts) as it grows.
    regulated_flow = -bias[BIAS_PS2] * bias[BIAS_D2] * velocity / (gas_constant * ts)
    act_dot[NET_MASS] = mdot
    act_dot[SUPPLY_MASS] = supply_flow + regulated_flow
    if energy:
        t_flow = ts if mdot > 0.0 else t1
        heat = bias[BIAS_HA] * (ts - t1)
        p_dot = phys.chamber_pressure_rate_energy(p1, volume, volume_rate, t_flow, mdot, heat,
                                                  gamma, gas_constant)
        act_dot[TEMPERATURE] = phys.chamber_temperature_rate_energy(p1, t1, volume, volume_rate, p_dot, mdot,
                                                          gas_constant)
        act_dot[last] = p_dot
    else:
        act_dot[last] = phys.chamber_pressure_rate_polytropic(p1, t1, volume, volume_rate, mdot,
                                                              dyn[DYN_N], gas_constant)


@njit(cache=True)
def actuator_bias(dyn: np.ndarray, bias: np.ndarray, velocity: float) -> float:
    """Force offset -D1 p4 - D2 (ps2 - p4) + (Fs - Fc) tanh(v/v_s) [N] or [N m]."""
    # Eq 5 at p1 = 0: MuJoCo adds gain * p1 = D1 p1 (pneumatics.piston_force, defined once).
    offset = phys.piston_force(0.0, bias[BIAS_PS2], bias[BIAS_P4], dyn[DYN_D1], bias[BIAS_D2])
    excess = bias[BIAS_STICTION_EXCESS]
    if excess > 0.0:
        offset += excess * math.tanh(velocity / bias[BIAS_STICTION_VELOCITY])
    return offset


# --- native access to mjModel / mjData -------------------------------------------------------

_MODEL_FIELDS = ("actuator_dynprm", "actuator_gainprm", "actuator_biasprm", "actuator_actadr",
                 "actuator_actnum")
_DATA_FIELDS = ("act", "act_dot", "ctrl", "actuator_length", "actuator_velocity")


@intrinsic
def _f64_pointer(typingctx: Any, address: Any) -> Any:
    """Reinterpret an integer address as a float64 pointer."""
    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.inttoptr(args[0], ir.PointerType(ir.DoubleType()))
    return types.CPointer(types.float64)(types.intp), codegen


@intrinsic
def _load_i64(typingctx: Any, address: Any) -> Any:
    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.load(builder.inttoptr(args[0], ir.PointerType(ir.IntType(64))))
    return types.int64(types.intp), codegen


@intrinsic
def _load_i32(typingctx: Any, address: Any) -> Any:
    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        value = builder.load(builder.inttoptr(args[0], ir.PointerType(ir.IntType(32))))
        return builder.sext(value, ir.IntType(64))
    return types.int64(types.intp), codegen


@njit(cache=True)
def _row(base: int, offset: int, index: int, width: int) -> Any:
    """Row ``index`` of the (n, width) float64 array whose pointer is at ``base + offset``."""
    return carray(_f64_pointer(_load_i64(base + offset) + 8 * width * index), (width,))


@njit(cache=True)
def _scalar(base: int, offset: int, index: int) -> float:
    """Element ``index`` of the float64 array whose pointer is at ``base + offset``."""
    return carray(_f64_pointer(_load_i64(base + offset) + 8 * index), (1,))[0]


def _offsets() -> dict[str, int]:
    names = {f"m_{n}": _layout.field_offset("mjModel", n) for n in _MODEL_FIELDS}
    names.update({f"d_{n}": _layout.field_offset("mjData", n) for n in _DATA_FIELDS})
    names["d_time"] = _layout.field_offset("mjData", "time")
    return names


def _verify_offsets() -> None:
    xml = """<mujoco><worldbody><body><joint name="j" type="slide"/><geom size=".1" mass="1"/>
      </body></worldbody><actuator><general joint="j" dyntype="user" gaintype="user"
      biastype="user" actdim="3"/></actuator></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    data.time = 1.25
    _layout.verify(model, data, _MODEL_FIELDS, _DATA_FIELDS)


def _build_native() -> tuple[Any, Any, Any]:
    """Compile the three cfunc callbacks with the struct offsets baked in as constants.

    The closures capture only integers (the offsets), so numba's cache key is stable across
    processes and a new MuJoCo layout (different offsets) gets its own cache entry.
    """
    _verify_offsets()
    off = _offsets()
    m_dyn, m_gain, m_bias = off["m_actuator_dynprm"], off["m_actuator_gainprm"], off["m_actuator_biasprm"]
    m_actadr, m_actnum = off["m_actuator_actadr"], off["m_actuator_actnum"]
    d_act, d_act_dot, d_ctrl = off["d_act"], off["d_act_dot"], off["d_ctrl"]
    d_length, d_velocity, d_time = off["d_actuator_length"], off["d_actuator_velocity"], off["d_time"]
    signature = types.float64(types.intp, types.intp, types.intc)

    @cfunc(signature, nopython=True, cache=True)
    def act_dyn(m: int, d: int, i: int) -> float:
        dyn = _row(m, m_dyn, i, 10)
        if dyn[DYN_TAG] != PNEUMATIC_TAG:
            return 0.0
        adr = _load_i32(_load_i64(m + m_actadr) + 4 * i)
        num = _load_i32(_load_i64(m + m_actnum) + 4 * i)
        act = carray(_f64_pointer(_load_i64(d + d_act) + 8 * adr), (num,))
        act_dot = carray(_f64_pointer(_load_i64(d + d_act_dot) + 8 * adr), (num,))
        time = carray(_f64_pointer(d + d_time), (1,))[0]
        actuator_derivatives(dyn, _row(m, m_gain, i, 10), _row(m, m_bias, i, 10), act,
                             _scalar(d, d_length, i), _scalar(d, d_velocity, i),
                             _scalar(d, d_ctrl, i), time, act_dot)
        return 0.0

    @cfunc(signature, nopython=True, cache=True)
    def act_gain(m: int, d: int, i: int) -> float:
        dyn = _row(m, m_dyn, i, 10)
        if dyn[DYN_TAG] != PNEUMATIC_TAG:
            return 0.0
        return dyn[DYN_D1]

    @cfunc(signature, nopython=True, cache=True)
    def act_bias(m: int, d: int, i: int) -> float:
        dyn = _row(m, m_dyn, i, 10)
        if dyn[DYN_TAG] != PNEUMATIC_TAG:
            return 0.0
        return actuator_bias(dyn, _row(m, m_bias, i, 10), _scalar(d, d_velocity, i))

    return act_dyn, act_gain, act_bias


def _python_callbacks() -> tuple[Any, Any, Any]:
    """The same kernel as Python callables (slow; for debugging with pdb or prints)."""
    def act_dyn(m: Any, d: Any, i: int) -> float:
        if m.actuator_dynprm[i, DYN_TAG] != PNEUMATIC_TAG:
            return 0.0
        adr, num = m.actuator_actadr[i], m.actuator_actnum[i]
        act_dot = np.zeros(num)
        actuator_derivatives(m.actuator_dynprm[i], m.actuator_gainprm[i], m.actuator_biasprm[i],
                             d.act[adr:adr + num].copy(), d.actuator_length[i],
                             d.actuator_velocity[i], d.ctrl[i], d.time, act_dot)
        d.act_dot[adr:adr + num] = act_dot
        return 0.0

    def act_gain(m: Any, d: Any, i: int) -> float:
        if m.actuator_dynprm[i, DYN_TAG] != PNEUMATIC_TAG:
            return 0.0
        return float(m.actuator_dynprm[i, DYN_D1])

    def act_bias(m: Any, d: Any, i: int) -> float:
        if m.actuator_dynprm[i, DYN_TAG] != PNEUMATIC_TAG:
            return 0.0
        return float(actuator_bias(m.actuator_dynprm[i], m.actuator_biasprm[i],
                                   d.actuator_velocity[i]))

    return act_dyn, act_gain, act_bias


class CallbackDispatcher:
    """The process-global owner of MuJoCo's actuator callbacks.

    Simulators :meth:`acquire` it when they start and :meth:`release` it when they close; the
    callbacks are installed by the first user and removed by the last. Native and Python
    callbacks cannot be mixed in one process at one time.
    """

    _lock = threading.Lock()
    _users = 0
    _native: bool | None = None
    _compiled: tuple[Any, Any, Any] | None = None
    _installed: tuple[Any, Any, Any] | None = None

    @classmethod
    def acquire(cls, native: bool = True) -> None:
        """Install the callbacks if this is the first user.

        Raises:
            ParameterError: if callbacks of the other kind, or of another library, are installed.
        """
        with cls._lock:
            if cls._users == 0:
                if mujoco.get_mjcb_act_dyn() is not None:
                    raise ParameterError(
                        "mjcb_act_dyn: another actuator callback is installed in this process; "
                        "pneumarm needs exclusive use of the user-actuator callbacks")
                if native:
                    if cls._compiled is None:
                        cls._compiled = _build_native()
                    callbacks = tuple(c.ctypes for c in cls._compiled)
                else:
                    callbacks = _python_callbacks()
                mujoco.set_mjcb_act_dyn(callbacks[0])
                mujoco.set_mjcb_act_gain(callbacks[1])
                mujoco.set_mjcb_act_bias(callbacks[2])
                cls._installed = callbacks  # keep the objects alive while installed
                cls._native = native
            elif cls._native != native:
                raise ParameterError(
                    f"native = {native!r}: must match the callbacks already installed "
                    f"(native = {cls._native!r}) while another simulator is open")
            cls._users += 1

    @classmethod
    def release(cls) -> None:
        """Remove the callbacks when the last user releases them."""
        with cls._lock:
            if cls._users == 0:
                return
            cls._users -= 1
            if cls._users == 0:
                mujoco.set_mjcb_act_dyn(None)
                mujoco.set_mjcb_act_gain(None)
                mujoco.set_mjcb_act_bias(None)
                cls._installed = None
                cls._native = None

    @classmethod
    def users(cls) -> int:
        return cls._users
