<?xml version="1.0"?>
<!--
  TurtleBot3-Burger-like robot for the cooperative SLAM lab: our own model,
  primitives only (no meshes).

  Frames: base_footprint is the root, on the floor midway between the wheels
  (x forward, z up). base_link sits on the wheel axle (z = wheel radius).
  sim/urdf.py reads from this file, with yourdfpy:
    - wheel radius:     the <cylinder radius> of each wheel link's collision;
    - wheel separation: the distance between the two wheel joint origins;
    - laser frame:      the base_footprint -> base_scan chain (x, y, z, yaw);
    - max wheel speed:  <limit velocity> (rad/s) of the wheel joints, motor
                        torque: <limit effort> (N m);
    - mass:             the sum of the links' <inertial><mass>.
  Body speed and acceleration limits (v, w, a, alpha) sit next to this file in
  turtlebot3_burger.yaml (URDF has no element for them).
  <contact> blocks (read by PyBullet only) give grippy wheels and a
  near-frictionless caster, so the robot drives straight.
-->
<robot name="turtlebot3_burger">

  <link name="base_footprint">
    <!-- A token inertial: PyBullet gives a link without one a mass of 1 kg. -->
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.001"/>
      <inertia ixx="1e-7" ixy="0" ixz="0" iyy="1e-7" iyz="0" izz="1e-7"/>
    </inertial>
  </link>

  <joint name="base_joint" type="fixed">
    <parent link="base_footprint"/>
    <child link="base_link"/>
    <origin xyz="0 0 0.033" rpy="0 0 0"/>
  </joint>

  <!-- Chassis: the stack of plates, 0.012 m to 0.152 m above the floor. -->
  <link name="base_link">
    <visual>
      <origin xyz="-0.032 0 0.049" rpy="0 0 0"/>
      <geometry><box size="0.138 0.130 0.140"/></geometry>
      <material name="dark"><color rgba="0.2 0.2 0.2 1"/></material>
    </visual>
    <collision>
      <origin xyz="-0.032 0 0.049" rpy="0 0 0"/>
      <geometry><box size="0.138 0.130 0.140"/></geometry>
    </collision>
    <inertial>
      <origin xyz="-0.032 0 0.049" rpy="0 0 0"/>
      <mass value="0.780"/>
      <inertia ixx="2.3725e-3" ixy="0" ixz="0" iyy="2.5119e-3" iyz="0" izz="2.3364e-3"/>
    </inertial>
  </link>

  <!-- Wheels: joint z axis turned onto +y, so a positive speed drives forward. -->
  <joint name="wheel_left_joint" type="continuous">
    <parent link="base_link"/>
    <child link="wheel_left_link"/>
    <origin xyz="0 0.080 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="1.5" velocity="7.0"/>
  </joint>

  <link name="wheel_left_link">
    <visual>
      <geometry><cylinder radius="0.033" length="0.018"/></geometry>
      <material name="black"><color rgba="0.05 0.05 0.05 1"/></material>
    </visual>
    <collision>
      <geometry><cylinder radius="0.033" length="0.018"/></geometry>
    </collision>
    <inertial>
      <mass value="0.040"/>
      <inertia ixx="1.197e-5" ixy="0" ixz="0" iyy="1.197e-5" iyz="0" izz="2.178e-5"/>
    </inertial>
    <contact>
      <lateral_friction value="1.0"/>
      <rolling_friction value="0.0"/>
      <spinning_friction value="0.001"/>
    </contact>
  </link>

  <joint name="wheel_right_joint" type="continuous">
    <parent link="base_link"/>
    <child link="wheel_right_link"/>
    <origin xyz="0 -0.080 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="1.5" velocity="7.0"/>
  </joint>

  <link name="wheel_right_link">
    <visual>
      <geometry><cylinder radius="0.033" length="0.018"/></geometry>
      <material name="black"><color rgba="0.05 0.05 0.05 1"/></material>
    </visual>
    <collision>
      <geometry><cylinder radius="0.033" length="0.018"/></geometry>
    </collision>
    <inertial>
      <mass value="0.040"/>
      <inertia ixx="1.197e-5" ixy="0" ixz="0" iyy="1.197e-5" iyz="0" izz="2.178e-5"/>
    </inertial>
    <contact>
      <lateral_friction value="1.0"/>
      <rolling_friction value="0.0"/>
      <spinning_friction value="0.001"/>
    </contact>
  </link>

  <!-- Ball caster at the back, touching the floor. -->
  <joint name="caster_back_joint" type="fixed">
    <parent link="base_link"/>
    <child link="caster_back_link"/>
    <origin xyz="-0.081 0 -0.023" rpy="0 0 0"/>
  </joint>

  <link name="caster_back_link">
    <visual>
      <geometry><sphere radius="0.010"/></geometry>
      <material name="grey"><color rgba="0.6 0.6 0.6 1"/></material>
    </visual>
    <collision>
      <geometry><sphere radius="0.010"/></geometry>
    </collision>
    <inertial>
      <mass value="0.010"/>
      <inertia ixx="4e-7" ixy="0" ixz="0" iyy="4e-7" iyz="0" izz="4e-7"/>
    </inertial>
    <contact>
      <lateral_friction value="0.0"/>
      <rolling_friction value="0.0"/>
      <spinning_friction value="0.0"/>
    </contact>
  </link>

  <!-- LDS-01: scan plane 0.180 m above the floor; the housing is a collision
       cylinder so other robots' lasers see it. -->
  <joint name="scan_joint" type="fixed">
    <parent link="base_link"/>
    <child link="base_scan"/>
    <origin xyz="-0.032 0 0.147" rpy="0 0 0"/>
  </joint>

  <link name="base_scan">
    <visual>
      <origin xyz="0 0 -0.0055" rpy="0 0 0"/>
      <geometry><cylinder radius="0.035" length="0.045"/></geometry>
      <material name="lds"><color rgba="0.1 0.1 0.1 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 -0.0055" rpy="0 0 0"/>
      <geometry><cylinder radius="0.035" length="0.045"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 -0.0055" rpy="0 0 0"/>
      <mass value="0.130"/>
      <inertia ixx="6.175e-5" ixy="0" ixz="0" iyy="6.175e-5" iyz="0" izz="7.9625e-5"/>
    </inertial>
  </link>

</robot>
