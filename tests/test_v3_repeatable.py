"""v3's answers must not depend on what the process ran before, or on the process.

The cause these guard: cv2.distanceTransform(DIST_MASK_PRECISE) returns some distances
1 ulp off, and which ones depends on where its buffers lie in memory (seen single-threaded,
same input). body_start takes the argmax of that map along a ridge of equal maxima, so
its start (and the fit from it) jumped ~10 px between processes; outline_miss thresholds
the same map. v3.detect.exact_distance gives the correctly rounded values instead.

Reads data/nocube and data/field when present (the images the drift was reported on);
the order test is skipped without them.
"""
import json
import sys

import cv2
import numpy as np
import pytest

import v3.detect
import v3.score
from common import ROOT, get_regime, load_split
from conftest import run_script
from v3.settings import V3Settings


def brute_edt(mask):
    """Euclidean distance of each pixel to the nearest zero pixel, by brute force in
    exact integer arithmetic, rounded once to float32 (the true value cv2 approximates)."""
    zv, zu = np.nonzero(mask == 0)
    vv, uu = np.mgrid[:mask.shape[0], :mask.shape[1]]
    d2 = ((vv[..., None] - zv) ** 2 + (uu[..., None] - zu) ** 2).min(-1)
    return np.sqrt(d2.astype(np.float64)).astype(np.float32)


def rotated_bar(angle, size=(48, 56)):
    m = np.zeros(size, np.uint8)
    box = cv2.boxPoints(((size[1] / 2, size[0] / 2), (40, 16), angle)).astype(np.int32)
    cv2.fillPoly(m, [box], 1)
    return m


@pytest.mark.parametrize("angle", [30, 33, 45])
def test_exact_distance_is_the_true_distance_wherever_buffers_lie(angle):
    # the angles are ones where raw cv2 gave two different maps over these 60 calls
    m = rotated_bar(angle)
    want = brute_edt(m)
    junk = []
    for k in range(60):
        junk.append(np.empty(13 * k + 1, np.uint8))    # moves where the next buffers land
        got = v3.detect.exact_distance(m.copy())
        assert got.dtype == np.float32
        assert np.array_equal(got, want), f"call {k}: {np.abs(got - want).max():.3g} off"


# the images the drift was seen on: nocube train 174 (its body start jumped 10 px:
# pose (-0.055, 0.097) vs (0.057, 0.118)), field val 218 and 590 (~4e-6 m between runs)
CASES = [("nocube", "train", (170, 171, 172, 173, 174)), ("field", "val", (216, 217, 218, 590))]
HAVE_DATA = all((ROOT / "data" / r / f"{s}_images.npy").exists() for r, s, _ in CASES)

ANSWERS = """
import json, sys
import numpy as np
sys.path.insert(0, {root!r})
import tests.test_v3_repeatable as t
print(json.dumps(t.answers({order!r})))
"""


def answers(order):
    """{'regime/split/i': [x, y, folded yaw (none if nothing found), score]} for the CASES images, fitted in
    the order given ('fwd' or 'rev') in this process."""
    jobs = [(r, s, i) for r, s, idx in CASES for i in idx]
    out = {}
    for r, s, i in (jobs if order == "fwd" else jobs[::-1]):
        reg = get_regime("field")           # nocube is a field variant: the same camera model
        rgb = np.asarray(load_split(r, s)[0][i])
        pose, verdict = v3.score.score_v3(rgb, V3Settings(response=reg.response,
                                                          edge_m=reg.edge_radius_m))
        out[f"{r}/{s}/{i}"] = [*(pose or ()), float(verdict.score)]
    return out


@pytest.mark.skipif(not HAVE_DATA, reason="needs data/nocube train and data/field val")
def test_v3_answers_do_not_depend_on_order_or_process():
    here_fwd = answers("fwd")
    here_rev = answers("rev")
    assert here_fwd == here_rev                  # exactly: nothing left to vary
    for order in ("rev", "fwd"):                 # fresh processes: new heap layout each
        p = run_script("-c", ANSWERS.format(root=str(ROOT), order=order))
        assert json.loads(p.stdout.strip().splitlines()[-1]) == here_fwd, order
