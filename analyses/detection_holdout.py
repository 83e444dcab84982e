"""The detection targets checked on renders nothing in this repo was chosen on.

analyses/detection.py chooses each method's score threshold on train and reports it on val, but val
was looked at while the score was being made: it showed the hybrid at 99.75 % recall, which
prompted commit ffbd120's change of v3's edge support (side_support). So val figures cannot
confirm the detection targets. Here a fresh field set and its nocube twin (seed 17, used by no
other set: the same draws, the cube taken out of the scene as regimes.DETECTION_SETS makes
nocube) are scored once by every row of analyses/rows.py's DETECTION_ROWS at the threshold
analyses/detection.py already chose on train (out/detection.json; never re-chosen here),
through the same scored loaders (methods.Predictor.load_scored, 1 thread, analyses/detection.py's
worker processes).

Reads  data/holdout17/field/val_*, data/holdout17/nocube/val_* (the commands below),
       out/detection.json (the thresholds), the rows' model files (methods.PREDICTORS)
Writes out/detection_holdout.json  per row: the threshold, false detections on nocube
       (rate and count), recall on field (detected and within 5 mm; rate and count), the
       targets and whether they hold, seeds, sizes, versions, CPU, threads;
       out/detection_holdout.npz  every row's per-image score and hit on both sets, from which
       the table is made (tier 2 re-makes the table from it and re-scores the first images
       against it: analysis_checks.detection_holdout_check); with --readme the
       block of FINDINGS.md between <!-- detection_holdout:begin --> and
       <!-- detection_holdout:end -->

    python gen_dataset.py --regime field --seed 17 --n 1 --n-val 1000 --data data/holdout17 --workers 2
    python gen_dataset.py --variant nocube --seed 17 --n 1 --n-val 1000 --data data/holdout17 --workers 2
    python analyses/detection_holdout.py --readme    # 2 workers
                                             # (its time: out/detection_holdout.json runtime_s)

Expected: the detection targets hold (v3 and the hybrid <= 1 % false detections with >= 99.8 %
and >= 99.9 % recall, the field network <= 5 %), as on val.
"""
import argparse
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import sys

if not __package__:   # run as a file (python analyses/x.py): import from the repo root, not analyses/
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from analyses import detection
from common import DATA_DIR, HIT_MM, OUT_DIR, ROOT, UserError, load_split, repo_relative
from infra.files import save_npz_atomic, write_json_atomic
from infra.machine import environment_info
from infra.processes import process_pool, run_main

SEED = 17                  # gen_dataset --seed: no other set uses it (0 train/val, 7, 11, 18, 3852)
HOLDOUT = DATA_DIR / f"holdout{SEED}"
N = 1000
DOC = ROOT / "FINDINGS.md"
MARK_BEGIN, MARK_END = "<!-- detection_holdout:begin -->", "<!-- detection_holdout:end -->"
# the detection targets, by detection row label: (max false-detection rate, min recall or None)
TARGETS = {"v3 (silhouette fit)": (0.01, 0.998),
           "hybrid: field CNN finds, v3 refines": (0.01, 0.999),
           "CNN centre head (24 k), field-trained": (0.05, None)}


@dataclass
class Config:
    data: Path = HOLDOUT
    n: int = N
    """images per set (the first n of each val split)"""
    workers: int = 2
    thresholds: Path = OUT_DIR / "detection.json"
    out: Path = OUT_DIR / "detection_holdout.json"
    readme: bool = False
    progress: bool = True
    rows: list = None
    """a subset of the rows (predictor names), for smoke tests"""
    check_seed: bool = True


def thresholds(path, the_rows):
    """{label: threshold} from analyses/detection.py's tracked table, for the rows given; a row it
    lacks, or whose predictor or model differs, is a UserError (a threshold is never chosen
    here)."""
    try:
        table = json.loads(Path(path).read_text())["rows"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise UserError(f"cannot read the thresholds from {path} ({type(e).__name__}): run "
                        f"`python analyses/detection.py --readme` first") from None
    out = {}
    for label, name, model in the_rows:
        r = table.get(label)
        want = None if model is None else str(Path(model).relative_to(ROOT))
        from analyses.detection import split_name     # "onnx --verify": onnx, verified
        pred, verify = split_name(name)
        if r is None or r.get("predictor") != pred or bool(r.get("verify")) != verify \
                or r.get("model") != want:
            raise UserError(f"{path} has no row {label!r} for {name} {want or ''}: run "
                            f"`python analyses/detection.py --readme` first")
        out[label] = float(r["threshold"])
    return out


def check_data(cfg):
    for regime in (detection.POSITIVE, detection.NEGATIVE):
        images, _, meta = load_split(regime, "val", cfg.data)
        if cfg.check_seed and meta.get("seed") != SEED:
            raise UserError(f"{cfg.data}/{regime} was drawn with seed {meta.get('seed')}, not "
                            f"{SEED}: render it with the commands of `python analyses/detection_holdout.py --help`")
        if len(images) < cfg.n:
            raise UserError(f"{cfg.data}/{regime} has {len(images)} val images, {cfg.n} wanted")


def table(the_rows, scores, ts, n):
    out = {}
    for i, (label, name, model) in enumerate(the_rows):
        pos_s, pos_h = scores[detection.key(i, detection.POSITIVE, "val")]
        neg_s, _ = scores[detection.key(i, detection.NEGATIVE, "val")]
        f = detection.figures(ts[label], pos_s, pos_h, neg_s)
        f["recalled"] = int(np.sum(pos_h & (pos_s >= ts[label])))
        f["within_5mm_any_score_count"] = int(np.sum(pos_h))
        row = {"predictor": name, "model": None if model is None else
               str(Path(model).relative_to(ROOT)), **f}
        if label in TARGETS:
            max_fp, min_rec = TARGETS[label]
            row["target"] = {"max_false_positive_rate": max_fp, "min_recall": min_rec}
            row["meets_target"] = bool(f["false_positive_rate"] <= max_fp
                                       and (min_rec is None or f["recall"] >= min_rec))
        out[label] = row
    return out


def run(cfg):
    the_rows = detection.rows(cfg.rows)
    ts = thresholds(cfg.thresholds, the_rows)
    check_data(cfg)
    the_sets = [(detection.POSITIVE, "val", cfg.n), (detection.NEGATIVE, "val", cfg.n)]
    # detection.score_rows reads cfg.data and cfg.progress only
    t0 = time.perf_counter()
    if cfg.workers > 1:
        with process_pool(cfg.workers, detection._init) as pool:
            scores = detection.score_rows(cfg, the_rows, the_sets, pool)
    else:
        scores = detection.score_rows(cfg, the_rows, the_sets)
    secs = time.perf_counter() - t0
    import cv2  # noqa: F401  (the workers' libraries, so that environment_info names them)
    import onnxruntime  # noqa: F401
    rep = {"rows": table(the_rows, scores, ts, cfg.n), "n": cfg.n, "hit_mm": HIT_MM,
           "data": repo_relative(cfg.data),
           "seed": load_split(detection.POSITIVE, "val", cfg.data)[2].get("seed"),
           "negative_seed": load_split(detection.NEGATIVE, "val", cfg.data)[2].get("seed"),
           "thresholds_from": repo_relative(cfg.thresholds),
           "runtime_s": round(secs, 1), "workers": cfg.workers,
           "per_image": {"file": Path(cfg.out).with_suffix(".npz").name,
                         "what": "r<row>_<set>_val_score, r<row>_<set>_val_hit: each image's "
                                 "score and whether it was answered within hit_mm"},
           "env": environment_info(1)}
    save_npz_atomic(Path(cfg.out).with_suffix(".npz"),
                    {f"{k}_{part}": v[j] for k, v in scores.items()
                     for j, part in enumerate(("score", "hit"))})
    write_json_atomic(cfg.out, rep)
    print(markdown(rep["rows"]))
    print(f"wrote {cfg.out} in {secs:.0f} s")
    if cfg.readme:
        from infra.doc_blocks import write_readme_block
        write_readme_block(block(rep), MARK_BEGIN, MARK_END, DOC)
    return rep


def _pct(v):
    return f"{100 * v:.2f} %"


def markdown(rows):
    lines = ["| Method | Threshold (train) | False detections, nocube | Recall, field (detected, "
             "≤ 5 mm) | Within 5 mm without the score | Target | Met |",
             "|---|---:|---:|---:|---:|---|---|"]
    for label, r in rows.items():
        t = r.get("target")
        want = ("—" if t is None else f"≤ {100 * t['max_false_positive_rate']:g} % false"
                + ("" if t["min_recall"] is None else f", ≥ {100 * t['min_recall']:g} % recall"))
        met = "—" if t is None else ("yes" if r["meets_target"] else "**no**")
        lines.append(f"| {label} | {r['threshold']:.3f} | {_pct(r['false_positive_rate'])} "
                     f"({r['false_positives']} / {r['n_neg']}) | {_pct(r['recall'])} "
                     f"({r['recalled']} / {r['n_pos']}) | {_pct(r['within_5mm_any_score'])} | "
                     f"{want} | {met} |")
    return "\n".join(lines)


def block(rep):
    return "\n".join([markdown(rep["rows"]), "",
                      f"{rep['n']} field and {rep['n']} nocube renders drawn with seed "
                      f"{rep['seed']} (`{rep['data']}`: the same draws, the cube taken out of "
                      "the nocube twin), scored once at the thresholds analyses/detection.py chose on "
                      "train (`out/detection.json`), none re-chosen. Generated by "
                      "`python analyses/detection_holdout.py --readme` from `out/detection_holdout.json`."])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=HOLDOUT, help="data root of the two sets")
    ap.add_argument("--n", type=int, default=N, help="images per set")
    ap.add_argument("--workers", type=int, default=Config.workers)
    ap.add_argument("--thresholds", type=Path, default=Config.thresholds)
    ap.add_argument("--out", type=Path, default=Config.out)
    ap.add_argument("--rows", nargs="+", default=None, help="a subset of the rows (predictor names)")
    ap.add_argument("--any-seed", action="store_true",
                    help="accept a set of another seed (smoke tests; it is then no hold-out)")
    ap.add_argument("--readme", action="store_true", help="also rewrite the block in FINDINGS.md")
    ap.add_argument("--from-json", action="store_true",
                    help="only rewrite the FINDINGS.md block from the tracked JSON")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    if a.from_json:
        try:
            rep = json.loads(a.out.read_text())
            rep["rows"]
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise UserError(f"cannot read {a.out} ({type(e).__name__}): run "
                            f"`python analyses/detection_holdout.py` first") from None
        from infra.doc_blocks import write_readme_block
        write_readme_block(block(rep), MARK_BEGIN, MARK_END, DOC)
        return
    if a.n < 1 or a.workers < 1:
        raise UserError("--n and --workers must be at least 1")
    if a.rows and a.readme:
        raise UserError("--readme writes the whole table: give no --rows")
    if a.any_seed and a.readme:
        raise UserError("--readme writes the hold-out table: give no --any-seed")
    run(Config(a.data.absolute(), a.n, a.workers, a.thresholds, a.out, a.readme,
               not a.no_progress, a.rows, not a.any_seed))


if __name__ == "__main__":
    run_main(main)
