"""The network ablation: one change at a time from the seed recipe, every row a tracked run.

The rows are named training recipes declared in recipes.toml (methods.RECIPES; methods.ROWS
and methods.FIELD_ROWS say which the tables show, in order): what each changes, the train.py
arguments that make it, and its seeds. tools/check_claims.py claims (and re-scores) every run they
declare through methods.tracked_runs(); this script reads the runs' metrics.json and writes
the table and the plot. Nothing here trains: `python analyses/ablation.py --commands` prints the
training commands (`python train.py --recipe KEY --seed S`).

Only final-epoch figures are used (train.py selects nothing on val). Rows with 3 seeds are
reported as mean +- sd (sample sd, n - 1) over seeds; one-seed rows are to be read against
the seed recipe's measured spread.

Reads  runs/cnn_softargmax_hard*/metrics.json, runs/cnn_centre_field*/metrics.json,
       runs/cv_v3_hard/metrics.json (the reading's comparison), out/train_speed.json
Writes out/ablation.json, out/ablation.md, out/ablation.png; with --readme the block of
       FINDINGS.md between <!-- ablation:begin --> and <!-- ablation:end -->

    python analyses/ablation.py --readme
"""
import argparse
import json
import math
from pathlib import Path

import numpy as np

import sys

if not __package__:   # run as a file (python analyses/x.py): import from the repo root, not analyses/
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common import OUT_DIR, ROOT, UserError, run_dir
from infra.files import write_json_atomic, write_text_atomic
from infra.processes import run_main
from methods import DEPLOYED, FIELD_NET, FIELD_ROWS, ROWS      # the rows: methods.py's recipes

DOC = ROOT / "FINDINGS.md"      # the doc that holds the block (--readme)
MARK_BEGIN, MARK_END = "<!-- ablation:begin -->", "<!-- ablation:end -->"
KEYS = ("median_xy_mm", "p95_xy_mm", "median_yaw_deg", "p95_yaw_deg")
# field rows also aggregate the hit rate: on a cluttered table it is the first figure to read
FIELD_KEYS = ("within_5mm",) + KEYS


def mean_sd(values):
    v = np.asarray(values, float)
    return float(v.mean()), (float(v.std(ddof=1)) if len(v) > 1 else float("nan"))


def collect(missing_ok=False, rows=ROWS, keys=KEYS):
    """Per row: the seeds' metrics aggregated; rows without every run are skipped or refused."""
    out = []
    for r in rows:
        ms = []
        for path in r.runs():
            p = path / "metrics.json"
            if not p.exists():
                if missing_ok:
                    continue
                raise UserError(f"{p} missing: train it with `{r.commands()[r.runs().index(path)]}`")
            ms.append(json.loads(p.read_text()))
        if not ms:
            continue
        agg = {k: mean_sd([m[k] for m in ms]) for k in keys}
        out.append({"name": r.name, "tag": r.tag, "n_seeds": len(ms),
                    "seeds": [m["seed"] for m in ms], "params": ms[0]["params"],
                    "n_train": ms[0]["n_train"], "epochs": ms[0]["epochs"],
                    "images_seen": ms[0]["n_train"] * ms[0]["epochs"],
                    "map_size": ms[0]["model_args"].get("map_size", 16),
                    "bf16": bool(ms[0].get("config", {}).get("bf16", False)),
                    "wall_min": mean_sd([m["wall_time_s"] / 60 for m in ms]),
                    "img_per_s": mean_sd([m["img_per_s_median"] for m in ms]),
                    "throughput_warnings": int(sum(m.get("throughput_warnings", 0) for m in ms)),
                    "cpu": sorted({m["env"].get("cpu", "?") for m in ms}),
                    **{k: v for k, v in agg.items()}})
    return out


def fmt(ms, nd=2):
    m, s = ms
    return f"{m:.{nd}f}" if math.isnan(s) else f"{m:.{nd}f} ± {s:.{nd}f}"


def table(rows, fifth=("Map", lambda r: f"{r['map_size']}²")):
    """The markdown table of aggregated rows; the fifth column is the row set's own (the
    map side on hard, the hit rate on field), the others are shared."""
    head = ["Row", "Seeds", "Train images", "Epochs", fifth[0], "Median xy (mm)", "p95 xy (mm)",
            "Median yaw (°)", "p95 yaw (°)", "Train wall (min)", "Train img/s"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        lines.append("| " + " | ".join([
            r["name"], str(r["n_seeds"]), f"{r['n_train']:,}".replace(",", " "),
            str(r["epochs"]), fifth[1](r), fmt(r["median_xy_mm"]), fmt(r["p95_xy_mm"]),
            fmt(r["median_yaw_deg"]), fmt(r["p95_yaw_deg"]), fmt(r["wall_min"], 1),
            f"{r['img_per_s'][0]:.0f}"]) + " |")
    return "\n".join(lines)


def field_table(rows):
    return table(rows, ("Within 5 mm (%)",
                        lambda r: fmt((100 * r["within_5mm"][0], 100 * r["within_5mm"][1]))))


def field_reading(rows):
    """The deployed field network's means against the field network's targets (tracked in
    out/ablation.json like reading())."""
    dep = {r["name"]: r for r in rows}.get(FIELD_NET.name)
    if not dep:
        return {}
    out = {"seeds": dep["n_seeds"]}
    for k, (t, op) in FIELD_TARGETS.items():
        m = dep[k][0]
        out[k] = {"deployed": round(m, 4), "target": t, "op": op,
                  "met": bool(m >= t if op == ">=" else m <= t)}
    return out


def field_reading_lines(fr):
    if not fr:
        return []
    names = {"within_5mm": ("within 5 mm", "%", 100, 2), "median_xy_mm": ("median xy", "mm", 1, 2),
             "p95_xy_mm": ("p95 xy", "mm", 1, 2)}
    parts = []
    for k, (label, unit, scale, nd) in names.items():
        r = fr[k]
        parts.append(f"{label} {scale * r['deployed']:.{nd}f} {unit} (target "
                     f"{'≥' if r['op'] == '>=' else '≤'} {scale * r['target']:g} {unit}, "
                     f"{'met' if r['met'] else 'missed'})")
    return [f"Deployed field network, mean over its {fr['seeds']} seeds on field val: "
            + "; ".join(parts) + "."]


def plot(rows, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from infra.files import save_figure_atomic
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, key, title in ((axes[0], "median_xy_mm", "median xy"), (axes[1], "p95_xy_mm", "p95 xy")):
        for r in rows:
            (m, s), (w, ws) = r[key], r["wall_min"]
            ax.errorbar(w, m, yerr=None if math.isnan(s) else s,
                        xerr=None if math.isnan(ws) else ws, fmt="o", capsize=3)
            ax.annotate(r["name"], (w, m), textcoords="offset points", xytext=(5, 4), fontsize=7)
        ax.set_xlabel("training wall time (min, this machine)")
        ax.set_ylabel(f"{title} error on hard val (mm)")
        ax.set_title(f"{title}: final epoch, mean ± sd over seeds")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure_atomic(fig, path)
    plt.close(fig)


# the targets for the deployed hard network (hard val, mean over its seeds)
TARGETS = {"median_xy_mm": 0.20, "p95_xy_mm": 0.45, "median_yaw_deg": 0.10, "p95_yaw_deg": 0.30}
# the targets for the network alone, trained on field (field val, mean over seeds)
FIELD_TARGETS = {"within_5mm": (0.995, ">="), "median_xy_mm": (0.50, "<="),
                 "p95_xy_mm": (1.20, "<=")}


def reading(rows):
    """The figures FINDINGS.md's reading quotes, computed here so they are tracked in
    out/ablation.json: deployed vs seed recipe, both against v3 on the same val split."""
    by = {r["name"]: r for r in rows}
    seed, dep = by.get(ROWS[0].name), by.get(DEPLOYED.name)
    if not (seed and dep):
        return {}
    v3 = json.loads((run_dir("cv_v3", "hard") / "metrics.json").read_text())
    out = {"deployed_seeds": dep["n_seeds"], "seed_recipe_seeds": seed["n_seeds"],
           "v3_hard": {k: v3[k] for k in KEYS}}
    for k in KEYS:
        s, d = seed[k][0], dep[k][0]
        out[k] = {"seed_recipe": round(s, 4), "deployed": round(d, 4),
                  "target": TARGETS[k], "met": bool(d <= TARGETS[k]),
                  "cut_pct": round(100 * (1 - d / s), 1),
                  "v3_factor_seed": round(s / v3[k], 1), "v3_factor_deployed": round(d / v3[k], 1)}
    return out


def reading_lines(rd):
    if not rd:
        return []
    names = {"median_xy_mm": ("median xy", "mm"), "p95_xy_mm": ("p95 xy", "mm"),
             "median_yaw_deg": ("median yaw", "°"), "p95_yaw_deg": ("p95 yaw", "°")}
    parts = []
    for k, (label, unit) in names.items():
        r = rd[k]
        parts.append(f"{label} {r['seed_recipe']:.2f} → {r['deployed']:.2f} {unit} "
                     f"({r['cut_pct']:.0f} % less; target ≤ {r['target']:.2f}, "
                     f"{'met' if r['met'] else 'missed'}; v3 is {r['v3_factor_seed']:.1f}× → "
                     f"{r['v3_factor_deployed']:.1f}× better)")
    return [f"Seed recipe ({rd['seed_recipe_seeds']} seeds) → deployed network "
            f"({rd['deployed_seeds']} seeds), means on hard val: " + "; ".join(parts) + "."]


def readme_block(rows, speed, field_rows=()):
    lines = [table(rows), "", *reading_lines(reading(rows)), "",
             "Seed recipe: the original design's training recipe, the first row. "
             "Hard val, final epoch of every run. Rows with several seeds: mean ± sd over seeds. "
             "Train wall and img/s: one torch thread per run, two runs sharing the two cores "
             "(and other work: read them as rough), except seed 0 of the seed recipe, trained "
             "earlier with the original training loop on both threads. Generated by "
             "`python analyses/ablation.py --readme` from the runs' metrics.json.", ""]
    if field_rows:
        lines += ["The field-trained network (field val, same conventions; within 5 mm counts "
                  "every image, so an answer about a distractor is a miss):", "",
                  field_table(field_rows), "", *field_reading_lines(field_reading(field_rows)),
                  ""]
    if speed:
        m16, m32 = speed.get("map16", {}), speed.get("map32", {})
        parts = [f"{k} {m16[k]['ratio_to_seed']:.2f}×" for k in m16 if k != "seed"]
        lines.append(f"Training throughput against the original training loop, measured "
                     f"interleaved in one run (`python analyses/bench_train.py`, {speed['env'].get('cpu', '?')}, "
                     f"{speed['env'].get('threads')} threads), 16 × 16 head: " + ", ".join(parts)
                     + "; 32 × 32 head: " + ", ".join(
                         f"{k} {m32[k]['ratio_to_seed']:.2f}×" for k in m32 if k != "seed") + ".")
    return "\n".join(lines)


def update_readme(block):
    from infra.doc_blocks import write_readme_block
    write_readme_block(block, MARK_BEGIN, MARK_END, DOC)


def build(missing_ok=False):
    """(hard rows, field rows, train_speed.json or None): everything the block is made of."""
    sp = OUT_DIR / "train_speed.json"
    speed = json.loads(sp.read_text()) if sp.exists() else None
    return collect(missing_ok), collect(missing_ok, FIELD_ROWS, FIELD_KEYS), speed


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--commands", action="store_true", help="print the training commands")
    ap.add_argument("--partial", action="store_true", help="skip runs not trained yet")
    ap.add_argument("--readme", action="store_true", help="also rewrite the block in FINDINGS.md")
    ap.add_argument("--out-dir", type=Path, default=OUT_DIR,
                    help="folder of ablation.{json,md,png} (default out/; tests use a temporary one)")
    a = ap.parse_args(argv)
    if a.commands:
        for r in ROWS + FIELD_ROWS:
            print("\n".join(r.commands()))
        return
    rows, field_rows, speed = build(a.partial)
    write_json_atomic(a.out_dir / "ablation.json", {"rows": rows, "reading": reading(rows),
                                                  "field_rows": field_rows,
                                                  "field_reading": field_reading(field_rows),
                                                  "train_speed": speed})
    tables = [table(rows)] + ([field_table(field_rows)] if field_rows else [])
    write_text_atomic(a.out_dir / "ablation.md", "\n\n".join(tables) + "\n")
    plot(rows, a.out_dir / "ablation.png")
    if a.readme:
        update_readme(readme_block(rows, speed, field_rows))
    print("\n\n".join(tables))


if __name__ == "__main__":
    run_main(main)
