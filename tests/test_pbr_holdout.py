"""Tier 1: the pbr hold-out (analyses/pbr_holdout.py).

  * the FINDINGS.md block is what analyses/pbr_holdout.py makes of out/pbr_holdout.json and the
    val figures of out/renderers.json;
  * the figures are what the tracked per-image answers score to against the hold-out's true
    poses, drawn from its seed without rendering: a doctored figure, or a doctored answer,
    fails naming the row;
  * the seed is fresh: no other set of the repo is drawn with it.
"""
import json
import re
import shutil

import numpy as np

from analyses import pbr_holdout as H
from common import OUT_DIR
from infra.doc_blocks import marked_block


def test_block_is_generated_from_the_tracked_files():
    rep = json.loads((OUT_DIR / "pbr_holdout.json").read_text())
    got = marked_block(H.DOC.read_text(), H.MARK_BEGIN, H.MARK_END)
    assert got is not None and got.strip() == H.readme_block(rep["rows"], H.val_figures()).strip()


def test_figures_are_the_answers_scored(tmp_path):
    for f in ("pbr_holdout.json", "pbr_holdout_preds.npz"):
        shutil.copy(OUT_DIR / f, tmp_path / f)
    assert H.figures_check(tmp_path) == []
    rep = json.loads((tmp_path / "pbr_holdout.json").read_text())
    v3 = "v3 (robust silhouette fit)"
    rep["rows"][v3]["p95_xy_mm"] = 0.299                    # "meets" the 0.30 mm target
    (tmp_path / "pbr_holdout.json").write_text(json.dumps(rep))
    bad = H.figures_check(tmp_path)
    assert len(bad) == 1 and v3 in bad[0] and "p95_xy_mm" in bad[0]
    # and the answers halved towards the truth, the figures re-derived from them: the
    # figures agree, but the answers are no longer what v3 gives (sample_answers_check)
    shutil.copy(OUT_DIR / "pbr_holdout.json", tmp_path / "pbr_holdout.json")
    kept = dict(np.load(tmp_path / "pbr_holdout_preds.npz"))
    true = H.true_poses()
    k = next(k for k in kept if not k.endswith("_label") and str(kept[k + "_label"]) == v3)
    kept[k] = kept[k].copy()
    kept[k][:, :2] = true[:, :2] + 0.5 * (kept[k][:, :2] - true[:, :2])
    np.savez(tmp_path / "pbr_holdout_preds.npz", **kept)
    assert any(v3 in b for b in H.figures_check(tmp_path))


def test_the_holdout_seed_is_used_by_no_other_set():
    import subprocess

    from conftest import ROOT
    listed = subprocess.run(["bash", str(ROOT / "reproduce.sh"), "--list"], cwd=ROOT,
                            capture_output=True, text=True, check=True).stdout
    seeds = {int(s) for s in re.findall(r"--seed (\d+)", listed)}
    assert H.HOLDOUT_SEED in seeds                    # the full mode renders it
    others = [line for line in listed.splitlines()
              if f"--seed {H.HOLDOUT_SEED} " in line and "holdout_pbr" not in line]
    assert others == []
