"""The controller protocol: what a controller sees and what it must return.

The simulator calls :meth:`Controller.compute` once per control period with the sampled (and
filtered) measurements and the reference, and applies the returned PWM duties to the valves.
Any object with this shape works; ``controllers/`` holds the shipped ones. All arrays are
ordered like :attr:`Plant.joints`, in joint coordinates (m or rad, N or N m).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from pneumarm.parameters import ActuatorParameters, CascadeSettings

__all__ = ["Controller", "Measurement", "Plant", "Reference", "MODE_POSITION", "MODE_FORCE", "MODE_VENT"]

MODE_POSITION = 0
"""Track ``Reference.position`` (and its derivatives)."""
MODE_FORCE = 1
"""Hold the chamber pressure that gives ``Reference.force`` (a gripper closing by pressure)."""
MODE_VENT = 2
"""Exhaust chamber 1 (a gripper opening under its regulated chamber)."""


@dataclass(frozen=True)
class Plant:
    """What a controller may know of the plant before the run.

    Attributes:
        joints: Joint names, fixing the order of every array.
        parameters: Pneumatic parameters by joint.
        cascades: The model's shipped controller settings by joint.
        gears: +1 or -1 per joint: the pneumatic force on the joint is gear * F_actuator.
        control_period: Controller sample period in [s].
        joint_kinds: "slide" or "hinge" per joint.
    """

    joints: tuple[str, ...]
    parameters: dict[str, ActuatorParameters]
    cascades: dict[str, CascadeSettings]
    gears: np.ndarray
    control_period: float
    joint_kinds: tuple[str, ...]


@dataclass
class Measurement:
    """Sampled sensor values at one control instant (arrays are reused between calls).

    Attributes:
        position: Joint positions after A/D in [m] or [rad].
        velocity: Filtered joint velocities in [m/s] or [rad/s].
        pressure: Filtered chamber-1 pressures in [Pa].
        velocity_raw: Unfiltered sampled velocities.
        pressure_raw: Unfiltered sampled pressures in [Pa].
        inertia: Diagonal of MuJoCo's joint-space mass matrix at this configuration, in [kg] or
            [kg m^2] (for the inertia estimate m_a').
        bias_force: MuJoCo's bias forces (gravity, Coriolis) on each joint in [N] or [N m].
    """

    position: np.ndarray
    velocity: np.ndarray
    pressure: np.ndarray
    velocity_raw: np.ndarray
    pressure_raw: np.ndarray
    inertia: np.ndarray
    bias_force: np.ndarray


@dataclass
class Reference:
    """The commanded motion at one control instant (arrays are reused between calls).

    Attributes:
        position: Desired joint positions x_d in [m] or [rad].
        velocity: Desired velocities in [m/s] or [rad/s].
        acceleration: Desired accelerations in [m/s^2] or [rad/s^2].
        mode: MODE_POSITION, MODE_FORCE or MODE_VENT per joint.
        force: Commanded joint force in [N] or [N m] where mode is MODE_FORCE.
    """

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    mode: np.ndarray
    force: np.ndarray

    @classmethod
    def hold(cls, position: np.ndarray) -> Reference:
        """A reference that holds ``position`` at rest."""
        n = len(position)
        return cls(np.array(position, dtype=float), np.zeros(n), np.zeros(n),
                   np.zeros(n, dtype=np.int64), np.zeros(n))


@runtime_checkable
class Controller(Protocol):
    """A per-joint valve controller."""

    name: str

    def reset(self, plant: Plant, measurement: Measurement, reference: Reference,
              hold_preset: bool) -> None:
        """Prepare for a run from the initial measurement.

        ``hold_preset`` asks the controller to start as if it had been holding the present
        state (e.g. an integrator preset to the holding duty), not from zero.
        """

    def compute(self, time: float, reference: Reference, measurement: Measurement,
                duty: np.ndarray) -> None:
        """Write the PWM duty in [0, 1] of each joint's valve into ``duty``."""
