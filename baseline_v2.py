"""Step 4: the fair classical baseline -- the same detector plus ONE scalar fitted on train.

The cube's top face is 0.03 m nearer the camera than its centre, so under the overhead
pinhole it is magnified and displaced away from the optical axis; the side walls the
camera also sees (the ones facing the axis) pull the silhouette back only part of the way.
Its centroid therefore sits outward of the true centre by an amount that grows with the
distance from the axis. The network absorbs that
from 12 000 labels; the baseline gets the same privilege and no more: one radial scale k,
fitted in closed form by least squares on the TRAIN split (of the regime itself; an
evaluation-only regime, pbr, names the one it fits on, regimes.Regime.fit_regime = hard),

    k = sum(r_meas * r_true) / sum(r_meas ** 2),    r = |(x, y)|,

and applied unchanged to val. The radial distance is measured from the optical axis, the
point the bias grows away from. k is fitted on the first K_FIT_IMAGES train images, not on
however many the dataset holds, so the tracked k (and every val figure) does not move when
data/<regime> is regenerated with a larger train split. v2's yaw is v1's, untouched.

Reads  data/<regime>/{train,val}_*.npy
Writes runs/cv_v2_<regime>/metrics.json  pose_metrics on val + k + latency
       runs/cv_v2_<regime>/preds_val.npy per-image [x, y, yaw], NaN = not detected

    python baseline_v2.py --regime hard --method sat     # (time: out/step_times.json)
"""
import argparse
import json
import math
from pathlib import Path

from common import (REGIMES, UserError, get_regime, labels_to_pose, load_split, run_dir,
                    tracked_run_dir)
from infra.processes import run_main
from v1.detect import METHODS, cv_predictor, cv_sat_detector, detect_poses, save_classical
from v1.radial import K_FIT_IMAGES, apply_radial_scale, fit_radial_scale


# --- predict.py --method cv-v2 (methods.PREDICTORS) -------------------------------------------
def read_k(path, make):
    try:
        k = json.loads(path.read_text())["k"]
    except (ValueError, KeyError, TypeError, OSError) as e:
        raise UserError(f"cannot read the radial scale \"k\" from {path} ({type(e).__name__}: "
                        f"{str(e)[:80]}): re-create it with `{make}`")
    if isinstance(k, bool) or not isinstance(k, (int, float)) or not math.isfinite(k) or k <= 0:
        raise UserError(f"{path}: \"k\" = {k!r} is not a positive number: re-create it with "
                        f"`{make}`")
    return float(k)


def load_cv_v2(path, threads=1, make="python baseline_v2.py --regime R --method sat"):
    """methods.PREDICTORS loader: path = a metrics.json holding "k" (make: the command that
    re-creates it, which methods.Predictor.load passes for the error messages)."""
    k = read_k(Path(path), make)
    sat = cv_predictor(cv_sat_detector())

    def predict(batch):
        return apply_radial_scale(sat(batch), k)
    predict.description = f"cv-v2 (k = {k:.4f})"
    return predict


def load_cv_v2_scored(path, threads=1, make="python baseline_v2.py --regime R --method sat"):
    """The scored loader (methods.Predictor.scored): v1's answer scaled by k, and v1's blob
    score (v1.detect.blob_score): k moves the pose, not the evidence."""
    from v1.detect import load_cv_scored
    k = read_k(Path(path), make)
    sat = load_cv_scored("sat")()

    def predict(batch):
        pose, scores = sat(batch)
        return apply_radial_scale(pose, k), scores
    predict.description = f"cv-v2 (k = {k:.4f})"
    return predict


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--regime", required=True, choices=REGIMES)
    ap.add_argument("--method", default="sat", choices=METHODS)
    ap.add_argument("--data", type=Path, default=None, help="data root (default data/)")
    ap.add_argument("--out", type=Path, default=None, help="run dir (default runs/cv_v2_<regime>)")
    ap.add_argument("--n-fit", type=int, default=K_FIT_IMAGES,
                    help=f"fit k on the first N train images (default {K_FIT_IMAGES})")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    if args.n_fit < 1:
        raise UserError("--n-fit must be at least 1")
    # an evaluation-only regime (pbr) fits on the regime its record names (hard): nothing
    # is fitted on its own images, as for the networks scored there
    fit_on = get_regime(args.regime).fit_regime or args.regime
    tr_img, tr_lab, _ = load_split(fit_on, "train", args.data)
    tr_img, tr_lab = tr_img[:args.n_fit], tr_lab[:args.n_fit]
    va_img, va_lab, meta = load_split(args.regime, "val", args.data)
    tr_pred, _ = detect_poses(tr_img, args.method, not args.no_progress, "fit on train")
    k, n_fit = fit_radial_scale(tr_pred, labels_to_pose(tr_lab))
    va_pred, secs = detect_poses(va_img, args.method, not args.no_progress, "score val")
    method_id = "cv_v2" if args.method == "sat" else f"cv_v2_{args.method}"   # methods.py id
    save_classical(args.out or tracked_run_dir(method_id, args.regime, meta),
                   method_id, args.regime, apply_radial_scale(va_pred, k), secs,
                   va_lab, meta, params=1, title=f"v2 {args.method}/{args.regime} (k = {k:.4f})",
                   k=k, k_fit_rows=n_fit, k_fit_split="train", k_fit_images=len(tr_img),
                   **({} if fit_on == args.regime else {"k_fit_regime": fit_on}))


if __name__ == "__main__":
    run_main(main)
