"""Tier 1: the generated blocks of FINDINGS.md (ablation, robustness, hold-out) match their
tracked sources.

The ablation block is rebuilt from the runs' metrics.json through analyses/ablation.py, the
robustness block from out/robustness.json, the hold-out block from out/holdout.json; each is
read from the doc its writer writes (ablation.DOC, robustness.DOC, holdout.DOC). A figure
edited by hand in the doc, or a run re-made without regenerating the block, fails here; so
does a missing doc or a missing marker pair. No check imports matplotlib.
"""
import json
from analyses import ablation
from analyses import holdout
from analyses import robustness
import pytest

from common import OUT_DIR, UserError
from infra.doc_blocks import marked_block, write_readme_block
from conftest import ROOT


def block_in(module):
    """The block between module's markers in the doc it writes; a missing doc or marker pair
    fails (the drift check must not turn into a pass)."""
    assert module.DOC.exists(), f"{module.DOC.name} is missing"
    got = marked_block(module.DOC.read_text(), module.MARK_BEGIN, module.MARK_END)
    assert got is not None, f"{module.DOC.name} has no {module.MARK_BEGIN} / {module.MARK_END} pair"
    return got


def test_blocks_live_in_findings():
    for module in (ablation, robustness, holdout):
        assert module.DOC == ROOT / "FINDINGS.md", module.__name__
        assert module.MARK_BEGIN not in (ROOT / "README.md").read_text(), module.__name__


def test_writer_fails_on_missing_doc_or_markers(tmp_path):
    with pytest.raises(UserError, match="not found"):
        write_readme_block("x", ablation.MARK_BEGIN, ablation.MARK_END, tmp_path / "FINDINGS.md")
    p = tmp_path / "FINDINGS.md"
    p.write_text("no markers\n")
    with pytest.raises(UserError, match="ablation:begin"):
        write_readme_block("x", ablation.MARK_BEGIN, ablation.MARK_END, p)
    assert p.read_text() == "no markers\n"


def test_ablation_block_matches_the_runs():
    rows, field_rows, speed = ablation.build()   # every declared run must exist: no partial table
    want = ablation.readme_block(rows, speed, field_rows).strip("\n")
    got = block_in(ablation)
    assert got == want, "FINDINGS.md ablation block is stale: run `python analyses/ablation.py --readme`"


def test_ablation_json_matches_the_runs():
    tracked = json.loads((OUT_DIR / "ablation.json").read_text())
    # compared as JSON text: one-seed rows carry NaN sds, and NaN != NaN as floats
    rows, field_rows, _ = ablation.build()
    assert json.dumps(json.loads(json.dumps(rows))) == json.dumps(tracked["rows"])
    assert json.dumps(json.loads(json.dumps(field_rows))) == json.dumps(tracked["field_rows"])


def test_deployed_networks_are_the_ablation_choices():
    # predict.py's defaults, the hybrid's start and the ablation's deployed rows name one run
    import methods
    assert methods.PREDICTORS["onnx"].source("hard") == \
        (ablation.DEPLOYED.method, "hard", ablation.DEPLOYED.tag)
    for name in ("onnx", "torch", "hybrid"):
        assert methods.PREDICTORS[name].source("field") == \
            (ablation.FIELD_NET.method, "field", ablation.FIELD_NET.tag or None), name


def test_robustness_block_matches_its_json():
    rep = json.loads((OUT_DIR / "robustness.json").read_text())
    want = robustness.readme_block(rep["columns"], rep["rows"], rep["n_per_column"]).strip("\n")
    got = block_in(robustness)
    assert got == want, "FINDINGS.md robustness block is stale: run `python analyses/robustness.py --readme`"


def test_holdout_block_matches_its_json():
    rep = json.loads((OUT_DIR / "holdout.json").read_text())
    want = holdout.readme_block(rep["results"]).strip("\n")
    got = block_in(holdout)
    assert got == want, "FINDINGS.md hold-out block is stale: run `python analyses/holdout.py --from-json`"
