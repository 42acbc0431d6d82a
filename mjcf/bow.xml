<mujoco>
  <worldbody>
    <body name="bow/bow">
      <freejoint name="bow/bow" />
      <geom name="bow/hair" type="capsule" fromto="0 0 0 0.75 0 0" size="0.001" material="hair" class="bow" />
      <geom name="bow/stick" type="capsule" fromto="-0.03 0 0.022 0.762 0 0.01" size="0.0055" material="stick" class="bow" />
      <geom name="bow/hair_ribbon" type="box" pos="0.375 0 0" size="0.375 0.0055 0.001" material="hair" class="visual" />
      <geom name="bow/frog" type="box" pos="0 0 0.011" size="0.045 0.01 0.012" material="ebony" class="visual" />
      <geom name="bow/head" type="box" pos="0.756 0 0.005" size="0.008 0.005 0.008" material="stick" class="visual" />
      <site name="bow/frog" pos="0 0 0" size="0.004" group="4" />
      <site name="bow/tip" pos="0.75 0 0" size="0.004" group="4" />
    </body>
  </worldbody>
</mujoco>
