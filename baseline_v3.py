"""Step 4b: the classical method that knows the geometry -- zero learned parameters.

v1 measures the silhouette and reads it as if it were the cube's footprint; v2 rescales
that reading with one scalar fitted on train. v3 instead predicts the whole image of the
cube from the pose and the constants in common.py, and moves the pose until the
prediction matches the picture. Nothing is fitted on any dataset; every image is fitted
on its own.

The forward model, in pixel-index coordinates (common.project_points):
  * the top face (z = 2h) projects to a square, larger than the bottom face (z = 0) and
    shifted outward from the optical axis. The cube is convex, so its silhouette S is the
    convex hull of the 8 projected corners; S minus the top face T is the side walls that
    face the optical axis (at most two), which the camera sees because it is above the
    table centre, not above the cube. Two walls are told apart by their shared vertical
    edge, whose image lies on a ray from the principal point;
  * each pixel integrates coverage over its square (the renderer approximates that with
    4 samples), so an edge at signed distance d from a pixel centre covers G(-d), the CDF
    of the pixel square projected on the edge normal;
  * image = table colour (1 - cov_S) + top colour cov_T + wall colours (cov_S - cov_T):
    the table and the top face get a linear colour gradient (the spot light is not
    uniform), each wall one colour. Colours enter linearly and are re-solved by least
    squares at every step, so only (x, y, yaw) is iterated: Gauss-Newton on the RGB
    residual of the pixels within BAND_PX of an edge (no other pixel depends on the pose).
Pixels whose square contains a projected corner are left out: two edges meet there and the
one-edge coverage formula does not hold.

Detection and initialisation are v1's `sat` prior unchanged (mask -> open -> largest
contour, area floor, so the detection rate is v1's): the contour's centroid and
minAreaRect angle start the fit, after two fixed-point steps that invert the model
silhouette's area centroid (removing most of v1's outward bias). The model is exactly
periodic in yaw with period 90 degrees (the corner set maps onto itself), so the fold needs
no special case: a yaw near any of the four equivalent answers converges to it, and the
answer is folded at the end. The first steps use a 3-px "pixel", whose wider profile
reaches edges misplaced by ~2 px (minAreaRect's yaw is off by up to ~4 deg, a torn mask
shifts the centroid), re-choosing the fitted pixels while the pose still travels; then
exact 1-px steps until a step moves no corner more than TOL_PX. These are proper
variable-projection steps (the pose Jacobian is projected off what a colour change could
explain): on an image drawn from the model itself the error falls quadratically, to
machine precision, and on renders one or two exact steps suffice.

What is left is the renderer, not the model: the same poses rendered at 4x and box-filtered
down (64 samples per pixel instead of 4) fit ~8x better (0.004 mm, 0.006 deg median;
`python v3_residuals.py`). With
4 samples an edge's coverage comes in quarters, and only the spread of sub-pixel phases
along an edge averages that out; edges of small-integer slope (yaw near 0, 18.4, 26.6,
33.7, 45 deg mod 90: slopes 0, 1/3, 1/2, 2/3, 1) see few phases and make the tail.

Reads  data/<regime>/val_*.npy
Writes runs/cv_v3_<regime>/metrics.json  pose_metrics + per-image latency (1 thread), params 0
       runs/cv_v3_<regime>/preds_val.npy per-image [x, y, yaw], NaN = not detected

    python baseline_v3.py --regime hard      # ~5 s (2 000 val images)
"""
import argparse
import functools
import math
import os
from pathlib import Path

# Latency is quoted on one thread. The fit's small least-squares solves go through NumPy's
# BLAS, which would otherwise spread them over every core; this only takes effect when
# this script is what imports NumPy (run as a step, or by check_claims), not on import.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from baseline_cv import contour_reading, largest_blob, run_timed, save_classical
from common import (CAM_HEIGHT, CUBE_HALF, IMG, REGIMES, focal_px, fold_yaw,
                    load_split, pixel_to_world, principal_point, px_per_m, run_dir, run_main)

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
MAX_FINE = 4                  # steps, until a step moves no corner more than ...
TOL_PX = 0.05                 # ... this (px)
BAND_PX = 3.0                 # pixels this close to an edge are fitted ...
CORNER_PX = 0.75              # ... unless this close to a projected corner (half-diagonal)
MIN_EDGE_PX = 0.5             # silhouette edges shorter than this have no stable direction
MIN_BAND = 50                 # fewer fitted pixels than this: keep the initial estimate
RIDGE = 1e-6                  # colour solve: keeps a sub-pixel wall's colour defined


class Camera:
    """Per-size constants of the overhead pinhole: the scale (px per m) at the top-face and
    bottom-face heights, the principal point, and the pose-independent parts of the
    corner Jacobian."""

    def __init__(self, size=IMG):
        f = focal_px(size)
        self.size = size
        self.s_top = f / (CAM_HEIGHT - 2 * CUBE_HALF)     # top face is nearer: larger scale
        self.s_bot = f / CAM_HEIGHT
        self.c = principal_point(size)
        self.scale = np.r_[np.full(4, self.s_top), np.full(4, self.s_bot)]
        self.lx, self.ly = np.tile(LOCAL[:, 0], 2), np.tile(LOCAL[:, 1], 2)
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
    pts[:, 0] = cam.c + cam.scale * (x + rx)
    pts[:, 1] = cam.c - cam.scale * (y + ry)
    dpts = cam.dpts.copy()
    dpts[:, 0, 2] = -cam.scale * ry                        # d rx / d yaw = -ry
    dpts[:, 1, 2] = -cam.scale * rx                        # d (-ry) / d yaw = -rx
    return pts, dpts


def visible_walls(x, y, yaw):
    """The side walls the camera sees, in increasing order: those whose plane has the optical
    axis on its outer side, (x, y) . n < -h for the wall's outward normal n. They face the
    axis; a cube over the axis shows none, and never more than two (adjacent) show."""
    co, si = math.cos(yaw), math.sin(yaw)
    out = []
    for k, (nx, ny) in enumerate(WALL_NORMALS):
        if x * (nx * co - ny * si) + y * (nx * si + ny * co) < -CUBE_HALF:
            out.append(k)
    return out


def hull_order(pts):
    """Indices of the convex hull of 2-D points, in order around it."""
    return cv2.convexHull(pts.astype(np.float32), returnPoints=False).ravel()


def edge_lines(a, b, da, db, inside):
    """Lines through a -> b (E, 2), with derivatives da, db (E, 2, 3), oriented so that the
    point `inside` (E, 2) has negative distance. The signed distance of a pixel and its
    three pose derivatives are all affine in the pixel position (u, v): returns their
    coefficients K (E, 4, 3) and the normals' |n_u|, |n_v| (E, 2)."""
    e = b - a
    L = np.hypot(e[:, 0], e[:, 1])
    t = e / L[:, None]
    sgn = np.where((inside[:, 0] - a[:, 0]) * t[:, 1] - (inside[:, 1] - a[:, 1]) * t[:, 0] > 0,
                   -1.0, 1.0)
    n = np.stack([t[:, 1], -t[:, 0]], axis=1) * sgn[:, None]
    de = db - da                                                      # (E, 2, 3)
    dt = (de - t[:, :, None] * (t[:, :, None] * de).sum(1, keepdims=True)) / L[:, None, None]
    dn = np.stack([dt[:, 1], -dt[:, 0]], axis=1) * sgn[:, None, None]
    K = np.empty((len(a), 4, 3))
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
        inside = np.broadcast_to(pts[:4].mean(0), (12, 2))        # inside T, hence inside S
        self.K, self.nabs = edge_lines(pts[EDGE_A], pts[EDGE_B], dpts[EDGE_A], dpts[EDGE_B],
                                       inside)
        self.walls = walls = visible_walls(x, y, yaw)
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


def model_terms(lines, pix_t, pix_size):
    """Coverages (k, N) of S, T [and the split's negative side] on pixels pix_t (3, N) and
    their pose derivatives (N, k, 3). A convex polygon's coverage is decided by its edge
    with the largest signed distance: exact wherever the pixel square meets one edge only."""
    D = lines.distances(pix_t)
    n = pix_t.shape[1]
    parts = [lines.s_cols[np.argmax(D[lines.s_cols, 0], axis=0)], np.argmax(D[0:4, 0], axis=0)]
    if lines.split is not None:
        parts.append(np.full(n, lines.split))
    k = len(parts)
    e = np.concatenate(parts)
    act = D[e, :, np.tile(np.arange(n), k)]                               # (k N, 4)
    G, dens = box_cdf(-act[:, 0], profile_table(lines.nabs, pix_size)[e])
    dG = (-dens[:, None] * act[:, 1:]).reshape(k, n, 3).transpose(1, 0, 2)
    return G.reshape(k, n), dG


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


def gauss_newton_step(rgb, grad, lines, pix_t, pix_size):
    """Solve the colours for the current coverages (linear least squares), then take one
    Gauss-Newton step on (x, y, yaw) for the RGB residual. Returns (step, residual (N, 3))."""
    cov, dcov = model_terms(lines, pix_t, pix_size)
    n = len(rgb)
    cov_w = np.maximum(cov[0] - cov[1], 0.0)                   # the walls: S minus T
    nw = 2 if lines.split is not None else min(len(lines.walls), 1)
    A = np.empty((n, 6 + nw))
    np.multiply(grad, (1.0 - cov[0])[:, None], out=A[:, 0:3])
    np.multiply(grad, cov[1][:, None], out=A[:, 3:6])
    if nw == 2:
        g = cov[2] if lines.split_first else 1.0 - cov[2]     # share of wall w0
        np.multiply(cov_w, g, out=A[:, 6])
        np.subtract(cov_w, A[:, 6], out=A[:, 7])
    elif nw:
        A[:, 6] = cov_w
    AtA = A.T @ A
    AtA.flat[::7 + nw] += RIDGE
    C = np.linalg.solve(AtA, A.T @ rgb)
    r = rgb - A @ C
    c_bg, c_top = grad @ C[0:3], grad @ C[3:6]
    # d image = d cov_S (wall - table) + d cov_T (top - wall) [+ wall area d split (w0 - w1)]
    delta = np.empty((n, 3, dcov.shape[1]))
    if nw == 2:
        dw = C[6] - C[7]
        if not lines.split_first:
            dw = -dw
        c_w = C[6] - np.multiply.outer(1.0 - g, C[6] - C[7])
        dcov[:, 2] *= cov_w[:, None]
        delta[:, :, 2] = dw
    else:
        c_w = C[6] if nw else c_top                            # no wall: S and T coincide
    np.subtract(c_w, c_bg, out=delta[:, :, 0])
    np.subtract(c_top, c_w, out=delta[:, :, 1])
    # variable projection: the colours re-fit after any pose change, so only the part of
    # the pose derivative that no colour change can mimic moves the pose
    J = np.matmul(delta, dcov).reshape(n, 9)              # columns: (channel, pose param)
    J = (J - A @ np.linalg.solve(AtA, A.T @ J)).reshape(3 * n, 3)
    H = J.T @ J
    H.flat[::4] *= 1.0 + 1e-9
    return np.linalg.solve(H, J.T @ r.ravel()), r


class Window:
    """The pixels that can matter for the model at one pose: a box around its projected
    corners, with their colours (N, 3), coordinates (3, N) = (u, v, 1), |p|^2 and the
    columns of the linear colour gradient."""

    def __init__(self, rgb, corners, margin=BAND_PX + 1.0):
        H, W = rgb.shape[:2]
        lo = np.floor(corners.min(0) - margin).astype(int)
        hi = np.ceil(corners.max(0) + margin).astype(int) + 1
        u0, v0 = max(lo[0], 0), max(lo[1], 0)
        u1, v1 = max(min(hi[0], W), u0), max(min(hi[1], H), v0)
        vv, uu = np.mgrid[v0:v1, u0:u1]
        u, v = uu.ravel().astype(np.float64), vv.ravel().astype(np.float64)
        self.pix_t = np.stack([u, v, np.ones_like(u)])
        self.sq = u * u + v * v
        self.rgb = rgb[v0:v1, u0:u1].reshape(-1, 3).astype(np.float64)
        # gradient columns centred and scaled to O(1): a well-conditioned colour solve
        uc, vc = 0.5 * (u0 + u1 - 1), 0.5 * (v0 + v1 - 1)
        self.grad = np.stack([np.ones_like(u), (u - uc) / 16.0, (v - vc) / 16.0], axis=1)

    def select(self, lines):
        """(pixels (3, N), colours (N, 3), gradient columns (N, 3)) of the fitting band."""
        sel = np.flatnonzero(band(lines, self, BAND_PX, CORNER_PX))
        return self.pix_t[:, sel], self.rgb[sel], self.grad[sel]


def init_pose(cam, contour, steps=2):
    """v1's reading (contour centroid, minAreaRect angle), with the outward shift of the
    silhouette centroid undone by inverting the model silhouette's area centroid."""
    u_obs, v_obs, yaw = contour_reading(contour)
    x, y = (float(c) for c in pixel_to_world(u_obs, v_obs, cam.size))
    s = px_per_m(cam.size)
    for _ in range(steps):
        pts, _ = corners_px(cam, x, y, yaw)
        m = cv2.moments(pts[hull_order(pts)].astype(np.float32))
        x += (u_obs - m["m10"] / m["m00"]) / s
        y -= (v_obs - m["m01"] / m["m00"]) / s
    return np.array([x, y, yaw])


def fit_pose(rgb, contour, cam, init=None, max_fine=MAX_FINE, tol_px=TOL_PX):
    """Refine (x, y, yaw) on one image. Returns the pose (yaw not folded) and, for
    diagnostics, the last step's (lines, pixels (3, N), residual (N, 3)) or None. When the
    fit cannot run (too few pixels, a singular system, a non-finite step) the estimate so
    far is returned: v1's answer, debiased, is better than none."""
    pose = init_pose(cam, contour) if init is None else np.array(init, np.float64)
    arm = CUBE_HALF * math.sqrt(2.0) * cam.s_top                   # corner radius (px)
    lines = Lines(cam, pose)
    px = Window(rgb, lines.corners).select(lines)
    last = None
    n_coarse = n_fine = 0
    while n_fine < max_fine:
        coarse = n_coarse < MAX_COARSE
        pix_size = COARSE_PX if coarse else 1.0
        if len(px[1]) < MIN_BAND:
            break
        try:
            step, r = gauss_newton_step(px[1], px[2], lines, px[0], pix_size)
        except np.linalg.LinAlgError:
            break
        if not np.isfinite(step).all():
            break
        last = lines, px[0], r
        # a step longer than the profile leaves the region where the model is linear
        move = max(abs(step[0]) * cam.s_top, abs(step[1]) * cam.s_top, abs(step[2]) * arm)
        if move > pix_size:
            step *= pix_size / move
        pose = pose + step
        if coarse:
            n_coarse = n_coarse + 1 if move > SETTLED_PX else MAX_COARSE
        else:
            n_fine += 1
            if move < tol_px:
                break
        lines = Lines(cam, pose)
        if move > SETTLED_PX:
            # still travelling (the mask, hence the start, was off): the edges may have
            # left the band, so choose the pixels again around the moved model
            px = Window(rgb, lines.corners).select(lines)
    return pose, last


@functools.lru_cache(maxsize=4)
def camera(size=IMG):
    """The Camera for a size, built once."""
    return Camera(size)


def detect_v3(rgb):
    """One uint8 RGB image (H, W, 3) -> (x_m, y_m, yaw_rad folded into [0, pi/2)), or None
    when the `sat` prior finds no blob above the area floor."""
    rgb = np.asarray(rgb)
    contour = largest_blob(rgb, MASK_METHOD)
    if contour is None:
        return None
    pose, _ = fit_pose(rgb, contour, camera(rgb.shape[0]))
    return float(pose[0]), float(pose[1]), float(fold_yaw(pose[2]))


def detect_poses_v3(images, progress=True, desc="v3"):
    """detect_v3 over an image array, timed like v1: (pred (N, 3), per-image seconds (N,))."""
    return run_timed(images, detect_v3, progress, desc)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--regime", required=True, choices=REGIMES)
    ap.add_argument("--data", type=Path, default=None, help="data root (default data/)")
    ap.add_argument("--out", type=Path, default=None, help="run dir (default runs/cv_v3_<regime>)")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    images, labels, meta = load_split(args.regime, "val", args.data)
    pred, secs = detect_poses_v3(images, not args.no_progress)
    save_classical(args.out or run_dir("cv_v3", args.regime), "cv_v3",
                   args.regime, pred, secs, labels, meta, params=0,
                   title=f"v3 {MASK_METHOD}/{args.regime}")


if __name__ == "__main__":
    run_main(main)
