"""v2's radial scale: v1's answers scaled about the optical axis by one k fitted on train
(the method and its reasons: baseline_v2.py, v2's step, which holds its predict.py loaders).
"""
import numpy as np

from common import UserError

# the tracked runs fitted k on 12 000 train images, the size every regime's train split had
K_FIT_IMAGES = 12000


def fit_radial_scale(pred, true):
    """Closed-form least squares for k in k * r_meas ~ r_true over the detected rows."""
    ok = ~np.isnan(pred).any(axis=1)
    if not ok.any():
        raise UserError("the detector found nothing on train: cannot fit the radial scale")
    r_meas = np.hypot(pred[ok, 0], pred[ok, 1])
    r_true = np.hypot(true[ok, 0], true[ok, 1])
    return float((r_meas * r_true).sum() / (r_meas ** 2).sum()), int(ok.sum())


def apply_radial_scale(pred, k):
    """Scale (x, y) about the optical axis by k; yaw is untouched, NaN rows stay NaN."""
    out = np.array(pred, dtype=np.float64, copy=True)
    out[:, :2] *= k
    return out
