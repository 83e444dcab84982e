"""Tier 1: the generated README blocks (ablation, robustness) match their tracked sources.

The ablation block is rebuilt from the runs' metrics.json through ablation.py, the
robustness block from out/robustness.json; a figure edited by hand in the README, or a run
re-made without regenerating the block, fails here. Neither check imports matplotlib.
"""
import json
import ablation
import robustness
from common import OUT_DIR, ROOT
from report import marked_block


def readme():
    return (ROOT / "README.md").read_text()


def test_ablation_block_matches_the_runs():
    rows = ablation.collect()                # every declared run must exist: no partial table
    speed = json.loads((OUT_DIR / "train_speed.json").read_text())
    want = ablation.readme_block(rows, speed).strip("\n")
    got = marked_block(readme(), ablation.MARK_BEGIN, ablation.MARK_END)
    assert got == want, "README ablation block is stale: run `python ablation.py --readme`"


def test_ablation_json_matches_the_runs():
    tracked = json.loads((OUT_DIR / "ablation.json").read_text())
    # compared as JSON text: one-seed rows carry NaN sds, and NaN != NaN as floats
    assert json.dumps(json.loads(json.dumps(ablation.collect()))) == json.dumps(tracked["rows"])


def test_robustness_block_matches_its_json():
    rep = json.loads((OUT_DIR / "robustness.json").read_text())
    want = robustness.readme_block(rep["columns"], rep["rows"], rep["n_per_column"]).strip("\n")
    got = marked_block(readme(), robustness.MARK_BEGIN, robustness.MARK_END)
    assert got == want, "README robustness block is stale: run `python robustness.py --readme`"

