"""v3's score and the camera file: the cube and the noise scale the score reads, and the
response a --camera file without `response` keeps. Each test fails on the code before its
fix:

  * side_support chose the visible walls for the scene's cube (CUBE_HALF), not the camera
    spec's: with a larger cube a wall that does not show was taken for one that does, and
    the side's outside samples landed on the top face;
  * under a non-linear response side_support read the raw image with the fit's noise scale
    (that of the linearised image); now with the raw image's own (image_noise);
  * a --camera file without `response` replaced the regime's response with "linear"; now
    it keeps the regime's (an explicit one still wins), and differs from no camera's.

    pytest -q tests/test_v3_score_camera.py
"""
from dataclasses import replace

import cv2
import numpy as np

import common
import methods
import v3.detect
import v3.geometry
import v3.score
from v3.settings import V3Settings


def hull_image(cam, pose, top=200, walls=200, table=40, sigma=0.0, colours=None):
    """A synthetic image of the cube at pose as cam sees it: the 8 corners' hull (the walls
    that show) painted `walls`, the top face `top`, the table `table`, plus Gaussian noise."""
    pts, _ = v3.geometry.corners_px(cam, *pose)
    img = np.full((cam.size, cam.size, 3), table, np.float64)
    cv2.fillConvexPoly(img, np.round(pts[v3.geometry.hull_order(pts)]).astype(np.int32), walls)
    cv2.fillConvexPoly(img, np.round(pts[:4]).astype(np.int32), top)
    img += np.random.default_rng(0).normal(0, sigma, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def test_side_support_uses_the_cameras_cube():
    """A cube of half 0.06 m at x = 0.05 m: the -x wall's plane (x - 0.06 cos yaw) has the
    axis inside it, so the wall does not show (it would for the scene's 0.03 m cube). On a
    render of that geometry -- every edge a sharp 200 -> 40 step -- all four sides are
    fully supported; with the wrong walls side 1 was 0.55."""
    spec = replace(common.DEFAULT_CAMERA, cube_half_m=0.06)
    cam = v3.geometry.camera(spec=spec)
    pose = (0.05, 0.0, 0.1)
    assert v3.geometry.visible_walls(*pose, cam.half) == []
    assert v3.geometry.visible_walls(*pose) == [1]
    sup = v3.score.side_support(hull_image(cam, pose), cam, pose)
    assert (sup == 1.0).all(), sup


def noisy_green_cube():
    cam = v3.geometry.camera()
    return hull_image(cam, (0.03, -0.02, 0.4), top=(60, 230, 90), walls=(40, 170, 60),
                      table=110, sigma=20.0)


def test_score_under_srgb_reads_the_raw_images_noise():
    """Under the sRGB response the score's side support is side_support with the raw
    image's noise (image_noise), not the fit's noise scale of the linearised image. The
    image is noisy enough (sigma 20) that the noise floor decides two sides: the two
    readings differ there, so the assertion tells them apart."""
    img = noisy_green_cube()
    cam = v3.geometry.camera()
    i, cands = v3.detect.detect_full(img, V3Settings(response="srgb"))
    fit = cands[i].fit
    raw = v3.score.side_support(img, cam, fit.pose, fit.outline_slack, v3.score.image_noise(img))
    lin = v3.score.side_support(img, cam, fit.pose, fit.outline_slack, fit.scale)
    assert not np.array_equal(raw, lin)
    _, verdict = v3.score.score_v3(img, V3Settings(response="srgb"))
    assert np.array_equal(verdict.support, raw), (verdict.support, raw, lin)


def test_score_under_linear_keeps_the_fits_noise():
    """Under the linear response the fit's noise scale is the raw image's: kept."""
    img = noisy_green_cube()
    cam = v3.geometry.camera()
    i, cands = v3.detect.detect_full(img, V3Settings(response="linear"))
    fit = cands[i].fit
    _, verdict = v3.score.score_v3(img, V3Settings(response="linear"))
    assert np.array_equal(verdict.support,
                          v3.score.side_support(img, cam, fit.pose, fit.outline_slack, fit.scale))


def _scene_camera(**extra):
    d = {"width": 128, "height": 128, "fovy_deg": common.DEFAULT_CAMERA.fovy_deg,
         "camera_height_m": common.CAM_HEIGHT, "cube_half_m": common.CUBE_HALF}
    return common.camera_from_dict({**d, **extra})


def test_camera_without_response_keeps_the_regimes():
    """pbr's response is sRGB: a camera file without `response` keeps it, one saying
    "linear" overrides it; the file without one is still the scene's camera (the networks
    accept it), and its JSON form reads back the same."""
    assert common.get_regime("pbr").response == "srgb"
    bare, linear = _scene_camera(), _scene_camera(response="linear")
    assert bare.response is None
    v3p = methods.predictor("cv-v3")
    assert v3p._loader_kw("pbr", bare)["settings"].response == "srgb"
    assert v3p._loader_kw("pbr", linear)["settings"].response == "linear"
    assert v3p._loader_kw("pbr", _scene_camera(response="srgb"))["settings"].response == "srgb"
    assert bare.differences(common.DEFAULT_CAMERA) == [] == common.DEFAULT_CAMERA.differences(bare)
    assert _scene_camera(response="srgb").differences(common.DEFAULT_CAMERA) == ["response srgb (linear)"]
    methods.predictor("onnx")._loader_kw("pbr", bare)          # no refusal
    assert common.camera_from_dict(bare.as_dict()) == bare
