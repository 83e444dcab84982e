"""Analysis: what limits v3 -- the renderer's anti-aliasing, not the silhouette model.

v3 (baseline_v3.py) fits the image of the cube predicted from the pose to each val image,
with a pixel model that integrates coverage over the whole pixel square. MuJoCo's offscreen
renderer only approximates that integral with a few samples per pixel (multisampling), so
an edge's coverage comes in steps of 1 / samples, and only the spread of sub-pixel phases
along an edge averages those steps out. This script measures both consequences:

  * supersampling: fresh poses and hard-regime appearances are drawn from a seeded RNG
    (never the val labels) and each is rendered twice with gen_dataset.Scene -- at IMG px
    as in the data, and at SS_FACTOR x IMG px box-filtered down to IMG, which multiplies
    the samples per pixel by SS_FACTOR^2 on exactly the same geometry. v3 is run on both
    and both are scored against the drawn poses with common.pose_metrics. If the model
    were the limit, both would fit equally well;
  * error vs yaw on hard val: an edge of small-integer slope p / q passes every pixel at
    one of only q sub-pixel phases, so the sampling error does not average out. The error
    therefore peaks where the yaw's distance from axis-aligned is atan(p / q) for small
    q (0, 18.4, 26.6, 33.7, 45 deg); reported per 1-degree bin, and near vs away from
    those angles.

The figure: (a) the val image at v3's 95th-percentile xy error with the fitted model's
edges, (b) its residual image - model on the fitted band, (c) xy error vs yaw distance
from axis-aligned, (d) xy error vectors, (e, f) CDFs of xy and yaw error, native renders
vs supersampled ones of the same poses.

Reads  data/hard/val_*.npy (v3 runs on the images; labels only score), scene.xml
Writes out/v3_residuals.png   the six panels
       out/v3_residuals.json  pose_metrics native / supersampled / v3 on val, n, seed,
                              per-yaw-bin medians, near vs away from small-slope angles
Both are written to a temporary name and renamed. scene.xml's offscreen buffer must hold
SS_FACTOR x IMG px (its <global offwidth/offheight>); the script says so if it does not.

    python analyses/v3_residuals.py          # 400 supersampled poses + 2 000 val (its time:
                                    # out/v3_residuals.json runtime_s)
"""
import argparse
import math
import time
from pathlib import Path

import cv2
import numpy as np

import sys

if not __package__:   # run as a file (python analyses/x.py): import from the repo root, not analyses/
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common import (IMG, OUT_DIR, SCENE_XML, XY_RANGE, YAW_PERIOD, UserError, fold_yaw,
                    labels_to_pose, load_split, pose_errors, pose_metrics, px_per_m)
from infra.files import save_figure_atomic, write_json_atomic
from infra.machine import environment_info
from infra.processes import run_main
from gen_dataset import Scene, sample_appearance
from v1.detect import largest_blob
from v3.detect import MASK_METHOD, detect_poses_v3, detect_v3
from v3.fit import fit_pose
from v3.geometry import EDGE_A, EDGE_B, camera

REGIME = "hard"
SS_FACTOR = 4                  # supersampled render: SS_FACTOR x IMG px, box-filtered to IMG
BIN_DEG = 1.0                  # width of the yaw bins (deg of distance from axis-aligned)
MAX_SLOPE_Q = 3                # edges of slope p / q with q <= this count as small-slope ...
NEAR_DEG = 0.5                 # ... for yaws within this of atan(p / q)
EXAMPLE_Q = 95                 # the example image sits at this percentile of xy error


def slope_angles(max_q=MAX_SLOPE_Q):
    """Distances from axis-aligned (deg, in [0, 45]) of edges with slope p / q, q <= max_q:
    0, 18.4 (1/3), 26.6 (1/2), 33.7 (2/3), 45 (1/1) for max_q = 3."""
    half = math.degrees(YAW_PERIOD) / 2
    angles = {round(math.degrees(math.atan2(p, q)), 9)
              for q in range(1, max_q + 1) for p in range(0, q + 1)}
    return sorted(a for a in angles if a <= half)


def axis_distance_deg(yaw):
    """Folded yaw (rad) -> its distance (deg) from the nearest axis-aligned yaw, in [0, 45]."""
    y = np.degrees(fold_yaw(yaw))
    return np.minimum(y, math.degrees(YAW_PERIOD) - y)


def yaw_bins(dist_deg, xy, yaw_err, bin_deg=BIN_DEG):
    """Per-bin count and medians of xy error (mm) and yaw error (deg) over the distance from
    axis-aligned; NaN errors (undetected images) are left out, NaN medians mean empty."""
    half = math.degrees(YAW_PERIOD) / 2
    edges = np.arange(0.0, half + 1e-9, bin_deg)
    if edges[-1] < half:
        edges = np.r_[edges, half]
    ok = ~np.isnan(xy)
    k = np.clip(np.digitize(dist_deg, edges) - 1, 0, len(edges) - 2)
    out = []
    for b in range(len(edges) - 1):
        s = ok & (k == b)
        out.append({"lo_deg": float(edges[b]), "hi_deg": float(edges[b + 1]), "n": int(s.sum()),
                    "median_xy_mm": float(np.median(xy[s])) if s.any() else float("nan"),
                    "median_yaw_deg": float(np.median(yaw_err[s])) if s.any() else float("nan")})
    return out


def near_slope_mask(dist_deg, angles=None, near=NEAR_DEG):
    angles = slope_angles() if angles is None else angles
    return (np.abs(np.asarray(dist_deg)[:, None] - np.asarray(angles)[None]) <= near).any(1)


def summary_of(xy, yaw_err, sel):
    """Median / p95 of the errors of the detected rows in `sel`."""
    s = sel & ~np.isnan(xy)
    if not s.any():
        return {"n": 0, **{k: float("nan") for k in ("median_xy_mm", "p95_xy_mm",
                                                      "median_yaw_deg", "p95_yaw_deg")}}
    return {"n": int(s.sum()), "median_xy_mm": float(np.median(xy[s])),
            "p95_xy_mm": float(np.percentile(xy[s], 95)),
            "median_yaw_deg": float(np.median(yaw_err[s])),
            "p95_yaw_deg": float(np.percentile(yaw_err[s], 95))}


# --- the supersampling experiment ------------------------------------------------------------
def open_scenes(factor=SS_FACTOR):
    """(native Scene at IMG, Scene at factor x IMG, samples per pixel of the native render).
    Both compile scene.xml, so both have the same geometry and appearance fields."""
    native = Scene(IMG)
    g = native.model.vis.global_
    big = factor * IMG
    if g.offwidth < big or g.offheight < big:
        native.close()
        raise UserError(f"{SCENE_XML.name}'s offscreen buffer is {g.offwidth} x {g.offheight} px; "
                        f"the {factor}x render needs {big} x {big}: set "
                        f'<global offwidth="{big}" offheight="{big}"/> in <visual>')
    try:
        return native, Scene(big), int(native.model.vis.quality.offsamples)
    except Exception:
        native.close()
        raise


def box_filter(img, factor):
    """(factor H, factor W, 3) uint8 -> (H, W, 3) uint8, the mean of each factor x factor block
    rounded back to uint8 like the data: pixel j of the small image covers exactly the
    continuous interval [j, j + 1) that big pixels factor j .. factor j + factor - 1 tile."""
    h, w = img.shape[0] // factor, img.shape[1] // factor
    m = img.reshape(h, factor, w, factor, 3).mean(axis=(1, 3))
    return np.round(m).astype(np.uint8)


def supersampling_experiment(n, seed, factor=SS_FACTOR, progress=True):
    """Draw n poses and hard appearances from default_rng(seed), render each natively and
    supersampled, run v3 on both. Returns (true (n, 3), native pred, super pred, samples/px)."""
    from tqdm import tqdm
    cv2.setNumThreads(1)
    rng = np.random.default_rng(seed)
    true = np.zeros((n, 3))
    pred = {"native": np.full((n, 3), np.nan), "super": np.full((n, 3), np.nan)}
    native, big, samples = open_scenes(factor)
    try:
        for i in tqdm(range(n), desc="supersampling", unit="pose", disable=not progress):
            x, y = rng.uniform(-XY_RANGE, XY_RANGE, size=2)
            yaw = rng.uniform(0.0, 2 * math.pi)
            app = sample_appearance(rng, REGIME)
            true[i] = x, y, yaw
            for scene in (native, big):
                scene.set_appearance(*app)
            imgs = {"native": native.render(x, y, yaw),
                    "super": box_filter(big.render(x, y, yaw), factor)}
            for k, img in imgs.items():
                d = detect_v3(img)
                if d is not None:
                    pred[k][i] = d
    finally:
        native.close()
        big.close()
    return true, pred["native"], pred["super"], samples


# --- the example residual --------------------------------------------------------------------
def example_fit(images, xy, q=EXAMPLE_Q):
    """The val image at the q-th percentile of xy error (the nearest one whose fit ran):
    (index, image, fitted model lines, band pixels (3, N), residual (N, 3))."""
    ok = np.flatnonzero(~np.isnan(xy))
    if not len(ok):
        raise UserError("v3 detected no val image: nothing to plot")
    order = ok[np.argsort(xy[ok])]
    start = min(int(round(q / 100 * (len(order) - 1))), len(order) - 1)
    for j in sorted(range(len(order)), key=lambda j: abs(j - start)):
        i = int(order[j])
        rgb = np.array(images[i])
        contour = largest_blob(rgb, MASK_METHOD)
        if contour is None:
            continue
        _, last = fit_pose(rgb, contour, camera(rgb.shape[0]))
        if last is not None:
            return (i, rgb, *last)
    raise UserError("no val image where the v3 fit ran: nothing to plot")


# --- the figure ------------------------------------------------------------------------------
def _cdf(ax, err, label, **kw):
    e = np.sort(err[~np.isnan(err)])
    if len(e):
        ax.plot(e, np.arange(1, len(e) + 1) / len(e), label=label, **kw)


def plot_figure(path, ex, val_pose, val_pred, val_err, ss, result):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    plt.rcParams.update({"font.size": 10})
    idx, rgb, lines, pix_t, r = ex
    xy, yw = val_err
    true_s, nat_s, sup_s = ss
    e_nat, e_sup = pose_errors(nat_s, true_s), pose_errors(sup_s, true_s)
    m_nat, m_sup = result["supersampling"]["native"], result["supersampling"]["supersampled"]
    n_s, spp, spp_big = (result["supersampling"][k] for k in
                         ("n", "samples_per_px_native", "samples_per_px_supersampled"))

    fig, ax = plt.subplots(2, 3, figsize=(17, 10.5))
    # (a) the example image and the fitted model's 12 edges
    u, v = pix_t[0].astype(int), pix_t[1].astype(int)
    u0, u1 = max(u.min() - 2, 0), min(u.max() + 3, rgb.shape[1])
    v0, v1 = max(v.min() - 2, 0), min(v.max() + 3, rgb.shape[0])
    extent = (u0 - 0.5, u1 - 0.5, v1 - 0.5, v0 - 0.5)         # axes in pixel-index coordinates
    a = ax[0, 0]
    a.imshow(rgb[v0:v1, u0:u1], interpolation="nearest", extent=extent)
    c = lines.corners
    for ea, eb in zip(EDGE_A, EDGE_B):
        a.plot(c[[ea, eb], 0], c[[ea, eb], 1], "w-", lw=0.7)
    a.set_title(f"(a) hard val #{idx} ({EXAMPLE_Q}th pct of xy error): "
                f"{xy[idx]:.3f} mm, {yw[idx]:.3f}°\nwhite = fitted model's 12 cube edges")
    a.set_xlabel("u (px)")
    a.set_ylabel("v (px)")
    # (b) its residual on the fitted band: the channel with the largest |residual|, signed
    res = np.full(rgb.shape[:2], np.nan)
    res[v, u] = r[np.arange(len(r)), np.abs(r).argmax(1)]
    lim = max(float(np.nanpercentile(np.abs(res), 99)), 1.0)
    a = ax[0, 1]
    im = a.imshow(res[v0:v1, u0:u1], cmap="RdBu", vmin=-lim, vmax=lim, interpolation="nearest",
                  extent=extent)
    fig.colorbar(im, ax=a, fraction=0.046, pad=0.04, label="image − model (8-bit levels)")
    a.set_title(f"(b) residual on the fitted band (max-|.| channel)\n"
                f"rms {np.sqrt(np.mean(r ** 2)):.2f} levels over {len(r)} px; corners excluded")
    a.set_xlabel("u (px)")
    # (c) xy error vs yaw distance from axis-aligned
    a = ax[0, 2]
    d_val = axis_distance_deg(val_pose[:, 2])
    a.scatter(d_val, xy, s=3, alpha=0.5, color="C0", label=f"hard val, {spp}/px (n = {len(xy)})")
    a.scatter(axis_distance_deg(true_s[:, 2]), e_sup[0], s=6, color="C1",
              label=f"seeded poses, {spp_big}/px (n = {n_s})")
    bins = result["val_yaw_bins"]
    a.step([b["lo_deg"] for b in bins] + [bins[-1]["hi_deg"]],
           [b["median_xy_mm"] for b in bins] + [bins[-1]["median_xy_mm"]], where="post",
           color="k", lw=1.2, label=f"hard val median / {BIN_DEG:g}° bin")
    for ang in slope_angles():
        a.axvline(ang, color="0.5", ls=":", lw=0.8)
    top = np.nanpercentile(xy, 99.8) * 1.1 if np.isfinite(xy).any() else 1.0
    a.set_ylim(0, top)
    for ang, lbl in zip(slope_angles(), _slope_labels()):
        a.text(ang, top * 0.97, lbl, ha="center", va="top", fontsize=8, color="0.35",
               bbox=dict(fc="white", ec="none", pad=0.5))
    a.set_xlabel("yaw distance from axis-aligned (deg)")
    a.set_ylabel("xy error (mm)")
    a.set_title("(c) error vs yaw: edges of slope p/q (dotted) see only q\n"
                "sub-pixel phases, so 4-sample coverage steps do not average out")
    a.legend(loc="upper right", bbox_to_anchor=(0.93, 0.8), fontsize=8, markerscale=2)
    # (d) xy error vectors
    a = ax[1, 0]
    dv = (val_pred[:, :2] - val_pose[:, :2]) * 1000.0
    ds = (sup_s[:, :2] - true_s[:, :2]) * 1000.0
    a.scatter(dv[:, 0], dv[:, 1], s=3, alpha=0.5, color="C0", label=f"hard val, {spp} samples/px")
    a.scatter(ds[:, 0], ds[:, 1], s=6, color="C1", label=f"{spp_big} samples/px (n = {n_s})")
    a.axhline(0, c="k", lw=0.5)
    a.axvline(0, c="k", lw=0.5)
    a.set_aspect("equal")
    a.set_xlabel("x error (mm)")
    a.set_ylabel("y error (mm)")
    a.set_title(f"(d) xy error vectors (1 px ≈ {1000 / px_per_m(IMG):.2f} mm)")
    a.legend(fontsize=8, markerscale=2)
    # (e, f) CDFs, native vs supersampled on the same poses (and hard val for reference)
    for a, j, unit, key, name in ((ax[1, 1], 0, "mm", "xy_mm", "xy"),
                                  (ax[1, 2], 1, "°", "yaw_deg", "yaw")):
        _cdf(a, (xy, yw)[j], f"hard val, {spp}/px (n = {len(xy)})", color="0.6", lw=1)
        _cdf(a, e_nat[j], f"{spp}/px as in the data: median {m_nat['median_' + key]:.3f}, "
             f"p95 {m_nat['p95_' + key]:.3f} {unit}", color="C0")
        _cdf(a, e_sup[j], f"{spp_big}/px ({SS_FACTOR}x, box-filtered): median "
             f"{m_sup['median_' + key]:.3f}, p95 {m_sup['p95_' + key]:.3f} {unit}", color="C1")
        a.set_xscale("log")
        floor = [np.nanpercentile(e, 0.5) for e in ((xy, yw)[j], e_nat[j], e_sup[j])
                 if np.isfinite(e).any()]
        if floor and min(floor) > 0:
            a.set_xlim(left=min(floor) / 2)
        a.set_xlabel(f"{name} error ({unit}), log scale")
        a.set_ylabel("fraction of poses")
        a.grid(True, which="both", alpha=0.3)
        a.set_ylim(-0.02, 1.25)                   # headroom above 1 keeps the legend off the curves
        a.set_yticks(np.linspace(0, 1, 6))
        a.legend(loc="upper left", fontsize=8)
        a.set_title(f"({'ef'[j]}) {name} error CDF: the same {n_s} seeded poses rendered\n"
                    f"with {spp} and with {spp_big} samples per pixel")
    fig.suptitle("v3 (silhouette-model fit, 0 learned parameters): what is left is the "
                 "renderer's anti-aliasing", fontsize=13)
    fig.tight_layout()
    save_figure_atomic(fig, path, dpi=100)
    plt.close(fig)


def _slope_labels(max_q=MAX_SLOPE_Q):
    """'0', '1/3', '1/2', ... matching slope_angles()."""
    lbl = {}
    for q in range(1, max_q + 1):
        for p in range(0, q + 1):
            a = round(math.degrees(math.atan2(p, q)), 9)
            lbl.setdefault(a, "0" if p == 0 else f"{p}/{q}" if p != q else "1")
    return [lbl[a] for a in slope_angles(max_q)]


# --- main ------------------------------------------------------------------------------------
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=None, help="data root (default data/)")
    ap.add_argument("--out", type=Path, default=OUT_DIR / "v3_residuals.png",
                    help="figure (default out/v3_residuals.png); the JSON goes beside it")
    ap.add_argument("--n-super", type=int, default=400,
                    help="poses in the supersampling experiment (default 400)")
    ap.add_argument("--seed", type=int, default=0, help="RNG seed of those poses (default 0)")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    if args.n_super < 1:
        raise UserError("--n-super must be at least 1")
    t0 = time.perf_counter()
    progress = not args.no_progress

    images, labels, meta = load_split(REGIME, "val", args.data)
    val_pose = labels_to_pose(labels)
    val_pred, _ = detect_poses_v3(images, progress, desc=f"v3 {REGIME}/val")
    xy, yw = pose_errors(val_pred, val_pose)
    d_val = axis_distance_deg(val_pose[:, 2])
    near = near_slope_mask(d_val)

    true_s, nat_s, sup_s, spp = supersampling_experiment(args.n_super, args.seed,
                                                         progress=progress)
    m_nat, m_sup = pose_metrics(nat_s, true_s), pose_metrics(sup_s, true_s)

    result = {
        "regime": REGIME, "data_seed": meta.get("seed"),
        "supersampling": {
            "n": args.n_super, "seed": args.seed, "rng": "numpy default_rng(seed)",
            "factor": SS_FACTOR, "samples_per_px_native": spp,
            "samples_per_px_supersampled": spp * SS_FACTOR ** 2,
            "native": m_nat, "supersampled": m_sup,
            "ratio_median_xy": m_nat["median_xy_mm"] / m_sup["median_xy_mm"]
            if m_sup["median_xy_mm"] > 0 else float("nan")},
        "val": pose_metrics(val_pred, val_pose),
        "slope_angles": {"max_q": MAX_SLOPE_Q, "angles_deg": slope_angles(),
                         "near_deg": NEAR_DEG, "near": summary_of(xy, yw, near),
                         "away": summary_of(xy, yw, ~near)},
        "val_yaw_bins": yaw_bins(d_val, xy, yw),
        "yaw_bins_axis": "distance of the true yaw from axis-aligned, deg in [0, 45]",
    }
    ex = example_fit(images, xy)
    result["example"] = {"val_index": ex[0], "percentile": EXAMPLE_Q,
                         "xy_mm": float(xy[ex[0]]), "yaw_deg": float(yw[ex[0]])}

    plot_figure(args.out, ex, val_pose, val_pred, (xy, yw), (true_s, nat_s, sup_s), result)
    result["runtime_s"] = round(time.perf_counter() - t0, 1)
    result["env"] = environment_info(1)
    json_path = args.out.with_suffix(".json")
    write_json_atomic(json_path, result)
    sl = result["slope_angles"]
    print(f"v3 residuals: {args.n_super} seeded poses, native {spp} samples/px median xy "
          f"{m_nat['median_xy_mm']:.3f} / p95 {m_nat['p95_xy_mm']:.3f} mm, yaw "
          f"{m_nat['median_yaw_deg']:.3f} / {m_nat['p95_yaw_deg']:.3f} deg -> "
          f"{spp * SS_FACTOR ** 2} samples/px {m_sup['median_xy_mm']:.3f} / "
          f"{m_sup['p95_xy_mm']:.3f} mm, {m_sup['median_yaw_deg']:.3f} / "
          f"{m_sup['p95_yaw_deg']:.3f} deg; val median xy within {NEAR_DEG:g} deg of a "
          f"small-slope yaw {sl['near']['median_xy_mm']:.3f} mm vs "
          f"{sl['away']['median_xy_mm']:.3f} mm away; {result['runtime_s']:.0f} s "
          f"-> wrote {args.out}, {json_path.name}")


if __name__ == "__main__":
    run_main(main)
