"""Step 5: the classical method that knows the geometry -- zero learned parameters.

v3 predicts the whole image of the cube from the pose and the camera (a common.CameraSpec:
the scene's constants by default, another with predict.py --camera FILE) -- an exact
anti-aliased silhouette, the camera blur, the shadow, linear colours -- and moves the
pose until the prediction matches the picture: a robust Gauss-Newton fit of each image on
its own, from v1's mask and start; the blob chosen is the one the fitted model explains.
v3.refine runs the same fit from another method's start (the hybrid's entry point). The
method, its phases, what each setting was chosen on (train images, except EDGE_ERR, moved
for an easy val p95, and refine's shape check, added for seed-7 hold-out misses) and what
limits it: docs/v3.md. The method is the package v3/ (v3/__init__.py lists its modules);
this file is its pipeline step and predict.py's loaders for it.

Reads  data/<regime>/val_*.npy
Writes runs/cv_v3_<regime>/metrics.json  pose_metrics + per-image latency (1 thread), params 0
       runs/cv_v3_<regime>/preds_val.npy per-image [x, y, yaw], NaN = not detected

    python baseline_v3.py --regime hard      # 2 000 val images (time: out/step_times.json;
                                             # per image: latency in its metrics.json)

Expected on hard val: 100 % detected, median xy 0.029 mm, p95 0.13 mm.
"""
import argparse
import dataclasses
import functools
import os
from pathlib import Path

# Latency is quoted on one thread. The fit's small least-squares solves go through NumPy's
# BLAS, which would otherwise spread them over every core; this only takes effect when
# this script is what imports NumPy (run as a step, or by check_claims), not on import.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import cv2  # noqa: E402

from common import (DATASET_CAMERA, DEFAULT_CAMERA, REGIMES, RESPONSE_NAMES,  # noqa: E402
                    UserError, get_regime, load_camera, load_split, recorded_camera,
                    tracked_run_dir)
from infra.processes import run_main  # noqa: E402
from v1.detect import save_classical  # noqa: E402
from v3.detect import MASK_METHOD, detect_poses_v3, detect_v3  # noqa: E402
from v3.geometry import Camera  # noqa: E402
from v3.hybrid import Hybrid  # noqa: E402
from v3.score import score_v3_pair, verified  # noqa: E402
from v3.settings import V3Settings  # noqa: E402


# --- predict.py's loaders (methods.PREDICTORS) ---------------------------------------------
# v3's and the hybrid's loaders take one V3Settings, built once by methods.Predictor from
# --regime and --camera (V3Settings.for_regime, its response replaced by the camera file's
# when that gives one); the default is the scene's camera and MuJoCo's linear renders.
def load_hybrid(path, threads, make="python export_onnx.py --regime R --head H",
                settings=V3Settings()):
    """predict.py --method hybrid's loader: path = the starting network's model.onnx (make:
    the command that creates it, which methods.Predictor.load passes for its errors)."""
    return Hybrid(path, threads, make, settings)


def load_hybrid_scored(path, threads, make="python export_onnx.py --regime R --head H",
                       settings=V3Settings()):
    """The hybrid's scored loader (methods.Predictor.scored): its poses and v3's verdict on
    each (Hybrid.last_scores)."""
    h = Hybrid(path, threads, make, settings, score=True)

    def predict(batch):
        pose = h(batch)
        return pose, h.last_scores.copy()
    predict.description = f"hybrid from {path}"
    return predict


def load_onnx_verified(path, threads, make="python export_onnx.py --regime R --head H",
                       response="linear"):
    """predict.py --method onnx --verify's scored loader (methods.Predictor.verify): the
    network's poses, v3's verification; response: the camera's, decoded for both."""
    from common import load_onnx
    return verified(load_onnx(path, threads, make, response), V3Settings(response=response))


def load_torch_verified(path, threads, make="python train.py --regime R", response="linear"):
    """predict.py --method torch --verify's scored loader: as load_onnx_verified, through
    final.pt."""
    from model import load_torch
    return verified(load_torch(path, threads, make, response), V3Settings(response=response))


def _described(predict, settings):
    """A cv-v3 predictor's description: its response, and whether --camera gave its camera."""
    camera = settings.spec
    predict.description = "cv-v3" + ("" if settings.response == "linear"
                                     else f" ({settings.response} response)")
    if camera is not None and camera.differences(DEFAULT_CAMERA):
        predict.description += " (camera from --camera)"
    return predict


def _refuse_unmodelled(settings):
    """A camera v3 cannot model (non-square pixels...) is refused before any image."""
    if settings.spec is not None:
        Camera(settings.spec.height, settings.edge_m, settings.spec)


def load_cv_v3(path=None, threads=1, make=None, settings=V3Settings()):
    """predict.py --method cv-v3's loader: v3's answers (v3.detect.detect_v3)."""
    from v1.detect import cv_predictor
    cv2.setNumThreads(1)          # as for cv-sat: one thread per 128 px image
    _refuse_unmodelled(settings)
    return _described(cv_predictor(functools.partial(detect_v3, settings=settings)), settings)


def load_cv_v3_scored(path=None, threads=1, make=None, settings=V3Settings()):
    """cv-v3's scored loader (methods.Predictor.scored): v3's answers and their scores
    (v3.score.score_v3)."""
    from v1.detect import scored_predictor
    cv2.setNumThreads(1)
    _refuse_unmodelled(settings)
    return _described(scored_predictor(functools.partial(score_v3_pair, settings=settings)),
                      settings)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--regime", required=True, choices=REGIMES)
    ap.add_argument("--data", type=Path, default=None, help="data root (default data/)")
    ap.add_argument("--out", type=Path, default=None, help="run dir (default runs/cv_v3_<regime>)")
    ap.add_argument("--response", default=None, choices=RESPONSE_NAMES,
                    help="the camera response the fit decodes (default: the regime's, "
                         "regimes.Regime.response); another one needs --out (no tracked run)")
    ap.add_argument("--edge-mm", type=float, default=None,
                    help="the cube's edge radius the model assumes, mm (default: the regime's, "
                         "regimes.Regime.edge_radius_m); another one needs --out")
    ap.add_argument("--camera", type=Path, default=None, metavar="FILE",
                    help="the camera the set was rendered from (common.load_camera); default: "
                         "the one its meta.json records (gen_dataset.py --camera), else the "
                         "scene's. A file that differs from the recorded one is refused")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    reg = get_regime(args.regime)
    own = reg.response
    edge_m = reg.edge_radius_m if args.edge_mm is None else args.edge_mm / 1000.0
    if edge_m != reg.edge_radius_m and args.out is None:
        raise UserError(f"--edge-mm {args.edge_mm:g} is not the {args.regime} regime's "
                        f"({1000 * reg.edge_radius_m:g} mm): that is no tracked run, give --out DIR")
    response = args.response or own
    if response != own and args.out is None:
        raise UserError(f"--response {response} is not the {args.regime} regime's ({own}): "
                        f"that is no tracked run, give --out DIR")
    # the set's own camera unless one is given, and a given one must be the set's: scoring
    # through another camera gives a confident wrong answer (common.load_split)
    given = load_camera(args.camera) if args.camera is not None else DATASET_CAMERA
    images, labels, meta = load_split(args.regime, "val", args.data, camera=given)
    spec = recorded_camera(meta)            # None (the scene's) for every tracked set
    if spec is not None:
        Camera(spec.height, edge_m, spec)   # refuses what v3 cannot model, before any image
    settings = dataclasses.replace(V3Settings.for_regime(reg, camera=spec), response=response,
                                   edge_m=edge_m)
    pred, secs = detect_poses_v3(images, not args.no_progress, settings=settings)
    extra = {} if response == "linear" else {"response": response}
    if edge_m:
        extra["edge_radius_m"] = edge_m
    if reg.blur_max_px is not None:
        extra["blur_max_px"] = reg.blur_max_px
    if spec is not None:
        extra["camera"] = spec.as_dict()
    save_classical(args.out or tracked_run_dir("cv_v3", args.regime, meta), "cv_v3",
                   args.regime, pred, secs, labels, meta, params=0,
                   title=f"v3 {MASK_METHOD}/{args.regime} ({response} response)", **extra)


if __name__ == "__main__":
    run_main(main)

