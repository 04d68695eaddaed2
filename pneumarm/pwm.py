"""Pulse-width modulation of a 3-way on-off valve (Fig 2).

The valve is open (chamber 1 to supply) for ``duty * period`` at the start of each carrier
period and exhausting for the rest: a comparator against a sawtooth carrier, evaluated at the
simulation time, so pulse edges fall on physics steps and the average duty over one period
equals the command to within one step.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["count_valve_switches", "valve_is_open", "valve_states"]

_PHASE_GUARD = 1e-9
"""Fraction of a period added to the phase so that times accumulated as k*dt that land a few ulp
short of a period boundary still count as the start of the new period."""


@njit(cache=True)
def valve_is_open(time: float, duty: float, period: float) -> bool:
    """Valve state at ``time`` [s] for a PWM ``duty`` in [0, 1] and carrier ``period`` [s].

    Open while the carrier phase (fraction of the period elapsed) is below the duty; duty <= 0
    keeps the valve exhausting, duty >= 1 keeps it open.
    """
    phase = time / period + _PHASE_GUARD
    return phase - math.floor(phase) < duty


@njit(cache=True)
def count_valve_switches(start_time: float, timestep: float, steps: int, duty: np.ndarray,
                         period: np.ndarray, state: np.ndarray, switches: np.ndarray) -> None:
    """Count the valve switchings of each valve during ``steps`` physics steps.

    Args:
        start_time: Time of the first step in [s].
        timestep: Physics step in [s].
        steps: Number of steps.
        duty: PWM duty of each valve [-].
        period: Carrier period of each valve in [s].
        state: Each valve's state in the step before ``start_time``; updated to the last step.
        switches: Running switch counts; incremented.
    """
    for j in range(duty.shape[0]):
        for k in range(steps):
            now = valve_is_open(start_time + k * timestep, duty[j], period[j])
            if now != state[j]:
                switches[j] += 1
                state[j] = now


@njit(cache=True)
def valve_states(time: float, duty: np.ndarray, period: np.ndarray, out: np.ndarray) -> None:
    """Write each valve's state (1 open, 0 exhausting) at ``time`` [s] into ``out``."""
    for j in range(duty.shape[0]):
        out[j] = 1.0 if valve_is_open(time, duty[j], period[j]) else 0.0
