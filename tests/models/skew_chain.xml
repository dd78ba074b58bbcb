<!--
  A small test chain unlike the vx300s: oblique joint axes, anchors away from the body origins,
  rotated body frames, a non-zero joint reference, two hinges on one body, a jointless body to
  lump, a slide joint at the tip (frozen by the EOM), a free body elsewhere, tilted gravity.
-->
<mujoco model="skew_chain">
  <compiler angle="radian" autolimits="true"/>
  <option gravity="0.7 -1.3 -9.6" timestep="0.002"/>
  <worldbody>
    <body name="floater" pos="2 0 0.5">
      <freejoint name="floater_free"/>
      <geom type="box" size="0.05 0.05 0.05" mass="0.3"/>
    </body>
    <body name="base" pos="0.1 -0.2 0.3" quat="0.9 0.1 0.3 -0.2">
      <geom type="sphere" size="0.05" mass="2"/>
      <body name="a" pos="0.05 0.02 0.1" quat="0.7 0.7 0 0">
        <joint name="j0" type="hinge" axis="0.3 -0.4 0.866" pos="0.01 0.02 -0.03" armature="0.02" range="-2 2"/>
        <inertial pos="0.1 0.02 -0.01" quat="0.8 0.2 -0.3 0.4" mass="1.2" diaginertia="0.02 0.015 0.01"/>
        <body name="b" pos="0.2 0 0.05" quat="0.95 0 0.3 0.1">
          <joint name="j1" type="hinge" axis="1 1 0" pos="-0.02 0 0.01" ref="0.4" armature="0.01"/>
          <inertial pos="0.12 -0.03 0.02" quat="0.6 -0.2 0.5 0.3" mass="0.8" diaginertia="0.012 0.009 0.004"/>
          <body name="b_bracket" pos="0.1 0.05 0" quat="0.5 0.5 0.5 0.5">
            <inertial pos="0.01 0 0.02" mass="0.15" diaginertia="0.001 0.0008 0.0005"/>
          </body>
          <body name="c" pos="0.25 -0.05 0.03">
            <joint name="j2" type="hinge" axis="0 0.2 1" pos="0.03 0 0" range="-1.5 2.5"/>
            <joint name="j3" type="hinge" axis="-0.5 0.1 0.2" pos="0 0.01 0.02" armature="0.005"/>
            <inertial pos="0.08 0.01 0.0" quat="0.9 0.1 0.1 0.4" mass="0.5" diaginertia="0.004 0.003 0.002"/>
            <body name="tip" pos="0.15 0 0" quat="0.98 0 0 0.2">
              <joint name="slider" type="slide" axis="0 1 0" range="-0.05 0.05"/>
              <inertial pos="0 0.02 0.01" mass="0.2" diaginertia="0.0004 0.0003 0.0002"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
