"""The two results figures, drawn from the tracked run dirs (report.py makes the table).

  * error CDFs on hard val: xy error (mm) and folded yaw error (deg), one curve per
    registered run of that regime. An undetected image counts as infinite error, so a curve
    stops at its detection rate.
  * the worst cases on hard val: per method the 8 val images with the largest xy error
    (undetected images first), true pose in green, predicted pose in magenta.

A run's per-image predictions are used only if they reproduce its own metrics.json on the
current val labels; otherwise it is left out with a warning (it was scored on other data).

Reads  methods.py, runs/<method>_<regime>/{metrics.json,preds_val.npy}, data/hard/val_*.npy
Writes out/error_cdf.png, out/worst_cases.png (temporary name, then renamed)

    python plot_results.py        # its time: "figures" in out/step_times.json
"""
import argparse
import math
import sys
from pathlib import Path

import numpy as np

import report
from common import (DATA_DIR, IMG, OUT_DIR, RUNS_DIR, YAW_PERIOD, UserError, fold_yaw,
                    labels_to_pose, load_split, pose_errors, pose_metrics, px_per_m, world_to_pixel)
from infra.files import save_figure_atomic
from infra.processes import run_main

FIG_REGIME = "hard"
N_WORST = 8
PANELS = (("xy", "xy error (mm)", "mm"), ("yaw", "folded yaw error (°)", "°"))
QUANTILES = (0.5, 0.95)


# --- per-image errors ------------------------------------------------------------------------
def _close(a, b):
    bad_a, bad_b = report._bad(a), report._bad(b)
    if bad_a or bad_b:
        return bad_a and bad_b
    return abs(a - b) <= 1e-6 * max(1.0, abs(b))


def _why_unusable(r, pred, true):
    if pred.shape != true.shape:
        return f"preds_val.npy is {pred.shape}, val labels are {true.shape}"
    chk = pose_metrics(pred, true)
    off = [k for k in report.METRIC_KEYS if not _close(chk[k], r["m"][k])]
    return f"preds_val.npy does not reproduce metrics.json ({', '.join(off)})" if off else None


def figure_runs(runs, data_dir, regime=FIG_REGIME):
    """Runs of `regime` whose preds_val.npy matches the val labels -> (runs, images, true);
    each kept run gains pred, xy and yaw (per-image errors, NaN = not detected)."""
    images, labels, _ = load_split(regime, "val", data_dir)
    true = labels_to_pose(labels)
    keep = []
    for r in runs:
        if r["m"]["regime"] != regime:
            continue
        p = r["dir"] / "preds_val.npy"
        if not p.exists():
            why = "no preds_val.npy"
        else:
            try:
                pred = np.load(p)
            except (OSError, ValueError) as e:
                raise UserError(f"cannot read {p} ({e}): rerun the step that wrote it")
            why = _why_unusable(r, pred, true)
        if why:
            print(f"warning: {r['name']} left out of the figures: {why}", file=sys.stderr)
            continue
        xy, yaw = pose_errors(pred, true)
        keep.append({**r, "pred": pred, "xy": xy, "yaw": yaw})
    if not keep:
        raise UserError(f"no {regime} run with usable preds_val.npy under the runs dir: run "
                        f"`python baseline_cv.py --regime {regime} --method sat`")
    return keep, images, true


def short_name(r, runs):
    """Legend name: the registry's short name, plus the run dir if a method has several."""
    s = r["method"].short
    if sum(x["method"].id == r["method"].id for x in runs) > 1:
        s += f" ({r['name']})"
    return s


def cdf_quantile(err, q):
    """q-quantile of the errors with undetected (NaN) rows as +inf; inf if never reached."""
    e = np.sort(np.where(np.isnan(err), np.inf, err))
    k = int(math.ceil(q * len(e))) - 1
    return float(e[max(k, 0)])


# --- the CDF figure --------------------------------------------------------------------------
def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def axis_start(fruns, key):
    """Left edge of a log axis: the decade below the best method's fastest 2 %, so that
    v3's curve (0.03 mm) is not cut off by an axis made for the others (1 mm)."""
    best = min(np.nanpercentile(r[key], 2) if np.isfinite(r[key]).any() else np.inf
               for r in fruns)
    return 10 ** math.floor(math.log10(best)) if math.isfinite(best) and best > 0 else 0.01


def curve_label(fruns, i, key, unit):
    """Legend text: name, p50 / p95 over all images, detection rate when below 100 %, and
    which earlier curve it coincides with (v2 and v1 share their yaw errors)."""
    r = fruns[i]
    err = r[key]
    n_det = int(np.sum(~np.isnan(err)))
    q = "   ".join(f"p{int(100 * qq)} {'∞' if math.isinf(v) else f'{v:.2f}'}"
                   for qq, v in ((qq, cdf_quantile(err, qq)) for qq in QUANTILES))
    label = f"{short_name(r, fruns)}:  {q} {unit}"
    if n_det < len(err):
        label += f"  (detects {100 * n_det / len(err):.1f} %)"
    twin = [short_name(o, fruns) for o in fruns[:i] if np.array_equal(o[key], err, equal_nan=True)]
    if twin:
        label += f"  [identical to {twin[0]}]"
    return label


def draw_curve(ax, fruns, i, key, unit, lo, style):
    """One method's step CDF with its p50 / p95 dots and, if it plateaus below 1, the
    plateau's height. Returns the largest error drawn (for the axis' right edge)."""
    color, ls, lw = style
    err = fruns[i][key]
    det = np.sort(err[~np.isnan(err)])
    y = np.arange(1, len(det) + 1) / len(err)
    x = np.maximum(det, lo / 2)                 # errors below the axis enter at its edge
    ax.step(np.r_[lo / 2, x], np.r_[0.0, y], where="post", color=color, ls=ls, lw=lw,
            label=curve_label(fruns, i, key, unit))
    for qq in QUANTILES:
        v = cdf_quantile(err, qq)
        if math.isfinite(v):
            ax.plot([max(v, lo)], [qq], "o", color=color, ms=8, mec="k", mew=0.9, zorder=5)
    if 0 < len(det) < len(err):
        ax.annotate(f"plateau {100 * y[-1]:.1f} %", (x[-1], y[-1]), fontsize=10, color=color,
                    xytext=(-6, 6), textcoords="offset points", ha="right")
    return float(x.max()) if len(x) else lo


def style_axis(ax, xlabel, lo, hi):
    for qq in QUANTILES:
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


def curve_styles(n, plt):
    """Colour, dash and width per curve: curves that coincide stay distinguishable."""
    colors = plt.get_cmap("tab10").colors
    dashes = ["-", "--", "-.", ":"]
    return [(colors[i % len(colors)], dashes[i % len(dashes)], 3.2 - 0.35 * (i % 4))
            for i in range(n)]


def plot_cdf(fruns, path):
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(15, 7.2), layout="constrained")
    styles = curve_styles(len(fruns), plt)
    for ax, (key, xlabel, unit) in zip(axes, PANELS):
        lo = axis_start(fruns, key)
        hi = max([lo * 10] + [draw_curve(ax, fruns, i, key, unit, lo, styles[i])
                              for i in range(len(fruns))])
        style_axis(ax, xlabel, lo, hi)
    fig.suptitle(f"Error CDF on {FIG_REGIME} val ({len(fruns[0]['xy'])} images). Undetected "
                 f"images count as infinite error, so a method's curve levels off at its "
                 f"detection rate.\nDots and legend figures: p50 / p95 over ALL images (the "
                 f"table's accuracy figures are over detected images only).", fontsize=12.5)
    save_figure_atomic(fig, path, dpi=110)
    plt.close(fig)


# --- the worst-cases figure ------------------------------------------------------------------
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


def draw_tile(ax, r, i, img, true_pose):
    ax.imshow(img, interpolation="nearest")
    p = r["pred"][i]
    ty, py = drawn_yaws(true_pose[2], p[2])
    _draw_pose(ax, true_pose, ty, "#00e000", "o", img.shape[0])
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


def plot_worst(fruns, images, true, path):
    plt = _plt()
    tile = 2.35                                          # inches per 128 px tile
    fig, axes = plt.subplots(len(fruns), N_WORST, squeeze=False, layout="constrained",
                             figsize=(N_WORST * tile + 1.6, len(fruns) * (tile + 0.55) + 0.6))
    for ri, r in enumerate(fruns):
        idx, n_und = worst_indices(r)
        for ci in range(N_WORST):
            ax = axes[ri, ci]
            ax.set_xticks([])
            ax.set_yticks([])
            if ci >= len(idx):
                ax.axis("off")
                continue
            draw_tile(ax, r, idx[ci], np.asarray(images[idx[ci]]), true[idx[ci]])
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


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=Path, default=RUNS_DIR, help="runs root (default runs/)")
    ap.add_argument("--data", type=Path, default=DATA_DIR, help="data root (default data/)")
    ap.add_argument("--out", type=Path, default=OUT_DIR, help="output dir (default out/)")
    args = ap.parse_args(argv)
    fruns, images, true = figure_runs(report.load_runs(args.runs), args.data)
    plot_cdf(fruns, args.out / "error_cdf.png")
    print(f"error CDF: {len(fruns)} {FIG_REGIME} run(s) -> wrote {args.out / 'error_cdf.png'}")
    plot_worst(fruns, images, true, args.out / "worst_cases.png")
    print(f"worst cases: {len(fruns)} run(s) x {N_WORST} tiles -> wrote "
          f"{args.out / 'worst_cases.png'}")


if __name__ == "__main__":
    run_main(main)
