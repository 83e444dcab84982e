"""Every tolerance the test command applies, stated once, with the reason it has that size.

Byte equality is asserted only where it holds across x86-64 CPUs: MuJoCo's llvmpipe renders
(measured identical on an Intel Xeon and an AMD EPYC). Everything computed by code compiled
for the host CPU -- numba's kernels (v3's profile and fit), Dr.Jit's LLVM kernels (the pbr
renderer), BLAS, oneDNN and ONNX Runtime -- is compared to a tolerance below, because each
may round differently on another CPU (another vector width, fused multiply-adds or not).

Each tolerance sits near the figure it guards: loose enough for rounding, tight enough that
a real change of a method fails. check_claims.py and the tests import them from here.
"""

# --- aggregate figures of a run re-made on the same images (verify.sh tier 2 and 3) ----------
# The smaller of an absolute and a relative bound (with a small floor), so that v3's
# 0.03 mm median is held to a few percent, not to a 0.02 mm bound that would let it get 70 %
# worse unnoticed. Re-made on identical bytes the figures agree far tighter than this; the
# slack covers a network's BLAS summation order on another CPU moving a boundary image.
TOL_ABS = {"median_xy_mm": 0.02, "p95_xy_mm": 0.05, "mean_xy_mm": 0.02, "median_yaw_deg": 0.02,
           "p95_yaw_deg": 0.05, "radial_bias_mm": 0.02}
TOL_REL = 0.05
TOL_FLOOR = 0.002
TOL_DETECTED = 0          # the detection count must be identical
TOL_K = 1e-3              # v2's fitted radial scale
TOL_TORCH_ONNX = 1e-4     # max abs difference of a network's raw outputs, PyTorch vs ONNX Runtime
# shares of a dict's "n" images: compared as counts, exactly (a 5 % relative tolerance on
# 98.9 % would let ~100 images change side)
COUNT_SHARES = ("within_5mm", "detect_rate")
# counts a run's metrics.json may carry beside the scoring (the hybrid's hand-overs)
EXACT_COUNTS = ("n_searched", "n_fallback")

# --- per image, a classical answer re-made on the same image bytes ---------------------------
# numba's compiled kernels round differently per CPU: on an AMD EPYC v3's answers moved by at
# most 2.1e-17 m and 3.3e-16 rad from the Xeon's. 1e-9 m (a millionth of v3's 0.03 mm median
# error) leaves eight orders of magnitude for rounding and still fails any change of the
# method, which moves answers by 1e-7 m or more.
TOL_PRED_XY_M = 1e-9      # per image, |x|, |y| (m)
TOL_PRED_YAW = 1e-9       # per image, folded yaw (rad)

# --- per image, a network's answer re-made on the same image bytes ---------------------------
# float32 convolutions summed in another order (oneDNN / ONNX Runtime pick kernels by the
# CPU's vector width) move a soft-argmax answer by ~1e-8 m; 1e-6 m (1/300 of the deployed
# network's 0.3 mm median error) absorbs that and fails any change of the weights or the
# decoding.
TOL_NET_PRED_XY_M = 1e-6
TOL_NET_PRED_YAW = 1e-5

# --- a path-traced image re-rendered on another CPU --------------------------------------------
# Dr.Jit compiles its kernels for the host CPU, so a few pixels of a pbr image come out one
# level off (sample sums in another order). Such an image is compared with the tracked one
# by its 16x16 block sums (common.image_block_sums): at most this change of a block's summed
# 8-bit levels in any channel. Measured under PBR_LLVM_TARGET=haswell::8 (see
# FINDINGS.md): the largest change is a few units; a cube drawn a quarter pixel elsewhere
# moves its edge blocks by hundreds.
TOL_RERENDER_BLOCK_SUM = 64
# and a method's answer on such an image, against the tracked answer on the tracked one.
# Measured under PBR_LLVM_TARGET=haswell::8 on a 100-image sample (30 of them differed in
# bytes): the largest moves were 3.5e-6 m and 6.8e-5 rad (networks), 1.2e-6 m / 2.6e-6 rad
# (v3), 1.8e-5 rad (v1 and v2's yaw). Three times those: still under a tenth of v3's pbr
# median error (0.13 mm) and of every network's median yaw error.
TOL_RERENDER_XY_M = 1e-5
TOL_RERENDER_YAW = 2e-4
