"""Write models/mm2_arm/mm2_arm.urdf and mm2_arm.xml from one table of links and joints.

The tables below are the single source of the arm's geometry, masses and kinematics. The URDF
carries exactly that; the MJCF adds what only MuJoCo needs: the pneumatic actuators, sensors,
contact classes, the finger coupling as an equality constraint and the ``home`` keyframe. The
keyframe pressures and the URDF effort limits are computed from ``pneumatics.toml``, the source
of every pneumatic value. ``tests/model/test_arm_model.py`` checks that the two files agree and that
they are what this script writes.

Usage (from the repository root)::

    python scripts/build_arm_models.py            # write both files
    python scripts/build_arm_models.py --check    # exit 1 if either file is out of date
    python scripts/build_arm_models.py --report   # print the actuator sizing table
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path

from pneumarm.actuator.parameters import ActuatorParameters, load_parameter_file
from pneumarm.control.gains import operating_pressure, pressure_loop_gain

MODEL_DIR = Path(__file__).resolve().parent.parent / "models" / "mm2_arm"
URDF_PATH = MODEL_DIR / "mm2_arm.urdf"
MJCF_PATH = MODEL_DIR / "mm2_arm.xml"
PNEUMATICS_PATH = MODEL_DIR / "pneumatics.toml"

GRAVITY = 9.81
"""Standard gravity used for the holding pressures [m/s^2] (MuJoCo's default)."""

Vector = tuple[float, float, float]


@dataclass(frozen=True)
class Shape:
    """A named primitive in a link frame.

    Attributes:
        name: Geom / visual name.
        kind: "box" or "cylinder".
        size: Box: full edge lengths (x, y, z) [m]. Cylinder: (radius, length) [m].
        pos: Centre in the link frame [m].
        along: Cylinder axis in the link frame: "x", "y" or "z".
        rgba: Colour.
    """

    name: str
    kind: str
    size: tuple[float, ...]
    pos: Vector
    along: str = "z"
    rgba: tuple[float, float, float, float] = (0.6, 0.6, 0.65, 1.0)


@dataclass(frozen=True)
class Link:
    """A rigid link: mass properties and shapes.

    Attributes:
        name: URDF link name = MJCF body name.
        mass: Mass in [kg] (0 for a frame without mass).
        com: Centre of mass in the link frame [m].
        envelope: Edge lengths of the solid box whose inertia stands for the link's [m].
        visuals: Visual-only shapes.
        collisions: Collision shapes (MJCF class "pad").
    """

    name: str
    mass: float = 0.0
    com: Vector = (0.0, 0.0, 0.0)
    envelope: Vector = (0.0, 0.0, 0.0)
    visuals: tuple[Shape, ...] = ()
    collisions: tuple[Shape, ...] = ()

    def inertia(self) -> Vector:
        """Principal moments about the centre of mass of the envelope box [kg m^2]."""
        a, b, c = self.envelope
        k = self.mass / 12.0
        return (_round6(k * (b * b + c * c)), _round6(k * (a * a + c * c)), _round6(k * (a * a + b * b)))


def _round6(value: float) -> float:
    """Six significant digits, so both files carry short, identical numbers."""
    return float(f"{value:.6g}")


@dataclass(frozen=True)
class Joint:
    """A joint from ``parent`` to ``child``; the child frame is the parent frame moved by ``origin``.

    Attributes:
        name: Joint name (= actuator name for the actuated ones).
        kind: "revolute", "prismatic" or "fixed".
        parent, child: Link names.
        origin: Child-frame origin in the parent frame at q = 0 [m] (no rotation: every link
            frame of this arm is parallel to the base frame at q = 0).
        axis: Joint axis in the child frame (unit vector).
        lower, upper: Limits in [m] or [rad].
        mimic: Name of the joint this one copies (q = q_mimic), or None.
        speed: URDF velocity limit, a nominal top speed [m/s] or [rad/s].
    """

    name: str
    kind: str
    parent: str
    child: str
    origin: Vector
    axis: Vector = (0.0, 0.0, 1.0)
    lower: float = 0.0
    upper: float = 0.0
    mimic: str | None = None
    speed: float = 1.0


STEEL = (0.62, 0.63, 0.66, 1.0)
DARK = (0.25, 0.26, 0.28, 1.0)
ALU = (0.80, 0.81, 0.84, 1.0)
ORANGE = (0.90, 0.45, 0.10, 1.0)
FINGER = (0.20, 0.35, 0.70, 1.0)

# Heights: yaw axis 0.45 m above the floor, arm (extend) axis 0.57 m + lift. The tool frame is
# the centre between the finger pads: x = 0.51 m + extend, z = 0.57 m + lift at yaw 0.
LINKS: tuple[Link, ...] = (
    Link(name="world"),
    Link(name="base", mass=12.0, com=(0.0, 0.0, 0.2), envelope=(0.18, 0.18, 0.40), visuals=(
        Shape("base_plate", "box", (0.30, 0.30, 0.02), (0.0, 0.0, 0.01), rgba=DARK),
        Shape("pedestal", "cylinder", (0.07, 0.37), (0.0, 0.0, 0.205), rgba=DARK),
        Shape("yaw_vane_housing", "cylinder", (0.09, 0.06), (0.0, 0.0, 0.42), rgba=STEEL),
    )),
    Link(name="turret", mass=3.0, com=(0.0, 0.0, 0.15), envelope=(0.12, 0.12, 0.40), visuals=(
        Shape("turret_flange", "cylinder", (0.08, 0.02), (0.0, 0.0, 0.01), rgba=ORANGE),
        Shape("lift_column", "box", (0.06, 0.06, 0.40), (0.0, 0.0, 0.22), rgba=ALU),
        Shape("lift_cylinder", "cylinder", (0.022, 0.30), (-0.055, 0.0, 0.17), rgba=STEEL),
    )),
    Link(name="lift_carriage", mass=2.5, com=(0.06, 0.0, 0.0), envelope=(0.30, 0.10, 0.10),
         visuals=(
             Shape("carriage_block", "box", (0.10, 0.10, 0.10), (0.0, 0.0, 0.0), rgba=ORANGE),
             Shape("extend_barrel", "cylinder", (0.022, 0.25), (0.175, 0.0, 0.0), along="x",
                   rgba=STEEL),
         )),
    Link(name="extend_slide", mass=5.18, com=(0.18, 0.0, 0.0), envelope=(0.38, 0.10, 0.08), visuals=(
        Shape("piston_rod", "cylinder", (0.008, 0.22), (0.11, 0.0, 0.0), along="x", rgba=ALU),
        Shape("guide_rod_left", "cylinder", (0.008, 0.30), (0.07, 0.035, 0.0), along="x", rgba=ALU),
        Shape("guide_rod_right", "cylinder", (0.008, 0.30), (0.07, -0.035, 0.0), along="x", rgba=ALU),
        Shape("tooling_plate", "box", (0.02, 0.11, 0.08), (0.23, 0.0, 0.0), rgba=ORANGE),
        Shape("wrist_vane_housing", "cylinder", (0.035, 0.06), (0.27, 0.0, 0.0), along="x",
              rgba=STEEL),
    )),
    Link(name="gripper_body", mass=1.2, com=(0.035, 0.0, 0.0), envelope=(0.07, 0.12, 0.05), visuals=(
        Shape("wrist_flange", "cylinder", (0.035, 0.01), (0.005, 0.0, 0.0), along="x", rgba=ORANGE),
        Shape("gripper_housing", "box", (0.06, 0.12, 0.05), (0.04, 0.0, 0.0), rgba=STEEL),
    )),
    # Finger pads 10 mm thick: inner faces at y = +-(0.015 m + gripper), 30 to 90 mm apart.
    Link(name="finger_left", mass=0.06, com=(0.04, 0.02, 0.0), envelope=(0.08, 0.01, 0.04),
         visuals=(Shape("finger_left_visual", "box", (0.08, 0.01, 0.04), (0.04, 0.02, 0.0),
                        rgba=FINGER),),
         collisions=(Shape("finger_left_pad", "box", (0.08, 0.01, 0.04), (0.04, 0.02, 0.0)),)),
    Link(name="finger_right", mass=0.06, com=(0.04, -0.02, 0.0), envelope=(0.08, 0.01, 0.04),
         visuals=(Shape("finger_right_visual", "box", (0.08, 0.01, 0.04), (0.04, -0.02, 0.0),
                        rgba=FINGER),),
         collisions=(Shape("finger_right_pad", "box", (0.08, 0.01, 0.04), (0.04, -0.02, 0.0)),)),
    Link(name="tool"),
)

YAW_LIMIT = math.radians(150.0)
WRIST_LIMIT = math.radians(90.0)

# Chamber 1 pushes each actuated joint in the direction of its actuator gear: +q (gear +1) for
# all but the gripper, whose joint is the finger opening and whose chamber 1 closes it (gear -1).
# reference_position in pneumatics.toml is the limit where chamber 1 holds only its dead volume.
JOINTS: tuple[Joint, ...] = (
    Joint("base_mount", "fixed", "world", "base", (0.0, 0.0, 0.0)),
    Joint("base_yaw", "revolute", "base", "turret", (0.0, 0.0, 0.45), (0.0, 0.0, 1.0),
          -YAW_LIMIT, YAW_LIMIT, speed=3.0),
    Joint("lift", "prismatic", "turret", "lift_carriage", (0.0, 0.0, 0.12), (0.0, 0.0, 1.0),
          0.0, 0.15, speed=0.5),
    Joint("extend", "prismatic", "lift_carriage", "extend_slide", (0.10, 0.0, 0.0), (1.0, 0.0, 0.0),
          0.0, 0.20, speed=0.5),
    Joint("wrist_roll", "revolute", "extend_slide", "gripper_body", (0.30, 0.0, 0.0),
          (1.0, 0.0, 0.0), -WRIST_LIMIT, WRIST_LIMIT, speed=6.0),
    # Opening positive (0 closed, 0.03 m open): finger_left sits at +y and opens along +y;
    # finger_right mirrors it.
    Joint("gripper", "prismatic", "gripper_body", "finger_left", (0.07, 0.0, 0.0), (0.0, 1.0, 0.0),
          0.0, 0.03, speed=0.3),
    Joint("gripper_mirror", "prismatic", "gripper_body", "finger_right", (0.07, 0.0, 0.0),
          (0.0, -1.0, 0.0), 0.0, 0.03, mimic="gripper", speed=0.3),
    Joint("tool_mount", "fixed", "gripper_body", "tool", (0.11, 0.0, 0.0)),
)

ACTUATED = ("base_yaw", "lift", "extend", "wrist_roll", "gripper")
"""Pneumatically driven joints, in MJCF actuator order."""

GEARS: dict[str, int] = {"base_yaw": 1, "lift": 1, "extend": 1, "wrist_roll": 1, "gripper": -1}
"""Actuator gear: +1 where chamber 1 pushes towards +q, -1 where it pushes towards -q."""

HOME: dict[str, float] = {
    "base_yaw": 0.0, "lift": 0.10, "extend": 0.0, "wrist_roll": 0.0, "gripper": 0.03,
}
"""Home pose: arm raised 0.10 m, retracted, gripper open [m] or [rad]."""


def num(value: float) -> str:
    """Shortest text that reads back as the same float ("0.45", "1e-05", "0")."""
    value = float(value)
    if value == 0.0:
        return "0"
    text = repr(value)
    return text[:-2] if text.endswith(".0") else text


def nums(values: tuple[float, ...] | list[float]) -> str:
    return " ".join(num(v) for v in values)


def link(name: str) -> Link:
    for item in LINKS:
        if item.name == name:
            return item
    raise KeyError(f"no link {name!r}; links: {[item.name for item in LINKS]}")


def children(parent: str) -> list[Joint]:
    return [joint for joint in JOINTS if joint.parent == parent]


def subtree_mass(name: str) -> float:
    """Mass of a link and everything it carries [kg]."""
    return link(name).mass + sum(subtree_mass(joint.child) for joint in children(name))


# --------------------------------------------------------------------------------------- URDF

_URDF_ROTATION = {"x": "0 1.5707963267948966 0", "y": "1.5707963267948966 0 0", "z": "0 0 0"}


def _urdf_geometry(shape: Shape, indent: str) -> list[str]:
    if shape.kind == "box":
        geometry = f'<box size="{nums(shape.size)}"/>'
    else:
        geometry = f'<cylinder radius="{num(shape.size[0])}" length="{num(shape.size[1])}"/>'
    return [f'{indent}<origin xyz="{nums(shape.pos)}" rpy="{_URDF_ROTATION[shape.along]}"/>',
            f"{indent}<geometry>{geometry}</geometry>"]


def urdf_text(pneumatics: dict[str, ActuatorParameters]) -> str:
    """The URDF: links with inertials, named visuals, finger collisions, joints with limits."""
    lines = [
        '<?xml version="1.0"?>',
        "<!-- Five-DOF pneumatic pick-and-place arm after the Schrader Bellows MM2. Written by",
        "     scripts/build_arm_models.py from its link table; do not edit by hand. Geometry and",
        "     kinematics only: actuators, sensors and contact settings are in mm2_arm.xml. -->",
        '<robot name="mm2_arm">',
    ]
    for item in LINKS:
        if item.mass == 0.0 and not item.visuals and not item.collisions:
            lines.append(f'  <link name="{item.name}"/>')
            continue
        lines.append(f'  <link name="{item.name}">')
        if item.mass > 0.0:
            ixx, iyy, izz = item.inertia()
            lines += [
                "    <inertial>",
                f'      <origin xyz="{nums(item.com)}" rpy="0 0 0"/>',
                f'      <mass value="{num(item.mass)}"/>',
                f'      <inertia ixx="{num(ixx)}" ixy="0" ixz="0" iyy="{num(iyy)}" iyz="0" '
                f'izz="{num(izz)}"/>',
                "    </inertial>",
            ]
        for shape in item.visuals:
            lines.append(f'    <visual name="{shape.name}">')
            lines += _urdf_geometry(shape, "      ")
            lines.append(f'      <material name="{shape.name}"><color rgba="{nums(shape.rgba)}"/></material>')
            lines.append("    </visual>")
        for shape in item.collisions:
            lines.append(f'    <collision name="{shape.name}">')
            lines += _urdf_geometry(shape, "      ")
            lines.append("    </collision>")
        lines.append("  </link>")
    for joint in JOINTS:
        lines += [
            f'  <joint name="{joint.name}" type="{joint.kind}">',
            f'    <parent link="{joint.parent}"/>',
            f'    <child link="{joint.child}"/>',
            f'    <origin xyz="{nums(joint.origin)}" rpy="0 0 0"/>',
        ]
        if joint.kind != "fixed":
            driver = joint.mimic or joint.name
            lines += [
                f'    <axis xyz="{nums(joint.axis)}"/>',
                f'    <limit lower="{num(joint.lower)}" upper="{num(joint.upper)}" '
                f'effort="{num(effort_limit(pneumatics[driver]))}" velocity="{num(joint.speed)}"/>',
            ]
            if joint.mimic:
                lines.append(f'    <mimic joint="{joint.mimic}" multiplier="1" offset="0"/>')
        lines.append("  </joint>")
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------- MJCF

_MJCF_AXIS = {"x": "1 0 0", "y": "0 1 0", "z": "0 0 1"}


def _mjcf_geom(shape: Shape, cls: str) -> str:
    if shape.kind == "box":
        size = nums(tuple(0.5 * s for s in shape.size))
    else:
        size = nums((shape.size[0], 0.5 * shape.size[1]))
    axis = f' zaxis="{_MJCF_AXIS[shape.along]}"' if shape.kind == "cylinder" and shape.along != "z" else ""
    rgba = f' rgba="{nums(shape.rgba)}"' if cls == "visual" else ""
    return (f'<geom name="{shape.name}" class="{cls}" type="{shape.kind}" size="{size}" '
            f'pos="{nums(shape.pos)}"{axis}{rgba}/>')


def _mjcf_body(name: str, indent: str) -> list[str]:
    item = link(name)
    lines: list[str] = []
    if item.mass > 0.0:
        lines.append(f'{indent}<inertial pos="{nums(item.com)}" mass="{num(item.mass)}" '
                     f'diaginertia="{nums(item.inertia())}"/>')
    lines += [indent + _mjcf_geom(shape, "visual") for shape in item.visuals]
    lines += [indent + _mjcf_geom(shape, "pad") for shape in item.collisions]
    if name == "tool":
        lines.append(f'{indent}<site name="tool" size="0.006" rgba="1 0.1 0.1 1"/>')
    for joint in children(name):
        lines.append(f'{indent}<body name="{joint.child}" pos="{nums(joint.origin)}">')
        if joint.kind != "fixed":
            cls = "vane_hinge" if joint.kind == "revolute" else "piston_slide"
            lines.append(f'{indent}  <joint name="{joint.name}" class="{cls}" axis="{nums(joint.axis)}" '
                         f'range="{num(joint.lower)} {num(joint.upper)}"/>')
        lines += _mjcf_body(joint.child, indent + "  ")
        lines.append(f"{indent}</body>")
    return lines


def holding_pressure(params: ActuatorParameters, load: float) -> float:
    """Chamber-1 pressure that balances chamber 2 and a static load against chamber 1 (eq 14) [Pa]."""
    return operating_pressure(params, external_force=load)


def static_load(joint: str) -> float:
    """Static load against chamber 1 at the home pose [N] or [N m]: gravity on the lift only."""
    return GRAVITY * subtree_mass("lift_carriage") if joint == "lift" else 0.0


def effort_limit(params: ActuatorParameters) -> float:
    """Largest chamber-1 force or torque, D1 (ps1 - p4) [N] or [N m] (URDF effort)."""
    return round(params.controlled_displacement * (params.supply_pressure - params.atmospheric_pressure), 1)


def mjcf_text(pneumatics: dict[str, ActuatorParameters]) -> str:
    """The MJCF robot: bodies and joints from the tables plus actuators, sensors and keyframe."""
    home_qpos = [HOME[j.mimic] if j.mimic else HOME[j.name] for j in JOINTS if j.kind != "fixed"]
    home_act = []
    for name in ACTUATED:
        home_act += [0.0, 0.0, round(holding_pressure(pneumatics[name], static_load(name)))]
    lines = [
        "<!--",
        "  Five-DOF pneumatic pick-and-place arm after the paper's Schrader Bellows MM2 robot. Written",
        "  by scripts/build_arm_models.py from the same table as mm2_arm.urdf; do not edit by hand.",
        "  Pneumatic parameters live in pneumatics.toml; pneumarm writes them into each actuator's",
        "  dynprm/gainprm/biasprm and each joint's frictionloss when the model is loaded. Chamber 1",
        "  pushes each joint in the direction of its gear: +q (gear 1) for all but the gripper, whose",
        "  joint is the finger opening and whose chamber 1 closes it (gear -1). Sources: README.md.",
        "-->",
        '<mujoco model="mm2_arm">',
        '  <compiler angle="radian" autolimits="true"/>',
        '  <option timestep="2.5e-4" integrator="Euler"/>',
        "",
        "  <default>",
        '    <default class="pneumatic">',
        "      <!-- act = [net mass into chamber 1 (kg), mass drawn from the supplies (kg), p1 (Pa)] -->",
        '      <general dyntype="user" gaintype="user" biastype="user" actdim="3" ctrlrange="0 1"/>',
        "    </default>",
        '    <default class="piston_slide">',
        "      <!-- Near-rigid friction constraint so a load below stiction creeps < 0.01 mm in 10 s; its time",
        "           constant is 2 dt, the smallest MuJoCo keeps (a smaller one is raised to 2 dt). -->",
        '      <joint type="slide" solreffriction="0.0005 1" solimpfriction="0.9999 0.9999 0.001 0.5 2"',
        '             solreflimit="0.002 1" solimplimit="0.99 0.999 0.001 0.5 2"/>',
        "    </default>",
        '    <default class="vane_hinge">',
        '      <joint type="hinge" solreffriction="0.0005 1" solimpfriction="0.9999 0.9999 0.001 0.5 2"',
        '             solreflimit="0.002 1" solimplimit="0.99 0.999 0.001 0.5 2"/>',
        "    </default>",
        '    <default class="visual">',
        '      <geom contype="0" conaffinity="0" group="1"/>',
        "    </default>",
        '    <default class="pad">',
        "      <!-- Finger pads: the only robot geoms that collide. Stiff, well damped contact so a",
        "           10-30 N grip holds a few hundred grams without slip at dt = 1e-4 s. -->",
        '      <geom type="box" group="3" condim="3" friction="1 0.005 0.0001" solref="0.002 1"',
        '            solimp="0.999 0.9999 0.001 0.5 2" rgba="0.2 0.35 0.7 0.5"/>',
        "    </default>",
        "  </default>",
        "",
        "  <worldbody>",
    ]
    for joint in children("world"):
        lines.append(f'    <body name="{joint.child}" pos="{nums(joint.origin)}">')
        lines += _mjcf_body(joint.child, "      ")
        lines.append("    </body>")
    lines += [
        "  </worldbody>",
        "",
        "  <equality>",
        "    <!-- The gripper cylinder drives both fingers: the mirror finger copies the finger joint. -->",
    ]
    for joint in JOINTS:
        if joint.mimic:
            lines.append(f'    <joint name="{joint.name}" joint1="{joint.name}" joint2="{joint.mimic}" '
                         'polycoef="0 1 0 0 0" solref="0.001 1" solimp="0.99 0.999 0.0001 0.5 2"/>')
    lines += ["  </equality>", "", "  <actuator>"]
    lines += [f'    <general name="{name}" class="pneumatic" joint="{name}" gear="{GEARS[name]}"/>'
              for name in ACTUATED]
    lines += ["  </actuator>", "",
              "  <!-- For users of this MJCF outside pneumarm (MuJoCo's viewer, tools that read sensordata).",
              "       pneumarm's sensor front end reads qpos, qvel and act by address, with its own A/D,",
              "       noise and the controller's filters on top, and does not read these. -->",
              "  <sensor>"]
    for joint in JOINTS:
        if joint.kind != "fixed":
            lines.append(f'    <jointpos name="{joint.name}_position" joint="{joint.name}"/>')
            lines.append(f'    <jointvel name="{joint.name}_velocity" joint="{joint.name}"/>')
    lines += [f'    <actuatorfrc name="{name}_force" actuator="{name}"/>' for name in ACTUATED]
    lines += [
        '    <framepos name="tool_position" objtype="site" objname="tool"/>',
        '    <framequat name="tool_orientation" objtype="site" objname="tool"/>',
        "  </sensor>",
        "",
        "  <keyframe>",
        "    <!-- Arm raised and retracted, gripper open; each p1 holds its joint's static load. A",
        "         scene with more joints (scene.xml: the free object) completes qpos from its bodies. -->",
        f'    <key name="home" qpos="{nums(home_qpos)}" ctrl="{nums([0.0] * len(ACTUATED))}"',
        f'         act="{nums(home_act)}"/>',
        "  </keyframe>",
        "</mujoco>",
    ]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------- report

def report() -> str:
    parameters = load_parameter_file(PNEUMATICS_PATH)
    joints = {joint.name: joint for joint in JOINTS}
    rows = ["| joint | p1 hold [kPa] | band [kPa] | capacity duty 1 / duty 0 | inner-loop gain [1/s] "
            "| tau [ms] |",
            "|---|---:|---:|---:|---:|---:|"]
    for name in ACTUATED:
        params = parameters.actuators[name]
        joint = joints[name]
        load = static_load(name)
        mid = 0.5 * (joint.lower + joint.upper)
        gain = pressure_loop_gain(params, mid, parameters.cascades[name].pwm_band, load, GEARS[name])
        p4, ps1 = params.atmospheric_pressure, params.supply_pressure
        offset = params.regulated_displacement * (params.regulated_pressure - p4)
        push = params.controlled_displacement * (ps1 - p4) - offset - load
        pull = -offset - load
        rows.append(f"| {name} | {holding_pressure(params, load) / 1e3:.1f} | {p4 / 1e3:.1f}-{ps1 / 1e3:.0f} "
                    f"| {push:+.2f} / {pull:+.2f} | {gain:.1f} | {1e3 / gain:.0f} |")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="fail if the files are out of date")
    parser.add_argument("--report", action="store_true", help="print the actuator sizing table")
    args = parser.parse_args(argv)
    if args.report:
        print(report())
        return 0
    pneumatics = load_parameter_file(PNEUMATICS_PATH).actuators
    outputs = {URDF_PATH: urdf_text(pneumatics), MJCF_PATH: mjcf_text(pneumatics)}
    stale = [path for path, text in outputs.items()
             if not path.exists() or path.read_text(encoding="utf-8") != text]
    if args.check:
        for path in stale:
            print(f"{path.name} is out of date: run scripts/build_arm_models.py", file=sys.stderr)
        return 1 if stale else 0
    for path, text in outputs.items():
        path.write_text(text, encoding="utf-8")
        print(f"wrote {path.relative_to(MODEL_DIR.parent.parent)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
