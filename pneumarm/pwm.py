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

__all__ = ["count_valve_switches", "valve_is_open"]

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
def count_valve_switches(start_time: float, timestep: float, steps: int, duty: float,
                         period: float, previous_open: bool) -> tuple[int, bool]:
    """Valve switchings during ``steps`` physics steps of ``timestep`` [s] from ``start_time`` [s].

    Returns the number of open/close transitions (counting one against ``previous_open``, the
    state in the step before ``start_time``) and the state in the last step.
    """
    switches = 0
    state = previous_open
    for k in range(steps):
        now = valve_is_open(start_time + k * timestep, duty, period)
        if now != state:
            switches += 1
            state = now
    return switches, state


def mean_duty(times: np.ndarray, duty: float, period: float) -> float:
    """Fraction of the sample ``times`` [s] at which the valve is open (for tests and plots)."""
    return float(np.mean([valve_is_open(float(t), duty, period) for t in times]))
