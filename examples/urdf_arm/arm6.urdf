<?xml version="1.0"?>
<!-- A six-axis industrial arm for mechcal's urdf example (written for mechcal; not a real product).
     Axis 1 vertical; axes 2, 3 and 4 parallel (shoulder, elbow, first wrist joint); axis 5 at right
     angles to them, axis 6 the flange's.  Lengths in metres, angles in radians. -->
<robot name="mechcal_arm6">
  <material name="grey"><color rgba="0.6 0.6 0.6 1.0"/></material>

  <link name="world"/>
  <link name="base_link">
    <visual><geometry><cylinder radius="0.12" length="0.2"/></geometry><material name="grey"/></visual>
  </link>
  <link name="shoulder_link"/>
  <link name="upper_arm_link"/>
  <link name="forearm_link"/>
  <link name="wrist_1_link"/>
  <link name="wrist_2_link"/>
  <link name="wrist_3_link"/>
  <link name="flange"/>
  <link name="tool0"/>

  <!-- the arm stands on the floor plate -->
  <joint name="world_to_base" type="fixed">
    <parent link="world"/>
    <child link="base_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <joint name="joint_1" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.21" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" effort="300" velocity="2.0"/>
  </joint>
  <!-- axes 2, 3, 4 are parallel: they all turn about the y axis of their frames -->
  <joint name="joint_2" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0.05 0.14 0.12" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.9" upper="1.4" effort="300" velocity="2.0"/>
  </joint>
  <joint name="joint_3" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="0 -0.12 0.56" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.4" upper="2.4" effort="150" velocity="2.5"/>
  </joint>
  <joint name="joint_4" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="0.49 0.02 0.03" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.0" upper="3.0" effort="60" velocity="3.0"/>
  </joint>
  <joint name="joint_5" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0.09 0.1 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8" upper="2.8" effort="60" velocity="3.0"/>
  </joint>
  <joint name="joint_6" type="continuous">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0 -0.08" rpy="0 1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <joint name="wrist_3_to_flange" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="flange"/>
    <origin xyz="0 0 0.07" rpy="0 0 0"/>
  </joint>
  <!-- the tool frame: z along the flange's normal, x turned by a quarter turn -->
  <joint name="flange_to_tool0" type="fixed">
    <parent link="flange"/>
    <child link="tool0"/>
    <origin xyz="0 0 0.012" rpy="0 0 1.5707963267948966"/>
  </joint>

  <transmission name="joint_2_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="joint_2"><hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface></joint>
    <actuator name="joint_2_motor"><mechanicalReduction>120</mechanicalReduction></actuator>
  </transmission>
  <gazebo reference="flange"><material>Gazebo/Grey</material></gazebo>
</robot>
