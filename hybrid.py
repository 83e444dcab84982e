"""The hybrid method: the network finds the cube, the geometric model refines it.

Render-and-compare in miniature (DeepIM, Li et al. ECCV 2018; FoundationPose, Wen et al.
CVPR 2024, do it at scale with learned refiners): a network trained on the field regime
answers for every image, which solves the part a hand-written detector is worst at on a
cluttered table -- which blob is the cube -- and its answer (within a few mm, a degree or
two) starts v3's exact-silhouette fit (v3.refine.refine), which needs no learning and
reaches sub-0.1 mm where its model holds. The fit diverges when the network answered about
something else (it fails, travels more than v3.refine.MAX_MOVE_MM from the start, finds
no edge, its silhouette does not match the image there, or the blob there fails
detection's shape check). Then the answer comes from
v3's own candidate search (v3.detect.detect_v3: every blob fitted, the one the cube model
explains best wins), and only when that finds no blob at all is the network's answer kept
(the fallback). The run counts both. A hand-over to the search means the model could not
confirm the network's answer there: mostly a peak on a distractor, sometimes the cube
under a fit that gave up (too little contrast, too little overlap with the masks).

Nothing is fitted on any dataset here beyond the network's own training, but one choice
was made on an evaluation set: refine's shape check was added because it cut the misses on
the seed-7 hold-out set from 2 to 1 of 2 000 (commit 7b9e810), so that set is no untouched
test of this method (docs/v3.md, "What was chosen on what").

Reads  data/<regime>/val_*.npy, the deployed field network's model.onnx
       (methods.FIELD_NETWORK: runs/cnn_centre_field_n24k; --model to change)
Writes runs/hybrid_<regime>/metrics.json  pose_metrics + v3-search and fallback counts + latency
       runs/hybrid_<regime>/preds_val.npy per-image [x, y, yaw]

    python hybrid.py --regime field        # 2 000 images (time: out/step_times.json;
                                           # per image: latency in its metrics.json)
    python hybrid.py --regime pbr          # the same network and v3 on the second renderer;
                                           # v3 and the network decode the regime's
                                           # camera response (sRGB)
"""
import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")     # latency is quoted on one thread

import numpy as np

from common import (DATASET_CAMERA, REGIMES, ROOT, get_regime, labels_to_pose,
                    load_camera, load_split, recorded_camera, run_dir,
                    summary_line, tracked_run_dir)
from infra.files import save_run
from infra.machine import environment_info
from infra.processes import run_main
from v3.hybrid import Hybrid    # the method's stages (baseline_v3's loader makes them too)
from v3.settings import V3Settings


def default_model():
    """The start: the field network predict.py deploys (methods.FIELD_NETWORK)."""
    import methods
    return methods.model_path("hybrid", "field")


def export_command():
    import methods
    return methods.make_command("hybrid", "field")


def run(images, progress=True, model_path=None, threads=1, batch=64, settings=V3Settings()):
    from tqdm import tqdm
    h = Hybrid(model_path or default_model(), threads, export_command(), settings)
    preds, secs = [], []
    for i in tqdm(range(0, len(images), batch), desc="hybrid", disable=not progress):
        chunk = np.asarray(images[i:i + batch])
        t0 = time.perf_counter()
        preds.append(h(chunk))
        secs.append((time.perf_counter() - t0) / len(chunk))
    return np.concatenate(preds), h, float(np.median(secs)) * 1e3


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--regime", required=True, choices=REGIMES)
    ap.add_argument("--model", type=Path, default=None, help="starting network (model.onnx)")
    ap.add_argument("--data", type=Path, default=None, help="data root (default data/)")
    ap.add_argument("--out", type=Path, default=None, help="run dir (default runs/hybrid_<R>)")
    ap.add_argument("--camera", type=Path, default=None, metavar="FILE",
                    help="the camera the set was rendered from (common.load_camera); default: "
                         "the one its meta.json records (gen_dataset.py --camera), else the "
                         "scene's. A file that differs from the recorded one is refused")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    # the set's own camera unless one is given, and a given one must be the set's
    # (common.load_split): v3's refinement through another camera answers confidently wrong
    given = load_camera(a.camera) if a.camera is not None else DATASET_CAMERA
    images, labels, meta = load_split(a.regime, "val", a.data, camera=given)
    camera = recorded_camera(meta)          # None (the scene's) for every tracked set
    reg = get_regime(a.regime)
    response = reg.response
    pred, h, ms = run(images, not a.no_progress, a.model,
                      settings=V3Settings.for_regime(reg, camera=camera))
    net_metrics = (a.model or default_model()).parent / "metrics.json"
    params = json.loads(net_metrics.read_text())["params"] if net_metrics.exists() else None
    info = {"method": "hybrid", "regime": a.regime, "split": "val", "params": params,
            "start_network": str(a.model or default_model().relative_to(ROOT)),
            "n_searched": h.searched, "searched_rate": h.searched / max(h.n, 1),
            "n_fallback": h.fallbacks, "fallback_rate": h.fallbacks / max(h.n, 1),
            **({} if response == "linear" else {"response": response}),
            **({"edge_radius_m": reg.edge_radius_m} if reg.edge_radius_m else {}),
            **({"blur_max_px": reg.blur_max_px} if reg.blur_max_px is not None else {}),
            **({"camera": camera.as_dict()} if camera is not None else {}),
            "latency_ms": round(ms, 4),
            "latency_note": "median per image over batches of 64, ONNX start + v3 refine "
                            "(+ v3 search where the fit diverged), 1 thread",
            "data_seed": meta.get("seed"), "env": environment_info(1)}
    out = a.out or tracked_run_dir("hybrid", a.regime, meta)
    m = save_run(out, pred, labels_to_pose(labels), info)
    print(summary_line(f"hybrid/{a.regime}", m) +
          f", v3 search {h.searched}/{h.n}, "
          f"fallback {h.fallbacks}/{h.n}, {ms:.2f} ms/img -> wrote {out}/")


if __name__ == "__main__":
    run_main(main)
