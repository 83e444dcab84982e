"""Issue 18's speed-ups change no answer: the new v3 against the old one (baseline_v3.py as
bench_v3.OLD_COMMIT held it, from git) on renders of hard and field, detection and refine;
the compiled kernels against the NumPy formulas they replaced; the shadow trials' batched
coverage against one hull per trial; the profiler's counts against the Fits it counted;
FINDINGS.md's profile and bench blocks against out/v3_profile.json and out/bench_v3.json; bench_v3.py end to end at smoke
size (its ratios are its rates' ratios). Tolerances ~10x the largest differences measured
when this was written (quoted beside each).

    pytest -q tests/test_bench_v3.py      # ~30 s
"""
import importlib.util
import json
import math

import numpy as np
import pytest

import baseline_v3 as v3
import bench_v3
import v3_profile
from common import ROOT, labels_to_pose, load_split, module_at_commit
from conftest import run_script


@pytest.fixture(scope="module")
def old():
    return module_at_commit("baseline_v3", bench_v3.OLD_COMMIT)[0]


@pytest.fixture(scope="module")
def renders(tmp_path_factory):
    """8 hard and 8 field val renders (seed 18, the bench's own draw), with their labels."""
    d = tmp_path_factory.mktemp("bench18")
    out = {}
    for regime in ("hard", "field"):
        run_script("gen_dataset.py", "--regime", regime, "--seed", 18, "--n", 1, "--n-val", 16,
                   "--data", d)
        images, labels, _ = load_split(regime, "val", d)
        out[regime] = np.asarray(images), labels_to_pose(labels)
    out["root"] = d
    return out


@pytest.mark.parametrize("regime", ["hard", "field"])
def test_new_v3_answers_as_the_old_one(old, renders, regime):
    images, _ = renders[regime]
    for im in images[:8]:
        a, b = old.detect_v3(im), v3.detect_v3(im)
        assert (a is None) == (b is None)
        if a is not None:
            assert math.hypot(a[0] - b[0], a[1] - b[1]) < 1e-9      # measured <= 1e-12 m
            assert abs(a[2] - b[2]) < 1e-9


def test_new_refine_answers_as_the_old_one(old, renders):
    images, truth = renders["field"]
    rng = np.random.default_rng(0)
    for im, t in zip(images[:8], truth[:8]):
        start = t + np.r_[rng.normal(0, 0.002, 2), rng.normal(0, 0.02)]
        (pa, ia), (pb, ib) = old.refine(im, start), v3.refine(im, start)
        assert math.hypot(pa[0] - pb[0], pa[1] - pb[1]) < 1e-9
        assert ia.diverged == ib.diverged and ia.converged == ib.converged
        assert abs(ia.residual - ib.residual) < 1e-9 * max(ia.residual, 1.0)


def test_blur_cdf_kernel_matches_the_numpy_formula(old):
    rng = np.random.default_rng(1)
    z = rng.normal(0, 3, 4000)
    tab = v3.profile_table(np.abs(rng.normal(size=(4000, 2))), 1.0)
    for tau in (0.0, 1e-4, 0.3, 2.0, 9.0):
        for got, want in zip(v3.blur_cdf(z, tab, tau), old.blur_cdf(z, tab, tau)):
            assert np.abs(got - want).max() < 3e-12                  # measured 2.6e-13
        assert v3.blur_cdf(z, tab, tau, False)[1] is None


@pytest.mark.parametrize("tau", [0.0, 0.5, 2.0])
def test_shadow_trials_match_one_hull_each(old, tau):
    cam = v3.camera()
    rng = np.random.default_rng(2)
    vv, uu = np.mgrid[0:128, 0:128]
    pix_t = np.stack([uu.ravel(), vv.ravel(), np.ones(uu.size)]).astype(np.float64)
    for _ in range(5):
        pose = np.r_[rng.uniform(-0.07, 0.07, 2), rng.uniform(0, 2 * math.pi)]
        offs = [(r * math.cos(a), r * math.sin(a)) for r in (0.01, 0.025, 0.06)
                for a in rng.uniform(0, 2 * math.pi, 3)] + [(0.02, 0.0)]
        got = v3.Shadow.outline_coverages(cam, pose, offs, pix_t, tau)
        for G, d in zip(got, offs):
            want = old.Shadow.outline_coverage(cam, pose, d, pix_t, tau)
            assert np.abs(G - want).max() < 2e-7                      # measured 1.5e-8


def test_profiler_counts_what_detection_fitted(renders):
    spec = importlib.util.spec_from_file_location("v3_profiled", ROOT / "baseline_v3.py")
    mod = importlib.util.module_from_spec(spec)          # a copy: the profiler patches it
    spec.loader.exec_module(mod)
    prof = v3_profile.Profiler(mod)
    for im in renders["field"][0][:3]:
        prof.reset()
        _, cands = mod.detect_full(im)
        fitted = [cd for cd in cands if cd.fit is not None]
        assert prof.calls["fit_model"] == len(fitted) >= 1
        assert prof.calls["gauss_newton_step"] == sum(cd.fit.steps for cd in fitted)
        assert prof.proposed == len(cands)
        assert prof.shadows == sum(cd.fit.shadow is not None for cd in fitted)
        assert all(t >= 0 for t in prof.t.values())


def test_findings_block_is_the_profile_json():
    doc = json.loads(v3_profile.OUT.read_text())
    assert {"before", "after"} <= set(doc["sections"])
    assert v3_profile.block_in_findings() == v3_profile.block(doc).strip("\n")


def test_findings_bench_block_is_the_bench_json():
    res = json.loads(bench_v3.OUT.read_text())
    assert res["old_commit"] == bench_v3.OLD_COMMIT and res["images"]["hard"]["n"] == 500
    assert bench_v3.block_in_findings() == bench_v3.block(res).strip("\n")


def test_bench_end_to_end_at_smoke_size(renders, tmp_path):
    out = tmp_path / "bench.json"
    run_script("bench_v3.py", "--data", renders["root"], "--n", 16, "--out", out,
               "--no-progress")
    res = json.loads(out.read_text())
    r = res["img_per_s"]
    assert res["old_commit"] == bench_v3.OLD_COMMIT
    assert res["ratios"]["onnx_over_v3_new_hard"] == pytest.approx(
        r["hard"]["onnx"] / r["hard"]["v3_new"], rel=0.01)
    assert res["ratios"]["hybrid_new_over_old_field"] == pytest.approx(
        r["field"]["hybrid_new"] / r["field"]["hybrid_old"], rel=0.01)
    for k, a in res["agreement_old_new"].items():
        assert a["max_dxy_m"] < 1e-9 and a["n_detected_differently"] == 0, k
        assert a["n_compared"] == 16
