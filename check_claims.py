"""Re-check the tracked results (verify.sh tiers 2 and 3) against freshly computed ones.

Tier 2, classical: every tracked runs/{cv,v2,v3}_*/metrics.json is recomputed by running
its script again on the current data/ into a temporary folder, and each accuracy figure
must match the tracked one within the tolerance below (the detection count exactly).
Tier 3, learned: every tracked runs/<regime>_<head>/final.pt is re-scored on val through
PyTorch (against metrics.json) and its model.onnx through ONNX Runtime (against
onnx_report.json); then predict.py is run on the hard val split saved as PNG files and must
reproduce the same figures. Latency is printed beside the tracked figure but not asserted: on a
shared 2-core machine it is a measurement, not a reproducible claim.

Reads  runs/*/metrics.json, runs/*/onnx_report.json, runs/*/final.pt, runs/*/model.onnx, data/
Writes nothing (temporary folders only). Exit 1 when any claim fails, 2 on missing input.

    python check_claims.py --tier 2      # ~1 min
    python check_claims.py --tier 3      # ~30 s
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from common import (RUNS_DIR, UserError, labels_to_pose, load_split, ort_outputs, ort_session,
                    outputs_to_pose, pose_metrics, run_main)

# Rendering, the detector and the nets are deterministic on one machine kind, so a fresh run
# normally reproduces the tracked figures exactly; the slack only covers another llvmpipe or
# BLAS build rounding a few boundary pixels differently. It is the smaller of an absolute
# and a relative bound (with a small floor), so that v3's 0.03 mm median is held to a few
# percent, not to a 0.02 mm bound that would let it get 70 % worse unnoticed.
TOL_ABS = {"median_xy_mm": 0.02, "p95_xy_mm": 0.05, "mean_xy_mm": 0.02, "median_yaw_deg": 0.02,
           "p95_yaw_deg": 0.05, "radial_bias_mm": 0.02}
TOL_REL = 0.05
TOL_FLOOR = 0.002
TOL_DETECTED = 0          # the detection count must be identical
TOL_K = 1e-3              # v2's fitted radial scale


def tolerance(key, tracked_value):
    return max(TOL_FLOOR, min(TOL_ABS[key], TOL_REL * abs(tracked_value)))


SCRIPTS = {"cv_red": ["baseline_cv.py", "--method", "red"],
           "cv_sat": ["baseline_cv.py", "--method", "sat"],
           "cv_v2": ["baseline_v2.py", "--method", "sat"],
           "cv_v3": ["baseline_v3.py"]}


def compare(name, tracked, fresh):
    """Lines describing every mismatch between a tracked and a fresh metrics dict."""
    bad = []
    if tracked.get("n") != fresh["n"]:
        return [f"{name}: scored {fresh['n']} val images, tracked {tracked['n']} "
                f"(regenerate data/ with the README's gen_dataset.py defaults)"]
    if abs(tracked["n_detected"] - fresh["n_detected"]) > TOL_DETECTED:
        bad.append(f"{name}: detected {fresh['n_detected']}, tracked {tracked['n_detected']}")
    for k in TOL_ABS:
        a, b = tracked.get(k, np.nan), fresh[k]
        tol = tolerance(k, a)
        if not (np.isnan(a) and np.isnan(b)) and not abs(a - b) <= tol:
            bad.append(f"{name}: {k} {b:.4f}, tracked {a:.4f} (tolerance {tol})")
    return bad


def load_json(path):
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise UserError(f"cannot read {path}: {e}")


def tier2(runs, data):
    failures, checked = [], 0
    for mpath in sorted(runs.glob("*/metrics.json")):
        tracked = load_json(mpath)
        if tracked.get("method") not in SCRIPTS:
            continue
        name = mpath.parent.name
        _, _, meta = load_split(tracked["regime"], "val", data)   # one line if data/ is missing
        if meta.get("seed") != tracked.get("data_seed"):
            failures.append(f"{name}: data/{tracked['regime']} was generated with seed "
                            f"{meta.get('seed')}, the tracked run with {tracked.get('data_seed')}")
            continue
        with tempfile.TemporaryDirectory() as tmp:
            cmd = [sys.executable, *SCRIPTS[tracked["method"]], "--regime", tracked["regime"],
                   "--out", tmp, "--no-progress"] + (["--data", str(data)] if data else [])
            r = subprocess.run(cmd, capture_output=True, text=True, cwd=Path(__file__).parent)
            if r.returncode != 0:
                failures.append(f"{name}: {' '.join(cmd[1:3])} failed: "
                                f"{(r.stderr.strip().splitlines() or ['?'])[-1]}")
                continue
            fresh = load_json(Path(tmp) / "metrics.json")
        bad = compare(name, tracked, fresh)
        if "k" in tracked and abs(tracked["k"] - fresh["k"]) > TOL_K:
            bad.append(f"{name}: k {fresh['k']:.5f}, tracked {tracked['k']:.5f}")
        checked += 1
        print(f"  {'FAIL' if bad else 'ok  '} {name:16s} median xy {fresh['median_xy_mm']:.2f} mm "
              f"(tracked {tracked['median_xy_mm']:.2f}), detect {fresh['n_detected']}/{fresh['n']}"
              f", latency {fresh['latency_ms']:.3f} ms (tracked {tracked['latency_ms']:.3f})")
        failures += bad
    return checked, failures


def tier3(runs, data, threads):
    import torch
    from model import load_checkpoint
    from train import predict_outputs
    torch.set_num_threads(threads)
    failures, checked = [], 0
    for ck in sorted(runs.glob("*/final.pt")):
        run = ck.parent
        tracked = load_json(run / "metrics.json")
        images, labels, _ = load_split(tracked["regime"], "val", data)
        true = labels_to_pose(labels)
        model, _ = load_checkpoint(ck)
        t_out = predict_outputs(model, images)
        fresh = pose_metrics(outputs_to_pose(t_out), true)
        bad = compare(f"{run.name} (torch)", tracked, fresh)
        rep_path = run / "onnx_report.json"
        if not rep_path.exists() or not (run / "model.onnx").exists():
            bad.append(f"{run.name}: model.onnx / onnx_report.json missing "
                       f"(python export_onnx.py --regime {tracked.get('regime')} "
                       f"--head {tracked.get('head')})")
        else:
            rep = load_json(rep_path)
            o_out = ort_outputs(ort_session(run / "model.onnx", threads), images)
            o_fresh = pose_metrics(outputs_to_pose(o_out), true)
            bad += compare(f"{run.name} (onnx)", rep.get("onnx_metrics", {}), o_fresh)
            diff = float(np.abs(t_out - o_out).max())
            if diff > 1e-4:
                bad.append(f"{run.name}: max |torch - onnx| = {diff:.2e} over val (> 1e-4)")
        checked += 1
        print(f"  {'FAIL' if bad else 'ok  '} {run.name:16s} median xy {fresh['median_xy_mm']:.2f} mm "
              f"(tracked {tracked['median_xy_mm']:.2f}), p95 {fresh['p95_xy_mm']:.2f} "
              f"(tracked {tracked['p95_xy_mm']:.2f}), torch and onnx")
        failures += bad
    return checked, failures


def predict_folder_check(runs, data, threads, run_name="cnn_softargmax_hard"):
    """predict.py, the user's entry point, run on the val split written out as PNG files,
    must reproduce the tracked ONNX metrics (its records round x, y to 1 um, yaw to 1e-3 deg)."""
    from PIL import Image
    rep_path = runs / run_name / "onnx_report.json"
    if not rep_path.exists():
        return [f"{run_name}: onnx_report.json missing, cannot check predict.py"]
    rep = load_json(rep_path)
    images, labels, _ = load_split(rep["regime"], "val", data)
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(len(images)):
            Image.fromarray(np.asarray(images[i])).save(Path(tmp) / f"{i:05d}.png")
        cmd = [sys.executable, "predict.py", tmp, "--method", "onnx", "--model",
               str(runs / run_name / "model.onnx"), "--threads", str(threads), "--no-progress"]
        r = subprocess.run(cmd, capture_output=True, text=True, cwd=Path(__file__).parent)
    if r.returncode != 0:
        return [f"predict.py failed: {(r.stderr.strip().splitlines() or ['?'])[-1]}"]
    recs = [json.loads(line) for line in r.stdout.splitlines()]
    if len(recs) != len(labels):
        return [f"predict.py returned {len(recs)} records for {len(labels)} val PNGs"]
    pred = np.array([[np.nan] * 3 if not d["detected"] else
                     [d["x_m"], d["y_m"], np.radians(d["yaw_deg"])] for d in recs])
    fresh = pose_metrics(pred, labels_to_pose(labels))
    tail = r.stderr.strip().splitlines()[-1] if r.stderr.strip() else ""
    print(f"  predict.py on {len(recs)} val PNGs: median xy {fresh['median_xy_mm']:.2f} mm "
          f"(tracked onnx {rep['onnx_metrics']['median_xy_mm']:.2f}); {tail}")
    return compare("predict.py folder", rep.get("onnx_metrics", {}), fresh)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tier", type=int, required=True, choices=(2, 3))
    ap.add_argument("--runs", type=Path, default=RUNS_DIR)
    ap.add_argument("--data", type=Path, default=None, help="data root (default data/)")
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    args = ap.parse_args(argv)
    if args.tier == 2:
        checked, failures = tier2(args.runs, args.data)
    else:
        checked, failures = tier3(args.runs, args.data, args.threads)
        if checked:
            failures += predict_folder_check(args.runs, args.data, args.threads)
    if checked == 0:
        raise UserError(f"no tracked runs for tier {args.tier} under {args.runs}")
    for f in failures:
        print(f"MISMATCH {f}")
    print(f"tier {args.tier}: {checked} runs checked, {len(failures)} mismatches")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    run_main(main)
