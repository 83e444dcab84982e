"""Old v3 against new, side by side: one run, the same images, 1 thread, interleaved.

The old v3 is baseline_v3.py as commit OLD_COMMIT (the tree before the v3 speed-ups)
held it, imported from `git show` as a separate module (infra.git_versions.module_at_commit);
the new one is the working tree's. Each method is called the way predict.py calls it (methods
.PREDICTORS' scored loaders, Predictor.load_scored: since the scores came in every answer carries a
score, batches of image_inputs.BATCH images, "img/s in the model" = images over the seconds spent
inside the predictor's call): the deployed hard ONNX net (scored by v3's verification at its
answer, as predict.py runs it, and its pose alone), old and new v3 on hard; the deployed
field ONNX net (both ways), old and new v3 and old and new hybrid on field. The old v3 and
hybrid had no score (they are timed as they ran); the new ones are also timed unscored
(Predictor.load), so the score's cost per image is read from the same run. The
methods take turns batch by batch, their order rotated every batch, so a load on the
machine (it is shared) falls on all of them alike and the ratios stay honest even when the
absolute rates do not. Every method is warmed up on one batch first (ONNX sessions, the
numba kernels' cache load).

The images are an independent render, not the val split: 500 per regime at seed 18 (no
other set here uses it), rendered by the two gen_dataset.py commands below.

Reads  data/bench18/{hard,field}/val_*.npy, the deployed networks' model.onnx, git (OLD_COMMIT)
Writes out/bench_v3.json (with --readme also FINDINGS.md's block between <!-- bench_v3:begin -->
       and <!-- bench_v3:end -->): per method img/s; the ratios old/new v3 (hard, field) and hybrid,
       ONNX/v3 on hard and ONNX-field/hybrid on field (old and new); max and median |dxy|
       old vs new; each method's pose_metrics on the set; CPU model, versions, threads

    python gen_dataset.py --regime hard --seed 18 --n 1 --n-val 500 --data data/bench18
    python gen_dataset.py --regime field --seed 18 --n 1 --n-val 500 --data data/bench18
    python analyses/bench_v3.py --readme            # its time: "bench v3" in data/step_times.json, each run's
"""
import argparse
import os
import time
from dataclasses import dataclass
from pathlib import Path

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")            # v3's speed targets are one-thread figures

import numpy as np  # noqa: E402

import sys

if not __package__:   # run as a file (python analyses/x.py): import from the repo root, not analyses/
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common import OUT_DIR, ROOT, UserError, labels_to_pose, load_split, pose_metrics  # noqa: E402
from infra.doc_blocks import marked_block, write_readme_block  # noqa: E402
from infra.files import write_json_atomic  # noqa: E402
from infra.git_versions import module_at_commit  # noqa: E402
from infra.machine import environment_info  # noqa: E402
from infra.processes import run_main  # noqa: E402

OLD_COMMIT = "d6e0c7ce62abc7014639187068a7f11ffb905871"   # main before the v3 speed-ups
DATA = ROOT / "data" / "bench18"
SEED = 18
OUT = OUT_DIR / "bench_v3.json"
MARK_BEGIN, MARK_END = "<!-- bench_v3:begin -->", "<!-- bench_v3:end -->"
FINDINGS = ROOT / "FINDINGS.md"
# (regime, key, label): "scored" = predict.py's path since the scores (Predictor.load_scored)
ROWS = (("hard", "onnx_scored", "deployed hard ONNX net, scored (v3's verification)"),
        ("hard", "onnx", "deployed hard ONNX net, pose only"), ("hard", "v3_old", "v3, old"),
        ("hard", "v3_new", "v3, new, scored"), ("hard", "v3_new_unscored", "v3, new, unscored"),
        ("field", "onnx_scored", "deployed field ONNX net, scored (v3's verification)"),
        ("field", "onnx", "deployed field ONNX net, pose only"),
        ("field", "v3_old", "v3, old"), ("field", "v3_new", "v3, new, scored"),
        ("field", "v3_new_unscored", "v3, new, unscored"),
        ("field", "hybrid_old", "hybrid, old"), ("field", "hybrid_new", "hybrid, new, scored"),
        ("field", "hybrid_new_unscored", "hybrid, new, unscored"))
# the score's cost: (regime, scored key, the same method unscored)
SCORE_COST = (("hard", "onnx_scored", "onnx"), ("hard", "v3_new", "v3_new_unscored"),
              ("field", "onnx_scored", "onnx"), ("field", "v3_new", "v3_new_unscored"),
              ("field", "hybrid_new", "hybrid_new_unscored"))


@dataclass
class Config:
    data: Path = DATA
    n: int = 500
    out: Path = OUT
    progress: bool = True


def predictors(old):
    """{regime: {name: batch predictor}}: predict.py's scored loaders (methods.PREDICTORS,
    Predictor.load_scored) for the new code and, for the score's cost and the ONNX pose
    alone, the unscored ones (Predictor.load); the old module's own loaders for the old."""
    import methods
    field_net = methods.model_path("hybrid", "field")
    load = lambda m, r: methods.predictor(m).load(methods.model_path(m, r), 1, r)  # noqa: E731
    scored = lambda m, r: methods.predictor(m).load_scored(  # noqa: E731
        methods.model_path(m, r), 1, r)
    return {
        "hard": {"onnx_scored": scored("onnx", "hard"), "onnx": load("onnx", "hard"),
                 "v3_old": old.load_cv_v3(None, 1), "v3_new": scored("cv-v3", "hard"),
                 "v3_new_unscored": load("cv-v3", "hard")},
        "field": {"onnx_scored": scored("onnx", "field"), "onnx": load("onnx", "field"),
                  "v3_old": old.load_cv_v3(None, 1), "v3_new": scored("cv-v3", "field"),
                  "v3_new_unscored": load("cv-v3", "field"),
                  "hybrid_old": old.load_hybrid(field_net, 1),
                  "hybrid_new": scored("hybrid", "field"),
                  "hybrid_new_unscored": load("hybrid", "field")},
    }


def interleaved(preds, images, batch, progress, desc):
    """Each predictor on every batch, taking turns (order rotated per batch). Returns
    ({name: seconds inside its calls}, {name: poses (N, 3)}, {name: scores (N,)} for the
    scored ones, which return (poses, scores))."""
    from tqdm import tqdm
    names = list(preds)
    for name in names:                                   # warm-up, not timed
        preds[name](images[:batch])
    secs = dict.fromkeys(names, 0.0)
    out = {name: [] for name in names}
    scores = {}
    for j, i in enumerate(tqdm(range(0, len(images), batch), desc=desc, disable=not progress)):
        chunk = np.ascontiguousarray(images[i:i + batch])
        for name in names[j % len(names):] + names[:j % len(names)]:
            t0 = time.perf_counter()
            p = preds[name](chunk)
            secs[name] += time.perf_counter() - t0
            if isinstance(p, tuple):
                p, sc = p
                scores.setdefault(name, []).append(np.asarray(sc, np.float64))
            out[name].append(np.asarray(p, np.float64))
    return (secs, {k: np.concatenate(v) for k, v in out.items()},
            {k: np.concatenate(v) for k, v in scores.items()})


def agreement(a, b):
    """Old vs new answers: max and median |dxy| (m) over images both detected, and how many
    images only one of them detected."""
    both = np.isfinite(a).all(1) & np.isfinite(b).all(1)
    d = np.hypot(*(a[both, :2] - b[both, :2]).T)
    return {"max_dxy_m": float(d.max()) if len(d) else 0.0,
            "median_dxy_m": float(np.median(d)) if len(d) else 0.0,
            "n_compared": int(both.sum()),
            "n_detected_differently": int((np.isfinite(a).all(1) != np.isfinite(b).all(1)).sum())}


def run(cfg):
    import cv2
    from image_inputs import BATCH
    cv2.setNumThreads(1)
    old, commit = module_at_commit("baseline_v3", OLD_COMMIT)
    preds = predictors(old)
    res = {"old_commit": commit, "images": {}, "img_per_s": {}, "pose_metrics": {}}
    for regime, ps in preds.items():
        if not (cfg.data / regime / "meta.json").exists():
            raise UserError(f"no bench set {cfg.data / regime}: render it with python gen_dataset.py "
                            f"--regime {regime} --seed {SEED} --n 1 --n-val 500 --data {cfg.data}")
        images, labels, meta = load_split(regime, "val", cfg.data)
        if meta.get("seed") != SEED:
            raise UserError(f"{cfg.data / regime} was drawn with seed {meta.get('seed')}, not {SEED}")
        images = np.asarray(images[:cfg.n])
        t0 = time.perf_counter()
        secs, poses, scores = interleaved(ps, images, BATCH, cfg.progress, regime)
        n = len(images)
        where = cfg.data / regime
        try:
            where = where.resolve().relative_to(ROOT)
        except ValueError:
            pass
        res["images"][regime] = {"n": n, "seed": SEED, "data": str(where),
                                 "wall_s": round(time.perf_counter() - t0, 1)}
        res["img_per_s"][regime] = {k: round(n / s, 2) for k, s in secs.items()}
        truth = labels_to_pose(np.asarray(labels[:n]))
        res["pose_metrics"][regime] = {k: pose_metrics(p, truth) for k, p in poses.items()}
        res.setdefault("mean_score", {})[regime] = {k: round(float(v.mean()), 6)
                                                    for k, v in scores.items()}
        res.setdefault("agreement_old_new", {})[f"v3 {regime}"] = agreement(poses["v3_old"],
                                                                             poses["v3_new"])
        if "hybrid_old" in poses:
            res["agreement_old_new"][f"hybrid {regime}"] = agreement(poses["hybrid_old"],
                                                                     poses["hybrid_new"])
        # the score must not move an answer: scored and unscored poses of the same method
        res.setdefault("agreement_scored_unscored", {}).update({
            f"{k} {regime}": agreement(poses[k], poses[u]) for g, k, u in SCORE_COST
            if g == regime})
    r = res["img_per_s"]
    q = lambda g, a, b, nd=2: round(r[g][a] / r[g][b], nd)  # noqa: E731
    res["ratios"] = {
        # scored: what predict.py runs since the scores came in (every method with its score)
        "v3_new_over_old_hard": q("hard", "v3_new", "v3_old", 3),
        "v3_new_over_old_field": q("field", "v3_new", "v3_old", 3),
        "hybrid_new_over_old_field": q("field", "hybrid_new", "hybrid_old", 3),
        "onnx_scored_over_v3_new_hard": q("hard", "onnx_scored", "v3_new"),
        "onnx_scored_over_v3_old_hard": q("hard", "onnx_scored", "v3_old"),
        "onnx_field_scored_over_hybrid_new_field": q("field", "onnx_scored", "hybrid_new"),
        "onnx_field_scored_over_hybrid_old_field": q("field", "onnx_scored", "hybrid_old"),
        # the ONNX pose alone against the scored v3 / hybrid
        "onnx_over_v3_new_hard": q("hard", "onnx", "v3_new"),
        "onnx_field_over_hybrid_new_field": q("field", "onnx", "hybrid_new"),
        # unscored: the pose-only comparison (pose only on every side)
        "v3_new_unscored_over_old_hard": q("hard", "v3_new_unscored", "v3_old", 3),
        "v3_new_unscored_over_old_field": q("field", "v3_new_unscored", "v3_old", 3),
        "hybrid_new_unscored_over_old_field": q("field", "hybrid_new_unscored", "hybrid_old", 3),
        "onnx_over_v3_new_unscored_hard": q("hard", "onnx", "v3_new_unscored"),
        "onnx_over_v3_old_hard": q("hard", "onnx", "v3_old"),
        "onnx_field_over_hybrid_new_unscored_field": q("field", "onnx", "hybrid_new_unscored"),
        "onnx_field_over_hybrid_old_field": q("field", "onnx", "hybrid_old"),
    }
    # per image, ms: the scored method's time less the same method's unscored time
    res["score_ms_per_image"] = {f"{k} {g}": round(1000 / r[g][k] - 1000 / r[g][u], 3)
                                 for g, k, u in SCORE_COST}
    res["targets"] = {"onnx_over_v3_hard_at_most": 4.0, "onnx_field_over_hybrid_field_at_most": 5.0}
    res["timing_note"] = (f"img/s in the model as predict.py --threads 1 counts it (batches of "
                          f"{BATCH}), methods interleaved batch by batch, 1 thread; the machine "
                          f"may have been shared: read the ratios")
    res["env"] = environment_info(1)
    res["date"] = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    return res


def block(res):
    """FINDINGS.md's table: img/s per method, the ratios against the targets (scored, as
    predict.py runs them, and unscored), the score's cost, old vs new."""
    r, q, t = res["img_per_s"], res["ratios"], res["targets"]
    lines = ["| set | method | img/s (1 thread) | old vs new: max / median \\|dxy\\| (m) |",
             "|---|---|---|---|"]
    for regime, key, label in ROWS:
        agree = ""
        kind = key.split("_")[0]
        if kind in ("v3", "hybrid") and "_new" in key:
            a = res["agreement_old_new"][f"{kind} {regime}"]
            agree = f"{a['max_dxy_m']:.1e} / {a['median_dxy_m']:.1e}"
        lines.append(f"| {regime} | {label} | {r[regime][key]:.0f} | {agree} |")
    hard, field = t["onnx_over_v3_hard_at_most"], t["onnx_field_over_hybrid_field_at_most"]
    lines += ["", "| ratio | old | new | target |", "|---|---|---|---|",
              f"| new v3 / old v3, hard (speed-up; new scored / unscored) | | "
              f"{q['v3_new_over_old_hard']:.2f}x / {q['v3_new_unscored_over_old_hard']:.2f}x | |",
              f"| new v3 / old v3, field (speed-up; new scored / unscored) | | "
              f"{q['v3_new_over_old_field']:.2f}x / {q['v3_new_unscored_over_old_field']:.2f}x | |",
              f"| new hybrid / old hybrid, field (speed-up; new scored / unscored) | | "
              f"{q['hybrid_new_over_old_field']:.2f}x / "
              f"{q['hybrid_new_unscored_over_old_field']:.2f}x | |",
              f"| ONNX net / v3, hard, both scored (predict.py) | "
              f"{q['onnx_scored_over_v3_old_hard']:.1f}x | "
              f"{q['onnx_scored_over_v3_new_hard']:.1f}x | <= {hard:g}x |",
              f"| ONNX net pose only / v3 scored, hard | | {q['onnx_over_v3_new_hard']:.1f}x | |",
              f"| ONNX net / v3, hard, both unscored | {q['onnx_over_v3_old_hard']:.1f}x | "
              f"{q['onnx_over_v3_new_unscored_hard']:.1f}x | <= {hard:g}x |",
              f"| field ONNX net / hybrid, field, both scored (predict.py) | "
              f"{q['onnx_field_scored_over_hybrid_old_field']:.1f}x | "
              f"{q['onnx_field_scored_over_hybrid_new_field']:.1f}x | <= {field:g}x |",
              f"| field ONNX net pose only / hybrid scored, field | | "
              f"{q['onnx_field_over_hybrid_new_field']:.1f}x | |",
              f"| field ONNX net / hybrid, field, both unscored | "
              f"{q['onnx_field_over_hybrid_old_field']:.1f}x | "
              f"{q['onnx_field_over_hybrid_new_unscored_field']:.1f}x | <= {field:g}x |",
              "", "| the score's cost (scored less unscored time) | ms per image |", "|---|---|"]
    lines += [f"| {k} | {v:.2f} |" for k, v in res["score_ms_per_image"].items()]
    im = res["images"]
    return ("\n".join(lines) + "\n\n"
            f"Generated by `python analyses/bench_v3.py --readme` from `out/bench_v3.json`: "
            f"{im['hard']['n']} hard and {im['field']['n']} field images rendered at seed "
            f"{im['hard']['seed']} (`data/bench18`), old = `baseline_v3.py` at commit "
            f"{res['old_commit'][:12]}, one run, methods interleaved batch by batch, 1 thread, "
            f"{res['env']['cpu']} ({res['env']['machine']}), {res['date']}.")


def block_in_findings():
    return marked_block(FINDINGS.read_text(), MARK_BEGIN, MARK_END)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=DATA, help="the bench sets' root")
    ap.add_argument("--n", type=int, default=Config.n, help="images per regime")
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--readme", action="store_true", help="rewrite FINDINGS.md's block")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    if a.n < 1:
        raise UserError(f"--n must be at least 1, got {a.n}")
    res = run(Config(a.data, a.n, a.out, not a.no_progress))
    write_json_atomic(a.out, res)
    if a.readme:
        write_readme_block(block(res), MARK_BEGIN, MARK_END, FINDINGS)
    for regime, rates in res["img_per_s"].items():
        print(f"{regime}: " + ", ".join(f"{k} {v:.0f} img/s" for k, v in rates.items()))
    print("ratios: " + ", ".join(f"{k} {v}" for k, v in res["ratios"].items()))
    print("score ms/image: " + ", ".join(f"{k} {v}" for k, v in res["score_ms_per_image"].items()))
    for k, v in res["agreement_old_new"].items():
        print(f"old vs new {k}: max |dxy| {v['max_dxy_m']:.1e} m, median {v['median_dxy_m']:.1e} m, "
              f"{v['n_detected_differently']} detected differently")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    run_main(main)
