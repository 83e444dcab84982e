"""v3's face model (v3/faces.py, V3Settings.face_model): on images drawn from the fit's own
coverages with faces that carry known colour fields, "plane" and "quad" recover the pose
where "flat" is biased; "flat" answers as the code before the face model did, bit for bit,
on hard renders; the ridge keeps a sub-pixel wall from trading its ramp for its edges; the
compiled step matches the NumPy step with the face model's columns.

    pytest -q tests/test_v3_faces.py
"""
import math
import subprocess
import sys

import numpy as np
import pytest

import v3.band
import v3.detect
import v3.faces
import v3.fit
import v3.gauss_newton
import v3.geometry
import v3.profile
from common import IMG, ROOT, UserError, labels_to_pose, load_split
from conftest import run_script
from v3.band import YCC
from v3.settings import V3Settings

YCC_LUMA = YCC[0]

# the commit before the face model: "flat" must answer as its v3 package did
BASE_COMMIT = "37f70c389d88bbfa9b5f2c178d5c3a281bb4a0e4"
TABLE = np.array([90.0, 100.0, 110.0])
TOP = np.array([200.0, 60.0, 40.0])
WALLS = (np.array([120.0, 40.0, 30.0]), np.array([150.0, 50.0, 20.0]))


def faced_image(pose, sigma, wall_ramp=0.0, top_bowl=0.0, size=IMG):
    """The fit's forward model on every pixel (its coverages of S, T and the wall split),
    with colour fields drawn here: a table and a top-face plane (both models have them),
    each wall a ramp of wall_ramp levels per px along its bottom edge from its middle (the
    second wall's falling), the top face minus top_bowl levels per px^2 of squared distance
    from the cube's centre (a highlight). Float RGB, not rounded."""
    cam = v3.geometry.camera(size)
    vv, uu = np.mgrid[0:size, 0:size]
    p = np.stack([uu.ravel(), vv.ravel()]).astype(float)
    lines = v3.geometry.Lines(cam, pose)
    cov, _ = v3.profile.model_terms(lines, np.vstack([p, np.ones(p.shape[1])]), 1.0,
                                    sigma * sigma)
    cov_w = np.maximum(cov[0] - cov[1], 0.0)
    pts = lines.corners
    centre = pts[:4].mean(0)
    d = p - centre[:, None]
    table = TABLE + 0.1 * d[0][:, None]
    top = TOP + 0.3 * d[1][:, None] - top_bowl * (d * d).sum(0)[:, None]
    ramps = []
    for j, w in enumerate(v3.faces.wall_ids(lines)):
        a, b = pts[4 + w], pts[4 + (w + 1) % 4]
        t = (b - a) / np.hypot(*(b - a))
        mid = 0.25 * (a + b + pts[w] + pts[(w + 1) % 4])
        s = (p - mid[:, None]).T @ t
        ramps.append(WALLS[j] + (1 - 2 * j) * wall_ramp * s[:, None])
    wall = ramps[0] if ramps else 0.0
    if lines.split is not None:
        g = (cov[2] if lines.split_first else 1.0 - cov[2])[:, None]
        wall = g * ramps[0] + (1.0 - g) * ramps[1]
    img = (1.0 - cov[0])[:, None] * table + cov[1][:, None] * top + cov_w[:, None] * wall
    return img.reshape(size, size, 3), lines


def px_error(cam, f, pose):
    return float(np.hypot(*(f.pose[:2] - np.asarray(pose)[:2])) * cam.s_top)


def fit(img, pose, face_model, sigma):
    start = np.array(pose) + np.array([1.2e-3, -0.8e-3, math.radians(1.0)])
    return v3.fit.fit_model(img, v3.geometry.camera(IMG), start, max_fine=12, tol_px=0.0,
                            face_model=face_model)


@pytest.mark.parametrize("pose", [(0.052, -0.061, 0.3),     # two walls
                                  (0.07, -0.08, 0.1),       # two walls, wider
                                  (0.09, 0.085, 0.7)])      # one wall
def test_the_faced_models_recover_the_pose_where_flat_is_biased(monkeypatch, pose):
    """Walls with a ramp along them and a top face with a highlight bowl: the flat model
    (one colour per wall, a plane on the top) is pulled off the pose; "plane" + "quad"'s
    fields are the image's own, so without the ridge (which only shrinks them toward
    flat's) their fit lands on the pose to solver precision: the step's Jacobian (each
    pixel's own face colour) is exact. The plane model alone recovers the ramp-only image."""
    cam = v3.geometry.camera(IMG)
    img, _ = faced_image(np.array(pose), 0.7, wall_ramp=4.0, top_bowl=0.15)
    e_flat = px_error(cam, fit(img, pose, "flat", 0.7), pose)
    assert e_flat > 0.01                   # px; measured 0.012-0.028
    monkeypatch.setattr(v3.faces, "FACE_MODELS", {**v3.faces.FACE_MODELS, "both": (
        v3.faces.FACE_MODELS["plane"] + v3.faces.FACE_MODELS["quad"])})
    monkeypatch.setattr(v3.faces, "WALL_RIDGE", 0.0)
    monkeypatch.setattr(v3.faces, "TOP_RIDGE", 0.0)
    f = fit(img, pose, "both", 0.7)
    assert px_error(cam, f, pose) < 1e-6   # px; measured <= 1e-8
    assert abs(f.sigma_px - 0.7) < 1e-6
    ramp, _ = faced_image(np.array(pose), 0.7, wall_ramp=4.0)
    assert px_error(cam, fit(ramp, pose, "plane", 0.7), pose) < 1e-6


@pytest.mark.parametrize("model,ramp,bowl", [("plane", 4.0, 0.0), ("quad", 0.0, 0.15)])
def test_with_the_ridge_the_faced_model_is_no_worse_than_flat(model, ramp, bowl):
    """At the ridge (v3.faces.face_ridge) the fields are shrunk toward flat's, so the fit
    lies between: no further from the pose than flat's (a tenth of a hundredth of a px of
    slack for the robust re-weighting, which the shrunk field's residual changes)."""
    cam = v3.geometry.camera(IMG)
    for pose in ((0.052, -0.061, 0.3), (0.07, -0.08, 0.1), (0.09, 0.085, 0.7)):
        img, _ = faced_image(np.array(pose), 0.7, wall_ramp=ramp, top_bowl=bowl)
        e_flat = px_error(cam, fit(img, pose, "flat", 0.7), pose)
        assert px_error(cam, fit(img, pose, model, 0.7), pose) <= e_flat + 1e-3


def ramp_coefficient(img, pose, ridge, monkeypatch):
    """The plane model's wall-ramp colour coefficients (levels per 16 px, luma) at the true
    pose, from one exact step, with the ridge at `ridge`."""
    monkeypatch.setattr(v3.faces, "WALL_RIDGE", ridge)
    lines = v3.geometry.Lines(v3.geometry.camera(IMG), pose)
    win = v3.band.make_window(img, lines, 0.5)
    st = v3.gauss_newton.gauss_newton_step(win, win.band(lines, 0.5), lines, 1.0, 0.25,
                                           face_model="plane")
    return st.C[-1, 0]


def test_the_ridge_holds_a_sub_pixel_walls_ramp_and_keeps_a_wide_ones(monkeypatch):
    """Walls drawn with a ramp of 4 levels per px (64 per basis unit) along them, on noise:
    a wall under a px wide (a cube near the optical axis) has too few pixels to tell its
    ramp from its colour and its edges, and the ridge holds its ramp below half of what
    was drawn (measured 0.01, 0.82 without the ridge); a wall 5 px wide, the widest this
    camera shows, keeps most of its (above 0.6; measured 0.86)."""
    rng = np.random.default_rng(5)
    ridge = v3.faces.WALL_RIDGE
    drawn = 4.0 * v3.faces.BASIS_PX * (YCC_LUMA @ np.ones(3))     # luma of the ramp
    for pose, lo, hi in (((0.004, 0.034, 0.2), None, 0.5), ((0.09, 0.085, 0.7), 0.6, None)):
        pose = np.array(pose)
        img, lines = faced_image(pose, 0.5, wall_ramp=4.0)
        assert len(lines.walls) == 1
        noisy = img + rng.normal(0.0, 2.0, img.shape)
        free = ramp_coefficient(noisy, pose, 0.0, monkeypatch) / drawn
        held = ramp_coefficient(noisy, pose, ridge, monkeypatch) / drawn
        if hi is not None:
            assert abs(held) < hi and abs(held) < abs(free)
        if lo is not None:
            assert held > lo


def test_the_ridge_keeps_a_sub_pixel_wall_on_its_edges():
    """A cube near the optical axis: its wall is under a px wide. On 8-bit-scale noise,
    the plane model's pose stays within a hundredth of a px of the flat model's."""
    rng = np.random.default_rng(5)
    cam = v3.geometry.camera(IMG)
    pose = np.array((0.004, 0.034, 0.2))
    img, lines = faced_image(pose, 0.5)
    assert len(lines.walls) == 1
    for _ in range(3):
        noisy = img + rng.normal(0.0, 2.0, img.shape)
        a, b = fit(noisy, pose, "flat", 0.5), fit(noisy, pose, "plane", 0.5)
        assert not a.failed and not b.failed
        assert abs(px_error(cam, b, pose) - px_error(cam, a, pose)) < 0.01   # measured 1e-4


def test_unknown_face_model_is_one_user_error():
    lines = v3.geometry.Lines(v3.geometry.camera(IMG), np.array([0.0, 0.0, 0.0]))
    with pytest.raises(UserError):
        v3.faces.face_columns("bumpy", lines, np.ones((4, 3)), np.ones((3, 4)))


@pytest.mark.parametrize("face_model", ["plane", "quad"])
def test_compiled_step_matches_the_numpy_step_with_face_columns(face_model):
    """gauss_newton_step (compiled) against gauss_newton_step_numpy with the face model's
    columns, on a noisy faced image, exact and coarse pixels, with the blur fitted; the
    tolerances are test_bench_v3's (the kernel sums in another order)."""
    rng = np.random.default_rng(1)
    cam = v3.geometry.camera(IMG)
    for pose in ((0.052, -0.061, 0.3), (0.09, 0.085, 0.7)):
        img, lines = faced_image(np.array(pose), 0.6, wall_ramp=3.0, top_bowl=0.05)
        img = img + rng.normal(0.0, 2.0, img.shape)
        lines = v3.geometry.Lines(cam, np.array(pose) + np.array([3e-4, -2e-4, 0.004]))
        win = v3.band.make_window(img, lines, 0.6)
        sel = win.band(lines, 0.6)
        for pix in (1.0, v3.fit.COARSE_PX):
            a = v3.gauss_newton.gauss_newton_step(win, sel, lines, pix, 0.36, True,
                                                  face_model=face_model)
            b = v3.gauss_newton.gauss_newton_step_numpy(win, sel, lines, pix, 0.36, True,
                                                        face_model=face_model)
            scale = max(np.abs(b.delta).max(), 1e-12)
            assert np.abs(a.delta - b.delta).max() < 3e-11 * max(scale, 1.0)
            assert np.abs(a.r - b.r).max() < 1e-10
            assert np.abs(a.C - b.C).max() < 1e-12 * np.abs(b.C).max()


def base_v3(tmp_path_factory):
    """The package v3 as BASE_COMMIT held it, importable as v3_base (its own imports of v3
    pointed at itself). None (skipped) when this clone lacks the commit."""
    have = subprocess.run(["git", "cat-file", "-e", f"{BASE_COMMIT}^{{commit}}"], cwd=ROOT,
                          capture_output=True).returncode == 0
    if not have:
        pytest.skip(f"commit {BASE_COMMIT[:12]} is not in this clone's history")
    root = tmp_path_factory.mktemp("v3_base")
    pkg = root / "v3_base"
    pkg.mkdir()
    names = subprocess.run(["git", "ls-tree", "--name-only", f"{BASE_COMMIT}:v3"], cwd=ROOT,
                           capture_output=True, text=True, check=True).stdout.split()
    for n in names:
        if n.endswith(".py"):
            src = subprocess.run(["git", "show", f"{BASE_COMMIT}:v3/{n}"], cwd=ROOT,
                                 capture_output=True, text=True, check=True).stdout
            src = src.replace("from v3.", "from v3_base.").replace("import v3.", "import v3_base.")
            (pkg / n).write_text(src)
    sys.path.insert(0, str(root))
    try:
        import v3_base.detect
    finally:
        sys.path.remove(str(root))
    return v3_base.detect


@pytest.fixture(scope="module")
def hard_renders(tmp_path_factory):
    d = tmp_path_factory.mktemp("hard_faces")
    run_script("gen_dataset.py", "--regime", "hard", "--seed", 18, "--n", 1, "--n-val", 6,
               "--data", d)
    images, labels, _ = load_split("hard", "val", d)
    return np.asarray(images), labels_to_pose(labels)


def test_flat_is_the_code_before_the_face_model_bit_for_bit(tmp_path_factory, hard_renders):
    """V3Settings' default (face_model "flat") gives the answers the v3 package gave at
    BASE_COMMIT, to the last bit, on hard renders; "plane" gives another answer (it is
    a different model), within the hard regime's accuracy of it."""
    old = base_v3(tmp_path_factory)
    images, truth = hard_renders
    for im, t in zip(images, truth):
        a, b = old.detect_v3(im), v3.detect.detect_v3(im, V3Settings())
        assert a == b
        c = v3.detect.detect_v3(im, V3Settings(face_model="plane"))
        assert math.hypot(c[0] - t[0], c[1] - t[1]) < 3e-4            # m: hard's p95 ~1e-4
