<!--
  The rover of nspec's first system, written for this project from the facts in
  shared/REFERENCE.md section 3.

  Chassis frame: x to the right, y forward, z up. A target at (x*, y*) in this
  frame is straight ahead when x* = 0; the steering hinge turns left for q > 0,
  so u_steer = k_p (arctan2(-x*, y*) - q) points the front wheels at it.

  - chassis: a 20 kg box on a free joint
  - Ackermann steering: the hinge `steering_wheel` (range +-0.29 rad) drives the
    two front wheel pivots through polynomial joint couplings (quartics in q,
    see <equality>); the inner wheel turns further. Wheelbase 0.3 m, track
    0.34 m, wheels r = 0.05 m (turning radius about 0.34 m at full lock)
  - rear differential: the fixed tendon `rear_differential` sums the two rear
    wheel angles; the drive motor pulls on it and splits its torque between them
  - actuators: `steer` on the hinge (gear 2), `drive` on the tendon (gear 1.5),
    controls in [-1, 1]
  - cameras `front`, `back`, `left`, `right` (90 degree fovy) on a short mast,
    and `track`, a chase camera for videos
  - `target`: a red mocap sphere that tasks move around
-->
<mujoco model="rover">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.0005" integrator="implicitfast"/>

  <visual>
    <quality shadowsize="0"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
    <global offwidth="640" offheight="480"/>
  </visual>

  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.9" rgb2="0.95 0.95 1" width="64" height="64"/>
    <texture name="ground" type="2d" builtin="checker" rgb1="0.42 0.42 0.4" rgb2="0.5 0.5 0.48" width="64" height="64"/>
    <material name="ground" texture="ground" texrepeat="20 20"/>
    <material name="body" rgba="0.2 0.3 0.55 1"/>
    <material name="tyre" rgba="0.08 0.08 0.08 1"/>
  </asset>

  <default>
    <default class="wheel">
      <!-- the tyre touches the ground at one point (a sphere of the wheel's radius), so
           turning a wheel in place costs no scrub torque; the cylinder is only drawn -->
      <geom type="sphere" size="0.05" mass="0.5" friction="1.2 0.005 0.0001" rgba="0 0 0 0"/>
      <default class="tyre">
        <geom type="cylinder" size="0.05 0.02" zaxis="1 0 0" mass="0" contype="0" conaffinity="0" material="tyre"/>
      </default>
    </default>
    <default class="pivot">
      <joint type="hinge" axis="0 0 1" range="-0.9 0.9" damping="0.05" armature="0.002"/>
    </default>
    <default class="roll">
      <!-- positive angle rolls the rover forward (+y) -->
      <joint type="hinge" axis="-1 0 0" damping="0.02" armature="0.001"/>
    </default>
  </default>

  <worldbody>
    <light name="sun" pos="0 0 6" dir="0 0 -1" diffuse="0.5 0.5 0.5" castshadow="false"/>
    <geom name="floor" type="plane" size="30 30 5" material="ground"/>

    <body name="chassis" pos="0 0 0.07">
      <freejoint name="root"/>
      <geom name="chassis" type="box" size="0.13 0.22 0.04" mass="20" material="body"/>
      <geom name="mast" type="box" pos="0 0 0.07" size="0.02 0.02 0.03" mass="0.01" material="body"
            contype="0" conaffinity="0"/>
      <site name="imu" pos="0 0 0"/>
      <camera name="front" pos="0 0.03 0.11" xyaxes="1 0 0 0 0 1" fovy="90"/>
      <camera name="back" pos="0 -0.03 0.11" xyaxes="-1 0 0 0 0 1" fovy="90"/>
      <camera name="left" pos="-0.03 0 0.11" xyaxes="0 1 0 0 0 1" fovy="90"/>
      <camera name="right" pos="0.03 0 0.11" xyaxes="0 -1 0 0 0 1" fovy="90"/>
      <camera name="track" mode="track" pos="0 -2.2 1.8" xyaxes="1 0 0 0 0.63 0.77" fovy="60"/>

      <body name="steering" pos="0 0.15 0.02">
        <joint name="steering_wheel" type="hinge" axis="0 0 1" range="-0.29 0.29" damping="0.5" armature="0.01"/>
        <geom type="cylinder" size="0.015 0.01" mass="0.05" contype="0" conaffinity="0" rgba="0.8 0.8 0.8 1"/>
      </body>

      <body name="front_left" pos="-0.16 0.15 -0.02">
        <joint name="fl_pivot" class="pivot"/>
        <geom type="sphere" size="0.01" mass="0.05" contype="0" conaffinity="0"/>
        <body name="front_left_wheel" pos="-0.01 0 0">
          <joint name="fl_wheel" class="roll"/>
          <geom name="fl_contact" class="wheel"/>
          <geom name="fl_tyre" class="tyre"/>
        </body>
      </body>
      <body name="front_right" pos="0.16 0.15 -0.02">
        <joint name="fr_pivot" class="pivot"/>
        <geom type="sphere" size="0.01" mass="0.05" contype="0" conaffinity="0"/>
        <body name="front_right_wheel" pos="0.01 0 0">
          <joint name="fr_wheel" class="roll"/>
          <geom name="fr_contact" class="wheel"/>
          <geom name="fr_tyre" class="tyre"/>
        </body>
      </body>
      <body name="rear_left_wheel" pos="-0.17 -0.15 -0.02">
        <joint name="rl_wheel" class="roll"/>
        <geom name="rl_contact" class="wheel"/>
          <geom name="rl_tyre" class="tyre"/>
      </body>
      <body name="rear_right_wheel" pos="0.17 -0.15 -0.02">
        <joint name="rr_wheel" class="roll"/>
        <geom name="rr_contact" class="wheel"/>
          <geom name="rr_tyre" class="tyre"/>
      </body>
    </body>

    <body name="target" mocap="true" pos="0 1.5 0.1">
      <geom name="target" type="sphere" size="0.1" rgba="1 0 0 1" contype="0" conaffinity="0"/>
    </body>
  </worldbody>

  <contact>
    <exclude body1="chassis" body2="front_left_wheel"/>
    <exclude body1="chassis" body2="front_right_wheel"/>
    <exclude body1="chassis" body2="rear_left_wheel"/>
    <exclude body1="chassis" body2="rear_right_wheel"/>
  </contact>

  <equality>
    <!-- Ackermann steering: the centre wheel angle is 2.5 q (up to 0.725 rad); each pivot
         follows the exact Ackermann angle for wheelbase 0.3 m and track 0.34 m,
         tan(delta) = L / (L / tan(2.5 q) -+ W / 2), as a quartic in q fitted on +-0.29 rad.
         The inner wheel (left when q > 0) turns further. -->
    <joint name="ackermann_left" joint1="fl_pivot" joint2="steering_wheel" polycoef="0 2.546 3.702 2.575 -6.619"/>
    <joint name="ackermann_right" joint1="fr_pivot" joint2="steering_wheel" polycoef="0 2.546 -3.702 2.575 6.619"/>
  </equality>

  <tendon>
    <fixed name="rear_differential">
      <joint joint="rl_wheel" coef="1"/>
      <joint joint="rr_wheel" coef="1"/>
    </fixed>
  </tendon>

  <actuator>
    <motor name="steer" joint="steering_wheel" gear="2" ctrlrange="-1 1"/>
    <motor name="drive" tendon="rear_differential" gear="1.5" ctrlrange="-1 1"/>
  </actuator>

  <sensor>
    <gyro name="chassis_gyro" site="imu"/>
    <velocimeter name="chassis_velocity" site="imu"/>
    <jointpos name="steering_angle" joint="steering_wheel"/>
  </sensor>
</mujoco>
