<!--
  Single-axis testbed: the extension/retract actuator of the paper's five-DOF pneumatic robot
  (Schrader Bellows MM2) on a horizontal slide. Pneumatic parameters live in pneumatics.toml;
  pneumarm writes them into the actuator's dynprm/gainprm/biasprm and the joint's frictionloss
  when the model is loaded. See README.md for the source of every value.
-->
<mujoco model="single_axis">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="1e-4" integrator="Euler"/>

  <default>
    <default class="pneumatic">
      <!-- act = [net mass into chamber 1 (kg), mass drawn from the supplies (kg), p1 (Pa)] -->
      <general dyntype="user" gaintype="user" biastype="user" actdim="3" ctrlrange="0 1"/>
    </default>
    <default class="piston_slide">
      <!-- Near-rigid friction constraint so a load below stiction creeps < 0.01 mm in 10 s. -->
      <joint type="slide" solreffriction="0.0002 1" solimpfriction="0.9999 0.9999 0.001 0.5 2"
             solreflimit="0.002 1" solimplimit="0.99 0.999 0.001 0.5 2"/>
    </default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1"/>
    </default>
  </default>

  <worldbody>
    <light name="key_light" pos="0.1 -0.5 0.8" dir="0 0.5 -0.8"/>
    <body name="cylinder_barrel" pos="0 0 0.05">
      <geom name="barrel" class="visual" type="cylinder" size="0.016 0.12" pos="-0.125 0 0"
            zaxis="1 0 0" rgba="0.6 0.6 0.65 1"/>
      <geom name="rail" class="visual" type="box" size="0.2 0.02 0.005" pos="0.1 0 -0.03"
            rgba="0.3 0.3 0.3 1"/>
      <body name="carriage">
        <joint name="extend" class="piston_slide" axis="1 0 0" range="0 0.2"/>
        <inertial pos="0 0 0" mass="6.5" diaginertia="0.01 0.01 0.01"/>
        <!-- The carriage frame is the rod end: the rod runs back into the barrel. -->
        <geom name="piston_rod" class="visual" type="cylinder" size="0.008 0.115" pos="-0.085 0 0"
              zaxis="1 0 0" rgba="0.85 0.85 0.9 1"/>
        <geom name="load" class="visual" type="box" size="0.03 0.04 0.03" pos="0.06 0 0"
              rgba="0.8 0.4 0.1 1"/>
        <site name="load_site" pos="0.06 0 0"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <general name="extend" class="pneumatic" joint="extend"/>
  </actuator>

  <!-- For users of this MJCF outside pneumarm; pneumarm's sensor front end reads qpos, qvel
       and act by address (with its own A/D, noise and filters) and does not read these. -->
  <sensor>
    <jointpos name="extend_position" joint="extend"/>
    <jointvel name="extend_velocity" joint="extend"/>
    <actuatorfrc name="extend_force" actuator="extend"/>
  </sensor>

  <keyframe>
    <key name="home" qpos="0" act="0 0 101300"/>
  </keyframe>
</mujoco>
