"""Tests of predict.py, run as the user runs it: a subprocess on files in tmp_path.

Poses are rendered here with gen_dataset.Scene (no dataset needed), saved as PNGs and as a
.npy, and every method's answer is checked against the labels within its known error. The
network path is checked two ways: against the tracked run runs/cnn_softargmax_hard (skipped
only in a checkout without it), and always on a tiny random-weight softargmax model
built and exported in the test, where onnx and torch must agree with each other and with
common.ort_outputs. Every bad input must give exit status 2, one stderr line naming
the problem, no stdout and no --out file (nor a temporary one) left behind.

    pytest -q test_predict.py          # ~20 s
"""
import csv
import io
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from common import IMG, RUNS_DIR, fold_yaw, yaw_distance

ROOT = Path(__file__).resolve().parent
PREDICT = ROOT / "predict.py"
TRAINED_ONNX = RUNS_DIR / "cnn_softargmax_hard" / "model.onnx"
TRAINED_PT = RUNS_DIR / "cnn_softargmax_hard" / "final.pt"
V2_METRICS = RUNS_DIR / "cv_v2_hard" / "metrics.json"

# (x, y, yaw) rendered poses: centre, mid-field and corners of the sampled square
POSES = [(0.0, 0.0, 0.3), (0.05, -0.03, 0.7), (-0.06, 0.04, 1.3), (0.02, 0.065, 2.0),
         (-0.07, -0.07, 2.9), (0.07, 0.055, 4.0)]


def run(*args, ok=True):
    """predict.py as a subprocess; ok=True demands exit status 0 (check=True)."""
    return subprocess.run([sys.executable, str(PREDICT), *map(str, args), "--no-progress"],
                          capture_output=True, text=True, cwd=ROOT, timeout=120, check=ok)


def jsonl(text):
    return [json.loads(line) for line in text.splitlines()]


def assert_poses(records, poses, xy_mm, yaw_deg=2.0):
    assert len(records) == len(poses)
    for r, (x, y, yaw) in zip(records, poses):
        assert r["detected"] is True, r
        err = math.hypot(r["x_m"] - x, r["y_m"] - y) * 1000
        assert err <= xy_mm, f"{r['input']}: xy error {err:.2f} mm > {xy_mm} mm"
        dy = math.degrees(yaw_distance(math.radians(r["yaw_deg"]), yaw))
        assert dy <= yaw_deg, f"{r['input']}: yaw error {dy:.2f} deg > {yaw_deg} deg"
        assert 0.0 <= r["yaw_deg"] < 90.0


@pytest.fixture(scope="module")
def shots(tmp_path_factory):
    """Render POSES with hard-regime appearances; save PNGs and one .npy. Returns a dict."""
    from gen_dataset import Scene, sample_appearance
    d = tmp_path_factory.mktemp("shots")
    rng = np.random.default_rng(3)
    scene = Scene()
    try:
        images = []
        for x, y, yaw in POSES:
            scene.set_appearance(*sample_appearance(rng, "hard"))
            images.append(scene.render(x, y, yaw).copy())
    finally:
        scene.close()
    images = np.stack(images)
    pngs = []
    for i, im in enumerate(images):
        pngs.append(d / f"shot{i}.png")
        Image.fromarray(im).save(pngs[-1])
    np.save(d / "shots.npy", images)
    return {"dir": d, "pngs": pngs, "npy": d / "shots.npy", "images": images,
            "poses": np.array(POSES)}


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A random-weight softargmax checkpoint in train.py's format, exported to ONNX."""
    import torch
    from export_onnx import export
    from model import build_model, model_args
    d = tmp_path_factory.mktemp("tiny_run")
    torch.manual_seed(0)
    args = model_args("softargmax")
    model = build_model("softargmax", **args).eval()
    torch.save({"head": "softargmax", "model_args": args, "state_dict": model.state_dict(),
                "regime": "hard", "epochs": 0, "seed": 0}, d / "final.pt")
    export(model, d / "model.onnx")
    return d


# --- classical methods ------------------------------------------------------------------------
def test_cv_sat_png(shots):
    recs = jsonl(run(*shots["pngs"], "--method", "cv-sat", "--threads", "1").stdout)
    assert [r["input"] for r in recs] == [str(p) for p in shots["pngs"]]
    assert_poses(recs, shots["poses"], xy_mm=5.0)       # ~3 mm outward bias on top of noise


def test_cv_v2_png(shots):
    recs = jsonl(run(*shots["pngs"], "--method", "cv-v2").stdout)
    assert_poses(recs, shots["poses"], xy_mm=2.0)


def test_cv_v2_reads_k_from_metrics(shots, tmp_path):
    """k comes from the metrics file: k = 1 must reproduce cv-sat exactly."""
    m = tmp_path / "metrics.json"
    m.write_text(json.dumps({"k": 1.0}))
    v2 = jsonl(run(*shots["pngs"], "--method", "cv-v2", "--model", m).stdout)
    sat = jsonl(run(*shots["pngs"], "--method", "cv-sat").stdout)
    assert v2 == sat
    k = json.loads(V2_METRICS.read_text())["k"]
    cal = jsonl(run(shots["pngs"][1], "--method", "cv-v2").stdout)[0]
    assert cal["x_m"] == pytest.approx(sat[1]["x_m"] * k, abs=2e-6)


@pytest.mark.skipif(not (ROOT / "data" / "hard" / "val_images.npy").exists()
                    or not (RUNS_DIR / "cv_v2_hard" / "preds_val.npy").exists(),
                    reason="data/hard or runs/cv_v2_hard absent")
def test_cv_v2_reproduces_tracked_run():
    """All 2 000 val images as one .npy: the same poses baseline_v2.py recorded."""
    out = run(ROOT / "data" / "hard" / "val_images.npy", "--method", "cv-v2").stdout
    got = np.array([[r["x_m"], r["y_m"], math.radians(r["yaw_deg"])] for r in jsonl(out)])
    ref = np.load(RUNS_DIR / "cv_v2_hard" / "preds_val.npy")
    assert got.shape == ref.shape
    assert np.abs(got[:, :2] - ref[:, :2]).max() < 1e-6               # rounding to 1 um
    assert np.degrees(yaw_distance(got[:, 2], ref[:, 2])).max() < 1e-3


def test_npy_input_matches_png(shots):
    recs = jsonl(run(shots["npy"], "--method", "cv-sat").stdout)
    assert [r["input"] for r in recs] == [f"{shots['npy']}#{i}" for i in range(len(POSES))]
    png = jsonl(run(*shots["pngs"], "--method", "cv-sat").stdout)
    assert [{**r, "input": 0} for r in recs] == [{**r, "input": 0} for r in png]


def test_mixed_inputs_keep_order_and_directory_expands(shots):
    p0, p1 = shots["pngs"][:2]
    recs = jsonl(run(p1, shots["npy"], p0, shots["dir"], "--method", "cv-sat").stdout)
    names = ([str(p1)] + [f"{shots['npy']}#{i}" for i in range(len(POSES))] + [str(p0)]
             + [str(p) for p in sorted(shots["pngs"])])          # the dir: its PNGs, sorted
    assert [r["input"] for r in recs] == names


def test_csv_output_to_file(shots, tmp_path):
    out = tmp_path / "preds.csv"
    res = run(*shots["pngs"], "--method", "cv-sat", "--format", "csv", "--out", out)
    assert res.stdout == ""
    assert str(out) in res.stderr and len(res.stderr.strip().splitlines()) == 1
    rows = list(csv.DictReader(io.StringIO(out.read_text())))
    assert list(rows[0]) == ["input", "x_m", "y_m", "yaw_deg", "detected"]
    recs = [{"input": r["input"], "x_m": float(r["x_m"]), "y_m": float(r["y_m"]),
             "yaw_deg": float(r["yaw_deg"]), "detected": r["detected"] == "true"} for r in rows]
    assert_poses(recs, shots["poses"], xy_mm=5.0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["preds.csv"]   # no temp file left


def test_rgba_png_accepted_alpha_dropped(shots, tmp_path):
    rgb = shots["images"][1]
    alpha = np.random.default_rng(0).integers(0, 256, rgb.shape[:2], dtype=np.uint8)
    p = tmp_path / "rgba.png"
    Image.fromarray(np.dstack([rgb, alpha]), "RGBA").save(p)
    assert Image.open(p).mode == "RGBA"
    got = jsonl(run(p, "--method", "cv-sat").stdout)[0]
    want = jsonl(run(shots["pngs"][1], "--method", "cv-sat").stdout)[0]
    assert {**got, "input": 0} == {**want, "input": 0}


def test_no_detection_gives_nulls(tmp_path):
    p = tmp_path / "grey.png"
    Image.fromarray(np.full((IMG, IMG, 3), 128, np.uint8)).save(p)
    rec = jsonl(run(p, "--method", "cv-sat").stdout)[0]
    assert rec == {"input": str(p), "x_m": None, "y_m": None, "yaw_deg": None,
                   "detected": False}
    out = tmp_path / "g.csv"
    run(p, "--method", "cv-v2", "--format", "csv", "--out", out)
    assert out.read_text().splitlines()[1] == f"{p},,,,false"


# --- networks ---------------------------------------------------------------------------------
def test_onnx_path_does_not_import_torch(tiny_run):
    """The default method must stay light: ONNX Runtime only, no torch import (~2 s)."""
    code = ("import sys, predict; from pathlib import Path; "
            f"predict.make_predictor('onnx', Path({str(tiny_run / 'model.onnx')!r}), 1); "
            "sys.exit('torch imported' if 'torch' in sys.modules else 0)")
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True, timeout=120)


def test_onnx_and_torch_agree_on_tiny_run(shots, tiny_run):
    """Both engines, and export_onnx's own decode path, give the same poses."""
    from common import outputs_to_pose
    from common import ort_outputs, ort_session
    o = jsonl(run(shots["npy"], "--model", tiny_run / "model.onnx", "--threads", "1").stdout)
    t = jsonl(run(shots["npy"], "--method", "torch", "--model", tiny_run / "final.pt",
                  "--threads", "1").stdout)
    ref = outputs_to_pose(ort_outputs(ort_session(tiny_run / "model.onnx", 1), shots["images"]))
    for a, b, r in zip(o, t, ref):
        assert a["detected"] and b["detected"]
        assert a["x_m"] == pytest.approx(b["x_m"], abs=2e-6) == pytest.approx(r[0], abs=1e-6)
        assert a["y_m"] == pytest.approx(b["y_m"], abs=2e-6) == pytest.approx(r[1], abs=1e-6)
        assert math.degrees(yaw_distance(math.radians(a["yaw_deg"]),
                                         math.radians(b["yaw_deg"]))) < 0.01
        assert a["yaw_deg"] == pytest.approx(math.degrees(fold_yaw(r[2])), abs=2e-3)


@pytest.mark.skipif(not TRAINED_ONNX.exists(), reason=f"{TRAINED_ONNX} not trained/exported yet")
def test_onnx_trained_run(shots):
    assert_poses(jsonl(run(*shots["pngs"]).stdout), shots["poses"], xy_mm=3.0)


@pytest.mark.skipif(not TRAINED_PT.exists(), reason=f"{TRAINED_PT} not trained yet")
def test_torch_trained_run(shots):
    assert_poses(jsonl(run(shots["npy"], "--method", "torch").stdout), shots["poses"], xy_mm=3.0)


# --- bad inputs: exit 2, one line naming the problem, nothing written -------------------------
def _png(p, size=(IMG, IMG), mode="RGB"):
    Image.new(mode, size).save(p)
    return p


def _bytes(p, data):
    p.write_bytes(data)
    return p


def _unsafe_pt(p):
    import torch
    from model import build_model
    torch.save(build_model("softargmax"), p)            # a whole pickled module, not weights
    return p


BAD = {  # name: (make(tmp_path) -> extra argv, words the message must contain)
    "missing_file": (lambda t: [t / "nope.png"], ["nope.png", "no such file"]),
    "not_an_image": (lambda t: [_bytes(t / "notes.png", b"hello, not a picture\n")],
                     ["notes.png", "not an image"]),
    "wrong_size": (lambda t: [_png(t / "small.png", (64, 48))], ["64x48", "expected 128x128"]),
    "greyscale": (lambda t: [_png(t / "grey.png", mode="L")], ["grey.png", "greyscale"]),
    "npy_dtype": (lambda t: [np.save(t / "f.npy", np.zeros((2, IMG, IMG, 3), np.float32))
                             or t / "f.npy"], ["f.npy", "dtype float32", "uint8"]),
    "npy_shape": (lambda t: [np.save(t / "s.npy", np.zeros((2, 64, 64, 3), np.uint8))
                             or t / "s.npy"],
                  ["s.npy", "shape (2, 64, 64, 3)", "(N, 128, 128, 3)"]),
    "npy_no_channels": (lambda t: [np.save(t / "c.npy", np.zeros((2, IMG, IMG), np.uint8))
                                   or t / "c.npy"], ["c.npy", "shape (2, 128, 128)"]),
    "npy_corrupt": (lambda t: [_bytes(t / "junk.npy", b"\x93NUMPY garbage")],
                    ["junk.npy", "not a readable .npy"]),
    "bad_after_good": (lambda t: [_png(t / "good.png"), t / "missing.png"],
                       ["missing.png", "no such file"]),
    "onnx_missing": (lambda t: [_png(t / "a.png"), "--model", t / "none.onnx"],
                     ["none.onnx", "not found",
                      "python export_onnx.py --regime hard --head softargmax"]),
    "onnx_corrupt": (lambda t: [_png(t / "a.png"), "--model", _bytes(t / "m.onnx", b"x" * 99)],
                     ["m.onnx", "python export_onnx.py --regime hard --head softargmax"]),
    "pt_missing": (lambda t: [_png(t / "a.png"), "--method", "torch", "--model", t / "no.pt"],
                   ["no.pt", "not found", "python train.py --regime hard --head softargmax"]),
    "pt_corrupt": (lambda t: [_png(t / "a.png"), "--method", "torch", "--model",
                              _bytes(t / "c.pt", b"PK\x03\x04 truncated")],
                   ["c.pt", "python train.py --regime hard --head softargmax"]),
    "pt_unsafe": (lambda t: [_png(t / "a.png"), "--method", "torch", "--model",
                             _unsafe_pt(t / "u.pt")], ["refusing", "u.pt", "weights_only"]),
    "v2_metrics_missing": (lambda t: [_png(t / "a.png"), "--method", "cv-v2", "--model",
                                      t / "metrics.json"],
                           ["metrics.json", "python baseline_v2.py --regime hard --method sat"]),
    "v2_metrics_no_k": (lambda t: [_png(t / "a.png"), "--method", "cv-v2", "--model",
                                   _bytes(t / "m.json", b'{"n": 3}')], ["m.json", '"k"']),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input(case, tmp_path):
    make, words = BAD[case]
    argv = make(tmp_path)
    if "--method" not in argv and "--model" not in argv:
        argv += ["--method", "cv-sat"]        # input cases: not hidden behind a missing model
    outdir = tmp_path / "out"
    outdir.mkdir()
    res = run(*argv, "--out", outdir / "preds.jsonl", ok=False)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    for w in words:
        assert w in lines[0], f"{w!r} not in {lines[0]!r}"
    assert res.stdout == ""
    assert list(outdir.iterdir()) == []                  # no output, no temporary file


def test_bad_input_leaves_stdout_empty(shots, tmp_path):
    res = run(*shots["pngs"], tmp_path / "gone.png", "--method", "cv-sat", ok=False)
    assert res.returncode == 2 and res.stdout == "" and "gone.png" in res.stderr


def test_cv_v3(shots):
    """The geometric method through predict.py: well under a millimetre on fresh renders, a
    bound that v1 (~3 mm outward bias) and v2 (~0.7 mm) both fail."""
    assert_poses(jsonl(run(*shots["pngs"], "--method", "cv-v3").stdout), shots["poses"],
                 xy_mm=0.5, yaw_deg=0.3)