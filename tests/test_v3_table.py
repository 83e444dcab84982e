"""The table model and its contrast masks (v3.table): a grey cube on a grey table of another
shade and a black cube on a dark one are found, where neither `sat` nor the chroma mask sees
them; a smooth gradient and a low-contrast texture are the table, not a cube; bad input is
one UserError.

The images are drawn here, not by v3's model: colours are set in CIELAB (so their Delta E
is known by construction) and converted to sRGB by OpenCV; the silhouette is the convex hull
of the cube's projected corners (v3.geometry.corners_px), filled at 8x and area-averaged
down (anti-aliased edges), the top face one colour and the walls a darker one.
"""
import cv2
import numpy as np
import pytest

import v3.detect
import v3.geometry
import v3.table
from common import IMG, UserError, fold_yaw, pose_errors
from v1.detect import make_mask

SS = 8                            # supersampling of the drawn images
POSE = (0.031, -0.022, 0.4)


def lab_to_rgb(lab):
    """CIELAB (..., 3) -> sRGB floats in [0, 1] (OpenCV's conversion, the inverse of the one
    v3.table reads the image with)."""
    a = np.asarray(lab, np.float32).reshape(-1, 1, 3)
    return np.clip(cv2.cvtColor(a, cv2.COLOR_Lab2RGB).reshape(np.shape(lab)), 0.0, 1.0)


def polygon_mask(pts, size=IMG, ss=SS):
    """A filled polygon (pixel coordinates, pixel centres at integers) as coverage in [0, 1]
    (size, size), drawn at ss x and area-averaged."""
    big = np.zeros((size * ss, size * ss), np.uint8)
    p = np.round((pts + 0.5) * ss - 0.5).astype(np.int32)
    cv2.fillPoly(big, [p[v3.geometry.hull_order(pts)]], 255)
    return cv2.resize(big.astype(np.float32) / 255.0, (size, size), interpolation=cv2.INTER_AREA)


def drawn(table_lab, top_lab, wall_lab, pose=POSE, table=None, noise=1.0, seed=0):
    """(uint8 image, silhouette coverage): the cube at pose on a table (a flat colour, or the
    given (IMG, IMG, 3) sRGB float image), colours mixed in sRGB values by coverage, plus
    Gaussian noise of `noise` levels."""
    cam = v3.geometry.camera(IMG)
    pts, _ = v3.geometry.corners_px(cam, *pose)
    sil, top = polygon_mask(pts), polygon_mask(pts[:4])
    bg = np.broadcast_to(lab_to_rgb(table_lab), (IMG, IMG, 3)) if table is None else table
    img = ((1 - sil)[..., None] * bg + top[..., None] * lab_to_rgb(top_lab)
           + np.maximum(sil - top, 0)[..., None] * lab_to_rgb(wall_lab))
    img = 255.0 * img + np.random.default_rng(seed).normal(0, noise, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8), sil


def blob_iou(masks, sil):
    """The best IoU between the true silhouette (coverage > 0.5) and any blob of the masks
    (v3.detect.blobs_of, filled)."""
    truth = sil > 0.5
    best = 0.0
    for m in masks:
        for c in v3.detect.blobs_of(m):
            f = np.zeros((IMG, IMG), np.uint8)
            cv2.drawContours(f, [c], -1, 1, cv2.FILLED)
            f = f.astype(bool)
            best = max(best, (f & truth).sum() / (f | truth).sum())
    return best


# (table, top, walls) in CIELAB; the top's Delta E from the table: 16 and 17
GREY_ON_GREY = ((45.0, 0.0, 0.0), (61.0, 0.0, 0.0), (57.0, 0.0, 0.0))
BLACK_ON_DARK = ((25.0, 1.0, -2.0), (8.0, 0.0, 0.0), (6.0, 0.0, 0.0))


@pytest.mark.parametrize("colours", [GREY_ON_GREY, BLACK_ON_DARK], ids=["grey", "black"])
def test_contrast_finds_a_cube_no_saturation_shows(colours):
    img, sil = drawn(*colours)
    assert np.linalg.norm(np.subtract(colours[1], colours[0])) >= 15
    # today's sources see nothing of it: no saturation, no chroma step
    assert not v3.detect.blobs_of(make_mask(img, "sat"))
    assert not v3.detect.blobs_of(v3.detect.chroma_mask(img))
    # the contrast mask's blob is the silhouette: IoU measured 0.93 and 0.95; a one-pixel ring
    # around a ~25 px square is ~0.15 of it, so 0.85 says the blob is the cube, not its halo
    assert blob_iou(v3.table.contrast_masks(img), sil) > 0.85
    # and detection fits it: measured 0.17 mm and 0.004-0.05 deg (the drawing mixes its
    # colours in sRGB values, not linear ones, and its walls are not v3's shading: the
    # edges sit a little off the model's)
    pred = np.array([v3.detect.detect_v3(img)])
    xy, yaw = pose_errors(pred, np.array([[POSE[0], POSE[1], fold_yaw(POSE[2])]]))
    assert xy[0] < 0.3 and yaw[0] < 1.0, (xy, yaw)


def gradient_table(lo=35.0, hi=65.0):
    """A table whose L runs from lo to hi across the frame, diagonally and quadratically (a
    light's fall-off): Delta E 30 corner to corner, far more than the margin."""
    v, u = np.mgrid[0:IMG, 0:IMG] / (IMG - 1.0)
    t = 0.5 * (u + v)
    lab = np.stack([lo + (hi - lo) * t * t, np.full_like(t, 2.0), 4.0 * t], -1)
    return lab_to_rgb(lab)


def checker_table(base=50.0, amp=4.0, period=10, seed=1):
    """A grey table with a checker of +-amp in L (tiles period / 2 px, Delta E 2 amp between
    tiles) and a one-pixel grain of the same amplitude: a textured table."""
    v, u = np.mgrid[0:IMG, 0:IMG]
    tile = np.where(((u // (period // 2)) + (v // (period // 2))) % 2 == 0, amp, -amp)
    grain = np.random.default_rng(seed).uniform(-amp, amp, (IMG, IMG))
    lab = np.stack([base + tile + grain, np.zeros((IMG, IMG)), np.zeros((IMG, IMG))], -1)
    return lab_to_rgb(lab)


@pytest.mark.parametrize("table", [gradient_table, checker_table], ids=["gradient", "checker"])
def test_the_table_is_not_a_candidate(table):
    bg = table()
    img = np.clip(np.rint(255.0 * bg + np.random.default_rng(2).normal(0, 1.0, bg.shape)),
                  0, 255).astype(np.uint8)
    # measured: the largest Delta E over its threshold 0.10 (gradient), 0.60 (checker)
    for m in v3.table.contrast_masks(img):
        assert not v3.detect.blobs_of(m), "a blob on a bare table"
    assert v3.detect.detect_v3(img) is None


def test_a_cube_on_the_textured_table_is_still_found():
    """The checker varies by Delta E 8 between tiles; the cube's top is 20 above the mean
    (IoU measured 0.96)."""
    img, sil = drawn((50.0, 0.0, 0.0), (70.0, 0.0, 0.0), (66.0, 0.0, 0.0), table=checker_table())
    assert blob_iou(v3.table.contrast_masks(img), sil) > 0.8


@pytest.mark.parametrize("bad", [np.zeros((IMG, IMG, 3), np.float32), np.zeros((IMG, IMG), np.uint8),
                                 np.zeros((8, 8, 3), np.uint8), np.zeros((IMG, IMG, 4), np.uint8)])
def test_bad_input_is_one_user_error(bad):
    with pytest.raises(UserError) as e:
        v3.table.contrast_masks(bad)
    assert "\n" not in str(e.value)
