"""What the `estimate` camera response does, and the one setting it has, on train images only.

v3's `estimate` response (common.ESTIMATED_RESPONSE; baseline_v3.estimate_gamma, issue 16
part 3) reads a power law's gamma from each image and fits in linear intensity through it:
the response of a camera nobody told v3 about. Its one free setting is the width of the
Gaussian prior on gamma (baseline_v3.GAMMA_PRIOR_SD, around GAMMA_PRIOR = 2.2), which
decides only where the image cannot (a cube colour with two equal channels beside a grey
table spans the same colour plane under every gamma). This script scores v3 on two train
sets whose true responses differ -- pbr train (the sRGB curve) and hard train (linear) --
with the fixed responses (linear, srgb) and with `estimate` at each candidate width, and
records the estimated gammas' distribution. The width is chosen by a stated rule: the one
whose v3 errors rise least over the fit that is told the true response, summed over both
sets and both figures (median, p95: relative increases). No val image is read.

Reads  data/pbr/train_{images,labels}.npy, data/hard/train_{images,labels}.npy (or --data)
Writes out/gamma_estimate.json (temporary name, then renamed)

    python gamma_check.py                  # ~2 min here (200 pbr + 500 hard train images,
                                           # 6 fits each, 1 thread)
    python gamma_check.py --n-pbr 2000 --data /tmp/pbr12k --out /tmp/g.json   # a larger set

Expected: the chosen width equals baseline_v3.GAMMA_PRIOR_SD (0.5); pbr train's estimated
gamma has median ~2.16.
"""
import argparse
import os
import time
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import baseline_v3 as v3  # noqa: E402
from common import (OUT_DIR, UserError, environment_info, labels_to_pose, load_split, pose_metrics,  # noqa: E402
                    repo_relative, run_main, get_regime, write_json_atomic)

KEYS = ("n", "detect_rate", "within_5mm", "median_xy_mm", "p95_xy_mm", "radial_bias_mm")
PRIOR_SDS = (0.3, 0.5, 1.0, None)          # None: no prior (the image alone decides)


@dataclass
class Config:
    n_pbr: int = __import__("regimes").PBR_CHOICE_N   # first this many pbr train images (0 = all)
    n_hard: int = 500                      # first this many hard train images
    data: Path = None                      # data root of pbr (default data/); hard: data/
    out: Path = OUT_DIR / "gamma_estimate.json"
    progress: bool = True


def score(images, labels, response, edge_m, prior_sd="default", blur_max_px=None):
    """v3 (detect_v3) over images with a response; under `estimate` the prior width is
    prior_sd for this call (None = no prior). Returns (metrics, gammas or None, ms/img)."""
    gammas = []
    est, sd0 = v3.estimate_gamma, v3.GAMMA_PRIOR_SD

    def recording(rgb):
        g = est(rgb)
        gammas.append(g)
        return g
    try:
        if prior_sd != "default":
            v3.GAMMA_PRIOR_SD = np.inf if prior_sd is None else prior_sd
        v3.estimate_gamma = recording
        t0 = time.perf_counter()
        pred = np.array([p if (p := v3.detect_v3(np.asarray(im), response=response,
                                                 edge_m=edge_m, blur_max_px=blur_max_px))
                          is not None else (np.nan,) * 3
                         for im in images])
        ms = 1000.0 * (time.perf_counter() - t0) / len(images)
    finally:
        v3.estimate_gamma, v3.GAMMA_PRIOR_SD = est, sd0
    m = pose_metrics(pred, labels_to_pose(labels))
    return {k: m[k] for k in KEYS}, (np.array(gammas) if gammas else None), ms


def sd_key(sd):
    """The JSON key of `estimate` at prior width sd (no spaces: claims.py key paths)."""
    return f"estimate_sd_{'none' if sd is None else sd}"


def quantiles(g):
    q = np.quantile(g, [0.05, 0.25, 0.5, 0.75, 0.95])
    return {"q05": q[0], "q25": q[1], "median": q[2], "q75": q[3], "q95": q[4],
            "mean": float(g.mean()), "n": int(len(g))}


def choose(table, truth):
    """The prior width whose `estimate` fit rises least over the fit told the true response
    (truth[set]): the sum over sets of (median / true median - 1) + (p95 / true p95 - 1)."""
    cost = {}
    for sd in PRIOR_SDS:
        key = sd_key(sd)
        cost[key] = float(sum(table[s][key][f] / table[s][truth[s]][f] - 1.0
                                  for s in table for f in ("median_xy_mm", "p95_xy_mm")))
    best = min(PRIOR_SDS, key=lambda sd: cost[sd_key(sd)])
    return best, cost


def run(cfg):
    sets = {}
    pi, pl, _ = load_split("pbr", "train", cfg.data)
    n = cfg.n_pbr or len(pi)
    sets["pbr_train"] = (pi[:n], pl[:n], get_regime("pbr"), "srgb")
    hi, hl, _ = load_split("hard", "train")
    sets["hard_train"] = (hi[:cfg.n_hard], hl[:cfg.n_hard], get_regime("hard"), "linear")
    table, gammas, ms = {}, {}, {}
    for name, (ims, labs, reg, true_resp) in sets.items():
        table[name], gammas[name], ms[name] = {}, {}, {}
        runs = [(r, r, "default") for r in dict.fromkeys(("linear", true_resp, "srgb"))]
        runs += [(sd_key(sd), "estimate", sd) for sd in PRIOR_SDS]
        for key, resp, sd in runs:
            m, g, t = score(ims, labs, resp, reg.edge_radius_m, sd, reg.blur_max_px)
            table[name][key], ms[name][key] = m, t
            if g is not None:
                gammas[name][key] = quantiles(g)
            if cfg.progress:
                print(f"{name:10s} {key:17s} median {m['median_xy_mm']:.4f} p95 "
                      f"{m['p95_xy_mm']:.4f} within 5 mm {m['within_5mm']:.4f}  "
                      + (f"gamma median {np.median(g):.3f} " if g is not None else "")
                      + f"({t:.1f} ms/img)", flush=True)
    truth = {name: s[3] for name, s in sets.items()}
    chosen, cost = choose(table, truth)
    return {"true_response": truth, "n": {k: int(len(s[0])) for k, s in sets.items()},
            "data": repo_relative(cfg.data) if cfg.data else "data",
            "metrics": table, "gamma": gammas, "ms_per_image": ms,
            "prior": {"centre": v3.GAMMA_PRIOR, "candidates": [sd_key(s) for s in PRIOR_SDS],
                      "cost": cost, "chosen_sd": chosen, "code_sd": v3.GAMMA_PRIOR_SD,
                      "rule": "least summed relative rise of median and p95 over the true "
                              "response's fit, over both train sets"},
            "grid": [float(v3.GAMMA_GRID[0]), float(v3.GAMMA_GRID[-1])],
            "env": environment_info(threads=1)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n-pbr", type=int, default=Config.n_pbr)
    ap.add_argument("--n-hard", type=int, default=Config.n_hard)
    ap.add_argument("--data", type=Path, default=None, help="data root holding pbr/ (default data/)")
    ap.add_argument("--out", type=Path, default=Config.out)
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    if a.n_pbr < 0 or a.n_hard < 1:
        raise UserError(f"--n-pbr must be 0 (all) or more and --n-hard at least 1 "
                        f"(got {a.n_pbr}, {a.n_hard})")
    cfg = Config(a.n_pbr, a.n_hard, a.data, a.out, not a.no_progress)
    res = run(cfg)
    write_json_atomic(cfg.out, res)
    print(f"wrote {cfg.out}: chosen prior sd {res['prior']['chosen_sd']} (code: "
          f"{v3.GAMMA_PRIOR_SD})")


if __name__ == "__main__":
    run_main(main)
