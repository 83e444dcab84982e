"""Step 3: the classical baseline -- a colour mask, a blob, its centroid and its rectangle.

No learning and no training data. Two priors differ only in the mask:
  red  a fixed hue window: "the cube is red" (true on easy, false on hard)
  sat  anything saturated: "the cube is the most colourful thing on a near-grey table"
Both then: morphological open 3x3 (removes speckle) -> largest outer contour -> area floor
(below it the method reports no detection) -> moments centroid + edge-orientation yaw ->
world units through common.pixel_to_world. A failed image is a NaN row, which
pose_metrics counts against the detection rate, never against accuracy: a wrong prior
answers less often rather than worse, and only the detection rate shows it.

The yaw is read from the grey-level edges, not from the binary contour. Every silhouette
edge except the short images of the vertical cube edges is parallel to a side of the cube
(the image plane is parallel to the table), so the gradient directions around the blob
cluster at yaw and yaw + 90 deg; their 4-fold circular mean, weighted by squared gradient
magnitude, is the yaw. The saturation channel is smoothed (Gaussian, ANGLE_SIGMA_PX) and
differentiated with Scharr kernels (OpenCV's most rotation-invariant 3x3 derivative), so
anti-aliased edge pixels contribute their sub-pixel position. The earlier reading,
minAreaRect of the contour, snapped nearly axis-aligned cubes to exactly 0 deg (a
staircase contour's tightest rectangle is the axis-aligned one): 160 of 2 000 hard val
yaws, and 80 of the 100 worst (CORRECTIONS.md).

Reads  data/<regime>/val_*.npy
Writes runs/cv_<method>_<regime>/metrics.json  pose_metrics + per-image latency (1 thread)
       runs/cv_<method>_<regime>/preds_val.npy per-image [x, y, yaw], NaN = not detected

    python baseline_cv.py --regime hard --method sat     # (time: out/step_times.json)
"""
import argparse
from pathlib import Path

import cv2

from common import REGIMES, load_split, tracked_run_dir
from infra.processes import run_main
from v1.detect import (METHODS, cv_predictor, cv_sat_detector, detect_pose, detect_poses,
                       load_cv_scored, save_classical)
# the old v3 (baseline_v3.py at analyses/bench_v3.OLD_COMMIT and tests/test_bench_v3.py's
# commits, imported from `git show`) takes v1's helpers from here, where they were then
from v1.detect import (KERNEL, contour_reading, largest_blob, make_mask, run_timed,  # noqa: F401
                       scored_predictor)


load_cv_sat_scored = load_cv_scored("sat")
load_cv_red_scored = load_cv_scored("red")


def load_cv_red(path=None, threads=1, make=None):
    cv2.setNumThreads(1)
    predict = cv_predictor(lambda rgb: detect_pose(rgb, "red"))
    predict.description = "cv-red"
    return predict


# --- predict.py --method cv-sat (methods.PREDICTORS) ------------------------------------------
def load_cv_sat(path=None, threads=1, make=None):
    predict = cv_predictor(cv_sat_detector())
    predict.description = "cv-sat"
    return predict


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--regime", required=True, choices=REGIMES)
    ap.add_argument("--method", required=True, choices=METHODS)
    ap.add_argument("--data", type=Path, default=None, help="data root (default data/)")
    ap.add_argument("--out", type=Path, default=None, help="run dir (default runs/cv_<method>_<regime>)")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    images, labels, meta = load_split(args.regime, "val", args.data)
    pred, secs = detect_poses(images, args.method, not args.no_progress)
    save_classical(args.out or tracked_run_dir(f"cv_{args.method}", args.regime, meta),
                   f"cv_{args.method}", args.regime, pred, secs, labels, meta, params=0,
                   title=f"cv {args.method}/{args.regime}")


if __name__ == "__main__":
    run_main(main)
