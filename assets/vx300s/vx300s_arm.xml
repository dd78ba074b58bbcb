<!--
  ViperX 300 S (vx300s) arm: kinematic tree, inertials, joint dissipation and geometry.

  Shared by every variant of the model; it holds no actuators. The variants include it:
    vx300s.xml         position servos (the task, like the real Dynamixel servos)
    vx300s_torque.xml  direct joint-torque motors (dynamics work)
    scene.xml / scene_torque.xml   either of the above on a table, with cameras and lights

  Kinematic and inertial numbers are the published Interbotix vx300s values; damping,
  frictionloss and armature start from MuJoCo Menagerie's tuning of this arm. Where the
  published tuning has frictionloss = 0 (waist, forearm_roll, wrist_angle, wrist_rotate)
  we chose plausible servo dry-friction values instead, so that every arm joint has both
  a viscous and a dry term for the friction identification to recover. These values are
  the ground truth for the project (see tests/model_table.py).

  Geometry is made of primitives sized to the link offsets (no meshes).
  Units: SI, angles in radians, quaternions w x y z.
-->
<mujoco model="vx300s_arm">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>

  <default>
    <default class="vx300s">
      <joint type="hinge" axis="0 1 0"/>
      <geom type="capsule" rgba="0.12 0.12 0.13 1" density="0" group="1" contype="1" conaffinity="1"
            friction="1 0.005 0.0001" solref="0.004 1"/>
      <!-- Joint classes: dissipation and rotor inertia per joint (our ground truth). -->
      <default class="waist">
        <joint axis="0 0 1" range="-3.14158 3.14158" damping="2.86" frictionloss="0.5" armature="0"/>
      </default>
      <default class="shoulder">
        <joint range="-1.85005 1.25664" damping="6.25" frictionloss="0.06" armature="0.004"/>
      </default>
      <default class="elbow">
        <joint range="-1.76278 1.6057" damping="8.15" frictionloss="1.74" armature="0.072"/>
      </default>
      <default class="forearm_roll">
        <joint axis="1 0 0" range="-3.14158 3.14158" damping="3.07" frictionloss="0.3" armature="0.06"/>
      </default>
      <default class="wrist_angle">
        <joint range="-1.8675 2.23402" damping="1.18" frictionloss="0.2" armature="0"/>
      </default>
      <default class="wrist_rotate">
        <joint axis="1 0 0" range="-3.14158 3.14158" damping="0.78" frictionloss="0.1" armature="0"/>
      </default>
      <default class="finger">
        <joint type="slide" axis="0 1 0" damping="10" armature="0.251" frictionloss="0"/>
        <!-- Soft, grippy pads: the gripper must hold a cup while tilting it. -->
        <geom type="box" rgba="0.25 0.25 0.27 1" friction="1.5 0.02 0.001" condim="4"
              solref="0.004 1" solimp="0.95 0.99 0.001"/>
        <default class="left_finger">
          <joint range="0.021 0.057"/>
        </default>
        <default class="right_finger">
          <joint range="-0.057 -0.021"/>
        </default>
      </default>
      <!-- Decoration only: no collisions. -->
      <default class="decor">
        <geom contype="0" conaffinity="0" group="2" rgba="0.85 0.45 0.1 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base_link" childclass="vx300s">
      <inertial pos="-0.0534774 -0.000562575 0.0205961" mass="0.969034"
                quat="-0.00292324 0.712517 0.00480387 0.701633"
                diaginertia="0.0071633 0.00602451 0.00169819"/>
      <geom name="base" type="box" pos="-0.03 0 0.02" size="0.09 0.07 0.02"/>
      <geom name="base_post" type="cylinder" pos="0 0 0.05" size="0.045 0.027"/>

      <body name="shoulder_link" pos="0 0 0.079">
        <inertial pos="0.000259233 -3.3552e-06 0.0116129" mass="0.798614"
                  quat="-0.476119 0.476083 0.52279 0.522826"
                  diaginertia="0.00120156 0.00113744 0.0009388"/>
        <joint name="waist" class="waist"/>
        <geom name="shoulder" type="cylinder" pos="0 0 0.022" size="0.05 0.022"/>

        <body name="upper_arm_link" pos="0 0 0.04805">
          <inertial pos="0.0206949 4e-10 0.226459" mass="0.792592"
                    quat="0 0.0728458 0 0.997343"
                    diaginertia="0.00911338 0.008925 0.000759317"/>
          <joint name="shoulder" class="shoulder"/>
          <geom name="upper_arm" fromto="0 0 0.03 0 0 0.3" size="0.03"/>
          <geom name="upper_arm_elbow_offset" fromto="0 0 0.3 0.05955 0 0.3" size="0.028"/>
          <geom name="shoulder_motor" class="decor" type="cylinder" fromto="0 -0.045 0 0 0.045 0" size="0.035"/>

          <body name="upper_forearm_link" pos="0.05955 0 0.3">
            <inertial pos="0.105723 0 0" mass="0.322228"
                      quat="-0.000621631 0.704724 0.0105292 0.709403"
                      diaginertia="0.00144107 0.00134228 0.000152047"/>
            <joint name="elbow" class="elbow"/>
            <geom name="upper_forearm" fromto="0.04 0 0 0.2 0 0" size="0.025"/>
            <geom name="elbow_motor" class="decor" type="cylinder" fromto="0 -0.04 0 0 0.04 0" size="0.03"/>

            <body name="lower_forearm_link" pos="0.2 0 0">
              <inertial pos="0.0513477 0.00680462 0" mass="0.414823"
                        quat="-0.702604 -0.0796724 -0.702604 0.0796724"
                        diaginertia="0.0005911 0.000546493 0.000155707"/>
              <joint name="forearm_roll" class="forearm_roll"/>
              <geom name="lower_forearm" fromto="0.01 0 0 0.07 0 0" size="0.024"/>

              <body name="wrist_link" pos="0.1 0 0">
                <inertial pos="0.046743 -7.6652e-06 0.010565" mass="0.115395"
                          quat="-0.00100191 0.544586 0.0026583 0.8387"
                          diaginertia="5.45707e-05 4.63101e-05 4.32692e-05"/>
                <joint name="wrist_angle" class="wrist_angle"/>
                <geom name="wrist" fromto="0.015 0 0 0.045 0 0" size="0.02"/>
                <geom name="wrist_motor" class="decor" type="cylinder" fromto="0 -0.03 0 0 0.03 0" size="0.022"/>

                <body name="gripper_link" pos="0.069744 0 0">
                  <inertial pos="0.0395662 -2.56311e-07 0.00400649" mass="0.251652"
                            quat="0.62033 0.619916 -0.339682 0.339869"
                            diaginertia="0.000689546 0.000650316 0.000468142"/>
                  <joint name="wrist_rotate" class="wrist_rotate"/>
                  <geom name="gripper_housing" type="box" pos="0.035 0 0.005" size="0.02 0.03 0.022"/>
                  <geom name="gripper_rail" type="box" pos="0.062 0 0.012" size="0.007 0.068 0.008"/>
                  <site name="pinch" pos="0.1 0 0" size="0.006" rgba="0.9 0.1 0.1 1" group="4"/>
                  <!-- Looks along the gripper's +x axis, image up = gripper +z. -->
                  <camera name="wrist_cam" pos="0.03 0 0.055" xyaxes="0 -1 0 0.3 0 1" fovy="75"/>

                  <body name="gripper_prop_link" pos="0.0485 0 0">
                    <inertial pos="0.002378 2.85e-08 0" mass="0.008009"
                              quat="0 0 0.897698 0.440611"
                              diaginertia="4.2979e-06 2.8868e-06 1.5314e-06"/>
                    <geom name="gripper_prop" class="decor" type="box" size="0.004 0.015 0.015"/>
                  </body>

                  <!-- The fingers move symmetrically: right = -left (equality below). -->
                  <body name="left_finger_link" pos="0.0687 0 0">
                    <inertial pos="0.017344 -0.0060692 0" mass="0.034796"
                              quat="0.449364 0.449364 -0.54596 -0.54596"
                              diaginertia="2.48003e-05 1.417e-05 1.20797e-05"/>
                    <joint name="left_finger" class="left_finger"/>
                    <geom name="left_finger_bar" class="decor" type="box" pos="0.006 0 0" size="0.006 0.004 0.012"/>
                    <geom name="left_finger_pad" class="finger" pos="0.03 -0.004 0" size="0.02 0.004 0.014"/>
                  </body>
                  <body name="right_finger_link" pos="0.0687 0 0">
                    <inertial pos="0.017344 0.0060692 0" mass="0.034796"
                              quat="0.44937 -0.44937 0.545955 -0.545955"
                              diaginertia="2.48002e-05 1.417e-05 1.20798e-05"/>
                    <joint name="right_finger" class="right_finger"/>
                    <geom name="right_finger_bar" class="decor" type="box" pos="0.006 0 0" size="0.006 0.004 0.012"/>
                    <geom name="right_finger_pad" class="finger" pos="0.03 0.004 0" size="0.02 0.004 0.014"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <equality>
    <joint name="finger_mirror" joint1="right_finger" joint2="left_finger" polycoef="0 -1 0 0 0"
           solref="0.005 1"/>
  </equality>

  <contact>
    <!-- Neighbours two links apart touch at the joints' motor housings; ignore them. -->
    <exclude body1="base_link" body2="shoulder_link"/>
    <exclude body1="base_link" body2="upper_arm_link"/>
    <exclude body1="upper_arm_link" body2="lower_forearm_link"/>
    <exclude body1="upper_forearm_link" body2="wrist_link"/>
    <exclude body1="lower_forearm_link" body2="gripper_link"/>
    <exclude body1="left_finger_link" body2="right_finger_link"/>
  </contact>
</mujoco>
