<?xml version="1.0"?>
<!-- The Phantom Omni in simple shapes, for Foxglove's 3D panel (docs/recording.md).
     Kinematics of Silva, Monteiro and Lima (2009), "Phantom Omni haptic device: kinematic and
     manipulability" (the paper's ref [23]; common/model/dynamics.py, tip_position): links of
     0.135 m; base frame at the stylus tip's home pose (q = 0), x right, y up, z toward the
     user; the shoulder at (0, 0.135, -0.135).  Joint angles are the model's: q1 the waist,
     q2 the shoulder, and the elbow joint here is q3 - q2 (the model's q3 is measured from the
     vertical).  tests/test_recording.py holds this chain equal to tip_position. -->
<robot name="phantom_omni">
  <material name="grey"><color rgba="0.6 0.6 0.65 1"/></material>
  <material name="blue"><color rgba="0.2 0.4 0.8 1"/></material>
  <link name="base_link">
    <visual>
      <origin xyz="0 0.02 -0.135"/>
      <geometry><cylinder radius="0.06" length="0.04"/></geometry>
      <material name="grey"/>
    </visual>
  </link>
  <link name="waist">
    <visual>
      <origin xyz="0 -0.05 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.025" length="0.1"/></geometry>
      <material name="grey"/>
    </visual>
  </link>
  <link name="upper_arm">
    <visual>
      <origin xyz="0 0 0.0675"/>
      <geometry><cylinder radius="0.012" length="0.135"/></geometry>
      <material name="blue"/>
    </visual>
  </link>
  <link name="forearm">
    <visual>
      <origin xyz="0 -0.0675 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.01" length="0.135"/></geometry>
      <material name="blue"/>
    </visual>
  </link>
  <link name="stylus">
    <visual><geometry><sphere radius="0.012"/></geometry><material name="grey"/></visual>
  </link>
  <joint name="waist" type="revolute">
    <parent link="base_link"/><child link="waist"/>
    <origin xyz="0 0.135 -0.135"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.98" upper="0.98" effort="0.35" velocity="10"/>
  </joint>
  <joint name="shoulder" type="revolute">
    <parent link="waist"/><child link="upper_arm"/>
    <origin xyz="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="0" upper="1.75" effort="0.35" velocity="10"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="upper_arm"/><child link="forearm"/>
    <origin xyz="0 0 0.135"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-0.81" upper="1.25" effort="0.35" velocity="10"/>
  </joint>
  <joint name="tip" type="fixed">
    <parent link="forearm"/><child link="stylus"/>
    <origin xyz="0 -0.135 0"/>
  </joint>
</robot>
