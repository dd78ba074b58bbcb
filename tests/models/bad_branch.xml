<!-- Refused with every hinge selected: two hinges on sibling branches. -->
<mujoco model="bad_branch">
  <worldbody>
    <body name="trunk">
      <joint name="h0" type="hinge" axis="0 0 1"/>
      <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.02"/>
      <body name="left" pos="0.2 0.1 0">
        <joint name="left_h" type="hinge" axis="0 1 0"/>
        <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.02"/>
      </body>
      <body name="right" pos="0.2 -0.1 0">
        <joint name="right_h" type="hinge" axis="0 1 0"/>
        <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.02"/>
      </body>
    </body>
  </worldbody>
</mujoco>
