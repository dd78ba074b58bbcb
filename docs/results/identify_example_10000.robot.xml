<mujoco model="vx300s_torque">
  <compiler angle="radian"/>

  <option timestep="0.001" impratio="10" integrator="RK4" cone="elliptic">
    <flag contact="disable"/>
  </option>

  <default>
    <default class="vx300s">
      <joint axis="0 1 0"/>
      <geom type="capsule" group="1" solref="0.004" rgba="0.12 0.12 0.13 1" density="0"/>
      <default class="waist">
        <joint range="-3.14158 3.14158" damping="2.86" frictionloss="0.5" axis="0 0 1"/>
      </default>
      <default class="shoulder">
        <joint range="-1.85005 1.25664" armature="0.004" damping="6.25" frictionloss="0.06"/>
      </default>
      <default class="elbow">
        <joint range="-1.76278 1.6057" armature="0.072" damping="8.15" frictionloss="1.74"/>
      </default>
      <default class="forearm_roll">
        <joint range="-3.14158 3.14158" armature="0.06" damping="3.07" frictionloss="0.3" axis="1 0 0"/>
      </default>
      <default class="wrist_angle">
        <joint range="-1.8675 2.23402" damping="1.18" frictionloss="0.2"/>
      </default>
      <default class="wrist_rotate">
        <joint range="-3.14158 3.14158" damping="0.78" frictionloss="0.1" axis="1 0 0"/>
      </default>
      <default class="finger">
        <joint type="slide" armature="0.251" damping="10"/>
        <geom type="box" condim="4" friction="1.5 0.02 0.001" solimp="0.95 0.99" rgba="0.25 0.25 0.27 1"/>
        <default class="left_finger">
          <joint range="0.021 0.057"/>
        </default>
        <default class="right_finger">
          <joint range="-0.057 -0.021"/>
        </default>
      </default>
      <default class="decor">
        <geom contype="0" conaffinity="0" group="2" rgba="0.85 0.45 0.1 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base_link" childclass="vx300s">
      <inertial pos="-0.0534774 -0.000562575 0.0205961" quat="-0.00292324 0.712517 0.00480387 0.701633" mass="0.969034" diaginertia="0.0071633 0.00602451 0.00169819"/>
      <geom name="base" size="0.09 0.07 0.02" pos="-0.03 0 0.02" type="box"/>
      <geom name="base_post" size="0.045 0.027" pos="0 0 0.05" type="cylinder"/>
      <body name="shoulder_link" pos="0 0 0.079">
        <inertial pos="-0.00246279 -0.00406743 0.0172858" quat="-0.476119 0.476083 0.52279 0.522826" mass="0.914967" diaginertia="0.00137662 0.00130316 0.00107558"/>
        <joint name="waist" class="waist" damping="2.76187" frictionloss="0.51804"/>
        <geom name="shoulder" size="0.05 0.022" pos="0 0 0.022" type="cylinder"/>
        <body name="upper_arm_link" pos="0 0 0.04805">
          <inertial pos="0.0114952 0.00339659 0.220034" quat="0 0.0728458 0 0.997343" mass="0.875364" diaginertia="0.0100651 0.00985705 0.000838614"/>
          <joint name="shoulder" class="shoulder" damping="7.26403" frictionloss="0.0531283"/>
          <geom name="upper_arm" size="0.03 0.135" pos="0 0 0.165" quat="0 1 0 0"/>
          <geom name="upper_arm_elbow_offset" size="0.028 0.029775" pos="0.029775 0 0.3" quat="0.707107 0 -0.707107 0"/>
          <geom name="shoulder_motor" class="decor" size="0.035 0.045" quat="0.707107 0.707107 0 0" type="cylinder"/>
          <body name="upper_forearm_link" pos="0.05955 0 0.3">
            <inertial pos="0.115562 0.00172789 0.00355072" quat="-0.000621631 0.704724 0.0105292 0.709403" mass="0.294559" diaginertia="0.00131733 0.00122702 0.000138991"/>
            <joint name="elbow" class="elbow" damping="8.81472" frictionloss="1.73844"/>
            <geom name="upper_forearm" size="0.025 0.08" pos="0.12 0 0" quat="0.707107 0 -0.707107 0"/>
            <geom name="elbow_motor" class="decor" size="0.03 0.04" quat="0.707107 0.707107 0 0" type="cylinder"/>
            <body name="lower_forearm_link" pos="0.2 0 0">
              <inertial pos="0.0602266 0.00329176 -0.00363852" quat="-0.702604 -0.0796724 -0.702604 0.0796724" mass="0.458129" diaginertia="0.000652809 0.000603545 0.000171962"/>
              <joint name="forearm_roll" class="forearm_roll" damping="2.43311" frictionloss="0.289424"/>
              <geom name="lower_forearm" size="0.024 0.03" pos="0.04 0 0" quat="0.707107 0 -0.707107 0"/>
              <body name="wrist_link" pos="0.1 0 0">
                <inertial pos="0.0501228 -0.00285961 0.00975853" quat="-0.00100191 0.544586 0.0026583 0.8387" mass="0.108644" diaginertia="5.13782e-05 4.36008e-05 4.07378e-05"/>
                <joint name="wrist_angle" class="wrist_angle" damping="0.902464" frictionloss="0.202882"/>
                <geom name="wrist" size="0.02 0.015" pos="0.03 0 0" quat="0.707107 0 -0.707107 0"/>
                <geom name="wrist_motor" class="decor" size="0.022 0.03" quat="0.707107 0.707107 0 0" type="cylinder"/>
                <body name="gripper_link" pos="0.069744 0 0">
                  <inertial pos="0.034425 0.00275466 0.000117367" quat="0.62033 0.619916 -0.339682 0.339869" mass="0.231913" diaginertia="0.000635459 0.000599307 0.000431422"/>
                  <joint name="wrist_rotate" class="wrist_rotate" damping="0.557306" frictionloss="0.120798"/>
                  <geom name="gripper_housing" size="0.02 0.03 0.022" pos="0.035 0 0.005" type="box"/>
                  <geom name="gripper_rail" size="0.007 0.068 0.008" pos="0.062 0 0.012" type="box"/>
                  <site name="pinch" size="0.006" pos="0.1 0 0" group="4" rgba="0.9 0.1 0.1 1"/>
                  <camera name="wrist_cam" quat="0.567307 0.422094 -0.422094 -0.567307" pos="0.03 0 0.055" fovy="75"/>
                  <body name="gripper_prop_link" pos="0.0485 0 0">
                    <inertial pos="-0.00223498 -0.00909449 0.00270042" quat="0 0 0.897698 0.440611" mass="0.00687436" diaginertia="3.68902e-06 2.47783e-06 1.31445e-06"/>
                    <geom name="gripper_prop" class="decor" size="0.004 0.015 0.015" type="box"/>
                  </body>
                  <body name="left_finger_link" pos="0.0687 0 0">
                    <inertial pos="0.0239875 -0.00925875 -0.00645307" quat="0.449364 0.449364 -0.54596 -0.54596" mass="0.0339491" diaginertia="2.41967e-05 1.38251e-05 1.17857e-05"/>
                    <geom name="left_finger_bar" class="decor" size="0.006 0.004 0.012" pos="0.006 0 0" type="box"/>
                    <geom name="left_finger_pad" class="finger" size="0.02 0.004 0.014" pos="0.03 -0.004 0"/>
                  </body>
                  <body name="right_finger_link" pos="0.0687 0 0">
                    <inertial pos="0.0241796 0.015547 0.00169016" quat="0.44937 -0.44937 0.545955 -0.545955" mass="0.0321633" diaginertia="2.29238e-05 1.30979e-05 1.11658e-05"/>
                    <geom name="right_finger_bar" class="decor" size="0.006 0.004 0.012" pos="0.006 0 0" type="box"/>
                    <geom name="right_finger_pad" class="finger" size="0.02 0.004 0.014" pos="0.03 0.004 0"/>
                  </body>
                  <body name="payload" pos="0.1 0 0">
                    <inertial pos="0 0 0" mass="0.108771" diaginertia="2.71928e-05 2.71928e-05 2.71928e-05"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <exclude body1="base_link" body2="shoulder_link"/>
    <exclude body1="base_link" body2="upper_arm_link"/>
    <exclude body1="upper_arm_link" body2="lower_forearm_link"/>
    <exclude body1="upper_forearm_link" body2="wrist_link"/>
    <exclude body1="lower_forearm_link" body2="gripper_link"/>
    <exclude body1="left_finger_link" body2="right_finger_link"/>
  </contact>

  <actuator>
    <general name="waist" joint="waist" ctrlrange="-35 35"/>
    <general name="shoulder" joint="shoulder" ctrlrange="-57 57"/>
    <general name="elbow" joint="elbow" ctrlrange="-25 25"/>
    <general name="forearm_roll" joint="forearm_roll" ctrlrange="-10 10"/>
    <general name="wrist_angle" joint="wrist_angle" ctrlrange="-35 35"/>
    <general name="wrist_rotate" joint="wrist_rotate" ctrlrange="-35 35"/>
  </actuator>
</mujoco>
