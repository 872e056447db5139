<?xml version="1.0"?>
<!-- Floating parallel-jaw gripper: palm plus two prismatic fingers, max opening 8 cm.
     Frame: z = approach (palm towards fingertips), x = closing axis. Fingertips at z = 0.06 m.
     Finger joint q is the distance of a pad's inner face from the centre (opening = 2 q). -->
<robot name="parallel_jaw">
  <link name="palm">
    <inertial>
      <!-- at the link origin: PyBullet reports and constrains a base by its inertial frame -->
      <origin xyz="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.0003" ixy="0" ixz="0" iyy="0.0003" iyz="0" izz="0.0003"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.01"/>
      <geometry><box size="0.11 0.03 0.02"/></geometry>
      <material name="grey"><color rgba="0.3 0.3 0.3 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 -0.01"/>
      <geometry><box size="0.11 0.03 0.02"/></geometry>
    </collision>
  </link>
  <link name="finger_left">
    <inertial>
      <origin xyz="-0.005 0 0"/>
      <mass value="0.03"/>
      <inertia ixx="0.00001" ixy="0" ixz="0" iyy="0.00001" iyz="0" izz="0.00001"/>
    </inertial>
    <visual>
      <origin xyz="-0.005 0 0"/>
      <geometry><box size="0.01 0.02 0.06"/></geometry>
      <material name="dark"><color rgba="0.15 0.15 0.15 1"/></material>
    </visual>
    <collision>
      <origin xyz="-0.005 0 0"/>
      <geometry><box size="0.01 0.02 0.06"/></geometry>
    </collision>
  </link>
  <link name="finger_right">
    <inertial>
      <origin xyz="0.005 0 0"/>
      <mass value="0.03"/>
      <inertia ixx="0.00001" ixy="0" ixz="0" iyy="0.00001" iyz="0" izz="0.00001"/>
    </inertial>
    <visual>
      <origin xyz="0.005 0 0"/>
      <geometry><box size="0.01 0.02 0.06"/></geometry>
      <material name="dark"><color rgba="0.15 0.15 0.15 1"/></material>
    </visual>
    <collision>
      <origin xyz="0.005 0 0"/>
      <geometry><box size="0.01 0.02 0.06"/></geometry>
    </collision>
  </link>
  <joint name="joint_left" type="prismatic">
    <parent link="palm"/>
    <child link="finger_left"/>
    <origin xyz="0 0 0.03"/>
    <axis xyz="-1 0 0"/>
    <limit lower="0" upper="0.04" effort="20" velocity="0.2"/>
  </joint>
  <joint name="joint_right" type="prismatic">
    <parent link="palm"/>
    <child link="finger_right"/>
    <origin xyz="0 0 0.03"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="0.04" effort="20" velocity="0.2"/>
  </joint>
</robot>
