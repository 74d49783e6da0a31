<!--
  push-v1 scene (definition: docs/push-v1.md, section "Scene"; the choices this file fixes are in
  its section "Choices this implementation fixes").
  Element names are part of the contract: tools and tests find parts by them.
  World frame: z up, table top at z = 0. Units: m, kg, s, N.
-->
<mujoco model="push-v1">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>
  <visual>
    <global offwidth="640" offheight="480"/>
    <!-- Cheap software rendering for evaluation videos: no multisampling, no shadows. -->
    <quality offsamples="0"/>
  </visual>

  <default>
    <geom solref="0.01 1" solimp="0.95 0.99 0.001"/>
    <default class="finger">
      <geom type="box" size="0.010 0.005 0.025" friction="0.3 0.005 0.0001" rgba="0.2 0.2 0.25 1"/>
    </default>
  </default>

  <worldbody>
    <light name="top" pos="0 0 1.5" dir="0 0 -1" directional="true" castshadow="false"/>
    <!-- Static table: top face at z = 0, 0.8 x 0.8, centred at the origin. -->
    <geom name="table" type="box" pos="0 0 -0.05" size="0.4 0.4 0.05" friction="1 0.005 0.0001"
          rgba="0.75 0.7 0.6 1"/>
    <!-- Fixed camera 0.6 m above the table centre, looking straight down (-z of its frame). -->
    <camera name="overhead" pos="0 0 0.6" xyaxes="1 0 0 0 1 0" fovy="60"/>

    <!-- Goal marker: a site on a mocap body so a reset can move it without touching the model. -->
    <body name="goal_marker" mocap="true" pos="0 0 0">
      <site name="goal" type="cylinder" size="0.03 0.0005" rgba="0.1 0.8 0.1 0.4"/>
    </body>

    <!-- The block: 5 cm cube, 0.2 kg, free joint. -->
    <body name="object" pos="0 0 0.025">
      <freejoint name="object_free"/>
      <geom name="object_geom" type="box" size="0.025 0.025 0.025" mass="0.2" friction="1 0.005 0.0001"
            rgba="0.8 0.3 0.2 1"/>
    </body>

    <!--
      Cartesian gantry gripper. Three slide joints x, y, z on one body; `ref` equals the body
      position, so each joint's qpos is the world coordinate of grip_center (the fingertip
      centre). gravcomp cancels gravity on the gantry so the z actuator holds height exactly.
      Moving mass 0.4 + 2 x 0.05 = 0.5 kg per axis; kp = 5000, kv = 100: critically damped,
      omega0 = 100 rad/s.
    -->
    <body name="gripper" pos="0 -0.15 0.025" gravcomp="1">
      <joint name="x" type="slide" axis="1 0 0" ref="0" range="-0.30 0.30" damping="0"/>
      <joint name="y" type="slide" axis="0 1 0" ref="-0.15" range="-0.30 0.30" damping="0"/>
      <joint name="z" type="slide" axis="0 0 1" ref="0.025" range="0.005 0.20" damping="0"/>
      <inertial pos="0 0 0.06" mass="0.4" diaginertia="0.001 0.001 0.001"/>
      <site name="grip_center" pos="0 0 0" size="0.004" rgba="1 1 0 1"/>
      <geom name="palm" type="box" pos="0 0 0.045" size="0.02 0.02 0.01" rgba="0.3 0.3 0.35 1"/>
      <!-- Fingers span z - 0.020 ... z + 0.030 around grip_center; closed gap 4 mm. -->
      <body name="finger_left" pos="0 0.007 0.005" gravcomp="1">
        <joint name="finger_left" type="slide" axis="0 1 0" range="0 0.03"/>
        <inertial pos="0 0 0" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/>
        <geom name="finger_left" class="finger"/>
      </body>
      <body name="finger_right" pos="0 -0.007 0.005" gravcomp="1">
        <joint name="finger_right" type="slide" axis="0 -1 0" range="0 0.03"/>
        <inertial pos="0 0 0" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/>
        <geom name="finger_right" class="finger"/>
      </body>
    </body>
  </worldbody>

  <contact>
    <!-- The object-table friction is exactly this pair's; friction_scale scales it. -->
    <pair name="object_table" geom1="object_geom" geom2="table" condim="3" friction="1 1 0.005 0.0001 0.0001"/>
    <!-- Without this, MuJoCo would also make a dynamic object-table contact (friction = max of geoms). -->
    <exclude body1="world" body2="object"/>
    <exclude body1="gripper" body2="finger_left"/>
    <exclude body1="gripper" body2="finger_right"/>
    <exclude body1="finger_left" body2="finger_right"/>
  </contact>

  <equality>
    <!-- One actuator drives both fingers: the right finger mirrors the left. -->
    <joint name="fingers_coupled" joint1="finger_right" joint2="finger_left" polycoef="0 1 0 0 0"/>
  </equality>

  <actuator>
    <position name="x" joint="x" kp="5000" kv="100" forcerange="-150 150" ctrlrange="-0.30 0.30"/>
    <position name="y" joint="y" kp="5000" kv="100" forcerange="-150 150" ctrlrange="-0.30 0.30"/>
    <position name="z" joint="z" kp="5000" kv="100" forcerange="-150 150" ctrlrange="0.005 0.20"/>
    <position name="fingers" joint="finger_left" kp="200" kv="4" forcerange="-20 20" ctrlrange="0 0.03"/>
  </actuator>

</mujoco>
