<?xml version="1.0"?>
<!-- Five-DOF pneumatic pick-and-place arm after the Schrader Bellows MM2. Written by
     scripts/build_arm_models.py from its link table; do not edit by hand. Geometry and
     kinematics only: actuators, sensors and contact settings are in mm2_arm.xml. -->
<robot name="mm2_arm">
  <link name="world"/>
  <link name="base">
    <inertial>
      <origin xyz="0 0 0.2" rpy="0 0 0"/>
      <mass value="12"/>
      <inertia ixx="0.1924" ixy="0" ixz="0" iyy="0.1924" iyz="0" izz="0.0648"/>
    </inertial>
    <visual name="base_plate">
      <origin xyz="0 0 0.01" rpy="0 0 0"/>
      <geometry><box size="0.3 0.3 0.02"/></geometry>
      <material name="base_plate"><color rgba="0.25 0.26 0.28 1"/></material>
    </visual>
    <visual name="pedestal">
      <origin xyz="0 0 0.205" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.37"/></geometry>
      <material name="pedestal"><color rgba="0.25 0.26 0.28 1"/></material>
    </visual>
    <visual name="yaw_vane_housing">
      <origin xyz="0 0 0.42" rpy="0 0 0"/>
      <geometry><cylinder radius="0.09" length="0.06"/></geometry>
      <material name="yaw_vane_housing"><color rgba="0.62 0.63 0.66 1"/></material>
    </visual>
  </link>
  <link name="turret">
    <inertial>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <mass value="3"/>
      <inertia ixx="0.0436" ixy="0" ixz="0" iyy="0.0436" iyz="0" izz="0.0072"/>
    </inertial>
    <visual name="turret_flange">
      <origin xyz="0 0 0.01" rpy="0 0 0"/>
      <geometry><cylinder radius="0.08" length="0.02"/></geometry>
      <material name="turret_flange"><color rgba="0.9 0.45 0.1 1"/></material>
    </visual>
    <visual name="lift_column">
      <origin xyz="0 0 0.22" rpy="0 0 0"/>
      <geometry><box size="0.06 0.06 0.4"/></geometry>
      <material name="lift_column"><color rgba="0.8 0.81 0.84 1"/></material>
    </visual>
    <visual name="lift_cylinder">
      <origin xyz="-0.055 0 0.17" rpy="0 0 0"/>
      <geometry><cylinder radius="0.022" length="0.3"/></geometry>
      <material name="lift_cylinder"><color rgba="0.62 0.63 0.66 1"/></material>
    </visual>
  </link>
  <link name="lift_carriage">
    <inertial>
      <origin xyz="0.06 0 0" rpy="0 0 0"/>
      <mass value="2.5"/>
      <inertia ixx="0.00416667" ixy="0" ixz="0" iyy="0.0208333" iyz="0" izz="0.0208333"/>
    </inertial>
    <visual name="carriage_block">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.1 0.1 0.1"/></geometry>
      <material name="carriage_block"><color rgba="0.9 0.45 0.1 1"/></material>
    </visual>
    <visual name="extend_barrel">
      <origin xyz="0.175 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.022" length="0.25"/></geometry>
      <material name="extend_barrel"><color rgba="0.62 0.63 0.66 1"/></material>
    </visual>
  </link>
  <link name="extend_slide">
    <inertial>
      <origin xyz="0.18 0 0" rpy="0 0 0"/>
      <mass value="5.18"/>
      <inertia ixx="0.00707933" ixy="0" ixz="0" iyy="0.0650953" iyz="0" izz="0.0666493"/>
    </inertial>
    <visual name="piston_rod">
      <origin xyz="0.11 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.008" length="0.22"/></geometry>
      <material name="piston_rod"><color rgba="0.8 0.81 0.84 1"/></material>
    </visual>
    <visual name="guide_rod_left">
      <origin xyz="0.07 0.035 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.008" length="0.3"/></geometry>
      <material name="guide_rod_left"><color rgba="0.8 0.81 0.84 1"/></material>
    </visual>
    <visual name="guide_rod_right">
      <origin xyz="0.07 -0.035 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.008" length="0.3"/></geometry>
      <material name="guide_rod_right"><color rgba="0.8 0.81 0.84 1"/></material>
    </visual>
    <visual name="tooling_plate">
      <origin xyz="0.23 0 0" rpy="0 0 0"/>
      <geometry><box size="0.02 0.11 0.08"/></geometry>
      <material name="tooling_plate"><color rgba="0.9 0.45 0.1 1"/></material>
    </visual>
    <visual name="wrist_vane_housing">
      <origin xyz="0.27 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.035" length="0.06"/></geometry>
      <material name="wrist_vane_housing"><color rgba="0.62 0.63 0.66 1"/></material>
    </visual>
  </link>
  <link name="gripper_body">
    <inertial>
      <origin xyz="0.035 0 0" rpy="0 0 0"/>
      <mass value="1.2"/>
      <inertia ixx="0.00169" ixy="0" ixz="0" iyy="0.00074" iyz="0" izz="0.00193"/>
    </inertial>
    <visual name="wrist_flange">
      <origin xyz="0.005 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.035" length="0.01"/></geometry>
      <material name="wrist_flange"><color rgba="0.9 0.45 0.1 1"/></material>
    </visual>
    <visual name="gripper_housing">
      <origin xyz="0.04 0 0" rpy="0 0 0"/>
      <geometry><box size="0.06 0.12 0.05"/></geometry>
      <material name="gripper_housing"><color rgba="0.62 0.63 0.66 1"/></material>
    </visual>
  </link>
  <link name="finger_left">
    <inertial>
      <origin xyz="0.04 0.02 0" rpy="0 0 0"/>
      <mass value="0.06"/>
      <inertia ixx="8.5e-06" ixy="0" ixz="0" iyy="4e-05" iyz="0" izz="3.25e-05"/>
    </inertial>
    <visual name="finger_left_visual">
      <origin xyz="0.04 0.02 0" rpy="0 0 0"/>
      <geometry><box size="0.08 0.01 0.04"/></geometry>
      <material name="finger_left_visual"><color rgba="0.2 0.35 0.7 1"/></material>
    </visual>
    <collision name="finger_left_pad">
      <origin xyz="0.04 0.02 0" rpy="0 0 0"/>
      <geometry><box size="0.08 0.01 0.04"/></geometry>
    </collision>
  </link>
  <link name="finger_right">
    <inertial>
      <origin xyz="0.04 -0.02 0" rpy="0 0 0"/>
      <mass value="0.06"/>
      <inertia ixx="8.5e-06" ixy="0" ixz="0" iyy="4e-05" iyz="0" izz="3.25e-05"/>
    </inertial>
    <visual name="finger_right_visual">
      <origin xyz="0.04 -0.02 0" rpy="0 0 0"/>
      <geometry><box size="0.08 0.01 0.04"/></geometry>
      <material name="finger_right_visual"><color rgba="0.2 0.35 0.7 1"/></material>
    </visual>
    <collision name="finger_right_pad">
      <origin xyz="0.04 -0.02 0" rpy="0 0 0"/>
      <geometry><box size="0.08 0.01 0.04"/></geometry>
    </collision>
  </link>
  <link name="tool"/>
  <joint name="base_mount" type="fixed">
    <parent link="world"/>
    <child link="base"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <joint name="base_yaw" type="revolute">
    <parent link="base"/>
    <child link="turret"/>
    <origin xyz="0 0 0.45" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.6179938779914944" upper="2.6179938779914944" effort="31.9" velocity="3"/>
  </joint>
  <joint name="lift" type="prismatic">
    <parent link="turret"/>
    <child link="lift_carriage"/>
    <origin xyz="0 0 0.12" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.15" effort="320.7" velocity="0.5"/>
  </joint>
  <joint name="extend" type="prismatic">
    <parent link="lift_carriage"/>
    <child link="extend_slide"/>
    <origin xyz="0.1 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="0.2" effort="214.4" velocity="0.5"/>
  </joint>
  <joint name="wrist_roll" type="revolute">
    <parent link="extend_slide"/>
    <child link="gripper_body"/>
    <origin xyz="0.3 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.5707963267948966" upper="1.5707963267948966" effort="4" velocity="6"/>
  </joint>
  <joint name="gripper" type="prismatic">
    <parent link="gripper_body"/>
    <child link="finger_left"/>
    <origin xyz="0.07 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="0.03" effort="31.3" velocity="0.3"/>
  </joint>
  <joint name="gripper_mirror" type="prismatic">
    <parent link="gripper_body"/>
    <child link="finger_right"/>
    <origin xyz="0.07 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0" upper="0.03" effort="31.3" velocity="0.3"/>
    <mimic joint="gripper" multiplier="1" offset="0"/>
  </joint>
  <joint name="tool_mount" type="fixed">
    <parent link="gripper_body"/>
    <child link="tool"/>
    <origin xyz="0.11 0 0" rpy="0 0 0"/>
  </joint>
</robot>
