"""Tier 1: the hybrid method (field network start, v3 refinement), its hand-over to v3's
candidate search and its fallback.

The fallback is checked where both the fit and the search must give up (a plain grey image:
no edge, no blob), the hand-over where the start is 60 mm from the cube (the answer must be
v3's own search's), and the success path on field val images, also through predict.py
exactly as a user calls it.
"""
import json

import numpy as np
import pytest

from common import labels_to_pose, load_split, ort_outputs, outputs_to_pose, pose_errors
from conftest import run_script
from hybrid import default_model
from infra.tolerances import TOL_PRINTED_XY_M
from v3.hybrid import Hybrid


def field_val():
    try:
        return load_split("field", "val")
    except Exception:
        pytest.skip("data/field missing (verify.sh generates it before tier 1)")


def test_fallback_returns_the_network_answer_when_the_fit_finds_nothing():
    h = Hybrid(default_model(), threads=1)
    grey = np.full((1, 128, 128, 3), 128, np.uint8)   # no cube: nothing for the fit to lock on
    net = outputs_to_pose(ort_outputs(h.sess, grey))
    out = h(grey)
    assert h.fallbacks == 1 and h.searched == 0 and h.n == 1
    assert np.array_equal(out, net)


def test_a_start_on_nothing_hands_over_to_v3s_candidate_search():
    # a network answer 60 mm from the cube (on bare table or a distractor): the fit from
    # there must be judged diverged, and the answer must be v3's own search's, not the start
    from v3.detect import detect_v3
    images, labels, _ = field_val()
    true = labels_to_pose(labels[:8])
    imgs = np.asarray(images[:8])
    h = Hybrid(default_model(), threads=1)
    wrong = true.copy()
    wrong[:, 0] += np.where(true[:, 0] > 0, -0.06, 0.06)   # stays on the table
    out = h.from_starts(imgs, wrong)
    assert h.searched == 8 and h.fallbacks == 0
    np.testing.assert_array_equal(out, np.array([detect_v3(im) for im in imgs]))
    xy, _ = pose_errors(out, true)
    assert (xy < 5).all()


def test_refinement_beats_the_network_on_field_val():
    images, labels, _ = field_val()
    idx = np.arange(0, 2000, 50)[:40]                  # 40 images spread over the split
    imgs, true = np.asarray(images[idx]), labels_to_pose(labels[idx])
    h = Hybrid(default_model(), threads=1)
    net = outputs_to_pose(ort_outputs(h.sess, imgs))
    out = h(imgs)
    e_net, _ = pose_errors(net, true)
    e_hyb, _ = pose_errors(out, true)
    ok = e_net < 5                                      # the net found the cube
    # where the network found the cube, the fit must improve it several-fold (field val:
    # the network's median is several times v3's, runs/*_field*/metrics.json)
    assert np.median(e_hyb[ok]) < 0.5 * np.median(e_net[ok])
    # hand-overs are about 1 % of field val (runs/hybrid_field/metrics.json): 2 of 40 at most
    assert h.fallbacks + h.searched <= 2
    assert (e_hyb < 5).all()


def test_predict_hybrid_cli_refines_the_network_start(tmp_path):
    """predict.py --method hybrid on 8 field val images, as a user calls it: the answers are
    the v3 fit from the network's own start on every image (refined, not handed over to
    v3's search, not the network's answer kept), and they are at the fit's level: median
    under 0.25 mm (measured 0.16; runs/hybrid_field: 0.14 mm over val) and under 0.6x the
    network's own (0.36 mm on these 8), where v1 is ~3.7 mm -- so neither fallback passes."""
    from v1.detect import detect_pose
    from v3.refine import refine
    images, labels, _ = field_val()
    imgs, true = np.asarray(images[:8]), labels_to_pose(labels[:8])
    npy = tmp_path / "eight.npy"
    np.save(npy, imgs)
    r = run_script("predict.py", npy, "--method", "hybrid", "--regime", "field",
                   "--no-progress", check=False)
    assert r.returncode == 0, r.stderr
    recs = [json.loads(line) for line in r.stdout.splitlines()]
    assert len(recs) == 8 and all(x["detected"] for x in recs)
    pred = np.array([[x["x_m"], x["y_m"], np.radians(x["yaw_deg"])] for x in recs])
    # the same pipeline by hand: network start, then v3.refine.refine from it
    h = Hybrid(default_model(), threads=1)
    start = outputs_to_pose(ort_outputs(h.sess, imgs))
    fits = [refine(im, s) for im, s in zip(imgs, start)]
    assert not any(info.diverged for _, info in fits)          # every start was refined
    # predict.py prints to 1 um: one unit of its last digit
    np.testing.assert_allclose(pred[:, :2], [p[:2] for p, _ in fits], rtol=0, atol=TOL_PRINTED_XY_M)
    xy, _ = pose_errors(pred, true)
    net, _ = pose_errors(start, true)
    v1, _ = pose_errors(np.array([detect_pose(im, "sat") for im in imgs], float), true)
    assert np.median(xy) < 0.25 and np.median(xy) < 0.6 * np.median(net) \
        and np.median(v1) > 2.0, \
        (np.median(xy), np.median(net), np.median(v1))
