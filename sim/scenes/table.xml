<!-- The hand above a table: for scenarios whose free objects rest on a surface. -->
<mujoco model="qpfinger_table_scene">
  <compiler angle="radian"/>
  <option timestep="0.001" gravity="0 0 -9.81" integrator="implicitfast" cone="elliptic"
          impratio="10" noslip_iterations="4"/>
  <visual>
    <global offwidth="960" offheight="720"/>
    <headlight ambient="0.3 0.3 0.3" diffuse="0.5 0.5 0.5"/>
  </visual>
  <worldbody>
    <light name="key" pos="0.4 -0.3 0.6" dir="-0.5 0.4 -0.6" directional="true"/>
    <geom name="table" type="box" pos="0.1 0 -0.12" size="0.15 0.15 0.01" rgba="0.55 0.45 0.35 1"
          contype="2" conaffinity="3" friction="0.8 0.005 0.0001"/>
    <frame name="hand_mount" pos="0 0 0"/>
    <camera name="side" pos="0.32 -0.32 0.22" xyaxes="0.707 0.707 0 -0.3 0.3 0.9"/>
  </worldbody>
</mujoco>
