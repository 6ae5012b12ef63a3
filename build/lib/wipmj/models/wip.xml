<!--
  Two-wheeled inverted pendulum (WIP) for wipmj.

  Every physical constant of the robot lives in this file; Python reads it by
  name from the compiled model (wipmj/model.py).  Names that must exist:
    body  "pendulum" (free joint "root", its frame origin on the axle midpoint),
    bodies "wheel_left", "wheel_right" with hinges "wheel_left", "wheel_right",
    actuators "tau_left", "tau_right", site "imu",
    sensors "imu_gyro", "imu_accel", "imu_quat",
            "enc_left_pos", "enc_right_pos", "enc_left_vel", "enc_right_vel".

  Default values are ours (the paper's Table 2 is missing from our copy):
  M = 20 kg body, CoM L = 0.4 m above the axle, wheels R = 0.2 m, m = 2 kg
  uniform discs, D = 0.6 m apart, viscous hinge friction B = 0.05 N m s/rad,
  ground friction 1, motor limit 20 N m per wheel.

  Wheels: a visual cylinder carries the disc's mass and inertia; the collider
  is a massless sphere of the same radius.  A sphere touches the plane at one
  point, so the robot turns like the ideal differential drive the paper
  assumes (cylinder colliders scrub 24-31 % of the yaw rate, MUJOCO-NOTES.md).
  solimp dmin = dmax = 0.99 makes the contact nearly hard in acceleration:
  the residual of a soft constraint is about (1 - d) of what it resists,
  which sets the model-check tolerance (docs/model.md).
-->
<mujoco model="wip">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81" integrator="implicitfast" cone="elliptic"/>

  <default>
    <geom solimp="0.99 0.99 0.001" solref="0.02 1"/>
  </default>

  <visual>
    <headlight ambient="0.4 0.4 0.4"/>
  </visual>

  <worldbody>
    <light pos="0 0 4" dir="0 0 -1"/>
    <geom name="ground" type="plane" size="0 0 0.05" friction="1 0.005 0.0001" rgba="0.8 0.8 0.8 1"/>

    <body name="pendulum" pos="0 0 0.2">
      <freejoint name="root"/>
      <geom name="pendulum_box" type="box" size="0.1 0.25 0.4" pos="0 0 0.4" mass="20"
            rgba="0.2 0.4 0.8 1"/>
      <site name="imu" pos="0 0 0.4" size="0.02"/>

      <body name="wheel_left" pos="0 0.3 0">
        <joint name="wheel_left" type="hinge" axis="0 1 0" damping="0.05"/>
        <geom name="wheel_left_disc" type="cylinder" size="0.2 0.025" euler="1.5707963267948966 0 0"
              mass="2" contype="0" conaffinity="0" rgba="0.15 0.15 0.15 1"/>
        <geom name="wheel_left_contact" type="sphere" size="0.2" mass="0" group="3"
              friction="1 0.005 0.0001"/>
      </body>

      <body name="wheel_right" pos="0 -0.3 0">
        <joint name="wheel_right" type="hinge" axis="0 1 0" damping="0.05"/>
        <geom name="wheel_right_disc" type="cylinder" size="0.2 0.025" euler="1.5707963267948966 0 0"
              mass="2" contype="0" conaffinity="0" rgba="0.15 0.15 0.15 1"/>
        <geom name="wheel_right_contact" type="sphere" size="0.2" mass="0" group="3"
              friction="1 0.005 0.0001"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="tau_left" joint="wheel_left" ctrlrange="-20 20"/>
    <motor name="tau_right" joint="wheel_right" ctrlrange="-20 20"/>
  </actuator>

  <sensor>
    <gyro name="imu_gyro" site="imu"/>
    <accelerometer name="imu_accel" site="imu"/>
    <framequat name="imu_quat" objtype="site" objname="imu"/>
    <jointpos name="enc_left_pos" joint="wheel_left"/>
    <jointpos name="enc_right_pos" joint="wheel_right"/>
    <jointvel name="enc_left_vel" joint="wheel_left"/>
    <jointvel name="enc_right_vel" joint="wheel_right"/>
  </sensor>
</mujoco>
