"""The paper's PWM cascade controller (section 4, Figs 2-3), one instance per joint.

Outer loop (displacement + velocity feedback with inertia feedforward, eq 17)::

    e = x_d - x
    F_ff = alpha Fc sgn(e) if |e| > delta else 0                          (eq 18)
    F = m_a' (a_d + k_v (v_d - v_f) + k_x e) + F_ff + F_bias               (joint force)
    p_c = (gear F + F0) / D1,   F0 = D1 p4 + D2 (ps2 - p4)

Inner loop (PI on the filtered pressure, Fig 2b)::

    e_p = p_c - p_f,  u = e_p + k_i integral(e_p),  duty = clip(1/2 + u / (2 h), 0, 1)

with conditional integration (anti-windup) while the duty is saturated. ``F_bias`` is MuJoCo's
bias force (gravity, Coriolis) and ``m_a'`` the diagonal of MuJoCo's joint-space mass matrix
at the current configuration (``inertia_feedforward``, ``bias_feedforward``); switched off,
each is frozen at its value at reset, as in the paper's decentralised design where a constant
load is part of F0. A joint in force mode holds p_c = (gear F_cmd + F0)/D1 with the
inner loop alone (a gripper closing by pressure); in vent mode its valve exhausts.

Beyond the paper (``saturation_handling=True``, off by default so the single axis behaves as in
the paper; the arm's ``pneumatics.toml`` turns it on, see ``[cascade_options]``):

- the pressure command is limited to the attainable range ``[p4, ps1]`` and the inner
  integrator is frozen while it is (outer-loop anti-windup: no integral wound up towards a
  pressure the valve cannot reach);
- the outer loop approaches the reference no faster than the joint can stop: with
  ``a_fb = k_v (v_d + sgn(e) min(k_x |e| / k_v, sqrt(2 a_stop |e|)) - v)``, where
  ``a_stop = 0.2 (force headroom against the motion) / m'`` from the attainable pressures,
  MuJoCo's bias force and m'. For small errors this is the paper's law
  ``k_v (v_d - v) + k_x e``; after a saturated stretch it removes the overshoot a large
  accumulated error would cause.

``load_compensation=True`` (beyond the paper; on for the arm) adds a load estimate to the joint
force: the position error integrated outside the eq-18 dead band ``|e| > delta`` while the joint's
reference is at rest (so a tracking lag during a move does not wind it up), scaled
``m' k_x omega_n / 2`` (in N per m s), bounded by a quarter of chamber 1's force range, frozen
at the pressure limits and while the valve is saturated in the direction it would push; a
release restores the estimate held before the grip. It carries a payload (or any constant load
the model does not know) without the integral hunting of stick-slip: inside the dead band it
holds its value.

``dead_time_compensation=True`` (beyond the paper) tells the cascade its valves' dynamics
(``[actuators.<joint>.valve_dynamics]``, docs/physics.md "Valve dynamics"): a pulse shorter than
the opening dead time never moves the spool, a gap shorter than the closing dead time never
closes it, and a pulse that moves it delivers an open time shifted by a constant lead (from the
dead-time and travel asymmetry). At each carrier start the duty is turned into the pulse that
delivers the wanted open time (the lead added); an open time the valve cannot deliver in one
period (below the shortest pulse, or a gap below the shortest gap) is rounded to the nearest one
it can, and the difference is carried into the next period (error diffusion: the mean open time
follows the duty). A carrier too short for any pulse (the arm's 5 ms against a 5 ms dead time)
gets runs of whole open periods, each run at least as long as the shortest that moves the spool
and ended by a part of a period that leaves the gap that closes it, and exhausting runs at least
as long as the shortest that closes it. Between carrier starts the duty holds, so latched and
natural sampling see the same pulses. Joints without valve dynamics are not touched.
``supply_compensation=True`` (beyond the paper; off by default) copes with a sagging shared
supply (docs/physics.md, "A shared supply"): it reads the pressure feeding each valve,
``p_s = Measurement.supply`` (min(ps1, p_r)), and while it is below ps1 stretches the fill side
of the PWM band, ``duty = 1/2 + u / (2 h p_s / ps1)`` for u > 0: a choked fill flow is
proportional to p_s, so the same pressure push needs ps1 / p_s the open time. At p_s = ps1 it is
the law above, bit for bit. (Also bounding the pressure command by p_s, which freezes the inner
integrator there, was measured worse on a starved line: docs/physics.md.)

``friction_adaptation=True`` (beyond the paper; off by default; True or a list of joints) makes
eq 18's alpha Fc an estimate F_hat that follows the joint's actual break-away friction (a joint
whose friction is 30 % above the model's sticks wherever m' k_x |e| + alpha Fc < Fs). While the
joint's reference is at rest and it stays outside the dead band slower than ``delta omega_n``
for at least ``2 / omega_n`` (stuck, not a reversal), F_hat ramps at ``Fc omega_n / 8`` (not
while the pressure command is limited or the valve saturated in the direction it would push),
up to 2 Fc. When it then breaks away towards the reference, the force that broke it is measured
from the filtered pressure, ``F_b = (D1 p - F0) / gear - F_bias`` (less the load estimate where
``load_compensation`` is on), and F_hat = min(F_hat, F_b sgn(e)): the ramp runs ahead of the
pressure by the loop's lag, the measurement takes that back. A crossing of the dead band to the
other side at rest (the estimate pushed the joint through) steps F_hat down by 0.1 Fc. The
estimate starts at alpha Fc and is kept between holds, so the next stuck joint breaks away at
once. Inside the dead band the feedforward tapers, F_hat e / delta, instead of dropping to zero:
with eq 18's step a joint that hopped into the band on the valves' pressure ripple saw its
pressure command jump by F_hat / D1 and was kicked back out (not on a joint with
``load_compensation``: the taper's stiffness F_hat / delta next to the load integral made the
lift hunt through the band). The law is ours, a
stick-triggered form of the adaptive Coulomb-friction compensation surveyed by
Armstrong-Helouvry, Dupont & Canudas de Wit (Automatica 30(7), 1994); measured on the arm in
docs/physics.md ("Valve dynamics", "Control that copes").
With the adaptation a hold on the end stop is left to the stop: while the reference is at rest
within delta of the end of travel where chamber 1 holds only its dead volume (the actuator's
``reference_position``), and once the joint has been inside that band, chamber 1 exhausts
(duty 0, the integrators and the estimate held) as long as the exhausted chamber pushes the
joint onto the stop harder than Fc beyond the modelled loads; the reference moving off the end
releases it. There the smallest pressure step the valve can make is the largest (the dead
volume alone takes the air): on the arm's extend with 5 ms + 3 ms valves one run of one or two
open 10 ms periods raises p1 by 75-100 kPa, 60-80 N against 12.4 N of friction at 0.7 Fc, so
no pressure the loop can regulate keeps the piston still, and no friction estimate either.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TypeAlias

import numpy as np
from numba import njit

from pneumarm.actuator.parameters import ActuatorParameters, CascadeSettings
from pneumarm.control.gains import hold_duty, outer_loop_gains
from pneumarm.control.protocol import MODE_FORCE, MODE_VENT, Measurement, Plant, Reference
from pneumarm.errors import ParameterError
from pneumarm.physics import spool
from pneumarm.simulation.native_loop import NativeKernel

__all__ = ["PwmCascadeController"]


# Rows of the per-joint constant table handed to the kernel (one array: fewer call arguments).
(K_X, K_V, K_I, BAND, ALPHA_FC, DELTA, GEAR, F0, D1, P_LOW, P_HIGH, SATURATION, LOAD_RATE, LOAD_LIMIT,
 SUPPLY_AWARE, FRICTION_RATE, FRICTION_STEP, FRICTION_HIGH, STICK_SPEED, STICK_TIME, END_POSITION) = range(21)
# Rows of the dead-time compensation's table: on, carrier period [s], open time of the shortest and
# of the longest pulse one period holds [s] (longest < shortest: no pulse fits, whole periods
# only), the lead a pulse needs [s], the shortest run of open periods, its open time [s], and the
# shortest run of exhausting periods, the longest part of a period that ends an open run [s].
(COMP_ON, COMP_PERIOD, COMP_SHORTEST, COMP_LONGEST, COMP_LEAD, COMP_RUN_OPEN, COMP_RUN_DELIVERED,
 COMP_RUN_SHUT, COMP_TAIL) = range(9)
_CARRIER_GUARD = 1e-6
"""Fraction of a carrier period within which a control instant counts as the carrier's start."""
MARGIN = 0.05
"""Share of the carrier period a pulse and a gap keep beyond the dead times (the physics step
places the command's edges on its grid, which shortens a gap by up to one step)."""


def delivered_open_time(params: ActuatorParameters, width: float) -> float:
    """The fill port's open time [s] (integral of the spool opening) of one isolated pulse of ``width`` [s].

    The joint's ``valve_dynamics`` set the spool law (pneumarm.physics.spool, integrated in closed form), with a
    tube's transport delay on its dead times (``spool_dynamics``).
    """
    dynamics = params.spool_dynamics
    law = spool.LAW_LAG if dynamics.law == "lag" else spool.LAW_LINEAR
    times = (dynamics.opening_dead_time, dynamics.closing_dead_time, dynamics.opening_time, dynamics.closing_time)
    # One period long enough for the pulse, the closing dead time and ten closing strokes.
    period = width + times[1] + 10.0 * times[3] + 1e-3
    opening = command = pending = 0.0
    total, time, step = 0.0, 0.0, period / 4096.0
    for _ in range(4096):
        opening, command, pending, mean = spool.advance(opening, command, pending, time, step, width / period,
                                                        period, True, law, *times)
        total += mean * step
        time += step
    return total


def dead_time_table(parameters: Sequence[ActuatorParameters]) -> np.ndarray:
    """The compensation's constants (rows COMP_*) for each joint's parameters (off without valve dynamics)."""
    table = np.zeros((9, len(parameters)))
    for j, params in enumerate(parameters):
        dynamics = params.spool_dynamics  # a tube's delay adds to the dead times
        if not dynamics.active:
            continue
        period = params.pwm_period
        margin = MARGIN * period
        opening, closing = dynamics.opening_dead_time + margin, dynamics.closing_dead_time + margin
        # The lead of a full stroke: a pulse of width w delivers w - lead.
        reference = opening + dynamics.opening_time + dynamics.closing_time + 1e-3
        lead = reference - delivered_open_time(params, reference)
        run_open = math.floor(opening / period) + 1
        table[COMP_ON, j] = 1.0
        table[COMP_PERIOD, j] = period
        table[COMP_SHORTEST, j] = delivered_open_time(params, opening)
        table[COMP_LONGEST, j] = delivered_open_time(params, period - closing) if period - closing > opening else -1.0
        table[COMP_LEAD, j] = lead
        table[COMP_RUN_OPEN, j] = run_open
        table[COMP_RUN_DELIVERED, j] = delivered_open_time(params, run_open * period)
        table[COMP_RUN_SHUT, j] = math.floor(closing / period) + 1
        table[COMP_TAIL, j] = period - closing
    return table


@njit(cache=True)
def _compensate_dead_time(time: float, duty: np.ndarray, table: np.ndarray, carry: np.ndarray,
                          held: np.ndarray, run: np.ndarray) -> None:
    """Turn each compensated joint's duty into the pulse that delivers its open time (module doc).

    ``carry``: open time wanted and not yet delivered [s]; ``held``: the duty of this period;
    ``run``: periods since the valve's command last changed (whole-period mode).
    """
    for j in range(duty.shape[0]):
        if table[COMP_ON, j] <= 0.0:
            continue
        period = table[COMP_PERIOD, j]
        phase = time / period
        if abs(phase - math.floor(phase + 0.5)) > _CARRIER_GUARD:
            duty[j] = held[j]  # between carrier starts: the pulse of this period holds
            continue
        want = duty[j] * period + carry[j]
        shortest, longest, lead = table[COMP_SHORTEST, j], table[COMP_LONGEST, j], table[COMP_LEAD, j]
        if longest < shortest:
            # No pulse fits one period: runs of whole open periods, each at least the shortest
            # that moves the spool, ended by a part of a period short enough to leave the gap
            # that closes it (``tail``), and exhausting runs at least the shortest that closes it.
            tail = table[COMP_TAIL, j]
            is_open = held[j] >= 1.0
            committed = run[j] < (table[COMP_RUN_OPEN, j] if is_open else table[COMP_RUN_SHUT, j])
            if committed:
                command = held[j]
                run[j] += 1.0
            elif is_open:
                if want >= period - 0.5 * (period - max(tail, 0.0)):
                    command = 1.0  # the run goes on for a whole period
                    want -= period
                    run[j] += 1.0
                elif tail > 0.0 and want > 0.0:
                    width = min(want, tail)  # the run ends inside this period
                    command = width / period
                    want -= width
                    run[j] = table[COMP_RUN_SHUT, j]  # its gap closes the spool within the period
                else:
                    command = 0.0
                    run[j] = 1.0
            elif want >= 0.5 * table[COMP_RUN_DELIVERED, j]:
                command = 1.0  # a new open run: it delivers its shortest run's open time
                want -= table[COMP_RUN_DELIVERED, j]
                run[j] = 1.0
            else:
                command = 0.0
                run[j] += 1.0
            carry[j] = min(max(want, -2.0 * table[COMP_RUN_DELIVERED, j]), 2.0 * table[COMP_RUN_DELIVERED, j])
            held[j] = command
            duty[j] = command
            continue
        if want < shortest:
            deliver = shortest if want >= 0.5 * shortest else 0.0
        elif want <= longest:
            deliver = want
        elif want < period:
            deliver = period if want >= 0.5 * (longest + period) else longest
        else:
            deliver = period
        carry[j] = min(max(want - deliver, -period), period)
        if deliver <= 0.0:
            command = 0.0
        elif deliver >= period:
            command = 1.0
        else:
            command = min(max((deliver + lead) / period, 0.0), 1.0)
        held[j] = command
        duty[j] = command


@njit(cache=True)
def _adapt_friction(j: int, e: float, v: float, v_d: float, d: float, limited: bool, applied: float,
                    c: np.ndarray, period: float, friction_estimate: np.ndarray, tracking: np.ndarray) -> None:
    """Adapt joint ``j``'s break-away estimate (beyond the paper, module doc).

    Ramp it while the joint sticks outside the dead band with its reference at rest; when it
    breaks away, take the estimate from the force that broke it (``applied``: the joint force
    the measured pressure exerts beyond the modelled loads, [N] or [N m]); step it down when the
    joint crosses the dead band to the other side. ``tracking``: the side of the band seen last
    (row 0) and how long the joint has stuck [s] (row 1). A stop shorter than ``STICK_TIME`` is a
    reversal (the force then also accelerates the mass), not a stick: it neither ramps nor learns.
    """
    if v_d != 0.0:
        tracking[0, j] = 0.0  # a move: no stick and no crossing to judge
        tracking[1, j] = 0.0
        return
    if abs(e) <= c[DELTA, j]:
        tracking[1, j] = 0.0
        return  # inside the dead band: no stick to judge; the side seen last is kept
    sign = 1.0 if e > 0.0 else -1.0
    if tracking[0, j] != 0.0 and sign != tracking[0, j]:
        friction_estimate[j] = max(friction_estimate[j] - c[FRICTION_STEP, j], 0.0)
    tracking[0, j] = sign
    if abs(v) < c[STICK_SPEED, j]:
        tracking[1, j] += period
        pushing = (c[GEAR, j] * e > 0.0 and d >= 1.0) or (c[GEAR, j] * e < 0.0 and d <= 0.0)
        if tracking[1, j] >= c[STICK_TIME, j] and not limited and not pushing:
            friction_estimate[j] = min(friction_estimate[j] + c[FRICTION_RATE, j] * period, c[FRICTION_HIGH, j])
        return
    if tracking[1, j] >= c[STICK_TIME, j] and v * sign > 0.0:
        # Broke away towards the reference: the force the pressure exerted was the break-away
        # level; the ramp ran ahead of the pressure (the loop's lag), so it only lowers the estimate.
        friction_estimate[j] = min(max(sign * applied, 0.0), friction_estimate[j])
    tracking[1, j] = 0.0


@njit(cache=True)
def _held_at_end(j: int, e: float, x_d: float, v_d: float, bias: float, c: np.ndarray, tracking: np.ndarray) -> bool:
    """Whether joint ``j`` rests on chamber 1's end stop, held there by an exhausted chamber 1 (module doc).

    The reference at rest within the dead band of the end of travel where chamber 1 holds only its
    dead volume (``END_POSITION``), the joint once inside that band (latched in ``tracking`` row 2
    until the reference moves), and the exhausted chamber pushing it onto the stop harder than the
    model's friction beyond the modelled loads.
    """
    if v_d != 0.0 or abs(x_d - c[END_POSITION, j]) > c[DELTA, j]:
        tracking[2, j] = 0.0
        return False
    if abs(e) <= c[DELTA, j]:
        tracking[2, j] = 1.0
    exhausted = c[D1, j] * c[P_LOW, j] - c[F0, j] - c[GEAR, j] * bias  # towards the stop: negative
    return bool(tracking[2, j] > 0.0 and exhausted < -0.5 * c[FRICTION_HIGH, j])


@njit(cache=True)
def _cascade(x_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray, mode: np.ndarray, force: np.ndarray,
             x: np.ndarray, v: np.ndarray, p: np.ndarray, inertia: np.ndarray, bias: np.ndarray,
             c: np.ndarray, period: float, integral: np.ndarray, duty: np.ndarray, load: np.ndarray,
             supply: np.ndarray, friction_estimate: np.ndarray, tracking: np.ndarray) -> None:
    for j in range(x.shape[0]):
        adapting = c[FRICTION_RATE, j] > 0.0
        # A supply-aware inner loop (beyond the paper, module doc): the measured feed pressure
        # stretches the fill side of the PWM band.
        p_high = c[P_HIGH, j]
        fill_gain = 1.0
        if c[SUPPLY_AWARE, j] > 0.0 and supply[j] < p_high:
            fill_gain = max(supply[j], c[P_LOW, j]) / p_high
        if mode[j] == MODE_VENT:
            integral[j] = 0.0
            duty[j] = 0.0
            continue
        e = 0.0
        if mode[j] == MODE_FORCE:
            joint_force = force[j]
        else:
            e = x_d[j] - x[j]
            if adapting and _held_at_end(j, e, x_d[j], v_d[j], bias[j], c, tracking):
                duty[j] = 0.0  # chamber 1 exhausted: the end stop holds the joint (module doc)
                continue
            friction = 0.0
            if abs(e) > c[DELTA, j]:
                # eq 18, with the adapted break-away estimate in place of alpha Fc (module doc).
                level = friction_estimate[j] if adapting else c[ALPHA_FC, j]
                friction = level * (1.0 if e > 0.0 else -1.0)
            elif adapting and c[LOAD_RATE, j] <= 0.0:
                # Inside the band the adapted feedforward tapers to zero (module doc): no step of
                # F_hat in the pressure command when the joint enters the band. Not on a joint with
                # the load integral, which it made hunt through the band (docs/physics.md).
                friction = friction_estimate[j] * e / c[DELTA, j]
            if c[SATURATION, j] > 0.0:
                # Approach no faster than the joint can stop (beyond the paper, see module doc).
                force_low = c[D1, j] * c[P_LOW, j] - c[F0, j]
                force_high = c[D1, j] * p_high - c[F0, j]
                if c[GEAR, j] < 0.0:
                    force_low, force_high = -force_high, -force_low
                headroom = bias[j] - force_low if e > 0.0 else force_high - bias[j]
                a_stop = 0.2 * max(headroom, 0.0) / inertia[j]
                approach = min(c[K_X, j] * abs(e) / c[K_V, j], math.sqrt(2.0 * a_stop * abs(e)))
                feedback = c[K_V, j] * (v_d[j] + (approach if e > 0.0 else -approach) - v[j])
                joint_force = inertia[j] * (a_d[j] + feedback) + friction + bias[j]
            else:
                joint_force = inertia[j] * (a_d[j] + c[K_V, j] * (v_d[j] - v[j]) + c[K_X, j] * e) + friction + bias[j]
            if c[LOAD_RATE, j] > 0.0:
                joint_force += load[j]
        p_c = (c[GEAR, j] * joint_force + c[F0, j]) / c[D1, j]
        limited = False
        if c[SATURATION, j] > 0.0 and (p_c < c[P_LOW, j] or p_c > p_high):
            p_c = min(max(p_c, c[P_LOW, j]), p_high)
            limited = True
        e_p = p_c - p[j]
        u = e_p + c[K_I, j] * integral[j]
        # A choked fill flow is proportional to the feed pressure: the same push needs 1/fill_gain
        # the open time when the supply has sagged.
        d = 0.5 + u / (2.0 * c[BAND, j] * (fill_gain if u > 0.0 else 1.0))
        # Conditional integration: freeze the integrator while it would push further into saturation.
        saturated = (d >= 1.0 and e_p > 0.0) or (d <= 0.0 and e_p < 0.0)
        if not limited and not saturated:
            integral[j] += e_p * period
        if (c[LOAD_RATE, j] > 0.0 and mode[j] != MODE_FORCE and v_d[j] == 0.0 and abs(e) > c[DELTA, j]
                and not limited):
            # Load estimate (beyond the paper): integral of the position error outside the eq-18
            # dead band while this joint's reference is at rest (a tracking lag is not a load),
            # in force units, bounded, frozen at the pressure limits.
            pushing = (c[GEAR, j] * e > 0.0 and d >= 1.0) or (c[GEAR, j] * e < 0.0 and d <= 0.0)
            if not pushing:
                step = inertia[j] * c[K_X, j] * c[LOAD_RATE, j] * e * period
                load[j] = min(max(load[j] + step, -c[LOAD_LIMIT, j]), c[LOAD_LIMIT, j])
        if adapting and mode[j] != MODE_FORCE:
            # The joint force the measured pressure exerts, less the loads the cascade models.
            applied = (c[D1, j] * p[j] - c[F0, j]) / c[GEAR, j] - bias[j]
            if c[LOAD_RATE, j] > 0.0:
                applied -= load[j]
            _adapt_friction(j, e, v[j], v_d[j], d, limited, applied, c, period, friction_estimate, tracking)
        duty[j] = min(max(d, 0.0), 1.0)


def _joint_choice(value: object, option: str, owner: str = "PwmCascadeController") -> bool | tuple[str, ...]:
    """An option given as true, false or joint names, checked (the names against the plant at reset).

    One name alone is one joint (``--controller-option load_compensation=lift`` gives a string).
    """
    if isinstance(value, bool):
        return value
    if isinstance(value, str) and value:
        return (value,)
    if isinstance(value, (list, tuple)) and all(isinstance(j, str) for j in value):
        return tuple(value)
    raise ParameterError(f"{owner}.{option} = {value!r}: must be true, false, a joint name or a list of joint names")


def follow_grip(mode: np.ndarray, gripping: bool, load: np.ndarray, load_before_grip: np.ndarray) -> bool:
    """Whether a joint grips now (``mode``: the reference's), keeping the load estimate across a grip.

    A grip picks a payload up, a release puts it down: the load estimated before the grip (copied
    into ``load_before_grip`` when it starts) is the one ``load`` goes back to after the release.
    """
    now = bool(np.any(mode == MODE_FORCE))
    if now != gripping:
        if now:
            load_before_grip[:] = load
        else:
            load[:] = load_before_grip
    return now


def joints_using(chosen: bool | tuple[str, ...], plant: Plant, option: str,
                 owner: str = "PwmCascadeController") -> list[bool]:
    """Per joint: whether the option (True, False or joint names) applies to it."""
    if not isinstance(chosen, bool):
        unknown = sorted(set(chosen) - set(plant.joints))
        if unknown:
            raise ParameterError(f"{owner}.{option}: unknown joints {unknown}; allowed: {list(plant.joints)}")
    return [chosen if isinstance(chosen, bool) else j in chosen for j in plant.joints]


def friction_adaptation_rows(prm: Sequence[ActuatorParameters], settings: Sequence[CascadeSettings],
                             delta: np.ndarray, on: np.ndarray) -> tuple[np.ndarray, ...]:
    """The friction adaptation's rows FRICTION_RATE .. STICK_TIME of the constant table, per joint.

    ``on``: 1.0 where a joint adapts, else 0.0 (its rows are then zero). ``delta``: eq 18's dead
    band in [m] or [rad]. Returns the ramp rate [N/s], the step down [N], the ceiling [N], the
    stick speed [m/s] and the stick time [s] (or N m, rad: the joint's units).
    """
    # Ramp Fc omega_n / 8 (a 30 % error taken up in about 2.4 / omega_n: 0.16 s on a 15 rad/s
    # joint, so the pressure loop's lag of a few tens of ms adds little), a step down of 0.1 Fc per
    # crossing of the dead band, up to 2 Fc; the joint counts as stuck below delta omega_n (the
    # speed that closes the dead band's width in 1 / omega_n) for at least 2 / omega_n (a shorter
    # stop is a reversal: with 1 / omega_n the lift learned from the reversals of a stick-slip
    # cycle, docs/physics.md).
    fc = np.array([q.coulomb_friction for q in prm])
    omega = np.array([c.natural_frequency for c in settings])
    return on * fc * omega / 8.0, on * 0.1 * fc, on * 2.0 * fc, on * delta * omega, on * 2.0 / omega


class PwmCascadeController:
    """The paper's cascade: outer position/velocity loop, inner PI pressure loop, PWM duty."""

    name = "pwm_cascade"
    SETTINGS = CascadeSettings
    """Per-joint settings: the model's ``[controllers.<joint>]`` tables (pneumarm.control.registry)."""

    def __init__(self, settings: dict[str, CascadeSettings] | None = None, *,
                 friction_feedforward: bool = True, model_feedforward: bool = True,
                 inertia_feedforward: bool | None = None, bias_feedforward: bool | None = None,
                 inertia: dict[str, float] | None = None, saturation_handling: bool = False,
                 load_compensation: bool | Sequence[str] = False, dead_time_compensation: bool = False,
                 supply_compensation: bool = False, friction_adaptation: bool | Sequence[str] = False) -> None:
        """Create the controller.

        Args:
            settings: Per-joint settings (default: the model's shipped ``[controllers.*]``).
            friction_feedforward: Use eq 18 (False: alpha = 0).
            model_feedforward: Default of the two switches below.
            inertia_feedforward: m_a' from MuJoCo's mass matrix at each sample (False: frozen at
                its value at reset, the paper's decentralised design).
            bias_feedforward: Gravity and Coriolis from MuJoCo's bias forces at each sample
                (False: frozen at reset, a constant load offset like F0).
            inertia: Fixed inertia estimates m_a' by joint in [kg] or [kg m^2], overriding
                MuJoCo's mass matrix.
            saturation_handling: Pressure command limited to [p4, ps1] with the integrator frozen
                there, and a capability-limited approach speed (beyond the paper; module doc).
            load_compensation: Estimate an unmodelled load (a payload) by integrating the position
                error outside the eq-18 dead band (beyond the paper; module doc): True for every
                joint, or the names of the joints that use it.
            dead_time_compensation: Deliver the duty's open time through valves with known
                dynamics (``valve_dynamics``): the lead, the shortest pulse and gap, error
                diffusion (beyond the paper; module doc).
            supply_compensation: Read the pressure feeding each valve (``Measurement.supply``) and,
                when it is below ps1, stretch the fill side of the PWM band by ps1 / supply
                (beyond the paper; module doc).
            friction_adaptation: Adapt the eq-18 feedforward to the joint's actual break-away
                friction (ramped while the joint sticks outside the dead band at rest, stepped
                down when it is pushed through the band), and leave a hold on chamber 1's end
                stop to the stop (beyond the paper; module doc): True for every joint, or the
                names of the joints that use it.
        """
        self.settings = settings
        self.friction_feedforward = friction_feedforward
        self.inertia_feedforward = model_feedforward if inertia_feedforward is None else inertia_feedforward
        self.bias_feedforward = model_feedforward if bias_feedforward is None else bias_feedforward
        self.inertia_override = dict(inertia or {})
        if not isinstance(saturation_handling, bool):
            raise ParameterError(f"PwmCascadeController.saturation_handling = {saturation_handling!r}: must be "
                                 "true or false")
        self.saturation_handling = saturation_handling
        self.load_compensation = _joint_choice(load_compensation, "load_compensation")
        if not isinstance(dead_time_compensation, bool):
            raise ParameterError(f"PwmCascadeController.dead_time_compensation = {dead_time_compensation!r}: must "
                                 "be true or false")
        self.dead_time_compensation = dead_time_compensation
        if not isinstance(supply_compensation, bool):
            raise ParameterError(f"PwmCascadeController.supply_compensation = {supply_compensation!r}: must be "
                                 "true or false")
        self.supply_compensation = supply_compensation
        self.friction_adaptation = _joint_choice(friction_adaptation, "friction_adaptation")
        self._supply = np.zeros(0)

    def filter_cutoffs(self, plant: Plant) -> dict[str, float]:
        """Cut-off f_s in [Hz] of the paper's first-order velocity and pressure filters, by joint.

        They are part of this controller (the paper's Fig 3), so ``settings`` (and ``--set
        controller.<joint>.filter_cutoff``) set them; the simulator's sensor front end applies them.
        """
        settings = self.settings if self.settings is not None else plant.cascades
        return {j: settings[j].filter_cutoff for j in plant.joints if j in settings}

    def reset(self, plant: Plant, measurement: Measurement, reference: Reference, hold_preset: bool) -> None:
        s = plant.cascade_settings(self.settings, "PwmCascadeController")
        unknown = sorted(set(self.inertia_override) - set(plant.joints))
        if unknown:
            raise ParameterError(f"PwmCascadeController.inertia: unknown joints {unknown}; "
                                 f"allowed: {list(plant.joints)}")
        prm = [plant.parameters[j] for j in plant.joints]
        gains = [outer_loop_gains(c.natural_frequency, c.damping_ratio) for c in s]
        self.k_x = np.array([g[0] for g in gains])
        self.k_v = np.array([g[1] for g in gains])
        self.k_i = np.array([c.integral_gain for c in s])
        self.band = np.array([c.pwm_band for c in s])
        scale = [c.friction_feedforward_scale if self.friction_feedforward else 0.0 for c in s]
        self.alpha_fc = np.array([a * q.coulomb_friction for a, q in zip(scale, prm)])
        self.delta = np.array([c.friction_feedforward_threshold for c in s])
        self.gear = np.asarray(plant.gears, dtype=float)
        self.f0 = np.array([q.holding_force_offset() for q in prm])
        self.d1 = np.array([q.controlled_displacement for q in prm])
        self.period = plant.control_period
        self.p_low = np.array([q.atmospheric_pressure for q in prm])
        self.p_high = np.array([q.supply_pressure for q in prm])
        saturation = np.full(len(prm), 1.0 if self.saturation_handling else 0.0)
        # Load estimate: integral rate omega_n / 2 (Routh: k_v k_x = 2 omega_n^3 > k_x omega_n / 2,
        # the loop stays stable and damped; omega_n / 5 was too slow to carry a 0.3 kg block
        # within a 0.6 s hold); bounded by a quarter of chamber 1's force range (p4 to ps1).
        uses = joints_using(self.load_compensation, plant, "load_compensation")
        load_rate = np.array([c.natural_frequency / 2.0 if use else 0.0 for c, use in zip(s, uses)])
        load_limit = np.array([0.25 * q.controlled_displacement * (q.supply_pressure - q.atmospheric_pressure)
                               for q in prm])
        aware = np.full(len(prm), 1.0 if self.supply_compensation else 0.0)
        adapted = joints_using(self.friction_adaptation, plant, "friction_adaptation")
        # Friction adaptation: friction_adaptation_rows. With it a hold on the end of travel where
        # chamber 1 holds only its dead volume is left to the stop (END_POSITION): there one open
        # period of a slow valve moves p1 by more than the friction can hold, so the pressure loop
        # kicks the piston off the stop (docs/physics.md).
        fc = np.array([q.coulomb_friction for q in prm])
        on = np.array([1.0 if use else 0.0 for use in adapted])
        self.constants = np.array([self.k_x, self.k_v, self.k_i, self.band, self.alpha_fc, self.delta, self.gear,
                                   self.f0, self.d1, self.p_low, self.p_high, saturation, load_rate, load_limit,
                                   aware, *friction_adaptation_rows(prm, s, self.delta, on),
                                   np.array([q.reference_position for q in prm])])
        self.friction_estimate = np.where(on > 0.0, np.minimum(self.alpha_fc, 2.0 * fc), self.alpha_fc)
        self.tracking = np.zeros((3, len(prm)))
        # The simulator updates this array in place at every sample (the native loop too).
        self._supply = measurement.supply if len(measurement.supply) == len(prm) else self.p_high.copy()
        self.load = np.zeros(len(plant.joints))
        self._load_before_grip = self.load.copy()
        self._gripping = bool(np.any(reference.mode == MODE_FORCE))
        self.integral = np.zeros(len(plant.joints))
        self.dead_times = dead_time_table(prm) if self.dead_time_compensation else np.zeros((9, len(prm)))
        self.carry = np.zeros(len(plant.joints))
        self.held = np.zeros(len(plant.joints))
        self.run_length = np.full(len(plant.joints), 1e9)  # the valve at rest: free to open
        self._override = np.array([self.inertia_override.get(j, math.nan) for j in plant.joints])
        self._any_override = bool(np.any(~np.isnan(self._override)))
        self._inertia = np.where(np.isnan(self._override), measurement.inertia, self._override)
        self._bias = measurement.bias_force.copy()
        if hold_preset:
            for j, q in enumerate(prm):
                p_c = (self.gear[j] * self._bias[j] + self.f0[j]) / self.d1[j]
                u_hold = (hold_duty(q, p_c) - 0.5) * 2.0 * self.band[j]
                self.integral[j] = u_hold / self.k_i[j] if self.k_i[j] > 0 else 0.0

    def compute(self, time: float, reference: Reference, measurement: Measurement, duty: np.ndarray) -> None:
        if self.load_compensation:
            self._gripping = follow_grip(reference.mode, self._gripping, self.load, self._load_before_grip)
        inertia, bias = self._inertia, self._bias
        if self.bias_feedforward:
            bias = measurement.bias_force
        if self.inertia_feedforward:
            if self._any_override:
                np.copyto(inertia, measurement.inertia, where=np.isnan(self._override))
            else:
                inertia = measurement.inertia
        _cascade(reference.position, reference.velocity, reference.acceleration, reference.mode,
                 reference.force, measurement.position, measurement.velocity, measurement.pressure,
                 inertia, bias, self.constants, self.period, self.integral, duty, self.load, self._supply,
                 self.friction_estimate, self.tracking)
        if self.dead_time_compensation:
            _compensate_dead_time(time, duty, self.dead_times, self.carry, self.held, self.run_length)

    def native_kernel(self) -> NativeKernel:
        """The compiled form of :meth:`compute` for the native loop (``docs/native-loop.md``).

        The state tuple holds this controller's own arrays (updated in place); the grip flag
        lives in an array while the chunk runs and is copied back by ``finish``.
        """
        flags = np.array([1.0 if self.load_compensation else 0.0, 1.0 if self._gripping else 0.0,
                          1.0 if self.bias_feedforward else 0.0, 1.0 if self.inertia_feedforward else 0.0,
                          1.0 if self._any_override else 0.0, 1.0 if self.dead_time_compensation else 0.0])

        def finish() -> None:
            self._gripping = bool(flags[1])

        state = (self.constants, self.period, self.integral, self.load, self._load_before_grip, self._inertia,
                 self._bias, self._override, flags, self.dead_times, self.carry, self.held, self.run_length,
                 self._supply, self.friction_estimate, self.tracking)
        return NativeKernel(_cascade_native, state, finish)


CascadeState: TypeAlias = tuple[np.ndarray, float, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                               np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                               np.ndarray, np.ndarray]
"""The native kernel's state: constants, control period [s], integral, load, load before the grip,
inertia, bias force, inertia override, the flags, the dead-time compensation's table, carried
open time, held duty and run length, the measured supply, and the friction adaptation's estimate
[N] or [N m] and its tracking (side of the dead band seen last, time stuck [s], held on the end stop) (see
:meth:`PwmCascadeController.native_kernel`)."""


@njit(cache=True)
def _cascade_native(time: float, x_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray, mode: np.ndarray,
                    force: np.ndarray, position: np.ndarray, velocity: np.ndarray, pressure: np.ndarray,
                    velocity_raw: np.ndarray, pressure_raw: np.ndarray, inertia_measured: np.ndarray,
                    bias_measured: np.ndarray, duty: np.ndarray, state: CascadeState) -> None:
    """:meth:`PwmCascadeController.compute` over arrays (the native loop's kernel)."""
    (constants, period, integral, load, load_before, inertia, bias, override, flags, dead_times, carry, held,
     run_length, supply, friction_estimate, tracking) = state
    if flags[0] > 0.0:
        gripping = 0.0
        for j in range(mode.shape[0]):
            if mode[j] == MODE_FORCE:
                gripping = 1.0
        if gripping != flags[1]:
            if gripping > 0.0:
                load_before[:] = load
            else:
                load[:] = load_before
            flags[1] = gripping
    bias_used = bias_measured if flags[2] > 0.0 else bias
    inertia_used = inertia
    if flags[3] > 0.0:
        if flags[4] > 0.0:
            for j in range(inertia.shape[0]):
                if math.isnan(override[j]):
                    inertia[j] = inertia_measured[j]
        else:
            inertia_used = inertia_measured
    _cascade(x_d, v_d, a_d, mode, force, position, velocity, pressure, inertia_used, bias_used, constants, period,
             integral, duty, load, supply, friction_estimate, tracking)
    if flags[5] > 0.0:
        _compensate_dead_time(time, duty, dead_times, carry, held, run_length)
