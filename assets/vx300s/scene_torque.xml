<!-- The torque-driven arm on its table (computed-torque control, dynamics trials). -->
<mujoco model="vx300s_scene_torque">
  <include file="vx300s_torque.xml"/>
  <include file="scene_world.xml"/>
</mujoco>
