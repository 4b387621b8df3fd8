<!--
  arm6: a 6-DOF arm with the proportions and masses of a Kinova Jaco2 (public
  figures: base to shoulder 0.2755 m, upper arm 0.410 m, forearm 0.2073 m,
  wrist links 0.0741 m, wrist to hand centre 0.160 m; link masses 0.46-1.33 kg),
  built from primitive geoms. Joints: base yaw, shoulder and elbow pitch, three
  wrist joints. Torque motors with the Jaco2's limits (shoulder and elbow 40
  N m, wrist 13 N m). The payload is a body at the hand whose mass the
  experiment sets (0 by default): the unmodelled load the adaptive ensemble
  learns to cancel.
-->
<mujoco model="arm6">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast"/>
  <visual><quality shadowsize="0"/></visual>
  <default>
    <joint damping="0.05" armature="0.02"/>
    <geom contype="0" conaffinity="0" rgba="0.25 0.25 0.3 1"/>
  </default>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="2 2 0.1" rgba="0.85 0.85 0.85 1"/>
    <camera name="track" pos="1.4 -1.4 1.1" xyaxes="1 1 0 -0.35 0.35 0.87" fovy="50"/>
    <body name="base" pos="0 0 0">
      <geom type="cylinder" size="0.05 0.08" pos="0 0 0.08" mass="0.46"/>
      <body name="shoulder" pos="0 0 0.1575">
        <joint name="j0" type="hinge" axis="0 0 1"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.118" size="0.045" mass="0.748"/>
        <body name="upper_arm" pos="0 0 0.118">
          <joint name="j1" type="hinge" axis="0 1 0" range="-2.2 2.2"/>
          <geom type="capsule" fromto="0 0 0 0 0 0.41" size="0.04" mass="0.99"/>
          <body name="forearm" pos="0 0 0.41">
            <joint name="j2" type="hinge" axis="0 1 0" range="-2.7 2.7"/>
            <geom type="capsule" fromto="0 0 0 0 0 0.2073" size="0.035" mass="0.676"/>
            <body name="wrist1" pos="0 0 0.2073">
              <joint name="j3" type="hinge" axis="0 0 1"/>
              <geom type="capsule" fromto="0 0 0 0 0 0.0741" size="0.03" mass="0.463"/>
              <body name="wrist2" pos="0 0 0.0741">
                <joint name="j4" type="hinge" axis="0 1 0" range="-2.5 2.5"/>
                <geom type="capsule" fromto="0 0 0 0 0 0.0741" size="0.03" mass="0.463"/>
                <body name="hand" pos="0 0 0.0741">
                  <joint name="j5" type="hinge" axis="0 0 1"/>
                  <geom type="box" size="0.04 0.04 0.08" pos="0 0 0.08" mass="0.99" rgba="0.3 0.3 0.35 1"/>
                  <site name="ee" pos="0 0 0.16" size="0.01" rgba="1 0.5 0 1"/>
                  <body name="payload" pos="0 0 0.16">
                    <geom name="payload" type="sphere" size="0.03" mass="0.001" rgba="0.8 0.2 0.2 1"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
    <body name="target" pos="0.4 0.2 0.6" mocap="true">
      <geom type="sphere" size="0.02" rgba="0.2 0.8 0.2 0.6"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="m0" joint="j0" ctrlrange="-40 40"/>
    <motor name="m1" joint="j1" ctrlrange="-40 40"/>
    <motor name="m2" joint="j2" ctrlrange="-40 40"/>
    <motor name="m3" joint="j3" ctrlrange="-13 13"/>
    <motor name="m4" joint="j4" ctrlrange="-13 13"/>
    <motor name="m5" joint="j5" ctrlrange="-13 13"/>
  </actuator>
  <sensor>
    <framepos name="hand_pos" objtype="site" objname="ee"/>
  </sensor>
</mujoco>
