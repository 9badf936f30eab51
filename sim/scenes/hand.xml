<!-- The default scene: the Allegro hand mounted upright (fingers along +z, palm facing +x),
     lights and a floor well below the hand. The hand (urdf/) and the scenario's objects are
     attached by qpfinger.simulation.World at run time. -->
<mujoco model="qpfinger_hand_scene">
  <compiler angle="radian"/>
  <option timestep="0.001" gravity="0 0 -9.81" integrator="implicitfast" cone="elliptic"
          impratio="10" noslip_iterations="4"/>
  <visual>
    <global offwidth="960" offheight="720"/>
    <headlight ambient="0.3 0.3 0.3" diffuse="0.5 0.5 0.5"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.25 0.28 0.32" rgb2="0.18 0.2 0.23"
             width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="8 8" reflectance="0.1"/>
  </asset>
  <worldbody>
    <light name="key" pos="0.4 -0.3 0.6" dir="-0.5 0.4 -0.6" directional="true"/>
    <light name="fill" pos="-0.3 0.4 0.5" dir="0.4 -0.4 -0.5" directional="true" diffuse="0.3 0.3 0.3"/>
    <geom name="floor" type="plane" pos="0 0 -0.25" size="0.5 0.5 0.01" material="grid"
          contype="2" conaffinity="3"/>
    <frame name="hand_mount" pos="0 0 0"/>
    <camera name="side" pos="0.32 -0.32 0.22" xyaxes="0.707 0.707 0 -0.3 0.3 0.9"/>
  </worldbody>
</mujoco>
