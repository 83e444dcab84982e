"""Score every method once, as predict.py returns it, on path-traced sets nothing was chosen on.

A renderer hold-out (HOLDOUTS) is a Mitsuba regime's record drawn with a fresh data seed,
never rendered before its entry was written, scored once with the code frozen by every row
of the cross-renderer table (analyses.rows.RENDERER_ROWS). Nothing has been chosen on one
since. Each row is scored twice over the same answers:
  * as returned: predict.py's default, an answer counts only when its score reaches the
    method's default --min-score (the threshold analyses/detection.py chose on train,
    image_inputs.default_min_score), so a right answer the score drops is a miss;
  * all answers: --min-score 0, what the method finds before its score has a say.
A row that refuses the regime's camera (a network that decodes a known curve, shown the
`estimate` response) is recorded as refused, with the reason.

  pbr    data seed 29: pbr's draws (hard's colours, area light, rough plastic, sRGB)
  wild   data seed 31: the wild family (any colour, sun or area light, near-mirror coats,
         film curves, white balance, vignetting, noise, JPEG), response `estimate`

Reads  data/holdout_<regime>/<regime>/val_* (the commands below), the tracked model files
Writes out/<regime>_holdout.json       per row: pose_metrics of all answers, and "returned":
                                       those of the answers the default threshold keeps
       out/<regime>_holdout_preds.npz  per row, every image's answer (x, y, yaw; NaN = none)
                                       and score: what the figures are made from, and what
                                       verify.sh's tier 2 re-checks on a per-commit sample
       with --readme the block of FINDINGS.md between <!-- <regime>_holdout:begin/end -->

    python gen_dataset.py --regime pbr --seed 29 --n 1 --n-val 500 --data data/holdout_pbr --workers 2
    python gen_dataset.py --regime pbr --seed 29 --data data/holdout_pbr --hashes
    python analyses/renderer_holdout.py --regime pbr --readme     # its time: the json's runtime_s
    (wild: the same with --regime wild --seed 31 --data data/holdout_wild)
"""
import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

if not __package__:   # run as a file (python analyses/x.py): import from the repo root, not analyses/
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common import (DATA_DIR, OUT_DIR, ROOT, ResponseRefused, UserError, labels_to_pose, load_split,
                    pose_metrics,
                    repo_relative)
from infra.doc_blocks import write_readme_block
from infra.files import save_npz_atomic, write_json_atomic
from infra.machine import environment_info
from infra.processes import run_main

DOC = ROOT / "FINDINGS.md"


@dataclass(frozen=True)
class Holdout:
    """One renderer hold-out: a registered Mitsuba regime drawn with a seed of its own."""
    regime: str
    """the regime whose record draws it (regimes.REGISTRY)"""
    seed: int
    """its data seed, drawn once for it; no other set of the regime uses it"""
    n: int = 500
    """val images"""
    sample_n: int = 50
    """verify.sh re-renders this many of its images (per commit)"""
    targets: tuple = ()
    """((row label, {metric: bound}), ...): what the block reports as met or missed, on the
    answers as returned (within_5mm a floor, the others ceilings)"""


_V3, _HYBRID = "v3 (robust silhouette fit)", "hybrid: field CNN finds, v3 refines"
_DEPLOYED = "CNN deployed (32² maps, 24 k), hard-trained"
_LOOKS = "CNN many looks (seed 0)"
# the targets of the cross-renderer study for the hidden sets these stand in for: pbr for an
# independent scene written to the pbr spec, wild for another path tracer with its own film
# curve under an unknown response (the default network: the many-looks net, which takes it)
HOLDOUTS = {h.regime: h for h in (
    Holdout("pbr", 29, targets=(
        (_V3, {"within_5mm": 0.995, "median_xy_mm": 0.10, "p95_xy_mm": 0.30}),
        (_DEPLOYED, {"within_5mm": 0.99, "median_xy_mm": 0.40, "p95_xy_mm": 1.20}),
        (_LOOKS, {"within_5mm": 0.99, "median_xy_mm": 0.40, "p95_xy_mm": 1.20}))),
    Holdout("wild", 31, targets=(
        (_V3, {"within_5mm": 0.99, "median_xy_mm": 0.18, "p95_xy_mm": 0.60}),
        (_HYBRID, {"within_5mm": 0.99, "median_xy_mm": 0.18, "p95_xy_mm": 0.60}),
        (_LOOKS, {"within_5mm": 0.98, "median_xy_mm": 0.60}))),
)}


def holdout(regime):
    if regime not in HOLDOUTS:
        raise UserError(f"no renderer hold-out of {regime!r} (hold-outs: {', '.join(HOLDOUTS)})")
    return HOLDOUTS[regime]


def data_root(regime, data=None):
    """The hold-out's data root: <data>/holdout_<regime> (data: default data/)."""
    return Path(data or DATA_DIR) / f"holdout_{regime}"


def paths(regime, out_dir=OUT_DIR):
    return (Path(out_dir) / f"{regime}_holdout.json", Path(out_dir) / f"{regime}_holdout_preds.npz")


def marks(regime):
    return f"<!-- {regime}_holdout:begin -->", f"<!-- {regime}_holdout:end -->"


def rows(runs_dir=None):
    """(label, predictor name, model path or None) of the cross-renderer table's rows."""
    from analyses import renderers
    return renderers.rows(runs_dir)


def threshold_of(name, path, regime):
    """A row's default --min-score (image_inputs.default_min_score, the model's own row)."""
    import methods
    from image_inputs import default_min_score
    return default_min_score(name, path if path is not None else methods.model_path(name, regime))


def load_scored(name, path, regime, threads=1):
    """The row's scored predictor as predict.py loads it: batch -> (poses, scores)."""
    import methods
    return methods.predictor(name).load_scored(
        path if path is not None else methods.model_path(name, regime), threads, regime)


def predict_scored(predict, images, batch=256):
    out = [predict(np.asarray(images[i:i + batch])) for i in range(0, len(images), batch)]
    return (np.concatenate([o[0] for o in out]).astype(np.float64),
            np.concatenate([o[1] for o in out]).astype(np.float64))


def returned(pred, score, threshold):
    """The answers predict.py returns at a threshold: below it, no detection (NaN)."""
    out = np.array(pred, np.float64, copy=True)
    out[~(np.asarray(score) >= threshold)] = np.nan
    return out


def row_figures(pred, score, threshold, true):
    """A row's figures: every answer's, and (returned) those the default threshold keeps;
    a NaN threshold (a network with no threshold chosen for its own score) has none."""
    ok = np.isfinite(threshold)
    return {**pose_metrics(pred, true), "threshold": float(threshold) if ok else None,
            "returned": pose_metrics(returned(pred, score, threshold), true) if ok else None}


def row_threshold(name, path, regime):
    """threshold_of, or NaN for a network whose own score has no threshold chosen on train."""
    try:
        return threshold_of(name, path, regime)
    except UserError:
        return float("nan")


def predict_rows(regime, images, threads=1, progress=False):
    """({npz key: array}, {row key: label}, {label: refusal}) of every row on images."""
    from tqdm import tqdm
    arrays, labels, refused = {}, {}, {}
    for i, (label, name, path) in enumerate(tqdm(rows(), desc=f"{regime} hold-out rows",
                                                 disable=not progress)):
        try:
            predict = load_scored(name, path, regime, threads)
        except ResponseRefused as e:          # a network that cannot take this camera's response
            refused[label] = str(e)
            continue
        arrays[f"row{i}"], arrays[f"row{i}_score"] = predict_scored(predict, images)
        arrays[f"row{i}_threshold"] = np.array(row_threshold(name, path, regime))
        labels[f"row{i}"] = label
    return arrays, labels, refused


def table_from(arrays, labels, true):
    return {label: row_figures(arrays[k], arrays[k + "_score"], float(arrays[k + "_threshold"]), true)
            for k, label in labels.items()}


def breakdowns(regime, arrays, labels, true, ds):
    return {label: breakdown(regime, ds, arrays[k], arrays[k + "_score"],
                             float(arrays[k + "_threshold"]), true) for k, label in labels.items()}


def draws(regime, n, seed):
    """The hold-out's draw dicts, drawn, not rendered (a per-image regime: each from its key)."""
    import regimes
    from common import draw_split
    return draw_split(regimes.get(regime), seed, "val", n)


def true_poses(regime, n, seed):
    """The hold-out's true poses from its draws alone."""
    from common import labels_of
    return labels_to_pose(labels_of(draws(regime, n, seed)))


# The breakdown's slices: the bins of the cube's contrast with its table (Delta E, CIE76 of
# the drawn sRGB colours) and of its saturation are the cross-renderer study's (15-30, 30-50,
# 50-80, over 80; under 0.2 and over 0.8); light elevation in thirds of 20-90 degrees; the
# coat's GGX alpha in decades around the near-mirror end
DELTA_E_BINS = (15.0, 30.0, 50.0, 80.0, float("inf"))
SATURATION_BINS = (0.0, 0.2, 0.8, 1.0 + 1e-9)
ELEVATION_BINS = (0.0, 43.33, 66.67, 90.0 + 1e-9)
ALPHA_BINS = (0.0, 0.01, 0.05, 1.0)


def _bins(values, edges, fmt):
    return {fmt(a, b): (values >= a) & (values < b) for a, b in zip(edges[:-1], edges[1:])}


def slices(regime, ds):
    """{draw: {slice label: mask (N,)}} of a hold-out's draw dicts: light elevation seen from
    the cube (a sun's drawn one; an area light's from its position), the coat's roughness,
    and for wild the cube's Delta E against the table, its saturation, and each kind drawn
    (light, table, film curve). Recorded draws only: nothing is read from the images."""
    import colorsys
    fx = [d.get("wild") or d.get("pbr") for d in ds]
    elev = np.array([f["sun_elevation_deg"] if f.get("light_kind") == "sun" else
                     np.degrees(np.arctan2(d["light_pos"][2], np.hypot(d["light_pos"][0] - d["x"],
                                                                         d["light_pos"][1] - d["y"])))
                     for d, f in zip(ds, fx)])
    alpha = np.array([f["alpha"] for f in fx], np.float64)
    out = {"light elevation (deg)": _bins(elev, ELEVATION_BINS, lambda a, b: f"{a:.0f}-{min(b, 90):.0f}"),
           "GGX alpha": _bins(alpha, ALPHA_BINS, lambda a, b: f"{a:g}-{b:g}")}
    if regime == "wild":
        de = np.array([f["delta_e"] for f in fx])
        sat = np.array([colorsys.rgb_to_hsv(*d["cube_rgba"][:3])[1] for d in ds])
        out["delta E"] = _bins(de, DELTA_E_BINS, lambda a, b: f"{a:g}-{b:g}" if np.isfinite(b) else f">= {a:g}")
        out["saturation"] = _bins(sat, SATURATION_BINS, lambda a, b: f"{a:g}-{min(b, 1):g}")
        for name, key in (("light", "light_kind"), ("table", "table_kind")):
            kinds = [f[key] for f in fx]
            out[name] = {k: np.array([x == k for x in kinds]) for k in sorted(set(kinds))}
        curves = [f["curve"]["kind"] for f in fx]
        out["film curve"] = {k: np.array([x == k for x in curves]) for k in sorted(set(curves))}
    return out


def breakdown(regime, ds, pred, score, threshold, true):
    """{draw: {slice: {n, within_5mm (as returned), within_5mm_every}}} of one row."""
    ret = returned(pred, score, threshold) if np.isfinite(threshold) else None
    res = {}
    for draw, masks in slices(regime, ds).items():
        res[draw] = {}
        for label, m in masks.items():
            if m.any():
                res[draw][label] = {"n": int(m.sum()),
                                    "within_5mm": None if ret is None else
                                    pose_metrics(ret[m], true[m])["within_5mm"],
                                    "within_5mm_every": pose_metrics(pred[m], true[m])["within_5mm"]}
    return res


def _meets(key, value, bound):
    return value >= bound if key == "within_5mm" else value <= bound


def _verdict(label, m, bounds):
    names = {"within_5mm": "within 5 mm", "median_xy_mm": "median", "p95_xy_mm": "p95"}
    parts = []
    for k, b in bounds.items():
        v = m[k]
        shown = (f"{100 * v:.2f} % (>= {100 * b:.1f} %" if k == "within_5mm"
                 else f"{v:.3f} mm (<= {b:.2f}")
        parts.append(f"{names[k]} {shown}, {'met' if _meets(k, v, b) else 'missed'})")
    return f"{label}: " + ", ".join(parts)


def readme_block(regime, rep, val=None):
    """The FINDINGS.md block: every row on the hold-out, as returned and with every answer
    (beside its val figure from the cross-renderer table when there is one), the refused
    rows, then the targets' verdict on the answers as returned."""
    h, table, val = holdout(regime), rep["rows"], val or {}
    pct = lambda x: f"{100 * x:.2f} %"
    lines = ["| Method | Within 5 mm, as returned | Within 5 mm, every answer (val →) | "
             "Median xy (mm) | p95 xy (mm) | Detected, as returned | Threshold |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for label, m in table.items():
        r, v = m["returned"] or m, val.get(label)
        every = f"{pct(v['within_5mm'])} → {pct(m['within_5mm'])}" if v else pct(m["within_5mm"])
        kept = (f"{pct(r['within_5mm'])}", f"{100 * r['detect_rate']:.1f} %", f"{m['threshold']:.3f}") \
            if m["returned"] else ("—", "—", "none ¶")
        lines.append(f"| {label} | {kept[0]} | {every} | {r['median_xy_mm']:.3f} | "
                     f"{r['p95_xy_mm']:.3f} | {kept[1]} | {kept[2]} |")
    for label, why in rep.get("refused", {}).items():
        lines.append(f"| {label} | refused | refused | — | — | — | — |")
    lines += ["", f"{regime}'s record, data seed {h.seed}, {rep['n']} images, scored once with "
              f"the code frozen. As returned: an answer whose score is under the method's default "
              f"threshold (chosen on train, `out/detection.json`) is a miss; median and p95 over "
              f"the answers returned (¶: no threshold was chosen for this network's own score, "
              f"so its median and p95 are over every answer). Every answer: `--min-score 0`"
              + (f" (val: `out/renderers.json`)" if val else "") + "."]
    if rep.get("refused"):
        lines += ["", "Refused: " + "; ".join(f"{k}: {v}" for k, v in rep["refused"].items())]
    shown = [(label, b) for label, b in h.targets if label in table and table[label]["returned"]]
    parts = rep.get("breakdown", {})
    cols = [label for label, _ in shown if label in parts]
    if cols:
        lines += ["", "Within 5 mm as returned, by what each image drew (every answer in brackets):", "",
                  "| Draw | Slice | Images | " + " | ".join(cols) + " |",
                  "|---|---|---:|" + "---:|" * len(cols)]
        for draw, by in parts[cols[0]].items():
            for sl, cell in by.items():
                lines.append(f"| {draw} | {sl} | {cell['n']} | " + " | ".join(
                    f"{pct(parts[c][draw][sl]['within_5mm'])} ({pct(parts[c][draw][sl]['within_5mm_every'])})"
                    for c in cols) + " |")
    if shown:
        lines += ["", "Against the targets, as returned:", ""]
        lines += [f"- {_verdict(label, table[label]['returned'], b)}" for label, b in shown]
    return "\n".join(lines + ["", f"Generated by `python analyses/renderer_holdout.py --regime "
                               f"{regime} --readme` from `out/{regime}_holdout.json`"
                               + (" and `out/renderers.json`." if val else ".")])


def val_figures(regime, out_dir=OUT_DIR):
    """{row label: val metrics of the regime} from the cross-renderer table, when it has them."""
    p = Path(out_dir) / "renderers.json"
    if not p.exists():
        return {}
    rows_ = json.loads(p.read_text())["rows"]
    return {k: r["cells"][regime] for k, r in rows_.items()
            if regime in r["cells"] and "refused" not in r["cells"][regime]}


def _tracked(regime, out_dir):
    jpath, npath = paths(regime, out_dir)
    if not jpath.exists() or not npath.exists():
        raise UserError(f"{jpath.name}: tracked hold-out missing: run the commands in "
                        f"analyses/renderer_holdout.py")
    return json.loads(jpath.read_text()), np.load(npath)


def _labels(kept):
    return {f[:-len("_label")]: str(kept[f]) for f in kept.files if f.endswith("_label")}


def figures_check(regime, out_dir=OUT_DIR):
    """Every row's figures in out/<regime>_holdout.json re-scored from the tracked per-image
    answers and scores against the true poses, drawn, not rendered: a figure cannot be
    changed without its answers. Failure lines."""
    from infra.tolerances import TOL_RESCORE_PREDS_REL
    rep, kept = _tracked(regime, out_dir)
    name = paths(regime)[0].name
    ds = draws(regime, rep["n"], rep["seed"])
    from common import labels_of
    true = labels_to_pose(labels_of(ds))
    bad, seen = [], set()

    def compare(label, want, fresh, where=""):
        for key, v in want.items():
            f = fresh.get(key)
            if isinstance(v, dict):
                compare(label, v, f if isinstance(f, dict) else {}, f"{where}{key}.")
            elif v is None and isinstance(f, float) and np.isnan(f):
                continue                     # NaN (nothing detected) is JSON's null
            elif isinstance(v, (int, float)) and not (v == f or (isinstance(f, float) and abs(v - f) <=
                                                                 TOL_RESCORE_PREDS_REL * max(abs(f), 1e-12))
                                                      or (isinstance(f, float) and np.isnan(v) and np.isnan(f))):
                bad.append(f"{name} {label}: {where}{key} {v!r}, its tracked answers score {f!r}")

    for k, label in _labels(kept).items():
        want = rep["rows"].get(label)
        if want is None:
            bad.append(f"{name}: no row {label!r} for {k} of the answers file")
            continue
        seen.add(label)
        args = (kept[k], kept[k + "_score"], float(kept[k + "_threshold"]), true)
        now = {lab: (n, p) for lab, n, p in rows()}.get(label)
        if now is not None:
            t_now = row_threshold(now[0], now[1], regime)
            if not (t_now == args[2] or (np.isnan(t_now) and np.isnan(args[2]))):
                bad.append(f"{name} {label}: scored at threshold {args[2]!r}, the default is "
                           f"now {t_now!r} (out/detection.json moved): re-make the hold-out")
        compare(label, want, row_figures(*args))
        compare(label, rep.get("breakdown", {}).get(label, {}), breakdown(regime, ds, *args),
                "breakdown.")
    bad += [f"{name} {label}: no answers in {paths(regime)[1].name}"
            for label in rep["rows"] if label not in seen]
    print(f"  {'FAIL' if bad else 'ok  '} {name}: {len(rep['rows'])} rows re-scored from "
          f"{paths(regime)[1].name}, {len(bad)} figure(s) off")
    return bad


def sample_answers_check(regime, data=None, out_dir=OUT_DIR, threads=1):
    """The hold-out's images on disk (verify.sh renders a per-commit sample of sample_n)
    re-predicted by every row and compared per image with the tracked answers
    (sample_check: hashes, else block sums; same-bytes or re-render tolerances)."""
    import methods
    from infra import sample_check
    from infra.tolerances import same_bytes_tolerance
    rep, kept = _tracked(regime, out_dir)
    root = data_root(regime, data)
    images, labels, meta = load_split(regime, "val", root)
    if meta.get("seed") != rep["seed"]:
        return [f"{repo_relative(root)}/{regime}: drawn with seed {meta.get('seed')}, the "
                f"hold-out with {rep['seed']}"]
    smp = sample_check.sample_of(regime, images, meta, rep["n"], out_dir)
    print(f"  {'FAIL' if smp.failures else 'ok  '} {regime} hold-out: {smp.line}")
    bad = list(smp.failures)
    by_label = {v: k for k, v in _labels(kept).items()}
    for label, name, path in rows():
        if label in rep.get("refused", {}):
            continue
        k = by_label.get(label)          # by label: the table's rows may be reordered
        if k is None:
            bad.append(f"{paths(regime)[1].name}: no answers for row {label!r}")
            continue
        m = methods.METHODS[methods.predictor(name).method]
        pose, score = predict_scored(load_scored(name, path, regime, threads), images)
        lines = sample_check.compare_preds(f"{regime} hold-out {label}", kept[k], pose, smp,
                                           same_tol=same_bytes_tolerance(m.id, m.kind),
                                           true=labels_to_pose(np.asarray(labels)))
        print(f"  {'FAIL' if lines else 'ok  '} {regime} hold-out {label[:44]:44s} {smp.n} sampled images")
        bad += lines
    return bad


def check(data=None, out_dir=OUT_DIR, threads=1, regimes=None):
    """Tier 2: figures_check, then sample_answers_check, of every hold-out with a tracked
    table (or those named). Returns failure lines."""
    bad = []
    for r in regimes or [r for r in HOLDOUTS if paths(r, out_dir)[0].exists()]:
        bad += figures_check(r, out_dir) + sample_answers_check(r, data, out_dir, threads)
    return bad


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--regime", required=True, choices=tuple(HOLDOUTS))
    ap.add_argument("--data", type=Path, default=None,
                    help="the hold-out's data root (default data/holdout_<regime>)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out-dir", type=Path, default=OUT_DIR)
    ap.add_argument("--readme", action="store_true", help="also rewrite the block in FINDINGS.md")
    ap.add_argument("--from-json", action="store_true",
                    help="only rewrite the FINDINGS.md block from the tracked json")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    h = holdout(args.regime)
    jpath, npath = paths(h.regime, args.out_dir)
    if args.from_json:
        rep, _ = _tracked(h.regime, args.out_dir)
        write_readme_block(readme_block(h.regime, rep, val_figures(h.regime, args.out_dir)),
                           *marks(h.regime), DOC)
        return
    root = args.data or data_root(h.regime)
    images, labels, meta = load_split(h.regime, "val", root)
    if meta.get("seed") != h.seed or meta.get("quick") or meta["n_val"] != h.n:
        raise UserError(f"{repo_relative(root)}/{h.regime} is not the full seed-{h.seed} "
                        f"hold-out ({meta['n_val']} images, seed {meta.get('seed')}): render it with "
                        f"the commands in analyses/renderer_holdout.py")
    t0 = time.perf_counter()
    arrays, names, refused = predict_rows(h.regime, images, args.threads, not args.no_progress)
    true = labels_to_pose(np.asarray(labels))
    table = table_from(arrays, names, true)
    parts = breakdowns(h.regime, arrays, names, true, draws(h.regime, h.n, h.seed))
    save_npz_atomic(npath, {**arrays, **{k + "_label": np.array(v) for k, v in names.items()}})
    rep = {"regime": h.regime, "seed": h.seed, "n": len(images), "data": repo_relative(root),
           "rows": table, "breakdown": parts, "refused": refused, "runtime_s": round(time.perf_counter() - t0, 1),
           "env": environment_info(args.threads)}
    write_json_atomic(jpath, rep)
    for label, m in table.items():
        r = m["returned"] or {**m, "within_5mm": float("nan")}
        print(f"{label:60s} as returned {100 * r['within_5mm']:.2f} % (every answer "
              f"{100 * m['within_5mm']:.2f} %), median {r['median_xy_mm']:.3f} p95 "
              f"{r['p95_xy_mm']:.3f} mm")
    for label, why in refused.items():
        print(f"{label:60s} refused: {why}")
    if args.readme:
        write_readme_block(readme_block(h.regime, rep, val_figures(h.regime, args.out_dir)),
                           *marks(h.regime), DOC)


if __name__ == "__main__":
    run_main(main)
