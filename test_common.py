"""Tier-1 tests: conventions in common.py against values worked out on paper, and one render.

No dataset and no weights needed. The paper values are written out as numbers, not
recomputed with the functions under test:
  focal length at 128 px: f = 64 / tan(22.5 deg) = 64 / 0.414214 = 154.510 px
  scale on the cube-centre plane (depth 0.45 - 0.03 = 0.42 m): 154.510 / 0.42 = 367.88 px/m
  optical axis in pixel-index coordinates: (128 - 1) / 2 = 63.5
"""
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

import common as C
import responses


# --- scene.xml and common.py agree ------------------------------------------------------------
def test_scene_constants_match_xml():
    root = ET.parse(C.SCENE_XML).getroot()
    cam = root.find(".//camera[@name='top']")
    assert [float(v) for v in cam.get("pos").split()] == [0.0, 0.0, C.CAM_HEIGHT]
    assert float(cam.get("fovy")) == C.FOVY_DEG
    assert [float(v) for v in cam.get("xyaxes").split()] == [1, 0, 0, 0, 1, 0]
    cube = root.find(".//geom[@name='cube']")
    assert cube.get("type") == "box"
    assert [float(v) for v in cube.get("size").split()] == [C.CUBE_HALF] * 3
    assert root.find(".//body[@name='cube']/freejoint") is not None
    table = root.find(".//geom[@name='table']")
    assert [float(v) for v in table.get("size").split()[:2]] == [C.TABLE_HALF] * 2
    assert root.find(".//quality").get("shadowsize") == "0"
    g = root.find(".//global")
    assert int(g.get("offwidth")) >= C.IMG and int(g.get("offheight")) >= C.IMG
    assert [float(v) for v in root.find(".//light[@name='l0']").get("pos").split()] == \
        list(C.EASY_LIGHT_POS)


# --- yaw fold -----------------------------------------------------------------------------------
def test_quarter_turn_gives_same_target():
    for deg in (0.0, 7.0, 33.3, 89.9, 200.0):
        a = C.yaw_to_target(math.radians(deg))
        b = C.yaw_to_target(math.radians(deg + 90.0))
        np.testing.assert_allclose(a, b, atol=1e-12)


def test_target_values_on_paper():
    # 22.5 deg * 4 = 90 deg: (sin, cos) = (1, 0); 45 deg * 4 = 180 deg: (0, -1)
    np.testing.assert_allclose(C.yaw_to_target(math.radians(22.5)), [1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(C.yaw_to_target(math.radians(45.0)), [0.0, -1.0], atol=1e-12)


def test_inverse_folds_into_quarter_turn():
    for deg, folded in ((10.0, 10.0), (100.0, 10.0), (-1.0, 89.0), (269.0, 89.0), (90.0, 0.0)):
        s, c = C.yaw_to_target(math.radians(deg))
        assert math.degrees(C.target_to_yaw(s, c)) == pytest.approx(folded, abs=1e-9)
    assert 0.0 <= C.fold_yaw(-1e-18) < math.pi / 2      # rounding must not return the period


def test_folded_distance():
    d = lambda a, b: math.degrees(C.yaw_distance(math.radians(a), math.radians(b)))
    assert d(89, 1) == pytest.approx(2.0)
    assert d(1, 89) == pytest.approx(2.0)
    assert d(0, 45) == pytest.approx(45.0)              # the largest possible folded error
    assert d(10, 190) == pytest.approx(0.0, abs=1e-9)
    assert d(30, 50) == pytest.approx(20.0)


# --- projection ---------------------------------------------------------------------------------
def test_scale_and_axis_on_paper():
    assert C.focal_px(128) == pytest.approx(154.510, abs=1e-3)
    assert C.px_per_m(128) == pytest.approx(367.88, abs=0.01)
    assert C.principal_point(128) == 63.5
    u, v = C.world_to_pixel(0.0, 0.0)
    assert (u, v) == (63.5, 63.5)


def test_directions_and_one_metre():
    u, v = C.world_to_pixel(0.01, 0.0)                  # +x -> right
    assert u == pytest.approx(63.5 + 3.6788, abs=1e-3) and v == 63.5
    u, v = C.world_to_pixel(0.0, 0.01)                  # +y -> up, i.e. smaller v
    assert u == 63.5 and v == pytest.approx(63.5 - 3.6788, abs=1e-3)
    x, y = C.pixel_to_world(63.5 + 367.88, 63.5)        # 367.88 px <-> 1 m
    assert x == pytest.approx(1.0, abs=1e-4) and y == 0.0


def test_round_trip():
    rng = np.random.default_rng(0)
    xy = rng.uniform(-C.XY_RANGE, C.XY_RANGE, (100, 2))
    back = np.stack(C.pixel_to_world(*C.world_to_pixel(xy[:, 0], xy[:, 1])), axis=1)
    np.testing.assert_allclose(back, xy, atol=1e-12)


def test_project_points_on_paper():
    # top corner (0.03, 0.03, 0.06): depth 0.39, offset 154.510 * 0.03 / 0.39 = 11.885 px
    uv = C.project_points([0.03, 0.03, 0.06])
    np.testing.assert_allclose(uv, [63.5 + 11.885, 63.5 - 11.885], atol=1e-3)
    # bottom corner (0.03, -0.03, 0): depth 0.45, offset 154.510 * 0.03 / 0.45 = 10.301 px
    np.testing.assert_allclose(C.project_points([0.03, -0.03, 0.0]),
                               [63.5 + 10.301, 63.5 + 10.301], atol=1e-3)
    # a point at the cube-centre height projects exactly like world_to_pixel
    np.testing.assert_allclose(C.project_points([0.05, -0.02, C.CUBE_HALF]),
                               C.world_to_pixel(0.05, -0.02), atol=1e-12)


def test_cube_corners():
    c = C.cube_corners(0.01, 0.02, math.radians(90))
    assert c.shape == (8, 3)
    assert sorted(set(np.round(c[:, 2], 12))) == [0.0, 0.06]
    np.testing.assert_allclose(c.mean(axis=0), [0.01, 0.02, 0.03], atol=1e-12)
    # a quarter turn maps the set of corners onto itself
    np.testing.assert_allclose(np.sort(c, axis=0), np.sort(C.cube_corners(0.01, 0.02, 0), axis=0),
                               atol=1e-12)


def test_cube_corner_at_30_deg_on_paper():
    # the quarter-turn check above holds for either rotation sign; this one does not. The
    # local corner (+h, +h), h = 0.03, turned counter-clockwise by 30 deg:
    #   x = 0.01 + h (cos 30 - sin 30) = 0.01 + 0.03 * (0.866025 - 0.5) = 0.020981
    #   y = 0.02 + h (sin 30 + cos 30) = 0.02 + 0.03 * 1.366025        = 0.060981
    # (a clockwise turn would put that corner at (0.050981, 0.030981), and no corner of the
    # clockwise set at the point above, since -30 and 30 deg differ modulo 90)
    c = C.cube_corners(0.01, 0.02, math.radians(30))
    for z in (0.0, 0.06):
        d = np.abs(c - [0.020981, 0.060981, z]).max(axis=1)
        assert d.min() < 1e-6, (z, c)


# --- the metric ---------------------------------------------------------------------------------
def test_metric_known_errors_and_nan_rows():
    n = 100
    true = np.zeros((n + 25, 3))
    true[:, 0] = 0.05                                   # on the +x axis, so x is radial
    true[:, 2] = math.radians(89.0)
    pred = true.copy()
    pred[:n, 0] += np.arange(1, n + 1) / 1000.0         # x errors 1, 2, ..., 100 mm
    pred[:n, 2] = math.radians(1.0)                     # 2 deg off through the fold
    pred[n:] = np.nan                                   # 25 failed detections
    m = C.pose_metrics(pred, true)
    assert m["n"] == 125 and m["n_detected"] == 100
    assert m["detect_rate"] == pytest.approx(0.8)
    assert m["within_5mm"] == pytest.approx(5 / 125)    # errors 1..5 mm, of ALL 125 images
    assert m["median_xy_mm"] == pytest.approx(50.5)      # mean of the 50th and 51st values
    assert m["p95_xy_mm"] == pytest.approx(95.05)        # linear: rank 0.95 * 99 = 94.05
    assert m["mean_xy_mm"] == pytest.approx(50.5)
    assert m["median_yaw_deg"] == pytest.approx(2.0)
    assert m["p95_yaw_deg"] == pytest.approx(2.0)
    assert m["radial_bias_mm"] == pytest.approx(50.5)    # every error points straight outward


def test_metric_radial_bias_sign():
    ang = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    true = np.c_[0.05 * np.cos(ang), 0.05 * np.sin(ang), np.zeros(8)]
    outward = np.c_[0.051 * np.cos(ang), 0.051 * np.sin(ang), np.zeros(8)]
    assert C.pose_metrics(outward, true)["radial_bias_mm"] == pytest.approx(1.0)
    assert C.pose_metrics(true * 0.98, true)["radial_bias_mm"] == pytest.approx(-1.0)


def tangent_pairs(r, e, d=0.0):
    """Truths at radius r (m) on 8 bearings, each answered twice: shifted d outward and
    e to either side along the tangent."""
    ang = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    t_hat, tang = np.c_[np.cos(ang), np.sin(ang)], np.c_[-np.sin(ang), np.cos(ang)]
    true = np.repeat(np.c_[r * t_hat, np.zeros(8)], 2, axis=0)
    side = np.tile([1.0, -1.0], 8)[:, None]
    pred = true.copy()
    pred[:, :2] += d * np.repeat(t_hat, 2, axis=0) + side * e * np.repeat(tang, 2, axis=0)
    return pred, true


def test_metric_radial_bias_ignores_sideways_error():
    # on paper: (p - t) . t_hat is 0 for an error along the tangent, whatever its size; the
    # old |p| - |t| would read sqrt(5^2 + 2^2) - 5 = +0.385 mm of "outward bias" here
    pred, true = tangent_pairs(0.005, 0.002)
    assert C.pose_metrics(pred, true)["radial_bias_mm"] == pytest.approx(0.0, abs=1e-12)
    # a pure outward shift of d = 0.7 mm reads d, with or without the sideways error
    for e in (0.0, 0.002):
        pred, true = tangent_pairs(0.005, e, d=0.0007)
        assert C.pose_metrics(pred, true)["radial_bias_mm"] == pytest.approx(0.7, abs=1e-9)


def test_metric_radial_bias_unbiased_under_isotropic_noise():
    # Gaussian noise of 2 mm per axis around truths 5 mm from the axis: the projection has
    # mean 0 and standard error 2 / sqrt(20 000) = 0.014 mm, so 0.05 mm is ~3.5 standard
    # errors; |p| - |t| averages +0.43 mm on these draws (a Rice-distribution mean), so the
    # old definition fails by 8x the bound
    rng = np.random.default_rng(1)
    n = 20000
    ang = rng.uniform(0, 2 * np.pi, n)
    true = np.c_[0.005 * np.cos(ang), 0.005 * np.sin(ang), np.zeros(n)]
    pred = true + np.c_[rng.normal(0, 0.002, (n, 2)), np.zeros(n)]
    assert abs(C.pose_metrics(pred, true)["radial_bias_mm"]) < 0.05


def test_metric_radial_bias_skips_truth_on_the_axis():
    true = np.array([[0.0, 0.0, 0.0], [0.02, 0.0, 0.0]])
    pred = np.array([[0.001, 0.0, 0.0], [0.0205, 0.0, 0.0]])   # the axis row has no outward
    assert C.pose_metrics(pred, true)["radial_bias_mm"] == pytest.approx(0.5)


def test_within_5mm_counts_wrong_objects_and_misses():
    # 10 images: 6 answered 1-4.9 mm off, 2 answered about a distractor 80 mm away (detected,
    # and a confident answer, but the wrong object), 2 not detected at all
    true = np.zeros((10, 3))
    true[:, 0] = 0.03
    pred = true.copy()
    pred[:6, 1] = [0.001, 0.002, 0.003, 0.004, 0.0045, 0.0049]
    pred[6:8, :2] = [[-0.05, 0.0], [0.03, 0.08]]
    pred[8:] = np.nan
    m = C.pose_metrics(pred, true)
    assert m["detect_rate"] == pytest.approx(0.8)
    assert m["within_5mm"] == pytest.approx(0.6)        # 6 / 10: misses and wrong objects
    pred[0, 1] = 0.0051                                  # just outside the radius
    assert C.pose_metrics(pred, true)["within_5mm"] == pytest.approx(0.5)
    assert C.HIT_MM == 5.0


def test_metric_all_failed():
    m = C.pose_metrics(np.full((4, 3), np.nan), np.zeros((4, 3)))
    assert m["detect_rate"] == 0.0 and math.isnan(m["median_xy_mm"])
    assert m["within_5mm"] == 0.0                        # a fraction of all images, not NaN
    assert set(C.SCORING_KEYS) == set(m)


def test_summary_line_shows_within_5mm():
    true = np.zeros((4, 3))
    true[:, 0] = 0.03
    pred = true.copy()
    pred[3] = np.nan
    line = C.summary_line("x", C.pose_metrics(pred, true))
    assert "detect 75.0 % (3/4), within 5 mm 75.00 %" in line


def test_outputs_to_pose():
    out = np.array([[1.0, -0.5, *C.yaw_to_target(math.radians(30))]])
    np.testing.assert_allclose(C.outputs_to_pose(out),
                               [[C.XY_RANGE, -0.5 * C.XY_RANGE, math.radians(30)]], atol=1e-12)


# --- loader errors --------------------------------------------------------------------------------
def test_missing_data_names_the_command(tmp_path):
    with pytest.raises(C.UserError, match="python gen_dataset.py --regime hard"):
        C.load_split("hard", "val", tmp_path)
    with pytest.raises(C.UserError, match="unknown regime"):
        C.load_split("medium", "val", tmp_path)


def test_meta_disagreeing_with_arrays(tmp_path):
    import json
    d = tmp_path / "easy"
    d.mkdir()
    np.save(d / "val_images.npy", np.zeros((3, C.IMG, C.IMG, 3), np.uint8))
    np.save(d / "val_labels.npy", np.zeros((3, 5)))
    meta = {"image_size": C.IMG, "n_train": 1, "n_val": 4, "label_columns": C.LABEL_COLUMNS}
    (d / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(C.UserError, match=r"shape \(3, 128, 128, 3\).*meta.json says \(4, "):
        C.load_split("easy", "val", tmp_path)
    (d / "meta.json").write_text("{not json")
    with pytest.raises(C.UserError, match="corrupt"):
        C.load_split("easy", "val", tmp_path)


# --- one render, end to end -----------------------------------------------------------------------
@pytest.fixture(scope="module")
def scene():
    from gen_dataset import Scene
    s = Scene()
    yield s
    s.close()


def test_render_centre_is_the_optical_axis(scene):
    # a cube at the origin is symmetric about the axis: its mask centroid must sit on the
    # principal point; a half-pixel convention error would show here as 0.5 px
    from v1.detect import detect
    u, v, _ = detect(scene.render(0.0, 0.0, 0.3), "sat")
    assert abs(u - 63.5) < 0.02 and abs(v - 63.5) < 0.02


def silhouette_centroid(x, y, yaw):
    """Area centroid (px) of the cube's exact silhouette, worked out without the renderer or
    the detector: the convex hull of the 8 projected corners, shoelace formula."""
    import cv2
    uv = C.project_points(C.cube_corners(x, y, yaw)).astype(np.float32)
    h = cv2.convexHull(uv)[:, 0, :].astype(np.float64)
    u, v = h[:, 0], h[:, 1]
    un, vn = np.roll(u, -1), np.roll(v, -1)
    cross = u * vn - un * v
    area = cross.sum() / 2
    return ((u + un) * cross).sum() / (6 * area), ((v + vn) * cross).sum() / (6 * area)


# the v1 yaw bound: 1.5x the tracked v1 p95 yaw on hard val (runs/cv_sat_hard, 0.26 deg)
V1_YAW_TOL_DEG = 0.4


def test_render_detector_lands_on_the_silhouette(scene):
    from v1.detect import detect
    poses = [(0.05, 0.0, 0.1), (0.0, 0.05, 0.5), (-0.06, -0.04, 1.0), (0.07, -0.07, 2.0),
             (-0.03, 0.065, 4.0)]
    for x, y, yaw in poses:
        u, v, est_yaw = detect(scene.render(x, y, yaw), "sat")
        su, sv = silhouette_centroid(x, y, yaw)
        # v1 measures the silhouette, not the footprint: its centroid sits 1.2-1.6 px
        # outward of the projected label here, but within 0.13-0.34 px of the silhouette's
        # own centroid (the mask threshold trims the darker walls); 0.5 px is ~1.5x that,
        # and a half-pixel principal-point error (0.71 px) or a swapped axis fails it
        assert math.hypot(u - su, v - sv) < 0.5, (x, y, u, v, su, sv)
        assert math.degrees(C.yaw_distance(est_yaw, yaw)) < V1_YAW_TOL_DEG, (yaw, est_yaw)


@pytest.mark.parametrize("x, y, yaw_deg", [(0.04, 0.03, 1.5), (-0.05, 0.02, 88.8),
                                           (0.02, -0.06, 3.0), (0.0, 0.0, 0.7),
                                           (0.06, 0.05, 46.0)])
def test_render_near_axis_yaw_is_not_snapped(scene, x, y, yaw_deg):
    # minAreaRect of a staircase contour snaps a cube turned a degree or so off an axis or
    # off the diagonal to exactly 0 or 45 deg (all five of these renders; 160 of 2 000 hard
    # val images read exactly 0); v1's edge-orientation yaw must read the turn
    from v1.detect import detect
    est = detect(scene.render(x, y, math.radians(yaw_deg)), "sat")[2]
    err = math.degrees(C.yaw_distance(est, math.radians(yaw_deg)))
    assert err < V1_YAW_TOL_DEG, (yaw_deg, math.degrees(est))


def test_generation_is_deterministic(tmp_path):
    from gen_dataset import generate
    a, _ = generate("hard", 6, 3, seed=5, data_dir=tmp_path / "a", progress=False)
    b, _ = generate("hard", 6, 3, seed=5, data_dir=tmp_path / "b", progress=False)
    c, _ = generate("hard", 6, 3, seed=6, data_dir=tmp_path / "c", progress=False)
    for f in ("train_images.npy", "val_images.npy", "train_labels.npy"):
        assert (a / f).read_bytes() == (b / f).read_bytes()
    assert (a / "train_labels.npy").read_bytes() != (c / "train_labels.npy").read_bytes()
    tr, va = np.load(a / "train_labels.npy"), np.load(a / "val_labels.npy")
    assert not np.isin(tr[:, 0], va[:, 0]).any()          # separate seed streams
    assert np.abs(tr[:, :2]).max() <= C.XY_RANGE
    np.testing.assert_allclose(tr[:, 2:4], C.yaw_to_target(tr[:, 4]), atol=1e-12)


# --- the camera's tone response (responses.py: srgb_to_linear, linear_to_srgb, RESPONSES) ---
def test_srgb_curve_on_paper():
    # IEC 61966-2-1: decode e <= 0.04045 -> e / 12.92, else ((e + 0.055) / 1.055) ** 2.4
    dec = responses.srgb_to_linear
    assert dec(0.0) == 0.0 and dec(1.0) == pytest.approx(1.0, abs=1e-15)
    assert dec(0.04045) == pytest.approx(0.04045 / 12.92, rel=1e-12)       # 0.0031308..., linear piece
    assert dec(0.02) == pytest.approx(0.02 / 12.92, rel=1e-12)
    assert dec(0.5) == pytest.approx(0.21404114, abs=1e-8)                 # (0.555 / 1.055) ** 2.4
    assert dec(np.uint8(128)) == pytest.approx(0.21586050, abs=1e-8)       # 128 / 255 = 0.50196
    assert dec(np.uint8(255)) == pytest.approx(1.0, abs=1e-15) and dec(np.uint8(0)) == 0.0
    # encode x <= 0.0031308 -> 12.92 x, else 1.055 x ** (1 / 2.4) - 0.055
    enc = responses.linear_to_srgb
    assert enc(0.001) == pytest.approx(0.01292, rel=1e-12)
    assert enc(0.18) == pytest.approx(0.46135612, abs=1e-8)                # 18 % grey -> 117.6 / 255
    assert enc(1.0) == pytest.approx(1.0, abs=1e-15)
    # the two pieces meet at the threshold (continuous to ~1e-7: the standard's rounding)
    t = 0.04045 / 12.92
    assert abs(enc(t - 1e-12) - enc(t + 1e-12)) < 1e-6
    x = np.linspace(0, 1, 1001)
    assert np.allclose(dec(enc(x)), x, atol=1e-12) and np.all(np.diff(enc(x)) > 0)
    u8 = np.arange(256, dtype=np.uint8)
    assert np.array_equal(np.rint(255 * enc(dec(u8))).astype(np.uint8), u8)


def test_responses_by_name():
    assert set(responses.RESPONSES) == {"linear", "srgb"}
    u8 = np.array([0, 10, 128, 255], np.uint8)
    assert np.allclose(responses.RESPONSES["linear"].decode(u8), u8 / 255.0)
    assert np.allclose(responses.RESPONSES["linear"].encode(0.25), 0.25)
    assert np.allclose(responses.RESPONSES["srgb"].decode(u8), responses.srgb_to_linear(u8))
    assert np.allclose(responses.RESPONSES["srgb"].encode(0.18), responses.linear_to_srgb(0.18))
