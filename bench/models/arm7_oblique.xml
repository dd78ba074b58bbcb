<!-- A 7-joint test arm for the cold-start benchmark (bench/bench_eom.py): Panda-like
     proportions, every joint axis oblique (not along a body axis), every link with an offset
     centre of mass and a full inertia tensor (products of inertia non-zero), one joint with a
     non-zero reference angle. Not a real robot. -->
<mujoco model="arm7_oblique">
  <compiler angle="radian"/>
  <option timestep="0.001" integrator="RK4"/>
  <default>
    <joint damping="0.5" armature="0.01" range="-2.8 2.8"/>
    <geom type="capsule" size="0.04" contype="0" conaffinity="0" rgba="0.7 0.7 0.75 1"/>
  </default>
  <worldbody>
    <body name="base" pos="0 0 0">
      <geom type="cylinder" size="0.08 0.04"/>
      <body name="l1" pos="0 0 0.14">
        <joint name="j1" axis="0.05 -0.08 1"/>
        <inertial pos="0.003 -0.02 0.08" mass="3.2" fullinertia="0.028 0.026 0.009 0.0012 -0.0009 0.0021"/>
        <geom fromto="0 0 0 0 0 0.19"/>
        <body name="l2" pos="0 0 0.19" quat="0.9962 0.0436 0.0523 0.0541">
          <joint name="j2" axis="0.1 1 0.15"/>
          <inertial pos="-0.004 0.03 0.05" mass="2.8" fullinertia="0.022 0.006 0.021 -0.0011 0.0007 0.0018"/>
          <geom fromto="0 0 0 0 0 0.16"/>
          <body name="l3" pos="0.01 0 0.16">
            <joint name="j3" axis="-0.12 0.07 1" ref="0.35"/>
            <inertial pos="0.03 0.02 0.1" mass="2.4" fullinertia="0.019 0.017 0.006 0.0009 0.0014 -0.0008"/>
            <geom fromto="0 0 0 0.08 0 0.16"/>
            <body name="l4" pos="0.08 0 0.16" quat="0.9659 0 0.2588 0">
              <joint name="j4" axis="0.2 -1 0.1" range="-3.0 0.1"/>
              <inertial pos="-0.03 0.04 0.03" mass="2.1" fullinertia="0.012 0.011 0.008 -0.0012 0.0006 0.0010"/>
              <geom fromto="0 0 0 -0.08 0 0.13"/>
              <body name="l5" pos="-0.08 0 0.13" quat="0.9848 0.1736 0 0">
                <joint name="j5" axis="0.06 0.11 1"/>
                <inertial pos="0 0.04 0.12" mass="1.9" fullinertia="0.024 0.021 0.004 0.0003 -0.0011 0.0016"/>
                <geom fromto="0 0 0 0 0 0.26"/>
                <body name="l6" pos="0 0 0.26" quat="0.9914 0 0 0.1305">
                  <joint name="j6" axis="0.08 1 -0.17" range="-0.1 3.7"/>
                  <inertial pos="0.04 0.005 0.01" mass="1.3" fullinertia="0.004 0.006 0.005 0.0004 -0.0005 0.0003"/>
                  <geom fromto="0 0 0 0.09 0 0"/>
                  <body name="l7" pos="0.09 0 0" quat="0.7071 0.7071 0 0">
                    <joint name="j7" axis="0.13 -0.09 1"/>
                    <inertial pos="0.002 0.004 0.07" mass="0.9" fullinertia="0.0035 0.0031 0.0012 -0.0002 0.0003 0.0004"/>
                    <geom fromto="0 0 0 0 0 0.1" size="0.03"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
