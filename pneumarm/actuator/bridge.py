"""Pneumatic actuators as MuJoCo user actuators: parameter packing and the actuator callbacks.

A pneumatic actuator is a MuJoCo ``<general>`` actuator with ``dyntype``, ``gaintype`` and
``biastype`` set to ``user``. Its chamber state lives in the actuator's activation and is
integrated by MuJoCo's own integrator (Euler, RK4, implicitfast)::

    act = [m_net, m_supply, (T1,) (extension blocks,) p1]   (slots defined in pneumarm.actuator.activation)

``ctrl`` is the PWM duty of the valve. The ``mjcb_act_dyn`` callback evaluates the valve state
(PWM carrier against the duty at ``d.time``; with ``pwm_edges = "exact"`` the fraction of the
step ``m.opt.timestep`` the valve is open, which weights the open and exhausting flows), the
valve mass flow (the actuator's valve model,
:mod:`pneumarm.actuator.valves`; the kernel is compiled for every valve model defined, see
:func:`derivatives_kernel`) and the chamber ODE and writes ``act_dot``; the gain callback returns
D1 and the bias callback -D1 p4 - D2 (ps2 - p4) (plus the stiction excess, see below), so
MuJoCo's actuator force is ``gain * p1 + bias`` = eq 5.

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

import ctypes
import hashlib
import math
import types as pytypes
from collections.abc import Callable
from functools import cache
from typing import Any

import mujoco
import numpy as np
from numba import cfunc, njit, types
from numba.np.numpy_support import carray

from pneumarm._hook import SharedInstall
from pneumarm.actuator import activation
from pneumarm.actuator import struct_layout as _layout
from pneumarm.actuator.activation import (
    BIAS_D2,
    BIAS_HA,
    BIAS_K,
    BIAS_KN,
    BIAS_P4,
    BIAS_PS2,
    BIAS_PWM_EDGES,
    BIAS_RC,
    BIAS_STICTION_EXCESS,
    BIAS_STICTION_VELOCITY,
    CIRCUIT_CODES,
    CIRCUIT_PAPER,
    DYN_D1,
    DYN_GAMMA,
    DYN_LREF,
    DYN_N,
    DYN_P_REF,
    DYN_R,
    DYN_T_REF,
    DYN_TAG,
    DYN_THERMAL,
    DYN_V0,
    EDGES_EXACT,
    EDGES_STEP,
    FRICTION_OFF,
    FRICTION_VARYING,
    GAIN_PERIOD,
    GAIN_PS1,
    GAIN_TS,
    GAIN_VALVE,
    GAIN_VALVE_FIRST,
    LEAKAGE_LAMINAR,
    LEAKAGE_OFF,
    LEAKAGE_ORIFICE,
    NET_MASS,
    PNEUMATIC_TAG,
    RESERVOIR_DELIVERED,
    RESERVOIR_DRAWN,
    RESERVOIR_PRESSURE,
    RESERVOIR_SIZE,
    REST_CLOSED,
    REST_EXHAUST,
    SEAL_ACCUMULATOR,
    SEAL_FROM_PEER,
    SEAL_MASS,
    SPOOL_COMMAND,
    SPOOL_OPENING,
    SPOOL_PENDING,
    SUPPLY_BAND,
    SUPPLY_FLOW_LIMIT,
    SUPPLY_GAS_CONSTANT,
    SUPPLY_MASS,
    SUPPLY_MEMBER,
    SUPPLY_SET_PRESSURE,
    SUPPLY_TAG,
    SUPPLY_TEMPERATURE,
    SUPPLY_VOLUME,
    TEMPERATURE,
    THERMAL_ENERGY,
    THERMAL_POLYTROPIC,
    TUBE_OFF,
    TUBE_ON,
    USER_CIRCUIT,
    USER_CIRCUIT_ACT,
    USER_CIRCUIT_BANDWIDTH,
    USER_CIRCUIT_LEAKAGE,
    USER_CIRCUIT_OVERLAP,
    USER_CIRCUIT_REST,
    USER_FRICTION,
    USER_FRICTION_BREAKAWAY,
    USER_FRICTION_DELTA,
    USER_FRICTION_EXCESS,
    USER_FRICTION_P1,
    USER_FRICTION_P2,
    USER_FRICTION_SLIDING,
    USER_FRICTION_VELOCITY,
    USER_FRICTION_VISCOUS,
    USER_LAYOUT,
    USER_LEAK,
    USER_LEAK_ACT,
    USER_LEAK_SEAL,
    USER_LEAK_VENT,
    USER_SEAL,
    USER_SEAL_PEER,
    USER_SIZE,
    USER_SUPPLY,
    USER_SUPPLY_ACT,
    USER_TAG,
    USER_TUBE,
    USER_TUBE_CROSSOVER,
    USER_TUBE_LAMINAR,
    USER_TUBE_TURBULENT,
    USER_VALVE_DYN,
    USER_VALVE_DYN_ACT,
    USER_VALVE_DYN_CLOSE_DEAD,
    USER_VALVE_DYN_CLOSE_TRAVEL,
    USER_VALVE_DYN_LEAK,
    USER_VALVE_DYN_OPEN_DEAD,
    USER_VALVE_DYN_OPEN_TRAVEL,
    VALVE_DYNAMICS_LAG,
    VALVE_DYNAMICS_LINEAR,
    VALVE_DYNAMICS_OFF,
    VALVE_SLOTS,
    VENT_MASS,
)
from pneumarm.actuator.parameters import ActuatorParameters
from pneumarm.actuator.struct_layout import f64_pointer as _f64_pointer
from pneumarm.actuator.struct_layout import load_i32 as _load_i32
from pneumarm.actuator.struct_layout import load_i64 as _load_i64
from pneumarm.actuator.supply import Supply, supply_rate
from pneumarm.actuator.valves import ValveModel
from pneumarm.errors import ParameterError
from pneumarm.physics import pneumatics as phys
from pneumarm.physics import spool
from pneumarm.physics.pwm import open_fraction, valve_is_open
from pneumarm.physics.tube import tube_coefficients, tube_pressure_drop

__all__ = ["GAIN_PS1", "PNEUMATIC_TAG", "VALVE_MASS_FLOWS_MODELS", "CallbackDispatcher", "actuator_bias",
           "actuator_derivatives", "chamber_state", "derivatives_kernel", "friction_bias", "member_draw",
           "member_supply_pressure", "pack_parameters", "pack_supply", "pack_user", "reservoir_draw", "reservoir_rates",
           "series_kernel", "valve_mass_flows"]

# The slot names are defined once in pneumarm.actuator.activation; they stay importable from here
# (GAIN_PS1: the simulator's supply-pressure faults).
_SLOTS = (BIAS_D2, BIAS_HA, BIAS_K, BIAS_KN, BIAS_P4, BIAS_PS2, BIAS_PWM_EDGES, BIAS_RC, BIAS_STICTION_EXCESS,
          BIAS_STICTION_VELOCITY, DYN_D1, DYN_GAMMA, DYN_LREF, DYN_N, DYN_P_REF, DYN_R, DYN_T_REF, DYN_TAG,
          DYN_THERMAL, DYN_V0, GAIN_PERIOD, GAIN_PS1, GAIN_TS, GAIN_VALVE, GAIN_VALVE_FIRST, THERMAL_POLYTROPIC)


def pack_parameters(params: ActuatorParameters, gear: float, reference_pressure: float,
                    reference_temperature: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (dynprm, gainprm, biasprm) rows for one actuator (slots: :mod:`pneumarm.actuator.activation`).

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
    dyn[DYN_V0] = params.lumped_dead_volume  # a tube's volume is lumped with chamber 1
    dyn[DYN_LREF] = gear * params.reference_position
    dyn[DYN_N] = params.polytropic_exponent
    dyn[DYN_GAMMA] = params.heat_capacity_ratio
    dyn[DYN_R] = params.gas_constant
    dyn[DYN_P_REF] = reference_pressure
    dyn[DYN_T_REF] = reference_temperature
    gain[GAIN_VALVE] = params.valve.code()
    gain[GAIN_VALVE_FIRST:GAIN_VALVE_FIRST + VALVE_SLOTS] = params.valve.packed()
    gain[GAIN_PS1] = params.supply_pressure
    gain[GAIN_TS] = params.supply_temperature
    gain[GAIN_PERIOD] = params.pwm_period
    bias[BIAS_D2] = params.regulated_displacement
    bias[BIAS_PS2] = params.regulated_pressure
    bias[BIAS_P4] = params.atmospheric_pressure
    bias[BIAS_HA] = params.wall_heat_conductance
    # The "stribeck" law carries its excess in the user row (friction_bias) instead.
    scale = params.friction.scale
    excess = params.stiction_friction - params.coulomb_friction
    bias[BIAS_STICTION_EXCESS] = 0.0 if params.friction.varying else scale * excess
    bias[BIAS_STICTION_VELOCITY] = params.stiction_velocity
    rc = phys.critical_pressure_ratio(params.heat_capacity_ratio)
    bias[BIAS_RC] = rc
    bias[BIAS_KN] = phys.flow_normaliser(params.heat_capacity_ratio, rc)
    bias[BIAS_K] = phys.flow_constant(params.heat_capacity_ratio, params.gas_constant)
    bias[BIAS_PWM_EDGES] = EDGES_EXACT if params.pwm_edges == "exact" else EDGES_STEP
    return dyn, gain, bias


def pack_user(params: ActuatorParameters) -> np.ndarray:
    """Return the actuator's user row (``actuator_user``, :data:`pneumarm.actuator.activation.USER_SIZE` slots).

    Every extension (leakage, varying friction, valve dynamics, tube) is off, code 0, unless the parameters turn
    it on; the slots are defined in :mod:`pneumarm.actuator.activation`. A tube's transport delay is packed as
    part of the valve's dead times (:attr:`ActuatorParameters.spool_dynamics`).
    """
    user = np.zeros(USER_SIZE)
    user[USER_TAG] = USER_LAYOUT
    leakage = params.leakage
    if leakage.active:
        user[USER_LEAK] = LEAKAGE_LAMINAR if leakage.law == "laminar" else LEAKAGE_ORIFICE
        user[USER_LEAK_SEAL] = leakage.seal
        user[USER_LEAK_VENT] = leakage.atmosphere
        user[USER_LEAK_ACT] = activation.leakage_slot(params.thermal_model)
    friction = params.friction
    if friction.varying:
        s = friction.scale
        user[USER_FRICTION] = FRICTION_VARYING
        user[USER_FRICTION_BREAKAWAY] = s * params.stiction_friction
        user[USER_FRICTION_SLIDING] = s * params.coulomb_friction
        user[USER_FRICTION_EXCESS] = s * (params.stiction_friction - params.coulomb_friction)
        user[USER_FRICTION_VELOCITY] = params.stiction_velocity
        user[USER_FRICTION_DELTA] = friction.stribeck_exponent
        user[USER_FRICTION_VISCOUS] = s * friction.viscous
        user[USER_FRICTION_P1] = s * friction.pressure_coefficient
        user[USER_FRICTION_P2] = s * friction.regulated_pressure_coefficient
    dynamics = params.spool_dynamics
    if dynamics.active:
        user[USER_VALVE_DYN] = VALVE_DYNAMICS_LAG if dynamics.law == "lag" else VALVE_DYNAMICS_LINEAR
        user[USER_VALVE_DYN_OPEN_DEAD] = dynamics.opening_dead_time
        user[USER_VALVE_DYN_CLOSE_DEAD] = dynamics.closing_dead_time
        user[USER_VALVE_DYN_OPEN_TRAVEL] = dynamics.opening_time
        user[USER_VALVE_DYN_CLOSE_TRAVEL] = dynamics.closing_time
        user[USER_VALVE_DYN_LEAK] = dynamics.closed_leakage
        user[USER_VALVE_DYN_ACT] = activation.valve_dynamics_slot(params.thermal_model, params.leakage.active)
    circuit = params.circuit
    if circuit.two_pressures:
        user[USER_CIRCUIT] = CIRCUIT_CODES[circuit.kind]
        user[USER_CIRCUIT_REST] = REST_CLOSED if circuit.rest_closed else REST_EXHAUST
        if circuit.proportional:
            user[USER_CIRCUIT_BANDWIDTH] = circuit.spool_bandwidth
            user[USER_CIRCUIT_OVERLAP] = circuit.overlap
            user[USER_CIRCUIT_LEAKAGE] = circuit.leakage
            user[USER_CIRCUIT_ACT] = activation.spool_slot(params.thermal_model, params.leakage.active)
    tube = params.tube
    if tube.active:
        laminar, turbulent, crossover = tube_coefficients(tube.length, tube.inner_diameter, tube.viscosity,
                                                          params.gas_constant)
        user[USER_TUBE] = TUBE_ON
        user[USER_TUBE_LAMINAR] = laminar
        user[USER_TUBE_TURBULENT] = turbulent
        user[USER_TUBE_CROSSOVER] = crossover
    return user


def pack_supply(supply: Supply, gas_constant: float, temperature: float) -> np.ndarray:
    """Return the dynprm row of a reservoir actuator (slots ``SUPPLY_*`` of :mod:`pneumarm.actuator.activation`).

    Args:
        supply: The reservoir and its regulator.
        gas_constant: R of its gas in [J/(kg K)] (its members').
        temperature: Its temperature T in [K] (its members' supply temperature).
    """
    dyn = np.zeros(10)
    dyn[DYN_TAG] = SUPPLY_TAG
    dyn[SUPPLY_VOLUME] = supply.volume
    dyn[SUPPLY_SET_PRESSURE] = supply.set_pressure
    dyn[SUPPLY_FLOW_LIMIT] = supply.flow_limit
    dyn[SUPPLY_BAND] = supply.band
    dyn[SUPPLY_GAS_CONSTANT] = gas_constant
    dyn[SUPPLY_TEMPERATURE] = temperature
    return dyn


@njit(cache=True)
def member_supply_pressure(gain: np.ndarray, user: np.ndarray, act: np.ndarray) -> float:
    """The pressure upstream of an actuator's valve in [Pa]: ps1, or min(ps1, p_r) for a reservoir's member.

    Args:
        gain: The actuator's gainprm row (ps1, which the supply faults change).
        user: Its user row (shorter than USER_SIZE: no extensions).
        act: The model's whole activation vector (the reservoir's p_r is in it).
    """
    ps: float = gain[GAIN_PS1]
    if user.shape[0] >= USER_SIZE and user[USER_TAG] == USER_LAYOUT and user[USER_SUPPLY] == SUPPLY_MEMBER:
        ps = min(ps, act[int(user[USER_SUPPLY_ACT])])
    return ps


# --- per-valve-model compilation ------------------------------------------------------------------
#
# The kernel reaches each valve model's flow law through module globals of a copy of a template
# function (never an argument or a closure variable: numba's on-disk cache key of a function that
# takes or closes over a dispatcher differs in every process). The copy's qualified name carries a
# digest of the valve models it serves, so each set of models gets its own cache entry and the
# shipped set compiles once per machine.

def _function_key(function: Any) -> str:
    """Module, name and bytecode of a (possibly compiled) function: an edited flow law gets a new key."""
    py = getattr(function, "py_func", function)
    code = py.__code__
    digest = hashlib.sha256(code.co_code + repr(code.co_consts).encode()).hexdigest()[:16]
    return f"{py.__module__}.{py.__qualname__}:{digest}"


def _specialise(template: Callable[..., Any], key: str, inline: bool = False, **names: Any) -> Any:
    """``template`` with extra module globals ``names``, named after ``key``, compiled by ``@njit(cache=True)``.

    ``inline``: inline it into its callers in numba's IR (the valve chain: the kernel then calls
    each flow law as directly as a hand-written branch; measured 10 % faster than LLVM's linking).
    """
    clone = pytypes.FunctionType(template.__code__, {**template.__globals__, **names}, template.__name__,
                                 template.__defaults__, template.__closure__)
    clone.__qualname__ = f"{template.__qualname__}_{hashlib.sha256(key.encode()).hexdigest()[:16]}"
    return njit(cache=True, inline="always" if inline else "never")(clone)


def _placeholder(*args: Any) -> Any:
    raise RuntimeError("a template of pneumarm.actuator.bridge was called without its valve models (_specialise)")


# The names a template's compiled copies see as their own globals (set by _specialise): a link of
# the valve chain its model's code, flow law and the next link; the kernel its valve chain; act_dyn
# its kernel.
_CODE = math.nan
_FLOWS: Callable[..., tuple[float, float]] = _placeholder
_NEXT: Callable[..., tuple[float, float]] = _placeholder
_VALVE_FLOWS: Callable[..., tuple[float, float]] = _placeholder
_SERIES_FLOWS: Callable[..., tuple[float, float, float]] = _placeholder
_DERIVATIVES: Callable[..., None] = _placeholder


def _no_valve(code: float, command: float, is_open: bool, valve: tuple[float, ...], supply_pressure: float,
              supply_temperature: float, chamber_pressure: float, chamber_temperature: float,
              exhaust_pressure: float, exhaust_temperature: float,
              gas: tuple[float, float, float, float]) -> tuple[float, float]:
    # A valve model this kernel was not built for: NaN, which the health check reports.
    return math.nan, math.nan


def _valve_link(code: float, command: float, is_open: bool, valve: tuple[float, ...], supply_pressure: float,
                supply_temperature: float, chamber_pressure: float, chamber_temperature: float,
                exhaust_pressure: float, exhaust_temperature: float,
                gas: tuple[float, float, float, float]) -> tuple[float, float]:
    if code == _CODE:
        return _FLOWS(command, is_open, valve, supply_pressure, supply_temperature, chamber_pressure,
                      chamber_temperature, exhaust_pressure, exhaust_temperature, gas)
    return _NEXT(code, command, is_open, valve, supply_pressure, supply_temperature, chamber_pressure,
                 chamber_temperature, exhaust_pressure, exhaust_temperature, gas)




TUBE_ITERATIONS = 40
"""Most iterations of the valve-and-tube solve per call (it stops at :data:`TUBE_TOLERANCE`)."""
TUBE_TOLERANCE = 1e-9
"""Residual of the valve-and-tube solve at which it stops: the valve's net flow less the tube's, relative
to the valve's flow straight into the chamber [-] (docs/physics.md, "Tubes")."""


def _series_flows(code: float, command: float, is_open: bool, valve: tuple[float, ...], supply_pressure: float,
                  supply_temperature: float, chamber_pressure: float, chamber_temperature: float,
                  exhaust_pressure: float, gas: tuple[float, float, float, float], laminar: float,
                  turbulent: float, crossover: float) -> tuple[float, float, float]:
    """(fill, exhaust, p_t) of the valve in series with a tube to chamber 1: flows in [kg/s], p_t in [Pa].

    The valve (its model's ``mass_flows``, through ``_VALVE_FLOWS``) sees the tube's valve end at
    p_t instead of the chamber. The unknown is the tube's flow m into the chamber: it sets p_t
    (:func:`pneumarm.physics.tube.tube_pressure_drop`, p_t^2 = p1^2 + drop(m); gas from the valve
    at the supply temperature, from the chamber at its own), and the solve finds the m the valve
    passes at that p_t, its fill less its exhaust. The valve's net flow falls as p_t rises, so the
    residual (valve flow - m) falls with m: the root is unique and lies between 0 and the valve's
    flow straight into the chamber; an Anderson-Bjoerck regula falsi closes that bracket to
    :data:`TUBE_TOLERANCE`. p_t stays at least 1 Pa, where the gas law stays defined.
    """
    ts, p1, t1 = supply_temperature, chamber_pressure, chamber_temperature
    fill, exhaust = _VALVE_FLOWS(code, command, is_open, valve, supply_pressure, ts, p1, t1, exhaust_pressure, ts,
                                 gas)
    direct = fill - exhaust  # the flow with no tube: the residual at m = 0
    if direct == 0.0 or not math.isfinite(direct):
        return fill, exhaust, p1
    tolerance = TUBE_TOLERANCE * abs(direct)
    inlet = ts if direct > 0.0 else t1
    p1_squared = p1 * p1
    # (a, fa) the older end of the bracket, (b, fb) the newer; the residual falls with m.
    a, fa, b = 0.0, direct, direct
    pressure = math.sqrt(max(p1_squared + tube_pressure_drop(b, inlet, laminar, turbulent, crossover), 1.0))
    fill, exhaust = _VALVE_FLOWS(code, command, is_open, valve, supply_pressure, ts, pressure, t1,
                                 exhaust_pressure, ts, gas)
    fb = fill - exhaust - b
    for _ in range(TUBE_ITERATIONS):
        if abs(fb) <= tolerance or abs(b - a) <= 1e-15 * abs(direct):
            break
        c = b - fb * (b - a) / (fb - fa)
        if not min(a, b) < c < max(a, b):  # rounding at a collapsed bracket
            c = 0.5 * (a + b)
        pressure = math.sqrt(max(p1_squared + tube_pressure_drop(c, inlet, laminar, turbulent, crossover), 1.0))
        fill, exhaust = _VALVE_FLOWS(code, command, is_open, valve, supply_pressure, ts, pressure, t1,
                                     exhaust_pressure, ts, gas)
        fc = fill - exhaust - c
        if (fc > 0.0) != (fb > 0.0):
            a, fa = b, fb
        else:
            # The older end stays: Anderson-Bjoerck scales its residual, so the bracket closes from both sides.
            scale = 1.0 - fc / fb
            fa *= scale if scale > 0.0 else 0.5
        b, fb = c, fc
    return fill, exhaust, pressure


@cache
def _valve_router(models: tuple[type[ValveModel], ...]) -> Any:
    """``router(code, *mass_flows arguments)``: the ``mass_flows`` of the valve model with that code."""
    router = _specialise(_no_valve, "none", True)
    key = ""
    for model in reversed(models):
        key = f"{model.code()!r}={_function_key(model.mass_flows)};{key}"
        router = _specialise(_valve_link, key, True, _CODE=model.code(), _FLOWS=model.mass_flows, _NEXT=router)
    return router


# The kernel's helpers are inlined into the callbacks (inline="always": numba IR, as LLVM does not
# inline across cached libraries): called, with their exploded array arguments, they took about a
# third of the featured arm's kernel time outside libm (measured side by side; same results bit for bit).
@njit(cache=True, inline="always")
def _chamber_rates(fill: float, exhaust: float, seal: float, vent: float, leaking: bool, seal_temperature: float,
                   accumulator: bool, p1: float, t1: float, volume: float, volume_rate: float, velocity: float,
                   energy: bool, dyn: np.ndarray, gain: np.ndarray, bias: np.ndarray
                   ) -> tuple[float, float, float, float]:
    """(d m_net, d m_supply, dT1, dp1)/dt of one actuator for the valve flows ``fill``, ``exhaust`` [kg/s].

    ``seal`` and ``vent`` are the leak flows out of the chamber [kg/s] (``leaking``: the leakage
    extension is on; off, the arithmetic is the paper model's exactly); gas entering across the
    seal comes at ``seal_temperature`` [K] (Ts from the paper's accumulator, the peer chamber's
    temperature with two pressures). ``accumulator``: the seal leak goes to chamber 2's
    accumulator, which then draws that much less from the supply (the air meter nets it).
    """
    gas_constant = dyn[DYN_R]
    ts = gain[GAIN_TS]
    mdot = fill - exhaust
    enthalpy = 0.0
    if leaking:
        # Gas leaving takes the chamber's enthalpy; gas entering across the seal comes at the
        # other side's temperature (the accumulator's Ts, or the peer chamber's).
        enthalpy = (ts if mdot > 0.0 else t1) * mdot - (t1 if seal > 0.0 else seal_temperature) * seal - t1 * vent
        mdot -= seal + vent
    # Chamber 2 is held at ps2 by an accumulator at Ts: it takes ps2 dV2/(R Ts) as it grows,
    # less what leaks in across the seal.
    regulated_flow = -bias[BIAS_PS2] * bias[BIAS_D2] * velocity / (gas_constant * ts)
    supply = fill + regulated_flow - seal if leaking and accumulator else fill + regulated_flow
    if energy:
        heat = bias[BIAS_HA] * (ts - t1)
        if leaking:
            p_dot = phys.chamber_pressure_rate_energy(p1, volume, volume_rate, 1.0, enthalpy, heat,
                                                      dyn[DYN_GAMMA], gas_constant)
        else:
            t_flow = ts if mdot > 0.0 else t1
            p_dot = phys.chamber_pressure_rate_energy(p1, volume, volume_rate, t_flow, mdot, heat,
                                                      dyn[DYN_GAMMA], gas_constant)
        t_dot = phys.chamber_temperature_rate_energy(p1, t1, volume, volume_rate, p_dot, mdot, gas_constant)
        return mdot, supply, t_dot, p_dot
    p_dot = phys.chamber_pressure_rate_polytropic(p1, t1, volume, volume_rate, mdot, dyn[DYN_N], gas_constant)
    return mdot, supply, 0.0, p_dot


@njit(cache=True, inline="always")
def chamber_state(dyn: np.ndarray, act: np.ndarray) -> tuple[float, float]:
    """(p [Pa], T [K]) of an actuator's chamber from its dynprm row and its act block.

    The kernel's one definition, used for the chamber itself and for its peer across the seal
    (so both chambers of a coupled seal see the same numbers, bit for bit).
    """
    # RK4 stages may probe beyond the physical range: keep the gas law defined.
    pressure = max(act[act.shape[0] - 1], 1.0)
    if dyn[DYN_THERMAL] == THERMAL_ENERGY:
        temperature = max(act[TEMPERATURE], 1.0)
    else:
        temperature = phys.polytropic_temperature(pressure, dyn[DYN_P_REF], dyn[DYN_T_REF], dyn[DYN_N])
    return pressure, temperature


@njit(cache=True, inline="always")
def _leak_flows(user: np.ndarray, p1: float, t1: float, p2: float, t2: float, p4: float, t4: float,
                gas_constant: float, gas: tuple[float, float, float, float]) -> tuple[float, float]:
    """(seal, vent) leak mass flows out of chamber 1 in [kg/s] (negative: inflow), by the user row's law."""
    seal_size, vent_size = user[USER_LEAK_SEAL], user[USER_LEAK_VENT]
    if user[USER_LEAK] == LEAKAGE_LAMINAR:
        return (phys.laminar_mass_flow(p1, t1, p2, t2, seal_size, gas_constant),
                phys.laminar_mass_flow(p1, t1, p4, t4, vent_size, gas_constant))
    gamma, rc, kn, k = gas
    # An effective area Cd*A: Ca = 1, Cb = 0.
    return (phys.orifice_mass_flow_of(p1, t1, p2, t2, seal_size, 1.0, 0.0, gamma, rc, kn, k),
            phys.orifice_mass_flow_of(p1, t1, p4, t4, vent_size, 1.0, 0.0, gamma, rc, kn, k))


PORT_FILL, PORT_VENT, PORT_CLOSED, PORT_BOTH = 0, 1, 2, 3
"""A valve's positions as one chamber sees them: to supply, to exhaust, closed, and a proportional
spool's opening (both paths at once, each scaled)."""


@njit(cache=True, inline="always")
def _port_weights(opened: float, leak: float) -> tuple[float, float, float]:
    """Weights of the valve's pure states (fill port open, exhaust port open, both shut) in the rates [-].

    ``opened`` in [0, 1] is the fill port's share of the step (exact PWM edges) or of its full
    size (valve dynamics), the exhaust port's the rest; a closed port keeps ``leak`` of its size.
    The flows are proportional to the port size, so the blend is exact (docs/physics.md,
    "Valve dynamics"); with leaks the shares sum to 1 + leak, and the shut state takes the excess.
    """
    if leak == 0.0:
        return opened, 1.0 - opened, 0.0
    fill = leak + (1.0 - leak) * opened
    exhaust = leak + (1.0 - leak) * (1.0 - opened)
    return fill, exhaust, 1.0 - fill - exhaust


@njit(cache=True, inline="always")
def _state_weights(opened: float, on: int, rest: int, fill_scale: float, vent_scale: float,
                   leak: float) -> tuple[float, float, float]:
    """Weights [-] of the pure states (fill port open, exhaust port open, all shut) for a step.

    ``opened``, ``on``, ``rest``, ``fill_scale``, ``vent_scale`` as :func:`_valve_positions`
    returns them (``opened`` replaced by the spool's mean opening with valve dynamics, whose
    closed ports keep ``leak``). The chamber rates are affine in the two port flows, so the
    blend of the pure states' rates is the rate of the blended flows (docs/physics.md, "Valve
    dynamics" and "Valve circuits").
    """
    if on == PORT_BOTH:  # a proportional spool: both paths at once, each scaled by its opening
        return fill_scale, vent_scale, 1.0 - fill_scale - vent_scale
    if on == PORT_FILL and rest == PORT_VENT:  # the paper's 3-way valve (and two_3way filling)
        return _port_weights(opened, leak)
    shut = 1.0 - opened  # the rest of the step, at the rest position (exhaust or closed)
    fill = opened if on == PORT_FILL else 0.0
    exhaust = (opened if on == PORT_VENT else 0.0) + (shut if rest == PORT_VENT else 0.0)
    return fill, exhaust, shut if rest == PORT_CLOSED else 0.0


@njit(cache=True, inline="always")
def _spool_opening(user: np.ndarray, act: np.ndarray, act_dot: np.ndarray, time: float, timestep: float,
                   duty: float, period: float, exact: bool, centred: bool) -> tuple[float, float]:
    """The spool's mean fill and exhaust openings over the step [-]; writes the rates of the valve-dynamics block.

    ``centred``: a spring-centred 3-position spool (closed-centre 5/3; ``duty`` is then the signed
    command u and the state's opening is the signed position s, :func:`spool.advance_centred`);
    else the 2-position spool of a 3-way valve, whose exhaust opening is 1 - the fill opening.
    The block moves by a discrete update, (new - old)/timestep: MuJoCo's Euler-family
    integrators hold act_dot over the step, so the step ends at the new state (RK4 is refused).
    """
    block = int(user[USER_VALVE_DYN_ACT])
    raw_opening, raw_command, raw_pending = (act[block + SPOOL_OPENING], act[block + SPOOL_COMMAND],
                                             act[block + SPOOL_PENDING])
    law, open_dead, close_dead = user[USER_VALVE_DYN], user[USER_VALVE_DYN_OPEN_DEAD], user[USER_VALVE_DYN_CLOSE_DEAD]
    open_travel, close_travel = user[USER_VALVE_DYN_OPEN_TRAVEL], user[USER_VALVE_DYN_CLOSE_TRAVEL]
    # The integrated state carries rounding of a few ulp: read it back to its exact values (the
    # stroke's ends and the centre), within [-1, 1] for a centred spool, [0, 1] for a 3-way one.
    opening = min(max(raw_opening, -1.0 if centred else 0.0), 1.0)
    if abs(opening) < 1e-12:
        opening = 0.0
    elif opening > 1.0 - 1e-12:
        opening = 1.0
    elif opening < -1.0 + 1e-12:
        opening = -1.0
    if centred:
        command = 1.0 if raw_command > 0.5 else (-1.0 if raw_command < -0.5 else 0.0)
        opening, command, pending, fill, vent = spool.advance_centred(
            opening, command, raw_pending, time, timestep, duty, period, exact, law, open_dead, close_dead,
            open_travel, close_travel)
    else:
        command = 1.0 if raw_command > 0.5 else 0.0
        opening, command, pending, fill = spool.advance(
            opening, command, max(raw_pending, 0.0), time, timestep, duty, period, exact, law, open_dead,
            close_dead, open_travel, close_travel)
        vent = 1.0 - fill
    if timestep > 0.0:
        act_dot[block + SPOOL_OPENING] = (opening - raw_opening) / timestep
        act_dot[block + SPOOL_COMMAND] = (command - raw_command) / timestep
        act_dot[block + SPOOL_PENDING] = (pending - raw_pending) / timestep
    else:
        act_dot[block + SPOOL_OPENING] = act_dot[block + SPOOL_COMMAND] = act_dot[block + SPOOL_PENDING] = 0.0
    return fill, vent


@njit(cache=True, inline="always")
def _valve_positions(command: float, time: float, timestep: float, period: float, exact: bool,
                     user: np.ndarray, act: np.ndarray, act_dot: np.ndarray,
                     sampled: bool = True) -> tuple[float, int, int, float, float]:
    """Where one chamber's valve is during the step [time, time + timestep] ([s]) for its command.

    Returns ``(opened, on, rest, fill_scale, vent_scale)``: the valve spends the fraction
    ``opened`` [-] of the step in port position ``on`` and the rest in ``rest`` (``PORT_*``);
    ``PORT_BOTH`` (a proportional spool) opens the fill path by ``fill_scale`` and the vent path
    by ``vent_scale`` of their full openings [-].

    The paper's circuit (user row's circuit code 0): ``command`` is the duty in [0, 1]; open
    (fill) for it, exhausting for the rest. Other circuits: ``command`` is the signed opening
    u in [-1, 1], PWM'd by |u| (u > 0 fill, u < 0 vent), at the rest position (exhaust or closed)
    while the PWM is off; a proportional spool integrates its position x towards u
    (dx/dt = 2 pi f_b (u - x), written to ``act_dot``) and opens by it (docs/physics.md,
    "Valve circuits"). ``exact``: the open fraction of the step (``pwm_edges = "exact"``), else
    the state at ``time``. ``sampled`` False: ``opened`` is not needed (valve dynamics replace it by
    the spool's opening) and is returned as 0.
    """
    on, rest, level = PORT_FILL, PORT_VENT, command
    if user.shape[0] >= USER_SIZE and user[USER_TAG] == USER_LAYOUT and user[USER_CIRCUIT] != CIRCUIT_PAPER:
        bandwidth = user[USER_CIRCUIT_BANDWIDTH]
        if bandwidth > 0.0:
            slot = int(user[USER_CIRCUIT_ACT])
            x = min(max(act[slot], -1.0), 1.0)  # RK4 stages may probe beyond the stroke
            act_dot[slot] = 2.0 * math.pi * bandwidth * (min(max(command, -1.0), 1.0) - x)
            overlap, leakage = user[USER_CIRCUIT_OVERLAP], user[USER_CIRCUIT_LEAKAGE]
            # The area grows in proportion to the opening beyond the overlap; the centre leaks.
            opening = min(max((abs(x) - overlap) / (1.0 - overlap), 0.0), 1.0)
            fill_scale = leakage + (1.0 - leakage) * (opening if x > 0.0 else 0.0)
            vent_scale = leakage + (1.0 - leakage) * (opening if x < 0.0 else 0.0)
            return 1.0, PORT_BOTH, PORT_BOTH, fill_scale, vent_scale
        on = PORT_FILL if command > 0.0 else PORT_VENT
        rest = PORT_CLOSED if user[USER_CIRCUIT_REST] == REST_CLOSED else PORT_VENT
        level = abs(command)
    if not sampled:
        opened = 0.0
    elif exact:
        opened = open_fraction(time, timestep, level, period)
    else:
        opened = 1.0 if valve_is_open(time, level, period) else 0.0
    return opened, on, rest, 1.0, 1.0


def _derivatives(dyn: np.ndarray, gain: np.ndarray, bias: np.ndarray, act: np.ndarray,
                 length: float, velocity: float, duty: float, time: float, timestep: float,
                 act_dot: np.ndarray, user: np.ndarray, supply_pressure: float, peer_pressure: float,
                 peer_temperature: float) -> None:
    """Write d(act)/dt of one pneumatic actuator into ``act_dot``.

    Args:
        dyn, gain, bias: The actuator's parameter rows (see :func:`pack_parameters`).
        act: Its activation (layout: :mod:`pneumarm.actuator.activation`).
        length: Actuator length gear*q in [m] or [rad].
        velocity: Actuator velocity in [m/s] or [rad/s].
        duty: PWM duty command in [0, 1].
        time: Simulation time in [s] (sets the PWM carrier phase).
        timestep: The model's physics step in [s] (``pwm_edges = "exact"``: the step whose open
            fraction weights the flows; MuJoCo's Euler-family integrators hold act_dot over it).
        act_dot: Output, same layout as ``act``.
        user: Its user row (:func:`pack_user`; shorter than USER_SIZE: no extensions).
        supply_pressure: The pressure upstream of the valve in [Pa] (:func:`member_supply_pressure`:
            ps1, or a shared reservoir's pressure through the joint's regulator).
        peer_pressure, peer_temperature: The state (p [Pa], T [K], :func:`chamber_state`) of the
            joint's other chamber across a coupled seal (``USER_SEAL`` not 0); unread otherwise.
    """
    energy = dyn[DYN_THERMAL] == THERMAL_ENERGY
    last = act.shape[0] - 1
    p1, t1 = chamber_state(dyn, act)
    gamma = dyn[DYN_GAMMA]
    ts = gain[GAIN_TS]
    d1 = dyn[DYN_D1]
    v0 = dyn[DYN_V0]
    volume = max(phys.chamber_volume(length, dyn[DYN_LREF], d1, v0), 1e-3 * v0)
    volume_rate = d1 * velocity
    extended = user.shape[0] >= USER_SIZE and user[USER_TAG] == USER_LAYOUT
    dynamics = extended and user[USER_VALVE_DYN] != VALVE_DYNAMICS_OFF
    # The valve's positions over the step: `opened` of it in position `on`, the rest in `rest` (with
    # valve dynamics the spool's mean opening is `opened`, below).
    opened, on, rest, fill_scale, vent_scale = _valve_positions(duty, time, timestep, gain[GAIN_PERIOD],
                                                                bias[BIAS_PWM_EDGES] == EDGES_EXACT, user, act,
                                                                act_dot, not dynamics)
    gas = (gamma, bias[BIAS_RC], bias[BIAS_KN], bias[BIAS_K])
    # A tuple of the VALVE_SLOTS (6) slots, not a slice: no reference counting per call.
    first = GAIN_VALVE_FIRST
    valve = (gain[first], gain[first + 1], gain[first + 2], gain[first + 3], gain[first + 4], gain[first + 5])
    # Leakage (user row): chamber 1 -> chamber 2 (seal: its accumulator, or its state when the user
    # row couples the two chamber actuators) and -> atmosphere (vent); the same in either valve
    # position (it depends on the chamber states only).
    leaking = extended and user[USER_LEAK] != LEAKAGE_OFF
    seal = vent = 0.0
    seal_temperature = ts
    coupling = user[USER_SEAL] if leaking else SEAL_ACCUMULATOR
    if leaking:
        if coupling == SEAL_ACCUMULATOR:
            seal, vent = _leak_flows(user, p1, t1, bias[BIAS_PS2], ts, bias[BIAS_P4], ts, dyn[DYN_R], gas)
        elif coupling == SEAL_FROM_PEER:
            # Chamber 2 gains what chamber 1's seal passes: the peer's call, argument for argument
            # (chamber 2 packs chamber 1's seal law and size), negated; chamber 2 has no vent leak.
            passed, _ = _leak_flows(user, peer_pressure, peer_temperature, p1, t1, bias[BIAS_P4], ts, dyn[DYN_R],
                                    gas)
            seal = -passed
            seal_temperature = peer_temperature
        else:  # chamber 1 of a two-pressure circuit: into chamber 2's state
            seal, vent = _leak_flows(user, p1, t1, peer_pressure, peer_temperature, bias[BIAS_P4], ts, dyn[DYN_R],
                                     gas)
            seal_temperature = peer_temperature
        block = int(user[USER_LEAK_ACT])
        act_dot[block + SEAL_MASS] = seal
        act_dot[block + VENT_MASS] = vent
    # Euler holds act_dot over the step, so a step in which the valve is open for a fraction of
    # the time, or partly open, takes the blend of the rates of its pure port states.
    if dynamics:
        # Valve dynamics: the spool's mean openings over the step replace the valve's command.
        # A closed-centre spool is signed (u > 0 fills, u < 0 exhausts); a 3-way valve's (the
        # paper's, two_3way's: duty in [0, 1]) fills while energised and exhausts at rest.
        leak_port = user[USER_VALVE_DYN_LEAK]
        centred = rest == PORT_CLOSED
        fill_opening, vent_opening = _spool_opening(user, act, act_dot, time, timestep, duty, gain[GAIN_PERIOD],
                                                    bias[BIAS_PWM_EDGES] == EDGES_EXACT, centred)
        if centred:
            fill_share = leak_port + (1.0 - leak_port) * fill_opening
            vent_share = leak_port + (1.0 - leak_port) * vent_opening
            weights = (fill_share, vent_share, 1.0 - fill_share - vent_share)
        else:
            weights = _port_weights(fill_opening, leak_port)
    else:
        weights = _state_weights(opened, on, rest, fill_scale, vent_scale, 0.0)
    command = 1.0 if on == PORT_BOTH else abs(duty)
    # A tube between the valve and chamber 1 (user row): its resistance in series with the open port.
    tube = extended and user[USER_TUBE] != TUBE_OFF
    net = supply = t_dot = p_dot = 0.0
    for position in range(3):  # the valve's pure states: fill port open, exhaust port open, all shut
        weight = weights[position]
        if weight == 0.0:
            continue
        if position == 2:  # every port shut: no valve flow
            fill = exhaust = 0.0
        elif tube:
            fill, exhaust, _ = _SERIES_FLOWS(gain[GAIN_VALVE], command, position == 0, valve, supply_pressure, ts,
                                             p1, t1, bias[BIAS_P4], gas, user[USER_TUBE_LAMINAR],
                                             user[USER_TUBE_TURBULENT], user[USER_TUBE_CROSSOVER])
        else:
            # The exhaust takes the gas at the supply temperature (the ambient).
            fill, exhaust = _VALVE_FLOWS(gain[GAIN_VALVE], command, position == 0, valve,
                                         supply_pressure, ts, p1, t1, bias[BIAS_P4], ts, gas)
        rates = _chamber_rates(fill, exhaust, seal, vent, leaking, seal_temperature, coupling == SEAL_ACCUMULATOR,
                               p1, t1, volume, volume_rate, velocity, energy, dyn, gain, bias)
        net += weight * rates[0]
        supply += weight * rates[1]
        t_dot += weight * rates[2]
        p_dot += weight * rates[3]
    act_dot[NET_MASS] = net
    act_dot[SUPPLY_MASS] = supply
    if energy:
        act_dot[TEMPERATURE] = t_dot
    act_dot[last] = p_dot


def _models_key(models: tuple[type[ValveModel], ...]) -> str:
    return ";".join(f"{m.code()!r}={_function_key(m.mass_flows)}" for m in models)


@cache
def derivatives_kernel(models: tuple[type[ValveModel], ...] | None = None) -> Any:
    """The compiled kernel ``derivatives(dyn, gain, bias, act, length, velocity, duty, time, timestep, ...)``.

    Its last five arguments are ``act_dot``, ``user``, ``supply_pressure``, ``peer_pressure`` and
    ``peer_temperature`` (:func:`_derivatives`).

    Args:
        models: The valve models it serves (default: every registered one,
            :meth:`pneumarm.actuator.valves.ValveModel.registered`).
    """
    models = ValveModel.registered() if models is None else models
    return _specialise(_derivatives, _models_key(models), True, _VALVE_FLOWS=_valve_router(models),
                       _SERIES_FLOWS=series_kernel(models))


@cache
def series_kernel(models: tuple[type[ValveModel], ...] | None = None) -> Any:
    """The compiled valve-and-tube solve ``series(code, command, is_open, valve, ps, Ts, p1, T1, p4, gas, a, b, x)``.

    Returns (fill, exhaust, p_t) (:func:`_series_flows`); ``models`` as :func:`derivatives_kernel`'s.
    """
    models = ValveModel.registered() if models is None else models
    return _specialise(_series_flows, _models_key(models), _VALVE_FLOWS=_valve_router(models))


def actuator_derivatives(dyn: np.ndarray, gain: np.ndarray, bias: np.ndarray, act: np.ndarray,
                         length: float, velocity: float, duty: float, time: float,
                         act_dot: np.ndarray, timestep: float = 0.0, user: np.ndarray | None = None,
                         supply_pressure: float | None = None, peer: tuple[float, float] | None = None) -> None:
    """Write d(act)/dt of one pneumatic actuator into ``act_dot`` (from Python; arguments as ``derivatives_kernel``'s).

    Args:
        dyn, gain, bias: The actuator's parameter rows (see :func:`pack_parameters`).
        act: Its activation (layout: :mod:`pneumarm.actuator.activation`).
        length: Actuator length gear*q in [m] or [rad].
        velocity: Actuator velocity in [m/s] or [rad/s].
        duty: PWM duty command in [0, 1].
        time: Simulation time in [s] (sets the PWM carrier phase).
        act_dot: Output, same layout as ``act``.
        timestep: The physics step in [s] that starts at ``time`` (``pwm_edges = "exact"``: the
            flows are weighted by the valve's open fraction of it; 0: the valve state at ``time``).
        user: Its user row (:func:`pack_user`); None: no extensions.
        supply_pressure: The pressure upstream of the valve in [Pa] (None: ps1, ``gain[GAIN_PS1]``).
        peer: (p [Pa], T [K]) of the joint's other chamber across a coupled seal (:func:`chamber_state`;
            None: none, read only by a user row whose ``USER_SEAL`` couples the seal).
    """
    row = _NO_USER if user is None else user
    ps = float(gain[GAIN_PS1]) if supply_pressure is None else supply_pressure
    peer_pressure, peer_temperature = (math.nan, math.nan) if peer is None else peer
    derivatives_kernel(ValveModel.registered())(dyn, gain, bias, act, length, velocity, duty, time, timestep,
                                                act_dot, row, ps, peer_pressure, peer_temperature)


_NO_USER = np.zeros(0)



VALVE_MASS_FLOWS_MODELS = ValveModel.registered()
"""The valve models :data:`valve_mass_flows` serves."""
valve_mass_flows = _valve_router(VALVE_MASS_FLOWS_MODELS)
"""``valve_mass_flows(code, *mass_flows arguments) -> (fill, exhaust)`` for compiled callers (the
sliding-mode controller): the valve models registered when this module is first imported, i.e.
the shipped ones and any defined before; NaN for others."""


@njit(cache=True, inline="always")
def actuator_bias(dyn: np.ndarray, bias: np.ndarray, velocity: float) -> float:
    """Force offset -D1 p4 - D2 (ps2 - p4) + (Fs - Fc) tanh(v/v_s) [N] or [N m]."""
    # Eq 5 at p1 = 0: MuJoCo adds gain * p1 = D1 p1 (pneumatics.piston_force, defined once).
    offset = phys.piston_force(0.0, bias[BIAS_PS2], bias[BIAS_P4], dyn[DYN_D1], bias[BIAS_D2])
    excess = bias[BIAS_STICTION_EXCESS]
    if excess > 0.0:
        offset += excess * math.tanh(velocity / bias[BIAS_STICTION_VELOCITY])
    return offset


@njit(cache=True, inline="always")
def friction_bias(bias: np.ndarray, user: np.ndarray, pressure: float, velocity: float) -> float:
    """The varying friction's share of the actuator force [N] or [N m] (0 unless the user row turns it on).

    MuJoCo's frictionloss resists a sliding joint with the break-away level Fb = s Fs; this adds
    what turns that into the declared law (docs/physics.md, "Friction that varies")::

        (Fs - Fc)(1 - exp(-(|v|/v_s)^delta)) sign(v) - (k1 (p1 - p4) + k2 (p2 - p4)) tanh(v/v_s) - b v

    Args:
        bias: The actuator's biasprm row (p4, ps2).
        user: Its user row.
        pressure: Chamber-1 pressure p1 in [Pa].
        velocity: Actuator velocity v in [m/s] or [rad/s].
    """
    if user.shape[0] < USER_SIZE or user[USER_TAG] != USER_LAYOUT or user[USER_FRICTION] == FRICTION_OFF:
        return 0.0
    p4 = bias[BIAS_P4]
    # One division: with v_s > 0 (validated), |v|/v_s is |v/v_s| exactly.
    ratio = velocity / user[USER_FRICTION_VELOCITY]
    # The Stribeck drop's complement: 0 at rest (frictionloss holds), 1 when sliding fast.
    drop = user[USER_FRICTION_EXCESS] * -math.expm1(-(abs(ratio) ** user[USER_FRICTION_DELTA]))
    growth = user[USER_FRICTION_P1] * (pressure - p4) + user[USER_FRICTION_P2] * (bias[BIAS_PS2] - p4)
    force: float = (math.copysign(drop, velocity) - growth * math.tanh(ratio)
                    - user[USER_FRICTION_VISCOUS] * velocity)
    return force


# --- the shared supply's reservoir ------------------------------------------------------------

@njit(cache=True)
def member_draw(dyn: np.ndarray, gain: np.ndarray, bias: np.ndarray, user: np.ndarray, velocity: float,
                act_dot: np.ndarray) -> float:
    """The mass rate [kg/s] a reservoir's member takes from it: its air meter less what its accumulator relieves.

    The air meter (``act_dot[SUPPLY_MASS]``) nets chamber 2's accumulator exchange,
    -ps2 D2 v / (R Ts) less the seal leak it receives; when that is negative (chamber 2 is being
    compressed) the accumulator's relieving regulator vents the surplus to atmosphere instead of
    pushing it back into the line, so the reservoir sees only the positive part. Either chamber
    actuator of a two-pressure circuit packs D2 = 0 and its seal leak goes to the other chamber
    (``USER_SEAL``), not to an accumulator: its draw is its meter, its valve's fill.

    Args:
        dyn, gain, bias, user: The member's parameter and user rows.
        velocity: Its actuator velocity in [m/s] or [rad/s].
        act_dot: Its act_dot block, evaluated in this pass.
    """
    accumulator = -bias[BIAS_PS2] * bias[BIAS_D2] * velocity / (dyn[DYN_R] * gain[GAIN_TS])
    # A seal leak into (or from) the other chamber's state passes no accumulator (two pressures: D2 = 0).
    if user[USER_LEAK] != LEAKAGE_OFF and user[USER_SEAL] == SEAL_ACCUMULATOR:
        accumulator -= act_dot[int(user[USER_LEAK_ACT]) + SEAL_MASS]
    drawn: float = act_dot[SUPPLY_MASS] - min(accumulator, 0.0)
    return drawn


def _is_member(tag: float, user: np.ndarray, pressure_address: int) -> bool:
    return bool(tag == PNEUMATIC_TAG and user[USER_TAG] == USER_LAYOUT and user[USER_SUPPLY] == SUPPLY_MEMBER
                and int(user[USER_SUPPLY_ACT]) == pressure_address)


_is_member_compiled = njit(cache=True)(_is_member)


def reservoir_draw(m: mujoco.MjModel, d: mujoco.MjData, reservoir: int) -> float:
    """Sum of :func:`member_draw` [kg/s] over the members of reservoir actuator ``reservoir`` (from Python)."""
    drawn = 0.0
    if m.nuser_actuator < USER_SIZE:
        return drawn
    address = int(m.actuator_actadr[reservoir]) + RESERVOIR_PRESSURE
    for k in range(reservoir):
        user = m.actuator_user[k]
        if _is_member(m.actuator_dynprm[k, DYN_TAG], user, address):
            adr, num = m.actuator_actadr[k], m.actuator_actnum[k]
            drawn += float(member_draw(m.actuator_dynprm[k], m.actuator_gainprm[k], m.actuator_biasprm[k], user,
                                       float(d.actuator_velocity[k]), d.act_dot[adr:adr + num]))
    return drawn


@njit(cache=True)
def reservoir_rates(dyn: np.ndarray, pressure: float, drawn: float) -> tuple[float, float]:
    """(d m_delivered/dt [kg/s], dp_r/dt [Pa/s]) of a reservoir (its dynprm row, :func:`pack_supply`).

    ``pressure``: its p_r in [Pa]; ``drawn``: its members' draw in [kg/s] (:func:`member_draw`).
    """
    result: tuple[float, float] = supply_rate(pressure, drawn, dyn[SUPPLY_VOLUME], dyn[SUPPLY_SET_PRESSURE],
                                              dyn[SUPPLY_FLOW_LIMIT], dyn[SUPPLY_BAND], dyn[SUPPLY_GAS_CONSTANT],
                                              dyn[SUPPLY_TEMPERATURE])
    return result


# --- native access to mjModel / mjData -------------------------------------------------------

_MODEL_FIELDS = ("actuator_dynprm", "actuator_gainprm", "actuator_biasprm", "actuator_actadr",
                 "actuator_actnum", "actuator_user")
_DATA_FIELDS = ("act", "act_dot", "ctrl", "actuator_length", "actuator_velocity")




@njit(cache=True)
def _row(base: int, offset: int, index: int, width: int) -> Any:
    """Row ``index`` of the (n, width) float64 array whose pointer is at ``base + offset``."""
    return carray(_f64_pointer(_load_i64(base + offset) + 8 * width * index), (width,))


@njit(cache=True)
def _scalar(base: int, offset: int, index: int) -> float:
    """Element ``index`` of the float64 array whose pointer is at ``base + offset``."""
    value: float = carray(_f64_pointer(_load_i64(base + offset) + 8 * index), (1,))[0]
    return value


def _offsets() -> dict[str, int]:
    names = {f"m_{n}": _layout.field_offset("mjModel", n) for n in _MODEL_FIELDS}
    names.update({f"d_{n}": _layout.field_offset("mjData", n) for n in _DATA_FIELDS})
    names["d_time"] = _layout.field_offset("mjData", "time")
    # Read at every call, not packed: a model's time step may change after it was loaded.
    names["m_timestep"] = _layout.field_offset("mjModel", "opt") + _layout.field_offset("mjOption", "timestep")
    names["m_nuser_actuator"] = _layout.field_offset("mjModel", "nuser_actuator")
    return names


def _verify_offsets() -> None:
    xml = """<mujoco><size nuser_actuator="5"/><worldbody><body><joint name="j" type="slide"/>
      <geom size=".1" mass="1"/></body></worldbody><actuator><general joint="j" dyntype="user"
      gaintype="user" biastype="user" actdim="3" user="1 2 3 4 5"/></actuator></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    data.time = 1.25
    model.opt.timestep = 3.75e-4
    _layout.verify(model, data, _MODEL_FIELDS, _DATA_FIELDS)
    found = ctypes.c_double.from_address(model._address + _offsets()["m_timestep"]).value
    if found != model.opt.timestep:
        raise RuntimeError(f"mjModel.opt.timestep: offset check failed for mujoco {mujoco.__version__}")
    # nuser_actuator (mjtSize, an int64) is a scalar: compare the value itself.
    offset = _layout.field_offset("mjModel", "nuser_actuator")
    if ctypes.c_int64.from_address(model._address + offset).value != model.nuser_actuator:
        raise RuntimeError(f"mjModel.nuser_actuator: offset check failed for mujoco {mujoco.__version__}")


@njit(cache=True)
def _user_row(m: int, m_user: int, m_nuser: int, i: int) -> Any:
    """Actuator ``i``'s user row (``nuser_actuator`` long; empty, never read, when the model has none)."""
    width = _load_i64(m + m_nuser)
    return carray(_f64_pointer(_load_i64(m + m_user) + 8 * width * i), (width,))


@njit(cache=True, inline="always")
def _reservoir_dyn(m: int, d: int, i: int, dyn: np.ndarray, m_dyn: int, m_gain: int, m_bias: int, m_actadr: int,
                   m_actnum: int, m_user: int, m_nuser: int, d_act: int, d_act_dot: int, d_velocity: int) -> None:
    """The reservoir actuator ``i``'s act_dot, from its members' act_dot evaluated before it in this pass."""
    adr = _load_i32(_load_i64(m + m_actadr) + 4 * i)
    address = adr + RESERVOIR_PRESSURE
    drawn = 0.0
    if _load_i64(m + m_nuser) >= USER_SIZE:
        for k in range(i):
            user = _user_row(m, m_user, m_nuser, k)
            if _is_member_compiled(_row(m, m_dyn, k, 10)[DYN_TAG], user, address):
                start = _load_i32(_load_i64(m + m_actadr) + 4 * k)
                num = _load_i32(_load_i64(m + m_actnum) + 4 * k)
                member_dot = carray(_f64_pointer(_load_i64(d + d_act_dot) + 8 * start), (num,))
                drawn += member_draw(_row(m, m_dyn, k, 10), _row(m, m_gain, k, 10), _row(m, m_bias, k, 10), user,
                                     _scalar(d, d_velocity, k), member_dot)
    delivered, p_dot = reservoir_rates(dyn, _scalar(d, d_act, address), drawn)
    act_dot = carray(_f64_pointer(_load_i64(d + d_act_dot) + 8 * adr), (RESERVOIR_SIZE,))
    act_dot[RESERVOIR_DELIVERED] = delivered
    act_dot[RESERVOIR_DRAWN] = drawn
    act_dot[RESERVOIR_PRESSURE] = p_dot


@cache
def _build_native(models: tuple[type[ValveModel], ...]) -> tuple[Any, Any, Any]:
    """Compile the three cfunc callbacks for ``models`` with the struct offsets baked in as constants.

    The closures capture only integers (the offsets), so numba's cache key is stable across
    processes and a new MuJoCo layout (different offsets) gets its own cache entry; the valve
    models reach ``act_dyn`` as a global (see :func:`_specialise`).
    """
    _verify_offsets()
    off = _offsets()
    m_dyn, m_gain, m_bias = off["m_actuator_dynprm"], off["m_actuator_gainprm"], off["m_actuator_biasprm"]
    m_actadr, m_actnum = off["m_actuator_actadr"], off["m_actuator_actnum"]
    m_user, m_nuser = off["m_actuator_user"], off["m_nuser_actuator"]
    d_act, d_act_dot, d_ctrl = off["d_act"], off["d_act_dot"], off["d_ctrl"]
    d_length, d_velocity, d_time = off["d_actuator_length"], off["d_actuator_velocity"], off["d_time"]
    m_timestep = off["m_timestep"]
    signature = types.float64(types.intp, types.intp, types.intc)

    def act_dyn(m: int, d: int, i: int) -> float:
        dyn = _row(m, m_dyn, i, 10)
        if dyn[DYN_TAG] == SUPPLY_TAG:
            _reservoir_dyn(m, d, i, dyn, m_dyn, m_gain, m_bias, m_actadr, m_actnum, m_user, m_nuser, d_act, d_act_dot,
                           d_velocity)
            return 0.0
        if dyn[DYN_TAG] != PNEUMATIC_TAG:
            return 0.0
        adr = _load_i32(_load_i64(m + m_actadr) + 4 * i)
        num = _load_i32(_load_i64(m + m_actnum) + 4 * i)
        act = carray(_f64_pointer(_load_i64(d + d_act) + 8 * adr), (num,))
        act_dot = carray(_f64_pointer(_load_i64(d + d_act_dot) + 8 * adr), (num,))
        time = carray(_f64_pointer(d + d_time), (1,))[0]
        timestep = carray(_f64_pointer(m + m_timestep), (1,))[0]
        gain = _row(m, m_gain, i, 10)
        user = _user_row(m, m_user, m_nuser, i)
        supply_pressure = gain[GAIN_PS1]
        peer_pressure = peer_temperature = math.nan
        if user.shape[0] >= USER_SIZE and user[USER_TAG] == USER_LAYOUT:
            if user[USER_SUPPLY] == SUPPLY_MEMBER:
                supply_pressure = min(supply_pressure, _scalar(d, d_act, int(user[USER_SUPPLY_ACT])))
            if user[USER_SEAL] != SEAL_ACCUMULATOR and user[USER_LEAK] != LEAKAGE_OFF:
                peer = int(user[USER_SEAL_PEER])
                start = _load_i32(_load_i64(m + m_actadr) + 4 * peer)
                count = _load_i32(_load_i64(m + m_actnum) + 4 * peer)
                peer_pressure, peer_temperature = chamber_state(
                    _row(m, m_dyn, peer, 10), carray(_f64_pointer(_load_i64(d + d_act) + 8 * start), (count,)))
        _DERIVATIVES(dyn, gain, _row(m, m_bias, i, 10), act,
                     _scalar(d, d_length, i), _scalar(d, d_velocity, i),
                     _scalar(d, d_ctrl, i), time, timestep, act_dot, user, supply_pressure, peer_pressure,
                     peer_temperature)
        return 0.0

    @cfunc(signature, cache=True)
    def act_gain(m: int, d: int, i: int) -> float:
        dyn = _row(m, m_dyn, i, 10)
        if dyn[DYN_TAG] != PNEUMATIC_TAG:
            return 0.0
        return dyn[DYN_D1]  # type: ignore[no-any-return]

    @cfunc(signature, cache=True)
    def act_bias(m: int, d: int, i: int) -> float:
        dyn = _row(m, m_dyn, i, 10)
        if dyn[DYN_TAG] != PNEUMATIC_TAG:
            return 0.0
        bias = _row(m, m_bias, i, 10)
        velocity = _scalar(d, d_velocity, i)
        offset = actuator_bias(dyn, bias, velocity)
        user = _user_row(m, m_user, m_nuser, i)
        if user.shape[0] >= USER_SIZE and user[USER_FRICTION] != FRICTION_OFF:
            last = _load_i32(_load_i64(m + m_actadr) + 4 * i) + _load_i32(_load_i64(m + m_actnum) + 4 * i) - 1
            pressure = _scalar(d, d_act, last)  # p1: the actuator's last activation
            offset += friction_bias(bias, user, pressure, velocity)
        return offset

    # The reservoir's act_dyn reads its members' act_dot: MuJoCo evaluates act_dyn in actuator
    # order within a forward pass (checked on mujoco 4.0.1 and 4.1.0; the loader appends the
    # reservoirs after every pneumatic actuator; tests/actuator/test_supply.py).
    dyn_function = pytypes.FunctionType(act_dyn.__code__, {**act_dyn.__globals__,
                                                           "_DERIVATIVES": derivatives_kernel(models)},
                                        act_dyn.__name__, act_dyn.__defaults__, act_dyn.__closure__)
    dyn_function.__qualname__ = f"act_dyn_{hashlib.sha256(_models_key(models).encode()).hexdigest()[:16]}"
    return cfunc(signature, cache=True)(dyn_function), act_gain, act_bias


def _python_callbacks() -> tuple[Any, Any, Any]:
    """The same kernel as Python callables (slow; for debugging with pdb or prints)."""
    def act_dyn(m: Any, d: Any, i: int) -> float:
        tag = m.actuator_dynprm[i, DYN_TAG]
        adr, num = m.actuator_actadr[i], m.actuator_actnum[i]
        if tag == SUPPLY_TAG:
            drawn = reservoir_draw(m, d, i)
            rates = reservoir_rates(m.actuator_dynprm[i], float(d.act[adr + RESERVOIR_PRESSURE]), drawn)
            d.act_dot[adr + RESERVOIR_DELIVERED], d.act_dot[adr + RESERVOIR_PRESSURE] = rates
            d.act_dot[adr + RESERVOIR_DRAWN] = drawn
            return 0.0
        if tag != PNEUMATIC_TAG:
            return 0.0
        act_dot = np.zeros(num)
        user = m.actuator_user[i].copy()
        peer = None
        if (user.shape[0] >= USER_SIZE and user[USER_TAG] == USER_LAYOUT and user[USER_SEAL] != SEAL_ACCUMULATOR
                and user[USER_LEAK] != LEAKAGE_OFF):
            k = int(user[USER_SEAL_PEER])
            start, count = m.actuator_actadr[k], m.actuator_actnum[k]
            peer = chamber_state(m.actuator_dynprm[k], d.act[start:start + count].copy())
        actuator_derivatives(m.actuator_dynprm[i], m.actuator_gainprm[i], m.actuator_biasprm[i],
                             d.act[adr:adr + num].copy(), d.actuator_length[i],
                             d.actuator_velocity[i], d.ctrl[i], d.time, act_dot, m.opt.timestep, user,
                             float(member_supply_pressure(m.actuator_gainprm[i], user, d.act)), peer)
        d.act_dot[adr:adr + num] = act_dot
        return 0.0

    def act_gain(m: Any, d: Any, i: int) -> float:
        if m.actuator_dynprm[i, DYN_TAG] != PNEUMATIC_TAG:
            return 0.0
        return float(m.actuator_dynprm[i, DYN_D1])

    def act_bias(m: Any, d: Any, i: int) -> float:
        if m.actuator_dynprm[i, DYN_TAG] != PNEUMATIC_TAG:
            return 0.0
        offset = float(actuator_bias(m.actuator_dynprm[i], m.actuator_biasprm[i], d.actuator_velocity[i]))
        user = m.actuator_user[i].copy()
        if user.shape[0] >= USER_SIZE and user[USER_FRICTION] != FRICTION_OFF:
            pressure = float(d.act[m.actuator_actadr[i] + m.actuator_actnum[i] - 1])
            offset += float(friction_bias(m.actuator_biasprm[i], user, pressure, d.actuator_velocity[i]))
        return offset

    return act_dyn, act_gain, act_bias


def _set_callbacks(callbacks: tuple[Any, Any, Any] | None) -> None:
    dyn, gain, bias = callbacks if callbacks is not None else (None, None, None)
    mujoco.set_mjcb_act_dyn(dyn)
    mujoco.set_mjcb_act_gain(gain)
    mujoco.set_mjcb_act_bias(bias)


class CallbackDispatcher:
    """The process-global owner of MuJoCo's actuator callbacks.

    Simulators :meth:`acquire` it when they start and :meth:`release` it when they close; the
    callbacks are installed by the first user and removed by the last. Native and Python
    callbacks cannot be mixed in one process at one time. The native ``act_dyn`` serves the
    valve models defined when it was built; a user that comes after a new valve model was
    defined gets a kernel rebuilt for it.
    """

    _install = SharedInstall()
    _native: bool | None = None
    _models: tuple[type[ValveModel], ...] = ()
    _installed: list[tuple[Any, Any, Any]] = []  # every set installed since the first user: kept alive

    @classmethod
    def acquire(cls, native: bool = True) -> None:
        """Install the callbacks if this is the first user.

        Raises:
            ParameterError: if callbacks of the other kind, or of another library, are installed.
        """
        def install() -> None:
            if mujoco.get_mjcb_act_dyn() is not None:
                raise ParameterError(
                    "mjcb_act_dyn: another actuator callback is installed in this process; "
                    "pneumarm needs exclusive use of the user-actuator callbacks")
            cls._native = native
            cls._install_current()

        def join() -> None:
            if cls._native != native:
                raise ParameterError(
                    f"native = {native!r}: must match the callbacks already installed "
                    f"(native = {cls._native!r}) while another simulator is open")
            if native and cls._models != ValveModel.registered():
                cls._install_current()  # a valve model defined since: the new kernel serves the old ones too

        cls._install.acquire(install, join)

    @classmethod
    def _install_current(cls) -> None:
        models = ValveModel.registered()
        if cls._native:
            dyn, gain, bias = _build_native(models)
            callbacks: tuple[Any, Any, Any] = (dyn.ctypes, gain.ctypes, bias.ctypes)
        else:
            callbacks = _python_callbacks()
        _set_callbacks(callbacks)
        cls._installed.append(callbacks)
        cls._models = models

    @classmethod
    def release(cls) -> None:
        """Remove the callbacks when the last user releases them."""
        def uninstall() -> None:
            _set_callbacks(None)
            cls._installed.clear()
            cls._native = None
            cls._models = ()

        cls._install.release(uninstall)

    @classmethod
    def users(cls) -> int:
        return cls._install.users
