<?xml version="1.0"?>
<!-- Small mobile manipulator after UMass uBot-5, kinematics only: planar base (x, y, yaw joints),
     torso at z=0.45, two 4-DOF arms (shoulder at y=+-0.15; upper arm and forearm 0.22) with three-finger hands and a
     pan/tilt head with one camera. Used for mobile reach and visual tracking examples. -->
<robot name="ubot5">
  <link name="world"/>
  <link name="base_x_link"/>
  <link name="base_y_link"/>
  <link name="base"/>
  <link name="torso"/>
  <link name="right_l1"/>
  <link name="right_l2"/>
  <link name="right_l3"/>
  <link name="right_l4"/>
  <link name="right_hand"/>
  <link name="right_palm"/>
  <link name="right_grasp"/>
  <link name="right_f1_link"/>
  <link name="right_f1_tip"/>
  <link name="right_f2_link"/>
  <link name="right_f2_tip"/>
  <link name="right_f3_link"/>
  <link name="right_f3_tip"/>
  <link name="left_l1"/>
  <link name="left_l2"/>
  <link name="left_l3"/>
  <link name="left_l4"/>
  <link name="left_hand"/>
  <link name="left_palm"/>
  <link name="left_grasp"/>
  <link name="left_f1_link"/>
  <link name="left_f1_tip"/>
  <link name="left_f2_link"/>
  <link name="left_f2_tip"/>
  <link name="left_f3_link"/>
  <link name="left_f3_tip"/>
  <link name="head_pan_link"/>
  <link name="head_tilt_link"/>
  <link name="camera"/>
  <!-- planar base: x, y, yaw -->
  <joint name="base_x" type="prismatic">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="base_x_link"/>
    <axis xyz="1 0 0"/>
    <limit lower="-5" upper="5" effort="100" velocity="1"/>
  </joint>
  <joint name="base_y" type="prismatic">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="base_x_link"/>
    <child link="base_y_link"/>
    <axis xyz="0 1 0"/>
    <limit lower="-5" upper="5" effort="100" velocity="1"/>
  </joint>
  <joint name="base_yaw" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="base_y_link"/>
    <child link="base"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1" upper="3.1" effort="50" velocity="2"/>
  </joint>
  <joint name="base_to_torso" type="fixed">
    <origin xyz="0 0 0.45" rpy="0 0 0"/>
    <parent link="base"/>
    <child link="torso"/>
  </joint>
  <!-- right arm. q=0: upper arm straight down, forearm pointing forward (elbow at 90 deg). j1 shoulder pitch, + raises the arm forward -->
  <joint name="right_j1" type="revolute">
    <origin xyz="0 -0.15 0" rpy="0 0 0"/>
    <parent link="torso"/>
    <child link="right_l1"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.5" upper="2.5" effort="10" velocity="2"/>
  </joint>
  <!-- j2 shoulder roll (abduction), + toward the midline -->
  <joint name="right_j2" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="right_l1"/>
    <child link="right_l2"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.5" upper="1.5" effort="10" velocity="2"/>
  </joint>
  <!-- j3 upper-arm yaw -->
  <joint name="right_j3" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="right_l2"/>
    <child link="right_l3"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" effort="5" velocity="2"/>
  </joint>
  <!-- j4 elbow, 0.22 below the shoulder; + flexes; flexion pi/2+q spans 0.07..2.5, never straight -->
  <joint name="right_j4" type="revolute">
    <origin xyz="0 0 -0.22" rpy="0 0 0"/>
    <parent link="right_l3"/>
    <child link="right_l4"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.5" upper="0.93" effort="5" velocity="2"/>
  </joint>
  <!-- hand at the end of the 0.22 forearm -->
  <joint name="right_hand_joint" type="fixed">
    <origin xyz="0.22 0 0" rpy="0 0 0"/>
    <parent link="right_l4"/>
    <child link="right_hand"/>
  </joint>
  <!-- right hand: a three-finger gripper like Dexter's; palm +z = approach, along the forearm -->
  <joint name="right_palm_joint" type="fixed">
    <origin xyz="0.02 0 0" rpy="0 1.5707963268 0"/>
    <parent link="right_hand"/>
    <child link="right_palm"/>
  </joint>
  <!-- grasp point between the fingertips (a held ball's centre) -->
  <joint name="right_grasp_joint" type="fixed">
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
    <parent link="right_palm"/>
    <child link="right_grasp"/>
  </joint>
  <joint name="right_f1" type="revolute">
    <origin xyz="0.06 0 0" rpy="0 0 0"/>
    <parent link="right_palm"/>
    <child link="right_f1_link"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0" upper="1.6" effort="5" velocity="2"/>
  </joint>
  <joint name="right_f1_tip_joint" type="fixed">
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
    <parent link="right_f1_link"/>
    <child link="right_f1_tip"/>
  </joint>
  <joint name="right_f2" type="revolute">
    <origin xyz="-0.03 0.0519615242 0" rpy="0 0 2.0943951024"/>
    <parent link="right_palm"/>
    <child link="right_f2_link"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0" upper="1.6" effort="5" velocity="2"/>
  </joint>
  <joint name="right_f2_tip_joint" type="fixed">
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
    <parent link="right_f2_link"/>
    <child link="right_f2_tip"/>
  </joint>
  <joint name="right_f3" type="revolute">
    <origin xyz="-0.03 -0.0519615242 0" rpy="0 0 4.1887902048"/>
    <parent link="right_palm"/>
    <child link="right_f3_link"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0" upper="1.6" effort="5" velocity="2"/>
  </joint>
  <joint name="right_f3_tip_joint" type="fixed">
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
    <parent link="right_f3_link"/>
    <child link="right_f3_tip"/>
  </joint>
  <!-- left arm. q=0: upper arm straight down, forearm pointing forward (elbow at 90 deg). j1 shoulder pitch, + raises the arm forward -->
  <joint name="left_j1" type="revolute">
    <origin xyz="0 0.15 0" rpy="0 0 0"/>
    <parent link="torso"/>
    <child link="left_l1"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.5" upper="2.5" effort="10" velocity="2"/>
  </joint>
  <!-- j2 shoulder roll (abduction), + toward the midline -->
  <joint name="left_j2" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="left_l1"/>
    <child link="left_l2"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-1.5" upper="1.5" effort="10" velocity="2"/>
  </joint>
  <!-- j3 upper-arm yaw -->
  <joint name="left_j3" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="left_l2"/>
    <child link="left_l3"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-2" upper="2" effort="5" velocity="2"/>
  </joint>
  <!-- j4 elbow, 0.22 below the shoulder; + flexes; flexion pi/2+q spans 0.07..2.5, never straight -->
  <joint name="left_j4" type="revolute">
    <origin xyz="0 0 -0.22" rpy="0 0 0"/>
    <parent link="left_l3"/>
    <child link="left_l4"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.5" upper="0.93" effort="5" velocity="2"/>
  </joint>
  <!-- hand at the end of the 0.22 forearm -->
  <joint name="left_hand_joint" type="fixed">
    <origin xyz="0.22 0 0" rpy="0 0 0"/>
    <parent link="left_l4"/>
    <child link="left_hand"/>
  </joint>
  <!-- left hand: a three-finger gripper like Dexter's; palm +z = approach, along the forearm -->
  <joint name="left_palm_joint" type="fixed">
    <origin xyz="0.02 0 0" rpy="0 1.5707963268 0"/>
    <parent link="left_hand"/>
    <child link="left_palm"/>
  </joint>
  <!-- grasp point between the fingertips (a held ball's centre) -->
  <joint name="left_grasp_joint" type="fixed">
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
    <parent link="left_palm"/>
    <child link="left_grasp"/>
  </joint>
  <joint name="left_f1" type="revolute">
    <origin xyz="0.06 0 0" rpy="0 0 0"/>
    <parent link="left_palm"/>
    <child link="left_f1_link"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0" upper="1.6" effort="5" velocity="2"/>
  </joint>
  <joint name="left_f1_tip_joint" type="fixed">
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
    <parent link="left_f1_link"/>
    <child link="left_f1_tip"/>
  </joint>
  <joint name="left_f2" type="revolute">
    <origin xyz="-0.03 0.0519615242 0" rpy="0 0 2.0943951024"/>
    <parent link="left_palm"/>
    <child link="left_f2_link"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0" upper="1.6" effort="5" velocity="2"/>
  </joint>
  <joint name="left_f2_tip_joint" type="fixed">
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
    <parent link="left_f2_link"/>
    <child link="left_f2_tip"/>
  </joint>
  <joint name="left_f3" type="revolute">
    <origin xyz="-0.03 -0.0519615242 0" rpy="0 0 4.1887902048"/>
    <parent link="left_palm"/>
    <child link="left_f3_link"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0" upper="1.6" effort="5" velocity="2"/>
  </joint>
  <joint name="left_f3_tip_joint" type="fixed">
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
    <parent link="left_f3_link"/>
    <child link="left_f3_tip"/>
  </joint>
  <!-- head: pan about z, then tilt about y (+ looks down) -->
  <joint name="head_pan" type="revolute">
    <origin xyz="0 0 0.25" rpy="0 0 0"/>
    <parent link="torso"/>
    <child link="head_pan_link"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="2" velocity="3"/>
  </joint>
  <joint name="head_tilt" type="revolute">
    <origin xyz="0 0 0.03" rpy="0 0 0"/>
    <parent link="head_pan_link"/>
    <child link="head_tilt_link"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.6" upper="1.3" effort="2" velocity="3"/>
  </joint>
  <!-- camera looks along its +x (image right = -y, image down = -z) -->
  <joint name="camera_joint" type="fixed">
    <origin xyz="0.04 0 0" rpy="0 0 0"/>
    <parent link="head_tilt_link"/>
    <child link="camera"/>
  </joint>
</robot>
