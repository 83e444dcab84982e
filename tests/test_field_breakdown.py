"""Tier 1: analyses/field_breakdown.py slices the answers by the recorded draws, and nothing else.

Synthetic draws and answers with errors planted per slice: an answer 1 mm off on every JPEG
image and 0.1 mm off elsewhere must give exactly those medians per slice, and each draw's
slices must partition the images (the quality sub-slices the JPEG ones).
"""
import json

import numpy as np
import pytest

import regimes
from common import OUT_DIR, UserError
from analyses.field_breakdown import breakdown, slices

FIELD = regimes.get("field")


def draws(n=400, seed=0):
    """Draws over the field record's own ranges, both ends of each included."""
    rng = np.random.default_rng(seed)
    cam, ren = FIELD.camera, FIELD.render
    jpeg = rng.random(n) < cam.jpeg_prob
    blur = rng.uniform(*cam.blur_px, n)
    blur[:2] = cam.blur_px                             # the range's ends belong to a bin too
    return {"jpeg_quality": np.where(jpeg, rng.integers(cam.jpeg_quality[0],
                                                        cam.jpeg_quality[1] + 1, n), 0),
            "blur_px": blur,
            "n_distractors": rng.integers(ren.distractors[0], ren.distractors[1] + 1, n),
            "texture_kind": rng.integers(0, len(ren.textures), n),
            "texture_kinds": np.array(ren.textures)}


def test_slices_partition_the_images():
    p = draws()
    s = slices(p)
    for draw in ("blur_px", "n_distractors", "texture"):
        total = np.sum([m.astype(int) for m in s[draw].values()], axis=0)
        assert (total == 1).all(), draw                # every image in exactly one slice
    j = s["jpeg"]
    assert ((j["off"].astype(int) + j["on"]) == 1).all()
    low, high = (j[k] for k in j if k.startswith("quality"))
    assert ((low.astype(int) + high) == j["on"]).all()
    no_jpeg = (p["jpeg_quality"] == 0).sum()
    assert sum(m.sum() for m in s["blur_px without jpeg"].values()) == no_jpeg


def test_a_draw_outside_the_regime_is_refused():
    p = draws()
    p["n_distractors"][0] = FIELD.render.distractors[1] + 1
    with pytest.raises(UserError, match="n_distractors"):
        slices(p)


def poses(n, seed=1):
    rng = np.random.default_rng(seed)
    return np.c_[rng.uniform(-0.07, 0.07, (n, 2)), rng.uniform(0, np.pi / 2, n)]


def test_planted_errors_come_out_per_slice():
    p = draws()
    true = poses(len(p["blur_px"]))
    pred = true.copy()
    pred[:, 0] += np.where(p["jpeg_quality"] > 0, 1.0, 0.1) / 1000.0   # 1 mm / 0.1 mm off
    r = breakdown(pred, true, p)
    for label in r["jpeg"]:
        if label != "off":
            assert abs(r["jpeg"][label]["median_xy_mm"] - 1.0) < 1e-9, label
    assert abs(r["jpeg"]["off"]["median_xy_mm"] - 0.1) < 1e-9
    assert r["jpeg"]["on"]["n"] == (p["jpeg_quality"] > 0).sum()
    for label, row in r["blur_px without jpeg"].items():
        assert abs(row["median_xy_mm"] - 0.1) < 1e-9, label


def test_a_wrong_object_is_a_miss_in_its_slice_only():
    p = draws()
    true = poses(len(p["blur_px"]))
    pred = true.copy()
    pred[p["n_distractors"] == 4, 1] += 0.05           # 50 mm off: the answer is about a distractor
    r = breakdown(pred, true, p)["n_distractors"]
    assert r["4"]["within_5mm"] == 0.0
    assert all(r[k]["within_5mm"] == 1.0 for k in r if k != "4")


def test_tracked_breakdown_names_every_field_run():
    from analyses.field_breakdown import runs
    tracked = json.loads((OUT_DIR / "field_breakdown.json").read_text())
    assert sorted(tracked["runs"]) == sorted(label for label, _ in runs())
