"""The spool of an on-off valve in motion: dead times, travel and its mean opening over a step.

The valve's command u (1: energised, fill position; 0: exhaust position) reaches the spool only
after it has held for the dead time of its direction (the solenoid's force builds up first), so a
pulse shorter than the dead time never moves the spool. The spool then travels towards the
command it follows (``command``), by one of two laws:

- ``linear``: a constant-speed stroke, a full stroke taking the travel time of its direction;
  a reversal mid-travel turns back from where the spool is;
- ``lag``: a first-order lag towards the command, the travel time of its direction being the
  time constant.

The opening x in [0, 1] is the fill port's share of its full size (the exhaust port's is 1 - x).
:func:`advance` moves the state over one physics step and returns the step's mean opening,
which weights the flows (docs/physics.md, "Valve dynamics"); the whole law is piecewise exact,
so the result does not depend on the step except through when the valve's command is sampled.
"""

from __future__ import annotations

import math

from numba import njit

from pneumarm.physics import pwm

__all__ = ["LAW_LAG", "LAW_LINEAR", "advance", "advance_centred", "stroke"]

LAW_LINEAR, LAW_LAG = 1.0, 2.0
"""Codes of the travel laws ``linear`` and ``lag``."""


@njit(cache=True, inline="always")
def stroke(opening: float, target: float, travel: float, law: float, duration: float) -> tuple[float, float]:
    """Move the opening towards ``target`` for ``duration`` [s]; return (opening, integral of it over the time [s]).

    ``travel``: a full stroke's time (linear) or the time constant (lag) in [s]; 0 jumps.
    """
    if duration <= 0.0:
        return opening, 0.0
    if opening == target:
        return opening, opening * duration
    if travel <= 0.0:
        return target, target * duration
    if law == LAW_LAG:
        decay = math.exp(-duration / travel)
        return target + (opening - target) * decay, target * duration - (opening - target) * travel * math.expm1(
            -duration / travel)
    reach = abs(target - opening) * travel  # time to the end of the stroke
    if reach >= duration:
        end = opening + math.copysign(duration / travel, target - opening)
        return end, 0.5 * (opening + end) * duration
    return target, 0.5 * (opening + target) * reach + target * (duration - reach)


@njit(cache=True, inline="always")
def _segment(opening: float, command: float, pending: float, valve: float, duration: float, law: float,
             open_dead: float, close_dead: float, open_travel: float,
             close_travel: float) -> tuple[float, float, float, float]:
    """The state after ``duration`` [s] of the valve command ``valve``: (opening, command, pending, integral)."""
    if valve == command:
        travel = open_travel if command == 1.0 else close_travel
        opening, integral = stroke(opening, command, travel, law, duration)
        return opening, command, 0.0, integral
    wait = (open_dead if valve == 1.0 else close_dead) - pending
    travel = open_travel if command == 1.0 else close_travel
    if wait > duration:  # still inside the dead time: the spool keeps following its old command
        opening, integral = stroke(opening, command, travel, law, duration)
        return opening, command, pending + duration, integral
    wait = max(wait, 0.0)
    opening, first = stroke(opening, command, travel, law, wait)
    travel = open_travel if valve == 1.0 else close_travel
    opening, second = stroke(opening, valve, travel, law, duration - wait)
    return opening, valve, 0.0, first + second


@njit(cache=True, inline="always")
def advance(opening: float, command: float, pending: float, time: float, timestep: float, duty: float,
            period: float, exact: bool, law: float, open_dead: float, close_dead: float, open_travel: float,
            close_travel: float) -> tuple[float, float, float, float]:
    """The spool state after the step [time, time + timestep] [s] and its mean opening over the step.

    Args:
        opening: Spool opening x in [0, 1] at ``time``.
        command: The command the spool follows (1 or 0).
        pending: How long the valve's command has differed from ``command`` [s].
        time, timestep: The step [s].
        duty, period: The PWM duty [-] and carrier period [s] that set the valve's command.
        exact: The valve's command switches at its exact time inside the step (``pwm_edges =
            "exact"``); False: the command at ``time`` holds for the step.
        law: :data:`LAW_LINEAR` or :data:`LAW_LAG`.
        open_dead, close_dead: Dead times before an opening and a closing stroke [s].
        open_travel, close_travel: Travel times of the opening and the closing stroke [s].

    Returns:
        (opening, command, pending, mean opening over the step); a ``timestep`` of 0 gives the
        state unchanged and its opening.
    """
    if timestep <= 0.0:
        return opening, command, pending, opening
    if not exact or duty >= 1.0 or duty <= 0.0:
        valve = 1.0 if pwm.valve_is_open(time, duty, period) else 0.0
        opening, command, pending, integral = _segment(opening, command, pending, valve, timestep, law,
                                                       open_dead, close_dead, open_travel, close_travel)
        return opening, command, pending, integral / timestep
    # Exact edges: split the step where the carrier crosses the duty or starts a period (as
    # pneumarm.physics.pwm.open_fraction finds them, with its guard).
    guard = pwm._PHASE_GUARD
    scaled = time / period
    position = scaled - math.floor(scaled + guard)
    end = position + timestep / period
    total = 0.0
    while position < end - guard:
        m = math.floor(position + guard)
        if position - m < duty - guard:
            valve, edge = 1.0, m + duty
        else:
            valve, edge = 0.0, m + 1.0
        if edge >= end - guard:
            edge = end
        opening, command, pending, integral = _segment(opening, command, pending, valve, (edge - position) * period,
                                                       law, open_dead, close_dead, open_travel, close_travel)
        total += integral
        position = edge
    return opening, command, pending, total / timestep


# --- a spring-centred 3-position spool (a closed-centre 5/3 valve) --------------------------------
#
# The spool's position s in [-1, 1] is signed: s > 0 opens the chamber to the supply by s of the
# port's full size, s < 0 to the exhaust by -s, s = 0 is the closed centre. The valve's command
# v in {-1, 0, 1} (the PWM comparator times the sign of the circuit's command u) reaches the
# spool after it has held for the dead time of its kind: energising a solenoid (v != 0) takes the
# opening dead time, the spring's return to the centre (v = 0) the closing one. ``pending`` keeps
# its sign: the side of the followed command the waiting command lies on, sgn(v - c); a command
# on the other side starts a new wait.


@njit(cache=True, inline="always")
def _signed_stroke(position: float, target: float, travel: float, law: float,
                   duration: float) -> tuple[float, float, float]:
    """Move a signed spool towards ``target`` for ``duration`` [s].

    Returns (position, integral of max(s, 0), integral of max(-s, 0)) [s]: a stroke through the
    centre is split where it crosses it, so the fill and the exhaust shares stay exact.
    """
    if duration <= 0.0:
        return position, 0.0, 0.0
    crossing = duration
    if position * target < 0.0:
        # Time to the centre: |s| T (linear) or T ln((s - c)/(0 - c)) with |c| = 1 (lag); a
        # travel of 0 jumps at once.
        if travel <= 0.0:
            crossing = 0.0
        else:
            crossing = abs(position) * travel if law != LAW_LAG else travel * math.log1p(abs(position))
    if crossing < duration:
        _, before = stroke(position, target, travel, law, crossing)
        end, after = stroke(0.0, target, travel, law, duration - crossing)
        if position > 0.0:
            return end, before, -after
        return end, after, -before
    end, integral = stroke(position, target, travel, law, duration)
    if position > 0.0 or (position == 0.0 and target > 0.0):
        return end, integral, 0.0
    return end, 0.0, -integral


@njit(cache=True, inline="always")
def _signed_segment(position: float, command: float, pending: float, valve: float, duration: float, law: float,
                    open_dead: float, close_dead: float, open_travel: float,
                    close_travel: float) -> tuple[float, float, float, float, float]:
    """The signed spool after ``duration`` [s] of the valve command ``valve``: (s, command, pending, fill, vent)."""
    travel = close_travel if command == 0.0 else open_travel
    if valve == command:
        position, fill, vent = _signed_stroke(position, command, travel, law, duration)
        return position, command, 0.0, fill, vent
    side = 1.0 if valve > command else -1.0
    waited = abs(pending) if pending * side > 0.0 else 0.0
    wait = (close_dead if valve == 0.0 else open_dead) - waited
    if wait > duration:  # still inside the dead time: the spool keeps following its old command
        position, fill, vent = _signed_stroke(position, command, travel, law, duration)
        return position, command, side * (waited + duration), fill, vent
    wait = max(wait, 0.0)
    position, fill, vent = _signed_stroke(position, command, travel, law, wait)
    travel = close_travel if valve == 0.0 else open_travel
    position, fill2, vent2 = _signed_stroke(position, valve, travel, law, duration - wait)
    return position, valve, 0.0, fill + fill2, vent + vent2


@njit(cache=True, inline="always")
def advance_centred(position: float, command: float, pending: float, time: float, timestep: float, signal: float,
                    period: float, exact: bool, law: float, open_dead: float, close_dead: float, open_travel: float,
                    close_travel: float) -> tuple[float, float, float, float, float]:
    """A spring-centred 3-position spool over the step [time, time + timestep] [s] (closed-centre 5/3 valve).

    Args:
        position: Spool position s in [-1, 1] at ``time`` (> 0 towards the supply, < 0 the exhaust).
        command: The command the spool follows (-1, 0 or 1).
        pending: How long the valve's command has differed from ``command`` [s], signed by its
            side sgn(v - command) (section comment above).
        signal: The circuit's command u in [-1, 1]: the PWM holds the valve at sgn(u) for |u| of
            each carrier ``period`` [s], at the centre for the rest.
        exact, law, open_dead, close_dead, open_travel, close_travel: As :func:`advance`.

    Returns:
        (position, command, pending, mean fill opening, mean exhaust opening) [-]: the means of
        max(s, 0) and max(-s, 0) over the step; a ``timestep`` of 0 gives the state unchanged.
    """
    if timestep <= 0.0:
        return position, command, pending, max(position, 0.0), max(-position, 0.0)
    side = 1.0 if signal > 0.0 else -1.0
    duty = abs(signal)
    if not exact or duty >= 1.0 or duty <= 0.0:
        valve = side if pwm.valve_is_open(time, duty, period) else 0.0
        position, command, pending, fill, vent = _signed_segment(position, command, pending, valve, timestep, law,
                                                                 open_dead, close_dead, open_travel, close_travel)
        return position, command, pending, fill / timestep, vent / timestep
    guard = pwm._PHASE_GUARD
    scaled = time / period
    phase = scaled - math.floor(scaled + guard)
    end = phase + timestep / period
    fill_total = vent_total = 0.0
    while phase < end - guard:
        m = math.floor(phase + guard)
        if phase - m < duty - guard:
            valve, edge = side, m + duty
        else:
            valve, edge = 0.0, m + 1.0
        if edge >= end - guard:
            edge = end
        position, command, pending, fill, vent = _signed_segment(position, command, pending, valve,
                                                                 (edge - phase) * period, law, open_dead, close_dead,
                                                                 open_travel, close_travel)
        fill_total += fill
        vent_total += vent
        phase = edge
    return position, command, pending, fill_total / timestep, vent_total / timestep
