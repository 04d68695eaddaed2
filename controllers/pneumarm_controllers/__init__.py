"""The shipped controllers, installed as ``pneumarm_controllers``.

Each implements :class:`pneumarm.control.protocol.Controller`.

pneumarm itself never imports this package: it finds these classes through the entry-point group
``pneumarm.controllers`` like any third-party controller. Add your own the same way, by import
path ``package.module:Class``, or in-process with :func:`pneumarm.control.registry.register_controller`
(or pass an instance to :class:`pneumarm.Simulator` directly).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from pneumarm.control.protocol import Controller
from pneumarm.errors import ParameterError
from pneumarm_controllers.on_off import OnOffController
from pneumarm_controllers.pwm_cascade import PwmCascadeController
from pneumarm_controllers.sliding_mode import SlidingModeController
from pneumarm_controllers.two_pressure import HoldController, TwoPressureCascadeController

__all__ = ["CONTROLLERS", "HoldController", "OnOffController", "TwoPressureCascadeController",
           "PwmCascadeController", "SlidingModeController", "make_controller"]

CONTROLLERS: dict[str, type[Controller]] = {
    PwmCascadeController.name: PwmCascadeController,
    OnOffController.name: OnOffController,
    SlidingModeController.name: SlidingModeController,
    TwoPressureCascadeController.name: TwoPressureCascadeController,
    HoldController.name: HoldController,
}


def make_controller(name: str, **options: Any) -> Controller:
    """Instantiate a registered controller by name.

    Raises:
        ParameterError: for an unknown name (the message lists the registered ones).
    """
    if name not in CONTROLLERS:
        raise ParameterError(f"controller = {name!r}: must be one of {sorted(CONTROLLERS)}")
    factory: Callable[..., Controller] = CONTROLLERS[name]
    return factory(**options)
