"""Smoke tests: every step runs end to end at a tiny size, as a subprocess, like a user runs it.

One small dataset (hard regime, 256 + 64 images) is generated once into a temporary folder
and every later step reads it through --data, so these tests never touch data/ or runs/.
They check behaviour, not timings: outputs exist and agree with their inputs, training
lowers the loss, the export reproduces PyTorch, and bad input fails with one line and exit 2.
"""
import json

import numpy as np
import pytest

from conftest import run_script as run


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    d = tmp_path_factory.mktemp("data")
    run("gen_dataset.py", "--regime", "hard", "--n", 256, "--n-val", 64, "--data", d)
    return d


def test_gen_dataset_writes_meta_and_arrays(data):
    meta = json.loads((data / "hard" / "meta.json").read_text())
    assert meta["n_train"] == 256 and meta["n_val"] == 64 and meta["image_size"] == 128
    assert meta["mujoco_gl"] and meta["mujoco"]
    assert np.load(data / "hard" / "train_images.npy", mmap_mode="r").shape == (256, 128, 128, 3)
    assert not list(data.glob(".hard.*"))              # no temporary directory left behind


def tracked(method):
    """A tracked classical run on hard val: (metrics, per-image predictions)."""
    from common import run_dir
    d = run_dir(method, "hard")
    return json.loads((d / "metrics.json").read_text()), np.load(d / "preds_val.npy")


# The smoke split is drawn from the same seed streams as data/hard (seed 0), so its 64 val
# images are the first 64 of the tracked val split, byte for byte: each classical method's
# smoke answers must be the tracked run's answers for those images, to the per-image
# tolerances (the tracked runs were made on another CPU; OpenCV's dispatched kernels move
# v1's yaw there, tolerances.TOL_PRED_YAW_OPENCV). A 0.02 mm slack would let v1 change.


def assert_same_answers(pred, ref):
    from common import yaw_distance
    from infra.tolerances import TOL_PRED_XY_M, TOL_PRED_YAW_OPENCV
    assert np.array_equal(np.isnan(pred).any(axis=1), np.isnan(ref).any(axis=1))
    ok = ~np.isnan(ref).any(axis=1)
    assert ok.any()
    assert np.abs(pred[ok, :2] - ref[ok, :2]).max() <= TOL_PRED_XY_M
    assert np.abs(yaw_distance(pred[ok, 2], ref[ok, 2])).max() <= TOL_PRED_YAW_OPENCV


@pytest.mark.parametrize("method", ["sat", "red"])
def test_baseline_cv_smoke(data, tmp_path, method):
    r = run("baseline_cv.py", "--regime", "hard", "--method", method, "--data", data,
            "--out", tmp_path, "--no-progress")
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["n"] == 64 and m["method"] == f"cv_{method}" and m["latency_ms"] > 0
    pred = np.load(tmp_path / "preds_val.npy")
    assert pred.shape == (64, 3)
    ref_m, ref = tracked(f"cv_{method}")
    assert ref_m["data_seed"] == 0
    assert_same_answers(pred, ref[:64])
    if method == "sat":                                 # the honest prior finds every cube
        # 1.5x the tracked hard-val median (3.24 mm) and p95 yaw (0.26 deg)
        assert m["detect_rate"] == 1.0
        assert m["median_xy_mm"] < 1.5 * ref_m["median_xy_mm"]
        assert m["p95_yaw_deg"] < 1.5 * ref_m["p95_yaw_deg"]
    else:                                               # "the cube is red" misses most hues
        assert m["detect_rate"] < 0.5
    assert "wrote" in r.stdout


def test_baseline_v2_smoke(data, tmp_path):
    run("baseline_v2.py", "--regime", "hard", "--data", data, "--out", tmp_path, "--no-progress")
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["params"] == 1 and m["k_fit_split"] == "train" and m["k_fit_images"] == 256
    ref_m, _ = tracked("cv_v2")
    # k from these 256 train images (the first 256 of the tracked 12 000) came out 0.9501,
    # tracked 0.9513; 0.002 is ~1.5x that gap. v1 alone reads +3.1 mm outward
    assert abs(m["k"] - ref_m["k"]) < 0.002
    assert abs(m["radial_bias_mm"]) < 1.5 * abs(ref_m["radial_bias_mm"])
    # v2 is v1 rescaled about the optical axis and nothing else
    _, v1 = tracked("cv_sat")
    expect = v1[:64].copy()
    expect[:, :2] *= m["k"]
    assert_same_answers(np.load(tmp_path / "preds_val.npy"), expect)


def test_baseline_v2_fits_only_the_first_n_train_images(data, tmp_path):
    # the tracked k is fitted on 12 000 train images; a larger train split must not move it
    run("baseline_v2.py", "--regime", "hard", "--data", data, "--out", tmp_path,
        "--no-progress", "--n-fit", 100)
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["k_fit_images"] == 100 and m["k_fit_rows"] == 100
    from v1.radial import K_FIT_IMAGES
    assert K_FIT_IMAGES == tracked("cv_v2")[0]["k_fit_images"] == 12000


def test_rescore_runs_updates_scoring_fields_only(data, tmp_path):
    # a run scored by an older pose_metrics (no within_5mm, another radial bias) is brought
    # up to date from its own preds_val.npy; every other field stays; a run whose
    # predictions no longer give its tracked figures is refused, not silently re-scored
    run_d = tmp_path / "runs" / "cv_sat_hard"
    run("baseline_cv.py", "--regime", "hard", "--method", "sat", "--data", data,
        "--out", run_d, "--no-progress")
    fresh = json.loads((run_d / "metrics.json").read_text())
    old = {k: v for k, v in fresh.items() if k != "within_5mm"}
    old.update(radial_bias_mm=99.0, latency_ms=123.0)
    (run_d / "metrics.json").write_text(json.dumps(old))
    run("tools/rescore_runs.py", "--runs", tmp_path / "runs", "--data", data)
    new = json.loads((run_d / "metrics.json").read_text())
    assert list(new) == list(fresh)                     # within_5mm back after detect_rate
    assert new == {**fresh, "latency_ms": 123.0}
    (run_d / "metrics.json").write_text(json.dumps({**old, "median_xy_mm": 1.0}))
    r = run("tools/rescore_runs.py", "--runs", tmp_path / "runs", "--data", data, check=False)
    assert r.returncode == 2 and "median_xy_mm re-scores to" in r.stderr


def test_view_dataset_smoke(data, tmp_path):
    out = tmp_path / "labels.png"
    run("view_dataset.py", "--regime", "hard", "--data", data, "--out", out, "--n", 4)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def trained(data, tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("run")
    run("train.py", "--regime", "hard", "--head", "softargmax", "--epochs", 6, "--batch", 32,
        "--data", data, "--out", run_dir, "--no-progress")
    return run_dir


def test_train_smoke_lowers_the_loss(trained):
    m = json.loads((trained / "metrics.json").read_text())
    losses = [h["train_loss"] for h in m["history"]]
    assert len(losses) == 6
    assert losses[-1] < 0.8 * losses[0], losses
    assert m["params"] == 27109 and m["epochs"] == 6 and m["n"] == 64
    assert m["env"]["threads"] >= 1 and m["env"]["torch"].startswith("2.13")
    assert (trained / "final.pt").exists() and not list(trained.glob("*.tmp*"))


def test_checkpoint_rebuilds_from_its_own_arguments(trained):
    import torch
    from model import load_checkpoint
    model, ck = load_checkpoint(trained / "final.pt")
    assert ck["head"] == "softargmax" and ck["model_args"]["keypoints"] == 16
    assert model(torch.zeros(2, 3, 128, 128)).shape == (2, 4)


def test_export_onnx_smoke(data, trained):
    run("export_onnx.py", "--regime", "hard", "--head", "softargmax", "--run", trained,
        "--data", data, "--repeats", 20)
    rep = json.loads((trained / "onnx_report.json").read_text())
    assert rep["tensor_max_abs_diff"] < 1e-4 and rep["task_metrics_equal_2dp"] is True
    assert rep["torch_metrics"]["n"] == 64
    assert {"onnx_1t_ms", "torch_1t_ms"} <= set(rep["latency"])


# --- bad input: one line on stderr, exit status 2 ---------------------------------------------
@pytest.mark.parametrize("script, extra", [("gen_dataset.py", []),
                                           ("baseline_cv.py", ["--method", "sat"]),
                                           ("train.py", ["--head", "flat"])])
def test_unknown_regime_is_an_argparse_error(script, extra):
    r = run(script, "--regime", "medium", *extra, check=False)
    assert r.returncode == 2 and "invalid choice: 'medium'" in r.stderr


def test_unknown_method_is_an_argparse_error():
    r = run("baseline_cv.py", "--regime", "hard", "--method", "blue", check=False)
    assert r.returncode == 2 and "invalid choice: 'blue'" in r.stderr


@pytest.mark.parametrize("script", ["baseline_cv.py", "baseline_v2.py", "train.py",
                                    "view_dataset.py"])
def test_missing_data_is_one_line_naming_the_command(script, tmp_path):
    extra = {"baseline_cv.py": ["--method", "sat"], "train.py": ["--head", "flat"]}.get(script, [])
    r = run(script, "--regime", "easy", "--data", tmp_path, *extra, check=False)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0, r.stderr
    assert "python gen_dataset.py --regime easy" in r.stderr


@pytest.mark.parametrize("flag, value, says", [
    ("--n-train", -5, "must be 0 (the default) or more"),
    ("--threads", -1, "must be 0 (the default) or more"),
    ("--epochs", 0, "must be at least 1"), ("--batch", 0, "must be at least 1"),
    ("--n-train", 10 ** 6, "train images: run `python gen_dataset.py --regime hard --n 1000000`")])
def test_train_rejects_bad_sizes(flag, value, says, data, tmp_path):
    # 0 is the default of --n-train / --threads (regime size / every core), so it is allowed
    r = run("train.py", "--regime", "hard", "--head", "flat", flag, value, "--data", data,
            "--out", tmp_path / "run", check=False)
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0
    assert f"{flag} {says}" in r.stderr or says in r.stderr, r.stderr
    assert not (tmp_path / "run" / "metrics.json").exists()


def test_out_that_is_a_file_is_one_line(data, tmp_path):
    f = tmp_path / "afile"
    f.write_text("x")
    r = run("baseline_cv.py", "--regime", "hard", "--method", "sat", "--data", data,
            "--out", f, "--no-progress", check=False)
    assert r.returncode == 2 and "is a file" in r.stderr and f.read_text() == "x"


def test_missing_checkpoint_is_one_line(tmp_path, data):
    r = run("export_onnx.py", "--regime", "hard", "--head", "flat", "--run", tmp_path,
            "--data", data, check=False)
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0
    assert "final.pt not found" in r.stderr and "python train.py" in r.stderr
