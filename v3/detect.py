"""Detection: the cube among one image's blobs. v1's `sat` blobs and the pieces a wider opening
cuts them into are the candidates, each with a start; they are fitted best-first until one
passes the shape check after its fit (the model's outline must run along the blob's:
outline_miss); when none does, a chroma mask's blobs are tried; the fitted candidate with
the fewest outline misses wins (detect_full, detect_v3). Its tuning constants were chosen on
train images (hard, easy and field train and corruptions of them; docs/v3.md, "What was
chosen on what"); the shape check's threshold was read from mini renders that were not val
images.
"""
import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit

from common import IMG, MIN_AREA_PX, UserError, fold_yaw
from v1.detect import KERNEL, make_mask, run_timed
from v3.band import YCC
from v3.fit import Fit, fit_model, init_pose
from v3.geometry import camera, corners_px, hull_order
from v3.response import linearised
from v3.settings import V3Settings
from v3.table import contrast_masks


MASK_METHOD = "sat"
MAX_CANDIDATES = 5            # blobs tried per image, largest first
MAX_FITS = 4                  # ... of which at most this many are fitted
SPLIT_KERNEL = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7))   # blobs_of's wider opening
SPLIT_SAME = 0.15             # a piece within this fraction of a blob's area is that blob
SMALL_AREA = 0.3              # a blob under this fraction of the silhouette is tried last
MERGED_AREA = 1.1             # a blob this much larger than the cube's silhouette: joined?
CHROMA_MIN = 20.0             # chroma_mask: levels of chroma from the table's
OUTLINE_PX = 2.0              # shape check: a model outline point this far from the blob's
ACCEPT_MISS = 0.15            # outline is a miss; this few misses: the cube, stop looking
MISS_TIE = 0.05               # fitted candidates this close in misses: the lower residual


def mask_blobs(mask, min_area=MIN_AREA_PX):
    """Outer contours of a binary mask above the area floor (Camera.min_area), largest first."""
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    areas = [cv2.contourArea(c) for c in contours]
    order = sorted((i for i, a in enumerate(areas) if a >= min_area), key=lambda i: -areas[i])
    return [contours[i] for i in order], [areas[i] for i in order]


def blobs_of(mask, k=MAX_CANDIDATES, min_area=MIN_AREA_PX):
    """The blobs of a mask, opened 3 x 3 (v1's speckle removal), then the pieces a wider
    opening (SPLIT_PX disc) cuts them into: a cube whose image touches a neighbour's (a
    tall object nearer the axis leans onto it, a blur joins them) is one blob, but its
    ~20 px body survives an opening that cuts the neighbour's narrow joint off. Pieces
    whose area matches a blob's (nothing was cut) are left out. Largest first, k of each."""
    base = cv2.morphologyEx(mask, cv2.MORPH_OPEN, KERNEL)
    blobs, areas = mask_blobs(base, min_area)
    pieces, p_areas = mask_blobs(cv2.morphologyEx(base, cv2.MORPH_OPEN, SPLIT_KERNEL), min_area)
    new = [c for c, a in zip(pieces, p_areas)
           if all(abs(a - b) > SPLIT_SAME * b for b in areas)]
    return blobs[:k] + new[:k]


def chroma_mask(rgb):
    """The fallback mask: pixels whose chroma (JPEG's Cb, Cr) is CHROMA_MIN levels or more
    from the table's, taken as the image's median (the table fills most of the frame).
    Relative to the table, so a white balance that tints it, or an exposure that clips a
    pale cube on a white table to S < SAT_MIN_S, does not decide; a grey table's shadows
    and texture change its luma, not its chroma."""
    cc = np.ascontiguousarray((rgb.reshape(-1, 3).astype(np.float32)
                               @ YCC[1:].T.astype(np.float32)).T)                 # (2, N)
    # per channel on contiguous rows: the same medians and sums as over axis 0 of (N, 2),
    # several times faster (the hybrid verifies every fit with this mask)
    d0, d1 = cc[0] - np.median(cc[0]), cc[1] - np.median(cc[1])
    return (d0 * d0 + d1 * d1 >= CHROMA_MIN ** 2).reshape(rgb.shape[:2]).astype(np.uint8) * 255


def candidate_blobs(rgb, k=MAX_CANDIDATES, min_area=MIN_AREA_PX):
    """v1's `sat` blobs and their split pieces (blobs_of), largest first: the cube is among
    the saturated things, not necessarily the biggest."""
    return blobs_of(make_mask(rgb, MASK_METHOD), k, min_area)


def blobs_holding(cam, pose, masks):
    """The blobs of the masks (blobs_of) that hold the fitted silhouette's centre: the ones
    the shape check compares the fit with when no blob was given."""
    pts, _ = corners_px(cam, *pose)
    centre = tuple(float(c) for c in pts.mean(0))
    return [c for m in masks for c in blobs_of(m, min_area=cam.min_area)
            if cv2.pointPolygonTest(c, centre, False) >= 0]


def outline_samples_numpy(hull):
    """Points every 0.5 px (at most) along the closed polygon `hull` (k, 2), each edge's
    samples at the centres of its equal parts. The NumPy _outline_samples_nb compiles."""
    ends = np.roll(hull, -1, axis=0)
    n = np.maximum(np.ceil(np.hypot(*(ends - hull).T) / 0.5).astype(int), 1)
    t = np.concatenate([(np.arange(k) + 0.5) / k for k in n])
    a = np.repeat(hull, n, axis=0)
    return a + t[:, None] * (np.repeat(ends, n, axis=0) - a)


@njit(cache=True)
def _outline_samples_nb(hull):
    k = hull.shape[0]
    n = np.empty(k, np.int64)
    for e in range(k):
        f = (e + 1) % k
        n[e] = max(int(math.ceil(math.hypot(hull[f, 0] - hull[e, 0],
                                            hull[f, 1] - hull[e, 1]) / 0.5)), 1)
    s = np.empty((n.sum(), 2))
    j = 0
    for e in range(k):
        f = (e + 1) % k
        for i in range(n[e]):
            t = (i + 0.5) / n[e]
            for c in range(2):
                s[j, c] = hull[e, c] + t * (hull[f, c] - hull[e, c])
            j += 1
    return s


def exact_distance(img):
    """cv2's precise L2 distance transform of a uint8 image (distance of each pixel to the
    nearest zero pixel), correctly rounded. cv2 returns some distances 1 ulp off, and which
    ones depends on where its buffers happen to lie in memory (seen single-threaded, with
    the same input): a fit's answer then depended on what the process ran before. The
    precise transform is exact in the squared distance, an integer, so rounding that
    and taking the float32 square root gives the one true value whatever cv2 did."""
    d = cv2.distanceTransform(img, cv2.DIST_L2, cv2.DIST_MASK_PRECISE).astype(np.float64)
    return np.sqrt(np.rint(d * d)).astype(np.float32)


def outline_miss(cam, pose, contour, shape, slack=0.0, face=False):
    """The shape check: the fraction of the model silhouette's outline at pose (sampled every
    0.5 px) that lies more than OUTLINE_PX + slack from the blob's outline (face: the top
    face's outline instead, v3.score's reading of a blob that left a dark wall out). The cube's
    projected size and shape are fixed by the camera model, so its blob's outline runs
    along the fitted one (misses ~0), while a disc, a mat or a sphere of any size leaves
    corners or sides unmatched (misses >~ 0.3 on the val-free mini renders this was read
    from). It only looks at the model's outline, so a blob that merged with a neighbour
    (more outline, not less) still passes."""
    pts, _ = corners_px(cam, *pose)
    pts = pts[:4] if face else pts
    s = _outline_samples_nb(np.ascontiguousarray(pts[hull_order(pts)]))
    # distance transform of the blob outline, on a crop holding both outlines
    x, y, w, h = cv2.boundingRect(contour)
    m = int(math.ceil(OUTLINE_PX + slack)) + 2
    u0 = max(min(x, int(s[:, 0].min())) - m, 0)
    v0 = max(min(y, int(s[:, 1].min())) - m, 0)
    u1 = min(max(x + w, int(s[:, 0].max()) + 1) + m, shape[1])
    v1 = min(max(y + h, int(s[:, 1].max()) + 1) + m, shape[0])
    img = np.full((v1 - v0, u1 - u0), 255, np.uint8)
    cv2.drawContours(img, [contour], -1, 0, 1, offset=(-u0, -v0))
    dt = exact_distance(img)
    ui = np.clip(np.round(s[:, 0]).astype(int) - u0, 0, u1 - u0 - 1)
    vi = np.clip(np.round(s[:, 1]).astype(int) - v0, 0, v1 - v0 - 1)
    return float(np.mean(dt[vi, ui] > OUTLINE_PX + slack))


def body_start(cam, rgb, contour):
    """A start for a blob that is the cube joined to a neighbour (more area than the cube's
    silhouette could have): the centre of its thickest part (the maximum of the distance
    transform: the cube's ~20 px body is thicker than a sphere's, a capsule's or a mat's
    joint) and the yaw of the edges around it -- the 4-fold circular mean of the image
    gradient's direction weighted by its squared magnitude, over the disc the cube's
    image can cover (a square's edges point at yaw and yaw + 90 deg, so g^4 / |g|^2 adds
    them up; the neighbour's curved or shorter edges dilute it less than they bias the
    blob's moments and minAreaRect)."""
    x, y, w, h = cv2.boundingRect(contour)
    m = 3
    u0, v0 = max(x - m, 0), max(y - m, 0)
    u1, v1 = min(x + w + m, rgb.shape[1]), min(y + h + m, rgb.shape[0])
    mask = np.zeros((v1 - v0, u1 - u0), np.uint8)
    cv2.drawContours(mask, [contour], -1, 1, thickness=cv2.FILLED, offset=(-u0, -v0))
    dt = exact_distance(mask)     # exact: a blob's ridge of equal maxima is common, and
    vc, uc = np.unravel_index(int(np.argmax(dt)), dt.shape)   # argmax takes its first
    uc, vc = uc + u0, vc + v0
    r = int(math.ceil(cam.half * math.sqrt(2.0) * cam.s_top)) + 2
    a0, b0 = max(uc - r, 0), max(vc - r, 0)
    crop = rgb[b0:vc + r + 1, a0:uc + r + 1].astype(np.float32) @ YCC.T.astype(np.float32)
    yy, xx = np.mgrid[b0:b0 + crop.shape[0], a0:a0 + crop.shape[1]]
    inside = (xx - uc) ** 2 + (yy - vc) ** 2 <= r * r
    s4 = 0j
    for c in range(3):                 # per channel: an edge's luma and chroma steps can
        gx = cv2.Sobel(crop[..., c], cv2.CV_32F, 1, 0)     # have opposite signs
        gy = -cv2.Sobel(crop[..., c], cv2.CV_32F, 0, 1)    # v grows downward
        g = (gx + 1j * gy)[inside].astype(np.complex128)
        s4 += (g ** 4 / np.maximum(np.abs(g) ** 2, 1e-12)).sum()
    yaw = math.atan2(s4.imag, s4.real) / 4
    return np.array([(uc - cam.cu) / cam.s_top, (cam.cv - vc) / cam.s_top, yaw])


@dataclass
class Candidate:
    """One blob, its start, its shape check at the start and, once fitted, the Fit and
    the shape check at the fitted pose."""
    contour: np.ndarray
    start: np.ndarray
    miss0: float
    fit: Fit = None
    miss: float = 1.0


def shape_check(cam, fit, contours, shape):
    """The verify-after-fit step detection and refine share: detection's shape check of a
    fitted pose against the blobs it may be (outline_miss with the fit's blur slack, the
    fewest misses over `contours`; 1 when there are none), and the verdict: the fit ran
    and misses less than ACCEPT_MISS of the outline. Returns (miss, passed)."""
    miss = 1.0
    for c in contours:
        miss = min(miss, outline_miss(cam, fit.pose, c, shape, fit.outline_slack))
    return miss, not fit.failed and miss < ACCEPT_MISS


def candidates_of(cam, rgb, contour):
    """A blob's candidates, each with the shape check at its start: v1's debiased reading
    (init_pose), and also a start on the blob's body (body_start) when that reading already
    misses the outline or the blob has more area than the cube's silhouette there (perhaps
    joined to a neighbour). A blob far smaller than the silhouette (a sphere, a fragment)
    gets a miss above 1 instead of a shape check: it is tried last."""
    p0 = init_pose(cam, contour)
    pts, _ = corners_px(cam, *p0)
    ratio = cv2.contourArea(contour) / cv2.contourArea(pts[hull_order(pts)].astype(np.float32))
    if ratio < SMALL_AREA:
        return [Candidate(contour, p0, 1.0 + SMALL_AREA - ratio)]
    out = [Candidate(contour, p0, outline_miss(cam, p0, contour, rgb.shape))]
    if out[0].miss0 > ACCEPT_MISS or ratio > MERGED_AREA:
        p1 = body_start(cam, rgb, contour)
        out.append(Candidate(contour, p1, outline_miss(cam, p1, contour, rgb.shape)))
    return out


def propose_candidates(cam, rgb, contours):
    """Every blob's candidates (candidates_of), in blob order."""
    return [cd for c in contours for cd in candidates_of(cam, rgb, c)]


def fit_best_first(cam, rgb, cands, robust, fit_blur, face_model="flat"):
    """Fit the candidates in order of their start's shape check, at most MAX_FITS of them,
    until one passes the shape check after fitting (shape_check). Sets each fitted
    Candidate's fit and miss; returns (their indices in fitting order, whether one passed)."""
    fitted = []
    for i in sorted(range(len(cands)), key=lambda i: cands[i].miss0)[:MAX_FITS]:
        cd = cands[i]
        cd.fit = fit_model(rgb, cam, cd.start, fit_blur=fit_blur, robust=robust,
                           face_model=face_model)
        cd.miss, passed = shape_check(cam, cd.fit, [cd.contour], rgb.shape)
        fitted.append(i)
        if passed:
            return fitted, True
    return fitted, False


def choose_candidate(cands, fitted):
    """The winner among the fitted candidates (indices): the fewest outline misses, ties
    within MISS_TIE going to the lower residual; None when none was fitted."""
    if not fitted:
        return None
    best = min(cands[i].miss for i in fitted)
    tied = [i for i in fitted if cands[i].miss <= best + MISS_TIE]
    return min(tied, key=lambda i: cands[i].fit.residual)


def checked_image(rgb, spec=None):
    """rgb as an (H, W, 3) uint8 array of the camera's size (spec's width and height; None =
    the scene's, IMG x IMG), else one UserError. Without it a smaller image is fitted as if
    the same camera had rendered it smaller (a 64 px image: a pose 74 mm off) and a float
    one is thresholded on the wrong scale; the check costs a microsecond per image."""
    a = np.asarray(rgb)
    h, w = (IMG, IMG) if spec is None else (spec.height, spec.width)
    if a.dtype != np.uint8 or a.shape != (h, w, 3):
        raise UserError(f"v3 takes one ({h}, {w}, 3) uint8 RGB image (the camera's size), got "
                        f"{a.shape} {a.dtype}")
    return a


# the candidate sources after the `sat` blobs, each tried only when none before it gave a
# candidate that passes the shape check (so every image the earlier ones serve keeps its
# answer): the chroma mask (a pale cube clipped on a white table), then the masks of what
# does not fit the table's colour field (v3.table: a grey, black or desaturated cube)
FALLBACK_MASKS = (lambda rgb: [chroma_mask(rgb)], contrast_masks)
# the masks a finished pose (a refined start, a network's answer) is checked against, tier by
# tier: the contrast masks only when the sat and chroma masks hold no blob it passes, so a
# pose those masks verify keeps its verdict, and a grey or dark cube, which only the contrast
# masks hold, can still pass (refine.verify_fit, score.score_pose)
CHECK_MASKS = (lambda rgb: (make_mask(rgb, MASK_METHOD), chroma_mask(rgb)), contrast_masks)


def detect_full(rgb, settings=V3Settings()):
    """The cube among one image's blobs: every candidate gets the shape check at its start
    (cheap), then they are fitted best-first until one passes it after fitting
    (miss < ACCEPT_MISS), at most MAX_FITS of them; when none passes, the chroma_mask's
    blobs are tried the same way (at most MAX_FITS more). The fitted candidate with the
    fewest outline misses wins (ties within MISS_TIE: the lower residual). The fits read
    the image decoded through the camera's response (linearised); blobs and starts the
    image as it is. settings: the camera's response, the cube's edge radius the model
    assumes, the camera and the widest blur the fit may estimate, and whether the fit is
    robust and fits the blur (V3Settings; the default: the scene's camera, a sharp cube,
    linear). Returns (index of the winner or None, [Candidate, ...]). An image that is
    not the camera's size in uint8 RGB is one UserError (checked_image)."""
    robust, fit_blur = settings.robust, settings.fit_blur
    rgb = checked_image(rgb, settings.spec)
    cam = camera(rgb.shape[0], settings.edge_m, settings.spec, settings.blur_max_px)
    lin = linearised(rgb, settings.response)
    cands = propose_candidates(cam, rgb, candidate_blobs(rgb, min_area=cam.min_area))
    fitted, passed = fit_best_first(cam, lin, cands, robust, fit_blur, settings.face_model)
    for masks in FALLBACK_MASKS:
        if passed:
            break
        blobs = [c for m in masks(rgb) for c in blobs_of(m, min_area=cam.min_area)]
        more = propose_candidates(cam, rgb, blobs)
        got, passed = fit_best_first(cam, lin, more, robust, fit_blur, settings.face_model)
        fitted += [len(cands) + i for i in got]
        cands += more
    return choose_candidate(cands, fitted), cands


def detect_v3(rgb, settings=V3Settings()):
    """One uint8 RGB image (H, W, 3) -> (x_m, y_m, yaw_rad folded into [0, pi/2)), or None
    when the `sat` prior finds no blob above the area floor. settings: the camera's
    response, the cube's edge radius, the camera and the blur bound (V3Settings; a
    regime's: V3Settings.for_regime). An image of another size or dtype is one UserError
    (checked_image), not a pose fitted through the wrong camera."""
    i, cands = detect_full(rgb, settings)
    if i is None:
        return None
    pose = cands[i].fit.pose
    return float(pose[0]), float(pose[1]), float(fold_yaw(pose[2]))


def detect_poses_v3(images, progress=True, desc="v3", settings=V3Settings()):
    """detect_v3 over an image array, timed like v1: (pred (N, 3), per-image seconds (N,))."""
    return run_timed(images, functools.partial(detect_v3, settings=settings), progress, desc)
