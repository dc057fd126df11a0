<!--
  uavjax quadrotor: an X-configuration camera drone of the 0.5 kg class (Parrot Bebop 2 size,
  the class of vehicle the tracking method was flown on indoors).

  Frames: world x forward (towards the target plane), y left, z up. Body frame the same at zero
  attitude. Rotors are numbered 1 front-left, 2 front-right, 3 back-right, 4 back-left.

  Physical parameters and where they come from:
  - mass 0.50 kg: Bebop 2 take-off mass is 0.50 kg (manufacturer data sheet).
  - arm 0.12 m centre to rotor (rotor sites at +-0.0849 m in x and y): Bebop 2 is 0.33 m across
    its propeller tips with 6 inch propellers.
  - inertia: estimated from components, a 0.35 kg central box of 0.15 x 0.10 x 0.05 m plus four
    0.0375 kg motors at the rotor sites: Ixx = 1.44e-3, Iyy = 1.81e-3, Izz = 3.11e-3 kg m^2.
    This is the order of the values identified for Bebop-class vehicles in the literature
    (1e-3 .. 3e-3 kg m^2); it is an estimate, not a measurement.
  - rotor thrust 0..3.0 N each: thrust-to-weight 2.45, typical of camera drones (2..3).
  - yaw reaction torque coefficient 0.016 m (torque per newton of thrust): small-propeller
    values are 0.01..0.02 m.
  - motor time constant 0.03 s: first-order lag of small brushless motors with fixed-pitch
    propellers is 20..50 ms. Implemented by MuJoCo's actuator dynamics (dyntype filterexact),
    so the lag is part of the physics state (data.act) and checked against the C engine.
  - spin directions: rotors 1 and 3 spin counter-clockwise seen from above (reaction torque
    -z), rotors 2 and 4 clockwise (+z).
  Contacts are disabled: MJX floor contact costs 10-30x, and leaving the flight volume ends the
  episode instead. The floor and the target are visual only.
-->
<mujoco model="uavjax_quadrotor">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" gravity="0 0 -9.81" density="0" viscosity="0">
    <!-- A single free body without joints limits or constraints: skip those pipeline stages. -->
    <flag contact="disable" constraint="disable" equality="disable" frictionloss="disable" limit="disable"
          eulerdamp="disable"/>
  </option>

  <visual>
    <global offwidth="640" offheight="480"/>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.6 0.6 0.6"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.3 0.35 0.4" rgb2="0.25 0.3 0.35"
             width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="8 8" reflectance="0.1"/>
  </asset>

  <worldbody>
    <light pos="0 0 6" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="10 10 0.1" material="grid" contype="0" conaffinity="0"/>

    <body name="quadrotor" pos="0 0 1.5">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="0.5" diaginertia="1.44e-3 1.81e-3 3.11e-3"/>
      <geom name="hull" type="box" size="0.075 0.05 0.025" rgba="0.2 0.2 0.25 1"
            contype="0" conaffinity="0" mass="0"/>
      <geom name="arm13" type="capsule" fromto="0.0849 0.0849 0 -0.0849 -0.0849 0" size="0.008"
            rgba="0.3 0.3 0.3 1" contype="0" conaffinity="0" mass="0"/>
      <geom name="arm24" type="capsule" fromto="0.0849 -0.0849 0 -0.0849 0.0849 0" size="0.008"
            rgba="0.3 0.3 0.3 1" contype="0" conaffinity="0" mass="0"/>
      <geom name="prop1" type="cylinder" pos="0.0849 0.0849 0.02" size="0.075 0.003" rgba="0.9 0.3 0.2 0.5" contype="0" conaffinity="0" mass="0"/>
      <geom name="prop2" type="cylinder" pos="0.0849 -0.0849 0.02" size="0.075 0.003" rgba="0.9 0.3 0.2 0.5" contype="0" conaffinity="0" mass="0"/>
      <geom name="prop3" type="cylinder" pos="-0.0849 -0.0849 0.02" size="0.075 0.003" rgba="0.2 0.2 0.2 0.5" contype="0" conaffinity="0" mass="0"/>
      <geom name="prop4" type="cylinder" pos="-0.0849 0.0849 0.02" size="0.075 0.003" rgba="0.2 0.2 0.2 0.5" contype="0" conaffinity="0" mass="0"/>
      <site name="rotor1" pos="0.0849 0.0849 0.02"/>
      <site name="rotor2" pos="0.0849 -0.0849 0.02"/>
      <site name="rotor3" pos="-0.0849 -0.0849 0.02"/>
      <site name="rotor4" pos="-0.0849 0.0849 0.02"/>
      <site name="imu" pos="0 0 0"/>
      <!-- Forward camera: the site's x axis is the optical axis. -->
      <site name="camera" pos="0.08 0 0" size="0.01" rgba="0.1 0.6 1 1"/>
      <camera name="onboard" pos="0.08 0 0" xyaxes="0 -1 0 0 0 1" fovy="55"/>
    </body>

    <!-- Target to be kept in the image centre: moved by the scenario (mocap), rendering only. -->
    <body name="target" mocap="true" pos="2 0 1.5">
      <geom name="target" type="sphere" size="0.05" rgba="1 0.8 0 1" contype="0" conaffinity="0"/>
    </body>

    <camera name="chase" mode="targetbody" target="quadrotor" pos="-1.5 -2.5 2.2"/>
  </worldbody>

  <actuator>
    <!-- Per-rotor thrust along the site z axis; gear[5] is the yaw reaction torque per newton. -->
    <general name="thrust1" site="rotor1" gear="0 0 1 0 0 -0.016" dyntype="filterexact" dynprm="0.03" ctrlrange="0 3.0"/>
    <general name="thrust2" site="rotor2" gear="0 0 1 0 0 0.016" dyntype="filterexact" dynprm="0.03" ctrlrange="0 3.0"/>
    <general name="thrust3" site="rotor3" gear="0 0 1 0 0 -0.016" dyntype="filterexact" dynprm="0.03" ctrlrange="0 3.0"/>
    <general name="thrust4" site="rotor4" gear="0 0 1 0 0 0.016" dyntype="filterexact" dynprm="0.03" ctrlrange="0 3.0"/>
  </actuator>

  <sensor>
    <gyro name="gyro" site="imu"/>
    <accelerometer name="accelerometer" site="imu"/>
  </sensor>
</mujoco>
