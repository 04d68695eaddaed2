"""Run-time health of a simulation: a native per-period check and MuJoCo's own warnings.

:func:`check_state` is a numba function over plain arrays, called by
:meth:`pneumarm.simulation.simulator.Simulator.step` after every control period (and callable from compiled
code). It finds the first of these failures and returns its code, the index it concerns and the
offending value; :class:`HealthLimits` holds the arrays it compares against, and
:func:`failure_message` turns a failure into the text of a :class:`~pneumarm.errors.SimulationError`.

- non-finite ``qpos``, ``qvel`` or ``act``;
- a non-finite smooth acceleration ``qacc_smooth`` (a force or an inertia that is not a number:
  MuJoCo 4.1's constraint solver then keeps its warm start instead of raising BADQACC, so the
  state stays finite while the joints no longer follow the forces);
- a MuJoCo warning counter (``d.warning[i].number``: bad qpos, qvel, qacc, ctrl, full contact
  or constraint buffers, ...) that moved during the period;
- simulated time that did not advance by the period (MuJoCo resets the data after a
  divergence, so time jumps back);
- a chamber pressure outside [p_atm, p_supply] by more than :data:`PRESSURE_TOLERANCE` of the
  span p_supply - p_atm;
- a limited joint past its range by more than :data:`LIMIT_TOLERANCE`.

:class:`WarningLog` replaces MuJoCo's process-global warning handler (which prints to stdout and
appends to ``MUJOCO_LOG.TXT`` in the current folder) while any simulator is open, and routes each
message to the thread that raised it, from where the simulator collects it into its
``warnings`` list.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from numba import njit

from pneumarm._hook import SharedInstall
from pneumarm.actuator.activation import DYN_TAG, SUPPLY_TAG
from pneumarm.actuator.parameters import PRESSURE_TOLERANCE

__all__ = ["CHECKS", "LIMIT_TOLERANCE", "PRESSURE_TOLERANCE", "HealthLimits", "WarningLog",
           "check_duties", "check_state", "failure_message"]

OK, NON_FINITE_QPOS, NON_FINITE_QVEL, NON_FINITE_ACT, MUJOCO_WARNING, TIME, PRESSURE_LOW, PRESSURE_HIGH, \
    JOINT_LIMIT, NON_FINITE_FORCE = range(10)
CHECKS = ("ok", "non-finite qpos", "non-finite qvel", "non-finite act", "MuJoCo warning",
          "time not advancing", "chamber pressure below atmosphere", "chamber pressure above supply",
          "joint past its limit", "non-finite force")
"""Name of each check, indexed by the code :func:`check_state` returns."""


LIMIT_TOLERANCE = {"slide": 5e-3, "hinge": math.radians(3.0)}
"""Allowed penetration of a joint past its range: 5 mm (slide), 3 deg (hinge). MuJoCo's joint
limits are soft constraints, so a joint driven into its stop overshoots a little: the shipped
arm at full duty reaches 0.62 mm / 0.23 deg, and 2.1 mm / 1.5 deg with every supply at the
highest accepted 16 bar gauge (docs/physics.md, "Health checks")."""

TIME_ADVANCE = 0.5
"""A period counts as advanced when time grew by at least this fraction of it [-]."""


@njit(cache=True)
def check_state(time_before: float, time_after: float, min_advance: float, qpos: np.ndarray,
                qvel: np.ndarray, act: np.ndarray, qacc_smooth: np.ndarray, warnings: np.ndarray,
                warnings_before: np.ndarray,
                pressure_index: np.ndarray, pressure_low: np.ndarray, pressure_high: np.ndarray,
                limit_index: np.ndarray, limit_low: np.ndarray, limit_high: np.ndarray
                ) -> tuple[int, int, float]:
    """The first failed check of the state after a control period, as (code, index, value).

    Args:
        time_before, time_after: Simulated time at the start and end of the period in [s].
        min_advance: Least time the period must have advanced in [s].
        qpos, qvel, act: MuJoCo's state arrays.
        qacc_smooth: MuJoCo's unconstrained acceleration of the period's last physics step.
        warnings: MuJoCo's warning counters (``d.warning.number``).
        warnings_before: The counters at the start of the period; updated to ``warnings``.
        pressure_index: Index of each chamber pressure in ``act``.
        pressure_low, pressure_high: Allowed pressure range of each chamber in [Pa].
        limit_index: qpos index of each limited joint.
        limit_low, limit_high: Allowed position range of each limited joint in [m] or [rad].

    Returns:
        ``(code, index, value)``: code 0 (:data:`OK`) when every check passes; otherwise the
        check's code (see :data:`CHECKS`), the array index it concerns (qpos/qvel/act/qacc_smooth element,
        warning kind, chamber or limited joint; -1 for time) and the offending value.
    """
    for i in range(qpos.shape[0]):
        if not math.isfinite(qpos[i]):
            return NON_FINITE_QPOS, i, qpos[i]
    for i in range(qvel.shape[0]):
        if not math.isfinite(qvel[i]):
            return NON_FINITE_QVEL, i, qvel[i]
    for i in range(act.shape[0]):
        if not math.isfinite(act[i]):
            return NON_FINITE_ACT, i, act[i]
    for i in range(qacc_smooth.shape[0]):
        if not math.isfinite(qacc_smooth[i]):
            return NON_FINITE_FORCE, i, qacc_smooth[i]
    for i in range(warnings.shape[0]):
        if warnings[i] != warnings_before[i]:
            count = warnings[i] - warnings_before[i]
            warnings_before[i] = warnings[i]
            return MUJOCO_WARNING, i, float(count)
    if not time_after >= time_before + min_advance:
        return TIME, -1, time_after
    for j in range(pressure_index.shape[0]):
        p = act[pressure_index[j]]
        if p < pressure_low[j]:
            return PRESSURE_LOW, j, p
        if p > pressure_high[j]:
            return PRESSURE_HIGH, j, p
    for j in range(limit_index.shape[0]):
        q = qpos[limit_index[j]]
        if q < limit_low[j] or q > limit_high[j]:
            return JOINT_LIMIT, j, q
    return OK, -1, 0.0


@njit(cache=True)
def check_duties(duty: np.ndarray) -> int:
    """Index of the first duty that is not a finite number in [0, 1], or -1."""
    for j in range(duty.shape[0]):
        if not (0.0 <= duty[j] <= 1.0):  # also false for NaN
            return j
    return -1


@dataclass(frozen=True)
class HealthLimits:
    """What :func:`check_state` compares against, for one model.

    Attributes:
        chambers: Pneumatic joint name per chamber.
        pressure_index: Index of each chamber pressure p1 in ``data.act``.
        pressure_low, pressure_high: Allowed p1 range per chamber in [Pa] (tolerance included).
        atmospheric, supply: p_atm and p_supply per chamber in [Pa] (for messages).
        limited_joints: Name of each limited slide or hinge joint.
        limit_index: qpos index of each limited joint.
        limit_low, limit_high: Allowed range per limited joint in [m] or [rad] (tolerance included).
        range_low, range_high: The joint's own range in [m] or [rad] (for messages).
        limit_units: "m" or "rad" per limited joint.
        pressure_tolerance: The allowed pressure excursion as a fraction of p_supply - p_atm [-].
    """

    chambers: tuple[str, ...]
    pressure_index: np.ndarray
    pressure_low: np.ndarray
    pressure_high: np.ndarray
    atmospheric: np.ndarray
    supply: np.ndarray
    limited_joints: tuple[str, ...]
    limit_index: np.ndarray
    limit_low: np.ndarray
    limit_high: np.ndarray
    range_low: np.ndarray
    range_high: np.ndarray
    limit_units: tuple[str, ...]
    pressure_tolerance: float = PRESSURE_TOLERANCE

    @classmethod
    def of(cls, pneumatic: Any, pressure_tolerance: float = PRESSURE_TOLERANCE) -> HealthLimits:
        """The limits of a :class:`pneumarm.model.loader.PneumaticModel`.

        Args:
            pneumatic: The model.
            pressure_tolerance: Allowed pressure excursion beyond [p_atm, p_supply] as a
                fraction of p_supply - p_atm [-].
        """
        m = pneumatic.model
        p4 = np.array([pneumatic.parameters[j].atmospheric_pressure for j in pneumatic.joints])
        ps = np.array([pneumatic.parameters[j].supply_pressure for j in pneumatic.joints])
        slack = pressure_tolerance * (ps - p4)
        names, index, low, high, units = [], [], [], [], []
        for jid in range(m.njnt):
            kind = {int(mujoco.mjtJoint.mjJNT_SLIDE): "slide", int(mujoco.mjtJoint.mjJNT_HINGE): "hinge"}.get(
                int(m.jnt_type[jid]))
            if kind is None or not m.jnt_limited[jid]:
                continue
            names.append(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, jid) or f"joint {jid}")
            index.append(int(m.jnt_qposadr[jid]))
            low.append(float(m.jnt_range[jid, 0]))
            high.append(float(m.jnt_range[jid, 1]))
            units.append("m" if kind == "slide" else "rad")
        tolerance = np.array([LIMIT_TOLERANCE["slide" if u == "m" else "hinge"] for u in units])
        low_a, high_a = np.array(low, dtype=float), np.array(high, dtype=float)
        chambers, pressure_index = list(pneumatic.joints), list(pneumatic.pressure_addresses)
        for j, address in enumerate(getattr(pneumatic, "chamber2_pressure_addresses", ())):
            if address >= 0:  # a chamber 2 with its own pressure: the same bounds as chamber 1
                chambers.append(pneumatic.joints[j] + ".chamber2")
                pressure_index.append(int(address))
                p4, ps, slack = (np.append(a, a[j]) for a in (p4, ps, slack))
        return cls(chambers=tuple(chambers),
                   pressure_index=np.asarray(pressure_index, dtype=np.int64),
                   pressure_low=p4 - slack, pressure_high=ps + slack, atmospheric=p4, supply=ps,
                   limited_joints=tuple(names), limit_index=np.array(index, dtype=np.int64),
                   limit_low=low_a - tolerance, limit_high=high_a + tolerance,
                   range_low=low_a, range_high=high_a, limit_units=tuple(units),
                   pressure_tolerance=pressure_tolerance)


def _qpos_owner(model: mujoco.MjModel, index: int, dof: bool) -> str:
    """Name of the joint that owns qpos (or dof) element ``index``."""
    addresses = model.jnt_dofadr if dof else model.jnt_qposadr
    jid = int(np.searchsorted(addresses, index, side="right") - 1)
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, jid) or f"joint {jid}"


def failure_message(code: int, index: int, value: float, time: float, limits: HealthLimits,
                    model: mujoco.MjModel, timestep: float, warnings: list[str]) -> str:
    """The text of the :class:`~pneumarm.errors.SimulationError` for a failed check.

    Args:
        code, index, value: What :func:`check_state` returned.
        time: Simulated time at the end of the failed period in [s].
        limits: The limits the check used.
        model: The compiled model (for joint names).
        timestep: Physics step in [s] (for the advice).
        warnings: MuJoCo's messages captured so far in the run.
    """
    smaller = f"try a smaller timestep than {timestep:g} s"
    head = f"health check '{CHECKS[code]}' failed at t = {time:.6f} s"
    if code in (NON_FINITE_QPOS, NON_FINITE_QVEL):
        owner = _qpos_owner(model, index, dof=code == NON_FINITE_QVEL)
        what = "qpos" if code == NON_FINITE_QPOS else "qvel"
        return f"{head}: {what}[{index}] (joint {owner!r}) = {value!r}; the integration diverged: {smaller}"
    if code == NON_FINITE_FORCE:
        owner = _qpos_owner(model, index, dof=True)
        return (f"{head}: qacc_smooth[{index}] (joint {owner!r}) = {value!r}; a force on the joint (actuator, "
                f"applied, passive or bias force) or its inertia is not a finite number, so the motion no longer "
                f"follows the forces: {smaller}")
    if code == NON_FINITE_ACT:
        aid = int(np.searchsorted(model.actuator_actadr, index, side="right") - 1)
        owner = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, aid) or f"actuator {aid}"
        if model.actuator_dynprm[aid, DYN_TAG] == SUPPLY_TAG:
            return (f"{head}: act[{index}] (reservoir {owner!r}) = {value!r}; the shared supply's state "
                    f"diverged: {smaller} or a larger volume or band (docs/physics.md, 'A shared supply')")
        return (f"{head}: act[{index}] (actuator {owner!r}) = {value!r}; the chamber state diverged: "
                f"{smaller} or a larger dead_volume")
    if code == MUJOCO_WARNING:
        kind = mujoco.mjtWarning(index).name
        said = f" (MuJoCo: {warnings[-1]})" if warnings else ""
        return (f"{head}: MuJoCo raised {kind} {int(value)} time(s){said}; MuJoCo resets the state after "
                f"such a divergence, so the run cannot go on: {smaller}")
    if code == TIME:
        return (f"{head}: time = {value!r} s did not advance over the control period (MuJoCo reset the "
                f"data after a divergence): {smaller}")
    if code in (PRESSURE_LOW, PRESSURE_HIGH):
        joint = limits.chambers[index]
        p4, ps = limits.atmospheric[index], limits.supply[index]
        return (f"{head}: chamber-1 pressure of joint {joint!r} = {value:.6g} Pa is outside "
                f"[atmospheric_pressure, supply_pressure] = [{p4:g}, {ps:g}] Pa by more than "
                f"{limits.pressure_tolerance:.0%} of the span: either the chamber integration is unstable "
                f"({smaller}, a larger dead_volume or smaller valve areas) or the piston compresses or expands "
                f"the chamber faster than its valve can follow (a valve small for the cylinder; the "
                f"allowed excursion is the Simulator's pressure_tolerance, --set pressure_tolerance=...)")
    joint = limits.limited_joints[index]
    unit = limits.limit_units[index]
    tolerance = limits.range_low[index] - limits.limit_low[index]
    return (f"{head}: joint {joint!r} at {value:.6g} {unit} is past its range "
            f"[{limits.range_low[index]:g}, {limits.range_high[index]:g}] {unit} by more than "
            f"{tolerance:g} {unit}: the end stop cannot hold the actuator force; lower the supply_pressure "
            f"or {smaller}")


class WarningLog:
    """Owner of MuJoCo's process-global warning handler while simulators are open.

    The first :meth:`acquire` installs a handler that appends each message to a list local to
    the calling thread (MuJoCo calls it in the thread that steps), the last :meth:`release`
    restores the handler that was there before. :meth:`drain` hands a thread's messages over.
    """

    _install = SharedInstall()
    _previous: Callable[[str], None] | None = None
    _local = threading.local()

    @classmethod
    def _handler(cls, message: str) -> None:
        pending = getattr(cls._local, "messages", None)
        if pending is None:
            pending = cls._local.messages = []
        pending.append(message)

    @classmethod
    def acquire(cls) -> None:
        """Install the capturing handler if this is the first user."""
        def install() -> None:
            cls._previous = mujoco.get_mju_user_warning()
            mujoco.set_mju_user_warning(cls._handler)
            cls._local.messages = []  # nothing left over from an earlier session

        cls._install.acquire(install)

    @classmethod
    def release(cls) -> None:
        """Restore the previous handler when the last user releases it."""
        def uninstall() -> None:
            mujoco.set_mju_user_warning(cls._previous)
            cls._previous = None

        cls._install.release(uninstall)

    @classmethod
    def drain(cls) -> list[str]:
        """The messages MuJoCo raised in this thread since the last drain (and forget them)."""
        pending = getattr(cls._local, "messages", None)
        if not pending:
            return []
        cls._local.messages = []
        return list(pending)

    @classmethod
    def users(cls) -> int:
        return cls._install.users
