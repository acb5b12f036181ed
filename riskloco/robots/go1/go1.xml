<!--
  Unitree Go1 for riskloco, written from the published kinematic and inertial figures
  (see FACTS.md and NOTICE: Copyright (c) 2016-2022 HangZhou YuShu TECHNOLOGY CO., LTD.,
  BSD-3-Clause). Total mass 12.031 kg (the links; the 12 rotor masses of 0.089 kg that the
  description lists apart are left out, their inertia is the joints' armature).

  The same structure as riskloco/robots/go2/go2.xml (riskloco.robots.spec states the
  convention): the "accurate" contact variant; RobotSpec.load_spec("fast") derives the fast
  one. Joint order: FL, FR, RL, RR x (hip, thigh, calf). Each foot's 0.06 kg is folded into
  its calf body (COM and inertia combined by the parallel-axis rule).

  Position control as the Go2's: <joint>_pd (kp ctrl - kp q - (kd - c) qdot, +-saturation)
  and <joint>_emf (-qdot ctrl, c = saturation / velocity limit); the joint's
  actuatorfrcrange clamps the sum to +-effort limit. Values written here are the motor-off
  defaults (23.7 / 23.7 / 35.55 N m); load_spec writes the motor model's.
-->
<mujoco model="go1">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="0.005" integrator="implicitfast" cone="elliptic" impratio="100"
          iterations="100" ls_iterations="50"/>

  <default>
    <default class="go1">
      <joint damping="0.1" armature="0.01" frictionloss="0.2"/>
      <default class="hip">
        <joint axis="1 0 0" range="-0.863 0.863" actuatorfrcrange="-23.7 23.7"/>
      </default>
      <default class="thigh">
        <joint axis="0 1 0" range="-0.686 4.501" actuatorfrcrange="-23.7 23.7"/>
      </default>
      <default class="calf">
        <joint axis="0 1 0" range="-2.818 -0.888" actuatorfrcrange="-35.55 35.55"/>
      </default>
      <geom contype="2" conaffinity="1" condim="3" friction="0.6 0.005 0.0001"
            rgba="0.55 0.42 0.25 1" group="0"/>
      <default class="collision"/>
      <default class="fast_sphere">
        <geom type="sphere" contype="0" conaffinity="0" condim="1" group="3" rgba="0.9 0.5 0.1 0.4"/>
      </default>
      <default class="foot">
        <geom type="sphere" size="0.02" pos="0 0 -0.213" condim="6" friction="0.8 0.02 0.01"
              rgba="0.1 0.1 0.1 1"/>
      </default>
      <site group="4" rgba="1 0 0 1"/>
    </default>
    <default class="pd">
      <general gaintype="fixed" gainprm="25" biastype="affine" biasprm="0 -25 -0.5"
               forcelimited="true"/>
    </default>
    <default class="emf">
      <general gaintype="affine" gainprm="0 0 -1" biastype="none"/>
    </default>
  </default>

  <worldbody>
    <body name="base" pos="0 0 0.4" childclass="go1">
      <inertial pos="0.0223 0.002 -0.0005" mass="5.204" fullinertia="0.0168128557 0.063009565 0.0716547275 -0.0002296769 -0.0002945293 -4.18731e-05"/>
      <freejoint name="root"/>
      <site name="imu" pos="0 0 0" size="0.01"/>
      <geom class="collision" type="box" size="0.1881 0.04675 0.057" rgba="0.75 0.75 0.78 1"/>
      <geom name="trunk_sphere_front" class="fast_sphere" size="0.057" pos="0.13 0 0"/>
      <geom name="trunk_sphere_mid" class="fast_sphere" size="0.057" pos="0 0 0"/>
      <geom name="trunk_sphere_rear" class="fast_sphere" size="0.057" pos="-0.13 0 0"/>
      <body name="FL_hip" pos="0.1881 0.04675 0">
        <inertial pos="-0.005657 -0.008752 -0.000102" mass="0.591" fullinertia="0.000334008405 0.000619101213 0.00040057614 -1.0826066e-05 1.290732e-06 1.643194e-06"/>
        <joint name="FL_hip_joint" class="hip"/>
        <geom class="collision" type="cylinder" size="0.046 0.02" quat="0.707107 0.707107 0 0"/>
        <geom class="collision" type="cylinder" size="0.041 0.016" pos="0 0.08 0" quat="0.707107 0.707107 0 0"/>
        <body name="FL_thigh" pos="0 0.08 0">
          <inertial pos="-0.003342 -0.018054 -0.033451" mass="0.92" fullinertia="0.00443176047 0.00448567173 0.000740309489 5.7496807e-05 -0.000218457134 0.000572001265"/>
          <joint name="FL_thigh_joint" class="thigh"/>
          <geom class="collision" type="box" size="0.1065 0.01225 0.017" pos="0 0 -0.1065" quat="0.707107 0 0.707107 0"/>
          <geom name="FL_thigh_sphere" class="fast_sphere" size="0.03" pos="0 0 -0.1"/>
          <body name="FL_calf" pos="0 0 -0.213">
            <inertial pos="0.00429862 0.000976676 -0.146197" mass="0.195862" fullinertia="0.00148448395 0.00149763545 3.60682694e-05 -6.18826635e-07 -1.77209168e-05 -3.56626238e-06"/>
            <joint name="FL_calf_joint" class="calf"/>
            <geom class="collision" type="box" size="0.1065 0.008 0.008" pos="0 0 -0.1065" quat="0.707107 0 0.707107 0"/>
            <geom name="FL_calf_sphere" class="fast_sphere" size="0.016" pos="0 0 -0.03"/>
            <geom name="FL" class="foot"/>
            <site name="FL_foot" pos="0 0 -0.213" size="0.005"/>
          </body>
        </body>
      </body>
      <body name="FR_hip" pos="0.1881 -0.04675 0">
        <inertial pos="-0.005657 0.008752 -0.000102" mass="0.591" fullinertia="0.000334008405 0.000619101213 0.00040057614 1.0826066e-05 1.290732e-06 -1.643194e-06"/>
        <joint name="FR_hip_joint" class="hip"/>
        <geom class="collision" type="cylinder" size="0.046 0.02" quat="0.707107 0.707107 0 0"/>
        <geom class="collision" type="cylinder" size="0.041 0.016" pos="0 -0.08 0" quat="0.707107 0.707107 0 0"/>
        <body name="FR_thigh" pos="0 -0.08 0">
          <inertial pos="-0.003342 0.018054 -0.033451" mass="0.92" fullinertia="0.00443176047 0.00448567173 0.000740309489 -5.7496807e-05 -0.000218457134 -0.000572001265"/>
          <joint name="FR_thigh_joint" class="thigh"/>
          <geom class="collision" type="box" size="0.1065 0.01225 0.017" pos="0 0 -0.1065" quat="0.707107 0 0.707107 0"/>
          <geom name="FR_thigh_sphere" class="fast_sphere" size="0.03" pos="0 0 -0.1"/>
          <body name="FR_calf" pos="0 0 -0.213">
            <inertial pos="0.00429862 0.000976676 -0.146197" mass="0.195862" fullinertia="0.00148448395 0.00149763545 3.60682694e-05 -6.18826635e-07 -1.77209168e-05 -3.56626238e-06"/>
            <joint name="FR_calf_joint" class="calf"/>
            <geom class="collision" type="box" size="0.1065 0.008 0.008" pos="0 0 -0.1065" quat="0.707107 0 0.707107 0"/>
            <geom name="FR_calf_sphere" class="fast_sphere" size="0.016" pos="0 0 -0.03"/>
            <geom name="FR" class="foot"/>
            <site name="FR_foot" pos="0 0 -0.213" size="0.005"/>
          </body>
        </body>
      </body>
      <body name="RL_hip" pos="-0.1881 0.04675 0">
        <inertial pos="0.005657 -0.008752 -0.000102" mass="0.591" fullinertia="0.000334008405 0.000619101213 0.00040057614 1.0826066e-05 -1.290732e-06 1.643194e-06"/>
        <joint name="RL_hip_joint" class="hip"/>
        <geom class="collision" type="cylinder" size="0.046 0.02" quat="0.707107 0.707107 0 0"/>
        <geom class="collision" type="cylinder" size="0.041 0.016" pos="0 0.08 0" quat="0.707107 0.707107 0 0"/>
        <body name="RL_thigh" pos="0 0.08 0">
          <inertial pos="-0.003342 -0.018054 -0.033451" mass="0.92" fullinertia="0.00443176047 0.00448567173 0.000740309489 5.7496807e-05 -0.000218457134 0.000572001265"/>
          <joint name="RL_thigh_joint" class="thigh"/>
          <geom class="collision" type="box" size="0.1065 0.01225 0.017" pos="0 0 -0.1065" quat="0.707107 0 0.707107 0"/>
          <geom name="RL_thigh_sphere" class="fast_sphere" size="0.03" pos="0 0 -0.1"/>
          <body name="RL_calf" pos="0 0 -0.213">
            <inertial pos="0.00429862 0.000976676 -0.146197" mass="0.195862" fullinertia="0.00148448395 0.00149763545 3.60682694e-05 -6.18826635e-07 -1.77209168e-05 -3.56626238e-06"/>
            <joint name="RL_calf_joint" class="calf"/>
            <geom class="collision" type="box" size="0.1065 0.008 0.008" pos="0 0 -0.1065" quat="0.707107 0 0.707107 0"/>
            <geom name="RL_calf_sphere" class="fast_sphere" size="0.016" pos="0 0 -0.03"/>
            <geom name="RL" class="foot"/>
            <site name="RL_foot" pos="0 0 -0.213" size="0.005"/>
          </body>
        </body>
      </body>
      <body name="RR_hip" pos="-0.1881 -0.04675 0">
        <inertial pos="0.005657 0.008752 -0.000102" mass="0.591" fullinertia="0.000334008405 0.000619101213 0.00040057614 -1.0826066e-05 -1.290732e-06 -1.643194e-06"/>
        <joint name="RR_hip_joint" class="hip"/>
        <geom class="collision" type="cylinder" size="0.046 0.02" quat="0.707107 0.707107 0 0"/>
        <geom class="collision" type="cylinder" size="0.041 0.016" pos="0 -0.08 0" quat="0.707107 0.707107 0 0"/>
        <body name="RR_thigh" pos="0 -0.08 0">
          <inertial pos="-0.003342 0.018054 -0.033451" mass="0.92" fullinertia="0.00443176047 0.00448567173 0.000740309489 -5.7496807e-05 -0.000218457134 -0.000572001265"/>
          <joint name="RR_thigh_joint" class="thigh"/>
          <geom class="collision" type="box" size="0.1065 0.01225 0.017" pos="0 0 -0.1065" quat="0.707107 0 0.707107 0"/>
          <geom name="RR_thigh_sphere" class="fast_sphere" size="0.03" pos="0 0 -0.1"/>
          <body name="RR_calf" pos="0 0 -0.213">
            <inertial pos="0.00429862 0.000976676 -0.146197" mass="0.195862" fullinertia="0.00148448395 0.00149763545 3.60682694e-05 -6.18826635e-07 -1.77209168e-05 -3.56626238e-06"/>
            <joint name="RR_calf_joint" class="calf"/>
            <geom class="collision" type="box" size="0.1065 0.008 0.008" pos="0 0 -0.1065" quat="0.707107 0 0.707107 0"/>
            <geom name="RR_calf_sphere" class="fast_sphere" size="0.016" pos="0 0 -0.03"/>
            <geom name="RR" class="foot"/>
            <site name="RR_foot" pos="0 0 -0.213" size="0.005"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <general name="FL_hip_pd" class="pd" joint="FL_hip_joint" forcerange="-23.7 23.7"/>
    <general name="FL_thigh_pd" class="pd" joint="FL_thigh_joint" forcerange="-23.7 23.7"/>
    <general name="FL_calf_pd" class="pd" joint="FL_calf_joint" forcerange="-35.55 35.55"/>
    <general name="FR_hip_pd" class="pd" joint="FR_hip_joint" forcerange="-23.7 23.7"/>
    <general name="FR_thigh_pd" class="pd" joint="FR_thigh_joint" forcerange="-23.7 23.7"/>
    <general name="FR_calf_pd" class="pd" joint="FR_calf_joint" forcerange="-35.55 35.55"/>
    <general name="RL_hip_pd" class="pd" joint="RL_hip_joint" forcerange="-23.7 23.7"/>
    <general name="RL_thigh_pd" class="pd" joint="RL_thigh_joint" forcerange="-23.7 23.7"/>
    <general name="RL_calf_pd" class="pd" joint="RL_calf_joint" forcerange="-35.55 35.55"/>
    <general name="RR_hip_pd" class="pd" joint="RR_hip_joint" forcerange="-23.7 23.7"/>
    <general name="RR_thigh_pd" class="pd" joint="RR_thigh_joint" forcerange="-23.7 23.7"/>
    <general name="RR_calf_pd" class="pd" joint="RR_calf_joint" forcerange="-35.55 35.55"/>
    <general name="FL_hip_emf" class="emf" joint="FL_hip_joint"/>
    <general name="FL_thigh_emf" class="emf" joint="FL_thigh_joint"/>
    <general name="FL_calf_emf" class="emf" joint="FL_calf_joint"/>
    <general name="FR_hip_emf" class="emf" joint="FR_hip_joint"/>
    <general name="FR_thigh_emf" class="emf" joint="FR_thigh_joint"/>
    <general name="FR_calf_emf" class="emf" joint="FR_calf_joint"/>
    <general name="RL_hip_emf" class="emf" joint="RL_hip_joint"/>
    <general name="RL_thigh_emf" class="emf" joint="RL_thigh_joint"/>
    <general name="RL_calf_emf" class="emf" joint="RL_calf_joint"/>
    <general name="RR_hip_emf" class="emf" joint="RR_hip_joint"/>
    <general name="RR_thigh_emf" class="emf" joint="RR_thigh_joint"/>
    <general name="RR_calf_emf" class="emf" joint="RR_calf_joint"/>
  </actuator>

  <sensor>
    <contact name="FL_contact" geom1="FL" data="found" num="1" reduce="none"/>
    <contact name="FR_contact" geom1="FR" data="found" num="1" reduce="none"/>
    <contact name="RL_contact" geom1="RL" data="found" num="1" reduce="none"/>
    <contact name="RR_contact" geom1="RR" data="found" num="1" reduce="none"/>
    <contact name="base_contact" body1="base" data="found" num="1" reduce="none"/>
    <jointactuatorfrc name="FL_hip_torque" joint="FL_hip_joint"/>
    <jointactuatorfrc name="FL_thigh_torque" joint="FL_thigh_joint"/>
    <jointactuatorfrc name="FL_calf_torque" joint="FL_calf_joint"/>
    <jointactuatorfrc name="FR_hip_torque" joint="FR_hip_joint"/>
    <jointactuatorfrc name="FR_thigh_torque" joint="FR_thigh_joint"/>
    <jointactuatorfrc name="FR_calf_torque" joint="FR_calf_joint"/>
    <jointactuatorfrc name="RL_hip_torque" joint="RL_hip_joint"/>
    <jointactuatorfrc name="RL_thigh_torque" joint="RL_thigh_joint"/>
    <jointactuatorfrc name="RL_calf_torque" joint="RL_calf_joint"/>
    <jointactuatorfrc name="RR_hip_torque" joint="RR_hip_joint"/>
    <jointactuatorfrc name="RR_thigh_torque" joint="RR_thigh_joint"/>
    <jointactuatorfrc name="RR_calf_torque" joint="RR_calf_joint"/>
    <framequat name="imu_quat" objtype="site" objname="imu"/>
    <gyro name="imu_gyro" site="imu"/>
    <velocimeter name="imu_linvel" site="imu"/>
  </sensor>
</mujoco>
