"""Field checks for parameter dataclasses: each raises ParameterError naming field, value, range."""

from __future__ import annotations

import math
from typing import Any

from pneumarm.errors import ParameterError


def _fail(owner: str, field: str, value: Any, allowed: str) -> None:
    raise ParameterError(f"{owner}.{field} = {value!r}: must be {allowed}")


def finite(owner: str, field: str, value: Any) -> float:
    """Return ``value`` as float, or raise if it is not a finite real number."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        _fail(owner, field, value, "a finite real number")
    if not math.isfinite(value):
        _fail(owner, field, value, "a finite real number")
    return float(value)


def positive(owner: str, field: str, value: Any) -> float:
    value = finite(owner, field, value)
    if value <= 0.0:
        _fail(owner, field, value, "> 0")
    return value


def non_negative(owner: str, field: str, value: Any) -> float:
    value = finite(owner, field, value)
    if value < 0.0:
        _fail(owner, field, value, ">= 0")
    return value


def in_range(owner: str, field: str, value: Any, low: float, high: float,
             low_open: bool = False, high_open: bool = False) -> float:
    value = finite(owner, field, value)
    too_low = value <= low if low_open else value < low
    too_high = value >= high if high_open else value > high
    if too_low or too_high:
        left = "(" if low_open else "["
        right = ")" if high_open else "]"
        _fail(owner, field, value, f"in {left}{low:g}, {high:g}{right}")
    return value


def greater_than(owner: str, field: str, value: Any, other_field: str, other: float) -> float:
    value = finite(owner, field, value)
    if value <= other:
        _fail(owner, field, value, f"> {other_field} ({other:g})")
    return value


def one_of(owner: str, field: str, value: Any, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        _fail(owner, field, value, "one of " + ", ".join(repr(a) for a in allowed))
    return str(value)


def integer_multiple(owner: str, field: str, value: float, step_name: str, step: float) -> int:
    """Return value/step as an int, or raise if ``value`` is not an integer multiple of ``step``."""
    ratio = value / step
    count = round(ratio)
    if count < 1 or abs(ratio - count) > 1e-9 * max(1.0, ratio):
        raise ParameterError(
            f"{owner}.{field} = {value!r} s: must be an integer multiple (>= 1) of "
            f"{step_name} = {step!r} s")
    return int(count)
