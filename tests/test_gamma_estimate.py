"""The `estimate` camera response: v3 reads a power law's gamma from the
image itself (v3.response.estimate_gamma) and fits in linear intensity through it.

The truth in each test is the curve the test itself encoded a linear image through: an image
drawn from v3's own coverage model with flat colours (no renderer), and MuJoCo renders
(linear by construction). Tolerances are about twice the deviations measured when the
tests were written (the figures beside each). MuJoCo renders 32 images.
"""
import json

import numpy as np
import pytest

import common
import responses
import v3.detect
import v3.geometry
import v3.profile
import v3.response
from common import IMG, UserError, fold_yaw, pose_errors
from conftest import run_script
from v3.settings import V3Settings

POSES = [(0.052, -0.061, 0.3), (-0.07, 0.004, 1.2), (0.004, 0.01, 0.05), (0.031, 0.066, 0.9)]
TABLE = np.array([0.40, 0.40, 0.38])
TOPS = [np.array([0.15, 0.45, 0.80]), np.array([0.70, 0.10, 0.35])]   # three distinct channels


def flat_model_image(pose, top, sigma=0.6, shades=(0.5, 0.3)):
    """v3's coverage model on every pixel, in LINEAR intensity in [0, 1]: a flat table, a
    flat top face, the walls the top's colour times a shade (a white light shades, it does
    not tint), blurred by a Gaussian of width sigma px."""
    cam = v3.geometry.camera(IMG)
    vv, uu = np.mgrid[0:IMG, 0:IMG]
    pix = np.stack([uu.ravel().astype(float), vv.ravel().astype(float), np.ones(IMG * IMG)])
    lines = v3.geometry.Lines(cam, np.array(pose))
    cov, _ = v3.profile.model_terms(lines, pix, 1.0, sigma * sigma)
    cov_s, cov_t = cov[0], cov[1]
    wall = np.broadcast_to(shades[0] * top, (IMG * IMG, 3))
    if lines.split is not None:
        g = cov[2] if lines.split_first else 1.0 - cov[2]
        wall = g[:, None] * shades[0] * top + (1.0 - g[:, None]) * shades[1] * top
    img = ((1 - cov_s)[:, None] * TABLE + cov_t[:, None] * top
           + np.maximum(cov_s - cov_t, 0.0)[:, None] * wall)
    return img.reshape(IMG, IMG, 3)


def encoded(linear, curve):
    """Linear [0, 1] -> uint8 through the sRGB curve or the power law of gamma `curve`."""
    e = (responses.linear_to_srgb(linear) if curve == "srgb"
         else responses.linear_to_gamma(linear, curve))
    return np.clip(np.rint(255.0 * e), 0, 255).astype(np.uint8)


# measured: 1.000 everywhere; 1.776-1.811; 2.125-2.182; sRGB 2.250-2.339 (the power law
# nearest the sRGB curve over an image's range lies a little above 2.2)
@pytest.mark.parametrize("curve, lo, hi", [(1.0, 1.0, 1.02), (1.8, 1.75, 1.85),
                                           (2.2, 2.1, 2.3), ("srgb", 2.2, 2.4)])
@pytest.mark.parametrize("top", range(len(TOPS)))
def test_estimate_recovers_the_gamma_of_a_model_drawn_image(curve, lo, hi, top):
    for pose in POSES:
        g = v3.response.estimate_gamma(encoded(flat_model_image(pose, TOPS[top]), curve))
        assert lo <= g <= hi, (pose, g)


def test_estimated_response_fits_in_linear_intensity():
    """A gamma-2.2 image of an off-centre cube: fitted as linear the tone curve moves the
    edges (measured 0.060-0.068 mm), decoded through the estimated gamma they come back
    (0.0055-0.0091 mm)."""
    for pose in POSES[:2] + POSES[3:]:
        img = encoded(flat_model_image(pose, TOPS[0]), 2.2)
        truth = np.array([[pose[0], pose[1], fold_yaw(pose[2])]])
        lin, est = (pose_errors(np.array([v3.detect.detect_v3(img, V3Settings(response=r))]),
                                truth)[0][0]
                    for r in ("linear", "estimate"))
        assert lin > 0.04 and est < 0.02, (pose, lin, est)


def test_no_edge_gives_the_prior():
    flat = np.full((IMG, IMG, 3), 120, np.uint8)
    assert v3.response.estimate_gamma(flat) == v3.response.GAMMA_PRIOR


@pytest.fixture(scope="module")
def mujoco_val(tmp_path_factory):
    d = tmp_path_factory.mktemp("hard32")
    run_script("gen_dataset.py", "--regime", "hard", "--n", 1, "--n-val", 32, "--data", d,
               "--no-progress")
    return np.load(d / "hard" / "val_images.npy")


# measured medians over 32 hard renders: 1.013, 1.797, 2.174, sRGB 2.248
@pytest.mark.parametrize("curve, lo, hi", [(1.0, 1.0, 1.05), (1.8, 1.75, 1.85),
                                           (2.2, 2.12, 2.28), ("srgb", 2.15, 2.35)])
def test_estimate_recovers_the_gamma_of_mujoco_renders(mujoco_val, curve, lo, hi):
    g = [v3.response.estimate_gamma(encoded(im / 255.0, curve)) for im in mujoco_val]
    assert lo <= np.median(g) <= hi, np.round(g, 3)


def test_bad_response_names_are_one_line_errors(tmp_path):
    with pytest.raises(UserError) as e:
        v3.response.linearised(np.zeros((4, 4, 3), np.uint8), "gamma")
    assert "\n" not in str(e.value) and "linear, srgb, estimate" in str(e.value)
    cam = json.loads((common.ROOT / "cameras" / "scene.json").read_text())
    np.save(tmp_path / "x.npy", encoded(flat_model_image(POSES[0], TOPS[0])[None], "srgb"))
    for name, ok in (("estimate", True), ("Estimate", False), ("gamma2.2", False)):
        f = tmp_path / f"{name}.json"
        f.write_text(json.dumps({**cam, "response": name}))
        if ok:      # predict's cv-v3 takes it from the file: the sRGB cube comes back
            assert common.load_camera(f).response == "estimate"
            res = run_script("predict.py", tmp_path / "x.npy", "--method", "cv-v3", "--camera", f,
                             "--no-progress")
            rec = json.loads(res.stdout)
            assert abs(rec["x_m"] - POSES[0][0]) < 2e-5 and abs(rec["y_m"] - POSES[0][1]) < 2e-5
            continue
        res = run_script("predict.py", tmp_path / "x.npy", "--method", "cv-v3", "--camera", f,
                         check=False)
        lines = res.stderr.strip().splitlines()
        assert res.returncode == 2 and len(lines) == 1 and res.stdout == "", res.stderr
        assert f"response {json.dumps(name)} unknown" in lines[0] and "estimate" in lines[0]


def test_existing_responses_untouched():
    """linear returns the image itself, srgb the fixed curve: no estimate runs for them."""
    img = encoded(flat_model_image(POSES[0], TOPS[0]), "srgb")
    assert v3.response.linearised(img, "linear") is img
    np.testing.assert_array_equal(v3.response.linearised(img, "srgb"),
                                  255.0 * responses.srgb_to_linear(img))
    assert set(responses.RESPONSES) == {"linear", "srgb"}
    assert responses.RESPONSE_NAMES == ("linear", "srgb", "estimate")


def test_tracked_choice_is_the_codes():
    """out/gamma_estimate.json (python analyses/gamma_check.py) chose the prior width the code has,
    by its rule, from its own table: recomputed here from the recorded metrics."""
    from analyses import gamma_check
    res = json.loads((common.ROOT / "out" / "gamma_estimate.json").read_text())
    best, cost = gamma_check.choose(res["metrics"], res["true_response"])
    assert best == res["prior"]["chosen_sd"] == v3.response.GAMMA_PRIOR_SD
    assert res["prior"]["centre"] == v3.response.GAMMA_PRIOR
    assert cost == pytest.approx(res["prior"]["cost"], rel=1e-12)


def test_pbr_breakdown_helpers_on_paper():
    from analyses import pbr_breakdown as pb
    a = np.array([1.0, 2.0, 3.0, np.nan, 5.0])
    assert pb.spearman(a, np.array([10.0, 20.0, 30.0, 40.0, 50.0])) == pytest.approx(1.0)
    assert pb.spearman(a, -a) == pytest.approx(-1.0)
    v = np.array([0.0, 0.1, 0.33, 0.34, 0.66, 0.67, 1.0])
    masks = [m for _, m in pb.thirds(v, 0.0, 1.0)]
    assert (np.sum(masks, axis=0) == 1).all()                 # every value in exactly one
    assert [int(m.sum()) for m in masks] == [3, 2, 2]


# --- the film-curve family (v3.response.estimate_curve) ---------------------------------------
S_TOE, S_KNEE, S_EXPOSURE = 1.3, 0.5, 2.0


def s_curve_encode(x):
    """An S-shaped film curve written here, not taken from v3 or responses' curves: a toe and a
    shoulder (x^p / (x^p + k) at an exposure, normalised to 1 at 1), then sRGB."""
    t = lambda z: z ** S_TOE / (z ** S_TOE + S_KNEE)
    return responses.linear_to_srgb(t(x * S_EXPOSURE) / t(S_EXPOSURE))


def s_curve_decode(y):
    """The curve's own inverse, worked out on paper: sRGB's decode, then z = (k u / (1 - u))^(1/p)
    for u = t(x E), divided by E."""
    t_e = S_EXPOSURE ** S_TOE / (S_EXPOSURE ** S_TOE + S_KNEE)
    u = np.clip(responses.srgb_to_linear(y) * t_e, 0.0, 1.0 - 1e-12)
    return (S_KNEE * u / (1.0 - u)) ** (1.0 / S_TOE) / S_EXPOSURE


def test_s_curve_inverse_is_the_inverse():
    x = np.linspace(0.0, 1.0, 101)
    np.testing.assert_allclose(s_curve_decode(s_curve_encode(x)), x, atol=1e-9)


def decode_error(lut, levels):
    """The largest error of a decode at the given levels as a log-ratio to the first level (the
    table's red: a decode is known only up to a scale), against the curve's own inverse."""
    truth = s_curve_decode(levels / 255.0)
    est = lut[levels]
    return float(np.abs(np.log(est / est[0]) - np.log(truth / truth[0])).max())


def test_estimate_curve_recovers_an_s_curve_decode():
    """Cube images drawn from v3's coverage model, encoded through the S-curve. At the levels the
    fit uses most (the table, the top face and the brighter wall) the bent decode's log-ratio
    error was 0.07-0.31 in 7 of 8 images (0.68 in one: the curve is pinned only where edges
    sample it) against the power law's 0.33-0.51 in every image: median 0.12 against 0.42."""
    bent, power, kept = [], [], 0
    for top in TOPS:
        levels = np.clip(np.rint(255.0 * s_curve_encode(np.concatenate([TABLE, top, 0.5 * top]))),
                         0, 255).astype(int)
        for pose in POSES:
            img = np.clip(np.rint(255.0 * s_curve_encode(flat_model_image(pose, top))),
                          0, 255).astype(np.uint8)
            g, bend = v3.response.estimate_curve(img)
            kept += bend is not None
            bent.append(decode_error(v3.response.curve_lut(g, bend), levels))
            power.append(decode_error(v3.response.curve_lut(v3.response.estimate_gamma(img)),
                                      levels))
    assert kept >= 7, kept
    assert np.median(bent) < 0.2 and np.median(bent) < 0.5 * np.median(power), (bent, power)


@pytest.mark.parametrize("curve", [1.8, 2.2, "srgb"])
def test_a_power_law_image_keeps_the_power_law(curve):
    """No bend where the power law fits (measured: none of 8 per curve): such an image decodes
    exactly as it did before the family existed."""
    for top in TOPS:
        for pose in POSES:
            img = encoded(flat_model_image(pose, top), curve)
            assert v3.response.estimate_curve(img)[1] is None
            np.testing.assert_array_equal(
                v3.response.linearised(img, "estimate"),
                255.0 * responses.gamma_to_linear(img, v3.response.estimate_gamma(img)))


def test_curve_lut_is_monotone_and_a_power_law_unbent():
    np.testing.assert_allclose(v3.response.curve_lut(2.0), (np.arange(256) / 255.0) ** 2,
                               atol=1e-12)
    rng = np.random.default_rng(0)
    for _ in range(20):
        lut = v3.response.curve_lut(rng.uniform(1, 3), rng.normal(0, 3, 4))
        assert lut[0] == 0.0 and lut[-1] == pytest.approx(1.0) and np.all(np.diff(lut) > 0)


@pytest.mark.parametrize("bad", [np.zeros((IMG, IMG, 3), np.float64), np.zeros((IMG, IMG), np.uint8)])
def test_estimate_takes_uint8_rgb_only(bad):
    for f in (v3.response.estimate_curve, lambda im: v3.response.linearised(im, "estimate")):
        with pytest.raises(UserError) as e:
            f(bad)
        assert "\n" not in str(e.value)
