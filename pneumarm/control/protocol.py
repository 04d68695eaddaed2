"""The controller protocol: what a controller sees and what it must return.

The simulator calls :meth:`Controller.compute` once per control period with the sampled (and
filtered) measurements and the reference, and applies the returned PWM duties to the valves.
Any object with this shape works; ``controllers/`` holds the shipped ones. All arrays are
ordered like :attr:`Plant.joints`, in joint coordinates (m or rad, N or N m).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from pneumarm import _validate as v
from pneumarm.actuator.parameters import ActuatorParameters, CascadeSettings
from pneumarm.errors import ParameterError

__all__ = ["Controller", "Measurement", "NO_FILTER", "Plant", "Reference", "MODE_POSITION", "MODE_FORCE", "MODE_VENT",
           "filter_cutoffs"]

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
        supply: The pressure feeding each joint's valve in [Pa], min(ps1, p_r) on a shared
            supply and ps1 (a supply fault included) on a fixed one: a line pressure transducer,
            ideal and unfiltered (empty when the simulator does not provide it).
    """

    position: np.ndarray
    velocity: np.ndarray
    pressure: np.ndarray
    velocity_raw: np.ndarray
    pressure_raw: np.ndarray
    inertia: np.ndarray
    bias_force: np.ndarray
    supply: np.ndarray = field(default_factory=lambda: np.zeros(0))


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
    """A per-joint valve controller.

    A controller may also declare the cut-offs of the first-order velocity and pressure filters
    it wants in front of it (the paper's filters are part of its controller, Fig 3) with a
    method ``filter_cutoffs(plant) -> dict[str, float]`` (f_s in [Hz] by joint); the
    simulator's sensor front end applies them (:func:`filter_cutoffs`).
    """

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


NO_FILTER = 1e9
"""Cut-off in [Hz] that makes the sensor front end's first-order filter pass the sample through."""


def filter_cutoffs(controller: object, plant: Plant) -> np.ndarray:
    """The velocity/pressure filter cut-off f_s in [Hz] per joint (ordered like ``plant.joints``).

    A controller with a ``filter_cutoffs(plant)`` method gets what it declares; a joint it does
    not name is unfiltered. A controller without that method keeps the model's shipped
    ``[controllers.<joint>] filter_cutoff`` (unfiltered where a joint has none), so third-party
    controllers see the sensors they saw before the method existed.

    Raises:
        ParameterError: for a declared cut-off that is not a finite number > 0, or an unknown joint.
    """
    declare = getattr(controller, "filter_cutoffs", None)
    if callable(declare):
        declared = dict(declare(plant))
        unknown = sorted(set(declared) - set(plant.joints))
        if unknown:
            raise ParameterError(f"{type(controller).__name__}.filter_cutoffs: unknown joints {unknown}; "
                                 f"allowed: {list(plant.joints)}")
    else:
        declared = {j: c.filter_cutoff for j, c in plant.cascades.items()}
    owner = f"{type(controller).__name__}.filter_cutoffs"
    return np.array([v.positive(owner, j, float(declared[j])) if j in declared else NO_FILTER
                     for j in plant.joints])
