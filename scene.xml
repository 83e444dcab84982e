<!-- Overhead cube scene. Constants here must match common.py (test_common.py checks them). -->
<mujoco model="cube_pose">
  <visual>
    <headlight ambient="0.3 0.3 0.3" diffuse="0.4 0.4 0.4" specular="0 0 0"/>
    <!-- shadowsize=0: shadow mapping is the expensive part of software (llvmpipe) rendering;
         regimes with shadows (field) get a 1024 map, a table texture and distractor slots added
         at load time (gen_dataset._effects_model), so this file stays the easy/hard scene -->
    <quality shadowsize="0"/>
    <!-- 512 = 4 x 128: v3_residuals.py renders at 4x; 128-px renders are byte-identical -->
    <global offwidth="512" offheight="512"/>
  </visual>
  <worldbody>
    <light name="l0" pos="0 0 1.2" dir="0 0 -1" diffuse="0.7 0.7 0.7" specular="0.1 0.1 0.1" castshadow="false"/>
    <geom name="table" type="plane" size="0.40 0.40 0.01" rgba="0.75 0.75 0.72 1"/>
    <!-- identity orientation: camera looks down -z, image right = +x, image up = +y -->
    <camera name="top" pos="0 0 0.45" xyaxes="1 0 0 0 1 0" fovy="45"/>
    <body name="cube" pos="0 0 0.03">
      <freejoint name="cube_free"/>
      <geom name="cube" type="box" size="0.03 0.03 0.03" rgba="0.80 0.15 0.15 1"/>
    </body>
  </worldbody>
</mujoco>
