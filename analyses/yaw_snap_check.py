"""Correction check: how much of v1's old yaw tail was minAreaRect snapping to the axes.

v1 used to read its yaw as the angle of cv2.minAreaRect of the blob's contour. For a nearly
axis-aligned cube the staircase contour's tightest rectangle is the axis-aligned one, so
the yaw came out as exactly 0 deg (and near 45 deg as exactly the diagonal). v1 now reads
yaw from the saturation edges (v1.detect.edge_yaw). This script measures, on hard val,
the old reading (v1.detect.contour_reading, which v3 still uses as its start) against
the truth and against the tracked new reading (runs/cv_sat_hard/preds_val.npy): how many
old yaws are exactly 0, how far from an axis those cubes really were, how many of the
worst old yaw errors they are, the old p95 with and without them, and their median error
before and after. CORRECTIONS.md's entry 7 quotes these figures; verify.sh (tier 2)
recomputes the file and compares it.

Reads  data/hard/val_*.npy, runs/cv_sat_hard/preds_val.npy
Writes out/yaw_snap_check.json (temporary name, then renamed)

    python analyses/yaw_snap_check.py        # its time: "yaw snap check" in out/step_times.json
"""
import math

import numpy as np

import sys
from pathlib import Path

if not __package__:   # run as a file (python analyses/x.py): import from the repo root, not analyses/
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common import (UserError, analysis_parser, fold_yaw, labels_to_pose, load_split, pose_errors,
                    run_dir)
from infra.files import write_json_atomic
from infra.processes import run_main
from v1.detect import contour_reading, largest_blob

REGIME, MASK = "hard", "sat"
WORST_N = 100          # the "worst yaw errors" the snapped images are counted among


def old_yaws(images):
    """v1's former yaw (minAreaRect of the largest blob), folded; NaN where no blob."""
    yaw = np.full(len(images), np.nan)
    for i in range(len(images)):
        c = largest_blob(np.ascontiguousarray(images[i]), MASK)
        if c is not None:
            yaw[i] = fold_yaw(contour_reading(c)[2])
    return yaw


def axis_distance_deg(yaw):
    """Distance (deg, 0..45) of a yaw from the nearest image axis."""
    return np.degrees(np.abs((np.asarray(yaw) + math.pi / 4) % (math.pi / 2) - math.pi / 4))


def snap_figures(old_yaw, new_pred, true):
    """The correction's figures from the old yaws, the new predictions and the truth."""
    old = np.array(new_pred, dtype=np.float64, copy=True)
    old[:, 2] = old_yaw                               # same centroid, old yaw
    _, err_old = pose_errors(old, true)
    _, err_new = pose_errors(new_pred, true)
    det = ~np.isnan(err_old)
    snap = det & (old_yaw == 0.0)
    worst = np.argsort(-np.where(det, err_old, -np.inf), kind="stable")[:WORST_N]
    return {
        "n": int(len(true)), "n_detected": int(det.sum()),
        "n_exactly_0deg": int(snap.sum()),
        "n_exactly_45deg": int((det & (np.abs(old_yaw - math.pi / 4) < 1e-12)).sum()),
        "max_axis_distance_of_snapped_deg": float(axis_distance_deg(true[snap, 2]).max())
        if snap.any() else float("nan"),
        "worst_n": WORST_N, "snapped_among_worst": int(snap[worst].sum()),
        "old_p95_yaw_deg": float(np.percentile(err_old[det], 95)),
        "old_p95_yaw_deg_without_snapped": float(np.percentile(err_old[det & ~snap], 95)),
        "snapped_median_yaw_deg_old": float(np.median(err_old[snap])) if snap.any() else
        float("nan"),
        "snapped_median_yaw_deg_new": float(np.median(err_new[snap])) if snap.any() else
        float("nan"),
        "new_n_exactly_0deg": int((new_pred[:, 2] == 0.0).sum()),
    }


def main(argv=None):
    ap = analysis_parser(__doc__, "yaw_snap_check.json", runs=True)
    args = ap.parse_args(argv)
    images, labels, meta = load_split(REGIME, "val", args.data)
    true = labels_to_pose(labels)
    preds = run_dir(f"cv_{MASK}", REGIME, runs_dir=args.runs) / "preds_val.npy"
    try:
        new = np.load(preds)
    except (OSError, ValueError) as e:
        raise UserError(f"cannot read {preds} ({e}): run `python baseline_cv.py --regime "
                        f"{REGIME} --method {MASK}`")
    if new.shape != true.shape:
        raise UserError(f"{preds} holds {new.shape}, val labels are {true.shape}: rerun "
                        f"`python baseline_cv.py --regime {REGIME} --method {MASK}`")
    res = {"regime": REGIME, "mask": MASK, "data_seed": meta.get("seed"),
           **snap_figures(old_yaws(images), new, true)}
    write_json_atomic(args.out, res)
    print(f"yaw snap: {res['n_exactly_0deg']} of {res['n']} old v1 yaws exactly 0 deg (true "
          f"up to {res['max_axis_distance_of_snapped_deg']:.1f} deg off an axis), "
          f"{res['snapped_among_worst']} of the {WORST_N} worst; old p95 "
          f"{res['old_p95_yaw_deg']:.2f} -> {res['old_p95_yaw_deg_without_snapped']:.2f} deg "
          f"without them; their median {res['snapped_median_yaw_deg_old']:.2f} -> "
          f"{res['snapped_median_yaw_deg_new']:.2f} deg with the edge reading -> wrote {args.out}")


if __name__ == "__main__":
    run_main(main)
