"""Tests for plot_results.py: the CDF / worst-case helpers, and one end-to-end run on a fake
12-image dataset (a run whose predictions do not reproduce its metrics is left out).

    pytest -q test_plot_results.py
"""
import json
import math

import numpy as np
import pytest

import plot_results as pr
from conftest import fake_split

ENV = {"python": "3.11.7", "machine": "x86_64, 2 cores, Linux", "cpu": "Test CPU 9000"}


def test_cdf_quantile_counts_undetected_as_infinite():
    err = np.array([1.0, 2.0, 3.0, np.nan])
    assert pr.cdf_quantile(err, 0.5) == 2.0
    assert pr.cdf_quantile(err, 0.75) == 3.0
    assert math.isinf(pr.cdf_quantile(err, 0.95))


def test_axis_starts_a_decade_below_the_best_methods_fastest_two_percent():
    runs = [{"xy": np.linspace(0.5, 5, 100)}, {"xy": np.r_[np.linspace(0.03, 0.3, 99), np.nan]}]
    assert pr.axis_start(runs, "xy") == 0.01
    assert pr.axis_start([{"xy": np.full(3, np.nan)}], "xy") == 0.01


def test_worst_indices_put_undetected_first():
    xy = np.array([5.0, np.nan, 1.0, 9.0, np.nan, 3.0, 7.0, 2.0, 8.0, 4.0, np.nan])
    idx, n_und = pr.worst_indices({"xy": xy}, k=6)
    assert n_und == 3 and list(idx) == [1, 4, 10, 3, 8, 6]
    idx, _ = pr.worst_indices({"xy": np.full(5, np.nan)}, k=3)
    assert list(idx) == [0, 1, 2]


def test_drawn_yaws_pick_the_representative_next_to_the_truth():
    t, p = pr.drawn_yaws(math.radians(359.0), math.radians(0.5))
    assert math.degrees(t) == pytest.approx(89.0)
    assert math.degrees(p) == pytest.approx(90.5)


def test_main_end_to_end(tmp_path, capsys):
    from common import labels_to_pose
    from infra.files import save_run
    true = labels_to_pose(fake_split(tmp_path / "data"))
    rng = np.random.default_rng(1)
    pred = true + rng.normal(0, [0.001, 0.001, 0.01], true.shape)
    miss = pred.copy()
    miss[::3] = np.nan
    save_run(tmp_path / "runs/cv_sat_hard", pred, true, {"method": "cv_sat", "regime": "hard",
             "params": 0, "latency_ms": 0.07, "env": ENV})
    save_run(tmp_path / "runs/cv_red_hard", miss, true, {"method": "cv_red", "regime": "hard",
             "params": 0, "latency_ms": 0.09, "env": ENV})
    # a run scored on other data must be left out of the figures, not crash them
    bad = tmp_path / "runs/cv_v2_hard"
    save_run(bad, pred, true, {"method": "cv_v2", "regime": "hard", "params": 1, "env": ENV})
    m = json.loads((bad / "metrics.json").read_text())
    (bad / "metrics.json").write_text(json.dumps({**m, "median_xy_mm": 99.0}))
    out = tmp_path / "out"
    pr.main(["--runs", str(tmp_path / "runs"), "--data", str(tmp_path / "data"),
             "--out", str(out)])
    check_cdf_png(out / "error_cdf.png", n_curves=2)
    check_worst_png(out / "worst_cases.png", n_rows=2)
    assert not list(out.glob("*.tmp*"))
    printed = capsys.readouterr()
    assert "error CDF: 2 hard run(s)" in printed.out
    assert "cv_v2_hard left out of the figures: preds_val.npy does not reproduce" in printed.err


def colour_pixels(im, rgb):
    return int((im == np.array(rgb, np.uint8)).all(-1).sum())


def near_size(im, hw, rel=0.05):
    """Pixel height and width within 5 % of figsize x dpi (savefig's bbox_inches="tight"
    adds its padding and trims empty margins)."""
    return all(abs(a - b) <= rel * b for a, b in zip(im.shape[:2], hw)) and im.shape[2] == 3


def check_cdf_png(path, n_curves):
    """The CDF figure decodes at about its figsize x dpi (15 x 7.2 in at 110 dpi; the tight
    bounding box moves it by a few per cent), and shows one
    curve per kept run: tab10 colour i for curve i has thousands of exact pixels (two
    panels, lines ~3 pt wide), the next colour none (a left-out run drew no curve)."""
    from PIL import Image
    import matplotlib
    im = np.asarray(Image.open(path).convert("RGB"))
    assert near_size(im, (7.2 * 110, 15 * 110))
    tab10 = [tuple(round(255 * c) for c in rgb) for rgb in matplotlib.colormaps["tab10"].colors]
    for i in range(n_curves):
        assert colour_pixels(im, tab10[i]) > 1000, f"curve {i} ({tab10[i]}) missing"
    assert colour_pixels(im, tab10[n_curves]) == 0, "a curve too many"


def check_worst_png(path, n_rows):
    """The worst-cases figure: about its figsize x dpi in pixels, a magenta prediction mark
    on the tiles, and red tile frames for the run with undetected images (cv_red here)."""
    from PIL import Image
    im = np.asarray(Image.open(path).convert("RGB"))
    tile, dpi = 2.35, round(2.2 * 128 / 2.35)
    want = (round((n_rows * (tile + 0.55) + 0.6) * dpi), round((pr.N_WORST * tile + 1.6) * dpi))
    assert near_size(im, want)
    assert colour_pixels(im, (255, 0, 255)) > 50 * n_rows      # predicted poses drawn
    assert colour_pixels(im, (255, 0, 0)) > 100                # undetected tiles framed


def test_missing_data_names_the_generator(tmp_path):
    from common import UserError, labels_to_pose
    from infra.files import save_run
    true = labels_to_pose(fake_split(tmp_path / "other"))
    save_run(tmp_path / "runs/cv_sat_hard", true, true, {"method": "cv_sat", "regime": "hard",
             "params": 0, "env": ENV})
    with pytest.raises(UserError, match="gen_dataset.py --regime hard"):
        pr.main(["--runs", str(tmp_path / "runs"), "--data", str(tmp_path / "nodata"),
                 "--out", str(tmp_path / "out")])
