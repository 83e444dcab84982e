"""v3's fit of one image from one start (fit_model): coarse steps, the blur and shadow
searches, exact steps, each step limited (docs/v3.md, "The fit"), and the Fit it returns;
and the start a blob gives (init_pose, fit_pose). Its tuning constants were chosen on train
images (hard, easy and field train and corruptions of them; docs/v3.md, "What was chosen on
what").
"""
import math
from dataclasses import dataclass

import cv2
import numpy as np

from common import pixel_to_world, px_per_m
from v1.detect import contour_reading
from v3.band import MIN_BAND, YCC_INV, Window, make_window
from v3.gauss_newton import Step, gauss_newton_step
from v3.geometry import SIGMA_MAX_PX, Lines, corners_px, hull_order
from v3.search import blur_search, shadow_search
from v3.shadow import Shadow


COARSE_PX = 3.0               # side (px) of the pixel square in the coarse profile ...
MAX_COARSE = 4                # ... repeated while a step moves a corner more than ...
SETTLED_PX = 0.5              # ... this (px), re-choosing the pixels; then exact 1-px
MAX_FINE = 6                  # steps, until a step moves no corner more than ...
TOL_PX = 0.05                 # ... this (px) and the blur width by less than ...
TOL_SIGMA_PX = 0.05           # ... this (px)
TAU_STEP = 0.5                # px^2, the largest change of tau in one step
SHADOW_STEP = 0.003           # m, the largest change of the shadow's offset in one step
SHADOW_MAX = 0.08             # m, the longest offset (a light 0.9 m up, 0.5 m off)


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
    the step count, how it ended), and the face model every step fits (FACE_MODELS)."""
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
    face_model: str = "flat"


def choose_pixels(rgb, s, sigma):
    """Choose the fitted pixels again around the model at s.lines, for blur width sigma."""
    s.win = make_window(rgb, s.lines, sigma)
    s.sel = s.win.band(s.lines, sigma)
    s.sig_sel = sigma
    s.w_prev = None


def take_step(s, pix_size, fit_tau, robust, shadow):
    """One Gauss-Newton step (gauss_newton_step, with s.face_model) on the current pixels,
    recorded in s.
    False, with s.failed set, when it cannot be taken: too few band pixels, a singular
    system, or a non-finite step (s.st is then that step: the result reports its scale)."""
    if len(s.sel) < MIN_BAND:
        s.failed = True
        return False
    try:
        s.st = gauss_newton_step(s.win, s.sel, s.lines, pix_size, s.tau, fit_tau, robust,
                                 shadow, s.w_prev, s.face_model)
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
              tol_px=TOL_PX, shadows=True, face_model="flat"):
    """Fit (x, y, yaw) -- and the blur variance tau (px^2) when fit_blur -- to one image from
    the pose `start`: coarse steps, a blur and a shadow search (unless tau gives the
    start), exact steps (docs/v3.md, "The fit"). Without fit_blur the blur stays at tau
    (default 0, the unblurred model). face_model: each face's colour field in the
    Gauss-Newton steps (v3.faces.FACE_MODELS; V3Settings.face_model). Returns a
    Fit."""
    pose = np.array(start, np.float64)
    search = fit_blur and tau is None
    s = FitState(pose, 0.0 if tau is None else float(tau), Lines(cam, pose),
                 face_model=face_model)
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
