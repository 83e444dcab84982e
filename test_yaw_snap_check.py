"""Tests for yaw_snap_check.py: its figures on a hand-made case worked out on paper, and the
script end to end on a tiny rendered split.

    pytest -q test_yaw_snap_check.py     # ~5 s
"""
import json
import math

import numpy as np
import pytest

import yaw_snap_check as ysc
from conftest import run_script


def test_snap_figures_on_paper():
    # four cubes 1, 2, 3 and 20 deg off an axis; the old reading snapped the first two to 0
    true_deg = np.array([1.0, 2.0, 3.0, 20.0])
    true = np.c_[np.zeros((4, 2)), np.radians(true_deg)]
    old = np.radians([0.0, 0.0, 3.5, 20.5])
    new = true.copy()
    new[:, 2] += np.radians([0.1, 0.2, 0.1, 0.1])
    f = ysc.snap_figures(old, new, true)
    assert (f["n_exactly_0deg"], f["new_n_exactly_0deg"]) == (2, 0)
    assert f["max_axis_distance_of_snapped_deg"] == pytest.approx(2.0)
    assert f["snapped_among_worst"] == 2                  # WORST_N > 4: every snapped one
    # old errors 1, 2, 0.5, 0.5 deg; without the snapped ones only the 0.5s remain
    assert f["old_p95_yaw_deg"] == pytest.approx(np.percentile([1, 2, 0.5, 0.5], 95))
    assert f["old_p95_yaw_deg_without_snapped"] == pytest.approx(0.5)
    assert f["snapped_median_yaw_deg_old"] == pytest.approx(1.5)
    assert f["snapped_median_yaw_deg_new"] == pytest.approx(0.15)


def test_axis_distance():
    d = ysc.axis_distance_deg(np.radians([0.0, 4.6, 44.0, 46.0, 89.0, 91.0]))
    assert d == pytest.approx([0.0, 4.6, 44.0, 44.0, 1.0, 1.0])


def test_end_to_end_on_a_tiny_split(tiny_hard_data, tmp_path):
    runs = tmp_path / "runs"
    run_script("baseline_cv.py", "--regime", "hard", "--method", "sat", "--data",
               tiny_hard_data, "--out", runs / "cv_sat_hard", "--no-progress")
    out = tmp_path / "snap.json"
    r = run_script("yaw_snap_check.py", "--data", tiny_hard_data, "--runs", runs, "--out", out)
    f = json.loads(out.read_text())
    assert f["n"] == 32 and f["n_detected"] == 32 and "wrote" in r.stdout
    assert f["new_n_exactly_0deg"] == 0
    assert 0 <= f["snapped_among_worst"] <= f["n_exactly_0deg"] <= 32
    assert math.isfinite(f["old_p95_yaw_deg"])
    bad = run_script("yaw_snap_check.py", "--data", tiny_hard_data, "--runs", tmp_path / "no",
                     "--out", out, check=False)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "baseline_cv.py" in bad.stderr
