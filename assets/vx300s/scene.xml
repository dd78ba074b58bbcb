<!-- The servo-driven arm on its table: the model the pouring task builds on. -->
<mujoco model="vx300s_scene">
  <include file="vx300s.xml"/>
  <include file="scene_world.xml"/>
</mujoco>
