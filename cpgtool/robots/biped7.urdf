<?xml version="1.0"?>
<!-- Seven-link planar biped of the paper (Table III) with the choices of
     shared/spec/scenarios.md section B: uniform links (centre of mass at mid-length, rod inertia
     m l^2 / 12 about the pitch axis), ankle at sole height, heel 0.10 m behind and toe 0.205 m
     ahead of the ankle, torso centre of mass 0.423 m above the hip.
     Sagittal plane x-z (x forward, z up). The root is planar: prismatic x, prismatic z and a
     pitch joint at the hip; the base body is the torso. Every revolute axis is -y, so a
     positive angle turns counter-clockwise in the x-z plane (from +x towards +z).
     Zero configuration: torso straight up, both legs straight down, feet flat pointing
     forward. cpgtool.biped.model maps the paper's coordinates [theta1..theta5, theta0] and
     a stance foot to this model's configuration. -->
<robot name="biped7">
  <link name="world"/>
  <link name="root_x_link"/>
  <link name="root_z_link"/>
  <joint name="root_x" type="prismatic">
    <parent link="world"/>
    <child link="root_x_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1000" upper="1000" velocity="100" effort="10000"/>
  </joint>
  <joint name="root_z" type="prismatic">
    <parent link="root_x_link"/>
    <child link="root_z_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1000" upper="1000" velocity="100" effort="10000"/>
  </joint>
  <joint name="root_pitch" type="revolute">
    <parent link="root_z_link"/>
    <child link="torso"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-100" upper="100" velocity="100" effort="10000"/>
  </joint>
  <link name="torso">
    <inertial>
      <origin xyz="0 0 0.423" rpy="0 0 0"/>
      <mass value="46.24"/>
      <inertia ixx="2.75789232" ixy="0" ixz="0" iyy="2.75789232" iyz="0" izz="1e-06"/>
    </inertial>
  </link>
  <joint name="hip1" type="revolute">
    <parent link="torso"/>
    <child link="thigh1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-100" upper="100" velocity="100" effort="10000"/>
  </joint>
  <link name="thigh1">
    <inertial>
      <origin xyz="0 0 -0.2205" rpy="0 0 0"/>
      <mass value="8.0"/>
      <inertia ixx="0.129654" ixy="0" ixz="0" iyy="0.129654" iyz="0" izz="1e-06"/>
    </inertial>
  </link>
  <joint name="knee1" type="revolute">
    <parent link="thigh1"/>
    <child link="shank1"/>
    <origin xyz="0 0 -0.441" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-100" upper="100" velocity="100" effort="10000"/>
  </joint>
  <link name="shank1">
    <inertial>
      <origin xyz="0 0 -0.2214" rpy="0 0 0"/>
      <mass value="3.72"/>
      <inertia ixx="0.0607822704" ixy="0" ixz="0" iyy="0.0607822704" iyz="0" izz="1e-06"/>
    </inertial>
  </link>
  <joint name="ankle1" type="revolute">
    <parent link="shank1"/>
    <child link="foot1"/>
    <origin xyz="0 0 -0.4428" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-100" upper="100" velocity="100" effort="10000"/>
  </joint>
  <link name="foot1">
    <inertial>
      <origin xyz="0.0525 0 0" rpy="0 0 0"/>
      <mass value="1.16"/>
      <inertia ixx="1e-06" ixy="0" ixz="0" iyy="0.00899241667" iyz="0" izz="0.00899241667"/>
    </inertial>
  </link>
  <joint name="heel1_joint" type="fixed">
    <parent link="foot1"/>
    <child link="heel1"/>
    <origin xyz="-0.1 0 0" rpy="0 0 0"/>
  </joint>
  <link name="heel1"/>
  <joint name="toe1_joint" type="fixed">
    <parent link="foot1"/>
    <child link="toe1"/>
    <origin xyz="0.205 0 0" rpy="0 0 0"/>
  </joint>
  <link name="toe1"/>
  <joint name="hip2" type="revolute">
    <parent link="torso"/>
    <child link="thigh2"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-100" upper="100" velocity="100" effort="10000"/>
  </joint>
  <link name="thigh2">
    <inertial>
      <origin xyz="0 0 -0.2205" rpy="0 0 0"/>
      <mass value="8.0"/>
      <inertia ixx="0.129654" ixy="0" ixz="0" iyy="0.129654" iyz="0" izz="1e-06"/>
    </inertial>
  </link>
  <joint name="knee2" type="revolute">
    <parent link="thigh2"/>
    <child link="shank2"/>
    <origin xyz="0 0 -0.441" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-100" upper="100" velocity="100" effort="10000"/>
  </joint>
  <link name="shank2">
    <inertial>
      <origin xyz="0 0 -0.2214" rpy="0 0 0"/>
      <mass value="3.72"/>
      <inertia ixx="0.0607822704" ixy="0" ixz="0" iyy="0.0607822704" iyz="0" izz="1e-06"/>
    </inertial>
  </link>
  <joint name="ankle2" type="revolute">
    <parent link="shank2"/>
    <child link="foot2"/>
    <origin xyz="0 0 -0.4428" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-100" upper="100" velocity="100" effort="10000"/>
  </joint>
  <link name="foot2">
    <inertial>
      <origin xyz="0.0525 0 0" rpy="0 0 0"/>
      <mass value="1.16"/>
      <inertia ixx="1e-06" ixy="0" ixz="0" iyy="0.00899241667" iyz="0" izz="0.00899241667"/>
    </inertial>
  </link>
  <joint name="heel2_joint" type="fixed">
    <parent link="foot2"/>
    <child link="heel2"/>
    <origin xyz="-0.1 0 0" rpy="0 0 0"/>
  </joint>
  <link name="heel2"/>
  <joint name="toe2_joint" type="fixed">
    <parent link="foot2"/>
    <child link="toe2"/>
    <origin xyz="0.205 0 0" rpy="0 0 0"/>
  </joint>
  <link name="toe2"/>
</robot>
