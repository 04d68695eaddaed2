"""The arm in a meshcat scene: its URDF links, the MJCF scene's table and object, its pneumatic state.

The URDF is read with yourdfpy; link poses are the product of yourdfpy's joint transforms along
the tree (see :func:`_joint_motion`), placed in the world where the MJCF scene puts the base.

Scene tree (under the visualizer's root, ``/meshcat``; ``prefix`` defaults to ``pneumarm``):

* ``/<prefix>/<link>``: one node per URDF link, its transform the link's pose in the MuJoCo
  world; the link's visuals are its children (``/<prefix>/<link>/<visual>``).
* ``/<prefix>/<link>/valve_<joint>``: a small lamp on the link driven by a pneumatic joint, lit
  while that joint's valve connects chamber 1 to the supply.
* ``/<prefix>/<link>/valve_<joint>_<valve>``: instead, for a joint whose valve circuit has
  several valves or a spool (``valves``; docs/physics.md, "Valve circuits"), one lamp per valve in
  a row: green while it connects its chamber to the supply, amber while to the exhaust, dark
  while closed (a 3-way valve at exhaust: dark, as the paper's lamp); a servo spool blends by its
  opening.
* ``/<prefix>_target/<link>``: a translucent copy of the tool links at the commanded target.
* ``/<prefix>_world/<body>``: the MJCF's bodies that are not links of the arm (table, object).

The visuals of the link driven by each pneumatic joint are tinted by that joint's chamber-1
pressure, blue at atmosphere to red at supply pressure.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import trimesh
import yourdfpy
from numpy.typing import ArrayLike

from pneumarm.adapters.viewer.server import meshcat_geometry as g
from pneumarm.errors import ParameterError
from pneumarm.model.joint_kind import JointKind
from pneumarm.model.mjcf import compile_mjcf

__all__ = ["ATMOSPHERE_COLOR", "GHOST_COLOR", "PRESSURE_STOPS", "SUPPLY_COLOR", "VALVE_CLOSED_COLOR",
           "VALVE_EXHAUST_COLOR", "VALVE_OPEN_COLOR", "ArmScene", "JointValues", "pressure_color", "qpos_by_joint",
           "valve_color"]

ATMOSPHERE_COLOR = (0.15, 0.35, 1.0)
"""Tint of an actuator link whose chamber is at atmospheric pressure (RGB, 0..1)."""
SUPPLY_COLOR = (1.0, 0.12, 0.08)
"""Tint of an actuator link whose chamber is at supply pressure."""
PRESSURE_STOPS = ((0.0, *ATMOSPHERE_COLOR), (0.35, 0.0, 0.78, 0.9), (0.65, 0.98, 0.84, 0.1), (1.0, *SUPPLY_COLOR))
"""The pressure colour map: (fraction of the way from atmosphere to supply, R, G, B), linear between
stops. Blue, cyan, yellow, red: a holding pressure near the middle of the range is cyan to yellow,
and a few tens of kPa change its hue visibly (a straight blue-red blend is purple for all of them)."""
VALVE_OPEN_COLOR = (0.1, 1.0, 0.2)
"""Valve lamp while chamber 1 is connected to the supply."""
VALVE_CLOSED_COLOR = (0.12, 0.12, 0.12)
"""Valve lamp while chamber 1 is connected to the exhaust."""
VALVE_EXHAUST_COLOR = (1.0, 0.6, 0.05)
"""Lamp of a valve of a circuit beyond the paper's while it connects its chamber to the exhaust (amber)."""
GHOST_COLOR = (1.0, 0.35, 1.0)  # magenta: in neither the pressure colour map nor the valve lamps
GHOST_OPACITY = 0.5
VALVE_LAMP_RADIUS = 0.02  # [m]: about 20 px across in the default view
FLOOR_GRID_COLOR = 0x8c96a8
FLOOR_GRID_SPACING = 0.1  # [m]
_ACTUATOR_WORDS = {"cylinder", "barrel", "vane", "housing", "actuator"}
_QPOS_WIDTH = {int(mujoco.mjtJoint.mjJNT_FREE): 7, int(mujoco.mjtJoint.mjJNT_BALL): 4}

JointValues = Mapping[str, float | Sequence[float] | np.ndarray] | np.ndarray
"""Joint positions by joint name (a free joint's value is its 7-vector: position, quaternion wxyz),
or a full MuJoCo ``qpos`` vector of the scene's MJCF."""



def _translation_matrix(offset: ArrayLike) -> np.ndarray:
    """4x4 homogeneous transform of a translation by ``offset`` [m]."""
    transform = np.eye(4)
    transform[:3, 3] = np.asarray(offset, dtype=np.float64)
    return transform


def _rotation_matrix(angle: float, axis: ArrayLike) -> np.ndarray:
    """4x4 homogeneous transform of a rotation by ``angle`` [rad] about ``axis`` (Rodrigues' formula)."""
    k = np.asarray(axis, dtype=np.float64)
    k = k / np.linalg.norm(k)
    cross = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    transform = np.eye(4)
    transform[:3, :3] = np.cos(angle) * np.eye(3) + np.sin(angle) * cross + (1.0 - np.cos(angle)) * np.outer(k, k)
    return transform


def _quaternion_matrix(quaternion: ArrayLike) -> np.ndarray:
    """3x3 rotation matrix of a quaternion (w, x, y, z), normalised first."""
    w, x, y, z = np.asarray(quaternion, dtype=np.float64) / np.linalg.norm(quaternion)
    return np.array([[1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
                     [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
                     [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)]])


# Cylinders of meshcat (three.js) lie along their Y axis, URDF and MuJoCo cylinders along Z.
_Y_TO_Z = _rotation_matrix(np.pi / 2.0, [1.0, 0.0, 0.0])


def pressure_color(pressure: float, atmospheric_pressure: float, supply_pressure: float) -> tuple[float, ...]:
    """RGB tint for a chamber pressure in [Pa] by :data:`PRESSURE_STOPS`: blue at atmosphere, red at supply.

    Pressures outside [atmospheric, supply] take the end colours (a display saturates, the value
    itself is not changed).
    """
    fraction = (float(pressure) - atmospheric_pressure) / (supply_pressure - atmospheric_pressure)
    fraction = min(1.0, max(0.0, fraction))
    for (f0, *c0), (f1, *c1) in zip(PRESSURE_STOPS[:-1], PRESSURE_STOPS[1:], strict=True):
        if fraction <= f1:
            weight = (fraction - f0) / (f1 - f0)
            return tuple(a + weight * (b - a) for a, b in zip(c0, c1, strict=True))
    return tuple(PRESSURE_STOPS[-1][1:])


def valve_color(valve: str, state: float) -> tuple[float, ...]:
    """Lamp colour of valve ``valve`` of a circuit in recorded state ``state`` (docs/run-format.md).

    The state's sign says where the valve connects its chamber: + supply (:data:`VALVE_OPEN_COLOR`),
    - exhaust (:data:`VALVE_EXHAUST_COLOR`), 0 closed (:data:`VALVE_CLOSED_COLOR`); an open vent
    valve (``*_vent``, state 1) connects to the exhaust. A 3-way valve's 0 (exhaust) stays dark, as
    the paper valve's lamp; a servo spool's position x blends from dark by |x|.
    """
    value = -float(state) if valve.endswith("_vent") else float(state)
    weight = min(1.0, abs(value))
    target = VALVE_OPEN_COLOR if value >= 0.0 else VALVE_EXHAUST_COLOR
    return tuple(c + weight * (t - c) for c, t in zip(VALVE_CLOSED_COLOR, target, strict=True))


def _color_int(rgb: Sequence[float]) -> int:
    r, gr, b = (min(255, max(0, round(255.0 * float(c)))) for c in rgb[:3])
    return (r << 16) + (gr << 8) + b


def _material(rgba: Sequence[float]) -> g.MeshPhongMaterial:
    return g.MeshPhongMaterial(color=_color_int(rgba), opacity=float(rgba[3]) if len(rgba) > 3 else 1.0)


@dataclass(frozen=True)
class _Visual:
    """One drawable: meshcat geometry, its pose in its parent node, colour, local bounds [m]."""

    name: str
    geometry: Any
    transform: np.ndarray
    rgba: tuple[float, float, float, float]
    bounds: np.ndarray  # (2, 3) corners of the axis-aligned box in the parent frame


def _box_corners(half: np.ndarray, transform: np.ndarray) -> np.ndarray:
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)
    points = signs * half @ transform[:3, :3].T + transform[:3, 3]
    return np.stack([points.min(axis=0), points.max(axis=0)])


def _corners(bounds: np.ndarray) -> np.ndarray:
    """The eight corners of an axis-aligned box given by its (2, 3) low and high corners."""
    lo, hi = bounds
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def _urdf_visuals(urdf: yourdfpy.URDF, link: yourdfpy.Link, urdf_dir: Path) -> list[_Visual]:
    materials = {m.name: m for m in urdf.robot.materials}
    visuals: list[_Visual] = []
    for index, visual in enumerate(link.visuals):
        name = visual.name or f"visual_{index}"
        if any(v.name == name for v in visuals):  # one meshcat path per visual
            name = f"{name}_{index}"
        origin = np.eye(4) if visual.origin is None else np.asarray(visual.origin, dtype=np.float64)
        rgba = (0.6, 0.6, 0.65, 1.0)
        if visual.material is not None:
            material = visual.material
            if material.color is None and material.name in materials:
                material = materials[material.name]
            if material.color is not None:
                rgba = _rgba(material.color.rgba)
        shape = visual.geometry
        transform = origin
        if shape.box is not None:
            size = np.asarray(shape.box.size, dtype=np.float64)
            geometry, half = g.Box(size.tolist()), size / 2.0
        elif shape.cylinder is not None:
            radius, length = float(shape.cylinder.radius), float(shape.cylinder.length)
            geometry = g.Cylinder(length, radius)
            transform = origin @ _Y_TO_Z
            half = np.array([radius, length / 2.0, radius])  # in the rotated (meshcat) frame
        elif shape.sphere is not None:
            radius = float(shape.sphere.radius)
            geometry, half = g.Sphere(radius), np.full(3, radius)
        elif shape.mesh is not None:
            path = Path(yourdfpy.filename_handler_magic(shape.mesh.filename, dir=str(urdf_dir)))
            mesh = trimesh.load_mesh(str(path))
            vertices = np.asarray(mesh.vertices, dtype=np.float64)
            if shape.mesh.scale is not None:
                vertices = vertices * np.broadcast_to(np.asarray(shape.mesh.scale, dtype=np.float64), (3,))
            geometry = g.TriangularMeshGeometry(vertices, np.asarray(mesh.faces, dtype=np.int64))
            lo, hi = vertices.min(axis=0), vertices.max(axis=0)
            centre = np.eye(4)
            centre[:3, 3] = (lo + hi) / 2.0
            visuals.append(_Visual(name, geometry, transform, rgba,
                                   _box_corners((hi - lo) / 2.0, transform @ centre)))
            continue
        else:
            raise ParameterError(f"link {link.name!r} visual {name!r}: no supported geometry "
                                 "(box, cylinder, sphere, mesh)")
        visuals.append(_Visual(name, geometry, transform, rgba, _box_corners(half, transform)))
    return visuals


def _mjcf_geom_visual(model: mujoco.MjModel, geom_id: int) -> _Visual | None:
    kind = int(model.geom_type[geom_id])
    size = np.asarray(model.geom_size[geom_id], dtype=np.float64)
    transform = np.eye(4)
    transform[:3, 3] = model.geom_pos[geom_id]
    transform[:3, :3] = _quaternion_matrix(model.geom_quat[geom_id])
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        geometry, half = g.Box((2.0 * size).tolist()), size.copy()
    elif kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        geometry, half = g.Sphere(float(size[0])), np.full(3, size[0])
    elif kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        geometry, half = g.Ellipsoid(size.tolist()), size.copy()
    elif kind in (mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_CAPSULE):
        # A capsule is drawn as the cylinder that holds it.
        length = 2.0 * size[1] + (2.0 * size[0] if kind == mujoco.mjtGeom.mjGEOM_CAPSULE else 0.0)
        geometry = g.Cylinder(float(length), float(size[0]))
        transform = transform @ _Y_TO_Z
        half = np.array([size[0], length / 2.0, size[0]])
    elif kind == mujoco.mjtGeom.mjGEOM_MESH:
        mesh_id = int(model.geom_dataid[geom_id])
        first, count = model.mesh_vertadr[mesh_id], model.mesh_vertnum[mesh_id]
        vertices = np.asarray(model.mesh_vert[first:first + count], dtype=np.float64)
        first_face, face_count = model.mesh_faceadr[mesh_id], model.mesh_facenum[mesh_id]
        faces = np.asarray(model.mesh_face[first_face:first_face + face_count], dtype=np.int64)
        geometry = g.TriangularMeshGeometry(vertices, faces)
        lo, hi = vertices.min(axis=0), vertices.max(axis=0)
        centre = np.eye(4)
        centre[:3, 3] = (lo + hi) / 2.0
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, geom_id) or f"geom_{geom_id}"
        return _Visual(name, geometry, transform, _geom_rgba(model, geom_id),
                       _box_corners((hi - lo) / 2.0, transform @ centre))
    else:  # planes and height fields: the viewer's grid stands in for the floor
        return None
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, geom_id) or f"geom_{geom_id}"
    return _Visual(name, geometry, transform, _geom_rgba(model, geom_id), _box_corners(half, transform))


def _geom_rgba(model: mujoco.MjModel, geom_id: int) -> tuple[float, float, float, float]:
    material = int(model.geom_matid[geom_id])
    rgba = model.geom_rgba[geom_id]
    if material >= 0 and np.allclose(rgba, [0.5, 0.5, 0.5, 1.0]):
        rgba = model.mat_rgba[material]
    return _rgba(rgba)


def _rgba(values: ArrayLike) -> tuple[float, float, float, float]:
    red, green, blue, alpha = (float(c) for c in np.asarray(values, dtype=np.float64))
    return red, green, blue, alpha


def _pose(position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    transform = np.eye(4)
    transform[:3, :3] = np.asarray(rotation, dtype=np.float64).reshape(3, 3)
    transform[:3, 3] = position
    return transform


def _joints_in_tree_order(joints: Sequence[yourdfpy.Joint], base_link: str) -> list[yourdfpy.Joint]:
    """The joints ordered so that each one's parent link is posed before it (breadth first)."""
    by_parent: dict[str, list[yourdfpy.Joint]] = {}
    for joint in joints:
        by_parent.setdefault(joint.parent, []).append(joint)
    ordered, links = [], [base_link]
    while links:
        link = links.pop(0)
        for joint in by_parent.get(link, []):
            ordered.append(joint)
            links.append(joint.child)
    return ordered


def _joint_motion(joint: yourdfpy.Joint, q: float) -> np.ndarray:
    """Transform of a URDF joint at position ``q``: origin times the joint's motion.

    The same product as yourdfpy's forward kinematics. Link poses are composed from it here
    rather than read from yourdfpy's scene graph: that graph (trimesh) ignores an edge update
    that changes no matrix entry by more than 1e-8, so after a small motion its poses lag by up
    to about 1e-8 m, and a viewer must match MuJoCo's poses to 1e-9.
    """
    origin: np.ndarray = np.eye(4) if joint.origin is None else np.asarray(joint.origin, dtype=np.float64)
    if joint.type == "prismatic":
        motion = _translation_matrix(q * np.asarray(joint.axis))
    elif joint.type in ("revolute", "continuous"):
        motion = _rotation_matrix(q, joint.axis)
    else:  # fixed (and joint types the arm does not use) do not move
        return origin
    moved: np.ndarray = origin @ motion
    return moved


def qpos_by_joint(model: mujoco.MjModel, qpos: np.ndarray) -> dict[str, Any]:
    """Joint positions by name from a full ``qpos`` of ``model`` (free joints: 7-vector, ball: 4).

    Raises:
        ParameterError: if ``qpos`` does not have the model's ``nq`` entries.
    """
    vector = np.asarray(qpos, dtype=np.float64)
    if vector.shape != (model.nq,):
        raise ParameterError(f"qpos: shape {vector.shape} must be ({model.nq},), the model's nq")
    values: dict[str, Any] = {}
    for joint in range(model.njnt):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, joint)
        if not name:
            continue
        address = int(model.jnt_qposadr[joint])
        width = _QPOS_WIDTH.get(int(model.jnt_type[joint]), 1)
        values[name] = float(vector[address]) if width == 1 else vector[address:address + width].copy()
    return values


class ArmScene:
    """Draws an arm from its URDF (and its MJCF scene) in a meshcat visualizer and poses it.

    Args:
        visualizer: A ``meshcat.Visualizer`` (e.g. ``MeshcatSession.visualizer``).
        urdf: The arm's URDF.
        mjcf: The MuJoCo scene that holds the arm (e.g. ``scene.xml``): places the arm in the
            world, adds the bodies that are not links (table, object), and gives the meaning of a
            full ``qpos`` vector. None: the arm's base link stands at the world origin.
        pressure_ranges: (atmospheric, supply) pressure in [Pa] of each pneumatic joint.
        actuator_visuals: The visuals (``"<link>/<visual>"``) tinted by each pneumatic joint's
            pressure; its valve lamp sits beside the first. Default: the visuals of the joint's
            parent link named like the joint (a word in common) and like an actuator (cylinder,
            barrel, vane, housing); if there are none, every visual of the joint's child link.
        tool_links: Links drawn as the translucent target copy; default: the link where the
            arm's serial chain ends (the first link with several or no children) and its
            descendants.
        prefix: Name of the scene subtree.
        valves: The valves of each joint whose circuit is not the paper's (e.g. ``{"extend":
            ["spool"]}``, the names of ``summary.json``'s ``valves``): one lamp per valve
            instead of the joint's one lamp.
    """

    def __init__(self, visualizer: Any, urdf: str | Path, *, mjcf: str | Path | None = None,
                 pressure_ranges: Mapping[str, tuple[float, float]] | None = None,
                 actuator_visuals: Mapping[str, Sequence[str]] | None = None,
                 tool_links: Sequence[str] | None = None, prefix: str = "pneumarm",
                 valves: Mapping[str, Sequence[str]] | None = None) -> None:
        self.visualizer = visualizer
        self.prefix = prefix
        self.urdf_path = Path(urdf)
        self.urdf = yourdfpy.URDF.load(str(self.urdf_path), build_scene_graph=False, load_meshes=False)
        self.link_names: tuple[str, ...] = tuple(self.urdf.link_map)
        joints = self.urdf.robot.joints
        roots = [link for link in self.link_names if link not in {j.child for j in joints}]
        if len(roots) != 1:
            raise ParameterError(f"urdf = {str(urdf)!r}: must have one root link, has {roots}")
        self.base_link = roots[0]
        self.actuated_joints: tuple[str, ...] = tuple(self.urdf.actuated_joint_names)
        self._joint_by_name = {j.name: j for j in joints}
        self._joints_from_base = _joints_in_tree_order(joints, self.base_link)

        self.pressure_ranges = dict(pressure_ranges or {})
        for joint, (atmospheric, supply) in self.pressure_ranges.items():
            self._require_joint(joint, "pressure_ranges")
            if not supply > atmospheric > 0.0:
                raise ParameterError(f"pressure_ranges[{joint!r}] = ({atmospheric!r}, {supply!r}) Pa: "
                                     "must satisfy supply > atmospheric > 0")
        self.pneumatic_joints: tuple[str, ...] = tuple(self.pressure_ranges)
        self.valves: dict[str, tuple[str, ...]] = {joint: tuple(names) for joint, names in (valves or {}).items()}
        """The valves (lamps) of each joint with a circuit beyond the paper's."""
        for joint, names in self.valves.items():
            if joint not in self.pressure_ranges or not names:
                raise ParameterError(f"valves[{joint!r}] = {list(names)!r}: must name the valves of a pneumatic "
                                     f"joint (one of {list(self.pneumatic_joints)})")
        self.tool_links: tuple[str, ...] = (
            tuple(tool_links) if tool_links is not None else self._default_tool_links())
        for link in self.tool_links:
            if link not in self.urdf.link_map:
                raise ParameterError(f"tool_links: {link!r} must be one of {list(self.link_names)}")

        self.visuals: dict[str, list[_Visual]] = {
            name: _urdf_visuals(self.urdf, link, self.urdf_path.parent)
            for name, link in self.urdf.link_map.items()}
        self.actuator_visuals: dict[str, tuple[tuple[str, str], ...]] = {}
        for joint in self.pneumatic_joints:
            chosen = (actuator_visuals or {}).get(joint)
            self.actuator_visuals[joint] = (self._default_actuator_visuals(joint) if chosen is None
                                            else self._parse_visuals(joint, chosen))

        self.mjcf_path = None if mjcf is None else Path(mjcf)
        self.model: mujoco.MjModel | None = None
        self.data: mujoco.MjData | None = None
        self.world_from_base = np.eye(4)
        self.world_bodies: dict[str, list[_Visual]] = {}
        if self.mjcf_path is not None:
            self._load_mjcf(self.mjcf_path)

        self._last_colors: dict[str, tuple[int, ...]] = {}
        self.configuration: dict[str, float] = {name: 0.0 for name in self.actuated_joints}
        self.draw()

    # --- set-up ------------------------------------------------------------------------------
    def _require_joint(self, joint: str, what: str) -> None:
        if joint not in self._joint_by_name:
            raise ParameterError(f"{what}: joint {joint!r} must be one of {list(self._joint_by_name)}")

    def _parse_visuals(self, joint: str, names: Sequence[str]) -> tuple[tuple[str, str], ...]:
        known = [f"{link}/{v.name}" for link, visuals in self.visuals.items() for v in visuals]
        parsed = []
        for name in names:
            if name not in known:
                raise ParameterError(f"actuator_visuals[{joint!r}]: {name!r} must be one of {known}")
            link, visual = name.split("/", 1)
            parsed.append((link, visual))
        if not parsed:
            raise ParameterError(f"actuator_visuals[{joint!r}]: must name at least one visual")
        return tuple(parsed)

    def _default_actuator_visuals(self, joint: str) -> tuple[tuple[str, str], ...]:
        words = set(joint.split("_"))
        parent = self._joint_by_name[joint].parent
        chosen = tuple((parent, v.name) for v in self.visuals[parent]
                       if words & set(v.name.split("_")) and _ACTUATOR_WORDS & set(v.name.split("_")))
        if chosen:
            return chosen
        child = self._joint_by_name[joint].child
        return tuple((child, v.name) for v in self.visuals[child])

    def _default_tool_links(self) -> tuple[str, ...]:
        children: dict[str, list[str]] = {name: [] for name in self.link_names}
        for joint in self.urdf.robot.joints:
            children[joint.parent].append(joint.child)
        link = self.base_link
        while len(children[link]) == 1:
            link = children[link][0]

        def subtree(name: str) -> list[str]:
            return [name] + [d for child in children[name] for d in subtree(child)]

        parents = {j.child: j.parent for j in self.urdf.robot.joints}
        # A chain that ends in frames without geometry (e.g. a tool flange): step back to geometry.
        while not any(self.urdf.link_map[n].visuals for n in subtree(link)) and link in parents:
            link = parents[link]
        return tuple(subtree(link))

    def _load_mjcf(self, path: Path) -> None:
        self.model = compile_mjcf(path)
        self.data = mujoco.MjData(self.model)
        mujoco.mj_kinematics(self.model, self.data)
        model, data = self.model, self.data
        base = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, self.base_link)
        if base >= 0:
            self.world_from_base = _pose(data.xpos[base], data.xmat[base])
        # The world body holds the arm, but its own geoms (floor, fixed furniture) are not the arm's.
        robot_bodies = {b for b in range(1, model.nbody)
                        if mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) in self.urdf.link_map}
        # Bodies below an arm link belong to the arm even if the URDF does not name them.
        for body in range(1, model.nbody):
            if int(model.body_parentid[body]) in robot_bodies:
                robot_bodies.add(body)
        for geom in range(model.ngeom):
            body = int(model.geom_bodyid[geom])
            visible = model.geom_rgba[geom][3] > 0.0 and 0 <= model.geom_group[geom] <= 2
            if body in robot_bodies or not visible:
                continue
            visual = _mjcf_geom_visual(model, geom)
            if visual is not None:
                name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body) or f"body_{body}"
                self.world_bodies.setdefault(name, []).append(visual)

    def _node(self, *parts: str) -> Any:
        return self.visualizer["/".join(parts)]

    def link_path(self, link: str) -> str:
        """The meshcat path of a link's node (as it appears in the server's scene tree)."""
        return f"/meshcat/{self.prefix}/{link}"

    def draw(self) -> None:
        """Send every object of the scene (links, lamps, target copy, table, object) and pose it."""
        for link, visuals in self.visuals.items():
            for visual in visuals:
                node = self._node(self.prefix, link, visual.name)
                node.set_object(visual.geometry, _material(visual.rgba))
                node.set_transform(visual.transform)
        for joint in self.pneumatic_joints:
            self._draw_lamps(joint)
        for link in self.tool_links:
            for visual in self.visuals[link]:
                node = self._node(f"{self.prefix}_target", link, visual.name)
                node.set_object(visual.geometry, _material((*GHOST_COLOR, GHOST_OPACITY)))
                node.set_transform(visual.transform)
        for body, visuals in self.world_bodies.items():
            for visual in visuals:
                node = self._node(f"{self.prefix}_world", body, visual.name)
                node.set_object(visual.geometry, _material(visual.rgba))
                node.set_transform(visual.transform)
        self._last_colors.clear()
        self.set_configuration(self.configuration)
        self.set_targets({})
        self.set_pneumatic_state({j: self.pressure_ranges[j][0] for j in self.pneumatic_joints},
                                 dict.fromkeys(self.pneumatic_joints, False))
        if self.data is not None:
            self._send_world_bodies()
        self.draw_floor_grid()

    def _draw_lamps(self, joint: str) -> None:
        link, transform = self._lamp_placement(joint)
        for k, lamp in enumerate(self.lamp_names(joint)):
            node = self._node(self.prefix, link, lamp)
            node.set_object(g.Sphere(VALVE_LAMP_RADIUS), _material((*VALVE_CLOSED_COLOR, 1.0)))
            if k:  # the valves of a circuit in a row along the link's x
                node.set_transform(transform @ _translation_matrix([2.5 * VALVE_LAMP_RADIUS * k, 0.0, 0.0]))
            else:
                node.set_transform(transform)

    def set_valves(self, valves: Mapping[str, Sequence[str]]) -> None:
        """Give each joint of ``valves`` one lamp per valve (as the ``valves`` argument), replacing its lamps.

        For a run whose circuits differ from those the scene was drawn for (``--set
        <joint>.circuit.kind=...``); a joint given no valves gets the paper's one lamp back.
        """
        for joint, names in valves.items():
            if joint not in self.pressure_ranges:
                raise ParameterError(f"valves[{joint!r}]: must be a pneumatic joint (one of "
                                     f"{list(self.pneumatic_joints)})")
            if tuple(names) == self.valves.get(joint, ()):
                continue
            link = self.actuator_visuals[joint][0][0]
            for lamp in self.lamp_names(joint):
                self._node(self.prefix, link, lamp).delete()
                self._last_colors.pop(f"{self.prefix}/{link}/{lamp}", None)
            if names:
                self.valves[joint] = tuple(names)
            else:
                self.valves.pop(joint, None)
            self._draw_lamps(joint)

    def lamp_names(self, joint: str) -> tuple[str, ...]:
        """Node names of ``joint``'s lamps on its link: ``valve_<joint>``, or ``valve_<joint>_<valve>`` per valve."""
        if joint in self.valves:
            return tuple(f"valve_{joint}_{valve}" for valve in self.valves[joint])
        return (f"valve_{joint}",)

    def _lamp_placement(self, joint: str) -> tuple[str, np.ndarray]:
        """Link and pose of a valve lamp: against the -y face of the joint's actuator visuals."""
        link = self.actuator_visuals[joint][0][0]
        names = {visual for owner, visual in self.actuator_visuals[joint] if owner == link}
        bounds = [v.bounds for v in self.visuals[link] if v.name in names]
        transform = np.eye(4)
        if bounds:
            lo = np.min([b[0] for b in bounds], axis=0)
            hi = np.max([b[1] for b in bounds], axis=0)
            transform[:3, 3] = [(lo[0] + hi[0]) / 2.0, lo[1] - VALVE_LAMP_RADIUS, (lo[2] + hi[2]) / 2.0]
        return link, transform

    def extent_points(self, configurations: Sequence[JointValues] = ()) -> np.ndarray:
        """Corners of the bounding boxes of every visual, in the world [m], shape (N, 3).

        The arm's visuals are taken at each of ``configurations`` (default: the configuration
        shown), the scene's other bodies (table, object) where they are shown.
        """
        saved = dict(self.configuration)
        corners = []
        try:
            for qpos in list(configurations) or [dict(saved)]:
                poses = self.link_poses(qpos)
                for link, visuals in self.visuals.items():
                    corners += [_corners(v.bounds) @ poses[link][:3, :3].T + poses[link][:3, 3] for v in visuals]
        finally:
            self.configuration.update(saved)
        for body, pose in self.world_body_poses().items():
            corners += [_corners(v.bounds) @ pose[:3, :3].T + pose[:3, 3] for v in self.world_bodies[body]]
        return np.concatenate(corners) if corners else np.zeros((0, 3))

    def floor_height(self) -> float:
        """Height of the floor in [m]: the MJCF's lowest plane geom, else the lowest visual point."""
        if self.model is not None and self.data is not None:
            planes = [g for g in range(self.model.ngeom)
                      if int(self.model.geom_type[g]) == int(mujoco.mjtGeom.mjGEOM_PLANE)]
            if planes:
                return float(min(self.data.geom_xpos[g][2] for g in planes))
        points = self.extent_points()
        return float(points[:, 2].min()) if len(points) else 0.0

    def draw_floor_grid(self, points: np.ndarray | None = None) -> None:
        """Replace meshcat's fixed 20 m grid by one at the floor, sized to ``points`` (default: the scene).

        Lines every :data:`FLOOR_GRID_SPACING` over the points' horizontal extent plus two cells.
        """
        points = self.extent_points() if points is None else np.asarray(points, dtype=np.float64)
        if len(points) == 0:
            return
        spacing = FLOOR_GRID_SPACING
        low = np.floor(points[:, :2].min(axis=0) / spacing) * spacing - 2 * spacing
        high = np.ceil(points[:, :2].max(axis=0) / spacing) * spacing + 2 * spacing
        z = self.floor_height() + 1e-3  # just above the floor, so that the lines are not hidden in it
        segments = []
        for x in np.arange(low[0], high[0] + spacing / 2, spacing):
            segments += [[x, low[1], z], [x, high[1], z]]
        for y in np.arange(low[1], high[1] + spacing / 2, spacing):
            segments += [[low[0], y, z], [high[0], y, z]]
        geometry = g.PointsGeometry(np.asarray(segments, dtype=np.float32).T)
        node = self._node(f"{self.prefix}_world", "floor_grid")
        node.set_object(g.LineSegments(geometry, g.LineBasicMaterial(color=FLOOR_GRID_COLOR)))
        self.visualizer["/Grid"].set_property("visible", False)

    def frame_camera(self, *, azimuth_deg: float = 60.0, elevation_deg: float = -25.0,
                     fov_deg: float = 75.0, aspect: float = 4.0 / 3.0,
                     configurations: Sequence[JointValues] = ()) -> tuple[np.ndarray, float]:
        """Aim the camera at the arm and the scene's other bodies, just far enough to see all of them.

        Args:
            azimuth_deg: Viewing direction about +z in [deg] (0 looks along +x, as in MuJoCo).
            elevation_deg: Viewing direction above the horizon in [deg] (negative: looking down).
            fov_deg: The viewer's vertical field of view in [deg] (meshcat's default camera: 75).
            aspect: Width over height assumed for the page (a wider page shows more at the sides).
            configurations: Arm configurations that must all be in view (e.g. frames of a
                replay); default: the one shown.

        Returns:
            The look-at point in [m] and the camera distance in [m].
        """
        from pneumarm.adapters.framing import fit_view, view_direction

        points = self.extent_points(configurations)
        if len(points) == 0:
            return np.zeros(3), 0.0
        # The overlays cover parts of the page's edges: keep the scene within 75 % of the half view.
        centre, distance = fit_view(points, azimuth_deg, elevation_deg, fov_deg, aspect=aspect, margin=0.75)
        self.set_camera(centre - distance * view_direction(azimuth_deg, elevation_deg), centre)
        return centre, distance

    def set_camera(self, position: ArrayLike, target: ArrayLike = (0.0, 0.0, 0.3)) -> None:
        """Place the viewer's camera at ``position`` looking at ``target`` (world, [m]).

        meshcat's orbit controls always look at the origin of the page's scene, so the scene
        (with the grid and axes) is shifted by ``-target`` instead; the transforms of the arm's
        nodes stay world poses relative to ``/meshcat``.
        """
        look_at = np.asarray(target, dtype=np.float64)
        shift = _translation_matrix(-look_at)
        for node in ("/meshcat", "/Axes"):
            self.visualizer[node].set_transform(shift)
        self.visualizer["/Cameras/default"].set_transform(np.eye(4))
        x, y, z = (np.asarray(position, dtype=np.float64) - look_at).tolist()
        # The camera's parent node 'rotated' is Y-up: world (x, y, z) is (x, z, -y) there.
        self.visualizer["/Cameras/default/rotated/<object>"].set_property("position", [x, z, -y])

    def joint_kind(self, joint: str) -> JointKind:
        """The kind of the moving URDF joint ``joint``."""
        self._require_joint(joint, "joint_kind")
        return JointKind.of_urdf(str(self._joint_by_name[joint].type), f"URDF joint {joint!r}")

    @property
    def readout_joints(self) -> tuple[str, ...]:
        """The joints of the overlay's readout: the pneumatic ones, else every actuated one."""
        return self.pneumatic_joints or self.actuated_joints

    # --- kinematics ------------------------------------------------------------------------------
    def joint_values(self, qpos: JointValues) -> dict[str, Any]:
        """Joint values by name from a mapping or from a full ``qpos`` vector of the MJCF scene."""
        if isinstance(qpos, Mapping):
            return dict(qpos)
        if self.model is None:
            raise ParameterError("qpos: a full qpos vector needs the scene's MJCF (mjcf=...); "
                                 "pass joint positions by name instead")
        return qpos_by_joint(self.model, qpos)

    def link_poses(self, qpos: JointValues) -> dict[str, np.ndarray]:
        """World pose (4x4) of every URDF link at ``qpos``, placed in the world by the MJCF.

        Joints missing from ``qpos`` keep their last value. A mimic joint follows its leader
        (``multiplier * leader + offset``) unless ``qpos`` gives its own value (as a MuJoCo qpos
        does, where the mimic is a soft equality constraint).
        """
        values = self.joint_values(qpos)
        for name, value in values.items():
            if name in self.configuration:
                self.configuration[name] = float(np.asarray(value, dtype=np.float64))
        poses = {self.base_link: self.world_from_base}
        for joint in self._joints_from_base:
            if joint.name in self.configuration:
                q = self.configuration[joint.name]
            elif joint.mimic is not None and joint.name in values:
                q = float(np.asarray(values[joint.name], dtype=np.float64))
            elif joint.mimic is not None:
                leader = self.configuration.get(joint.mimic.joint, 0.0)
                q = joint.mimic.multiplier * leader + joint.mimic.offset
            else:
                q = 0.0
            poses[joint.child] = poses[joint.parent] @ _joint_motion(joint, q)
        return poses

    # --- drawing ---------------------------------------------------------------------------------
    def set_configuration(self, qpos: JointValues) -> dict[str, np.ndarray]:
        """Pose the arm (and, given a full qpos or free-joint values, the object); returns the link poses."""
        values = self.joint_values(qpos)
        poses = self.link_poses(values)
        for link, pose in poses.items():
            self._node(self.prefix, link).set_transform(pose)
        if self.data is not None and self.world_bodies and not isinstance(qpos, Mapping):
            self.world_body_poses(np.asarray(qpos, dtype=np.float64))
            self._send_world_bodies()
        elif self.data is not None and self.world_bodies:
            self._update_free_joints(values)
        return poses

    def _update_free_joints(self, values: Mapping[str, Any]) -> None:
        assert self.model is not None and self.data is not None
        changed = False
        for name, value in values.items():
            joint = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if joint >= 0 and int(self.model.jnt_type[joint]) == int(mujoco.mjtJoint.mjJNT_FREE):
                address = int(self.model.jnt_qposadr[joint])
                self.data.qpos[address:address + 7] = np.asarray(value, dtype=np.float64)
                changed = True
        if changed:
            mujoco.mj_kinematics(self.model, self.data)
            self._send_world_bodies()

    def world_body_poses(self, qpos: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """World pose of each non-arm body of the MJCF scene, at ``qpos`` (default: the last shown)."""
        if self.model is None or self.data is None:
            return {}
        if qpos is not None:
            self.data.qpos[:] = qpos
            mujoco.mj_kinematics(self.model, self.data)
        poses = {}
        for body in self.world_bodies:
            index = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, body)
            poses[body] = np.eye(4) if index < 0 else _pose(self.data.xpos[index], self.data.xmat[index])
        return poses

    def _send_world_bodies(self) -> None:
        for body, pose in self.world_body_poses().items():
            self._node(f"{self.prefix}_world", body).set_transform(pose)

    def target_poses(self, targets: Mapping[str, float]) -> dict[str, np.ndarray]:
        """World poses of the tool links with each joint in ``targets`` at its target position."""
        current = dict(self.configuration)
        for joint in targets:
            if joint not in self.configuration:
                raise ParameterError(f"targets: joint {joint!r} must be one of {list(self.configuration)}")
        try:
            poses = self.link_poses({**current, **{j: float(x) for j, x in targets.items()}})
        finally:
            self.configuration.update(current)
        return {link: poses[link] for link in self.tool_links}

    def set_targets(self, targets: Mapping[str, float]) -> None:
        """Show the tool links, translucent, where the commanded joint targets would put them."""
        for link, pose in self.target_poses(targets).items():
            self._node(f"{self.prefix}_target", link).set_transform(pose)

    def pneumatic_colors(self, pressures: Mapping[str, float], valve_open: Mapping[str, bool],
                         valve_states: Mapping[str, Mapping[str, float]] | None = None
                         ) -> dict[str, tuple[float, ...]]:
        """Colour by meshcat path (relative to the root) of each tinted visual and valve lamp.

        ``valve_states``: per joint with several valves (``valves``), each valve's recorded state
        (:func:`valve_color`); such a joint's ``valve_open`` entry is not drawn (it has no one lamp).
        """
        colors: dict[str, tuple[float, ...]] = {}
        for joint, pressure in pressures.items():
            if joint not in self.pressure_ranges:
                raise ParameterError(f"pressures: joint {joint!r} "
                                     f"must be one of {list(self.pneumatic_joints)}")
            rgb = pressure_color(pressure, *self.pressure_ranges[joint])
            for link, visual in self.actuator_visuals[joint]:
                colors[f"{self.prefix}/{link}/{visual}"] = rgb
        for joint, is_open in valve_open.items():
            if joint not in self.pressure_ranges:
                raise ParameterError(f"valve_open: joint {joint!r} "
                                     f"must be one of {list(self.pneumatic_joints)}")
            if joint in self.valves:
                continue
            link = self.actuator_visuals[joint][0][0]
            lamp = VALVE_OPEN_COLOR if is_open else VALVE_CLOSED_COLOR
            colors[f"{self.prefix}/{link}/valve_{joint}"] = lamp
        for joint, states in (valve_states or {}).items():
            if joint not in self.valves:
                raise ParameterError(f"valve_states: joint {joint!r} must be one of {list(self.valves)} (the "
                                     "joints with several valves)")
            link = self.actuator_visuals[joint][0][0]
            for valve, state in states.items():
                if valve not in self.valves[joint]:
                    raise ParameterError(f"valve_states[{joint!r}]: valve {valve!r} must be one of "
                                         f"{list(self.valves[joint])}")
                colors[f"{self.prefix}/{link}/valve_{joint}_{valve}"] = valve_color(valve, state)
        return colors

    def set_pneumatic_state(self, pressures: Mapping[str, float], valve_open: Mapping[str, bool],
                            valve_states: Mapping[str, Mapping[str, float]] | None = None) -> None:
        """Tint the actuator links by chamber pressure [Pa] and light the lamps of open valves."""
        for path, rgb in self.pneumatic_colors(pressures, valve_open, valve_states).items():
            # 1/256 steps are all a screen shows: skip messages that change nothing visible.
            key = tuple(round(255.0 * c) for c in rgb)
            if self._last_colors.get(path) == key:
                continue
            self._last_colors[path] = key
            self.visualizer[path].set_property("color", [*map(float, rgb), 1.0])

    def show(self, qpos: JointValues, pressures: Mapping[str, float] | None = None,
             valve_open: Mapping[str, bool] | None = None,
             targets: Mapping[str, float] | None = None,
             valve_states: Mapping[str, Mapping[str, float]] | None = None) -> dict[str, np.ndarray]:
        """One frame: pose, pneumatic state (``valve_states``: see :meth:`pneumatic_colors`) and targets."""
        poses = self.set_configuration(qpos)
        self.set_pneumatic_state(pressures or {}, valve_open or {}, valve_states)
        if targets is not None:
            self.set_targets(targets)
        return poses
