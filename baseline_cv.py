"""Step 2: the classical baseline -- a colour mask, a blob, its centroid and its rectangle.

No learning and no training data. Two priors differ only in the mask:
  red  a fixed hue window: "the cube is red" (true on easy, false on hard)
  sat  anything saturated: "the cube is the most colourful thing on a near-grey table"
Both then: morphological open 3x3 (removes speckle) -> largest outer contour -> area floor
(below it the method reports no detection) -> moments centroid + minAreaRect angle ->
world units through common.pixel_to_world. A failed image is a NaN row, which
pose_metrics counts against the detection rate, never against accuracy: a wrong prior
answers less often rather than worse, and only the detection rate shows it.

Reads  data/<regime>/val_*.npy
Writes runs/cv_<method>_<regime>/metrics.json  pose_metrics + per-image latency (1 thread)
       runs/cv_<method>_<regime>/preds_val.npy per-image [x, y, yaw], NaN = not detected

    python baseline_cv.py --regime hard --method sat     # ~5 s
"""
import argparse
import math
import time
from pathlib import Path

import cv2
import numpy as np

from common import (MIN_AREA_PX, RED_HUE_HI, RED_HUE_LO, RED_MIN_S, RED_MIN_V, REGIMES,
                    RUNS_DIR, SAT_MIN_S, SAT_MIN_V, environment_info, fold_yaw, labels_to_pose,
                    load_split, pixel_to_world, run_main, save_run, summary_line)

METHODS = ("red", "sat")
KERNEL = np.ones((3, 3), np.uint8)


def make_mask(rgb, method):
    """(H, W, 3) uint8 RGB -> (H, W) uint8 {0, 255} foreground mask for one prior."""
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    h, s, v = hsv[..., 0], hsv[..., 1], hsv[..., 2]
    if method == "sat":
        m = (s >= SAT_MIN_S) & (v >= SAT_MIN_V)
    elif method == "red":
        m = ((h <= RED_HUE_LO) | (h >= RED_HUE_HI)) & (s >= RED_MIN_S) & (v >= RED_MIN_V)
    else:
        raise ValueError(f"unknown method {method!r} (choose from {', '.join(METHODS)})")
    return m.astype(np.uint8) * 255


def largest_blob(rgb, method):
    """The largest outer contour of the opened mask, or None below the area floor."""
    mask = cv2.morphologyEx(make_mask(rgb, method), cv2.MORPH_OPEN, KERNEL)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return None
    c = max(contours, key=cv2.contourArea)
    return c if cv2.contourArea(c) >= MIN_AREA_PX else None


def contour_reading(contour):
    """v1's reading of a blob: moments centroid (u, v) in pixel-index coordinates and the
    minAreaRect angle as a yaw (rad, not folded)."""
    mom = cv2.moments(contour)
    angle = cv2.minAreaRect(contour)[2]
    # image v grows downward, so a counter-clockwise turn on the table appears clockwise
    # in the image: the rectangle angle enters with its sign flipped
    return mom["m10"] / mom["m00"], mom["m01"] / mom["m00"], math.radians(-angle)


def detect(rgb, method):
    """One image -> (u, v, yaw_rad) in pixel-index coordinates and folded yaw, or None."""
    c = largest_blob(rgb, method)
    if c is None:
        return None
    u, v, yaw = contour_reading(c)
    return u, v, float(fold_yaw(yaw))


def detect_pose(rgb, method):
    """One image -> (x_m, y_m, yaw_rad) on the table, or None."""
    d = detect(rgb, method)
    if d is None:
        return None
    x, y = pixel_to_world(d[0], d[1], rgb.shape[0])
    return float(x), float(y), d[2]


def run_timed(images, detect_one, progress=True, desc="detect"):
    """Run a per-image detector ((H, W, 3) -> (x, y, yaw) or None) over an image array,
    timing each call. Returns (pred (N, 3) with NaN rows where nothing was found,
    per-image seconds (N,)). Shared by every classical method so all are timed alike."""
    from tqdm import tqdm
    cv2.setNumThreads(1)          # latency is quoted per image on one thread
    n = len(images)
    pred = np.full((n, 3), np.nan)
    secs = np.zeros(n)
    for i in tqdm(range(n), desc=desc, unit="img", disable=not progress):
        img = np.asarray(images[i])
        t0 = time.perf_counter()
        d = detect_one(img)
        secs[i] = time.perf_counter() - t0
        if d is not None:
            pred[i] = d
    return pred, secs


def detect_poses(images, method, progress=True, desc=None):
    """v1 over an image array: (pred (N, 3), per-image seconds (N,))."""
    return run_timed(images, lambda img: detect_pose(img, method), progress,
                     desc or f"cv-{method}")


def latency_info(secs):
    return {"latency_ms": float(np.median(secs) * 1e3),
            "latency_ms_p95": float(np.percentile(secs, 95) * 1e3), "latency_threads": 1}


def save_classical(run, method, regime, pred, secs, labels, meta, params, title, **extra):
    """Score and write a classical method's val run the same way for v1, v2 and v3, and
    print its summary line. Returns the metrics written."""
    info = {"method": method, "regime": regime, "split": "val", "params": params, **extra,
            **latency_info(secs), "data_seed": meta.get("seed"), "env": environment_info(1)}
    m = save_run(run, pred, labels_to_pose(labels), info)
    print(summary_line(title, m) + f", {m['latency_ms']:.3f} ms/img -> wrote {run}/")
    return m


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
    save_classical(args.out or RUNS_DIR / f"cv_{args.method}_{args.regime}",
                   f"cv_{args.method}", args.regime, pred, secs, labels, meta, params=0,
                   title=f"cv {args.method}/{args.regime}")


if __name__ == "__main__":
    run_main(main)
