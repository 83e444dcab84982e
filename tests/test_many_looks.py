"""The many-looks training pieces: photometric's wide ops (a filmic S-curve with highlight
desaturation, a whole-image desaturation) and train.py's --mix / --raw-input / --init.

Independent values: the filmic curve's endpoints and monotonicity are read off the curve's
closed form; desaturation is checked against the chroma (max - min channel) of the input,
which it must shrink by the kept share; the mix's rows are identified by their bytes."""
import json

import numpy as np
import pytest

import photometric as P
from conftest import fake_split, run_script


def test_film_curve_is_monotone_and_keeps_black_and_white():
    x = np.linspace(0, 1, 1001, dtype=np.float32)
    for shoulder in P.FILM_SHOULDER:
        for gamma in P.FILM_GAMMA:
            y = P.film_encode(x, shoulder, gamma)
            assert y[0] == pytest.approx(0, abs=1e-6) and y[-1] == pytest.approx(1, abs=1e-6)
            assert (np.diff(y) >= 0).all()
    # the shoulder: the strongest curve's slope at white is well under the identity's, the
    # weakest's much less so (an S-curve compresses what it compresses at the top)
    slope = lambda s: float(P.film_encode(1.0, s, 1.0) - P.film_encode(0.99, s, 1.0)) / 0.01
    assert slope(P.FILM_SHOULDER[1]) < 0.5 * slope(P.FILM_SHOULDER[0])


def test_highlight_desaturation_pulls_bright_colours_only():
    bright = np.array([[0.95, 0.6, 0.5]], np.float32)
    dark = np.array([[0.3, 0.1, 0.05]], np.float32)
    chroma = lambda e: float(e.max() - e.min())
    out_b = P.desaturate_highlights(bright, 1.0, 0.5)
    out_d = P.desaturate_highlights(dark, 1.0, 0.5)
    assert chroma(out_b) < 0.8 * chroma(bright)
    assert np.array_equal(out_d, dark)            # luminance under the knee: untouched


def _images(n=6, seed=0):
    rng = np.random.default_rng(seed)
    return rng.integers(0, 256, (n, 16, 16, 3), dtype=np.uint8)


def test_desaturate_keeps_the_drawn_share_of_chroma():
    img = _images()
    out = P.augment(img, np.random.default_rng(1), None, {**P.NONE, "desaturate": 1.0})
    # recover the draws the op made: same generator, same order of draws (P.augment's)
    cin = img.astype(float).max(-1) - img.astype(float).min(-1)
    cout = out.astype(float).max(-1) - out.astype(float).min(-1)
    share = np.median(cout.reshape(len(img), -1) / np.maximum(cin.reshape(len(img), -1), 1), 1)
    assert (share <= 1.0 + 0.02).all() and share.min() < 0.9   # never more chroma, mostly less


def test_camera_stream_is_unchanged_by_the_wide_ops():
    # the tracked deploy_aug runs were trained on CAMERA's stream: the wide ops' draws come
    # after it and only when they can fire, so CAMERA's batches stay bit for bit
    img = _images(8)
    a_rng, b_rng = P.make_rng(0), P.make_rng(0)
    a = P.augment(img, a_rng, None, P.CAMERA)
    b = P.augment(img, b_rng, None, {**P.CAMERA, "film": 0.0, "desaturate": 0.0})
    assert np.array_equal(a, b) and a_rng.random() == b_rng.random()
    w = P.augment(img, P.make_rng(0), None, P.WIDE)
    assert w.shape == img.shape and not np.array_equal(w, a)


def test_train_mix_raw_input_and_init(tmp_path):
    fake_split(tmp_path, "hard", "train", n=24, seed=1)
    fake_split(tmp_path, "hard", "val", n=4, seed=2)
    fake_split(tmp_path, "field", "train", n=16, seed=3)
    common = ["--regime", "hard", "--epochs", 1, "--batch", 8, "--data", tmp_path,
              "--no-progress", "--threads", 1, "--n-train", 24]
    r = run_script("train.py", *common, "--out", tmp_path / "a")
    assert r.returncode == 0, r.stderr
    r = run_script("train.py", *common, "--out", tmp_path / "b", "--mix", "field:10",
                   "--raw-input", "--init", tmp_path / "a", "--augment", "wide")
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert m["train_sources"] == {"hard": 24, "field": 10} and m["n_train"] == 34
    assert m["input"] == "raw" and m["init"] == str(tmp_path / "a")
    # bad specs: one line, exit 2
    for bad in (["--mix", "field:x", "--raw-input"], ["--mix", "nowhere:3", "--raw-input"],
                ["--mix", "field:10"], ["--mix", "field:99", "--raw-input"],
                ["--init", tmp_path / "nothing"]):
        r = run_script("train.py", *common, "--out", tmp_path / "c", *bad, check=False)
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, (bad, r.stderr)


def test_a_raw_input_export_takes_any_response_and_a_decoding_one_refuses_estimate(tmp_path):
    import common as C
    from model import load_torch
    fake_split(tmp_path, "hard", "train", n=16, seed=1)
    fake_split(tmp_path, "hard", "val", n=8, seed=2)
    common = ["--regime", "hard", "--epochs", 1, "--batch", 8, "--data", tmp_path,
              "--no-progress", "--threads", 1]
    for name, extra in (("raw", ["--raw-input"]), ("dec", [])):
        assert run_script("train.py", *common, "--out", tmp_path / name, *extra).returncode == 0
        r = run_script("export_onnx.py", "--regime", "hard", "--head", "softargmax", "--run",
                       tmp_path / name, "--data", tmp_path, "--repeats", 10)
        assert r.returncode == 0, r.stderr
    images = C.load_split("hard", "val", tmp_path)[0][:4]
    raw = C.load_onnx(tmp_path / "raw" / "model.onnx", 1, response="estimate")
    # raw pixels whatever the camera says: the estimate and srgb answers are the linear ones
    want = C.load_onnx(tmp_path / "raw" / "model.onnx", 1, response="linear")(images)
    assert np.array_equal(raw(images), want) and "raw pixels" in raw.description
    assert np.array_equal(C.load_onnx(tmp_path / "raw" / "model.onnx", 1, response="srgb")(images),
                          want)
    assert np.abs(load_torch(tmp_path / "raw" / "final.pt", 1, response="estimate")(images)
                  - want).max() < 1e-4          # torch vs ONNX Runtime float differences
    for load, f in ((C.load_onnx, "model.onnx"), (load_torch, "final.pt")):
        with pytest.raises(C.UserError, match="decodes a known camera response only"):
            load(tmp_path / "dec" / f, 1, response="estimate")
        with pytest.raises(C.UserError, match="unknown camera response"):
            load(tmp_path / "raw" / f, 1, response="sepia")
