"""Library entry points refuse input they would otherwise score wrongly without a word.

  * a dataset rendered from another camera (gen_dataset.py --camera records it in meta.json):
    common.load_split checks the camera its caller reads the images through; v3 and the
    hybrid take the set's camera when none is given and refuse a conflicting --camera; a
    method that knows only the scene's camera (v1) refuses the set; no tracked run is written
    from it;
  * common.to_nchw / model.to_input / the ONNX loader: uint8 (B, H, W, 3) only, never cast;
  * v3's entry points (v3.detect, v3.refine, v3.score): one uint8 image of the camera's size;
  * common.pose_metrics: finite truths of the predictions' shape (NaN predictions stay
    legitimate: "not detected").

Every refusal is a common.UserError: one line and exit status 2 through infra.processes.run_main.
The camera set is 6 hard-regime val images rendered once from cameras/low_wide.json.
"""
import json
import math

import numpy as np
import pytest

import common as C
from common import UserError
from conftest import ROOT, fake_split, run_script

LOW_WIDE = ROOT / "cameras" / "low_wide.json"
SCENE = ROOT / "cameras" / "scene.json"


def one_line_exit_2(r):
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, r.stderr[-2000:]
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr[-2000:]
    return lines[0]


# --- a dataset's recorded camera -------------------------------------------------------------
@pytest.fixture(scope="module")
def camera_set(tmp_path_factory):
    d = tmp_path_factory.mktemp("camera_set")
    run_script("gen_dataset.py", "--regime", "hard", "--n", 1, "--n-val", 6, "--data", d,
               "--camera", LOW_WIDE, "--workers", 1, "--no-progress")
    return d


def test_gen_dataset_records_the_camera(camera_set):
    # what the guards below read: the file's camera, as load_camera reads the file
    meta = json.loads((camera_set / "hard" / "meta.json").read_text())
    assert meta["camera"] == C.load_camera(LOW_WIDE).as_dict()
    assert C.recorded_camera(meta) == C.load_camera(LOW_WIDE)


def test_load_split_checks_the_camera_its_caller_reads_through(camera_set, tmp_path):
    low = C.load_camera(LOW_WIDE)
    with pytest.raises(UserError, match="records camera .* scene's camera only"):
        C.load_split("hard", "val", camera_set)                      # a scene-camera caller
    with pytest.raises(UserError, match="fovy_deg 45 \\(52\\)"):
        C.load_split("hard", "val", camera_set, camera=C.load_camera(SCENE))
    assert len(C.load_split("hard", "val", camera_set, camera=low)[0]) == 6
    assert len(C.load_split("hard", "val", camera_set, camera=C.DATASET_CAMERA)[0]) == 6
    # a set with no camera recorded is the scene's: accepted as such, refused as another's
    fake_split(tmp_path, "hard", "val", n=4)
    _, _, meta = C.load_split("hard", "val", tmp_path)
    assert C.recorded_camera(meta) is None
    C.load_split("hard", "val", tmp_path, camera=C.load_camera(SCENE))
    with pytest.raises(UserError, match="records none"):
        C.load_split("hard", "val", tmp_path, camera=low)


def test_no_tracked_run_from_another_cameras_set(camera_set):
    _, _, meta = C.load_split("hard", "val", camera_set, camera=C.DATASET_CAMERA)
    with pytest.raises(UserError, match="another camera.*--out"):
        C.tracked_run_dir("cv_v3", "hard", meta)


@pytest.fixture(scope="module")
def v3_through(camera_set):
    """v3's answers on the camera set through the file's camera and through the scene's,
    in this process (the reference the CLI's run is compared with)."""
    import v3.detect
    from v3.settings import V3Settings
    images, labels, _ = C.load_split("hard", "val", camera_set, camera=C.DATASET_CAMERA)
    low = v3.detect.detect_poses_v3(images, False,
                                    settings=V3Settings(spec=C.load_camera(LOW_WIDE)))[0]
    scene = v3.detect.detect_poses_v3(images, False)[0]
    return C.labels_to_pose(labels), low, scene


def test_baseline_v3_scores_the_set_through_its_own_camera(camera_set, v3_through, tmp_path):
    true, low, scene = v3_through
    # the premise: the scene's camera is wrong here by millimetres, the file's is right
    err_low = C.pose_metrics(low, true)["median_xy_mm"]
    err_scene = C.pose_metrics(scene, true)["median_xy_mm"]
    assert err_low < 0.5 and err_scene > 1.0 and err_scene > 10 * err_low, (err_low, err_scene)
    r = run_script("baseline_v3.py", "--regime", "hard", "--data", camera_set, "--out",
                   tmp_path / "run", "--no-progress", check=False)
    assert r.returncode == 0, r.stderr[-2000:]
    np.testing.assert_array_equal(np.load(tmp_path / "run" / "preds_val.npy"), low)
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert m["camera"] == C.load_camera(LOW_WIDE).as_dict()


def test_baseline_v3_takes_the_same_camera_given_and_refuses_another(camera_set, v3_through,
                                                                     tmp_path):
    _, low, _ = v3_through
    r = run_script("baseline_v3.py", "--regime", "hard", "--data", camera_set, "--out",
                   tmp_path / "same", "--camera", LOW_WIDE, "--no-progress", check=False)
    assert r.returncode == 0, r.stderr[-2000:]
    np.testing.assert_array_equal(np.load(tmp_path / "same" / "preds_val.npy"), low)
    r = run_script("baseline_v3.py", "--regime", "hard", "--data", camera_set, "--out",
                   tmp_path / "other", "--camera", SCENE, "--no-progress", check=False)
    assert "--camera" in one_line_exit_2(r)
    assert not (tmp_path / "other").exists()


def test_hybrid_scores_the_set_through_its_own_camera(camera_set, tmp_path):
    import methods
    from v3.hybrid import Hybrid
    from v3.settings import V3Settings
    images, _, _ = C.load_split("hard", "val", camera_set, camera=C.DATASET_CAMERA)
    model = methods.model_path("hybrid", "field")
    want = Hybrid(model, 1, "", V3Settings(spec=C.load_camera(LOW_WIDE)))(np.asarray(images))
    scene = Hybrid(model, 1, "")(np.asarray(images))
    assert not np.allclose(want, scene, atol=1e-4)          # the camera matters on this set
    r = run_script("hybrid.py", "--regime", "hard", "--data", camera_set, "--out",
                   tmp_path / "run", "--no-progress", check=False)
    assert r.returncode == 0, r.stderr[-2000:]
    np.testing.assert_allclose(np.load(tmp_path / "run" / "preds_val.npy"), want, atol=1e-9)
    r = run_script("hybrid.py", "--regime", "hard", "--data", camera_set, "--out",
                   tmp_path / "other", "--camera", SCENE, "--no-progress", check=False)
    assert "--camera" in one_line_exit_2(r)


def test_a_scene_camera_method_refuses_the_set(camera_set, tmp_path):
    r = run_script("baseline_cv.py", "--regime", "hard", "--method", "sat", "--data",
                   camera_set, "--out", tmp_path / "run", "--no-progress", check=False)
    assert "scene's camera only" in one_line_exit_2(r)
    assert not (tmp_path / "run").exists()


# --- the networks' input ---------------------------------------------------------------------
RNG = np.random.default_rng(0)
U8 = RNG.integers(0, 256, (2, 128, 128, 3), dtype=np.uint8)


@pytest.mark.parametrize("bad", [U8 / 255.0, U8.astype(np.float32), U8.astype(np.int64),
                                 U8[0], U8[..., :1], U8[None]])
def test_to_nchw_refuses_all_but_uint8_batches(bad):
    with pytest.raises(UserError, match="network input"):
        C.to_nchw(bad)
    with pytest.raises(UserError, match="network input"):
        C.to_nchw(bad, "srgb")


def test_to_nchw_takes_uint8_batches_and_views_unchanged():
    np.testing.assert_array_equal(C.to_nchw(U8), U8.transpose(0, 3, 1, 2).astype(np.float32))
    np.testing.assert_array_equal(C.to_nchw(U8[:, ::2]), U8[:, ::2].transpose(0, 3, 1, 2))


def test_torch_input_refuses_floats_in_both_layouts():
    pytest.importorskip("torch")
    from model import to_input
    for cl in (False, True):
        with pytest.raises(UserError, match="dtype float64"):
            to_input(U8 / 255.0, channels_last=cl)


def test_onnx_predictor_refuses_floats_and_other_sizes():
    import methods
    path = methods.model_path("onnx", "hard")
    if not path.exists():
        pytest.skip(f"{path} not made")
    predict = C.load_onnx(path, 1)
    assert predict(U8).shape == (2, 3)
    with pytest.raises(UserError, match="dtype float64"):
        predict(U8 / 255.0)
    with pytest.raises(UserError, match="\\(B, 128, 128, 3\\)"):
        predict(U8[:, :64, :64])


# --- v3's entry points -----------------------------------------------------------------------
def test_v3_refuses_another_size_dtype_or_shape():
    import v3.detect
    import v3.refine
    import v3.score
    from v3.settings import V3Settings
    img = U8[0]
    for bad in (img[:64, :64], img / 255.0, img[..., :2], U8):
        for call in (lambda b: v3.detect.detect_v3(b), lambda b: v3.score.score_v3(b),
                     lambda b: v3.refine.refine(b, (0.0, 0.0, 0.0)),
                     lambda b: v3.score.score_pose(b, (0.0, 0.0, 0.0))):
            with pytest.raises(UserError, match="v3 takes one \\(128, 128, 3\\) uint8"):
                call(bad)
    # the size is the camera's: a camera of another size wants that size
    small = C.CameraSpec(width=64, height=64)
    with pytest.raises(UserError, match="\\(64, 64, 3\\)"):
        v3.detect.detect_v3(img, V3Settings(spec=small))


def test_v3_takes_a_uint8_image_of_the_cameras_size():
    import v3.detect
    # grey: nothing to find, but accepted (a memory-map row and a view pass as they are)
    grey = np.full((128, 128, 3), 128, np.uint8)
    assert v3.detect.detect_v3(grey) is None
    assert v3.detect.detect_v3(np.broadcast_to(grey, (128, 128, 3))) is None


# --- scoring ---------------------------------------------------------------------------------
TRUE = np.array([[0.01, -0.02, 0.3], [0.03, 0.04, 1.0], [-0.05, 0.0, 0.1]])


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_pose_metrics_refuses_non_finite_truths(bad):
    t = TRUE.copy()
    t[1, 0] = bad
    with pytest.raises(UserError, match="1 truth row.*row 1"):
        C.pose_metrics(TRUE, t)


@pytest.mark.parametrize("pred,true", [(TRUE[:2], TRUE), (TRUE[:, :2], TRUE[:, :2]),
                                       (TRUE.ravel(), TRUE.ravel())])
def test_pose_metrics_refuses_shape_mismatches(pred, true):
    with pytest.raises(UserError, match="two \\(N, 3\\) arrays"):
        C.pose_metrics(pred, true)


def test_pose_metrics_keeps_nan_predictions_as_misses():
    pred = TRUE.copy()
    pred[0] = np.nan
    m = C.pose_metrics(pred, TRUE)
    assert (m["n"], m["n_detected"]) == (3, 2)
    assert m["within_5mm"] == pytest.approx(2 / 3) and m["median_xy_mm"] == 0.0


def test_a_refusal_is_one_line_and_exit_2():
    code = ("import numpy as np, common as C; from infra.processes import run_main; "
            "run_main(lambda: C.pose_metrics("
            "np.zeros((1, 3)), np.full((1, 3), np.nan)))")
    assert "truth row" in one_line_exit_2(run_script("-c", code, check=False))
