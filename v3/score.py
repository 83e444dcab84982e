"""Verification: how sure a finished answer is that a cube is there, as a score in [0, 1]. Read
from what an answer already has (the pose; v3's and the hybrid's Fit and shape check), never
by changing the fit. Three checks, each mapped to [0, 1], the score their product: every
side of the fitted top face must show an edge in the image (edge support: a disc, a sphere
or a capsule crosses a square's sides at a few points only, a mat's short sides sit off two
of them), the outline must match a blob's (the shape check, outline_miss; the top face's
outline where a wall the image shows is dark and no mask holds it: face_miss, walls_shown),
and the fit must explain its band down to the noise (residual). Its constants were read on train images
(field and nocube train: SUPPORT_END's comment, side_support's and score_pose's docstrings).
"""
import math
from dataclasses import dataclass

import cv2
import numpy as np

from common import fold_yaw
from v1.detect import make_mask
from v3.detect import (ACCEPT_MISS, CHECK_MASKS, MASK_METHOD, blobs_holding, checked_image,
                       chroma_mask, detect_full, outline_miss)
from v3.gauss_newton import SCALE_FLOOR
from v3.geometry import camera, corners_px, visible_walls
from v3.settings import V3Settings


SUPPORT_OFFSET_PX = 1.5       # a side's two samples lie this far inside and outside it
                              # (plus the fitted blur width: a blurred edge is wider)
SUPPORT_END = 0.1             # the first and last tenth of a side are left out (corners
                              # round off under blur, and a wall's end joins there); near
                              # the corners is where a round outline leaves a square's
                              # sides, so no more is left out: 0.2 (the first choice) let
                              # discs pass, read on the 40 highest-scoring nocube TRAIN
                              # images and the 40 lowest field TRAIN ones
SUPPORT_REF_Q = 90            # the reference step: this percentile of all samples' steps ...
SUPPORT_FRAC = 0.35           # ... a sample supports its side when its step along the
SUPPORT_NOISE = 5.0           # side's typical step is this fraction of it and this many
                              # noise sigmas (a flat or empty image has no edge at all)
SUPPORT_MIN_IN = 0.5          # a side whose samples lie under half in the image has no support
MISS_ZERO = 0.5               # outline misses at which the shape term reaches 0 (1 at 0)
RESIDUAL_ZERO = 0.5           # residual (noise scale / contrast) at which its term reaches 0
POSE_SLACK_PX = 1.0           # shape check of a pose with no fit (a network's): blur slack


def image_noise(rgb):
    """A robust per-channel noise sigma of an image (levels): the median absolute
    difference of horizontally adjacent pixels over 0.6745 sqrt 2 (edges and texture are a
    minority of pixel pairs), floored at SCALE_FLOOR."""
    rgb = np.asarray(rgb)
    if rgb.dtype == np.uint8 and rgb.shape[1] > 1:
        # uint8 steps are integers 0..255: their median read from a histogram is np.median's
        # value exactly (the two middle order statistics' float32 mean), ~4x faster
        # (the score's fast path: v3's verification of a network's answer spent ~0.8 ms here)
        d = np.abs(np.diff(rgb.astype(np.int16), axis=1)).ravel()
        c = np.cumsum(np.bincount(d, minlength=256))
        lo, hi = np.searchsorted(c, [(d.size - 1) // 2, d.size // 2], side="right")
        med = (np.float32(lo) + np.float32(hi)) / np.float32(2)
        return max(float(med) / (0.6745 * math.sqrt(2.0)), SCALE_FLOOR)
    d = np.diff(np.asarray(rgb, np.float32), axis=1).ravel()
    return max(float(np.median(np.abs(d))) / (0.6745 * math.sqrt(2.0)), SCALE_FLOOR)


def percentile_f32(x, q):
    """float(np.percentile(x, q)) of a 1-D float32 array x and an int q, without its
    overhead (5 calls per score were most of side_support's time): NumPy 2's
    linear rule, virtual index (n - 1) q / 100 between the order statistics around it, and its
    _lerp in float32 (q a Python number: weak promotion keeps the array's dtype), so the value
    is np.percentile's bit for bit (tests/test_bench_v3.py checks it against np.percentile)."""
    s = np.sort(x)
    v = (s.size - 1) * (q / 100)
    if v >= s.size - 1:
        return float(s[-1])
    i = math.floor(v)
    g = v - i
    a, b = s[i], s[i + 1]
    diff = b - a
    return float(b - diff * (1 - g) if g >= 0.5 else a + diff * g)


def side_samples(a, b, centre):
    """The sample points along the side a -> b of a face whose centre is `centre`: one per
    pixel of its length, SUPPORT_END of it left out at either end (at least 2). Returns (n,
    their parameters t along the side, the points (n, 2), the side's outward unit normal)."""
    length = float(np.hypot(*(b - a)))
    n = max(int(length * (1 - 2 * SUPPORT_END)), 2)
    t = SUPPORT_END + (1 - 2 * SUPPORT_END) * (np.arange(n) + 0.5) / n
    p = a + t[:, None] * (b - a)
    nrm = np.array([(b - a)[1], -(b - a)[0]]) / max(length, 1e-9)
    if nrm @ (0.5 * (a + b) - centre) < 0:
        nrm = -nrm                                   # outward
    return n, t, p, nrm


def side_support(rgb, cam, pose, sigma_px=0.0, noise=None):
    """Edge support of the 4 sides of the top face at pose: for each side, the fraction of
    its samples (one per pixel along the side, the ends left out) whose colour step across
    the side -- inside minus outside, SUPPORT_OFFSET_PX + sigma_px either way -- has, along
    the side's median step direction, at least SUPPORT_FRAC of the reference step (the
    SUPPORT_REF_Q percentile over all sides, or over this side's samples when lower: chosen
    over the global one alone on field train images 0-2999 and nocube train, where it kept
    two cubes whose shadowed side had failed and moved no nocube score past the cubes') and
    SUPPORT_NOISE noise sigmas. A cube's
    four sides are edges all along (~1 each); a round object's are edges only where its
    outline crosses them. The fraction is of the samples whose both points lie in the image
    (a side cut by the frame keeps the support of its part in view), and 0 for a side with
    under SUPPORT_MIN_IN of them there. Returns (4,) fractions."""
    pts, _ = corners_px(cam, *pose)
    top, bottom = pts[:4], pts[4:]
    centre = top.mean(0)
    walls = visible_walls(*pose, cam.half)          # the camera's cube, not the scene's
    off = SUPPORT_OFFSET_PX + float(sigma_px)
    img = np.ascontiguousarray(np.asarray(rgb, np.float32))
    h, w = img.shape[:2]
    # the 4 sides' inside and outside samples in one remap (one call, not
    # 4; each sample is interpolated on its own, so the values are the per-side calls')
    ins, outs, ns = [], [], []
    for k in range(4):
        n, t, p, nrm = side_samples(top[k], top[(k + 1) % 4], centre)
        # where wall k shows, the outside sample goes beyond the wall's foot: top and wall
        # can be lit alike, the table beyond is what the silhouette stands out from
        po = p
        if k in walls:
            po = bottom[k] + t[:, None] * (bottom[(k + 1) % 4] - bottom[k])
        ins.append(p - off * nrm)
        outs.append(po + off * nrm)
        ns.append(n)
    N = sum(ns)
    q = np.concatenate(ins + outs).astype(np.float32)
    ok = (q[:, 0] >= 0) & (q[:, 0] <= w - 1) & (q[:, 1] >= 0) & (q[:, 1] <= h - 1)
    vals = cv2.remap(img, q[:, 0].reshape(-1, 1), q[:, 1].reshape(-1, 1),
                     cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).reshape(-1, 3)
    d_all = vals[:N] - vals[N:]
    ok_all = ok[:N] & ok[N:]
    noise = image_noise(rgb) if noise is None else max(float(noise), SCALE_FLOOR)
    mags = np.linalg.norm(d_all, axis=1)
    ref = percentile_f32(mags, SUPPORT_REF_Q) if len(mags) else 0.0
    out = np.zeros(4)
    ends = np.cumsum([0] + ns)
    for k in range(4):
        d, ok, mk = (x[ends[k]:ends[k + 1]] for x in (d_all, ok_all, mags))
        n = len(d)
        # np.median(d, axis=0) exactly: the middle order statistics' float32 mean
        srt = np.sort(d, axis=0)
        m = (srt[(n - 1) // 2] + srt[n // 2]) / np.float32(2)
        u = m / max(float(np.linalg.norm(m)), 1e-9)
        # the side's own reference when it is the weaker one: a side beside the cube's own
        # shadow, or a wall lit like the table, steps by less all along its length (a round
        # object's side steps only where its outline crosses, whatever the reference)
        low = min(percentile_f32(mk, SUPPORT_REF_Q), ref)
        t = max(SUPPORT_FRAC * low, SUPPORT_NOISE * noise)
        # a fraction of the samples the image holds: a side running off the frame is not
        # evidence against the cube, but a side mostly off it is no evidence for one either
        inside = int(ok.sum())
        out[k] = float(np.sum((d @ u >= t) & ok)) / inside if inside >= SUPPORT_MIN_IN * n \
            else 0.0
    return out


def walls_shown(rgb, cam, pose, sigma_px=0.0, noise=None):
    """Whether every side wall the camera sees at pose is there in the image: across each
    wall's foot (its outer edge on the table; the ends left out as in side_support), the
    median colour step from just inside the foot (on the wall, at most half its width in)
    to SUPPORT_OFFSET_PX + sigma_px beyond it is at least SUPPORT_NOISE noise sigmas. A dark
    wall that no mask holds steps there from the table as the cube's other sides do; the
    fitted silhouette around a disc or a mat has table on both sides of its foot. True when
    no wall shows (the silhouette is then the top face)."""
    pts, _ = corners_px(cam, *pose)
    top, bottom = pts[:4], pts[4:]
    walls = visible_walls(*pose, cam.half)
    if not len(walls):
        return True
    img = np.ascontiguousarray(np.asarray(rgb, np.float32))
    h, w = img.shape[:2]
    centre = top.mean(0)
    off = SUPPORT_OFFSET_PX + float(sigma_px)
    noise = image_noise(rgb) if noise is None else max(float(noise), SCALE_FLOOR)
    for k in walls:
        a, b = bottom[k], bottom[(k + 1) % 4]
        n, t, p, nrm = side_samples(a, b, centre)
        width = float(nrm @ (0.5 * (a + b) - 0.5 * (top[k] + top[(k + 1) % 4])))
        q = np.concatenate([p - min(off, 0.5 * max(width, 0.0)) * nrm,
                            p + off * nrm]).astype(np.float32)
        if not ((q[:, 0] >= 0) & (q[:, 0] <= w - 1) & (q[:, 1] >= 0) & (q[:, 1] <= h - 1)).all():
            return False                                 # a wall off the image shows nothing
        vals = cv2.remap(img, q[:, 0].reshape(-1, 1), q[:, 1].reshape(-1, 1),
                         cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).reshape(-1, 3)
        if float(np.median(np.linalg.norm(vals[:n] - vals[n:], axis=1))) < SUPPORT_NOISE * noise:
            return False
    return True


def face_miss(rgb, cam, pose, slack, contours=None):
    """The shape check of the top face alone: outline_miss of the top face's outline at pose
    against the blobs of the `sat` and chroma masks holding it (contours: those blobs, when
    already read), the fewest misses. A cube far off the camera's axis shows a side wall, and
    a wall turned from the light is dark: no mask holds it, so its blob is the top face and
    the silhouette's outline misses along the wall (hard train images 1641 and 3771 of the
    first 6 000: right to 0.05 mm, 0.23-0.24 of the silhouette missed, every side supported,
    score 0.51-0.52; their top faces miss nothing). The top face is the square of the same
    fixed size, so a disc or a mat misses its corners as it misses the silhouette's."""
    if contours is None:
        contours = blobs_holding(cam, pose, (make_mask(rgb, MASK_METHOD), chroma_mask(rgb)))
    return min([outline_miss(cam, pose, c, rgb.shape, slack, face=True) for c in contours],
               default=1.0)


@dataclass
class Verdict:
    """score_pose's reading of one answer: its score in [0, 1] (the product of the three
    terms), the edge support of each top-face side, the outline misses and the residual it
    was read from (None where the answer has no fit)."""
    score: float
    support: np.ndarray
    miss: float
    residual: float = None


def score_pose(rgb, pose, fit=None, miss=None, settings=V3Settings()):
    """The score of an answer `pose` (x, y, yaw) on one uint8 RGB image: the product of
    min(side_support) (with the fit's blur width and noise scale when there is a fit), the
    shape term 1 - miss / MISS_ZERO and, with a fit, the residual term 1 - residual /
    RESIDUAL_ZERO, each clipped to [0, 1] (a product, not the minimum: a disc's fit is
    close on two checks at once, a real cube's falls short on one at most; the minimum was
    the first choice and overlapped on the same train images as SUPPORT_END's). miss: the answer's shape check (outline_miss
    against its blob); None = read here, against the blobs holding the pose's centre, tier by
    tier (detect.CHECK_MASKS: sat and chroma, then the contrast masks; POSE_SLACK_PX slack:
    a network's answer has no blob of its own). settings (V3Settings): the camera (spec), the cube's edge radius, and
    the response the fit decoded (common.RESPONSES): side_support reads the raw image, so the
    fit's noise scale (of the linearised image) is its noise only under a linear response;
    under another the raw image's own (image_noise) is used. A non-finite pose scores 0. An
    image that is not the camera's size in uint8 RGB is one UserError (checked_image)."""
    rgb = checked_image(rgb, settings.spec)
    pose = np.asarray(pose, np.float64)
    if not np.isfinite(pose).all():
        return Verdict(0.0, np.zeros(4), 1.0)
    cam = camera(rgb.shape[0], settings.edge_m, settings.spec)
    sigma = 0.0 if fit is None else fit.outline_slack
    noise = (None if fit is None or not np.isfinite(fit.scale) or settings.response != "linear"
             else fit.scale)                  # None: side_support reads image_noise(rgb)
    support = side_support(rgb, cam, pose, sigma, noise)
    contours = None
    if miss is None:
        miss = 1.0
        for masks_of in CHECK_MASKS:     # the contrast tier only when sat and chroma do not pass it
            found = blobs_holding(cam, pose, masks_of(rgb))
            m = min([outline_miss(cam, pose, c, rgb.shape, POSE_SLACK_PX) for c in found],
                    default=1.0)
            if contours is None or m < miss:
                miss, contours = m, found
            if miss < ACCEPT_MISS:
                break
    if miss > 0 and walls_shown(rgb, cam, pose, sigma, noise):
        miss = min(miss, face_miss(rgb, cam, pose, POSE_SLACK_PX if fit is None else sigma,
                                   contours))
    terms = [float(support.min()), 1.0 - miss / MISS_ZERO]
    residual = None
    if fit is not None:
        residual = float(fit.residual) if not fit.failed else float("inf")
        terms.append(1.0 - residual / RESIDUAL_ZERO if np.isfinite(residual) else 0.0)
    score = float(np.prod(np.clip(terms, 0.0, 1.0)))
    return Verdict(score, support, float(miss), residual)


def score_v3(rgb, settings=V3Settings()):
    """v3's answer and its score on one image: ((x, y, yaw folded) or None, Verdict). No
    candidate fitted = nothing found, score 0. settings: as detect_full's (V3Settings)."""
    i, cands = detect_full(rgb, settings)
    if i is None:
        return None, Verdict(0.0, np.zeros(4), 1.0)
    c = cands[i]
    pose = c.fit.pose
    return ((float(pose[0]), float(pose[1]), float(fold_yaw(pose[2]))),
            score_pose(rgb, pose, c.fit, c.miss, settings))


def score_v3_pair(rgb, settings=V3Settings()):
    """score_v3 as (answer or None, score)."""
    pose, verdict = score_v3(rgb, settings)
    return pose, verdict.score


def verified(predict_poses, settings=V3Settings()):
    """A pose predictor (batch -> (B, 3)) scored by v3's verification at each answer
    (score_pose without a fit: edge support along the top face's sides and the outline
    against the blob there): predict.py --verify's score of a network (its default is the
    network's own, model.peak_score). settings: as score_pose takes them (V3Settings; the
    networks' loaders give the camera's response alone)."""
    def predict(batch):
        pose = predict_poses(batch)
        scores = np.array([score_pose(np.asarray(rgb), p, settings=settings).score
                           for rgb, p in zip(batch, pose)])
        return pose, scores
    predict.description = getattr(predict_poses, "description", "") + " + v3 verification"
    return predict
