"""Tests of predict.py, run as the user runs it: a subprocess on files in tmp_path.

Poses are rendered here with gen_dataset.Scene (no dataset needed), saved as PNGs and as a
.npy, and every classical method's answer is checked against the labels: the median and
p95 of its errors over the rendered poses must stay within 1.5x the figures of its tracked
run's metrics.json (read from the file, not typed here). The deployed networks are checked
on the tracked hard val split itself (skipped, by name, without data/hard or the run): the
figures predict.py gives there, worked out here from the labels, must equal the tracked
figures of the very run predict.py loads (methods.model_path) within tools/check_claims.py's
tier tolerances. A network always answers, so instead of "every image detected" a network
whose output is not finite must be an error (exit 2), never a quiet `detected: false`. The
network path is also checked on a tiny random-weight softargmax model built and exported
in the test, where onnx and torch must agree with each other and with common.ort_outputs.
Channel order is checked with methods that see hue (the easy-trained network on a fixed
red cube): RGB input must reproduce the tracked figures, the same pixels with red and blue
swapped must not. Memory must not grow with the number of images. The bad inputs (exit
status 2, one stderr line, nothing written) and the atomic writing are
tests/test_predict_errors.py's; that file imports this one's helpers and shots.

    pytest -q tests/test_predict.py
"""
import csv
import io
import json
import math
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

import common
import image_inputs
import methods
from common import IMG, run_dir, yaw_distance
from infra.processes import run_main
from infra.tolerances import TOL_PRINTED_XY_M, TOL_PRINTED_YAW_DEG

from conftest import ROOT  # noqa: E402  (the repo root, wherever this file lives)

PREDICT = ROOT / "predict.py"
NET = "cnn_softargmax"                           # the network onnx / torch load by default
# the files predict.py itself loads by default (the registry decides which run that is)
TRAINED_ONNX = methods.model_path("onnx", "hard")   # the regime's deployed network
TRAINED_PT = methods.model_path("torch", "hard")
EASY_ONNX = methods.model_path("onnx", "easy")
EASY_PT = methods.model_path("torch", "easy")
HARD_VAL = [common.DATA_DIR / "hard" / f"val_{k}.npy" for k in ("images", "labels")]
V2_METRICS = run_dir("cv_v2", "hard") / "metrics.json"
TOL = 1.5                  # a tested figure may be at most 1.5x the tracked one it guards
RSS_BUDGET_MB = 300        # the memory target: peak memory of any predict.py call, whatever N

# (x, y, yaw) rendered poses: centre, mid-field and corners of the sampled square, then 42
# drawn uniformly, so that a median and a p95 over them estimate the val figures
POSES = [(0.0, 0.0, 0.3), (0.05, -0.03, 0.7), (-0.06, 0.04, 1.3), (0.02, 0.065, 2.0),
         (-0.07, -0.07, 2.9), (0.07, 0.055, 4.0)]
_r = np.random.default_rng(11)
POSES += [tuple(p) for p in np.c_[_r.uniform(-0.075, 0.075, (42, 2)), _r.uniform(0, 6.3, 42)]]


# predict.py's `detected` also asks for a score at the method's threshold. These tests are
# about the poses and the I/O, not the scores, so they keep every answer (--min-score 0)
# unless they say otherwise; the scores and thresholds are tests/test_detection.py's
KEEP_ALL = ("--min-score", "0")


def run(*args, ok=True, timeout=300):
    """predict.py as a subprocess (every answer kept, KEEP_ALL, unless --min-score is
    given); ok=True demands exit status 0 (check=True)."""
    keep = () if "--min-score" in map(str, args) else KEEP_ALL
    return subprocess.run([sys.executable, str(PREDICT), *map(str, args), *keep,
                           "--no-progress"],
                          capture_output=True, text=True, cwd=ROOT, timeout=timeout, check=ok)


def jsonl(text):
    return [json.loads(line) for line in text.splitlines()]


def tracked(method, regime="hard"):
    """The tracked metrics.json of a run (the figures the tests are bounded by)."""
    return json.loads((run_dir(method, regime) / "metrics.json").read_text())


def errors(records, poses):
    """Per-record xy error (mm) and folded yaw error (deg), worked out here, not by predict."""
    xy = np.array([math.hypot(r["x_m"] - x, r["y_m"] - y) * 1000
                   for r, (x, y, _) in zip(records, poses)])
    yaw = np.array([math.degrees(yaw_distance(math.radians(r["yaw_deg"]), t))
                    for r, (_, _, t) in zip(records, poses)])
    return xy, yaw


def pose_failures(records, poses, method, regime="hard"):
    """What is wrong with records against the true poses, judged by the tracked run of
    `method`: a classical method must detect every image (a network always answers: its
    non-finite output is an error, test_network_non_finite_output_is_an_error), yaw in
    [0, 90), and median / p95 of the xy and yaw errors each within TOL x the tracked
    figure. [] when all is well."""
    assert len(records) == len(poses)
    if methods.METHODS[method].kind == "classical":
        missed = [r["input"] for r in records if r["detected"] is not True]
        if missed:
            return [f"not detected: {missed[:3]}"]
    assert all(0.0 <= r["yaw_deg"] < 90.0 for r in records)
    t = tracked(method, regime)
    xy, yaw = errors(records, poses)
    got = {"median_xy_mm": np.median(xy), "p95_xy_mm": np.percentile(xy, 95),
           "median_yaw_deg": np.median(yaw), "p95_yaw_deg": np.percentile(yaw, 95)}
    return [f"{k} {v:.3f} > {TOL} x tracked {t[k]:.3f}" for k, v in got.items()
            if not v <= TOL * t[k]]


def assert_poses(records, poses, method, regime="hard"):
    bad = pose_failures(records, poses, method, regime)
    assert not bad, f"{method} {regime}: " + "; ".join(bad)


def render(poses, regime, seed):
    from gen_dataset import Scene, sample_appearance
    rng = np.random.default_rng(seed)
    scene = Scene()
    try:
        images = []
        for x, y, yaw in poses:
            scene.set_appearance(*sample_appearance(rng, regime))
            images.append(scene.render(x, y, yaw).copy())
    finally:
        scene.close()
    return np.stack(images)


def save_shots(d, images):
    pngs = []
    for i, im in enumerate(images):
        pngs.append(d / f"shot{i:02d}.png")
        Image.fromarray(im).save(pngs[-1])
    np.save(d / "shots.npy", images)
    return {"dir": d, "pngs": pngs, "npy": d / "shots.npy", "images": images,
            "poses": np.array(POSES)}


@pytest.fixture(scope="module")
def shots(tmp_path_factory):
    """POSES rendered with hard-regime appearances, as PNGs and one .npy. Returns a dict."""
    return save_shots(tmp_path_factory.mktemp("shots"), render(POSES, "hard", 3))


@pytest.fixture(scope="module")
def easy_shots(tmp_path_factory):
    """POSES in the easy regime (the fixed red cube), as PNGs and one .npy, plus the same
    pixels with red and blue swapped (what a BGR array from cv2.imread holds)."""
    images = render(POSES, "easy", 4)
    s = save_shots(tmp_path_factory.mktemp("easy_shots"), images)
    sw = save_shots(tmp_path_factory.mktemp("easy_swapped"),
                    np.ascontiguousarray(images[..., ::-1]))
    return {**s, "swapped": sw}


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
    assert_poses(recs, shots["poses"], "cv_sat")


def test_cv_v2_png(shots):
    recs = jsonl(run(*shots["pngs"], "--method", "cv-v2").stdout)
    assert_poses(recs, shots["poses"], "cv_v2")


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
                    or not (run_dir("cv_v2", "hard") / "preds_val.npy").exists(),
                    reason="data/hard or runs/cv_v2_hard absent")
def test_cv_v2_reproduces_tracked_run():
    """All 2 000 val images as one .npy: the same poses baseline_v2.py recorded."""
    out = run(ROOT / "data" / "hard" / "val_images.npy", "--method", "cv-v2").stdout
    got = np.array([[r["x_m"], r["y_m"], math.radians(r["yaw_deg"])] for r in jsonl(out)])
    ref = np.load(run_dir("cv_v2", "hard") / "preds_val.npy")
    assert got.shape == ref.shape
    # predict.py prints x, y to 1 um and yaw to 0.001 deg: one unit of the last digit
    assert np.array_equal(np.isnan(got).any(1), np.isnan(ref).any(1))
    ok = ~np.isnan(ref).any(1)
    assert np.abs(got[ok, :2] - ref[ok, :2]).max() <= TOL_PRINTED_XY_M
    assert np.degrees(yaw_distance(got[ok, 2], ref[ok, 2])).max() <= TOL_PRINTED_YAW_DEG


def test_npy_input_matches_png(shots):
    recs = jsonl(run(shots["npy"], "--method", "cv-sat").stdout)
    assert [r["input"] for r in recs] == [f"{shots['npy']}#{i}" for i in range(len(POSES))]
    png = jsonl(run(*shots["pngs"], "--method", "cv-sat").stdout)
    assert [{**r, "input": 0} for r in recs] == [{**r, "input": 0} for r in png]


def test_mixed_inputs_keep_order_and_directory_expands(shots):
    """Order is the order given; a folder gives its PNGs and its .npy, sorted by name."""
    p0, p1 = shots["pngs"][:2]
    recs = jsonl(run(p1, shots["npy"], p0, shots["dir"], "--method", "cv-sat").stdout)
    npy = [f"{shots['npy']}#{i}" for i in range(len(POSES))]
    folder = sorted([str(p) for p in shots["pngs"]] + [str(shots["npy"])])   # by name
    folder = sum(([q] if not q.endswith(".npy") else npy for q in folder), [])
    assert [r["input"] for r in recs] == [str(p1)] + npy + [str(p0)] + folder


def test_folder_skips_dot_files_and_takes_npy(shots, tmp_path):
    """macOS `._x.png` resource forks and hidden files are skipped, not read (they are not
    PNGs and used to abort the call); a .npy in the folder is taken, not dropped."""
    d = tmp_path / "folder"
    d.mkdir()
    shutil.copy(shots["pngs"][0], d / "a.png")
    shutil.copy(shots["pngs"][1], d / "c.PNG")
    np.save(d / "b.npy", shots["images"][2:4])
    (d / "._a.png").write_bytes(b"\x00\x05\x16\x07AppleDouble resource fork")
    shutil.copy(shots["pngs"][5], d / ".hidden.png")
    (d / "notes.txt").write_text("not an input\n")
    recs = jsonl(run(d, "--method", "cv-sat").stdout)
    assert [r["input"] for r in recs] == [str(d / "a.png"), f"{d / 'b.npy'}#0",
                                          f"{d / 'b.npy'}#1", str(d / "c.PNG")]
    same = jsonl(run(*[shots["pngs"][i] for i in (0, 2, 3, 1)], "--method", "cv-sat").stdout)
    assert [{**r, "input": 0} for r in recs] == [{**r, "input": 0} for r in same]
    only_dots = tmp_path / "dots"
    only_dots.mkdir()
    shutil.copy(shots["pngs"][0], only_dots / "._x.png")
    res = run(only_dots, "--method", "cv-sat", ok=False)
    assert res.returncode == 2 and "holds no" in res.stderr and res.stdout == ""


def test_csv_output_to_file(shots, tmp_path):
    out = tmp_path / "preds.csv"
    res = run(*shots["pngs"], "--method", "cv-sat", "--format", "csv", "--out", out)
    assert res.stdout == ""
    assert str(out) in res.stderr and len(res.stderr.strip().splitlines()) == 1
    rows = list(csv.DictReader(io.StringIO(out.read_text())))
    assert list(rows[0]) == ["input", "x_m", "y_m", "yaw_deg", "score", "detected"]
    recs = [{"input": r["input"], "x_m": float(r["x_m"]), "y_m": float(r["y_m"]),
             "yaw_deg": float(r["yaw_deg"]), "score": float(r["score"]),
             "detected": r["detected"] == "true"} for r in rows]
    assert_poses(recs, shots["poses"], "cv_sat")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["preds.csv"]   # no temp file left
    js = tmp_path / "preds.jsonl"
    run(*shots["pngs"], "--method", "cv-sat", "--out", js)
    assert jsonl(js.read_text()) == recs                    # the two formats agree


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
                   "score": 0.0, "detected": False}
    out = tmp_path / "g.csv"
    run(p, "--method", "cv-v2", "--format", "csv", "--out", out)
    assert out.read_text().splitlines()[1] == f"{p},,,,0.0,false"


def test_cv_v3(shots):
    """The geometric method through predict.py, bounded by its own tracked run (0.029 mm
    median): bounds that v1 (~3 mm outward bias) and v2 (~0.7 mm) both fail."""
    recs = jsonl(run(*shots["pngs"], "--method", "cv-v3").stdout)
    assert_poses(recs, shots["poses"], "cv_v3")
    assert pose_failures(jsonl(run(*shots["pngs"], "--method", "cv-v2").stdout),
                         shots["poses"], "cv_v3")


# --- networks ---------------------------------------------------------------------------------
def test_onnx_path_does_not_import_torch(tiny_run):
    """The default method must stay light: ONNX Runtime only, no torch import (~2 s)."""
    code = ("import sys, predict; from pathlib import Path; "
            f"predict.methods.predictor('onnx').load(Path({str(tiny_run / 'model.onnx')!r}), 1); "
            "sys.exit('torch imported' if 'torch' in sys.modules else 0)")
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True, timeout=120)


def test_onnx_and_torch_agree_on_tiny_run(shots, tiny_run):
    """Both engines, and export_onnx's own decode path, give the same poses."""
    from common import fold_yaw, ort_outputs, ort_session, outputs_to_pose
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


def tracked_figures(method):
    """(file, figures) a deployed network is held to: ONNX Runtime's own scoring in the run's
    onnx_report.json for onnx, the run's metrics.json (PyTorch) for torch, both of the run
    holding the file predict.py loads by default (methods.model_path)."""
    run = methods.model_path(method, "hard").parent
    if method == "onnx":
        f = run / "onnx_report.json"
        return f, json.loads(f.read_text())["onnx_metrics"]
    f = run / "metrics.json"
    return f, json.loads(f.read_text())


def needed(*files):
    missing = [str(f.relative_to(ROOT)) for f in files if not f.exists()]
    return f"needs {', '.join(missing)}" if missing else ""


@pytest.mark.parametrize("method,model", [("onnx", TRAINED_ONNX), ("torch", TRAINED_PT)])
def test_deployed_network_reproduces_its_run_on_hard_val(method, model):
    """predict.py --method onnx / torch on the tracked hard val split (the 2 000 images its
    run was scored on): median and p95 of the xy and yaw errors, worked out here from the
    labels, equal the run's tracked figures within the tier tolerances of tools/check_claims.py
    (0.02 mm / deg abs or 5 % rel on medians, 0.05 on p95s; deploy run: 0.28 / 0.58 mm).
    A half-pixel offset, a swapped channel or another run's model fails this."""
    from tools.check_claims import tolerance
    report = model.parent / ("onnx_report.json" if method == "onnx" else "metrics.json")
    why = needed(model, report, *HARD_VAL)
    if why:
        pytest.skip(why)
    _, want = tracked_figures(method)
    labels = np.load(HARD_VAL[1])
    true = common.labels_to_pose(labels)
    recs = jsonl(run(HARD_VAL[0], "--method", method, "--threads", "2").stdout)
    assert len(recs) == len(true) == want["n"]
    xy, yaw = errors(recs, [(x, y, t) for x, y, t in true])
    got = {"median_xy_mm": np.median(xy), "p95_xy_mm": np.percentile(xy, 95),
           "median_yaw_deg": np.median(yaw), "p95_yaw_deg": np.percentile(yaw, 95)}
    bad = [f"{k} {v:.4f} vs tracked {want[k]:.4f} (tolerance {tolerance(k, want[k]):.4f})"
           for k, v in got.items() if not abs(v - want[k]) <= tolerance(k, want[k])]
    assert not bad, f"{method} {model.relative_to(ROOT)}: " + "; ".join(bad)


def test_network_non_finite_output_is_an_error(shots, tiny_run, tmp_path):
    """A network answers every image, so `detected` cannot tell a broken one: a model whose
    output is NaN must stop predict.py with exit 2 and one line, with nothing on stdout,
    rather than print `detected: false` records that look like misses."""
    import torch
    from export_onnx import export
    from model import load_checkpoint
    model, _ = load_checkpoint(tiny_run / "final.pt")
    with torch.no_grad():
        for prm in model.parameters():
            prm.fill_(float("nan"))
    export(model.eval(), tmp_path / "nan.onnx")
    res = run(shots["npy"], "--model", tmp_path / "nan.onnx", "--threads", "1", ok=False)
    assert res.returncode == 2 and res.stdout == ""
    assert len(res.stderr.strip().splitlines()) == 1 and "non-finite" in res.stderr


# --- channel order: methods that see hue -------------------------------------------------------
@pytest.mark.skipif(not EASY_ONNX.exists() or not EASY_PT.exists(),
                    reason=f"{EASY_ONNX.parent} absent")
@pytest.mark.parametrize("method,form", [("onnx", "png"), ("onnx", "npy"), ("torch", "npy")])
def test_channel_order_rgb(easy_shots, method, form):
    """The easy network was trained on one red cube, so it sees hue: RGB input, as a PNG or
    a .npy, must reproduce its tracked figures, and the same pixels with red and blue
    swapped must not (measured: 0.37 -> 35 mm median). A pipeline that swapped the channels
    anywhere (reading BGR, writing the .npy path as BGR) fails the first assertion."""
    def recs(s):
        args = s["pngs"] if form == "png" else [s["npy"]]
        return jsonl(run(*args, "--method", method, "--regime", "easy", "--threads", "1").stdout)
    assert_poses(recs(easy_shots), easy_shots["poses"], NET, "easy")
    bad = recs(easy_shots["swapped"])
    assert any(f.startswith("median_xy_mm") for f in
               pose_failures(bad, easy_shots["poses"], NET, "easy")), "R/B swap went unnoticed"


def test_channel_order_red_prior(easy_shots):
    """The red-hue prior (baseline_cv 'red', through the classical batch wrapper on the .npy
    path and on PNGs): finds every red cube, and none once red and blue are swapped."""
    from v1.detect import cv_predictor, detect_pose
    red = cv_predictor(lambda rgb: detect_pose(rgb, "red"))
    for s, want in ((easy_shots, len(POSES)), (easy_shots["swapped"], 0)):
        paths = [str(p) for p in s["pngs"]] + [str(s["npy"])]
        found = 0
        sources = image_inputs.check_inputs(paths)
        for names, _, batch in image_inputs.batches(sources, image_inputs.BATCH):
            found += int((~np.isnan(red(batch)).any(axis=1)).sum())
        assert found == 2 * want


def test_help_says_npy_is_rgb():
    h = run("--help").stdout
    assert "RGB" in h and "BGR" in h and "--regime" in h and "--draw" in h


# --- --regime ----------------------------------------------------------------------------------
@pytest.mark.skipif(not EASY_ONNX.exists() or not TRAINED_ONNX.exists(),
                    reason="tracked networks absent")
def test_regime_selects_tracked_network(easy_shots):
    easy = run(easy_shots["npy"], "--regime", "easy", "--threads", "1")
    assert str(EASY_ONNX) in easy.stderr
    explicit = run(easy_shots["npy"], "--model", EASY_ONNX, "--threads", "1")
    assert jsonl(easy.stdout) == jsonl(explicit.stdout)
    default = run(easy_shots["npy"], "--threads", "1")
    assert str(TRAINED_ONNX) in default.stderr
    assert default.stdout == run(easy_shots["npy"], "--regime", "hard", "--threads",
                                 "1").stdout != easy.stdout


def test_regime_unknown_or_untracked(tmp_path, monkeypatch, capsys):
    p = tmp_path / "a.png"
    Image.new("RGB", (IMG, IMG)).save(p)
    res = run(p, "--regime", "nowhere", ok=False)
    line = res.stderr.strip()
    assert res.returncode == 2 and "\n" not in line and res.stdout == ""
    assert "nowhere" in line and all(r in line for r in common.REGIMES)
    # a regime that is registered but has no tracked network (as a new one is until trained)
    import predict
    monkeypatch.setattr(predict, "REGIMES", (*common.REGIMES, "untrained"))
    with pytest.raises(SystemExit) as e:
        run_main(lambda: predict.main([str(p), "--regime", "untrained"]))
    assert e.value.code == 2
    line = capsys.readouterr().err.strip()
    have = methods.METHODS[NET].run_regimes()
    assert "\n" not in line and "'untrained'" in line and "no tracked ONNX model" in line
    assert f"{NET} has runs for {', '.join(have)}" in line and len(have) >= 2


# --- --draw ------------------------------------------------------------------------------------
def paper_top_face(x, y, yaw, scale=4):
    """The cube's top-face corners and centre in a `scale`x upscaled image, worked out on
    paper: the face is 2 * 0.03 m above the table, so 0.45 - 0.06 = 0.39 m from the camera;
    f = 64 / tan(22.5 deg) px; the optical axis at pixel index 63.5; u = 63.5 + f X / 0.39,
    v = 63.5 - f Y / 0.39; upscaled pixel index = (u + 0.5) * scale - 0.5."""
    f, depth, h = 64 / math.tan(math.radians(22.5)), 0.39, 0.03
    c, s = math.cos(yaw), math.sin(yaw)

    def img(X, Y):
        return np.array([(63.5 + f * X / depth + 0.5) * scale - 0.5,
                         (63.5 - f * Y / depth + 0.5) * scale - 0.5])
    corners = [img(x + c * a - s * b, y + s * a + c * b) for a, b in
               ((h, h), (-h, h), (-h, -h), (h, -h))]
    return np.array(corners), img(x, y), img


def magenta(im):
    a = np.asarray(im)
    return (a[..., 0] == 255) & (a[..., 1] == 0) & (a[..., 2] == 255)


def near(mask, uv, r=1.5):
    """Any True pixel of mask within r px of the point uv = (u, v)?"""
    vv, uu = np.nonzero(mask)
    return bool(len(uu)) and float(np.min(np.hypot(uu - uv[0], vv - uv[1]))) <= r


def test_draw_square_lands_on_the_cube(easy_shots, tmp_path):
    """--draw with cv-v3: against the pose each record reports, worked out on paper, the
    magenta square's corners are where they must be, every magenta pixel lies within 1 px of
    the square's edges or the tick, the tick points along the reported yaw and not along
    the three other quarter turns, and the rest of the picture is the input upscaled 4x;
    against the TRUE pose the corners sit on the cube's real top face (cv-v3 is ~0.03 mm,
    ~0.05 px here, from the truth)."""
    d = tmp_path / "drawn"
    idx = [0, 1, 4, 7]
    res = run(*[easy_shots["pngs"][i] for i in idx], easy_shots["npy"], "--method", "cv-v3",
              "--draw", d)
    recs = jsonl(res.stdout)
    names = sorted(p.name for p in d.iterdir())
    n = len(idx) + len(POSES)
    assert names[:len(idx)] == [f"{k:06d}_shot{i:02d}.png" for k, i in enumerate(idx)]
    assert names[len(idx)] == f"{len(idx):06d}_shots_0.png" and len(names) == n == len(recs)
    assert f"drew {n}" in res.stderr
    for k, i in enumerate(idx + list(range(len(POSES)))):
        r = recs[k]
        x, y, yaw = r["x_m"], r["y_m"], math.radians(r["yaw_deg"])    # what was reported
        im = Image.open(d / names[k])
        assert im.size == (4 * IMG, 4 * IMG) and im.mode == "RGB"
        m = magenta(im)
        corners, centre, img = paper_top_face(x, y, yaw)
        for c in corners:
            assert near(m, c, 1.0), f"{names[k]}: no square corner at {c}"
        for c in paper_top_face(*POSES[i])[0]:                        # the true cube
            assert near(m, c, 1.5), f"{names[k]}: no square corner at the true {c}"
        # a 2-px line centred on the ideal edge: every magenta pixel centre within 1 px of
        # an edge of the square or of the tick (the record's rounding: < 0.001 px)
        vv, uu = np.nonzero(m)
        pix = np.c_[uu, vv].astype(float)
        segs = [(corners[j], corners[(j + 1) % 4]) for j in range(4)]
        segs.append((centre, img(x + 0.03 * math.cos(yaw), y + 0.03 * math.sin(yaw))))
        dist = np.min([seg_dist(pix, a, b) for a, b in segs], axis=0)
        assert dist.max() <= 1.01, f"{names[k]}: magenta {dist.max():.2f} px off the drawing"
        # the tick: drawn along the reported yaw, not along the other three quarter turns
        for q in range(4):
            a = yaw + q * math.pi / 2
            p = img(x + 0.018 * math.cos(a), y + 0.018 * math.sin(a))
            assert near(m, p) == (q == 0), f"{names[k]}: tick wrong at quarter turn {q}"
        # away from the drawing the picture is the input, each pixel a 4 x 4 block
        up = np.repeat(np.repeat(easy_shots["images"][i], 4, 0), 4, 1)
        assert np.array_equal(np.asarray(im)[~m], up[~m])
    assert not [p for p in d.iterdir() if ".tmp" in p.name]


def seg_dist(p, a, b):
    """Distance of points p (n, 2) from the segment a-b."""
    ab = b - a
    t = np.clip(((p - a) @ ab) / (ab @ ab), 0, 1)
    return np.hypot(*(p - (a + t[:, None] * ab)).T)


def test_draw_marks_undetected(tmp_path):
    p = tmp_path / "grey.png"
    Image.fromarray(np.full((IMG, IMG, 3), 128, np.uint8)).save(p)
    d = tmp_path / "drawn"
    run(p, "--method", "cv-sat", "--draw", d)
    im = np.asarray(Image.open(d / "000000_grey.png"))
    frame = np.zeros(im.shape[:2], bool)
    frame[:4], frame[-4:], frame[:, :4], frame[:, -4:] = True, True, True, True
    assert (im[frame] == (255, 0, 0)).all()                 # a red frame: nothing found
    assert (im[~frame] == 128).all() and not magenta(im).any()


def test_draw_refuses_bad_dirs(shots, tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    for d, words in ((f, "not a directory"), (tmp_path / "no" / "dir", "does not exist"),
                     (shots["dir"], "holds INPUT")):
        res = run(shots["pngs"][0], "--method", "cv-sat", "--draw", d, ok=False)
        assert res.returncode == 2 and words in res.stderr and res.stdout == "", res.stderr


# --- memory: flat in the number of images ------------------------------------------------------
# Starts predict.py and prints its peak RSS (kB) from os.wait4: the kernel's accounting of that
# one child. Run in a fresh small process, because a child's ru_maxrss starts from the memory
# of the process it was forked from (pytest with torch loaded: ~770 MB), even across exec.
RSS_WRAPPER = """import os, subprocess, sys
p = subprocess.Popen(sys.argv[1:], stdout=subprocess.DEVNULL)
_, status, usage = os.wait4(p.pid, 0)
print(os.waitstatus_to_exitcode(status), usage.ru_maxrss)
"""


def peak_rss_mb(*args):
    """Peak resident memory (MB) of one predict.py run, and its stderr."""
    res = subprocess.run([sys.executable, "-c", RSS_WRAPPER, sys.executable, str(PREDICT),
                          *map(str, args), *KEEP_ALL, "--no-progress"], cwd=ROOT,
                         capture_output=True,
                         text=True, timeout=300, check=True)
    code, kb = map(int, res.stdout.split())
    assert code == 0, res.stderr
    return kb / 1024, res.stderr


@pytest.fixture(scope="module")
def many(shots, tmp_path_factory):
    """2 000 PNG files (hard links to the 48 shots) and a 6 000-image .npy, plus a call of
    32 images (two batches) to compare against."""
    d = tmp_path_factory.mktemp("many")
    (d / "pngs").mkdir()
    for i in range(2000):
        os.link(shots["pngs"][i % len(POSES)], d / "pngs" / f"{i:05d}.png")
    np.save(d / "big.npy", np.tile(shots["images"], (125, 1, 1, 1)))
    np.save(d / "small.npy", shots["images"][:32])
    return d


@pytest.mark.parametrize("method", ["cv-sat", "onnx"])
def test_memory_flat_in_number_of_images(many, method):
    """8 000 images (2 000 PNG files and a 6 000-image .npy) must need no more memory than
    32 do, give or take 30 MB, and stay under RSS_BUDGET_MB. Before streaming, this call
    held every decoded image, every record and every touched page of the .npy: 527 MB for
    cv-sat and 861 MB for onnx (54 and 93 MB at 32 images)."""
    if method == "onnx" and not TRAINED_ONNX.exists():
        pytest.skip(f"{TRAINED_ONNX} absent")
    base = ["--method", method, "--threads", "1"]
    small, _ = peak_rss_mb(many / "small.npy", *base)
    big, err = peak_rss_mb(many / "pngs", many / "big.npy", *base, "--out", many / "o.jsonl")
    assert "8000 images" in err and "8000/8000 detected" in err
    assert big <= small + 30 and big <= RSS_BUDGET_MB, \
        f"{method}: {small:.0f} MB at 32 images, {big:.0f} MB at 8000"
