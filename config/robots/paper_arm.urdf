<?xml version="1.0"?>
<!--
  The two-link arm of the paper's Section 6 (J.-S. Park, Discrete-Time Sliding Mode Control for
  Robot Manipulators), written by dsmc_ros to match the closed form of eq. (29) in
  dsmc_ros/core/two_link_arm.py (docs/robot-models.md):

  - point masses m1 = m2 = 1 kg at the ends of massless links l1 = l2 = 1 m (zero rotational
    inertia: a point mass about its own centre);
  - both joints turn about the y axis, in the x-z plane, gravity along -z;
  - angles from the downward vertical (the arm hangs along -z at q = 0, so G(0) = 0), q2
    relative to link 1.

  Frames: link1 turns at the base (joint1); link2's origin is the end of link 1 (joint2), where
  m1 sits; tool is the end of link 2, where m2 sits. The paper's payload change (m1 1 -> 1.5 kg,
  m2 1 -> 1.25 kg at t = 6 s) is the masses of link1 and link2; a payload at the tool adds to m2.
  Effort limits: the plant's torque_limit of config/paper.yaml (200 N m); no position limits
  (the paper's arm turns freely, so the joints are continuous).
-->
<robot name="paper_arm">
  <link name="base_link"/>
  <joint name="joint1" type="continuous">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="200" velocity="100"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0 0 -1" rpy="0 0 0"/>
      <mass value="1"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <joint name="joint2" type="continuous">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 -1" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="200" velocity="100"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0 0 -1" rpy="0 0 0"/>
      <mass value="1"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <joint name="tool_joint" type="fixed">
    <parent link="link2"/>
    <child link="tool"/>
    <origin xyz="0 0 -1" rpy="0 0 0"/>
  </joint>
  <link name="tool"/>
</robot>
