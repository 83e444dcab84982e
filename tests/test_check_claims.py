"""verify.sh's tiers 2 and 3 must be able to fail: a tracked figure that no longer
reproduces, a run directory no registry entry claims, a registered run that is missing, an
ONNX export that disagrees with its checkpoint or is missing, and a predict.py answer with
the wrong number of records each have to turn the check red; untouched runs keep it green.
Tier 3 is exercised in-process on a random-weight soft-argmax run scored on a 32-image val
split, so these tests stay fast.

    pytest -q test_check_claims.py
"""
import copy
import json
import shutil
import subprocess

import pytest

from tools import check_claims as cc
import methods
from conftest import run_script


def metrics(**over):
    m = {"n": 2000, "n_detected": 2000, "median_xy_mm": 0.029, "p95_xy_mm": 0.124,
         "mean_xy_mm": 0.042, "median_yaw_deg": 0.051, "p95_yaw_deg": 0.22,
         "radial_bias_mm": -0.0003}
    return {**m, **over}


def test_identical_figures_pass():
    assert cc.compare("x", metrics(), metrics()) == []


def test_small_figures_are_held_to_a_few_percent():
    # 0.029 -> 0.035 mm is +20 %: well inside an absolute 0.02 mm, and must still fail
    bad = cc.compare("v3", metrics(), metrics(median_xy_mm=0.035))
    assert len(bad) == 1 and "median_xy_mm" in bad[0]
    assert cc.compare("v3", metrics(), metrics(median_xy_mm=0.0295)) == []


def test_large_figures_use_the_absolute_bound():
    assert cc.tolerance("median_xy_mm", 3.24) == 0.02
    assert cc.compare("v1", metrics(median_xy_mm=3.24), metrics(median_xy_mm=3.25)) == []
    assert cc.compare("v1", metrics(median_xy_mm=3.24), metrics(median_xy_mm=3.30)) != []


def test_detection_count_and_size_must_match():
    assert any("detected" in b for b in cc.compare("r", metrics(n_detected=217),
                                                   metrics(n_detected=218)))
    assert "scored 500 val images" in cc.compare("r", metrics(), metrics(n=500))[0]
    one_miss = cc.compare("r", metrics(within_5mm=1.0), metrics(within_5mm=1999 / 2000))
    assert len(one_miss) == 1 and "within_5mm" in one_miss[0]
    assert cc.compare("r", metrics(within_5mm=0.5), metrics(within_5mm=1000 / 2000)) == []


def test_analysis_tree_comparison():
    tracked = {"hard": {"k": 0.9512, "v2_sat": metrics(median_xy_mm=0.671)},
               "bins": [{"n": 51, "median_xy_mm": 0.046}], "runtime_s": 15.5,
               "env": {"cv2": "5.1.0"}, "ratio_median_xy": 7.84, "rng": "numpy"}
    same = json.loads(json.dumps(tracked))
    same.update(runtime_s=99.0, env={})                  # timings and versions are not claims
    assert cc.compare_tree("a", tracked, same) == []
    off = json.loads(json.dumps(tracked))
    off["hard"]["k"] += 0.002
    off["hard"]["v2_sat"]["median_xy_mm"] = 0.70
    off["bins"][0]["n"] = 50
    off["ratio_median_xy"] = 9.0
    del off["rng"]
    bad = cc.compare_tree("a", tracked, off)
    assert [b.split(":")[0] for b in bad] == ["a.bins[0].n", "a.hard.k",
                                              "a.hard.v2_sat.median_xy_mm",
                                              "a.ratio_median_xy", "a.rng"]


def test_analysis_shares_are_counts_and_hand_overs_exact():
    # one image of 2 000 changing side is a mismatch in an analysis too (0.05 % relative)
    tracked = {"slice": {"n": 2000, "within_5mm": 0.989, "median_xy_mm": 0.54}}
    moved = json.loads(json.dumps(tracked))
    moved["slice"]["within_5mm"] = 1979 / 2000
    bad = cc.compare_tree("a", tracked, moved)
    assert len(bad) == 1 and "a.slice.within_5mm" in bad[0]
    assert cc.compare_tree("a", tracked, json.loads(json.dumps(tracked))) == []
    # the hybrid's hand-over counts are compared exactly when tracked
    assert cc.compare("h", metrics(n_searched=19, n_fallback=0),
                      metrics(n_searched=19, n_fallback=0)) == []
    bad = cc.compare("h", metrics(n_searched=19, n_fallback=0),
                     metrics(n_searched=20, n_fallback=0))
    assert len(bad) == 1 and "n_searched" in bad[0]


def _scaled(obj, f):
    """Every float of a JSON tree times f (ints are counts and stay)."""
    if isinstance(obj, dict):
        return {k: _scaled(v, f) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_scaled(v, f) for v in obj]
    return obj * f if isinstance(obj, float) else obj


@pytest.mark.parametrize("fname", [r[1] for r in cc.REPORTS])
def test_a_report_scaled_by_1_3_fails_the_recomputation_check(fname):
    # the doctoring test: out/robustness.json or out/holdout.json with every figure x 1.3 must
    # not pass as what the code recomputes; the recomputation is stood in for by the tracked
    # file itself (identical -> green), the tracked side by the doctored copy
    tracked = json.loads((cc.OUT_DIR / fname).read_text())
    assert cc.compare_tree(fname, tracked, copy.deepcopy(tracked)) == []
    bad = cc.compare_tree(fname, _scaled(tracked, 1.3), tracked)
    cells = sum(1 for b in bad if "median_xy_mm" in b)
    # every median of every cell is off (a NaN median, no detection, stays NaN)
    assert cells >= 10 and any("within_5mm" in b for b in bad), bad[:5]


def test_reports_are_recomputed_by_the_scripts_that_wrote_them():
    # the tracked reports name the run root their script reads, so tier 2 can remake them
    for script, fname, sub, _flag in cc.REPORTS:
        assert (cc.ROOT / script).exists() and (cc.OUT_DIR / fname).exists()
    assert dict((r[1], r[2]) for r in cc.REPORTS)["holdout.json"] == \
        json.loads((cc.OUT_DIR / "holdout.json").read_text())["data"]


# --- the claims: registry <-> runs/ -------------------------------------------------------------
def test_every_registered_pair_is_required_and_every_directory_must_be_claimed(tmp_path):
    (tmp_path / "cv_sat_hard").mkdir()
    (tmp_path / "cv_sat_hard" / "metrics.json").write_text(
        json.dumps({"method": "cv_sat", "regime": "hard"}))
    (tmp_path / "cv_foo_hard").mkdir()
    bad = cc.claim_failures(tmp_path, cc.expected_runs())
    assert bad[0].startswith("runs/cv_foo_hard: no methods.py entry")
    missing = {b.split(":")[0] for b in bad[1:]}
    want = {m.run_dir(r).name for m, r in methods.registered_runs()} - {"cv_sat_hard"}
    assert missing >= want and all("does not exist" in b for b in bad[1:] if
                                   b.split(":")[0] in want)
    # a restriction narrows what is required, not what counts as claimed
    assert cc.claim_failures(tmp_path, cc.expected_runs(["cv_sat"], ["hard"])) == bad[:1]


def test_incomplete_and_mislabelled_runs_fail(tmp_path):
    (tmp_path / "cv_sat_hard").mkdir()
    (tmp_path / "cv_red_hard").mkdir()
    (tmp_path / "cv_red_hard" / "metrics.json").write_text(
        json.dumps({"method": "cv_sat", "regime": "hard"}))
    bad = cc.claim_failures(tmp_path, cc.expected_runs(["cv_sat", "cv_red"], ["hard"]))
    assert len(bad) == 2
    assert "cv_red_hard: metrics.json says method 'cv_sat'" in bad[0]
    assert "cv_sat_hard: run incomplete (no metrics.json)" in bad[1]


def test_declared_variants_are_claimed_and_required(tmp_path, monkeypatch):
    monkeypatch.setattr(methods, "variant_runs", lambda: [("cnn_softargmax", "hard", "s9")])
    (tmp_path / "cnn_softargmax_hard_s8").mkdir()
    exp = cc.expected_runs(["cnn_softargmax"], ["hard"])
    assert [(m.id, r, t) for m, r, t in exp] == [("cnn_softargmax", "hard", None),
                                                 ("cnn_softargmax", "hard", "s9")]
    bad = cc.claim_failures(tmp_path, exp)
    assert bad[0].startswith("runs/cnn_softargmax_hard_s8: no methods.py entry")
    assert any(b.startswith("cnn_softargmax_hard_s9: declared by methods.tracked_runs()")
               and "analyses/ablation.py --commands" in b for b in bad)


# --- tier 2 end to end ----------------------------------------------------------------------
@pytest.fixture(scope="module")
def tiny(tiny_hard_data, tmp_path_factory):
    runs = tmp_path_factory.mktemp("claims") / "runs"
    run_script("baseline_cv.py", "--regime", "hard", "--method", "sat", "--data", tiny_hard_data,
               "--out", runs / "cv_sat_hard", "--no-progress")
    return tiny_hard_data, runs


def tier2(data, runs):
    return run_script("tools/check_claims.py", "--tier", "2", "--runs", runs, "--data", data,
                      "--methods", "cv_sat", "--regimes", "hard", "--skip-analyses", check=False)


def test_tier2_end_to_end_green_then_red(tiny):
    data, runs = tiny
    ok = tier2(data, runs)
    assert ok.returncode == 0 and "1 runs checked, 0 mismatches" in ok.stdout, ok.stdout
    assert "SKIPPED analyses" in ok.stdout
    p = runs / "cv_sat_hard" / "metrics.json"
    m = json.loads(p.read_text())
    p.write_text(json.dumps({**m, "median_xy_mm": m["median_xy_mm"] + 0.1}))
    try:
        bad = tier2(data, runs)
    finally:
        p.write_text(json.dumps(m))
    assert bad.returncode == 1
    assert "MISMATCH cv_sat_hard: median_xy_mm" in bad.stdout


def test_tier2_fails_on_an_unclaimed_run_directory(tiny):
    data, runs = tiny
    stray = runs / "v9_sat_hard"
    shutil.copytree(runs / "cv_sat_hard", stray)
    try:
        bad = tier2(data, runs)
    finally:
        shutil.rmtree(stray)
    assert bad.returncode == 1
    lines = [l for l in bad.stdout.splitlines() if l.startswith("MISMATCH")]
    assert lines == ["MISMATCH runs/v9_sat_hard: no methods.py entry or recipe "
                     "(methods.tracked_runs()) claims it (register the method, declare the "
                     "variant, or remove the directory)"]


# --- tier 3 -----------------------------------------------------------------------------------
def _export(model, path):
    from export_onnx import export
    export(model, path)


@pytest.fixture(scope="module")
def net_run(tiny_hard_data, tmp_path_factory):
    """runs/cnn_softargmax_hard as train.py + export_onnx.py would leave it, for a
    random-weight net scored on the tiny val split."""
    import torch
    from common import labels_to_pose, load_split, ort_outputs, ort_session, outputs_to_pose, \
        pose_metrics
    from model import build_model, model_args, predict_outputs
    run = tmp_path_factory.mktemp("net") / "runs" / "cnn_softargmax_hard"
    run.mkdir(parents=True)
    torch.manual_seed(0)
    args = model_args("softargmax")
    model = build_model("softargmax", **args).eval()
    torch.save({"head": "softargmax", "model_args": args, "state_dict": model.state_dict(),
                "regime": "hard", "epochs": 0, "seed": 0}, run / "final.pt")
    images, labels, _ = load_split("hard", "val", tiny_hard_data)
    true = labels_to_pose(labels)
    m = pose_metrics(outputs_to_pose(predict_outputs(model, images)), true)
    (run / "metrics.json").write_text(json.dumps({"method": "cnn_softargmax", "regime": "hard",
                                                  "head": "softargmax", **m}))
    _export(model, run / "model.onnx")
    om = pose_metrics(outputs_to_pose(ort_outputs(ort_session(run / "model.onnx", 1), images)),
                      true)
    (run / "onnx_report.json").write_text(json.dumps({"regime": "hard", "onnx_metrics": om}))
    return tiny_hard_data, run, model


@pytest.fixture
def net(net_run, tmp_path):
    """A fresh copy of the tiny network run that a test may doctor."""
    data, run, model = net_run
    runs = tmp_path / "runs"
    shutil.copytree(run, runs / run.name)
    # predict.py's default hard network lives in another run (the deployed one): the
    # predict-folder check looks there, so the tiny run stands in for it too
    default = methods.model_path("onnx", runs_dir=runs).parent
    if default.name != run.name:
        shutil.copytree(run, default)
    return data, runs, runs / run.name, model


def tier3(data, runs):
    return cc.tier3(runs, data, 1, cc.expected_runs(["cnn_softargmax"], ["hard"])[:1])


def test_tier3_green_on_an_untouched_run(net):
    data, runs, _, _ = net
    assert tier3(data, runs) == (1, [])


def test_tier3_fails_when_onnx_disagrees_with_torch(net):
    data, runs, run, model = net
    doctored = copy.deepcopy(model)
    state = doctored.state_dict()
    last = [k for k, v in state.items() if v.dtype.is_floating_point and k.endswith("bias")][-1]
    state[last] += 2e-3                         # an export of slightly different weights
    doctored.load_state_dict(state)
    _export(doctored.eval(), run / "model.onnx")
    checked, bad = tier3(data, runs)
    assert checked == 1
    assert any("max |torch - onnx|" in b and "(> 0.0001)" in b for b in bad), bad
    assert bad[0].startswith("cnn_softargmax_hard")


def test_tier3_fails_on_a_missing_export(net):
    data, runs, run, _ = net
    (run / "model.onnx").unlink()
    _, bad = tier3(data, runs)
    assert bad == [f"cnn_softargmax_hard: model.onnx / onnx_report.json missing: export it with "
                   f"`python export_onnx.py --head softargmax --regime hard`"]


def test_tier3_fails_on_a_missing_checkpoint_and_a_changed_figure(net):
    data, runs, run, _ = net
    p = run / "metrics.json"
    m = json.loads(p.read_text())
    p.write_text(json.dumps({**m, "p95_xy_mm": m["p95_xy_mm"] * 1.2}))
    _, bad = tier3(data, runs)
    assert len(bad) == 1 and bad[0].startswith("cnn_softargmax_hard (torch): p95_xy_mm")
    (run / "final.pt").unlink()
    _, bad = tier3(data, runs)
    assert bad == ["cnn_softargmax_hard: final.pt missing: make it with "
                   "`python train.py --recipe seed --seed 0`"]


def test_predict_folder_check_green_then_wrong_record_count(net, monkeypatch):
    data, runs, _, _ = net
    assert cc.predict_folder_check(runs, data, 1) == []
    real = subprocess.run

    def short_answer(cmd, **kw):              # predict.py answering one record short
        r = real(cmd, **kw)
        return subprocess.CompletedProcess(r.args, 0, "".join(r.stdout.splitlines(True)[:-1]),
                                           r.stderr)
    monkeypatch.setattr(cc.subprocess, "run", short_answer)
    assert cc.predict_folder_check(runs, data, 1) == ["predict.py returned 31 records for 32 "
                                                      "val PNGs"]


def test_predict_folder_check_fails_on_other_poses(net, monkeypatch):
    data, runs, _, _ = net
    real = subprocess.run

    def shifted(cmd, **kw):                     # every x moved by 1 cm
        r = real(cmd, **kw)
        recs = [json.loads(l) for l in r.stdout.splitlines()]
        out = "".join(json.dumps({**d, "x_m": d["x_m"] + 0.01}) + "\n" for d in recs)
        return subprocess.CompletedProcess(r.args, 0, out, r.stderr)
    monkeypatch.setattr(cc.subprocess, "run", shifted)
    bad = cc.predict_folder_check(runs, data, 1)
    assert bad and all(b.startswith("predict.py folder:") for b in bad)


def test_variants_come_from_the_recipes(monkeypatch):
    from common import UserError
    monkeypatch.setattr(methods, "tracked_runs", lambda: [
        ("cnn_softargmax", "hard", None), ("cnn_softargmax", "hard", "s1"),
        ("cnn_softargmax", "hard", "s1")])
    # the seed recipe's seed 0 is the registered run itself; a repeated row counts once
    assert methods.variant_runs() == [("cnn_softargmax", "hard", "s1")]
    monkeypatch.setattr(methods, "tracked_runs", lambda: [("cnn_vit", "hard", "x")])
    with pytest.raises(UserError, match="'cnn_vit'"):
        methods.variant_runs()
