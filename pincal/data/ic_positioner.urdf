<?xml version="1.0"?>
<!--
  Two-axis part positioner of ros-industrial/industrial_calibration's kinematic calibration
  example (Apache-2.0; data in robots/ic_positioner_poses/). Nominal classic D-H from their
  examples/kinematic_calibration.cpp, each row Trans z(d) Rot z(theta + q) Trans x(r) Rot x(alpha):
    root (the camera's mount frame) -> positioner base: Trans(2.2, 0, 1.6) Rot x(pi/2)
    j1: d = 0,      theta = 0,     r = 0, alpha = -pi/2
    j2: d = -0.475, theta = -pi/2, r = 0, alpha = 0
  Since Rot z(q) commutes with Trans z(d), row i is Rot z(q_i) . [Trans z(d) Rot z(theta) Trans x(r)
  Rot x(alpha)]: joint i turns about z of its origin frame, and the bracket is the origin of the
  next joint (row 2's is the fixed joint to target_mount, the frame the target is bolted to).
-->
<robot name="ic_positioner">
  <link name="world"/>
  <link name="positioner_base">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="20"/>
      <inertia ixx="0.4" ixy="0" ixz="0" iyy="0.4" iyz="0" izz="0.4"/>
    </inertial>
    <visual>
      <geometry><cylinder radius="0.2" length="0.1"/></geometry>
    </visual>
  </link>
  <link name="link1">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="10"/>
      <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/>
    </inertial>
    <visual>
      <geometry><box size="0.3 0.3 0.1"/></geometry>
    </visual>
  </link>
  <link name="link2">
    <inertial>
      <origin xyz="0 0 -0.4" rpy="0 0 0"/>
      <mass value="5"/>
      <inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.45" rpy="0 0 0"/>
      <geometry><cylinder radius="0.25" length="0.05"/></geometry>
    </visual>
  </link>
  <link name="target_mount"/>
  <joint name="world_to_base" type="fixed">
    <parent link="world"/>
    <child link="positioner_base"/>
    <origin xyz="2.2 0 1.6" rpy="1.5707963267948966 0 0"/>
  </joint>
  <joint name="j1" type="revolute">
    <parent link="positioner_base"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.5707963267948966" upper="1.5707963267948966" effort="100" velocity="1"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="100" velocity="1"/>
  </joint>
  <joint name="link2_to_target_mount" type="fixed">
    <parent link="link2"/>
    <child link="target_mount"/>
    <origin xyz="0 0 -0.475" rpy="0 0 -1.5707963267948966"/>
  </joint>
</robot>
