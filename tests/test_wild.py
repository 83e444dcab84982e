"""Tier 1: the `wild` regime -- its colour contrast, film curves, draws and a render.

What is checked, and against what:
  * responses.srgb_to_lab against published CIELAB values of the sRGB primaries (Lindbloom's
    calculator, D65) and against OpenCV's own float conversion, an independent implementation;
  * every wild cube is at least WILD_MIN_DELTA_E from its table, by OpenCV's Lab, and the side
    file's wild_delta_e is that difference;
  * every film curve of responses.FILM_CURVES is monotone and maps 0 -> 0 and 1 -> 1, at the
    ends and the middle of its parameter ranges; highlight desaturation lowers the chroma of a
    bright saturated colour, keeps its luminance, and leaves a dark colour as it was;
  * pbr's draws are unchanged by the wild regime's code: images of data/pbr/val_params.npz
    re-drawn (skipped when the pbr set is not on disk);
  * the same key gives the same draw, another image another;
  * the sun's irradiance is what the draw sets, whatever its angular size;
  * a one-image render through gen_dataset writes the wild_* columns (the hard file none).
"""
import math

import numpy as np
import pytest

import common as C
import regimes as R
import responses as S

try:
    import mitsuba  # noqa: F401
    HAVE_MITSUBA = True
except ImportError:
    HAVE_MITSUBA = False
needs_mitsuba = pytest.mark.skipif(not HAVE_MITSUBA, reason="mitsuba is not importable")
REG = R.get("wild")


def _cv2_lab(rgb):
    import cv2
    return cv2.cvtColor(np.asarray(rgb, np.float32).reshape(1, -1, 3), cv2.COLOR_RGB2Lab)[0]


# OpenCV's float RGB -> Lab interpolates its gamma and cube root from tables: on 500 random
# colours a component differs from the exact formulas by up to 0.30, so 0.5 a component, and a
# difference of two colours (two such errors, three components) by up to 1.0 in Delta E
CV2_LAB_TOL = 0.5
CV2_DELTA_E_TOL = 1.0


def test_lab_matches_published_values_and_opencv():
    # Lindbloom's calculator (sRGB, D65, 2 degree observer): red, green, blue, white, grey 0.5
    published = {(1, 0, 0): (53.2408, 80.0925, 67.2032), (0, 1, 0): (87.7347, -86.1827, 83.1793),
                 (0, 0, 1): (32.2970, 79.1875, -107.8602), (1, 1, 1): (100.0, 0.0, 0.0),
                 (0.5, 0.5, 0.5): (53.3890, 0.0, 0.0)}
    for rgb, lab in published.items():
        assert np.allclose(S.srgb_to_lab(np.array(rgb, float)), lab, atol=2e-3), rgb
    x = np.random.default_rng(0).random((500, 3))
    assert np.abs(S.srgb_to_lab(x) - _cv2_lab(x)).max() < CV2_LAB_TOL


def test_wild_draws_keep_the_delta_e_floor_and_record_it():
    draws = [R.draw_image(REG, 0, "train", i, geo=C.GEOMETRY) for i in range(400)]
    cube = np.array([d["cube_rgba"][:3] for d in draws])
    table = np.array([d["table_rgba"][:3] for d in draws])
    de = np.linalg.norm(_cv2_lab(cube) - _cv2_lab(table), axis=1)
    assert de.min() >= R.WILD_MIN_DELTA_E - CV2_DELTA_E_TOL
    col = R.params_columns(draws)
    assert np.abs(col["wild_delta_e"] - de).max() < CV2_DELTA_E_TOL
    assert col["wild_delta_e"].min() >= R.WILD_MIN_DELTA_E            # the floor, exactly
    # any colour: greys (saturation < 0.1), darks (value < 0.25) and bright whites all occur
    mx, mn = cube.max(axis=1), cube.min(axis=1)
    assert ((mx - mn) / mx < 0.1).any() and (mx < 0.25).any() and (mn > 0.85).any()
    # the spec's ranges, and each kind drawn
    w = [d["wild"] for d in draws]
    assert {x["light_kind"] for x in w} == set(R.WILD_LIGHT_KINDS)
    assert {x["table_kind"] for x in w} == set(R.WILD_TABLE_KINDS)
    assert {x["curve"]["kind"] for x in w} == set(S.FILM_KINDS)
    a = col["wild_alpha"]
    assert a.min() >= 0.003 and a.max() <= 0.4 and np.median(a) < 0.05   # log-uniform: median ~0.035
    el = col["wild_sun_elevation_deg"]
    assert np.nanmin(el) >= 20 and np.nanmax(el) <= 85
    assert np.isnan(el[col["wild_light_kind"] == 0]).all()


@pytest.mark.parametrize("kind", S.FILM_KINDS)
def test_film_curves_are_monotone_with_fixed_ends(kind):
    fn, ps = S.FILM_CURVES[kind]
    x = np.linspace(0.0, 1.0, 20001)
    for t in (0.0, 0.5, 1.0):
        kw = {p: lo + t * (hi - lo) for p, (lo, hi) in ps.items()}
        y = fn(x, **kw)
        assert y[0] == pytest.approx(0.0, abs=1e-12) and y[-1] == pytest.approx(1.0, abs=1e-12)
        assert (np.diff(y) > 0).all(), (kind, kw)


def test_s_curves_are_not_power_laws():
    # a toe and a shoulder: the local gamma log(y) / log(x) is not constant along the curve
    x = np.array([0.02, 0.2, 0.9])
    for y in (S.hable(x), S.aces(x)):
        g = np.log(x) / np.log(y)
        assert g.max() - g.min() > 0.2


def test_desaturation_pulls_bright_colours_only():
    bright, dark = np.array([1.0, 0.6, 0.6]), np.array([0.10, 0.02, 0.02])
    out = S.desaturate_highlights(np.stack([bright, dark]), knee=0.3, strength=1.0)
    chroma = lambda lin: np.hypot(*S.srgb_to_lab(S.linear_to_srgb(lin))[..., 1:].T)  # noqa: E731
    # the pull toward grey, by hand: luminance 0.2126 + 0.6 (0.7152 + 0.0722), t = (Y - knee) /
    # (1 - knee), weight t^2; the chroma falls by about that share (Lab is near-linear along a
    # short line toward the grey of the same luminance: 0.05)
    y = 0.2126 + 0.6 * (0.7152 + 0.0722)
    w = ((y - 0.3) / 0.7) ** 2
    assert w > 0.25
    assert chroma(out[0]) / chroma(bright) == pytest.approx(1 - w, abs=0.05)
    # luminance kept (LUMA's weights sum to 1 within 1e-7, the matrix's rounding)
    assert out[0] @ S.LUMA == pytest.approx(bright @ S.LUMA, rel=1e-6)
    assert np.array_equal(out[1], dark)


def test_pbr_draws_are_unchanged():
    try:
        z = np.load(C.regime_dir("pbr") / "val_params.npz")
    except OSError:
        pytest.skip("data/pbr is not rendered")
    import json
    meta = json.loads((C.regime_dir("pbr") / "meta.json").read_text())
    if meta["seed"] != 0:
        pytest.skip("data/pbr is not the seed-0 set")
    reg = R.get("pbr")
    # a quick subset's rows are these images of the full set
    rows = meta.get("quick_indices") or list(range(meta["n_val"]))
    idx = [0, 1, 7, len(rows) // 2, len(rows) - 1]
    draws = [R.draw_image(reg, 0, "val", rows[i], geo=C.GEOMETRY) for i in idx]
    col = R.params_columns(draws)
    assert not any(k.startswith("wild_") for k in col)
    for k in ("cube_rgb", "table_rgb", "light_pos", "light_diffuse", *("pbr_" + c for c in R.PBR_COLUMNS)):
        assert np.array_equal(col[k], z[k][idx], equal_nan=col[k].dtype.kind == "f"), k


def test_same_key_same_draw():
    a = R.draw_image(REG, 5, "val", 3, geo=C.GEOMETRY)
    b = R.draw_image(REG, 5, "val", 3, geo=C.GEOMETRY)
    c = R.draw_image(REG, 5, "val", 4, geo=C.GEOMETRY)
    assert repr(a) == repr(b)            # NaN-safe equality of the whole dict
    assert a["x"] != c["x"] and a["wild"]["seed"] != c["wild"]["seed"]


def test_sun_irradiance_does_not_depend_on_its_size():
    import render_pbr as W
    fx = REG.pbr
    for diam in (1.0, 12.0):
        w = {"sun_elevation_deg": 40.0, "sun_azimuth_deg": 30.0, "sun_diameter_deg": diam}
        pos, side, radiance_per_e = W.sun_light(w, fx)
        assert np.linalg.norm(pos) == pytest.approx(fx.sun_distance_m)
        assert math.degrees(math.asin(pos[2] / np.linalg.norm(pos))) == pytest.approx(40.0)
        # a small square at distance D, facing the point: irradiance L side^2 / D^2 (to
        # O(side^2 / D^2) = 1 % at 12 degrees)
        assert radiance_per_e * side ** 2 / fx.sun_distance_m ** 2 == pytest.approx(1.0, rel=0.02)


@needs_mitsuba
def test_tiny_render_writes_the_wild_columns(tmp_path):
    import gen_dataset
    out, _ = gen_dataset.generate("wild", n_train=1, n_val=1, data_dir=tmp_path, progress=False)
    z = np.load(out / "val_params.npz")
    for k in R.WILD_COLUMNS:
        assert "wild_" + k in z, k
    assert "wild_curve_kind" in z and np.isfinite(z["wild_auto_gain"]).all()
    assert not any(k.startswith("pbr_") for k in z)
    img = np.load(out / "val_images.npy")
    assert img.shape == (1, C.IMG, C.IMG, 3) and img.std() > 1
    hard = R.params_columns([R.draw_image(R.get("hard"), 0, "val", 0,
                                          np.random.default_rng(0), geo=C.GEOMETRY)])
    assert not any(k.startswith("wild_") for k in hard)
