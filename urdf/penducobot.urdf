<?xml version="1.0"?>
<!--
  The penducobot of Jlassi, Tliba & Chitour (Industrial Robot, 2014), section 4.2.

  Motion in the x-z plane, gravity along -z. Both joint axes point along -y, so a
  positive angle turns counter-clockwise seen with x to the right and z up.

  theta (active, at O): the arm's angle from the horizontal.
  phi (passive, at A, l = 4 m along the arm): the bar's angle relative to the arm;
      the bar's absolute angle is alpha = theta + phi + 3*pi/2, so phi = 0 puts the
      bar perpendicular to the arm, on the arm's right-hand side (-z of the arm frame).
  arm: uniform rod, m = 10 kg, L = 5 m (inertia about O: m L^2 / 3 about the joint axis).
  bar + load: massless bar h = 0.5 m with a point load mu = 2 kg at its end.
  handle: the interaction point P, at L = 5 m along the arm.
  Viscous friction f_O = f_A = 0.8 N m s / rad.

  With these conventions the paper's closed-form model holds exactly:
  J_theta = m L^2/3 + mu l^2, J_alpha_theta = mu l h, J_alpha = mu h^2,
  gamma_theta = m L / 2 + mu l, gamma_alpha = mu h.
  Visuals are primitive shapes only, so viewers need no mesh files.
-->
<robot name="penducobot">
  <material name="steel"><color rgba="0.55 0.58 0.62 1"/></material>
  <material name="orange"><color rgba="0.95 0.55 0.10 1"/></material>
  <material name="dark"><color rgba="0.15 0.15 0.18 1"/></material>
  <material name="handle_blue"><color rgba="0.20 0.45 0.90 1"/></material>

  <link name="base">
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.15" length="0.3"/></geometry>
      <material name="dark"/>
    </visual>
  </link>

  <joint name="theta" type="revolute">
    <parent link="base"/>
    <child link="arm"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.5707963267948966" upper="1.5707963267948966" effort="1000" velocity="1.0"/>
    <dynamics damping="0.8" friction="0"/>
  </joint>

  <link name="arm">
    <inertial>
      <!-- uniform rod along x: centre of mass at L/2, m L^2 / 12 about y and z -->
      <origin xyz="2.5 0 0" rpy="0 0 0"/>
      <mass value="10"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="20.833333333333333" iyz="0" izz="20.833333333333333"/>
    </inertial>
    <visual>
      <origin xyz="2.5 0 0" rpy="0 0 0"/>
      <geometry><box size="5.0 0.08 0.08"/></geometry>
      <material name="steel"/>
    </visual>
  </link>

  <joint name="phi" type="revolute">
    <parent link="arm"/>
    <child link="bar"/>
    <origin xyz="4 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="0" velocity="10.0"/>
    <dynamics damping="0.8" friction="0"/>
  </joint>

  <link name="bar">
    <visual>
      <origin xyz="0 0 -0.25" rpy="0 0 0"/>
      <geometry><cylinder radius="0.01" length="0.5"/></geometry>
      <material name="dark"/>
    </visual>
  </link>

  <joint name="load_joint" type="fixed">
    <parent link="bar"/>
    <child link="load"/>
    <origin xyz="0 0 -0.5" rpy="0 0 0"/>
  </joint>

  <link name="load">
    <!-- a point mass: zero rotational inertia about its centre of mass -->
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="2"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual>
      <geometry><sphere radius="0.1"/></geometry>
      <material name="orange"/>
    </visual>
  </link>

  <joint name="handle_joint" type="fixed">
    <parent link="arm"/>
    <child link="handle"/>
    <origin xyz="5 0 0" rpy="0 0 0"/>
  </joint>

  <link name="handle">
    <visual>
      <geometry><sphere radius="0.06"/></geometry>
      <material name="handle_blue"/>
    </visual>
  </link>
</robot>
