"""Where field val's errors come from: every tracked field run's answers split by the draws.

The field regime records every draw per image (data/field/val_params.npz: JPEG quality, blur
width, distractor count, texture kind, ...), so a failure can be traced to its cause. This
script takes each tracked field run's answers as they are (runs/<method>_field*/preds_val.npy:
nothing is re-run) and scores them per slice of one draw at a time, through the same
pose_metrics as every table: JPEG off / on (and quality below / from the middle of its
range), blur width in thirds of its range, distractor count, texture kind. FINDINGS.md's
field reading quotes the JPEG split; verify.sh (tier 2) recomputes the file and compares it.

Reads  data/field/val_{labels.npy,params.npz}, runs/*_field*/preds_val.npy (the registry's
       field runs and the deployed field network's seeds)
Writes out/field_breakdown.json (temporary name, then renamed)

    python analyses/field_breakdown.py       # its time: "field breakdown" in out/step_times.json
"""

import numpy as np

import sys
from pathlib import Path

if not __package__:   # run as a file (python analyses/x.py): import from the repo root, not analyses/
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common import (UserError, analysis_parser, labels_to_pose, load_split, pose_metrics,
                    regime_dir, run_dir)
from infra.files import write_json_atomic
from infra.processes import run_main

REGIME = "field"
KEYS = ("n", "within_5mm", "median_xy_mm", "p95_xy_mm", "median_yaw_deg", "p95_yaw_deg")


def runs(runs_dir=None):
    """(label, run dir) of every tracked field run: the registry's, then the field net's seeds."""
    import methods
    out = [(m.id, m.run_dir(REGIME, runs_dir=runs_dir))
           for m, r in methods.registered_runs(regimes=[REGIME])]
    return out + [(f"{method}_{tag}", run_dir(method, REGIME, tag, runs_dir))
                  for method, regime, tag in methods.variant_runs() if regime == REGIME]


def thirds(lo, hi):
    """Three equal bins spanning [lo, hi], the last one closed."""
    edges = np.linspace(lo, hi, 4)
    return [(a, b, i == 2) for i, (a, b) in enumerate(zip(edges[:-1], edges[1:]))]


def slices(params, regime=REGIME):
    """{draw: {slice label: boolean mask (N,)}} from the recorded draws, with the bins taken
    from the regime's own ranges (regimes.py): blur in thirds of its range, JPEG off / on and
    on below / from the middle of its quality range, every distractor count, every texture.
    Each draw's slices cover every image exactly once (the quality pair covers the JPEG
    ones); a draw outside the record's ranges is an error, not a silently dropped image."""
    import regimes
    reg = regimes.get(regime)
    cam, ren = reg.camera, reg.render
    q, blur = params["jpeg_quality"], params["blur_px"]
    q_mid = (cam.jpeg_quality[0] + cam.jpeg_quality[1] + 1) // 2
    bins = {f"{a:.2f}-{b:.2f}": (blur >= a) & ((blur <= b) if last else (blur < b))
            for a, b, last in thirds(*cam.blur_px)}
    kinds = [str(k) for k in params["texture_kinds"]]
    out = {"jpeg": {"off": q == 0, "on": q > 0, f"quality < {q_mid}": (q > 0) & (q < q_mid),
                    f"quality >= {q_mid}": q >= q_mid},
           "blur_px": bins,
           "blur_px without jpeg": {k: m & (q == 0) for k, m in bins.items()},
           "n_distractors": {str(k): params["n_distractors"] == k
                             for k in range(ren.distractors[0], ren.distractors[1] + 1)},
           "texture": {k: params["texture_kind"] == i for i, k in enumerate(kinds)}}
    for draw in ("blur_px", "n_distractors", "texture"):
        if not (np.sum([m.astype(int) for m in out[draw].values()], axis=0) == 1).all():
            raise UserError(f"{draw}: some recorded draws fall outside regime {regime}'s "
                            f"ranges (regimes.py): regenerate data/{regime}")
    return out


def breakdown(pred, true, params):
    res = {}
    for draw, masks in slices(params).items():
        res[draw] = {}
        for label, m in masks.items():
            pm = pose_metrics(pred[m], true[m])
            res[draw][label] = {k: pm[k] for k in KEYS}
    return res


def main(argv=None):
    ap = analysis_parser(__doc__, "field_breakdown.json", runs=True)
    a = ap.parse_args(argv)
    images, labels, meta = load_split(REGIME, "val", a.data)
    true = labels_to_pose(labels)
    pfile = regime_dir(REGIME, a.data) / "val_params.npz"
    try:
        params = dict(np.load(pfile))
    except (OSError, ValueError) as e:
        raise UserError(f"cannot read {pfile} ({e}): regenerate with "
                        f"`python gen_dataset.py --regime {REGIME}`")
    res = {"regime": REGIME, "data_seed": meta.get("seed"), "runs": {}}
    for label, d in runs(a.runs):
        f = d / "preds_val.npy"
        try:
            pred = np.load(f)
        except (OSError, ValueError) as e:
            raise UserError(f"cannot read {f} ({e}): the run is missing")
        if pred.shape != true.shape:
            raise UserError(f"{f} holds {pred.shape}, val labels are {true.shape}")
        res["runs"][label] = breakdown(pred, true, params)
    write_json_atomic(a.out, res)
    for label, r in res["runs"].items():
        j = r["jpeg"]
        print(f"{label:26s} median xy: JPEG off {j['off']['median_xy_mm']:.3f} mm, on "
              f"{j['on']['median_xy_mm']:.3f} mm; within 5 mm with 4 distractors "
              f"{100 * r['n_distractors']['4']['within_5mm']:.1f} %")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    run_main(main)
