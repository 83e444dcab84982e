"""Tests for baseline_v3: the projection against values worked out on paper, the model's
derivatives against finite differences, the blurred edge profile against brute-force
integration, pose (and blur width, and shadow) recovery to machine precision on images
drawn from the model itself, robustness to an outlier patch touching the silhouette, the
choice of the cube among blobs, refine()'s verdicts, and well under a millimetre on
images MuJoCo renders. Tolerances are ~1.5x the figures measured when they were written.

    pytest -q test_baseline_v3.py
"""
import math

import cv2
import numpy as np
import pytest

import v3.detect
import v3.fit
import v3.geometry
import v3.profile
import v3.refine
import v3.shadow
from common import (IMG, XY_RANGE, cube_corners, fold_yaw, pose_errors, project_points,
                    setup_gl)
from v1.detect import largest_blob

# on paper: fovy = 45 deg at 128 px gives f = 64 / tan(22.5 deg) = 64 (1 + sqrt 2) px; the
# camera is 0.45 m above the table, the cube's half edge is 0.03 m, so its top face
# (z = 0.06) is 0.39 m from the camera and its bottom face 0.45 m
F_PAPER = 64.0 * (1.0 + math.sqrt(2.0))
C_PAPER = 63.5                    # principal point: between pixels 63 and 64


def test_projection_matches_paper_values():
    pts = np.array([[0.0, 0.0, 0.0],                                  # on the axis
                    [0.03, 0.03, 0.06],                               # top corner, cube at 0
                    [0.03, -0.03, 0.0],                               # bottom corner
                    [0.39 * (math.sqrt(2) - 1), 0.0, 0.06],           # on the frustum's edge
                    [0.0, -0.45 * (math.sqrt(2) - 1), 0.0]])
    expect = np.array([[C_PAPER, C_PAPER],
                       [C_PAPER + F_PAPER / 13, C_PAPER - F_PAPER / 13],   # 0.03 / 0.39 = 1/13
                       [C_PAPER + F_PAPER / 15, C_PAPER + F_PAPER / 15],   # 0.03 / 0.45 = 1/15
                       [127.5, C_PAPER],                                    # the image border
                       [C_PAPER, 127.5]])
    np.testing.assert_allclose(project_points(pts), expect, atol=1e-9)


def test_fast_corners_match_common_projection():
    cam = v3.geometry.camera(IMG)
    for x, y, yaw in [(0.0, 0.0, 0.0), (0.05, -0.07, 0.4), (-0.075, 0.03, 2.9)]:
        mine, _ = v3.geometry.corners_px(cam, x, y, yaw)
        ref = project_points(cube_corners(x, y, yaw))
        # same 8 points (the two functions list them in different orders), tops first
        for a, b in ((mine[:4], ref[4:]), (mine[4:], ref[:4])):
            d = np.linalg.norm(a[:, None] - b[None], axis=-1).min(1)
            assert d.max() < 1e-9


def test_model_is_periodic_in_yaw_by_a_quarter_turn():
    cam = v3.geometry.camera(IMG)
    a, _ = v3.geometry.corners_px(cam, 0.04, 0.02, 0.3)
    b, _ = v3.geometry.corners_px(cam, 0.04, 0.02, 0.3 + math.pi / 2)
    np.testing.assert_allclose(np.roll(b[:4], 1, axis=0), a[:4], atol=1e-9)
    np.testing.assert_allclose(np.roll(b[4:], 1, axis=0), a[4:], atol=1e-9)


def test_visible_walls_on_paper():
    # wall 1 faces -x; it shows once the axis is beyond its plane x = cube_x - 0.03
    assert v3.geometry.visible_walls(0.05, 0.0, 0.0) == [1]
    assert v3.geometry.visible_walls(0.02, 0.0, 0.0) == []           # axis under the cube: no wall
    assert v3.geometry.visible_walls(0.05, 0.05, 0.0) == [1, 2]      # faces -x and -y
    assert v3.geometry.visible_walls(-0.05, 0.0, 0.0) == [3]
    # turned a quarter: wall 1 faces -y
    assert v3.geometry.visible_walls(0.0, 0.05, math.pi / 2) == [1]


def test_corner_and_edge_derivatives_match_finite_differences():
    cam = v3.geometry.camera(IMG)
    pose = np.array([0.041, -0.033, 0.61])
    eps = np.array([1e-7, 1e-7, 1e-6])
    _, dpts = v3.geometry.corners_px(cam, *pose)
    lines = v3.geometry.Lines(cam, pose)
    pix = np.stack([np.array([70.3, 81.0, 90.2]), np.array([60.1, 75.5, 88.8]), np.ones(3)])
    D = lines.distances(pix)
    for k in range(3):
        dp = np.zeros(3)
        dp[k] = eps[k]
        hi, lo = (v3.geometry.corners_px(cam, *(pose + dp))[0],
                  v3.geometry.corners_px(cam, *(pose - dp))[0])
        np.testing.assert_allclose(dpts[..., k], (hi - lo) / (2 * eps[k]), rtol=1e-5, atol=1e-5)
        # same active edges at both poses (orientation is discrete)
        Dh = v3.geometry.Lines(cam, pose + dp).distances(pix)[:, 0]
        Dl = v3.geometry.Lines(cam, pose - dp).distances(pix)[:, 0]
        np.testing.assert_allclose(D[:, 1 + k], (Dh - Dl) / (2 * eps[k]), rtol=1e-5, atol=1e-4)


@pytest.mark.parametrize("angle_deg", [0.0, 20.0, 45.0, 71.0])
def test_pixel_coverage_profile_matches_brute_force(angle_deg):
    """box_cdf against counting points of a finely sampled pixel square."""
    n = np.array([math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))])
    tab = v3.profile.profile_table(np.abs(n)[None], 1.0)
    g = (np.arange(400) + 0.5) / 400 - 0.5
    su, sv = np.meshgrid(g, g)
    for d in (-0.9, -0.5, -0.3, -0.1, 0.0, 0.2, 0.45, 0.8):
        brute = np.mean(n[0] * su + n[1] * sv <= -d)       # inside: signed distance <= 0
        G, _ = v3.profile.box_cdf(np.array([-d]), tab)
        assert abs(G[0] - brute) < 3e-3, (angle_deg, d, G[0], brute)
    # the density is the derivative of the coverage
    z = np.linspace(-0.95, 0.95, 39) + 0.0123        # away from the profile's kinks
    G, dens = v3.profile.box_cdf(z, np.repeat(tab, len(z), axis=0))
    Gh, _ = v3.profile.box_cdf(z + 1e-6, np.repeat(tab, len(z), axis=0))
    np.testing.assert_allclose((Gh - G) / 1e-6, dens, atol=1e-4)


# --- images drawn from the model itself (no renderer) -----------------------------------------
TABLE = np.array([150.0, 148.0, 140.0])
TOP = np.array([210.0, 60.0, 50.0])
WALLS = np.array([[95.0, 25.0, 20.0], [60.0, 15.0, 12.0]])
SHADOW = np.array([90.0, 89.0, 84.0])


def model_image(pose, size=IMG, sigma=0.0, shadow_d=None, table=TABLE, top=TOP, walls=WALLS):
    """The fit's own forward model on every pixel: linear colour gradients on table and top
    face, one colour per wall, blurred by a Gaussian of width sigma (px), optionally with
    the cube's shadow (offset shadow_d, m) in a flat colour; float (not rounded)."""
    cam = v3.geometry.camera(size)
    vv, uu = np.mgrid[0:size, 0:size]
    u, v = uu.ravel().astype(float), vv.ravel().astype(float)
    pix_t = np.stack([u, v, np.ones_like(u)])
    lines = v3.geometry.Lines(cam, pose)
    cov, _ = v3.profile.model_terms(lines, pix_t, 1.0, sigma * sigma)
    cov_s, cov_t = cov[0], cov[1]
    cov_w = np.maximum(cov_s - cov_t, 0.0)
    ramp = (0.2 * (u - 64) - 0.1 * (v - 64))[:, None]
    wall = np.broadcast_to(walls[0], (len(u), 3))
    if lines.split is not None:
        g = cov[2] if lines.split_first else 1.0 - cov[2]
        wall = g[:, None] * walls[0] + (1.0 - g[:, None]) * walls[1]
    bg = table + ramp
    if shadow_d is not None:
        csh = v3.shadow.Shadow(cam, pose, shadow_d).coverage(pix_t, 1.0, sigma * sigma, False)[0]
        bg = bg * (1.0 - csh[:, None]) + csh[:, None] * SHADOW
    img = ((1.0 - cov_s)[:, None] * bg + cov_t[:, None] * (top - 0.5 * ramp)
           + cov_w[:, None] * wall)
    return img.reshape(size, size, 3)


def uint8(img):
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def errors(est, pose):
    """(xy mm, folded yaw deg) of one estimate (x, y, yaw) against a pose."""
    xy, yaw = pose_errors(np.array([[est[0], est[1], fold_yaw(est[2])]]),
                          np.array([[pose[0], pose[1], fold_yaw(pose[2])]]))
    return xy[0], yaw[0]


@pytest.mark.parametrize("pose", [(0.052, -0.061, 0.3),     # two walls
                                  (-0.07, 0.004, 1.2),      # one wall
                                  (0.004, 0.01, 0.05)])     # no wall, yaw near the fold
def test_model_drawn_image_recovers_pose_to_machine_precision(pose):
    img = model_image(np.array(pose))
    contour = largest_blob(np.clip(np.round(img), 0, 255).astype(np.uint8), v3.detect.MASK_METHOD)
    assert contour is not None
    # start half a pixel and a degree away, so the fit has to travel
    start = np.array(pose) + np.array([1.2e-3, -0.8e-3, math.radians(1.0)])
    est, _ = v3.fit.fit_pose(img, contour, v3.geometry.camera(IMG), init=start, max_fine=6,
                             tol_px=0.0)
    xy, yaw = pose_errors(np.array([[est[0], est[1], fold_yaw(est[2])]]),
                          np.array([[pose[0], pose[1], fold_yaw(pose[2])]]))
    assert xy[0] < 1e-9 and yaw[0] < 1e-9          # mm and degrees: 1e-12 m, 2e-11 rad


def test_model_drawn_uint8_image_through_detect_v3():
    """The same, rounded to uint8 and started from v1's own initial estimate."""
    pose = (0.031, 0.066, 0.9)
    img = np.clip(np.round(model_image(np.array(pose))), 0, 255).astype(np.uint8)
    est = v3.detect.detect_v3(img)
    xy, yaw = pose_errors(np.array([est]), np.array([[pose[0], pose[1], fold_yaw(pose[2])]]))
    assert xy[0] < 0.01 and yaw[0] < 0.02         # 8-bit rounding only


def test_no_blob_gives_none_and_a_nan_row():
    grey = np.full((IMG, IMG, 3), 128, np.uint8)
    assert v3.detect.detect_v3(grey) is None
    cube = np.clip(np.round(model_image(np.array([0.01, 0.02, 0.3]))), 0, 255).astype(np.uint8)
    pred, secs = v3.detect.detect_poses_v3(np.stack([grey, cube]), progress=False)
    assert pred.shape == (2, 3) and secs.shape == (2,)
    assert np.isnan(pred[0]).all() and np.isfinite(pred[1]).all()


# --- rendered by MuJoCo ------------------------------------------------------------------------
def test_rendered_poses_recovered_well_under_a_millimetre():
    setup_gl()
    from gen_dataset import Scene, sample_appearance
    rng = np.random.default_rng(123)
    poses = [(0.0, 0.0, 0.0), (0.003, -0.002, math.radians(89.9)),
             (XY_RANGE, -XY_RANGE, 0.7), (-0.06, 0.02, 2.0), (0.02, 0.07, 4.0),
             (-0.045, -0.05, 5.5)]
    scene = Scene()
    try:
        errs = []
        for i, (x, y, yaw) in enumerate(poses):
            scene.set_appearance(*sample_appearance(rng, "easy" if i % 2 else "hard"))
            est = v3.detect.detect_v3(scene.render(x, y, yaw))
            assert est is not None
            errs.append(pose_errors(np.array([est]), np.array([[x, y, yaw]])))
    finally:
        scene.close()
    xy = np.array([e[0][0] for e in errs])
    yaw = np.array([e[1][0] for e in errs])
    # the second pose is the worst case: at yaw = 0 mod 90 deg every edge is axis-aligned,
    # so every pixel along an edge sees the same sub-pixel phase and the renderer's 4
    # samples place the edge only to within 1/4 px (+-0.125 px = +-0.34 mm)
    assert xy.max() < 0.4 and yaw.max() < 0.3, (xy, yaw)   # mm, degrees
    assert np.median(xy) < 0.1


# --- the blurred edge profile ------------------------------------------------------------------
def test_normal_cdf_table_matches_math_erfc():
    t = np.linspace(-10.0, 10.0, 20001)
    ref = np.array([0.5 * math.erfc(-x / math.sqrt(2.0)) for x in t])
    # measured 3.3e-13 (claims.py: docs/v3.md)
    assert np.abs(v3.profile.norm_cdf(t) - ref).max() < 5e-13


def test_blurred_profile_matches_brute_force_integration():
    """blur_cdf against E[Phi((z - n.s) / sigma)] over a 200 x 200 grid of points s of the
    pixel square, with math.erf: the square convolved with a Gaussian, integrated directly."""
    erf = np.vectorize(math.erf)
    g = (np.arange(200) + 0.5) / 200 - 0.5
    su, sv = np.meshgrid(g, g)
    z = np.array([-1.7, -0.9, -0.4, 0.0, 0.25, 0.6, 1.3, 2.2])
    worst = 0.0
    for ang in (3.0, 20.0, 45.0, 71.0):
        n = np.array([math.cos(math.radians(ang)), math.sin(math.radians(ang))])
        tab = np.repeat(v3.profile.profile_table(np.abs(n)[None], 1.0), len(z), axis=0)
        proj = (n[0] * su + n[1] * sv).ravel()
        for sig in (0.3, 0.8, 1.6):
            brute = [np.mean(0.5 * (1.0 + erf((zz - proj) / (sig * math.sqrt(2.0))))) for zz in z]
            G, _, _ = v3.profile.blur_cdf(z, tab, sig * sig)
            worst = max(worst, np.abs(G - brute).max())
    assert worst < 2e-6                    # measured 1.4e-6 (the grid's midpoint rule)


def test_blurred_profile_derivatives_and_heat_equation():
    """dG/dz and dG/dtau against central differences, and the heat equation dG/dtau = G''/2
    against a second difference in z; tau -> 0 joins the unblurred box profile."""
    z = np.linspace(-2.0, 2.0, 41) + 0.0123
    for ang in (3.0, 20.0, 45.0, 71.0):
        n = np.array([math.cos(math.radians(ang)), math.sin(math.radians(ang))])
        tab = np.repeat(v3.profile.profile_table(np.abs(n)[None], 1.0), len(z), axis=0)
        for tau in (0.09, 0.64, 2.56):
            G, dens, dtau = v3.profile.blur_cdf(z, tab, tau)
            h = 1e-5
            fd = (v3.profile.blur_cdf(z + h, tab, tau)[0]
                  - v3.profile.blur_cdf(z - h, tab, tau)[0]) / (2 * h)
            assert np.abs(fd - dens).max() < 2e-8                          # measured 1.0e-8
            fd = (v3.profile.blur_cdf(z, tab, tau + 1e-6)[0]
                  - v3.profile.blur_cdf(z, tab, tau - 1e-6)[0]) / 2e-6
            assert np.abs(fd - dtau).max() < 4e-8                          # measured 2.3e-8
            h = 1e-3
            g2 = (v3.profile.blur_cdf(z + h, tab, tau)[0] - 2 * G
                  + v3.profile.blur_cdf(z - h, tab, tau)[0]) / h ** 2
            assert np.abs(0.5 * g2 - dtau).max() < 1.1e-5                  # measured 7.3e-6
    n = np.array([math.cos(0.3), math.sin(0.3)])
    tab = np.repeat(v3.profile.profile_table(np.abs(n)[None], 1.0), len(z), axis=0)
    G0, _ = v3.profile.box_cdf(z, tab)
    for tau in (1e-4, 1e-6):
        # the gap closes linearly in tau (dG/dtau is bounded): 1.77 tau here
        assert np.abs(v3.profile.blur_cdf(z, tab, tau)[0] - G0).max() < 2.7 * tau


# --- blur, shadow and outliers on model-drawn images ------------------------------------------
@pytest.mark.parametrize("pose,sigma", [((0.052, -0.061, 0.3), 0.7),      # two walls
                                        ((-0.07, 0.004, 1.2), 1.3),       # one wall
                                        ((0.004, 0.01, 0.05), 0.45)])     # no wall
def test_model_drawn_blurred_image_recovers_pose_and_blur(pose, sigma):
    """An image drawn from the model WITH a Gaussian blur: the fit, started half a pixel and
    a degree off and with no hint of the blur, finds the pose and the blur width back."""
    img = model_image(np.array(pose), sigma=sigma)
    start = np.array(pose) + np.array([1.2e-3, -0.8e-3, math.radians(1.0)])
    f = v3.fit.fit_model(img, v3.geometry.camera(IMG), start, max_fine=12, tol_px=0.0)
    xy, yaw = errors(f.pose, pose)
    assert xy < 1e-9 and yaw < 1e-9                 # mm, deg; measured <= 7.3e-11
    assert abs(f.sigma_px - sigma) < 1e-10          # px; measured <= 5.7e-12
    assert f.shadow is None                         # none drawn, none fitted


def test_model_drawn_blurred_uint8_image_through_detect():
    """The same rounded to uint8 and found from the mask: 8-bit rounding is all that is left."""
    pose = (0.031, 0.066, 0.9)
    i, cands = v3.detect.detect_full(uint8(model_image(np.array(pose), sigma=0.8)))
    f = cands[i].fit
    xy, yaw = errors(f.pose, pose)
    assert xy < 2.6e-4 and yaw < 0.011             # measured 1.7e-4 mm, 0.0069 deg
    assert abs(f.sigma_px - 0.8) < 1.5e-4           # measured 1.0e-4 px


@pytest.mark.parametrize("pose,d,sigma", [((0.05, 0.04, 1.0), (0.016, 0.0), 0.0),
                                          ((0.004, 0.01, 0.05), (0.0, 0.015), 0.6)])
def test_model_drawn_shadow_is_found_and_fitted(pose, d, sigma):
    """An image drawn with the cube's shadow: the shadow search finds it and the fit
    recovers the pose and the shadow's offset to machine precision; the shadow-free
    model, on the same image, is pulled off by tens of micrometres."""
    img = model_image(np.array(pose), sigma=sigma, shadow_d=d)
    start = np.array(pose) + np.array([1.2e-3, -0.8e-3, math.radians(1.0)])
    f = v3.fit.fit_model(img, v3.geometry.camera(IMG), start, max_fine=20, tol_px=0.0)
    assert f.shadow is not None
    xy, yaw = errors(f.pose, pose)
    assert xy < 1e-9 and yaw < 1e-9                 # measured <= 1.8e-12 mm, 1.1e-11 deg
    assert np.abs(f.shadow.d - d).max() < 1e-12     # m; measured <= 2.3e-13
    plain = v3.fit.fit_model(img, v3.geometry.camera(IMG), start, max_fine=20, tol_px=0.0,
                             shadows=False)
    assert errors(plain.pose, pose)[0] > 0.016      # mm; measured 0.025 and 0.089


@pytest.mark.parametrize("pose", [(0.052, -0.061, 0.3), (-0.07, 0.004, 1.2),
                                  (0.004, 0.01, 0.05), (0.031, 0.066, 0.9)])
def test_robust_fit_ignores_an_outlier_patch_touching_the_silhouette(pose):
    """A 7 x 7 px patch of another colour just outside the middle of a silhouette edge (a
    neighbour touching the cube): the IRLS fit stays within ~30 um while plain least
    squares is pulled off by 0.15-0.35 mm."""
    pose = np.array(pose)
    img = model_image(pose, sigma=0.5)
    pts, _ = v3.geometry.corners_px(v3.geometry.camera(IMG), *pose)
    hull = pts[v3.geometry.hull_order(pts)]
    mid, centre = 0.5 * (hull[0] + hull[1]), hull.mean(0)
    u, v = np.round(mid + 3.5 * (mid - centre) / np.linalg.norm(mid - centre)).astype(int)
    img[v - 3:v + 4, u - 3:u + 4] = (20.0, 200.0, 240.0)
    start = pose + np.array([1.2e-3, -0.8e-3, math.radians(1.0)])
    robust = v3.fit.fit_model(img, v3.geometry.camera(IMG), start, tau=0.25, fit_blur=False)
    plain = v3.fit.fit_model(img, v3.geometry.camera(IMG), start, tau=0.25, fit_blur=False,
                             robust=False)
    assert errors(robust.pose, pose)[0] < 0.05      # mm; measured 0.008-0.034
    assert errors(plain.pose, pose)[0] > 0.1        # mm; measured 0.155-0.347


# --- which blob is the cube ----------------------------------------------------------------------
@pytest.mark.parametrize("draw", [
    lambda img: cv2.circle(img, (100, 30), 16, (40, 90, 230), -1, lineType=cv2.LINE_AA),
    lambda img: cv2.rectangle(img, (85, 15), (120, 40), (230, 200, 30), -1)])
def test_blob_choice_prefers_the_cube_over_a_larger_distractor(draw):
    """A saturated disc (a 838 px^2 blob) or rectangle (875 px^2), larger than the cube's
    blob: v1's largest-blob rule takes it, v3's model check keeps the cube."""
    pose = (0.031, -0.02, 0.4)
    img = uint8(model_image(np.array(pose), sigma=0.3))
    cube_area = cv2.contourArea(largest_blob(img, v3.detect.MASK_METHOD))
    draw(img)
    biggest = largest_blob(img, v3.detect.MASK_METHOD)
    assert cv2.contourArea(biggest) > cube_area     # the distractor is the largest blob
    xy, yaw = errors(v3.detect.detect_v3(img), pose)
    assert xy < 6e-4 and yaw < 1.3e-4               # measured 4.1e-4 mm, 8.5e-5 deg


def test_pale_cube_on_a_clipped_white_table_is_found_by_chroma():
    """A pastel cube on an overexposed table (both clipped at 255): saturation below v1's
    threshold everywhere, so the `sat` mask finds nothing; the chroma mask does."""
    pose = (-0.02, 0.035, 0.6)
    img = uint8(model_image(np.array(pose), sigma=0.4, table=np.full(3, 262.0),
                            top=np.array([262.0, 178.0, 222.0]),
                            walls=np.array([[250.0, 160.0, 200.0], [235.0, 150.0, 190.0]])))
    assert largest_blob(img, v3.detect.MASK_METHOD) is None
    xy, yaw = errors(v3.detect.detect_v3(img), pose)
    assert xy < 0.18 and yaw < 0.0095               # measured 0.119 mm (clipping), 0.0063 deg


def test_cube_joined_to_a_neighbour_is_fitted_from_its_body():
    """A saturated ellipse touching the cube's image makes one blob whose centroid is ~13 mm
    off; the start on the blob's thickest part recovers the cube."""
    pose = np.array((0.01, -0.015, 0.35))
    img = uint8(model_image(pose, sigma=0.5))
    pts, _ = v3.geometry.corners_px(v3.geometry.camera(IMG), *pose)
    hull = pts[v3.geometry.hull_order(pts)]
    far = hull[np.argmax(hull[:, 0])]
    c = far + (far - hull.mean(0)) / np.linalg.norm(far - hull.mean(0)) * 6.0
    cv2.ellipse(img, (int(c[0]), int(c[1])), (12, 4), 30, 0, 360, (230, 40, 200), -1,
                lineType=cv2.LINE_AA)
    blobs = v3.detect.candidate_blobs(img)
    assert len(blobs) == 1                          # one joined blob
    centroid = v3.fit.init_pose(v3.geometry.camera(IMG), blobs[0])
    assert errors(centroid, pose)[0] > 8.0          # mm; measured 12.8
    xy, yaw = errors(v3.detect.detect_v3(img), pose)
    assert xy < 0.057 and yaw < 0.09                # measured 0.038 mm, 0.059 deg


# --- refine(), the hybrid's entry point ----------------------------------------------------------
def test_refine_from_an_offset_start_and_its_verdicts():
    pose = np.array((0.031, 0.066, 0.9))
    img = uint8(model_image(pose, sigma=0.6))
    # 2.5 mm and 3 deg off, another of the four equivalent yaws: converges, trusted
    est, info = v3.refine.refine(img, pose + np.array([0.002, -0.0015, math.radians(93.0)]))
    xy, yaw = errors(est, pose)
    assert xy < 0.0045 and yaw < 0.008              # measured 0.0029 mm, 0.0052 deg
    assert info.converged and not info.diverged
    assert 0.0 <= est[2] < math.pi / 2              # folded
    assert abs(info.moved_mm - 2.5) < 0.01 and info.iou > 0.9
    assert info.miss < v3.detect.ACCEPT_MISS
    assert abs(info.sigma_px - 0.6) < 0.003         # measured 0.0025 px off
    # started on empty table far from the cube: flagged, whatever it answers
    _, info = v3.refine.refine(img, np.array([-0.06, -0.06, 0.2]))
    assert info.diverged
    # a blank image: nothing to fit, flagged
    _, info = v3.refine.refine(np.full((IMG, IMG, 3), 128, np.uint8), np.zeros(3))
    assert info.diverged


def disc_image(pose, area_fraction):
    """A saturated disc of area_fraction times the cube's silhouette area at pose, centred
    where the silhouette is, on a grey table: drawn at 8x, then averaged down."""
    cam = v3.geometry.camera(IMG)
    pts, _ = v3.geometry.corners_px(cam, *pose)
    area = cv2.contourArea(pts[v3.geometry.hull_order(pts)].astype(np.float32))
    img = np.full((IMG * 8, IMG * 8, 3), 128, np.uint8)
    cv2.circle(img, tuple(int(round(8 * c + 3.5)) for c in pts.mean(0)),
               int(round(8 * math.sqrt(area_fraction * area / math.pi))), (200, 40, 40), -1)
    return cv2.resize(img, (IMG, IMG), interpolation=cv2.INTER_AREA)


def test_refine_refuses_a_disc_the_overlap_test_would_accept():
    """A disc of 0.8 times the cube's silhouette area, the fit started on it: the masks
    overlap a fitted square well (IoU 0.79 measured, above MIN_IOU), but the square's
    corners lie off the disc's outline (shape check 0.43 measured)."""
    _, info = v3.refine.refine(disc_image(np.array((0.02, -0.03, 0.3)), 0.8), (0.02, -0.03, 0.3))
    assert info.iou >= v3.refine.MIN_IOU                   # the overlap test alone would accept it
    assert info.miss >= v3.detect.ACCEPT_MISS and info.diverged


def test_refine_accepts_a_disc_of_the_cubes_full_area():
    """The verification's known limit, pinned so that a change to it shows: on a disc of
    the cube's full silhouette area the fit widens its blur (sigma 1.25 px measured) until
    the square's rounded corners come within the shape check's blur slack of the disc's
    outline (miss 0.010 measured), and the overlap passes too (IoU 0.83): refine trusts a
    fit on such a disc (docs/v3.md, "What limits it")."""
    _, info = v3.refine.refine(disc_image(np.array((0.02, -0.03, 0.3)), 1.0), (0.02, -0.03, 0.3))
    assert info.iou >= v3.refine.MIN_IOU and info.miss < v3.detect.ACCEPT_MISS
    assert not info.diverged
    assert info.sigma_px > 0.8                      # px: the blur is what rounds the corners


def test_step_limiters():
    """fit_model's step limiters: a pose step moving a corner further than the profile is
    wide is scaled down to that (tau's part with it); tau moves by at most TAU_STEP and
    stays in [0, SIGMA_MAX_PX^2]; the shadow offset moves by at most SHADOW_STEP and stays
    within SHADOW_MAX."""
    cam = v3.geometry.camera(IMG)
    delta = np.array([0.01, 0.0, 0.0, 0.2])                 # 10 mm: ~4 px at the top face
    step, move = v3.fit.limit_pose_step(delta, cam, 1.0)
    assert move == pytest.approx(0.01 * cam.s_top)
    np.testing.assert_allclose(step, delta / move)
    step, move = v3.fit.limit_pose_step(delta * 1e-3, cam, 1.0)  # under a pixel: unchanged
    np.testing.assert_array_equal(step, delta * 1e-3)
    assert v3.fit.limit_blur_step(0.25, 5.0) == (0.75, pytest.approx(math.sqrt(0.75) - 0.5))
    assert v3.fit.limit_blur_step(0.1, -0.3)[0] == 0.0
    assert v3.fit.limit_blur_step(8.9, 0.4)[0] == v3.geometry.SIGMA_MAX_PX ** 2
    d = v3.fit.limit_shadow_step(np.array([0.02, 0.0]), np.array([0.0, 0.03]))
    np.testing.assert_allclose(d, [0.02, v3.fit.SHADOW_STEP])
    d = v3.fit.limit_shadow_step(np.array([0.079, 0.0]), np.array([0.003, 0.0]))
    np.testing.assert_allclose(d, [v3.fit.SHADOW_MAX, 0.0])


def test_settings_are_built_once_from_the_regime_and_the_camera():
    """V3Settings.for_regime: a regime's response, edge radius and blur bound, the camera
    given; the MuJoCo regimes' are the defaults (what detect_v3(img) runs with). Frozen."""
    import dataclasses
    import regimes
    from common import DEFAULT_CAMERA
    from v3.settings import V3Settings
    for name in ("easy", "hard", "field"):
        assert V3Settings.for_regime(name) == V3Settings()
    pbr = regimes.get("pbr")
    s = V3Settings.for_regime(pbr, camera=DEFAULT_CAMERA)
    assert s == V3Settings.for_regime("pbr", DEFAULT_CAMERA)
    assert (s.response, s.edge_m, s.spec, s.blur_max_px, s.robust, s.fit_blur) == \
        (pbr.response, pbr.edge_radius_m, DEFAULT_CAMERA, pbr.blur_max_px, True, True)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.response = "linear"
