"""The conventional on-off controller the paper compares against (Fig 6).

The 3-way valve connects chamber 1 to supply when the switching function
s = e - t_v v (e = x_d - x, t_v the velocity lead) exceeds +band, and to exhaust when it falls
below -band; inside the dead band it keeps its last state (a 3-way valve has no closed centre).
The defaults (t_v = 0, band = 0: valve open while e > 0) are the conventional relay of
docs/physics.md. A relay drives the valve directly: run it with ``pwm_sampling = "natural"``,
which passes its 0/1 duty straight to the valve; the latched modulator would hold each relay
decision until the next carrier start.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from pneumarm import _validate as v
from pneumarm.control.protocol import MODE_FORCE, MODE_VENT, Measurement, Plant, Reference
from pneumarm.simulation.native_loop import NativeKernel

__all__ = ["OnOffController"]


@njit(cache=True)
def _relay(x_d: np.ndarray, mode: np.ndarray, x: np.ndarray, vel: np.ndarray, gear: np.ndarray,
           lead: float, band: float, state: np.ndarray, duty: np.ndarray) -> None:
    for j in range(x.shape[0]):
        if mode[j] == MODE_VENT:
            state[j] = 0.0
        elif mode[j] == MODE_FORCE:
            state[j] = 1.0
        else:
            s = gear[j] * (x_d[j] - x[j] - lead * vel[j])
            if s > band:
                state[j] = 1.0
            elif s < -band:
                state[j] = 0.0
        duty[j] = state[j]


class OnOffController:
    """Bang-bang valve switching on sign(e - t_v v) with a dead band."""

    name = "on_off"

    def __init__(self, *, velocity_lead: float = 0.0, dead_band: float = 0.0) -> None:
        """Create the controller.

        Args:
            velocity_lead: t_v in [s] (0: no velocity lead, the paper's conventional scheme).
            dead_band: Half-width of the switching dead band (hysteresis) in [m] or [rad].
        """
        self.velocity_lead = v.non_negative("OnOffController", "velocity_lead", velocity_lead)
        self.dead_band = v.non_negative("OnOffController", "dead_band", dead_band)

    def reset(self, plant: Plant, measurement: Measurement, reference: Reference, hold_preset: bool) -> None:
        self.gear = np.asarray(plant.gears, dtype=float)
        self.state = np.zeros(len(plant.joints))

    def compute(self, time: float, reference: Reference, measurement: Measurement, duty: np.ndarray) -> None:
        _relay(reference.position, reference.mode, measurement.position, measurement.velocity,
               self.gear, self.velocity_lead, self.dead_band, self.state, duty)

    def native_kernel(self) -> NativeKernel:
        """The compiled form of :meth:`compute` for the native loop (``docs/native-loop.md``)."""
        return NativeKernel(_relay_native, (self.gear, float(self.velocity_lead), float(self.dead_band), self.state))


@njit(cache=True)
def _relay_native(time: float, x_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray, mode: np.ndarray,
                  force: np.ndarray, position: np.ndarray, velocity: np.ndarray, pressure: np.ndarray,
                  velocity_raw: np.ndarray, pressure_raw: np.ndarray, inertia: np.ndarray, bias_force: np.ndarray,
                  duty: np.ndarray, state: Any) -> None:
    """:meth:`OnOffController.compute` over arrays (the native loop's kernel)."""
    gear, lead, band, relay = state
    _relay(x_d, mode, position, velocity, gear, lead, band, relay, duty)
