"""Tests for plot_results.py: the CDF / worst-case helpers, and one end-to-end run on a fake
12-image dataset (a run whose predictions do not reproduce its metrics is left out).

    pytest -q test_plot_results.py     # ~5 s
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
    from common import labels_to_pose, save_run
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
    for f in ("error_cdf.png", "worst_cases.png"):
        assert (out / f).stat().st_size > 10_000
    assert not list(out.glob("*.tmp*"))
    printed = capsys.readouterr()
    assert "error CDF: 2 hard run(s)" in printed.out
    assert "cv_v2_hard left out of the figures: preds_val.npy does not reproduce" in printed.err


def test_missing_data_names_the_generator(tmp_path):
    from common import UserError, labels_to_pose, save_run
    true = labels_to_pose(fake_split(tmp_path / "other"))
    save_run(tmp_path / "runs/cv_sat_hard", true, true, {"method": "cv_sat", "regime": "hard",
             "params": 0, "env": ENV})
    with pytest.raises(UserError, match="gen_dataset.py --regime hard"):
        pr.main(["--runs", str(tmp_path / "runs"), "--data", str(tmp_path / "nodata"),
                 "--out", str(tmp_path / "out")])
