"""Parameters of the pneumatic actuators, as frozen dataclasses validated on construction.

One :class:`ActuatorParameters` per pneumatic joint, keyed by the MJCF joint name. Each model
folder keeps them in ``pneumatics.toml``; :func:`load_parameter_file` reads that file. Use
:func:`dataclasses.replace` for variants (``replace(p, supply_pressure=4e5)``): it re-validates.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from numba import njit

from pneumarm import _validate as v
from pneumarm.actuator import activation
from pneumarm.actuator.supply import Supply
from pneumarm.actuator.valves import DEFAULT_RATED_CYCLES, ValveModel, valve_model
from pneumarm.errors import ParameterError
from pneumarm.physics import pneumatics as phys

__all__ = [
    "ActuatorParameters",
    "CIRCUITS",
    "CascadeSettings",
    "Circuit",
    "Friction",
    "Iso6358Valve",
    "Leakage",
    "OrificeValve",
    "PRESSURE_TOLERANCE",
    "ParameterFile",
    "Supply",
    "Tube",
    "Valve",
    "ValveDynamics",
    "check_supplies",
    "load_parameter_file",
]


@njit(cache=True, inline="always")
def _on_off_orifice_flows(command: float, is_open: bool, valve: tuple[float, ...], supply_pressure: float,
                          supply_temperature: float, chamber_pressure: float, chamber_temperature: float,
                          exhaust_pressure: float, exhaust_temperature: float,
                          gas: tuple[float, float, float, float]) -> tuple[float, float]:
    """(fill, exhaust) of :class:`OrificeValve` in [kg/s]: the open port flows, the other is shut."""
    gamma, rc, kn, k = gas
    p1, t1 = chamber_pressure, chamber_temperature
    if is_open:
        ps, ts = supply_pressure, supply_temperature
        fill = phys.orifice_mass_flow_of(ps, ts, p1, t1, valve[0], valve[1], valve[2], gamma, rc, kn, k)
        return fill, 0.0
    p4, t4 = exhaust_pressure, exhaust_temperature
    exhaust = phys.orifice_mass_flow_of(p1, t1, p4, t4, valve[3], valve[4], valve[5], gamma, rc, kn, k)
    return 0.0, exhaust


def _discharge_items(name: str) -> tuple[v.Spec, v.Spec]:
    """The (Ca, Cb) element specs of a discharge pair: 0 < Ca <= 1, 0 <= Cb <= Ca (Cd stays >= 0)."""
    return (v.Spec(doc="Ca: discharge coefficient of a choked flow", label="Ca", low=0.0, high=1.0, low_open=True),
            v.Spec(doc="Cb: fall of Cd per unit p_down/p_up", label="Cb", low=0.0, high=v.Ref(f"{name}.0")))


@dataclass(frozen=True, kw_only=True)
class OrificeValve(ValveModel):
    """3-way on-off valve as two orifices (eq 4) with Cd = Ca - Cb (p_down/p_up).

    Attributes:
        fill_area: Supply-to-chamber orifice area Av1 in [m^2] (0: plugged).
        fill_discharge: (Ca1, Cb1) of the fill port [-].
        exhaust_area: Chamber-to-exhaust orifice area Av2 in [m^2] (0: plugged).
        exhaust_discharge: (Ca2, Cb2) of the exhaust port [-].
        rated_cycles: Rated life in cycles, one open + one close (two switches) [-]; default
            :data:`~pneumarm.actuator.valves.DEFAULT_RATED_CYCLES` (5e7, SMC SX3000 class).
    """

    kind: ClassVar[str] = "orifice"
    mass_flows = staticmethod(_on_off_orifice_flows)

    # A zero area is a plugged port (e.g. a blocked valve in a test rig).
    fill_area: float = field(metadata=v.spec(
        "m^2", "supply -> chamber orifice area Av1 (0: plugged)", label="fill area Av1", low=0.0))
    fill_discharge: tuple[float, float] = field(metadata=v.spec(
        "-", "(Ca1, Cb1) of the fill port: Cd = Ca - Cb p_down/p_up", items=_discharge_items("fill_discharge")))
    exhaust_area: float = field(metadata=v.spec(
        "m^2", "chamber -> exhaust orifice area Av2 (0: plugged)", label="exhaust area Av2", low=0.0))
    exhaust_discharge: tuple[float, float] = field(metadata=v.spec(
        "-", "(Ca2, Cb2) of the exhaust port: Cd = Ca - Cb p_down/p_up", items=_discharge_items("exhaust_discharge")))

    rated_cycles: float = field(default=DEFAULT_RATED_CYCLES, metadata=v.spec(
        "-", "rated life in cycles (one open + one close); sets valve_life_h", label="rated cycles",
        low=0.0, low_open=True))

    def __post_init__(self) -> None:
        v.check_declared(self, "OrificeValve")

    def pack(self) -> tuple[float, ...]:
        return (self.fill_area, *self.fill_discharge, self.exhaust_area, *self.exhaust_discharge)

    def _port(self, port: str) -> tuple[float, tuple[float, float]]:
        return (self.fill_area, self.fill_discharge) if port == "fill" else (self.exhaust_area, self.exhaust_discharge)

    def port_size(self, port: str) -> float:
        return self._port(port)[0]

    def describe_port(self, port: str) -> str:
        return f"{port}_area = {self.port_size(port):g} m^2"

    def choked_flow_constant(self, port: str, gamma: float, gas_constant: float) -> float:
        area, discharge = self._port(port)
        return float(area * discharge[0] * phys.flow_constant(gamma, gas_constant))

    def root_slope(self, port: str, gamma: float) -> float:
        # N(1 - eps) ~ sqrt((gamma - 1)/gamma eps)/k_n, and Cd falls from Ca (choked, the r -> 0
        # bound) to Ca - Cb at r = 1.
        ca, cb = self._port(port)[1]
        flow = math.sqrt((gamma - 1.0) / gamma) / phys.flow_normaliser(gamma, phys.critical_pressure_ratio(gamma))
        return flow * (ca - cb) / ca

    def critical_ratio(self, port: str, gamma: float) -> float:
        return float(phys.critical_pressure_ratio(gamma))


@njit(cache=True, inline="always")
def _on_off_iso6358_flows(command: float, is_open: bool, valve: tuple[float, ...], supply_pressure: float,
                          supply_temperature: float, chamber_pressure: float, chamber_temperature: float,
                          exhaust_pressure: float, exhaust_temperature: float,
                          gas: tuple[float, float, float, float]) -> tuple[float, float]:
    """(fill, exhaust) of :class:`Iso6358Valve` in [kg/s]: the open path flows, the other is shut."""
    p1, t1 = chamber_pressure, chamber_temperature
    if is_open:
        return phys.iso6358_mass_flow(supply_pressure, supply_temperature, p1, t1, valve[0], valve[1]), 0.0
    return 0.0, phys.iso6358_mass_flow(p1, t1, exhaust_pressure, exhaust_temperature, valve[2], valve[3])


@dataclass(frozen=True, kw_only=True)
class Iso6358Valve(ValveModel):
    """3-way on-off valve described by ISO 6358 datasheet values for each flow path.

    Attributes:
        fill_conductance: Sonic conductance C of supply -> chamber in [m^3/(s Pa)].
        fill_critical_ratio: Critical pressure ratio b of supply -> chamber in [0, 1) [-].
        exhaust_conductance: Sonic conductance of chamber -> exhaust in [m^3/(s Pa)].
        exhaust_critical_ratio: Critical pressure ratio of chamber -> exhaust [-].
        rated_cycles: Rated life in cycles, one open + one close (two switches) [-]; default
            :data:`~pneumarm.actuator.valves.DEFAULT_RATED_CYCLES` (5e7, SMC SX3000 class).
    """

    kind: ClassVar[str] = "iso6358"
    mass_flows = staticmethod(_on_off_iso6358_flows)

    fill_conductance: float = field(metadata=v.spec(
        "m^3/(s Pa)", "sonic conductance C of supply -> chamber", low=0.0))
    fill_critical_ratio: float = field(metadata=v.spec(
        "-", "critical pressure ratio b of supply -> chamber", low=0.0, high=1.0, high_open=True))
    exhaust_conductance: float = field(metadata=v.spec(
        "m^3/(s Pa)", "sonic conductance C of chamber -> exhaust", low=0.0))
    exhaust_critical_ratio: float = field(metadata=v.spec(
        "-", "critical pressure ratio b of chamber -> exhaust", low=0.0, high=1.0, high_open=True))

    rated_cycles: float = field(default=DEFAULT_RATED_CYCLES, metadata=v.spec(
        "-", "rated life in cycles (one open + one close); sets valve_life_h", label="rated cycles",
        low=0.0, low_open=True))

    def __post_init__(self) -> None:
        v.check_declared(self, "Iso6358Valve")

    def pack(self) -> tuple[float, ...]:
        return (self.fill_conductance, self.fill_critical_ratio, self.exhaust_conductance,
                self.exhaust_critical_ratio)

    def _port(self, port: str) -> tuple[float, float]:
        return ((self.fill_conductance, self.fill_critical_ratio) if port == "fill"
                else (self.exhaust_conductance, self.exhaust_critical_ratio))

    def port_size(self, port: str) -> float:
        return self._port(port)[0]

    def describe_port(self, port: str) -> str:
        return f"{port}_conductance = {self.port_size(port):g} m^3/(s Pa)"

    def choked_flow_constant(self, port: str, gamma: float, gas_constant: float) -> float:
        return self.port_size(port) * phys.STANDARD_DENSITY * math.sqrt(phys.STANDARD_TEMPERATURE)

    def root_slope(self, port: str, gamma: float) -> float:
        # sqrt(1 - x^2) ~ sqrt(2 eps/(1 - b)) near r = 1.
        return math.sqrt(2.0 / (1.0 - self._port(port)[1]))

    def critical_ratio(self, port: str, gamma: float) -> float:
        return self._port(port)[1]


Valve = ValveModel
"""Any valve model (:mod:`pneumarm.actuator.valves`); the package ships :class:`OrificeValve` and
:class:`Iso6358Valve`."""
THERMAL_MODELS = ("polytropic", "energy")
PWM_SAMPLINGS = ("latched", "natural")
PWM_EDGES = ("step", "exact")
FRICTION_LAWS = ("tanh", "stribeck")

PRESSURE_TOLERANCE = 0.10
"""Allowed excursion of a chamber pressure beyond [p_atm, p_supply], as a fraction of
p_supply - p_atm [-]. Compressing a chamber while its valve feeds it (or expanding it while it
exhausts) moves the pressure past the port's pressure until the reverse flow catches up; on the
shipped models and motions this reaches 2.0 % of the span (the gripper opening in
``coordinated``; docs/physics.md, "Health checks")."""

MAX_GAUGE_PRESSURE = 1.6e6
"""Highest supply pressure above atmosphere pneumarm accepts [Pa]: 16 bar gauge. ISO 15552
cylinders are specified for 10 bar gauge, high-pressure series for 16 bar (docs/physics.md,
"Plausible supply pressures")."""


LEAKAGE_LAWS = ("laminar", "orifice")


@dataclass(frozen=True, kw_only=True)
class Leakage:
    """Leakage of chamber 1 past the piston seal (into chamber 2) and to atmosphere (docs/physics.md, "Leakage").

    Both paths follow one law. "laminar": a seal gap of Poiseuille flow, isothermal,
    mdot = C (p_up^2 - p_down^2) / (R T_up), with the conductance C = w h^3 / (24 mu L) in
    [m^3/(s Pa)]; "orifice": eq 4 with the effective area Cd*A in [m^2] (Cd = 1 on the area given).
    Zero on both paths (the default) is no leakage and today's model, bit for bit.

    Attributes:
        law: "laminar" or "orifice".
        seal: Conductance [m^3/(s Pa)] or effective area [m^2] of chamber 1 -> chamber 2.
        atmosphere: Conductance [m^3/(s Pa)] or effective area [m^2] of chamber 1 -> atmosphere.
    """

    law: str = field(default="laminar", metadata=v.spec(
        "-", "flow law of both leaks: laminar gap or orifice", choices=LEAKAGE_LAWS))
    seal: float = field(default=0.0, metadata=v.spec(
        "m^3/(s Pa) | m^2", "chamber 1 -> chamber 2 across the piston seal: laminar conductance or orifice Cd*A",
        label="seal leak", low=0.0))
    atmosphere: float = field(default=0.0, metadata=v.spec(
        "m^3/(s Pa) | m^2", "chamber 1 -> atmosphere: laminar conductance or orifice Cd*A",
        label="vent leak", low=0.0))

    def __post_init__(self) -> None:
        v.check_declared(self, "Leakage")

    @property
    def active(self) -> bool:
        """True if any path leaks."""
        return self.seal > 0.0 or self.atmosphere > 0.0


TRAVEL_LAWS = ("linear", "lag")


@dataclass(frozen=True, kw_only=True)
class ValveDynamics:
    """The valve's spool in motion: dead times, travel and closed-port leakage (docs/physics.md, "Valve dynamics").

    A change of the valve's command moves the spool only once the command has held for the dead
    time of its direction (a shorter pulse passes no air); the spool then travels by ``law``:
    "linear", a constant-speed stroke (a full stroke takes the travel time; a reversal
    mid-travel turns back from where it is), or "lag", a first-order lag whose time constant is
    the travel time. At an opening x the valve passes x times its open flows plus (1 - x) times
    its exhausting ones (exact for the shipped valve models, whose flows are proportional to the
    port size), and a closed port passes ``closed_leakage`` times its open flow. Every field at
    zero (the default) is the instant valve of the paper, bit for bit.

    Attributes:
        opening_dead_time: Dead time before the spool moves towards the fill position [s].
        closing_dead_time: Dead time before it moves towards the exhaust position [s].
        opening_time: Travel time of the opening stroke [s] (lag: its time constant).
        closing_time: Travel time of the closing stroke [s] (lag: its time constant).
        law: "linear" or "lag".
        closed_leakage: Share of its full size a closed port keeps open, in [0, 1) [-].
    """

    opening_dead_time: float = field(default=0.0, metadata=v.spec(
        "s", "dead time before the spool moves to the fill position", label="opening dead time",
        low=0.0, high=1.0))
    closing_dead_time: float = field(default=0.0, metadata=v.spec(
        "s", "dead time before the spool moves to the exhaust position", label="closing dead time",
        low=0.0, high=1.0))
    opening_time: float = field(default=0.0, metadata=v.spec(
        "s", "travel time of the opening stroke (lag: its time constant)", label="opening travel time",
        low=0.0, high=1.0))
    closing_time: float = field(default=0.0, metadata=v.spec(
        "s", "travel time of the closing stroke (lag: its time constant)", label="closing travel time",
        low=0.0, high=1.0))
    law: str = field(default="linear", metadata=v.spec(
        "-", "travel law: linear (constant-speed stroke) or lag (first order)", choices=TRAVEL_LAWS))
    closed_leakage: float = field(default=0.0, metadata=v.spec(
        "-", "share of its full size a closed valve port keeps open", label="closed-port leakage",
        low=0.0, high=1.0, high_open=True))

    def __post_init__(self) -> None:
        v.check_declared(self, "ValveDynamics")

    @property
    def active(self) -> bool:
        """True if the valve is not the instant, tight valve of the paper."""
        return (self.opening_dead_time > 0.0 or self.closing_dead_time > 0.0 or self.opening_time > 0.0
                or self.closing_time > 0.0 or self.closed_leakage > 0.0)


@dataclass(frozen=True, kw_only=True)
class Tube:
    """The line between chamber 1's valve and chamber 1 (docs/physics.md, "Tubes").

    Its volume pi d^2 L / 4 is lumped with chamber 1 (the line's own pressure settles in tens of
    microseconds); its resistance, isothermal compressible pipe flow with Darcy friction (64/Re
    laminar, Blasius turbulent), acts in series with the valve's ports; its transport delay
    L / c, c = sqrt(gamma R T_s), adds to the valve's opening and closing dead times. A length of
    0 (the default) is no tube and today's model, bit for bit.

    Attributes:
        length: Length L of the line in [m] (0: no tube).
        inner_diameter: Inner diameter d in [m].
        viscosity: Dynamic viscosity mu of the gas in [Pa s] (air at 293 K: 1.81e-5).
    """

    length: float = field(default=0.0, metadata=v.spec(
        "m", "length of the line from the valve to chamber 1 (0: no tube)", label="tube length", low=0.0,
        high=20.0))
    inner_diameter: float = field(default=4e-3, metadata=v.spec(
        "m", "inner diameter of the line", label="tube inner diameter", low=0.0, high=0.1, low_open=True))
    viscosity: float = field(default=1.81e-5, metadata=v.spec(
        "Pa s", "dynamic viscosity of the gas in the line (air at 293 K: 1.81e-5)", label="gas viscosity",
        low=0.0, high=1e-3, low_open=True))

    def __post_init__(self) -> None:
        v.check_declared(self, "Tube")

    @property
    def active(self) -> bool:
        """True if there is a line (length > 0)."""
        return self.length > 0.0

    @property
    def volume(self) -> float:
        """The line's volume pi d^2 L / 4 in [m^3]."""
        return math.pi * self.inner_diameter ** 2 * self.length / 4.0

    def delay(self, heat_capacity_ratio: float, gas_constant: float, temperature: float) -> float:
        """Transport delay L / c in [s], c = sqrt(gamma R T) the speed of sound at ``temperature`` [K]."""
        return self.length / math.sqrt(heat_capacity_ratio * gas_constant * temperature)


@dataclass(frozen=True, kw_only=True)
class Friction:
    """Friction beyond the constant Coulomb/stiction pair (docs/physics.md, "Friction that varies").

    The friction opposing a sliding motion at velocity v is

        F(v) = s [Fc + k1 (p1 - p_atm) + k2 (p2 - p_atm) + (Fs - Fc) exp(-(|v|/v_s)^delta)] + s b |v|

    with Fc, Fs, v_s the actuator's ``coulomb_friction``, ``stiction_friction`` and
    ``stiction_velocity`` and s = ``scale``. At rest MuJoCo's joint frictionloss holds up to s Fs
    (the break-away stays at the nominal pressure-free level; the pressure term acts while sliding,
    faded in as tanh(v/v_s)). The defaults (law "tanh", the rest neutral) are today's model, bit for bit.

    Attributes:
        law: "tanh" (today: Fs - (Fs - Fc) tanh(|v|/v_s), nothing else) or "stribeck" (the law above).
        stribeck_exponent: delta of the Stribeck drop [-] (2: Gaussian, 1: exponential).
        viscous: b in [N s/m] or [N m s/rad].
        pressure_coefficient: k1, growth of the sliding friction with chamber-1 gauge pressure in [N/Pa] or [N m/Pa].
        regulated_pressure_coefficient: k2, the same for chamber 2 in [N/Pa] or [N m/Pa].
        scale: s, one factor on every friction force of the joint (Fs, Fc, b, k1, k2), the per-run
            variation a Monte Carlo draws (``--random <joint>.friction.scale=0.7:1.3``) [-].
    """

    law: str = field(default="tanh", metadata=v.spec(
        "-", "tanh (the constant pair) or stribeck (Stribeck drop, viscous, pressure-dependent)",
        choices=FRICTION_LAWS))
    stribeck_exponent: float = field(default=2.0, metadata=v.spec(
        "-", "delta of the Stribeck drop exp(-(v/v_s)^delta)", label="Stribeck exponent", low=0.5, high=4.0))
    viscous: float = field(default=0.0, metadata=v.spec(
        "{F} s/{q}", "viscous friction coefficient b", label="viscous b", low=0.0))
    pressure_coefficient: float = field(default=0.0, metadata=v.spec(
        "{F}/Pa", "growth of the sliding friction per chamber-1 gauge pressure k1", label="k_p1", low=0.0))
    regulated_pressure_coefficient: float = field(default=0.0, metadata=v.spec(
        "{F}/Pa", "growth of the sliding friction per chamber-2 gauge pressure k2", label="k_p2", low=0.0))
    scale: float = field(default=1.0, metadata=v.spec(
        "-", "factor on every friction force of the joint (per-run variation)", label="friction scale",
        low=0.0, high=10.0))

    def __post_init__(self) -> None:
        v.check_declared(self, "Friction")
        if self.law == "tanh" and (self.viscous or self.pressure_coefficient or self.regulated_pressure_coefficient):
            raise ParameterError(f"Friction.law = 'tanh': viscous, pressure_coefficient and "
                                 f"regulated_pressure_coefficient must be 0 (they act with law = 'stribeck'); "
                                 f"given {self.viscous!r}, {self.pressure_coefficient!r}, "
                                 f"{self.regulated_pressure_coefficient!r}")

    @property
    def varying(self) -> bool:
        """True if the kernel evaluates the Stribeck law (law "stribeck")."""
        return self.law == "stribeck"


CIRCUITS = ("paper", "two_3way", "closed_center_53", "four_22", "proportional_53")
"""The valve circuits of a joint (docs/physics.md, "Valve circuits")."""
RESTS_CLOSED = ("closed_center_53", "four_22", "proportional_53")
"""Circuits whose valves close every port of a chamber while their PWM is off (a closed centre)."""
TIED_CIRCUITS = ("closed_center_53", "proportional_53")
"""Circuits with one spool on both chambers: chamber 2's command is the negative of chamber 1's."""
SPOOL_DYNAMICS_CIRCUITS = ("paper", "two_3way", "closed_center_53", "four_22")
"""Circuits whose valves' dead times and travel are modelled: 3-way valves (a 2-position spool
that exhausts at rest), the closed-centre 5/3 (a spring-centred 3-position spool per chamber
port) and ``four_22`` (each chamber's fill and vent valve pair as one such 3-position element:
the vent valve opens only once the fill valve has closed, docs/physics.md "Valve dynamics").
``proportional_53`` (its own spool lag) is not."""


@dataclass(frozen=True, kw_only=True)
class Circuit:
    """The valves of a joint and, beyond the paper's circuit, its chamber 2 (docs/physics.md, "Valve circuits").

    ``paper`` (the default, today's model bit for bit): a 3-way valve on chamber 1, chamber 2 held
    at ``regulated_pressure``. Every other circuit gives chamber 2 its own pressure state:
    ``two_3way`` (a 3-way valve per chamber, Shen & Goldfarb 2006), ``closed_center_53`` (one
    5/3 closed-centre valve: chamber 1 to supply and chamber 2 to exhaust, all closed, or the
    reverse), ``four_22`` (a fill and a vent 2/2 valve per chamber, Hodgson et al.) and
    ``proportional_53`` (a servo spool whose opening follows the command, Richer & Hurmuzlu 2000).

    Attributes:
        kind: One of :data:`CIRCUITS`.
        dead_volume: Chamber-2 volume at its reference position in [m^3] (0: chamber 1's dead volume).
        reference_position: Joint position where chamber 2 holds only its dead volume, in [m] or
            [rad] (None: the end of the joint's range opposite chamber 1's reference position).
        initial_pressure: Chamber-2 pressure at reset in [Pa] (None: ``regulated_pressure``).
        valve: Chamber 2's valve (its port law; None: the same as chamber 1's).
        spool_bandwidth: Bandwidth f_b of the proportional spool's first-order lag in [Hz]
            (``proportional_53`` only).
        overlap: Fraction of the spool stroke around the centre that passes no air [-]
            (``proportional_53`` only).
        leakage: Fraction of the full opening that stays open on every path at the centre [-]
            (``proportional_53`` only).
    """

    kind: str = field(default="paper", metadata=v.spec(
        "-", "valve circuit of the joint (paper: chamber 2 regulated)", choices=CIRCUITS))
    dead_volume: float = field(default=0.0, metadata=v.spec(
        "m^3", "chamber-2 volume at its reference position (0: chamber 1's dead volume)",
        label="chamber-2 dead volume", low=0.0))
    reference_position: float | None = field(default=None, metadata=v.spec(
        "{q}", "joint position where chamber 2 holds only its dead volume (None: the range's far end)"))
    initial_pressure: float | None = field(default=None, metadata=v.spec(
        "Pa", "chamber-2 pressure at reset (None: regulated_pressure)", low=0.0, low_open=True))
    valve: ValveModel | None = None
    spool_bandwidth: float = field(default=100.0, metadata=v.spec(
        "Hz", "bandwidth of the proportional spool's first-order lag", label="spool bandwidth f_b",
        low=0.0, low_open=True))
    overlap: float = field(default=0.0, metadata=v.spec(
        "-", "fraction of the spool stroke that passes no air", label="spool overlap", low=0.0, high=1.0,
        high_open=True))
    leakage: float = field(default=0.0, metadata=v.spec(
        "-", "fraction of the full opening open on every path at the centre", label="spool leakage",
        low=0.0, high=1.0, high_open=True))

    def __post_init__(self) -> None:
        v.check_declared(self, "Circuit")
        if self.valve is not None and not isinstance(self.valve, ValveModel):
            raise ParameterError(f"Circuit.valve = {self.valve!r}: must be a valve model or None")
        if self.kind != "proportional_53" and (self.overlap or self.leakage):
            raise ParameterError(f"Circuit.kind = {self.kind!r}: overlap and leakage must be 0 (they belong to "
                                 f"proportional_53); given {self.overlap!r}, {self.leakage!r}")

    @property
    def two_pressures(self) -> bool:
        """True if chamber 2 has its own pressure state (every circuit but the paper's)."""
        return self.kind != "paper"

    @property
    def rest_closed(self) -> bool:
        """True if the valves close the chamber while their PWM is off (else they exhaust it)."""
        return self.kind in RESTS_CLOSED

    @property
    def tied(self) -> bool:
        """True if one spool serves both chambers (chamber 2's command is -u1)."""
        return self.kind in TIED_CIRCUITS

    @property
    def proportional(self) -> bool:
        """True for the servo spool (a spool-position state)."""
        return self.kind == "proportional_53"


@dataclass(frozen=True, kw_only=True)
class ActuatorParameters:
    """One pneumatic joint in the paper's topology (Fig 1).

    Chamber 1 is PWM-controlled through a 3-way on-off valve (open: supply, closed: exhaust);
    chamber 2 is held at ``regulated_pressure`` by an accumulator. Cylinders and rotary vane
    actuators share this model through the displacement per unit joint travel: with D in
    [m^3/m] forces are in [N], with D in [m^3/rad] torques are in [N m].

    Attributes:
        joint: MJCF joint name (and actuator name) this actuator drives.
        controlled_displacement: Chamber-1 volume per unit travel D1 in [m^3/m] or [m^3/rad].
        regulated_displacement: Chamber-2 volume per unit travel D2 in [m^3/m] or [m^3/rad];
            chamber 2 opposes chamber 1.
        dead_volume: Chamber-1 volume at ``reference_position`` in [m^3].
        reference_position: Joint position at which chamber 1 holds only its dead volume,
            in [m] or [rad] (the retracted end of travel).
        supply_pressure: Valve supply ps1 in [Pa] (absolute), above atmospheric_pressure by at
            most 1.6 MPa (16 bar gauge, :data:`MAX_GAUGE_PRESSURE`).
        regulated_pressure: Chamber-2 pressure ps2 in [Pa] (absolute), in
            [atmospheric_pressure, supply_pressure] (a regulator reduces the supply).
        atmospheric_pressure: Exhaust pressure p4 in [Pa] (absolute).
        supply_temperature: Supply and ambient temperature in [K].
        polytropic_exponent: n of the chamber process, 1 (isothermal) to 1.67 [-].
        heat_capacity_ratio: gamma of the gas, used by the valve flow [-].
        gas_constant: Specific gas constant R in [J/(kg K)].
        thermal_model: "polytropic" (eq 3) or "energy" (first-law balance, temperature state).
        wall_heat_conductance: Wall-to-gas heat conductance h*A in [W/K] ("energy" model only).
        pwm_period: PWM carrier period T_c in [s].
        pwm_sampling: How the modulator reads the duty: "latched" (the paper, Fig 2: the duty
            is read once at the start of each carrier period, the valve is open for
            duty * T_c and then exhausts) or "natural" (the carrier is compared with the
            controller's running duty at every physics step, so a duty that changes inside
            a period moves the valve edges within it).
        pwm_edges: Where the valve edges fall: "step" (the valve state at a physics step's
            start holds for the step, so the duty's resolution is timestep / pwm_period) or
            "exact" (a step with an edge inside takes the flows weighted by its open fraction;
            Euler, implicit and implicitfast only, docs/physics.md "Exact PWM edges").
        coulomb_friction: Sliding friction Fc in [N] or [N m].
        stiction_friction: Break-away friction Fs >= Fc in [N] or [N m].
        stiction_velocity: Speed below which the stiction excess Fs - Fc fades in [m/s] or [rad/s].
        valve: The valve model (a :class:`pneumarm.actuator.valves.ValveModel`: OrificeValve, Iso6358Valve or
            one defined elsewhere).
        leakage: Seal and vent leakage of chamber 1 (:class:`Leakage`; default none).
        friction: The friction law beyond the constant pair (:class:`Friction`; default today's).
        valve_dynamics: The valve's dead times, travel and closed-port leakage
            (:class:`ValveDynamics`; default the instant valve).
        circuit: The joint's valve circuit (:class:`Circuit`; default the paper's).
        tube: The line between the valve and chamber 1 (:class:`Tube`; default none).
        supply: Name of the shared supply (``[supplies.<name>]``, :class:`~pneumarm.actuator.supply.Supply`)
            whose reservoir feeds the valve through the joint's own regulator at ``supply_pressure``;
            "" (the default): a fixed supply at ``supply_pressure``.
    """

    joint: str = field(metadata=v.spec(doc="MJCF joint name", settable=False))
    controlled_displacement: float = field(metadata=v.spec(
        "m^3/{q}", "chamber-1 volume per unit joint travel D1", low=0.0, low_open=True))
    regulated_displacement: float = field(metadata=v.spec(
        "m^3/{q}", "chamber-2 volume per unit joint travel D2 (opposes chamber 1)", low=0.0))
    dead_volume: float = field(metadata=v.spec(
        "m^3", "chamber-1 volume at reference_position", label="dead volume V0", low=0.0, low_open=True))
    reference_position: float = field(metadata=v.spec(
        "{q}", "joint position where chamber 1 holds only its dead volume"))
    supply_pressure: float = field(metadata=v.spec(
        "Pa", "valve supply ps1 (absolute)", label="supply pressure ps1", low=v.Ref("atmospheric_pressure"),
        low_open=True,
        high=v.Ref("atmospheric_pressure", MAX_GAUGE_PRESSURE),
        note="16 bar gauge at most, the highest rating of standard pneumatic components; docs/physics.md"))
    regulated_pressure: float = field(metadata=v.spec(
        "Pa", "chamber-2 pressure ps2 (absolute)", label="regulated pressure ps2", low=v.Ref("atmospheric_pressure"),
        high=v.Ref("supply_pressure"), note="a regulator fed by the supply holds it"))
    atmospheric_pressure: float = field(default=101.3e3, metadata=v.spec(
        "Pa", "exhaust pressure p4 (absolute)", low=0.0, low_open=True))
    supply_temperature: float = field(default=293.15, metadata=v.spec(
        "K", "supply and ambient temperature", low=0.0, low_open=True))
    polytropic_exponent: float = field(default=1.4, metadata=v.spec(
        "-", "n of the chamber process (1: isothermal)", low=1.0, high=1.67))
    heat_capacity_ratio: float = field(default=1.4, metadata=v.spec(
        "-", "gamma of the gas, used by the valve flow", low=1.0, high=1.67, low_open=True))
    gas_constant: float = field(default=287.05, metadata=v.spec(
        "J/(kg K)", "specific gas constant R", low=0.0, low_open=True))
    thermal_model: str = field(default="polytropic", metadata=v.spec(
        "-", "chamber law: polytropic (eq 3) or energy (first-law balance)", choices=THERMAL_MODELS))
    wall_heat_conductance: float = field(default=0.0, metadata=v.spec(
        "W/K", "wall-to-gas heat conductance h*A (energy model only)", low=0.0))
    pwm_period: float = field(default=0.020, metadata=v.spec(
        "s", "PWM carrier period T_c", label="PWM period T_c", low=0.0, low_open=True))
    pwm_sampling: str = field(default="latched", metadata=v.spec(
        "-", "duty read once per carrier period (latched, the paper) or at every step (natural)",
        choices=PWM_SAMPLINGS))
    pwm_edges: str = field(default="step", metadata=v.spec(
        "-", "valve edges at physics steps (step) or at their exact time inside a step (exact)",
        choices=PWM_EDGES))
    coulomb_friction: float = field(default=0.0, metadata=v.spec(
        "{F}", "sliding friction Fc", label="Coulomb friction Fc", low=0.0))
    stiction_friction: float = field(default=0.0, metadata=v.spec(
        "{F}", "break-away friction Fs", label="stiction Fs", low=v.Ref("coulomb_friction")))
    stiction_velocity: float = field(default=1e-4, metadata=v.spec(
        "{q}/s", "speed below which the stiction excess Fs - Fc fades", low=0.0, low_open=True))
    valve: Valve
    leakage: Leakage = field(default_factory=Leakage)
    friction: Friction = field(default_factory=Friction)
    valve_dynamics: ValveDynamics = field(default_factory=ValveDynamics)
    circuit: Circuit = field(default_factory=Circuit)
    tube: Tube = field(default_factory=Tube)
    supply: str = field(default="", metadata=v.spec(
        "-", "shared supply feeding the valve ([supplies.<name>]; empty: a fixed supply at supply_pressure)"))

    def __post_init__(self) -> None:
        owner = f"ActuatorParameters[{self.joint}]"
        if not isinstance(self.joint, str) or not self.joint:
            raise ParameterError(f"ActuatorParameters.joint = {self.joint!r}: must be a joint name")
        v.check_declared(self, owner)
        if not isinstance(self.valve, ValveModel):
            models = ", ".join(m.__qualname__ for m in ValveModel.registered())
            raise ParameterError(f"{owner}.valve = {self.valve!r}: must be a valve model ({models}; "
                                 "pneumarm.actuator.valves.ValveModel)")
        if not isinstance(self.leakage, Leakage):
            raise ParameterError(f"{owner}.leakage = {self.leakage!r}: must be a Leakage")
        if not isinstance(self.friction, Friction):
            raise ParameterError(f"{owner}.friction = {self.friction!r}: must be a Friction")
        if not isinstance(self.valve_dynamics, ValveDynamics):
            raise ParameterError(f"{owner}.valve_dynamics = {self.valve_dynamics!r}: must be a ValveDynamics")
        if not isinstance(self.circuit, Circuit):
            raise ParameterError(f"{owner}.circuit = {self.circuit!r}: must be a Circuit")
        if not isinstance(self.tube, Tube):
            raise ParameterError(f"{owner}.tube = {self.tube!r}: must be a Tube")
        if self.tube.active:
            if self.circuit.two_pressures:
                raise ParameterError(f"{owner}.tube.length = {self.tube.length!r} m: must be 0 with circuit "
                                     f"{self.circuit.kind!r}; tubes are modelled on the paper's 3-way valve")
            try:
                _ = self.spool_dynamics  # the delayed dead times must stay in range
            except ParameterError as error:
                raise ParameterError(f"{owner}.tube.length = {self.tube.length!r} m: its transport delay "
                                     f"{self.tube_delay:.3g} s added to the valve's dead times: {error}") from None
        if self.circuit.two_pressures:
            if self.valve_dynamics.active and self.circuit.kind not in SPOOL_DYNAMICS_CIRCUITS:
                raise ParameterError(f"{owner}.valve_dynamics: must be the instant valve (all zero) with circuit "
                                     f"{self.circuit.kind!r}; valve dynamics are modelled on 3-way valves, "
                                     "the closed-centre 5/3 spool and 2/2 valve pairs "
                                     f"({', '.join(SPOOL_DYNAMICS_CIRCUITS)})")
            # It reads chamber 2 as an accumulator at ps2 (chamber 1's friction does not see p2).
            if self.friction.regulated_pressure_coefficient > 0.0:
                raise ParameterError(f"{owner}.friction.regulated_pressure_coefficient = "
                                     f"{self.friction.regulated_pressure_coefficient!r}: must be 0 with circuit "
                                     f"{self.circuit.kind!r} (it reads the regulated pressure)")
            if self.circuit.initial_pressure is not None and not (
                    0.5 * self.atmospheric_pressure <= self.circuit.initial_pressure <= 2.0 * self.supply_pressure):
                raise ParameterError(f"{owner}.circuit.initial_pressure = {self.circuit.initial_pressure!r} Pa: "
                                     f"must be in [{0.5 * self.atmospheric_pressure:g}, "
                                     f"{2.0 * self.supply_pressure:g}] Pa")

    @property
    def activation_size(self) -> int:
        """Number of MuJoCo activation elements (actdim) this actuator needs (:mod:`pneumarm.actuator.activation`)."""
        return activation.activation_size(self.thermal_model, self.leakage.active, self.spool_dynamics.active,
                                          self.circuit.proportional)

    @property
    def tube_delay(self) -> float:
        """The tube's transport delay L / sqrt(gamma R T_s) in [s] (0: no tube)."""
        if not self.tube.active:
            return 0.0
        return self.tube.delay(self.heat_capacity_ratio, self.gas_constant, self.supply_temperature)

    @property
    def spool_dynamics(self) -> ValveDynamics:
        """The valve dynamics the chamber sees: ``valve_dynamics`` with the tube's delay on both dead times.

        Without a tube it is ``valve_dynamics`` itself; with one, the spool block exists even for
        an instant valve (dead times L/c, no travel; docs/physics.md, "Tubes").
        """
        if not self.tube.active:
            return self.valve_dynamics
        delay = self.tube_delay
        dynamics = self.valve_dynamics
        return dataclasses.replace(dynamics, opening_dead_time=dynamics.opening_dead_time + delay,
                                   closing_dead_time=dynamics.closing_dead_time + delay)

    @property
    def lumped_dead_volume(self) -> float:
        """Chamber 1's dead volume with the tube's volume lumped in, V0 + pi d^2 L / 4, in [m^3]."""
        if not self.tube.active:
            return self.dead_volume
        return self.dead_volume + self.tube.volume

    @property
    def chamber2_valve(self) -> Valve:
        """Chamber 2's valve: the circuit's, else chamber 1's."""
        return self.circuit.valve if self.circuit.valve is not None else self.valve

    @property
    def chamber2_initial_pressure(self) -> float:
        """Chamber-2 pressure at reset in [Pa] (two-pressure circuits)."""
        initial = self.circuit.initial_pressure
        return self.regulated_pressure if initial is None else initial

    def chamber1(self) -> ActuatorParameters:
        """What chamber 1's actuator packs: with two pressures, no regulated chamber (D2 = 0)."""
        if not self.circuit.two_pressures:
            return self
        return dataclasses.replace(self, regulated_displacement=0.0)

    def chamber2(self, reference_position: float) -> ActuatorParameters:
        """Chamber 2 of a two-pressure circuit as an actuator of its own (on the opposite gear).

        Args:
            reference_position: Joint position where chamber 2 holds only its dead volume, in
                [m] or [rad] (the circuit's, or the range end the loader resolves).

        It has chamber 2's displacement, dead volume and valve, no regulated chamber, no friction
        (the joint's friction acts once, through chamber 1's actuator) and no vent leak; a seal
        leak (``leakage.seal`` > 0) gives it the same seal law and size, so it receives what
        chamber 1's seal passes (the loader couples the two actuators, docs/physics.md, "Leakage").
        """
        circuit = self.circuit
        if self.regulated_displacement <= 0.0:
            raise ParameterError(f"ActuatorParameters[{self.joint}].regulated_displacement = "
                                 f"{self.regulated_displacement!r}: must be > 0 with circuit {circuit.kind!r} "
                                 "(chamber 2 is a chamber of its own)")
        return dataclasses.replace(
            self, joint=self.joint + activation.CHAMBER2_SUFFIX, controlled_displacement=self.regulated_displacement,
            regulated_displacement=0.0, dead_volume=circuit.dead_volume or self.dead_volume,
            reference_position=reference_position, valve=self.chamber2_valve, coulomb_friction=0.0,
            stiction_friction=0.0, leakage=Leakage(law=self.leakage.law, seal=self.leakage.seal),
            friction=Friction())

    def chamber_volume(self, position: Any, gear: float = 1.0) -> Any:
        """Chamber-1 volume V1 = V0 + D1 gear (q - q_ref) in [m^3] (the one definition of the gear convention).

        V0 is :attr:`lumped_dead_volume`: the dead volume plus a tube's volume.

        Args:
            position: Joint position q in [m] or [rad]; scalar or array.
            gear: The actuator's gear (+1 or -1; -1: chamber 1 grows as q falls, the gripper).

        The native kernel evaluates the same law as ``chamber_volume(gear q, gear q_ref, ...)``
        with gear q_ref packed at load time (``bridge.DYN_LREF``).
        """
        return phys.chamber_volume(gear * position, gear * self.reference_position, self.controlled_displacement,
                                   self.lumped_dead_volume)

    def holding_force_offset(self) -> float:
        """F0 = D1 p4 + D2 (ps2 - p4): the chamber-1 force that balances chamber 2, in [N]."""
        return -self.piston_force(0.0)

    def piston_force(self, pressure: float) -> float:
        """Net force (torque) along the actuator, eq 5, at chamber-1 pressure ``pressure`` [Pa], in [N] or [N m].

        Chamber 2 holds the regulated pressure; friction is not included.
        """
        return float(phys.piston_force(pressure, self.regulated_pressure, self.atmospheric_pressure,
                                       self.controlled_displacement, self.regulated_displacement))


@dataclass(frozen=True, kw_only=True)
class CascadeSettings:
    """Per-joint settings of the paper's PWM cascade (section 4), as a model ships them.

    Attributes:
        natural_frequency: omega_n of the outer loop in [rad/s].
        damping_ratio: zeta of the outer loop [-].
        integral_gain: k_i of the inner PI pressure loop in [1/s].
        pwm_band: h, the PI output that saturates the duty, in [Pa].
        friction_feedforward_scale: alpha of eq 18 [-].
        friction_feedforward_threshold: delta of eq 18 in [m] or [rad].
        filter_cutoff: f_s of the velocity and pressure filters in [Hz].
    """

    natural_frequency: float = field(default=15.0, metadata=v.spec(
        "rad/s", "omega_n of the outer position loop", label="omega_n", low=0.0, low_open=True))
    damping_ratio: float = field(default=1.0, metadata=v.spec(
        "-", "zeta of the outer position loop", label="zeta", low=0.0, low_open=True))
    integral_gain: float = field(default=6.0, metadata=v.spec(
        "1/s", "k_i of the inner PI pressure loop", label="k_i", low=0.0))
    pwm_band: float = field(default=34473.8, metadata=v.spec(
        "Pa", "h, the PI output that saturates the duty", label="PWM band h", low=0.0, low_open=True))
    friction_feedforward_scale: float = field(default=1.0, metadata=v.spec(
        "-", "alpha of the friction feedforward (eq 18)", label="friction feedforward alpha", low=0.0))
    friction_feedforward_threshold: float = field(default=2.5e-4, metadata=v.spec(
        "{q}", "delta of the friction feedforward (eq 18)", label="friction feedforward delta", low=0.0))
    filter_cutoff: float = field(default=40.0, metadata=v.spec(
        "Hz", "f_s of the velocity and pressure filters", label="filter cut-off f_s", low=0.0, low_open=True))

    def __post_init__(self) -> None:
        v.check_declared(self, "CascadeSettings")


@dataclass(frozen=True)
class ParameterFile:
    """Contents of a model's ``pneumatics.toml``: actuators and controller settings by joint, supplies by name."""

    path: Path
    actuators: dict[str, ActuatorParameters] = field(default_factory=dict)
    cascades: dict[str, CascadeSettings] = field(default_factory=dict)
    supplies: dict[str, Supply] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)


def _build(cls: Any, table: dict[str, Any], where: str) -> Any:
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(table) - names)
    if unknown:
        raise ParameterError(f"{where}: unknown key(s) {unknown}; allowed: {sorted(names)}")
    try:
        return cls(**table)
    except TypeError as error:  # missing required fields
        raise ParameterError(f"{where}: {error}") from None


def _valve(table: dict[str, Any], where: str) -> Valve:
    table = dict(table)
    model = table.pop("model", None)
    try:
        cls = valve_model(str(model)) if isinstance(model, str) else None
    except ParameterError:
        cls = None
    if cls is None:
        names = ", ".join(repr(m.kind) for m in ValveModel.registered())
        raise ParameterError(f"{where}.model = {model!r}: must be one of {names}")
    return _build(cls, table, where)  # type: ignore[no-any-return]


def load_parameter_file(path: str | Path, document: dict[str, Any] | None = None) -> ParameterFile:
    """Read a model's ``pneumatics.toml`` (schema 1) into validated dataclasses.

    Args:
        path: The file (named in every error).
        document: Its contents already read (a variant's merged over its base's,
            :func:`pneumarm.model.folder.model_document`); None: read ``path``.

    Raises:
        ParameterError: naming the file, the table and the field of any invalid entry.
    """
    path = Path(path)
    if document is None:
        with path.open("rb") as stream:
            document = tomllib.load(stream)
    if document.get("schema") != 1:
        raise ParameterError(f"{path}: schema = {document.get('schema')!r}: must be 1")
    actuators: dict[str, ActuatorParameters] = {}
    for joint, table in document.get("actuators", {}).items():
        where = f"{path}: [actuators.{joint}]"
        table = dict(table)
        if "valve" not in table:
            raise ParameterError(f"{where}: missing [actuators.{joint}.valve] table")
        valve = _valve(table.pop("valve"), f"{where}.valve")
        for name, cls in (("leakage", Leakage), ("friction", Friction), ("valve_dynamics", ValveDynamics),
                          ("circuit", Circuit), ("tube", Tube)):
            if name in table:
                if not isinstance(table[name], dict):
                    raise ParameterError(f"{where}.{name} = {table[name]!r}: must be a "
                                         f"[actuators.{joint}.{name}] table")
                entries = dict(table[name])
                if name == "circuit" and "valve" in entries:
                    if not isinstance(entries["valve"], dict):
                        raise ParameterError(f"{where}.circuit.valve = {entries['valve']!r}: must be a "
                                             f"[actuators.{joint}.circuit.valve] table")
                    entries["valve"] = _valve(entries["valve"], f"{where}.circuit.valve")
                table[name] = _build(cls, entries, f"{where}.{name}")
        actuators[joint] = _build(ActuatorParameters, {**table, "joint": joint, "valve": valve}, where)
    cascades = {joint: _build(CascadeSettings, dict(table), f"{path}: [controllers.{joint}]")
                for joint, table in document.get("controllers", {}).items()}
    unknown_cascades = sorted(set(cascades) - set(actuators))
    if unknown_cascades:
        raise ParameterError(f"{path}: [controllers] names joints without actuators: {unknown_cascades}")
    supplies: dict[str, Supply] = {}
    for name, table in document.get("supplies", {}).items():
        if not isinstance(table, dict):
            raise ParameterError(f"{path}: supplies.{name} = {table!r}: must be a [supplies.{name}] table")
        supplies[name] = _build(Supply, dict(table), f"{path}: [supplies.{name}]")
    check_supplies(actuators, supplies, str(path))
    extra = {k: val for k, val in document.items() if k not in ("schema", "actuators", "controllers", "supplies")}
    return ParameterFile(path=path, actuators=actuators, cascades=cascades, supplies=supplies, extra=extra)


def check_supplies(actuators: dict[str, ActuatorParameters], supplies: dict[str, Supply], where: str) -> None:
    """Refuse a joint naming an undeclared supply, or a supply its members cannot share.

    A member's ``supply_pressure`` is its own regulator's set point downstream of the reservoir, so
    it must not exceed the reservoir's set point; the reservoir is isothermal at the members'
    ``supply_temperature`` with their ``gas_constant``, so those must agree.

    Raises:
        ParameterError: naming the joint, the supply and the values.
    """
    for joint, params in actuators.items():
        if not params.supply:
            continue
        if params.supply not in supplies:
            raise ParameterError(f"{where}: [actuators.{joint}] supply = {params.supply!r}: must be one of "
                                 f"{sorted(supplies)} (a [supplies.<name>] table) or \"\" (a fixed supply)")
        supply = supplies[params.supply]
        if params.supply_pressure > supply.set_pressure:
            raise ParameterError(
                f"{where}: [actuators.{joint}] supply_pressure = {params.supply_pressure:g} Pa: must be <= "
                f"set_pressure = {supply.set_pressure:g} Pa of its supply {params.supply!r} (the joint's "
                "regulator can only reduce the reservoir's pressure)")
    for name in supplies:
        members = [p for p in actuators.values() if p.supply == name]
        for key in ("supply_temperature", "gas_constant"):
            values = {getattr(p, key) for p in members}
            if len(values) > 1:
                listed = ", ".join(f"{p.joint}: {getattr(p, key):g}" for p in members)
                raise ParameterError(f"{where}: [supplies.{name}]: its members' {key} differ ({listed}); the "
                                     "reservoir holds one gas at one temperature")
