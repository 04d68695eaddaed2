"""The controller protocol: what a controller sees and what it must return.

The simulator calls :meth:`Controller.compute` once per control period with the sampled (and
filtered) measurements and the reference, and applies the returned PWM duties to the valves.
Any object with this shape works; ``controllers/`` holds the shipped ones. All arrays are
ordered like :attr:`Plant.joints`, in joint coordinates (m or rad, N or N m).

Every valve of a joint (docs/controllers.md, "Commanding every valve"): a controller that sets
the class attribute ``valve_commands = True`` is handed, instead of the duty vector, a command
array of shape (joints, 2): column 0 commands chamber 1's valve, column 1 chamber 2's, as the
joint's circuit (:attr:`Plant.circuits`, :data:`COMMAND_RANGES`) reads them:

- ``paper``: column 0 the duty in [0, 1] of chamber 1's 3-way valve (column 1 unused);
- ``two_3way``: the duties in [0, 1] of the two 3-way valves;
- ``closed_center_53``: column 0 the signed spool command u in [-1, 1], PWM'd by |u|
  (u > 0: chamber 1 to supply and chamber 2 to exhaust; u < 0 the reverse; closed while the PWM
  is off); column 1 unused;
- ``four_22``: per chamber a signed command in [-1, 1] (> 0: its fill 2/2 valve pulses, < 0:
  its vent valve; both closed while the PWM is off);
- ``proportional_53``: column 0 the spool opening in [-1, 1] it follows (no PWM).

A controller without the attribute (every controller written before circuits existed) keeps
writing one duty per joint and runs on the paper's circuit only.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from pneumarm import _validate as v
from pneumarm.actuator.parameters import ActuatorParameters, CascadeSettings
from pneumarm.errors import ParameterError

__all__ = ["CHAMBER2_COMMANDED", "COMMAND_RANGES", "Controller", "Measurement", "commands_valves",
           "NO_FILTER", "Plant", "Reference", "MODE_POSITION", "MODE_FORCE", "MODE_VENT",
           "filter_cutoffs"]

MODE_POSITION = 0
"""Track ``Reference.position`` (and its derivatives)."""
MODE_FORCE = 1
"""Hold the chamber pressure that gives ``Reference.force`` (a gripper closing by pressure)."""
MODE_VENT = 2
"""Exhaust chamber 1 (a gripper opening under its regulated chamber)."""


COMMAND_RANGES = {"paper": (0.0, 1.0), "two_3way": (0.0, 1.0), "closed_center_53": (-1.0, 1.0),
                  "four_22": (-1.0, 1.0), "proportional_53": (-1.0, 1.0)}
"""Range of each valve command of a joint by circuit (the module docstring)."""
CHAMBER2_COMMANDED = ("two_3way", "four_22")
"""Circuits whose chamber-2 valve takes its own command (column 1); the others tie it to column 0."""


def commands_valves(controller: object) -> bool:
    """True if ``controller`` commands every valve of a joint (``valve_commands = True``)."""
    return getattr(controller, "valve_commands", False) is True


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
        circuits: The valve circuit per joint (``paper`` where not given).
        chamber2_reference: Position per joint where chamber 2 holds only its dead volume, in
            [m] or [rad] (NaN for the paper's regulated chamber 2).
    """

    joints: tuple[str, ...]
    parameters: dict[str, ActuatorParameters]
    cascades: dict[str, CascadeSettings]
    gears: np.ndarray
    control_period: float
    joint_kinds: tuple[str, ...]
    circuits: tuple[str, ...] = ()
    chamber2_reference: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def circuit(self, j: int) -> str:
        """The circuit of joint number ``j``."""
        return self.circuits[j] if j < len(self.circuits) else "paper"

    def cascade_settings(self, settings: dict[str, CascadeSettings] | None, owner: str) -> list[CascadeSettings]:
        """A cascade's settings in joint order: ``settings`` if given, else the model's shipped ones.

        Raises:
            ParameterError: naming ``owner.settings`` and the joints that have none.
        """
        chosen = self.cascades if settings is None else settings
        missing = [j for j in self.joints if j not in chosen]
        if missing:
            raise ParameterError(f"{owner}.settings: no settings for joints {missing}")
        return [chosen[j] for j in self.joints]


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
        pressure2: Filtered chamber-2 pressures in [Pa] (the regulated pressure where chamber 2 is
            regulated; the filter is chamber 1's).
        pressure2_raw: Unfiltered sampled chamber-2 pressures in [Pa].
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
    pressure2: np.ndarray = field(default_factory=lambda: np.zeros(0))
    pressure2_raw: np.ndarray = field(default_factory=lambda: np.zeros(0))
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
        """Write the PWM duty in [0, 1] of each joint's valve into ``duty``.

        With ``valve_commands = True``: ``duty`` is the (joints, 2) command array of the module docstring.
        """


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
