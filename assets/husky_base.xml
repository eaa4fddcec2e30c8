<!--
  Base of the Husky Carbon ramp scene: everything that is not a robot or ramp number.

  wair_gym.model.builder loads this file with MjSpec.from_file and adds the torso, legs, thrusters,
  sensors, ground geoms and the home keyframe from HuskyParams and RampConfig. Nothing here repeats
  a number of the parameter set; the few physical constants below (armature, passive damping) are
  not in HuskyParams and are justified where they are set.
-->
<mujoco model="husky_carbon_ramp">
  <!-- Every body gets an explicit inertial from the parameters, so geoms carry no mass. -->
  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>

  <!--
    timestep 2 ms: the stiffest element is a leg joint under PD (kp 40 N m/rad on about 0.01 kg m^2
    of reflected link and rotor inertia, a natural period near 0.1 s) and foot contacts with the
    default 20 ms time constant, which wants at least 4-5 steps per contact time constant.
    implicitfast integrates the actuators' velocity feedback (kv) implicitly so the PD damping stays
    stable at this step.
    cone elliptic: the friction limit is the true Coulomb circle |f_t| <= mu f_n, not a pyramid
    that under-estimates mu along the diagonals.
    Friction creep: MuJoCo's friction is a soft constraint, so a foot loaded inside its friction
    cone still slides slowly (with the defaults about 1 cm/s for this robot on a 15 deg slope at
    mu 0.35, where tan(alpha) = 0.27 says it must hold). The noslip post-pass removes that residual
    slip without touching the cone itself, so feet beyond their cone still slide as Coulomb says;
    3 iterations bring the creep to zero within measurement. impratio 3 stiffens the friction rows
    a little in the main solve (less left for noslip); much larger values (100) made the light legs
    chatter on their contacts here.
    Newton with a tight tolerance: a few well-converged iterations per step are cheaper than many
    loose PGS sweeps, and an unconverged friction solution also creeps.
  -->
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="3"
          noslip_iterations="3" solver="Newton" iterations="50" ls_iterations="20"
          tolerance="1e-10"/>
  <size memory="4M"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <rgba haze="0.15 0.25 0.35 1"/>
    <global azimuth="135" elevation="-20" offwidth="1280" offheight="720"/>
  </visual>

  <asset>
    <texture name="skybox" type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0"
             width="64" height="384"/>
    <texture name="grid" type="2d" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4"
             rgb2="0.1 0.2 0.3" markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="ground" texture="grid" texrepeat="5 5" texuniform="true" reflectance="0.1"/>
    <material name="incline" texture="grid" texrepeat="5 5" texuniform="true"
              rgba="0.9 0.8 0.7 1"/>
    <material name="carbon" rgba="0.15 0.15 0.17 1" specular="0.5" shininess="0.5"/>
    <material name="housing" rgba="0.85 0.45 0.1 1"/>
    <material name="link" rgba="0.6 0.6 0.65 1"/>
    <material name="foot" rgba="0.1 0.1 0.1 1"/>
    <material name="edf" rgba="0.2 0.5 0.9 0.8"/>
  </asset>

  <default>
    <default class="husky">
      <!--
        Leg joints. armature 0.005 kg m^2 is the reflected rotor inertia of the drive: an
        Antigravity 4006 rotor of roughly 6e-6 kg m^2 through a 30:1 harmonic drive (x 900).
        damping 0.02 N m s/rad is the drive's own viscous loss; it is small beside the PD's kd so
        the commanded gains stay the ones that act.
      -->
      <joint type="hinge" armature="0.005" damping="0.02" limited="true"/>
      <site group="4" rgba="0.9 0.1 0.1 0.5"/>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" density="0"/>
      </default>
      <default class="collision">
        <!-- The robot collides with the ground only (conaffinity 0: no self-collision). condim 3:
             sliding friction, no torsional or rolling resistance. -->
        <geom contype="1" conaffinity="0" group="3" condim="3" density="0" priority="0"
              friction="1.0 0.005 0.0001" rgba="0.5 0.5 0.5 0.3"/>
        <default class="foot">
          <geom type="sphere" material="foot" group="2"/>
        </default>
      </default>
    </default>
    <default class="ground">
      <!-- priority 1 above the robot's 0: MuJoCo then uses the ground's friction for every
           robot-ground contact instead of the larger of the two, so RampConfig.mu is what acts. -->
      <geom type="box" contype="0" conaffinity="1" condim="3" priority="1" group="0"/>
    </default>
  </default>

  <worldbody>
    <light name="sun" pos="0 0 6" dir="0 0 -1" directional="true" diffuse="0.6 0.6 0.6"
           castshadow="true"/>
  </worldbody>
</mujoco>
