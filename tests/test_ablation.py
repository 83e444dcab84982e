"""Tier 1: the generated README blocks (ablation, robustness, hold-out) match their tracked sources.

The ablation block is rebuilt from the runs' metrics.json through ablation.py, the
robustness block from out/robustness.json; a figure edited by hand in the README, or a run
re-made without regenerating the block, fails here. Neither check imports matplotlib.
"""
import json
import ablation
import holdout
import robustness
from common import OUT_DIR, ROOT
from common import marked_block


def readme():
    return (ROOT / "README.md").read_text()


def test_ablation_block_matches_the_runs():
    rows, field_rows, speed = ablation.build()   # every declared run must exist: no partial table
    want = ablation.readme_block(rows, speed, field_rows).strip("\n")
    got = marked_block(readme(), ablation.MARK_BEGIN, ablation.MARK_END)
    assert got == want, "README ablation block is stale: run `python ablation.py --readme`"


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
    got = marked_block(readme(), robustness.MARK_BEGIN, robustness.MARK_END)
    assert got == want, "README robustness block is stale: run `python robustness.py --readme`"


def test_holdout_block_matches_its_json():
    rep = json.loads((OUT_DIR / "holdout.json").read_text())
    want = holdout.readme_block(rep["results"]).strip("\n")
    got = marked_block(readme(), holdout.MARK_BEGIN, holdout.MARK_END)
    assert got == want, "README hold-out block is stale: run `python holdout.py --from-json`"
