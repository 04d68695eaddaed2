"""Unexpected contacts of a run: arm links touching the world or an object outside the fingers.

:class:`ContactMonitor` is sampled once per control period. A contact is *expected* when it is
between geoms that are not arm links (the object on the table), between two arm links, or
between a finger and a free body whose centre is within :data:`GRASP_REACH` of the tool site
(a grasp); every other contact of an arm link (a finger on the
table, the wrist against the floor, the object against the forearm) is *unexpected*. Contacts
with a geom or body the motion lists in ``allow_contacts`` (``"*"``: any) are recorded as allowed.
Samples of one geom pair less than :data:`MERGE_GAP` apart form one event with its start, end
and peak normal force.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np

__all__ = ["GRASP_REACH", "MERGE_GAP", "ContactMonitor"]

GRASP_REACH = 0.03
"""A free body touched by a finger is grasped if its centre is this close to the tool site [m]."""

MERGE_GAP = 0.05
"""Contacts of one geom pair separated by less than this [s] are one event (bouncing, chatter)."""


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
        self.allowed = set(allowed)
        self._open: dict[tuple[int, int], dict[str, Any]] = {}
        self.events: list[dict[str, Any]] = []
        self._force = np.zeros(6)

    def _expected(self, data: mujoco.MjData, b1: int, b2: int) -> bool:
        arm1, arm2 = self.arm[b1], self.arm[b2]
        if not (arm1 or arm2) or (arm1 and arm2):
            return True
        link, other = (b1, b2) if arm1 else (b2, b1)
        if not (self.finger[link] and self.free[other]):
            return False
        # The object is between the fingers (a grasp), not struck by a fingertip.
        return self.tool < 0 or bool(np.linalg.norm(data.xpos[other] - data.site_xpos[self.tool]) <= GRASP_REACH)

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
            b1, b2 = int(m.geom_bodyid[g1]), int(m.geom_bodyid[g2])
            if self._expected(data, b1, b2):
                continue
            mujoco.mj_contactForce(m, data, i, self._force)
            force = float(abs(self._force[0]))
            if force <= 0.0:
                continue
            key = (min(g1, g2), max(g1, g2))
            event = self._open.get(key)
            if event is None or data.time - event["t_end_s"] > MERGE_GAP:
                event = {"t_start_s": float(data.time), "t_end_s": float(data.time),
                         "geom1": mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g1) or str(g1),
                         "geom2": mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g2) or str(g2),
                         "body1": mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b1) or str(b1),
                         "body2": mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b2) or str(b2),
                         "peak_force_N": force, "allowed": self._is_allowed(g1, g2, b1, b2)}
                self._open[key] = event
                self.events.append(event)
            event["t_end_s"] = float(data.time)
            event["peak_force_N"] = max(event["peak_force_N"], force)
