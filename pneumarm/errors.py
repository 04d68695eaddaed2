"""The one exception type that pneumarm raises for invalid user input."""

from __future__ import annotations

__all__ = ["ParameterError"]


class ParameterError(ValueError):
    """An input value is outside its allowed range.

    The message always names the field, the offending value and the allowed range, e.g.
    ``"ActuatorParameters.supply_pressure = 9e4 Pa: must be > atmospheric_pressure (1.013e5 Pa)"``.
    """
