<?xml version="1.0"?>
<!-- A small five-joint arm with the joint names of mm2_arm, used by the viewer tests. -->
<robot name="toy_arm">
  <mujoco>
    <compiler discardvisual="false" fusestatic="false" angle="radian"/>
  </mujoco>
  <material name="grey"><color rgba="0.5 0.5 0.55 1"/></material>
  <material name="orange"><color rgba="0.9 0.5 0.1 1"/></material>

  <link name="base_link">
    <inertial><mass value="5"/><inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual name="base_plate">
      <origin xyz="0 0 0.02"/>
      <geometry><box size="0.2 0.2 0.04"/></geometry>
      <material name="grey"/>
    </visual>
  </link>

  <joint name="base_yaw" type="revolute">
    <parent link="base_link"/><child link="turret"/>
    <origin xyz="0 0 0.04"/><axis xyz="0 0 1"/>
    <limit lower="-1.5" upper="1.5" effort="50" velocity="2"/>
  </joint>
  <link name="turret">
    <inertial><mass value="2"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual name="turret_vane">
      <origin xyz="0 0 0.1"/>
      <geometry><cylinder radius="0.05" length="0.2"/></geometry>
      <material name="grey"/>
    </visual>
  </link>

  <joint name="lift" type="prismatic">
    <parent link="turret"/><child link="carriage"/>
    <origin xyz="0 0 0.2" rpy="0 0 0.3"/><axis xyz="0 0 1"/>
    <limit lower="0" upper="0.15" effort="200" velocity="0.5"/>
  </joint>
  <link name="carriage">
    <inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual name="carriage_block">
      <geometry><box size="0.08 0.08 0.08"/></geometry>
      <material name="grey"/>
    </visual>
  </link>

  <joint name="extend" type="prismatic">
    <parent link="carriage"/><child link="forearm"/>
    <origin xyz="0.04 0 0" rpy="0.1 0 0"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="0.2" effort="200" velocity="0.5"/>
  </joint>
  <link name="forearm">
    <inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual name="forearm_rod">
      <origin xyz="0.15 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.015" length="0.3"/></geometry>
      <material name="grey"/>
    </visual>
  </link>

  <joint name="wrist_roll" type="revolute">
    <parent link="forearm"/><child link="wrist"/>
    <origin xyz="0.3 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-3" upper="3" effort="10" velocity="3"/>
  </joint>
  <link name="wrist">
    <inertial><mass value="0.3"/><inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual name="wrist_housing">
      <geometry><sphere radius="0.03"/></geometry>
      <material name="orange"/>
    </visual>
  </link>

  <joint name="gripper" type="prismatic">
    <parent link="wrist"/><child link="finger_left"/>
    <origin xyz="0.05 0.01 0"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="0.03" effort="20" velocity="0.2"/>
  </joint>
  <link name="finger_left">
    <inertial><mass value="0.05"/><inertia ixx="1e-5" iyy="1e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual name="finger_left_pad">
      <origin xyz="0.02 0 0"/>
      <geometry><box size="0.04 0.01 0.02"/></geometry>
      <material name="orange"/>
    </visual>
  </link>

  <joint name="gripper_mirror" type="prismatic">
    <parent link="wrist"/><child link="finger_right"/>
    <origin xyz="0.05 -0.01 0"/><axis xyz="0 1 0"/>
    <limit lower="-0.03" upper="0" effort="20" velocity="0.2"/>
    <mimic joint="gripper" multiplier="-1" offset="0"/>
  </joint>
  <link name="finger_right">
    <inertial><mass value="0.05"/><inertia ixx="1e-5" iyy="1e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual name="finger_right_pad">
      <origin xyz="0.02 0 0"/>
      <geometry><box size="0.04 0.01 0.02"/></geometry>
      <material name="orange"/>
    </visual>
  </link>
</robot>
