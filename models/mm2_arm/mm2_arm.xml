<!--
  Five-DOF pneumatic pick-and-place arm after the paper's Schrader Bellows MM2 robot. Written
  by scripts/build_arm_models.py from the same table as mm2_arm.urdf; do not edit by hand.
  Pneumatic parameters live in pneumatics.toml; pneumarm writes them into each actuator's
  dynprm/gainprm/biasprm and each joint's frictionloss when the model is loaded. Chamber 1
  pushes each joint in the direction of its gear: +q (gear 1) for all but the gripper, whose
  joint is the finger opening and whose chamber 1 closes it (gear -1). Sources: README.md.
-->
<mujoco model="mm2_arm">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="2.5e-4" integrator="Euler"/>

  <default>
    <default class="pneumatic">
      <!-- act = [net mass into chamber 1 (kg), mass drawn from the supplies (kg), p1 (Pa)] -->
      <general dyntype="user" gaintype="user" biastype="user" actdim="3" ctrlrange="0 1"/>
    </default>
    <default class="piston_slide">
      <!-- Near-rigid friction constraint so a load below stiction creeps < 0.01 mm in 10 s; its time
           constant is 2 dt, the smallest MuJoCo keeps (a smaller one is raised to 2 dt). -->
      <joint type="slide" solreffriction="0.0005 1" solimpfriction="0.9999 0.9999 0.001 0.5 2"
             solreflimit="0.002 1" solimplimit="0.99 0.999 0.001 0.5 2"/>
    </default>
    <default class="vane_hinge">
      <joint type="hinge" solreffriction="0.0005 1" solimpfriction="0.9999 0.9999 0.001 0.5 2"
             solreflimit="0.002 1" solimplimit="0.99 0.999 0.001 0.5 2"/>
    </default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1"/>
    </default>
    <default class="pad">
      <!-- Finger pads: the only robot geoms that collide. Stiff, well damped contact so a
           10-30 N grip holds a few hundred grams without slip at dt = 1e-4 s. -->
      <geom type="box" group="3" condim="3" friction="1 0.005 0.0001" solref="0.002 1"
            solimp="0.999 0.9999 0.001 0.5 2" rgba="0.2 0.35 0.7 0.5"/>
    </default>
  </default>

  <worldbody>
    <body name="base" pos="0 0 0">
      <inertial pos="0 0 0.2" mass="12" diaginertia="0.1924 0.1924 0.0648"/>
      <geom name="base_plate" class="visual" type="box" size="0.15 0.15 0.01" pos="0 0 0.01" rgba="0.25 0.26 0.28 1"/>
      <geom name="pedestal" class="visual" type="cylinder" size="0.07 0.185" pos="0 0 0.205" rgba="0.25 0.26 0.28 1"/>
      <geom name="yaw_vane_housing" class="visual" type="cylinder" size="0.09 0.03" pos="0 0 0.42" rgba="0.62 0.63 0.66 1"/>
      <body name="turret" pos="0 0 0.45">
        <joint name="base_yaw" class="vane_hinge" axis="0 0 1" range="-2.6179938779914944 2.6179938779914944"/>
        <inertial pos="0 0 0.15" mass="3" diaginertia="0.0436 0.0436 0.0072"/>
        <geom name="turret_flange" class="visual" type="cylinder" size="0.08 0.01" pos="0 0 0.01" rgba="0.9 0.45 0.1 1"/>
        <geom name="lift_column" class="visual" type="box" size="0.03 0.03 0.2" pos="0 0 0.22" rgba="0.8 0.81 0.84 1"/>
        <geom name="lift_cylinder" class="visual" type="cylinder" size="0.022 0.15" pos="-0.055 0 0.17" rgba="0.62 0.63 0.66 1"/>
        <body name="lift_carriage" pos="0 0 0.12">
          <joint name="lift" class="piston_slide" axis="0 0 1" range="0 0.15"/>
          <inertial pos="0.06 0 0" mass="2.5" diaginertia="0.00416667 0.0208333 0.0208333"/>
          <geom name="carriage_block" class="visual" type="box" size="0.05 0.05 0.05" pos="0 0 0" rgba="0.9 0.45 0.1 1"/>
          <geom name="extend_barrel" class="visual" type="cylinder" size="0.022 0.125" pos="0.175 0 0" zaxis="1 0 0" rgba="0.62 0.63 0.66 1"/>
          <body name="extend_slide" pos="0.1 0 0">
            <joint name="extend" class="piston_slide" axis="1 0 0" range="0 0.2"/>
            <inertial pos="0.18 0 0" mass="5.18" diaginertia="0.00707933 0.0650953 0.0666493"/>
            <geom name="piston_rod" class="visual" type="cylinder" size="0.008 0.11" pos="0.11 0 0" zaxis="1 0 0" rgba="0.8 0.81 0.84 1"/>
            <geom name="guide_rod_left" class="visual" type="cylinder" size="0.008 0.15" pos="0.07 0.035 0" zaxis="1 0 0" rgba="0.8 0.81 0.84 1"/>
            <geom name="guide_rod_right" class="visual" type="cylinder" size="0.008 0.15" pos="0.07 -0.035 0" zaxis="1 0 0" rgba="0.8 0.81 0.84 1"/>
            <geom name="tooling_plate" class="visual" type="box" size="0.01 0.055 0.04" pos="0.23 0 0" rgba="0.9 0.45 0.1 1"/>
            <geom name="wrist_vane_housing" class="visual" type="cylinder" size="0.035 0.03" pos="0.27 0 0" zaxis="1 0 0" rgba="0.62 0.63 0.66 1"/>
            <body name="gripper_body" pos="0.3 0 0">
              <joint name="wrist_roll" class="vane_hinge" axis="1 0 0" range="-1.5707963267948966 1.5707963267948966"/>
              <inertial pos="0.035 0 0" mass="1.2" diaginertia="0.00169 0.00074 0.00193"/>
              <geom name="wrist_flange" class="visual" type="cylinder" size="0.035 0.005" pos="0.005 0 0" zaxis="1 0 0" rgba="0.9 0.45 0.1 1"/>
              <geom name="gripper_housing" class="visual" type="box" size="0.03 0.06 0.025" pos="0.04 0 0" rgba="0.62 0.63 0.66 1"/>
              <body name="finger_left" pos="0.07 0 0">
                <joint name="gripper" class="piston_slide" axis="0 1 0" range="0 0.03"/>
                <inertial pos="0.04 0.02 0" mass="0.06" diaginertia="8.5e-06 4e-05 3.25e-05"/>
                <geom name="finger_left_visual" class="visual" type="box" size="0.04 0.005 0.02" pos="0.04 0.02 0" rgba="0.2 0.35 0.7 1"/>
                <geom name="finger_left_pad" class="pad" type="box" size="0.04 0.005 0.02" pos="0.04 0.02 0"/>
              </body>
              <body name="finger_right" pos="0.07 0 0">
                <joint name="gripper_mirror" class="piston_slide" axis="0 -1 0" range="0 0.03"/>
                <inertial pos="0.04 -0.02 0" mass="0.06" diaginertia="8.5e-06 4e-05 3.25e-05"/>
                <geom name="finger_right_visual" class="visual" type="box" size="0.04 0.005 0.02" pos="0.04 -0.02 0" rgba="0.2 0.35 0.7 1"/>
                <geom name="finger_right_pad" class="pad" type="box" size="0.04 0.005 0.02" pos="0.04 -0.02 0"/>
              </body>
              <body name="tool" pos="0.11 0 0">
                <site name="tool" size="0.006" rgba="1 0.1 0.1 1"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <equality>
    <!-- The gripper cylinder drives both fingers: the mirror finger copies the finger joint. -->
    <joint name="gripper_mirror" joint1="gripper_mirror" joint2="gripper" polycoef="0 1 0 0 0" solref="0.001 1" solimp="0.99 0.999 0.0001 0.5 2"/>
  </equality>

  <actuator>
    <general name="base_yaw" class="pneumatic" joint="base_yaw" gear="1"/>
    <general name="lift" class="pneumatic" joint="lift" gear="1"/>
    <general name="extend" class="pneumatic" joint="extend" gear="1"/>
    <general name="wrist_roll" class="pneumatic" joint="wrist_roll" gear="1"/>
    <general name="gripper" class="pneumatic" joint="gripper" gear="-1"/>
  </actuator>

  <!-- For users of this MJCF outside pneumarm (MuJoCo's viewer, tools that read sensordata).
       pneumarm's sensor front end reads qpos, qvel and act by address, with its own A/D,
       noise and the controller's filters on top, and does not read these. -->
  <sensor>
    <jointpos name="base_yaw_position" joint="base_yaw"/>
    <jointvel name="base_yaw_velocity" joint="base_yaw"/>
    <jointpos name="lift_position" joint="lift"/>
    <jointvel name="lift_velocity" joint="lift"/>
    <jointpos name="extend_position" joint="extend"/>
    <jointvel name="extend_velocity" joint="extend"/>
    <jointpos name="wrist_roll_position" joint="wrist_roll"/>
    <jointvel name="wrist_roll_velocity" joint="wrist_roll"/>
    <jointpos name="gripper_position" joint="gripper"/>
    <jointvel name="gripper_velocity" joint="gripper"/>
    <jointpos name="gripper_mirror_position" joint="gripper_mirror"/>
    <jointvel name="gripper_mirror_velocity" joint="gripper_mirror"/>
    <actuatorfrc name="base_yaw_force" actuator="base_yaw"/>
    <actuatorfrc name="lift_force" actuator="lift"/>
    <actuatorfrc name="extend_force" actuator="extend"/>
    <actuatorfrc name="wrist_roll_force" actuator="wrist_roll"/>
    <actuatorfrc name="gripper_force" actuator="gripper"/>
    <framepos name="tool_position" objtype="site" objname="tool"/>
    <framequat name="tool_orientation" objtype="site" objname="tool"/>
  </sensor>

  <keyframe>
    <!-- Arm raised and retracted, gripper open; each p1 holds its joint's static load. A
         scene with more joints (scene.xml: the free object) completes qpos from its bodies. -->
    <key name="home" qpos="0 0.1 0 0 0.03 0.03" ctrl="0 0 0 0 0"
         act="0 0 300000 0 0 295899 0 0 182347 0 0 300000 0 0 184203"/>
  </keyframe>
</mujoco>
