"""Where v3's remaining pbr error comes from, on pbr TRAIN: its answers split by the draws.

The pbr regime records every draw per image (train_params.npz: the area light's side, which
sets the shadow's penumbra; the sky, which fills it; the coat's GGX alpha, the highlight;
the edge bevel radius; the table texture; the exposure). This script runs v3 as the pbr
regime configures it (its response, its edge radius) on pbr train, keeps whether the fit
modelled a shadow, and scores the answers per slice of one draw at a time (thirds of each
range; texture and shadow: off / on) through common.pose_metrics, plus the Spearman rank
correlation of each image's error with each draw, and lists the misses (not detected, or
more than 5 mm off) and the WORST largest errors among the hits with their draws. Then the
one model term this showed was worth adding: a bound on the blur width the fit may
estimate (regimes.Regime.blur_max_px): without one, on the worst train images the fit
widened the blur (to ~1.7 px against the renderer's ~0.5 px filter) to absorb a shadow it
did not model beside the cube. The sweep scores v3 at each candidate bound (BLUR_CAPS) and
records the one its rule picks; the pbr record holds that value. Train only: choices may be made on what it shows.

Reads  data/pbr/train_{images,labels.npy,params.npz} (or --data ROOT)
Writes out/pbr_breakdown.json (temporary name, then renamed) and beside it
       out/pbr_breakdown.npz: every image's answer, shadow flag and fitted blur, its answer
       at each candidate blur bound, the truth and the draws, from which every figure of the
       JSON is made (summarise()); tier 2 re-makes the figures from it and re-fits the first
       images one by one (analysis_checks.pbr_train_check)

    python analyses/pbr_breakdown.py        # the first 200 train images, 1 thread
                                        # (its time: "pbr breakdown" in data/step_times.json, each run's)
    python analyses/pbr_breakdown.py --data /tmp/pbr12k --out /tmp/b.json    # another train set
"""
import argparse
import os
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import sys

if not __package__:   # run as a file (python analyses/x.py): import from the repo root, not analyses/
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common import (HIT_MM, OUT_DIR, UserError, fold_yaw, get_regime, labels_to_pose,  # noqa: E402
                    load_split, pose_errors, pose_metrics, regime_dir, repo_relative)
from infra.files import save_npz_atomic, write_json_atomic  # noqa: E402
from infra.machine import environment_info  # noqa: E402
from infra.processes import run_main  # noqa: E402
import v3.detect  # noqa: E402
from v3.settings import V3Settings  # noqa: E402

KEYS = ("n", "within_5mm", "median_xy_mm", "p95_xy_mm", "radial_bias_mm")
N_DEFAULT = __import__("regimes").PBR_CHOICE_N   # the first images of pbr train: the set pbr's choices were
                                   # made on (a larger train split starts with the same images)
BLUR_CAPS = (None, 0.6, 1.2, 1.8)   # the blur bounds tried (px; None: SIGMA_MAX_PX, 3 px)
WORST = 20                         # the largest errors among the hits, listed with their draws
DRAWS = ("light_side_m", "sky", "alpha", "bevel_m", "exposure", "texture_contrast")


def fit_all(images, reg, progress=True, blur_max_px="regime"):
    """v3 on each image: (answers (N, 3), shadow modelled (N,) bool, blur sigma px (N,));
    blur_max_px: the fit's blur bound ("regime": the regime's, Regime.blur_max_px)."""
    cap = reg.blur_max_px if blur_max_px == "regime" else blur_max_px
    settings = V3Settings(response=reg.response, edge_m=reg.edge_radius_m, blur_max_px=cap)
    pred = np.full((len(images), 3), np.nan)
    shadow = np.zeros(len(images), bool)
    sigma = np.full(len(images), np.nan)
    it = range(len(images))
    if progress:
        from tqdm import tqdm
        it = tqdm(it, desc="v3 pbr train", mininterval=2)
    for i in it:
        w, cands = v3.detect.detect_full(np.asarray(images[i]), settings)
        if w is None:
            continue
        f = cands[w].fit
        pred[i] = f.pose[0], f.pose[1], float(fold_yaw(f.pose[2]))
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


def sweep_preds(images, reg, progress=True):
    """{str(cap): v3's answers (N, 3) at that blur bound} for each of BLUR_CAPS."""
    return {str(cap): fit_all(images, reg, progress, cap)[0] for cap in BLUR_CAPS}


def blur_sweep(preds, true, reg):
    """v3's pbr train figures at each candidate blur bound (BLUR_CAPS; preds: sweep_preds)
    and the one chosen: the least median / median(no bound) + p95 / p95(no bound) (ties: the
    wider bound)."""
    rows = {}
    for cap in BLUR_CAPS:
        pm = pose_metrics(preds[str(cap)], true)
        rows[str(cap)] = {k: pm[k] for k in KEYS}
    ref = rows["None"]
    cost = {k: r["median_xy_mm"] / ref["median_xy_mm"] + r["p95_xy_mm"] / ref["p95_xy_mm"]
            for k, r in rows.items()}
    best = min(BLUR_CAPS, key=lambda c: (round(cost[str(c)], 12), -(c or 99.0)))
    return {"candidates": [c for c in BLUR_CAPS if c is not None], "metrics": rows,
            "cost": cost, "chosen": best, "regime": reg.blur_max_px,
            "rule": "least median/median(None) + p95/p95(None); ties: the wider bound"}


def fit(data=None, progress=True, sweep=True, n=N_DEFAULT):
    """The per-image values of the first n pbr train images (0 = all): {"true", "pred",
    "shadow", "sigma", "sweep/<cap>" (with sweep), "param/<draw>"}: the .npz's arrays."""
    reg = get_regime("pbr")
    images, labels, _ = load_split("pbr", "train", data)
    params = regime_dir("pbr", data) / "train_params.npz"
    if not params.exists():
        raise UserError(f"{params} missing: render the set with `python gen_dataset.py --regime pbr`")
    p = dict(np.load(params))
    if n:                                   # the first n images (0 = all)
        images, labels = images[:n], labels[:n]
        p = {k: (v[:n] if v.ndim and len(v) == len(p["cube_rgb"]) else v) for k, v in p.items()}
    pred, shadow, sigma = fit_all(images, reg, progress)
    per = {"true": labels_to_pose(labels), "pred": pred, "shadow": shadow, "sigma": sigma,
           **{f"param/{k}": v for k, v in p.items()}}
    if sweep:
        per.update({f"sweep/{c}": v for c, v in sweep_preds(images, reg, progress).items()})
    return per


def summarise(per, data=None):
    """Every figure of the JSON from the per-image values alone (fit()'s, or the tracked
    .npz's: tier 2 re-makes the summary from it)."""
    reg = get_regime("pbr")
    pred, shadow, sigma, true = per["pred"], per["shadow"].astype(bool), per["sigma"], per["true"]
    p = {k.split("/", 1)[1]: v for k, v in per.items() if k.startswith("param/")}
    caps = {k.split("/", 1)[1]: v for k, v in per.items() if k.startswith("sweep/")}
    sweep = blur_sweep(caps, true, reg) if caps else None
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
    def record(i):
        return {"index": int(i), "detected": bool(np.isfinite(xy[i])),
                "xy_mm": None if not np.isfinite(xy[i]) else float(xy[i]),
                "shadow_fitted": bool(shadow[i]), "sigma_px": float(sigma[i]),
                "cube_rgb": [float(c) for c in p["cube_rgb"][i]],
                "table_rgb": [float(c) for c in p["table_rgb"][i]],
                "light_pos": [float(c) for c in p["light_pos"][i]],
                **{d: float(p[f"pbr_{d}"][i]) for d in DRAWS}}
    misses = [record(i) for i in np.flatnonzero(~(xy <= HIT_MM))]
    hits = np.flatnonzero(xy <= HIT_MM)
    worst = [record(i) for i in hits[np.argsort(-xy[hits])][:WORST]]
    pm = pose_metrics(pred, true)
    return {"regime": "pbr", "split": "train", "n": int(len(pred)),
            "data": repo_relative(data) if data else "data",
            "response": reg.response, "edge_radius_m": reg.edge_radius_m,
            "blur_max_px": reg.blur_max_px,
            "all": {k: pm[k] for k in KEYS}, "slices": table, "spearman_xy": corr,
            "misses": misses, "worst_hits": worst, "blur_bound": sweep}


def run(data=None, progress=True, sweep=True, n=N_DEFAULT):
    """(the JSON, the per-image arrays of the .npz)."""
    per = fit(data, progress, sweep, n)
    res = summarise(per, data)
    res["per_image"] = {"what": "true and pred (x, y, folded yaw; NaN: not detected), shadow "
                                "(modelled), sigma (fitted blur, px), sweep/<bound> (pred at "
                                "each candidate blur bound), param/<draw> (train_params.npz's)"}
    res["env"] = environment_info(threads=1)
    return res, per


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=None, help="data root holding pbr/ (default data/)")
    ap.add_argument("--out", type=Path, default=OUT_DIR / "pbr_breakdown.json")
    ap.add_argument("--no-sweep", action="store_true", help="skip the blur-bound sweep")
    ap.add_argument("--n", type=int, default=N_DEFAULT,
                    help=f"the first N train images (default {N_DEFAULT}; 0 = all)")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    if a.n < 0:
        raise UserError(f"--n must be 0 (all) or more, got {a.n}")
    res, per = run(a.data, not a.no_progress, not a.no_sweep, a.n)
    save_npz_atomic(Path(a.out).with_suffix(".npz"), per)
    write_json_atomic(a.out, res)
    print(f"wrote {a.out}: {res['n']} images, median {res['all']['median_xy_mm']:.4f} mm")


if __name__ == "__main__":
    run_main(main)
