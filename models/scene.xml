<!--
  Viewing scene for the turntable: floor, lights, sky and a 3/4 camera around models/turntable.xml.
  The simulation itself loads turntable.xml alone (no floor is needed: the base is fixed to the world).
  View: python -m mujoco.viewer --mjcf models/scene.xml
-->
<mujoco model="turntable scene">
  <include file="turntable.xml"/>

  <statistic center="0 0 0.25" extent="0.7"/>

  <visual>
    <headlight diffuse="0.5 0.5 0.5" ambient="0.25 0.25 0.25" specular="0 0 0"/>
    <rgba haze="0.15 0.25 0.35 1"/>
    <!-- Default free camera: a 3/4 view from the south-east (same as testbench.render_model). -->
    <global azimuth="135" elevation="-25"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.35 0.5 0.65" rgb2="0 0 0" width="512" height="3072"/>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.25 0.28 0.31"
             rgb2="0.18 0.2 0.22" markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5" reflectance="0.15"/>
  </asset>

  <worldbody>
    <light name="key" pos="0.8 -1.0 1.6" dir="-0.45 0.55 -0.7" directional="true" castshadow="true"/>
    <light name="fill" pos="-1.0 0.6 1.2" dir="0.6 -0.35 -0.7" directional="true" castshadow="false"
           diffuse="0.3 0.3 0.3"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="groundplane" contype="0" conaffinity="0"/>
  </worldbody>
</mujoco>
