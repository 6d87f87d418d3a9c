<?xml version="1.0"?>
<!-- Franka Emika Panda for grasp-gpu.
     Kinematics, joint ranges, masses, centres of mass and inertia tensors are the robot's published
     numbers (as listed in MuJoCo Menagerie's panda.xml). Link frames equal that model's body frames, so
     poses compare one to one with MuJoCo. Geometry is simple primitives sized to the real links;
     the finger pads are boxes at the published pad positions. Joint armature and damping are not
     URDF fields: they come from configs/ (reference: armature 0.1, damping 1.0 on every joint). -->
<robot name="panda">
  <material name="white"><color rgba="1 1 1 1"/></material>
  <material name="off_white"><color rgba="0.901961 0.921569 0.929412 1"/></material>
  <material name="black"><color rgba="0.25 0.25 0.25 1"/></material>

  <link name="link0">
    <inertial>
      <origin xyz="-0.041018 -0.00014 0.049974"/>
      <mass value="0.629769"/>
      <inertia ixx="0.00315" iyy="0.00388" izz="0.004285" ixy="8.2904e-7" ixz="0.00015" iyz="8.2299e-6"/>
    </inertial>
    <visual><origin xyz="-0.04 0 0.07"/><geometry><cylinder radius="0.07" length="0.14"/></geometry><material name="white"/></visual>
    <collision><origin xyz="-0.04 0 0.07"/><geometry><cylinder radius="0.07" length="0.14"/></geometry></collision>
  </link>

  <joint name="joint1" type="revolute">
    <parent link="link0"/><child link="link1"/>
    <origin xyz="0 0 0.333"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0.003875 0.002081 -0.04762"/>
      <mass value="4.970684"/>
      <inertia ixx="0.70337" iyy="0.70661" izz="0.0091170" ixy="-0.00013900" ixz="0.0067720" iyz="0.019169"/>
    </inertial>
    <visual><origin xyz="0 0 -0.1"/><geometry><capsule radius="0.06" length="0.19"/></geometry><material name="white"/></visual>
    <collision><origin xyz="0 0 -0.1"/><geometry><capsule radius="0.06" length="0.19"/></geometry></collision>
  </link>

  <joint name="joint2" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin rpy="-1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1.7628" upper="1.7628" effort="87" velocity="2.175"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="-0.003141 -0.02872 0.003495"/>
      <mass value="0.646926"/>
      <inertia ixx="0.0079620" iyy="2.8110e-2" izz="2.5995e-2" ixy="-3.925e-3" ixz="1.0254e-2" iyz="7.04e-4"/>
    </inertial>
    <visual><origin xyz="0 -0.08 0" rpy="1.5707963267948966 0 0"/><geometry><capsule radius="0.06" length="0.16"/></geometry><material name="white"/></visual>
    <collision><origin xyz="0 -0.08 0" rpy="1.5707963267948966 0 0"/><geometry><capsule radius="0.06" length="0.16"/></geometry></collision>
  </link>

  <joint name="joint3" type="revolute">
    <parent link="link2"/><child link="link3"/>
    <origin xyz="0 -0.316 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="2.7518e-2 3.9252e-2 -6.6502e-2"/>
      <mass value="3.228604"/>
      <inertia ixx="3.7242e-2" iyy="3.6155e-2" izz="1.083e-2" ixy="-4.761e-3" ixz="-1.1396e-2" iyz="-1.2805e-2"/>
    </inertial>
    <visual><origin xyz="0 0 -0.075"/><geometry><capsule radius="0.06" length="0.15"/></geometry><material name="white"/></visual>
    <visual><origin xyz="0.04125 0 0" rpy="0 1.5707963267948966 0"/><geometry><capsule radius="0.055" length="0.0825"/></geometry><material name="white"/></visual>
    <collision><origin xyz="0 0 -0.075"/><geometry><capsule radius="0.06" length="0.15"/></geometry></collision>
    <collision><origin xyz="0.04125 0 0" rpy="0 1.5707963267948966 0"/><geometry><capsule radius="0.055" length="0.0825"/></geometry></collision>
  </link>

  <joint name="joint4" type="revolute">
    <parent link="link3"/><child link="link4"/>
    <origin xyz="0.0825 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.0718" upper="-0.0698" effort="87" velocity="2.175"/>
  </joint>
  <link name="link4">
    <inertial>
      <origin xyz="-5.317e-2 1.04419e-1 2.7454e-2"/>
      <mass value="3.587895"/>
      <inertia ixx="2.5853e-2" iyy="1.9552e-2" izz="2.8323e-2" ixy="7.796e-3" ixz="-1.332e-3" iyz="8.641e-3"/>
    </inertial>
    <visual><origin xyz="0 0.05 0" rpy="1.5707963267948966 0 0"/><geometry><capsule radius="0.055" length="0.1"/></geometry><material name="white"/></visual>
    <visual><origin xyz="-0.04125 0.1 0" rpy="0 1.5707963267948966 0"/><geometry><capsule radius="0.055" length="0.0825"/></geometry><material name="white"/></visual>
    <collision><origin xyz="0 0.05 0" rpy="1.5707963267948966 0 0"/><geometry><capsule radius="0.055" length="0.1"/></geometry></collision>
    <collision><origin xyz="-0.04125 0.1 0" rpy="0 1.5707963267948966 0"/><geometry><capsule radius="0.055" length="0.0825"/></geometry></collision>
  </link>

  <joint name="joint5" type="revolute">
    <parent link="link4"/><child link="link5"/>
    <origin xyz="-0.0825 0.384 0" rpy="-1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.61"/>
  </joint>
  <link name="link5">
    <inertial>
      <origin xyz="-1.1953e-2 4.1065e-2 -3.8437e-2"/>
      <mass value="1.225946"/>
      <inertia ixx="3.5549e-2" iyy="2.9474e-2" izz="8.627e-3" ixy="-2.117e-3" ixz="-4.037e-3" iyz="2.29e-4"/>
    </inertial>
    <visual><origin xyz="0 0 -0.15"/><geometry><capsule radius="0.055" length="0.2"/></geometry><material name="white"/></visual>
    <visual><origin xyz="0 0.06 -0.02" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.04" length="0.1"/></geometry><material name="white"/></visual>
    <collision><origin xyz="0 0 -0.15"/><geometry><capsule radius="0.055" length="0.2"/></geometry></collision>
    <collision><origin xyz="0 0.06 -0.02" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.04" length="0.1"/></geometry></collision>
  </link>

  <joint name="joint6" type="revolute">
    <parent link="link5"/><child link="link6"/>
    <origin rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-0.0175" upper="3.7525" effort="12" velocity="2.61"/>
  </joint>
  <link name="link6">
    <inertial>
      <origin xyz="6.0149e-2 -1.4117e-2 -1.0517e-2"/>
      <mass value="1.666555"/>
      <inertia ixx="1.964e-3" iyy="4.354e-3" izz="5.433e-3" ixy="1.09e-4" ixz="-1.158e-3" iyz="3.41e-4"/>
    </inertial>
    <visual><origin xyz="0 0 -0.01"/><geometry><cylinder radius="0.05" length="0.1"/></geometry><material name="white"/></visual>
    <visual><origin xyz="0.044 0 0" rpy="0 1.5707963267948966 0"/><geometry><capsule radius="0.045" length="0.088"/></geometry><material name="white"/></visual>
    <collision><origin xyz="0 0 -0.01"/><geometry><cylinder radius="0.05" length="0.1"/></geometry></collision>
    <collision><origin xyz="0.044 0 0" rpy="0 1.5707963267948966 0"/><geometry><capsule radius="0.045" length="0.088"/></geometry></collision>
  </link>

  <joint name="joint7" type="revolute">
    <parent link="link6"/><child link="link7"/>
    <origin xyz="0.088 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.61"/>
  </joint>
  <link name="link7">
    <inertial>
      <origin xyz="1.0517e-2 -4.252e-3 6.1597e-2"/>
      <mass value="7.35522e-01"/>
      <inertia ixx="1.2516e-2" iyy="1.0027e-2" izz="4.815e-3" ixy="-4.28e-4" ixz="-1.196e-3" iyz="-7.41e-4"/>
    </inertial>
    <visual><origin xyz="0 0 0.04"/><geometry><cylinder radius="0.045" length="0.09"/></geometry><material name="black"/></visual>
    <collision><origin xyz="0 0 0.04"/><geometry><cylinder radius="0.045" length="0.09"/></geometry></collision>
  </link>

  <!-- The hand is welded to the flange, turned -pi/4 about z (quat 0.9238795 0 0 -0.3826834). -->
  <joint name="hand_joint" type="fixed">
    <parent link="link7"/><child link="hand"/>
    <origin xyz="0 0 0.107" rpy="0 0 -0.7853981633974483"/>
  </joint>
  <link name="hand">
    <inertial>
      <origin xyz="-0.01 0 0.03"/>
      <mass value="0.73"/>
      <inertia ixx="0.001" iyy="0.0025" izz="0.0017" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual><origin xyz="0 0 0.03"/><geometry><box size="0.05 0.2 0.06"/></geometry><material name="off_white"/></visual>
    <collision><origin xyz="0 0 0.03"/><geometry><box size="0.05 0.2 0.06"/></geometry></collision>
  </link>

  <!-- Fingers slide along their own +y (0 = closed, 0.04 = open); the right finger's frame is turned
       half a turn about z, so both open outwards. Pad: the published fingertip pad box. -->
  <joint name="finger_joint1" type="prismatic">
    <parent link="hand"/><child link="left_finger"/>
    <origin xyz="0 0 0.0584"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="0.04" effort="100" velocity="0.2"/>
  </joint>
  <link name="left_finger">
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="0.015"/>
      <inertia ixx="2.375e-6" iyy="2.375e-6" izz="7.5e-7" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual><origin xyz="0 0.012 0.018"/><geometry><box size="0.02 0.012 0.036"/></geometry><material name="black"/></visual>
    <visual><origin xyz="0 0.0055 0.0445"/><geometry><box size="0.017 0.008 0.017"/></geometry><material name="black"/></visual>
    <collision><origin xyz="0 0.012 0.018"/><geometry><box size="0.02 0.012 0.036"/></geometry></collision>
    <collision><origin xyz="0 0.0055 0.0445"/><geometry><box size="0.017 0.008 0.017"/></geometry></collision>
  </link>

  <joint name="finger_joint2" type="prismatic">
    <parent link="hand"/><child link="right_finger"/>
    <origin xyz="0 0 0.0584" rpy="0 0 3.141592653589793"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="0.04" effort="100" velocity="0.2"/>
  </joint>
  <link name="right_finger">
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="0.015"/>
      <inertia ixx="2.375e-6" iyy="2.375e-6" izz="7.5e-7" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual><origin xyz="0 0.012 0.018"/><geometry><box size="0.02 0.012 0.036"/></geometry><material name="black"/></visual>
    <visual><origin xyz="0 0.0055 0.0445"/><geometry><box size="0.017 0.008 0.017"/></geometry><material name="black"/></visual>
    <collision><origin xyz="0 0.012 0.018"/><geometry><box size="0.02 0.012 0.036"/></geometry></collision>
    <collision><origin xyz="0 0.0055 0.0445"/><geometry><box size="0.017 0.008 0.017"/></geometry></collision>
  </link>
</robot>
