<?xml version="1.0"?>
<!-- KUKA LBR iiwa 14 R820, written from the numbers of shared/spec/scenarios.md section A:
     KUKA zero configuration (arm straight up), every link frame parallel to the base frame at
     q = 0, each joint frame on a point of its axis as listed in the spec. Position limits are the
     paper's (+-170/120 deg), velocity limits the CPG limit of the scenario (40 deg/s), efforts the
     published torque limits. Inertias are principal, axes aligned with the base at q = 0.
     Link 3's transverse moments are 0.03 (the spec's erratum: 0.02, 0.02, 0.06 breaks the
     triangle inequality A + B >= C of a rigid body, and MuJoCo refuses it). -->
<robot name="iiwa14">
  <link name="iiwa_link_0"/>
  <joint name="A1" type="revolute">
    <parent link="iiwa_link_0"/>
    <child link="iiwa_link_1"/>
    <origin xyz="0 0 0.1525" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.96705972839" upper="2.96705972839" velocity="0.698131700798" effort="320"/>
  </joint>
  <link name="iiwa_link_1">
    <inertial>
      <origin xyz="0 -0.014 0.102" rpy="0 0 0"/>
      <mass value="6.404"/>
      <inertia ixx="0.069" ixy="0" ixz="0" iyy="0.071" iyz="0" izz="0.02"/>
    </inertial>
  </link>
  <joint name="A2" type="revolute">
    <parent link="iiwa_link_1"/>
    <child link="iiwa_link_2"/>
    <origin xyz="0 -0.013 0.2075" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.09439510239" upper="2.09439510239" velocity="0.698131700798" effort="320"/>
  </joint>
  <link name="iiwa_link_2">
    <inertial>
      <origin xyz="0 0.016 0.064" rpy="0 0 0"/>
      <mass value="7.89"/>
      <inertia ixx="0.08" ixy="0" ixz="0" iyy="0.08" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <joint name="A3" type="revolute">
    <parent link="iiwa_link_2"/>
    <child link="iiwa_link_3"/>
    <origin xyz="0 0.013 0.2325" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.96705972839" upper="2.96705972839" velocity="0.698131700798" effort="176"/>
  </joint>
  <link name="iiwa_link_3">
    <inertial>
      <origin xyz="0 0.019 0.098" rpy="0 0 0"/>
      <mass value="2.54"/>
      <inertia ixx="0.03" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.06"/>
    </inertial>
  </link>
  <joint name="A4" type="revolute">
    <parent link="iiwa_link_3"/>
    <child link="iiwa_link_4"/>
    <origin xyz="0 0.011 0.1875" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.09439510239" upper="2.09439510239" velocity="0.698131700798" effort="176"/>
  </joint>
  <link name="iiwa_link_4">
    <inertial>
      <origin xyz="0 -0.02 0.086" rpy="0 0 0"/>
      <mass value="4.82"/>
      <inertia ixx="0.04" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <joint name="A5" type="revolute">
    <parent link="iiwa_link_4"/>
    <child link="iiwa_link_5"/>
    <origin xyz="0 -0.011 0.2125" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.96705972839" upper="2.96705972839" velocity="0.698131700798" effort="110"/>
  </joint>
  <link name="iiwa_link_5">
    <inertial>
      <origin xyz="0 -0.013 0.066" rpy="0 0 0"/>
      <mass value="1.76"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <joint name="A6" type="revolute">
    <parent link="iiwa_link_5"/>
    <child link="iiwa_link_6"/>
    <origin xyz="0 -0.062 0.1875" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.09439510239" upper="2.09439510239" velocity="0.698131700798" effort="40"/>
  </joint>
  <link name="iiwa_link_6">
    <inertial>
      <origin xyz="0 0.06 0.016" rpy="0 0 0"/>
      <mass value="2.5"/>
      <inertia ixx="0.007" ixy="0" ixz="0" iyy="0.006" iyz="0" izz="0.005"/>
    </inertial>
  </link>
  <joint name="A7" type="revolute">
    <parent link="iiwa_link_6"/>
    <child link="iiwa_link_7"/>
    <origin xyz="0 0.062 0.0796" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.96705972839" upper="2.96705972839" velocity="0.698131700798" effort="40"/>
  </joint>
  <link name="iiwa_link_7">
    <inertial>
      <origin xyz="0 0 0.011" rpy="0 0 0"/>
      <mass value="0.42"/>
      <inertia ixx="0.0003" ixy="0" ixz="0" iyy="0.0003" iyz="0" izz="0.0005"/>
    </inertial>
  </link>
  <joint name="flange_joint" type="fixed">
    <parent link="iiwa_link_7"/>
    <child link="flange"/>
    <origin xyz="0 0 0.0464" rpy="0 0 0"/>
  </joint>
  <link name="flange"/>
</robot>
