<!--
  The arm's surroundings: a table whose top is the arm's base plane (z = 0), a floor,
  lights, and a fixed overview camera. Included by scene.xml and scene_torque.xml.
-->
<mujoco model="vx300s_world">
  <visual>
    <headlight diffuse="0.5 0.5 0.5" ambient="0.25 0.25 0.25" specular="0 0 0"/>
    <global azimuth="140" elevation="-25" offwidth="1280" offheight="960"/>
    <quality shadowsize="4096"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.55 0.65 0.8" rgb2="0.1 0.12 0.18" width="512" height="512"/>
    <texture name="floor" type="2d" builtin="checker" rgb1="0.32 0.34 0.36" rgb2="0.24 0.26 0.28"
             width="300" height="300" mark="edge" markrgb="0.4 0.4 0.4"/>
    <material name="floor" texture="floor" texrepeat="8 8" reflectance="0.05"/>
    <!-- A plain colour, not a flat texture: texture sampling was a third of an 84x84
         observation render on llvmpipe. The rgba is the old texture x material product
         (0.62 0.48 0.33 squared), so the table looks the same. -->
    <material name="table" rgba="0.3844 0.2304 0.1089 1" specular="0.1"/>
  </asset>

  <worldbody>
    <light name="key" pos="0.6 -0.6 1.8" dir="-0.3 0.3 -1" diffuse="0.7 0.7 0.7" castshadow="true"/>
    <light name="fill" pos="-0.8 0.8 1.5" dir="0.5 -0.5 -1" diffuse="0.3 0.3 0.3" castshadow="false"/>
    <geom name="floor" type="plane" pos="0 0 -0.75" size="3 3 0.5" material="floor"/>
    <body name="table">
      <geom name="table_top" type="box" pos="0.3 0 -0.02" size="0.55 0.6 0.02" material="table"
            friction="0.8 0.005 0.0001"/>
      <geom name="table_leg_1" type="box" pos="-0.2 -0.55 -0.385" size="0.025 0.025 0.345" material="table" contype="0" conaffinity="0"/>
      <geom name="table_leg_2" type="box" pos="-0.2 0.55 -0.385" size="0.025 0.025 0.345" material="table" contype="0" conaffinity="0"/>
      <geom name="table_leg_3" type="box" pos="0.8 -0.55 -0.385" size="0.025 0.025 0.345" material="table" contype="0" conaffinity="0"/>
      <geom name="table_leg_4" type="box" pos="0.8 0.55 -0.385" size="0.025 0.025 0.345" material="table" contype="0" conaffinity="0"/>
    </body>
    <!-- Overview: from the front right, looking at the middle of the workspace. -->
    <camera name="overview" pos="0.95 -0.75 0.6" xyaxes="0.7311 0.6823 0 -0.2989 0.3203 0.8989" fovy="50"/>
  </worldbody>
</mujoco>
