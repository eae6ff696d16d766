<!--
  A four-axis SCARA robot of the 400 mm-reach class (Yamaha YK400XE class).
  J1, J2: revolute about vertical axes, arms 225 mm + 175 mm; J3: prismatic quill (positive =
  down), 150 mm stroke; J4: tool roll. Link masses add up to about 18 kg with the base.
  Reflected rotor inertia (armature), viscous damping and Coulomb friction (frictionloss) are
  written by scara_gym from its parameter dataclasses at load time, as are the servo gains and
  torque limits of the actuators; the values below are placeholders that the code overwrites.
-->
<mujoco model="scara_yk400">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.00104166667" integrator="implicitfast" gravity="0 0 -9.81">
    <flag energy="disable"/>
  </option>

  <visual>
    <global offwidth="640" offheight="480" azimuth="135" elevation="-25"/>
    <quality shadowsize="2048"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.6 0.6 0.6" specular="0.1 0.1 0.1"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.84 0.86" rgb2="0.74 0.76 0.78"
             width="512" height="512" mark="edge" markrgb="0.6 0.6 0.6"/>
    <material name="floor" texture="grid" texrepeat="8 8" reflectance="0.05"/>
    <material name="body" rgba="0.93 0.93 0.95 1"/>
    <material name="cover" rgba="0.15 0.35 0.75 1"/>
    <material name="metal" rgba="0.55 0.57 0.6 1"/>
    <material name="table" rgba="0.45 0.32 0.22 1"/>
    <material name="part" rgba="0.9 0.55 0.1 1"/>
    <material name="obstacle" rgba="0.8 0.15 0.15 0.85"/>
  </asset>

  <default>
    <geom contype="0" conaffinity="0" condim="3"/>
    <!-- dry friction (frictionloss) as a constraint with a 5 ms time constant: MuJoCo's
         default 20 ms lets a slow joint slip at a fraction of its friction (J4 at the study's
         V = 3 % drew 35 % of it); 5 ms is above twice the 960 Hz step -->
    <joint limited="true" solreffriction="0.005 1"/>
    <default class="collider">
      <geom contype="1" conaffinity="2" solref="0.02 1" solimp="0.9 0.95 0.002"/>
    </default>
  </default>

  <worldbody>
    <light name="key" pos="0.6 -0.6 1.6" dir="-0.4 0.4 -1" diffuse="0.7 0.7 0.7" castshadow="true"/>
    <geom name="floor" type="plane" size="1.2 1.2 0.05" material="floor"/>
    <camera name="overview" pos="0.95 -0.95 0.95" xyaxes="0.707 0.707 0 -0.35 0.35 0.87" fovy="45"/>
    <camera name="top" pos="0.2 0 1.6" xyaxes="1 0 0 0 1 0" fovy="45"/>

    <!-- work tables at the taught pick and place points -->
    <geom name="pick_table" type="box" pos="0.26 -0.25 0.08" size="0.06 0.06 0.08" material="table"/>
    <geom name="place_table" type="box" pos="-0.02 0.26 0.08" size="0.06 0.06 0.08" material="table"/>

    <!-- an object that faults may place on the cycle's path (parked out of reach otherwise) -->
    <body name="obstacle" mocap="true" pos="2 2 -1">
      <geom name="obstacle" class="collider" type="box" size="0.03 0.03 0.12" material="obstacle"
            conaffinity="1" contype="2" solref="0.05 1" solimp="0.5 0.95 0.02"/>
    </body>

    <!-- base column, fixed: 8.5 kg -->
    <body name="base" pos="0 0 0">
      <inertial pos="0 0 0.15" mass="8.5" diaginertia="0.12 0.12 0.04"/>
      <geom name="base_plate" type="box" pos="0 0 0.01" size="0.11 0.11 0.01" material="metal"/>
      <geom name="base_column" type="cylinder" pos="0 0 0.17" size="0.07 0.16" material="body"/>

      <!-- J1 and the first arm (225 mm): 4.5 kg -->
      <body name="arm1" pos="0 0 0.35">
        <joint name="J1" type="hinge" axis="0 0 1" range="-2.3038 2.3038"/>
        <inertial pos="0.11 0 0.02" mass="4.5" diaginertia="0.004 0.024 0.025"/>
        <geom name="arm1_hub" type="cylinder" pos="0 0 0.02" size="0.075 0.04" material="cover"/>
        <geom name="arm1_link" type="box" pos="0.1125 0 0.03" size="0.1125 0.055 0.03" material="body"/>

        <!-- J2 and the second arm (175 mm) with the J3/J4 drive unit: 3.0 kg -->
        <body name="arm2" pos="0.225 0 0.06">
          <joint name="J2" type="hinge" axis="0 0 1" range="-2.5307 2.5307"/>
          <inertial pos="0.09 0 0.03" mass="3.0" diaginertia="0.002 0.011 0.012"/>
          <geom name="arm2_hub" type="cylinder" pos="0 0 0.02" size="0.06 0.04" material="cover"/>
          <geom name="arm2_link" type="box" pos="0.0875 0 0.03" size="0.0875 0.045 0.025" material="body"/>
          <geom name="arm2_cover" type="box" pos="0.14 0 0.1" size="0.06 0.045 0.07" material="cover"/>

          <!-- J3: the ball-screw quill, 150 mm stroke, positive down: 1.2 kg -->
          <body name="quill" pos="0.175 0 0">
            <joint name="J3" type="slide" axis="0 0 -1" range="0 0.15"/>
            <inertial pos="0 0 0.05" mass="1.2" diaginertia="0.004 0.004 0.0001"/>
            <geom name="quill_shaft" class="collider" type="cylinder" pos="0 0 0.05" size="0.012 0.16" material="metal"/>

            <!-- J4: tool roll at the quill's lower end: 0.3 kg flange and gripper -->
            <body name="tool" pos="0 0 -0.11">
              <joint name="J4" type="hinge" axis="0 0 1" range="-6.2832 6.2832"/>
              <inertial pos="0 0 -0.02" mass="0.3" diaginertia="0.0003 0.0003 0.0002"/>
              <geom name="flange" class="collider" type="cylinder" pos="0 0 -0.01" size="0.03 0.01" material="metal"/>
              <geom name="finger_a" type="box" pos="0.018 0 -0.04" size="0.006 0.012 0.02" material="metal"/>
              <geom name="finger_b" type="box" pos="-0.018 0 -0.04" size="0.006 0.012 0.02" material="metal"/>
              <site name="tcp" pos="0 0 -0.06" size="0.005"/>

              <!-- the payload (mass and inertia set per episode, 0-4 kg) -->
              <body name="payload" pos="0 0 -0.07">
                <inertial pos="0 0 0" mass="1.0" diaginertia="0.0004 0.0004 0.0004"/>
                <geom name="payload" type="box" size="0.02 0.02 0.02" material="part"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <!-- Drive servo loops: force = act - kp*q - kv*qdot, where act = kp*q_ref + kv*qdot_ref +
       feedforward is the drive's command, interpolated linearly between the controller's command
       instants (act integrates ctrl, the command's slope). kp, kv and the force limit come from
       scara_gym.servo at load time. -->
  <actuator>
    <general name="J1" joint="J1" dyntype="integrator" gainprm="1" biastype="affine" biasprm="0 -1 -1" forcerange="-1 1"/>
    <general name="J2" joint="J2" dyntype="integrator" gainprm="1" biastype="affine" biasprm="0 -1 -1" forcerange="-1 1"/>
    <general name="J3" joint="J3" dyntype="integrator" gainprm="1" biastype="affine" biasprm="0 -1 -1" forcerange="-1 1"/>
    <general name="J4" joint="J4" dyntype="integrator" gainprm="1" biastype="affine" biasprm="0 -1 -1" forcerange="-1 1"/>
    <!-- the drives' speed limits: one-sided brakes, force = -k (qdot - w_limit) clamped to
         [-F, 0] going up and = -k (qdot + w_limit) clamped to [0, F] going down; k, w_limit
         and F come from scara_gym.motor.motor_bank at load time -->
    <general name="J1_speed_limit_up" joint="J1" gainprm="0" biastype="affine" biasprm="0 0 0" forcerange="-1 0"/>
    <general name="J1_speed_limit_down" joint="J1" gainprm="0" biastype="affine" biasprm="0 0 0" forcerange="0 1"/>
    <general name="J2_speed_limit_up" joint="J2" gainprm="0" biastype="affine" biasprm="0 0 0" forcerange="-1 0"/>
    <general name="J2_speed_limit_down" joint="J2" gainprm="0" biastype="affine" biasprm="0 0 0" forcerange="0 1"/>
    <general name="J3_speed_limit_up" joint="J3" gainprm="0" biastype="affine" biasprm="0 0 0" forcerange="-1 0"/>
    <general name="J3_speed_limit_down" joint="J3" gainprm="0" biastype="affine" biasprm="0 0 0" forcerange="0 1"/>
    <general name="J4_speed_limit_up" joint="J4" gainprm="0" biastype="affine" biasprm="0 0 0" forcerange="-1 0"/>
    <general name="J4_speed_limit_down" joint="J4" gainprm="0" biastype="affine" biasprm="0 0 0" forcerange="0 1"/>
  </actuator>

  <sensor>
    <jointpos name="q_J1" joint="J1"/>
    <jointpos name="q_J2" joint="J2"/>
    <jointpos name="q_J3" joint="J3"/>
    <jointpos name="q_J4" joint="J4"/>
    <jointvel name="qd_J1" joint="J1"/>
    <jointvel name="qd_J2" joint="J2"/>
    <jointvel name="qd_J3" joint="J3"/>
    <jointvel name="qd_J4" joint="J4"/>
    <jointactuatorfrc name="tau_J1" joint="J1"/>
    <jointactuatorfrc name="tau_J2" joint="J2"/>
    <jointactuatorfrc name="tau_J3" joint="J3"/>
    <jointactuatorfrc name="tau_J4" joint="J4"/>
  </sensor>
</mujoco>
