<?xml version="1.0"?>
<!--
  Planar two-link (2R) arm, matching the default parameters of config/arm2r.yaml
  (test/test_urdf.py checks every number against it and against arm2r.model.ArmParams):
    l1 = 1.0 m, l2 = 0.8 m, m1 = 1.0 kg, m2 = 0.8 kg, uniform rods: centre of mass at l/2,
    izz = m l^2 / 12 about the centre of mass (iyy the same; ixx = m r^2 / 2 of the drawn
    cylinder radius r = 0.03 m, irrelevant for motion in the plane).
  Both joints turn about +z; joint angles are RELATIVE (joint2 = link 2 relative to link 1),
  as in sensor_msgs/JointState. The arm moves in the x-y plane of base_link; gravity is along
  -y of base_link in the simulation (config/arm2r.yaml), so base_link is a vertical plane.
  Joint limits: position as q*_min / q*_max, effort as tau*_max; the velocity limit is not
  part of the model (URDF requires one).
-->
<robot name="arm2r">
  <material name="grey"><color rgba="0.6 0.6 0.65 1.0"/></material>
  <material name="blue"><color rgba="0.2 0.3 0.8 1.0"/></material>
  <material name="orange"><color rgba="1.0 0.5 0.0 1.0"/></material>

  <link name="base_link">
    <visual>
      <geometry><cylinder radius="0.05" length="0.05"/></geometry>
      <material name="blue"/>
    </visual>
  </link>

  <link name="link1">
    <visual>
      <!-- a cylinder is along its z axis: pitch by pi/2 to lay it along x, centred at l1/2 -->
      <origin xyz="0.5 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.03" length="1.0"/></geometry>
      <material name="grey"/>
    </visual>
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <!-- izz = iyy = m1 l1^2 / 12 = 1/12; ixx = m1 0.03^2 / 2 -->
      <inertia ixx="0.00045" ixy="0" ixz="0" iyy="0.08333333333333333" iyz="0"
               izz="0.08333333333333333"/>
    </inertial>
  </link>

  <link name="link2">
    <visual>
      <origin xyz="0.4 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.03" length="0.8"/></geometry>
      <material name="grey"/>
    </visual>
    <inertial>
      <origin xyz="0.4 0 0" rpy="0 0 0"/>
      <mass value="0.8"/>
      <!-- izz = iyy = m2 l2^2 / 12 = 0.8 * 0.64 / 12; ixx = m2 0.03^2 / 2 -->
      <inertia ixx="0.00036" ixy="0" ixz="0" iyy="0.042666666666666665" iyz="0"
               izz="0.042666666666666665"/>
    </inertial>
  </link>

  <link name="ee">
    <visual>
      <geometry><sphere radius="0.03"/></geometry>
      <material name="orange"/>
    </visual>
  </link>

  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="50.0" velocity="10.0"/>
    <dynamics damping="0.05" friction="0.0"/>
  </joint>

  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="1.0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="25.0" velocity="10.0"/>
    <dynamics damping="0.05" friction="0.0"/>
  </joint>

  <!-- the tool point: the end effector E = (l1 c1 + l2 c12, l1 s1 + l2 s12) -->
  <joint name="ee_joint" type="fixed">
    <parent link="link2"/>
    <child link="ee"/>
    <origin xyz="0.8 0 0" rpy="0 0 0"/>
  </joint>
</robot>
