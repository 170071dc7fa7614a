<!--
  Fixed part of the snakemj scene: options, defaults, visuals, floor, light.
  snakemj.model.mjcf adds the n links, the joint actuators, the ground model
  (contact pairs or viscous site actuators) and the sensors in a loop.
  Units: SI (m, kg, s, rad inside the compiled model).
-->
<mujoco model="snakemj">
  <compiler angle="radian" autolimits="true"/>
  <!-- Planar robot, no gravity: the ground acts only through the friction law. -->
  <option gravity="0 0 0" cone="elliptic" jacobian="dense" integrator="RK4" timestep="0.002">
    <flag energy="disable"/>
  </option>
  <size memory="4M"/>
  <visual>
    <global offwidth="1280" offheight="720"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.6 0.6 0.6" specular="0.1 0.1 0.1"/>
    <quality shadowsize="4096"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.86 0.88 0.9" rgb2="0.72 0.75 0.78"
             width="512" height="512" mark="edge" markrgb="0.55 0.58 0.62"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true" reflectance="0.05"/>
    <material name="link" rgba="0.18 0.55 0.34 1"/>
    <material name="head" rgba="0.85 0.45 0.15 1"/>
  </asset>
  <default>
    <default class="snake">
      <joint type="hinge" axis="0 0 1" damping="0" armature="0" limited="false"/>
      <geom type="capsule" contype="0" conaffinity="0" group="1"/>
      <site type="sphere" size="0.02" rgba="1 1 1 0.6" group="4"/>
      <!-- No ctrlrange, forcerange or actrange anywhere: nothing is limited. -->
      <general ctrllimited="false" forcelimited="false"/>
    </default>
    <default class="contact">
      <!-- Collision capsules: invisible, collide only through explicit pairs. -->
      <geom type="capsule" contype="0" conaffinity="0" group="3" rgba="0.9 0.2 0.2 0.3"/>
    </default>
  </default>
  <worldbody>
    <light name="sun" pos="0 0 30" dir="0 0 -1" directional="true" diffuse="0.5 0.5 0.5"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="0" conaffinity="0"/>
  </worldbody>
</mujoco>
