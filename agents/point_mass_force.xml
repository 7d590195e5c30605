<!-- A planar point-mass robot driven by force (motor) actuators, for continuous-force worlds.
     Same body as point_mass.xml (sphere r = 0.25 m, 1 kg, two slide joints, no z freedom, so
     it never touches the floor: contacts only with robots, bit 1, and walls/obstacles, bit 2).
     ctrl in [-1, 1] is a force command: force = gear * ctrl (N). Linear joint damping makes the
     speed saturate at gear / damping under full force (time constant mass / damping).
     The env sets gear and damping from its config (max_force, max_speed) after compiling;
     the values here are the defaults (10 N, 4 N s/m: 2.5 m/s, 0.25 s). -->
<mujoco model="point_mass_force">
  <default>
    <default class="point_mass_force">
      <joint type="slide" damping="4" limited="false"/>
      <geom contype="1" conaffinity="3" condim="3" friction="0.5 0.005 0.0001"/>
    </default>
  </default>
  <worldbody>
    <body name="body" pos="0 0 0.25" childclass="point_mass_force">
      <joint name="slide_x" axis="1 0 0"/>
      <joint name="slide_y" axis="0 1 0"/>
      <geom name="shell" type="sphere" size="0.25" mass="1.0" rgba="0.2 0.5 0.9 1"/>
      <site name="centre" pos="0 0 0" size="0.05"/>
      <site name="heading" pos="0.2 0 0" size="0.03"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="drive_x" joint="slide_x" gear="10" ctrllimited="true" ctrlrange="-1 1"/>
    <motor name="drive_y" joint="slide_y" gear="10" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
  <sensor>
    <framepos name="position" objtype="site" objname="centre"/>
    <framelinvel name="velocity" objtype="site" objname="centre"/>
  </sensor>
</mujoco>
