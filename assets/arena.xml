<!-- The arena shared by every world: a floor plane and four walls. The builder scales
     the floor and moves the walls to the scenario's arena size; names stay fixed. -->
<mujoco model="arena">
  <compiler angle="degree"/>
  <option timestep="0.01" integrator="implicitfast"/>
  <visual>
    <global offwidth="640" offheight="480"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.25 0.27 0.3" rgb2="0.3 0.32 0.35" width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="10 10" reflectance="0.05"/>
    <material name="wall" rgba="0.55 0.55 0.6 1"/>
    <material name="obstacle" rgba="0.45 0.35 0.3 1"/>
  </asset>
  <worldbody>
    <light name="sun" pos="0 0 20" dir="0 0 -1" directional="true"/>
    <!-- The floor only touches wheels and free bodies (bit 4); point masses float over it. -->
    <geom name="floor" type="plane" size="10 10 0.1" material="grid" contype="4" conaffinity="4" friction="1.0 0.01 0.001"/>
    <geom name="wall_north" type="box" size="10 0.1 0.5" pos="0 10.1 0.5" material="wall" contype="2" conaffinity="1"/>
    <geom name="wall_south" type="box" size="10 0.1 0.5" pos="0 -10.1 0.5" material="wall" contype="2" conaffinity="1"/>
    <geom name="wall_east" type="box" size="0.1 10.2 0.5" pos="10.1 0 0.5" material="wall" contype="2" conaffinity="1"/>
    <geom name="wall_west" type="box" size="0.1 10.2 0.5" pos="-10.1 0 0.5" material="wall" contype="2" conaffinity="1"/>
  </worldbody>
</mujoco>
