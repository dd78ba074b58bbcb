<!-- Refused with every hinge selected: a slide joint between two hinges. -->
<mujoco model="bad_slide">
  <worldbody>
    <body name="a">
      <joint name="h0" type="hinge" axis="0 0 1"/>
      <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.02"/>
      <body name="b" pos="0.2 0 0">
        <joint name="rail" type="slide" axis="1 0 0"/>
        <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.02"/>
        <body name="c" pos="0.2 0 0">
          <joint name="h1" type="hinge" axis="0 1 0"/>
          <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.02"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
