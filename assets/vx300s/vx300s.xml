<!--
  ViperX 300 S with position servos, the variant used by the pouring task.
  Gains kp and torque limits are the published servo values; a position actuator applies
  clamp(kp * (ctrl - q), -forcerange, forcerange), and the joint's own damping acts as kv.
-->
<mujoco model="vx300s">
  <include file="vx300s_arm.xml"/>

  <default>
    <default class="servo">
      <position inheritrange="1"/>
    </default>
  </default>

  <actuator>
    <position class="servo" name="waist" joint="waist" kp="25" forcerange="-35 35"/>
    <position class="servo" name="shoulder" joint="shoulder" kp="76" forcerange="-57 57"/>
    <position class="servo" name="elbow" joint="elbow" kp="106" forcerange="-25 25"/>
    <position class="servo" name="forearm_roll" joint="forearm_roll" kp="35" forcerange="-10 10"/>
    <position class="servo" name="wrist_angle" joint="wrist_angle" kp="8" forcerange="-35 35"/>
    <position class="servo" name="wrist_rotate" joint="wrist_rotate" kp="7" forcerange="-35 35"/>
    <position class="servo" name="gripper" joint="left_finger" kp="300" forcerange="-35 35"/>
  </actuator>

  <keyframe>
    <!-- Arm folded above the table, gripper open. ctrl holds the same pose. -->
    <key name="home" qpos="0 -0.96 1.16 0 -0.3 0 0.057 -0.057" ctrl="0 -0.96 1.16 0 -0.3 0 0.057"/>
  </keyframe>
</mujoco>
