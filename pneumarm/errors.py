"""pneumarm's exception types: one base class, a subclass per kind of failure.

Every error pneumarm raises on purpose is a :class:`PneumarmError`, so callers (and the CLI) can
tell a refused input or a diverged run from a bug. The CLI maps them to exit codes:
:class:`ParameterError` (bad input) -> 2, :class:`SimulationError` (a run that became
physically invalid) -> 3.
"""

from __future__ import annotations

__all__ = ["ControllerError", "ParameterError", "PneumarmError", "SimulationError"]


class PneumarmError(Exception):
    """The base of every exception pneumarm raises on purpose."""


class ParameterError(PneumarmError, ValueError):
    """An input value is outside its allowed range.

    The message always names the field, the offending value and the allowed range, e.g.
    ``"ActuatorParameters.supply_pressure = 9e4 Pa: must be > atmospheric_pressure (1.013e5 Pa)"``.
    """


class SimulationError(PneumarmError, RuntimeError):
    """A run stopped because its state became physically invalid (or MuJoCo diverged).

    The message names the check that failed, the joint, the simulated time and the value and,
    where it can, what to change.
    """


class ControllerError(PneumarmError, RuntimeError):
    """A controller returned an invalid output (a non-finite duty or one outside [0, 1])."""
