"""Tier 1: the quick start's per-commit sample of a large tracked set, and its check.

  * quick_sample (infra/quick_sample.py): distinct sorted indices, the same for one seed,
    other ones for another seed or another set (so each commit re-checks other images);
  * gen_dataset --quick renders exactly the sampled rows of the full set (a tiny pbr set:
    the subset's images are the full render's rows, byte for byte);
  * sample_check: byte-identical images compared at the same-bytes tolerance, images that
    differ in bytes within the pixel budget (block sums) and then at the re-render
    tolerance, and each fails when it should: a doctored row of the tracked answers, an
    image outside the budget, a lost detection;
  * the doctored-run demo: halving v3's pbr errors on every row but the first 100 keeps
    metrics.json consistent with preds_val.npy (so the tables re-derive), and the sample
    check catches it.
"""
import dataclasses
import json

import numpy as np
import pytest

import common as C
import regimes as R
from infra import files
from infra import quick_sample as Q
from infra import sample_check
from infra import tolerances as T
from conftest import ROOT


def test_quick_sample_is_a_stated_draw():
    a = Q.quick_sample(2000, 100, "pbr/seed0/val", seed=1)
    assert len(a) == len(set(a.tolist())) == 100 and np.all(np.diff(a) > 0)
    assert a.min() >= 0 and a.max() < 2000
    assert np.array_equal(a, Q.quick_sample(2000, 100, "pbr/seed0/val", seed=1))
    assert not np.array_equal(a, Q.quick_sample(2000, 100, "pbr/seed0/val", seed=2))
    assert not np.array_equal(a, Q.quick_sample(2000, 100, "pbr/seed29/val", seed=1))
    # the first 100 rows, the old fixed subset, is not what a commit draws
    assert a.max() > 100
    assert np.array_equal(Q.quick_sample(5, 9, "x", seed=1), np.arange(5))
    with pytest.raises(C.UserError):
        Q.quick_sample(0, 3, "x", seed=1)


def test_quick_sample_seed_follows_the_commit(monkeypatch):
    import subprocess
    monkeypatch.delenv(Q.QUICK_SEED_ENV, raising=False)
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True,
                          text=True).stdout.strip()
    if not head:
        pytest.skip("not a git checkout")
    assert Q.quick_sample_seed() == int(head[:16], 16)
    monkeypatch.setenv(Q.QUICK_SEED_ENV, head)            # a commit's hash: its sample
    assert Q.quick_sample_seed() == int(head[:16], 16)
    monkeypatch.setenv(Q.QUICK_SEED_ENV, "1234")
    assert Q.quick_sample_seed() == 1234
    monkeypatch.setenv(Q.QUICK_SEED_ENV, "not-a-seed")
    with pytest.raises(C.UserError, match=Q.QUICK_SEED_ENV):
        Q.quick_sample_seed()


def test_quick_renders_the_sampled_rows(tmp_path, monkeypatch):
    pytest.importorskip("mitsuba")
    import gen_dataset
    small = dataclasses.replace(R.REGISTRY["pbr"], quick_val=2, n_val=5,
                                pbr=dataclasses.replace(R.REGISTRY["pbr"].pbr, spp=4))
    monkeypatch.setitem(R.REGISTRY, "pbr", small)
    monkeypatch.setenv(Q.QUICK_SEED_ENV, "7")
    d, _ = gen_dataset.generate("pbr", data_dir=tmp_path / "q", progress=False, quick=True)
    meta = json.loads((d / "meta.json").read_text())
    want = Q.quick_sample(5, 2, Q.quick_salt("pbr", 0), seed=7)
    assert meta["quick"] and meta["quick_indices"] == want.tolist() and meta["quick_of"] == 5
    assert not (d / "train_images.npy").exists()
    full, _ = gen_dataset.generate("pbr", 0, 5, data_dir=tmp_path / "f", progress=False)
    a, la, _ = C.load_split("pbr", "val", tmp_path / "q")
    b, lb, _ = C.load_split("pbr", "val", tmp_path / "f")
    assert Q.image_sha256(a) == [Q.image_sha256(b)[i] for i in want]
    assert np.array_equal(la, lb[want])


def _sample(tmp_path, n=6, rows=(1, 3, 4)):
    rng = np.random.default_rng(0)
    full = rng.integers(0, 255, (n, 32, 32, 3), dtype=np.uint8)
    files.write_json_atomic(Q.val_sha256_path("pbr", tmp_path), {"sha256": Q.image_sha256(full)})
    files.save_npz_atomic(Q.val_blocks_path("pbr", tmp_path),
                          {"block_sums": Q.image_block_sums(full)})
    meta = {"quick": True, "quick_indices": list(rows), "quick_of": n, "seed": 0}
    return full, meta


def test_sample_check_on_paper(tmp_path):
    full, meta = _sample(tmp_path)
    rows = np.array(meta["quick_indices"])
    smp = sample_check.sample_of("pbr", full[rows], meta, len(full), tmp_path)
    assert smp.failures == () and smp.same.all() and "byte-identical" in smp.line
    # one image a few levels off in a few pixels (another CPU): within the budget, said
    near = full[rows].copy()
    near[1, :3, 0, 0] = np.where(near[1, :3, 0, 0] < 255, near[1, :3, 0, 0] + 1, 254)
    smp = sample_check.sample_of("pbr", near, meta, len(full), tmp_path)
    assert smp.failures == () and smp.same.tolist() == [True, False, True]
    assert "1 of 3 sampled images differ in bytes" in smp.line and smp.line.startswith("pbr val")
    # a block changed past the budget: not the same picture
    far = full[rows].copy()
    far[2, :16, :16, 1] = 0
    far[2, 0, 0, 1] = 255
    smp2 = sample_check.sample_of("pbr", far, meta, len(full), tmp_path)
    assert len(smp2.failures) == 1 and f"image {rows[2]}" in smp2.failures[0]
    # answers: the same-bytes tolerance where the bytes agree, the re-render one elsewhere
    tracked = np.column_stack([np.linspace(-0.05, 0.05, 6), np.zeros(6), np.full(6, 0.3)])
    fresh = tracked[rows].copy()
    assert sample_check.compare_preds("x", tracked, fresh, smp) == []
    fresh[1, 0] += 0.5 * T.TOL_RERENDER_XY_M      # the re-rendered image: inside its tolerance
    assert sample_check.compare_preds("x", tracked, fresh, smp) == []
    fresh[0, 0] += 2 * T.TOL_PRED_XY_M            # a byte-identical image: outside
    bad = sample_check.compare_preds("x", tracked, fresh, smp)
    assert len(bad) == 1 and "byte-identical image 1" in bad[0]
    assert sample_check.compare_preds("x", tracked, fresh, smp, network=True) == []
    lost = tracked[rows].copy()
    lost[2] = np.nan
    assert "detections differ" in sample_check.compare_preds("x", tracked, lost, smp)[0]
    yaw = tracked[rows].copy()
    yaw[0, 2] += np.pi / 2                         # the same square: no yaw error
    assert sample_check.compare_preds("x", tracked, yaw, smp) == []


def test_hashes_of_another_set_are_refused(tmp_path):
    full, meta = _sample(tmp_path)
    with pytest.raises(C.UserError, match="drawn from 6"):
        sample_check.sample_of("pbr", full[:3], meta, 7, tmp_path)


def test_doctored_pbr_rows_are_caught(tmp_path):
    """The demo: v3's pbr errors halved on rows 100-1999, metrics.json re-derived from the
    doctored answers. The figures agree with the answers (preds_check passes), and a sample
    drawn per commit reaches the doctored rows, where the re-made answers disagree."""
    from tools import check_claims
    run = ROOT / "runs" / "cv_v3_pbr"
    tracked = np.load(run / "preds_val.npy")
    true = check_claims.val_labels("pbr", len(tracked), 0)
    doctored = tracked.copy()
    doctored[100:, :2] = true[100:, :2] + 0.5 * (tracked[100:, :2] - true[100:, :2])
    m = C.pose_metrics(doctored, true)
    assert m["median_xy_mm"] < 0.75 * json.loads((run / "metrics.json").read_text())["median_xy_mm"]
    # the per-commit sample: any commit's draws nearly all doctored rows
    rows = Q.quick_sample(len(tracked), R.get("pbr").quick_val, Q.quick_salt("pbr", 0), seed=12345)
    smp = sample_check.Sample("pbr", rows, np.ones(len(rows), bool), (), "")
    # v3 re-made on the real images gives the tracked answers: stand in for it with them
    bad = sample_check.compare_preds("cv_v3_pbr", doctored, tracked[rows], smp)
    assert bad and "|xy - tracked|" in bad[0]
    assert sample_check.compare_preds("cv_v3_pbr", tracked, tracked[rows], smp) == []


def test_preds_check_ties_figures_to_answers(tmp_path):
    """A tracked metrics.json must be what its preds_val.npy scores to: a figure doctored
    alone, or a row doctored alone, fails naming the run."""
    import shutil

    from tools import check_claims
    import methods
    exp = [(methods.METHODS["cv_v3"], "pbr", None)]
    run = tmp_path / "cv_v3_pbr"
    shutil.copytree(ROOT / "runs" / "cv_v3_pbr", run)
    assert check_claims.preds_check(tmp_path, None, exp) == []
    m = json.loads((run / "metrics.json").read_text())
    m["p95_xy_mm"] = 0.299
    (run / "metrics.json").write_text(json.dumps(m))
    bad = check_claims.preds_check(tmp_path, None, exp)
    assert len(bad) == 1 and "cv_v3_pbr" in bad[0] and "p95_xy_mm" in bad[0]
    shutil.copy(ROOT / "runs" / "cv_v3_pbr" / "metrics.json", run / "metrics.json")
    p = np.load(run / "preds_val.npy")
    p[7, 0] += 0.01                                 # one answer 10 mm off: the mean moves
    np.save(run / "preds_val.npy", p)
    assert any("mean_xy_mm" in b for b in check_claims.preds_check(tmp_path, None, exp))


def test_a_miss_need_only_stay_a_miss_where_the_bytes_moved(tmp_path):
    """A tracked answer far from the truth (a wrong basin) may move on a re-rendered image,
    but must stay a miss; on byte-identical images, and for hits, the tolerances hold."""
    full, meta = _sample(tmp_path)
    rows = np.array(meta["quick_indices"])
    smp = sample_check.Sample("pbr", rows, np.array([True, False, False]), (), "")
    true = np.zeros((3, 3))
    tracked = np.zeros((6, 3))
    tracked[rows[1], 0] = 0.020                     # a miss, 20 mm off, on a re-rendered image
    fresh = tracked[rows].copy()
    fresh[1, 0] = 0.0215                            # moved 1.5 mm, still a miss: fine
    assert sample_check.compare_preds("x", tracked, fresh, smp, true=true) == []
    assert sample_check.compare_preds("x", tracked, fresh, smp)      # without the truth: held
    fresh[1, 0] = 0.001                             # became a hit: fails
    assert "was a miss" in sample_check.compare_preds("x", tracked, fresh, smp, true=true)[0]
    fresh = tracked[rows].copy()
    fresh[2, 0] += 2 * T.TOL_RERENDER_XY_M          # a hit on a re-rendered image: held
    assert sample_check.compare_preds("x", tracked, fresh, smp, true=true)


def test_re_rendered_answers_are_held_by_their_median_too():
    """On re-rendered images each answer may move up to the tail bound, but their median
    must stay near zero: a method changed on every image (v3's errors halved, 6.5e-5 m)
    fails even when no image is byte-identical."""
    n = 40
    rows = np.arange(n)
    smp = sample_check.Sample("pbr", rows, np.zeros(n, bool), (), "")
    tracked = np.column_stack([np.linspace(-0.05, 0.05, n), np.zeros(n), np.full(n, 0.3)])
    fresh = tracked.copy()
    fresh[:3, 0] += 0.5 * T.TOL_RERENDER_XY_M       # a few tail images: fine
    fresh[3:, 0] += 0.1 * T.TOL_RERENDER_MEDIAN_XY_M
    assert sample_check.compare_preds("x", tracked, fresh, smp) == []
    fresh[:, 0] = tracked[:, 0] + 6.5e-5            # every image moved: the median fails
    bad = sample_check.compare_preds("x", tracked, fresh, smp)
    assert len(bad) == 1 and "median |xy - tracked|" in bad[0]
    few = sample_check.Sample("pbr", rows[:3], np.zeros(3, bool), (), "")
    assert sample_check.compare_preds("x", tracked, fresh[:3], few) == []   # under MEDIAN_MIN_N
