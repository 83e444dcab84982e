"""Tests of the camera description: common.CameraSpec and load_camera,
the projections that take it, v3's use of it on MuJoCo renders from another camera,
gen_dataset's --camera, predict.py --camera (networks refuse), and the docs/predict.md block
analyses/camera_check.py writes (drift against out/camera.json).

    pytest -q tests/test_camera.py
"""
import json
import math

import numpy as np
import pytest

import common
from common import (CUBE_HALF, DEFAULT_CAMERA, IMG, MIN_AREA_PX, CameraSpec, UserError,
                    camera_from_dict, load_camera)
from conftest import ROOT, run_script
from infra.doc_blocks import marked_block

OTHER = {"width": 128, "height": 128, "fovy_deg": 52.0, "camera_height_m": 0.38,
         "cube_half_m": 0.03, "response": "linear"}
LOW_WIDE = ROOT / "cameras" / "low_wide.json"


# --- the description and its loader ----------------------------------------------------------
def test_default_camera_is_the_scene_and_its_file():
    """The default spec is scene.xml's `top` (test_common parses scene.xml against the
    constants) and cameras/scene.json says the same; the focal length on paper."""
    assert load_camera(ROOT / "cameras" / "scene.json") == DEFAULT_CAMERA
    assert DEFAULT_CAMERA.fy == DEFAULT_CAMERA.fx == pytest.approx(64 / math.tan(math.radians(22.5)))
    assert (DEFAULT_CAMERA.cx, DEFAULT_CAMERA.cy) == (63.5, 63.5)
    assert DEFAULT_CAMERA.silhouette_scale == 1.0
    assert json.loads(LOW_WIDE.read_text()) == OTHER


def test_projections_default_bit_identical_and_other_on_paper():
    x, y = np.array([0.0, 0.05, -0.071]), np.array([0.0, -0.03, 0.062])
    for fn in (common.world_to_pixel, common.pixel_to_world):
        a, b = fn(x, y), fn(x, y, DEFAULT_CAMERA)
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    cam = camera_from_dict(OTHER)
    s = (64 / math.tan(math.radians(26.0))) / (0.38 - 0.03)        # px per m, on paper
    u, v = common.world_to_pixel(x, y, cam)
    assert np.allclose(u, 63.5 + s * x, atol=1e-9) and np.allclose(v, 63.5 - s * y, atol=1e-9)
    back = common.pixel_to_world(u, v, cam)
    assert np.allclose(back[0], x) and np.allclose(back[1], y)
    # a corner 6 cm up is seen at depth 0.32 m
    p = common.project_points([[0.03, 0.03, 0.06]], cam)[0]
    f = 64 / math.tan(math.radians(26.0))
    assert p == pytest.approx([63.5 + f * 0.03 / 0.32, 63.5 - f * 0.03 / 0.32])
    # intrinsics given as fx, fy, cx, cy: the same camera
    alt = camera_from_dict({k: v for k, v in OTHER.items() if k != "fovy_deg"}
                           | {"fx": cam.fx, "fy": cam.fy, "cx": 63.5, "cy": 63.5})
    assert alt.differences(cam) == []
    assert common.world_to_pixel(0.05, 0.02, alt) == pytest.approx(common.world_to_pixel(0.05, 0.02, cam))


@pytest.mark.parametrize("change, words", [
    ({"fovy_deg": "wide"}, ["fovy_deg", "finite number"]),
    ({"fovy_deg": 180}, ["fovy_deg", "< 180"]),
    ({"camera_height_m": 0.05}, ["camera_height_m", "> 0.06"]),
    ({"cube_half_m": -0.03}, ["cube_half_m", "> 0"]),
    ({"width": 640}, ["width", "128 x 128"]),
    ({"height": 128.0}, ["height", "positive integer"]),
    ({"response": "log"}, ["response", "linear, srgb"]),
    ({"focal": 3}, ["unknown field", "focal"]),
    ({"fx": 130.0}, ["fovy_deg or fx", "not both"]),
    ({"camera_height_m": None}, ["camera_height_m", "finite number"]),
])
def test_load_camera_names_what_is_wrong(tmp_path, change, words):
    f = tmp_path / "cam.json"
    f.write_text(json.dumps({**OTHER, **change}))
    with pytest.raises(UserError) as e:
        load_camera(f)
    msg = str(e.value)
    assert "\n" not in msg and str(f) in msg
    for w in words:
        assert w in msg, (w, msg)


def test_load_camera_missing_fields_and_bad_files(tmp_path):
    f = tmp_path / "cam.json"
    f.write_text(json.dumps({"width": 128, "height": 128, "fx": 130.0}))
    with pytest.raises(UserError, match=r"missing field\(s\) camera_height_m, cube_half_m, fy, cx, cy"):
        load_camera(f)
    f.write_text("{not json")
    with pytest.raises(UserError, match="not valid JSON"):
        load_camera(f)
    with pytest.raises(UserError, match="cannot read"):
        load_camera(tmp_path / "absent.json")


def test_differences_name_the_fields():
    cam = camera_from_dict(OTHER)
    assert cam.differences(DEFAULT_CAMERA) == ["camera_height_m 0.38 (0.45)", "fovy_deg 52 (45)"]
    assert DEFAULT_CAMERA.differences(CameraSpec()) == []


# --- v3 on renders from another camera ---------------------------------------------------------
POSES = [(0.05, -0.03, 0.7), (-0.06, 0.04, 1.3), (0.02, 0.065, 2.0), (-0.07, -0.07, 2.9),
         (0.07, 0.055, 4.0), (0.04, 0.06, 5.1), (-0.065, 0.0, 0.2), (0.0, -0.07, 3.3)]


@pytest.fixture(scope="module")
def other_renders():
    """The easy regime's fixed appearance rendered by MuJoCo from OTHER (height and FOV
    changed on `top` at load, gen_dataset.Scene)."""
    from gen_dataset import Scene, sample_appearance
    scene = Scene(IMG, None, camera_from_dict(OTHER))
    try:
        scene.set_appearance(*sample_appearance(None, "easy"))
        return np.stack([scene.render(*p).copy() for p in POSES])
    finally:
        scene.close()


def test_v3_fits_another_camera_with_its_file_and_is_biased_without(other_renders):
    """With the right spec v3 is as accurate as on the scene camera's clean renders (hard
    val: 0.13 mm p95; measured here: at most 0.064 mm); with the scene's camera
    (the constants v3 used before --camera) every cube is read too far out: its error is
    more than ten times larger, points away from the axis, and exceeds what the bottom
    face's scale ratio alone gives on paper (f_other / 0.38 m against f_scene / 0.45 m:
    +0.57 % of the radius)."""
    import v3.detect
    from v3.settings import V3Settings
    cam = camera_from_dict(OTHER)
    true = np.array(POSES)
    r = np.hypot(*true[:, :2].T)
    got = {}
    for spec, name in ((cam, "right"), (None, "scene")):
        pred = np.array([v3.detect.detect_v3(im, V3Settings(spec=spec)) for im in other_renders])
        err = np.hypot(*(pred[:, :2] - true[:, :2]).T) * 1000
        radial = ((pred[:, :2] - true[:, :2]) * (true[:, :2] / r[:, None])).sum(1) * 1000
        got[name] = err, radial
    assert got["right"][0].max() < 0.1, got["right"][0]        # measured: 0.064 mm
    err, radial = got["scene"]
    bottom = (cam.fy / 0.38) / (DEFAULT_CAMERA.fy / 0.45) - 1
    assert (err > 10 * got["right"][0].max()).all(), err
    assert (radial > 0.8 * err).all() and (radial / 1000 > bottom * r).all(), (radial, err)


def test_area_floor_scales_with_the_silhouette():
    import v3.geometry
    cam = camera_from_dict({**OTHER, "cube_half_m": 0.02, "camera_height_m": 0.5})
    # cube-centre-plane scale squared times the cube's area, against the scene's
    ratio = ((cam.fy / 0.48) / (DEFAULT_CAMERA.fy / 0.42)) ** 2 * (0.02 / CUBE_HALF) ** 2
    assert v3.geometry.camera(IMG, 0.0, cam).min_area == pytest.approx(MIN_AREA_PX * ratio)
    assert v3.geometry.camera(IMG).min_area == MIN_AREA_PX
    with pytest.raises(UserError, match="square pixels"):
        v3.geometry.Camera(IMG, 0.0, camera_from_dict({k: v for k, v in OTHER.items()
                                                       if k != "fovy_deg"}
                                                      | {"fx": 130.0, "fy": 131.0, "cx": 63.5,
                                                         "cy": 63.5}))


# --- gen_dataset --camera -----------------------------------------------------------------------
def test_gen_dataset_renders_from_the_file_and_records_it(tmp_path, other_renders):
    res = run_script("gen_dataset.py", "--regime", "easy", "--n", 1, "--n-val", 2, "--data", tmp_path,
                     "--camera", LOW_WIDE, "--no-progress")
    meta = json.loads((tmp_path / "easy" / "meta.json").read_text())
    assert meta["camera"] == OTHER and "wrote" in res.stdout
    assert meta["px_per_m"] == pytest.approx((64 / math.tan(math.radians(26))) / 0.35)
    # the same draws without the file differ: the file reached the renderer
    run_script("gen_dataset.py", "--regime", "easy", "--n", 1, "--n-val", 2, "--data", tmp_path / "s",
               "--no-progress")
    a, b = (np.load(d / "easy" / "val_images.npy") for d in (tmp_path, tmp_path / "s"))
    assert not np.array_equal(a, b)
    bad = run_script("gen_dataset.py", "--regime", "easy", "--camera", LOW_WIDE, check=False)
    assert bad.returncode == 2 and "give --data" in bad.stderr


# --- predict.py --camera ------------------------------------------------------------------------
def test_predict_network_refuses_another_camera(tmp_path, other_renders):
    np.save(tmp_path / "x.npy", other_renders[:2])
    for method in ("onnx", "cv-sat"):
        res = run_script("predict.py", tmp_path / "x.npy", "--method", method, "--camera", LOW_WIDE,
                         "--no-progress", check=False)
        lines = res.stderr.strip().splitlines()
        assert res.returncode == 2 and len(lines) == 1 and res.stdout == "", res.stderr
        assert "camera_height_m 0.38 (0.45)" in lines[0] and "fovy_deg 52 (45)" in lines[0]
    # the scene's own camera as a file is no change for a network
    ok = run_script("predict.py", tmp_path / "x.npy", "--method", "onnx", "--camera",
                    ROOT / "cameras" / "scene.json", "--no-progress")
    assert len(ok.stdout.splitlines()) == 2


def test_predict_cv_v3_uses_the_file(tmp_path, other_renders):
    np.save(tmp_path / "x.npy", other_renders)
    res = run_script("predict.py", tmp_path / "x.npy", "--method", "cv-v3", "--camera", LOW_WIDE,
                     "--no-progress")
    recs = [json.loads(s) for s in res.stdout.splitlines()]
    err = [math.hypot(r["x_m"] - x, r["y_m"] - y) * 1000 for r, (x, y, _) in zip(recs, POSES)]
    assert max(err) < 0.1, err
    assert "--camera FILE" in run_script("predict.py", "--help").stdout


# --- the generated block --------------------------------------------------------------------
def test_doc_camera_block_matches_json():
    from analyses import camera_check
    res = json.loads((ROOT / "out" / "camera.json").read_text())
    assert camera_check.DOC == ROOT / "docs" / "predict.md"
    text = camera_check.DOC.read_text()
    assert marked_block(text, camera_check.BEGIN, camera_check.END) == \
        camera_check.block(res).strip("\n"), "docs/predict.md camera block drifted: python analyses/camera_check.py --readme"
    # the +-1 % rows are the right file with one field scaled, worked out here
    rows, c = res["rows"], res["camera"]
    assert rows["height_plus1"]["camera"]["camera_height_m"] == pytest.approx(c["camera_height_m"] * 1.01)
    assert rows["fov_minus1"]["camera"]["fovy_deg"] == pytest.approx(c["fovy_deg"] * 0.99)
    assert rows["right"]["camera"] == c == OTHER and rows["scene"]["camera"] is None
    assert res["seed"] == camera_check.SEED and res["n"] == 600
    # the column of what predict.py returns: the default --min-score, counts that add up,
    # never more than the unscored column (a dropped answer is a miss), and the verdict
    import image_inputs
    import methods
    for key, name in (("right", "cv-v3"), ("hybrid_right", "hybrid")):
        s = rows[key]["scored"]
        assert s["min_score"] == image_inputs.default_min_score(name, methods.model_path(name, "field"))
        assert s["detected_within_5mm"] == pytest.approx(s["detected_within_5mm_count"] / res["n"], abs=1e-12)
        assert s["detected_within_5mm_count"] <= round(rows[key]["within_5mm"] * res["n"])
        assert s["detected"] == res["n"] - len(s["undetected"])
        assert all(sc < s["min_score"] for sc in s["undetected_scores"])
    assert res["meets_targets"]["detected_within_5mm"] == (
        rows["right"]["scored"]["detected_within_5mm"] >= camera_check.TARGETS["within_5mm"])


def test_camera_dropped_answers_rescore_below_the_threshold():
    """The answers the camera block says predict.py drops: v3's scored loader, given the
    right file, re-scores those images under the default --min-score, and the first images
    it keeps score at or above it (the column is not an artefact of the bookkeeping)."""
    from analyses import camera_check
    import methods
    res = json.loads((ROOT / "out" / "camera.json").read_text())
    s = res["rows"]["right"]["scored"]
    try:
        images, _, _ = common.load_split("field", "val", camera_check.DATA,
                                         camera=load_camera(LOW_WIDE))
    except UserError as e:
        pytest.skip(str(e))
    kept = [i for i in range(res["n"]) if i not in s["undetected"]][:4]
    idx = s["undetected"][:4] + kept
    pred = methods.predictor("cv-v3").load_scored(methods.model_path("cv-v3", "field"), 1, "field",
                                                  load_camera(LOW_WIDE))
    _, score = pred(np.asarray(images[idx]))
    m = len(s["undetected"][:4])
    assert np.allclose(score[:m], s["undetected_scores"][:m], atol=1e-4)
    assert (score[:m] < s["min_score"]).all() and (score[m:] >= s["min_score"]).all()


def test_hybrid_start_keeps_the_pixel_the_network_named():
    """The hybrid's choice under another camera: the network's answer (trained on the scene's
    camera) is the pixel it names there, carried back to the table through the file's camera;
    the scene's camera leaves it untouched. On paper: x' = x * s_scene / s_other."""
    from types import SimpleNamespace
    import v3.hybrid
    from v3.settings import V3Settings
    cam = camera_from_dict(OTHER)
    starts = np.array([[0.05, -0.03, 0.7], [-0.06, 0.04, 1.3]])
    out = v3.hybrid.Hybrid.to_camera(SimpleNamespace(settings=V3Settings(spec=cam)), starts)
    ratio = DEFAULT_CAMERA.px_per_m / cam.px_per_m
    assert np.allclose(out[:, :2], starts[:, :2] * ratio) and np.array_equal(out[:, 2], starts[:, 2])
    for spec in (None, DEFAULT_CAMERA):
        assert v3.hybrid.Hybrid.to_camera(SimpleNamespace(settings=V3Settings(spec=spec)),
                                          starts) is starts
