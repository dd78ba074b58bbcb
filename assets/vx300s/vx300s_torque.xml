<!--
  ViperX 300 S with direct joint-torque motors (same limits as the servos), for dynamics
  work: identification, forward-dynamics comparison, computed-torque control.
  ctrl is the joint torque in N·m (the gripper's in N), clamped to the servo limits.
-->
<mujoco model="vx300s_torque">
  <include file="vx300s_arm.xml"/>

  <actuator>
    <motor name="waist" joint="waist" ctrlrange="-35 35"/>
    <motor name="shoulder" joint="shoulder" ctrlrange="-57 57"/>
    <motor name="elbow" joint="elbow" ctrlrange="-25 25"/>
    <motor name="forearm_roll" joint="forearm_roll" ctrlrange="-10 10"/>
    <motor name="wrist_angle" joint="wrist_angle" ctrlrange="-35 35"/>
    <motor name="wrist_rotate" joint="wrist_rotate" ctrlrange="-35 35"/>
    <motor name="gripper" joint="left_finger" ctrlrange="-35 35"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 -0.96 1.16 0 -0.3 0 0.057 -0.057"/>
  </keyframe>
</mujoco>
