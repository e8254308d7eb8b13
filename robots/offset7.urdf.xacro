<?xml version="1.0"?>
<!-- The offset 7-DoF arm of pincal/data/offset7.urdf as a xacro: the same kinematics from
     properties and one macro per link and joint (for the xacro input path and its test).
     Argument: flange_length [m], the fixed flange's offset from link7 (default 0.042).
     Expand with pincal info robots/offset7.urdf.xacro, an argument with the xacro-arg flag:
     flange_length:=0.05 -->
<robot name="offset7" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:arg name="flange_length" default="0.042"/>
  <xacro:property name="twist" value="${pi / 2}"/>
  <xacro:property name="limit" value="${pi}"/>

  <!-- a cylinder link of radius r and length "length", its inertial at its middle -->
  <xacro:macro name="arm_link" params="name r length mass ixx izz">
    <link name="${name}">
      <inertial>
        <origin xyz="0 0 ${length / 2}" rpy="0 0 0"/>
        <mass value="${mass}"/>
        <inertia ixx="${ixx}" ixy="0" ixz="0" iyy="${ixx}" iyz="0" izz="${izz}"/>
      </inertial>
      <visual>
        <origin xyz="0 0 ${length / 2}" rpy="0 0 0"/>
        <geometry><cylinder radius="${r}" length="${length}"/></geometry>
        <material name="grey"><color rgba="0.7 0.7 0.72 1"/></material>
      </visual>
      <collision>
        <origin xyz="0 0 ${length / 2}" rpy="0 0 0"/>
        <geometry><cylinder radius="${r}" length="${length}"/></geometry>
      </collision>
    </link>
  </xacro:macro>

  <!-- a revolute joint about its z: offset d along the parent's z, twist (sign) about x -->
  <xacro:macro name="arm_joint" params="name parent child d sign effort velocity">
    <joint name="${name}" type="revolute">
      <parent link="${parent}"/>
      <child link="${child}"/>
      <origin xyz="0 0 ${d}" rpy="${sign * twist} 0 0"/>
      <axis xyz="0 0 1"/>
      <limit lower="${-limit}" upper="${limit}" effort="${effort}" velocity="${velocity}"/>
    </joint>
  </xacro:macro>

  <link name="base_link">
    <visual>
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <geometry><cylinder radius="0.08" length="0.04"/></geometry>
      <material name="dark"><color rgba="0.2 0.2 0.22 1"/></material>
    </visual>
  </link>

  <xacro:arm_link name="link1" r="0.045" length="0.09" mass="0.80029" ixx="0.000944693" izz="0.000808993"/>
  <xacro:arm_joint name="joint1" parent="base_link" child="link1" d="0" sign="0" effort="150" velocity="2.0"/>
  <xacro:arm_link name="link2" r="0.045" length="0.09" mass="0.80029" ixx="0.000944693" izz="0.000808993"/>
  <xacro:arm_joint name="joint2" parent="link1" child="link2" d="0.085" sign="-1" effort="150" velocity="2.0"/>
  <xacro:arm_link name="link3" r="0.04" length="0.35" mass="2.45905" ixx="0.0260849" izz="0.00196409"/>
  <xacro:arm_joint name="joint3" parent="link2" child="link3" d="0.085" sign="-1" effort="80" velocity="2.5"/>
  <xacro:arm_link name="link4" r="0.04" length="0.1" mass="0.702587" ixx="0.000866073" izz="0.000561167"/>
  <xacro:arm_joint name="joint4" parent="link3" child="link4" d="0.35" sign="1" effort="80" velocity="2.5"/>
  <xacro:arm_link name="link5" r="0.035" length="0.3" mass="1.61375" ixx="0.0125966" izz="0.000986838"/>
  <xacro:arm_joint name="joint5" parent="link4" child="link5" d="0.1" sign="-1" effort="30" velocity="3.0"/>
  <xacro:arm_link name="link6" r="0.035" length="0.07" mass="0.376543" ixx="0.000268886" izz="0.000230262"/>
  <xacro:arm_joint name="joint6" parent="link5" child="link6" d="0.3" sign="-1" effort="30" velocity="3.0"/>
  <xacro:arm_link name="link7" r="0.03" length="0.06" mass="0.237123" ixx="0.000124404" izz="0.000106534"/>
  <xacro:arm_joint name="joint7" parent="link6" child="link7" d="0.064" sign="1" effort="10" velocity="3.0"/>

  <link name="flange"/>
  <joint name="flange_joint" type="fixed">
    <parent link="link7"/>
    <child link="flange"/>
    <origin xyz="0 0 $(arg flange_length)" rpy="0 0 0"/>
  </joint>
</robot>
