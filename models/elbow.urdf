<?xml version="1.0"?>
<!-- Yaw, shoulder pitch and elbow pitch with links along x: stretched out (elbow at 0) it cannot
     move along its own length, an exact position singularity. Used by the singularity tests. -->
<robot name="elbow">
  <link name="l0"/><link name="l1"/><link name="l2"/><link name="l3"/><link name="tip"/>
  <joint name="yaw" type="revolute"><parent link="l0"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="shoulder" type="revolute"><parent link="l1"/><child link="l2"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="elbow" type="revolute"><origin xyz="0.5 0 0"/><parent link="l2"/><child link="l3"/>
    <axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="hand" type="fixed"><origin xyz="0.4 0 0"/><parent link="l3"/><child link="tip"/></joint>
</robot>
