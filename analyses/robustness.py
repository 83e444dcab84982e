"""The robustness table, ImageNet-C style: every method on hard val with one effect at a time.

Hendrycks & Dietterich, "Benchmarking Neural Network Robustness to Common Corruptions and
Perturbations" (ICLR 2019) score a model on each corruption at each severity separately, so
a failure can be blamed on one cause. Here a column is hard val re-made with exactly one
effect of the field regime at a fixed severity (regimes.VARIANTS: same poses, same cube and
table colours, same light as hard val), plus hard val itself and field val (every effect at
once, drawn from field's ranges). A row is a method as predict.py runs it. A cell holds the
full pose_metrics; the table shows median xy (mm) / within 5 mm (%), where "within 5 mm"
counts every image, so an answer about a distractor is a miss, not a good detection.

Reads  data/<column>/val_* (python gen_dataset.py --variant all; --regime field),
       the tracked model files of each row (methods.PREDICTORS)
Writes out/robustness.json, out/robustness.md, out/robustness.png; with --readme the
       block of FINDINGS.md between <!-- robustness:begin --> and <!-- robustness:end -->

    python analyses/robustness.py --readme         # 200 images x 17 columns x rows (its time:
                                          # "robustness" in data/step_times.json, each run's; each row's
                                          # seconds in out/robustness.json)
"""
import argparse
import json
import time
from pathlib import Path

import numpy as np

import sys

if not __package__:   # run as a file (python analyses/x.py): import from the repo root, not analyses/
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common import OUT_DIR, ROOT, UserError, labels_to_pose, load_split, pose_metrics
from infra.files import write_json_atomic, write_text_atomic
from infra.processes import run_main

DOC = ROOT / "FINDINGS.md"      # the doc that holds the block (--readme)
MARK_BEGIN, MARK_END = "<!-- robustness:begin -->", "<!-- robustness:end -->"
BATCH = 256
N_PER_COLUMN = 200        # first N val images of every column: the v3 fits cost ~30-150 ms/img here


def rows():
    """(row label, predict.py method, model path or None, regime): the methods the table
    compares, as analyses.rows.ROBUSTNESS_ROWS lists them (the networks: the seed recipe, the
    deployed hard network and the deployed field network, which the hybrid starts from)."""
    from analyses.rows import ROBUSTNESS_ROWS, shown_rows
    return shown_rows(ROBUSTNESS_ROWS)


def columns():
    import regimes
    return list(regimes.ROBUSTNESS_COLUMNS)


def score(predict, images, labels):
    preds = [predict(np.asarray(images[i:i + BATCH])) for i in range(0, len(images), BATCH)]
    return pose_metrics(np.concatenate(preds), labels_to_pose(labels))


def measure(threads=1, progress=True, n=N_PER_COLUMN, data_dir=None, cols=None):
    import methods
    from tqdm import tqdm
    cols = cols or columns()
    data = {c: tuple(a[:n] for a in load_split(c, "val", data_dir)[:2])  # memory-mapped
            for c in cols}
    table = {}
    for label, name, path, regime in rows():
        p = methods.predictor(name)
        predict = p.load(path if path is not None else methods.model_path(name), threads,
                         regime)
        cells, t0 = {}, time.perf_counter()
        for c in tqdm(cols, desc=label[:30], disable=not progress, leave=False):
            cells[c] = score(predict, *data[c])
        table[label] = {"method": name, "model": None if path is None else
                        str(path.relative_to(ROOT)), "cells": cells,
                        "seconds": round(time.perf_counter() - t0, 1)}
        print(f"{label}: " + ", ".join(f"{c} {m['median_xy_mm']:.2f}/{100 * m['within_5mm']:.1f}"
                                       for c, m in cells.items()), flush=True)
    return cols, table


def cell_text(m):
    med = "—" if not np.isfinite(m["median_xy_mm"]) else f"{m['median_xy_mm']:.2f}"
    return f"{med} / {100 * m['within_5mm']:.1f}"


def markdown(cols, table):
    lines = ["| Method | " + " | ".join(cols) + " |", "|---|" + "---:|" * len(cols)]
    for label, row in table.items():
        lines.append(f"| {label} | " + " | ".join(cell_text(row["cells"][c]) for c in cols) + " |")
    return "\n".join(lines)


def heatmap(cols, table, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from infra.files import save_figure_atomic
    labels = list(table)
    within = np.array([[100 * table[r]["cells"][c]["within_5mm"] for c in cols] for r in labels])
    fig, ax = plt.subplots(figsize=(1.0 * len(cols) + 3, 0.6 * len(labels) + 2))
    im = ax.imshow(within, cmap="RdYlGn", vmin=0, vmax=100, aspect="auto")
    for i, r in enumerate(labels):
        for j, c in enumerate(cols):
            m = table[r]["cells"][c]
            med = m["median_xy_mm"]
            ax.text(j, i, f"{med:.2f}\n{within[i, j]:.1f}%" if np.isfinite(med) else "—",
                    ha="center", va="center", fontsize=6.5)
    ax.set_xticks(range(len(cols)), cols, rotation=60, ha="right", fontsize=8)
    ax.set_yticks(range(len(labels)), labels, fontsize=8)
    ax.set_title("colour: within 5 mm of the truth (% of all images); text: median xy (mm)",
                 fontsize=9)
    fig.colorbar(im, ax=ax, fraction=0.02)
    fig.tight_layout()
    save_figure_atomic(fig, path)
    plt.close(fig)


def update_readme(block):
    from infra.doc_blocks import write_readme_block
    write_readme_block(block, MARK_BEGIN, MARK_END, DOC)


def readme_block(cols, table, n):
    return "\n".join([markdown(cols, table), "",
                      "Cells: median xy error (mm, detected images) / within 5 mm (% of all "
                      f"images), over the first {n} val images of each column (the same {n} "
                      "poses in every hard-based column). Generated by `python analyses/robustness.py --readme` from "
                      "`out/robustness.json`."])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--n", type=int, default=N_PER_COLUMN, help="val images per column")
    ap.add_argument("--readme", action="store_true", help="also rewrite the block in FINDINGS.md")
    ap.add_argument("--from-json", action="store_true",
                    help="re-draw table and figure from out/robustness.json without scoring")
    ap.add_argument("--no-progress", action="store_true")
    # for smoke tests: a small data root, a few columns, and an output folder outside out/
    ap.add_argument("--data", type=Path, default=None, help="data root (default data/)")
    ap.add_argument("--columns", nargs="+", default=None, help="a subset of the columns")
    ap.add_argument("--out-dir", type=Path, default=OUT_DIR,
                    help="folder of robustness.{json,md,png} (default out/)")
    a = ap.parse_args(argv)
    out_dir = a.out_dir
    path = out_dir / "robustness.json"
    if a.n < 1:
        raise UserError(f"--n must be at least 1, got {a.n}")
    unknown = sorted(set(a.columns or ()) - set(columns()))
    if unknown:
        raise UserError(f"unknown column(s) {', '.join(unknown)} (choose from "
                        f"{', '.join(columns())})")
    if a.from_json:
        if not path.exists():
            raise UserError(f"{path} not found: run `python analyses/robustness.py` first")
        rep = json.loads(path.read_text())
        cols, table, n = rep["columns"], rep["rows"], rep["n_per_column"]
    else:
        from infra.machine import environment_info
        cols, table, n = *measure(a.threads, not a.no_progress, a.n, a.data, a.columns), a.n
        write_json_atomic(path, {"columns": cols, "rows": table, "n_per_column": a.n,
                                 "env": environment_info(a.threads)})
    write_text_atomic(out_dir / "robustness.md", markdown(cols, table) + "\n")
    heatmap(cols, table, out_dir / "robustness.png")
    if a.readme:
        update_readme(readme_block(cols, table, n))
    print(f"wrote {path}, {out_dir / 'robustness.md'}, {out_dir / 'robustness.png'}")


if __name__ == "__main__":
    run_main(main)
