"""The geometry of v3's model: the camera's constants (Camera, camera), the cube's projected
corners and their derivatives w.r.t. the pose, the side walls the camera sees, and the
model's edges at a pose (Lines: the silhouette S and the top face T, each edge a signed
distance affine in the pixel position). The scene's constants and the pinhole model fix the
geometry; SIGMA_MAX_PX and SIGMA_GRID (the widest blur the fit may estimate, the blur
search's grid) were set with the rest of the solver on train images (docs/v3.md, "What was
chosen on what"), and a regime's blur bound (V3Settings.blur_max_px) lowers the first.
"""
import functools
import math

import cv2
import numpy as np
from numba import njit

from common import CUBE_HALF, IMG, MIN_AREA_PX, CameraSpec, UserError


# cube-frame corners of a face, counter-clockwise seen from above; wall k joins corner k to
# corner k + 1 and its outward normal is the edge direction turned by -90 degrees
LOCAL = CUBE_HALF * np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
WALL_NORMALS = np.array([[0.0, 1.0], [-1.0, 0.0], [0.0, -1.0], [1.0, 0.0]])
# the 12 cube edges as corner index pairs: top k -> k+1, bottom k -> k+1, vertical k
EDGE_A = np.r_[0:4, 4:8, 0:4]
EDGE_B = np.r_[1, 2, 3, 0, 5, 6, 7, 4, 4:8]
MIN_EDGE_PX = 0.5             # silhouette edges shorter than this have no stable direction
SIGMA_MAX_PX = 3.0            # the blur width is kept in [0, this]: wider is not a camera
SIGMA_GRID = (0.0, 0.6, 1.2, 1.8, 2.4)  # px, the blur search's grid (v3.search, at SEARCH_SIGMA)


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


@functools.lru_cache(maxsize=8)
def camera(size=IMG, edge_m=0.0, spec=None, blur_max_px=None):
    """The Camera for a size (and an assumed edge radius, m; a common.CameraSpec, None =
    the scene's camera; the widest blur the fit may estimate, px, None = SIGMA_MAX_PX),
    built once."""
    return Camera(size, edge_m, spec, blur_max_px)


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
