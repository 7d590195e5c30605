<!-- A wheeled differential-drive robot: a box chassis on a free joint, two hinged
     wheels driven by motors with friction on the floor, and a passive ball caster.
     Motion comes only from wheel torque on the floor contact.
     No joint on "body" here: dm_control only allows a free joint at the top level, so the
     world builder adds it to the attachment frame (`robot_<i>/`, joint `robot_<i>/`). -->
<mujoco model="diff_drive">
  <default>
    <default class="diff_drive">
      <geom contype="1" conaffinity="3" condim="3"/>
      <default class="wheel">
        <joint type="hinge" axis="0 1 0" damping="0.06"/>
        <!-- Wheels touch the floor (bit 4) with high sliding friction. -->
        <geom type="cylinder" size="0.08 0.025" euler="90 0 0" mass="0.2" contype="4" conaffinity="4"
              friction="1.2 0.01 0.001" condim="3" rgba="0.1 0.1 0.1 1"/>
      </default>
    </default>
  </default>
  <worldbody>
    <body name="body" pos="0 0 0.1" childclass="diff_drive">
      <geom name="chassis" type="box" size="0.22 0.16 0.05" pos="0 0 0.03" mass="4.0" rgba="0.9 0.5 0.2 1"/>
      <site name="centre" pos="0 0 0" size="0.04"/>
      <site name="heading" pos="0.2 0 0.06" size="0.03"/>
      <!-- The gripper pad at the front: a contact with a resource is what allows a grip. -->
      <geom name="gripper" type="box" size="0.03 0.12 0.04" pos="0.25 0 0.03" mass="0.1" rgba="0.3 0.3 0.3 1"/>
      <site name="grip" pos="0.3 0 0.03" size="0.03"/>
      <body name="wheel_left" pos="0 0.19 -0.02">
        <joint name="wheel_left" class="wheel"/>
        <geom name="wheel_left" class="wheel"/>
      </body>
      <body name="wheel_right" pos="0 -0.19 -0.02">
        <joint name="wheel_right" class="wheel"/>
        <geom name="wheel_right" class="wheel"/>
      </body>
      <!-- Frictionless ball casters at the back and the front keep the chassis level
           (with only one, wheel torque pitches the chassis into a wheelie). -->
      <geom name="caster" type="sphere" size="0.04" pos="-0.17 0 -0.055" mass="0.05" contype="4" conaffinity="4"
            friction="0.0 0.0 0.0" condim="1" priority="1" rgba="0.5 0.5 0.5 1"/>
      <geom name="caster_front" type="sphere" size="0.04" pos="0.17 0 -0.055" mass="0.05" contype="4" conaffinity="4"
            friction="0.0 0.0 0.0" condim="1" priority="1" rgba="0.5 0.5 0.5 1"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="wheel_left" joint="wheel_left" gear="1" ctrlrange="-1.2 1.2"/>
    <motor name="wheel_right" joint="wheel_right" gear="1" ctrlrange="-1.2 1.2"/>
  </actuator>
  <sensor>
    <framepos name="position" objtype="site" objname="centre"/>
    <framelinvel name="velocity" objtype="site" objname="centre"/>
    <framexaxis name="heading" objtype="site" objname="centre"/>
    <jointvel name="wheel_left_speed" joint="wheel_left"/>
    <jointvel name="wheel_right_speed" joint="wheel_right"/>
  </sensor>
</mujoco>
