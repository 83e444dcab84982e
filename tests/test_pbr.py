"""Tier 1: the `pbr` regime -- Mitsuba 3's camera is common.py's camera.

What is checked, and against what:
  * the rounded-box mesh on paper: a sharp box's area and volume, outward winding, a
    bevel's area between the box's and the fully rounded limit;
  * the draws: ranges of the spec, the side file's pbr columns, and that the other regimes'
    side files gain no column;
  * the camera, on renders: an emitting square's coverage centroid and area against
    common.project_points and the focal length, and an axis-aligned square's edges (so
    its corner) against the projected corner, to ~0.01 px;
  * v3 (v3.detect.detect_v3 with the regime's response, sRGB: it decodes the image to
    linear intensity before its colour model) on a sharp-edged matte cube rendered at 256
    samples per pixel: <= 0.05 mm (the raw sRGB values fitted as linear too, for
    comparison: the tone curve moves v3's edges);
  * determinism: the same draw re-rendered by a new scene is byte-identical, and a 1- and
    a 2-worker gen_dataset run write the same bytes.
The rendering tests are skipped only when mitsuba cannot be imported. Most of
their cost is Mitsuba's path tracing.
"""
import dataclasses
import math

import numpy as np
import pytest

import common as C
import regimes as R
import render_pbr as P

try:
    import mitsuba  # noqa: F401
    HAVE_MITSUBA = True
except ImportError:
    HAVE_MITSUBA = False
needs_mitsuba = pytest.mark.skipif(not HAVE_MITSUBA, reason="mitsuba is not importable "
                                   "(pip install -r requirements.txt)")
REG = R.get("pbr")


# --- the mesh, on paper ----------------------------------------------------------------------
def _area_volume(V, F):
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum()
    volume = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0     # > 0: outward winding
    return area, volume


def test_rounded_box_on_paper():
    h = C.CUBE_HALF
    V, N, F = P.rounded_box(h, 0.0)
    area, vol = _area_volume(V, F)
    assert np.allclose(np.abs(V), h)                          # every vertex is a corner
    assert area == pytest.approx(6 * (2 * h) ** 2, rel=1e-12)
    assert vol == pytest.approx((2 * h) ** 3, rel=1e-12)      # positive: faces wind outward
    assert np.allclose(np.linalg.norm(N, axis=1), 1.0)
    r = 0.0015
    V, N, F = P.rounded_box(h, r)
    area, vol = _area_volume(V, F)
    b = h - r                                                 # exact rounded box: flat + edges + sphere
    exact = 6 * (2 * b) ** 2 + 12 * (2 * b) * (math.pi * r / 2) + 4 * math.pi * r ** 2
    assert 6 * (2 * b) ** 2 + 12 * (2 * b) * r * math.sqrt(2) < area < exact
    assert area == pytest.approx(exact, rel=1e-3) and vol > 0
    inner = np.clip(V, -b, b)                                 # every vertex at distance r from
    assert np.allclose(np.linalg.norm(V - inner, axis=1), r)  # the shrunk box, along its normal
    assert np.allclose((V - inner) / r, N)
    Vw, _, _ = P.cube_mesh(0.02, -0.01, 0.3, 0.0)
    assert np.allclose(Vw[:, 2].min(), 0.0) and np.allclose(Vw[:, 2].max(), 2 * h)
    corners = C.cube_corners(0.02, -0.01, 0.3)
    assert all(np.min(np.linalg.norm(Vw - c, axis=1)) < 1e-12 for c in corners)


# --- the draws -------------------------------------------------------------------------------
def test_pbr_draws_ranges_and_side_file():
    from gen_dataset import draw_split
    fx = REG.pbr
    assert REG.id == 3 and REG.per_image_streams and (REG.n_train, REG.n_val) == (12000, 2000)
    assert (REG.response, REG.quick_val, REG.fit_regime) == ("srgb", 100, "hard")
    draws = draw_split(REG, 0, "val", 200)
    q = {k: np.array([d["pbr"][k] for d in draws], float) for k in R.PBR_COLUMNS}
    for k in ("light_side_m", "sky", "alpha", "bevel_m", "exposure"):
        lo, hi = getattr(fx, k)
        assert lo <= q[k].min() and q[k].max() <= hi, k
    assert (0.05, 0.40, 0.1, 0.5, 0.05, 0.35, 0.0, 0.0015, 0.85, 1.15) == (
        *fx.light_side_m, *fx.sky, *fx.alpha, *fx.bevel_m, *fx.exposure)
    tex = q["textured"].astype(bool)
    assert 0.35 < tex.mean() < 0.65
    assert np.all(np.isnan(q["texture_contrast"][~tex]))
    assert 0.03 <= np.nanmin(q["texture_contrast"]) and np.nanmax(q["texture_contrast"]) <= 0.12
    # pose and colours are hard's sampler on the per-image stream [seed, 3, split, i]
    rng = np.random.default_rng([0, 3, 1, 7])
    x, y = rng.uniform(-C.XY_RANGE, C.XY_RANGE, 2)
    rng.uniform(0, 2 * math.pi)
    assert (draws[7]["x"], draws[7]["y"]) == (x, y) and draws[7]["cube_rgba"] == R.hard_appearance(rng)[0]
    col = R.params_columns(draws)
    assert np.array_equal(col["pbr_sky"], q["sky"]) and col["pbr_seed"].dtype == np.uint32
    assert np.all(np.isnan(col["pbr_auto_gain"]))          # filled in by gen_dataset
    field = R.params_columns(draw_split(R.get("field"), 0, "val", 3))
    assert not [k for k in field if k.startswith("pbr")]  # the other side files are unchanged
    noise = P.table_noise(draws[0]["key"], 0.08, 0.01)
    assert noise.shape == (R.TEX_SIZE,) * 2
    assert (noise.max() - noise.min()) / (noise.max() + noise.min()) == pytest.approx(0.08)


# --- the camera on renders ---------------------------------------------------------------------
@needs_mitsuba
@pytest.mark.parametrize("x, y, yaw", [(0.0, 0.0, 0.0), (0.05, -0.03, 0.0), (-0.06, 0.04, 0.4)])
def test_square_centroid_and_area_match_the_projection(x, y, yaw):
    z = 2 * C.CUBE_HALF                                       # the cube's top-face height
    img = P.render_square(REG.pbr, x, y, z, C.CUBE_HALF, yaw, spp=256)
    v, u = np.mgrid[0:C.IMG, 0:C.IMG]
    a = img.sum()
    pu, pv = C.project_points([x, y, z])
    side = 2 * C.CUBE_HALF * C.focal_px() / (C.CAM_HEIGHT - z)
    assert abs((img * u).sum() / a - pu) < 0.01 and abs((img * v).sum() / a - pv) < 0.01
    assert a == pytest.approx(side ** 2, rel=2e-3)


@needs_mitsuba
@pytest.mark.parametrize("x, y", [(0.03, 0.02), (-0.055, -0.04)])
def test_projected_corner_is_where_the_render_shows_it(x, y):
    # an axis-aligned square: its column (row) coverage profile locates its left and right
    # (top and bottom) edges to a fraction of a pixel; their meeting points are its corners
    z, h = 2 * C.CUBE_HALF, C.CUBE_HALF
    img = P.render_square(REG.pbr, x, y, z, h, 0.0, spp=256)
    corners = C.project_points([[x - h, y + h, z], [x + h, y - h, z]])   # top-left, bottom-right
    for axis, k in ((0, 0), (1, 1)):                                     # columns -> u, rows -> v
        prof = img.sum(axis=axis)
        prof = prof / prof.max()
        J = int(round((corners[0, k] + corners[1, k]) / 2))
        # pixel j covers [j - 0.5, j + 0.5] in index coordinates: coverage sums are lengths
        lo, hi = J + 0.5 - prof[:J + 1].sum(), J + 0.5 + prof[J + 1:].sum()
        assert abs(lo - corners[0, k]) < 0.02 and abs(hi - corners[1, k]) < 0.02, (k, lo, hi, corners)


def _sharp_matte_draws(n=4):
    draws = [R.draw_image(REG, 0, "val", i, geo=C.GEOMETRY) for i in range(n)]
    for d in draws:
        d["pbr"].update(bevel_m=0.0, textured=False)
    return draws


@needs_mitsuba
def test_v3_fits_a_linearised_sharp_matte_render():
    import v3.detect
    from v3.settings import V3Settings
    sc = P.PbrScene(dataclasses.replace(REG.pbr, matte=True, spp=256))
    errs = {"linear": [], "srgb": []}
    for d in _sharp_matte_draws():
        img, _ = sc.render_draw(d)
        true = np.array([[d["x"], d["y"], d["yaw"]]])
        # "linear": v3 told the camera's response (the regime's, sRGB) decodes it before its
        # colour model; "srgb": the raw camera values fitted as if they were linear
        for name, response in (("linear", REG.response), ("srgb", "linear")):
            p = v3.detect.detect_v3(img, V3Settings(response=response))
            assert p is not None, name
            xy, yaw = C.pose_errors(np.array([p]), true)
            errs[name].append((float(xy[0]), float(yaw[0])))
    print("v3 xy mm / yaw deg:", {k: [(round(a, 4), round(b, 4)) for a, b in v] for k, v in errs.items()})
    assert max(e for e, _ in errs["linear"]) <= 0.05
    assert max(e for _, e in errs["linear"]) <= 0.1
    # the tone curve is not the model's: on the sRGB image the edges move (an order more)
    assert np.median([e for e, _ in errs["srgb"]]) > 3 * np.median([e for e, _ in errs["linear"]])


# --- determinism -------------------------------------------------------------------------------
@needs_mitsuba
def test_same_seed_rerenders_byte_identical_and_seed_matters():
    d = R.draw_image(REG, 0, "val", 3, geo=C.GEOMETRY)
    a, ia = P.PbrScene(REG.pbr).render_draw(d)
    sc = P.PbrScene(REG.pbr)
    sc.render_draw(R.draw_image(REG, 0, "val", 5, geo=C.GEOMETRY))           # another image first: no history
    b, ib = sc.render_draw(d)
    assert np.array_equal(a, b) and ia == ib
    d2 = {**d, "pbr": {**d["pbr"], "seed": d["pbr"]["seed"] + 1}}
    c, _ = sc.render_draw(d2)
    # another sampler seed: another noise realisation (64 spp: E|a - c| ~ 2 levels), nothing else
    diff = np.abs(a.astype(int) - c)
    print("seed+1: mean |diff|", diff.mean(), "levels")
    assert not np.array_equal(a, c) and diff.mean() < 4


@needs_mitsuba
def test_worker_count_does_not_change_bytes(tmp_path):
    import json
    from gen_dataset import generate
    one, _ = generate("pbr", 1, 4, seed=0, data_dir=tmp_path / "w1", progress=False, workers=1)
    two, _ = generate("pbr", 1, 4, seed=0, data_dir=tmp_path / "w2", progress=False, workers=2)
    for f in ("train_images.npy", "val_images.npy", "train_labels.npy", "val_labels.npy"):
        assert (one / f).read_bytes() == (two / f).read_bytes(), f
    p1, p2 = np.load(one / "val_params.npz"), np.load(two / "val_params.npz")
    assert set(p1) == set(p2) and all(np.array_equal(p1[k], p2[k], equal_nan=p1[k].dtype.kind == "f")
                                      for k in p1)
    assert np.all(np.isfinite(p1["pbr_auto_gain"])) and np.all(p1["pbr_auto_gain"] > 0)
    meta = json.loads((two / "meta.json").read_text())
    assert meta["render_img_per_s"]["val"] > 0 and meta["mitsuba_variant"] == REG.pbr.variant
    assert meta["record"]["pbr"]["spp"] == 64 and meta["regime_id"] == 3
    images, labels, _ = C.load_split("pbr", "val", tmp_path / "w2")
    assert images.shape == (4, C.IMG, C.IMG, 3) and labels.shape == (4, 5)
