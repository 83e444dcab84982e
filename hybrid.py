"""The hybrid method: the network finds the cube, the geometric model refines it.

Render-and-compare in miniature (DeepIM, Li et al. ECCV 2018; FoundationPose, Wen et al.
CVPR 2024, do it at scale with learned refiners): a network trained on the field regime
answers for every image, which solves the part a hand-written detector is worst at on a
cluttered table -- which blob is the cube -- and its answer (within a few mm, a degree or
two) starts v3's exact-silhouette fit (baseline_v3.refine), which needs no learning and
reaches sub-0.1 mm where its model holds. When the fit diverges (it fails, travels more
than baseline_v3.MAX_MOVE_MM from the start, finds no edge, or its silhouette does not match
the image there), the network's own answer is kept, and the run says how often that happened.

Nothing is fitted on any dataset here beyond the network's own training.

Reads  data/<regime>/val_*.npy, runs/cnn_centre_field/model.onnx (--model to change)
Writes runs/hybrid_<regime>/metrics.json  pose_metrics + fallback rate + latency
       runs/hybrid_<regime>/preds_val.npy per-image [x, y, yaw]

    python hybrid.py --regime field        # ~15 s here (2 000 images)
"""
import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")     # latency is quoted on one thread

import numpy as np

from common import (REGIMES, UserError, environment_info, labels_to_pose, load_split,
                    ort_outputs, ort_session, outputs_to_pose, run_dir, run_main, save_run,
                    summary_line)

NETWORK = ("cnn_centre", "field")     # (method id, regime) of the network that starts the fit


def default_model():
    return run_dir(*NETWORK) / "model.onnx"


class Hybrid:
    """predict(batch) -> (B, 3) poses; counts the fits that fell back to the network."""

    def __init__(self, model_path=None, threads=1):
        self.sess = ort_session(model_path or default_model(), threads,
                                make_cmd="python export_onnx.py --regime field --head centre")
        self.n = self.fallbacks = 0

    def __call__(self, batch):
        from baseline_v3 import refine
        starts = outputs_to_pose(ort_outputs(self.sess, np.asarray(batch)))
        out = np.empty_like(starts)
        for i, (rgb, start) in enumerate(zip(batch, starts)):
            pose, info = refine(np.asarray(rgb), start)
            out[i] = start if info.diverged else pose
            self.fallbacks += bool(info.diverged)
        self.n += len(batch)
        return out


def load_hybrid(path, threads, make=None):
    """methods.PREDICTORS loader: path = the starting network's model.onnx (make: the
    command that creates it, which predict.py passes for its error messages)."""
    return Hybrid(path, threads)


def run(images, progress=True, model_path=None, threads=1, batch=64):
    from tqdm import tqdm
    h = Hybrid(model_path, threads)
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
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    images, labels, meta = load_split(a.regime, "val", a.data)
    pred, h, ms = run(images, not a.no_progress, a.model)
    net_metrics = run_dir(*NETWORK) / "metrics.json"
    params = json.loads(net_metrics.read_text())["params"] if net_metrics.exists() else None
    info = {"method": "hybrid", "regime": a.regime, "split": "val", "params": params,
            "start_network": str(a.model or default_model().relative_to(default_model().parents[2])),
            "n_fallback": h.fallbacks, "fallback_rate": h.fallbacks / max(h.n, 1),
            "latency_ms": round(ms, 4),
            "latency_note": "median per image over batches of 64, ONNX start + v3 refine, 1 thread",
            "data_seed": meta.get("seed"), "env": environment_info(1)}
    out = a.out or run_dir("hybrid", a.regime)
    m = save_run(out, pred, labels_to_pose(labels), info)
    print(summary_line(f"hybrid/{a.regime}", m) +
          f", fallback {h.fallbacks}/{h.n}, {ms:.2f} ms/img -> wrote {out}/")


if __name__ == "__main__":
    run_main(main)
