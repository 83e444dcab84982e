"""v3's score of a cube whose shown side wall is dark (v3.score.face_miss, walls_shown).

A cube far off the camera's axis shows a side wall; turned from the light the wall is dark,
no mask holds it, and the blob is the top face alone. The silhouette's shape check then
misses along the wall and a right answer scored ~0.5, under the default threshold. On hard
TRAIN images 1641 and 3771 (the first 6 000 images' only right answers under 0.55) the top
face's outline is checked instead, because the wall's foot steps from the table there;
around a disc on nocube TRAIN image 12 the fitted silhouette's foot has table on both sides,
so its silhouette's misses stand.
"""
import numpy as np
import pytest

from common import DATA_DIR, labels_to_pose, load_split, pose_errors
import v3.score
from v3.detect import candidate_blobs, choose_candidate, fit_best_first, propose_candidates
from v3.response import linearised
from v3.geometry import camera
from v3.settings import V3Settings


def _fitted(regime, i):
    if not (DATA_DIR / regime / "train_images.npy").exists():
        pytest.skip(f"data/{regime} not rendered")
    images, labels, _ = load_split(regime, "train")
    settings = V3Settings.for_regime(regime if regime != "nocube" else "field")
    rgb = np.asarray(images[i])
    # the sat mask's candidates alone, fitted as detect_full fits them: the contrast masks
    # (tried after sat and chroma) hold the dark wall too and pass the silhouette outright,
    # and the check under test is the one for a blob that is the top face alone
    cam = camera(rgb.shape[0], settings.edge_m, settings.spec, settings.blur_max_px)
    cands = propose_candidates(cam, rgb, candidate_blobs(rgb, min_area=cam.min_area))
    fitted, _ = fit_best_first(cam, linearised(rgb, settings.response), cands, settings.robust,
                               settings.fit_blur, settings.face_model)
    return rgb, cands[choose_candidate(cands, fitted)], settings, \
        labels_to_pose(np.asarray(labels[i:i + 1]))


@pytest.mark.parametrize("i", [1641, 3771])
def test_a_dark_wall_left_out_of_the_blob_keeps_a_right_answer(i):
    rgb, c, settings, truth = _fitted("hard", i)
    assert pose_errors(c.fit.pose[None], truth)[0][0] < 0.1          # right to 0.1 mm
    assert c.miss > 0.2                                               # the silhouette misses
    cam = camera(rgb.shape[0], settings.edge_m, settings.spec)
    assert v3.score.walls_shown(rgb, cam, c.fit.pose, c.fit.outline_slack)
    v = v3.score.score_pose(rgb, c.fit.pose, c.fit, c.miss, settings)
    # the score is then the product of the other two terms alone: the top face misses nothing
    want = v.support.min() * (1 - v.residual / v3.score.RESIDUAL_ZERO)
    assert v.miss == 0.0 and abs(v.score - want) < 1e-12 and v.score > 0.9


def test_a_disc_keeps_its_silhouette_misses():
    rgb, c, settings, _ = _fitted("nocube", 12)
    cam = camera(rgb.shape[0], settings.edge_m, settings.spec)
    assert not v3.score.walls_shown(rgb, cam, c.fit.pose, c.fit.outline_slack)
    v = v3.score.score_pose(rgb, c.fit.pose, c.fit, c.miss, settings)
    assert v.miss == c.miss and v.score < 0.3
