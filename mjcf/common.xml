<mujoco>
  <compiler angle="radian" meshdir="." autolimits="true" boundmass="1e-4" boundinertia="1e-9" />
  <option timestep="0.002" gravity="0 0 -9.81" />
  <visual>
    <global offwidth="1920" offheight="1080" />
    <quality shadowsize="0" />
    <headlight ambient="0.35 0.35 0.35" diffuse="0.4 0.4 0.4" />
  </visual>
  <default>
    <geom condim="1" solref="0.005 1" margin="0" />
    <default class="body">
      <geom contype="1" conaffinity="14" group="0" />
    </default>
    <default class="cello">
      <geom contype="2" conaffinity="5" group="0" />
    </default>
    <default class="cello_collision">
      <geom contype="2" conaffinity="5" group="3" />
    </default>
    <default class="bow">
      <geom contype="4" conaffinity="3" group="0" />
    </default>
    <default class="room">
      <geom contype="8" conaffinity="1" group="0" />
    </default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="0" />
    </default>
  </default>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.42 0.48 0.55" rgb2="0.08 0.09 0.11" width="256" height="256" />
    <texture name="floor" type="2d" builtin="checker" rgb1="0.33 0.30 0.27" rgb2="0.29 0.26 0.24" width="512" height="512" />
    <material name="floor" texture="floor" texrepeat="6 6" reflectance="0.05" />
    <material name="skin" rgba="0.86 0.70 0.60 1" specular="0.3" />
    <material name="cloth" rgba="0.18 0.20 0.26 1" specular="0.3" />
    <material name="spruce" rgba="0.72 0.40 0.16 1" specular="0.3" />
    <material name="ebony" rgba="0.07 0.06 0.06 1" specular="0.3" />
    <material name="maple" rgba="0.85 0.72 0.52 1" specular="0.3" />
    <material name="steel" rgba="0.78 0.78 0.74 1" specular="0.3" />
    <material name="hair" rgba="0.93 0.91 0.84 1" specular="0.3" />
    <material name="stick" rgba="0.32 0.17 0.08 1" specular="0.3" />
    <material name="chair" rgba="0.25 0.17 0.12 1" specular="0.3" />
    <material name="collision" rgba="0.2 0.6 0.9 0.3" specular="0.3" />
  </asset>
</mujoco>
