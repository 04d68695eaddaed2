"""A shared supply: a named reservoir, fed by a flow-limited regulator, that a group of valves draws from.

A joint joins a supply with ``supply = "<name>"`` in its ``[actuators.<joint>]`` table; the supply
is declared once as ``[supplies.<name>]`` in ``pneumatics.toml`` (docs/physics.md, "A shared
supply")::

    V/(R T) dp_r/dt = q_reg(p_r) - m_dot_drawn
    q_reg = q_max clip((p_set - p_r) / band, 0, 1)

The reservoir is isothermal at T (the members' supply temperature): its pressure is its mass
times R T / V, so the mass balance is linear and exact. Each member's valve sees
min(ps1, p_r): the joint's own ``supply_pressure`` ps1 is the set point of its own ideal
pressure regulator downstream of the reservoir (it passes the reservoir's pressure once that
falls below ps1). A member draws its air meter (``SUPPLY_MASS``: the valve's fill flow plus
chamber 2's accumulator exchange) less the part of the accumulator exchange that is negative,
which a relieving regulator vents to atmosphere (:func:`pneumarm.actuator.bridge.member_draw`).
A joint whose circuit gives chamber 2 a pressure of its own has no accumulator: both chamber
actuators are members, each drawing its valve's fill.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from numba import njit

from pneumarm import _validate as v

__all__ = ["Supply", "regulator_flow", "reservoir_pressure_rate", "supply_rate"]


@dataclass(frozen=True, kw_only=True)
class Supply:
    """A reservoir and the regulator (compressor or supply line) that refills it.

    Attributes:
        volume: Reservoir volume V, receiver plus supply manifold, in [m^3].
        set_pressure: Regulator set point p_set (absolute) in [Pa]: the reservoir's pressure at
            rest and at reset; every member's ``supply_pressure`` must be <= it.
        flow_limit: Largest regulator flow q_max in [kg/s] (the compressor's or supply line's
            delivery; 1 kg/s of air is about 50 000 standard litres per minute).
        band: Proportional band of the regulator in [Pa]: the flow is q_max once p_r is ``band``
            below p_set, and falls linearly to 0 at p_set.
    """

    volume: float = field(metadata=v.spec(
        "m^3", "reservoir volume V (receiver plus manifold)", label="reservoir volume V", low=0.0, low_open=True))
    set_pressure: float = field(metadata=v.spec(
        "Pa", "regulator set point p_set (absolute)", label="set point p_set", low=0.0, low_open=True,
        note="every member's supply_pressure must be <= it"))
    flow_limit: float = field(metadata=v.spec(
        "kg/s", "largest regulator (compressor, supply line) flow q_max", label="flow limit q_max",
        low=0.0, low_open=True))
    band: float = field(default=2.0e4, metadata=v.spec(
        "Pa", "proportional band of the regulator (full flow this far below p_set)", label="regulator band",
        low=0.0, low_open=True))

    def __post_init__(self) -> None:
        v.check_declared(self, "Supply")

    def time_constant(self, gas_constant: float, temperature: float) -> float:
        """Tau = V band / (R T q_max) of the regulator refilling the reservoir, in [s]."""
        return self.volume * self.band / (gas_constant * temperature * self.flow_limit)


@njit(cache=True)
def regulator_flow(pressure: float, set_pressure: float, flow_limit: float, band: float) -> float:
    """q_reg = q_max clip((p_set - p_r) / band, 0, 1) in [kg/s] at reservoir pressure ``pressure`` [Pa]."""
    opening = (set_pressure - pressure) / band
    return flow_limit * min(max(opening, 0.0), 1.0)


@njit(cache=True)
def reservoir_pressure_rate(delivered: float, drawn: float, volume: float, gas_constant: float,
                            temperature: float) -> float:
    """dp_r/dt = R T (q_reg - drawn) / V in [Pa/s] of an isothermal reservoir ([kg/s], [m^3], [J/(kg K)], [K])."""
    rate: float = gas_constant * temperature * (delivered - drawn) / volume
    return rate


@njit(cache=True)
def supply_rate(pressure: float, drawn: float, volume: float, set_pressure: float, flow_limit: float,
                band: float, gas_constant: float, temperature: float) -> tuple[float, float]:
    """(d m_delivered/dt [kg/s], dp_r/dt [Pa/s]) at reservoir pressure ``pressure`` [Pa], members drawing ``drawn``."""
    # RK4 stages may probe a pressure outside the physical range: the law is linear, no guard needed.
    delivered = regulator_flow(pressure, set_pressure, flow_limit, band)
    return delivered, reservoir_pressure_rate(delivered, drawn, volume, gas_constant, temperature)

