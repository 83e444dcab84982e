"""Score the pbr methods once on path-traced renders nothing in this repo was chosen on.

v3's three pbr settings -- the sRGB response, the 0.75 mm edge radius and the blur bound
(1.8 px) -- and the estimate response's gamma prior were chosen on pbr train, but only after
pbr val figures had been seen (docs/v3.md, "What was chosen on what"), so pbr val is no longer
a clean test of them. This set is: pbr's regime record with a fresh data seed (HOLDOUT_SEED,
never rendered before this script was written), 500 val images, scored once with the code
frozen by every row of the cross-renderer table (analyses.rows.RENDERER_ROWS). Nothing has been
chosen on it since.

Reads  data/holdout_pbr/pbr/val_* (the commands below), the tracked model files
Writes out/pbr_holdout.json       per row: pose_metrics on the hold-out (seed, n, env, rows)
       out/pbr_holdout_preds.npz  per row, every image's answer (x, y, yaw; NaN = none): what
                                  the figures are made from, and what verify.sh's tier 2
                                  re-checks on a per-commit sample of the images (check())
       with --readme the block of FINDINGS.md between <!-- pbr_holdout:begin/end -->

    python gen_dataset.py --regime pbr --seed 29 --n 1 --n-val 500 --data data/holdout_pbr --workers 2
    python gen_dataset.py --regime pbr --seed 29 --data data/holdout_pbr --hashes
    python analyses/pbr_holdout.py --readme                  # its time: out/pbr_holdout.json runtime_s
"""
import argparse
import json
import time
from pathlib import Path

import numpy as np

import sys

if not __package__:   # run as a file (python analyses/x.py): import from the repo root, not analyses/
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common import (DATA_DIR, OUT_DIR, ROOT, UserError, labels_to_pose, load_split, pose_metrics,
                    repo_relative)
from infra.doc_blocks import write_readme_block
from infra.files import save_npz_atomic, write_json_atomic
from infra.machine import environment_info
from infra.processes import run_main

HOLDOUT_SEED = 29          # drawn once for this set; no other pbr set uses it
N_HOLDOUT = 500
SAMPLE_N = 50              # verify.sh re-renders this many of its images (per commit)
DATA = DATA_DIR / "holdout_pbr"
REGIME = "pbr"
DOC = ROOT / "FINDINGS.md"
MARK_BEGIN, MARK_END = "<!-- pbr_holdout:begin -->", "<!-- pbr_holdout:end -->"


def rows(runs_dir=None):
    """(label, predictor name, model path or None) of the cross-renderer table's rows."""
    from analyses import renderers
    return renderers.rows(runs_dir)


def predict_rows(images, threads=1, progress=False):
    """{row key: (N, 3) answers} of every row on images, and {row key: label}."""
    from analyses import renderers
    from tqdm import tqdm
    preds, labels = {}, {}
    for i, (label, name, path) in enumerate(tqdm(rows(), desc="pbr hold-out rows",
                                                 disable=not progress)):
        preds[f"row{i}"] = renderers.predict_all(renderers.load_row(name, path, REGIME, threads),
                                                 images)
        labels[f"row{i}"] = label
    return preds, labels


def table_from(preds, labels, true):
    return {labels[k]: pose_metrics(p, true) for k, p in preds.items()}


def true_poses(n=N_HOLDOUT, seed=HOLDOUT_SEED):
    """The hold-out's true poses from its draws alone (pbr draws each image from its own key)."""
    import regimes
    from common import draw_split, labels_of
    return labels_to_pose(labels_of(draw_split(regimes.get(REGIME), seed, "val", n)))


# The pbr targets as they were set when the pbr regime was made: v3 and the default network (hard's
# deployed net, seed 0), on pbr. Kept here to say, in the generated block, which hold.
TARGETS = {"v3 (robust silhouette fit)": {"median_xy_mm": 0.08, "p95_xy_mm": 0.30, "within_5mm": 0.999},
           "CNN deployed (32² maps, 24 k), hard-trained": {"median_xy_mm": 0.40, "p95_xy_mm": 1.20,
                                                           "within_5mm": 0.995}}


def _verdict(label, m):
    t = TARGETS[label]
    parts = [f"median {m['median_xy_mm']:.3f} mm (target <= {t['median_xy_mm']:.2f}, "
             f"{'met' if m['median_xy_mm'] <= t['median_xy_mm'] else 'missed'})",
             f"p95 {m['p95_xy_mm']:.3f} mm (<= {t['p95_xy_mm']:.2f}, "
             f"{'met' if m['p95_xy_mm'] <= t['p95_xy_mm'] else 'missed'})",
             f"within 5 mm {100 * m['within_5mm']:.2f} % (>= {100 * t['within_5mm']:.1f} %, "
             f"{'met' if m['within_5mm'] >= t['within_5mm'] else 'missed'})"]
    return f"{label}: " + ", ".join(parts)


def readme_block(table, val=None):
    """The FINDINGS.md block: every row on the hold-out beside its pbr val figures (the
    cross-renderer table, out/renderers.json), then the targets' verdict on the hold-out."""
    val = val or {}
    lines = ["| Method | Within 5 mm, val → hold-out | Median xy (mm), val → hold-out | "
             "p95 xy (mm), val → hold-out | Detect | Median yaw (°) | Radial bias (mm) |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for label, m in table.items():
        v = val.get(label)
        arrow = (lambda k, f: f"{f(v[k])} → {f(m[k])}") if v else (lambda k, f: f(m[k]))
        lines.append(f"| {label} | {arrow('within_5mm', lambda x: f'{100 * x:.2f} %')} | "
                     f"{arrow('median_xy_mm', lambda x: f'{x:.3f}')} | "
                     f"{arrow('p95_xy_mm', lambda x: f'{x:.3f}')} | {100 * m['detect_rate']:.1f} % | "
                     f"{m['median_yaw_deg']:.3f} | {m['radial_bias_mm']:+.3f} |")
    lines += ["", f"pbr's record, data seed {HOLDOUT_SEED}, {N_HOLDOUT} images, scored once with "
              f"the code frozen; val: the 2 000 pbr val images (`out/renderers.json`). On the "
              f"hold-out, against the pbr targets:", ""]
    lines += [f"- {_verdict(label, table[label])}" for label in TARGETS if label in table]
    return "\n".join(lines + ["", "Generated by `python analyses/pbr_holdout.py --readme` from "
                               "`out/pbr_holdout.json` and `out/renderers.json`."])


def val_figures(out_dir=OUT_DIR):
    """{row label: pbr val metrics} from the cross-renderer table, when it is there."""
    p = Path(out_dir) / "renderers.json"
    if not p.exists():
        return {}
    rows_ = json.loads(p.read_text())["rows"]
    return {k: r["cells"]["pbr"] for k, r in rows_.items() if "pbr" in r["cells"]}


def _tracked(out_dir):
    jpath, npath = Path(out_dir) / "pbr_holdout.json", Path(out_dir) / "pbr_holdout_preds.npz"
    if not jpath.exists() or not npath.exists():
        raise UserError(f"{jpath.name}: tracked hold-out missing: run the commands in analyses/pbr_holdout.py")
    return json.loads(jpath.read_text()), np.load(npath)


def figures_check(out_dir=OUT_DIR):
    """Every row's figures in out/pbr_holdout.json re-scored from the tracked per-image
    answers (out/pbr_holdout_preds.npz) against the true poses, drawn, not rendered: a
    figure cannot be changed without its answers. Failure lines."""
    from infra.tolerances import TOL_RESCORE_PREDS_REL
    rep, kept = _tracked(out_dir)
    true = true_poses(rep["n"], rep["seed"])
    bad, seen = [], set()
    for k in [f for f in kept.files if not f.endswith("_label")]:
        label = str(kept[k + "_label"]) if k + "_label" in kept.files else None
        want = rep["rows"].get(label)
        if want is None:
            bad.append(f"pbr_holdout.json: no row {label!r} for {k} of the answers file")
            continue
        seen.add(label)
        fresh = pose_metrics(kept[k], true)
        for key, v in want.items():
            f = fresh.get(key)
            if isinstance(v, (int, float)) and not (v == f or (isinstance(f, float) and abs(v - f) <=
                                                                 TOL_RESCORE_PREDS_REL * max(abs(f), 1e-12))):
                bad.append(f"pbr_holdout.json {label}: {key} {v!r}, its tracked answers score {f!r}")
    bad += [f"pbr_holdout.json {label}: no answers in out/pbr_holdout_preds.npz"
            for label in rep["rows"] if label not in seen]
    print(f"  {'FAIL' if bad else 'ok  '} pbr_holdout.json: {len(rep['rows'])} rows re-scored from "
          f"out/pbr_holdout_preds.npz, {len(bad)} figure(s) off")
    return bad


def sample_answers_check(data=None, out_dir=OUT_DIR, threads=1):
    """The hold-out's images on disk (verify.sh renders a per-commit sample of SAMPLE_N)
    re-predicted by every row and compared per image with the tracked answers
    (sample_check: hashes, else block sums; same-bytes or re-render tolerances)."""
    import methods
    from analyses import renderers
    from infra import sample_check
    from infra.tolerances import same_bytes_tolerance
    rep, kept = _tracked(out_dir)
    root = Path(data) / "holdout_pbr" if data else DATA
    images, labels, meta = load_split(REGIME, "val", root)
    if meta.get("seed") != rep["seed"]:
        return [f"{repo_relative(root)}/{REGIME}: drawn with seed {meta.get('seed')}, the "
                f"hold-out with {rep['seed']}"]
    smp = sample_check.sample_of(REGIME, images, meta, rep["n"], out_dir)
    print(f"  {'FAIL' if smp.failures else 'ok  '} pbr hold-out: {smp.line}")
    bad = list(smp.failures)
    by_label = {str(kept[f]): f[:-len("_label")] for f in kept.files if f.endswith("_label")}
    for label, name, path in rows():
        k = by_label.get(label)          # by label: the table's rows may be reordered
        if k is None:
            bad.append(f"pbr_holdout_preds.npz: no answers for row {label!r}")
            continue
        m = methods.METHODS[methods.predictor(name).method]
        fresh = renderers.predict_all(renderers.load_row(name, path, REGIME, threads), images)
        lines = sample_check.compare_preds(f"pbr hold-out {label}", kept[k], fresh, smp,
                                           same_tol=same_bytes_tolerance(m.id, m.kind),
                                           true=labels_to_pose(np.asarray(labels)))
        print(f"  {'FAIL' if lines else 'ok  '} pbr hold-out {label[:44]:44s} {smp.n} sampled images")
        bad += lines
    return bad


def check(data=None, out_dir=OUT_DIR, threads=1):
    """Tier 2: figures_check, then sample_answers_check. Returns failure lines."""
    return figures_check(out_dir) + sample_answers_check(data, out_dir, threads)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=DATA, help="the hold-out's data root")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out-dir", type=Path, default=OUT_DIR)
    ap.add_argument("--readme", action="store_true", help="also rewrite the block in FINDINGS.md")
    ap.add_argument("--from-json", action="store_true",
                    help="only rewrite the FINDINGS.md block from out/pbr_holdout.json")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    jpath = args.out_dir / "pbr_holdout.json"
    if args.from_json:
        rep, _ = _tracked(args.out_dir)
        write_readme_block(readme_block(rep["rows"], val_figures(args.out_dir)), MARK_BEGIN,
                           MARK_END, DOC)
        return
    images, labels, meta = load_split(REGIME, "val", args.data)
    if meta.get("seed") != HOLDOUT_SEED or meta.get("quick") or meta["n_val"] != N_HOLDOUT:
        raise UserError(f"{repo_relative(args.data)}/{REGIME} is not the full seed-{HOLDOUT_SEED} "
                        f"hold-out ({meta['n_val']} images, seed {meta.get('seed')}): render it with "
                        f"the commands in analyses/pbr_holdout.py")
    t0 = time.perf_counter()
    preds, names = predict_rows(images, args.threads, not args.no_progress)
    true = labels_to_pose(np.asarray(labels))
    table = table_from(preds, names, true)
    save_npz_atomic(args.out_dir / "pbr_holdout_preds.npz",
                    {**preds, **{k + "_label": np.array(v) for k, v in names.items()}})
    write_json_atomic(jpath, {"regime": REGIME, "seed": HOLDOUT_SEED, "n": len(images),
                              "data": repo_relative(args.data), "rows": table,
                              "runtime_s": round(time.perf_counter() - t0, 1),
                              "env": environment_info(args.threads)})
    for label, m in table.items():
        print(f"{label:60s} within 5 mm {100 * m['within_5mm']:.2f} %, median "
              f"{m['median_xy_mm']:.3f} p95 {m['p95_xy_mm']:.3f} mm")
    if args.readme:
        write_readme_block(readme_block(table, val_figures(args.out_dir)), MARK_BEGIN, MARK_END, DOC)


if __name__ == "__main__":
    run_main(main)
