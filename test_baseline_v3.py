"""Tests for baseline_v3: the projection against values worked out on paper, the model's
derivatives against finite differences, pose recovery to machine precision on an image
drawn from the model itself, and to well under a millimetre on images MuJoCo renders.

    pytest -q test_baseline_v3.py        # ~2 s
"""
import math

import numpy as np
import pytest

import baseline_v3 as v3
from common import (IMG, XY_RANGE, cube_corners, fold_yaw, pose_errors, project_points,
                    setup_gl)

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
    cam = v3.camera(IMG)
    for x, y, yaw in [(0.0, 0.0, 0.0), (0.05, -0.07, 0.4), (-0.075, 0.03, 2.9)]:
        mine, _ = v3.corners_px(cam, x, y, yaw)
        ref = project_points(cube_corners(x, y, yaw))
        # same 8 points (the two functions list them in different orders), tops first
        for a, b in ((mine[:4], ref[4:]), (mine[4:], ref[:4])):
            d = np.linalg.norm(a[:, None] - b[None], axis=-1).min(1)
            assert d.max() < 1e-9


def test_model_is_periodic_in_yaw_by_a_quarter_turn():
    cam = v3.camera(IMG)
    a, _ = v3.corners_px(cam, 0.04, 0.02, 0.3)
    b, _ = v3.corners_px(cam, 0.04, 0.02, 0.3 + math.pi / 2)
    np.testing.assert_allclose(np.roll(b[:4], 1, axis=0), a[:4], atol=1e-9)
    np.testing.assert_allclose(np.roll(b[4:], 1, axis=0), a[4:], atol=1e-9)


def test_visible_walls_on_paper():
    # wall 1 faces -x; it shows once the axis is beyond its plane x = cube_x - 0.03
    assert v3.visible_walls(0.05, 0.0, 0.0) == [1]
    assert v3.visible_walls(0.02, 0.0, 0.0) == []           # axis under the cube: no wall
    assert v3.visible_walls(0.05, 0.05, 0.0) == [1, 2]      # faces -x and -y
    assert v3.visible_walls(-0.05, 0.0, 0.0) == [3]
    assert v3.visible_walls(0.0, 0.05, math.pi / 2) == [1]  # turned a quarter: wall 1 faces -y


def test_corner_and_edge_derivatives_match_finite_differences():
    cam = v3.camera(IMG)
    pose = np.array([0.041, -0.033, 0.61])
    eps = np.array([1e-7, 1e-7, 1e-6])
    _, dpts = v3.corners_px(cam, *pose)
    lines = v3.Lines(cam, pose)
    pix = np.stack([np.array([70.3, 81.0, 90.2]), np.array([60.1, 75.5, 88.8]), np.ones(3)])
    D = lines.distances(pix)
    for k in range(3):
        dp = np.zeros(3)
        dp[k] = eps[k]
        hi, lo = v3.corners_px(cam, *(pose + dp))[0], v3.corners_px(cam, *(pose - dp))[0]
        np.testing.assert_allclose(dpts[..., k], (hi - lo) / (2 * eps[k]), rtol=1e-5, atol=1e-5)
        # same active edges at both poses (orientation is discrete)
        Dh = v3.Lines(cam, pose + dp).distances(pix)[:, 0]
        Dl = v3.Lines(cam, pose - dp).distances(pix)[:, 0]
        np.testing.assert_allclose(D[:, 1 + k], (Dh - Dl) / (2 * eps[k]), rtol=1e-5, atol=1e-4)


@pytest.mark.parametrize("angle_deg", [0.0, 20.0, 45.0, 71.0])
def test_pixel_coverage_profile_matches_brute_force(angle_deg):
    """box_cdf against counting points of a finely sampled pixel square."""
    n = np.array([math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))])
    tab = v3.profile_table(np.abs(n)[None], 1.0)
    g = (np.arange(400) + 0.5) / 400 - 0.5
    su, sv = np.meshgrid(g, g)
    for d in (-0.9, -0.5, -0.3, -0.1, 0.0, 0.2, 0.45, 0.8):
        brute = np.mean(n[0] * su + n[1] * sv <= -d)       # inside: signed distance <= 0
        G, _ = v3.box_cdf(np.array([-d]), tab)
        assert abs(G[0] - brute) < 3e-3, (angle_deg, d, G[0], brute)
    # the density is the derivative of the coverage
    z = np.linspace(-0.95, 0.95, 39) + 0.0123        # away from the profile's kinks
    G, dens = v3.box_cdf(z, np.repeat(tab, len(z), axis=0))
    Gh, _ = v3.box_cdf(z + 1e-6, np.repeat(tab, len(z), axis=0))
    np.testing.assert_allclose((Gh - G) / 1e-6, dens, atol=1e-4)


# --- images drawn from the model itself (no renderer) -----------------------------------------
TABLE = np.array([150.0, 148.0, 140.0])
TOP = np.array([210.0, 60.0, 50.0])
WALLS = np.array([[95.0, 25.0, 20.0], [60.0, 15.0, 12.0]])


def model_image(pose, size=IMG):
    """The fit's own forward model on every pixel: linear colour gradients on table and top
    face, one colour per wall, float (not rounded)."""
    cam = v3.camera(size)
    vv, uu = np.mgrid[0:size, 0:size]
    u, v = uu.ravel().astype(float), vv.ravel().astype(float)
    pix_t = np.stack([u, v, np.ones_like(u)])
    lines = v3.Lines(cam, pose)
    cov, _ = v3.model_terms(lines, pix_t, 1.0)
    cov_s, cov_t = cov[0], cov[1]
    cov_w = np.maximum(cov_s - cov_t, 0.0)
    ramp = (0.2 * (u - 64) - 0.1 * (v - 64))[:, None]
    wall = np.broadcast_to(WALLS[0], (len(u), 3))
    if lines.split is not None:
        g = cov[2] if lines.split_first else 1.0 - cov[2]
        wall = g[:, None] * WALLS[0] + (1.0 - g[:, None]) * WALLS[1]
    img = ((1.0 - cov_s)[:, None] * (TABLE + ramp) + cov_t[:, None] * (TOP - 0.5 * ramp)
           + cov_w[:, None] * wall)
    return img.reshape(size, size, 3)


@pytest.mark.parametrize("pose", [(0.052, -0.061, 0.3),     # two walls
                                  (-0.07, 0.004, 1.2),      # one wall
                                  (0.004, 0.01, 0.05)])     # no wall, yaw near the fold
def test_model_drawn_image_recovers_pose_to_machine_precision(pose):
    img = model_image(np.array(pose))
    contour = v3.largest_blob(np.clip(np.round(img), 0, 255).astype(np.uint8), v3.MASK_METHOD)
    assert contour is not None
    # start half a pixel and a degree away, so the fit has to travel
    start = np.array(pose) + np.array([1.2e-3, -0.8e-3, math.radians(1.0)])
    est, _ = v3.fit_pose(img, contour, v3.camera(IMG), init=start, max_fine=6, tol_px=0.0)
    xy, yaw = pose_errors(np.array([[est[0], est[1], fold_yaw(est[2])]]),
                          np.array([[pose[0], pose[1], fold_yaw(pose[2])]]))
    assert xy[0] < 1e-9 and yaw[0] < 1e-9          # mm and degrees: 1e-12 m, 2e-11 rad


def test_model_drawn_uint8_image_through_detect_v3():
    """The same, rounded to uint8 and started from v1's own initial estimate."""
    pose = (0.031, 0.066, 0.9)
    img = np.clip(np.round(model_image(np.array(pose))), 0, 255).astype(np.uint8)
    est = v3.detect_v3(img)
    xy, yaw = pose_errors(np.array([est]), np.array([[pose[0], pose[1], fold_yaw(pose[2])]]))
    assert xy[0] < 0.01 and yaw[0] < 0.02         # 8-bit rounding only


def test_no_blob_gives_none_and_a_nan_row():
    grey = np.full((IMG, IMG, 3), 128, np.uint8)
    assert v3.detect_v3(grey) is None
    cube = np.clip(np.round(model_image(np.array([0.01, 0.02, 0.3]))), 0, 255).astype(np.uint8)
    pred, secs = v3.detect_poses_v3(np.stack([grey, cube]), progress=False)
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
            est = v3.detect_v3(scene.render(x, y, yaw))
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
