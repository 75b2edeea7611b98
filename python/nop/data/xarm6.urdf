<?xml version="1.0" encoding="utf-8"?>
<!--
  nop's own dynamics description of the UFactory xArm6 (6-DoF arm), written
  from its published physical parameters: kinematics (joint origins, axes),
  link masses, centres of mass, inertia tensors and joint limits.
  Inertial and kinematic data only: no meshes, visuals or collision shapes.
  link_base is the fixed root (mounted to the world).
-->
<robot name="xarm6">

  <link name="link_base">
    <inertial>
      <origin xyz="0.0 0.0 0.09103" rpy="0 0 0"/>
      <mass value="2.7"/>
      <inertia ixx="0.00494875" ixy="-3.5E-06" ixz="1.25E-05"
               iyy="0.00494174" iyz="1.67E-06" izz="0.002219"/>
    </inertial>
  </link>

  <link name="link1">
    <inertial>
      <origin xyz="-0.002 0.02692 -0.01332" rpy="0 0 0"/>
      <mass value="2.16"/>
      <inertia ixx="0.00539427" ixy="1.095E-05" ixz="1.635E-06"
               iyy="0.0048979" iyz="0.000793" izz="0.00311573"/>
    </inertial>
  </link>

  <link name="link2">
    <inertial>
      <origin xyz="0.03531 -0.21398 0.03386" rpy="0 0 0"/>
      <mass value="1.71"/>
      <inertia ixx="0.0248674" ixy="-0.00430651" ixz="-0.00067797"
               iyy="0.00485548" iyz="0.00457245" izz="0.02387827"/>
    </inertial>
  </link>

  <link name="link3">
    <inertial>
      <origin xyz="0.06781 0.10749 0.01457" rpy="0 0 0"/>
      <mass value="1.384"/>
      <inertia ixx="0.0053694" ixy="0.0014185" ixz="-0.00092094"
               iyy="0.0032423" iyz="-0.00169178" izz="0.00501731"/>
    </inertial>
  </link>

  <link name="link4">
    <inertial>
      <origin xyz="-0.00021 0.02578 -0.02538" rpy="0 0 0"/>
      <mass value="1.115"/>
      <inertia ixx="0.00439263" ixy="5.028E-05" ixz="1.374E-05"
               iyy="0.0040077" iyz="0.00045338" izz="0.00110321"/>
    </inertial>
  </link>

  <link name="link5">
    <inertial>
      <origin xyz="0.05428 0.01781 0.00543" rpy="0 0 0"/>
      <mass value="1.275"/>
      <inertia ixx="0.001202758" ixy="0.000492428" ixz="-0.00039147"
               iyy="0.0022876" iyz="-1.235E-04" izz="0.0026866"/>
    </inertial>
  </link>

  <link name="link6">
    <inertial>
      <origin xyz="0 0.00064 -0.00952" rpy="0 0 0"/>
      <mass value="0.1096"/>
      <inertia ixx="4.5293E-05" ixy="0" ixz="0"
               iyy="4.8111E-05" iyz="0" izz="7.9715E-05"/>
    </inertial>
  </link>

  <joint name="joint1" type="revolute">
    <parent link="link_base"/>
    <child link="link1"/>
    <origin xyz="0 0 0.267" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="50.0" lower="-6.28318530718" upper="6.28318530718" velocity="3.14"/>
    <dynamics damping="1.0" friction="1.0"/>
  </joint>

  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0" rpy="-1.5708 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="50.0" lower="-2.059" upper="2.0944" velocity="3.14"/>
    <dynamics damping="1.0" friction="1.0"/>
  </joint>

  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.0535 -0.2845 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="32.0" lower="-3.927" upper="0.19198" velocity="3.14"/>
    <dynamics damping="1.0" friction="1.0"/>
  </joint>

  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0.0775 0.3425 0" rpy="-1.5708 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="32.0" lower="-6.28318530718" upper="6.28318530718" velocity="3.14"/>
    <dynamics damping="1.0" friction="1.0"/>
  </joint>

  <joint name="joint5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0 0 0" rpy="1.5708 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="32.0" lower="-1.69297" upper="3.14159265359" velocity="3.14"/>
    <dynamics damping="1.0" friction="1.0"/>
  </joint>

  <joint name="joint6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0.076 0.097 0" rpy="-1.5708 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="20.0" lower="-6.28318530718" upper="6.28318530718" velocity="3.14"/>
    <dynamics damping="1.0" friction="1.0"/>
  </joint>

</robot>
