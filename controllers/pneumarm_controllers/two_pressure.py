"""Controllers that command both chambers: the two-pressure cascade and a low-switching hold.

Both command every valve of a joint (``valve_commands = True``, :mod:`pneumarm.control.protocol`)
and serve every circuit (docs/physics.md, "Valve circuits").

:class:`TwoPressureCascadeController` is the cascade "varying two pressures" the paper argues
against (section 3.2.2): the paper's outer loop (eq 17, with the eq-18 friction feedforward)
gives the joint force F, and the inner loop is a PI on the force the two chambers make,
expressed in chamber-1 pressure units::

    F_a = gear F                                     (actuator force command)
    e_p = (F_a - D1 (p1 - p4) + D2 (p2 - p4)) / D1   (pressure-difference error) [Pa]
    s = (e_p + k_i integral(e_p)) / h                (signed valve command, h the PWM band)
    s_m = (p_m - (p1 + p2)/2) / h                    (mean-pressure command, p_m = (ps1 + p4)/2)

and the valves get, per circuit: ``paper`` duty 1/2 + s/2 (with p2 = ps2 this is the paper's
cascade exactly); ``two_3way`` duties 1/2 + (s + s_m)/2 and 1/2 + (-s + s_m)/2 (each 3-way
valve, Shen & Goldfarb 2006); ``closed_center_53`` and ``proportional_53`` the spool command s;
``four_22`` s + s_m on chamber 1 and -s + s_m on chamber 2 (independent valves also hold the
mean pressure). Every command is clipped to its range, with conditional integration.

:class:`HoldController` adds a dead-band hold with re-engagement to that cascade: once a joint
whose reference is at rest is within ``hold_band`` of it and slower than ``hold_speed``, its
valves close (command 0: a closed centre traps the air, so the joint holds without switching)
and the integrator freezes; it re-engages when the error leaves ``release_band`` or the
reference moves; a joint in force mode (a gripper gripping) holds once its pressure-difference
error is within ``force_hold_band`` and re-engages outside ``force_release_band``. It is the
"hold" idea (every valve closed) of the seven-mode four-valve sliding controller of S. Hodgson,
M. Q. Le, M. Tavakoli and M. T. Pham, "Improved tracking and switching performance of an
electro-pneumatic positioning system", Mechatronics 22(1), 2012, reduced to a dead-band rule
(the modes in between are the cascade's PWM). The hold needs a circuit that can close a chamber
(``closed_center_53``, ``four_22``, ``proportional_53``); on a 3-way valve it keeps the cascade.

``dead_time_compensation=True`` (both controllers; off by default) delivers each valve command's
open time through valves with known dead times and travel, as the paper cascade's option does
(:mod:`pneumarm_controllers.pwm_cascade`, docs/physics.md "Valve dynamics"): at each carrier
start the command's open time |u| T_c becomes the pulse that delivers it, with the remainder
carried to the next period. A closed-centre spool's command, and each chamber's command of a
``four_22`` valve pair, is signed: the compensation acts on |u| and keeps the side sgn(u) for the
period; a command on the other side drops the time carried for the old one (it was owed to the
other port). A holding joint's valves close at once and carry nothing. Circuits with valve
dynamics: ``paper``, ``two_3way`` and ``four_22`` (each chamber's valves compensated on their
own) and ``closed_center_53``.

``friction_adaptation=True`` (both controllers; off by default; True or a list of joints) makes
eq 18's alpha Fc an estimate F_hat with the paper cascade's law
(:mod:`pneumarm_controllers.pwm_cascade`): ramped while the joint sticks outside the dead band
with its reference at rest, set from the force that broke it away (here the force both
chambers make, ``gear (D1 (p1 - p4) - D2 (p2 - p4)) - F_bias``), stepped down by 0.1 Fc when it is
pushed through the band to the other side. A friction below the model's makes the fixed eq-18
step overshoot the band and hunt (the arm's extend with slow valves at 0.7 Fc, docs/physics.md);
one above it leaves the joint stuck outside the band (no outer integral). A holding joint does not
adapt: its valves are closed, so a still joint outside the band is not stuck on friction. The
cascade's end-stop hold is not taken over: the closed centre holds.

``load_compensation=True`` (both controllers; off by default; True, a joint name or a list) adds
the paper cascade's load estimate to the joint force: the position error integrated outside the
dead band while the reference is at rest, at ``m' k_x omega_n / 2``, bounded by a quarter of
chamber 1's force range, frozen while the signed command is saturated the way it would push and
while the joint holds; a release restores the estimate held before the grip. The breaking force
the friction adaptation reads is then taken less the load estimate, as in the cascade.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pneumarm import _validate as v
from pneumarm.actuator.parameters import CascadeSettings
from pneumarm.control.gains import outer_loop_gains
from pneumarm.control.protocol import MODE_FORCE, MODE_VENT, Measurement, Plant, Reference
from pneumarm.errors import ParameterError
from pneumarm_controllers.pwm_cascade import (
    _CARRIER_GUARD,
    COMP_ON,
    COMP_PERIOD,
    DELTA,
    FRICTION_HIGH,
    FRICTION_RATE,
    GEAR,
    STICK_TIME,
    _adapt_friction,
    _compensate_dead_time,
    _joint_choice,
    dead_time_table,
    follow_grip,
    friction_adaptation_rows,
    joints_using,
)

__all__ = ["HoldController", "TwoPressureCascadeController"]

_CLOSING = ("closed_center_53", "four_22", "proportional_53")
_SIGNED = ("closed_center_53", "four_22")
"""Circuits whose compensated commands are signed (a fill or a vent side per period)."""
_PER_CHAMBER = ("two_3way", "four_22")
"""Circuits whose chamber 2 has valves of its own (the second command column)."""


class TwoPressureCascadeController:
    """The paper's outer loop on a pressure-difference (two-chamber force) inner loop."""

    name = "two_pressure_cascade"
    valve_commands = True
    SETTINGS = CascadeSettings
    """Per-joint settings: the model's ``[controllers.<joint>]`` tables (the paper cascade's)."""

    def __init__(self, settings: dict[str, CascadeSettings] | None = None, *,
                 friction_feedforward: bool = True, mean_pressure: float | None = None,
                 dead_time_compensation: bool = False, friction_adaptation: bool | Sequence[str] = False,
                 load_compensation: bool | Sequence[str] = False) -> None:
        """Create the controller.

        Args:
            settings: Per-joint settings (default: the model's shipped ``[controllers.*]``).
            friction_feedforward: Use eq 18 (False: alpha = 0).
            mean_pressure: Target of the mean chamber pressure p_m in [Pa] (two_3way and four_22;
                None: (ps1 + p4) / 2 of each joint).
            dead_time_compensation: Deliver each command's open time through valves with known
                dead times and travel (module doc; joints without valve dynamics are untouched).
            friction_adaptation: Adapt eq 18's feedforward to the joint's actual friction (module
                doc): True for every joint, or the names of the joints that use it.
            load_compensation: Estimate an unmodelled load (a payload) with the paper cascade's
                law (module doc): True for every joint, or the names of the joints that use it.
        """
        if not isinstance(dead_time_compensation, bool):
            raise ParameterError(f"{type(self).__name__}.dead_time_compensation = {dead_time_compensation!r}: "
                                 "must be true or false")
        self.dead_time_compensation = dead_time_compensation
        self.friction_adaptation = _joint_choice(friction_adaptation, "friction_adaptation", type(self).__name__)
        self.load_compensation = _joint_choice(load_compensation, "load_compensation", type(self).__name__)
        self.settings = settings
        self.friction_feedforward = friction_feedforward
        self.mean_pressure = None if mean_pressure is None else v.positive(
            "TwoPressureCascadeController", "mean_pressure", mean_pressure)

    def filter_cutoffs(self, plant: Plant) -> dict[str, float]:
        """Cut-off f_s in [Hz] of the velocity and pressure filters, by joint (the cascade's)."""
        settings = self.settings if self.settings is not None else plant.cascades
        return {j: settings[j].filter_cutoff for j in plant.joints if j in settings}

    def reset(self, plant: Plant, measurement: Measurement, reference: Reference, hold_preset: bool) -> None:
        s = plant.cascade_settings(self.settings, type(self).__name__)
        prm = [plant.parameters[j] for j in plant.joints]
        gains = [outer_loop_gains(c.natural_frequency, c.damping_ratio) for c in s]
        self.k_x = np.array([g[0] for g in gains])
        self.k_v = np.array([g[1] for g in gains])
        self.k_i = np.array([c.integral_gain for c in s])
        self.band = np.array([c.pwm_band for c in s])
        self.alpha_fc = np.array([(c.friction_feedforward_scale if self.friction_feedforward else 0.0)
                                  * q.coulomb_friction for c, q in zip(s, prm)])
        self.delta = np.array([c.friction_feedforward_threshold for c in s])
        self.gear = np.asarray(plant.gears, dtype=float)
        on = np.array(joints_using(self.friction_adaptation, plant, "friction_adaptation", type(self).__name__),
                      dtype=float)
        # The cascade kernel's constant table, with only the rows its adaptation reads.
        self.adaptation = np.zeros((STICK_TIME + 1, len(prm)))
        self.adaptation[DELTA], self.adaptation[GEAR] = self.delta, self.gear
        self.adaptation[FRICTION_RATE:STICK_TIME + 1] = friction_adaptation_rows(prm, s, self.delta, on)
        self.adapting = on > 0.0
        self.friction_estimate = np.where(self.adapting, np.minimum(self.alpha_fc, self.adaptation[FRICTION_HIGH]),
                                          self.alpha_fc)
        self.tracking = np.zeros((3, len(prm)))
        # Load estimate: the cascade's rate omega_n / 2 and bound, a quarter of chamber 1's force range.
        loaded = joints_using(self.load_compensation, plant, "load_compensation", type(self).__name__)
        self.load_rate = np.array([c.natural_frequency / 2.0 if use else 0.0 for c, use in zip(s, loaded)])
        self.load_limit = np.array([0.25 * q.controlled_displacement * (q.supply_pressure - q.atmospheric_pressure)
                                    for q in prm])
        self.load = np.zeros(len(prm))
        self._load_before_grip = self.load.copy()
        self._gripping = bool(np.any(reference.mode == MODE_FORCE))
        self.d1 = np.array([q.controlled_displacement for q in prm])
        self.d2 = np.array([q.regulated_displacement for q in prm])
        self.p4 = np.array([q.atmospheric_pressure for q in prm])
        self.mean = np.array([self.mean_pressure if self.mean_pressure is not None
                              else 0.5 * (q.supply_pressure + q.atmospheric_pressure) for q in prm])
        self.circuits = tuple(plant.circuit(j) for j in range(len(plant.joints)))
        self.period = plant.control_period
        self.integral = np.zeros(len(plant.joints))
        self.error = np.zeros(len(plant.joints))  # the last pressure-difference error e_p [Pa]
        self.bias = measurement.bias_force.copy()
        n = len(plant.joints)
        # One table per command column: chamber 1's valves (or the spool), chamber 2's own valves.
        self.dead_times = np.zeros((2, 9, n))
        if self.dead_time_compensation:
            self.dead_times[0] = dead_time_table(prm)
            if any(c in _PER_CHAMBER for c in self.circuits):
                self.dead_times[1] = self.dead_times[0]
                for j, circuit in enumerate(self.circuits):
                    if circuit not in _PER_CHAMBER:
                        self.dead_times[1, COMP_ON, j] = 0.0
        self.carry, self.held, self.run_length = np.zeros((2, n)), np.zeros((2, n)), np.zeros((2, n))
        self.side = np.ones((2, n))  # each signed command's side of this period, by column
        self._signed_joints = np.array([c in _SIGNED for c in self.circuits])
        self._column = np.zeros(n)

    def _signed(self, j: int, reference: Reference, m: Measurement, bias: float) -> tuple[float, float]:
        """(s, s_m) of joint ``j``: the pressure-difference and the mean-pressure commands [-]."""
        e = 0.0
        if reference.mode[j] == MODE_FORCE:
            force = reference.force[j]
        else:
            e = reference.position[j] - m.position[j]
            friction = self.friction_estimate[j] * np.sign(e) if abs(e) > self.delta[j] else 0.0
            force = m.inertia[j] * (reference.acceleration[j] + self.k_v[j] * (reference.velocity[j] - m.velocity[j])
                                    + self.k_x[j] * e) + friction + bias + self.load[j]
        made = self.d1[j] * (m.pressure[j] - self.p4[j]) - self.d2[j] * (m.pressure2[j] - self.p4[j])
        e_p = (self.gear[j] * force - made) / self.d1[j]
        self.error[j] = e_p
        s = (e_p + self.k_i[j] * self.integral[j]) / self.band[j]
        if not ((s >= 1.0 and e_p > 0.0) or (s <= -1.0 and e_p < 0.0)):
            self.integral[j] += e_p * self.period
        if reference.mode[j] != MODE_FORCE and self.load_rate[j] > 0.0:
            self._estimate_load(j, e, reference, m, s)
        if self.adapting[j] and reference.mode[j] != MODE_FORCE:
            # The joint force both chambers make beyond the modelled loads; the signed command
            # as the cascade's duty 1/2 + s/2 (saturated at s = +-1).
            applied = self.gear[j] * made - bias - self.load[j]
            _adapt_friction(j, e, m.velocity[j], reference.velocity[j],
                            0.5 + 0.5 * s, False, applied, self.adaptation, self.period,
                            self.friction_estimate, self.tracking)
        s_m = (self.mean[j] - 0.5 * (m.pressure[j] + m.pressure2[j])) / self.band[j]
        return s, s_m

    def _estimate_load(self, j: int, e: float, reference: Reference, m: Measurement, s: float) -> None:
        """The cascade's load estimate: the position error ``e`` integrated outside the band at rest (module doc)."""
        if reference.velocity[j] != 0.0 or abs(e) <= self.delta[j]:
            return
        pushing = (self.gear[j] * e > 0.0 and s >= 1.0) or (self.gear[j] * e < 0.0 and s <= -1.0)
        if not pushing:
            step = m.inertia[j] * self.k_x[j] * self.load_rate[j] * e * self.period
            self.load[j] = min(max(self.load[j] + step, -self.load_limit[j]), self.load_limit[j])

    def _track_grip(self, reference: Reference) -> None:
        """A grip picks a payload up, a release puts it down: back to the load estimated before the grip."""
        self._gripping = follow_grip(reference.mode, self._gripping, self.load, self._load_before_grip)

    def compute(self, time: float, reference: Reference, measurement: Measurement, command: np.ndarray) -> None:
        self._track_grip(reference)
        self._command(time, reference, measurement, command)

    def _command(self, time: float, reference: Reference, measurement: Measurement, command: np.ndarray) -> None:
        """Every joint's valve commands, once the grip has been followed."""
        for j, circuit in enumerate(self.circuits):
            if reference.mode[j] == MODE_VENT:
                self.integral[j] = 0.0
                command[j, 0] = 0.0 if circuit in ("paper", "two_3way") else -1.0
                command[j, 1] = 0.0 if circuit == "two_3way" else 1.0
                continue
            s, s_m = self._signed(j, reference, measurement, measurement.bias_force[j])
            _write(command, j, circuit, s, s_m)
        if self.dead_time_compensation:
            self._compensate(time, command)

    def _compensate(self, time: float, command: np.ndarray) -> None:
        """Turn each compensated valve command into the pulse that delivers its open time (module doc)."""
        for column in (0, 1):
            table = self.dead_times[column]
            if not table[COMP_ON].any():
                continue
            signed = self._signed_joints
            values = command[:, column]
            for j in np.flatnonzero(signed & (table[COMP_ON] > 0.0)):
                phase = time / table[COMP_PERIOD, j]
                if abs(phase - np.floor(phase + 0.5)) <= _CARRIER_GUARD and values[j] != 0.0:
                    side = 1.0 if values[j] > 0.0 else -1.0
                    if side != self.side[column, j]:  # owed to the other port
                        self.carry[column, j] = 0.0
                        self.side[column, j] = side
            self._column[:] = np.where(signed, np.abs(values), values)
            _compensate_dead_time(time, self._column, table, self.carry[column], self.held[column],
                                  self.run_length[column])
            on = table[COMP_ON] > 0.0
            command[on, column] = np.where(signed, self.side[column] * self._column, self._column)[on]

    def _release(self, j: int) -> None:
        """Close joint ``j``'s compensated valves now, owing nothing."""
        self.carry[:, j] = self.held[:, j] = 0.0


def _write(command: np.ndarray, j: int, circuit: str, s: float, s_m: float) -> None:
    """Joint ``j``'s valve commands for the signed difference command ``s`` and mean command ``s_m``."""
    if circuit == "paper":
        command[j, 0] = min(max(0.5 + 0.5 * s, 0.0), 1.0)
    elif circuit == "two_3way":
        command[j, 0] = min(max(0.5 + 0.5 * (s + s_m), 0.0), 1.0)
        command[j, 1] = min(max(0.5 + 0.5 * (-s + s_m), 0.0), 1.0)
    elif circuit == "four_22":
        command[j, 0] = min(max(s + s_m, -1.0), 1.0)
        command[j, 1] = min(max(-s + s_m, -1.0), 1.0)
    else:  # one spool on both chambers
        command[j, 0] = min(max(s, -1.0), 1.0)


class HoldController(TwoPressureCascadeController):
    """The two-pressure cascade with a dead-band hold: valves closed in tolerance, re-engaged outside a band."""

    name = "hold"

    def __init__(self, settings: dict[str, CascadeSettings] | None = None, *, friction_feedforward: bool = True,
                 mean_pressure: float | None = None, hold_band: float = 2e-4, release_band: float = 4e-4,
                 hold_speed: float = 5e-3, force_hold_band: float = 2e3, force_release_band: float = 6e3,
                 dead_time_compensation: bool = False, friction_adaptation: bool | Sequence[str] = False,
                 load_compensation: bool | Sequence[str] = False) -> None:
        """Create the controller.

        Args:
            settings, friction_feedforward, mean_pressure, dead_time_compensation, friction_adaptation,
                load_compensation: As :class:`TwoPressureCascadeController`.
            hold_band: |e| below which a joint at rest closes its valves, in [m] or [rad] (default
                0.2 mm: within the arm's 0.5 mm and 0.2 deg = 3.5 mrad tolerances).
            release_band: |e| above which a holding joint re-engages, in [m] or [rad] (>= hold_band).
            hold_speed: |v| below which a joint may start holding, in [m/s] or [rad/s].
            force_hold_band: |e_p| below which a joint in force mode (a gripper gripping) closes
                its valves, in [Pa].
            force_release_band: |e_p| above which it re-engages, in [Pa] (>= force_hold_band).
        """
        super().__init__(settings, friction_feedforward=friction_feedforward, mean_pressure=mean_pressure,
                         dead_time_compensation=dead_time_compensation, friction_adaptation=friction_adaptation,
                         load_compensation=load_compensation)
        self.hold_band = v.positive("HoldController", "hold_band", hold_band)
        self.release_band = v.positive("HoldController", "release_band", release_band)
        if release_band < hold_band:
            raise ParameterError(f"HoldController.release_band = {release_band!r}: must be >= hold_band "
                                 f"({hold_band!r})")
        self.hold_speed = v.positive("HoldController", "hold_speed", hold_speed)
        self.force_hold_band = v.positive("HoldController", "force_hold_band", force_hold_band)
        self.force_release_band = v.positive("HoldController", "force_release_band", force_release_band)
        if force_release_band < force_hold_band:
            raise ParameterError(f"HoldController.force_release_band = {force_release_band!r}: must be >= "
                                 f"force_hold_band ({force_hold_band!r})")

    def reset(self, plant: Plant, measurement: Measurement, reference: Reference, hold_preset: bool) -> None:
        super().reset(plant, measurement, reference, hold_preset)
        self.holding = np.zeros(len(plant.joints), dtype=bool)

    def compute(self, time: float, reference: Reference, measurement: Measurement, command: np.ndarray) -> None:
        self._track_grip(reference)  # before the copies: a grip's change of the load is not undone below
        before = self.integral.copy()
        estimate, load = self.friction_estimate.copy(), self.load.copy()
        self._command(time, reference, measurement, command)
        for j, circuit in enumerate(self.circuits):
            if circuit not in _CLOSING or reference.mode[j] == MODE_VENT:
                self.holding[j] = False
                continue
            if reference.mode[j] == MODE_FORCE:  # hold the grip force's pressure difference
                e_p = abs(self.error[j])
                self.holding[j] = e_p <= self.force_release_band if self.holding[j] else e_p < self.force_hold_band
            else:
                e = abs(reference.position[j] - measurement.position[j])
                at_rest = reference.velocity[j] == 0.0 and reference.acceleration[j] == 0.0
                if self.holding[j]:
                    self.holding[j] = at_rest and e <= self.release_band
                else:
                    self.holding[j] = (at_rest and e < self.hold_band
                                       and abs(measurement.velocity[j]) < self.hold_speed)
            if self.holding[j]:
                command[j, 0] = command[j, 1] = 0.0
                self.integral[j] = before[j]  # frozen while holding
                self.friction_estimate[j] = estimate[j]  # closed valves: stillness is not a stick
                self.load[j] = load[j]  # nor an offset a load makes
                self.tracking[1, j] = 0.0
                self._release(j)
