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
    number = finite(owner, field, value)
    if number <= 0.0:
        _fail(owner, field, number, "> 0")
    return number


def non_negative(owner: str, field: str, value: Any) -> float:
    number = finite(owner, field, value)
    if number < 0.0:
        _fail(owner, field, number, ">= 0")
    return number


def in_range(owner: str, field: str, value: Any, low: float, high: float,
             low_open: bool = False, high_open: bool = False) -> float:
    number = finite(owner, field, value)
    too_low = number <= low if low_open else number < low
    too_high = number >= high if high_open else number > high
    if too_low or too_high:
        left = "(" if low_open else "["
        right = ")" if high_open else "]"
        _fail(owner, field, number, f"in {left}{low:g}, {high:g}{right}")
    return number


def greater_than(owner: str, field: str, value: Any, other_field: str, other: float) -> float:
    number = finite(owner, field, value)
    if number <= other:
        _fail(owner, field, number, f"> {other_field} ({other:g})")
    return number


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
