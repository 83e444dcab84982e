"""The cross-renderer table: every headline method on hard, field and pbr val.

hard and field are drawn by MuJoCo's rasteriser, the renderer v3's forward model was written
for and the networks were trained on; pbr is the same scene path-traced by Mitsuba 3
(render_pbr.py: area light, sky, rough plastic, bevels, table noise, auto exposure, sRGB).
No headline method is trained or fitted on pbr: the networks are the hard- and field-trained
ones, v2's k is hard's (regimes.Regime.fit_regime); v3 and the networks know the camera's
response (sRGB, decoded before v3's colour model and the networks' first layer:
regimes.Regime.response), v3 also the edge radius and blur bound chosen on pbr train. The
last row is the one network trained on pbr (the in-domain reference). A row is a method as predict.py runs it
with --regime <column> (analyses.rows.RENDERER_ROWS, the robustness table's rows); a cell is its
pose_metrics over the column's whole val split (2 000 images).

Where a row's predictor reads no model of another run and its method has a tracked run on
the column (the classical methods, everywhere) the cell is scored from that run's
preds_val.npy; every other cell (the networks, and the hybrid, whose predictor loads the
field network's file: its field and pbr cells equal runs/hybrid_{field,pbr}) is predicted
here and its per-image answers are kept in out/renderers_preds.npz, so that check_claims
tier 3 can re-predict the first images of each (check()) and tier 1 can re-score the table
without data (test_renderers.py).

Reads  data/{hard,field,pbr}/val_*, runs/*/preds_val.npy, the rows' model files
Writes out/renderers.json, out/renderers_preds.npz; with --readme the block between
       <!-- renderers:begin --> and <!-- renderers:end --> of FINDINGS.md (section "A
       second renderer")

    python analyses/renderers.py --readme      # the networks, and the hybrid on all three
                                           # (its time: "renderers" in data/step_times.json, each run's)
"""
import argparse
import json
import time
from pathlib import Path

import numpy as np

import sys

if not __package__:   # run as a file (python analyses/x.py): import from the repo root, not analyses/
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common import OUT_DIR, ROOT, ResponseRefused, UserError, labels_to_pose, load_split, pose_metrics
from infra.files import write_json_atomic
from infra.processes import run_main

MARK_BEGIN, MARK_END = "<!-- renderers:begin -->", "<!-- renderers:end -->"
BATCH = 256
CHECK_N = 200             # check(): first images re-predicted on a column without a quick subset
SHOWN = (("within_5mm", "within 5 mm (%)"), ("median_xy_mm", "median xy (mm)"),
         ("p95_xy_mm", "p95 xy (mm)"), ("radial_bias_mm", "radial bias (mm)"))


def doc_path(root=ROOT):
    """The doc that holds the cross-renderer block: FINDINGS.md (with the other readings)."""
    return Path(root) / "FINDINGS.md"


def columns():
    import regimes
    return list(regimes.RENDERER_COLUMNS)


def rows(runs_dir=None):
    """(label, predictor name, model path or None) of analyses.rows.RENDERER_ROWS (shown_rows
    also names the row's regime; a column of this table picks its own response and camera)."""
    from analyses.rows import RENDERER_ROWS, shown_rows
    return [r[:3] for r in shown_rows(RENDERER_ROWS, runs_dir)]


def tracked_run(name, path, column, runs_dir=None):
    """The tracked run whose preds_val.npy is this cell (a rerun method's registered run on
    the column, with the predictor's default model), or None when the cell is predicted."""
    import methods
    p = methods.predictor(name)
    m = methods.METHODS[p.method]
    if path is not None or not m.rerun or column not in m.run_regimes():
        return None
    return m.run_dir(column, runs_dir=runs_dir)


def predict_all(predict, images):
    return np.concatenate([predict(np.asarray(images[i:i + BATCH]))
                           for i in range(0, len(images), BATCH)])


def load_row(name, path, column, threads=1):
    import methods
    return methods.predictor(name).load(path if path is not None else
                                        methods.model_path(name, column), threads, column)


def key(i, column):
    return f"row{i}_{column}"


def measure(threads=1, data_dir=None, runs_dir=None, cols=None, progress=True):
    """(columns, {label: {method, model, cells: {column: metrics + source}}}, {npz key: preds})."""
    cols = cols or columns()
    data = {c: load_split(c, "val", data_dir)[:2] for c in cols}
    table, preds = {}, {}
    for i, (label, name, path) in enumerate(rows(runs_dir)):
        cells, t0 = {}, time.perf_counter()
        for c in cols:
            images, labels = data[c]
            run = tracked_run(name, path, c, runs_dir)
            if run is not None:
                pred = np.load(run / "preds_val.npy")
                src = f"runs/{run.name}/preds_val.npy"
            else:
                try:
                    predict = load_row(name, path, c, threads)
                except ResponseRefused as e:   # a network that decodes, shown an unknown response
                    cells[c] = {"refused": str(e)}
                    continue
                pred = predict_all(predict, images)
                preds[key(i, c)] = pred
                src = f"out/renderers_preds.npz:{key(i, c)}"
            if len(pred) != len(labels):
                raise UserError(f"{src}: {len(pred)} rows for {len(labels)} {c} val images "
                                f"(render the full set: python gen_dataset.py --regime {c})")
            cells[c] = {**pose_metrics(pred, labels_to_pose(labels)), "source": src}
        table[label] = {"method": name, "model": None if path is None else
                        str(Path(path).relative_to(ROOT)), "cells": cells,
                        "seconds": round(time.perf_counter() - t0, 1)}
        if progress:
            print(f"{label}: " + ", ".join("refused" if "refused" in m else
                                           f"{c} {m['median_xy_mm']:.3f} mm / "
                                           f"{100 * m['within_5mm']:.1f} %"
                                           for c, m in cells.items()), flush=True)
    for c in cols:
        preds[f"truth_{c}"] = labels_to_pose(data[c][1])
    return cols, table, preds


def fmt(k, v):
    if not np.isfinite(v):
        return "—"
    if k == "within_5mm":
        return f"{100 * v:.1f}"
    return f"{v:+.3f}" if k == "radial_bias_mm" else f"{v:.3f}"


def markdown(cols, table):
    """One row per method and column (renderer), the method named on its first row."""
    lines = ["| Method | val | " + " | ".join(t for _, t in SHOWN) + " |",
             "|---|---|" + "---:|" * len(SHOWN)]
    for label, row in table.items():
        for j, c in enumerate(cols):
            cell = row["cells"][c]
            lines.append(f"| {label if j == 0 else ''} | {c} | "
                         + " | ".join("refused" if "refused" in cell else fmt(k, cell[k])
                                      for k, _ in SHOWN) + " |")
    return "\n".join(lines)


def readme_block(cols, table, n):
    return "\n".join([markdown(cols, table), "",
                      f"Over the whole val split of each column ({', '.join(f'{c} {n[c]}' for c in cols)} "
                      "images); within 5 mm counts every image, the other figures the detected "
                      "ones (radial bias: positive = outward). No row but the pbr-trained reference "
                      "and the many-looks nets (fine-tuned on hard, field "
                      "and wild train) is trained or fitted on a path-traced image; v3's pbr "
                      "settings were chosen on pbr train. Refused: a network that decodes a known "
                      "curve, shown wild's unknown one (`estimate`). Generated by `python analyses/renderers.py --readme` from `out/renderers.json`."])


def check(threads=1, data_dir=None, out_dir=OUT_DIR, n=None):
    """Tier 3: re-predict every cell kept in out/renderers_preds.npz (the networks' answers)
    on the images the data root holds -- a quick regime's sampled subset (pbr: the quick
    start's per-commit sample, checked by sample_check), else the first n (default CHECK_N)
    -- and compare per image with the kept rows. Returns failure lines."""
    import regimes
    from infra import sample_check
    from common import quick_regimes
    rep = json.loads((Path(out_dir) / "renderers.json").read_text())
    kept = np.load(Path(out_dir) / "renderers_preds.npz")
    bad, samples = [], {}
    for i, (label, name, path) in enumerate(rows()):
        for c in rep["columns"]:
            k = key(i, c)
            if k not in kept:
                continue
            want = kept[k]
            if c not in samples:
                images, labels, meta = load_split(c, "val", data_dir)
                if c in quick_regimes():     # a sample, or a full set: hashed either way
                    if not meta.get("quick"):    # a full set: its first quick_val images
                        m = min(n or regimes.get(c).quick_val or CHECK_N, len(images))
                        images, labels = images[:m], labels[:m]
                    smp = sample_check.sample_of(c, images, meta, len(want), out_dir)
                    print(f"  {'FAIL' if smp.failures else 'ok  '} renderers: {smp.line}")
                    bad += list(smp.failures)
                else:
                    smp = sample_check.full_set(c, min(n or CHECK_N, len(images)))
                samples[c] = (np.asarray(images[:smp.n]), labels_to_pose(np.asarray(labels[:smp.n])), smp)
            images, true, smp = samples[c]
            fresh = predict_all(load_row(name, path, c, threads), images)
            lines = sample_check.compare_preds(f"renderers.json {label} on {c}", want, fresh, smp,
                                               network=True, true=true)
            print(f"  {'FAIL' if lines else 'ok  '} renderers {label[:40]:40s} {c:5s} {smp.n} images"
                  f"{' (' + str(int(smp.same.sum())) + ' byte-identical)' if not smp.same.all() else ''}")
            bad += lines
    return bad


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--readme", action="store_true", help="also rewrite the doc block")
    ap.add_argument("--from-json", action="store_true",
                    help="only rewrite the doc block from out/renderers.json")
    ap.add_argument("--data", type=Path, default=None, help="data root (default data/)")
    ap.add_argument("--out-dir", type=Path, default=OUT_DIR)
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    path = a.out_dir / "renderers.json"
    if a.from_json:
        rep = json.loads(path.read_text())
    else:
        from infra.files import save_npz_atomic
        from infra.machine import environment_info
        cols, table, preds = measure(a.threads, a.data, progress=not a.no_progress)
        rep = {"columns": cols, "rows": table,
               "n": {c: next(r["cells"][c]["n"] for r in table.values() if "n" in r["cells"][c])
                     for c in cols},
               "env": environment_info(a.threads)}
        save_npz_atomic(a.out_dir / "renderers_preds.npz", preds)
        write_json_atomic(path, rep)
    if a.readme:
        from infra.doc_blocks import write_readme_block
        write_readme_block(readme_block(rep["columns"], rep["rows"], rep["n"]), MARK_BEGIN,
                           MARK_END, doc_path())
    print(markdown(rep["columns"], rep["rows"]))
    print(f"wrote {path}")


if __name__ == "__main__":
    run_main(main)
