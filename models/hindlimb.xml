<!-- mjx_mouse: mouse hindlimbs on a split-belt treadmill (SI units: m, kg, s, rad).
  Pelvis welded to the world (fixed spine, Jensen et al. 2020); per leg hip, knee and ankle
  hinges in the sagittal plane. Segment lengths and masses: muscle_and_body.md section 7
  (OpenSim / libnmm: femur 14-16 mm, tibia 18-19 mm, foot ~10 mm; 0.44 / 0.22 / 0.06 g).
  Joint angle convention = farms yaml (Webots) convention used by the muscle geometry:
    hip   + = flexion (femur swings forward), range -50..50 deg
    knee  - = flexion (tibia swings back),     range -150..-45 deg
    ankle + = dorsiflexion (toes up),          range -50..50 deg
  Zero pose: femur vertical down, tibia in line with femur, foot perpendicular to tibia
  pointing forward.  World frame: x forward (walking direction), y left, z up.
  Belts: boxes on slide joints whose velocity is overwritten and position re-centred before
  every step (mjx_notes.md: the belt design MJX honours); only explicit toe<->belt pairs
  collide. -->
<mujoco model="mouse_hindlimbs">
  <compiler angle="degree" autolimits="true"/>
  <option timestep="0.00025" integrator="Euler" cone="pyramidal" jacobian="dense"
          iterations="4" ls_iterations="8">
    <flag eulerdamp="disable"/>
  </option>
  <size memory="1M"/>
  <visual>
    <global offwidth="640" offheight="480"/>
    <map znear="0.001" zfar="2"/>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.6 0.6 0.6"/>
  </visual>
  <default>
    <joint type="hinge" axis="0 -1 0" damping="2e-7" armature="2e-9" limited="true"
           solreflimit="0.001 1" solimplimit="0.95 0.99 0.001"/>
    <geom contype="0" conaffinity="0" rgba="0.85 0.75 0.65 1"/>
  </default>
  <asset>
    <texture name="belt_tex" type="2d" builtin="checker" rgb1="0.15 0.15 0.15"
             rgb2="0.35 0.35 0.35" width="64" height="64"/>
    <material name="belt_mat" texture="belt_tex" texrepeat="40 2"/>
  </asset>
  <worldbody>
    <light name="key" pos="0 -0.2 0.2" dir="0 1 -1" directional="true"/>
    <camera name="side" pos="0.0 -0.16 0.02" xyaxes="1 0 0 0 0.12 1" fovy="30"/>
    <!-- Pelvis fixed in space at the hip height. -->
    <body name="pelvis" pos="0 0 0.027">
      <geom name="pelvis" type="capsule" fromto="0.004 -0.007 0 0.004 0.007 0" size="0.0025"
            mass="0.0004"/>
      <body name="femur_l" pos="0 0.0065 0">
        <joint name="hip_l" range="-50 50"/>
        <geom name="femur_l" type="capsule" fromto="0 0 0 0 0 -0.0150" size="0.0011" mass="0.00044"/>
        <body name="tibia_l" pos="0 0 -0.0150">
          <joint name="knee_l" range="-150 -45"/>
          <geom name="tibia_l" type="capsule" fromto="0 0 0 0 0 -0.0185" size="0.0008" mass="0.00022"/>
          <body name="foot_l" pos="0 0 -0.0185">
            <joint name="ankle_l" range="-50 50"/>
            <geom name="foot_l" type="capsule" fromto="0 0 0 0.0095 0 0" size="0.0006" mass="0.00006"/>
            <geom name="toe_l" type="sphere" pos="0.0095 0 0" size="0.0007" mass="0.000001"
                  rgba="0.9 0.3 0.3 1"/>
            <site name="toe_l" pos="0.0095 0 0" size="0.0003"/>
          </body>
        </body>
      </body>
      <body name="femur_r" pos="0 -0.0065 0">
        <joint name="hip_r" range="-50 50"/>
        <geom name="femur_r" type="capsule" fromto="0 0 0 0 0 -0.0150" size="0.0011" mass="0.00044"/>
        <body name="tibia_r" pos="0 0 -0.0150">
          <joint name="knee_r" range="-150 -45"/>
          <geom name="tibia_r" type="capsule" fromto="0 0 0 0 0 -0.0185" size="0.0008" mass="0.00022"/>
          <body name="foot_r" pos="0 0 -0.0185">
            <joint name="ankle_r" range="-50 50"/>
            <geom name="foot_r" type="capsule" fromto="0 0 0 0.0095 0 0" size="0.0006" mass="0.00006"/>
            <geom name="toe_r" type="sphere" pos="0.0095 0 0" size="0.0007" mass="0.000001"
                  rgba="0.3 0.3 0.9 1"/>
            <site name="toe_r" pos="0.0095 0 0" size="0.0003"/>
          </body>
        </body>
      </body>
    </body>
    <!-- Treadmill belts: top surface at z = 0; moved backwards (-x) at the belt speed. -->
    <body name="belt_l" pos="0 0.0065 -0.003">
      <joint name="belt_l" type="slide" axis="1 0 0" limited="false" damping="0" armature="0"/>
      <geom name="belt_l" type="box" size="0.15 0.0045 0.003" mass="0.05" material="belt_mat"/>
    </body>
    <body name="belt_r" pos="0 -0.0065 -0.003">
      <joint name="belt_r" type="slide" axis="1 0 0" limited="false" damping="0" armature="0"/>
      <geom name="belt_r" type="box" size="0.15 0.0045 0.003" mass="0.05" material="belt_mat"/>
    </body>
  </worldbody>
  <contact>
    <pair name="toe_belt_l" geom1="toe_l" geom2="belt_l" condim="3" friction="1.5 1.5"
          solref="0.002 1" solimp="0.95 0.99 0.0002"/>
    <pair name="toe_belt_r" geom1="toe_r" geom2="belt_r" condim="3" friction="1.5 1.5"
          solref="0.002 1" solimp="0.95 0.99 0.0002"/>
  </contact>
  <keyframe>
    <!-- hip 30 deg, knee -110 deg, ankle 30 deg on both legs: toes just above the belts. -->
    <key name="init" qpos="0.5236 -1.9199 0.5236 0.5236 -1.9199 0.5236 0 0"/>
  </keyframe>
  <sensor>
    <framepos name="toe_l_pos" objtype="site" objname="toe_l"/>
    <framepos name="toe_r_pos" objtype="site" objname="toe_r"/>
  </sensor>
</mujoco>
