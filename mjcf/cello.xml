<mujoco>
  <worldbody>
    <body name="cello/cello">
      <geom name="cello/body" type="mesh" mesh="cello_body" material="spruce" class="visual" />
      <geom name="cello/bridge" type="mesh" mesh="cello_bridge" material="maple" class="cello" />
      <geom name="cello/endpin" type="mesh" mesh="cello_endpin" material="steel" class="cello" />
      <geom name="cello/fingerboard" type="mesh" mesh="cello_fingerboard" material="ebony" class="cello" />
      <geom name="cello/neck" type="mesh" mesh="cello_neck" material="maple" class="cello" />
      <geom name="cello/scroll" type="mesh" mesh="cello_scroll" material="maple" class="cello" />
      <geom name="cello/tailpiece" type="mesh" mesh="cello_tailpiece" material="ebony" class="cello" />
      <geom name="cello/body_part00" type="mesh" mesh="cello_body_part00" material="collision" class="cello_collision" />
      <geom name="cello/body_part01" type="mesh" mesh="cello_body_part01" material="collision" class="cello_collision" />
      <geom name="cello/body_part02" type="mesh" mesh="cello_body_part02" material="collision" class="cello_collision" />
      <geom name="cello/body_part03" type="mesh" mesh="cello_body_part03" material="collision" class="cello_collision" />
      <geom name="cello/body_part04" type="mesh" mesh="cello_body_part04" material="collision" class="cello_collision" />
      <geom name="cello/body_part05" type="mesh" mesh="cello_body_part05" material="collision" class="cello_collision" />
      <geom name="cello/body_part06" type="mesh" mesh="cello_body_part06" material="collision" class="cello_collision" />
      <geom name="cello/body_part07" type="mesh" mesh="cello_body_part07" material="collision" class="cello_collision" />
      <geom name="cello/body_part08" type="mesh" mesh="cello_body_part08" material="collision" class="cello_collision" />
      <geom name="cello/body_part09" type="mesh" mesh="cello_body_part09" material="collision" class="cello_collision" />
      <geom name="cello/body_part10" type="mesh" mesh="cello_body_part10" material="collision" class="cello_collision" />
      <geom name="cello/body_part11" type="mesh" mesh="cello_body_part11" material="collision" class="cello_collision" />
      <geom name="cello/body_part12" type="mesh" mesh="cello_body_part12" material="collision" class="cello_collision" />
      <geom name="cello/body_part13" type="mesh" mesh="cello_body_part13" material="collision" class="cello_collision" />
      <geom name="cello/body_part14" type="mesh" mesh="cello_body_part14" material="collision" class="cello_collision" />
      <geom name="cello/body_part15" type="mesh" mesh="cello_body_part15" material="collision" class="cello_collision" />
      <geom name="cello/body_part16" type="mesh" mesh="cello_body_part16" material="collision" class="cello_collision" />
      <geom name="cello/body_part17" type="mesh" mesh="cello_body_part17" material="collision" class="cello_collision" />
      <geom name="cello/body_part18" type="mesh" mesh="cello_body_part18" material="collision" class="cello_collision" />
      <geom name="cello/body_part19" type="mesh" mesh="cello_body_part19" material="collision" class="cello_collision" />
      <geom name="cello/body_part20" type="mesh" mesh="cello_body_part20" material="collision" class="cello_collision" />
      <geom name="cello/body_part21" type="mesh" mesh="cello_body_part21" material="collision" class="cello_collision" />
      <geom name="cello/body_part22" type="mesh" mesh="cello_body_part22" material="collision" class="cello_collision" />
      <geom name="cello/body_part23" type="mesh" mesh="cello_body_part23" material="collision" class="cello_collision" />
      <geom name="cello/body_part24" type="mesh" mesh="cello_body_part24" material="collision" class="cello_collision" />
      <geom name="cello/body_part25" type="mesh" mesh="cello_body_part25" material="collision" class="cello_collision" />
      <geom name="cello/body_part26" type="mesh" mesh="cello_body_part26" material="collision" class="cello_collision" />
      <geom name="cello/body_part27" type="mesh" mesh="cello_body_part27" material="collision" class="cello_collision" />
      <geom name="cello/body_part28" type="mesh" mesh="cello_body_part28" material="collision" class="cello_collision" />
      <geom name="cello/string_C" type="capsule" fromto="0.0445056 0.4774554 1.2722258 -0.0018903 0.1019601 0.6892211" size="0.000875" material="steel" class="cello" />
      <site name="cello/nut_C" pos="0.0445056 0.4774554 1.2722258" size="0.002" group="4" />
      <site name="cello/bridge_C" pos="-0.0018903 0.1019601 0.6892211" size="0.002" group="4" />
      <geom name="cello/string_G" type="capsule" fromto="0.0526344 0.4772602 1.2718276 0.0137461 0.0958801 0.6913347" size="0.000675" material="steel" class="cello" />
      <site name="cello/nut_G" pos="0.0526344 0.4772602 1.2718276" size="0.002" group="4" />
      <site name="cello/bridge_G" pos="0.0137461 0.0958801 0.6913347" size="0.002" group="4" />
      <geom name="cello/string_D" type="capsule" fromto="0.0607633 0.4770651 1.2714295 0.0311036 0.0965943 0.69034" size="0.000525" material="steel" class="cello" />
      <site name="cello/nut_D" pos="0.0607633 0.4770651 1.2714295" size="0.002" group="4" />
      <site name="cello/bridge_D" pos="0.0311036 0.0965943 0.69034" size="0.002" group="4" />
      <geom name="cello/string_A" type="capsule" fromto="0.0688921 0.4768699 1.2710313 0.0467779 0.1039818 0.6864755" size="0.0004" material="steel" class="cello" />
      <site name="cello/nut_A" pos="0.0688921 0.4768699 1.2710313" size="0.002" group="4" />
      <site name="cello/bridge_A" pos="0.0467779 0.1039818 0.6864755" size="0.002" group="4" />
    </body>
  </worldbody>
  <asset>
    <mesh name="cello_body" file="assets/cello_body.obj" />
    <mesh name="cello_bridge" file="assets/cello_bridge.obj" />
    <mesh name="cello_endpin" file="assets/cello_endpin.obj" />
    <mesh name="cello_fingerboard" file="assets/cello_fingerboard.obj" />
    <mesh name="cello_neck" file="assets/cello_neck.obj" />
    <mesh name="cello_scroll" file="assets/cello_scroll.obj" />
    <mesh name="cello_tailpiece" file="assets/cello_tailpiece.obj" />
    <mesh name="cello_body_part00" file="assets/cello_body_part00.obj" />
    <mesh name="cello_body_part01" file="assets/cello_body_part01.obj" />
    <mesh name="cello_body_part02" file="assets/cello_body_part02.obj" />
    <mesh name="cello_body_part03" file="assets/cello_body_part03.obj" />
    <mesh name="cello_body_part04" file="assets/cello_body_part04.obj" />
    <mesh name="cello_body_part05" file="assets/cello_body_part05.obj" />
    <mesh name="cello_body_part06" file="assets/cello_body_part06.obj" />
    <mesh name="cello_body_part07" file="assets/cello_body_part07.obj" />
    <mesh name="cello_body_part08" file="assets/cello_body_part08.obj" />
    <mesh name="cello_body_part09" file="assets/cello_body_part09.obj" />
    <mesh name="cello_body_part10" file="assets/cello_body_part10.obj" />
    <mesh name="cello_body_part11" file="assets/cello_body_part11.obj" />
    <mesh name="cello_body_part12" file="assets/cello_body_part12.obj" />
    <mesh name="cello_body_part13" file="assets/cello_body_part13.obj" />
    <mesh name="cello_body_part14" file="assets/cello_body_part14.obj" />
    <mesh name="cello_body_part15" file="assets/cello_body_part15.obj" />
    <mesh name="cello_body_part16" file="assets/cello_body_part16.obj" />
    <mesh name="cello_body_part17" file="assets/cello_body_part17.obj" />
    <mesh name="cello_body_part18" file="assets/cello_body_part18.obj" />
    <mesh name="cello_body_part19" file="assets/cello_body_part19.obj" />
    <mesh name="cello_body_part20" file="assets/cello_body_part20.obj" />
    <mesh name="cello_body_part21" file="assets/cello_body_part21.obj" />
    <mesh name="cello_body_part22" file="assets/cello_body_part22.obj" />
    <mesh name="cello_body_part23" file="assets/cello_body_part23.obj" />
    <mesh name="cello_body_part24" file="assets/cello_body_part24.obj" />
    <mesh name="cello_body_part25" file="assets/cello_body_part25.obj" />
    <mesh name="cello_body_part26" file="assets/cello_body_part26.obj" />
    <mesh name="cello_body_part27" file="assets/cello_body_part27.obj" />
    <mesh name="cello_body_part28" file="assets/cello_body_part28.obj" />
  </asset>
</mujoco>
