"""Tier 1: the cross-renderer table and the pbr regime's place in the pipeline (issue 16).

  * the doc block "A second renderer" is what renderers.py makes of out/renderers.json, and
    every cell of that JSON is re-scored from its named per-image source (a tracked run's
    preds_val.npy, or out/renderers_preds.npz) against the truth kept there: no data needed;
  * the quick start: reproduce's steps leave pbr's runs out without --train and list them
    with it, a script refuses to write a tracked run from the quick subset, gen_dataset
    --quick renders the first quick_val val images and no train split (a 2-image subset
    here), and check_claims' per-image comparison and hash check fail when they should;
  * the camera response: predict's cv-v3 / hybrid get the regime's, and --regime pbr takes
    hard's deployed network; v3 with the linear response still gives the tracked answers on
    hard and easy (first images, to the per-image tolerance: numba's kernels round per CPU).
"""
import dataclasses
import json

import numpy as np
import pytest

import check_claims
import common as C
import methods
import regimes as R
import renderers
from conftest import ROOT

OUT = ROOT / "out"


def _report():
    path = OUT / "renderers.json"
    if not path.exists():
        pytest.skip("out/renderers.json not made yet (python renderers.py --readme)")
    return json.loads(path.read_text())


def test_renderers_block_matches_its_json():
    rep = _report()
    want = renderers.readme_block(rep["columns"], rep["rows"], rep["n"]).strip("\n")
    got = C.marked_block(renderers.doc_path().read_text(), renderers.MARK_BEGIN, renderers.MARK_END)
    assert got == want, "the renderers block is stale: run `python renderers.py --readme`"


def test_renderers_cells_rescore_from_their_sources():
    rep = _report()
    kept = np.load(OUT / "renderers_preds.npz")
    assert rep["columns"] == list(R.RENDERER_COLUMNS)
    assert [r[0] for r in renderers.rows()] == list(rep["rows"])
    for label, row in rep["rows"].items():
        for c, cell in row["cells"].items():
            src = cell["source"]
            if src.startswith("runs/"):
                pred = np.load(ROOT / src)
            else:
                pred = kept[src.split(":", 1)[1]]
            m = C.pose_metrics(pred, kept[f"truth_{c}"])
            for k in C.SCORING_KEYS:
                assert m[k] == pytest.approx(cell[k], nan_ok=True, abs=1e-12), (label, c, k)
            assert cell["n"] == R.get(c).n_val


def test_quick_start_leaves_pbr_runs_out_and_full_mode_lists_them():
    assert C.quick_regimes() == ["pbr"] and R.get("pbr").quick_val == 100
    quick = [s.split("|")[0] for s in methods.steps(train=False)]
    full = [s.split("|")[0] for s in methods.steps(train=True)]
    for m in ("cv_sat", "cv_v2", "cv_v3", "hybrid"):
        assert f"{m} pbr" not in quick and f"{m} pbr" in full
        assert f"{m} hard" in quick or m == "hybrid"
    v2 = next(s for s in methods.steps(train=True) if s.startswith("cv_v2 pbr|"))
    assert "data/hard/meta.json" in v2           # its k is fitted on hard's train split


def test_a_tracked_run_is_not_written_from_the_quick_subset():
    with pytest.raises(C.UserError, match="quick-start subset"):
        C.tracked_run_dir("cv_v3", "pbr", {"n_val": 100, "quick": True})
    assert C.tracked_run_dir("cv_v3", "pbr", {"n_val": 2000}).name == "cv_v3_pbr"
    assert C.tracked_run_dir("cv_v3", "hard", {"n_val": 2000}).name == "cv_v3_hard"


def test_per_image_comparison_and_hashes_on_paper(tmp_path):
    t = np.array([[0.01, 0.02, 0.3], [np.nan] * 3, [0.03, -0.01, 1.2]])
    assert check_claims.compare_preds("x", np.vstack([t, t]), t.copy()) == []
    off = t.copy()
    off[2, 0] += 2 * check_claims.TOL_PRED_XY_M
    assert "max |xy" in check_claims.compare_preds("x", t, off)[0]
    lost = t.copy()
    lost[0] = np.nan
    assert "detections differ" in check_claims.compare_preds("x", t, lost)[0]
    yaw = t.copy()
    yaw[0, 2] += np.pi / 2                      # the same square: no yaw error
    assert check_claims.compare_preds("x", t, yaw) == []
    imgs = np.random.default_rng(0).integers(0, 255, (3, 4, 4, 3), dtype=np.uint8)
    C.write_json_atomic(C.val_sha256_path("pbr", tmp_path), {"sha256": C.image_sha256(imgs)})
    assert check_claims.hash_failures("pbr", imgs[:2], tmp_path) == []
    bad = imgs[:2].copy()
    bad[1, 0, 0, 0] ^= 1
    assert "1 of its 2" in check_claims.hash_failures("pbr", bad, tmp_path)[0]


def test_quick_subset_renders_first_val_images_only(tmp_path, monkeypatch):
    pytest.importorskip("mitsuba")
    import gen_dataset
    small = dataclasses.replace(R.REGISTRY["pbr"], quick_val=2,
                                pbr=dataclasses.replace(R.REGISTRY["pbr"].pbr, spp=4))
    monkeypatch.setitem(R.REGISTRY, "pbr", small)
    d, _ = gen_dataset.generate("pbr", data_dir=tmp_path, progress=False, quick=True)
    meta = json.loads((d / "meta.json").read_text())
    assert meta["quick"] is True and (meta["n_train"], meta["n_val"]) == (0, 2)
    assert not (d / "train_images.npy").exists()
    with pytest.raises(C.UserError, match="quick-start subset"):
        C.tracked_run_dir("cv_v3", "pbr", meta)
    full, _ = gen_dataset.generate("pbr", 0, 3, data_dir=tmp_path / "f", progress=False)
    a = C.load_split("pbr", "val", tmp_path)[0]
    b = C.load_split("pbr", "val", tmp_path / "f")[0]
    assert C.image_sha256(a) == C.image_sha256(b)[:2]     # the subset is the set's beginning


def test_predict_regime_selects_response_and_network():
    assert methods.model_path("onnx", "pbr") == methods.model_path("onnx", "hard")
    assert methods.model_path("torch", "pbr") == methods.model_path("torch", "hard")
    assert methods.model_path("cv-v2", "pbr").parent.name == "cv_v2_pbr"
    assert methods.model_path("hybrid", "pbr") == methods.model_path("hybrid", "field")
    assert (R.get("hard").response, R.get("field").response, R.get("pbr").response) == \
        ("linear", "linear", "srgb")
    got = {}
    monkey = methods.Predictor("cv-v3", "cv_v3", "baseline_v3:load_cv_v3", response=True)
    for r in ("hard", "pbr"):
        got[r] = monkey.load(None, 1, r).description
    assert got == {"hard": "cv-v3", "pbr": "cv-v3 (srgb response)"}
    assert methods.PREDICTORS["cv-v3"].response and methods.PREDICTORS["hybrid"].response


@pytest.mark.parametrize("regime", ["hard", "easy"])
def test_v3_linear_response_keeps_the_tracked_answers(regime):
    import baseline_v3
    run = ROOT / "runs" / f"cv_v3_{regime}" / "preds_val.npy"
    try:
        images = C.load_split(regime, "val")[0]
    except C.UserError as e:
        pytest.skip(f"needs data/{regime} ({e})")
    want = np.load(run)[:12]
    got = np.array([baseline_v3.detect_v3(np.asarray(im)) for im in images[:12]])
    # the tracked file was made on another CPU: not byte for byte (2e-17 m apart on an AMD
    # EPYC), but within tolerances.TOL_PRED_XY_M / TOL_PRED_YAW, which any change of the
    # method exceeds; the same detections
    assert not np.isnan(want).all()
    assert check_claims.compare_preds(f"cv_v3_{regime}", want, got) == []
