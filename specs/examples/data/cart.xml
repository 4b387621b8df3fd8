<!-- A small steerable cart used by the example specs. -->
<mujoco model="cart">
  <option timestep="0.0005"/>
  <visual><quality shadowsize="0"/></visual>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="5 5 0.1" rgba="0.8 0.8 0.8 1"/>
    <body name="chassis" pos="0 0 0.1">
      <freejoint/>
      <geom type="box" size="0.2 0.1 0.05" mass="5"/>
      <site name="imu"/>
      <camera name="front" pos="0.2 0 0.05" xyaxes="0 -1 0 0 0 1" fovy="90"/>
      <camera name="left" pos="0 0.1 0.05" xyaxes="1 0 0 0 0 1" fovy="90"/>
      <body name="steer_link" pos="0.15 0 -0.05">
        <joint name="steer" type="hinge" axis="0 0 1" range="-0.29 0.29" limited="true"/>
        <geom type="cylinder" size="0.01 0.01" mass="0.1"/>
      </body>
      <body name="left_wheel_body" pos="-0.15 0.12 -0.05">
        <joint name="left_wheel" type="hinge" axis="0 1 0"/>
        <geom type="cylinder" size="0.05 0.02" euler="90 0 0" mass="0.5"/>
      </body>
      <body name="right_wheel_body" pos="-0.15 -0.12 -0.05">
        <joint name="right_wheel" type="hinge" axis="0 1 0"/>
        <geom type="cylinder" size="0.05 0.02" euler="90 0 0" mass="0.5"/>
      </body>
    </body>
    <body name="target" pos="1 1 0.1" mocap="true">
      <geom type="sphere" size="0.05" rgba="1 0 0 1" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="steer_motor" joint="steer" gear="2" ctrlrange="-1 1" ctrllimited="true"/>
    <motor name="drive_motor" joint="left_wheel" gear="1.5" ctrlrange="-1 1" ctrllimited="true"/>
  </actuator>
  <sensor>
    <gyro name="chassis_gyro" site="imu"/>
  </sensor>
</mujoco>
