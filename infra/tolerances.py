"""Every tolerance the test command applies, stated once, with the reason it has that size.

Byte equality is asserted only where it holds across x86-64 CPUs: MuJoCo's llvmpipe renders
(measured identical on an Intel Xeon and an AMD EPYC). Everything computed by code compiled
for the host CPU -- numba's kernels (v3's profile and fit), Dr.Jit's LLVM kernels (the pbr
renderer), BLAS, oneDNN and ONNX Runtime -- is compared to a tolerance below, because each
may round differently on another CPU (another vector width, fused multiply-adds or not).

Each tolerance sits near the figure it guards: loose enough for rounding, tight enough that
a real change of a method fails. tools/check_claims.py, analyses/detection.py, analyses/renderers.py, tools/rescore_runs.py
and the tests import them from here.

Another CPU, simulated on this one (tools/other_cpu.py sets these and re-runs the checks that
compare against tracked files; tests/test_other_cpu.py runs one of them from the test command):
  numba (v3's kernels)   NUMBA_CPU_NAME=generic: the kernels compiled for baseline x86-64
                         (SSE2, no AVX, no FMA) instead of the host's. numba keys its on-disk
                         cache (__pycache__/*.nbi) by (target triple, CPU name, CPU features),
                         so the host's build is not reused: both sit side by side in the index.
                         Measured on an Intel Xeon (icelake-server, AVX-512), first 50 val images
                         against the tracked runs/cv_v3_*/preds_val.npy: hard 21 images differ,
                         max |dxy| 2.1e-17 m, |dyaw| 4.4e-16 rad; easy 22 images, 2.8e-17 m,
                         4.4e-16 rad (NUMBA_CPU_NAME=haswell: 21 images, 1.4e-17 m, 4.4e-16 rad;
                         the AMD EPYC the drift was seen on: 2.1e-17 m, 3.3e-16 rad).
  OpenCV (v1, v2; v3's   OPENCV_CPU_DISABLE=AVX512-SKX,AVX512-CLX,AVX2,FP16,AVX: its dispatched
  pre-processing)        kernels take the SSE path. Without AVX, v1's yaw moved by up to
                         1.6e-8 rad (every image; x, y and v3 unchanged); with AVX-512 alone
                         disabled (an AVX2 CPU) nothing changed.
  Dr.Jit (the pbr        PBR_LLVM_TARGET=haswell::8 (render_pbr.py): the kernels compiled for an
  renderer)              AVX2 machine with 8 lanes instead of the host's 16. On a 100-image
                         sample of pbr val 30 images differed in bytes (TOL_RERENDER_* below).
  not simulated here     ONNX Runtime (MLAS picks its kernels by cpuid; no override known).
                         PyTorch could be (ATEN_CPU_CAPABILITY=default,
                         ONEDNN_MAX_CPU_ISA=SSE41) but no tier-1 test compares a network's raw
                         output with a tracked file; tier 3 does, to TOL_TORCH_ONNX and TOL_ABS.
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
                          # (its poses and its own score: model.peak_score is continuous)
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
# v1 and v2 (OpenCV): x and y as above (unchanged without AVX); the yaw comes from image
# gradients through OpenCV's dispatched kernels, which without AVX moved it by up to 1.6e-8 rad
# on every image. 1e-6 rad (6e-5 deg, a thousandth of v1's ~0.1 deg yaw error) leaves ~60x that.
TOL_PRED_YAW_OPENCV = 1e-6  # per image, folded yaw (rad), v1 / v2

# --- per image, read back from predict.py's output, which rounds ------------------------------
# x_m, y_m are printed to 1 um and yaw_deg to 0.001 deg: rounding alone is half a unit, and an
# answer 1e-17 from a rounding boundary may round the other way on another CPU -- one unit.
TOL_PRINTED_XY_M = 1e-6
TOL_PRINTED_YAW_DEG = 1e-3
TOL_PRINTED_SCORE = 1e-4   # score is printed to 4 decimals: one unit, for the same reason

# --- scores and network answers re-made against tracked per-image files -----------------------
# detection.check: a row's score (in [0, 1]) on the first images against out/detection_scores.npz,
# which stores float32 (6e-8 relative); the network rows run ONNX Runtime's float32 kernels,
# whose summation order is the CPU's. 1e-6 is ~16 float32 steps at 1; a changed method or model
# moves scores by 1e-3 or more.
TOL_DETECTION_SCORE = 1e-6

# --- a tracked run's figures recomputed from its tracked predictions ---------------------------
# (tools/rescore_runs.py; check_claims.preds_check and the pbr hold-out: every metrics.json against its
# preds_val.npy, so that neither can be changed alone)
# From the tracked preds_val.npy the figures are NumPy arithmetic on the same floats: only
# the summation order of a mean can differ, far below 1e-9 relative. The ONNX figures come from
# outputs recomputed on this CPU: outputs moved by ~1e-6 (7.5e-8 m) move a ~1 mm median by
# <1e-4 relative, where a different model file moves it by percent.
TOL_RESCORE_PREDS_REL = 1e-9
TOL_RESCORE_ONNX_REL = 1e-4

# --- per image, a network's answer re-made on the same image bytes ---------------------------
# networks re-predicted through ONNX Runtime against tracked per-image answers
# (out/renderers_preds.npz, a pbr_ref run's preds_val.npy on the quick sample, the pbr
# hold-out). TOL_TORCH_ONNX (1e-4 on raw outputs, which map +-1 to +-XY_RANGE = 0.075 m)
# bounds what two kernel sets (two CPUs' vector widths) do to one network: 7.5e-6 m, about
# 1e-4 rad on the yaw's unit vector. A changed model or decoding moves answers by 1e-4 m or
# more. The hybrid counts here too: its start is a network's answer.
TOL_NET_PRED_XY_M = 1e-5
TOL_NET_PRED_YAW = 1e-4

# --- a path-traced image re-rendered on another CPU --------------------------------------------
# Dr.Jit compiles its kernels for the host CPU, so a few pixels of a pbr image come out one
# level off (sample sums in another order). Such an image is compared with the tracked one
# by its 16x16 block sums (infra/quick_sample.py): at most this change of a block's summed
# 8-bit levels in any channel. Measured under PBR_LLVM_TARGET=haswell::8 on a 100-image
# sample of pbr val: 30 images differed, in at most 4 pixels each, by at most 2 levels, and
# the largest block-sum change was 4. The same images shifted by one pixel change their
# largest block sum by 666 at least (median 1732). 64 is 16x the first and a tenth of the
# second.
TOL_RERENDER_BLOCK_SUM = 64
# and a method's answer on such an image, against the tracked answer on the tracked one.
# Measured on all of pbr val rendered under PBR_LLVM_TARGET=haswell::8 (589 of 2 000 images
# differed in bytes) for every tracked pbr answer (the cross-renderer table's rows, the
# tracked runs, augment.json's runs, decoded and not): no detection changed; the answers
# moved by a median of at most 2e-8 m and 4e-8 rad, but with a long tail, where a fit or a
# network's yaw is poorly determined: at most 2.8e-5 m (a network) and 7.0e-4 rad (the
# hybrid, pbr val image 622). So each image is held to about three times the tail, and the
# median over the re-rendered images to fifty times the measured medians: a change of a
# method moves that median by far more (halving v3's errors moves it by 6.5e-5 m).
# A tracked answer that is a miss (over 5 mm from the truth) is held only to staying a miss:
# it sits in a wrong basin, and pbr val image 1919 (21 mm off) moved 1.5 mm when 2 of its
# pixels changed by one level (sample_check.compare_preds).
TOL_RERENDER_XY_M = 1e-4             # per image, |x|, |y| (m)
# ... under an unknown camera curve (response `estimate`: wild): the fit decodes through a
# curve it estimates from the image's own edge pixels, so a few pixels one level off move
# the curve and the pose with it. Measured: 1.78e-4 m on wild hold-out image 473 (the other 5
# re-rendered images of the sample within 1e-4) under the simulated AVX2 target; about 3x that
TOL_RERENDER_XY_M_ESTIMATE = 5e-4
TOL_RERENDER_YAW = 2e-3              # per image, folded yaw (rad)
TOL_RERENDER_MEDIAN_XY_M = 1e-6      # median over the re-rendered images of a sample
TOL_RERENDER_MEDIAN_YAW = 2e-6


def same_bytes_tolerance(method_id, kind):
    """(|x|, |y| in m, folded yaw in rad) per image for a method re-run on byte-identical
    images, by what computes its answer: v3's numba kernels, OpenCV's dispatched kernels
    (v1, v2: their yaw), or a network through ONNX Runtime (the networks and the hybrid,
    whose start is one). A classical method not named here gets OpenCV's, the looser."""
    if kind in ("network", "hybrid") or method_id == "hybrid":
        return TOL_NET_PRED_XY_M, TOL_NET_PRED_YAW
    if method_id == "cv_v3":
        return TOL_PRED_XY_M, TOL_PRED_YAW
    return TOL_PRED_XY_M, TOL_PRED_YAW_OPENCV

# --- an analysis's summary re-made from its own tracked per-image values (analysis_checks) ---
# The same floats through the same numpy arithmetic (pose_metrics, quantiles, Spearman): only
# another numpy build's summation order could move a figure, by ~1e-15 relative. 1e-9 holds
# a doctored summary (gamma median 2.16 -> 2.20 is 2e-2 relative) to seven orders tighter.
TOL_SUMMARY_REL = 1e-9

# --- per image, v3 re-fitted on pbr renders (analysis_checks, the pbr train subset) ----------
# Dr.Jit compiles the path tracer for the host CPU: on another one a few pixels of an image
# come out 1 level off (measured: PBR_LLVM_TARGET=haswell::8 against this Xeon, see each
# figure), and v3's answer on that image moves with them. Each bound is a few times the
# largest move measured over pbr train's first 40 images, and far below what a change of
# the method or a doctored row moves (v3's pbr median error is 1.2e-4 m).
TOL_PBR_XY_M = 5e-6       # per image, |x|, |y| (m); measured at most 9.1e-7 (gamma_check's
                          # estimate fits; pbr_breakdown's 7.2e-7), 4 % of v3's pbr median
TOL_PBR_YAW = 5e-6        # per image, folded yaw (rad); measured at most 1.1e-6
TOL_PBR_GAMMA = 5e-3      # per image, the estimated gamma (gamma_check's `estimate` fits).
                          # Measured at most 1.7e-5 under the simulated AVX2 target, but
                          # 9.8e-4 on a real AMD EPYC, where 1 of the 40 images (train 21)
                          # re-rendered differently; 5x that. A change of the method moves
                          # far more: the prior's sd 0.5 -> 1.0 moves the median image's
                          # gamma by 2.1e-2, and images' gammas spread by 0.2-0.45 (sd)
TOL_GAMMA = 1e-9          # the same on MuJoCo renders (hard train): byte-identical images,
                          # measured 0 under the simulated CPU; numba's rounding only
TOL_PBR_SIGMA_PX = 1e-3   # per image, the fitted blur width (px; pbr_breakdown); measured
                          # at most 2.2e-4 px, against the bounds' 0.6 px steps
TOL_PBR_AUTO_GAIN = 1e-5  # the exposure gain the renderer measures from its own first pass
                          # (train_params' pbr_auto_gain, relative to 1); measured 1.9e-6

