<?xml version="1.0"?>
<!--
  A planar crane arm with three active joints (redundant in the plane: two task coordinates) and a load
  hanging on a passive joint (comanip issue 7).

  Motion in the x-z plane, gravity along -z, every joint axis along -y (positive angles counter-clockwise
  seen with x to the right and z up), as in penducobot.urdf.

  boom_joint (active, on a 1.5 m pedestal): the boom's angle from the horizontal, -20 deg .. 75 deg.
  boom: 1.4 m, 35 kg, a uniform rod.
  jib_joint (active): the jib relative to the boom, -150 deg .. -20 deg.
  jib: 1.0 m, 20 kg, a uniform rod.
  wrist_joint (active): the end beam relative to the jib, -90 deg .. 90 deg.
  wrist: 0.5 m, 8 kg, a uniform rod.
  hook_joint (passive, effort 0, at the wrist's tip): the rope's angle relative to the wrist beam; 0 puts
      the rope perpendicular to the beam on its right-hand side (-z of the beam frame).
  rope + load: a massless bar of 0.7 m and a 25 kg point load at its end.
  handle: the interaction frame, on the wrist beam 0.1 m before the hook.

  Effort limits: about 1.5 times the worst static holding torque with everything stretched out
  horizontally (1.53 kN m, 0.56 kN m, 0.14 kN m). Velocity limits 0.8, 1.0 and 1.5 rad/s. Viscous
  damping on every joint. Visuals are primitive shapes only.
-->
<robot name="crane_3dof">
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
      <!-- 35 * 1.4^2 / 12 -->
      <origin xyz="0.7 0 0" rpy="0 0 0"/>
      <mass value="35"/>
      <inertia ixx="0.08" ixy="0" ixz="0" iyy="5.716666666666667" iyz="0" izz="5.716666666666667"/>
    </inertial>
    <visual>
      <origin xyz="0.7 0 0" rpy="0 0 0"/>
      <geometry><box size="1.4 0.12 0.12"/></geometry>
      <material name="yellow"/>
    </visual>
  </link>

  <joint name="jib_joint" type="revolute">
    <parent link="boom"/>
    <child link="jib"/>
    <origin xyz="1.4 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.6179938779914944" upper="-0.3490658503988659" effort="900" velocity="1.0"/>
    <dynamics damping="4.0" friction="0"/>
  </joint>

  <link name="jib">
    <inertial>
      <!-- 20 * 1.0^2 / 12 -->
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="20"/>
      <inertia ixx="0.04" ixy="0" ixz="0" iyy="1.6666666666666667" iyz="0" izz="1.6666666666666667"/>
    </inertial>
    <visual>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <geometry><box size="1.0 0.09 0.09"/></geometry>
      <material name="yellow"/>
    </visual>
  </link>

  <joint name="wrist_joint" type="revolute">
    <parent link="jib"/>
    <child link="wrist"/>
    <origin xyz="1.0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.5707963267948966" upper="1.5707963267948966" effort="300" velocity="1.5"/>
    <dynamics damping="2.0" friction="0"/>
  </joint>

  <link name="wrist">
    <inertial>
      <!-- 8 * 0.5^2 / 12 -->
      <origin xyz="0.25 0 0" rpy="0 0 0"/>
      <mass value="8"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.16666666666666666" iyz="0" izz="0.16666666666666666"/>
    </inertial>
    <visual>
      <origin xyz="0.25 0 0" rpy="0 0 0"/>
      <geometry><box size="0.5 0.07 0.07"/></geometry>
      <material name="steel"/>
    </visual>
  </link>

  <joint name="hook_joint" type="revolute">
    <parent link="wrist"/>
    <child link="rope"/>
    <origin xyz="0.5 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="0" velocity="10.0"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>

  <link name="rope">
    <visual>
      <origin xyz="0 0 -0.35" rpy="0 0 0"/>
      <geometry><cylinder radius="0.008" length="0.7"/></geometry>
      <material name="dark"/>
    </visual>
  </link>

  <joint name="load_fixed" type="fixed">
    <parent link="rope"/>
    <child link="load"/>
    <origin xyz="0 0 -0.7" rpy="0 0 0"/>
  </joint>

  <link name="load">
    <!-- a point mass: zero rotational inertia about its centre of mass -->
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="25"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual>
      <geometry><box size="0.22 0.22 0.22"/></geometry>
      <material name="orange"/>
    </visual>
  </link>

  <joint name="handle_joint" type="fixed">
    <parent link="wrist"/>
    <child link="handle"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
  </joint>

  <link name="handle">
    <visual>
      <geometry><sphere radius="0.05"/></geometry>
      <material name="handle_blue"/>
    </visual>
  </link>
</robot>
