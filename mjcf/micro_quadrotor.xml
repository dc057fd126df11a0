<!--
  uavjax micro quadrotor: a 30 g Crazyflie-2-class camera drone, 17x lighter than
  mjcf/quadrotor.xml, actuated as a body wrench (collective thrust + three body moments, the
  layout MuJoCo Menagerie's bitcraze_crazyflie_2 uses) so that both actuator layouts of
  uavjax/sim/model.py are exercised.

  Frames: world x forward (towards the target plane), y left, z up; body frame the same at zero
  attitude. X configuration, rotors 1 front-left, 2 front-right, 3 back-right, 4 back-left.

  Physical parameters and where they come from:
  - mass 0.030 kg: Crazyflie 2.x take-off mass 27 g (Bitcraze data sheet; Forster 2015 weighs
    27 g) plus ~3 g for a small camera deck, the vehicle being a camera drone here.
  - arm 0.046 m centre to rotor (92 mm motor-to-motor diagonal, Bitcraze data sheet), i.e.
    rotor positions +-0.0325 m in x and y.
  - inertia Ixx = 1.395e-5, Iyy = 1.436e-5, Izz = 2.173e-5 kg m^2: identified for the
    Crazyflie 2.0 by J. Forster, "System Identification of the Crazyflie 2.0 Nano Quadrocopter",
    BSc thesis, ETH Zurich, 2015 (the products of inertia it reports are two orders smaller and
    are left out). Menagerie's cf2.xml uses 2.3951e-5 / 2.3951e-5 / 3.2347e-5 from Landry 2015
    (MIT); the Forster values are the ones most Crazyflie simulators use.
  - thrust: at most 0.15 N per rotor (~60 g of total thrust for the stock 7 mm brushed motors,
    Bitcraze data sheet; thrust-to-weight 2.0).
  - yaw reaction torque per newton of rotor thrust 0.006 m (torque/thrust ratio of the stock
    propellers, Forster 2015).
  - motor time constant 0.02 s: first-order lag of the brushed motors, the order identified for
    the Crazyflie's motors (tens of ms); applied to the whole wrench with dyntype filterexact, so
    the lag is part of the physics state (data.act) as in mjcf/quadrotor.xml.

  Actuators: four `general` actuators on the site "actuation" at the centre of mass:
    collective thrust, gear "0 0 1 0 0 0", ctrlrange 0..0.6 N (4 x 0.15 N);
    roll / pitch moment, gear "0 0 0 1 0 0" / "0 0 0 0 1 0", ctrlrange +-0.0095 N m: what four
      rotors 0.0325 m off each axis produce when each moves by its hover share (0.074 N):
      4 x 0.0325 m x 0.0736 N = 0.0096 N m;
    yaw moment, gear "0 0 0 0 0 1", ctrlrange +-0.0017 N m (4 x 0.006 m x 0.0736 N).
  The moment limits keep the wrench inside what the rotors could make around hover; unlike a
  per-rotor model, thrust and moment limits do not trade off against each other here.
  Contacts are disabled (see mjcf/quadrotor.xml); floor and target are visual only.
-->
<mujoco model="uavjax_micro_quadrotor">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" gravity="0 0 -9.81" density="0" viscosity="0">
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

  <default>
    <geom contype="0" conaffinity="0" mass="0"/>
  </default>

  <worldbody>
    <light pos="0 0 6" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="10 10 0.1" material="grid"/>

    <body name="quadrotor" pos="0 0 1.5">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="0.030" diaginertia="1.395e-5 1.436e-5 2.173e-5"/>
      <geom name="hull" type="box" size="0.015 0.015 0.006" rgba="0.2 0.2 0.25 1"/>
      <geom name="arm13" type="capsule" fromto="0.0325 0.0325 0 -0.0325 -0.0325 0" size="0.002" rgba="0.3 0.3 0.3 1"/>
      <geom name="arm24" type="capsule" fromto="0.0325 -0.0325 0 -0.0325 0.0325 0" size="0.002" rgba="0.3 0.3 0.3 1"/>
      <geom name="prop1" type="cylinder" pos="0.0325 0.0325 0.008" size="0.023 0.001" rgba="0.9 0.3 0.2 0.5"/>
      <geom name="prop2" type="cylinder" pos="0.0325 -0.0325 0.008" size="0.023 0.001" rgba="0.9 0.3 0.2 0.5"/>
      <geom name="prop3" type="cylinder" pos="-0.0325 -0.0325 0.008" size="0.023 0.001" rgba="0.2 0.2 0.2 0.5"/>
      <geom name="prop4" type="cylinder" pos="-0.0325 0.0325 0.008" size="0.023 0.001" rgba="0.2 0.2 0.2 0.5"/>
      <site name="actuation" pos="0 0 0"/>
      <site name="imu" pos="0 0 0"/>
      <!-- Forward camera (camera deck): the site's x axis is the optical axis. -->
      <site name="camera" pos="0.02 0 0" size="0.003" rgba="0.1 0.6 1 1"/>
      <camera name="onboard" pos="0.02 0 0" xyaxes="0 -1 0 0 0 1" fovy="55"/>
    </body>

    <!-- Target to be kept in the image centre: moved by the scenario (mocap), rendering only. -->
    <body name="target" mocap="true" pos="2 0 1.5">
      <geom name="target" type="sphere" size="0.05" rgba="1 0.8 0 1"/>
    </body>

    <camera name="chase" mode="targetbody" target="quadrotor" pos="-0.5 -0.8 1.8"/>
  </worldbody>

  <actuator>
    <general name="thrust" site="actuation" gear="0 0 1 0 0 0" dyntype="filterexact" dynprm="0.02" ctrlrange="0 0.6"/>
    <general name="roll_moment" site="actuation" gear="0 0 0 1 0 0" dyntype="filterexact" dynprm="0.02"
             ctrlrange="-0.0095 0.0095"/>
    <general name="pitch_moment" site="actuation" gear="0 0 0 0 1 0" dyntype="filterexact" dynprm="0.02"
             ctrlrange="-0.0095 0.0095"/>
    <general name="yaw_moment" site="actuation" gear="0 0 0 0 0 1" dyntype="filterexact" dynprm="0.02"
             ctrlrange="-0.0017 0.0017"/>
  </actuator>

  <sensor>
    <gyro name="gyro" site="imu"/>
    <accelerometer name="accelerometer" site="imu"/>
  </sensor>
</mujoco>
