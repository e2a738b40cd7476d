<mujoco model="pioneer3dx">
  <!--
    Adept MobileRobots Pioneer 3-DX: a differential-drive base with two driven wheels and a rear
    caster. Units: metres, kilograms, seconds, radians. Robot frame: origin on the ground under the
    midpoint of the wheel axle, x forward, y left, z up. See README.md for every parameter's source.
    Collision bits: bit 0 (1) ground, bit 1 (2) obstacles. Robot geoms have contype 0 and only
    conaffinity bits, so they never collide with one another.
  -->
  <compiler angle="radian" meshdir="assets" autolimits="true"/>

  <default>
    <default class="pioneer3dx">
      <joint armature="0.01"/>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" density="0"/>
      </default>
      <default class="collision">
        <geom group="3" contype="0"/>
        <default class="wheel">
          <!-- drive wheels touch the ground only; a sphere touches it in one point, at the track.
               condim 3: sliding friction 1. Torsional (condim 4) and rolling (condim 6) friction
               are not used: the tyre scrub is the tendon tyre_scrub below, the rolling resistance
               the hinge frictionloss. priority 1: this geom's condim and friction win the contact
               (otherwise MuJoCo takes the larger of each with the floor's) -->
          <geom type="sphere" size="0.0975" conaffinity="1" condim="3" priority="1" friction="1 0 0"/>
        </default>
        <default class="caster">
          <!-- a swivel caster that rolls: a frictionless sphere (condim 1). Its rolling resistance
               (0.015 x 20.8 N) is in the wheel hinges' frictionloss and the tendon tyre_scrub
               below, its swivel and scrub resistance in the tendon. As sliding friction of the
               sphere it set the chassis pitching above 0.35 m/s (see README) -->
          <geom type="sphere" size="0.0375" conaffinity="1" condim="1" priority="1" friction="0 0 0"/>
        </default>
        <default class="body">
          <!-- the body hits shelves and walls, not the ground -->
          <geom type="mesh" conaffinity="2"/>
        </default>
      </default>
      <default class="drive_wheel">
        <!-- rolling resistance as Coulomb friction at the wheel hinge: c_rr 0.015 x 33.7 N
             (the wheel's static load) x 0.0975 m = 0.0493 N m, plus half the caster's,
             0.015 x 20.8 N x 0.0975 m / 2 = 0.0152 N m: 0.0645 N m (see README) -->
        <joint type="hinge" axis="0 1 0" frictionloss="0.0645"/>
      </default>
      <default class="drive">
        <velocity kv="10" ctrlrange="-12.3 12.3" forcerange="-2 2"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="body_red" rgba="0.72 0.08 0.06 1"/>
    <material name="tyre_black" rgba="0.06 0.06 0.06 1"/>
    <material name="hub_grey" rgba="0.7 0.7 0.7 1"/>
    <mesh name="chassis" file="chassis.stl" inertia="exact"/>
  </asset>

  <worldbody>
    <body name="chassis" childclass="pioneer3dx">
      <freejoint/>
      <geom name="chassis_visual" class="visual" type="mesh" mesh="chassis" material="body_red"/>
      <geom name="chassis_collision" class="body" mesh="chassis" mass="7.8"/>
      <!-- nose marker: shows the heading from above -->
      <geom name="nose_visual" class="visual" type="box" size="0.03 0.06 0.002" pos="0.12 0 0.238"
        material="tyre_black"/>
      <body name="left_wheel" pos="0 0.165 0.0975">
        <!-- a solid 0.5 kg cylinder, radius 0.0975 m, width 0.047 m -->
        <inertial pos="0 0 0" mass="0.5" diaginertia="0.00128 0.002377 0.00128"/>
        <joint name="left_wheel" class="drive_wheel"/>
        <geom name="left_wheel_visual" class="visual" type="cylinder" size="0.0975 0.0235"
          zaxis="0 1 0" material="tyre_black"/>
        <geom name="left_hub_visual" class="visual" type="cylinder" size="0.05 0.024" zaxis="0 1 0"
          material="hub_grey"/>
        <geom name="left_wheel_collision" class="wheel"/>
      </body>
      <body name="right_wheel" pos="0 -0.165 0.0975">
        <!-- a solid 0.5 kg cylinder, radius 0.0975 m, width 0.047 m -->
        <inertial pos="0 0 0" mass="0.5" diaginertia="0.00128 0.002377 0.00128"/>
        <joint name="right_wheel" class="drive_wheel"/>
        <geom name="right_wheel_visual" class="visual" type="cylinder" size="0.0975 0.0235"
          zaxis="0 1 0" material="tyre_black"/>
        <geom name="right_hub_visual" class="visual" type="cylinder" size="0.05 0.024" zaxis="0 1 0"
          material="hub_grey"/>
        <geom name="right_wheel_collision" class="wheel"/>
      </body>
      <body name="caster" pos="-0.2 0 0.0375">
        <geom name="caster_visual" class="visual" type="sphere" size="0.0375" material="tyre_black"/>
        <geom name="caster_collision" class="caster" mass="0.2"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <velocity name="left_wheel_vel" class="drive" joint="left_wheel"/>
    <velocity name="right_wheel_vel" class="drive" joint="right_wheel"/>
  </actuator>

  <tendon>
    <!-- Tyre scrub: the moment that resists the robot yawing, Coulomb friction of
         0.01 m x 33.7 N x 2 (each tyre's torsional friction times its load) + 0.005 m x 20.8 N
         (the caster's) = 0.778 N m, plus the part of the caster's rolling resistance that the
         hinges do not carry in a turn: 0.015 x 20.8 N x (0.20 - 0.165) m = 0.011 N m, 0.789 N m.
         The wheels roll without slip, so the yaw rate is r (w_R - w_L) / track =
         0.0975 / 0.33 (w_R - w_L): this tendon's length is the yaw angle, and its frictionloss
         loads the wheels with +-0.2955 x 0.789 = 0.233 N m whenever the robot turns, as the
         scrub does. Condim-4 contacts would do the same at the contact patches but, at 1 rad/s
         and more, chatter from step to step (see README). -->
    <fixed name="tyre_scrub" frictionloss="0.789">
      <joint joint="left_wheel" coef="-0.29545454545454547"/>
      <joint joint="right_wheel" coef="0.29545454545454547"/>
    </fixed>
  </tendon>

  <sensor>
    <!-- the wheel torques and speeds, side by side in sensordata: what the drive-train energy
         model reads after every physics step (one copy instead of two) -->
    <actuatorfrc name="left_wheel_torque" actuator="left_wheel_vel"/>
    <actuatorfrc name="right_wheel_torque" actuator="right_wheel_vel"/>
    <actuatorvel name="left_wheel_speed" actuator="left_wheel_vel"/>
    <actuatorvel name="right_wheel_speed" actuator="right_wheel_vel"/>
  </sensor>
</mujoco>
