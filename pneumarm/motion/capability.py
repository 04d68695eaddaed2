"""What the arm can do: the force and valve-flow demand of a move against each joint's capability.

A move is *feasible* when, at every instant of its minimum-jerk profile, every pneumatic joint
that holds a position (moving or not) can produce the force the motion needs and its valve can
pass the air that force and speed need, with a margin left for feedback. ``docs/capability.md``
derives the model; in short, at each of ``samples`` instants of the move:

1. **Force demand** (inverse dynamics, MuJoCo): ``tau = M(q) a_d + c(q, v_d) + g(q)`` for all
   joints at once (``mj_rne`` with the desired accelerations of every joint: coupling through
   the full mass matrix, centrifugal load on the extend axis during swings, the yaw inertia that
   grows with reach), plus Coulomb friction ``Fc sgn(v_d)``; a payload gripped at the pose
   where the grip closes is added as a point mass at the tool site.
2. **Pressure demand**: chamber 2 is at its regulated pressure, so the joint force needs
   ``p1 = (gear tau + F0) / D1`` with ``F0 = D1 p4 + D2 (ps2 - p4)`` (eq 5). Attainable is
   ``p4 <= p1 <= ps1``; usable, the central ``force_margin`` of that range.
3. **Flow demand**: holding ``p1`` on that path while the chamber volume changes takes
   ``mdot = (V1 dp1/dt / n + p1 D1 gear v) / (R T)`` (eq 3 solved for the mass flow); the
   valve passes at most ``mdot_fill(p1)`` open and ``mdot_exhaust(p1)`` closed (eq 4); usable,
   ``flow_margin`` of each.

The utilisation of a joint is the largest ratio of demand to usable capability over the move
(<= 1: feasible). Stretching a move by ``k`` divides its speeds by ``k`` and its accelerations
by ``k^2``; :func:`shortest_duration` bisects for the shortest feasible duration.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from pneumarm import _validate as v
from pneumarm.control.gains import valve_flows
from pneumarm.errors import ParameterError
from pneumarm.model.loader import PneumaticModel
from pneumarm.motion.script import GripStep, Motion, MoveStep, ReleaseStep
from pneumarm.motion.trajectory import minimum_jerk

__all__ = ["CapabilitySettings", "MoveCapability", "assess_motion", "move_utilisation", "shortest_duration",
           "time_scaled"]

PAYLOAD_REACH = 0.06
"""A free body within this distance [m] of the tool site where a grip closes is the payload."""


@dataclass(frozen=True, kw_only=True)
class CapabilitySettings:
    """Margins of the capability check.

    Attributes:
        force_margin: Fraction of the attainable chamber-1 pressure range [p4, ps1] a move may
            use (centred), the rest being left for feedback, in (0, 1].
        flow_margin: Fraction of the valve's fill and exhaust flow a move may use, in (0, 1].
        samples: Instants of each move checked (>= 5).
        max_stretch: Longest stretch :func:`shortest_duration` searches, as a factor on the
            written duration (>= 1).
    """

    force_margin: float = 0.8
    flow_margin: float = 0.85
    samples: int = 61
    max_stretch: float = 50.0

    def __post_init__(self) -> None:
        owner = "CapabilitySettings"
        v.in_range(owner, "force_margin", self.force_margin, 0.0, 1.0, low_open=True)
        v.in_range(owner, "flow_margin", self.flow_margin, 0.0, 1.0, low_open=True)
        if isinstance(self.samples, bool) or not isinstance(self.samples, int) or self.samples < 5:
            raise ParameterError(f"{owner}.samples = {self.samples!r}: must be an integer >= 5")
        v.in_range(owner, "max_stretch", self.max_stretch, 1.0, math.inf)


@dataclass(frozen=True, kw_only=True)
class MoveCapability:
    """The capability check of one move step.

    Attributes:
        step: 1-based step number.
        label: The step's label.
        duration: Written duration in [s].
        utilisation: Largest demand / usable capability over the move, by joint [-].
        limit: What limits each joint: ``"force"`` or ``"flow"``.
        joint: The most utilised joint.
        shortest_duration: Shortest feasible duration in [s] (inf if none up to ``max_stretch``).
        payload: Payload mass carried during the move in [kg].
    """

    step: int
    label: str
    duration: float
    utilisation: Mapping[str, float]
    limit: Mapping[str, str]
    joint: str
    shortest_duration: float
    payload: float

    @property
    def feasible(self) -> bool:
        """True if every joint's utilisation is <= 1."""
        return self.utilisation[self.joint] <= 1.0

    def message(self, source: str = "") -> str:
        """Why the move is refused: the step, the joint and the shortest feasible duration."""
        where = f"{source}: " if source else ""
        label = f" '{self.label}'" if self.label else ""
        need = self.limit[self.joint]
        what = "force (chamber pressure outside the usable range)" if need == "force" else "valve flow"
        shortest = (f"shortest feasible duration {self.shortest_duration:.3g} s"
                    if math.isfinite(self.shortest_duration)
                    else "no duration makes it feasible (the joint cannot hold this pose)")
        return (f"{where}step {self.step} (move{label}): joint {self.joint!r} needs "
                f"{self.utilisation[self.joint]:.2f}x its usable {what} in {self.duration:.3g} s; {shortest}")


class _Dynamics:
    """Inverse dynamics of a pneumatic model on a private copy (payload added as a point mass)."""

    def __init__(self, model: PneumaticModel) -> None:
        self.pneumatic = model
        self.model = copy.deepcopy(model.model)
        self.data = mujoco.MjData(self.model)
        key = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_KEY, "home")
        if key >= 0:
            mujoco.mj_resetDataKeyframe(self.model, self.data, key)
        self.home = self.data.qpos.copy()
        self.tool = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, "tool")
        self.tool_body = int(self.model.site_bodyid[self.tool]) if self.tool >= 0 else -1
        self.tool_mass = float(self.model.body_mass[self.tool_body]) if self.tool >= 0 else 0.0
        self.tool_ipos = self.model.body_ipos[self.tool_body].copy() if self.tool >= 0 else None

    def set_payload(self, mass: float) -> None:
        if self.tool < 0:
            return
        self.model.body_mass[self.tool_body] = self.tool_mass + mass
        self.model.body_ipos[self.tool_body] = self.model.site_pos[self.tool] if mass > 0 else self.tool_ipos

    def payload_at(self, positions: Mapping[str, float]) -> float:
        """Mass [kg] of the free bodies within :data:`PAYLOAD_REACH` of the tool site at a pose."""
        if self.tool < 0:
            return 0.0
        m, d = self.model, self.data
        d.qpos[:] = self.home
        for joint, value in positions.items():
            d.qpos[m.jnt_qposadr[m.joint(joint).id]] = value
        mujoco.mj_kinematics(m, d)
        mass = 0.0
        for jid in range(m.njnt):
            if m.jnt_type[jid] != mujoco.mjtJoint.mjJNT_FREE:
                continue
            body = int(m.jnt_bodyid[jid])
            if np.linalg.norm(d.xpos[body] - d.site_xpos[self.tool]) <= PAYLOAD_REACH:
                mass += float(m.body_subtreemass[body])
        return mass

    def forces(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Joint forces [N] or [N m] of the pneumatic joints (rows: samples).

        From positions, velocities and accelerations of the pneumatic joints; the other joints
        rest at their keyframe.
        """
        m, d, p = self.model, self.data, self.pneumatic
        out = np.empty_like(q)
        result = np.zeros(m.nv)
        for k in range(q.shape[0]):
            d.qpos[:] = self.home
            d.qvel[:] = 0.0
            d.qacc[:] = 0.0
            d.qpos[p.qpos_addresses] = q[k]
            d.qvel[p.dof_addresses] = qd[k]
            d.qacc[p.dof_addresses] = qdd[k]
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_comVel(m, d)
            mujoco.mj_rne(m, d, 1, result)
            out[k] = result[p.dof_addresses]
        return out


def _profiles(start: np.ndarray, target: np.ndarray, duration: float, samples: int
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    t = np.linspace(0.0, 1.0, samples) * duration
    x, velocity, acceleration = minimum_jerk(t[:, None], duration, start[None, :], target[None, :])
    return t, x, velocity, acceleration


def _utilisation(model: PneumaticModel, dynamics: _Dynamics, start: np.ndarray, target: np.ndarray,
                 duration: float, held: Sequence[str], settings: CapabilitySettings
                 ) -> tuple[dict[str, float], dict[str, str]]:
    t, x, velocity, acceleration = _profiles(start, target, duration, settings.samples)
    force = dynamics.forces(x, velocity, acceleration)
    statics = dynamics.forces(x, np.zeros_like(x), np.zeros_like(x))
    utilisation: dict[str, float] = {}
    limit: dict[str, str] = {}
    for j, joint in enumerate(model.joints):
        if joint not in held:
            continue
        prm = model.parameters[joint]
        gear = float(model.gears[j])
        friction = prm.coulomb_friction * np.sign(velocity[:, j])
        offset, area = prm.holding_force_offset(), prm.controlled_displacement
        pressure = (gear * (force[:, j] + friction) + offset) / area
        # At rest in this pose (gravity only): the pressure the joint holds with, the origin of
        # both headrooms.
        hold = (gear * statics[:, j] + offset) / area
        span = prm.supply_pressure - prm.atmospheric_pressure
        low = prm.atmospheric_pressure + 0.5 * (1.0 - settings.force_margin) * span
        high = prm.supply_pressure - 0.5 * (1.0 - settings.force_margin) * span
        if np.any(hold >= high) or np.any(hold <= low):
            u_force = math.inf
        else:
            u_force = float(np.max(np.maximum((pressure - hold) / (high - hold), (hold - pressure) / (hold - low))))
        # Flow on the pressure path; the friction step at the start of motion is left out of the
        # rate (break-away takes the valve's delay, not an infinite flow).
        smooth = np.clip((gear * force[:, j] + offset) / area, prm.atmospheric_pressure * 1.001,
                         prm.supply_pressure * 0.999)
        p_path = np.clip(pressure, prm.atmospheric_pressure * 1.001, prm.supply_pressure * 0.999)
        rate = np.gradient(smooth, t)
        volume = prm.chamber_volume(x[:, j], gear)
        rt = prm.gas_constant * prm.supply_temperature
        mdot = (volume * rate / prm.polytropic_exponent + p_path * area * gear * velocity[:, j]) / rt
        fill, exhaust = np.array([valve_flows(prm, float(p)) for p in p_path]).T
        capacity = np.where(mdot >= 0.0, fill, -exhaust) * settings.flow_margin
        u_flow = float(np.max(np.abs(mdot) / capacity))
        utilisation[joint] = max(u_force, u_flow)
        limit[joint] = "force" if u_force >= u_flow else "flow"
    return utilisation, limit


def move_utilisation(model: PneumaticModel, start: Mapping[str, float], target: Mapping[str, float],
                     duration: float, *, payload: float = 0.0, settings: CapabilitySettings | None = None,
                     dynamics: _Dynamics | None = None) -> tuple[dict[str, float], dict[str, str]]:
    """Utilisation and limiting resource of every position-holding joint over one move.

    Args:
        model: The pneumatic model.
        start: Start position of each pneumatic joint in [m] or [rad] (missing: keyframe).
        target: End position of each joint (missing: its start).
        duration: Move duration in [s].
        payload: Mass carried at the tool site in [kg].
        settings: Margins (default :class:`CapabilitySettings`).
        dynamics: Reused inverse-dynamics helper (internal).

    Returns:
        ``(utilisation, limit)`` by joint: demand / usable capability (<= 1 feasible), and
        ``"force"`` or ``"flow"``. The gripper is not assessed.
    """
    settings = settings or CapabilitySettings()
    v.positive("move_utilisation", "duration", duration)
    dynamics = dynamics or _Dynamics(model)
    dynamics.set_payload(v.non_negative("move_utilisation", "payload", payload))
    home = {j: float(dynamics.home[a]) for j, a in zip(model.joints, model.qpos_addresses)}
    x0 = np.array([start.get(j, home[j]) for j in model.joints])
    x1 = np.array([target.get(j, x0[i]) for i, j in enumerate(model.joints)])
    held = [j for j in model.joints if j != model.gripper]
    return _utilisation(model, dynamics, x0, x1, duration, held, settings)


def shortest_duration(model: PneumaticModel, start: Mapping[str, float], target: Mapping[str, float],
                      duration: float, *, payload: float = 0.0, settings: CapabilitySettings | None = None,
                      dynamics: _Dynamics | None = None) -> float:
    """Shortest feasible duration [s] of a move (to 1 %).

    ``duration`` [s] is the written one; the result is inf if the move is infeasible even when
    stretched ``max_stretch`` times.
    """
    settings = settings or CapabilitySettings()
    dynamics = dynamics or _Dynamics(model)

    def feasible(t: float) -> bool:
        u, _ = move_utilisation(model, start, target, t, payload=payload, settings=settings, dynamics=dynamics)
        return max(u.values(), default=0.0) <= 1.0

    low, high = duration, duration
    if feasible(duration):
        # Search down as well: the shortest, not merely the written, duration.
        low = duration / settings.max_stretch
        if feasible(low):
            return low
    else:
        high = duration * settings.max_stretch
        if not feasible(high):
            return math.inf
    while high / low > 1.01:
        middle = math.sqrt(low * high)
        if feasible(middle):
            high = middle
        else:
            low = middle
    return high


def assess_motion(model: PneumaticModel, motion: Motion, start: Mapping[str, float], *,
                  settings: CapabilitySettings | None = None) -> list[MoveCapability]:
    """The capability check of every move of ``motion`` from the joint positions ``start``.

    Payload: when a grip step closes, the free bodies within :data:`PAYLOAD_REACH` of the tool
    site (at the desired pose) are carried until the next release.
    """
    settings = settings or CapabilitySettings()
    dynamics = _Dynamics(model)
    current = {j: float(start[j]) for j in model.joints if j in start}
    payload = 0.0
    out = []
    for number, step in enumerate(motion.steps, start=1):
        if isinstance(step, GripStep):
            payload = dynamics.payload_at(current)
        elif isinstance(step, ReleaseStep):
            payload = 0.0
        if not isinstance(step, MoveStep):
            continue
        target = {**current, **step.targets}
        utilisation, limit = move_utilisation(model, current, target, step.duration, payload=payload,
                                              settings=settings, dynamics=dynamics)
        worst = max(utilisation, key=lambda j: utilisation[j])
        shortest = step.duration
        if utilisation[worst] > 1.0:
            shortest = shortest_duration(model, current, target, step.duration, payload=payload,
                                         settings=settings, dynamics=dynamics)
        out.append(MoveCapability(step=number, label=step.label, duration=step.duration,
                                  utilisation=utilisation, limit=limit, joint=worst,
                                  shortest_duration=shortest, payload=payload))
        current = target
    return out


def time_scaled(motion: Motion, capabilities: Sequence[MoveCapability]) -> Motion:
    """``motion`` with every infeasible move stretched to its shortest feasible duration.

    Raises:
        ParameterError: if a move is infeasible at any duration (a pose the arm cannot hold).
    """
    steps = list(motion.steps)
    for cap in capabilities:
        if cap.feasible:
            continue
        if not math.isfinite(cap.shortest_duration):
            raise ParameterError(cap.message(motion.source))
        steps[cap.step - 1] = dataclasses.replace(steps[cap.step - 1], duration=cap.shortest_duration)
    return dataclasses.replace(motion, steps=tuple(steps))
