"""The detection targets on the seed-17 hold-out (analyses/detection_holdout.py).

  * FINDINGS.md's detection_holdout block is the one analyses/detection_holdout.py writes from
    out/detection_holdout.json, its rates follow from its counts, its thresholds are the ones
    analyses/detection.py chose on train (out/detection.json: none re-chosen), its set is seed 17
    and its "met" column follows from the detection targets;
  * a smoke run on a tiny seed-17 render in a temporary data dir: the script's counts equal
    those worked out here from v3's scored loader directly, and a set of another seed is
    refused in one line (exit 2).

    pytest -q tests/test_detection_holdout.py      # the smoke run renders 2 x 4 images
"""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

import common
from analyses import detection_holdout as dh
from common import HIT_MM, OUT_DIR, ROOT
from infra.doc_blocks import marked_block

REP = OUT_DIR / "detection_holdout.json"


def test_block_matches_json_and_figures_follow():
    rep = json.loads(REP.read_text())
    text = (ROOT / "FINDINGS.md").read_text()
    assert marked_block(text, dh.MARK_BEGIN, dh.MARK_END) == dh.block(rep).strip("\n"), \
        "FINDINGS detection_holdout block drifted: python analyses/detection_holdout.py --from-json"
    # the block sits right after the val detection block
    assert text.index(dh.MARK_BEGIN) > text.index("<!-- detection:end -->")
    assert rep["seed"] == rep["negative_seed"] == dh.SEED == 17 and rep["n"] == 1000
    chosen = json.loads((OUT_DIR / "detection.json").read_text())["rows"]
    assert set(rep["rows"]) == set(chosen)
    for label, r in rep["rows"].items():
        assert r["threshold"] == chosen[label]["threshold"], label      # never re-chosen
        assert r["n_pos"] == r["n_neg"] == rep["n"]
        assert r["false_positive_rate"] == pytest.approx(r["false_positives"] / r["n_neg"], abs=1e-12)
        assert r["recall"] == pytest.approx(r["recalled"] / r["n_pos"], abs=1e-12)
        assert r["recalled"] <= r["within_5mm_any_score_count"] <= r["n_pos"]
        if label in dh.TARGETS:
            fp, rec = dh.TARGETS[label]
            assert r["meets_target"] == (r["false_positives"] <= fp * r["n_neg"]
                                         and (rec is None or r["recalled"] >= rec * r["n_pos"]))
    assert set(dh.TARGETS) <= set(rep["rows"])


def _render(data, variant_args, n):
    subprocess.run([sys.executable, str(ROOT / "gen_dataset.py"), *variant_args, "--seed",
                    str(dh.SEED), "--n", "1", "--n-val", str(n), "--data", str(data),
                    "--no-progress"], check=True, cwd=ROOT, capture_output=True, timeout=300,
                   env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")})


def test_smoke_counts_match_v3_scored_directly(tmp_path):
    n = 4
    data = tmp_path / "data"
    _render(data, ["--regime", "field"], n)
    _render(data, ["--variant", "nocube"], n)
    out = tmp_path / "dh.json"
    r = subprocess.run([sys.executable, str(ROOT / "analyses/detection_holdout.py"), "--data", str(data),
                        "--n", str(n), "--rows", "cv-v3", "--workers", "1", "--out", str(out),
                        "--no-progress"], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    row = json.loads(out.read_text())["rows"]["v3 (silhouette fit)"]
    # the same figures by hand: v3's scored loader, the tracked threshold, common's errors
    import methods
    t = json.loads((OUT_DIR / "detection.json").read_text())["rows"]["v3 (silhouette fit)"]["threshold"]
    predict = methods.PREDICTORS["cv-v3"].load_scored(None, 1, "field")
    images, labels, _ = common.load_split("field", "val", data)
    pose, score = predict(np.asarray(images))
    xy, _ = common.pose_errors(np.asarray(pose, float), common.labels_to_pose(labels))
    recalled = int(np.sum((np.nan_to_num(xy, nan=np.inf) <= HIT_MM) & (np.asarray(score) >= t)))
    neg = predict(np.asarray(common.load_split("nocube", "val", data)[0]))[1]
    assert row["threshold"] == t
    assert row["recalled"] == recalled and row["false_positives"] == int(np.sum(np.asarray(neg) >= t))
    # a set of another seed is no hold-out: one line, exit 2
    meta = data / "field" / "meta.json"
    m = json.loads(meta.read_text())
    m["seed"] = 0
    meta.write_text(json.dumps(m))
    r = subprocess.run([sys.executable, str(ROOT / "analyses/detection_holdout.py"), "--data", str(data),
                        "--n", str(n), "--rows", "cv-v3", "--workers", "1", "--out", str(out),
                        "--no-progress"], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 2 and "seed 0, not 17" in r.stderr and len(r.stderr.strip().splitlines()) == 1
