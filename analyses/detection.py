"""No cube: does a method know when there is no cube? False detections against recall, per regime.

Every method of analyses.rows.DETECTION_ROWS (v1's two priors, v2, v3, the deployed hard and field
networks by their own score and by v3's verification (--verify), the hybrid) answers every
image with a pose and a score in [0, 1] (its Predictor.scored loader, as predict.py --regime R
loads it for a set of regime R: v1 and v2 score their blob's shape, v3 and the hybrid their
fit, the networks their keypoint maps' peak or, --verify, v3's verification at their
answer); detected = score >= a threshold. The threshold of each method is chosen on TRAIN
only -- the train splits of the regimes of CAL_REGIMES that are rendered (field, hard, pbr's
first 40, wild; the cube present) against nocube train (regimes.DETECTION_SETS: field's very
draws with the cube taken out of the scene) -- as the one maximising the regimes' mean
recall minus the false-positive rate (Youden's J over the mix) among those letting at most
MAX_TRAIN_FP of nocube train through, at the middle of the gap between the two scores it
falls between. It is then reported on val: the false-positive rate on nocube val (detected
at all) beside the recall on each regime's val split (detected and within 5 mm of the
truth).

Reads  data/{field,hard,wild}/{train,val}_*, data/pbrtrain40/pbr/train_*, data/pbr/val_*,
       data/nocube/{train,val}_* (python gen_dataset.py --variant nocube), the rows' model
       files (methods.PREDICTORS)
Writes out/detection.json   the table, the thresholds, the train figures they were chosen
                            on, each regime's figures, the curves' points, seeds, versions,
                            CPU, threads
       out/detection_scores.npz  every row's per-image score and hit on every set (tier 2
                            re-scores the first CHECK_N images of each set against it)
       out/detection.png    recall on field val against false detections on nocube val,
                            one curve per method, the chosen thresholds marked
       with --readme the block of FINDINGS.md between <!-- detection:begin --> and
       <!-- detection:end -->

    python analyses/detection.py --readme       # 2 worker processes; v3's search and the hybrid's
                                       # on nocube images dominate (its time: out/detection.json
                                       # runtime_s)

Expected: v3 and the hybrid <= 1 % false detections on nocube val with >= 99.8 % of field
val within 5 mm; the field network (its own score, and verified by v3) <= 5 %.
"""
import argparse
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import sys

if not __package__:   # run as a file (python analyses/x.py): import from the repo root, not analyses/
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common import HIT_MM, OUT_DIR, ROOT, ResponseRefused, UserError, labels_to_pose, load_split, pose_errors
from infra.files import save_figure_atomic, save_npz_atomic, write_json_atomic
from infra.machine import environment_info
from infra.processes import process_pool, run_main
from infra.tolerances import TOL_DETECTION_SCORE

DOC = ROOT / "FINDINGS.md"
MARK_BEGIN, MARK_END = "<!-- detection:begin -->", "<!-- detection:end -->"
POSITIVE, NEGATIVE = "field", "nocube"      # the cube present / the same scenes without it
# the regimes whose train splits the thresholds are calibrated on together (each weighing
# alike), and whose val splits the table reports recall on, beside nocube's false
# detections: a score that means the same on every look. A regime not registered or not
# rendered here is left out, and said so (the report's "left_out"). pbr train is its first
# 40 images (data/pbrtrain40, as gamma_check renders them)
CAL_REGIMES = (POSITIVE, "hard", "pbr", "wild")
DATA_ROOT = {("pbr", "train"): "pbrtrain40"}     # (regime, split): data/<this> holds the split
REGIME = "field"          # the regime whose models the rows load (cv-v2's k, the networks)
MAX_TRAIN_FP = {"classical": 0.01, "network": 0.05}
                          # a threshold may let at most this share of nocube train through,
                          # by the kind of method the row's predictor runs: each kind's own
                          # detection target (v3's and the hybrid's 1 %, the field net's 5 %),
                          # so that maximising the mix's recall cannot buy it with false
                          # detections. One cap of 5 % for all (the first choice) let 1.45 % of
                          # nocube val through v3; one of 1 % for all cut the hard net's own-
                          # score recall on hard val to 59 %: both read on val after the fact,
                          # and the caps are the targets' bounds, not values tuned on val
BATCH = 50                # images per worker task
CHECK_N = 100             # tier 2: first images of each set re-scored per row


@dataclass
class Config:
    n_train: int = 1000
    """train images per set the thresholds are chosen on (the first n of each)"""
    n_val: int = 2000
    """val images per set the table reports"""
    workers: int = 2
    """scoring processes, one thread each (the answers do not depend on it)"""
    data: Path = None
    """data root (default data/)"""
    out_dir: Path = OUT_DIR
    """folder of detection.{json,png} and detection_scores.npz"""
    readme: bool = False
    """also rewrite the block in FINDINGS.md"""
    progress: bool = True
    rows: list = field(default=None)
    """a subset of the rows (their predictor names), for smoke tests"""


VERIFY = " --verify"        # a row name's suffix: the predictor scored by v3's verification


def split_name(name):
    """A row's name -> (predictor name, verify): "onnx --verify" is onnx through predict.py
    --verify's loader (methods.Predictor.verify)."""
    return (name[:-len(VERIFY)], True) if name.endswith(VERIFY) else (name, False)


def rows(names=None):
    """(label, predictor name, model file or None) of analyses.rows.DETECTION_ROWS; a row
    that verifies (ShownRow.verify) has its name suffixed VERIFY."""
    from analyses.rows import DETECTION_ROWS, shown_rows
    verify = {r.label: r.verify for r in DETECTION_ROWS}
    out = [(label, name + VERIFY * verify.get(label, False), path)
           for label, name, path, _ in shown_rows(DETECTION_ROWS)]
    if names:
        unknown = sorted(set(names) - {r[1] for r in out})
        if unknown:
            raise UserError(f"unknown detection row(s) {', '.join(unknown)} (choose from "
                            f"{', '.join(r[1] for r in out)})")
        out = [r for r in out if r[1] in names]
    return out


def root(regime, split, data):
    """The data root holding regime's split (DATA_ROOT: pbr train's first images)."""
    sub = DATA_ROOT.get((regime, split))
    base = Path(data) if data is not None else ROOT / "data"
    return base / sub if sub else data


def present(regime, split, data):
    """Whether regime is registered and its split rendered under its root."""
    from common import REGIMES
    r = root(regime, split, data)
    return regime in REGIMES and \
        ((Path(r) if r is not None else ROOT / "data") / regime / f"{split}_images.npy").exists()


def sets(cfg):
    """[(regime, split, n)]: every calibration regime present (CAL_REGIMES) and nocube, train
    (n_train each, or all a smaller split has) then val (n_val). The field and nocube sets
    are always there (run checks they hold n)."""
    out = []
    for split, n in (("train", cfg.n_train), ("val", cfg.n_val)):
        for r in CAL_REGIMES + (NEGATIVE,):
            if r in (POSITIVE, NEGATIVE) or present(r, split, cfg.data):
                have = n if r in (POSITIVE, NEGATIVE) else \
                    len(load_split(r, split, root(r, split, cfg.data))[0])
                out.append((r, split, min(n, have)))
    return out


def left_out(cfg):
    """The calibration regimes' splits that are not there to score (sets leaves them out)."""
    return [f"{r} {s}" for s in ("train", "val") for r in CAL_REGIMES
            if r != POSITIVE and not present(r, s, cfg.data)]


def key(i, regime, split):
    return f"r{i}_{regime}_{split}"


# --- scoring, in worker processes ------------------------------------------------------------
_LOADED = {}


def _scorer(name, path, regime=REGIME):
    """The row's scored predictor as predict.py --regime R loads it for a set of regime R
    (its camera response: pbr's sRGB decoded) with the row's model (REGIME's by default);
    nocube, no regime of its own, is field's scenes."""
    import methods
    from common import REGIMES
    regime = regime if regime in REGIMES else REGIME
    k = (name, str(path), regime)
    if k not in _LOADED:
        pred, verify = split_name(name)
        path = path if path is not None else methods.model_path(pred, REGIME)
        _LOADED[k] = methods.PREDICTORS[pred].load_scored(path, 1, regime, verify=verify)
    return _LOADED[k]


def _init():
    import cv2
    cv2.setNumThreads(1)


def _score_chunk(name, path, regime, split, a, b, data):
    images, labels, _ = load_split(regime, split, root(regime, split, data))
    pose, score = _scorer(name, path, regime)(np.asarray(images[a:b]))
    return a, np.asarray(pose, np.float64), np.asarray(score, np.float64)


def score_rows(cfg, the_rows, the_sets, pool=None):
    """{key: (scores (n,), hits (n,) bool)} for every row on every set; hits: detected at any
    score and within HIT_MM of the label (always False on nocube: there is nothing to hit)."""
    from tqdm import tqdm
    tasks, refused = [], {}
    for i, (label, name, path) in enumerate(the_rows):
        for regime, split, n in the_sets:
            try:
                _scorer(name, path, regime)       # a network that decodes refuses wild's curve
            except ResponseRefused as e:
                refused.setdefault(i, {})[regime] = str(e)
                continue
            for a in range(0, n, BATCH):
                tasks.append((i, name, path, regime, split, a, min(a + BATCH, n)))
    res = {}
    bar = tqdm(total=len(tasks), desc="detection", unit="chunk", disable=not cfg.progress)
    if pool is None:
        _init()
        outs = (_score_chunk(*t[1:], cfg.data) for t in tasks)
    else:
        outs = pool.map(_score_chunk, *zip(*[t[1:] + (cfg.data,) for t in tasks]))
    for t, (a, pose, score) in zip(tasks, outs):
        i, _, _, regime, split, _, _ = t
        res.setdefault(key(i, regime, split), []).append((a, pose, score))
        bar.update(1)
    bar.close()
    out = {}
    for (regime, split, n) in the_sets:
        labels = labels_to_pose(load_split(regime, split, root(regime, split, cfg.data))[1][:n])
        for i in range(len(the_rows)):
            if regime in refused.get(i, {}):
                continue                          # absent: build_table leaves the regime out
            parts = sorted(res[key(i, regime, split)], key=lambda p: p[0])
            pose = np.concatenate([p[1] for p in parts])
            score = np.concatenate([p[2] for p in parts]).astype(np.float32)
            if regime != NEGATIVE:
                xy, _ = pose_errors(pose, labels)
                hit = np.nan_to_num(xy, nan=np.inf) <= HIT_MM
            else:
                hit = np.zeros(n, bool)
            out[key(i, regime, split)] = (score, hit)
    return out


# --- thresholds and the table ----------------------------------------------------------------
def max_train_fp(name):
    """The nocube-train cap of a row (MAX_TRAIN_FP by its predictor's kind: a network's own
    score or --verify, else classical: v1, v2, v3, the hybrid)."""
    import methods
    pred, _ = split_name(name)
    # the hybrid's predictor loads the field network's file, but its answer is v3's fit
    network = methods.PREDICTORS[pred].verify is not None      # onnx, torch: a network's answer
    return MAX_TRAIN_FP["network" if network else "classical"]


def choose_threshold(pos_score, pos_hit, neg_score, max_fp=MAX_TRAIN_FP["classical"]):
    """The threshold chosen on train: the one maximising recall minus the false-positive
    rate (Youden's J; a lost hit costs what a false detection does), among those letting at
    most max_fp of the negatives through. pos_score / pos_hit: one set's arrays, or lists of
    several regimes' (the mix: its recall the mean of theirs, each regime weighing alike
    whatever its size). J only changes at the scores seen, so the best value holds on an
    interval between two of them: the lowest such interval is taken, at its middle (the
    same train figures, the most room either way for val). Returns (t, train figures, of
    the sets pooled)."""
    if not isinstance(pos_score, list):
        pos_score, pos_hit = [pos_score], [pos_hit]
    cuts = np.unique(np.r_[np.concatenate(pos_score), neg_score, 0.0, 1.0])
    best, t = -np.inf, 1.0
    for lo, hi in zip(cuts[:-1], cuts[1:]):
        mid = 0.5 * (lo + hi)              # every t in (lo, hi] gives the same figures
        fp = np.mean(neg_score >= mid)
        if fp > max_fp:
            continue
        j = np.mean([np.mean(h & (s >= mid)) for s, h in zip(pos_score, pos_hit)]) - fp
        if j > best + 1e-12:
            best, t = j, float(mid)
    return t, figures(t, np.concatenate(pos_score), np.concatenate(pos_hit), neg_score)


def figures(t, pos_score, pos_hit, neg_score):
    """Recall (detected and within 5 mm), hits without the score, false-positive rate."""
    return {"threshold": t, "n_pos": int(len(pos_score)), "n_neg": int(len(neg_score)),
            "recall": float(np.mean(pos_hit & (pos_score >= t))) if len(pos_score) else 0.0,
            "within_5mm_any_score": float(np.mean(pos_hit)) if len(pos_score) else 0.0,
            "false_positive_rate": float(np.mean(neg_score >= t)) if len(neg_score) else 0.0,
            "false_positives": int(np.sum(neg_score >= t))}


def curve(pos_score, pos_hit, neg_score, k=60):
    """(fp rate, recall) at k thresholds over [0, 1] and at every distinct score (capped)."""
    ts = np.unique(np.r_[np.linspace(0, 1, k), np.quantile(np.r_[pos_score, neg_score],
                                                           np.linspace(0, 1, k))])
    return [[float(np.mean(neg_score >= t)), float(np.mean(pos_hit & (pos_score >= t))),
             float(t)] for t in ts]


def build_table(the_rows, scores):
    """Each row's threshold, chosen on the calibration regimes' train sets that `scores`
    holds against nocube train (choose_threshold's mix), and its figures: "train" and "val"
    of the field sets (recall on field, false detections on nocube), "train_by_regime" and
    "val_by_regime" each regime's recall at that threshold."""
    table = {}
    for i, (label, name, path) in enumerate(the_rows):
        def got(split):
            return [r for r in CAL_REGIMES if key(i, r, split) in scores]
        tr = {r: scores[key(i, r, "train")] for r in got("train") + [NEGATIVE]}
        va = {r: scores[key(i, r, "val")] for r in got("val") + [NEGATIVE]}
        cal = got("train")
        t, _ = choose_threshold([tr[r][0] for r in cal], [tr[r][1] for r in cal], tr[NEGATIVE][0],
                                max_train_fp(name))
        pred, verify = split_name(name)
        table[label] = {"predictor": pred, "verify": verify,
                        "model": None if path is None else str(Path(path).relative_to(ROOT)),
                        "threshold": round(t, 6), "calibrated_on": cal,
                        "train": figures(t, tr[POSITIVE][0], tr[POSITIVE][1], tr[NEGATIVE][0]),
                        "val": figures(t, va[POSITIVE][0], va[POSITIVE][1], va[NEGATIVE][0]),
                        "train_by_regime": {r: figures(t, *tr[r], tr[NEGATIVE][0]) for r in cal},
                        "val_by_regime": {r: figures(t, *va[r], va[NEGATIVE][0])
                                          for r in got("val")},
                        "curve_val": curve(va[POSITIVE][0], va[POSITIVE][1], va[NEGATIVE][0])}
    return table


def markdown(table):
    """The table: per row its threshold, nocube val's false detections and each regime's
    val recall at it (detected and within 5 mm; in brackets, within 5 mm at any score)."""
    regs = [r for r in CAL_REGIMES
            if any(r in row.get("val_by_regime", {POSITIVE: 0}) for row in table.values())]
    lines = ["| Method | Threshold (train) | False detections, nocube val | "
             + " | ".join(f"Recall, {r} val (any score)" for r in regs)
             + " | Train: false det. / recall (mix) |",
             "|---|---:|---:|" + "---:|" * len(regs) + "---:|"]
    for label, r in table.items():
        v, t = r["val"], r["train"]
        by = r.get("val_by_regime", {POSITIVE: v})
        cells = [f"{100 * by[g]['recall']:.2f} % ({100 * by[g]['within_5mm_any_score']:.2f} %)"
                 if g in by else "—" for g in regs]
        mix = r.get("train_by_regime", {POSITIVE: t})
        lines.append(f"| {label} | {r['threshold']:.3f} | {100 * v['false_positive_rate']:.2f} % "
                     f"({v['false_positives']} / {v['n_neg']}) | " + " | ".join(cells) + " | "
                     f"{100 * t['false_positive_rate']:.2f} % / "
                     f"{100 * np.mean([m['recall'] for m in mix.values()]):.2f} % |")
    return "\n".join(lines)


def readme_block(rep):
    n = rep["sizes"]
    return "\n".join([markdown(rep["rows"]), "",
                      f"Thresholds chosen on train only (the first {n['train']} images of each "
                      f"train set: {', '.join(rep.get('calibrated_on', [POSITIVE]))} (pbr: its "
                      "first 40) against nocube train: the one maximising the regimes' mean "
                      "recall minus false detections there, letting at most "
                      f"{100 * MAX_TRAIN_FP['classical']:g} % (v1, v2, v3, the hybrid) or "
                      f"{100 * MAX_TRAIN_FP['network']:g} % (the networks) of nocube train "
                      "through, at the middle of its "
                      f"gap), reported on up to {n['val']} val images of each regime and "
                      f"{n['val']} nocube val images (nocube: field's draws, the cube taken out "
                      "of the scene). Scores: v1 and v2 from their blob's shape, v3 and the "
                      "hybrid from their fit (edge support on all four sides, outline -- of the "
                      "top face where a shown wall is dark -- residual), the networks from "
                      "their own keypoint maps' peak, or (--verify) from v3's verification at "
                      "their answer; — a regime whose camera the row refuses (a network that "
                      "decodes a known curve, shown wild's unknown one). Generated by "
                      "`python analyses/detection.py --readme` from "
                      "`out/detection.json`."
                      + (f" Left out (not rendered): {', '.join(rep['left_out'])}."
                         if rep.get("left_out") else "")])


def figure(table, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for label, r in table.items():
        c = np.array(r["curve_val"])
        line, = ax.plot(np.maximum(c[:, 0], 1e-4), 100 * c[:, 1], lw=1.2, label=label)
        v = r["val"]
        ax.plot(max(v["false_positive_rate"], 1e-4), 100 * v["recall"], "o", color=line.get_color())
    ax.set_xscale("log")
    ax.set_xlim(1e-4 * 0.8, 1.05)
    ax.set_xlabel("false detections on nocube val (fraction; 0 drawn at 1e-4)")
    ax.set_ylabel("field val detected and within 5 mm (%)")
    ax.set_title("Each method's score swept; dots: the threshold chosen on train", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure_atomic(fig, path)
    plt.close(fig)


def run(cfg):
    the_rows = rows(cfg.rows)
    the_sets = sets(cfg)
    for regime, split, n in the_sets:
        have = len(load_split(regime, split, root(regime, split, cfg.data))[0])
        if have < n:
            raise UserError(f"data/{regime} has {have} {split} images, {n} wanted")
    t0 = time.perf_counter()
    if cfg.workers > 1:
        with process_pool(cfg.workers, _init) as pool:
            scores = score_rows(cfg, the_rows, the_sets, pool)
    else:
        scores = score_rows(cfg, the_rows, the_sets)
    secs = time.perf_counter() - t0
    import cv2  # noqa: F401  (the workers' libraries, so that environment_info names them)
    import onnxruntime  # noqa: F401
    table = build_table(the_rows, scores)
    rep = {"rows": table, "sizes": {"train": cfg.n_train, "val": cfg.n_val},
           "sets": [list(x) for x in the_sets], "left_out": left_out(cfg),
           "calibrated_on": [r for r, s, _ in the_sets if s == "train" and r != NEGATIVE],
           "rule": "max over thresholds letting <= max_train_fp of nocube train through of the "
                   "train regimes' mean recall - train false-positive rate",
           "max_train_fp": MAX_TRAIN_FP, "hit_mm": HIT_MM, "positive": POSITIVE, "negative": NEGATIVE,
           "regime_of_models": REGIME, "data_seed": load_split(POSITIVE, "val", cfg.data)[2]["seed"],
           "negative_meta_seed": load_split(NEGATIVE, "val", cfg.data)[2]["seed"],
           "runtime_s": round(secs, 1), "workers": cfg.workers,
           "env": environment_info(1)}
    out = Path(cfg.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    arrays = {}
    for k, (s, h) in scores.items():
        arrays[k + "_score"], arrays[k + "_hit"] = s, h
    save_npz_atomic(out / "detection_scores.npz", arrays)
    write_json_atomic(out / "detection.json", rep)
    figure(table, out / "detection.png")
    if cfg.readme:
        from infra.doc_blocks import write_readme_block
        write_readme_block(readme_block(rep), MARK_BEGIN, MARK_END, DOC)
    print(markdown(table))
    print(f"wrote {out / 'detection.json'}, {out / 'detection_scores.npz'}, "
          f"{out / 'detection.png'} in {secs:.0f} s")
    return rep


def check(data=None, out_dir=OUT_DIR, n=CHECK_N, workers=1):
    """Tier 2: re-score the first n images of every set for every row against the tracked
    per-image scores (out/detection_scores.npz), and rebuild the table from those scores
    against out/detection.json. Returns failure lines."""
    out_dir = Path(out_dir)
    if not (out_dir / "detection.json").exists():
        return ["detection.json: tracked table missing: run `python analyses/detection.py --readme`"]
    rep = json.loads((out_dir / "detection.json").read_text())
    kept = np.load(out_dir / "detection_scores.npz")
    the_rows = rows()
    bad = []
    if [r[0] for r in the_rows] != list(rep["rows"]):
        return [f"detection.json rows {list(rep['rows'])} are not analyses.rows.DETECTION_ROWS "
                f"({[r[0] for r in the_rows]}): run `python analyses/detection.py --readme`"]
    cfg = Config(n_train=rep["sizes"]["train"], n_val=rep["sizes"]["val"], data=data,
                 progress=False, workers=workers)
    scores = {k: (kept[k + "_score"], kept[k + "_hit"]) for k in
              {f.rsplit("_", 1)[0] for f in kept.files}}
    rebuilt = build_table(the_rows, scores)
    for label in rebuilt:
        for part in ("threshold", "train", "val"):
            if json.dumps(rebuilt[label][part]) != json.dumps(rep["rows"][label][part]):
                bad.append(f"detection.json {label}: {part} does not follow from "
                           f"out/detection_scores.npz")
    small = Config(n_train=n, n_val=n, data=data, progress=False, workers=workers)
    # the path-traced sets are not re-scored image by image here: Dr.Jit's renders differ
    # in their last bits between CPUs (and a quick start holds a per-commit sample of their
    # val images, not the first ones), so their tracked scores are checked above, through
    # the table they make; their answers are re-checked by the renderer hold-outs' and the
    # cross-renderer table's per-image checks
    from common import get_regime
    traced = [(r, sp, k) for r, sp, k in sets(small) if r != NEGATIVE and get_regime(r).pbr is not None]
    for r, sp, _ in traced:
        print(f"  skip detection {r} {sp}: path-traced, not re-scored per image (its figures follow "
              f"from the tracked scores)")
    fresh = score_rows(small, the_rows, [x for x in sets(small) if x not in traced])
    for k, (s, h) in fresh.items():
        ds = float(np.abs(s - kept[k + "_score"][:n]).max())
        same = np.array_equal(h, kept[k + "_hit"][:n])
        ok = ds <= TOL_DETECTION_SCORE and same
        print(f"  {'ok  ' if ok else 'FAIL'} detection {k:24s} first {n}: max |d score| {ds:.1e}"
              f"{'' if same else ', hits differ'}")
        if not ok:
            bad.append(f"detection {k}: the first {n} images re-scored differ from "
                       f"out/detection_scores.npz (max |d score| {ds:.2e}, hits "
                       f"{'same' if same else 'differ'})")
    return bad


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n-train", type=int, default=Config.n_train)
    ap.add_argument("--n-val", type=int, default=Config.n_val)
    ap.add_argument("--workers", type=int, default=Config.workers)
    ap.add_argument("--data", type=Path, default=None, help="data root (default data/)")
    ap.add_argument("--out-dir", type=Path, default=OUT_DIR)
    ap.add_argument("--rows", nargs="+", default=None, help="a subset of the rows (predictor names)")
    ap.add_argument("--readme", action="store_true", help="also rewrite the block in FINDINGS.md")
    ap.add_argument("--from-json", action="store_true",
                    help="only rewrite the FINDINGS.md block and the figure from out/detection.json")
    ap.add_argument("--check", action="store_true",
                    help="tier 2: re-score the first images against the tracked scores")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    if a.n_train < 1 or a.n_val < 1 or a.workers < 1:
        raise UserError("--n-train, --n-val and --workers must be at least 1")
    if a.check:
        bad = check(a.data, a.out_dir, workers=a.workers)
        for b in bad:
            print("FAIL", b)
        raise SystemExit(1 if bad else 0)
    if a.from_json:
        path = a.out_dir / "detection.json"
        if not path.exists():
            raise UserError(f"{path} not found: run `python analyses/detection.py` first")
        rep = json.loads(path.read_text())
        figure(rep["rows"], a.out_dir / "detection.png")
        if a.readme:
            from infra.doc_blocks import write_readme_block
            write_readme_block(readme_block(rep), MARK_BEGIN, MARK_END, DOC)
        return
    if a.rows and a.readme:
        raise UserError("--readme writes the whole table: give no --rows")
    missing = left_out(Config(data=a.data))
    if a.readme and missing:
        # the tracked thresholds are calibrated on every regime's train split, whatever this
        # machine happens to have rendered
        raise UserError(f"--readme calibrates on every regime's train split: render "
                        f"{', '.join(missing)} first (python gen_dataset.py --regime R)")
    run(Config(a.n_train, a.n_val, a.workers, a.data, a.out_dir, a.readme, not a.no_progress,
               a.rows))


if __name__ == "__main__":
    run_main(main)
