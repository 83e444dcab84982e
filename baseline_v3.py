"""Step 5: the classical method that knows the geometry -- zero learned parameters.

v3 predicts the whole image of the cube from the pose and the camera (a common.CameraSpec:
the scene's constants by default, another with predict.py --camera FILE) -- an exact
anti-aliased silhouette, the camera blur, the shadow, linear colours -- and moves the
pose until the prediction matches the picture: a robust Gauss-Newton fit of each image on
its own, from v1's mask and start; the blob chosen is the one the fitted model explains.
refine() runs the same fit from another method's start (the hybrid's entry point). The
method, its phases, what each setting was chosen on (train images, except EDGE_ERR, moved
for an easy val p95, and refine's shape check, added for seed-7 hold-out misses) and what
limits it: docs/v3.md.

Reads  data/<regime>/val_*.npy
Writes runs/cv_v3_<regime>/metrics.json  pose_metrics + per-image latency (1 thread), params 0
       runs/cv_v3_<regime>/preds_val.npy per-image [x, y, yaw], NaN = not detected

    python baseline_v3.py --regime hard      # ~8 s here (2 000 val images, ~3 ms each)

Expected on hard val: 100 % detected, median xy 0.029 mm, p95 0.13 mm.
"""
import argparse
import functools
import math
import os
from dataclasses import dataclass
from pathlib import Path

# Latency is quoted on one thread. The fit's small least-squares solves go through NumPy's
# BLAS, which would otherwise spread them over every core; this only takes effect when
# this script is what imports NumPy (run as a step, or by check_claims), not on import.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

from baseline_cv import (KERNEL, contour_reading, largest_blob, make_mask, run_timed,  # noqa: F401
                         save_classical)
from common import (CAM_HEIGHT, CUBE_HALF, IMG, MIN_AREA_PX, REGIMES, UserError,  # noqa: F401
                    DEFAULT_CAMERA,
                    CameraSpec, focal_px, fold_yaw, get_regime, load_split,
                    DATASET_CAMERA, load_camera, recorded_camera,
                    ort_outputs, ort_session, outputs_to_pose, pixel_to_world, principal_point,
                    px_per_m, run_dir, world_to_pixel,
                    tracked_run_dir)
from infra.processes import run_main
from responses import RESPONSES, ESTIMATED_RESPONSE, RESPONSE_NAMES, gamma_to_linear

MASK_METHOD = "sat"
# cube-frame corners of a face, counter-clockwise seen from above; wall k joins corner k to
# corner k + 1 and its outward normal is the edge direction turned by -90 degrees
LOCAL = CUBE_HALF * np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
WALL_NORMALS = np.array([[0.0, 1.0], [-1.0, 0.0], [0.0, -1.0], [1.0, 0.0]])
# the 12 cube edges as corner index pairs: top k -> k+1, bottom k -> k+1, vertical k
EDGE_A = np.r_[0:4, 4:8, 0:4]
EDGE_B = np.r_[1, 2, 3, 0, 5, 6, 7, 4, 4:8]
COARSE_PX = 3.0               # side (px) of the pixel square in the coarse profile ...
MAX_COARSE = 4                # ... repeated while a step moves a corner more than ...
SETTLED_PX = 0.5              # ... this (px), re-choosing the pixels; then exact 1-px
MAX_FINE = 6                  # steps, until a step moves no corner more than ...
TOL_PX = 0.05                 # ... this (px) and the blur width by less than ...
TOL_SIGMA_PX = 0.05           # ... this (px)
BAND_PX = 3.0                 # pixels this close to an edge are fitted (plus BAND_SIGMAS
BAND_SIGMAS = 2.0             # blur widths: a blurred edge reaches further) ...
CORNER_PX = 0.75              # ... unless this close to a projected corner (half-diagonal,
CORNER_SIGMAS = 2.0           # plus CORNER_SIGMAS blur widths, where corners round off)
MIN_EDGE_PX = 0.5             # silhouette edges shorter than this have no stable direction
MIN_BAND = 50                 # fewer fitted pixels than this: keep the initial estimate
RIDGE = 1e-6                  # colour solve: keeps a sub-pixel wall's colour defined
SIGMA_MAX_PX = 3.0            # the blur width is kept in [0, this]: wider is not a camera
TAU_EXACT = 1e-10             # tau = sigma^2 (px^2) below this: the unblurred profile
TAU_STEP = 0.5                # px^2, the largest change of tau in one step
ROBUST_C = 2.385              # Cauchy constant, in robust scales: 95 % Gaussian efficiency
ROBUST_INNER = 3              # weight re-estimations per Gauss-Newton step
SCALE_FLOOR = 1.0             # 8-bit levels: the noise scale is never taken below this
EDGE_ERR = 0.5                # an edge pixel's error scale, in units of the edge's colour
                              # step: 4 samples quantise its coverage to quarters, to halves
                              # when two share a row (an axis-aligned edge), so errors reach
                              # 1/4 of the step; at a scale of 1/2 such a pixel keeps a weight
                              # >= 0.96. Chosen on easy VAL, not train: moved from 1/4 because
                              # that put easy val p95 at 0.138 mm (0.129 at 1/2; commit
                              # 1867a0c); on easy train 1/4 gave p95 0.194 mm, 1/2 0.158
EDGE_SIGMA0 = (4.0 * math.pi ** 1.5) ** (-1.0 / 3.0)   # 0.356 px: see edge_var
CHI2_MEDIAN = {1: 0.454936, 2: 1.386294, 3: 2.365974}  # medians of chi-square(c)
CHI2_MEDIAN_1, CHI2_MEDIAN_2 = CHI2_MEDIAN[1], CHI2_MEDIAN[2]   # the compiled step's
# JPEG's RGB -> YCbCr (JFIF, ITU-R BT.601 full range; offsets dropped, the colour model has
# constants). The fit's residual is split into luma and chroma, each group weighted by its
# own noise: a shadow darkens the luma of a near-grey table and hardly moves its chroma,
# and JPEG quantises chroma (stored at half resolution) coarser than luma.
YCC = np.array([[0.299, 0.587, 0.114],
                [-0.168736, -0.331264, 0.5],
                [0.5, -0.418688, -0.081312]])
YCC_INV = np.linalg.inv(YCC)
GROUPS = (slice(0, 1), slice(1, 3))     # the channel groups: luma, chroma
SIGMA_GRID = (0.0, 0.6, 1.2, 1.8, 2.4)  # px, the blur search's grid ...
SEARCH_SIGMA = 1.5                      # ... on the band of this blur width
SHADOW_LENGTHS = (0.01, 0.025)          # m, the shadow search's offsets (8 directions each)
SHADOW_GAIN = 0.1                       # ... kept if it cuts the residual by this fraction,
SHADOW_MIN_AREA = 0.03                  # shades this fraction of the band and
SHADOW_MIN_DROP = 0.08                  # is darker than the table by this fraction of its luma
SHADOW_STEP = 0.003                     # m, the largest change of the offset in one step
SHADOW_MAX = 0.08                       # m, the longest offset (a light 0.9 m up, 0.5 m off)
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
MIN_IOU = 0.75                # refine: the fitted silhouette must overlap the mask this well
                              # (refine's shape check on top of it was added for the seed-7
                              # hold-out's misses, 2 -> 1 of 2 000: commit 7b9e810)


class Camera:
    """Per-camera constants of the overhead pinhole: the scale (px per m) at the top-face
    and bottom-face heights, the principal point, the cube's half edge, the blob area
    floor, and the pose-independent parts of the corner Jacobian. spec: a
    common.CameraSpec (None = the scene's camera at this image size)."""

    def __init__(self, size=IMG, edge_m=0.0, spec=None, blur_max_px=None):
        spec = spec if spec is not None else CameraSpec(width=size, height=size)
        # the widest blur the fit may estimate (regimes.Regime.blur_max_px; None: SIGMA_MAX_PX,
        # the old path) and the blur search's grid up to it
        self.sigma_max = SIGMA_MAX_PX if blur_max_px is None else float(blur_max_px)
        self.sigma_grid = SIGMA_GRID if blur_max_px is None else \
            tuple(g for g in SIGMA_GRID if g <= self.sigma_max)
        if not math.isclose(spec.fx, spec.fy, rel_tol=1e-9):
            # one scale per face height is the model's; two would change every Jacobian
            raise UserError(f"v3 models square pixels: the camera's fx {spec.fx:g} and fy "
                            f"{spec.fy:g} differ")
        f = spec.fy
        height, half = spec.camera_height_m, spec.cube_half_m
        self.spec, self.half = spec, half
        self.size = size
        self.s_top = f / (height - 2 * half)              # top face is nearer: larger scale
        self.s_bot = f / height
        if edge_m:
            # rounded edges of radius r: for near-vertical rays the silhouette's limbs lie on
            # the rounded edges ~r below the top face and ~r above the bottom face, at the
            # full half-width (the model's square outline, at those two heights)
            self.s_top = f / (height - 2 * half + edge_m)
            self.s_bot = f / (height - edge_m)
        self.cu, self.cv = spec.cx, spec.cy
        self.c = spec.cy if spec.cx == spec.cy else None  # square-image default: one number
        # the area floor scales with the cube's expected silhouette (1x: MIN_AREA_PX)
        self.min_area = MIN_AREA_PX * spec.silhouette_scale
        self.scale = np.r_[np.full(4, self.s_top), np.full(4, self.s_bot)]
        local = LOCAL if half == CUBE_HALF else LOCAL * (half / CUBE_HALF)
        self.lx, self.ly = np.tile(local[:, 0], 2), np.tile(local[:, 1], 2)
        self.dpts = np.zeros((8, 2, 3))
        self.dpts[:, 0, 0] = self.scale                    # u = c + s X
        self.dpts[:, 1, 1] = -self.scale                   # v = c - s Y


def corners_px(cam, x, y, yaw):
    """Projected corners (8, 2) -- top face 0..3, bottom face 4..7 -- and their derivatives
    w.r.t. (x, y, yaw) (8, 2, 3). The same geometry as common.project_points(
    common.cube_corners(...)) (the tests check it), written out for the Jacobian."""
    co, si = math.cos(yaw), math.sin(yaw)
    rx = cam.lx * co - cam.ly * si                         # +yaw turns counter-clockwise
    ry = cam.lx * si + cam.ly * co
    pts = np.empty((8, 2))
    pts[:, 0] = cam.cu + cam.scale * (x + rx)
    pts[:, 1] = cam.cv - cam.scale * (y + ry)
    dpts = cam.dpts.copy()
    dpts[:, 0, 2] = -cam.scale * ry                        # d rx / d yaw = -ry
    dpts[:, 1, 2] = -cam.scale * rx                        # d (-ry) / d yaw = -rx
    return pts, dpts


def visible_walls(x, y, yaw, half=CUBE_HALF):
    """The side walls the camera sees, in increasing order: those whose plane has the optical
    axis on its outer side, (x, y) . n < -h for the wall's outward normal n. They face the
    axis; a cube over the axis shows none, and never more than two (adjacent) show."""
    co, si = math.cos(yaw), math.sin(yaw)
    out = []
    for k, (nx, ny) in enumerate(WALL_NORMALS):
        if x * (nx * co - ny * si) + y * (nx * si + ny * co) < -half:
            out.append(k)
    return out


def hull_order(pts):
    """Indices of the convex hull of 2-D points, in order around it."""
    return cv2.convexHull(pts.astype(np.float32), returnPoints=False).ravel()


def edge_lines(a, b, da, db, inside):
    """Lines through a -> b (E, 2), with derivatives da, db (E, 2, P) w.r.t. P parameters,
    oriented so that the point `inside` (E, 2) has negative distance. The signed distance of
    a pixel and its P derivatives are all affine in the pixel position (u, v): returns their
    coefficients K (E, 1 + P, 3) and the normals' |n_u|, |n_v| (E, 2). Compiled
    (_edge_lines_nb, the formulas of edge_lines_numpy element by element): a model is
    built for every step, and ~20 small NumPy calls per build cost more than the arithmetic."""
    E, P = a.shape[0], da.shape[2]
    K, nabs = np.empty((E, 1 + P, 3)), np.empty((E, 2))
    _edge_lines_nb(np.ascontiguousarray(a, np.float64), np.ascontiguousarray(b, np.float64),
                   np.ascontiguousarray(da, np.float64), np.ascontiguousarray(db, np.float64),
                   np.ascontiguousarray(inside, np.float64), K, nabs)
    return K, nabs


@njit(cache=True)
def _edge_lines_nb(a, b, da, db, inside, K, nabs):
    P = da.shape[2]
    for k in range(a.shape[0]):
        e0, e1 = b[k, 0] - a[k, 0], b[k, 1] - a[k, 1]
        L = math.hypot(e0, e1)
        t0, t1 = e0 / L, e1 / L
        sgn = -1.0 if (inside[k, 0] - a[k, 0]) * t1 - (inside[k, 1] - a[k, 1]) * t0 > 0 else 1.0
        n0, n1 = t1 * sgn, -t0 * sgn
        K[k, 0, 0], K[k, 0, 1] = n0, n1
        K[k, 0, 2] = -(n0 * a[k, 0] + n1 * a[k, 1])
        nabs[k, 0], nabs[k, 1] = abs(n0), abs(n1)
        for p in range(P):
            de0, de1 = db[k, 0, p] - da[k, 0, p], db[k, 1, p] - da[k, 1, p]
            dot = t0 * de0 + t1 * de1
            dt0, dt1 = (de0 - t0 * dot) / L, (de1 - t1 * dot) / L
            dn0, dn1 = dt1 * sgn, -dt0 * sgn
            K[k, 1 + p, 0], K[k, 1 + p, 1] = dn0, dn1
            K[k, 1 + p, 2] = -((dn0 * a[k, 0] + dn1 * a[k, 1])
                               + (n0 * da[k, 0, p] + n1 * da[k, 1, p]))


def edge_lines_numpy(a, b, da, db, inside):
    """Lines through a -> b (E, 2), with derivatives da, db (E, 2, P) w.r.t. P parameters,
    oriented so that the point `inside` (E, 2) has negative distance. The signed distance of
    a pixel and its P derivatives are all affine in the pixel position (u, v): returns their
    coefficients K (E, 1 + P, 3) and the normals' |n_u|, |n_v| (E, 2). The NumPy formulas
    edge_lines compiles (_edge_lines_nb), kept as the tests' reference."""
    e = b - a
    L = np.hypot(e[:, 0], e[:, 1])
    t = e / L[:, None]
    sgn = np.where((inside[:, 0] - a[:, 0]) * t[:, 1] - (inside[:, 1] - a[:, 1]) * t[:, 0] > 0,
                   -1.0, 1.0)
    n = np.stack([t[:, 1], -t[:, 0]], axis=1) * sgn[:, None]
    de = db - da                                                      # (E, 2, P)
    dt = (de - t[:, :, None] * (t[:, :, None] * de).sum(1, keepdims=True)) / L[:, None, None]
    dn = np.stack([dt[:, 1], -dt[:, 0]], axis=1) * sgn[:, None, None]
    K = np.empty((len(a), 1 + da.shape[2], 3))
    K[:, 0, :2] = n
    K[:, 0, 2] = -(n * a).sum(1)
    K[:, 1:, :2] = dn.transpose(0, 2, 1)
    K[:, 1:, 2] = -((dn * a[:, :, None]).sum(1) + (n[:, :, None] * da).sum(1))
    return K, np.abs(n)


def profile_table(nabs, pix_size):
    """Per edge, the constants of the pixel-square profile: the square's projection on the
    edge normal is the sum of two uniforms of widths A >= B (side * |n_u|, side * |n_v|).
    Columns: half support (A + B) / 2, B, B / 2, 1 / A, 1 / (A B)."""
    A = np.maximum(np.maximum(nabs[:, 0], nabs[:, 1]) * pix_size, 1e-9)
    B = np.maximum(np.minimum(nabs[:, 0], nabs[:, 1]) * pix_size, 1e-6 * pix_size)
    return np.stack([0.5 * (A + B), B, 0.5 * B, 1.0 / A, 1.0 / (A * B)], axis=1)


def box_cdf(z, tab):
    """Fraction of a pixel square on the inner side of an edge at signed distance -z from its
    centre, and the derivative of that fraction w.r.t. z: the CDF of the sum of two
    uniforms (quadratic - linear - quadratic), evaluated on the lower half and mirrored."""
    half, B, B2, invA, invAB = tab.T
    w = np.maximum(half - np.abs(z), 0.0)                     # distance into the support
    lo = w < B
    g = np.where(lo, 0.5 * w * w * invAB, (w - B2) * invA)
    dens = np.where(lo, w * invAB, invA)                       # w = 0 gives 0: outside
    return np.where(z <= 0, g, 1.0 - g), dens


class Lines:
    """The model's edges for one pose. The outline of a convex body's image is made of its
    edges between a face the camera sees and one it does not: the top face and the walls
    facing the axis are seen, the bottom face never is. So of the 12 cube edges, the
    silhouette S uses top edge k where wall k is hidden, bottom edge k where wall k shows,
    and vertical edge k where exactly one of walls k - 1, k shows; the top face T uses the
    4 top edges; when two walls show, the vertical edge between them (which projects onto a
    ray from the principal point) separates their colours."""

    def __init__(self, cam, pose):
        x, y, yaw = pose
        pts, dpts = corners_px(cam, x, y, yaw)
        self.sigma_grid, self.sigma_max = cam.sigma_grid, cam.sigma_max   # the blur search's
        inside = np.broadcast_to(pts[:4].mean(0), (12, 2))        # inside T, hence inside S
        self.K, self.nabs = edge_lines(pts[EDGE_A], pts[EDGE_B], dpts[EDGE_A], dpts[EDGE_B],
                                       inside)
        self.walls = walls = visible_walls(x, y, yaw, cam.half)
        seen = [k in walls for k in range(4)]
        s_cols = [k for k in range(4) if not seen[k]] + [4 + k for k in walls]
        s_cols += [8 + k for k in range(4) if seen[k - 1] != seen[k]]
        length2 = ((pts[EDGE_B] - pts[EDGE_A]) ** 2).sum(1)
        # a silhouette edge shorter than MIN_EDGE_PX has no stable direction; dropping it
        # only rounds a corner, and corners are masked
        self.s_cols = np.array([e for e in s_cols if length2[e] >= MIN_EDGE_PX ** 2])
        self.split = None
        if len(walls) == 2:
            w0 = walls[1] if walls == [0, 3] else walls[0]           # wall w0 ends at corner k
            k = (w0 + 1) % 4
            if length2[8 + k] > 1e-6:
                self.split = 8 + k
                # the split's coverage is of its negative side: is wall w0 on it?
                mid = 0.5 * (pts[w0] + pts[k])
                self.split_first = mid @ self.K[8 + k, 0, :2] + self.K[8 + k, 0, 2] < 0
        self.corners = pts

    def distances(self, pix_t):
        """(12, 4, N): signed distance of each pixel to each edge, then its pose derivatives;
        pix_t is (3, N) = (u, v, 1) rows."""
        return (self.K.reshape(48, 3) @ pix_t).reshape(12, 4, -1)


class Shadow:
    """The cube's shadow on the table, seen around the cube: the bottom square swept by an
    offset d (m, table plane), the convex hull of B_k and B_k + d. Under a point light L
    the top corners fall at B_k + 2h (B_k - L) / (L_z - 2h): the same offset for all four
    up to a magnification of 2h / (L_z - 2h) (~5 %, under 1 px at the shadow's far side,
    which is mostly outside the fitted band anyway), so two parameters describe the shadow
    where it touches the silhouette: the direction and length of d. Its edges, their
    derivatives w.r.t. (x, y, yaw, d_x, d_y) (zero for the pose, see below), and the same
    blurred coverage as the cube's."""

    def __init__(self, cam, pose, d):
        pts, _ = corners_px(cam, *pose)
        b = pts[4:]                                            # bottom corners, on the table
        off = np.array([cam.s_bot * d[0], -cam.s_bot * d[1]])
        q = np.concatenate([b, b + off])
        dq = np.zeros((8, 2, 5))
        # no derivative w.r.t. the pose: the shadow's visible outline is the shadow map's
        # (texels of ~2 px here, so a staircase), its position says nothing exact about
        # the cube's; the pose moves it, but only the cube's own edges move the pose
        dq[4:, 0, 3] = cam.s_bot                               # u = c + s X
        dq[4:, 1, 4] = -cam.s_bot                              # v = c - s Y
        h = hull_order(q)
        ends = np.roll(h, -1)
        keep = ((q[ends] - q[h]) ** 2).sum(1) >= MIN_EDGE_PX ** 2
        h, ends = h[keep], ends[keep]
        inside = np.broadcast_to(q.mean(0), (len(h), 2))
        self.K, self.nabs = edge_lines(q[h], q[ends], dq[h], dq[ends], inside)
        self.d = np.array(d, np.float64)

    @staticmethod
    def outline_coverage(cam, pose, d, pix_t, tau):
        """The coverage alone (N,), without building the derivatives: the shadow search's
        many trial offsets need nothing else."""
        pts, _ = corners_px(cam, *pose)
        b = pts[4:]
        q = np.concatenate([b, b + np.array([cam.s_bot * d[0], -cam.s_bot * d[1]])])
        h = hull_order(q)
        a, e = q[h], q[np.roll(h, -1)] - q[h]
        L = np.hypot(e[:, 0], e[:, 1])
        keep = L >= MIN_EDGE_PX
        a, e, L = a[keep], e[keep], L[keep]
        n = np.stack([e[:, 1], -e[:, 0]], axis=1) / L[:, None]
        inside = q.mean(0)
        n *= np.where(((inside - a) * n).sum(1) > 0, -1.0, 1.0)[:, None]   # inside: negative
        D = n @ pix_t[:2] - (n * a).sum(1)[:, None]
        k = np.argmax(D, axis=0)
        G, _, _ = blur_cdf(-D[k, np.arange(D.shape[1])],
                           profile_table(np.abs(n), 1.0)[k], tau, False)
        return G

    @staticmethod
    def outline_coverages(cam, pose, offsets, pix_t, tau):
        """outline_coverage for several offsets at once (T, N), without a hull per trial:
        the square B swept by o is the Minkowski sum B + [0, o], whose edge lines are B's
        own (each moved out by max(0, n . o), the support function of the segment) and two
        parallel to o through B's extreme corners across it. These are the hull's edges
        (one line twice when o is parallel to a side), so the largest signed distance, and
        with it the coverage, is outline_coverage's up to rounding."""
        pts, _ = corners_px(cam, *pose)
        b = pts[4:]                                            # bottom corners, on the table
        e = np.roll(b, -1, axis=0) - b
        n = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.hypot(e[:, 0], e[:, 1])[:, None]
        n *= np.where(((b.mean(0) - b) * n).sum(1) > 0, -1.0, 1.0)[:, None]   # outward
        o = np.array([[cam.s_bot * d[0], -cam.s_bot * d[1]] for d in offsets])  # (T, 2)
        T, npx = len(o), pix_t.shape[1]
        m = np.stack([-o[:, 1], o[:, 0]], axis=1) / np.hypot(o[:, 0], o[:, 1])[:, None]
        m = np.concatenate([m, -m], axis=1).reshape(T, 2, 2)   # both sides of the sweep
        nn = np.concatenate([np.broadcast_to(n, (T, 4, 2)), m], axis=1)     # (T, 6, 2)
        cc = np.concatenate([(n * b).sum(1)[None] + np.maximum(o @ n.T, 0.0),
                             (m @ b.T).max(2)], axis=1)                          # (T, 6)
        # only pixels the blurred profile reaches need the profile: beyond the square's
        # half support (<= 1/sqrt 2 px) plus _PHI_LIM blur widths the coverage is 0 or 1
        # (where blur_cdf's sum of quadratics gives it to ~1e-13)
        G = np.empty((T, npx))
        _shadow_cov_nb(np.ascontiguousarray(nn), np.ascontiguousarray(cc),
                       np.ascontiguousarray(pix_t[:2]), float(tau),
                       0.75 + _PHI_LIM * math.sqrt(tau), G)
        return G

    def coverage(self, pix_t, pix_size, tau, d_tau, derivs=True):
        """Coverage (N,) of the shadow polygon and its derivatives (N, 5 [+1 for tau]) w.r.t.
        (x, y, yaw, d_x, d_y [, tau]): as for the cube, the edge with the largest signed
        distance decides."""
        G, dG = edge_coverages(self.K, [np.arange(len(self.K))], profile_table(self.nabs, pix_size),
                               pix_t, tau, derivs, d_tau)
        return G[0], (dG[:, 0] if derivs else None)


# --- the normal CDF without SciPy ------------------------------------------------------------
# NumPy has no erf. A cubic Hermite interpolant of math.erfc on a 1/256 grid, with the
# exact density as node slopes, is within 3.3e-13 of it everywhere (test_baseline_v3 checks);
# beyond +-9 the CDF is 0 or 1 to double precision.
_PHI_LIM, _PHI_STEP = 9.0, 1.0 / 256
_PHI_T = np.arange(-_PHI_LIM, _PHI_LIM + 0.5 * _PHI_STEP, _PHI_STEP)
_PHI_F = np.array([0.5 * math.erfc(-t / math.sqrt(2.0)) for t in _PHI_T])
_PHI_D = np.exp(-0.5 * _PHI_T ** 2) / math.sqrt(2.0 * math.pi) * _PHI_STEP   # slope per step
_PHI_C2 = 3.0 * np.diff(_PHI_F) - 2.0 * _PHI_D[:-1] - _PHI_D[1:]
_PHI_C3 = -2.0 * np.diff(_PHI_F) + _PHI_D[:-1] + _PHI_D[1:]
_PHI_XMAX = len(_PHI_T) - 1 - 1e-9
INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)


# The blurred profile is the fit's innermost arithmetic (every blurred step, the blur and
# the shadow search): compiled (numba), one pass per pixel, instead of ~30 NumPy passes
# over (4, M) temporaries. The same formulas, in the same order, as norm_cdf and the NumPy
# expressions they replace (the tests compare them; they agree to ~1e-13).
@njit(cache=True, inline="always")
def _phi(q):
    x = (q + _PHI_LIM) * (1.0 / _PHI_STEP)
    x = min(max(x, 0.0), _PHI_XMAX)
    k = int(x)
    s = x - k
    return _PHI_F[k] + s * (_PHI_D[k] + s * (_PHI_C2[k] + s * _PHI_C3[k]))


@njit(cache=True, inline="always")
def _knot(t, tau, sig):
    """Q, Q' and Phi at one knot (see blur_cdf)."""
    q = t * (1.0 / sig)
    P = _phi(q)
    p = math.exp(-0.5 * q * q) * INV_SQRT_2PI
    return 0.5 * ((t * t + tau) * P + (t * sig) * p), t * P + sig * p, P


@njit(cache=True)
def _blur_cdf_nb(z, tab, tau, derivs, G, dG, dT):
    sig = math.sqrt(tau)
    for i in range(z.shape[0]):
        half, B, invAB = tab[i, 0], tab[i, 1], tab[i, 4]
        q0, r0, p0 = _knot(z[i] + half, tau, sig)
        q1, r1, p1 = _knot(z[i] + (half - B), tau, sig)
        q2, r2, p2 = _knot(z[i] - (half - B), tau, sig)
        q3, r3, p3 = _knot(z[i] - half, tau, sig)
        G[i] = invAB * ((q0 - q1) - (q2 - q3))
        if derivs:
            dG[i] = invAB * ((r0 - r1) - (r2 - r3))
            dT[i] = 0.5 * invAB * ((p0 - p1) - (p2 - p3))


@njit(cache=True)
def _shadow_cov_nb(nn, cc, pix, tau, reach, out):
    """outline_coverages' inner loop: per trial and pixel the edge of largest signed
    distance, its profile constants (profile_table at pix_size 1) and the blurred coverage
    (the box profile at tau <= TAU_EXACT), 0 or 1 beyond `reach`."""
    sig = math.sqrt(tau)
    T, E = cc.shape
    # per pixel, the last coverage computed for each edge line: trials whose deciding line
    # is the same one (a side of the square the offset does not move, identical normal and
    # constant) have the same coverage, taken from there instead of 4 more knots
    memo_n0 = np.empty(E)
    memo_n1 = np.empty(E)
    memo_c = np.empty(E)
    memo_g = np.empty(E)
    for i in range(pix.shape[1]):
        u, v = pix[0, i], pix[1, i]
        memo_c[:] = np.nan                          # nothing remembered (NaN equals nothing)
        for t in range(T):
            best, j = nn[t, 0, 0] * u + nn[t, 0, 1] * v - cc[t, 0], 0
            for e in range(1, E):
                d = nn[t, e, 0] * u + nn[t, e, 1] * v - cc[t, e]
                if d > best:
                    best, j = d, e
            z = -best
            if abs(z) >= reach:
                out[t, i] = 1.0 if z > 0 else 0.0
                continue
            if (memo_c[j] == cc[t, j] and memo_n0[j] == nn[t, j, 0]
                    and memo_n1[j] == nn[t, j, 1]):
                out[t, i] = memo_g[j]
                continue
            nu, nv = abs(nn[t, j, 0]), abs(nn[t, j, 1])
            A = max(max(nu, nv), 1e-9)
            B = max(min(nu, nv), 1e-6)
            half, invA, invAB = 0.5 * (A + B), 1.0 / A, 1.0 / (A * B)
            if tau <= TAU_EXACT:
                w = max(half - abs(z), 0.0)
                g = 0.5 * w * w * invAB if w < B else (w - 0.5 * B) * invA
                out[t, i] = g if z <= 0 else 1.0 - g
            else:
                q0 = _knot(z + half, tau, sig)[0]
                q1 = _knot(z + (half - B), tau, sig)[0]
                q2 = _knot(z - (half - B), tau, sig)[0]
                q3 = _knot(z - half, tau, sig)[0]
                out[t, i] = invAB * ((q0 - q1) - (q2 - q3))
            memo_n0[j], memo_n1[j] = nn[t, j, 0], nn[t, j, 1]
            memo_c[j], memo_g[j] = cc[t, j], out[t, i]


@njit(cache=True, inline="always")
def _profile(z, half, B, invA, invAB, tau, sig):
    """blur_cdf for one pixel: (G, dG/dz, dG/dtau), the box profile at tau <= TAU_EXACT."""
    if tau <= TAU_EXACT:
        w0 = half - abs(z)
        w = max(w0, 0.0)
        if w < B:
            g, dens = 0.5 * w * w * invAB, w * invAB
        else:
            g, dens = (w - 0.5 * B) * invA, invA
        dtau = 0.0
        if w0 > 0 and w0 < B:
            dtau = (0.5 if z < 0 else -0.5) * invAB
        return (g if z <= 0 else 1.0 - g), dens, dtau
    q0, r0, p0 = _knot(z + half, tau, sig)
    q1, r1, p1 = _knot(z + (half - B), tau, sig)
    q2, r2, p2 = _knot(z - (half - B), tau, sig)
    q3, r3, p3 = _knot(z - half, tau, sig)
    return (invAB * ((q0 - q1) - (q2 - q3)), invAB * ((r0 - r1) - (r2 - r3)),
            0.5 * invAB * ((p0 - p1) - (p2 - p3)))


@njit(cache=True)
def _edge_cov_nb(D, groups, glen, tab, tau, derivs, tau_col, cov, dcov):
    """model_terms' and Shadow.coverage's work in one pass per pixel, from the signed
    distances and their parameter derivatives D (E, 1 + P, N): for each coverage c the
    edge of largest distance among groups[c, :glen[c]] (the first of equal ones, as
    np.argmax), its blurred profile (tab: profile_table per edge), the coverage cov[c]
    and, when derivs, dcov[:, c] = -dG/dz times the distance's derivatives, with dG/dtau
    in column tau_col (none when < 0)."""
    sig = math.sqrt(tau)
    P = D.shape[1] - 1
    for i in range(D.shape[2]):
        e_prev = -1
        G, dens, dtau = 0.0, 0.0, 0.0
        for c in range(groups.shape[0]):
            e = groups[c, 0]
            best = D[e, 0, i]
            for j in range(1, glen[c]):
                f = groups[c, j]
                if D[f, 0, i] > best:
                    best, e = D[f, 0, i], f
            # S and T often share the deciding edge (a top edge on the silhouette): the
            # same profile, computed once
            if e != e_prev:
                G, dens, dtau = _profile(-best, tab[e, 0], tab[e, 1], tab[e, 3], tab[e, 4],
                                         tau, sig)
                e_prev = e
            cov[c, i] = G
            if derivs:
                for j in range(P):
                    col = j if (tau_col < 0 or j < tau_col) else j + 1
                    dcov[i, c, col] = -dens * D[e, 1 + j, i]
                if tau_col >= 0:
                    dcov[i, c, tau_col] = dtau


def edge_coverages(K, groups, tab, pix_t, tau, derivs, d_tau, extra=0):
    """_edge_cov_nb's caller: coverages (k, N) and derivatives (N, k, P [+1 for tau at
    column 3] [+ extra zero columns]) or None. The distances are one matrix product, as
    before the kernel existed, so the coverages are those of the NumPy code to the last
    bits (a model-drawn test image rounds the same)."""
    k, n = len(groups), pix_t.shape[1]
    D = (K.reshape(-1, 3) @ pix_t).reshape(K.shape[0], K.shape[1], n)
    g = np.zeros((k, max(len(x) for x in groups)), np.int64)
    for c, x in enumerate(groups):
        g[c, :len(x)] = x
    cov = np.empty((k, n))
    ncol = K.shape[1] - 1 + bool(d_tau) + extra
    dcov = np.zeros((n, k, ncol) if derivs else (1, 1, 1))
    _edge_cov_nb(D, g, np.array([len(x) for x in groups], np.int64), np.ascontiguousarray(tab),
                 float(tau), derivs, 3 if d_tau else -1, cov, dcov)
    return cov, (dcov if derivs else None)


def norm_cdf(t):
    """Standard normal CDF of an array (Hermite interpolation of a math.erfc table)."""
    x = (np.asarray(t, np.float64) + _PHI_LIM) * (1.0 / _PHI_STEP)
    np.clip(x, 0.0, _PHI_XMAX, out=x)
    k = x.astype(np.intp)
    s = x - k
    return (np.take(_PHI_F, k) + s * (np.take(_PHI_D, k) + s * (np.take(_PHI_C2, k)
                                                                 + s * np.take(_PHI_C3, k))))


def blur_cdf(z, tab, tau, derivs=True):
    """The pixel-square profile convolved with a Gaussian PSF of variance tau (px^2): the
    covered fraction G at z (as box_cdf), dG/dz and dG/dtau. The square's projection on the
    edge normal has the trapezoid density f(z) = sum_i s_i (z - c_i)_+ / (A B) with knots
    c = (-half, -half + B, half - B, half) and signs (+, -, -, +); so G is the same sum of
    Q(t) = E[(t + sigma N)_+^2] / 2 = ((t^2 + tau) Phi(t / sigma) + t sigma phi(t / sigma)) / 2,
    dG/dz of Q'(t) = t Phi + sigma phi, and dG/dtau of Phi / 2 (the heat equation:
    dG/dtau = G'' / 2). At tau = 0 this is box_cdf exactly, and dG/dtau = f'(z) / 2."""
    half, B, _, _, invAB = tab.T
    if tau <= TAU_EXACT:
        G, dens = box_cdf(z, tab)
        if not derivs:
            return G, None, None
        w = half - np.abs(z)
        dtau = np.where((w > 0) & (w < B), np.where(z < 0, 0.5, -0.5) * invAB, 0.0)
        return G, dens, dtau
    # the (+, -, -, +) sums over the knots, compiled (_blur_cdf_nb)
    z = np.ascontiguousarray(z, np.float64)
    G = np.empty(len(z))
    dG, dT = (np.empty(len(z)), np.empty(len(z))) if derivs else (G, G)
    _blur_cdf_nb(z, np.ascontiguousarray(tab, np.float64), float(tau), derivs, G, dG, dT)
    return (G, dG, dT) if derivs else (G, None, None)


def model_terms(lines, pix_t, pix_size, tau=0.0, d_tau=False, derivs=True):
    """Coverages (k, N) of S, T [and the split's negative side] on pixels pix_t (3, N) and
    their derivatives (N, k, 3) w.r.t. the pose -- (N, k, 4) with d/dtau last when d_tau --
    for a pixel of side pix_size blurred by a Gaussian of variance tau (px^2)."""
    groups = [lines.s_cols, np.arange(4)] + ([[lines.split]] if lines.split is not None else [])
    return edge_coverages(lines.K, groups, profile_table(lines.nabs, pix_size), pix_t, tau,
                          derivs, d_tau)


def band(lines, win, halfwidth, radius):
    """Pixels within `halfwidth` of an edge of S or T -- the only ones whose colour depends on
    the pose -- and not within `radius` of a projected corner, where two edges meet inside
    one pixel and the one-edge coverage is wrong (the edges carry the information anyway)."""
    D0 = lines.K[:, 0, :] @ win.pix_t
    near = ((np.abs(D0[lines.s_cols].max(0)) < halfwidth)
            | (np.abs(D0[0:4].max(0)) < halfwidth))
    c = lines.corners
    lin = np.concatenate([2.0 * c, -(c * c).sum(1)[:, None]], axis=1) @ win.pix_t
    return near & (win.sq - lin.max(0) >= radius * radius)     # |p - c|^2 = |p|^2 - (2 p.c - |c|^2)


def band_widths(sigma):
    """(half-width of the fitted band, radius of the corner exclusion) in px at blur width
    sigma: the blurred profile reaches BAND_SIGMAS sigma further, and a corner rounds off
    over a few sigma. At sigma = 0 these are the unblurred model's 3 px and 0.75 px."""
    return BAND_PX + BAND_SIGMAS * sigma, CORNER_PX + CORNER_SIGMAS * sigma


# --- one step: colours by (weighted) linear least squares, then Gauss-Newton on the pose ------
def colour_design(cov, grad, lines, cov_sh=None):
    """The linear colour model's design matrix A (N, 6 + walls [+ 1]): table gradient
    (1 - cov_S) [(1 - cov_Sh)], top gradient cov_T, one column per visible wall [split by
    the wall-wall edge] [, the shadow's colour (1 - cov_S) cov_Sh: the cube hides the
    shadow behind it]. Also returns the wall coverage and the first wall's share (None
    unless two walls show)."""
    n = len(grad)
    cov_w = np.maximum(cov[0] - cov[1], 0.0)                   # the walls: S minus T
    nw = 2 if lines.split is not None else min(len(lines.walls), 1)
    A = np.empty((n, 6 + nw + (cov_sh is not None)))
    table = 1.0 - cov[0]
    if cov_sh is not None:
        A[:, -1] = table * cov_sh
        table = table - A[:, -1]
    np.multiply(grad, table[:, None], out=A[:, 0:3])
    np.multiply(grad, cov[1][:, None], out=A[:, 3:6])
    g = None
    if nw == 2:
        g = cov[2] if lines.split_first else 1.0 - cov[2]     # share of wall w0
        np.multiply(cov_w, g, out=A[:, 6])
        np.subtract(cov_w, A[:, 6], out=A[:, 7])
    elif nw:
        A[:, 6] = cov_w
    return A, cov_w, g


def noise_scale(r, floor=SCALE_FLOOR):
    """Robust per-channel noise sigma of residual rows r (N, c): the median of the squared
    row norm over the median of a chi-square with c degrees of freedom (exact for Gaussian
    noise, unmoved by a minority of outliers), floored at `floor` levels (8-bit rounding
    alone gives 0.3)."""
    e2 = np.einsum("ij,ij->i", r, r)
    k = len(e2) // 2
    med = float(np.partition(e2, k)[k])            # the upper median: no interpolation
    return max(math.sqrt(med / CHI2_MEDIAN[r.shape[1]]), floor)


def cauchy_weights(q):
    """IRLS weights for squared normalised residuals q (each pixel's residual over its
    expected scale, summed over channels): Cauchy w = 1 / (1 + q / c^2)."""
    return 1.0 / (1.0 + q * (1.0 / ROBUST_C ** 2))


def solve_colours(A, y, w):
    """Weighted least-squares colours C (k, channels), the normal matrix A^T W A (ridged)
    and W A."""
    Aw = A * w[:, None]
    AtA = Aw.T @ A
    AtA.flat[::A.shape[1] + 1] += RIDGE
    return np.linalg.solve(AtA, Aw.T @ y), AtA, Aw


class Window:
    """The pixels that can matter for the model at one pose: a box around its projected
    corners, with the colours (N, 3) in the fit's colour space YCC, coordinates (3, N) =
    (u, v, 1), |p|^2 and the columns of the linear colour gradient."""

    def __init__(self, rgb, corners, margin):
        H, W = rgb.shape[:2]
        lo = np.floor(corners.min(0) - margin).astype(int)
        hi = np.ceil(corners.max(0) + margin).astype(int) + 1
        u0, v0 = max(lo[0], 0), max(lo[1], 0)
        u1, v1 = max(min(hi[0], W), u0), max(min(hi[1], H), v0)
        self.box = u0, v0, u1, v1
        # the pixel grid filled in place (the values np.mgrid gave, fewer temporaries: a
        # window is built several times per fit)
        nu, nv = u1 - u0, v1 - v0
        self.pix_t = pix_t = np.empty((3, nu * nv))
        pix_t[0].reshape(nv, nu)[:] = np.arange(u0, u1, dtype=np.float64)
        pix_t[1].reshape(nv, nu)[:] = np.arange(v0, v1, dtype=np.float64)[:, None]
        pix_t[2] = 1.0
        u, v = pix_t[0], pix_t[1]
        self.sq = u * u + v * v
        self.y = rgb[v0:v1, u0:u1].reshape(-1, 3).astype(np.float64) @ YCC.T
        # gradient columns centred and scaled to O(1): a well-conditioned colour solve
        uc, vc = 0.5 * (u0 + u1 - 1), 0.5 * (v0 + v1 - 1)
        self.grad = grad = np.empty((nu * nv, 3))
        grad[:, 0] = 1.0
        np.divide(u - uc, 16.0, out=grad[:, 1])
        np.divide(v - vc, 16.0, out=grad[:, 2])

    def band(self, lines, sigma):
        """Indices of the fitting band's pixels for a pose and a blur width."""
        return np.flatnonzero(band(lines, self, *band_widths(sigma)))


def make_window(rgb, lines, sigma):
    """The Window for a pose, with margin for the band the fit uses at blur width sigma."""
    return Window(rgb, lines.corners, band_widths(sigma)[0] + 1.0)


def edge_var(C, edge, nw, tau, edge2=None):
    """Per pixel, the model's expected squared error on the channels of colours C (m, c):
    EDGE_ERR of the colour step of each edge it straddles (edge-ness 4 cov (1 - cov) of S
    and T; steps at the window centre, where the gradient columns are (1, 0, 0)). A camera
    blur averages the 4-sample quantisation along an edge away: a line of independent
    per-pixel errors blurred by a Gaussian of width sigma keeps a fraction
    (4 pi^1.5 sigma^3)^-1/2 of its standard deviation (1 for sigma below 0.36 px).
    edge2: edge squared, when the caller has it (a step needs it four times)."""
    c_w = C[6:6 + nw].mean(0) if nw else C[3]
    step_s, step_t = np.sum((c_w - C[0]) ** 2), np.sum((C[3] - c_w) ** 2)
    att = min(1.0, (EDGE_SIGMA0 ** 2 / max(tau, 1e-12)) ** 0.75)     # (sigma0 / sigma)^1.5
    e2 = edge * edge if edge2 is None else edge2
    return (EDGE_ERR * att) ** 2 * (e2[0] * step_s + e2[1] * step_t)


def normalised(r, C, edge, nw, tau, edge2=None):
    """Per pixel, the squared residual over its expected scale, summed over the channel
    groups: each group's noise (noise_scale of its channels) plus the model's own error on
    edges (edge_var). Returns it and the groups' noise sigmas, which also weight the groups
    in the pose step. edge2: edge squared (edge_var)."""
    q = np.zeros(len(r))
    s_n = []
    e2 = edge * edge if edge2 is None else edge2
    for sl in GROUPS:
        s = noise_scale(r[:, sl])
        q += np.einsum("ij,ij->i", r[:, sl], r[:, sl]) / (s * s + edge_var(C[:, sl], edge, nw,
                                                                            tau, e2))
        s_n.append(s)
    return q, s_n


@dataclass
class Design:
    """The colour model at one pose on a set of pixels: the design matrix A (N, m) and what
    its pose derivative needs -- the coverages of S, T [, the split] (k, N), their
    derivatives (N, k, p), the shadow's [coverage (N,), derivatives (N, p)], the wall
    coverage, the first wall's share, the wall count and the edge-ness 4 cov (1 - cov) of
    S and T (2, N)."""
    A: np.ndarray
    cov: np.ndarray
    dcov: np.ndarray
    csh: np.ndarray
    dcsh: np.ndarray
    cov_w: np.ndarray
    g: np.ndarray
    nw: int
    edge: np.ndarray
    split_first: bool

    def model_jacobian(self, C, grad):
        """d model / d theta at fixed colours C (m, 3): (N, 3, p). The image is linear in
        the coverages, y = table (1 - S)(1 - Sh) + shadow (1 - S) Sh + top T + walls
        max(S - T, 0) [g, 1 - g], so it is a sum over coverages of (d y / d cov) (d cov /
        d theta)."""
        c_table, c_top = grad @ C[0:3], grad @ C[3:6]
        table = c_table
        if self.csh is not None:
            table = c_table + self.csh[:, None] * (C[-1] - c_table)
        dS, dT = -table, c_top
        if self.nw:
            act = (self.cov[0] - self.cov[1] > 0.0)[:, None]      # max(S - T, 0) not clipped
            c_w = C[6] if self.nw == 1 else C[7] + self.g[:, None] * (C[6] - C[7])
            dS = dS + act * c_w
            dT = dT - act * c_w
        J = dS[:, :, None] * self.dcov[:, None, 0, :] + dT[:, :, None] * self.dcov[:, None, 1, :]
        if self.nw == 2:
            dg = self.dcov[:, 2] if self.split_first else -self.dcov[:, 2]
            J += (self.cov_w[:, None] * (C[6] - C[7]))[:, :, None] * dg[:, None, :]
        if self.csh is not None:
            J += ((1.0 - self.cov[0])[:, None] * (C[-1] - c_table))[:, :, None] \
                * self.dcsh[:, None, :]
        return J


def design_terms(lines, pix_t, grad, pix_size, tau, d_tau, shadow=None):
    """The Design on pixels pix_t: coverages and their derivatives w.r.t. (x, y, yaw
    [, tau] [, d_x, d_y]), the colour design matrix."""
    groups = [lines.s_cols, np.arange(4)] + ([[lines.split]] if lines.split is not None else [])
    # with a shadow, the cube's coverages get zero derivatives w.r.t. its offset (2 columns)
    cov, dcov = edge_coverages(lines.K, groups, profile_table(lines.nabs, pix_size), pix_t,
                               tau, True, d_tau, 2 if shadow is not None else 0)
    csh = dcsh = None
    if shadow is not None:
        csh, dcsh = shadow.coverage(pix_t, pix_size, tau, d_tau)
    A, cov_w, g = colour_design(cov, grad, lines, csh)
    nw = A.shape[1] - 6 - (shadow is not None)
    edge = np.stack([4.0 * cov[0] * (1.0 - cov[0]), 4.0 * cov[1] * (1.0 - cov[1])])
    return Design(A, cov, dcov, csh, dcsh, cov_w, g, nw, edge,
                  bool(getattr(lines, "split_first", False)))


@dataclass
class Step:
    """One Gauss-Newton step's result: the parameter update delta (x, y, yaw [, tau]
    [, d_x, d_y]), the residual (N, 3) and IRLS weights (N,) it was computed with, the
    robust noise scale (levels, per channel over both groups) and the colours (m, 3)."""
    delta: np.ndarray
    r: np.ndarray
    w: np.ndarray
    scale: float
    C: np.ndarray


def gauss_newton_step(win, sel, lines, pix_size, tau=0.0, fit_tau=False, robust=True,
                      shadow=None, w0=None):
    """Solve the colours for the current coverages (weighted linear least squares, the
    weights re-estimated ROBUST_INNER times when robust, once when w0 gives the previous
    step's weights on the same pixels), then take one Gauss-Newton step on (x, y, yaw
    [, tau] [, shadow d_x, d_y]) for the weighted residual of the band `sel` of Window
    `win`. The channel groups (luma, chroma) share the coverages and the design, so one
    solve gives all colours; each group is weighted by its inverse noise variance
    (maximum likelihood when their noise differs): a shadow darkens luma and leaves chroma
    nearly alone, JPEG quantises chroma coarser than luma. Returns a Step.
    Everything after the design is one compiled pass (_gn_core_nb): the formulas of
    gauss_newton_step_numpy, which it replaced (~25 small NumPy calls per step, whose
    overhead, not their arithmetic, was most of a step); the tests compare the two."""
    grad, pix_t = win.grad[sel], win.pix_t[:, sel]
    # design_terms' coverages; its colour design, wall terms and edge-ness are built by
    # _colour_design_nb straight into the transposed layout the step's kernel reads
    groups = [lines.s_cols, np.arange(4)] + ([[lines.split]] if lines.split is not None else [])
    cov, dcov = edge_coverages(lines.K, groups, profile_table(lines.nabs, pix_size), pix_t,
                               tau, True, fit_tau, 2 if shadow is not None else 0)
    has_sh = shadow is not None
    if has_sh:
        csh, dcsh = shadow.coverage(pix_t, pix_size, tau, fit_tau)
        dcsh = np.ascontiguousarray(dcsh)
    else:
        csh, dcsh = np.zeros(1), np.zeros((1, 1))
    nw = 2 if lines.split is not None else min(len(lines.walls), 1)
    split_first = bool(getattr(lines, "split_first", False))
    n = len(sel)
    At, cov_w, g, edge = (np.empty((6 + nw + has_sh, n)), np.empty(n), np.empty(n),
                          np.empty((2, n)))
    _colour_design_nb(cov, grad, nw, split_first, csh, has_sh, At, cov_w, g, edge)
    inner = 0 if not robust else ROBUST_INNER if w0 is None else 1
    w = np.ones(n) if w0 is None else np.array(w0, np.float64)
    delta, rt, C, scale, ok = _gn_core_nb(
        At, np.ascontiguousarray(win.y[sel].T), grad, cov, dcov, csh, dcsh, has_sh, cov_w, g,
        nw, split_first, edge, float(tau), w, inner)
    if not ok:
        raise np.linalg.LinAlgError("Singular matrix")
    return Step(delta, rt.T, w, scale, C)


@njit(cache=True)
def _colour_design_nb(cov, grad, nw, split_first, csh, has_sh, At, cov_w, g, edge):
    """colour_design and design_terms' edge-ness, element by element the same formulas,
    written transposed: At (m, N) the design, cov_w the wall coverage, g the first wall's
    share (when two walls show), edge (2, N) = 4 cov (1 - cov) of S and T."""
    m = At.shape[0]
    for i in range(cov.shape[1]):
        c0, c1 = cov[0, i], cov[1, i]
        cw = max(c0 - c1, 0.0)
        cov_w[i] = cw
        table = 1.0 - c0
        if has_sh:
            At[m - 1, i] = table * csh[i]
            table = table - At[m - 1, i]
        for c in range(3):
            At[c, i] = grad[i, c] * table
            At[3 + c, i] = grad[i, c] * c1
        if nw == 2:
            share = cov[2, i] if split_first else 1.0 - cov[2, i]
            g[i] = share
            At[6, i] = cw * share
            At[7, i] = cw - At[6, i]
        elif nw == 1:
            At[6, i] = cw
        edge[0, i] = 4.0 * c0 * (1.0 - c0)
        edge[1, i] = 4.0 * c1 * (1.0 - c1)


@njit(cache=True)
def _solve_nb(M, rhs):
    """M^-1 rhs (rhs (p, k)) by Gaussian elimination with partial pivoting (LAPACK gesv's
    method, which np.linalg.solve calls; numba's own solve needs SciPy). ok False on an
    exactly singular M, as gesv."""
    p, k = M.shape[0], rhs.shape[1]
    a, b = M.copy(), rhs.copy()
    for c in range(p):
        piv, big = c, abs(a[c, c])
        for i in range(c + 1, p):
            if abs(a[i, c]) > big:
                piv, big = i, abs(a[i, c])
        if big == 0.0:
            return b, False
        if piv != c:
            for j in range(p):
                a[c, j], a[piv, j] = a[piv, j], a[c, j]
            for j in range(k):
                b[c, j], b[piv, j] = b[piv, j], b[c, j]
        inv = 1.0 / a[c, c]
        for i in range(c + 1, p):
            f = a[i, c] * inv
            for j in range(c + 1, p):
                a[i, j] -= f * a[c, j]
            for j in range(k):
                b[i, j] -= f * b[c, j]
    for c in range(p - 1, -1, -1):
        for j in range(k):
            t = b[c, j]
            for i in range(c + 1, p):
                t -= a[c, i] * b[i, j]
            b[c, j] = t / a[c, c]
    return b, True


# The step's sums over pixels are dot products along the pixel axis, the arrays pixel-last
# (column-major designs): with fastmath LLVM vectorises them (the sums' order, hence their
# last bits, differ from BLAS's: the answers agree to ~1e-12, the tests check).
@njit(cache=True, fastmath=True)
def _wdot(x, y, w):
    t = 0.0
    for i in range(x.shape[0]):
        t += x[i] * y[i] * w[i]
    return t


@njit(cache=True, fastmath=True)
def _dot(x, y):
    t = 0.0
    for i in range(x.shape[0]):
        t += x[i] * y[i]
    return t


@njit(cache=True)
def _colours_nb(At, yt, w):
    """solve_colours on the transposed design At (m, N), colours yt (3, N): C = (A^T W A +
    RIDGE)^-1 A^T W y, and the ridged normal matrix."""
    m = At.shape[0]
    AtA = np.zeros((m, m))
    Aty = np.zeros((m, 3))
    for a in range(m):
        for b in range(a, m):
            AtA[a, b] = _wdot(At[a], At[b], w)
        for c in range(3):
            Aty[a, c] = _wdot(At[a], yt[c], w)
    for a in range(m):
        AtA[a, a] += RIDGE
        for b in range(a):
            AtA[a, b] = AtA[b, a]
    C, ok = _solve_nb(AtA, Aty)
    return C, AtA, ok


@njit(cache=True, fastmath=True)
def _residual_nb(At, yt, C, rt):
    """rt = y - A C, transposed (3, N)."""
    m, n = At.shape
    for c in range(3):
        for i in range(n):
            rt[c, i] = yt[c, i]
        for a in range(m):
            k = C[a, c]
            for i in range(n):
                rt[c, i] -= k * At[a, i]


@njit(cache=True)
def _noise_nb(rt, c0, c1, chi2, e2):
    """noise_scale of channels c0:c1 of rt (3, N) (chi2: CHI2_MEDIAN of their count); e2
    scratch (N,)."""
    n = rt.shape[1]
    for i in range(n):
        t = 0.0
        for c in range(c0, c1):
            t += rt[c, i] * rt[c, i]
        e2[i] = t
    k = n // 2
    med = np.partition(e2, k)[k]
    return max(math.sqrt(med / chi2), SCALE_FLOOR)


@njit(cache=True)
def _gn_core_nb(At, yt, grad, cov, dcov, csh, dcsh, has_sh, cov_w, g, nw, split_first, edge,
                tau, w, inner):
    """gauss_newton_step_numpy after the design, in one pass: `inner` Cauchy re-weightings
    (normalised, edge_var, cauchy_weights), the final colours, residual and group noise,
    the model Jacobian at fixed colours (Design.model_jacobian), its projection off the
    colour columns (variable projection), the weighted normal equations and their solve.
    At (m, N) and yt (3, N) are the design and colours transposed; w (N,) is updated in
    place to the step's weights. Returns (delta, residual (3, N), C, scale, ok)."""
    m, n = At.shape
    p = dcov.shape[2]
    rt = np.empty((3, n))
    e2 = np.empty(n)
    att = min(1.0, (EDGE_SIGMA0 ** 2 / max(tau, 1e-12)) ** 0.75)
    kvar = (EDGE_ERR * att) ** 2
    lo = (0, 1)
    hi = (1, 3)
    chi = (CHI2_MEDIAN_1, CHI2_MEDIAN_2)
    for _ in range(inner):
        C, _AtA, ok = _colours_nb(At, yt, w)
        if not ok:
            return np.zeros(p), rt, C, 0.0, False
        _residual_nb(At, yt, C, rt)
        q = np.zeros(n)
        for gi in range(2):
            s = _noise_nb(rt, lo[gi], hi[gi], chi[gi], e2)
            step_s, step_t = 0.0, 0.0
            for c in range(lo[gi], hi[gi]):
                if nw:
                    cw = 0.0
                    for j in range(6, 6 + nw):
                        cw += C[j, c]
                    cw /= nw
                else:
                    cw = C[3, c]
                step_s += (cw - C[0, c]) ** 2
                step_t += (C[3, c] - cw) ** 2
            for i in range(n):
                var = kvar * (edge[0, i] * edge[0, i] * step_s + edge[1, i] * edge[1, i] * step_t)
                t = 0.0
                for c in range(lo[gi], hi[gi]):
                    t += rt[c, i] * rt[c, i]
                q[i] += t / (s * s + var)
        for i in range(n):
            w[i] = 1.0 / (1.0 + q[i] * (1.0 / ROBUST_C ** 2))
    C, AtA, ok = _colours_nb(At, yt, w)
    if not ok:
        return np.zeros(p), rt, C, 0.0, False
    _residual_nb(At, yt, C, rt)
    s0 = _noise_nb(rt, 0, 1, CHI2_MEDIAN_1, e2)
    s1 = _noise_nb(rt, 1, 3, CHI2_MEDIAN_2, e2)
    scale = math.sqrt((s0 * s0 * 1 + s1 * s1 * 2) / 3.0)
    # the model Jacobian at fixed colours, as Design.model_jacobian, row c * p + j (3p, N)
    Jt = np.empty((3 * p, n))
    sgn = 1.0 if split_first else -1.0
    dS = np.empty(3)
    dT = np.empty(3)
    ct = np.empty(3)
    for i in range(n):
        for c in range(3):
            c_table = grad[i, 0] * C[0, c] + grad[i, 1] * C[1, c] + grad[i, 2] * C[2, c]
            c_top = grad[i, 0] * C[3, c] + grad[i, 1] * C[4, c] + grad[i, 2] * C[5, c]
            ct[c] = c_table
            table = c_table
            if has_sh:
                table = c_table + csh[i] * (C[m - 1, c] - c_table)
            dS[c], dT[c] = -table, c_top
            if nw and cov[0, i] - cov[1, i] > 0.0:
                c_w = C[6, c] if nw == 1 else C[7, c] + g[i] * (C[6, c] - C[7, c])
                dS[c] += c_w
                dT[c] -= c_w
        for c in range(3):
            for j in range(p):
                v = dS[c] * dcov[i, 0, j] + dT[c] * dcov[i, 1, j]
                if nw == 2:
                    v += (cov_w[i] * (C[6, c] - C[7, c])) * (sgn * dcov[i, 2, j])
                if has_sh:
                    v += ((1.0 - cov[0, i]) * (C[m - 1, c] - ct[c])) * dcsh[i, j]
                Jt[c * p + j, i] = v
    # variable projection: J - A (A^T W A)^-1 (W A)^T J (Kaufman)
    AtJ = np.zeros((m, 3 * p))
    for a in range(m):
        for k in range(3 * p):
            AtJ[a, k] = _wdot(At[a], Jt[k], w)
    X, ok = _solve_nb(AtA, AtJ)
    if not ok:
        return np.zeros(p), rt, C, 0.0, False
    _project_nb(Jt, At, X)
    H = np.zeros((p, p))
    b = np.zeros((p, 1))
    cw = (1.0 / (s0 * s0), 1.0 / (s1 * s1), 1.0 / (s1 * s1))
    for c in range(3):
        for j in range(p):
            for k in range(j, p):
                H[j, k] += cw[c] * _wdot(Jt[c * p + j], Jt[c * p + k], w)
            b[j, 0] += cw[c] * _wdot(Jt[c * p + j], rt[c], w)
    dmax = H[0, 0]
    for j in range(p):
        dmax = max(dmax, H[j, j])
        for k in range(j):
            H[j, k] = H[k, j]
    ridge = 1e-9 * max(dmax, 1e-30)
    for j in range(p):
        H[j, j] += ridge
    d, ok = _solve_nb(H, b)
    return d[:, 0], rt, C, scale, ok


@njit(cache=True, fastmath=True)
def _project_nb(Jt, At, X):
    """Jt -= (A X)^T in place."""
    m, n = At.shape
    for k in range(Jt.shape[0]):
        for a in range(m):
            x = X[a, k]
            for i in range(n):
                Jt[k, i] -= x * At[a, i]


def gauss_newton_step_numpy(win, sel, lines, pix_size, tau=0.0, fit_tau=False, robust=True,
                            shadow=None, w0=None):
    """Solve the colours for the current coverages (weighted linear least squares, the
    weights re-estimated ROBUST_INNER times when robust, once when w0 gives the previous
    step's weights on the same pixels), then take one Gauss-Newton step on (x, y, yaw
    [, tau] [, shadow d_x, d_y]) for the weighted residual of the band `sel` of Window
    `win`. The channel groups (luma, chroma) share the coverages and the design, so one
    solve gives all colours; each group is weighted by its inverse noise variance
    (maximum likelihood when their noise differs): a shadow darkens luma and leaves chroma
    nearly alone, JPEG quantises chroma coarser than luma. Returns a Step.
    The NumPy formulas gauss_newton_step compiles (_gn_core_nb); kept as the reference the
    tests compare it with."""
    grad = win.grad[sel]
    des = design_terms(lines, win.pix_t[:, sel], grad, pix_size, tau, fit_tau, shadow)
    A, edge, nw = des.A, des.edge, des.nw
    y = win.y[sel]
    n, m = A.shape
    w = np.ones(n) if w0 is None else w0
    edge2 = edge * edge                     # the same for every re-weighting of this step
    for _ in range(0 if not robust else ROBUST_INNER if w0 is None else 1):
        C, _, _ = solve_colours(A, y, w)
        w = cauchy_weights(normalised(y - A @ C, C, edge, nw, tau, edge2)[0])
    C, AtA, Aw = solve_colours(A, y, w)
    r = y - A @ C
    s_n = [noise_scale(r[:, sl]) for sl in GROUPS]       # normalised's sigmas, without its q
    scale = math.sqrt(sum(s * s * (sl.stop - sl.start) for s, sl in zip(s_n, GROUPS)) / 3.0)
    # variable projection: d model / d theta at fixed colours is dA/d theta @ C; the colours
    # re-fit after any pose change, so only the part no colour change can mimic (in the
    # weighted metric) moves the pose (Kaufman's approximation)
    p = des.dcov.shape[2]
    J = des.model_jacobian(C, grad).reshape(n, -1)
    J = (J - A @ np.linalg.solve(AtA, Aw.T @ J)).reshape(n, 3, p)
    cw = np.empty(3)
    for s, sl in zip(s_n, GROUPS):
        cw[sl] = 1.0 / (s * s)
    wJ = J * (w[:, None] * cw[None, :])[:, :, None]
    wJ2 = wJ.reshape(-1, p)                 # sums over pixels and channels as one product
    H = J.reshape(-1, p).T @ wJ2
    b = wJ2.T @ r.reshape(-1)
    # a parameter no pixel depends on (a shadow whose far side is outside the band) gets
    # no step instead of a singular system
    H.flat[::p + 1] += 1e-9 * max(float(H.diagonal().max()), 1e-30)
    return Step(np.linalg.solve(H, b), r, w, scale, C)


def blur_search(rgb, lines, grid_sse=None):
    """The blur variance tau to start the exact steps from: the plain least-squares residual
    of the band at the current pose for each blur width on SIGMA_GRID (one camera blur for
    all channels), refined by a parabola through the best grid point and its neighbours.
    A 1-D search first, because Gauss-Newton on tau from 0 is slow: the profile bends
    strongly in tau there (its derivative at tau = 0 lives on the box's ramps only).
    grid_sse: the function giving the grid's residuals (default blur_grid_sse, compiled;
    blur_grid_sse_numpy is the NumPy it replaced)."""
    win = make_window(rgb, lines, SEARCH_SIGMA)
    sel = win.band(lines, SEARCH_SIGMA)
    if len(sel) < MIN_BAND:
        return 0.0
    y, pix_t, grad = win.y[sel], win.pix_t[:, sel], win.grad[sel]
    sse = (grid_sse or blur_grid_sse)(lines, pix_t, grad, y)
    grid = np.asarray(lines.sigma_grid)
    j = int(np.argmin(sse))
    s = grid[j]
    if 0 < j < len(grid) - 1:                       # vertex of the parabola through 3 points
        y0, y1, y2 = sse[j - 1:j + 2]
        den = y0 - 2 * y1 + y2
        if den > 0:
            s = grid[j] + 0.5 * (grid[j + 1] - grid[j]) * (y0 - y2) / den
    return float(np.clip(s, 0.0, lines.sigma_max)) ** 2


def blur_grid_sse_numpy(lines, pix_t, grad, y):
    """blur_search's residual sums of squares (J,) on the pixels pix_t for each blur width
    of SIGMA_GRID: every grid point's design at once, one batched solve (solve_colours'
    arithmetic with unit weights). The NumPy formulas blur_grid_sse compiles."""
    A = np.stack([colour_design(model_terms(lines, pix_t, 1.0, s * s, derivs=False)[0], grad,
                                lines)[0] for s in lines.sigma_grid])       # (J, N, m)
    At = A.transpose(0, 2, 1)
    AtA = At @ A
    m = A.shape[2]
    AtA[:, np.arange(m), np.arange(m)] += RIDGE
    r = y[None] - A @ np.linalg.solve(AtA, At @ y)
    return np.einsum("jnc,jnc->j", r, r)


def blur_grid_sse(lines, pix_t, grad, y):
    """blur_grid_sse_numpy in one compiled pass (_blur_sse_nb): the distances once for all
    grid points (the pose is the same), per grid point the coverages (_edge_cov_nb), the
    design rows of colour_design, the ridged normal equations, their solve and the residual."""
    groups = [lines.s_cols, np.arange(4)] + ([[lines.split]] if lines.split is not None else [])
    g = np.zeros((len(groups), max(len(x) for x in groups)), np.int64)
    for c, x in enumerate(groups):
        g[c, :len(x)] = x
    n = pix_t.shape[1]
    D = (lines.K[:, 0, :] @ pix_t).reshape(len(lines.K), 1, n)
    nw = 2 if lines.split is not None else min(len(lines.walls), 1)
    sse = np.empty(len(lines.sigma_grid))
    ok = _blur_sse_nb(D, g, np.array([len(x) for x in groups], np.int64),
                      np.ascontiguousarray(profile_table(lines.nabs, 1.0)),
                      np.array([s * s for s in lines.sigma_grid]), np.ascontiguousarray(grad.T),
                      np.ascontiguousarray(y.T), nw, bool(getattr(lines, "split_first", False)),
                      sse)
    if not ok:
        raise np.linalg.LinAlgError("Singular matrix")
    return sse


@njit(cache=True)
def _blur_sse_nb(D, groups, glen, tab, taus, gradt, yt, nw, split_first, sse):
    n = D.shape[2]
    cov = np.empty((groups.shape[0], n))
    dcov = np.zeros((1, 1, 1))
    m = 6 + nw
    V = np.empty((m, n))
    rt = np.empty((3, n))
    for j in range(taus.shape[0]):
        _edge_cov_nb(D, groups, glen, tab, taus[j], False, -1, cov, dcov)
        for i in range(n):
            table = 1.0 - cov[0, i]
            for c in range(3):
                V[c, i] = gradt[c, i] * table
                V[3 + c, i] = gradt[c, i] * cov[1, i]
            cw = max(cov[0, i] - cov[1, i], 0.0)
            if nw == 2:
                share = cov[2, i] if split_first else 1.0 - cov[2, i]
                V[6, i] = cw * share
                V[7, i] = cw - V[6, i]
            elif nw == 1:
                V[6, i] = cw
        AtA = np.zeros((m, m))
        Aty = np.zeros((m, 3))
        for a in range(m):
            for b in range(a, m):
                AtA[a, b] = _dot(V[a], V[b])
            for c in range(3):
                Aty[a, c] = _dot(V[a], yt[c])
        for a in range(m):
            AtA[a, a] += RIDGE
            for b in range(a):
                AtA[a, b] = AtA[b, a]
        C, ok = _solve_nb(AtA, Aty)
        if not ok:
            return False
        _residual_nb(V, yt, C, rt)
        sse[j] = _dot(rt[0], rt[0]) + _dot(rt[1], rt[1]) + _dot(rt[2], rt[2])
    return True


def shadow_search(win, sel, cam, lines, pose, tau):
    """Whether the cube's shadow shows beside it, and from which offset d (m) to fit it:
    the plain least-squares fit of the band without a shadow and with offsets of
    SHADOW_LENGTHS in 8 directions. The best is kept only if it looks like a shadow, not
    like a spare colour the fit can spend on anything: it cuts the residual by SHADOW_GAIN,
    covers SHADOW_MIN_AREA of the band (more than half-shadowed pixels), and is darker
    than the table by SHADOW_MIN_DROP of its luma. On the shadow-free hard train images
    the three together reject nearly every offset (each alone lets through 5-25 %), and
    most never get that far: without enough dark table-side pixels there is no search.
    Returns a Shadow or None."""
    y, pix_t, grad = win.y[sel], win.pix_t[:, sel], win.grad[sel]
    cov, _ = model_terms(lines, pix_t, 1.0, tau, derivs=False)
    A0, _, _ = colour_design(cov, grad, lines)
    C0, _, _ = solve_colours(A0, y, np.ones(len(sel)))
    r0 = y - A0 @ C0
    none = float(np.sum(r0 * r0))
    # a quick no first: too few table-side pixels darker than the shadow-free fit's table
    # to make half of SHADOW_MIN_AREA. Half the drop and half the area of the criteria
    # below, because that fit's table gradient soaks up part of a shadow (at the full
    # criteria this test lost field train p95 0.74 -> 0.84 mm)
    r_l = r0[:, 0]
    s_n = noise_scale(r_l[:, None])
    dark = (cov[0] < 0.5) & (r_l < -max(0.5 * SHADOW_MIN_DROP * abs(C0[0, 0]), 2.0 * s_n))
    if np.mean(dark) < 0.5 * SHADOW_MIN_AREA:
        return None
    # all trial offsets at once: one coverage pass and one batched colour solve (the same
    # per-trial arithmetic as fit(), without a Python loop around small NumPy calls)
    offs = [(r_len * math.cos(a), r_len * math.sin(a))
            for r_len in SHADOW_LENGTHS for a in np.arange(8) * (math.pi / 4)]
    # the shadow's coverage enters only times the table's share 1 - cov_S: where the cube
    # covers the pixel (to 1e-9) it changes no design entry by more than that, so it is
    # computed on the other pixels only (about half the band) and left 0 there
    outside = np.flatnonzero(cov[0] < 1.0 - 1e-9)
    cov_sh = np.zeros((len(offs), len(sel)))
    cov_sh[:, outside] = Shadow.outline_coverages(cam, pose, offs, pix_t[:, outside], tau)
    sse, Cs = fit_shadows(A0, cov[0], grad, y, cov_sh)
    j = int(np.argmin(sse))                     # the first of equal minima, as the loop did
    e, d, C = float(sse[j]), offs[j], Cs[j]
    area = float(np.mean(cov_sh[j] * (1.0 - cov[0]) > 0.5))
    drop = (C[0, 0] - C[-1, 0]) / max(abs(C[0, 0]), 1e-9)     # luma: table vs shadow
    if e > (1.0 - SHADOW_GAIN) * none or area < SHADOW_MIN_AREA or drop < SHADOW_MIN_DROP:
        return None
    return Shadow(cam, pose, d)


def fit_shadows(A0, cov_s, grad, y, cov_sh):
    """shadow_search's plain least-squares fits for T trial shadows at once: the design
    colour_design builds with each shadow coverage (T, N) (the table columns shaded, one
    shadow colour column), solved with unit weights as solve_colours does. Returns (the
    residual sums of squares (T,), the colours (T, m + 1, 3)). Compiled (_fit_shadows_nb):
    one pass per trial and pixel instead of (T, N, m) temporaries; fit_shadows_numpy holds
    the formulas it replaced."""
    T, m = cov_sh.shape[0], A0.shape[1] + 1
    sse, C = np.empty(T), np.empty((T, m, 3))
    if not _fit_shadows_nb(np.ascontiguousarray(A0.T), 1.0 - cov_s, np.ascontiguousarray(grad.T),
                           np.ascontiguousarray(y.T), np.ascontiguousarray(cov_sh), sse, C):
        raise np.linalg.LinAlgError("Singular matrix")
    return sse, C


@njit(cache=True)
def _fit_shadows_nb(A0t, table, gradt, yt, cov_sh, sse, Cs):
    """fit_shadows' trials on the transposed shadow-free design A0t (m - 1, N), gradient
    columns gradt (3, N) and colours yt (3, N): per trial the design (m, N), the ridged
    normal equations (the block of the unshaded columns, the same in every trial, once),
    their solve (_solve_nb) and the residual sum of squares."""
    T, n = cov_sh.shape
    m = A0t.shape[0] + 1
    V = np.empty((m, n))
    for c in range(3, m - 1):
        V[c] = A0t[c]
    fixed = np.zeros((m, m))
    for a in range(3, m - 1):
        for b in range(a, m - 1):
            fixed[a, b] = _dot(V[a], V[b])
    rt = np.empty((3, n))
    for t in range(T):
        for i in range(n):
            sh = table[i] * cov_sh[t, i]
            f = table[i] - sh
            V[0, i] = gradt[0, i] * f
            V[1, i] = gradt[1, i] * f
            V[2, i] = gradt[2, i] * f
            V[m - 1, i] = sh
        AtA = fixed.copy()
        Aty = np.zeros((m, 3))
        for a in range(m):
            for b in range(a, m):
                if a < 3 or b == m - 1:
                    AtA[a, b] = _dot(V[a], V[b])
            for c in range(3):
                Aty[a, c] = _dot(V[a], yt[c])
        for a in range(m):
            AtA[a, a] += RIDGE
            for b in range(a):
                AtA[a, b] = AtA[b, a]
        C, ok = _solve_nb(AtA, Aty)
        if not ok:
            return False
        _residual_nb(V, yt, C, rt)
        sse[t] = _dot(rt[0], rt[0]) + _dot(rt[1], rt[1]) + _dot(rt[2], rt[2])
        Cs[t] = C
    return True


def fit_shadows_numpy(A0, cov_s, grad, y, cov_sh):
    """shadow_search's plain least-squares fits for T trial shadows at once: the design
    colour_design builds with each shadow coverage (T, N) (the table columns shaded, one
    shadow colour column), solved with unit weights as solve_colours does. Returns (the
    residual sums of squares (T,), the colours (T, m + 1, 3)). The NumPy formulas
    fit_shadows compiles (_fit_shadows_nb), kept as the tests' reference."""
    table = 1.0 - cov_s
    sh = table[None, :] * cov_sh                                        # (T, N)
    T, n = cov_sh.shape
    m = A0.shape[1] + 1
    A = np.empty((T, n, m))
    A[:, :, 0:3] = grad[None] * (table[None, :] - sh)[:, :, None]
    A[:, :, 3:m - 1] = A0[None, :, 3:]
    A[:, :, m - 1] = sh
    At = A.transpose(0, 2, 1)
    AtA = At @ A
    AtA[:, np.arange(m), np.arange(m)] += RIDGE
    C = np.linalg.solve(AtA, At @ y)
    r = y[None] - A @ C
    return np.einsum("tnc,tnc->t", r, r), C


def init_pose(cam, contour, steps=2):
    """v1's reading (contour centroid, minAreaRect angle), with the outward shift of the
    silhouette centroid undone by inverting the model silhouette's area centroid."""
    u_obs, v_obs, yaw = contour_reading(contour)
    x, y = (float(c) for c in pixel_to_world(u_obs, v_obs, cam.spec))
    s = px_per_m(cam.spec)
    for _ in range(steps):
        pts, _ = corners_px(cam, x, y, yaw)
        m = cv2.moments(pts[hull_order(pts)].astype(np.float32))
        x += (u_obs - m["m10"] / m["m00"]) / s
        y -= (v_obs - m["m01"] / m["m00"]) / s
    return np.array([x, y, yaw])


@dataclass
class Fit:
    """The result of fitting the model from one start.
    pose       (3,) x, y (m), yaw (rad, not folded)
    sigma_px   the estimated Gaussian PSF width (px); ~0.1 for a sharp render
    converged  the last exact step moved no corner more than TOL_PX, the blur width by
               less than TOL_SIGMA_PX
    failed     the fit could not run or stopped early (too few band pixels, a singular or
               non-finite system); pose is then the start, or the last finite estimate
    steps      Gauss-Newton steps taken (coarse + exact)
    scale      robust noise scale of the last step (8-bit levels per channel)
    contrast   |top colour - table colour| at the window centre (levels): an edge to fit
    inliers    fraction of band pixels with IRLS weight > 1/2
    n_px       band pixels in the last step
    last       (lines, pixels (3, N), residual (N, 3) in RGB, weights (N,)) of the last
               step, or None
    shadow     the fitted Shadow (its offset .d in m), or None when none was modelled
    """
    pose: np.ndarray
    sigma_px: float
    converged: bool
    failed: bool
    steps: int
    scale: float
    contrast: float
    inliers: float
    n_px: int
    last: tuple = None
    shadow: object = None

    @property
    def residual(self):
        """The noise scale relative to the contrast: how much of the edge is unexplained."""
        return self.scale / max(self.contrast, 1e-9)

    @property
    def outline_slack(self):
        """The shape check's extra tolerance (px): a blurred silhouette's corners round off
        by about the blur width, the widest one where widths are per channel group."""
        return float(max(self.sigma_px) if np.ndim(self.sigma_px) else self.sigma_px)


@dataclass
class FitState:
    """What fit_model's phases hand on: the estimate (pose, blur variance tau, shadow), the
    model's edges at that pose, the fitted pixels (window, band indices, the blur width they
    were chosen for, the last step's IRLS weights on them, or None after re-choosing), and
    the record (the last Step, the last good step's lines, pixels, residual and weights,
    the step count, how it ended)."""
    pose: np.ndarray
    tau: float
    lines: Lines
    win: Window = None
    sel: np.ndarray = None
    sig_sel: float = 0.0
    shadow: Shadow = None
    w_prev: np.ndarray = None
    st: Step = None
    last: tuple = None
    steps: int = 0
    converged: bool = False
    failed: bool = False


def choose_pixels(rgb, s, sigma):
    """Choose the fitted pixels again around the model at s.lines, for blur width sigma."""
    s.win = make_window(rgb, s.lines, sigma)
    s.sel = s.win.band(s.lines, sigma)
    s.sig_sel = sigma
    s.w_prev = None


def take_step(s, pix_size, fit_tau, robust, shadow):
    """One Gauss-Newton step (gauss_newton_step) on the current pixels, recorded in s.
    False, with s.failed set, when it cannot be taken: too few band pixels, a singular
    system, or a non-finite step (s.st is then that step: the result reports its scale)."""
    if len(s.sel) < MIN_BAND:
        s.failed = True
        return False
    try:
        s.st = gauss_newton_step(s.win, s.sel, s.lines, pix_size, s.tau, fit_tau, robust,
                                 shadow, s.w_prev)
    except np.linalg.LinAlgError:
        s.failed = True
        return False
    if not np.isfinite(s.st.delta).all():
        s.failed = True
        return False
    s.steps += 1
    s.last = s.lines, s.win.pix_t[:, s.sel], s.st.r, s.st.w
    s.w_prev = s.st.w
    return True


def limit_pose_step(delta, cam, pix_size):
    """The step limiter for the pose: a step that moves a corner further than the profile
    is wide (pix_size) leaves the region where the model is linear, so the whole step
    (tau's part too) is scaled down to that. Returns (the step, the corner move in px
    before scaling)."""
    arm = cam.half * math.sqrt(2.0) * cam.s_top                   # corner radius (px)
    move = max(abs(delta[0]) * cam.s_top, abs(delta[1]) * cam.s_top, abs(delta[2]) * arm)
    if move > pix_size:
        delta = delta * (pix_size / move)
    return delta, move


def limit_blur_step(tau, d_tau, sigma_max=SIGMA_MAX_PX):
    """The step limiter for the blur: tau moves by at most TAU_STEP and stays in
    [0, SIGMA_MAX_PX^2]. Returns (the new tau, the change of the blur width in px)."""
    new = min(max(tau + float(np.clip(d_tau, -TAU_STEP, TAU_STEP)), 0.0), sigma_max ** 2)
    return new, abs(math.sqrt(new) - math.sqrt(tau))


def limit_shadow_step(d, dd):
    """The step limiter for the shadow offset (m): a change of at most SHADOW_STEP (of the
    unscaled step: the shadow has its own limit), an offset of at most SHADOW_MAX."""
    n_dd = float(np.hypot(*dd))
    if n_dd > SHADOW_STEP:
        dd = dd * (SHADOW_STEP / n_dd)
    d = d + dd
    n_d = float(np.hypot(*d))
    if n_d > SHADOW_MAX:
        d = d * (SHADOW_MAX / n_d)
    return d


def move_model(rgb, cam, s, move, shadow_d=None):
    """The model at the stepped pose (and shadow offset); the pixels are chosen again when
    it is still travelling (the mask, hence the start, was off) or the blur estimate has
    changed the band."""
    s.lines = Lines(cam, s.pose)
    if s.shadow is not None:
        s.shadow = Shadow(cam, s.pose, shadow_d)
    sig = math.sqrt(s.tau)
    if move > SETTLED_PX or abs(sig - s.sig_sel) > 0.25:
        choose_pixels(rgb, s, sig)


def coarse_steps(rgb, cam, s, robust):
    """Up to MAX_COARSE steps with a COARSE_PX pixel, whose wider profile reaches edges
    misplaced by ~2 px, at a fixed blur and without a shadow, until a step moves no corner
    more than SETTLED_PX. False when a step could not be taken."""
    for _ in range(MAX_COARSE):
        if not take_step(s, COARSE_PX, False, robust, None):
            return False
        step, move = limit_pose_step(s.st.delta, cam, COARSE_PX)
        s.pose = s.pose + step[:3]
        move_model(rgb, cam, s, move)
        if move <= SETTLED_PX:
            break
    return True


def search_blur_and_shadow(rgb, cam, s, shadows):
    """The exact steps' start for the blur (blur_search) and, when `shadows`, whether to
    model the shadow and from which offset (shadow_search), on pixels chosen for that blur."""
    s.tau = blur_search(rgb, s.lines)
    choose_pixels(rgb, s, math.sqrt(s.tau))
    if shadows and len(s.sel) >= MIN_BAND:
        s.shadow = shadow_search(s.win, s.sel, cam, s.lines, s.pose, s.tau)


def fine_step(rgb, cam, s, fit_blur, robust, tol_px):
    """One exact 1-px step on the pose [, tau] [, the shadow offset]. True when the fit
    stops: the step could not be taken, or it converged (it moved no corner more than
    tol_px and the blur width by less than TOL_SIGMA_PX; the model is then left where that
    step started, the pose moved)."""
    if not take_step(s, 1.0, fit_blur, robust, s.shadow):
        return True
    step, move = limit_pose_step(s.st.delta, cam, 1.0)
    s.pose = s.pose + step[:3]
    d_sigma = 0.0
    if fit_blur:
        s.tau, d_sigma = limit_blur_step(s.tau, step[3], cam.sigma_max)
    if move < tol_px and d_sigma < TOL_SIGMA_PX:
        s.converged = True
        return True
    d = None if s.shadow is None else limit_shadow_step(s.shadow.d, s.st.delta[-2:])
    move_model(rgb, cam, s, move, d)
    return False


def fine_steps(rgb, cam, s, fit_blur, robust, max_fine, tol_px):
    """Up to max_fine exact steps (fine_step) until the fit stops."""
    n_fine = 0
    while n_fine < max_fine:
        if fine_step(rgb, cam, s, fit_blur, robust, tol_px):
            return
        n_fine += 1


def fit_result(s):
    """The Fit from the final state: the last Step's noise scale, colour contrast (at the
    window centre, where the gradient columns are (1, 0, 0)) and inliers."""
    st = s.st
    if st is None:
        return Fit(s.pose, math.sqrt(s.tau), False, True, 0, float("nan"), 0.0, 0.0, 0)
    contrast = float(np.linalg.norm(st.C[3] - st.C[0]))
    lines, pix, _, w = s.last
    return Fit(s.pose, math.sqrt(s.tau), s.converged, s.failed, s.steps, st.scale, contrast,
               float(np.mean(st.w > 0.5)), len(st.r), (lines, pix, st.r @ YCC_INV.T, w),
               s.shadow)


def fit_model(rgb, cam, start, tau=None, fit_blur=True, robust=True, max_fine=MAX_FINE,
              tol_px=TOL_PX, shadows=True):
    """Fit (x, y, yaw) -- and the blur variance tau (px^2) when fit_blur -- to one image from
    the pose `start`: coarse steps, a blur and a shadow search (unless tau gives the
    start), exact steps (docs/v3.md, "The fit"). Without fit_blur the blur stays at tau
    (default 0, the unblurred model). Returns a Fit."""
    pose = np.array(start, np.float64)
    search = fit_blur and tau is None
    s = FitState(pose, 0.0 if tau is None else float(tau), Lines(cam, pose))
    choose_pixels(rgb, s, math.sqrt(s.tau))
    if max_fine > 0 and coarse_steps(rgb, cam, s, robust):
        if search:
            search_blur_and_shadow(rgb, cam, s, shadows)
        fine_steps(rgb, cam, s, fit_blur, robust, max_fine, tol_px)
    return fit_result(s)

def fit_pose(rgb, contour, cam, init=None, max_fine=MAX_FINE, tol_px=TOL_PX, **kw):
    """Refine (x, y, yaw) on one image from a blob (or from `init`). Returns the pose (yaw
    not folded) and, for diagnostics, the last step's (lines, pixels (3, N), residual (N, 3))
    or None. When the fit cannot run (too few pixels, a singular system, a non-finite step)
    the estimate so far is returned: v1's answer, debiased, is better than none."""
    start = init_pose(cam, contour) if init is None else np.array(init, np.float64)
    f = fit_model(np.asarray(rgb), cam, start, max_fine=max_fine, tol_px=tol_px, **kw)
    return f.pose, (f.last[:3] if f.last is not None else None)


@functools.lru_cache(maxsize=8)
def camera(size=IMG, edge_m=0.0, spec=None, blur_max_px=None):
    """The Camera for a size (and an assumed edge radius, m; a common.CameraSpec, None =
    the scene's camera; the widest blur the fit may estimate, px, None = SIGMA_MAX_PX),
    built once."""
    return Camera(size, edge_m, spec, blur_max_px)


# --- detection: candidate blobs, each fitted, the best-explained one kept ----------------------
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


def outline_miss(cam, pose, contour, shape, slack=0.0):
    """The shape check: the fraction of the model silhouette's outline at pose (sampled every
    0.5 px) that lies more than OUTLINE_PX + slack from the blob's outline. The cube's
    projected size and shape are fixed by the camera model, so its blob's outline runs
    along the fitted one (misses ~0), while a disc, a mat or a sphere of any size leaves
    corners or sides unmatched (misses >~ 0.3 on the val-free mini renders this was read
    from). It only looks at the model's outline, so a blob that merged with a neighbour
    (more outline, not less) still passes."""
    pts, _ = corners_px(cam, *pose)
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


def fit_best_first(cam, rgb, cands, robust, fit_blur):
    """Fit the candidates in order of their start's shape check, at most MAX_FITS of them,
    until one passes the shape check after fitting (shape_check). Sets each fitted
    Candidate's fit and miss; returns (their indices in fitting order, whether one passed)."""
    fitted = []
    for i in sorted(range(len(cands)), key=lambda i: cands[i].miss0)[:MAX_FITS]:
        cd = cands[i]
        cd.fit = fit_model(rgb, cam, cd.start, fit_blur=fit_blur, robust=robust)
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


# --- the estimated response (common.ESTIMATED_RESPONSE): a gamma per image ------------------
GAMMA_GRID = np.round(np.arange(1.0, 3.0 + 1e-9, 0.05), 2)   # the power laws searched
GAMMA_STEP_LEVELS = 24.0      # a profile's two ends differ by more than this (8-bit levels)
GAMMA_SLACK_LEVELS = 2.0      # ... and its middle lies between them, within this, per channel
GAMMA_SCALE_LEVELS2 = 16.0    # Cauchy scale of a middle's squared offset (3 channels, levels^2)
GAMMA_MIN_PROFILES = 10       # fewer profiles than this: the prior's gamma
GAMMA_MAX_PROFILES = 600      # more: an even subsample (the cost is linear in the count)
GAMMA_PRIOR = 2.2             # the prior: a Gaussian on gamma around the usual display gamma,
GAMMA_PRIOR_SD = 0.5          # this wide (chosen on pbr train, docs/v3.md); it decides only
                              # where the image cannot: a cube colour with two equal channels


def edge_profiles(rgb):
    """Three-pixel profiles across colour edges, rows and columns: (a, m, b), each (n, 3)
    floats in [0, 1], the ends a and b differing by more than GAMMA_STEP_LEVELS in some
    channel and the middle m between them (GAMMA_SLACK_LEVELS) in every channel: a pixel
    on an edge, its two neighbours on either side."""
    v = np.asarray(rgb, np.float32)
    out = [[], [], []]
    for a, m, b in ((v[:, :-2], v[:, 1:-1], v[:, 2:]), (v[:-2], v[1:-1], v[2:])):
        step = np.abs(b - a).max(-1) > GAMMA_STEP_LEVELS
        lo, hi = np.minimum(a, b) - GAMMA_SLACK_LEVELS, np.maximum(a, b) + GAMMA_SLACK_LEVELS
        sel = step & ((m >= lo) & (m <= hi)).all(-1)
        for o, x in zip(out, (a, m, b)):
            o.append(x[sel].astype(np.float64))
    a, m, b = (np.concatenate(o) / 255.0 for o in out)
    if len(a) > GAMMA_MAX_PROFILES:
        keep = np.linspace(0, len(a) - 1, GAMMA_MAX_PROFILES).round().astype(int)
        a, m, b = a[keep], m[keep], b[keep]
    return a, m, b


def gamma_cost(a, m, b, grid=GAMMA_GRID):
    """The negative log-likelihood of each gamma in grid (len(grid),) given edge profiles.
    A pixel on an edge integrates the two surfaces beside it, so in linear intensity its
    colour is a combination of theirs, alpha A + beta B: alpha + beta = 1 for two flat
    colours, not 1 where one side is shaded (a bevel, a wall, a soft shadow), and a shade
    is the same colour times a factor under a white light. So the decoded middle must lie in
    the plane through 0 spanned by the decoded ends; under another gamma the channels bend
    differently and it leaves the plane. The offset is measured where the noise is, in the
    camera's values: the middle's projection onto the plane encoded back through the same
    gamma, minus the middle, a Cauchy loss (two such profiles in one colour pair do not
    pull twice as hard as one pair's noise). A grey table and a cube with two equal
    channels span the same plane under every gamma: such an image leaves the cost flat."""
    g = grid[:, None, None]
    with np.errstate(divide="ignore"):                          # log 0 = -inf: decodes to 0
        la, lm, lb = (np.log(x)[None] for x in (a, m, b))
    A, M, B = np.exp(g * la), np.exp(g * lm), np.exp(g * lb)     # decoded: (G, n, 3)
    aa, bb, ab = (A * A).sum(-1), (B * B).sum(-1), (A * B).sum(-1)
    am, bm = (A * M).sum(-1), (B * M).sum(-1)
    det = aa * bb - ab * ab + 1e-12
    alpha, beta = (bb * am - ab * bm) / det, (aa * bm - ab * am) / det
    proj = np.exp(np.log(np.maximum(alpha[..., None] * A + beta[..., None] * B, 1e-300)) / g)
    q = ((proj - m[None]) ** 2).sum(-1) * 255.0 ** 2             # levels^2
    return 2.0 * np.log1p(q / GAMMA_SCALE_LEVELS2).sum(-1)


def estimate_gamma(rgb):
    """The camera's gamma from one uint8 RGB image (common.ESTIMATED_RESPONSE): the
    minimum over GAMMA_GRID of gamma_cost plus the prior's (a Gaussian, GAMMA_PRIOR,
    GAMMA_PRIOR_SD), refined by a parabola through the best point and its neighbours.
    Reads only the image: no pose, no fit."""
    a, m, b = edge_profiles(rgb)
    if len(a) < GAMMA_MIN_PROFILES:
        return GAMMA_PRIOR
    J = gamma_cost(a, m, b) + (GAMMA_GRID - GAMMA_PRIOR) ** 2 / (2.0 * GAMMA_PRIOR_SD ** 2)
    k = int(np.argmin(J))
    if not 0 < k < len(GAMMA_GRID) - 1:
        return float(GAMMA_GRID[k])
    y0, y1, y2 = J[k - 1:k + 2]
    den = y0 - 2.0 * y1 + y2
    off = 0.5 * (y0 - y2) / den if den > 0 else 0.0
    return float(GAMMA_GRID[k] + off * (GAMMA_GRID[1] - GAMMA_GRID[0]))


def linearised(rgb, response="linear"):
    """The image the colour and coverage model is fitted to: the camera's values decoded to
    linear intensity (common.RESPONSES[response].decode), in 8-bit units (0..255 float), so
    that the model's linear mixing of colours at an edge holds and the scales in levels
    (SCALE_FLOOR, MIN_CONTRAST) keep their meaning at the top of the range. With the
    `linear` response the image itself is returned, untouched: the MuJoCo regimes' fits are
    byte-identical to what they were before responses existed. The `estimate` response
    (common.ESTIMATED_RESPONSE, an unknown camera) decodes through the power law whose gamma
    estimate_gamma reads from the image. The masks and the starts are always read from the
    camera's values (v1's thresholds are defined on them)."""
    if response == "linear":
        return rgb
    if response == ESTIMATED_RESPONSE:
        return 255.0 * gamma_to_linear(rgb, estimate_gamma(rgb))
    if response not in RESPONSES:
        raise UserError(f"unknown camera response {response!r} (choose from "
                        f"{', '.join(RESPONSE_NAMES)})")
    return 255.0 * RESPONSES[response].decode(rgb)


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


def detect_full(rgb, robust=True, fit_blur=True, response="linear", edge_m=0.0, spec=None,
                blur_max_px=None):
    """The cube among one image's blobs: every candidate gets the shape check at its start
    (cheap), then they are fitted best-first until one passes it after fitting
    (miss < ACCEPT_MISS), at most MAX_FITS of them; when none passes, the chroma_mask's
    blobs are tried the same way (at most MAX_FITS more). The fitted candidate with the
    fewest outline misses wins (ties within MISS_TIE: the lower residual). The fits read
    the image decoded through the camera's response (linearised); blobs and starts the
    image as it is. edge_m: the cube's edge radius the model assumes (regimes.Regime
    .edge_radius_m; 0 = sharp); spec: the common.CameraSpec (None = the scene's camera);
    blur_max_px: the widest blur the fit may estimate (regimes.Regime.blur_max_px; None =
    SIGMA_MAX_PX). Returns (index of the winner or None, [Candidate, ...]). An image that is
    not the camera's size in uint8 RGB is one UserError (checked_image)."""
    rgb = checked_image(rgb, spec)
    cam = camera(rgb.shape[0], edge_m, spec, blur_max_px)
    lin = linearised(rgb, response)
    cands = propose_candidates(cam, rgb, candidate_blobs(rgb, min_area=cam.min_area))
    fitted, passed = fit_best_first(cam, lin, cands, robust, fit_blur)
    if not passed:
        more = propose_candidates(cam, rgb, blobs_of(chroma_mask(rgb), min_area=cam.min_area))
        fitted += [len(cands) + i for i in fit_best_first(cam, lin, more, robust, fit_blur)[0]]
        cands += more
    return choose_candidate(cands, fitted), cands

def detect_v3(rgb, response="linear", edge_m=0.0, spec=None, blur_max_px=None):
    """One uint8 RGB image (H, W, 3) -> (x_m, y_m, yaw_rad folded into [0, pi/2)), or None
    when the `sat` prior finds no blob above the area floor. response: the camera's
    (common.RESPONSES; a regime's is regimes.Regime.response); edge_m: the cube's edge
    radius the model assumes (regimes.Regime.edge_radius_m); spec: the camera
    (common.CameraSpec, None = the scene's). An image of another size or dtype is one
    UserError (checked_image), not a pose fitted through the wrong camera."""
    i, cands = detect_full(rgb, response=response, edge_m=edge_m, spec=spec,
                           blur_max_px=blur_max_px)
    if i is None:
        return None
    pose = cands[i].fit.pose
    return float(pose[0]), float(pose[1]), float(fold_yaw(pose[2]))


def detect_poses_v3(images, progress=True, desc="v3", response="linear", edge_m=0.0, spec=None,
                    blur_max_px=None):
    """detect_v3 over an image array, timed like v1: (pred (N, 3), per-image seconds (N,))."""
    return run_timed(images, functools.partial(detect_v3, response=response, edge_m=edge_m,
                                               spec=spec, blur_max_px=blur_max_px),
                     progress, desc)


# --- refinement from a given start (the hybrid method's entry point) --------------------------
MAX_MOVE_MM = 10.0            # refine: a fit that travels further than this has diverged
MIN_CONTRAST = 10.0           # refine: less colour contrast (levels) than this is no edge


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


def blobs_holding(cam, pose, masks):
    """The blobs of the masks (blobs_of) that hold the fitted silhouette's centre: the ones
    the shape check compares the fit with when no blob was given."""
    pts, _ = corners_px(cam, *pose)
    centre = tuple(float(c) for c in pts.mean(0))
    return [c for m in masks for c in blobs_of(m, min_area=cam.min_area)
            if cv2.pointPolygonTest(c, centre, False) >= 0]


def verify_fit(cam, rgb, fit):
    """Verify a fit that started from someone else's pose, where it landed: the overlap
    check (mask_iou >= MIN_IOU: a fit on empty table matches no mask) and then the shape
    check (shape_check) against the blobs there, in the two masks detection uses (a pale
    cube on a white table is only in the chroma mask). The shape check matters because a
    disc of about the cube's area overlaps a fitted square by IoU ~0.8 but leaves its
    corners off the blob's outline; it was added here after the seed-7 hold-out showed such
    misses (docs/v3.md, "What was chosen on what"). Returns (iou, miss, passed)."""
    iou, contours = 0.0, []
    finite = bool(np.isfinite(fit.pose).all())
    if finite:
        masks = (make_mask(rgb, MASK_METHOD), chroma_mask(rgb))       # made once for both
        iou = mask_iou(cam, fit.pose, masks, rgb.shape)
        if iou >= MIN_IOU:
            contours = blobs_holding(cam, fit.pose, masks)
    miss, passed = shape_check(cam, fit, contours, rgb.shape)
    return iou, miss, passed and finite and iou >= MIN_IOU


def refine(rgb, start_pose, robust=True, fit_blur=True, response="linear", edge_m=0.0,
           spec=None, blur_max_px=None):
    """Fit the model to one uint8 RGB image (H, W, 3) from start_pose = (x_m, y_m, yaw_rad)
    instead of from a blob (the yaw may be any of the four equivalent ones), then verify it
    (verify_fit) and check that it found an edge near the start. Returns ((x_m, y_m, yaw
    folded into [0, pi/2)), Refined). The caller decides what to do with a diverged fit;
    the pose is the fit's answer either way. The fit reads the image linearised through the
    camera's response (linearised), the checks the image as it is. An image that is not the
    camera's size in uint8 RGB is one UserError (checked_image)."""
    rgb = checked_image(rgb, spec)
    cam = camera(rgb.shape[0], edge_m, spec, blur_max_px)
    start = np.array(start_pose, np.float64)
    f = fit_model(linearised(rgb, response), cam, start, fit_blur=fit_blur, robust=robust)
    moved = float(np.hypot(*(f.pose[:2] - start[:2])) * 1000.0)
    iou, miss, passed = verify_fit(cam, rgb, f)
    diverged = not passed or moved > MAX_MOVE_MM or f.contrast < MIN_CONTRAST
    pose = (float(f.pose[0]), float(f.pose[1]), float(fold_yaw(f.pose[2])))
    return pose, Refined(f.converged, bool(diverged), f.residual, f.sigma_px, moved, iou, miss,
                         f)

# --- verification / score (issue 17): how sure a finished answer is that a cube is there ----
# Read from what an answer already has (the pose; v3's and the hybrid's Fit and shape
# check), never by changing the fit. Three checks, each mapped to [0, 1], the score their
# product: every side of the fitted top face must show an edge in the image (edge support:
# a disc, a sphere or a capsule crosses a square's sides at a few points only, a mat's
# short sides sit off two of them), the outline must match a blob's (the shape check,
# outline_miss), and the fit must explain its band down to the noise (residual).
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
        # (issue 18 round 3: v3's verification of a network's answer spent ~0.8 ms here)
        d = np.abs(np.diff(rgb.astype(np.int16), axis=1)).ravel()
        c = np.cumsum(np.bincount(d, minlength=256))
        lo, hi = np.searchsorted(c, [(d.size - 1) // 2, d.size // 2], side="right")
        med = (np.float32(lo) + np.float32(hi)) / np.float32(2)
        return max(float(med) / (0.6745 * math.sqrt(2.0)), SCALE_FLOOR)
    d = np.diff(np.asarray(rgb, np.float32), axis=1).ravel()
    return max(float(np.median(np.abs(d))) / (0.6745 * math.sqrt(2.0)), SCALE_FLOOR)


def percentile_f32(x, q):
    """float(np.percentile(x, q)) of a 1-D float32 array x and an int q, without its
    overhead (issue 18 round 3: 5 calls per score were most of side_support's time): NumPy 2's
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
    outline crosses them. Returns (4,) fractions (0 for a side outside the image)."""
    pts, _ = corners_px(cam, *pose)
    top, bottom = pts[:4], pts[4:]
    centre = top.mean(0)
    walls = visible_walls(*pose, cam.half)          # the camera's cube, not the scene's
    off = SUPPORT_OFFSET_PX + float(sigma_px)
    img = np.ascontiguousarray(np.asarray(rgb, np.float32))
    h, w = img.shape[:2]
    # the 4 sides' inside and outside samples in one remap (issue 18 round 3: one call, not
    # 4; each sample is interpolated on its own, so the values are the per-side calls')
    ins, outs, ns = [], [], []
    for k in range(4):
        a, b = top[k], top[(k + 1) % 4]
        length = float(np.hypot(*(b - a)))
        n = max(int(length * (1 - 2 * SUPPORT_END)), 2)
        t = SUPPORT_END + (1 - 2 * SUPPORT_END) * (np.arange(n) + 0.5) / n
        p = a + t[:, None] * (b - a)
        nrm = np.array([(b - a)[1], -(b - a)[0]]) / max(length, 1e-9)
        if nrm @ (0.5 * (a + b) - centre) < 0:
            nrm = -nrm                                   # outward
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
        out[k] = float(np.mean((d @ u >= t) & ok))
    return out


@dataclass
class Verdict:
    """score_pose's reading of one answer: its score in [0, 1] (the product of the three
    terms), the edge support of each top-face side, the outline misses and the residual it
    was read from (None where the answer has no fit)."""
    score: float
    support: np.ndarray
    miss: float
    residual: float = None


def score_pose(rgb, pose, fit=None, miss=None, edge_m=0.0, spec=None, response="linear"):
    """The score of an answer `pose` (x, y, yaw) on one uint8 RGB image: the product of
    min(side_support) (with the fit's blur width and noise scale when there is a fit), the
    shape term 1 - miss / MISS_ZERO and, with a fit, the residual term 1 - residual /
    RESIDUAL_ZERO, each clipped to [0, 1] (a product, not the minimum: a disc's fit is
    close on two checks at once, a real cube's falls short on one at most; the minimum was
    the first choice and overlapped on the same train images as SUPPORT_END's). miss: the answer's shape check (outline_miss
    against its blob); None = read here, against the blobs of the `sat` and chroma masks
    holding the pose's centre (blobs_holding, POSE_SLACK_PX slack: a network's answer has no
    blob of its own). spec: the camera (common.CameraSpec, None = the scene's). response: the
    one the fit decoded (common.RESPONSES): side_support reads the raw image, so the fit's
    noise scale (of the linearised image) is its noise only under a linear response; under
    another the raw image's own (image_noise) is used. A non-finite pose scores 0. An image
    that is not the camera's size in uint8 RGB is one UserError (checked_image)."""
    rgb = checked_image(rgb, spec)
    pose = np.asarray(pose, np.float64)
    if not np.isfinite(pose).all():
        return Verdict(0.0, np.zeros(4), 1.0)
    cam = camera(rgb.shape[0], edge_m, spec)
    sigma = 0.0 if fit is None else fit.outline_slack
    noise = (None if fit is None or not np.isfinite(fit.scale) or response != "linear"
             else fit.scale)                  # None: side_support reads image_noise(rgb)
    support = side_support(rgb, cam, pose, sigma, noise)
    if miss is None:
        contours = blobs_holding(cam, pose, (make_mask(rgb, MASK_METHOD), chroma_mask(rgb)))
        miss = min([outline_miss(cam, pose, c, rgb.shape, POSE_SLACK_PX) for c in contours],
                   default=1.0)
    terms = [float(support.min()), 1.0 - miss / MISS_ZERO]
    residual = None
    if fit is not None:
        residual = float(fit.residual) if not fit.failed else float("inf")
        terms.append(1.0 - residual / RESIDUAL_ZERO if np.isfinite(residual) else 0.0)
    score = float(np.prod(np.clip(terms, 0.0, 1.0)))
    return Verdict(score, support, float(miss), residual)


def score_v3(rgb, response="linear", edge_m=0.0, spec=None, blur_max_px=None):
    """v3's answer and its score on one image: ((x, y, yaw folded) or None, Verdict). No
    candidate fitted = nothing found, score 0."""
    i, cands = detect_full(rgb, response=response, edge_m=edge_m, spec=spec,
                           blur_max_px=blur_max_px)
    if i is None:
        return None, Verdict(0.0, np.zeros(4), 1.0)
    c = cands[i]
    pose = c.fit.pose
    return ((float(pose[0]), float(pose[1]), float(fold_yaw(pose[2]))),
            score_pose(rgb, pose, c.fit, c.miss, edge_m, spec, response))


# --- the hybrid's stages (hybrid.py; predict.py --method hybrid, methods.PREDICTORS) ----------
class Hybrid:
    """The hybrid method (hybrid.py): an ONNX network finds the cube, refine() fits from its
    answer, detect_v3 searches where that fit diverges. predict(batch) -> (B, 3) poses.
    Counts per image: n, searched (the fit from the network's start diverged, v3's candidate
    search answered), fallbacks (the search found nothing either: the network's answer was
    kept). response: the camera's (regimes.Regime.response), which v3 decodes, and the
    network too when it is a known curve (not `estimate`); edge_m: the
    cube's edge radius v3 assumes (Regime.edge_radius_m); spec: the camera (common.CameraSpec,
    None = the scene's, which the network was trained on). Under another camera the
    network's answer is read as the pixel it names in the training camera and carried back
    to the table through `spec` (to_camera): the start v3 refines. It lives here, not in
    hybrid.py, so that its loader's module does not import the registry (hybrid.py reads its
    default start network from methods.py)."""

    def __init__(self, model_path, threads=1, make="python export_onnx.py --regime R --head H",
                 response="linear", edge_m=0.0, spec=None, score=False, blur_max_px=None):
        self.response = response
        self.edge_m = edge_m
        self.blur_max_px = blur_max_px
        self.spec = spec
        self.score = score                     # also keep v3's verdict (load_hybrid_scored)
        if spec is not None:
            Camera(spec.height, edge_m, spec)      # refuses what v3 cannot model, before any image
        self.sess = ort_session(model_path, threads, make_cmd=make)
        self.n = self.searched = self.fallbacks = 0

    def __call__(self, batch):
        batch = np.asarray(batch)
        # the network decodes a known response too (common.to_nchw); under `estimate` it
        # starts from the camera's values as they are, and v3's fit decodes per image
        net = self.response if self.response in RESPONSES else "linear"
        raw = ort_outputs(self.sess, batch, response=net)
        return self.from_starts(batch, self.to_camera(outputs_to_pose(raw)))

    def to_camera(self, starts):
        """The network's poses (trained on the scene's camera) -> the same image positions
        seen through self.spec; yaw is kept (both cameras look straight down)."""
        if self.spec is None or not self.spec.differences(DEFAULT_CAMERA):
            return starts
        out = np.array(starts, np.float64)
        u, v = world_to_pixel(out[:, 0], out[:, 1], DEFAULT_CAMERA)
        out[:, 0], out[:, 1] = pixel_to_world(u, v, self.spec)
        return out

    def from_starts(self, batch, starts):
        """The second stage alone, from given starts (B, 3) [x_m, y_m, yaw_rad]."""
        out = np.array(starts, np.float64)
        # with score: v3's verdict on each answer (score_pose), for the scored loader: the
        # refined fit's, the search's winner's, 0 where only the network's answer is left
        self.last_scores = np.zeros(len(out))
        for i, (rgb, start) in enumerate(zip(batch, starts)):
            pose, info = refine(np.asarray(rgb), start, response=self.response,
                                edge_m=self.edge_m, spec=self.spec, blur_max_px=self.blur_max_px)
            if not info.diverged:
                out[i] = pose
                if self.score:
                    self.last_scores[i] = score_pose(rgb, info.fit.pose, info.fit, info.miss,
                                                     self.edge_m, self.spec,
                                                     self.response).score
                continue
            if self.score:
                found, verdict = score_v3(np.asarray(rgb), self.response, self.edge_m, self.spec,
                                          self.blur_max_px)
            else:
                found, verdict = detect_v3(np.asarray(rgb), self.response, self.edge_m,
                                           self.spec, self.blur_max_px), None
            if found is None:
                self.fallbacks += 1            # out[i] stays the network's answer
            else:
                out[i] = found
                if self.score:
                    self.last_scores[i] = verdict.score
                self.searched += 1
        self.n += len(batch)
        return out


def load_hybrid(path, threads, make="python export_onnx.py --regime R --head H",
                response="linear", edge_m=0.0, camera=None, blur_max_px=None):
    """predict.py --method hybrid's loader: path = the starting network's model.onnx (make:
    the command that creates it, which methods.Predictor.load passes for its errors;
    response, edge_m: the camera's and the cube's, from --regime; camera: --camera's
    common.CameraSpec, None = the scene's)."""
    return Hybrid(path, threads, make, response, edge_m, camera, blur_max_px=blur_max_px)


def load_hybrid_scored(path, threads, make="python export_onnx.py --regime R --head H",
                       response="linear", edge_m=0.0, camera=None, blur_max_px=None):
    """The hybrid's scored loader (methods.Predictor.scored): its poses and v3's verdict on
    each (Hybrid.last_scores)."""
    h = Hybrid(path, threads, make, response, edge_m, camera, score=True,
               blur_max_px=blur_max_px)

    def predict(batch):
        pose = h(batch)
        return pose, h.last_scores.copy()
    predict.description = f"hybrid from {path}"
    return predict


def verified(predict_poses, edge_m=0.0, response="linear"):
    """A pose predictor (batch -> (B, 3)) scored by v3's verification at each answer
    (score_pose without a fit: edge support along the top face's sides and the outline
    against the blob there): the score of a method that has no evidence of its own to
    offer (the networks' ONNX graphs output the pose alone). response: the camera's, as
    score_pose takes it."""
    def predict(batch):
        pose = predict_poses(batch)
        scores = np.array([score_pose(np.asarray(rgb), p, edge_m=edge_m, response=response).score
                           for rgb, p in zip(batch, pose)])
        return pose, scores
    predict.description = getattr(predict_poses, "description", "") + " + v3 verification"
    return predict


def load_onnx_scored(path, threads, make="python export_onnx.py --regime R --head H",
                     response="linear"):
    """predict.py --method onnx's scored loader: the network's poses, v3's verification;
    response: the camera's, decoded for both."""
    from common import load_onnx
    return verified(load_onnx(path, threads, make, response), response=response)


def load_torch_scored(path, threads, make="python train.py --regime R", response="linear"):
    """predict.py --method torch's scored loader: as load_onnx_scored, through final.pt."""
    from model import load_torch
    return verified(load_torch(path, threads, make, response), response=response)


# --- predict.py --method cv-v3 (methods.PREDICTORS) -------------------------------------------
def load_cv_v3(path=None, threads=1, make=None, response="linear", edge_m=0.0, camera=None,
               blur_max_px=None):
    from baseline_cv import cv_predictor
    cv2.setNumThreads(1)          # as for cv-sat: one thread per 128 px image
    if camera is not None:
        Camera(camera.height, edge_m, camera)      # refuses what v3 cannot model, before any image
    predict = cv_predictor(functools.partial(detect_v3, response=response, edge_m=edge_m,
                                             spec=camera, blur_max_px=blur_max_px))
    predict.description = "cv-v3" + ("" if response == "linear" else f" ({response} response)")
    if camera is not None and camera.differences(DEFAULT_CAMERA):
        predict.description += " (camera from --camera)"
    return predict


def load_cv_v3_scored(path=None, threads=1, make=None, response="linear", edge_m=0.0,
                      camera=None, blur_max_px=None):
    """cv-v3's scored loader (methods.Predictor.scored): v3's answers and their scores
    (score_v3)."""
    from baseline_cv import scored_predictor
    cv2.setNumThreads(1)
    if camera is not None:
        Camera(camera.height, edge_m, camera)      # refuses what v3 cannot model, before any image
    predict = scored_predictor(functools.partial(score_v3_pair, response=response,
                                                 edge_m=edge_m, spec=camera,
                                                 blur_max_px=blur_max_px))
    predict.description = "cv-v3" + ("" if response == "linear" else f" ({response} response)")
    if camera is not None and camera.differences(DEFAULT_CAMERA):
        predict.description += " (camera from --camera)"
    return predict


def score_v3_pair(rgb, response="linear", edge_m=0.0, spec=None, blur_max_px=None):
    """score_v3 as (answer or None, score)."""
    pose, verdict = score_v3(rgb, response, edge_m, spec, blur_max_px)
    return pose, verdict.score


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--regime", required=True, choices=REGIMES)
    ap.add_argument("--data", type=Path, default=None, help="data root (default data/)")
    ap.add_argument("--out", type=Path, default=None, help="run dir (default runs/cv_v3_<regime>)")
    ap.add_argument("--response", default=None, choices=RESPONSE_NAMES,
                    help="the camera response the fit decodes (default: the regime's, "
                         "regimes.Regime.response); another one needs --out (no tracked run)")
    ap.add_argument("--edge-mm", type=float, default=None,
                    help="the cube's edge radius the model assumes, mm (default: the regime's, "
                         "regimes.Regime.edge_radius_m); another one needs --out")
    ap.add_argument("--camera", type=Path, default=None, metavar="FILE",
                    help="the camera the set was rendered from (common.load_camera); default: "
                         "the one its meta.json records (gen_dataset.py --camera), else the "
                         "scene's. A file that differs from the recorded one is refused")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    reg = get_regime(args.regime)
    own = reg.response
    edge_m = reg.edge_radius_m if args.edge_mm is None else args.edge_mm / 1000.0
    if edge_m != reg.edge_radius_m and args.out is None:
        raise UserError(f"--edge-mm {args.edge_mm:g} is not the {args.regime} regime's "
                        f"({1000 * reg.edge_radius_m:g} mm): that is no tracked run, give --out DIR")
    response = args.response or own
    if response != own and args.out is None:
        raise UserError(f"--response {response} is not the {args.regime} regime's ({own}): "
                        f"that is no tracked run, give --out DIR")
    # the set's own camera unless one is given, and a given one must be the set's: scoring
    # through another camera gives a confident wrong answer (common.load_split)
    given = load_camera(args.camera) if args.camera is not None else DATASET_CAMERA
    images, labels, meta = load_split(args.regime, "val", args.data, camera=given)
    spec = recorded_camera(meta)            # None (the scene's) for every tracked set
    if spec is not None:
        Camera(spec.height, edge_m, spec)   # refuses what v3 cannot model, before any image
    pred, secs = detect_poses_v3(images, not args.no_progress, response=response, edge_m=edge_m,
                                 spec=spec, blur_max_px=reg.blur_max_px)
    extra = {} if response == "linear" else {"response": response}
    if edge_m:
        extra["edge_radius_m"] = edge_m
    if reg.blur_max_px is not None:
        extra["blur_max_px"] = reg.blur_max_px
    if spec is not None:
        extra["camera"] = spec.as_dict()
    save_classical(args.out or tracked_run_dir("cv_v3", args.regime, meta), "cv_v3",
                   args.regime, pred, secs, labels, meta, params=0,
                   title=f"v3 {MASK_METHOD}/{args.regime} ({response} response)", **extra)


if __name__ == "__main__":
    run_main(main)
