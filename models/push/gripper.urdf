<?xml version="1.0"?>
<!--
  The push-v1 gripper as a URDF: a Cartesian gantry (prismatic x, y, z) carrying a parallel-jaw
  hand whose two fingers are driven together. It describes the same mechanism as the `gripper`
  subtree of scene.xml; crates/task/tests/urdf.rs checks that joint names, types, axes and limits
  agree. Joint origins are the MJCF's zero positions (qpos = joint `ref`), lengths in metres.
  Effort limits are the MJCF actuators' force ranges; velocity limits are nominal.
-->
<robot name="push_gripper">
  <link name="world"/>
  <link name="gantry_x">
    <inertial><mass value="0.0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
  </link>
  <link name="gantry_y">
    <inertial><mass value="0.0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
  </link>
  <link name="gripper">
    <inertial>
      <origin xyz="0 0 0.06"/>
      <mass value="0.4"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/>
    </inertial>
    <collision name="palm">
      <origin xyz="0 0 0.045"/>
      <geometry><box size="0.04 0.04 0.02"/></geometry>
    </collision>
  </link>
  <link name="finger_left">
    <inertial><mass value="0.05"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
    <collision><geometry><box size="0.02 0.01 0.05"/></geometry></collision>
  </link>
  <link name="finger_right">
    <inertial><mass value="0.05"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
    <collision><geometry><box size="0.02 0.01 0.05"/></geometry></collision>
  </link>

  <joint name="x" type="prismatic">
    <parent link="world"/><child link="gantry_x"/>
    <origin xyz="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-0.30" upper="0.30" effort="150" velocity="1.0"/>
  </joint>
  <joint name="y" type="prismatic">
    <parent link="gantry_x"/><child link="gantry_y"/>
    <origin xyz="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-0.30" upper="0.30" effort="150" velocity="1.0"/>
  </joint>
  <joint name="z" type="prismatic">
    <parent link="gantry_y"/><child link="gripper"/>
    <origin xyz="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="0.005" upper="0.20" effort="150" velocity="1.0"/>
  </joint>
  <joint name="finger_left" type="prismatic">
    <parent link="gripper"/><child link="finger_left"/>
    <origin xyz="0 0.007 0.005"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="0.03" effort="20" velocity="0.2"/>
  </joint>
  <joint name="finger_right" type="prismatic">
    <parent link="gripper"/><child link="finger_right"/>
    <origin xyz="0 -0.007 0.005"/><axis xyz="0 -1 0"/>
    <limit lower="0" upper="0.03" effort="20" velocity="0.2"/>
    <mimic joint="finger_left" multiplier="1" offset="0"/>
  </joint>
</robot>
