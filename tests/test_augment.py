"""augment.py: shapes, determinism, identity, what each op changes, and that none moves the cube.

The label-position checks use real renders (easy val, a red cube on a grey table, rendered
once into a temporary data root) and a mask that does not depend on the tone curve's
brightness: HSV saturation (max - min) / max, which is the same on the cube's lit top and its
shaded walls and ~0 on the grey table, thresholded half-way between the cube's and the
table's median saturation in the image being measured.
"""
import numpy as np
import pytest

import augment as A
import photometric as P
from common import world_to_pixel
from conftest import run_script

N = 16


@pytest.fixture(scope="module")
def renders(tmp_path_factory):
    from common import load_split
    d = tmp_path_factory.mktemp("aug_data")
    run_script("gen_dataset.py", "--regime", "easy", "--n", 1, "--n-val", N, "--data", d,
               "--no-progress")
    img, lab, _ = load_split("easy", "val", d)
    return np.ascontiguousarray(img), np.asarray(lab[:, :2])


def only(op, p=1.0):
    return {**P.NONE, op: p}


def test_shape_dtype_and_input_untouched(renders):
    img, xy = renders
    before = img.copy()
    out = P.augment(img, np.random.default_rng(0), xy)
    assert out.shape == img.shape and out.dtype == np.uint8
    assert np.array_equal(img, before)
    assert not np.array_equal(out, img)
    with pytest.raises(ValueError):
        P.augment(img.astype(np.float32), np.random.default_rng(0))
    with pytest.raises(ValueError):
        P.augment(img, np.random.default_rng(0), xy, {"flip": 0.5})


def test_deterministic_for_a_seed(renders):
    img, xy = renders
    a = P.augment(img, P.make_rng(3), xy)
    b = P.augment(img, P.make_rng(3), xy)
    c = P.augment(img, P.make_rng(4), xy)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    # a generator's stream moves on: two batches in a row differ
    rng = P.make_rng(3)
    assert not np.array_equal(P.augment(img, rng, xy), P.augment(img, rng, xy))


def test_identity_when_every_probability_is_zero(renders):
    img, xy = renders
    assert np.array_equal(P.augment(img, np.random.default_rng(0), xy, P.NONE), img)
    assert np.array_equal(P.augment(img, np.random.default_rng(0), xy, {}), img)


def test_tone_curve_brightens_and_is_pointwise_monotone(renders):
    img, xy = renders
    out = P.augment(img, np.random.default_rng(1), xy, only("tone"))
    # x^(1/gamma) >= x and sRGB(x) >= x on [0, 1]: every pixel at least as bright (rounding)
    assert (out.astype(int) >= img.astype(int) - 1).all()
    dark = img < 150                               # the table is near white already
    assert (out[dark].astype(float) - img[dark]).mean() > 20
    for i in range(N):   # one curve per image, the same for every channel and pixel
        v_in, v_out = img[i].ravel(), out[i].ravel()
        order = np.argsort(v_in, kind="stable")
        assert (np.diff(v_out[order].astype(int)) >= 0).all()


def test_tone_op_is_srgb_or_a_gamma_in_range():
    # a ramp holding every 8-bit value: each image's tone curve is either common's sRGB
    # encoding (IEC 61966-2-1, whose values at 0.0031308, 0.18, 0.5 are checked on paper)
    # or x^(1/gamma) with gamma in GAMMA, each rounded to 8 bits
    from responses import linear_to_srgb
    np.testing.assert_allclose(linear_to_srgb(np.array([0.0, 0.0031308, 0.18, 0.5, 1.0])),
                               [0.0, 0.04045, 0.4614, 0.7354, 1.0], atol=2e-4)
    ramp = np.resize(np.arange(256, dtype=np.uint8), (32, 128, 128, 3))
    out = P.augment(ramp, np.random.default_rng(12), None, only("tone")).astype(int)
    x = np.arange(256) / 255
    srgb = np.rint(255 * linear_to_srgb(x))
    kinds = []
    for i in range(len(out)):
        lut = np.zeros(256)
        lut[ramp[i].ravel()] = out[i].ravel()
        if np.abs(lut - srgb).max() <= 1:
            kinds.append("srgb")
            continue
        g = np.log(128 / 255) / np.log(lut[128] / 255)      # from one mid value
        assert P.GAMMA[0] - 0.05 <= g <= P.GAMMA[1] + 0.05, (i, g)
        assert np.abs(lut - np.rint(255 * x ** (1 / g))).max() <= 1, i
        kinds.append("gamma")
    assert {"srgb", "gamma"} <= set(kinds)


def test_exposure_is_one_gain_per_image(renders):
    img, xy = renders
    out = P.augment(img, np.random.default_rng(2), xy, only("exposure"))
    for i in range(N):
        ok = (img[i] > 40) & (out[i] < 250)          # away from rounding and clipping
        r = out[i][ok] / img[i][ok].astype(float)
        assert P.EXPOSURE[0] - 0.02 <= np.median(r) <= P.EXPOSURE[1] + 0.02
        assert np.std(r) < 0.02


def test_white_balance_keeps_green(renders):
    img, xy = renders
    out = P.augment(img, np.random.default_rng(3), xy, only("white_balance"))
    assert np.array_equal(out[..., 1], img[..., 1])
    assert not np.array_equal(out[..., 0], img[..., 0])
    ok = (img > 40) & (out < 250)
    r = out[ok] / img[ok].astype(float)
    assert r.min() > P.WB_GAIN[0] - 0.02 and r.max() < P.WB_GAIN[1] + 0.02


def test_blur_smooths_and_keeps_the_mean(renders):
    import cv2
    img, xy = renders
    out = P.augment(img, np.random.default_rng(4), xy, only("blur"))
    lap = lambda im: cv2.Laplacian(im.astype(np.float32), cv2.CV_32F).var()
    changed = [i for i in range(N) if not np.array_equal(out[i], img[i])]
    assert len(changed) >= N // 2
    for i in changed:
        assert lap(out[i]) < lap(img[i])
        assert abs(out[i].mean() - img[i].mean()) < 0.5


def test_noise_is_zero_mean_and_brighter_is_noisier(renders):
    img, xy = renders
    out = P.augment(img, np.random.default_rng(5), xy, only("noise"))
    d = out.astype(float) - img
    mid = (img > 30) & (img < 190)                  # clipping at 0 and 255 biases the rest
    assert abs(d[mid].mean()) < 0.3
    assert d.std() > 1.0
    # Poisson: variance grows with the signal (the table is brighter than the cube's walls)
    bright, dark = img > 150, img < 60
    assert d[bright].var() > d[dark].var()


def test_jpeg_changes_little(renders):
    img, xy = renders
    out = P.augment(img, np.random.default_rng(6), xy, only("jpeg"))
    d = np.abs(out.astype(float) - img)
    assert d.mean() > 0.1 and d.mean() < 4


def test_shading_is_smooth_and_bounded(renders):
    img, xy = renders
    flat = np.full((4, 128, 128, 3), 128, np.uint8)
    out = P.augment(flat, np.random.default_rng(7), xy[:4], only("shading")).astype(float)
    ratio = out / 128
    assert ratio.min() > 1 - P.SHADE_TILT - 0.2 and ratio.max() < 1 + P.SHADE_TILT + 0.1
    # low frequency: neighbouring pixels differ by rounding only
    assert np.abs(np.diff(out, axis=1)).max() <= 1 and np.abs(np.diff(out, axis=2)).max() <= 1
    assert (np.ptp(out.reshape(4, -1), axis=1) > 2).all()


def test_blob_darkens_beside_the_cube_and_never_covers_its_centre():
    rng = np.random.default_rng(8)
    n = 200
    xy = rng.uniform(-0.075, 0.075, (n, 2))
    flat = np.full((n, 128, 128, 3), 200, np.uint8)
    out = P.augment(flat, np.random.default_rng(9), xy, only("blob")).astype(int)
    u, v = world_to_pixel(xy[:, 0], xy[:, 1])
    vv, uu = np.mgrid[0:128, 0:128]
    for i in range(n):
        assert (out[i] <= 200).all()                                    # darkens only
        assert out[i].min() >= round(200 * (1 - P.BLOB_DARK[1])) - 1   # at most 40 %
        near = np.hypot(uu - u[i], vv - v[i]) <= P.BLOB_CLEAR - 0.5
        assert (out[i][near] == 200).all(), f"blob {i} reaches the cube centre"
        assert (out[i] < 200).any()                                     # it is there
    # no label, no blob
    assert np.array_equal(P.augment(flat[:4], np.random.default_rng(9), None, only("blob")),
                          flat[:4])
    # the drawn geometry keeps its margin for any draw
    theta, dist, radius, soft, dark = P.blob_params(np.random.default_rng(10), 100000)
    assert (dist - radius - 3 * soft >= P.BLOB_CLEAR - 1e-9).all()
    assert (dark >= P.BLOB_DARK[0]).all() and (dark <= P.BLOB_DARK[1]).all()


def _centroid(im, core):
    """Centroid (u, v) of the largest saturation blob, thresholded half-way between the cube's
    (`core`) and the table's median saturation in this image."""
    import cv2
    f = im.astype(np.float32)
    mx = f.max(axis=2)
    s = (mx - f.min(axis=2)) / np.maximum(mx, 1)
    thr = 0.5 * (np.median(s[core]) + np.median(s[~core]))
    n, _, stats, cents = cv2.connectedComponentsWithStats((s >= thr).astype(np.uint8))
    return cents[1 + np.argmax(stats[1:, cv2.CC_STAT_AREA])]


@pytest.mark.parametrize("op", ["tone", "exposure", "white_balance", "noise"])
def test_photometric_ops_keep_the_cube_where_it_is(renders, op):
    import cv2
    from v1.detect import make_mask
    img, xy = renders
    out = P.augment(img, np.random.default_rng(11), xy, only(op))
    shifts = []
    for i in range(N):
        core = cv2.erode(make_mask(img[i], "sat"), np.ones((5, 5), np.uint8)) > 0
        shifts.append(_centroid(out[i], core) - _centroid(img[i], core))
    shifts = np.array(shifts)
    size = np.hypot(*shifts.T)
    # no systematic displacement: the mean shift over the renders is < 0.05 px
    assert np.hypot(*shifts.mean(axis=0)) < 0.05, shifts
    # and no image moves by more than a fraction of a pixel (boundary pixels at the
    # threshold may flip: clipping under exposure, noise, 8-bit rounding)
    assert size.max() < 0.5, size
    if op in ("tone", "exposure", "white_balance"):
        assert np.median(size) < 0.05, size


def test_train_config_has_the_option():
    import train
    cfg = train.parse_config(["--augment", "camera"])
    assert cfg.augment == "camera"
    assert train.TrainConfig().augment == ""
    with pytest.raises(SystemExit):
        train.parse_config(["--augment", "flip"])
    from model import field_docs
    assert "camera" in field_docs(train._Options)["augment"]


def test_train_runs_with_augmentation(tiny_hard_data, tmp_path):
    import json
    r = run_script("train.py", "--regime", "hard", "--epochs", 1, "--batch", 16, "--data",
                   tiny_hard_data, "--out", tmp_path / "run", "--no-progress", "--augment",
                   "camera", "--threads", 1)
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert m["config"]["augment"] == "camera"


def test_cost_per_batch_is_small(renders):
    """The op set on a 64-image batch: a loose ceiling (~25 ms here; a training step ~110 ms)."""
    import time
    img, xy = renders
    batch, bxy = np.concatenate([img] * 4), np.concatenate([xy] * 4)
    rng = P.make_rng(0)
    P.augment(batch, rng, bxy)
    t0 = time.perf_counter()
    for _ in range(3):
        P.augment(batch, rng, bxy)
    assert (time.perf_counter() - t0) / 3 < 0.5


# --- out/augment.json against what else tracks the same runs ------------------------------------
def _augment_report():
    import json
    from conftest import ROOT
    p = ROOT / "out" / "augment.json"
    if not p.exists():
        pytest.skip("out/augment.json not made yet (python augment.py --score)")
    return json.loads(p.read_text())


def test_report_scores_the_recipes_runs_and_agrees_with_their_exports():
    # each run's cell on its own regime's val (ONNX, augment.py: hard, or pbr for the
    # pbr-trained reference) against the run's own onnx_report.json (ONNX, export_onnx.py on
    # the same val split) and metrics.json (torch, train.py)
    import json
    import methods
    from common import SCORING_KEYS, RUNS_DIR
    rep = _augment_report()
    want = {g: [p.name for p in methods.RECIPES[k].runs()] for g, k in A.GROUPS.items()}
    assert A.runs() == want and set(rep["runs"]) == set(sum(want.values(), []))
    assert set(rep["val_sets"]) == {*A.VAL_SETS, "hard_srgb", "pbr_undecoded"}
    for run, r in rep["runs"].items():
        onnx = json.loads((RUNS_DIR / run / "onnx_report.json").read_text())["onnx_metrics"]
        torch_m = json.loads((RUNS_DIR / run / "metrics.json").read_text())
        own = r["metrics_json"]["regime"]
        assert own == torch_m["regime"] == ("pbr" if r["group"] == "pbr-trained" else "hard")
        for k in SCORING_KEYS:
            assert r["sets"][own][k] == pytest.approx(onnx[k], rel=1e-9, abs=1e-12), (run, k)
            assert r["metrics_json"][k] == torch_m[k], (run, k)
        assert r["train_config"] == torch_m["config"]
        assert r["train_config"].get("augment", "") == ("camera" if r["group"] == "augmented"
                                                        else "")


def test_report_summary_and_rule_follow_from_its_cells():
    rep = _augment_report()
    for group, g in rep["summary"].items():
        for s, cell in g["sets"].items():
            for k, v in cell.items():
                vals = [rep["runs"][r]["sets"][s][k] for r in g["runs"]]
                assert v["mean"] == pytest.approx(np.mean(vals), rel=1e-12)
                assert v["sd"] == pytest.approx(np.std(vals, ddof=1), rel=1e-9)
    rule = rep["default_rule"]
    hard = {g: rep["summary"][g]["sets"]["hard"]["median_xy_mm"]["mean"] for g in A.GROUPS}
    assert (rule["deployed_mm"], rule["augmented_mm"]) == (hard["deployed"], hard["augmented"])
    assert rule["qualifies"] == (hard["augmented"] <= 1.10 * hard["deployed"])


def test_report_pbr_and_field_cells_equal_the_cross_renderer_table():
    # the augmented net's seed 0 and the deployed net's seed 0 are rows of analyses/renderers.py's
    # table, predicted there through predict's loading path: the same cells, two programs
    import json
    import methods
    from analyses.rows import RENDERER_ROWS
    from conftest import ROOT
    rep = _augment_report()
    p = ROOT / "out" / "renderers.json"
    if not p.exists():
        pytest.skip("out/renderers.json not made yet")
    table = json.loads(p.read_text())["rows"]
    for row in RENDERER_ROWS:
        if row.recipe in A.GROUPS.values():
            run = methods.RECIPES[row.recipe].runs()[0].name
            for c in ("hard", "field", "pbr"):
                for k in ("within_5mm", "median_xy_mm", "p95_xy_mm", "radial_bias_mm"):
                    assert table[row.label]["cells"][c][k] == pytest.approx(
                        rep["runs"][run]["sets"][c][k], rel=1e-9, abs=1e-12), (row.label, c, k)


def _batches_train_feeds(monkeypatch, data, out, *extra):
    """Every train batch train.train hands its network, as uint8 arrays in order (train.py's
    to_input, recorded on the way through), for a 2-epoch run on `data`."""
    import model
    import train
    seen = []
    real = model.to_input          # train.py's import of it (not a patched one of an earlier call)

    def recording(batch, *a, **k):
        seen.append(np.array(batch, copy=True))
        return real(batch, *a, **k)
    monkeypatch.setattr(train, "to_input", recording)
    cfg = train.parse_config(["--regime", "hard", "--epochs", "2", "--batch", "8", "--data",
                              str(data), "--out", str(out), "--no-progress", "--threads", "1",
                              *extra])
    train.train(cfg)
    return seen


def test_train_feeds_augmented_batches_only_with_the_flag(monkeypatch, tmp_path):
    # random-pixel images, all distinct: each raw row is identified by its bytes
    from conftest import fake_split
    from common import load_split
    labels = fake_split(tmp_path, "hard", "train", n=24, seed=1)
    fake_split(tmp_path, "hard", "val", n=4, seed=2)
    raw = np.asarray(load_split("hard", "train", tmp_path)[0])
    row_of = {im.tobytes(): i for i, im in enumerate(raw)}
    assert len(row_of) == len(raw)

    plain = _batches_train_feeds(monkeypatch, tmp_path, tmp_path / "plain")
    # without the flag: raw rows, every image once per epoch
    idx = [np.array([row_of.get(im.tobytes(), -1) for im in b]) for b in plain]
    assert all((i >= 0).all() for i in idx), "a batch without --augment is not raw images"
    assert sorted(np.concatenate(idx).tolist()) == sorted(list(range(len(raw))) * 2)

    aug = _batches_train_feeds(monkeypatch, tmp_path, tmp_path / "aug", "--augment", "camera")
    # with it: the same batches (augment draws on its own stream, so the order is the plain
    # run's), each exactly what photometric.augment makes of those raw rows, drawn in order from
    # make_rng(seed) with the rows' label positions; no batch is left raw
    assert [len(b) for b in aug] == [len(b) for b in plain]
    rng = P.make_rng(train_seed())
    from common import XY_RANGE
    for k, (b, i) in enumerate(zip(aug, idx)):
        # the labels' xy as train holds them: normalised float32 targets, scaled back
        xy = (labels[i, :2].astype(np.float32) / np.float32(XY_RANGE)) * XY_RANGE
        want = P.augment(raw[i], rng, xy, P.AUGMENTS["camera"])
        assert np.array_equal(b, want), f"batch {k} is not photometric.augment of its rows"
        assert not np.array_equal(b, raw[i]), f"batch {k} is raw under --augment"


def train_seed():
    import train
    return train.TrainConfig().seed
