"""Tier 2's checks of the long analyses (tools/analysis_checks.py) fail on a doctored tracked file.

Each test copies the tracked JSON and its per-image .npz into tmp_path, first asserts the
real check passes on the untouched copy (so a failure below is the doctoring's), then
doctors one figure or one image's row and asserts the same check fails naming the file.
The subset checks are given, as the "re-made" values, the tracked rows of the subset
themselves: what an honest re-run gives within its tolerance. No fits are run.
"""
import json
import shutil

import numpy as np
import pytest

from tools import analysis_checks as ac
from common import OUT_DIR


def _copy(tmp_path, fname):
    for f in (OUT_DIR / fname, (OUT_DIR / fname).with_suffix(".npz")):
        shutil.copy(f, tmp_path / f.name)
    return json.loads((tmp_path / fname).read_text())


def _write(tmp_path, fname, res):
    (tmp_path / fname).write_text(json.dumps(res, indent=2))


def _npz(path):
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def _doctor(res, where, value):
    """Set the value at the key path `where` of a loaded JSON report."""
    d = res
    for k in where[:-1]:
        d = d[k]
    d[where[-1]] = value


# --- (a) the summary re-made from the per-image values --------------------------------------
@pytest.mark.parametrize("where, value", [
    (("gamma", "pbr_train", "estimate_sd_0.5", "median"), 2.20),      # the docs' 2.16
    (("metrics", "hard_train", "linear", "p95_xy_mm"), 0.118),
    (("prior", "chosen_sd"), 0.3),
])
def test_gamma_summary_fails_on_a_doctored_figure(tmp_path, where, value):
    res = _copy(tmp_path, "gamma_estimate.json")
    assert ac.gamma_summary_failures(tmp_path) == []
    _doctor(res, where, value)
    _write(tmp_path, "gamma_estimate.json", res)
    bad = ac.gamma_summary_failures(tmp_path)
    assert bad and all(b.startswith("gamma_estimate.json.") for b in bad)
    assert any(".".join(where) in b for b in bad), bad


@pytest.mark.parametrize("where, value", [
    (("spearman_xy", "bevel_m"), 0.56),                               # the docs' 0.36
    (("blur_bound", "metrics", "1.8", "p95_xy_mm"), 0.299),           # the docs' 0.324
    (("slices", "bevel (mm)", "1-1.5", "median_xy_mm"), 0.150),
    (("blur_bound", "chosen"), 1.2),
])
def test_pbr_breakdown_summary_fails_on_a_doctored_figure(tmp_path, where, value):
    res = _copy(tmp_path, "pbr_breakdown.json")
    assert ac.pbr_breakdown_summary_failures(tmp_path) == []
    _doctor(res, where, value)
    _write(tmp_path, "pbr_breakdown.json", res)
    bad = ac.pbr_breakdown_summary_failures(tmp_path)
    assert bad and all(b.startswith("pbr_breakdown.json.") for b in bad)
    assert any(".".join(where) in b for b in bad), bad


def test_summary_fails_when_the_per_image_values_are_gone(tmp_path):
    _copy(tmp_path, "pbr_breakdown.json")
    (tmp_path / "pbr_breakdown.npz").unlink()
    bad = ac.pbr_breakdown_summary_failures(tmp_path)
    assert len(bad) == 1 and "pbr_breakdown.npz" in bad[0] and "missing" in bad[0]


# --- (b) the subset's per-image values against the tracked rows -----------------------------
def _gamma_fresh(tmp_path):
    """The tracked rows of a subset (pbr's first PBR_K, every 10th of hard), as the
    re-run's .npz would hold them."""
    from analyses import gamma_check
    per = gamma_check.from_npz(_npz(tmp_path / "gamma_estimate.npz"))
    take = {"pbr_train": np.arange(ac.PBR_K), "hard_train": np.arange(0, 500, 10)}
    sub = {s: {k: v[take[s]] for k, v in a.items()} for s, a in per.items()}
    np.savez(tmp_path / "fresh_g.npz", **gamma_check.npz_arrays(sub))
    return tmp_path / "fresh_g.npz"


@pytest.mark.parametrize("key, row, delta", [
    ("pbr_train/estimate_sd_0.5/pred", 3, (2e-5, 0.0, 0.0)),     # a pbr answer 20 um off
    ("pbr_train/estimate_sd_0.5/gamma", 7, 0.05),
    ("hard_train/linear/pred", 20, (0.0, 0.0, 1e-4)),            # a hard yaw, 1e-4 rad
])
def test_gamma_subset_fails_on_a_doctored_row(tmp_path, key, row, delta):
    _copy(tmp_path, "gamma_estimate.json")
    fresh = _gamma_fresh(tmp_path)
    assert ac.gamma_subset_failures(fresh, tmp_path) == []
    per = _npz(tmp_path / "gamma_estimate.npz")
    per[key][row] = per[key][row] + np.array(delta)
    np.savez(tmp_path / "gamma_estimate.npz", **per)
    bad = ac.gamma_subset_failures(fresh, tmp_path)
    assert bad and all(b.startswith("gamma_estimate.json") for b in bad)
    assert any(key.replace("/", " ", 1) in b for b in bad), bad


@pytest.mark.parametrize("key, row, change", [
    ("pred", 5, lambda v: v + np.array([0.0, 3e-5, 0.0])),
    ("sweep/1.8", 0, lambda v: v + np.array([3e-5, 0.0, 0.0])),
    ("sigma", 9, lambda v: v + 0.2),
    ("shadow", 2, lambda v: ~v),
    ("param/pbr_bevel_m", 11, lambda v: v * 0.5),
])
def test_pbr_breakdown_subset_fails_on_a_doctored_row(tmp_path, key, row, change):
    _copy(tmp_path, "pbr_breakdown.json")
    per = _npz(tmp_path / "pbr_breakdown.npz")
    n_all = len(per["true"])
    fresh = {k: (v[:ac.PBR_K] if v.ndim and len(v) == n_all else v) for k, v in per.items()}
    np.savez(tmp_path / "fresh_b.npz", **fresh)
    assert ac.pbr_breakdown_subset_failures(tmp_path / "fresh_b.npz", tmp_path) == []
    per[key][row] = change(per[key][row])
    np.savez(tmp_path / "pbr_breakdown.npz", **per)
    bad = ac.pbr_breakdown_subset_failures(tmp_path / "fresh_b.npz", tmp_path)
    assert bad and all(b.startswith("pbr_breakdown.json") for b in bad)
    assert any(key in b for b in bad), bad


def test_missing_subset_render_is_one_failure_line(tmp_path):
    bad = ac.pbr_train_check(tmp_path, OUT_DIR)
    assert len(bad) == 1 and ac.PBR_SUBSET in bad[0] and "gen_dataset.py --regime pbr" in bad[0]


# --- augment.json ----------------------------------------------------------------------------
@pytest.mark.parametrize("where, value", [
    (("summary", "augmented", "sets", "hard", "median_xy_mm", "mean"), 0.300),
    (("runs", "cnn_softargmax_hard_deploy_s2", "sets", "pbr", "within_5mm"), 0.99),
    (("default_rule", "qualifies"), True),
])
def test_augment_summary_fails_on_a_doctored_figure(tmp_path, where, value):
    res = _copy(tmp_path, "augment.json")
    assert ac.augment_summary_failures(tmp_path) == []
    _doctor(res, where, value)
    _write(tmp_path, "augment.json", res)
    bad = ac.augment_summary_failures(tmp_path)
    assert bad and all(b.startswith("augment.json.") for b in bad)
    assert any(".".join(where) in b for b in bad), bad


@pytest.mark.parametrize("key, row", [("cnn_softargmax_hard_deploy_aug_s1/hard", 30),
                                      ("cnn_softargmax_pbr_ref_s2/pbr_undecoded", 4)])
def test_augment_subset_fails_on_a_doctored_row(tmp_path, key, row):
    _copy(tmp_path, "augment.json")
    per = _npz(tmp_path / "augment.npz")
    idx = {s.split("/", 1)[1]: np.arange(0, 2000, 37) for s in per if s.startswith("true/")}
    fresh = {k: v[idx[k.split("/", 1)[1]]] for k, v in per.items() if not k.startswith("true/")}
    truth = {s: per[f"true/{s}"][i] for s, i in idx.items()}
    assert ac.augment_subset_failures(fresh, idx, truth, tmp_path) == []
    per[key][idx[key.split("/")[1]][row], 0] += 1e-4           # 0.1 mm on one image
    np.savez(tmp_path / "augment.npz", **per)
    bad = ac.augment_subset_failures(fresh, idx, truth, tmp_path)
    assert len(bad) == 1 and bad[0].startswith(f"augment.json {key}:"), bad


# --- detection_holdout.json ------------------------------------------------------------------
@pytest.mark.parametrize("where, value", [
    (("rows", "v3 (silhouette fit)", "recalled"), 999),                   # the docs' 998
    (("rows", "hybrid: field CNN finds, v3 refines", "false_positive_rate"), 0.0),
    (("rows", "CNN centre head (24 k), field-trained", "meets_target"), False),
])
def test_detection_holdout_summary_fails_on_a_doctored_figure(tmp_path, where, value):
    res = _copy(tmp_path, "detection_holdout.json")
    shutil.copy(OUT_DIR / "detection.json", tmp_path / "detection.json")
    assert ac.detection_holdout_summary_failures(tmp_path) == []
    _doctor(res, where, value)
    _write(tmp_path, "detection_holdout.json", res)
    bad = ac.detection_holdout_summary_failures(tmp_path)
    assert bad and all(b.startswith("detection_holdout.json.") for b in bad)
    assert any(".".join(where) in b for b in bad), bad


def test_detection_holdout_subset_fails_on_a_doctored_score(tmp_path):
    _copy(tmp_path, "detection_holdout.json")
    per = _npz(tmp_path / "detection_holdout.npz")
    fresh = ac._det_scores({k: v[:ac.DET_K].copy() for k, v in per.items()})
    assert ac.detection_holdout_subset_failures(fresh, tmp_path) == []
    key = sorted(k for k in per if k.endswith("_score"))[2]
    per[key][17] += 0.01
    np.savez(tmp_path / "detection_holdout.npz", **per)
    bad = ac.detection_holdout_subset_failures(fresh, tmp_path)
    assert len(bad) == 1 and key[:-len("_score")] in bad[0] and "score" in bad[0], bad


# --- camera.json -----------------------------------------------------------------------------
@pytest.mark.parametrize("where, value", [
    (("rows", "right", "median_xy_mm"), 0.10),
    (("rows", "hybrid_right", "scored", "detected_within_5mm_count"), 599),
    (("meets_targets", "detected_within_5mm"), False),
])
def test_camera_summary_fails_on_a_doctored_figure(tmp_path, where, value):
    res = _copy(tmp_path, "camera.json")
    assert ac.camera_summary_failures(tmp_path) == []
    _doctor(res, where, value)
    _write(tmp_path, "camera.json", res)
    bad = ac.camera_summary_failures(tmp_path)
    assert bad and all(b.startswith("camera.json.") for b in bad)
    assert any(".".join(where) in b for b in bad), bad


@pytest.mark.parametrize("key", ["right/pred", "network/pred", "hybrid_right/score"])
def test_camera_subset_fails_on_a_doctored_row(tmp_path, key):
    _copy(tmp_path, "camera.json")
    per = _npz(tmp_path / "camera.npz")
    idx = np.arange(3, 600, 7)
    fresh = {k: v[idx] for k, v in per.items() if k != "true"}
    assert ac.camera_subset_failures(fresh, idx, per["true"][idx], tmp_path) == []
    per[key][idx[5]] = per[key][idx[5]] + 1e-3 * (1.0 if key.endswith("score") else
                                                  np.array([1.0, 0.0, 0.0]))
    np.savez(tmp_path / "camera.npz", **per)
    bad = ac.camera_subset_failures(fresh, idx, per["true"][idx], tmp_path)
    assert len(bad) == 1 and bad[0].startswith(f"camera.json {key}:"), bad
