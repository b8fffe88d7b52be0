<?xml version="1.0"?>
<!-- Upper-torso humanoid after UMass Dexter, kinematics only: fixed torso, two 7-DOF WAM-like
     arms (shoulder at y=+-0.25, z=1.10; upper arm 0.50, forearm 0.35) with three one-joint fingers
     per hand, and a pan/tilt stereo head at z=1.45. Used for bimanual reach and grasp at a table
     (top z=0.70, x 0.35..1.05); right_grasp / left_grasp are the hand position sensors. -->
<robot name="dexter">
  <link name="world"/>
  <link name="torso"/>
  <link name="right_l1"/>
  <link name="right_l2"/>
  <link name="right_l3"/>
  <link name="right_l4"/>
  <link name="right_l5"/>
  <link name="right_l6"/>
  <link name="right_l7"/>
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
  <link name="left_l5"/>
  <link name="left_l6"/>
  <link name="left_l7"/>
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
  <link name="left_camera"/>
  <link name="right_camera"/>
  <joint name="world_to_torso" type="fixed">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="torso"/>
  </joint>
  <!-- right arm. q=0: upper arm hanging straight down, forearm forward and 0.5 rad up. j1 shoulder pitch (lateral axis, like Dexter's sideways-mounted WAM base), + raises the arm forward -->
  <joint name="right_j1" type="revolute">
    <origin xyz="0 -0.25 1.1" rpy="0 0 0"/>
    <parent link="torso"/>
    <child link="right_l1"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.6" upper="2.6" effort="60" velocity="2"/>
  </joint>
  <!-- j2 shoulder roll (abduction), + swings the upper arm toward the midline -->
  <joint name="right_j2" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="right_l1"/>
    <child link="right_l2"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2" upper="2" effort="60" velocity="2"/>
  </joint>
  <!-- j3 upper-arm yaw about the upper arm -->
  <joint name="right_j3" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="right_l2"/>
    <child link="right_l3"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8" upper="2.8" effort="30" velocity="2"/>
  </joint>
  <!-- j4 elbow, 0.50 below the shoulder; + flexes (raises the forearm); flexion pi/2+0.5+q spans 0.17..3.07, never straight -->
  <joint name="right_j4" type="revolute">
    <origin xyz="0 0 -0.5" rpy="0 -0.5 0"/>
    <parent link="right_l3"/>
    <child link="right_l4"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.9" upper="1" effort="30" velocity="2"/>
  </joint>
  <!-- j5 forearm roll at the wrist centre, 0.35 along the forearm -->
  <joint name="right_j5" type="revolute">
    <origin xyz="0.35 0 0" rpy="0 0 0"/>
    <parent link="right_l4"/>
    <child link="right_l5"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2.8" upper="2.8" effort="10" velocity="2.5"/>
  </joint>
  <!-- j6 wrist pitch -->
  <joint name="right_j6" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="right_l5"/>
    <child link="right_l6"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.6" upper="1.6" effort="10" velocity="2.5"/>
  </joint>
  <!-- j7 wrist yaw (x, y, z wrist axes: not singular at q=0) -->
  <joint name="right_j7" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="right_l6"/>
    <child link="right_l7"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="5" velocity="2.5"/>
  </joint>
  <!-- palm 0.06 past the wrist centre; palm +z = approach, along the forearm at q=0 -->
  <joint name="right_palm_joint" type="fixed">
    <origin xyz="0.06 0 0" rpy="0 1.5707963268 0"/>
    <parent link="right_l7"/>
    <child link="right_palm"/>
  </joint>
  <!-- grasp point between the fingertips (a held ball's centre) -->
  <joint name="right_grasp_joint" type="fixed">
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
    <parent link="right_palm"/>
    <child link="right_grasp"/>
  </joint>
  <!-- finger 1 at 0 deg around the palm axis, radius 0.06; q=0 points along palm +z, + closes toward the axis -->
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
  <!-- finger 2 at 120 deg around the palm axis, radius 0.06; q=0 points along palm +z, + closes toward the axis -->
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
  <!-- finger 3 at 240 deg around the palm axis, radius 0.06; q=0 points along palm +z, + closes toward the axis -->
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
  <!-- left arm. q=0: upper arm hanging straight down, forearm forward and 0.5 rad up. j1 shoulder pitch (lateral axis, like Dexter's sideways-mounted WAM base), + raises the arm forward -->
  <joint name="left_j1" type="revolute">
    <origin xyz="0 0.25 1.1" rpy="0 0 0"/>
    <parent link="torso"/>
    <child link="left_l1"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.6" upper="2.6" effort="60" velocity="2"/>
  </joint>
  <!-- j2 shoulder roll (abduction), + swings the upper arm toward the midline -->
  <joint name="left_j2" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="left_l1"/>
    <child link="left_l2"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-2" upper="2" effort="60" velocity="2"/>
  </joint>
  <!-- j3 upper-arm yaw about the upper arm -->
  <joint name="left_j3" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="left_l2"/>
    <child link="left_l3"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-2.8" upper="2.8" effort="30" velocity="2"/>
  </joint>
  <!-- j4 elbow, 0.50 below the shoulder; + flexes (raises the forearm); flexion pi/2+0.5+q spans 0.17..3.07, never straight -->
  <joint name="left_j4" type="revolute">
    <origin xyz="0 0 -0.5" rpy="0 -0.5 0"/>
    <parent link="left_l3"/>
    <child link="left_l4"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.9" upper="1" effort="30" velocity="2"/>
  </joint>
  <!-- j5 forearm roll at the wrist centre, 0.35 along the forearm -->
  <joint name="left_j5" type="revolute">
    <origin xyz="0.35 0 0" rpy="0 0 0"/>
    <parent link="left_l4"/>
    <child link="left_l5"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-2.8" upper="2.8" effort="10" velocity="2.5"/>
  </joint>
  <!-- j6 wrist pitch -->
  <joint name="left_j6" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="left_l5"/>
    <child link="left_l6"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.6" upper="1.6" effort="10" velocity="2.5"/>
  </joint>
  <!-- j7 wrist yaw (x, y, z wrist axes: not singular at q=0) -->
  <joint name="left_j7" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="left_l6"/>
    <child link="left_l7"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-3" upper="3" effort="5" velocity="2.5"/>
  </joint>
  <!-- palm 0.06 past the wrist centre; palm +z = approach, along the forearm at q=0 -->
  <joint name="left_palm_joint" type="fixed">
    <origin xyz="0.06 0 0" rpy="0 1.5707963268 0"/>
    <parent link="left_l7"/>
    <child link="left_palm"/>
  </joint>
  <!-- grasp point between the fingertips (a held ball's centre) -->
  <joint name="left_grasp_joint" type="fixed">
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
    <parent link="left_palm"/>
    <child link="left_grasp"/>
  </joint>
  <!-- finger 1 at 0 deg around the palm axis, radius 0.06; q=0 points along palm +z, + closes toward the axis -->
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
  <!-- finger 2 at 120 deg around the palm axis, radius 0.06; q=0 points along palm +z, + closes toward the axis -->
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
  <!-- finger 3 at 240 deg around the palm axis, radius 0.06; q=0 points along palm +z, + closes toward the axis -->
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
  <!-- stereo head: pan about z, then tilt about y (+ looks down) -->
  <joint name="head_pan" type="revolute">
    <origin xyz="0 0 1.45" rpy="0 0 0"/>
    <parent link="torso"/>
    <child link="head_pan_link"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="5" velocity="3"/>
  </joint>
  <joint name="head_tilt" type="revolute">
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
    <parent link="head_pan_link"/>
    <child link="head_tilt_link"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.6" upper="1.3" effort="5" velocity="3"/>
  </joint>
  <!-- cameras look along their +x (image right = -y, image down = -z) -->
  <joint name="left_camera_joint" type="fixed">
    <origin xyz="0.05 0.07 0" rpy="0 0 0"/>
    <parent link="head_tilt_link"/>
    <child link="left_camera"/>
  </joint>
  <joint name="right_camera_joint" type="fixed">
    <origin xyz="0.05 -0.07 0" rpy="0 0 0"/>
    <parent link="head_tilt_link"/>
    <child link="right_camera"/>
  </joint>
</robot>
