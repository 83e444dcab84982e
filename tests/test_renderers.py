"""Tier 1: the cross-renderer table and the pbr regime's place in the pipeline.

  * the doc block "A second renderer" is what analyses/renderers.py makes of out/renderers.json, and
    every cell of that JSON is re-scored from its named per-image source (a tracked run's
    preds_val.npy, or out/renderers_preds.npz) against the truth kept there: no data needed;
  * the quick start: reproduce's steps leave pbr's runs out without --train and list them
    with it, and a script refuses to write a tracked run from the quick subset (the
    sample itself: tests/test_quick_sample.py);
  * the camera response: predict's cv-v3 / hybrid get the regime's, and --regime pbr takes
    hard's deployed network; v3 with the linear response still gives the tracked answers on
    hard and easy (first images, to the per-image tolerance: numba's kernels round per CPU).
"""
import dataclasses
import json

import numpy as np
import pytest

from tools import check_claims
import common as C
import methods
import regimes as R
from analyses import renderers
from infra import sample_check
from infra.doc_blocks import marked_block
from conftest import ROOT

OUT = ROOT / "out"


def _report():
    path = OUT / "renderers.json"
    if not path.exists():
        pytest.skip("out/renderers.json not made yet (python analyses/renderers.py --readme)")
    return json.loads(path.read_text())


def test_renderers_block_matches_its_json():
    rep = _report()
    want = renderers.readme_block(rep["columns"], rep["rows"], rep["n"]).strip("\n")
    got = marked_block(renderers.doc_path().read_text(), renderers.MARK_BEGIN, renderers.MARK_END)
    assert got == want, "the renderers block is stale: run `python analyses/renderers.py --readme`"


def test_renderers_cells_rescore_from_their_sources():
    rep = _report()
    kept = np.load(OUT / "renderers_preds.npz")
    assert rep["columns"] == list(R.RENDERER_COLUMNS)
    assert [r[0] for r in renderers.rows()] == list(rep["rows"])
    for label, row in rep["rows"].items():
        for c, cell in row["cells"].items():
            if "refused" in cell:       # a network that decodes, on wild's unknown curve: no answers
                assert "decodes a known camera response only" in cell["refused"], (label, c)
                assert R.get(c).response == "estimate", (label, c)
                continue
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
    # every path-traced regime is a quick one: the quick start renders a per-commit sample
    assert C.quick_regimes() == ["pbr", "wild"] and R.get("pbr").quick_val == 100
    quick = [s.split("|")[0] for s in methods.steps(train=False)]
    full = [s.split("|")[0] for s in methods.steps(train=True)]
    for m in ("cv_sat", "cv_v2", "cv_v3", "hybrid"):
        assert f"{m} pbr" not in quick and f"{m} pbr" in full
        assert f"{m} wild" not in quick and f"{m} wild" in full
        assert f"{m} hard" in quick or m == "hybrid"
    v2 = next(s for s in methods.steps(train=True) if s.startswith("cv_v2 pbr|"))
    assert "data/hard/meta.json" in v2           # its k is fitted on hard's train split


def test_a_tracked_run_is_not_written_from_the_quick_subset():
    with pytest.raises(C.UserError, match="quick-start subset"):
        C.tracked_run_dir("cv_v3", "pbr", {"n_val": 100, "quick": True})
    assert C.tracked_run_dir("cv_v3", "pbr", {"n_val": 2000}).name == "cv_v3_pbr"
    assert C.tracked_run_dir("cv_v3", "hard", {"n_val": 2000}).name == "cv_v3_hard"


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
    import v3.detect
    run = ROOT / "runs" / f"cv_v3_{regime}" / "preds_val.npy"
    try:
        images = C.load_split(regime, "val")[0]
    except C.UserError as e:
        pytest.skip(f"needs data/{regime} ({e})")
    want = np.load(run)[:12]
    got = np.array([v3.detect.detect_v3(np.asarray(im)) for im in images[:12]])
    # the tracked file was made on another CPU: not byte for byte (2e-17 m apart on an AMD
    # EPYC), but within tolerances.TOL_PRED_XY_M / TOL_PRED_YAW, which any change of the
    # method exceeds; the same detections
    assert not np.isnan(want).all()
    assert sample_check.compare_preds(f"cv_v3_{regime}", want, got,
                                      sample_check.full_set(regime, len(got))) == []
