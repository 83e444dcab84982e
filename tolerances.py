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
TOL_PBR_GAMMA = 1e-4      # per image, the estimated gamma (gamma_check's `estimate` fits);
                          # measured at most 1.7e-5, against the prior's 0.5 width
TOL_GAMMA = 1e-9          # the same on MuJoCo renders (hard train): byte-identical images,
                          # measured 0 under the simulated CPU; numba's rounding only
TOL_PBR_SIGMA_PX = 1e-3   # per image, the fitted blur width (px; pbr_breakdown); measured
                          # at most 2.2e-4 px, against the bounds' 0.6 px steps
TOL_PBR_AUTO_GAIN = 1e-5  # the exposure gain the renderer measures from its own first pass
                          # (train_params' pbr_auto_gain, relative to 1); measured 1.9e-6

# --- per image, a network's answer re-made through ONNX Runtime (analysis_checks: augment) ---
# The bounds renderers.check applies to the same networks: ONNX Runtime's kernels are
# compiled per CPU (another vector width sums in another order), which moves an answer by
# ~1e-7 m; a pbr image 1 level off in a few pixels moves it a little more. 1e-5 m is a
# thirtieth of the deployed net's 0.29 mm median, far below a change of the model.
TOL_NET_XY_M = 1e-5       # per image, |x|, |y| (m)
TOL_NET_YAW = 1e-4        # per image, folded yaw (rad)
