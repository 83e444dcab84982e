"""Tests for analyses/yaw_snap_check.py: its figures on a hand-made case worked out on paper, and the
script end to end on a tiny rendered split.

    pytest -q test_yaw_snap_check.py
"""
import json
import math

import numpy as np
import pytest

from analyses import yaw_snap_check as ysc
from common import DATA_DIR, labels_to_pose, yaw_distance
from conftest import ROOT, run_script

TRACKED = ROOT / "out" / "yaw_snap_check.json"
NEEDS = [DATA_DIR / "hard" / "val_images.npy", DATA_DIR / "hard" / "val_labels.npy",
         ROOT / "runs" / "cv_sat_hard" / "preds_val.npy", TRACKED]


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
    r = run_script("analyses/yaw_snap_check.py", "--data", tiny_hard_data, "--runs", runs, "--out", out)
    f = json.loads(out.read_text())
    assert f["n"] == 32 and f["n_detected"] == 32 and "wrote" in r.stdout
    assert f["new_n_exactly_0deg"] == 0
    assert 0 <= f["snapped_among_worst"] <= f["n_exactly_0deg"] <= 32
    assert math.isfinite(f["old_p95_yaw_deg"])
    bad = run_script("analyses/yaw_snap_check.py", "--data", tiny_hard_data, "--runs", tmp_path / "no",
                     "--out", out, check=False)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "baseline_cv.py" in bad.stderr


def _render(yaw_deg, x=0.01, y=-0.02):
    from gen_dataset import Scene, sample_appearance
    scene = Scene()
    try:
        scene.set_appearance(*sample_appearance(np.random.default_rng(5), "hard"))
        return scene.render(x, y, math.radians(yaw_deg)).copy()
    finally:
        scene.close()


@pytest.mark.parametrize("yaw_deg,snaps", [(1.5, True), (20.0, False)])
def test_min_area_rect_snaps_a_near_axis_render_and_the_edge_reading_does_not(yaw_deg, snaps):
    """The effect the analysis counts, on one render: a cube 1.5 deg off the axes reads as
    exactly 0 deg through minAreaRect of its staircase contour (the old v1 yaw), while the
    edge reading is within 0.3 deg of the truth; at 20 deg neither snaps."""
    from v1.detect import edge_yaw, largest_blob
    from common import fold_yaw
    img = _render(yaw_deg)
    old = float(ysc.old_yaws(img[None])[0])
    assert (old == 0.0) is snaps
    new = float(fold_yaw(edge_yaw(img, largest_blob(img, "sat"))))
    assert new != 0.0
    assert math.degrees(yaw_distance(new, math.radians(yaw_deg))) < 0.3


def test_tracked_figures_recomputed_independently():
    """out/yaw_snap_check.json (the README's "160 of 2 000 v1 yaws exactly 0 deg, 80 of the
    100 worst", Correction 7) against a second derivation here: the old yaw straight from
    cv2.minAreaRect of the saturation blob, errors with yaw_distance, counts and
    percentiles with numpy -- not through snap_figures."""
    import cv2
    from v1.detect import largest_blob
    missing = [str(f.relative_to(ROOT)) for f in NEEDS if not f.exists()]
    if missing:
        pytest.skip(f"needs {', '.join(missing)}")
    images = np.load(NEEDS[0], mmap_mode="r")
    true = labels_to_pose(np.load(NEEDS[1]))
    new = np.load(NEEDS[2])
    f = json.loads(TRACKED.read_text())
    angle = np.array([cv2.minAreaRect(largest_blob(np.ascontiguousarray(im), "sat"))[2]
                      for im in images])                     # every hard val cube is found
    # -angle folded into [0, 90): an angle of 0 or 90 (either axis) is a yaw of exactly 0
    old = np.radians(np.mod(-angle, 90.0))
    err_old = np.degrees([yaw_distance(a, t) for a, t in zip(old, true[:, 2])])
    err_new = np.degrees([yaw_distance(a, t) for a, t in zip(new[:, 2], true[:, 2])])
    snap = old == 0.0
    worst = np.argsort(-err_old, kind="stable")[:100]
    assert (f["n"], f["n_detected"]) == (2000, 2000)
    assert f["n_exactly_0deg"] == snap.sum() == 160
    assert f["snapped_among_worst"] == snap[worst].sum() == 80
    assert f["new_n_exactly_0deg"] == (new[:, 2] == 0.0).sum() == 0
    assert f["old_p95_yaw_deg"] == pytest.approx(np.percentile(err_old, 95), abs=1e-6)
    assert f["old_p95_yaw_deg_without_snapped"] == pytest.approx(
        np.percentile(err_old[~snap], 95), abs=1e-6)
    assert f["snapped_median_yaw_deg_old"] == pytest.approx(np.median(err_old[snap]), abs=1e-6)
    assert f["snapped_median_yaw_deg_new"] == pytest.approx(np.median(err_new[snap]), abs=1e-6)
    true_axis = np.degrees(np.abs((true[snap, 2] + math.pi / 4) % (math.pi / 2) - math.pi / 4))
    assert f["max_axis_distance_of_snapped_deg"] == pytest.approx(true_axis.max(), abs=1e-9)
