"""Re-check the tracked results (verify.sh tiers 2 and 3) against freshly computed ones.

Both tiers first check the claims themselves against methods.py: every directory under
runs/ must be claimed by a registered (method, regime) pair or by a variant that a recipe
declares (methods.tracked_runs()), and every registered pair and declared variant must have
a complete run whose metrics.json names the same method and regime. A gap either way is a
failure line, never a skip.

Tier 2, classical: every registered classical and hybrid run (methods.RERUN_KINDS) is made
again by its registry command (methods.py `script`) on the current data/ into a temporary
folder, and each accuracy figure must match the tracked one within the tolerances of
infra/tolerances.py (the detection count exactly). On a regime whose data/ holds only its
quick-start sample (Regime.quick_val images of pbr val, drawn per commit: gen_dataset.py
--quick) the run is compared image by image with those rows of the tracked preds_val.npy,
and the images with the tracked per-image sha256 or, where this CPU renders other bytes,
block sums (infra/sample_check.py). Every tracked metrics.json is re-scored from its tracked
preds_val.npy (preds_check), so the per-image answers and the figures cannot move apart.
The analyses are recomputed the same way, in full:
out/half_pixel_check.json (analyses/half_pixel_check.py), out/v3_residuals.json (analyses/v3_residuals.py,
all 400 supersampled poses), out/yaw_snap_check.json (analyses/yaw_snap_check.py),
out/field_breakdown.json (analyses/field_breakdown.py), and the robustness and hold-out reports
(out/robustness.json, out/holdout.json); every figure in them is compared, timings and
versions excepted. The analyses too long to repeat (out/gamma_estimate.json,
out/pbr_breakdown.json, out/augment.json, out/detection_holdout.json, out/camera.json) are
checked by tools/analysis_checks.py: their figures re-made from their tracked per-image values
(out/<name>.npz), and a subset of their images re-made and compared image by image (pbr
train's first 40 from data/pbrtrain40, which verify.sh renders; the others drawn per commit
or the first images). NOT_RECHECKED lists the ones that are timings (v3_profile, bench_v3, the latency, training-speed and step-time files),
with the reason. The detection table (out/detection.json) is rebuilt from its
tracked per-image scores (out/detection_scores.npz), and the first detection.CHECK_N images
of each of its sets re-scored by every row against them. Each step's time here: out/step_times.json.
Tier 3, learned: the network answers analyses/renderers.py keeps (out/renderers_preds.npz: the
networks on hard, field and pbr val) are re-predicted on the first images of each column
(renderers.check); every registered network run and every declared variant is re-scored on
val through PyTorch (final.pt, against metrics.json) and through ONNX Runtime (model.onnx,
against onnx_report.json), with max |torch - onnx| <= 1e-4 over the val outputs; then
predict.py, run on the val split of its default ONNX model saved as PNG files, must give
one record per file and reproduce the same figures. Latency is printed beside the tracked
figure but not asserted: on a shared 2-core machine it is a measurement, not a
reproducible claim.

Reads  methods.py, runs/*/{metrics.json,onnx_report.json,
       final.pt,model.onnx}, data/,
       out/{half_pixel_check,v3_residuals,yaw_snap_check,field_breakdown,robustness,
       holdout}.json; through tools/analysis_checks.py out/{gamma_estimate,pbr_breakdown,augment,
       detection_holdout,camera}.{json,npz}, data/pbrtrain40, data/holdout17, data/camera3852
Writes nothing (temporary folders only). Exit 1 when any claim fails, 2 on missing input.

    python tools/check_claims.py --tier 2      # its steps' times: out/step_times.json
    python tools/check_claims.py --tier 3      # its time: "verify tier 3" in out/step_times.json
    python tools/check_claims.py --tier 2 --methods cv_sat --regimes hard --skip-analyses
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

if not __package__:   # run as a file (python tools/x.py): import from the repo root, not tools/
    sys.path[0] = str(Path(__file__).resolve().parents[1])

import methods as registry
from infra import sample_check
from common import (DATA_DIR, OUT_DIR, REGIMES, ROOT, RUNS_DIR, UserError, get_regime,
                    labels_to_pose, load_split, ort_outputs, ort_session, outputs_to_pose,
                    pose_metrics, quick_regimes)
from infra.processes import run_main

from infra.tolerances import (COUNT_SHARES, EXACT_COUNTS, TOL_ABS, TOL_DETECTED, TOL_FLOOR, TOL_K,
                        TOL_RESCORE_PREDS_REL, TOL_REL, TOL_TORCH_ONNX, same_bytes_tolerance)

# analysis JSON leaves that are measurements of the machine, not claims about the method:
# times and throughputs on a shared 2-core machine (never re-checked, only printed), the
# versions and CPU, and the load the machine had
ANALYSIS_SKIP = {"runtime_s", "env", "seconds", "wall_s", "ms_per_image", "median_ms_per_image",
                 "score_seconds", "img_per_s", "load_avg_1min_at_start", "date"}
# tracked analyses tier 2 does not re-make, each with its reason (printed by tier 2, and
# said in the docs beside their tables)
NOT_RECHECKED = (
    ("v3_profile.json", "v3's time per phase, old and new: a measurement of a shared machine; "
     "its per-image counts need the old commit's code, and tests/test_bench_v3.py re-checks "
     "that old and new answer alike on a few renders"),
    ("bench_v3.json", "img/s and their ratios: measurements; its old-vs-new agreement needs "
     "the old commit's code (re-checked on a few renders by tests/test_bench_v3.py)"),
    ("onnx_latency.json", "milliseconds per call: a measurement of a shared machine"),
    ("train_speed.json", "training throughput: a measurement of a shared machine"),
    ("step_times.json", "each step's wall time: a measurement of a shared machine"),
)
# (script, the tracked JSON under out/, the --out file name it takes: analyses/v3_residuals.py is
# given its figure and writes the JSON beside it)
ANALYSES = (("analyses/half_pixel_check.py", "half_pixel_check.json", "half_pixel_check.json"),
            ("analyses/v3_residuals.py", "v3_residuals.json", "v3_residuals.png"),
            ("analyses/yaw_snap_check.py", "yaw_snap_check.json", "yaw_snap_check.json"),
            ("analyses/field_breakdown.py", "field_breakdown.json", "field_breakdown.json"))


def tolerance(key, tracked_value):
    return max(TOL_FLOOR, min(TOL_ABS[key], TOL_REL * abs(tracked_value)))


def compare(name, tracked, fresh):
    """Lines describing every mismatch between a tracked and a fresh metrics dict."""
    bad = []
    if tracked.get("n") != fresh["n"]:
        return [f"{name}: scored {fresh['n']} val images, tracked {tracked.get('n')} "
                f"(regenerate data/ with the README's gen_dataset.py defaults)"]
    if abs(tracked["n_detected"] - fresh["n_detected"]) > TOL_DETECTED:
        bad.append(f"{name}: detected {fresh['n_detected']}, tracked {tracked['n_detected']}")
    # within_5mm is a count over all images in disguise: it must be the same count
    if "within_5mm" in tracked and "within_5mm" in fresh and \
            round(tracked["within_5mm"] * fresh["n"]) != round(fresh["within_5mm"] * fresh["n"]):
        bad.append(f"{name}: within_5mm {fresh['within_5mm']:.4f}, tracked "
                   f"{tracked['within_5mm']:.4f} (the count must be identical)")
    for k in EXACT_COUNTS:
        if k in tracked and tracked[k] != fresh.get(k):
            bad.append(f"{name}: {k} {fresh.get(k)}, tracked {tracked[k]} (must be identical)")
    for k in TOL_ABS:
        a, b = tracked.get(k, np.nan), fresh[k]
        tol = tolerance(k, a)
        if not (np.isnan(a) and np.isnan(b)) and not abs(a - b) <= tol:
            bad.append(f"{name}: {k} {b:.4f}, tracked {a:.4f} (tolerance {tol})")
    return bad


def compare_tree(name, tracked, fresh):
    """Every mismatch between a tracked analysis JSON and a fresh one: metric keys within
    TOL_ABS / TOL_REL, k within TOL_K, counts and labels exactly, any other float within
    TOL_REL; a key present in one and not the other is a mismatch too."""
    if isinstance(tracked, dict) and isinstance(fresh, dict):
        bad = []
        for k in sorted(set(tracked) | set(fresh)):
            if k in ANALYSIS_SKIP:
                continue
            if k not in tracked or k not in fresh:
                bad.append(f"{name}.{k}: only in the {'tracked' if k in tracked else 'fresh'} file")
            elif k in COUNT_SHARES and isinstance(tracked.get("n"), int):
                # a share of n images is a count in disguise: the count must be identical
                n = tracked["n"]
                if fresh.get("n") != n or round(tracked[k] * n) != round(fresh[k] * n):
                    bad.append(f"{name}.{k}: {fresh[k]:.4f} of {fresh.get('n')}, tracked "
                               f"{tracked[k]:.4f} of {n} (the count must be identical)")
            else:
                bad += compare_tree(f"{name}.{k}", tracked[k], fresh[k])
        return bad
    if isinstance(tracked, list) and isinstance(fresh, list):
        if len(tracked) != len(fresh):
            return [f"{name}: {len(fresh)} entries, tracked {len(tracked)}"]
        return [b for i, (a, f) in enumerate(zip(tracked, fresh))
                for b in compare_tree(f"{name}[{i}]", a, f)]
    key = name.rsplit(".", 1)[-1].split("[")[0]
    if isinstance(tracked, bool) or isinstance(tracked, str) or tracked is None:
        return [] if tracked == fresh else [f"{name}: {fresh!r}, tracked {tracked!r}"]
    if isinstance(tracked, int) and isinstance(fresh, int):
        return [] if tracked == fresh else [f"{name}: {fresh}, tracked {tracked}"]
    if not isinstance(fresh, (int, float)) or isinstance(fresh, bool):
        return [f"{name}: {fresh!r}, tracked {tracked!r}"]
    a, b = float(tracked), float(fresh)
    if np.isnan(a) and np.isnan(b):
        return []
    tol = (tolerance(key, a) if key in TOL_ABS else TOL_K if key == "k"
           else max(TOL_FLOOR, TOL_REL * abs(a)))
    return [] if abs(a - b) <= tol else [f"{name}: {b:.5g}, tracked {a:.5g} (tolerance {tol:.3g})"]


def load_json(path):
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise UserError(f"cannot read {path}: {e}")


def _last_line(text):
    return (text.strip().splitlines() or ["?"])[-1]


# --- the claims: registry <-> runs/ -----------------------------------------------------------
def _make(m, regime, tag):
    """How to make a missing run: its registry command (a variant: its recipe's)."""
    if tag:
        return (f"train it with `{' '.join(m.command(regime, tag))}` (`python analyses/ablation.py "
                f"--commands` lists every recipe's) or stop declaring it")
    return f"make it with `{' '.join(m.command(regime))}`"


def expected_runs(methods=None, regimes=None):
    """[(Method, regime, tag)] that must have a tracked run: the registered pairs, then the
    variants the recipes declare (methods.tracked_runs()), optionally restricted to some method ids and
    regimes (a restriction narrows what is required, never what counts as claimed)."""
    out = [(m, r, None) for m, r in registry.registered_runs(methods, regimes)]
    out += [(registry.METHODS[mid], r, tag) for mid, r, tag in registry.variant_runs()
            if (methods is None or mid in methods) and (regimes is None or r in regimes)]
    return out


def claim_failures(runs, expected):
    """One line per directory no entry claims and per expected run that is missing,
    incomplete or names another method or regime in its metrics.json."""
    bad = [f"runs/{name}: no methods.py entry or recipe (methods.tracked_runs()) claims it "
           f"(register the method, declare the variant, or remove the directory)"
           for name in registry.unclaimed_dirs(runs)]
    for m, regime, tag in expected:
        d = m.run_dir(regime, tag, runs)
        mp = d / "metrics.json"
        how = _make(m, regime, tag)
        if not d.is_dir():
            who = (f"declared by methods.tracked_runs() ({m.id} on {regime}, tag {tag})" if tag
                   else f"registered in methods.py ({m.id} on {regime})")
            bad.append(f"{d.name}: {who} but runs/{d.name}/ does not exist: {how}")
            continue
        if not mp.exists():
            bad.append(f"{d.name}: run incomplete (no metrics.json): {how}")
            continue
        got = load_json(mp)
        if (got.get("method"), got.get("regime")) != (m.id, regime):
            bad.append(f"{d.name}: metrics.json says method {got.get('method')!r} on "
                       f"{got.get('regime')!r}, the directory is claimed for {m.id!r} on {regime!r}")
    return bad


# --- a quick-start subset: per image against the tracked run's rows (infra/sample_check.py) --------
_SAMPLES = {}


def sample_for(regime, images, meta, n_tracked):
    """The Sample of a quick regime's data on disk (sample_check.sample_of), made and said
    once per regime; its failures are returned once, with the first run that asks."""
    key = (regime, len(images), n_tracked)
    if key in _SAMPLES:
        return _SAMPLES[key], []
    smp = sample_check.sample_of(regime, images, meta, n_tracked)
    _SAMPLES[key] = smp
    print(f"  {'FAIL' if smp.failures else 'ok  '} {smp.line}")
    return smp, list(smp.failures)


# --- the tracked per-image answers give the tracked figures --------------------------------------
def val_labels(regime, n, seed, data=None):
    """The true poses of a regime's n-image val split: from data/ when it holds that full
    split, else from the draws alone (a per-image-stream regime: image i's pose depends on
    its key only, so no rendering is needed -- how pbr's 2 000 labels are known when the
    quick start renders a sample)."""
    try:
        _, labels, meta = load_split(regime, "val", data)
        if not meta.get("quick") and len(labels) == n and meta.get("seed") == seed:
            return labels_to_pose(np.asarray(labels))
    except UserError:
        pass
    reg = get_regime(regime)
    if not reg.per_image_streams:
        raise UserError(f"data/{regime}: its {n}-image val split (seed {seed}) is needed to score "
                        f"the tracked answers: `python gen_dataset.py --regime {regime}`")
    from common import draw_split, labels_of
    return labels_to_pose(labels_of(draw_split(reg, seed, "val", n)))


PREDS_KEYS = ("n", "n_detected") + tuple(k for k in TOL_ABS) + COUNT_SHARES


def preds_check(runs, data, expected):
    """Every tracked run's metrics.json must be what its tracked preds_val.npy scores to
    (common.pose_metrics against the val labels): the docs' tables are made from the
    metrics, the quick start re-checks the answers on a sample, and this ties the two, so
    neither can be changed alone. numpy's reductions are exact up to summation order:
    TOL_RESCORE_PREDS_REL."""
    failures, checked, labels = [], 0, {}
    for m, regime, tag in expected:
        d = m.run_dir(regime, tag, runs)
        if not (d / "metrics.json").exists():
            continue                    # already a claim failure
        if not (d / "preds_val.npy").exists():
            failures.append(f"{d.name}: metrics.json without its preds_val.npy: its figures "
                            f"cannot be re-scored (re-make the run)")
            continue
        tracked = load_json(d / "metrics.json")
        key = (regime, tracked["n"], tracked.get("data_seed", 0))
        if key not in labels:
            labels[key] = val_labels(regime, *key[1:], data=data)
        pred = np.load(d / "preds_val.npy")
        if pred.shape != (tracked["n"], 3):
            failures.append(f"{d.name}: preds_val.npy holds {pred.shape}, metrics.json says "
                            f"{tracked['n']} images")
            continue
        fresh = pose_metrics(pred, labels[key])
        bad = [f"{d.name}: metrics.json {k} {tracked[k]!r}, its preds_val.npy scores {fresh[k]!r}"
               for k in PREDS_KEYS if k in tracked and not (
                   tracked[k] == fresh[k] or (isinstance(fresh[k], float) and
                   abs(tracked[k] - fresh[k]) <= TOL_RESCORE_PREDS_REL * max(abs(fresh[k]), 1e-12)))]
        failures += bad
        checked += 1
    print(f"  {'FAIL' if failures else 'ok  '} {checked} runs' metrics.json re-scored from their "
          f"tracked preds_val.npy, {len(failures)} figure(s) off")
    return failures


# --- tier 2 ------------------------------------------------------------------------------------
def tier2(runs, data, expected):
    failures, checked = [], 0
    for m, regime, tag in expected:
        if not m.rerun:
            continue
        d = m.run_dir(regime, tag, runs)
        if not (d / "metrics.json").exists():
            continue                    # already a claim failure; nothing to compare with
        name, tracked = d.name, load_json(d / "metrics.json")
        images, labels, meta = load_split(regime, "val", data)   # one line if data/ is missing
        if meta.get("seed") != tracked.get("data_seed"):
            failures.append(f"{name}: data/{regime} was generated with seed "
                            f"{meta.get('seed')}, the tracked run with {tracked.get('data_seed')}")
            continue
        subset = regime in quick_regimes() and (meta.get("quick") or len(images) < tracked.get("n", 0))
        with tempfile.TemporaryDirectory() as tmp:
            cmd = [sys.executable, *m.command(regime)[1:], "--out", tmp, "--no-progress"] + \
                  (["--data", str(data)] if data else [])
            r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
            if r.returncode != 0:
                failures.append(f"{name}: {' '.join(cmd[1:])} failed: {_last_line(r.stderr)}")
                continue
            fresh = load_json(Path(tmp) / "metrics.json")
            fresh_pred = np.load(Path(tmp) / "preds_val.npy")
        if subset:
            # the quick start's sample of the set: its images are the tracked set's rows (by
            # bytes, or within the pixel budget), and the method answers on each as the
            # tracked run did there (the full-set figures come from the tracked per-image
            # answers, which preds_check re-scores)
            smp, bad = sample_for(regime, images, meta, tracked["n"])
            bad += sample_check.compare_preds(name, np.load(d / "preds_val.npy"), fresh_pred, smp,
                                              same_tol=same_bytes_tolerance(m.id, m.kind),
                                              true=labels_to_pose(np.asarray(labels)))
            said = (f"{smp.n} sampled of {tracked['n']} val images (quick subset, "
                    f"{int(smp.same.sum())} byte-identical), per image; median xy on them "
                    f"{fresh['median_xy_mm']:.3f} mm")
        else:
            bad = compare(name, tracked, fresh)
            said = (f"median xy {fresh['median_xy_mm']:.2f} mm (tracked "
                    f"{tracked['median_xy_mm']:.2f}), detect {fresh['n_detected']}/{fresh['n']}, "
                    f"latency {fresh['latency_ms']:.3f} ms (tracked {tracked['latency_ms']:.3f})")
        if "k" in tracked and abs(tracked["k"] - fresh["k"]) > TOL_K:
            bad.append(f"{name}: k {fresh['k']:.5f}, tracked {tracked['k']:.5f}")
        checked += 1
        print(f"  {'FAIL' if bad else 'ok  '} {name:16s} {said}")
        failures += bad
    return checked, failures


def analyses_check(data, out_dir=OUT_DIR):
    """Recompute each analysis into a temporary folder and compare it with out/<file>."""
    failures = []
    for script, fname, out_name in ANALYSES:
        tracked_path = Path(out_dir) / fname
        if not tracked_path.exists():
            failures.append(f"{fname}: tracked analysis missing: run `python {script}`")
            continue
        tracked = load_json(tracked_path)
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / out_name
            cmd = [sys.executable, script, "--out", str(out), "--no-progress"] + \
                  (["--data", str(data)] if data else [])
            r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
            if r.returncode != 0:
                failures.append(f"{fname}: {' '.join(cmd[1:])} failed: {_last_line(r.stderr)}")
                continue
            fresh = load_json(out.with_suffix(".json"))
        bad = compare_tree(fname, tracked, fresh)
        print(f"  {'FAIL' if bad else 'ok  '} {fname:24s} recomputed, {len(bad)} figure(s) off")
        failures += bad
    return failures


# (script, the tracked JSON under out/, the data folder under the data root it reads, or None
# for the root itself): FINDINGS.md's robustness and hold-out tables, recomputed in full
# (robustness: the first 200 val images of each column, as the table states; hold-out: the
# 2 000 seed-11 images per regime) two at a time, one thread each
REPORTS = (("analyses/robustness.py", "robustness.json", None, "--out-dir"),
           ("analyses/holdout.py", "holdout.json", "holdout11", "--out"))


def reports_check(data, out_dir=OUT_DIR):
    """Recompute out/robustness.json and out/holdout.json side by side into a temporary
    folder and compare every figure with the tracked files (counts exactly, medians and p95
    within the tier tolerances): the docs' blocks are generated from exactly these files."""
    failures = []
    with tempfile.TemporaryDirectory() as tmp:
        procs = []
        for script, fname, sub, out_flag in REPORTS:
            tracked_path = Path(out_dir) / fname
            if not tracked_path.exists():
                failures.append(f"{fname}: tracked report missing: run `python {script} --readme`")
                continue
            root = Path(data) if data else DATA_DIR
            out_arg = tmp if out_flag == "--out-dir" else str(Path(tmp) / fname)
            cmd = [sys.executable, script, out_flag, out_arg, "--no-progress",
                   "--threads", "1", "--data", str(root / sub if sub else root)]
            env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
            procs.append((script, fname, tracked_path, cmd,
                          subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                           text=True, cwd=ROOT, env=env)))
        for script, fname, tracked_path, cmd, p in procs:
            _, err = p.communicate()
            if p.returncode != 0:
                failures.append(f"{fname}: {' '.join(cmd[1:])} failed: {_last_line(err)}")
                continue
            bad = compare_tree(fname, load_json(tracked_path), load_json(Path(tmp) / fname))
            print(f"  {'FAIL' if bad else 'ok  '} {fname:24s} recomputed, {len(bad)} figure(s) off")
            failures += bad
    return failures


def detection_check(data, out_dir=OUT_DIR):
    """The detection table (detection.check): its thresholds and figures rebuilt from
    the tracked per-image scores, and the first detection.CHECK_N images of each set
    (field / nocube, train / val) re-scored by every row against those scores."""
    from analyses import detection
    return detection.check(data, out_dir)


def renderer_holdout_check(data, out_dir=OUT_DIR):
    """The renderer hold-outs (renderer_holdout.check): their figures re-scored from the
    tracked answers, and the per-commit samples verify.sh renders re-predicted by every row."""
    from analyses import renderer_holdout
    return renderer_holdout.check(data, out_dir)


# --- tier 3 ------------------------------------------------------------------------------------
def tier3(runs, data, threads, expected):
    import torch
    from model import load_checkpoint, predict_outputs
    torch.set_num_threads(threads)
    failures, checked = [], 0
    for m, regime, tag in expected:
        if m.kind != "network":
            continue
        run = m.run_dir(regime, tag, runs)
        ck = run / "final.pt"
        if not (run / "metrics.json").exists():
            continue                    # already a claim failure
        if not ck.exists():
            failures.append(f"{run.name}: final.pt missing: {_make(m, regime, tag)}")
            continue
        tracked = load_json(run / "metrics.json")
        images, labels, meta = load_split(regime, "val", data)
        true = labels_to_pose(labels)
        model, _ = load_checkpoint(ck)
        response = get_regime(regime).response      # decoded as train.py decoded it
        t_out = predict_outputs(model, images, response=response)
        fresh = pose_metrics(outputs_to_pose(t_out), true)
        # the quick start's sample (pbr's in-domain reference): the images are the tracked
        # set's rows it names (hashed, or block sums where this CPU renders other bytes), so
        # the network answers on each as its tracked preds_val.npy says there
        subset = regime in quick_regimes() and (meta.get("quick") or len(images) < tracked.get("n", 0))
        if subset:
            smp, bad = sample_for(regime, images, meta, tracked["n"])
            bad += sample_check.compare_preds(f"{run.name} (torch)", np.load(run / "preds_val.npy"),
                                              outputs_to_pose(t_out), smp, network=True, true=true)
        else:
            bad = compare(f"{run.name} (torch)", tracked, fresh)
        rep_path = run / "onnx_report.json"
        export = " ".join(m.export_command(regime) + (["--tag", tag] if tag else []))
        if not rep_path.exists() or not (run / "model.onnx").exists():
            bad.append(f"{run.name}: model.onnx / onnx_report.json missing: export it with "
                       f"`{export}`")
        else:
            rep = load_json(rep_path)
            o_out = ort_outputs(ort_session(run / "model.onnx", threads, export), images,
                                response=response)
            o_fresh = pose_metrics(outputs_to_pose(o_out), true)
            if not subset:
                bad += compare(f"{run.name} (onnx)", rep.get("onnx_metrics", {}), o_fresh)
            diff = float(np.abs(t_out - o_out).max())
            if not diff <= TOL_TORCH_ONNX:
                bad.append(f"{run.name}: max |torch - onnx| = {diff:.2e} over val "
                           f"(> {TOL_TORCH_ONNX:g})")
        checked += 1
        if subset:      # the subset's figures are not the tracked full split's: say what was compared
            said = (f"{smp.n} sampled of {tracked['n']} val images (quick subset), per image; "
                    f"median xy on them {fresh['median_xy_mm']:.3f} mm")
        else:
            said = (f"median xy {fresh['median_xy_mm']:.2f} mm (tracked "
                    f"{tracked['median_xy_mm']:.2f}), p95 {fresh['p95_xy_mm']:.2f} (tracked "
                    f"{tracked['p95_xy_mm']:.2f})")
        print(f"  {'FAIL' if bad else 'ok  '} {run.name:28s} {said}, torch and onnx")
        failures += bad
    return checked, failures


def renderers_check(data, threads, out_dir=OUT_DIR):
    """The cross-renderer table's kept network answers, re-predicted on each column's first
    images (renderers.check); a missing table is a failure line."""
    from analyses import renderers
    if not (Path(out_dir) / "renderers.json").exists():
        return ["renderers.json: tracked table missing: run `python analyses/renderers.py --readme`"]
    return renderers.check(threads, data, out_dir)


def predict_folder_check(runs, data, threads, name="onnx"):
    """predict.py, the user's entry point, run on its default model's val split written out
    as PNG files, must return one record per file and reproduce the tracked ONNX metrics
    (its records round x, y to 1 um, yaw to 1e-3 deg)."""
    from PIL import Image
    model = registry.model_path(name, runs_dir=runs)
    rep_path = model.parent / "onnx_report.json"
    if not rep_path.exists():
        return [f"{model.parent.name}: onnx_report.json missing, cannot check predict.py: "
                f"`{registry.make_command(name)}`"]
    rep = load_json(rep_path)
    images, labels, _ = load_split(rep["regime"], "val", data)
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(len(images)):
            Image.fromarray(np.asarray(images[i])).save(Path(tmp) / f"{i:05d}.png")
        # --min-score 0: the poses are what this check compares with the tracked metrics
        # (every answer kept); the scores' thresholds are analyses/detection.py's, checked there
        cmd = [sys.executable, "predict.py", tmp, "--method", name, "--model", str(model),
               "--threads", str(threads), "--no-progress", "--min-score", "0"]
        r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if r.returncode != 0:
        return [f"predict.py failed: {_last_line(r.stderr)}"]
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
    ap.add_argument("--out-dir", type=Path, default=OUT_DIR,
                    help="where the tracked analyses live (default out/)")
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--methods", nargs="+", default=None, metavar="ID",
                    help="require only these registered methods' runs (default: all)")
    ap.add_argument("--regimes", nargs="+", default=None, choices=REGIMES,
                    help="require only runs on these regimes (default: all)")
    ap.add_argument("--skip-analyses", action="store_true",
                    help="tier 2: do not recompute out/*.json (said in the output)")
    ap.add_argument("--skip-predict", action="store_true",
                    help="tier 3: do not run the predict.py folder check (said in the output)")
    args = ap.parse_args(argv)
    expected = expected_runs(args.methods, args.regimes)
    failures = claim_failures(args.runs, expected)
    kind = "classical and hybrid" if args.tier == 2 else "network"
    n_claims = sum(m.rerun == (args.tier == 2) for m, _, _ in expected)
    print(f"  {'FAIL' if failures else 'ok  '} claims: {len(expected)} runs required "
          f"({n_claims} {kind}) against the directories under {args.runs}/, "
          f"{len(failures)} problem(s)")
    if n_claims == 0:
        raise UserError(f"no {kind} runs registered for tier {args.tier} "
                        f"(methods {args.methods or 'all'}, regimes {args.regimes or 'all'})")
    if args.tier == 2:
        checked, bad = tier2(args.runs, args.data, expected)
        failures += bad
        failures += preds_check(args.runs, args.data, expected)
        if args.skip_analyses:
            print("  SKIPPED analyses (--skip-analyses): out/*.json not recomputed")
        else:
            failures += analyses_check(args.data, args.out_dir)
            from tools import analysis_checks      # the long analyses: summary from per-image, a subset
            failures += analysis_checks.check(args.data, args.out_dir)
            for fname, why in NOT_RECHECKED:
                print(f"  NOT RE-CHECKED {fname}: {why}")
            failures += reports_check(args.data, args.out_dir)
            failures += detection_check(args.data, args.out_dir)
            failures += renderer_holdout_check(args.data, args.out_dir)
    else:
        checked, bad = tier3(args.runs, args.data, args.threads, expected)
        failures += bad
        failures += renderers_check(args.data, args.threads, args.out_dir)
        if args.skip_predict:
            print("  SKIPPED predict.py folder check (--skip-predict)")
        else:
            failures += predict_folder_check(args.runs, args.data, args.threads)
    for f in failures:
        print(f"MISMATCH {f}")
    print(f"tier {args.tier}: {checked} runs checked, {len(failures)} mismatches")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    run_main(main)
