"""Isothermal compressible flow through a tube with Darcy friction (docs/physics.md, "Tubes").

Along a tube of length L and inner diameter d at the inlet gas temperature T, with the
acceleration term neglected (the line is long against its diameter and the Mach number small),

    p_in^2 - p_out^2 = f (L/d) R T (mdot/A)^2,    A = pi d^2 / 4,  Re = 4 mdot / (pi d mu)

with f = 64/Re (laminar, then it is compressible Poiseuille flow, p_in^2 - p_out^2 = a T mdot)
and f = 0.316 Re^-0.25 (Blasius, p_in^2 - p_out^2 = b T mdot^1.75); the two meet at Re ~ 1189,
where the law switches, continuously. :func:`tube_coefficients` gives a, b and the crossover.
"""

from __future__ import annotations

import math

from numba import njit

__all__ = ["CRITICAL_REYNOLDS", "tube_coefficients", "tube_mass_flow", "tube_pressure_drop"]

CRITICAL_REYNOLDS = (64.0 / 0.316) ** (4.0 / 3.0)
"""Reynolds number [-] where the laminar friction factor 64/Re meets Blasius' 0.316 Re^-0.25 (about
1189): the law switches there, continuously."""


def tube_coefficients(length: float, diameter: float, viscosity: float,
                      gas_constant: float) -> tuple[float, float, float]:
    """(a, b, crossover) of a tube's resistance p_in^2 - p_out^2 = f (L/d) R T (mdot/A)^2.

    Laminar (f = 64/Re): p_in^2 - p_out^2 = a T mdot, a = 256 mu L R / (pi d^4) [Pa^2 s/(kg K)];
    turbulent (Blasius, f = 0.316 Re^-0.25): = b T mdot^1.75, b = 0.316 (pi d mu/4)^0.25 16 L R /
    (pi^2 d^5); they meet at :data:`CRITICAL_REYNOLDS`, where (p_in^2 - p_out^2)/T = crossover =
    a mdot_x, mdot_x = Re_x pi d mu / 4 [kg/s].

    Args:
        length: L in [m].
        diameter: d in [m].
        viscosity: mu in [Pa s].
        gas_constant: R in [J/(kg K)].
    """
    laminar = 256.0 * viscosity * length * gas_constant / (math.pi * diameter ** 4)
    turbulent = 0.316 * (math.pi * diameter * viscosity / 4.0) ** 0.25 * 16.0 * length * gas_constant / (
        math.pi ** 2 * diameter ** 5)
    crossover = laminar * CRITICAL_REYNOLDS * math.pi * diameter * viscosity / 4.0
    return laminar, turbulent, crossover


@njit(cache=True)
def tube_mass_flow(p_a: float, p_b: float, t_a: float, t_b: float, laminar: float, turbulent: float,
                   crossover: float) -> float:
    """Mass flow from end a to end b of a tube in [kg/s] (negative: from b to a).

    Args:
        p_a, p_b: Pressures at the two ends in [Pa].
        t_a, t_b: Gas temperatures at the two ends in [K]; the inlet's holds along the tube.
        laminar: a of p_in^2 - p_out^2 = a T mdot [Pa^2 s/(kg K)].
        turbulent: b of p_in^2 - p_out^2 = b T mdot^1.75 [Pa^2 s^1.75/(kg^1.75 K)].
        crossover: (p_in^2 - p_out^2)/T [Pa^2/K] where the laws meet.
    """
    if p_a >= p_b:
        drop = (p_a - p_b) * (p_a + p_b) / t_a
        sign = 1.0
    else:
        drop = (p_b - p_a) * (p_a + p_b) / t_b
        sign = -1.0
    if drop <= crossover:
        return sign * drop / laminar
    flow: float = sign * (drop / turbulent) ** (4.0 / 7.0)
    return flow


@njit(cache=True)
def tube_pressure_drop(mass_flow: float, temperature: float, laminar: float, turbulent: float,
                       crossover: float) -> float:
    """p_in^2 - p_out^2 in [Pa^2] that drives ``mass_flow`` [kg/s] at inlet temperature ``temperature`` [K].

    The inverse of :func:`tube_mass_flow` (coefficients as there); negative for a negative flow.
    """
    flow = abs(mass_flow)
    drop = laminar * flow
    if drop > crossover:  # mdot^1.75 as mdot sqrt(mdot sqrt(mdot)): square roots are cheaper than a power
        drop = turbulent * flow * math.sqrt(flow * math.sqrt(flow))
    return (drop if mass_flow >= 0.0 else -drop) * temperature
