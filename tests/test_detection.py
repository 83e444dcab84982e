"""No cube: a score and an honest `detected` for every method, and the detection table.

  * every scored loader (methods.Predictor.scored) returns one score in [0, 1] per image;
  * a flat grey image and uniform random noise are `detected: false` for every predict.py
    method at its default threshold (out/detection.json), and a real field image is detected
    and within 5 mm of its label by v3, the hybrid and the field network;
  * nocube is field without the cube: the same draws (every split, every draw field records),
    the same seed streams in meta.json, and a render that equals field's pixel for pixel
    outside the cube's and its shadow's footprint (worked out from the drawn pose and light);
  * the threshold rule picks, on scores worked out on paper, the threshold the docstring says;
  * FINDINGS.md's detection block is the one analyses/detection.py writes from out/detection.json,
    and the table's figures follow from the tracked per-image scores;
  * predict.py --min-score: 0 keeps every answer, 1 turns them into `detected: false`
    records that keep the file name (null pose), out of range is one line and exit 2.
"""
import json
import math
import subprocess
import sys

import cv2
import numpy as np
import pytest

import common
from analyses import detection
from analyses.rows import DETECTION_ROWS
import methods
import regimes
from common import OUT_DIR, ROOT
from infra.doc_blocks import marked_block

GREY_NOISE = None


def grey_and_noise():
    """(2, 128, 128, 3) uint8: a flat mid grey and uniform random noise (seeded)."""
    rng = np.random.default_rng(17)
    return np.stack([np.full((128, 128, 3), 128, np.uint8),
                     rng.integers(0, 256, (128, 128, 3), dtype=np.uint8)])


def field_val(n):
    try:
        images, labels, _ = common.load_split("field", "val")
    except common.UserError as e:
        pytest.skip(str(e))
    return np.asarray(images[:n]), common.labels_to_pose(labels[:n])


def predict(*args, ok=True):
    return subprocess.run([sys.executable, str(ROOT / "predict.py"), *map(str, args),
                           "--no-progress"], capture_output=True, text=True, cwd=ROOT,
                          timeout=600, check=ok)


def jsonl(text):
    return [json.loads(line) for line in text.splitlines()]


def loaded(name, regime="field"):
    p = methods.PREDICTORS[name]
    path = methods.model_path(name, regime)
    if path is not None and not path.exists():
        pytest.skip(f"{path} absent")
    return p.load_scored(path, 1, regime)


@pytest.mark.parametrize("name", list(methods.PREDICTORS))
def test_scores_in_unit_range(name):
    """Every scored loader: one finite score in [0, 1] per image, poses (B, 3), on field
    images, grey and noise."""
    images, _ = field_val(3)
    batch = np.concatenate([images, grey_and_noise()])
    pose, score = loaded(name)(batch)
    assert np.shape(pose) == (5, 3) and np.shape(score) == (5,)
    assert np.all(np.isfinite(score)) and np.all((score >= 0) & (score <= 1)), score


@pytest.mark.parametrize("name", list(methods.PREDICTORS))
def test_grey_and_noise_are_not_detected(tmp_path, name):
    """The reported failure: the hard-trained net returned a confident pose for a flat grey image
    and for noise. At the default threshold no method may detect a cube in either."""
    if not (OUT_DIR / "detection.json").exists():
        pytest.skip("out/detection.json absent")
    model = methods.model_path(name, "field")
    if model is not None and not model.exists():
        pytest.skip(f"{model} absent")
    f = tmp_path / "gn.npy"
    np.save(f, grey_and_noise())
    recs = jsonl(predict(f, "--method", name, "--regime", "field", "--threads", 1).stdout)
    assert [r["detected"] for r in recs] == [False, False], recs
    assert all(r["x_m"] is None and 0.0 <= r["score"] <= 1.0 for r in recs)
    assert [r["input"] for r in recs] == [f"{f}#0", f"{f}#1"]


@pytest.mark.parametrize("name", ["cv-v3", "hybrid", "onnx"])
def test_a_real_field_image_is_detected(tmp_path, name):
    """A field val image with its cube: detected at the default threshold and within 5 mm."""
    images, true = field_val(1)
    model = methods.model_path(name, "field")
    if model is not None and not model.exists():
        pytest.skip(f"{model} absent")
    f = tmp_path / "one.npy"
    np.save(f, images)
    r = jsonl(predict(f, "--method", name, "--regime", "field", "--threads", 1).stdout)[0]
    assert r["detected"] and r["score"] >= detection_threshold(name)
    err = math.hypot(r["x_m"] - true[0, 0], r["y_m"] - true[0, 1]) * 1000
    assert err <= common.HIT_MM, err


def detection_threshold(name):
    import image_inputs as p
    return p.default_min_score(name, methods.model_path(name, "field"))


def test_nocube_draws_are_field_draws():
    """Same regime id and streams, so every draw of every split is field's (NaN-aware: a
    plain table's unused texture period is NaN in both)."""
    import gen_dataset
    nc, f = regimes.get("nocube"), regimes.get("field")
    assert (nc.id, nc.render, nc.camera, nc.appearance, nc.per_image_streams) == \
        (f.id, f.render, f.camera, f.appearance, f.per_image_streams)
    assert nc.cube is False and f.cube is True and "nocube" not in common.REGIMES
    for split in common.SPLITS:
        a = gen_dataset.draw_split(nc, 0, split, 40)
        b = gen_dataset.draw_split(f, 0, split, 40)
        assert repr(a) == repr(b)
        ca, cb = regimes.params_columns(a), regimes.params_columns(b)
        for k in cb:
            assert np.array_equal(ca[k], cb[k], equal_nan=ca[k].dtype.kind == "f"), k


def test_nocube_dataset_meta_matches_field():
    """The rendered sets (when present): the same seed streams, the same draws recorded in the
    side files (the first 1 000 of each split), the record saying the cube is off."""
    try:
        _, _, mn = common.load_split("nocube", "val")
        _, _, mf = common.load_split("field", "val")
    except common.UserError as e:
        pytest.skip(str(e))
    assert mn["seed_streams"] == mf["seed_streams"] and mn["record"]["cube"] is False
    for split in common.SPLITS:
        pn = np.load(common.regime_dir("nocube") / f"{split}_params.npz")
        pf = np.load(common.regime_dir("field") / f"{split}_params.npz")
        n = min(len(pn["light_pos"]), len(pf["light_pos"]), 1000)
        for k in pf.files:
            a, b = pn[k], pf[k]
            if a.ndim and a.shape[0] == len(pn["light_pos"]):
                a, b = a[:n], b[:n]
            assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), k


def cube_and_shadow_mask(d, dilate_px):
    """Pixels the cube or its shadow can touch, from the draw alone: the convex hull of the
    8 cube corners and of their shadows (each corner's ray from the point light to the table,
    z = 0), projected by common.project_points, dilated by dilate_px."""
    corners = common.cube_corners(d["x"], d["y"], d["yaw"])            # (8, 3) world
    L = np.array(d["light_pos"])
    s = L + (corners - L) * (L[2] / (L[2] - corners[:, 2]))[:, None]   # shadow on z = 0
    s[:, 2] = 0.0
    uv = common.project_points(np.vstack([corners, s]))
    mask = np.zeros((common.IMG, common.IMG), np.uint8)
    hull = cv2.convexHull(np.round(uv).astype(np.int32))
    cv2.fillConvexPoly(mask, hull, 1)
    k = 2 * dilate_px + 1
    return cv2.dilate(mask, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))) > 0


def test_nocube_render_is_field_without_the_cube():
    """A render from the same draws: identical to field's outside the cube's and its
    shadow's footprint (dilated by 3 blur sigmas + 3 px for the shadow map's softness),
    different inside it (the cube is gone). Images without JPEG only (its 8 x 8 blocks
    spread any change); two scenes one after the other, never interleaved (each renderer's
    texture upload goes to the GL context current at the time)."""
    import gen_dataset
    f = regimes.get("field")
    draws = [d for d in gen_dataset.draw_split(f, 0, "val", 12) if not d["camera"]["jpeg_quality"]][:4]
    assert len(draws) >= 3
    out = {}
    for cube in (True, False):
        scene = gen_dataset.Scene(common.IMG, f.render, cube=cube)
        try:
            out[cube] = [gen_dataset.render_draw(scene, d) for d in draws]
        finally:
            scene.close()
    for d, a, b in zip(draws, out[True], out[False]):
        diff = (a != b).any(-1)
        allowed = cube_and_shadow_mask(d, int(math.ceil(3 * d["camera"]["blur_px"])) + 3)
        assert diff.sum() > 300, "the cube was not removed"
        assert not (diff & ~allowed).any(), f"{int((diff & ~allowed).sum())} px differ outside"


def test_threshold_rule_on_paper():
    """pos 0.9, 0.8, 0.7 (all hits), neg 0.1, 0.2, 0.75: J = recall - fp is 2/3 on (0.2, 0.7]
    (3/3 - 1/3) and on (0.75, 0.8] (2/3 - 0); the lowest best interval's middle is 0.45."""
    t, fig = detection.choose_threshold(np.array([0.9, 0.8, 0.7]), np.ones(3, bool),
                                        np.array([0.1, 0.2, 0.75]), max_fp=1.0)
    assert t == pytest.approx(0.45)
    assert fig["recall"] == 1.0 and fig["false_positives"] == 1
    # with at most 5 % of the negatives let through (the default), only (0.75, 0.8] is
    # allowed of the two: its middle, 0.775
    t, fig = detection.choose_threshold(np.array([0.9, 0.8, 0.7]), np.ones(3, bool),
                                        np.array([0.1, 0.2, 0.75]))
    assert t == pytest.approx(0.775) and fig["false_positives"] == 0
    # a hit that scored nothing is lost rather than letting every negative in
    t, fig = detection.choose_threshold(np.array([0.0, 0.9, 0.9]), np.ones(3, bool),
                                        np.array([0.0, 0.1, 0.2]))
    assert 0.2 < t <= 0.9 and fig["recall"] == pytest.approx(2 / 3) and fig["false_positives"] == 0


def test_threshold_mix_weighs_each_regime_alike():
    """Two regimes, one of 4 hits scoring 0.6 and one of a single hit scoring 0.3, no negative
    above 0.1: pooled, losing the one would cost 1/5 of recall, but in the mix it is half of
    its regime's weight: J is (1 + 1) / 2 on (0.1, 0.3], (1 + 0) / 2 above, so t = 0.2."""
    t, fig = detection.choose_threshold([np.full(4, 0.6), np.array([0.3])],
                                        [np.ones(4, bool), np.ones(1, bool)], np.array([0.1]))
    assert t == pytest.approx(0.2) and fig["recall"] == 1.0 and fig["n_pos"] == 5


def test_detection_block_matches_its_json():
    path = OUT_DIR / "detection.json"
    if not path.exists():
        pytest.skip("out/detection.json absent")
    rep = json.loads(path.read_text())
    got = marked_block(detection.DOC.read_text(), detection.MARK_BEGIN, detection.MARK_END)
    assert got == detection.readme_block(rep).strip("\n"), \
        "FINDINGS.md detection block is stale: run `python analyses/detection.py --readme`"
    assert list(rep["rows"]) == [r.label for r in DETECTION_ROWS]


def test_detection_table_follows_from_the_scores():
    """Every threshold, train and val figure of out/detection.json, rebuilt from the tracked
    per-image scores (out/detection_scores.npz) by the rule, is the tracked one."""
    if not (OUT_DIR / "detection.json").exists():
        pytest.skip("out/detection.json absent")
    rep = json.loads((OUT_DIR / "detection.json").read_text())
    kept = np.load(OUT_DIR / "detection_scores.npz")
    scores = {k.rsplit("_", 1)[0]: None for k in kept.files}
    scores = {k: (kept[k + "_score"], kept[k + "_hit"]) for k in scores}
    rebuilt = detection.build_table(detection.rows(), scores)
    for label, r in rep["rows"].items():
        for part in ("threshold", "train", "val"):
            assert json.dumps(rebuilt[label][part]) == json.dumps(r[part]), (label, part)
        assert r["train"]["n_pos"] == rep["sizes"]["train"] and r["val"]["n_neg"] == rep["sizes"]["val"]


def test_min_score(tmp_path):
    """--min-score 0 keeps v3's answers on two field images; 1 makes
    every record `detected: false` with its file name kept and a null pose; 1.5 is refused."""
    images, _ = field_val(2)
    f = tmp_path / "two.npy"
    np.save(f, images)
    keep = jsonl(predict(f, "--method", "cv-v3", "--regime", "field", "--min-score", 0).stdout)
    assert [r["detected"] for r in keep] == [True, True]
    none = jsonl(predict(f, "--method", "cv-v3", "--regime", "field", "--min-score", 1).stdout)
    assert all(not r["detected"] and r["x_m"] is None and r["yaw_deg"] is None for r in none)
    assert [r["input"] for r in none] == [f"{f}#0", f"{f}#1"]
    # the scores do not depend on the threshold: the same two numbers both times
    assert [r["score"] for r in none] == [r["score"] for r in keep]
    assert all(r["score"] < 1 for r in none)
    bad = predict(f, "--method", "cv-v3", "--min-score", 1.5, ok=False)
    assert bad.returncode == 2 and bad.stdout == ""
    assert len(bad.stderr.strip().splitlines()) == 1 and "--min-score" in bad.stderr


@pytest.mark.parametrize("kind,size", [("disc", (0.034, 0.0015, 0.0)),
                                       ("mat", (0.035, 0.02, 0.0015)),
                                       ("sphere", (0.02, 0.0, 0.0)),
                                       ("cylinder", (0.03, 0.01, 0.0))])
def test_round_and_flat_objects_fail_v3s_score(kind, size):
    """The reported failure: v3's outline check accepted discs, mats and spheres. One such
    object alone on a field table, no cube, about the cube's size (the disc's area is the
    top face's: r = 2 * 0.03 / sqrt(pi)), saturated so that v1's mask finds it: v3 answers
    (a blob is there) but its score stays under its threshold."""
    if not (OUT_DIR / "detection.json").exists():
        pytest.skip("out/detection.json absent")
    import v3.score
    import gen_dataset
    nc = regimes.get("nocube")
    d = gen_dataset.draw_split(nc, 0, "val", 1)[0]
    d["distractors"] = [{"type": kind, "x": 0.02, "y": -0.01, "yaw": 0.4, "size": size,
                         "rgb": (0.9, 0.2, 0.1)}]
    d["camera"] = None
    scene = gen_dataset.Scene(common.IMG, nc.render, cube=False)
    try:
        img = gen_dataset.render_draw(scene, d)
    finally:
        scene.close()
    pose, verdict = v3.score.score_v3(img)
    assert pose is not None, "v3 found no blob: the object is not what the test is about"
    assert verdict.score < detection_threshold("cv-v3"), (kind, verdict)


def test_detection_script_smoke(tmp_path):
    """analyses/detection.py at smoke size as a user runs it: one row, 6 images per set, into a
    temporary folder; a bad row name is one line and exit 2."""
    from conftest import run_script
    try:
        common.load_split("nocube", "val")
    except common.UserError as e:
        pytest.skip(str(e))
    r = run_script("analyses/detection.py", "--rows", "cv-sat", "--n-train", 6, "--n-val", 6,
                   "--workers", 1, "--out-dir", tmp_path, "--no-progress")
    rep = json.loads((tmp_path / "detection.json").read_text())
    assert list(rep["rows"]) == ["OpenCV saturation (v1)"] and rep["sizes"] == {"train": 6, "val": 6}
    row = rep["rows"]["OpenCV saturation (v1)"]
    assert 0.0 <= row["threshold"] <= 1.0 and row["val"]["n_neg"] == 6
    assert (tmp_path / "detection.png").stat().st_size > 0 and "wrote" in r.stdout
    kept = np.load(tmp_path / "detection_scores.npz")
    cfg = detection.Config(n_train=6, n_val=6)
    assert sorted(kept.files) == sorted(f"r0_{r}_{p}_{x}" for r, p, _ in detection.sets(cfg)
                                        for x in ("score", "hit"))
    assert {(r, p) for r, p, _ in detection.sets(cfg)} >= {(r, p) for r in ("field", "nocube")
                                                           for p in ("train", "val")}
    assert set(row["val_by_regime"]) == {r for r, p, _ in detection.sets(cfg)
                                         if p == "val" and r != "nocube"}
    bad = run_script("analyses/detection.py", "--rows", "nowhere", "--out-dir", tmp_path, check=False)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1


def test_verify_threshold_is_the_verify_rows(tmp_path):
    """default_min_score: a network's own-score row and its --verify row, of the same model,
    give their own thresholds (another scale each); a method without a verify loader refuses
    --verify in one line, exit 2, before any image."""
    import image_inputs
    model = methods.model_path("onnx", "field")
    rel = str(model.resolve().relative_to(ROOT))
    rows = {"own": {"predictor": "onnx", "verify": False, "model": rel, "threshold": 0.9},
            "ver": {"predictor": "onnx", "verify": True, "model": rel, "threshold": 0.4}}
    path = tmp_path / "detection.json"
    path.write_text(json.dumps({"rows": rows}))
    assert image_inputs.default_min_score("onnx", model, path) == 0.9
    assert image_inputs.default_min_score("onnx", model, path, verify=True) == 0.4
    assert image_inputs.default_min_score("torch", model.parent / "final.pt", path,
                                          verify=True) == 0.4
    f = tmp_path / "one.npy"
    np.save(f, field_val(1)[0])
    bad = predict(f, "--method", "cv-v3", "--verify", ok=False)
    assert bad.returncode == 2 and bad.stdout == ""
    assert len(bad.stderr.strip().splitlines()) == 1 and "--verify" in bad.stderr
