<!-- A planar point-mass robot: two slide joints, a sphere, velocity-tracking actuators.
     It has no z freedom, so it never touches the floor: contacts are only with other
     robots (contype bit 1) and with walls and obstacles (contype bit 2). -->
<mujoco model="point_mass">
  <default>
    <default class="point_mass">
      <joint type="slide" damping="0.5" limited="false"/>
      <geom contype="1" conaffinity="3" condim="3" friction="0.5 0.005 0.0001"/>
    </default>
  </default>
  <worldbody>
    <body name="body" pos="0 0 0.25" childclass="point_mass">
      <joint name="slide_x" axis="1 0 0"/>
      <joint name="slide_y" axis="0 1 0"/>
      <geom name="shell" type="sphere" size="0.25" mass="1.0" rgba="0.2 0.5 0.9 1"/>
      <site name="centre" pos="0 0 0" size="0.05"/>
      <site name="heading" pos="0.2 0 0" size="0.03"/>
    </body>
  </worldbody>
  <actuator>
    <!-- ctrl is the commanded velocity (m/s); force = kv * (ctrl - qvel). -->
    <velocity name="drive_x" joint="slide_x" kv="15" ctrlrange="-2 2" forcerange="-40 40"/>
    <velocity name="drive_y" joint="slide_y" kv="15" ctrlrange="-2 2" forcerange="-40 40"/>
  </actuator>
  <sensor>
    <framepos name="position" objtype="site" objname="centre"/>
    <framelinvel name="velocity" objtype="site" objname="centre"/>
  </sensor>
</mujoco>
