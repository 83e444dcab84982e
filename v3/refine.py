"""refine: v3's fit from a pose someone else gives (the hybrid's network) instead of from a
blob, verified where it lands (verify_fit: the overlap with the masks, then detection's
shape check) and judged converged or diverged (Refined). MIN_IOU's comment says what
refine's shape check was added for (the seed-7 hold-out); the other constants were chosen on
train images (docs/v3.md, "What was chosen on what").
"""
import math
from dataclasses import dataclass

import cv2
import numpy as np

from common import fold_yaw
from v1.detect import KERNEL
from v3.detect import CHECK_MASKS, blobs_holding, checked_image, shape_check
from v3.fit import Fit, fit_model
from v3.geometry import Lines, camera, corners_px
from v3.response import linearised
from v3.settings import V3Settings


MAX_MOVE_MM = 10.0            # refine: a fit that travels further than this has diverged
MIN_CONTRAST = 10.0           # refine: less colour contrast (levels) than this is no edge
MIN_IOU = 0.75                # refine: the fitted silhouette must overlap the mask this well
                              # (refine's shape check on top of it was added for the seed-7
                              # hold-out's misses, 2 -> 1 of 2 000: commit 7b9e810)


@dataclass
class Refined:
    """refine()'s diagnostics (see Fit for the shared fields).
    converged  the fit's last exact step was below tolerance (Fit.converged)
    diverged   True when the answer should not be trusted: the fit failed to run, travelled
               more than MAX_MOVE_MM from the start, found no edge (contrast < MIN_CONTRAST),
               its silhouette does not match the image's masks there (iou < MIN_IOU), or the
               blob there fails detection's shape check (miss >= ACCEPT_MISS)
    residual   robust noise scale over the fitted colour contrast (Fit.residual): ~0.01 on
               a clean render, ~0.05 under field conditions
    sigma_px   the estimated PSF width (px)
    moved_mm   distance from the start to the answer
    iou        IoU of the fitted silhouette with the better of the opened `sat` and chroma
               masks, in the model's window
    miss       detection's shape check (outline_miss) against the blob holding the fitted
               silhouette's centre (1 when no blob holds it, or the IoU already failed)
    fit        the full Fit (pose not folded, shadow, inliers, last step's residual)
    """
    converged: bool
    diverged: bool
    residual: float
    sigma_px: float
    moved_mm: float
    iou: float
    miss: float
    fit: Fit


def silhouette_iou(cam, pose, mask, box):
    """IoU of a binary mask (H, W) and the model silhouette at pose (pixel centres inside),
    counted over `box` = (u0, v0, u1, v1), which must hold both."""
    u0, v0, u1, v1 = box
    vv, uu = np.mgrid[v0:v1, u0:u1]
    pix_t = np.stack([uu.ravel(), vv.ravel(), np.ones(uu.size)]).astype(np.float64)
    lines = Lines(cam, pose)
    inside = (lines.K[lines.s_cols, 0, :] @ pix_t).max(0) < 0.0
    m = mask[v0:v1, u0:u1].ravel() > 0
    union = np.count_nonzero(inside | m)
    return np.count_nonzero(inside & m) / union if union else 0.0


def mask_iou(cam, pose, masks, shape):
    """refine's overlap check: the IoU of the fitted silhouette with the better of the
    masks (each opened 3 x 3, v1's speckle removal), in a box around the model's corners
    (0 when that box is empty)."""
    pts, _ = corners_px(cam, *pose)
    u0, v0 = (max(int(math.floor(c)) - 3, 0) for c in pts.min(0))
    u1, v1 = (min(int(math.ceil(c)) + 4, s) for c, s in zip(pts.max(0), shape[1::-1]))
    if not (u1 > u0 and v1 > v0):
        return 0.0
    return max(silhouette_iou(cam, pose, cv2.morphologyEx(m, cv2.MORPH_OPEN, KERNEL),
                              (u0, v0, u1, v1)) for m in masks)


def verify_fit(cam, rgb, fit):
    """Verify a fit that started from someone else's pose, where it landed: the overlap
    check (mask_iou >= MIN_IOU: a fit on empty table matches no mask) and then the shape
    check (shape_check) against the blobs there, in the masks detection uses, tier by tier
    (CHECK_MASKS: a pale cube on a white table is only in the chroma mask, a grey one only
    in the contrast masks). The shape check matters because a
    disc of about the cube's area overlaps a fitted square by IoU ~0.8 but leaves its
    corners off the blob's outline; it was added here after the seed-7 hold-out showed such
    misses (docs/v3.md, "What was chosen on what"). Returns (iou, miss, passed)."""
    finite = bool(np.isfinite(fit.pose).all())
    for masks_of in CHECK_MASKS if finite else CHECK_MASKS[:1]:
        iou, contours = 0.0, []
        if finite:
            masks = masks_of(rgb)                        # made once for both checks
            iou = mask_iou(cam, fit.pose, masks, rgb.shape)
            if iou >= MIN_IOU:
                contours = blobs_holding(cam, fit.pose, masks)
        miss, passed = shape_check(cam, fit, contours, rgb.shape)
        if passed and finite and iou >= MIN_IOU:
            break
    return iou, miss, passed and finite and iou >= MIN_IOU


def refine(rgb, start_pose, settings=V3Settings()):
    """Fit the model to one uint8 RGB image (H, W, 3) from start_pose = (x_m, y_m, yaw_rad)
    instead of from a blob (the yaw may be any of the four equivalent ones), then verify it
    (verify_fit) and check that it found an edge near the start. Returns ((x_m, y_m, yaw
    folded into [0, pi/2)), Refined). The caller decides what to do with a diverged fit;
    the pose is the fit's answer either way. The fit reads the image linearised through the
    camera's response (linearised), the checks the image as it is. An image that is not the
    camera's size in uint8 RGB is one UserError (checked_image). settings: as detect_full's
    (V3Settings)."""
    rgb = checked_image(rgb, settings.spec)
    cam = camera(rgb.shape[0], settings.edge_m, settings.spec, settings.blur_max_px)
    start = np.array(start_pose, np.float64)
    f = fit_model(linearised(rgb, settings.response), cam, start, fit_blur=settings.fit_blur,
                  robust=settings.robust, face_model=settings.face_model)
    moved = float(np.hypot(*(f.pose[:2] - start[:2])) * 1000.0)
    iou, miss, passed = verify_fit(cam, rgb, f)
    diverged = not passed or moved > MAX_MOVE_MM or f.contrast < MIN_CONTRAST
    pose = (float(f.pose[0]), float(f.pose[1]), float(fold_yaw(f.pose[2])))
    return pose, Refined(f.converged, bool(diverged), f.residual, f.sigma_px, moved, iou, miss,
                         f)
