<?xml version="1.0"?>
<!--
  A planar crane arm with two active joints and a load hanging on a passive joint (comanip issue 7).

  Motion in the x-z plane, gravity along -z. Every joint axis points along -y, so a positive angle
  turns counter-clockwise seen with x to the right and z up (the conventions of penducobot.urdf).

  boom_joint (active, on a 1.5 m pedestal): the boom's angle from the horizontal, -20 deg .. 75 deg.
  boom: steel box section 1.6 m, 40 kg, a uniform rod along its x axis.
  jib_joint (active, at the boom's tip): the jib's angle relative to the boom, -150 deg .. -20 deg
      (the jib folds down; the range stays clear of the stretched singularity at 0).
  jib: 1.2 m, 25 kg, a uniform rod along its x axis.
  hook_joint (passive, effort 0, at the jib's tip): the rope's angle relative to the jib; 0 puts the
      rope perpendicular to the jib on its right-hand side (-z of the jib frame).
  rope + load: a massless bar of 0.8 m and a 30 kg point load at its end (pendulum period 1.8 s).
  handle: the interaction frame, on the jib 0.1 m before the hook (the operator holds the jib's end,
      not the load).

  Effort limits: about 1.5 times the worst static holding torque (boom, jib and load stretched out
  horizontally: 1.68 kN m at the boom joint, 0.50 kN m at the jib joint). Velocity limits 0.8 and
  1.0 rad/s. Viscous damping on every joint (gearboxes 5 N m s/rad, hook 0.5 N m s/rad).
  Visuals are primitive shapes only.
-->
<robot name="crane_2dof">
  <material name="steel"><color rgba="0.55 0.58 0.62 1"/></material>
  <material name="yellow"><color rgba="0.95 0.75 0.10 1"/></material>
  <material name="orange"><color rgba="0.95 0.55 0.10 1"/></material>
  <material name="dark"><color rgba="0.15 0.15 0.18 1"/></material>
  <material name="handle_blue"><color rgba="0.20 0.45 0.90 1"/></material>

  <link name="base">
    <visual>
      <origin xyz="0 0 0.75" rpy="0 0 0"/>
      <geometry><box size="0.3 0.3 1.5"/></geometry>
      <material name="dark"/>
    </visual>
  </link>

  <joint name="boom_joint" type="revolute">
    <parent link="base"/>
    <child link="boom"/>
    <origin xyz="0 0 1.5" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.3490658503988659" upper="1.3089969389957472" effort="2500" velocity="0.8"/>
    <dynamics damping="5.0" friction="0"/>
  </joint>

  <link name="boom">
    <inertial>
      <!-- uniform rod along x: m L^2 / 12 = 40 * 1.6^2 / 12 about y and z -->
      <origin xyz="0.8 0 0" rpy="0 0 0"/>
      <mass value="40"/>
      <inertia ixx="0.1" ixy="0" ixz="0" iyy="8.533333333333333" iyz="0" izz="8.533333333333333"/>
    </inertial>
    <visual>
      <origin xyz="0.8 0 0" rpy="0 0 0"/>
      <geometry><box size="1.6 0.12 0.12"/></geometry>
      <material name="yellow"/>
    </visual>
  </link>

  <joint name="jib_joint" type="revolute">
    <parent link="boom"/>
    <child link="jib"/>
    <origin xyz="1.6 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.6179938779914944" upper="-0.3490658503988659" effort="800" velocity="1.0"/>
    <dynamics damping="5.0" friction="0"/>
  </joint>

  <link name="jib">
    <inertial>
      <!-- uniform rod along x: 25 * 1.2^2 / 12 = 3.0 -->
      <origin xyz="0.6 0 0" rpy="0 0 0"/>
      <mass value="25"/>
      <inertia ixx="0.05" ixy="0" ixz="0" iyy="3.0" iyz="0" izz="3.0"/>
    </inertial>
    <visual>
      <origin xyz="0.6 0 0" rpy="0 0 0"/>
      <geometry><box size="1.2 0.09 0.09"/></geometry>
      <material name="yellow"/>
    </visual>
  </link>

  <joint name="hook_joint" type="revolute">
    <parent link="jib"/>
    <child link="rope"/>
    <origin xyz="1.2 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="0" velocity="10.0"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>

  <link name="rope">
    <visual>
      <origin xyz="0 0 -0.4" rpy="0 0 0"/>
      <geometry><cylinder radius="0.008" length="0.8"/></geometry>
      <material name="dark"/>
    </visual>
  </link>

  <joint name="load_fixed" type="fixed">
    <parent link="rope"/>
    <child link="load"/>
    <origin xyz="0 0 -0.8" rpy="0 0 0"/>
  </joint>

  <link name="load">
    <!-- a point mass: zero rotational inertia about its centre of mass -->
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="30"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual>
      <geometry><box size="0.25 0.25 0.25"/></geometry>
      <material name="orange"/>
    </visual>
  </link>

  <joint name="handle_joint" type="fixed">
    <parent link="jib"/>
    <child link="handle"/>
    <origin xyz="1.1 0 0" rpy="0 0 0"/>
  </joint>

  <link name="handle">
    <visual>
      <geometry><sphere radius="0.05"/></geometry>
      <material name="handle_blue"/>
    </visual>
  </link>
</robot>
