"""Gain design from the paper's simplified model (eqs 10-17) and holding duties.

The simplified model linearises the valve flow around the operating pressure p1_bar (eq 14) and
the motion around the command position (eqs 10-12):

    tau dp1/dt + p1 = k_a A_v - k_b dx/dt,  tau = k3/k1, k_a = k2/k1, k_b = k4/k1

with distinct values for filling (valve open, A_v = Av1) and exhausting (A_v = -Av2). The
outer loop places the error poles at omega_n, zeta: k_x = omega_n^2, k_v = 2 zeta omega_n
(eq 17 as corrected).
"""

from __future__ import annotations

from dataclasses import dataclass

from pneumarm import _validate as v
from pneumarm.actuator.parameters import ActuatorParameters
from pneumarm.errors import ParameterError
from pneumarm.physics import pneumatics as phys

__all__ = ["CARRIER_PHASE_BUDGET", "CARRIER_SERIES", "SimplifiedModel", "hold_duty", "operating_pressure",
           "outer_loop_gains", "pressure_loop_gain", "simplified_model", "suggested_carrier_period",
           "suggested_integral_gain", "valve_flows"]


def outer_loop_gains(natural_frequency: float, damping_ratio: float) -> tuple[float, float]:
    """(k_x [1/s^2], k_v [1/s]) giving e'' + k_v e' + k_x e = 0 the poles (omega_n, zeta)."""
    v.positive("outer_loop_gains", "natural_frequency", natural_frequency)
    v.positive("outer_loop_gains", "damping_ratio", damping_ratio)
    return natural_frequency ** 2, 2.0 * damping_ratio * natural_frequency


def operating_pressure(params: ActuatorParameters, mean_friction: float = 0.0,
                       external_force: float = 0.0) -> float:
    """Chamber-1 pressure that balances chamber 2 at rest (eq 14) [Pa].

    p1_bar = [D2 p2 + (D1 - D2) p4 + F_d + F_ext] / D1 with ``mean_friction`` F_d [N] and an
    ``external_force`` [N] (e.g. gravity) that chamber 1 must also carry: the root of eq 5's
    force F(p1) = D1 p1 + F(0) (:meth:`ActuatorParameters.piston_force`) at F_d + F_ext.
    """
    return (mean_friction + external_force - params.piston_force(0.0)) / params.controlled_displacement


def pressure_loop_gain(params: ActuatorParameters, position: float, pwm_band: float,
                       external_force: float = 0.0, gear: float = 1.0) -> float:
    """Loop gain of the PWM pressure loop at a joint position (eq 16 with duty = 1/2 + e_p/(2h)) [1/s].

    g = n R T1 / V1 (mdot_fill - mdot_exhaust) / (2 h): the rate at which a pressure error e_p
    closes through the duty, with both flows at the holding pressure (eq 14, ``external_force``
    [N] carried by chamber 1), T1 on the polytrope from (p4, Ts) and
    V1 = V0 + D1 gear (q - q_ref). 1/g is the closed inner loop's time constant.

    Args:
        params: The actuator.
        position: Joint position q in [m] or [rad].
        pwm_band: h in [Pa].
        external_force: Static load on chamber 1 in [N] or [N m].
        gear: Actuator gear (+1 or -1).
    """
    p1 = operating_pressure(params, external_force=external_force)
    t1 = phys.polytropic_temperature(p1, params.atmospheric_pressure, params.supply_temperature,
                                     params.polytropic_exponent)
    volume = params.chamber_volume(position, gear)
    fill, exhaust = valve_flows(params, p1, t1)
    return float(params.polytropic_exponent * params.gas_constant * t1 / volume * (fill - exhaust) / (2.0 * pwm_band))


def suggested_integral_gain(loop_gain: float) -> float:
    """k_i [1/s]: the PI zero at a quarter of the inner-loop gain (the paper's 6 1/s on extend)."""
    return 0.25 * loop_gain


CARRIER_PHASE_BUDGET = 0.12
"""Phase [rad] the latched modulator's mean delay may cost at the inner-loop crossover (7 deg)."""

CARRIER_SERIES = (1e-3, 2e-3, 5e-3, 10e-3, 20e-3, 50e-3, 100e-3)
"""Carrier periods a design picks from [s] (1-2-5 series, whole milliseconds)."""


def suggested_carrier_period(loop_gain: float) -> float:
    """T_c [s] for a latched PWM whose sample-and-hold delay the pressure loop tolerates.

    A latched modulator reads the duty once per carrier period, so the valve acts on it T_c / 2
    late on average: a phase lag of g T_c / 2 [rad] at the inner-loop crossover g [1/s]
    (:func:`pressure_loop_gain`). T_c is the longest period of :data:`CARRIER_SERIES` keeping
    that lag within :data:`CARRIER_PHASE_BUDGET`: T_c <= 0.24 / g. The budget is the one
    measured on the five-DOF arm (docs/physics.md, "Carrier period of the arm").

    Args:
        loop_gain: Inner-loop gain g in [1/s].

    Raises:
        ParameterError: if no period of the series is short enough.
    """
    v.positive("suggested_carrier_period", "loop_gain", loop_gain)
    bound = 2.0 * CARRIER_PHASE_BUDGET / loop_gain
    fitting = [t for t in CARRIER_SERIES if t <= bound * (1.0 + 1e-9)]
    if not fitting:
        raise ParameterError(f"suggested_carrier_period.loop_gain = {loop_gain!r} 1/s: needs a carrier shorter "
                             f"than {CARRIER_SERIES[0]:g} s; allowed: loop_gain <= "
                             f"{2.0 * CARRIER_PHASE_BUDGET / CARRIER_SERIES[0]:g} 1/s")
    return fitting[-1]


def valve_flows(params: ActuatorParameters, pressure: float, temperature: float | None = None
                ) -> tuple[float, float]:
    """Mass flow into chamber 1 at ``pressure`` [Pa] with the valve open and closed, in [kg/s].

    Open: the valve model's fill flow at command 1; closed: minus its exhaust flow at command 0
    (:mod:`pneumarm.actuator.valves`). The second value is negative (exhausting) for pressures above
    atmosphere; ``temperature`` is the chamber's in [K] (default: the supply's).
    """
    t1 = params.supply_temperature if temperature is None else temperature
    ts, p4 = params.supply_temperature, params.atmospheric_pressure
    gas = (params.heat_capacity_ratio, params.gas_constant)
    valve = params.valve
    fill, _ = valve.flows(1.0, True, params.supply_pressure, ts, pressure, t1, p4, ts, *gas)
    _, exhaust = valve.flows(0.0, False, params.supply_pressure, ts, pressure, t1, p4, ts, *gas)
    return fill, -exhaust


def hold_duty(params: ActuatorParameters, pressure: float) -> float:
    """PWM duty whose mean mass flow is zero at ``pressure`` [Pa] with the piston at rest [-].

    duty * mdot_fill + (1 - duty) * mdot_exhaust = 0.

    Raises:
        ParameterError: if ``pressure`` is not strictly between atmosphere and supply.
    """
    p4, ps1 = params.atmospheric_pressure, params.supply_pressure
    if not p4 < pressure < ps1:
        raise ParameterError(f"hold_duty.pressure = {pressure!r} Pa: must be in ({p4:g}, {ps1:g})")
    fill, out = valve_flows(params, pressure)
    return -out / (fill - out)


@dataclass(frozen=True)
class SimplifiedModel:
    """Eq 10-12 at one operating point; ``*_fill`` for A_v = Av1, ``*_exhaust`` for A_v = -Av2.

    Attributes:
        pressure: Operating pressure p1_bar in [Pa].
        volume: Chamber-1 volume V1_bar in [m^3].
        k1_fill, k1_exhaust: -d(mdot)/d(p1) in [kg/(s Pa)].
        k2_fill, k2_exhaust: d(mdot)/d(A_v) in [kg/(s m^2)].
        k3: V1_bar/(n R T) in [kg/Pa].
        k4: p1_bar D1/(R T) in [kg/m].
        tau_fill, tau_exhaust: Pressure time constants k3/k1 in [s].
        ka_fill, ka_exhaust: k2/k1 in [Pa/m^2].
        kb_fill, kb_exhaust: k4/k1 in [Pa s/m].
    """

    pressure: float
    volume: float
    k1_fill: float
    k1_exhaust: float
    k2_fill: float
    k2_exhaust: float
    k3: float
    k4: float

    @property
    def tau_fill(self) -> float:
        return self.k3 / self.k1_fill

    @property
    def tau_exhaust(self) -> float:
        return self.k3 / self.k1_exhaust

    @property
    def ka_fill(self) -> float:
        return self.k2_fill / self.k1_fill

    @property
    def ka_exhaust(self) -> float:
        return self.k2_exhaust / self.k1_exhaust

    @property
    def kb_fill(self) -> float:
        return self.k4 / self.k1_fill

    @property
    def kb_exhaust(self) -> float:
        return self.k4 / self.k1_exhaust


def simplified_model(params: ActuatorParameters, position: float, pressure: float | None = None, *,
                     gear: float = 1.0) -> SimplifiedModel:
    """Linearise eqs 3-4 at ``position`` [m or rad] and ``pressure`` [Pa] (default: eq 14).

    ``gear`` is the actuator's gear (+1 or -1, the gripper's): V1 = V0 + D1 gear (q - q_ref).

    k1 comes from a central difference of the valve flow (relative step 1e-6), k2 from the flow
    being proportional to the valve size (:meth:`pneumarm.actuator.valves.ValveModel.port_size`: the orifice
    area, or the sonic conductance of an ISO 6358 valve).
    """
    p = operating_pressure(params) if pressure is None else float(pressure)
    volume = float(params.chamber_volume(position, gear))
    if volume <= 0.0:
        raise ParameterError(f"simplified_model.position = {position!r}: chamber-1 volume must be > 0")
    step = 1e-6 * p
    fill_hi, exhaust_hi = valve_flows(params, p + step)
    fill_lo, exhaust_lo = valve_flows(params, p - step)
    fill, exhaust = valve_flows(params, p)
    k1_fill = -(fill_hi - fill_lo) / (2.0 * step)
    k1_exhaust = -(exhaust_hi - exhaust_lo) / (2.0 * step)
    size_fill, size_exhaust = params.valve.port_size("fill"), params.valve.port_size("exhaust")
    # mdot = -k1 p1 + k2 A_v at the operating point, with A_v = +size_fill or -size_exhaust.
    if size_fill <= 0.0 or size_exhaust <= 0.0:
        raise ParameterError("simplified_model: the valve has a plugged port; k2 is undefined")
    k2_fill = (fill + k1_fill * p) / size_fill
    k2_exhaust = (exhaust + k1_exhaust * p) / (-size_exhaust)
    rt = params.gas_constant * params.supply_temperature
    return SimplifiedModel(pressure=p, volume=volume, k1_fill=k1_fill, k1_exhaust=k1_exhaust,
                           k2_fill=k2_fill, k2_exhaust=k2_exhaust,
                           k3=volume / (params.polytropic_exponent * rt),
                           k4=p * params.controlled_displacement / rt)
