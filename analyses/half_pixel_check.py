"""Correction check: what a half-pixel error in the principal point does to the baselines.

MuJoCo's pixel (i, j) samples the continuous image at (j + 0.5, i + 0.5), so in the
pixel-index coordinates OpenCV's moments use, the optical axis sits at (W - 1) / 2 = 63.5,
not W / 2 = 64. Writing 64 shifts every classical estimate by half a pixel in u and in v,
0.71 px = 1.92 mm diagonally -- a constant offset that no radial scale can remove. This
script runs the v1 `sat` detector once and scores it, and v2 (radial scale refitted on
train), under both conventions, so the size of that error is measured, not argued. k is
fitted on the first v1.radial.K_FIT_IMAGES train images, as baseline_v2.py fits it, so
the correct-convention v2 rows equal the tracked runs/cv_v2_<regime> figures. verify.sh
(tier 2, tools/check_claims.py) recomputes this file and compares every figure in it.

Reads  data/{easy,hard}/{train,val}_*.npy
Writes out/half_pixel_check.json

    python analyses/half_pixel_check.py          # easy and hard
                                             # (its time: "half-pixel check" in out/step_times.json)
"""

import numpy as np

import sys
from pathlib import Path

if not __package__:   # run as a file (python analyses/x.py): import from the repo root, not analyses/
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common import (IMG, analysis_parser, labels_to_pose, load_split, pose_metrics, principal_point,
                    px_per_m, summary_line, world_to_pixel)
from infra.files import write_json_atomic
from infra.processes import run_main
from v1.detect import detect_poses
from v1.radial import K_FIT_IMAGES, apply_radial_scale, fit_radial_scale


# the regimes the original project published a calibrated-baseline figure for, which this
# check answers
REGIMES_CHECKED = ("easy", "hard")


def poses_with_centre(uv, yaw, centre, size=IMG):
    s = px_per_m(size)
    return np.stack([(uv[:, 0] - centre) / s, (centre - uv[:, 1]) / s, yaw], axis=1)


def main(argv=None):
    ap = analysis_parser(__doc__, "half_pixel_check.json")
    args = ap.parse_args(argv)
    result = {}
    for regime in REGIMES_CHECKED:
        split = {}
        for name in ("train", "val"):
            images, labels, _ = load_split(regime, name, args.data)
            if name == "train":          # k is fitted on the images baseline_v2 fits it on
                images, labels = images[:K_FIT_IMAGES], labels[:K_FIT_IMAGES]
            pred, _ = detect_poses(images, "sat", not args.no_progress, f"{regime}/{name}")
            uv = np.stack(world_to_pixel(pred[:, 0], pred[:, 1]), axis=1)   # back to pixels
            split[name] = (pred[:, 2], uv, labels_to_pose(labels))
        # the only difference between the two: where the optical axis is taken to be
        for label, centre in (("correct (W-1)/2 = 63.5", principal_point(IMG)),
                              ("seed-style W/2 = 64", IMG / 2)):
            tr = poses_with_centre(split["train"][1], split["train"][0], centre)
            va = poses_with_centre(split["val"][1], split["val"][0], centre)
            k, _ = fit_radial_scale(tr, split["train"][2])
            v1 = pose_metrics(va, split["val"][2])
            v2 = pose_metrics(apply_radial_scale(va, k), split["val"][2])
            result[f"{regime}, {label}"] = {"centre_px": centre, "k": k, "v1_sat": v1, "v2_sat": v2}
            print(summary_line(f"{regime} {label}: v1", v1))
            print(summary_line(f"{regime} {label}: v2 (k = {k:.4f})", v2))
    write_json_atomic(args.out, result)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    run_main(main)
