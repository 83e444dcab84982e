"""Batch-1 ONNX Runtime latency of several exported networks, measured interleaved in one run.

Latency on a shared 2-core VM moves by up to 2x between runs, so two networks are only
compared inside one run: every model takes its turn in each of `rounds` rounds of timed
calls on the same image (a slow spell lands on all of them), after a warm-up. The figure
kept per model is the median over all its timed calls; the per-round medians show the
spread.

Reads  <run>/model.onnx for each run given (default: the seed-recipe architecture, the deployed
       network and the field network), data/<regime>/val_images.npy (one image)
Writes out/onnx_latency.json   batch-1 latency, and throughput at batch 64: the bare graph
                                against predict's default network path (its score included)

    python analyses/onnx_latency.py
"""
import argparse
import time
from pathlib import Path

import numpy as np

import sys

if not __package__:   # run as a file (python analyses/x.py): import from the repo root, not analyses/
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common import OUT_DIR, ONNX_INPUT, ONNX_SCORE, ROOT, UserError, load_split, ort_session, run_dir, to_nchw
from infra.files import write_json_atomic
from infra.machine import environment_info
from infra.processes import run_main


def default_runs():
    """The seed-recipe architecture's run, then the networks predict.py deploys on hard and field
    (methods.NETWORK_BY_REGIME)."""
    import methods
    runs = [run_dir("cnn_softargmax", "hard"), methods.model_path("onnx", "hard").parent]
    field = methods.model_path("onnx", "field").parent
    return runs + ([field] if (field / "model.onnx").exists() else [])


def measure(paths, image, threads=1, calls=400, rounds=5, warmup=30):
    x = to_nchw(image[None])
    sessions = {str(p): ort_session(p / "model.onnx", threads) for p in paths}
    for s in sessions.values():
        for _ in range(warmup):
            s.run(None, {ONNX_INPUT: x})
    times = {k: [] for k in sessions}
    per = max(1, calls // rounds)
    for _ in range(rounds):
        for k, s in sessions.items():
            t = np.empty(per)
            for i in range(per):
                t0 = time.perf_counter()
                s.run(None, {ONNX_INPUT: x})
                t[i] = time.perf_counter() - t0
            times[k].append(t * 1e3)
    return {k: {"median_ms": round(float(np.median(np.concatenate(v))), 4),
                "round_medians_ms": [round(float(np.median(r)), 4) for r in v]}
            for k, v in times.items()}


def throughput(paths, images, threads=1, batch=64, rounds=5, warmup=3):
    """Images per second at `batch` images a call, two ways per model with a score output
    (the others are left out: predict's default path needs it), interleaved: the bare
    graph (ONNX Runtime on a batch already in the graph's layout, the pose output alone)
    and predict.py's default network path (methods.PREDICTORS["onnx"].load_scored: a uint8
    batch in, decoded (to_nchw), poses and the network's own score out). Each round times
    every batch of `images` once per way; the figure is the total images over the total
    seconds of all rounds, and "ratio" the default path's rate over the bare one's."""
    import methods
    images = np.asarray(images)
    chunks = [images[i:i + batch] for i in range(0, len(images) - batch + 1, batch)]
    out = {}
    for p in paths:
        sess = ort_session(p / "model.onnx", threads)
        if ONNX_SCORE not in [o.name for o in sess.get_outputs()]:
            continue        # an export without the score (the seed recipe's): not predict's

        xs = [to_nchw(c) for c in chunks]
        scored = methods.PREDICTORS["onnx"].load_scored(p / "model.onnx", threads)
        ways = {"bare": lambda x, c: sess.run(None, {ONNX_INPUT: x}),
                "predict_default": lambda x, c: scored(c)}
        secs = {k: 0.0 for k in ways}
        for _ in range(warmup):
            for f in ways.values():
                f(xs[0], chunks[0])
        for _ in range(rounds):
            for k, f in ways.items():
                t0 = time.perf_counter()
                for x, c in zip(xs, chunks):
                    f(x, c)
                secs[k] += time.perf_counter() - t0
        n = rounds * batch * len(chunks)
        rate = {k: n / v for k, v in secs.items()}
        out[str(p)] = {"bare_img_s": round(rate["bare"], 1),
                       "predict_default_img_s": round(rate["predict_default"], 1),
                       "ratio": round(rate["predict_default"] / rate["bare"], 3)}
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="*", type=Path, help="run directories holding model.onnx")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--calls", type=int, default=1000, help="timed calls per model")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--out", type=Path, default=OUT_DIR / "onnx_latency.json")
    ap.add_argument("--data", type=Path, default=None, help="data root (default data/)")
    ap.add_argument("--batch", type=int, default=64,
                    help="images per call of the throughput measurement (bare graph against "
                         "predict's default network path, its score included)")
    ap.add_argument("--batches", type=int, default=10,
                    help="batches of hard val per throughput round")
    a = ap.parse_args(argv)
    if min(a.threads, a.calls, a.rounds) < 1:
        raise UserError("--threads, --calls and --rounds must be at least 1")
    runs = a.runs or default_runs()
    images, _, _ = load_split("hard", "val", a.data)
    if min(a.batch, a.batches) < 1:
        raise UserError("--batch and --batches must be at least 1")
    # a small set (a smoke test's) gives what it has: one batch of all its images at most
    a.batch = min(a.batch, len(images))
    a.batches = max(1, min(a.batches, len(images) // a.batch))
    res = measure(runs, np.asarray(images[0]), a.threads, a.calls, a.rounds)

    def rel(d):
        return {str(Path(k).resolve().relative_to(ROOT)) if Path(k).resolve().is_relative_to(ROOT)
                else k: v for k, v in d.items()}
    rate = rel(throughput(runs, images[:a.batch * a.batches], a.threads, a.batch, a.rounds))
    res = rel(res)
    write_json_atomic(a.out, {"threads": a.threads, "calls": a.calls, "rounds": a.rounds,
                              "batch": 1, "env": environment_info(a.threads), "models": res,
                              "throughput": {"batch": a.batch, "images": a.batch * a.batches,
                                             "models": rate}})
    for k, v in res.items():
        print(f"{k}: {v['median_ms']:.3f} ms (rounds {v['round_medians_ms']})" + (
            f"; batch {a.batch}: bare {rate[k]['bare_img_s']:.0f} img/s, predict's default path "
            f"{rate[k]['predict_default_img_s']:.0f} img/s ({rate[k]['ratio']:.2f} of bare)"
            if k in rate else ""))
    print(f"wrote {a.out}")


if __name__ == "__main__":
    run_main(main)
