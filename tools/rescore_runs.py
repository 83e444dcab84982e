"""Re-score every tracked run with the current common.pose_metrics, without re-running it.

A run keeps its per-image val predictions (runs/*/preds_val.npy), so a change to the scoring
function (a new figure, a redefined one) is applied by scoring those predictions again
against the val labels: no retraining, no re-detection, and every non-scoring field
(latency, k, history, environment) is kept as it is. onnx_report.json holds two score
blocks: torch_metrics comes from the same preds_val.npy; onnx_metrics needs the ONNX
Runtime outputs, which are recomputed from the tracked model.onnx (inference only). Both
are accepted only if every figure the old scoring already had is reproduced (else the
predictions are not the ones the run was scored on and the script refuses).

Reads  runs/*/metrics.json, runs/*/preds_val.npy, runs/*/model.onnx, data/<regime>/val_*
Writes runs/*/metrics.json, runs/*/onnx_report.json (scoring fields only)

    python tools/rescore_runs.py             # prints old -> new for the changed figures
    python tools/rescore_runs.py --dry-run   # the same, writes nothing
"""
import argparse
import json
import os
from pathlib import Path

import numpy as np

import sys

if not __package__:   # run as a file (python tools/x.py): import from the repo root, not tools/
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common import (RUNS_DIR, SCORING_KEYS, UserError, get_regime, labels_to_pose, load_split,
                    ort_outputs, ort_session, outputs_to_pose, pose_metrics)
from infra.files import write_json_atomic
from infra.processes import run_main
from infra.tolerances import TOL_RESCORE_ONNX_REL, TOL_RESCORE_PREDS_REL

# an unchanged figure recomputed from the same predictions must agree to rounding; ONNX
# outputs are recomputed (on this CPU, with its thread split): infra/tolerances.py says how far apart
SAME_TOL = {"preds": TOL_RESCORE_PREDS_REL, "onnx": TOL_RESCORE_ONNX_REL}


def merged(old, new):
    """old with its scoring fields replaced by new's, in old's key order; within_5mm, which
    runs scored before it existed lack, goes right after detect_rate (as pose_metrics
    orders it)."""
    out = {}
    for k, v in old.items():
        out[k] = new[k] if k in SCORING_KEYS else v
        if k == "detect_rate" and "within_5mm" not in old:
            out["within_5mm"] = new["within_5mm"]
    return {**out, **{k: new[k] for k in SCORING_KEYS if k not in out}}


def check_same(name, old, new, tol):
    """The figures old already had, except those whose definition changed, must agree."""
    for k in SCORING_KEYS:
        if k in old and k not in CHANGED:
            a, b = old[k], new[k]
            if not (np.isnan(a) and np.isnan(b)) and abs(a - b) > tol * max(1.0, abs(a)):
                raise UserError(f"{name}: {k} re-scores to {b!r}, tracked {a!r}: its predictions "
                                f"are not the ones it was scored on; re-run the method instead")


CHANGED = ("radial_bias_mm", "within_5mm")      # the figures this rescore exists to update


def rescore(runs, data, dry_run):
    labels_cache = {}

    def truth(regime):
        if regime not in labels_cache:
            images, labels, _ = load_split(regime, "val", data)
            labels_cache[regime] = images, labels_to_pose(labels)
        return labels_cache[regime]

    for mpath in sorted(Path(runs).glob("*/metrics.json")):
        run = mpath.parent
        preds = run / "preds_val.npy"
        if not preds.exists():
            print(f"  skip {run.name}: no preds_val.npy")
            continue
        old = json.loads(mpath.read_text())
        images, true = truth(old["regime"])
        new = pose_metrics(np.load(preds), true)
        check_same(run.name, old, new, SAME_TOL["preds"])
        print(f"  {run.name:22s} radial bias {old.get('radial_bias_mm', np.nan):+.3f} -> "
              f"{new['radial_bias_mm']:+.3f} mm, within 5 mm {100 * new['within_5mm']:.2f} %")
        if not dry_run:
            write_json_atomic(mpath, merged(old, new))
        rpath = run / "onnx_report.json"
        if not rpath.exists():
            continue
        rep = json.loads(rpath.read_text())
        check_same(f"{run.name} torch_metrics", rep["torch_metrics"], new, SAME_TOL["preds"])
        o_out = ort_outputs(ort_session(run / rep.get("onnx_file", "model.onnx"),
                                        rep.get("env", {}).get("threads", os.cpu_count())), images,
                            response=get_regime(old["regime"]).response)
        onew = pose_metrics(outputs_to_pose(o_out), true)
        check_same(f"{run.name} onnx_metrics", rep["onnx_metrics"], onew, SAME_TOL["onnx"])
        print(f"  {run.name + ' (onnx)':22s} radial bias "
              f"{rep['onnx_metrics'].get('radial_bias_mm', np.nan):+.3f} -> "
              f"{onew['radial_bias_mm']:+.3f} mm, within 5 mm {100 * onew['within_5mm']:.2f} %")
        rep["torch_metrics"] = merged(rep["torch_metrics"], new)
        rep["onnx_metrics"] = merged(rep["onnx_metrics"], onew)
        # export_onnx's parity flag covers the scoring figures; redo it with the new ones
        rep["task_metrics_equal_2dp"] = all(round(new[k], 2) == round(onew[k], 2)
                                            for k in SCORING_KEYS[2:])
        if not dry_run:
            write_json_atomic(rpath, rep)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=Path, default=RUNS_DIR)
    ap.add_argument("--data", type=Path, default=None, help="data root (default data/)")
    ap.add_argument("--dry-run", action="store_true")
    args = ap.parse_args(argv)
    rescore(args.runs, args.data, args.dry_run)


if __name__ == "__main__":
    run_main(main)
