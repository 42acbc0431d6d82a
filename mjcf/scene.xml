<mujoco model="elgar_cellist">
  <include file="common.xml" />
  <include file="body.xml" />
  <include file="cello.xml" />
  <include file="bow.xml" />
  <worldbody>
    <light name="key" pos="-1.2 -1.6 2.8" dir="0.4 0.55 -0.73" diffuse="0.8 0.78 0.74" castshadow="false" />
    <light name="fill" pos="1.5 -1.0 2.2" dir="-0.55 0.4 -0.73" diffuse="0.35 0.37 0.42" castshadow="false" />
    <geom name="room/floor" type="plane" size="4 4 0.05" material="floor" class="room" />
    <geom name="room/seat" type="box" pos="-0.09 0.7 0.485" size="0.22 0.14 0.02" material="chair" class="room" />
    <geom name="room/chair_leg0" type="cylinder" fromto="-0.28 0.59 0 -0.28 0.59 0.465" size="0.018" material="chair" class="visual" />
    <geom name="room/chair_leg1" type="cylinder" fromto="-0.28 0.81 0 -0.28 0.81 0.465" size="0.018" material="chair" class="visual" />
    <geom name="room/chair_leg2" type="cylinder" fromto="0.1 0.59 0 0.1 0.59 0.465" size="0.018" material="chair" class="visual" />
    <geom name="room/chair_leg3" type="cylinder" fromto="0.1 0.81 0 0.1 0.81 0.465" size="0.018" material="chair" class="visual" />
    <camera name="front" pos="0.05 -1.95 1.05" xyaxes="0.99975318 0.02221674 0 -0.00264637 0.11908683 0.99288032" fovy="45" />
    <camera name="left_hand" pos="0.42 -0.28 1.08" xyaxes="0.86120746 0.50825358 0 0 0 1" fovy="40" />
    <camera name="bow" pos="-0.32 -0.4 0.92" xyaxes="0.83957016 -0.54325128 0 0.17749759 0.27431445 0.94511702" fovy="40" />
  </worldbody>
</mujoco>
