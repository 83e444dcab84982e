"""Tier 1: the renderer hold-outs (analyses/renderer_holdout.py).

  * each FINDINGS.md block is what analyses/renderer_holdout.py makes of its tracked json and
    the val figures of out/renderers.json;
  * the figures, as returned and with every answer, are what the tracked per-image answers
    and scores make against the hold-out's true poses, drawn from its seed without
    rendering: a doctored figure, answer or score fails naming the row;
  * as returned is every answer with the ones scoring under the threshold taken out;
  * each seed is fresh: no other set of the repo is drawn with it.
"""
import json
import re
import shutil

import numpy as np
import pytest

from analyses import renderer_holdout as H
from common import OUT_DIR, pose_metrics
from infra.doc_blocks import marked_block

TRACKED = [r for r in H.HOLDOUTS if H.paths(r)[0].exists()]


@pytest.mark.parametrize("regime", TRACKED)
def test_block_is_generated_from_the_tracked_files(regime):
    rep = json.loads(H.paths(regime)[0].read_text())
    got = marked_block(H.DOC.read_text(), *H.marks(regime))
    assert got is not None
    assert got.strip() == H.readme_block(regime, rep, H.val_figures(regime)).strip()


def _copy(regime, tmp_path):
    for p in H.paths(regime):
        shutil.copy(p, tmp_path / p.name)
    return H.paths(regime, tmp_path)


@pytest.mark.parametrize("regime", TRACKED)
def test_figures_are_the_answers_scored(regime, tmp_path):
    jpath, npath = _copy(regime, tmp_path)
    assert H.figures_check(regime, tmp_path) == []
    rep = json.loads(jpath.read_text())
    label = next(iter(rep["rows"]))
    rep["rows"][label]["returned"]["within_5mm"] = 0.9999     # "meets" any target
    jpath.write_text(json.dumps(rep))
    bad = H.figures_check(regime, tmp_path)
    assert len(bad) == 1 and label in bad[0] and "returned.within_5mm" in bad[0]
    # the scores raised to pass every threshold: the figures as returned no longer follow
    shutil.copy(H.paths(regime)[0], jpath)
    kept = dict(np.load(npath))
    k = next(k for k, v in kept.items() if k.endswith("_label") and str(v) == label)[:-len("_label")]
    if (kept[k + "_score"] < kept[k + "_threshold"]).any():
        kept[k + "_score"] = np.maximum(kept[k + "_score"], kept[k + "_threshold"])
        np.savez(npath, **kept)
        assert any(label in b and "returned" in b for b in H.figures_check(regime, tmp_path))


def test_returned_drops_what_scores_under_the_threshold():
    true = np.array([[0.0, 0.0, 0.1], [0.01, 0.0, 0.2], [0.02, 0.0, 0.3]])
    pred = true + [0.001, 0.0, 0.0]
    fig = H.row_figures(pred, np.array([0.9, 0.2, 0.5]), 0.5, true)
    assert fig["within_5mm"] == 1.0 and fig["returned"]["n_detected"] == 2
    assert fig["returned"]["within_5mm"] == pytest.approx(2 / 3)
    assert fig["returned"] == pose_metrics(np.array([pred[0], [np.nan] * 3, pred[2]]), true)


def test_each_holdout_seed_is_used_by_no_other_set():
    import subprocess

    from conftest import ROOT
    listed = subprocess.run(["bash", str(ROOT / "reproduce.sh"), "--list"], cwd=ROOT,
                            capture_output=True, text=True, check=True).stdout
    seeds = {int(s) for s in re.findall(r"--seed (\d+)", listed)}
    for r, h in H.HOLDOUTS.items():
        assert h.seed in seeds                    # the full mode renders it
        others = [line for line in listed.splitlines()
                  if f"--seed {h.seed} " in line and f"holdout_{r}" not in line]
        assert others == [], r
