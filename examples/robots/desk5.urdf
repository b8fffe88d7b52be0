<?xml version="1.0"?>
<!-- desk5: a 5-DOF desktop arm (base yaw, shoulder, elbow 0.22, forearm 0.20, wrist pitch and
     roll) with a two-jaw gripper, and a fixed RGB-D camera on a post behind it. Kinematics only.
     Written for controlbasis (Apache-2.0) as a robot of a user's own: see desk5.robot.toml. -->
<robot name="desk5">
  <link name="base"/>
  <link name="turret"/>
  <link name="upper_arm"/>
  <link name="forearm"/>
  <link name="wrist"/>
  <link name="gripper"/>
  <link name="camera_post"/>
  <link name="camera"/>
  <link name="grip_point"/>
  <link name="jaw_1_link"/>
  <link name="jaw_1_tip"/>
  <link name="jaw_2_link"/>
  <link name="jaw_2_tip"/>
  <!-- base yaw -->
  <joint name="base_yaw" type="revolute">
    <origin xyz="0 0 0.06" rpy="0 0 0"/>
    <parent link="base"/>
    <child link="turret"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.6" upper="2.6" effort="10" velocity="2"/>
  </joint>
  <!-- shoulder; q=0 holds the upper arm up, + leans it forward -->
  <joint name="shoulder" type="revolute">
    <origin xyz="0 0 0.04" rpy="0 0 0"/>
    <parent link="turret"/>
    <child link="upper_arm"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.6" upper="1.6" effort="10" velocity="2"/>
  </joint>
  <!-- elbow, 0.22 up the upper arm -->
  <joint name="elbow" type="revolute">
    <origin xyz="0 0 0.22" rpy="0 0 0"/>
    <parent link="upper_arm"/>
    <child link="forearm"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.4" upper="2.4" effort="10" velocity="2"/>
  </joint>
  <!-- wrist pitch, 0.20 along the forearm -->
  <joint name="wrist_pitch" type="revolute">
    <origin xyz="0 0 0.20" rpy="0 0 0"/>
    <parent link="forearm"/>
    <child link="wrist"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.8" upper="1.8" effort="5" velocity="3"/>
  </joint>
  <!-- wrist roll -->
  <joint name="wrist_roll" type="revolute">
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
    <parent link="wrist"/>
    <child link="gripper"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0" upper="3.0" effort="5" velocity="3"/>
  </joint>
  <!-- between the jaws -->
  <joint name="grip_point_joint" type="fixed">
    <origin xyz="0 0 0.07" rpy="0 0 0"/>
    <parent link="gripper"/>
    <child link="grip_point"/>
  </joint>
  <!-- jaw 1; + closes it toward the other -->
  <joint name="jaw_1" type="revolute">
    <origin xyz="0 0.02 0.02" rpy="0 0 0"/>
    <parent link="gripper"/>
    <child link="jaw_1_link"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="0.7" effort="2" velocity="2"/>
  </joint>
  <joint name="jaw_1_tip_joint" type="fixed">
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
    <parent link="jaw_1_link"/>
    <child link="jaw_1_tip"/>
  </joint>
  <!-- jaw 2; + closes it toward the other -->
  <joint name="jaw_2" type="revolute">
    <origin xyz="0 -0.02 0.02" rpy="0 0 0"/>
    <parent link="gripper"/>
    <child link="jaw_2_link"/>
    <axis xyz="-1 0 0"/>
    <limit lower="0" upper="0.7" effort="2" velocity="2"/>
  </joint>
  <joint name="jaw_2_tip_joint" type="fixed">
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
    <parent link="jaw_2_link"/>
    <child link="jaw_2_tip"/>
  </joint>
  <!-- a post behind the arm -->
  <joint name="camera_post_joint" type="fixed">
    <origin xyz="-0.10 0 0.50" rpy="0 0 0"/>
    <parent link="base"/>
    <child link="camera_post"/>
  </joint>
  <!-- the camera looks forward and down (pitched 0.9 rad) along its +x -->
  <joint name="camera_joint" type="fixed">
    <origin xyz="0 0 0" rpy="0 0.9 0"/>
    <parent link="camera_post"/>
    <child link="camera"/>
  </joint>
</robot>
