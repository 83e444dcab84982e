"""Tier 2's checks of the analyses whose full run is too long to repeat (verify.sh tier 2).

Each such analysis keeps, beside its tracked JSON, the per-image values its figures are made
from (out/<name>.npz), and is checked twice:

  (a) the summary: every figure of the JSON is re-made from the tracked per-image values by
      the script's own summarise() and must equal the tracked one (TOL_SUMMARY_REL: the same
      floats through the same arithmetic): a doctored summary fails here;
  (b) the per-image values: the script is run on a subset of the images (analyses/gamma_check.py and
      analyses/pbr_breakdown.py as subprocesses into a temporary folder; augment, detection_holdout
      and camera_check through their own per-image functions, in this process) and its
      answers must equal the tracked rows of those images, one by one, within
      the tolerance of the image source (MuJoCo renders: byte-identical on every x86-64 CPU,
      TOL_PRED_XY_M / TOL_PRED_YAW; pbr renders: a few pixels 1 level off on another CPU,
      TOL_PBR_*): a doctored row of the subset fails here.

The subsets. pbr train: its first PBR_K images (data/pbrtrain40, `gen_dataset.py --regime pbr
--n 40 --n-val 1`, the same draws as any pbr train split's first 40; verify.sh renders it):
the first ones because the renderer can make only a prefix of the split cheaply, not a
scattered sample. hard train: HARD_K of gamma_check's 500 drawn per commit
(infra.quick_sample, seeded by the commit hash): every image is on disk, and a per-commit
draw means a doctored row cannot count on never being re-fitted.

The val sets of the networks (augment.json): hard and field AUG_K of 2 000 per commit, pbr
every image of the quick start's sample, at the rows its meta.json names (their bytes
checked by infra/sample_check.py in tiers 2 and 3), every seed of every recipe. The detection
hold-out: the first DET_K of each set (detection.score_rows scores contiguous batches, as
detection.check re-scores its sets). The other camera: CAM_K of its 600 per commit.

    gamma_estimate.json  analyses/gamma_check.py   pbr's first 40 + 100 of hard's 500, all 6 fits
    pbr_breakdown.json   analyses/pbr_breakdown.py pbr's first 40, the regime's fit + the 4 bounds
    augment.json         augment.py       9 ONNX runs x 5 sets, 200 / 200 / 100 images
    detection_holdout.json  analyses/detection_holdout.py  every row, the first 200 of each set (the
                         scoring's own batches, as detection.check does)
    camera.json          analyses/camera_check.py  every row, 200 of its 600 drawn per commit
"""
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from common import (DATA_DIR, OUT_DIR, ROOT, RUNS_DIR, UserError, get_regime, labels_to_pose,
                    load_split, yaw_distance)
from infra.quick_sample import quick_sample
from infra.tolerances import (TOL_DETECTION_SCORE, TOL_GAMMA, TOL_NET_PRED_XY_M, TOL_NET_PRED_YAW,
                        TOL_PBR_AUTO_GAIN, TOL_PBR_GAMMA, TOL_PBR_SIGMA_PX, TOL_PBR_XY_M, TOL_PBR_YAW, TOL_PRED_XY_M, TOL_PRED_YAW, TOL_SUMMARY_REL)

PBR_SUBSET = "pbrtrain40"     # data/<this>: pbr train's first PBR_K images
PBR_K = 40
HARD_K = 100
CAM_K = 200                   # camera.json: images of its 600 re-fitted, drawn per commit
DET_K = 200                   # detection_holdout.json: first images of each set re-scored
AUG_K = 200                   # augment.json: hard and field val images re-scored per run
# the leaves of the JSON that are not figures made from the per-image values: machine
# measurements (times, versions) and the description of the .npz itself
NOT_SUMMARY = {"env", "ms_per_image", "per_image", "data", "runtime_s", "seconds",
               "median_ms_per_image", "wall_s", "load_avg_1min_at_start"}


def pbr_subset_command(data=None):
    root = Path(data) if data else DATA_DIR
    return (f"python gen_dataset.py --regime pbr --n {PBR_K} --n-val 1 "
            f"--data {root / PBR_SUBSET} --workers 2")


# --- comparisons -----------------------------------------------------------------------------
def tree_failures(name, tracked, fresh, rel=TOL_SUMMARY_REL):
    """Every leaf of `tracked` that differs from `fresh` (floats within rel, anything else
    exactly; a key in one and not the other is a failure); NOT_SUMMARY keys are skipped."""
    if isinstance(tracked, dict) and isinstance(fresh, dict):
        out = []
        for k in sorted(set(tracked) | set(fresh), key=str):
            if k in NOT_SUMMARY:
                continue
            if k not in tracked or k not in fresh:
                out.append(f"{name}.{k}: only in the {'tracked' if k in tracked else 're-made'} summary")
            else:
                out += tree_failures(f"{name}.{k}", tracked[k], fresh[k], rel)
        return out
    if isinstance(tracked, list) and isinstance(fresh, list):
        if len(tracked) != len(fresh):
            return [f"{name}: {len(fresh)} entries re-made, tracked {len(tracked)}"]
        return [b for i, (a, f) in enumerate(zip(tracked, fresh))
                for b in tree_failures(f"{name}[{i}]", a, f, rel)]
    num = (int, float)
    if isinstance(tracked, num) and isinstance(fresh, num) and not isinstance(tracked, bool) \
            and not isinstance(fresh, bool):
        a, b = float(tracked), float(fresh)
        if (np.isnan(a) and np.isnan(b)) or abs(a - b) <= rel * max(abs(a), abs(b), 1e-12):
            return []
        return [f"{name}: {a:.6g} tracked, {b:.6g} re-made from the per-image values"]
    return [] if tracked == fresh else [f"{name}: {tracked!r} tracked, {fresh!r} re-made"]


def pose_rows_failures(name, tracked, fresh, tol_xy, tol_yaw):
    """Answers (N, 3) image by image: the same rows detected, |x|, |y| within tol_xy (m),
    folded yaw within tol_yaw (rad)."""
    tracked, fresh = np.asarray(tracked, float), np.asarray(fresh, float)
    nt, nf = np.isnan(tracked).any(1), np.isnan(fresh).any(1)
    if not np.array_equal(nt, nf):
        return [f"{name}: detected differently on {int((nt != nf).sum())} image(s) (first: "
                f"row {int(np.flatnonzero(nt != nf)[0])})"]
    ok = ~nt
    dxy = np.abs(tracked[ok, :2] - fresh[ok, :2]).max(initial=0.0)
    dyaw = np.abs(yaw_distance(tracked[ok, 2], fresh[ok, 2])).max(initial=0.0)
    out = []
    if not dxy <= tol_xy:
        out.append(f"{name}: max |xy - tracked| {dxy:.2e} m (> {tol_xy:g})")
    if not dyaw <= tol_yaw:
        out.append(f"{name}: max |yaw - tracked| {dyaw:.2e} rad (> {tol_yaw:g})")
    return out


def values_failures(name, tracked, fresh, tol):
    """Arrays value by value within tol (NaN where the tracked has NaN); non-numeric arrays
    (the draws' names) exactly."""
    tracked, fresh = np.asarray(tracked), np.asarray(fresh)
    if tracked.dtype.kind not in "biuf" or fresh.dtype.kind not in "biuf":
        return [] if np.array_equal(tracked, fresh) else [f"{name}: differs from the tracked values"]
    tracked, fresh = tracked.astype(float), fresh.astype(float)
    if tracked.shape != fresh.shape:
        return [f"{name}: shape {fresh.shape} re-made, tracked {tracked.shape}"]
    same_nan = np.array_equal(np.isnan(tracked), np.isnan(fresh))
    d = np.abs(tracked - fresh)[~np.isnan(tracked) & ~np.isnan(fresh)].max(initial=0.0)
    if same_nan and d <= tol:
        return []
    return [f"{name}: max |value - tracked| {d:.2e} (> {tol:g})" if same_nan
            else f"{name}: NaN in other rows than the tracked ones"]


def _load(out_dir, fname):
    """(tracked JSON, its per-image .npz as {key: array}) or a failure line."""
    j, z = Path(out_dir) / fname, (Path(out_dir) / fname).with_suffix(".npz")
    if not j.exists() or not z.exists():
        return None, None, f"{fname}: tracked analysis or its per-image {z.name} missing"
    with np.load(z) as f:
        per = {k: f[k] for k in f.files}
    return json.loads(j.read_text()), per, None


def _run(cmd, tmp):
    """Popen of a script writing into tmp, one thread (the check runs two side by side)."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
           "OPENBLAS_NUM_THREADS": "1"}
    return subprocess.Popen([sys.executable, *cmd, "--no-progress"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env)


def _finish(fname, proc):
    _, err = proc.communicate()
    if proc.returncode != 0:
        return [f"{fname}: subset re-run failed: {(err.strip().splitlines() or ['?'])[-1]}"]
    return []


# --- gamma_estimate.json ---------------------------------------------------------------------
def gamma_summary_failures(out_dir=OUT_DIR, fname="gamma_estimate.json"):
    """(a): the metrics, gamma quantiles and chosen prior re-made from the tracked .npz."""
    from analyses import gamma_check
    tracked, per, err = _load(out_dir, fname)
    if err:
        return [err]
    remade = gamma_check.summarise(gamma_check.from_npz(per), tracked["true_response"])
    remade["n"] = {s: int(len(a["true"])) for s, a in gamma_check.from_npz(per).items()}
    mine = {k: tracked.get(k) for k in remade}
    return tree_failures(fname, mine, remade)


def gamma_subset_failures(fresh_npz, out_dir=OUT_DIR, fname="gamma_estimate.json"):
    """(b): the subset's answers and gammas against the tracked rows of the same images."""
    from analyses import gamma_check
    _, per, err = _load(out_dir, fname)
    if err:
        return [err]
    tracked = gamma_check.from_npz(per)
    with np.load(fresh_npz) as f:
        fresh = gamma_check.from_npz({k: f[k] for k in f.files})
    bad = []
    for s, arrs in fresh.items():
        if s not in tracked:
            bad.append(f"{fname}: set {s} not in the tracked per-image values")
            continue
        pos = {int(i): r for r, i in enumerate(tracked[s]["index"])}
        missing = [int(i) for i in arrs["index"] if int(i) not in pos]
        if missing:
            bad.append(f"{fname} {s}: images {missing[:3]} not in the tracked per-image values")
            continue
        rows = np.array([pos[int(i)] for i in arrs["index"]])
        pbr = s.startswith("pbr")
        txy, tyaw = (TOL_PBR_XY_M, TOL_PBR_YAW) if pbr else (TOL_PRED_XY_M, TOL_PRED_YAW)
        # the labels are the draws, not the render: equal on every CPU
        bad += values_failures(f"{fname} {s} truth", tracked[s]["true"][rows], arrs["true"], 0.0)
        for k in sorted(arrs):
            if k.endswith("/pred"):
                bad += pose_rows_failures(f"{fname} {s} {k}", tracked[s][k][rows], arrs[k],
                                          txy, tyaw)
            elif k.endswith("/gamma"):
                bad += values_failures(f"{fname} {s} {k}", tracked[s][k][rows], arrs[k],
                                       TOL_PBR_GAMMA if pbr else TOL_GAMMA)
    return bad


# --- pbr_breakdown.json ----------------------------------------------------------------------
def pbr_breakdown_summary_failures(out_dir=OUT_DIR, fname="pbr_breakdown.json"):
    """(a): slices, Spearman correlations, misses, worst hits and the blur-bound sweep
    re-made from the tracked .npz."""
    from analyses import pbr_breakdown
    tracked, per, err = _load(out_dir, fname)
    if err:
        return [err]
    return tree_failures(fname, tracked, pbr_breakdown.summarise(per))


def pbr_breakdown_subset_failures(fresh_npz, out_dir=OUT_DIR, fname="pbr_breakdown.json"):
    """(b): the first images' answers, shadow flags, fitted blurs, answers at each bound and
    draws against the tracked rows."""
    _, per, err = _load(out_dir, fname)
    if err:
        return [err]
    with np.load(fresh_npz) as f:
        fresh = {k: f[k] for k in f.files}
    n = len(fresh["true"])
    bad = []
    for k in sorted(set(per) | set(fresh)):
        if k not in per or k not in fresh:
            bad.append(f"{fname}: per-image {k} only in the {'tracked' if k in per else 're-made'} values")
            continue
        t, f = per[k], fresh[k]
        t = t[:n] if t.ndim and len(t) == len(per["true"]) else t
        if k == "pred" or k.startswith("sweep/"):
            bad += pose_rows_failures(f"{fname} {k}", t, f, TOL_PBR_XY_M, TOL_PBR_YAW)
        elif k == "sigma":
            bad += values_failures(f"{fname} {k}", t, f, TOL_PBR_SIGMA_PX)
        elif k == "shadow":
            if not np.array_equal(t, f):
                bad.append(f"{fname} shadow: modelled differently on "
                           f"{int((t != f).sum())} of the first {n} images")
        elif k == "param/pbr_auto_gain":    # measured from a render pass: the CPU's bits
            bad += values_failures(f"{fname} {k}", t, f, TOL_PBR_AUTO_GAIN)
        else:               # the truth and the draws: not the render, equal on every CPU
            bad += values_failures(f"{fname} {k}", t, f, 0.0)
    return bad


# --- augment.json ----------------------------------------------------------------------------
def augment_summary_failures(out_dir=OUT_DIR, fname="augment.json", runs_dir=RUNS_DIR):
    """(a): every run's figures on every set, the mean and sd over seeds and the default
    rule re-made from the tracked answers; each run's copy of its metrics.json figures
    against runs/<run>/metrics.json itself."""
    import augment
    tracked, per, err = _load(out_dir, fname)
    if err:
        return [err]
    runs_of = {r: v["group"] for r, v in tracked["runs"].items()}
    # the runs are the recipes' (every seed each declares), not whatever the file lists: a
    # seed dropped from the file with its summary re-made would otherwise pass
    want = {r: g for g, rs in augment.runs().items() for r in rs}
    if runs_of != want:
        return [f"{fname}: runs {sorted(runs_of)} are not the recipes' {sorted(want)} "
                f"(augment.GROUPS): re-make it with `python augment.py --score`"]
    scores, sets = augment.scores_from(per, runs_of)
    summ = augment.summarise(scores, sets)
    bad = tree_failures(fname, {"runs": {r: {"sets": v["sets"]} for r, v in tracked["runs"].items()},
                                "summary": tracked["summary"], "default_rule": tracked["default_rule"],
                                "n": {s: v["n"] for s, v in tracked["val_sets"].items()}},
                        {"runs": {r: {"sets": v["sets"]} for r, v in scores.items()},
                         "summary": summ, "default_rule": augment.default_rule(summ),
                         "n": {s: int(len(per[f"true/{s}"])) for s in sets}})
    for r, v in tracked["runs"].items():
        mp = Path(runs_dir) / r / "metrics.json"
        if mp.exists():
            m = json.loads(mp.read_text())
            bad += tree_failures(f"{fname}.runs.{r}.metrics_json", v["metrics_json"],
                                 {k: m.get(k) for k in v["metrics_json"]})
    return bad


def augment_subset(data=None, k=AUG_K):
    """({set: the image indices re-scored, in the loaded set}, {set: the tracked rows they
    are}, sets, responses): hard and field drawn per commit (hard_srgb: hard's), pbr (and
    pbr_undecoded) the quick start's sample on disk, whose images are the rows its meta.json
    names (gen_dataset.py --quick draws them per commit), or a full set's first images."""
    import augment
    from common import load_split
    from infra.quick_sample import quick_rows
    sets, response = augment.load_sets(data, quick_ok=True)
    idx = {}
    for s in ("hard", "field"):
        idx[s] = quick_sample(len(sets[s][1]), k, f"augment.json {s} val")
    idx["hard_srgb"] = idx["hard"]
    rows = dict(idx)
    n_pbr = len(sets["pbr"][1])
    pbr_rows = quick_rows(load_split("pbr", "val", data)[2])
    if pbr_rows is None:                  # the full set: its first images
        idx["pbr"] = rows["pbr"] = np.arange(min(n_pbr, get_regime("pbr").quick_val or k))
    else:                                 # the sample: every image on disk, at its row
        idx["pbr"], rows["pbr"] = np.arange(n_pbr), pbr_rows
    idx["pbr_undecoded"], rows["pbr_undecoded"] = idx["pbr"], rows["pbr"]
    return idx, rows, sets, response


def augment_subset_failures(fresh, idx, truth, out_dir=OUT_DIR, fname="augment.json",
                            samples=None):
    """(b): fresh {"<run>/<set>": answers on the re-scored images} and truth {set: their
    labels} against the tracked rows idx[set] (augment_subset's rows). samples {set:
    sample_check.Sample}: a path-traced set's images, which another CPU renders in other
    bytes, compared by sample_check (the re-render tolerances where the bytes differ)."""
    from infra import sample_check
    samples = samples or {}
    _, per, err = _load(out_dir, fname)
    if err:
        return [err]
    bad = []
    for s, t in truth.items():
        bad += values_failures(f"{fname} true/{s}", per[f"true/{s}"][idx[s]], t, 0.0)
    for key, pred in fresh.items():
        if key not in per:
            bad.append(f"{fname}: {key} not in the tracked per-image values")
            continue
        s = key.split("/", 1)[1]
        if s in samples:
            bad += sample_check.compare_preds(f"{fname} {key}", per[key], pred, samples[s],
                                              network=True, true=truth[s])
        else:
            bad += pose_rows_failures(f"{fname} {key}", per[key][idx[s]], pred, TOL_NET_PRED_XY_M,
                                      TOL_NET_PRED_YAW)
    return bad


def augment_check(data=None, out_dir=OUT_DIR, runs_dir=RUNS_DIR, threads=1):
    import augment
    from common import ort_session
    bad = augment_summary_failures(out_dir, runs_dir=runs_dir)
    n_sum = len(bad)
    if not (Path(out_dir) / "augment.json").exists():
        return bad
    tracked = json.loads((Path(out_dir) / "augment.json").read_text())
    idx, rows, sets, response = augment_subset(data)
    sub = {s: (img[idx[s]], lab[idx[s]]) for s, (img, lab) in sets.items()}
    fresh = {}
    for run in tracked["runs"]:
        path = Path(runs_dir) / run / "model.onnx"
        if not path.exists():
            bad.append(f"augment.json: {path} missing: cannot re-score {run}")
            continue
        for s, pred in augment.predict_sets(ort_session(path, threads), sub, response).items():
            fresh[f"{run}/{s}"] = pred
    # the pbr sets: their images against the tracked set's (hashes, else block sums)
    from infra import sample_check
    from common import load_split
    pbr_img, _, pbr_meta = load_split("pbr", "val", data)
    smp = sample_check.sample_of("pbr", np.asarray(pbr_img)[idx["pbr"]], pbr_meta,
                                 tracked["val_sets"]["pbr"]["n"], out_dir)
    bad += list(smp.failures)
    bad += augment_subset_failures(fresh, rows, {s: labels_to_pose(lab) for s, (_, lab) in sub.items()},
                                   out_dir, samples={"pbr": smp, "pbr_undecoded": smp})
    sizes = "/".join(str(len(idx[s])) for s in ("hard", "field", "pbr"))
    print(f"  {'FAIL' if bad else 'ok  '} {'augment.json':24s} summary re-made from the "
          f"per-image values ({n_sum} off); {len(tracked['runs'])} runs re-scored on "
          f"hard/field/pbr {sizes} val images ({len(bad) - n_sum} off)")
    return bad


# --- detection_holdout.json ------------------------------------------------------------------
def _det_scores(per):
    return {k[:-len("_score")]: (per[k], per[k[:-len("_score")] + "_hit"].astype(bool))
            for k in per if k.endswith("_score")}


def detection_holdout_summary_failures(out_dir=OUT_DIR, fname="detection_holdout.json"):
    """(a): every row's figures re-made from the tracked per-image scores at the thresholds
    of out/detection.json."""
    from analyses import detection
    from analyses import detection_holdout as dh
    tracked, per, err = _load(out_dir, fname)
    if err:
        return [err]
    the_rows = detection.rows()
    if [r[0] for r in the_rows] != list(tracked["rows"]):
        return [f"{fname}: rows {list(tracked['rows'])} are not analyses.rows.DETECTION_ROWS: run "
                f"`python analyses/detection_holdout.py --readme`"]
    ts = dh.thresholds(Path(out_dir) / "detection.json", the_rows)
    remade = dh.table(the_rows, _det_scores(per), ts, tracked["n"])
    n = {int(len(v)) for k, v in per.items() if k.endswith("_score")}
    return tree_failures(fname, {"rows": tracked["rows"], "n": {tracked["n"]}},
                         {"rows": remade, "n": n})


def detection_holdout_subset_failures(fresh, out_dir=OUT_DIR, fname="detection_holdout.json"):
    """(b): fresh {key: (scores, hits)} of the first images against the tracked rows."""
    from analyses import detection
    _, per, err = _load(out_dir, fname)
    if err:
        return [err]
    tracked, bad = _det_scores(per), []
    for k, (s, h) in fresh.items():
        if k not in tracked:
            bad.append(f"{fname}: {k} not in the tracked per-image scores")
            continue
        ts, th = tracked[k][0][:len(s)], tracked[k][1][:len(s)]
        ds = float(np.abs(s - ts).max(initial=0.0))
        if not ds <= TOL_DETECTION_SCORE:
            bad.append(f"{fname} {k}: max |score - tracked| {ds:.2e} over the first {len(s)} "
                       f"(> {TOL_DETECTION_SCORE:g})")
        if not np.array_equal(h, th):
            bad.append(f"{fname} {k}: hits differ on {int((h != th).sum())} of the first {len(s)}")
    return bad


def detection_holdout_check(data=None, out_dir=OUT_DIR, k=DET_K, workers=2):
    from analyses import detection
    from analyses import detection_holdout as dh
    from infra.processes import process_pool
    bad = detection_holdout_summary_failures(out_dir)
    n_sum = len(bad)
    root = (Path(data) if data else DATA_DIR) / f"holdout{dh.SEED}"
    cfg = dh.Config(data=root, n=k, progress=False)
    dh.check_data(cfg)                      # one line if the hold-out renders are missing
    the_rows = detection.rows()
    the_sets = [(detection.POSITIVE, "val", k), (detection.NEGATIVE, "val", k)]
    with process_pool(workers, detection._init) as pool:
        fresh = detection.score_rows(cfg, the_rows, the_sets, pool)
    bad += detection_holdout_subset_failures(fresh, out_dir)
    print(f"  {'FAIL' if bad else 'ok  '} {'detection_holdout.json':24s} table re-made from the "
          f"per-image scores ({n_sum} off); {len(the_rows)} rows re-scored on the first {k} of "
          f"each set ({len(bad) - n_sum} off)")
    return bad


# --- camera.json -----------------------------------------------------------------------------
def camera_summary_failures(out_dir=OUT_DIR, fname="camera.json"):
    """(a): every row's figures, the scored rows' counts and the targets' verdicts re-made
    from the tracked answers and scores (the thresholds: predict.py's defaults)."""
    from analyses import camera_check as cc
    from common import load_camera
    tracked, per, err = _load(out_dir, fname)
    if err:
        return [err]
    cam = load_camera(ROOT / tracked["camera_file"])
    rows, meets = cc.summarise(per, per["true"], cc.row_meta(cam), cc.min_scores())
    return tree_failures(fname, {"rows": tracked["rows"], "meets_targets": tracked["meets_targets"],
                                 "n": tracked["n"]},
                         {"rows": rows, "meets_targets": meets, "n": int(len(per["true"]))})


def camera_subset_failures(fresh, idx, truth, out_dir=OUT_DIR, fname="camera.json"):
    """(b): fresh per-image values on images idx against the tracked rows: v3's answers on
    MuJoCo renders to TOL_PRED_*, anything a network answered first to TOL_NET_PRED_*, scores to
    TOL_DETECTION_SCORE."""
    from analyses import detection
    _, per, err = _load(out_dir, fname)
    if err:
        return [err]
    bad = values_failures(f"{fname} true", per["true"][idx], truth, 0.0)
    for k, v in fresh.items():
        if k.endswith("/secs"):
            continue                    # a measurement of the machine
        if k not in per:
            bad.append(f"{fname}: {k} not in the tracked per-image values")
            continue
        net = k.startswith(("hybrid", "network"))
        if k.endswith("/score"):
            bad += values_failures(f"{fname} {k}", per[k][idx], v, TOL_DETECTION_SCORE)
        else:
            bad += pose_rows_failures(f"{fname} {k}", per[k][idx], v,
                                      TOL_NET_PRED_XY_M if net else TOL_PRED_XY_M,
                                      TOL_NET_PRED_YAW if net else TOL_PRED_YAW)
    return bad


def camera_check(data=None, out_dir=OUT_DIR, k=CAM_K):
    from analyses import camera_check as cc
    from common import load_camera
    bad = camera_summary_failures(out_dir)
    n_sum = len(bad)
    cam = load_camera(cc.CAMERA_FILE)
    root = (Path(data) / cc.DATA.name) if data else cc.DATA
    images, labels, _ = cc.check_data(cc.Config(data=root), cam)   # one line if missing
    idx = quick_sample(len(images), k, "camera.json")
    fresh, _ = cc.predict_rows(np.asarray(images)[idx], cam, progress=False)
    bad += camera_subset_failures(fresh, idx, labels_to_pose(labels[idx]), out_dir)
    print(f"  {'FAIL' if bad else 'ok  '} {'camera.json':24s} rows re-made from the per-image "
          f"values ({n_sum} off); {k} of its {len(images)} images re-fitted by every row "
          f"({len(bad) - n_sum} off)")
    return bad


# --- tier 2 ----------------------------------------------------------------------------------
def pbr_train_check(data=None, out_dir=OUT_DIR):
    """gamma_estimate.json and pbr_breakdown.json, both checks; the two subset runs side by
    side, one thread each. Failure lines."""
    root = Path(data) if data else DATA_DIR
    sub = root / PBR_SUBSET
    try:
        load_split("pbr", "train", sub)
    except UserError:
        return [f"data/{PBR_SUBSET}: pbr train's first {PBR_K} images missing: "
                f"`{pbr_subset_command(data)}`"]
    failures = []
    with tempfile.TemporaryDirectory() as tmp:
        g_out, b_out = Path(tmp) / "g.json", Path(tmp) / "b.json"
        jobs = [("gamma_estimate.json", gamma_summary_failures, gamma_subset_failures, g_out,
                 _run(["analyses/gamma_check.py", "--n-pbr", str(PBR_K), "--data", str(sub),
                       "--hard-sample", str(HARD_K), "--out", str(g_out)], tmp),
                 f"pbr train's first {PBR_K} and {HARD_K} of hard train's 500 (per commit)"),
                ("pbr_breakdown.json", pbr_breakdown_summary_failures,
                 pbr_breakdown_subset_failures, b_out,
                 _run(["analyses/pbr_breakdown.py", "--n", str(PBR_K), "--data", str(sub),
                       "--out", str(b_out)], tmp),
                 f"pbr train's first {PBR_K}")]
        for fname, summary, subset, out, proc, which in jobs:
            bad = summary(out_dir)
            n_sum = len(bad)
            bad += _finish(fname, proc) or subset(out.with_suffix(".npz"), out_dir)
            print(f"  {'FAIL' if bad else 'ok  '} {fname:24s} summary re-made from the "
                  f"per-image values ({n_sum} off); {which} re-fitted ({len(bad) - n_sum} off)")
            failures += bad
    return failures


# (name, check(data, out_dir) -> failure lines), in tier 2's order
CHECKS = (("pbr train analyses", pbr_train_check), ("augment", augment_check),
          ("detection hold-out", detection_holdout_check), ("camera", camera_check))


def check(data=None, out_dir=OUT_DIR, only=None):
    """Every check of CHECKS (or those named in only), each one's time printed."""
    import time
    failures = []
    for name, fn in CHECKS:
        if only and name not in only:
            continue
        t0 = time.perf_counter()
        try:
            failures += fn(data, out_dir)
        except UserError as e:         # missing input: one line, and tier 2 goes on
            failures.append(f"{name}: {e} (verify.sh renders what these checks read)")
        print(f"       ({name}: {time.perf_counter() - t0:.0f} s)")
    return failures
