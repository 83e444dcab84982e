"""v1's detector, shared by the classical steps and v3: the colour mask of a prior, its
largest blob, the blob's contour reading and edge yaw, the pose; the per-image timing loop
every classical method runs; the scoring and run writing of a classical val run; the blob's
cube-likeness score; and the batch wrappers of a per-image detector (the method and its
reasons: baseline_cv.py, v1's step, which holds its predict.py loaders).
"""
import math
import time

import cv2
import numpy as np

from common import (CUBE_HALF, MIN_AREA_PX, RED_HUE_HI, RED_HUE_LO, RED_MIN_S, RED_MIN_V,
                    SAT_MIN_S, SAT_MIN_V, fold_yaw, labels_to_pose, pixel_to_world, px_per_m,
                    summary_line)
from infra.files import save_run
from infra.machine import environment_info

METHODS = ("red", "sat")
KERNEL = np.ones((3, 3), np.uint8)
# Gaussian smoothing (px) before the yaw's gradients. Chosen on the TRAIN split (first 2 000
# hard and easy train images, sigma 0.8 ... 7): p95 yaw error falls from 0.47 deg at 0.8 to
# 0.25-0.27 deg at 2.5-3 and rises again beyond (at 7 px the walls and top merge); the
# smoothing averages the 4-sample anti-aliasing phases along each edge.
ANGLE_SIGMA_PX = 2.5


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
    """A blob's contour reading: moments centroid (u, v) in pixel-index coordinates and the
    minAreaRect angle as a yaw (rad, not folded). v1 keeps the centroid and reads its yaw
    with edge_yaw instead; baseline_v3 starts its fit from this reading."""
    mom = cv2.moments(contour)
    angle = cv2.minAreaRect(contour)[2]
    # image v grows downward, so a counter-clockwise turn on the table appears clockwise
    # in the image: the rectangle angle enters with its sign flipped
    return mom["m10"] / mom["m00"], mom["m01"] / mom["m00"], math.radians(-angle)


def edge_yaw(rgb, contour, sigma=ANGLE_SIGMA_PX):
    """Yaw (rad, in (-pi/4, pi/4]) of the square whose edges surround the blob: the 4-fold
    circular mean of the saturation gradient's direction, weighted by its squared
    magnitude, over the blob's bounding box plus a margin the smoothing reaches."""
    x, y, w, h = cv2.boundingRect(contour)
    m = 4 + math.ceil(3 * sigma)
    y0, x0 = max(y - m, 0), max(x - m, 0)
    crop = rgb[y0:y + h + m, x0:x + w + m]
    sat = cv2.cvtColor(crop, cv2.COLOR_RGB2HSV)[..., 1].astype(np.float32)
    sat = cv2.GaussianBlur(sat, (0, 0), sigma)
    gx = cv2.Scharr(sat, cv2.CV_64F, 1, 0)
    gy = -cv2.Scharr(sat, cv2.CV_64F, 0, 1)      # image v grows downward, world y upward
    g = gx + 1j * gy
    # g^4 / |g|^2 = |g|^2 exp(4i phi): a gradient and its quarter turns add up, not cancel
    s = (g ** 4 / np.maximum(np.abs(g) ** 2, 1e-30)).sum()
    return math.atan2(s.imag, s.real) / 4


def detect(rgb, method):
    """One image -> (u, v, yaw_rad) in pixel-index coordinates and folded yaw, or None."""
    c = largest_blob(rgb, method)
    if c is None:
        return None
    u, v, _ = contour_reading(c)
    return u, v, float(fold_yaw(edge_yaw(rgb, c)))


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


# --- score: how cube-like v1's blob is -------------------------------------------------------
# v1 knows its blob and nothing of the camera's model beyond the scale: the score asks whether
# the blob is a square (its area fills its minimum-area rectangle, which a disc fills to
# pi / 4, and that rectangle is square, which a mat's is not) of about the cube's size.
CUBE_AREA_PX = (2 * CUBE_HALF * px_per_m()) ** 2 * 1.1   # the top face at mid height, + walls


def blob_score(contour):
    """A blob's score in [0, 1]: the minimum of its fill (area / minAreaRect area, mapped
    from pi / 4 -> 0 to 1 -> 1), its squareness (short over long rectangle side, mapped
    from 0.7 -> 0 to 1 -> 1) and its size (1 - |log2(area / CUBE_AREA_PX)|). No blob: 0."""
    if contour is None:
        return 0.0
    area = cv2.contourArea(contour)
    (_, _), (w, h), _ = cv2.minAreaRect(contour)
    if area <= 0 or w * h <= 0:
        return 0.0
    fill = (area / (w * h) - math.pi / 4) / (1 - math.pi / 4)
    square = (min(w, h) / max(w, h) - 0.7) / 0.3
    size = 1.0 - abs(math.log2(area / CUBE_AREA_PX))
    return float(np.clip(min(fill, square, size), 0.0, 1.0))


def detect_scored(rgb, method):
    """v1's answer and its blob's score: ((x_m, y_m, yaw_rad) or None, score)."""
    c = largest_blob(rgb, method)
    if c is None:
        return None, 0.0
    u, v, _ = contour_reading(c)
    x, y = pixel_to_world(u, v, rgb.shape[0])
    return (float(x), float(y), float(fold_yaw(edge_yaw(rgb, c)))), blob_score(c)


def scored_predictor(detect_one):
    """Wrap a per-image detector returning ((x, y, yaw) or None, score) into a batch
    predictor -> (poses (B, 3) with NaN rows where nothing was found, scores (B,))."""
    def predict(batch):
        out = np.full((len(batch), 3), np.nan)
        scores = np.zeros(len(batch))
        for i in range(len(batch)):
            d, sc = detect_one(np.ascontiguousarray(batch[i]))
            if d is not None and np.all(np.isfinite(d)):
                out[i], scores[i] = d, sc
        return out, scores
    return predict


def load_cv_scored(method):
    """The scored loader of v1 with one prior (methods.Predictor.scored)."""
    def load(path=None, threads=1, make=None):
        cv2.setNumThreads(1)
        predict = scored_predictor(lambda rgb: detect_scored(rgb, method))
        predict.description = f"cv-{method}"
        return predict
    return load


def cv_predictor(detect_one):
    """Wrap a per-image detector returning (x, y, yaw) or None into a batch predictor;
    no detection (or a non-finite answer) is a NaN row."""
    def predict(batch):
        out = np.full((len(batch), 3), np.nan)
        for i in range(len(batch)):
            d = detect_one(np.ascontiguousarray(batch[i]))
            if d is not None and np.all(np.isfinite(d)):
                out[i] = d
        return out
    return predict


def cv_sat_detector():
    cv2.setNumThreads(1)          # 128 px images: one thread per image is fastest
    return lambda rgb: detect_pose(rgb, "sat")
