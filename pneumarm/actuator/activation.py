"""The layout of a pneumatic actuator's MuJoCo activation: the one definition of its slots.

A pneumatic actuator keeps its chamber state in its ``data.act`` slice (``actdim`` elements)::

    polytropic (eq 3):    [m_net (kg), m_supply (kg), p1 (Pa)]                 actdim 3
    energy balance:       [m_net (kg), m_supply (kg), T1 (K), p1 (Pa)]         actdim 4

m_net is the net mass into chamber 1, m_supply the mass drawn from the supplies (air use),
T1 the chamber temperature and p1 the chamber pressure, always last. The kernel
(:mod:`pneumarm.actuator.bridge`), the model loader (:mod:`pneumarm.model.loader`), the simulator's reset and
:attr:`pneumarm.actuator.parameters.ActuatorParameters.activation_size` all read these constants.
"""

from __future__ import annotations

__all__ = ["NET_MASS", "SUPPLY_MASS", "TEMPERATURE", "activation_size", "pressure_slot"]

NET_MASS = 0
"""Slot of the net mass into chamber 1 [kg]."""
SUPPLY_MASS = 1
"""Slot of the mass drawn from the supplies since reset [kg]."""
TEMPERATURE = 2
"""Slot of the chamber-1 temperature T1 [K] (energy-balance thermal model only)."""

_SIZES = {"polytropic": 3, "energy": 4}


def activation_size(thermal_model: str) -> int:
    """``actdim`` of an actuator with ``thermal_model`` ("polytropic" or "energy")."""
    return _SIZES[thermal_model]


def pressure_slot(thermal_model: str) -> int:
    """Slot of the chamber-1 pressure p1 [Pa]: the last one."""
    return activation_size(thermal_model) - 1
