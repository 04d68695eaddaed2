<!--
  Pick-and-place scene for the MM2-type arm: the robot on the floor beside a table, a 0.3 kg box
  to pick at yaw 0 and a place target at yaw +60 deg, both 0.61 m from the yaw axis (extend
  0.10 m) and reached with lift = 0.05 m. The home keyframe comes from mm2_arm.xml; the box's
  free joint takes its start pose below. Sources of every value: README.md.
-->
<mujoco model="mm2_arm_scene">
  <include file="mm2_arm.xml"/>

  <option timestep="2.5e-4" integrator="Euler"/>

  <statistic center="0.35 0.2 0.55" extent="1.1"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="-130" elevation="-25"/>
  </visual>

  <asset>
    <texture name="skybox" type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="512"
             height="3072"/>
    <texture name="groundplane" type="2d" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4"
             rgb2="0.1 0.2 0.3" markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5" reflectance="0.2"/>
  </asset>

  <default>
    <default class="grasped">
      <!-- The box: same contact as the finger pads (class "pad" in mm2_arm.xml), so the mixed
           contact keeps friction 1, condim 3 and the stiff, well damped solref/solimp. -->
      <geom type="box" condim="3" friction="1 0.005 0.0001" solref="0.002 1"
            solimp="0.999 0.9999 0.001 0.5 2"/>
    </default>
    <default class="furniture">
      <geom type="box" friction="1 0.005 0.0001" solref="0.004 1" rgba="0.55 0.42 0.3 1"/>
    </default>
  </default>

  <worldbody>
    <light name="key_light" pos="0.3 -0.6 1.8" dir="0 0.3 -1" directional="false"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="groundplane"/>

    <!-- Table top 0.58 m high over x = 0.2..0.85 m, y = -0.35..0.75 m. -->
    <body name="table" pos="0.525 0.2 0">
      <geom name="table_top" class="furniture" size="0.325 0.55 0.02" pos="0 0 0.56"/>
      <geom name="table_leg_1" class="furniture" size="0.02 0.02 0.27" pos="0.285 0.51 0.27" contype="0"
            conaffinity="0"/>
      <geom name="table_leg_2" class="furniture" size="0.02 0.02 0.27" pos="-0.285 0.51 0.27" contype="0"
            conaffinity="0"/>
      <geom name="table_leg_3" class="furniture" size="0.02 0.02 0.27" pos="0.285 -0.51 0.27" contype="0"
            conaffinity="0"/>
      <geom name="table_leg_4" class="furniture" size="0.02 0.02 0.27" pos="-0.285 -0.51 0.27" contype="0"
            conaffinity="0"/>
    </body>

    <!-- 50 x 50 x 80 mm, 0.3 kg box resting on the table, centre at the grasp height. -->
    <body name="object" pos="0.61 0 0.62">
      <freejoint name="object"/>
      <inertial pos="0 0 0" mass="0.3" diaginertia="0.0002225 0.0002225 0.000125"/>
      <geom name="object" class="grasped" size="0.025 0.025 0.04" rgba="0.85 0.2 0.2 1"/>
      <site name="object_center" size="0.005" rgba="1 1 1 1"/>
    </body>

    <!-- Where the box centre should end: yaw +60 deg, same radius and height as the start. -->
    <site name="place_target" type="box" size="0.025 0.025 0.04" pos="0.305 0.5282754963085076 0.62"
          rgba="0.2 0.8 0.3 0.35"/>
  </worldbody>

  <sensor>
    <framepos name="object_position" objtype="body" objname="object"/>
    <framequat name="object_orientation" objtype="body" objname="object"/>
  </sensor>
</mujoco>
