<?xml version="1.0"?>
<!-- Allegro Hand (Wonik Robotics) v4, right hand, with Xela uSkin fingertips. See README.md beside this file. -->
<robot name="allegro_right_xela">
  <mujoco>
    <compiler fusestatic="false" discardvisual="true" angle="radian"/>
  </mujoco>
  <link name="palm">
    <inertial>
      <origin xyz="-0.0093 0 -0.0475" rpy="0 0 0"/>
      <mass value="0.4154"/>
      <inertia ixx="7.544356e-04" ixy="0" ixz="0" iyy="3.700397e-04" iyz="0" izz="4.996445e-04"/>
    </inertial>
    <collision>
      <origin xyz="-0.0093 0 -0.0475" rpy="0 0 0"/>
      <geometry><box size="0.0408 0.113 0.095"/></geometry>
    </collision>
  </link>
  <link name="ff_base">
    <inertial>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <mass value="0.0119"/>
      <inertia ixx="1.016667e-06" ixy="0" ixz="0" iyy="6.476773e-07" iyz="0" izz="1.130907e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0164"/></geometry>
    </collision>
  </link>
  <joint name="ff0" type="revolute">
    <parent link="palm"/>
    <child link="ff_base"/>
    <origin xyz="0 0.0435 -0.001542" rpy="-0.08726646255 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.47" upper="0.47" effort="0.31" velocity="7.0"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="ff_proximal">
    <inertial>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <mass value="0.065"/>
      <inertia ixx="1.989135e-05" ixy="0" ixz="0" iyy="1.787587e-05" iyz="0" izz="6.177221e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.054"/></geometry>
    </collision>
  </link>
  <joint name="ff1" type="revolute">
    <parent link="ff_base"/>
    <child link="ff_proximal"/>
    <origin xyz="0 0 0.0164" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.196" upper="1.61" effort="0.56" velocity="7.0"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="ff_medial">
    <inertial>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <mass value="0.0355"/>
      <inertia ixx="6.599480e-06" ixy="0" ixz="0" iyy="5.498713e-06" iyz="0" izz="3.373713e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0384"/></geometry>
    </collision>
  </link>
  <joint name="ff2" type="revolute">
    <parent link="ff_proximal"/>
    <child link="ff_medial"/>
    <origin xyz="0 0 0.054" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.174" upper="1.709" effort="0.375" velocity="7.0"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="ff_distal">
    <inertial>
      <origin xyz="0 0 0.01335" rpy="0 0 0"/>
      <mass value="0.0096"/>
      <inertia ixx="1.175312e-06" ixy="0" ixz="0" iyy="8.776400e-07" iyz="0" izz="9.123280e-07"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.01335" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0267"/></geometry>
    </collision>
  </link>
  <joint name="ff3" type="revolute">
    <parent link="ff_medial"/>
    <child link="ff_distal"/>
    <origin xyz="0 0 0.0384" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.227" upper="1.618" effort="0.24" velocity="7.0"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="ff_tip">
    <inertial>
      <origin xyz="0 0 -0.0077" rpy="0 0 0"/>
      <mass value="0.0168"/>
      <inertia ixx="2.495858e-06" ixy="0" ixz="0" iyy="2.495858e-06" iyz="0" izz="1.102080e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.0077" rpy="0 0 0"/>
      <geometry><cylinder radius="0.012" length="0.02"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 0.0023" rpy="0 0 0"/>
      <geometry><sphere radius="0.012"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 -0.0177" rpy="0 0 0"/>
      <geometry><sphere radius="0.012"/></geometry>
    </collision>
  </link>
  <joint name="ff_tip_joint" type="fixed">
    <parent link="ff_distal"/>
    <child link="ff_tip"/>
    <origin xyz="0 0 0.0267" rpy="0 0 0"/>
  </joint>
  <link name="mf_base">
    <inertial>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <mass value="0.0119"/>
      <inertia ixx="1.016667e-06" ixy="0" ixz="0" iyy="6.476773e-07" iyz="0" izz="1.130907e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0164"/></geometry>
    </collision>
  </link>
  <joint name="mf0" type="revolute">
    <parent link="palm"/>
    <child link="mf_base"/>
    <origin xyz="0 0 0.0007" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.47" upper="0.47" effort="0.31" velocity="7.0"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="mf_proximal">
    <inertial>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <mass value="0.065"/>
      <inertia ixx="1.989135e-05" ixy="0" ixz="0" iyy="1.787587e-05" iyz="0" izz="6.177221e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.054"/></geometry>
    </collision>
  </link>
  <joint name="mf1" type="revolute">
    <parent link="mf_base"/>
    <child link="mf_proximal"/>
    <origin xyz="0 0 0.0164" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.196" upper="1.61" effort="0.56" velocity="7.0"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="mf_medial">
    <inertial>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <mass value="0.0355"/>
      <inertia ixx="6.599480e-06" ixy="0" ixz="0" iyy="5.498713e-06" iyz="0" izz="3.373713e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0384"/></geometry>
    </collision>
  </link>
  <joint name="mf2" type="revolute">
    <parent link="mf_proximal"/>
    <child link="mf_medial"/>
    <origin xyz="0 0 0.054" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.174" upper="1.709" effort="0.375" velocity="7.0"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="mf_distal">
    <inertial>
      <origin xyz="0 0 0.01335" rpy="0 0 0"/>
      <mass value="0.0096"/>
      <inertia ixx="1.175312e-06" ixy="0" ixz="0" iyy="8.776400e-07" iyz="0" izz="9.123280e-07"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.01335" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0267"/></geometry>
    </collision>
  </link>
  <joint name="mf3" type="revolute">
    <parent link="mf_medial"/>
    <child link="mf_distal"/>
    <origin xyz="0 0 0.0384" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.227" upper="1.618" effort="0.24" velocity="7.0"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="mf_tip">
    <inertial>
      <origin xyz="0 0 -0.0077" rpy="0 0 0"/>
      <mass value="0.0168"/>
      <inertia ixx="2.495858e-06" ixy="0" ixz="0" iyy="2.495858e-06" iyz="0" izz="1.102080e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.0077" rpy="0 0 0"/>
      <geometry><cylinder radius="0.012" length="0.02"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 0.0023" rpy="0 0 0"/>
      <geometry><sphere radius="0.012"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 -0.0177" rpy="0 0 0"/>
      <geometry><sphere radius="0.012"/></geometry>
    </collision>
  </link>
  <joint name="mf_tip_joint" type="fixed">
    <parent link="mf_distal"/>
    <child link="mf_tip"/>
    <origin xyz="0 0 0.0267" rpy="0 0 0"/>
  </joint>
  <link name="rf_base">
    <inertial>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <mass value="0.0119"/>
      <inertia ixx="1.016667e-06" ixy="0" ixz="0" iyy="6.476773e-07" iyz="0" izz="1.130907e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0164"/></geometry>
    </collision>
  </link>
  <joint name="rf0" type="revolute">
    <parent link="palm"/>
    <child link="rf_base"/>
    <origin xyz="0 -0.0435 -0.001542" rpy="0.08726646255 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.47" upper="0.47" effort="0.31" velocity="7.0"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="rf_proximal">
    <inertial>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <mass value="0.065"/>
      <inertia ixx="1.989135e-05" ixy="0" ixz="0" iyy="1.787587e-05" iyz="0" izz="6.177221e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.054"/></geometry>
    </collision>
  </link>
  <joint name="rf1" type="revolute">
    <parent link="rf_base"/>
    <child link="rf_proximal"/>
    <origin xyz="0 0 0.0164" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.196" upper="1.61" effort="0.56" velocity="7.0"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="rf_medial">
    <inertial>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <mass value="0.0355"/>
      <inertia ixx="6.599480e-06" ixy="0" ixz="0" iyy="5.498713e-06" iyz="0" izz="3.373713e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0384"/></geometry>
    </collision>
  </link>
  <joint name="rf2" type="revolute">
    <parent link="rf_proximal"/>
    <child link="rf_medial"/>
    <origin xyz="0 0 0.054" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.174" upper="1.709" effort="0.375" velocity="7.0"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="rf_distal">
    <inertial>
      <origin xyz="0 0 0.01335" rpy="0 0 0"/>
      <mass value="0.0096"/>
      <inertia ixx="1.175312e-06" ixy="0" ixz="0" iyy="8.776400e-07" iyz="0" izz="9.123280e-07"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.01335" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0267"/></geometry>
    </collision>
  </link>
  <joint name="rf3" type="revolute">
    <parent link="rf_medial"/>
    <child link="rf_distal"/>
    <origin xyz="0 0 0.0384" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.227" upper="1.618" effort="0.24" velocity="7.0"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="rf_tip">
    <inertial>
      <origin xyz="0 0 -0.0077" rpy="0 0 0"/>
      <mass value="0.0168"/>
      <inertia ixx="2.495858e-06" ixy="0" ixz="0" iyy="2.495858e-06" iyz="0" izz="1.102080e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.0077" rpy="0 0 0"/>
      <geometry><cylinder radius="0.012" length="0.02"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 0.0023" rpy="0 0 0"/>
      <geometry><sphere radius="0.012"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 -0.0177" rpy="0 0 0"/>
      <geometry><sphere radius="0.012"/></geometry>
    </collision>
  </link>
  <joint name="rf_tip_joint" type="fixed">
    <parent link="rf_distal"/>
    <child link="rf_tip"/>
    <origin xyz="0 0 0.0267" rpy="0 0 0"/>
  </joint>
  <link name="th_base">
    <inertial>
      <origin xyz="-0.0179 0.009 0.0145" rpy="0 0 0"/>
      <mass value="0.0176"/>
      <inertia ixx="4.731833e-06" ixy="0" ixz="0" iyy="4.916105e-06" iyz="0" izz="3.575205e-06"/>
    </inertial>
    <collision>
      <origin xyz="-0.0179 0.009 0.0145" rpy="0 0 0"/>
      <geometry><box size="0.0358 0.034 0.0455"/></geometry>
    </collision>
  </link>
  <joint name="th0" type="revolute">
    <parent link="palm"/>
    <child link="th_base"/>
    <origin xyz="-0.0182 0.019333 -0.045987" rpy="0 -1.65806278845 -1.5707963259"/>
    <axis xyz="-1 0 0"/>
    <limit lower="0.263" upper="1.396" effort="0.44" velocity="7.0"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="th_proximal">
    <inertial>
      <origin xyz="0 0 0.00885" rpy="0 0 0"/>
      <mass value="0.0119"/>
      <inertia ixx="1.060627e-06" ixy="0" ixz="0" iyy="6.916379e-07" iyz="0" izz="1.130907e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.00885" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0177"/></geometry>
    </collision>
  </link>
  <joint name="th1" type="revolute">
    <parent link="th_base"/>
    <child link="th_proximal"/>
    <origin xyz="-0.027 0.005 0.0399" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.105" upper="1.163" effort="0.34" velocity="7.0"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="th_medial">
    <inertial>
      <origin xyz="0 0 0.0257" rpy="0 0 0"/>
      <mass value="0.038"/>
      <inertia ixx="1.076100e-05" ixy="0" ixz="0" iyy="9.582713e-06" iyz="0" izz="3.611298e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.0257" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0514"/></geometry>
    </collision>
  </link>
  <joint name="th2" type="revolute">
    <parent link="th_proximal"/>
    <child link="th_medial"/>
    <origin xyz="0 0 0.0177" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.189" upper="1.644" effort="0.225" velocity="7.0"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="th_distal">
    <inertial>
      <origin xyz="0 0 0.02115" rpy="0 0 0"/>
      <mass value="0.0388"/>
      <inertia ixx="8.230579e-06" ixy="0" ixz="0" iyy="7.027488e-06" iyz="0" izz="3.687326e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.02115" rpy="0 0 0"/>
      <geometry><box size="0.0196 0.0275 0.0423"/></geometry>
    </collision>
  </link>
  <joint name="th3" type="revolute">
    <parent link="th_medial"/>
    <child link="th_distal"/>
    <origin xyz="0 0 0.0514" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.162" upper="1.719" effort="0.225" velocity="7.0"/>
    <dynamics damping="0.01" friction="0.0"/>
  </joint>
  <link name="th_tip">
    <inertial>
      <origin xyz="0 0 -0.0073" rpy="0 0 0"/>
      <mass value="0.0168"/>
      <inertia ixx="2.107840e-06" ixy="0" ixz="0" iyy="2.107840e-06" iyz="0" izz="1.088640e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.0073" rpy="0 0 0"/>
      <geometry><cylinder radius="0.012" length="0.016"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 0.0007" rpy="0 0 0"/>
      <geometry><sphere radius="0.012"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 -0.0153" rpy="0 0 0"/>
      <geometry><sphere radius="0.012"/></geometry>
    </collision>
  </link>
  <joint name="th_tip_joint" type="fixed">
    <parent link="th_distal"/>
    <child link="th_tip"/>
    <origin xyz="0 0 0.0423" rpy="0 0 0"/>
  </joint>
</robot>
