<!-- A scripted intruder: a planar point mass like the defenders (sphere r = 0.25 m, 1 kg, two
     slide joints, force actuators with linear damping so the speed saturates at gear / damping),
     in red. Attached as intruder_<j>; its geom intruder_<j>/shell is a KIND_INTRUDER geom.
     Contact bits as a robot's (1, and 2 for walls): defenders touch it, walls stop it. The env
     sets gear and damping from its config (intruder_force, intruder_speed) after compiling. -->
<mujoco model="intruder">
  <default>
    <default class="intruder">
      <joint type="slide" damping="4" limited="false"/>
      <geom contype="1" conaffinity="3" condim="3" friction="0.5 0.005 0.0001"/>
    </default>
  </default>
  <worldbody>
    <body name="body" pos="0 0 0.25" childclass="intruder">
      <joint name="slide_x" axis="1 0 0"/>
      <joint name="slide_y" axis="0 1 0"/>
      <geom name="shell" type="sphere" size="0.25" mass="1.0" rgba="0.9 0.25 0.2 1"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="drive_x" joint="slide_x" gear="6" ctrllimited="true" ctrlrange="-1 1"/>
    <motor name="drive_y" joint="slide_y" gear="6" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
