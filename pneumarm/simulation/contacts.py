"""Unexpected contacts of a run: arm links touching the world or an object outside the fingers.

:class:`ContactMonitor` is sampled once per control period. A contact is *expected* when it is
between geoms that are not arm links (the object on the table), between two arm links, or
between a finger and a free body whose centre is within :data:`GRASP_REACH` of the tool site
(a grasp); every other contact of an arm link (a finger on the
table, the wrist against the floor, the object against the forearm) is *unexpected*. Contacts
with a geom or body the motion lists in ``allow_contacts`` (``"*"``: any) are recorded as allowed.
Samples of one geom pair less than :data:`MERGE_GAP` apart form one event with its start, end
and peak normal force.

The rule is one compiled function, :func:`is_expected`: the Python loop calls it from
:meth:`ContactMonitor.sample`, the compiled closed loop (:mod:`pneumarm.simulation.native_loop`) from
inside its chunk and hands the unexpected contacts back through :meth:`ContactMonitor.add`,
so both loops find the same events.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np
from numba import njit

__all__ = ["GRASP_REACH", "MERGE_GAP", "ContactMonitor", "is_expected"]

GRASP_REACH = 0.03
"""A free body touched by a finger is grasped if its centre is this close to the tool site [m]."""

MERGE_GAP = 0.05
"""Contacts of one geom pair separated by less than this [s] are one event (bouncing, chatter)."""


@njit(cache=True)
def is_expected(b1: int, b2: int, arm: np.ndarray, finger: np.ndarray, free: np.ndarray, tool: int,
                xpos: np.ndarray, site_xpos: np.ndarray) -> bool:
    """Whether a contact between bodies ``b1`` and ``b2`` is expected (see the module's rule).

    ``arm``, ``finger``, ``free``: per body; ``tool``: the tool site (-1: none, any finger
    contact with a free body counts as a grasp); ``xpos``, ``site_xpos``: MuJoCo's body and site
    positions [m].
    """
    arm1, arm2 = arm[b1], arm[b2]
    if not (arm1 or arm2) or (arm1 and arm2):
        return True
    link, other = (b1, b2) if arm1 else (b2, b1)
    if not (finger[link] and free[other]):
        return False
    if tool < 0:
        return True
    # The object is between the fingers (a grasp), not struck by a fingertip.
    dx = xpos[other, 0] - site_xpos[tool, 0]
    dy = xpos[other, 1] - site_xpos[tool, 1]
    dz = xpos[other, 2] - site_xpos[tool, 2]
    return math.sqrt(dx * dx + dy * dy + dz * dz) <= GRASP_REACH


class ContactMonitor:
    """Collects unexpected contact events of one model.

    Args:
        model: The compiled MuJoCo model.
        arm_joints: Joint names whose bodies (and descendants) are arm links.
        gripper: The gripper joint: bodies with a joint under its parent body are fingers.
        allowed: Geom or body names whose contacts are allowed (``"*"``: all).
    """

    def __init__(self, model: mujoco.MjModel, arm_joints: Sequence[str], gripper: str | None,
                 allowed: Sequence[str] = ()) -> None:
        self.model = model
        arm_roots = {int(model.jnt_bodyid[model.joint(j).id]) for j in arm_joints}
        self.arm = np.zeros(model.nbody, dtype=bool)
        for body in range(model.nbody):
            b = body
            while b > 0:
                if b in arm_roots:
                    self.arm[body] = True
                    break
                b = int(model.body_parentid[b])
        self.finger = np.zeros(model.nbody, dtype=bool)
        if gripper is not None:
            hand = int(model.body_parentid[model.jnt_bodyid[model.joint(gripper).id]])
            for body in range(model.nbody):
                if model.body_parentid[body] == hand and model.body_jntnum[body] > 0:
                    self.finger[body] = True
        self.free = np.zeros(model.nbody, dtype=bool)
        for jid in range(model.njnt):
            if model.jnt_type[jid] == mujoco.mjtJoint.mjJNT_FREE:
                self.free[model.jnt_bodyid[jid]] = True
        self.tool = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "tool")
        self.geom_body = np.asarray(model.geom_bodyid, dtype=np.int64)
        """Body of each geom (read by the compiled loop too)."""
        self.allowed = set(allowed)
        self._open: dict[tuple[int, int], dict[str, Any]] = {}
        self.events: list[dict[str, Any]] = []
        """The unexpected contact events so far, in the order they started."""
        self._force = np.zeros(6)

    def _is_allowed(self, g1: int, g2: int, b1: int, b2: int) -> bool:
        if "*" in self.allowed:
            return True
        m = self.model
        names = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in (g1, g2)}
        names |= {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in (b1, b2)}
        return bool(names & self.allowed)

    def sample(self, data: mujoco.MjData) -> None:
        """Record the contacts of the present state (call once per control period)."""
        m = self.model
        for i in range(data.ncon):
            contact = data.contact[i]
            g1, g2 = int(contact.geom1), int(contact.geom2)
            b1, b2 = int(self.geom_body[g1]), int(self.geom_body[g2])
            if is_expected(b1, b2, self.arm, self.finger, self.free, self.tool, data.xpos, data.site_xpos):
                continue
            mujoco.mj_contactForce(m, data, i, self._force)
            self.add(g1, g2, float(data.time), float(abs(self._force[0])))

    def add(self, g1: int, g2: int, time: float, force: float) -> None:
        """Take one unexpected contact between geoms ``g1`` and ``g2`` at ``time`` [s].

        Args:
            force: The magnitude of its normal force [N] (none: the contact is not counted).
        """
        if force <= 0.0:
            return
        m = self.model
        key = (min(g1, g2), max(g1, g2))
        event = self._open.get(key)
        if event is None or time - event["t_end_s"] > MERGE_GAP:
            b1, b2 = int(self.geom_body[g1]), int(self.geom_body[g2])
            event = {"t_start_s": time, "t_end_s": time,
                     "geom1": mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g1) or str(g1),
                     "geom2": mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g2) or str(g2),
                     "body1": mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b1) or str(b1),
                     "body2": mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b2) or str(b2),
                     "peak_force_N": force, "allowed": self._is_allowed(g1, g2, b1, b2)}
            self._open[key] = event
            self.events.append(event)
        event["t_end_s"] = time
        event["peak_force_N"] = max(event["peak_force_N"], force)
