"""Export a trained run to ONNX and prove the export three ways.

A file on disk is not the finish line: a graph can be numerically close and still have a
permuted output order, a dropped normalisation or a wrong layout. So the export is checked
  1. tensor agreement: max |torch - onnx| over the outputs (the pose's and the score's) of
     every val image;
  2. task agreement: the whole val split run through ONNX Runtime, decoded exactly as
     training decodes it (common.outputs_to_pose) and scored by pose_metrics; every figure
     must equal the PyTorch one to two decimals;
  3. batch-1 latency, ONNX Runtime and PyTorch eager, at 1 thread and at all cores: median
     of many timed calls after warm-up. Batch 1 is what a perception node sees.

The graph's interface: input `images` float32 (B, 3, 128, 128) linear intensity in 8-bit
units 0..255 (scaling is inside the graph): a linear camera's raw pixel values, another
camera's decoded first through its response (common.to_nchw(images, response), as
predict.py does; feeding sRGB values straight in is the undecoded failure), output `outputs` float32 (B, 4) = x/XY_RANGE, y/XY_RANGE,
sin 4yaw, cos 4yaw; B is dynamic. A head with a score of its own (softargmax, centre:
model.peak_score) has a second output `score` float32 (B,) in [0, 1], computed beside the
pose by the same ops the pose's graph has (model.Scored); check 1 covers it too.

Reads  <run>/final.pt, data/<regime>/val_*.npy
Writes <run>/model.onnx, <run>/onnx_report.json
       <run> = common.run_dir(cnn_<head>, regime, tag) = runs/cnn_<head>_<regime>[_<tag>]

    python export_onnx.py --regime hard --head softargmax            # (time: out/step_times.json)
    python export_onnx.py --regime hard --head softargmax --tag s1   # a seed / ablation run
"""
import argparse
import os
import time
import warnings
from pathlib import Path

import numpy as np
import torch

from common import (DATASET_CAMERA, IMG, INPUT_KEY, ONNX_INPUT, ONNX_OUTPUT, ONNX_SCORE, RAW_INPUT,
                    REGIMES, UserError, get_regime, labels_to_pose, load_split, ort_outputs,
                    ort_session, outputs_to_pose, pose_metrics, run_dir)
from infra.files import atomic_path, write_json_atomic
from infra.tolerances import TOL_TORCH_ONNX
from infra.machine import environment_info
from infra.processes import run_main
from model import HEADS, Scored, load_checkpoint, predict_outputs, predict_scores, to_input

OPSET = 17
PARITY_KEYS = ("detect_rate", "median_xy_mm", "p95_xy_mm", "mean_xy_mm", "median_yaw_deg",
               "p95_yaw_deg", "radial_bias_mm")


def export(model, path, metadata=None):
    """model -> an ONNX graph at path (a temporary name, checked, renamed): outputs `outputs`,
    and `score` for a head with a score of its own (model.Scored: the same ops for the pose,
    the score beside them); metadata: {key: value} strings stored in the model
    (common.INPUT_KEY: a raw-input network)."""
    path = Path(path)
    tmp = atomic_path(path)
    names = [ONNX_OUTPUT] + ([ONNX_SCORE] if hasattr(model, "scored") else [])
    graph = Scored(model) if hasattr(model, "scored") else model
    # dynamo=False: the TorchScript exporter needs no onnxscript, which this machine lacks;
    # it warns that it is deprecated, which says nothing about this graph, so it is muted
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", category=DeprecationWarning)
        warnings.simplefilter("ignore", category=FutureWarning)
        torch.onnx.export(graph, torch.zeros(1, 3, IMG, IMG), str(tmp),
                          input_names=[ONNX_INPUT], output_names=names,
                          opset_version=OPSET, dynamo=False,
                          dynamic_axes={ONNX_INPUT: {0: "batch"},
                                        **{n: {0: "batch"} for n in names}})
    import onnx
    m = onnx.load(str(tmp))
    for k, v in (metadata or {}).items():
        m.metadata_props.add(key=str(k), value=str(v))
    onnx.checker.check_model(m)
    if metadata:
        onnx.save(m, str(tmp))
    os.replace(tmp, path)


def time_calls(fn, n):
    t = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter()
        fn()
        t[i] = time.perf_counter() - t0
    return t


def latencies(model, onnx_path, image, repeats=1000, rounds=5, warmup=30):
    """Batch-1 median latency (ms) for both engines at 1 thread and all cores. The four
    settings take turns in `rounds` rounds of repeats / rounds calls each, so a slow spell
    on this shared machine lands on all of them rather than on whichever ran last; the
    per-round medians are kept to show the spread."""
    x = to_input(image[None])
    xn = x.numpy()
    cores = os.cpu_count()
    settings = []
    for threads in sorted({1, cores}):
        sess = ort_session(onnx_path, threads)
        settings.append((f"onnx_{threads}t_ms", None, lambda s=sess: s.run(None, {ONNX_INPUT: xn})))
        settings.append((f"torch_{threads}t_ms", threads, lambda: model(x)))
    times = {name: [] for name, _, _ in settings}
    per_round = max(1, repeats // rounds)
    with torch.no_grad():
        for _ in range(rounds):
            for name, torch_threads, fn in settings:
                if torch_threads is not None:
                    torch.set_num_threads(torch_threads)
                time_calls(fn, warmup)
                times[name].append(time_calls(fn, per_round))
    torch.set_num_threads(cores)
    res = {name: float(np.median(np.concatenate(t)) * 1e3) for name, t in times.items()}
    res["round_medians_ms"] = {name: [round(float(np.median(r)) * 1e3, 4) for r in t]
                               for name, t in times.items()}
    res.update(cores=cores, repeats=per_round * rounds, rounds=rounds)
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--regime", required=True, choices=REGIMES)
    ap.add_argument("--head", required=True, choices=HEADS)
    ap.add_argument("--tag", default="", help="run tag: the default run dir is "
                    "common.run_dir(cnn_<head>, regime, tag), e.g. runs/cnn_softargmax_hard_s1")
    ap.add_argument("--run", type=Path, default=None,
                    help="run dir (default runs/cnn_<head>_<regime>[_<tag>])")
    ap.add_argument("--data", type=Path, default=None, help="data root (default data/)")
    ap.add_argument("--repeats", type=int, default=1000, help="timed batch-1 calls per setting")
    args = ap.parse_args(argv)
    from tqdm import tqdm
    run = args.run or run_dir(f"cnn_{args.head}", args.regime, args.tag or None)
    model, ck = load_checkpoint(run / "final.pt")
    if ck["head"] != args.head:
        raise UserError(f"{run}/final.pt holds a {ck['head']!r} head, not {args.head!r}")
    # any camera: the network was trained on a set of whichever camera (train.py) and takes
    # no camera to get wrong; its error on this val split is its own
    images, labels, _ = load_split(args.regime, "val", args.data, camera=DATASET_CAMERA)
    true = labels_to_pose(labels)
    steps = tqdm(total=4, desc="export + checks", unit="step")

    onnx_path = run / "model.onnx"
    (run / "onnx_report.json").unlink(missing_ok=True)      # the report marks a proven export
    raw = bool(ck.get("config", {}).get("raw_input"))
    export(model, onnx_path, {INPUT_KEY: RAW_INPUT} if raw else None)
    steps.update()
    sess = ort_session(onnx_path, os.cpu_count())
    # the whole val split through both engines, once: the elementwise check and the task
    # check then see the same outputs
    # decoded as train.py decoded it (a raw-input network: not at all)
    response = "linear" if raw else get_regime(args.regime).response
    t_out = predict_outputs(model, images, response=response)
    o_out = ort_outputs(sess, images, response=response)
    max_abs = float(np.abs(t_out - o_out).max())
    score_abs = None                    # the score output checked like the pose's
    if hasattr(model, "scored"):
        score_abs = float(np.abs(predict_scores(model, images, response=response)
                                 - ort_outputs(sess, images, response=response,
                                               output=ONNX_SCORE)).max())
    steps.update()
    torch_m = pose_metrics(outputs_to_pose(t_out), true)
    onnx_m = pose_metrics(outputs_to_pose(o_out), true)
    task_equal = all(round(torch_m[k], 2) == round(onnx_m[k], 2) for k in PARITY_KEYS)
    steps.update()
    lat = latencies(model, onnx_path, np.asarray(images[0]), args.repeats)
    steps.update()
    steps.close()

    report = {"run": run.name, "regime": args.regime, "head": args.head,
              "onnx_file": onnx_path.name, "onnx_bytes": onnx_path.stat().st_size,
              "opset": OPSET, "input": ONNX_INPUT, "output": ONNX_OUTPUT,
              "score_output": ONNX_SCORE if score_abs is not None else None,
              "tensor_max_abs_diff": max_abs, "score_max_abs_diff": score_abs,
              "tensor_images": len(images),
              "task_metrics_equal_2dp": task_equal, "torch_metrics": torch_m,
              "onnx_metrics": onnx_m, "latency": lat, "env": environment_info(os.cpu_count())}
    write_json_atomic(run / "onnx_report.json", report)
    c = lat["cores"]
    print(f"{run.name}: max |torch - onnx| = {max_abs:.2e} (score {score_abs}) on {len(images)} images; task metrics "
          f"{'EQUAL' if task_equal else 'DIFFER'} to 2 dp (median xy {onnx_m['median_xy_mm']:.2f}"
          f" mm); batch-1 latency onnx {lat['onnx_1t_ms']:.3f} ms @1t / "
          f"{lat[f'onnx_{c}t_ms']:.3f} ms @{c}t, torch {lat['torch_1t_ms']:.3f} ms @1t / "
          f"{lat[f'torch_{c}t_ms']:.3f} ms @{c}t -> wrote {onnx_path} and onnx_report.json")
    if max_abs > TOL_TORCH_ONNX or (score_abs or 0.0) > TOL_TORCH_ONNX or not task_equal:
        raise UserError(f"ONNX export of {run.name} does not reproduce PyTorch (max abs diff "
                        f"{max_abs:.2e}, score {score_abs}, task equal {task_equal})")


if __name__ == "__main__":
    run_main(main)
