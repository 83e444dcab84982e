"""Step 6: the report -- one results table and two figures, generated from the run dirs.

Nothing here measures anything: every number comes from a run dir written by an earlier
step, so the table cannot drift from the runs it describes.

  * the results table: one row per run, in a fixed reading order (classical baselines from
    the weakest prior up, then the networks, then each exported network again through ONNX
    Runtime at 1 thread and at all cores), plus a footnote naming the machine and defining
    latency. `results_table(runs_dir)` returns exactly the block that `--readme` places
    between the `<!-- results:begin -->` and `<!-- results:end -->` markers of README.md;
    test_report.py checks that the README copy still equals the one generated from runs/.
  * error CDFs on hard val: xy error (mm) and folded yaw error (deg), one curve per method.
    An undetected image counts as infinite error, so a curve stops at its detection rate.
  * the worst cases on hard val: per method the 8 val images with the largest xy error
    (undetected images first), true pose in green, predicted pose in magenta.

Reads  runs/*/metrics.json, runs/*/preds_val.npy, runs/*/onnx_report.json (when exported),
       data/hard/val_*.npy (figures only)
Writes out/results.md, out/error_cdf.png, out/worst_cases.png,
       README.md between the results markers (only with --readme)
Every file is written to a temporary name and renamed.

    python report.py              # ~3 s
    python report.py --readme     # also refresh the table in README.md
"""
import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from common import (DATA_DIR, IMG, OUT_DIR, ROOT, RUNS_DIR, YAW_PERIOD, UserError,
                    fold_yaw, labels_to_pose, load_split, pose_errors, pose_metrics, px_per_m,
                    run_main, save_figure_atomic, world_to_pixel, write_text_atomic)

README = ROOT / "README.md"
BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"
FIG_REGIME = "hard"
N_WORST = 8

# Table order: (method, regime, label). Known runs appear in this order; any other run is
# appended after them under its method name, so a new experiment is never silently dropped.
ROWS = [
    ("cv_red", "hard", "OpenCV fixed red hue"),
    ("cv_red", "easy", "OpenCV fixed red hue"),
    ("cv_sat", "easy", "OpenCV saturation"),
    ("cv_sat", "hard", "OpenCV saturation"),
    ("cv_v2", "easy", "v2 · OpenCV + 1 calibrated scalar"),
    ("cv_v2", "hard", "v2 · OpenCV + 1 calibrated scalar"),
    ("cv_v3", "easy", "v3 · OpenCV + exact silhouette model, 0 learned params"),
    ("cv_v3", "hard", "v3 · OpenCV + exact silhouette model, 0 learned params"),
    ("cnn_flat", "hard", "CNN flatten head"),
    ("cnn_softargmax", "easy", "CNN soft-argmax head"),
    ("cnn_softargmax", "hard", "CNN soft-argmax head"),
]
SHORT = {"cv_red": "OpenCV red hue", "cv_sat": "OpenCV saturation", "cv_v2": "v2 (+1 scalar)",
         "cv_v3": "v3 (silhouette model)", "cnn_flat": "CNN flatten",
         "cnn_softargmax": "CNN soft-argmax"}
HEADER = ["Method", "Params", "Regime", "Detect", "Median xy (mm)", "p95 xy (mm)",
          "Median yaw (°)", "p95 yaw (°)", "Radial bias (mm)", "Latency (ms)"]
METRIC_KEYS = ("n", "n_detected", "detect_rate", "median_xy_mm", "p95_xy_mm",
               "median_yaw_deg", "p95_yaw_deg", "radial_bias_mm")


# --- loading ---------------------------------------------------------------------------------
def load_runs(runs_dir):
    """Every run dir holding a metrics.json -> list of dicts (name, dir, metrics, onnx),
    in table order: the ROWS order first, then unknown (method, regime) pairs by name."""
    runs_dir = Path(runs_dir)
    paths = sorted(runs_dir.glob("*/metrics.json"))
    if not paths:
        raise UserError(f"no runs under {runs_dir}/ (no */metrics.json): run a baseline first, "
                        f"e.g. `python baseline_cv.py --regime hard --method sat`")
    runs = []
    for p in paths:
        try:
            m = json.loads(p.read_text())
            onnx_p = p.parent / "onnx_report.json"
            onnx = json.loads(onnx_p.read_text()) if onnx_p.exists() else None
        except (OSError, ValueError) as e:
            raise UserError(f"cannot read {p.parent}/ ({e}): rerun the step that wrote it")
        if onnx is not None and not ({"onnx_metrics", "latency"} <= set(onnx)
                                     and "cores" in onnx["latency"]):
            raise UserError(f"{onnx_p} is incomplete: rerun `python export_onnx.py "
                            f"--regime {m.get('regime')} --head {m.get('head')}`")
        missing = [k for k in ("method", "regime", *METRIC_KEYS) if k not in m]
        if missing:
            raise UserError(f"{p} lacks {', '.join(missing)}: rerun the step that wrote it")
        runs.append({"name": p.parent.name, "dir": p.parent, "m": m, "onnx": onnx})
    order = {(meth, reg): i for i, (meth, reg, _) in enumerate(ROWS)}
    runs.sort(key=lambda r: (order.get((r["m"]["method"], r["m"]["regime"]), len(ROWS)),
                             r["m"]["method"], r["m"]["regime"], r["name"]))
    return runs


def run_label(run, runs):
    """Method cell: the fixed label; the run dir name is added when two runs share a
    (method, regime) or the method is not one the table knows."""
    m = run["m"]
    labels = {(meth, reg): lab for meth, reg, lab in ROWS}
    key = (m["method"], m["regime"])
    label = labels.get(key, m["method"])
    dupes = sum((r["m"]["method"], r["m"]["regime"]) == key for r in runs)
    if key not in labels or dupes > 1:
        label += f" (`{run['name']}`)"
    return label


# --- formatting ------------------------------------------------------------------------------
def _bad(v):
    return v is None or (isinstance(v, float) and not math.isfinite(v))


def fmt_num(v):
    """Two decimals; three below 0.1, where two would hide v3's errors (0.03 vs 0.12 mm)."""
    if _bad(v):
        return "–"
    return f"{v:.3f}" if abs(v) < 0.1 else f"{v:.2f}"


def fmt_signed(v):
    return "–" if _bad(v) else f"{v:+.2f}"


def fmt_params(v):
    return "–" if v is None else f"{int(v):,}".replace(",", " ")


def fmt_detect(m):
    return f"{100.0 * m['n_detected'] / m['n']:.1f} %" if m["n"] else "–"


def fmt_latency(v):
    if _bad(v):
        return "–"
    return f"{v:.3f}" if v < 0.1 else f"{v:.2f}"


def _row(label, params, regime, m, latency):
    return [label, fmt_params(params), regime, fmt_detect(m), fmt_num(m["median_xy_mm"]),
            fmt_num(m["p95_xy_mm"]), fmt_num(m["median_yaw_deg"]), fmt_num(m["p95_yaw_deg"]),
            fmt_signed(m["radial_bias_mm"]), fmt_latency(latency)]


def is_cnn(m):
    return str(m["method"]).startswith("cnn_")


def table_rows(runs):
    """The table body as lists of cells (PyTorch / classical rows, then the ONNX rows)."""
    rows, onnx_rows = [], []
    for r in runs:
        m, label = r["m"], run_label(r, runs)
        if not is_cnn(m):
            rows.append(_row(label, m.get("params"), m["regime"], m, m.get("latency_ms")))
            continue
        lat = (r["onnx"] or {}).get("latency", {})
        cores = lat.get("cores")
        rows.append(_row(label, m.get("params"), m["regime"], m,
                         lat.get(f"torch_{cores}t_ms") if cores else None))
        if r["onnx"] is None:
            continue
        om = r["onnx"]["onnx_metrics"]
        for t in sorted({1, cores}):
            what = f"same weights, ONNX Runtime, {t} thread{'s' if t > 1 else ''}"
            onnx_rows.append(_row(f"{label} · {what}", m.get("params"), m["regime"], om,
                                  lat.get(f"onnx_{t}t_ms")))
    return rows + onnx_rows


def _machines(runs):
    seen = []
    for r in runs:
        env = r["m"].get("env", {})
        s = f"{env.get('cpu', 'unknown CPU')} ({env.get('machine', 'unknown machine')})"
        if s not in seen:
            seen.append(s)
    return seen


def footnote(runs):
    machines = _machines(runs)
    ns = sorted({(r["m"]["regime"], r["m"]["n"]) for r in runs})
    n_txt = ", ".join(f"{n} {reg}" for reg, n in ns)
    cnn = [r for r in runs if is_cnn(r["m"])]
    lines = [
        f"Val split ({n_txt} images). Accuracy columns are over "
        f"detected images only, so read them beside Detect. Yaw errors are folded (the cube "
        f"repeats every 90°). Radial bias = mean of (predicted − true) distance from the "
        f"optical axis; positive = outward.",
        f"Machine: {'; '.join(machines)}.",
        "Latency: classical rows = median per-image time on 1 thread (HSV mask to pose, "
        "image already in memory)",
    ]
    if cnn:
        reps = sorted({r["onnx"]["latency"].get("repeats") for r in cnn if r["onnx"]}
                      - {None})
        rep_txt = f" over {'/'.join(map(str, reps))} timed calls after warm-up" if reps else ""
        cores = "/".join(sorted({str(r["onnx"]["latency"]["cores"]) for r in cnn if r["onnx"]}))
        lines[-1] += (f"; CNN rows = batch-1 median{rep_txt}: PyTorch eager at all "
                      f"{cores or '(all)'} cores, "
                      f"ONNX Runtime rows at the stated thread count.")
        if any(r["onnx"] is None for r in cnn):
            lines.append("A CNN row without latency (–) has not been exported yet: run "
                         "`python export_onnx.py --regime R --head H`.")
    else:
        lines[-1] += "."
    return "\n".join(lines)


def results_table(runs_dir):
    """The markdown results block (table + footnote) for every run under runs_dir."""
    return table_block(load_runs(runs_dir))


def table_block(runs):
    """The markdown results block for runs already loaded by load_runs."""
    rows = table_rows(runs)
    right = [False, True, False] + [True] * (len(HEADER) - 3)
    out = ["| " + " | ".join(HEADER) + " |",
           "|" + "|".join("---:" if r else "---" for r in right) + "|"]
    out += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(out) + "\n\n" + footnote(runs) + "\n"


# --- README ----------------------------------------------------------------------------------
def replace_block(text, block, where="README.md"):
    """Replace what lies between the results markers; everything else is kept byte for byte."""
    if text.count(BEGIN) != 1 or text.count(END) != 1 or text.index(BEGIN) > text.index(END):
        raise UserError(f"{where} needs exactly one `{BEGIN}` followed by one `{END}` line "
                        f"(found {text.count(BEGIN)} / {text.count(END)}): add them where the "
                        f"results table belongs")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return head + BEGIN + "\n" + block.strip("\n") + "\n" + END + tail


def readme_block(text):
    """The text between the markers (stripped of the surrounding newlines), or None."""
    if BEGIN not in text or END not in text or text.index(BEGIN) > text.index(END):
        return None
    return text.split(BEGIN, 1)[1].split(END, 1)[0].strip("\n")


def update_readme(path, block):
    path = Path(path)
    if not path.exists():
        raise UserError(f"{path} not found: create it with a `{BEGIN}` / `{END}` marker pair "
                        f"where the results table belongs")
    text = path.read_text()
    new = replace_block(text, block, path.name)
    if new != text:
        write_text_atomic(path, new)
    return new != text


# --- per-image errors for the figures --------------------------------------------------------
def figure_runs(runs, data_dir, regime=FIG_REGIME):
    """Runs of `regime` whose preds_val.npy matches the val labels -> (runs, images, true).
    A run whose predictions do not reproduce its own metrics.json is skipped with a warning:
    it was scored on other data and its per-image errors would be meaningless here."""
    images, labels, meta = load_split(regime, "val", data_dir)
    true = labels_to_pose(labels)
    keep = []
    for r in runs:
        m = r["m"]
        if m["regime"] != regime:
            continue
        p = r["dir"] / "preds_val.npy"
        why = None
        if not p.exists():
            why = "no preds_val.npy"
        else:
            try:
                pred = np.load(p)
            except (OSError, ValueError) as e:
                raise UserError(f"cannot read {p} ({e}): rerun the step that wrote it")
            if pred.shape != true.shape:
                why = f"preds_val.npy is {pred.shape}, val labels are {true.shape}"
            else:
                chk = pose_metrics(pred, true)
                off = [k for k in METRIC_KEYS if not _close(chk[k], m[k])]
                if off:
                    why = f"preds_val.npy does not reproduce metrics.json ({', '.join(off)})"
        if why:
            print(f"warning: {r['name']} left out of the figures: {why}", file=sys.stderr)
            continue
        xy, yaw = pose_errors(pred, true)
        keep.append({**r, "pred": pred, "xy": xy, "yaw": yaw})
    if not keep:
        raise UserError(f"no {regime} run with usable preds_val.npy under the runs dir: run "
                        f"`python baseline_cv.py --regime {regime} --method sat`")
    return keep, images, true


def _close(a, b):
    if _bad(a) and _bad(b):
        return True
    return not (_bad(a) or _bad(b)) and abs(a - b) <= 1e-6 * max(1.0, abs(b))


def short_name(r, runs):
    m = r["m"]
    s = SHORT.get(m["method"], m["method"])
    if sum(x["m"]["method"] == m["method"] for x in runs) > 1:
        s += f" ({r['name']})"
    return s


def cdf_quantile(err, q):
    """q-quantile of the errors with undetected (NaN) rows as +inf; inf if never reached."""
    e = np.sort(np.where(np.isnan(err), np.inf, err))
    k = int(math.ceil(q * len(e))) - 1
    return float(e[max(k, 0)])


# --- figures ---------------------------------------------------------------------------------
def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_cdf(fruns, path):
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(15, 7.2), layout="constrained")
    colors = plt.get_cmap("tab10").colors
    styles = ["-", "--", "-.", ":"]
    # the axes start where the best method's fastest 2 % end, so v3's curve is not cut off
    panels = [("xy", "xy error (mm)", "mm"), ("yaw", "folded yaw error (°)", "°")]
    n = len(fruns[0]["xy"])
    for ax, (key, xlabel, unit) in zip(axes, panels):
        best = min(np.nanpercentile(r[key], 2) if np.isfinite(r[key]).any() else np.inf
                   for r in fruns)
        lo = 10 ** math.floor(math.log10(best)) if math.isfinite(best) and best > 0 else 0.01
        hi = lo * 10
        for i, r in enumerate(fruns):
            err = r[key]
            det = np.sort(err[~np.isnan(err)])
            y = np.arange(1, len(det) + 1) / len(err)
            x = np.maximum(det, lo / 2)                   # below the axis: enters at the edge
            if len(x):
                hi = max(hi, float(x.max()))
            p50, p95 = cdf_quantile(err, 0.5), cdf_quantile(err, 0.95)
            c = colors[i % len(colors)]
            name = short_name(r, fruns)
            twin = [short_name(o, fruns) for o in fruns[:i]
                    if np.array_equal(o[key], err, equal_nan=True)]
            q = "   ".join(f"p{int(100 * qq)} {'∞' if math.isinf(v) else f'{v:.2f}'}"
                           for qq, v in ((0.5, p50), (0.95, p95)))
            label = f"{name}:  {q} {unit}"
            if len(det) < len(err):
                label += f"  (detects {100 * len(det) / len(err):.1f} %)"
            if twin:
                label += f"  [identical to {twin[0]}]"
            ax.step(np.r_[lo / 2, x], np.r_[0.0, y], where="post", color=c,
                    ls=styles[i % len(styles)], lw=3.2 - 0.35 * (i % 4), label=label)
            for qq, v in ((0.5, p50), (0.95, p95)):
                if math.isfinite(v):
                    ax.plot([max(v, lo)], [qq], "o", color=c, ms=8, mec="k", mew=0.9,
                            zorder=5)
            if 0 < len(det) < len(err):
                ax.annotate(f"plateau {100 * y[-1]:.1f} %", (x[-1], y[-1]), fontsize=10,
                            color=c, xytext=(-6, 6), textcoords="offset points", ha="right")
        for qq in (0.5, 0.95):
            ax.axhline(qq, color="0.35", lw=0.9, ls=(0, (4, 3)), zorder=0)
            ax.text(1.008, qq, f"p{int(100 * qq)}", transform=ax.get_yaxis_transform(),
                    va="center", fontsize=11, color="0.25")
        ax.set_xscale("log")
        ax.set_xlim(lo, hi * 1.6)
        ax.set_ylim(0, 1.01)
        ax.set_xlabel(xlabel + ", log scale", fontsize=12)
        ax.set_ylabel("fraction of all val images with error ≤ x", fontsize=12)
        ax.grid(True, which="major", alpha=0.35)
        ax.grid(True, which="minor", alpha=0.12)
        ax.tick_params(labelsize=11)
        ax.legend(fontsize=10, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=1,
                  frameon=False, handlelength=3.2)
    fig.suptitle(f"Error CDF on {FIG_REGIME} val ({n} images). Undetected images count as "
                 f"infinite error, so a method's curve levels off at its detection rate.\n"
                 f"Dots and legend figures: p50 / p95 over ALL images (the table's accuracy "
                 f"figures are over detected images only).", fontsize=12.5)
    save_figure_atomic(fig, path, dpi=110)
    plt.close(fig)


def worst_indices(r, k=N_WORST):
    """Indices of the k worst images: undetected ones first (at most half the row when the
    method also detected some), then the largest xy errors. Returns (indices, n_undetected)."""
    xy = r["xy"]
    und = np.flatnonzero(np.isnan(xy))
    det = np.flatnonzero(~np.isnan(xy))
    det = det[np.argsort(-xy[det], kind="stable")]
    n_und = min(len(und), k if len(det) == 0 else k // 2)
    return np.r_[und[:n_und], det[:k - n_und]].astype(int), len(und)


def _draw_pose(ax, xy, yaw, color, marker, size):
    u, v = world_to_pixel(xy[0], xy[1], size)
    tick = 1.7 * 0.03 * px_per_m(size)                  # ~1.7 cube half-edges
    du, dv = math.cos(yaw) * tick, -math.sin(yaw) * tick  # world (cos, sin) -> image (+u, -v)
    ax.plot([u, u + du], [v, v + dv], "-", color=color, lw=2.2, solid_capstyle="round")
    ax.plot([u], [v], marker, color=color, ms=9, mew=2.2, mfc="none")


def drawn_yaws(true_yaw, pred_yaw):
    """Yaw is only known mod 90 deg: draw the truth at its folded value and the prediction at
    the representative nearest to it, so a 0.1 deg error shows as two overlapping ticks."""
    t = float(fold_yaw(true_yaw))
    d = (pred_yaw - true_yaw + YAW_PERIOD / 2) % YAW_PERIOD - YAW_PERIOD / 2
    return t, t + d


def plot_worst(fruns, images, true, path):
    plt = _plt()
    rows = len(fruns)
    tile = 2.35                                          # inches per 128 px tile
    fig, axes = plt.subplots(rows, N_WORST, figsize=(N_WORST * tile + 1.6, rows * (tile + 0.55) + 0.6),
                             squeeze=False, layout="constrained")
    for ri, r in enumerate(fruns):
        idx, n_und = worst_indices(r)
        for ci in range(N_WORST):
            ax = axes[ri, ci]
            ax.set_xticks([])
            ax.set_yticks([])
            if ci >= len(idx):
                ax.axis("off")
                continue
            i = idx[ci]
            img = np.asarray(images[i])
            ax.imshow(img, interpolation="nearest")
            p = r["pred"][i]
            ty, py = drawn_yaws(true[i, 2], p[2])
            _draw_pose(ax, true[i], ty, "#00e000", "o", img.shape[0])
            if np.isnan(p).any():
                cap = f"#{i}  NOT DETECTED"
                for s in ax.spines.values():
                    s.set_edgecolor("red")
                    s.set_linewidth(2.5)
            else:
                _draw_pose(ax, p, py, "magenta", "x", img.shape[0])
                cap = f"#{i}  xy {r['xy'][i]:.2f} mm\nyaw {r['yaw'][i]:.2f}°"
            ax.set_title(cap, fontsize=9.5, pad=3)
            ax.set_xlim(-0.5, img.shape[1] - 0.5)
            ax.set_ylim(img.shape[0] - 0.5, -0.5)
        name = short_name(r, fruns)
        if n_und:
            name += f"\n{n_und}/{len(r['xy'])} not\ndetected"
        axes[ri, 0].set_ylabel(name, fontsize=11, rotation=0, ha="right", va="center",
                               labelpad=10)
    mm_px = 1000.0 / px_per_m()
    fig.suptitle(f"Worst {N_WORST} {FIG_REGIME} val images per method by xy error (undetected "
                 f"first).\nGreen o = true pose, magenta x = predicted; tick = yaw direction "
                 f"(mod 90°). 1 px ≈ {mm_px:.1f} mm.", fontsize=12)
    save_figure_atomic(fig, path, dpi=int(round(2.2 * IMG / tile)))
    plt.close(fig)


def _show(path):
    """A path relative to the repo when it lies inside it (stable across checkouts)."""
    try:
        return str(Path(path).resolve().relative_to(ROOT))
    except ValueError:
        return str(path)


# --- main ------------------------------------------------------------------------------------
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=Path, default=RUNS_DIR, help="runs root (default runs/)")
    ap.add_argument("--data", type=Path, default=DATA_DIR, help="data root (default data/)")
    ap.add_argument("--out", type=Path, default=OUT_DIR, help="output dir (default out/)")
    ap.add_argument("--readme", action="store_true",
                    help="also replace the table between the results markers in README.md")
    args = ap.parse_args(argv)

    runs = load_runs(args.runs)
    block = table_block(runs)
    md = (f"# Results\n\nGenerated by `python report.py` from `{_show(args.runs)}/*/metrics.json` "
          f"(+ `onnx_report.json`); do not edit by hand.\n\n{block}\n"
          f"![error CDF](error_cdf.png)\n\n![worst cases](worst_cases.png)\n")
    write_text_atomic(args.out / "results.md", md)
    n_rows = block.count("\n|") - 1
    print(f"results table: {n_rows} rows from {len(runs)} runs -> wrote {args.out / 'results.md'}")
    if args.readme:
        changed = update_readme(README, block)
        print(f"README table {'updated' if changed else 'already current'} -> {README}")

    fruns, images, true = figure_runs(runs, args.data)
    plot_cdf(fruns, args.out / "error_cdf.png")
    print(f"error CDF: {len(fruns)} {FIG_REGIME} run(s) -> wrote {args.out / 'error_cdf.png'}")
    plot_worst(fruns, images, true, args.out / "worst_cases.png")
    print(f"worst cases: {len(fruns)} run(s) x {N_WORST} tiles -> wrote {args.out / 'worst_cases.png'}")


if __name__ == "__main__":
    run_main(main)
