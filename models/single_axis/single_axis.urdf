<?xml version="1.0"?>
<!-- Geometry and kinematics of the single-axis testbed, for the viewer; single_axis.xml is the
     simulated model and tests/test_single_axis_model.py keeps the two in agreement. -->
<robot name="single_axis">
  <link name="world"/>
  <link name="cylinder_barrel">
    <visual name="barrel">
      <origin xyz="-0.125 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.016" length="0.24"/></geometry>
      <material name="barrel_grey"><color rgba="0.6 0.6 0.65 1"/></material>
    </visual>
    <visual name="rail">
      <origin xyz="0.1 0 -0.03" rpy="0 0 0"/>
      <geometry><box size="0.4 0.04 0.01"/></geometry>
      <material name="rail_grey"><color rgba="0.3 0.3 0.3 1"/></material>
    </visual>
  </link>
  <joint name="cylinder_barrel_mount" type="fixed">
    <parent link="world"/>
    <child link="cylinder_barrel"/>
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
  </joint>
  <link name="carriage">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="6.5"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
    <visual name="piston_rod">
      <origin xyz="-0.085 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.008" length="0.23"/></geometry>
      <material name="rod_steel"><color rgba="0.85 0.85 0.9 1"/></material>
    </visual>
    <visual name="load">
      <origin xyz="0.06 0 0" rpy="0 0 0"/>
      <geometry><box size="0.06 0.08 0.06"/></geometry>
      <material name="load_orange"><color rgba="0.8 0.4 0.1 1"/></material>
    </visual>
  </link>
  <joint name="extend" type="prismatic">
    <parent link="cylinder_barrel"/>
    <child link="carriage"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="0.2" effort="150" velocity="1"/>
  </joint>
</robot>
