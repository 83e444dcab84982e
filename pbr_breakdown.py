"""Where v3's remaining pbr error comes from, on pbr TRAIN: its answers split by the draws.

The pbr regime records every draw per image (train_params.npz: the area light's side, which
sets the shadow's penumbra; the sky, which fills it; the coat's GGX alpha, the highlight;
the edge bevel radius; the table texture; the exposure). This script runs v3 as the pbr
regime configures it (its response, its edge radius) on pbr train, keeps whether the fit
modelled a shadow, and scores the answers per slice of one draw at a time (thirds of each
range; texture and shadow: off / on) through common.pose_metrics, plus the Spearman rank
correlation of each image's error with each draw, and lists the misses (not detected, or
more than 5 mm off) with their draws. Train only: choices may be made on what it shows.

Reads  data/pbr/train_{images,labels.npy,params.npz} (or --data ROOT)
Writes out/pbr_breakdown.json (temporary name, then renamed)

    python pbr_breakdown.py        # ~10 s here on the 200 train images (1 thread)
"""
import argparse
import os
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import baseline_v3 as v3  # noqa: E402
from common import (HIT_MM, OUT_DIR, environment_info, get_regime, labels_to_pose,  # noqa: E402
                    load_split, pose_errors, pose_metrics, regime_dir, repo_relative, run_main,
                    write_json_atomic)

KEYS = ("n", "within_5mm", "median_xy_mm", "p95_xy_mm", "radial_bias_mm")
DRAWS = ("light_side_m", "sky", "alpha", "bevel_m", "exposure", "texture_contrast")


def fit_all(images, reg, progress=True):
    """v3 on each image: (answers (N, 3), shadow modelled (N,) bool, blur sigma px (N,))."""
    pred = np.full((len(images), 3), np.nan)
    shadow = np.zeros(len(images), bool)
    sigma = np.full(len(images), np.nan)
    it = range(len(images))
    if progress:
        from tqdm import tqdm
        it = tqdm(it, desc="v3 pbr train", mininterval=2)
    for i in it:
        w, cands = v3.detect_full(np.asarray(images[i]), response=reg.response,
                                  edge_m=reg.edge_radius_m)
        if w is None:
            continue
        f = cands[w].fit
        pred[i] = f.pose[0], f.pose[1], float(v3.fold_yaw(f.pose[2]))
        shadow[i] = f.shadow is not None
        sigma[i] = f.sigma_px
    return pred, shadow, sigma


def spearman(a, b):
    ok = np.isfinite(a) & np.isfinite(b)
    ra, rb = (np.argsort(np.argsort(x[ok])).astype(float) for x in (a, b))
    return float(np.corrcoef(ra, rb)[0, 1]) if ok.sum() > 2 else float("nan")


def slices(pred, true, mask_of):
    """{label: pose_metrics subset} for each (label, boolean mask)."""
    out = {}
    for label, m in mask_of:
        if m.sum():
            pm = pose_metrics(pred[m], true[m])
            out[label] = {k: pm[k] for k in KEYS}
    return out


def thirds(v, lo, hi, unit=1.0, fmt="{:.3g}"):
    e = np.linspace(lo, hi, 4)
    return [(f"{fmt.format(a * unit)}-{fmt.format(b * unit)}",
             (v >= a) & ((v < b) if i < 2 else (v <= b))) for i, (a, b) in enumerate(zip(e[:-1], e[1:]))]


def run(data=None, progress=True):
    reg = get_regime("pbr")
    images, labels, _ = load_split("pbr", "train", data)
    p = np.load(regime_dir("pbr", data) / "train_params.npz")
    pred, shadow, sigma = fit_all(images, reg, progress)
    true = labels_to_pose(labels)
    xy, _ = pose_errors(np.where(np.isnan(pred), 0.0, pred), true)
    xy[np.isnan(pred).any(1)] = np.nan
    fx = reg.pbr
    parts = {
        "light side (m)": thirds(p["pbr_light_side_m"], *fx.light_side_m),
        "sky": thirds(p["pbr_sky"], *fx.sky),
        "alpha (highlight)": thirds(p["pbr_alpha"], *fx.alpha),
        "bevel (mm)": thirds(p["pbr_bevel_m"], *fx.bevel_m, unit=1000.0),
        "exposure": thirds(p["pbr_exposure"], *fx.exposure),
        "textured": [("no", ~p["pbr_textured"].astype(bool)), ("yes", p["pbr_textured"].astype(bool))],
        "shadow fitted": [("no", ~shadow), ("yes", shadow)],
    }
    table = {k: slices(pred, true, v) for k, v in parts.items()}
    corr = {d: spearman(xy, p[f"pbr_{d}"]) for d in DRAWS}
    corr["shadow fitted"] = spearman(xy, shadow.astype(float))
    corr["blur sigma px (fitted)"] = spearman(xy, sigma)
    miss = np.flatnonzero(~(xy <= HIT_MM))
    misses = [{"index": int(i), "detected": bool(np.isfinite(xy[i])),
               "xy_mm": None if not np.isfinite(xy[i]) else float(xy[i]),
               "shadow_fitted": bool(shadow[i]),
               "cube_rgb": [float(c) for c in p["cube_rgb"][i]],
               "table_rgb": [float(c) for c in p["table_rgb"][i]],
               "light_pos": [float(c) for c in p["light_pos"][i]],
               **{d: float(p[f"pbr_{d}"][i]) for d in DRAWS}} for i in miss]
    pm = pose_metrics(pred, true)
    return {"regime": "pbr", "split": "train", "n": int(len(images)),
            "data": repo_relative(data) if data else "data",
            "response": reg.response, "edge_radius_m": reg.edge_radius_m,
            "all": {k: pm[k] for k in KEYS}, "slices": table, "spearman_xy": corr,
            "misses": misses, "env": environment_info(threads=1)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=None, help="data root holding pbr/ (default data/)")
    ap.add_argument("--out", type=Path, default=OUT_DIR / "pbr_breakdown.json")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    res = run(a.data, not a.no_progress)
    write_json_atomic(a.out, res)
    print(f"wrote {a.out}: {res['n']} images, median {res['all']['median_xy_mm']:.4f} mm")


if __name__ == "__main__":
    run_main(main)
