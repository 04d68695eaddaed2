"""Reference trajectories of a scripted motion, sampled by the simulator at the control period.

:class:`Trajectory` turns a validated :class:`~pneumarm.motion.script.Motion` and the start position
of each joint into the desired position, velocity and acceleration of every joint at any time.
Each move is a minimum-jerk transition (:func:`minimum_jerk`) in which all the joints it names
start and arrive together; a joint a move does not name holds its last target. The gripper is
never a move target: :meth:`Trajectory.gripper_command` gives its mode and force.

Sampling is cheap: segment boundaries, start positions and displacements are precomputed;
:meth:`Trajectory.sample_into` locates the segment by bisection and writes into arrays the
caller owns, :meth:`Trajectory.sample` allocates the three result arrays.
"""

from __future__ import annotations

import math
import types
from bisect import bisect_right
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pneumarm import _validate as v
from pneumarm.control.protocol import MODE_FORCE, MODE_VENT, Reference
from pneumarm.errors import ParameterError
from pneumarm.motion.script import FaultStep, GripStep, Motion, MoveStep, ReleaseStep

__all__ = ["MotionReference", "Segment", "Trajectory", "minimum_jerk", "minimum_jerk_profile"]

GRIPPER_OPEN = "open"
GRIPPER_GRIP = "grip"


_S = TypeVar("_S", float, np.ndarray)


def minimum_jerk_profile(s: _S) -> tuple[_S, _S, _S]:
    """Normalised minimum-jerk profile 10 s^3 - 15 s^4 + 6 s^5 and its first two derivatives in s."""
    s2 = s * s
    return (s2 * s * (10.0 + s * (-15.0 + 6.0 * s)),
            s2 * (30.0 + s * (-60.0 + 30.0 * s)),
            s * (60.0 + s * (-180.0 + 120.0 * s)))


def minimum_jerk(t: ArrayLike, duration: float, x0: ArrayLike, x1: ArrayLike) -> tuple[Any, Any, Any]:
    """Minimum-jerk transition from ``x0`` to ``x1`` (Flash and Hogan, J. Neurosci. 5(7), 1985).

    With s = t / T clipped to [0, 1] and dx = x1 - x0:
    ``x = x0 + dx (10 s^3 - 15 s^4 + 6 s^5)``, ``v = dx / T (30 s^2 - 60 s^3 + 30 s^4)``,
    ``a = dx / T^2 (60 s - 180 s^2 + 120 s^3)``. Velocity and acceleration are zero at both
    ends, the peak velocity 1.875 dx / T is reached at T / 2. Before 0 the result is x0 at
    rest, after T it is x1 at rest.

    Args:
        t: Time since the start of the transition in [s]; scalar or array.
        duration: Transition duration T in [s], > 0.
        x0: Start position in [m] or [rad]; scalar or array.
        x1: End position in [m] or [rad]; scalar or array.

    Returns:
        ``(x, v, a)``: position, velocity in [m/s] or [rad/s] and acceleration in [m/s^2] or
        [rad/s^2], broadcast over ``t``, ``x0`` and ``x1``; floats when all three are scalars.

    Raises:
        ParameterError: if ``duration`` is not a finite number > 0.
    """
    duration = v.positive("minimum_jerk", "duration", duration)
    s = np.clip(np.asarray(t, dtype=float) / duration, 0.0, 1.0)
    start = np.asarray(x0, dtype=float)
    dx = np.asarray(x1, dtype=float) - start
    p, dp, ddp = minimum_jerk_profile(s)
    x = start + dx * p
    velocity = dx * dp / duration
    acceleration = dx * ddp / duration**2
    if x.ndim == 0:
        return float(x), float(velocity), float(acceleration)
    return x, velocity, acceleration


@dataclass(frozen=True, kw_only=True)
class Segment:
    """One step of a motion on the trajectory's time axis.

    Attributes:
        index: Position of the step in ``Motion.steps`` (0-based); :attr:`number` is 1-based.
        kind: ``"move"``, ``"hold"``, ``"grip"``, ``"release"`` or ``"fault"`` (a fault step
            that takes time; the joints hold).
        label: The step's label ("" if the file gives none).
        t_start: Start time in [s].
        t_end: End time in [s]; the next segment starts here.
        start: Desired position of every trajectory joint at ``t_start`` in [m] or [rad].
        targets: Desired position of every trajectory joint at ``t_end`` in [m] or [rad]
            (equal to ``start`` except for the joints a move names).
        moved: The joints the step names as targets (empty except for moves), in file order.
        gripper_mode: Gripper command during the step: ``"open"`` or ``"grip"``.
        grip_force: Commanded grip force during the step in [N] (0 when open).
    """

    index: int
    kind: str
    label: str
    t_start: float
    t_end: float
    start: Mapping[str, float]
    targets: Mapping[str, float]
    moved: tuple[str, ...]
    gripper_mode: str
    grip_force: float

    @property
    def number(self) -> int:
        """1-based step number, as error messages and the motion file count steps."""
        return self.index + 1

    @property
    def duration(self) -> float:
        """Segment duration in [s]."""
        return self.t_end - self.t_start


class Trajectory:
    """Desired joint positions, velocities and accelerations of a motion, and gripper commands.

    The trajectory starts at time 0 at ``start_positions`` with the gripper open, runs the
    motion's steps back to back, and holds the final positions (and gripper command) after
    :attr:`duration`; before 0 it holds the start.

    Args:
        motion: The validated motion.
        start_positions: Position of each trajectory joint at time 0 in [m] or [rad], keyed
            by joint name. Its keys, in order, are :attr:`joints` and the order of the sampled
            arrays; it must contain every joint the motion moves and may hold more (they stay
            at their start). The gripper is never a move target; include it (it is then held
            at its start position) when the arrays must line up with a joint order that has
            it, e.g. so :meth:`sample_into` can write straight into the simulator's reference.

    Raises:
        ParameterError: if a start position is not finite or a joint the motion moves has no
            start position.

    Attributes:
        joints: Ordered joint names of the sampled arrays.
        segments: One :class:`Segment` per motion step that takes time, in order (a fault
            step of duration 0 has none).
        faults: ``(time in [s], step number, FaultStep)`` of every fault step, in order.
        duration: End time of the last segment in [s].
    """

    def __init__(self, motion: Motion, start_positions: Mapping[str, float]) -> None:
        if not isinstance(motion, Motion):
            raise ParameterError(f"Trajectory.motion = {motion!r}: must be a Motion")
        if not isinstance(start_positions, Mapping):
            raise ParameterError(f"Trajectory.start_positions = {start_positions!r}: must map joint "
                                 "names to positions")
        joints = tuple(start_positions)
        positions = [v.finite("Trajectory", f"start_positions[{name}]", start_positions[name])
                     for name in joints]
        missing = [name for name in motion.moved_joints if name not in start_positions]
        if missing:
            raise ParameterError(f"Trajectory.start_positions: motion {motion.source or motion.model!r} "
                                 f"moves joint(s) {missing} that have no start position; given: "
                                 f"{list(joints)}")
        column = {name: i for i, name in enumerate(joints)}
        current = np.array(positions, dtype=float)

        segments: list[Segment] = []
        t_starts: list[float] = []
        durations: list[float] = []
        begin: list[NDArray[np.float64]] = []
        change: list[NDArray[np.float64]] = []
        self._gripper_times: list[float] = []
        self._gripper_commands: list[tuple[str, float]] = []
        self.faults: list[tuple[float, int, FaultStep]] = []
        mode, force = GRIPPER_OPEN, 0.0
        for index, step in enumerate(motion.steps):
            if isinstance(step, FaultStep):
                self.faults.append((math.fsum(durations), index + 1, step))
                if step.duration == 0.0:
                    continue
            t_start = math.fsum(durations)
            t_end = math.fsum(durations + [step.duration])
            target = current.copy()
            moved: tuple[str, ...] = ()
            if isinstance(step, MoveStep):
                for name, position in step.targets.items():
                    target[column[name]] = position
                moved = tuple(step.targets)
            elif isinstance(step, (GripStep, ReleaseStep)):
                mode, force = ((GRIPPER_GRIP, step.force) if isinstance(step, GripStep)
                               else (GRIPPER_OPEN, 0.0))
                self._gripper_times.append(t_start)
                self._gripper_commands.append((mode, force))
            segments.append(Segment(
                index=index, kind=step.kind, label=step.label, t_start=t_start, t_end=t_end,
                start=_named(joints, current), targets=_named(joints, target), moved=moved,
                gripper_mode=mode, grip_force=force))
            t_starts.append(t_start)
            durations.append(step.duration)
            begin.append(current)
            change.append(target - current)
            current = target

        if not segments:
            raise ParameterError(f"Trajectory.motion {motion.source or motion.model!r}: every step takes no time; "
                                 "a motion needs at least one step with a duration > 0")
        self.joints: tuple[str, ...] = joints
        self.segments: tuple[Segment, ...] = tuple(segments)
        self.duration: float = segments[-1].t_end
        self._t_starts = t_starts
        self._inverse_durations = [1.0 / duration for duration in durations]
        self._begin = begin
        self._change = change
        self._initial = begin[0]
        self._final = current

    @property
    def start_positions(self) -> Mapping[str, float]:
        """Position of each joint at time 0 in [m] or [rad]."""
        return self.segments[0].start

    @property
    def final_positions(self) -> Mapping[str, float]:
        """Position of each joint at the end of the motion in [m] or [rad]."""
        return self.segments[-1].targets

    def _locate(self, t: float) -> int:
        if not math.isfinite(t):
            raise ParameterError(f"Trajectory time t = {t!r}: must be a finite number of seconds")
        return bisect_right(self._t_starts, t) - 1

    def segment_at(self, t: float) -> Segment:
        """The segment active at time ``t`` in [s] (the first before 0, the last after the end)."""
        return self.segments[min(max(self._locate(t), 0), len(self.segments) - 1)]

    def sample_into(self, t: float, out_x: NDArray[np.float64], out_v: NDArray[np.float64],
                    out_a: NDArray[np.float64]) -> None:
        """Write the desired state at time ``t`` into caller-owned arrays (no allocation).

        Args:
            t: Time in [s].
            out_x: Position in [m] or [rad], shape ``(len(joints),)``, written in place.
            out_v: Velocity in [m/s] or [rad/s], written in place.
            out_a: Acceleration in [m/s^2] or [rad/s^2], written in place.

        Raises:
            ParameterError: if ``t`` is not finite.
        """
        k = self._locate(t)
        if k < 0 or t >= self.duration:
            out_x[:] = self._initial if k < 0 else self._final
            out_v.fill(0.0)
            out_a.fill(0.0)
            return
        rate = self._inverse_durations[k]
        p, dp, ddp = minimum_jerk_profile((t - self._t_starts[k]) * rate)
        change = self._change[k]
        np.multiply(change, p, out=out_x)
        out_x += self._begin[k]
        np.multiply(change, dp * rate, out=out_v)
        np.multiply(change, ddp * rate * rate, out=out_a)

    def sample(self, t: float) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Desired state at time ``t`` in [s], over :attr:`joints`.

        Returns:
            ``(x_d, v_d, a_d)``: new arrays of position in [m] or [rad], velocity in [m/s] or
            [rad/s] and acceleration in [m/s^2] or [rad/s^2].
        """
        n = len(self.joints)
        out_x, out_v, out_a = np.empty(n), np.empty(n), np.empty(n)
        self.sample_into(t, out_x, out_v, out_a)
        return out_x, out_v, out_a

    def gripper_command(self, t: float) -> tuple[str, float]:
        """Gripper command at time ``t`` in [s].

        A grip or release takes effect at the start of its step and lasts until the next one;
        the gripper is open before the first grip.

        Returns:
            ``(mode, force)``: ``("grip", force in [N])`` or ``("open", 0.0)``.
        """
        k = bisect_right(self._gripper_times, t) - 1 if math.isfinite(t) else self._locate(t)
        return self._gripper_commands[k] if k >= 0 else (GRIPPER_OPEN, 0.0)


def _named(joints: tuple[str, ...], values: NDArray[np.float64]) -> Mapping[str, float]:
    return types.MappingProxyType({name: float(value) for name, value in zip(joints, values, strict=True)})


class MotionReference:
    """Fills a :class:`Reference` from a trajectory (and the gripper's grip/release commands)."""

    def __init__(self, trajectory: Trajectory, joints: tuple[str, ...], gripper: str | None) -> None:
        if trajectory.joints != joints:
            raise ParameterError(f"trajectory joints {trajectory.joints} must equal {joints}")
        self.trajectory = trajectory
        self.gripper = joints.index(gripper) if gripper in joints else -1

    def __call__(self, t: float, ref: Reference) -> None:
        self.trajectory.sample_into(t, ref.position, ref.velocity, ref.acceleration)
        if self.gripper >= 0:
            mode, force = self.trajectory.gripper_command(t)
            ref.mode[self.gripper] = MODE_FORCE if mode == "grip" else MODE_VENT
            # The gripper joint is the finger opening: a grip force acts towards negative travel.
            ref.force[self.gripper] = -force
