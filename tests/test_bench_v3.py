"""The v3 speed-ups change no answer: the new v3 against the old one (baseline_v3.py as
bench_v3.OLD_COMMIT held it, from git) on renders of hard and field, detection and refine;
the compiled kernels against the NumPy formulas they replaced; the shadow trials' batched
coverage against one hull per trial; the profiler's counts against the Fits it counted;
FINDINGS.md's profile and bench blocks against out/v3_profile.json and out/bench_v3.json; analyses/bench_v3.py end to end at smoke
size (its ratios are its rates' ratios; the score moves no answer); the score's fast paths
(percentile_f32, image_noise's histogram, the one-remap side_support) against np.percentile,
the float median and main before them, bit for bit. Tolerances ~10x the largest differences measured
when this was written (quoted beside each).

    pytest -q tests/test_bench_v3.py
"""
import json
import math
import subprocess

import numpy as np
import pytest

from analyses import bench_v3
from analyses import v3_profile
import v3.band
import v3.detect
import v3.fit
import v3.gauss_newton
import v3.geometry
import v3.profile
import v3.refine
import v3.score
import v3.search
import v3.shadow
from common import ROOT, labels_to_pose, load_split
from infra.git_versions import module_at_commit
from conftest import run_script


def old_module(commit):
    """baseline_v3.py as `commit` held it. A clone without that commit in its history (a
    shallow one: `git fetch --unshallow`) cannot compare against it: skipped, saying so."""
    have = subprocess.run(["git", "cat-file", "-e", f"{commit}^{{commit}}"], cwd=ROOT,
                          capture_output=True).returncode == 0
    if not have:
        pytest.skip(f"commit {commit[:12]} is not in this clone's history (shallow clone?)")
    return module_at_commit("baseline_v3", commit)[0]


@pytest.fixture(scope="module")
def old():
    return old_module(bench_v3.OLD_COMMIT)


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
        a, b = old.detect_v3(im), v3.detect.detect_v3(im)
        assert (a is None) == (b is None)
        if a is not None:
            assert math.hypot(a[0] - b[0], a[1] - b[1]) < 1e-9      # measured <= 1e-12 m
            assert abs(a[2] - b[2]) < 1e-9


def test_new_refine_answers_as_the_old_one(old, renders):
    images, truth = renders["field"]
    rng = np.random.default_rng(0)
    for im, t in zip(images[:8], truth[:8]):
        start = t + np.r_[rng.normal(0, 0.002, 2), rng.normal(0, 0.02)]
        (pa, ia), (pb, ib) = old.refine(im, start), v3.refine.refine(im, start)
        assert math.hypot(pa[0] - pb[0], pa[1] - pb[1]) < 1e-9
        assert ia.diverged == ib.diverged and ia.converged == ib.converged
        assert abs(ia.residual - ib.residual) < 1e-9 * max(ia.residual, 1.0)


def test_blur_cdf_kernel_matches_the_numpy_formula(old):
    rng = np.random.default_rng(1)
    z = rng.normal(0, 3, 4000)
    tab = v3.profile.profile_table(np.abs(rng.normal(size=(4000, 2))), 1.0)
    for tau in (0.0, 1e-4, 0.3, 2.0, 9.0):
        for got, want in zip(v3.profile.blur_cdf(z, tab, tau), old.blur_cdf(z, tab, tau)):
            assert np.abs(got - want).max() < 3e-12                  # measured 2.6e-13
        assert v3.profile.blur_cdf(z, tab, tau, False)[1] is None


@pytest.mark.parametrize("tau", [0.0, 0.5, 2.0])
def test_shadow_trials_match_one_hull_each(old, tau):
    cam = v3.geometry.camera()
    rng = np.random.default_rng(2)
    vv, uu = np.mgrid[0:128, 0:128]
    pix_t = np.stack([uu.ravel(), vv.ravel(), np.ones(uu.size)]).astype(np.float64)
    for _ in range(5):
        pose = np.r_[rng.uniform(-0.07, 0.07, 2), rng.uniform(0, 2 * math.pi)]
        offs = [(r * math.cos(a), r * math.sin(a)) for r in (0.01, 0.025, 0.06)
                for a in rng.uniform(0, 2 * math.pi, 3)] + [(0.02, 0.0)]
        got = v3.shadow.Shadow.outline_coverages(cam, pose, offs, pix_t, tau)
        for G, d in zip(got, offs):
            want = old.Shadow.outline_coverage(cam, pose, d, pix_t, tau)
            assert np.abs(G - want).max() < 2e-7                      # measured 1.5e-8


def test_profiler_counts_what_detection_fitted(renders):
    prof = v3_profile.Profiler(v3_profile.package_modules())   # patches them until restore()
    try:
        for im in renders["field"][0][:3]:
            prof.reset()
            _, cands = v3.detect.detect_full(im)
            fitted = [cd for cd in cands if cd.fit is not None]
            assert prof.calls["fit_model"] == len(fitted) >= 1
            assert prof.calls["gauss_newton_step"] == sum(cd.fit.steps for cd in fitted)
            assert prof.proposed == len(cands)
            assert prof.shadows == sum(cd.fit.shadow is not None for cd in fitted)
            assert all(t >= 0 for t in prof.t.values())
    finally:
        prof.restore()
    assert v3.fit.fit_model.__module__ == "v3.fit" and not hasattr(v3.fit.fit_model, "__wrapped__")


def test_findings_block_is_the_profile_json():
    doc = json.loads(v3_profile.OUT.read_text())
    assert {"before", "after"} <= set(doc["sections"])
    assert v3_profile.block_in_findings() == v3_profile.block(doc).strip("\n")


def test_findings_bench_block_is_the_bench_json():
    res = json.loads(bench_v3.OUT.read_text())
    assert res["old_commit"] == bench_v3.OLD_COMMIT and res["images"]["hard"]["n"] == 500
    assert bench_v3.block_in_findings() == bench_v3.block(res).strip("\n")


def test_bench_end_to_end_at_smoke_size(renders, tmp_path):
    old_module(bench_v3.OLD_COMMIT)          # the bench reads the old v3 from git history
    out = tmp_path / "bench.json"
    run_script("analyses/bench_v3.py", "--data", renders["root"], "--n", 16, "--out", out,
               "--no-progress")
    res = json.loads(out.read_text())
    r = res["img_per_s"]
    assert res["old_commit"] == bench_v3.OLD_COMMIT
    assert res["ratios"]["onnx_over_v3_new_hard"] == pytest.approx(
        r["hard"]["onnx"] / r["hard"]["v3_new"], rel=0.01)
    assert res["ratios"]["onnx_scored_over_v3_new_hard"] == pytest.approx(
        r["hard"]["onnx_scored"] / r["hard"]["v3_new"], rel=0.01)
    assert res["score_ms_per_image"]["v3_new field"] == pytest.approx(
        1000 / r["field"]["v3_new"] - 1000 / r["field"]["v3_new_unscored"], abs=0.01)
    # the score moves no answer: scored and unscored poses of one method are the same
    for k, a in res["agreement_scored_unscored"].items():
        assert a["max_dxy_m"] == 0.0 and a["n_detected_differently"] == 0, k
    assert res["ratios"]["hybrid_new_over_old_field"] == pytest.approx(
        r["field"]["hybrid_new"] / r["field"]["hybrid_old"], rel=0.01)
    for k, a in res["agreement_old_new"].items():
        assert a["max_dxy_m"] < 1e-9 and a["n_detected_differently"] == 0, k
        assert a["n_compared"] == 16


# --- the compiled step, shadow trials and blur grid against the NumPy
# formulas they replaced (kept in v3/ as *_numpy), on band pixels of real renders
def _band_states(renders):
    """(window, band indices, lines, pose, tau) at the true pose of 4 hard and 4 field
    renders, moved by a little so a step has something to do, at two blur widths."""
    cam = v3.geometry.camera()
    out = []
    for regime in ("hard", "field"):
        images, truth = renders[regime]
        for im, t in zip(images[:4], truth[:4]):
            pose = t + np.r_[0.0004, -0.0003, 0.01]
            lines = v3.geometry.Lines(cam, pose)
            for sigma in (0.0, 0.8):
                win = v3.band.make_window(im, lines, sigma)
                out.append((win, win.band(lines, sigma), lines, pose, sigma * sigma))
    return cam, out


def _steps_agree(a, b):
    # measured worst over these states: host build (Xeon, AVX-512) / NUMBA_CPU_NAME=generic
    # (SSE2, no FMA: the kernels' sums round in another order); a wrong term moves them by 1e-6+
    scale = max(np.abs(b.delta).max(), 1e-12)
    assert np.abs(a.delta[:3] - b.delta[:3]).max() < 3e-12 * scale  # 4.2e-13 / 4.5e-13
    assert np.abs(a.delta - b.delta).max() < 3e-11 * scale          # a shadow offset: 7.3e-12 / 6.2e-12
    assert np.abs(a.r - b.r).max() < 1e-10                         # levels; 1.5e-11 / 2.2e-11
    assert np.abs(a.w - b.w).max() < 1e-11                         # 9.9e-13 / 1.4e-12
    # the colour levels reach ~440: relative to them; 1.4e-13 / 3.7e-13
    assert np.abs(a.C - b.C).max() < 1e-12 * np.abs(b.C).max()
    assert a.scale == pytest.approx(b.scale, rel=3e-12)            # 3.3e-13 / 3.0e-13


def test_compiled_gauss_newton_step_matches_the_numpy_step(renders):
    cam, states = _band_states(renders)
    for win, sel, lines, pose, tau in states:
        sh = v3.shadow.Shadow(cam, pose, (0.015, -0.01))
        for kw in (dict(), dict(fit_tau=True), dict(robust=False), dict(shadow=sh),
                   dict(fit_tau=True, shadow=sh)):
            for pix in (1.0, v3.fit.COARSE_PX):
                a = v3.gauss_newton.gauss_newton_step(win, sel, lines, pix, tau, **kw)
                b = v3.gauss_newton.gauss_newton_step_numpy(win, sel, lines, pix, tau, **kw)
                _steps_agree(a, b)
                # the re-weighting from a previous step's weights, once
                a2 = v3.gauss_newton.gauss_newton_step(win, sel, lines, pix, tau, w0=a.w, **kw)
                b2 = v3.gauss_newton.gauss_newton_step_numpy(win, sel, lines, pix, tau, w0=b.w, **kw)
                _steps_agree(a2, b2)
                assert a2.w is not a.w                     # the caller's weights not overwritten


def test_compiled_shadow_trials_match_the_numpy_fits(renders):
    cam, states = _band_states(renders)
    for win, sel, lines, pose, tau in states:
        y, pix_t, grad = win.y[sel], win.pix_t[:, sel], win.grad[sel]
        cov, _ = v3.profile.model_terms(lines, pix_t, 1.0, tau, derivs=False)
        A0, _, _ = v3.gauss_newton.colour_design(cov, grad, lines)
        offs = [(r * math.cos(a), r * math.sin(a)) for r in v3.search.SHADOW_LENGTHS
                for a in np.arange(8) * (math.pi / 4)]
        cov_sh = v3.shadow.Shadow.outline_coverages(cam, pose, offs, pix_t, tau)
        s1, c1 = v3.search.fit_shadows(A0, cov[0], grad, y, cov_sh)
        s2, c2 = v3.search.fit_shadows_numpy(A0, cov[0], grad, y, cov_sh)
        assert np.abs(s1 - s2).max() < 1e-10 * s2.max()              # measured ~1e-14
        assert np.abs(c1 - c2).max() < 1e-7                          # levels; measured ~1e-11
        assert int(np.argmin(s1)) == int(np.argmin(s2))


def test_compiled_blur_grid_matches_the_numpy_grid(renders):
    cam, states = _band_states(renders)
    for win, sel, lines, pose, tau in states:
        y, pix_t, grad = win.y[sel], win.pix_t[:, sel], win.grad[sel]
        a = v3.search.blur_grid_sse(lines, pix_t, grad, y)
        b = v3.search.blur_grid_sse_numpy(lines, pix_t, grad, y)
        assert np.abs(a - b).max() < 1e-10 * b.max()                  # measured ~1e-14
    images, _ = renders["field"]
    for im in images[:4]:
        lines = v3.geometry.Lines(cam, renders["field"][1][0])
        assert v3.search.blur_search(im, lines) == pytest.approx(
            v3.search.blur_search(im, lines, v3.search.blur_grid_sse_numpy), abs=1e-9)


def test_edge_coverages_match_the_numpy_formula(renders):
    """_edge_cov_nb (its shared-edge shortcut included) against argmax + blur_cdf."""
    cam, states = _band_states(renders)
    for win, sel, lines, pose, tau in states:
        pix_t = win.pix_t[:, sel]
        groups = [lines.s_cols, np.arange(4)] + ([[lines.split]] if lines.split is not None
                                                  else [])
        tab = v3.profile.profile_table(lines.nabs, 1.0)
        cov, dcov = v3.profile.edge_coverages(lines.K, groups, tab, pix_t, tau, True, True)
        D = lines.distances(pix_t)
        for c, grp in enumerate(groups):
            grp = np.asarray(grp)
            e = grp[np.argmax(D[grp, 0], axis=0)]
            k = np.arange(pix_t.shape[1])
            G, dG, dT = v3.profile.blur_cdf(-D[e, 0, k], tab[e], tau)
            assert np.abs(cov[c] - G).max() < 1e-12
            assert np.abs(dcov[:, c, :3] + dG[:, None] * D[e, 1:, k]).max() < 1e-9
            assert np.abs(dcov[:, c, 3] - dT).max() < 1e-12


def test_compiled_edge_lines_are_the_numpy_lines():
    """_edge_lines_nb, element by element edge_lines_numpy's formulas: equal to the last bit,
    for the cube's 12 edges and a shadow's hull edges (5 parameters)."""
    cam = v3.geometry.camera()
    rng = np.random.default_rng(3)
    for _ in range(50):
        pose = np.r_[rng.uniform(-0.07, 0.07, 2), rng.uniform(0, 2 * math.pi)]
        pts, dpts = v3.geometry.corners_px(cam, *pose)
        ea, eb = v3.geometry.EDGE_A, v3.geometry.EDGE_B
        args = (pts[ea], pts[eb], dpts[ea], dpts[eb],
                np.broadcast_to(pts[:4].mean(0), (12, 2)))
        for got, want in zip(v3.geometry.edge_lines(*args), v3.geometry.edge_lines_numpy(*args)):
            assert np.array_equal(got, want)
        q = np.concatenate([pts[4:], pts[4:] + rng.normal(0, 3, 2)])
        dq = rng.normal(size=(8, 2, 5))
        h = v3.geometry.hull_order(q)
        e = np.roll(h, -1)
        args = (q[h], q[e], dq[h], dq[e], np.broadcast_to(q.mean(0), (len(h), 2)))
        for got, want in zip(v3.geometry.edge_lines(*args), v3.geometry.edge_lines_numpy(*args)):
            assert np.array_equal(got, want)


def test_compiled_outline_samples_are_the_numpy_samples():
    """The shape check's outline points (_outline_samples_nb): outline_samples_numpy's to the
    last bit, on model hulls and on random polygons with sub-sample edges."""
    cam = v3.geometry.camera()
    rng = np.random.default_rng(4)
    hulls = []
    for _ in range(50):
        pose = np.r_[rng.uniform(-0.08, 0.08, 2), rng.uniform(0, 2 * math.pi)]
        pts, _ = v3.geometry.corners_px(cam, *pose)
        hulls.append(pts[v3.geometry.hull_order(pts)])
    hulls += [rng.uniform(0, 128, (k, 2)) for k in (3, 5, 8)] + [np.array([[5.0, 5.0],
                                                                          [5.2, 5.1],
                                                                          [5.1, 5.3]])]
    for h in hulls:
        h = np.ascontiguousarray(h)
        got, want = v3.detect._outline_samples_nb(h), v3.detect.outline_samples_numpy(h)
        assert got.shape == want.shape and np.array_equal(got, want)


# --- the score's fast paths against the NumPy calls they replaced
def test_percentile_f32_is_numpys_bit_for_bit():
    rng = np.random.default_rng(3)
    for n in list(range(1, 120)) * 5:
        x = (rng.gamma(2.0, 30.0, n) * rng.uniform(0.1, 3.0)).astype(np.float32)
        if rng.uniform() < 0.3:
            x = np.round(x)                               # ties, as steps of flat colour have
        for q in (10, 50, 90, 99):
            assert v3.score.percentile_f32(x, q) == float(np.percentile(x, q)), (n, q)


def test_image_noise_histogram_is_the_median(renders):
    """The uint8 histogram path against the float median it replaced (old module's formula)."""
    rng = np.random.default_rng(4)
    ims = list(renders["field"][0][:4]) + [rng.integers(0, 256, (9, 7, 3), dtype=np.uint8),
                                            np.full((5, 6, 3), 17, np.uint8)]
    for im in ims:
        d = np.diff(np.asarray(im, np.float32), axis=1).ravel()
        want = max(float(np.median(np.abs(d))) / (0.6745 * math.sqrt(2.0)),
                   v3.gauss_newton.SCALE_FLOOR)
        assert v3.score.image_noise(im) == want
        assert v3.score.image_noise(np.asarray(im, np.float32)) == want      # the float path


def _same_but_the_face(a, b):
    """b (score_pose now) is a (before the fast paths) bit for bit in the edge support; its
    shape check is a's, or lower where the top face's outline matched a blob that left a
    shown wall out (v3.score.face_miss) -- and then its score is a's with that miss."""
    assert np.array_equal(a.support, b.support)
    if b.miss == a.miss:
        assert a.score == b.score
        return
    assert b.miss < a.miss
    terms = [a.support.min(), 1 - b.miss / v3.score.MISS_ZERO]
    if a.residual is not None:
        terms.append(1 - a.residual / v3.score.RESIDUAL_ZERO)
    assert b.score == float(np.prod(np.clip(terms, 0.0, 1.0)))


def test_scores_as_before_the_fast_paths(renders):
    """side_support / score_pose against main before the fast paths (commit 1d739e7), bit for bit
    but for the top face's shape check added since (_same_but_the_face): at v3's fits (noise
    from the fit) and at perturbed true poses without a fit (a network's answer: the image's
    noise, the blobs' shape check)."""
    before = old_module("1d739e78bdce4c465940620d9953efc805944d9a")
    rng = np.random.default_rng(5)
    for regime in ("hard", "field"):
        images, truth = renders[regime]
        for im, t in zip(images[:6], truth[:6]):
            i, cands = v3.detect.detect_full(im)
            if i is not None:
                c = cands[i]
                _same_but_the_face(before.score_pose(im, c.fit.pose, c.fit, c.miss),
                                   v3.score.score_pose(im, c.fit.pose, c.fit, c.miss))
            p = t + np.r_[rng.normal(0, 0.003, 2), rng.normal(0, 0.1)]
            _same_but_the_face(before.score_pose(im, p), v3.score.score_pose(im, p))
