<mujoco>
  <worldbody>
    <body name="body/pelvis" pos="0.00326447 -0.34496635 0.01158452">
      <freejoint name="body/pelvis" />
      <geom name="body/pelvis" type="capsule" fromto="0.05936137 -0.09203808 -0.02631041 -0.0644812 -0.1025292 -0.02204861" size="0.09" material="cloth" class="body" />
      <body name="body/left_hip" pos="0.05936137 -0.09203808 -0.02631041">
        <joint name="body/left_hip" type="ball" />
        <geom name="body/left_thigh" type="capsule" fromto="0 0 0 0.05324112 -0.37142322 -0.01102024" size="0.075" material="cloth" class="body" />
        <body name="body/left_knee" pos="0.05324112 -0.37142322 -0.01102024">
          <joint name="body/left_knee" type="ball" />
          <geom name="body/left_shin" type="capsule" fromto="0 0 0 -0.0437938 -0.3947175 -0.03250732" size="0.055" material="cloth" class="body" />
          <body name="body/left_ankle" pos="-0.0437938 -0.3947175 -0.03250732">
            <joint name="body/left_ankle" type="ball" />
            <geom name="body/left_foot" type="capsule" fromto="0 -0.045 -0.045 0.04671473 -0.045 0.17535812" size="0.025" material="cloth" class="body" />
            <body name="body/left_foot" pos="0.04671473 -0.05636228 0.11535812">
              <joint name="body/left_foot" type="ball" />
            </body>
          </body>
        </body>
      </body>
      <body name="body/right_hip" pos="-0.0644812 -0.1025292 -0.02204861">
        <joint name="body/right_hip" type="ball" />
        <geom name="body/right_thigh" type="capsule" fromto="0 0 0 -0.04285478 -0.3559268 -0.01811274" size="0.075" material="cloth" class="body" />
        <body name="body/right_knee" pos="-0.04285478 -0.3559268 -0.01811274">
          <joint name="body/right_knee" type="ball" />
          <geom name="body/right_shin" type="capsule" fromto="0 0 0 0.01583201 -0.40201197 -0.02086097" size="0.055" material="cloth" class="body" />
          <body name="body/right_ankle" pos="0.01583201 -0.40201197 -0.02086097">
            <joint name="body/right_ankle" type="ball" />
            <geom name="body/right_foot" type="capsule" fromto="0 -0.045 -0.045 -0.03836028 -0.045 0.17616476" size="0.025" material="cloth" class="body" />
            <body name="body/right_foot" pos="-0.03836028 -0.0568312 0.11616476">
              <joint name="body/right_foot" type="ball" />
            </body>
          </body>
        </body>
      </body>
      <body name="body/spine1" pos="-0.00282501 0.10842504 -0.02684356">
        <joint name="body/spine1" type="ball" />
        <geom name="body/spine1" type="capsule" fromto="0 0 0 0.00939853 0.12796608 -0.00532821" size="0.105" material="cloth" class="body" />
        <body name="body/spine2" pos="0.00939853 0.12796608 -0.00532821">
          <joint name="body/spine2" type="ball" />
          <geom name="body/spine2" type="capsule" fromto="0 0 0 -0.01141154 0.05030817 0.02998396" size="0.11" material="cloth" class="body" />
          <body name="body/spine3" pos="-0.01141154 0.05030817 0.02998396">
            <joint name="body/spine3" type="ball" />
            <geom name="body/spine3" type="capsule" fromto="0 0 0 -0.01191402 0.16327934 -0.03357195" size="0.105" material="cloth" class="body" />
            <geom name="body/chest" type="capsule" fromto="0.04564087 0.08389193 -0.00825942 -0.04684701 0.08337844 -0.01442829" size="0.075" material="cloth" class="body" />
            <body name="body/neck" pos="-0.01191402 0.16327934 -0.03357195">
              <joint name="body/neck" type="ball" />
              <geom name="body/neck" type="capsule" fromto="0 0 0 0.02425538 0.15831606 0.0207496" size="0.05" material="skin" class="body" />
              <body name="body/head" pos="0.02425538 0.15831606 0.0207496">
                <joint name="body/head" type="ball" />
                <geom name="body/head" type="capsule" fromto="0 0.03 0.02 0 0.12 0.01" size="0.085" material="skin" class="body" />
                <body name="body/jaw" pos="0 -0.012 0.045">
                  <joint name="body/jaw" type="ball" />
                </body>
                <body name="body/left_eye_smplhf" pos="0.031 0.062 0.085">
                  <joint name="body/left_eye_smplhf" type="ball" />
                </body>
                <body name="body/right_eye_smplhf" pos="-0.031 0.062 0.085">
                  <joint name="body/right_eye_smplhf" type="ball" />
                </body>
                <camera name="performer" pos="0 0.07 0.125" xyaxes="-1 0 0 0 0.64278761 0.76604444" fovy="70" />
              </body>
            </body>
            <body name="body/left_collar" pos="0.04564087 0.08389193 -0.00825942">
              <joint name="body/left_collar" type="ball" />
              <geom name="body/left_collar" type="capsule" fromto="0 0 0 0.11516884 0.05785001 -0.01575804" size="0.05" material="cloth" class="body" />
              <body name="body/left_shoulder" pos="0.11516884 0.05785001 -0.01575804">
                <joint name="body/left_shoulder" type="ball" />
                <geom name="body/left_shoulder" type="capsule" fromto="0 0 0 0.2497289 -0.07152805 -0.04176056" size="0.045" material="cloth" class="body" />
                <body name="body/left_elbow" pos="0.2497289 -0.07152805 -0.04176056">
                  <joint name="body/left_elbow" type="ball" />
                  <geom name="body/left_elbow" type="capsule" fromto="0 0 0 0.24537134 0.02342095 -0.00341578" size="0.036" material="cloth" class="body" />
                  <body name="body/left_wrist" pos="0.24537134 0.02342095 -0.00341578">
                    <joint name="body/left_wrist" type="ball" />
                    <geom name="body/left_palm" type="box" pos="0.04775409 -0.0048414 -0.00682142" size="0.05175409 0.013 0.04076189" material="skin" class="body" />
                    <body name="body/left_index1" pos="0.09920714 -0.00871058 0.01879947">
                      <joint name="body/left_index1" type="ball" />
                      <geom name="body/left_index1" type="capsule" fromto="0 0 0 0.03137085 0.0021468 0.00298777" size="0.0091" material="skin" class="body" />
                      <body name="body/left_index2" pos="0.03137085 0.0021468 0.00298777">
                        <joint name="body/left_index2" type="ball" />
                        <geom name="body/left_index2" type="capsule" fromto="0 0 0 0.02213451 -0.00228772 0.00012114" size="0.0076" material="skin" class="body" />
                        <body name="body/left_index3" pos="0.02213451 -0.00228772 0.00012114">
                          <joint name="body/left_index3" type="ball" />
                          <geom name="body/left_index3" type="capsule" fromto="0 0 0 0.01879957 -0.00194304 0.00010289" size="0.0064" material="skin" class="body" />
                          <site name="body/left_index_tip" pos="0.02516557 -0.002601 0.00013773" size="0.003" rgba="1 0.2 0.2 1" group="4" />
                        </body>
                      </body>
                    </body>
                    <body name="body/left_middle1" pos="0.10647341 -0.00635276 -0.00393049">
                      <joint name="body/left_middle1" type="ball" />
                      <geom name="body/left_middle1" type="capsule" fromto="0 0 0 0.03003388 0.00083166 -0.00396732" size="0.0094" material="skin" class="body" />
                      <body name="body/left_middle2" pos="0.03003388 0.00083166 -0.00396732">
                        <joint name="body/left_middle2" type="ball" />
                        <geom name="body/left_middle2" type="capsule" fromto="0 0 0 0.02309718 -0.00191466 -0.00403024" size="0.007" material="skin" class="body" />
                        <body name="body/left_middle3" pos="0.02309718 -0.00191466 -0.00403024">
                          <joint name="body/left_middle3" type="ball" />
                          <geom name="body/left_middle3" type="capsule" fromto="0 0 0 0.02101153 -0.00174177 -0.00366632" size="0.0061" material="skin" class="body" />
                          <site name="body/left_middle_tip" pos="0.0270008 -0.00223825 -0.00471139" size="0.003" rgba="1 0.2 0.2 1" group="4" />
                        </body>
                      </body>
                    </body>
                    <body name="body/left_pinky1" pos="0.08162903 -0.01442158 -0.04272431">
                      <joint name="body/left_pinky1" type="ball" />
                      <geom name="body/left_pinky1" type="capsule" fromto="0 0 0 0.01498189 -0.00105801 -0.01174409" size="0.0067" material="skin" class="body" />
                      <body name="body/left_pinky2" pos="0.01498189 -0.00105801 -0.01174409">
                        <joint name="body/left_pinky2" type="ball" />
                        <geom name="body/left_pinky2" type="capsule" fromto="0 0 0 0.01516845 -0.00156887 -0.01103617" size="0.0065" material="skin" class="body" />
                        <body name="body/left_pinky3" pos="0.01516845 -0.00156887 -0.01103617">
                          <joint name="body/left_pinky3" type="ball" />
                          <geom name="body/left_pinky3" type="capsule" fromto="0 0 0 0.01257058 -0.00130018 -0.00914604" size="0.005" material="skin" class="body" />
                          <site name="body/left_pinky_tip" pos="0.01659962 -0.0017169 -0.01207746" size="0.003" rgba="1 0.2 0.2 1" group="4" />
                        </body>
                      </body>
                    </body>
                    <body name="body/left_ring1" pos="0.09472315 -0.00924629 -0.02671599">
                      <joint name="body/left_ring1" type="ball" />
                      <geom name="body/left_ring1" type="capsule" fromto="0 0 0 0.02739037 0.00147043 -0.0051395" size="0.008" material="skin" class="body" />
                      <body name="body/left_ring2" pos="0.02739037 0.00147043 -0.0051395">
                        <joint name="body/left_ring2" type="ball" />
                        <geom name="body/left_ring2" type="capsule" fromto="0 0 0 0.0223553 -0.00138021 -0.00696804" size="0.0074" material="skin" class="body" />
                        <body name="body/left_ring3" pos="0.0223553 -0.00138021 -0.00696804">
                          <joint name="body/left_ring3" type="ball" />
                          <geom name="body/left_ring3" type="capsule" fromto="0 0 0 0.01848906 -0.00114151 -0.00576295" size="0.0057" material="skin" class="body" />
                          <site name="body/left_ring_tip" pos="0.02392141 -0.0014769 -0.00745619" size="0.003" rgba="1 0.2 0.2 1" group="4" />
                        </body>
                      </body>
                    </body>
                    <body name="body/left_thumb1" pos="0.0393902 -0.01750664 0.02475818">
                      <joint name="body/left_thumb1" type="ball" />
                      <geom name="body/left_thumb1" type="capsule" fromto="0 0 0 0.01662193 0.0009213 0.02423924" size="0.012" material="skin" class="body" />
                      <body name="body/left_thumb2" pos="0.01662193 0.0009213 0.02423924">
                        <joint name="body/left_thumb2" type="ball" />
                        <geom name="body/left_thumb2" type="capsule" fromto="0 0 0 0.02010307 -0.00505841 0.01512983" size="0.0095" material="skin" class="body" />
                        <body name="body/left_thumb3" pos="0.02010307 -0.00505841 0.01512983">
                          <joint name="body/left_thumb3" type="ball" />
                          <geom name="body/left_thumb3" type="capsule" fromto="0 0 0 0.01864308 -0.00469104 0.01403102" size="0.0087" material="skin" class="body" />
                          <site name="body/left_thumb_tip" pos="0.02545799 -0.00640584 0.01916001" size="0.003" rgba="1 0.2 0.2 1" group="4" />
                        </body>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
            <body name="body/right_collar" pos="-0.04684701 0.08337844 -0.01442829">
              <joint name="body/right_collar" type="ball" />
              <geom name="body/right_collar" type="capsule" fromto="0 0 0 -0.0987916 0.05354286 -0.01314781" size="0.05" material="cloth" class="body" />
              <body name="body/right_shoulder" pos="-0.0987916 0.05354286 -0.01314781">
                <joint name="body/right_shoulder" type="ball" />
                <geom name="body/right_shoulder" type="capsule" fromto="0 0 0 -0.26614954 -0.03608565 -0.02571236" size="0.045" material="cloth" class="body" />
                <body name="body/right_elbow" pos="-0.26614954 -0.03608565 -0.02571236">
                  <joint name="body/right_elbow" type="ball" />
                  <geom name="body/right_elbow" type="capsule" fromto="0 0 0 -0.24298418 -0.00415774 -0.01603554" size="0.036" material="cloth" class="body" />
                  <body name="body/right_wrist" pos="-0.24298418 -0.00415774 -0.01603554">
                    <joint name="body/right_wrist" type="ball" />
                    <geom name="body/right_palm" type="box" pos="-0.0467496 -0.00636244 -0.00675694" size="0.0507496 0.013 0.04076293" material="skin" class="body" />
                    <body name="body/right_index1" pos="-0.09719782 -0.01175265 0.01893011">
                      <joint name="body/right_index1" type="ball" />
                      <geom name="body/right_index1" type="capsule" fromto="0 0 0 -0.03137042 0.00214633 0.00298819" size="0.0091" material="skin" class="body" />
                      <body name="body/right_index2" pos="-0.03137042 0.00214633 0.00298819">
                        <joint name="body/right_index2" type="ball" />
                        <geom name="body/right_index2" type="capsule" fromto="0 0 0 -0.02213456 -0.0022871 0.00012203" size="0.0076" material="skin" class="body" />
                        <body name="body/right_index3" pos="-0.02213456 -0.0022871 0.00012203">
                          <joint name="body/right_index3" type="ball" />
                          <geom name="body/right_index3" type="capsule" fromto="0 0 0 -0.01879963 -0.00194251 0.00010364" size="0.0064" material="skin" class="body" />
                          <site name="body/right_index_tip" pos="-0.02516564 -0.00260029 0.00013874" size="0.003" rgba="1 0.2 0.2 1" group="4" />
                        </body>
                      </body>
                    </body>
                    <body name="body/right_middle1" pos="-0.10446413 -0.00939442 -0.00380163">
                      <joint name="body/right_middle1" type="ball" />
                      <geom name="body/right_middle1" type="capsule" fromto="0 0 0 -0.03003388 0.00083171 -0.00396747" size="0.0094" material="skin" class="body" />
                      <body name="body/right_middle2" pos="-0.03003388 0.00083171 -0.00396747">
                        <joint name="body/right_middle2" type="ball" />
                        <geom name="body/right_middle2" type="capsule" fromto="0 0 0 -0.02309721 -0.00191528 -0.00403001" size="0.007" material="skin" class="body" />
                        <body name="body/right_middle3" pos="-0.02309721 -0.00191528 -0.00403001">
                          <joint name="body/right_middle3" type="ball" />
                          <geom name="body/right_middle3" type="capsule" fromto="0 0 0 -0.02101152 -0.00174233 -0.0036661" size="0.0061" material="skin" class="body" />
                          <site name="body/right_middle_tip" pos="-0.02700079 -0.00223897 -0.00471111" size="0.003" rgba="1 0.2 0.2 1" group="4" />
                        </body>
                      </body>
                    </body>
                    <body name="body/right_pinky1" pos="-0.0796206 -0.01746431 -0.04259576">
                      <joint name="body/right_pinky1" type="ball" />
                      <geom name="body/right_pinky1" type="capsule" fromto="0 0 0 -0.01498153 -0.00105838 -0.01174341" size="0.0067" material="skin" class="body" />
                      <body name="body/right_pinky2" pos="-0.01498153 -0.00105838 -0.01174341">
                        <joint name="body/right_pinky2" type="ball" />
                        <geom name="body/right_pinky2" type="capsule" fromto="0 0 0 -0.01516841 -0.00156899 -0.01103556" size="0.0065" material="skin" class="body" />
                        <body name="body/right_pinky3" pos="-0.01516841 -0.00156899 -0.01103556">
                          <joint name="body/right_pinky3" type="ball" />
                          <geom name="body/right_pinky3" type="capsule" fromto="0 0 0 -0.01257081 -0.0013003 -0.00914571" size="0.005" material="skin" class="body" />
                          <site name="body/right_pinky_tip" pos="-0.01659991 -0.00171707 -0.01207702" size="0.003" rgba="1 0.2 0.2 1" group="4" />
                        </body>
                      </body>
                    </body>
                    <body name="body/right_ring1" pos="-0.09271422 -0.01228811 -0.0265882">
                      <joint name="body/right_ring1" type="ball" />
                      <geom name="body/right_ring1" type="capsule" fromto="0 0 0 -0.02738987 0.00147021 -0.00513942" size="0.008" material="skin" class="body" />
                      <body name="body/right_ring2" pos="-0.02738987 0.00147021 -0.00513942">
                        <joint name="body/right_ring2" type="ball" />
                        <geom name="body/right_ring2" type="capsule" fromto="0 0 0 -0.02235552 -0.00138069 -0.00696651" size="0.0074" material="skin" class="body" />
                        <body name="body/right_ring3" pos="-0.02235552 -0.00138069 -0.00696651">
                          <joint name="body/right_ring3" type="ball" />
                          <geom name="body/right_ring3" type="capsule" fromto="0 0 0 -0.01848941 -0.00114191 -0.00576174" size="0.0057" material="skin" class="body" />
                          <site name="body/right_ring_tip" pos="-0.02392187 -0.00147743 -0.00745463" size="0.003" rgba="1 0.2 0.2 1" group="4" />
                        </body>
                      </body>
                    </body>
                    <body name="body/right_thumb1" pos="-0.03737924 -0.02055156 0.02489025">
                      <joint name="body/right_thumb1" type="ball" />
                      <geom name="body/right_thumb1" type="capsule" fromto="0 0 0 -0.0166218 0.00092146 0.02423878" size="0.012" material="skin" class="body" />
                      <body name="body/right_thumb2" pos="-0.0166218 0.00092146 0.02423878">
                        <joint name="body/right_thumb2" type="ball" />
                        <geom name="body/right_thumb2" type="capsule" fromto="0 0 0 -0.0201055 -0.00505616 0.01512843" size="0.0095" material="skin" class="body" />
                        <body name="body/right_thumb3" pos="-0.0201055 -0.00505616 0.01512843">
                          <joint name="body/right_thumb3" type="ball" />
                          <geom name="body/right_thumb3" type="capsule" fromto="0 0 0 -0.01864488 -0.00468884 0.01402937" size="0.0087" material="skin" class="body" />
                          <site name="body/right_thumb_tip" pos="-0.02546044 -0.00640282 0.01915776" size="0.003" rgba="1 0.2 0.2 1" group="4" />
                        </body>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
