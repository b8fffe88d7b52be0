<?xml version="1.0"?>
<!-- A small branching robot with every joint kind the kinematics supports (revolute, continuous,
     prismatic, fixed), off-axis joint axes and rpy origins. Used by the kinematics tests. -->
<robot name="mixed">
  <link name="base"/>
  <link name="turret"/>
  <link name="slider"/>
  <link name="elbow"/>
  <link name="wrist"/>
  <link name="tool"/>
  <link name="camera"/>
  <joint name="yaw" type="continuous">
    <origin xyz="0.1 0 0.2" rpy="0 0 0.3"/>
    <parent link="base"/>
    <child link="turret"/>
    <axis xyz="0 0 1"/>
  </joint>
  <joint name="lift" type="prismatic">
    <origin xyz="0 0.05 0.1" rpy="0.2 0 0"/>
    <parent link="turret"/>
    <child link="slider"/>
    <axis xyz="0 0.6 0.8"/>
    <limit lower="0" upper="0.5" effort="10" velocity="1"/>
  </joint>
  <joint name="shoulder" type="revolute">
    <origin xyz="0.3 0 0" rpy="0.1 -0.4 0.7"/>
    <parent link="slider"/>
    <child link="elbow"/>
    <axis xyz="1 1 0"/>
    <limit lower="-2" upper="2" effort="10" velocity="1"/>
  </joint>
  <joint name="bracket" type="fixed">
    <origin xyz="0 0.25 0" rpy="1.5707963268 0 0"/>
    <parent link="elbow"/>
    <child link="wrist"/>
  </joint>
  <joint name="twist" type="revolute">
    <origin xyz="0 0 0.15" rpy="0 0.5 0"/>
    <parent link="wrist"/>
    <child link="tool"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="10" velocity="1"/>
  </joint>
  <joint name="camera_mount" type="fixed">
    <origin xyz="0 0 0.4" rpy="0 0 0"/>
    <parent link="turret"/>
    <child link="camera"/>
  </joint>
</robot>
