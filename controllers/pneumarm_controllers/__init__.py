"""Shipped controllers. Each implements :class:`pneumarm.control.protocol.Controller`.

Add your own by writing a class with ``name``, ``reset`` and ``compute`` and registering it in
:data:`CONTROLLERS` (or passing an instance to :class:`pneumarm.Simulator` directly).
"""

from __future__ import annotations

from typing import Any

from pneumarm.errors import ParameterError
from pneumarm_controllers.on_off import OnOffController
from pneumarm_controllers.pwm_cascade import PwmCascadeController
from pneumarm_controllers.sliding_mode import SlidingModeController

__all__ = ["CONTROLLERS", "OnOffController", "PwmCascadeController", "SlidingModeController", "make_controller"]

CONTROLLERS: dict[str, Any] = {
    PwmCascadeController.name: PwmCascadeController,
    OnOffController.name: OnOffController,
    SlidingModeController.name: SlidingModeController,
}


def make_controller(name: str, **options: Any) -> Any:
    """Instantiate a registered controller by name.

    Raises:
        ParameterError: for an unknown name (the message lists the registered ones).
    """
    if name not in CONTROLLERS:
        raise ParameterError(f"controller = {name!r}: must be one of {sorted(CONTROLLERS)}")
    return CONTROLLERS[name](**options)
