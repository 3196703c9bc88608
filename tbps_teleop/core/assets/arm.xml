<!--
  tbps-teleop's follower arm: six revolute joints (yaw, shoulder, elbow, wrist pitch, yaw,
  roll), a wrist force/torque sensor and a tool with a spherical tip, facing a spring-mounted
  wall (+x) above a compliant block (-z). SI units; z up; the tool points along +x at the
  home posture (all joints zero). Written for this project (MIT, like the package).

  Only the tool tip touches anything (contype 1 / conaffinity 2 against the scene's 2 / 1):
  the links pass through each other and the scene, as the controller keeps them clear.
  The wall's and the block's stiffness, damping and position are set from the scenario
  (tbps_teleop.core.arm.ArmParams) after loading; the values here are placeholders.
-->
<mujoco model="tbps-arm">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.0005" gravity="0 0 -9.81" integrator="implicitfast"/>

  <default>
    <joint damping="0.2" armature="0.02"/>
    <geom contype="0" conaffinity="0" rgba="0.55 0.6 0.68 1"/>
    <default class="scene">
      <geom contype="2" conaffinity="1" solref="0.002 1" solimp="0.95 0.99 0.0005"/>
    </default>
  </default>

  <worldbody>
    <light pos="0.5 -0.5 1.5" dir="-0.3 0.3 -1"/>
    <geom name="floor" type="plane" size="1 1 0.01" rgba="0.88 0.88 0.88 1"/>
    <geom name="pedestal" type="cylinder" size="0.08 0.05" pos="0 0 0.05" rgba="0.3 0.32 0.36 1"/>

    <body name="link1" pos="0 0 0.1">
      <joint name="yaw" axis="0 0 1" range="-2.9 2.9"/>
      <inertial pos="0 0 0.1" mass="3.0" diaginertia="0.015 0.015 0.008"/>
      <geom name="link1" type="capsule" fromto="0 0 0 0 0 0.2" size="0.05"/>
      <body name="link2" pos="0 0 0.2">
        <joint name="shoulder" axis="0 1 0" range="-1.8 1.8"/>
        <inertial pos="0 0 0.15" mass="2.5" diaginertia="0.022 0.022 0.004"/>
        <geom name="link2" type="capsule" fromto="0 0 0 0 0 0.3" size="0.04"/>
        <body name="link3" pos="0 0 0.3">
          <joint name="elbow" axis="0 1 0" range="-2.2 1.2"/>
          <inertial pos="0.13 0 0" mass="1.5" diaginertia="0.002 0.011 0.011"/>
          <geom name="link3" type="capsule" fromto="0 0 0 0.26 0 0" size="0.035"/>
          <body name="link4" pos="0.26 0 0">
            <joint name="wrist_pitch" axis="0 1 0" range="-2.0 2.0"/>
            <inertial pos="0.03 0 0" mass="0.5" diaginertia="0.0004 0.0006 0.0006"/>
            <geom name="link4" type="capsule" fromto="0 0 0 0.06 0 0" size="0.03"/>
            <body name="link5" pos="0.06 0 0">
              <joint name="wrist_yaw" axis="0 0 1" range="-2.0 2.0"/>
              <inertial pos="0.02 0 0" mass="0.3" diaginertia="0.0002 0.0003 0.0003"/>
              <geom name="link5" type="cylinder" fromto="0 0 0 0.04 0 0" size="0.028"/>
              <body name="link6" pos="0.04 0 0">
                <joint name="wrist_roll" axis="1 0 0" range="-3.0 3.0"/>
                <inertial pos="0.01 0 0" mass="0.2" diaginertia="0.0001 0.0001 0.0001"/>
                <geom name="flange" type="cylinder" fromto="0 0 0 0.02 0 0" size="0.03" rgba="0.3 0.32 0.36 1"/>
                <site name="ft" pos="0.02 0 0" size="0.005"/>
                <body name="tool" pos="0.02 0 0">
                  <inertial pos="0.04 0 0" mass="0.08" diaginertia="0.00005 0.00005 0.00005"/>
                  <geom name="tool" type="capsule" fromto="0 0 0 0.07 0 0" size="0.008" rgba="0.85 0.5 0.15 1"/>
                  <geom name="tip" type="sphere" pos="0.08 0 0" size="0.012" contype="1" conaffinity="2"
                        rgba="0.85 0.5 0.15 1" solref="0.002 1" solimp="0.95 0.99 0.0005"/>
                  <site name="tip" pos="0.08 0 0" size="0.004"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>

    <!-- A plate on a slide joint along x: a wall of the joint's stiffness and damping. -->
    <body name="wall" pos="0.6 0 0.6">
      <joint name="wall" type="slide" axis="1 0 0" stiffness="5000" damping="20" armature="0" range="-0.05 0.2"/>
      <inertial pos="0.05 0 0" mass="0.3" diaginertia="0.002 0.002 0.002"/>
      <geom name="wall" class="scene" type="box" size="0.05 0.2 0.15" pos="0.05 0 0" rgba="0.45 0.6 0.8 0.9"/>
    </body>
    <!-- A compliant block on a slide joint along z, below the tool. -->
    <body name="block" pos="0.45 0 0.4">
      <joint name="block" type="slide" axis="0 0 1" stiffness="300" damping="5" armature="0" range="-0.1 0.05"/>
      <inertial pos="0 0 0" mass="0.2" diaginertia="0.001 0.001 0.001"/>
      <geom name="block" class="scene" type="box" size="0.06 0.06 0.05" pos="0 0 -0.05" rgba="0.5 0.75 0.45 0.9"/>
    </body>
  </worldbody>

  <actuator>
    <motor name="yaw" joint="yaw" ctrlrange="-80 80"/>
    <motor name="shoulder" joint="shoulder" ctrlrange="-80 80"/>
    <motor name="elbow" joint="elbow" ctrlrange="-50 50"/>
    <motor name="wrist_pitch" joint="wrist_pitch" ctrlrange="-12 12"/>
    <motor name="wrist_yaw" joint="wrist_yaw" ctrlrange="-12 12"/>
    <motor name="wrist_roll" joint="wrist_roll" ctrlrange="-8 8"/>
  </actuator>

  <sensor>
    <force name="ft_force" site="ft"/>
    <torque name="ft_torque" site="ft"/>
  </sensor>
</mujoco>
