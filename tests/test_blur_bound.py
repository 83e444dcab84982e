"""The blur bound (regimes.Regime.blur_max_px): the widest
camera blur v3's fit may estimate. Off (None) for every MuJoCo regime, where the fit runs
the old path with SIGMA_MAX_PX and SIGMA_GRID; pbr's bound was chosen on pbr train by
analyses/pbr_breakdown.py's sweep (out/pbr_breakdown.json).
"""
import json

import numpy as np
import pytest

import common
import methods
import regimes as R
import v3.detect
import v3.geometry
from test_gamma_estimate import POSES, TOPS, flat_model_image
from v3.settings import V3Settings


def test_off_for_the_mujoco_regimes_and_the_old_path():
    for name in ("easy", "hard", "field", *R.VARIANTS, *R.DETECTION_SETS):
        assert R.get(name).blur_max_px is None, name
    cam = v3.geometry.Camera()
    assert cam.sigma_grid is v3.geometry.SIGMA_GRID and cam.sigma_max == v3.geometry.SIGMA_MAX_PX
    a, b = v3.geometry.camera(128, 0.0, None, None), v3.geometry.camera(128, 0.0, None)
    assert (a.s_top, a.s_bot, a.sigma_grid, a.sigma_max) == (b.s_top, b.s_bot, b.sigma_grid,
                                                             b.sigma_max)
    capped = v3.geometry.Camera(blur_max_px=1.2)
    assert capped.sigma_grid == (0.0, 0.6, 1.2) and capped.sigma_max == 1.2
    # the MuJoCo regimes' loaders are built unbounded, as they always were; pbr's with its bound
    for name in ("hard", "field"):
        assert methods.PREDICTORS["cv-v3"]._loader_kw(name, None)["settings"].blur_max_px is None
    assert methods.PREDICTORS["cv-v3"]._loader_kw("pbr", None)["settings"].blur_max_px == \
        R.get("pbr").blur_max_px
    assert methods.PREDICTORS["hybrid"]._loader_kw("pbr", None)["settings"].blur_max_px == \
        R.get("pbr").blur_max_px


def test_a_bounded_fit_never_widens_past_the_bound():
    """A model-drawn image blurred by 2 px: unbounded the fit finds the blur (to within
    0.05 px), bounded at 1.2 px it stops there and its pose still lands within 0.5 mm."""
    pose = np.array(POSES[0])
    img = np.clip(np.rint(255 * flat_model_image(pose, TOPS[0], sigma=2.0)), 0, 255).astype(np.uint8)
    truth = np.array([[pose[0], pose[1], common.fold_yaw(pose[2])]])
    free = v3.detect.detect_full(img)
    f = free[1][free[0]].fit
    assert abs(f.sigma_px - 2.0) < 0.05
    bound = v3.detect.detect_full(img, V3Settings(blur_max_px=1.2))
    b = bound[1][bound[0]].fit
    assert b.sigma_px <= 1.2 + 1e-9
    xy = common.pose_errors(np.array([[*b.pose[:2], common.fold_yaw(b.pose[2])]]), truth)[0][0]
    assert xy < 0.5


def test_tracked_sweep_chose_the_regimes_bound():
    from analyses import pbr_breakdown
    res = json.loads((common.ROOT / "out" / "pbr_breakdown.json").read_text())
    sweep = res["blur_bound"]
    assert sweep["chosen"] == sweep["regime"] == R.get("pbr").blur_max_px
    assert [str(c) for c in pbr_breakdown.BLUR_CAPS] == list(sweep["metrics"])
    ref = sweep["metrics"]["None"]
    for k, r in sweep["metrics"].items():      # the recorded cost is the rule's, recomputed
        assert sweep["cost"][k] == pytest.approx(r["median_xy_mm"] / ref["median_xy_mm"]
                                                 + r["p95_xy_mm"] / ref["p95_xy_mm"])
    assert min(sweep["cost"], key=sweep["cost"].get) == str(sweep["chosen"])
