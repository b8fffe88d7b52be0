<?xml version="1.0"?>
<!-- pedestal6: a 6-DOF arm of the UR kind (shoulder 0.425, forearm 0.392; three wrist joints)
     with a three-finger hand, and a pan/tilt RGB-D camera on a mast beside it. Kinematics only.
     Written for controlbasis (Apache-2.0) as a robot of a user's own: see pedestal6.robot.toml. -->
<robot name="pedestal6">
  <link name="base_link"/>
  <link name="shoulder_link"/>
  <link name="upper_arm_link"/>
  <link name="forearm_link"/>
  <link name="wrist_1_link"/>
  <link name="wrist_2_link"/>
  <link name="wrist_3_link"/>
  <link name="mast"/>
  <link name="pan_link"/>
  <link name="tilt_link"/>
  <link name="camera_link"/>
  <link name="palm"/>
  <link name="grasp"/>
  <link name="finger_1_link"/>
  <link name="finger_1_tip"/>
  <link name="finger_2_link"/>
  <link name="finger_2_tip"/>
  <link name="finger_3_link"/>
  <link name="finger_3_tip"/>
  <!-- shoulder pan about the vertical, 0.09 above the mounting flange -->
  <joint name="shoulder_pan" type="revolute">
    <origin xyz="0 0 0.09" rpy="0 0 0"/>
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0" upper="3.0" effort="150" velocity="2"/>
  </joint>
  <!-- shoulder lift; q=0 holds the upper arm straight up, + leans it forward -->
  <joint name="shoulder_lift" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.0" upper="2.2" effort="150" velocity="2"/>
  </joint>
  <!-- elbow, 0.425 up the upper arm -->
  <joint name="elbow" type="revolute">
    <origin xyz="0 0 0.425" rpy="0 0 0"/>
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.8" upper="2.8" effort="150" velocity="2"/>
  </joint>
  <!-- wrist 1 (pitch), 0.392 along the forearm -->
  <joint name="wrist_1" type="revolute">
    <origin xyz="0 0 0.392" rpy="0 0 0"/>
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.0" upper="3.0" effort="28" velocity="3"/>
  </joint>
  <!-- wrist 2 (yaw about the wrist axis) -->
  <joint name="wrist_2" type="revolute">
    <origin xyz="0 0 0.09" rpy="0 0 0"/>
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0" upper="3.0" effort="28" velocity="3"/>
  </joint>
  <!-- wrist 3 (pitch) -->
  <joint name="wrist_3" type="revolute">
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.0" upper="3.0" effort="28" velocity="3"/>
  </joint>
  <!-- palm +z is the approach direction -->
  <joint name="palm_joint" type="fixed">
    <origin xyz="0 0 0.04" rpy="0 0 0"/>
    <parent link="wrist_3_link"/>
    <child link="palm"/>
  </joint>
  <!-- the grasp point between the fingertips (a held ball's centre) -->
  <joint name="grasp_joint" type="fixed">
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
    <parent link="palm"/>
    <child link="grasp"/>
  </joint>
  <!-- finger 1 at 0 deg around the palm axis; q=0 points along palm +z, + closes toward the axis -->
  <joint name="finger_1" type="revolute">
    <origin xyz="0.06 0 0" rpy="0 0 0"/>
    <parent link="palm"/>
    <child link="finger_1_link"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0" upper="1.6" effort="5" velocity="2"/>
  </joint>
  <joint name="finger_1_tip_joint" type="fixed">
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
    <parent link="finger_1_link"/>
    <child link="finger_1_tip"/>
  </joint>
  <!-- finger 2 at 120 deg around the palm axis; q=0 points along palm +z, + closes toward the axis -->
  <joint name="finger_2" type="revolute">
    <origin xyz="-0.03 0.0519615242 0" rpy="0 0 2.0943951024"/>
    <parent link="palm"/>
    <child link="finger_2_link"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0" upper="1.6" effort="5" velocity="2"/>
  </joint>
  <joint name="finger_2_tip_joint" type="fixed">
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
    <parent link="finger_2_link"/>
    <child link="finger_2_tip"/>
  </joint>
  <!-- finger 3 at 240 deg around the palm axis; q=0 points along palm +z, + closes toward the axis -->
  <joint name="finger_3" type="revolute">
    <origin xyz="-0.03 -0.0519615242 0" rpy="0 0 4.1887902048"/>
    <parent link="palm"/>
    <child link="finger_3_link"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0" upper="1.6" effort="5" velocity="2"/>
  </joint>
  <joint name="finger_3_tip_joint" type="fixed">
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
    <parent link="finger_3_link"/>
    <child link="finger_3_tip"/>
  </joint>
  <!-- the camera mast: its head 0.75 above the flange, 0.25 to the arm's left -->
  <joint name="mast_joint" type="fixed">
    <origin xyz="-0.05 0.25 0.75" rpy="0 0 0"/>
    <parent link="base_link"/>
    <child link="mast"/>
  </joint>
  <!-- camera pan -->
  <joint name="head_pan" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="mast"/>
    <child link="pan_link"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="5" velocity="3"/>
  </joint>
  <!-- camera tilt; + looks down -->
  <joint name="head_tilt" type="revolute">
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
    <parent link="pan_link"/>
    <child link="tilt_link"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.6" upper="1.3" effort="5" velocity="3"/>
  </joint>
  <!-- the RGB-D camera looks along its +x -->
  <joint name="camera_joint" type="fixed">
    <origin xyz="0.05 0 0" rpy="0 0 0"/>
    <parent link="tilt_link"/>
    <child link="camera_link"/>
  </joint>
</robot>
