"""What the `estimate` camera response does, and the one setting it has, on train images only.

v3's `estimate` response (responses.ESTIMATED_RESPONSE; v3.response.estimate_gamma)
reads a power law's gamma from each image and fits in linear intensity through it:
the response of a camera nobody told v3 about. Its one free setting is the width of the
Gaussian prior on gamma (v3.response.GAMMA_PRIOR_SD, around GAMMA_PRIOR = 2.2), which
decides only where the image cannot (a cube colour with two equal channels beside a grey
table spans the same colour plane under every gamma). This script scores v3 on two train
sets whose true responses differ -- pbr train (the sRGB curve) and hard train (linear) --
with the fixed responses (linear, srgb) and with `estimate` at each candidate width, and
records the estimated gammas' distribution. The width is chosen by a stated rule: the one
whose v3 errors rise least over the fit that is told the true response, summed over both
sets and both figures (median, p95: relative increases). No val image is read.

Reads  data/pbr/train_{images,labels}.npy, data/hard/train_{images,labels}.npy (or --data)
Writes out/gamma_estimate.json (temporary name, then renamed) and beside it
       out/gamma_estimate.npz: every image's answer and estimated gamma per fit, the truth
       and the image indices, from which every figure of the JSON is made (summarise());
       tier 2 re-makes the figures from it and re-fits a subset image by image
       (analysis_checks.pbr_train_check)

    python analyses/gamma_check.py                  # 200 pbr + 500 hard train images, 6 fits each,
                                           # 1 thread (its time: "gamma check" in data/step_times.json, each run's)
    python analyses/gamma_check.py --n-pbr 2000 --data /tmp/pbr12k --out /tmp/g.json   # a larger set
    python analyses/gamma_check.py --n-pbr 40 --data data/pbrtrain40 --hard-sample 100 --out /tmp/g.json
                                           # tier 2's subset: pbr's first 40, 100 of hard's 500

Expected: the chosen width equals v3.response.GAMMA_PRIOR_SD (0.5); pbr train's estimated
gamma has median ~2.16.
"""
import argparse
import os
import time
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import sys

if not __package__:   # run as a file (python analyses/x.py): import from the repo root, not analyses/
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common import (OUT_DIR, UserError, labels_to_pose, load_split, pose_metrics,  # noqa: E402
                    repo_relative, get_regime)
from infra.files import save_npz_atomic, write_json_atomic  # noqa: E402
from infra.machine import environment_info  # noqa: E402
from infra.processes import run_main  # noqa: E402
from infra.quick_sample import quick_sample  # noqa: E402
import v3.detect  # noqa: E402
import v3.response  # noqa: E402
from v3.settings import V3Settings  # noqa: E402

KEYS = ("n", "detect_rate", "within_5mm", "median_xy_mm", "p95_xy_mm", "radial_bias_mm")
PRIOR_SDS = (0.3, 0.5, 1.0, None)          # None: no prior (the image alone decides)


@dataclass
class Config:
    n_pbr: int = __import__("regimes").PBR_CHOICE_N   # first this many pbr train images (0 = all)
    n_hard: int = 500                      # first this many hard train images
    data: Path = None                      # data root of pbr (default data/); hard: data/
    out: Path = OUT_DIR / "gamma_estimate.json"
    progress: bool = True
    hard_sample: int = 0                   # >0: only this many of the n_hard, drawn per commit
                                           # (infra.quick_sample): tier 2's subset


def score(images, labels, response, edge_m, prior_sd="default", blur_max_px=None):
    """v3 (detect_v3) over images with a response; under `estimate` the prior width is
    prior_sd for this call (None = no prior). Returns (metrics, gammas or None, ms/img)."""
    gammas = []
    est, sd0 = v3.response.estimate_gamma, v3.response.GAMMA_PRIOR_SD
    settings = V3Settings(response=response, edge_m=edge_m, blur_max_px=blur_max_px)

    def recording(rgb):
        g = est(rgb)
        gammas.append(g)
        return g
    try:
        if prior_sd != "default":
            v3.response.GAMMA_PRIOR_SD = np.inf if prior_sd is None else prior_sd
        v3.response.estimate_gamma = recording
        t0 = time.perf_counter()
        pred = np.array([p if (p := v3.detect.detect_v3(np.asarray(im), settings))
                          is not None else (np.nan,) * 3
                         for im in images])
        ms = 1000.0 * (time.perf_counter() - t0) / len(images)
    finally:
        v3.response.estimate_gamma, v3.response.GAMMA_PRIOR_SD = est, sd0
    m = pose_metrics(pred, labels_to_pose(labels))
    return {k: m[k] for k in KEYS}, (np.array(gammas) if gammas else None), ms, pred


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


HARD_SALT = "gamma_check hard train"     # quick_sample's salt for tier 2's hard subset


def run_keys(true_resp):
    """[(JSON key, response, prior sd)] of the fits made on a set whose true response is
    true_resp: the fixed responses, then `estimate` at each candidate width."""
    keys = [(r, r, "default") for r in dict.fromkeys(("linear", true_resp, "srgb"))]
    return keys + [(sd_key(sd), "estimate", sd) for sd in PRIOR_SDS]


def summarise(per, truth):
    """The figures of the JSON made from the per-image values alone: per[set] holds "true"
    (N, 3), "<key>/pred" (N, 3) and, for the `estimate` fits, "<key>/gamma" (N,); truth[set]
    is its true response. Tier 2 calls this on the tracked .npz to re-make the summary."""
    table, gammas = {}, {}
    for name, arrs in per.items():
        table[name], gammas[name] = {}, {}
        for key, _, _ in run_keys(truth[name]):
            m = pose_metrics(arrs[f"{key}/pred"], arrs["true"])
            table[name][key] = {k: m[k] for k in KEYS}
            if f"{key}/gamma" in arrs:
                gammas[name][key] = quantiles(arrs[f"{key}/gamma"])
    chosen, cost = choose(table, truth)
    return {"metrics": table, "gamma": gammas,
            "prior": {"centre": v3.response.GAMMA_PRIOR,
                      "candidates": [sd_key(s) for s in PRIOR_SDS],
                      "cost": cost, "chosen_sd": chosen, "code_sd": v3.response.GAMMA_PRIOR_SD,
                      "rule": "least summed relative rise of median and p95 over the true "
                              "response's fit, over both train sets"}}


def npz_arrays(per):
    """per[set][name] -> the flat {"set/name": array} of the .npz."""
    return {f"{s}/{k}": v for s, arrs in per.items() for k, v in arrs.items()}


def from_npz(z):
    """The flat .npz (an NpzFile or its {name: array}) back to per[set][name]."""
    per = {}
    for f in (z.files if hasattr(z, "files") else list(z)):
        s, _, k = f.partition("/")
        per.setdefault(s, {})[k] = z[f]
    return per


def run(cfg):
    sets = {}
    pi, pl, _ = load_split("pbr", "train", cfg.data)
    n = cfg.n_pbr or len(pi)
    sets["pbr_train"] = (np.arange(min(n, len(pi))), pi, pl, get_regime("pbr"), "srgb")
    hi, hl, _ = load_split("hard", "train")
    n_hard = min(cfg.n_hard, len(hi))
    # tier 2's subset of hard: drawn per commit, so that a doctored row of the tracked .npz
    # cannot count on never being re-fitted (the images are all on disk; pbr's are not)
    idx = quick_sample(n_hard, cfg.hard_sample, HARD_SALT) if cfg.hard_sample else np.arange(n_hard)
    sets["hard_train"] = (idx, hi, hl, get_regime("hard"), "linear")
    per, ms = {}, {}
    for name, (index, ims, labs, reg, true_resp) in sets.items():
        ims, labs = ims[index], labs[index]
        per[name] = {"index": index, "true": labels_to_pose(labs)}
        ms[name] = {}
        for key, resp, sd in run_keys(true_resp):
            m, g, t, pred = score(ims, labs, resp, reg.edge_radius_m, sd, reg.blur_max_px)
            ms[name][key] = t
            per[name][f"{key}/pred"] = pred
            if g is not None:
                per[name][f"{key}/gamma"] = g
            if cfg.progress:
                print(f"{name:10s} {key:17s} median {m['median_xy_mm']:.4f} p95 "
                      f"{m['p95_xy_mm']:.4f} within 5 mm {m['within_5mm']:.4f}  "
                      + (f"gamma median {np.median(g):.3f} " if g is not None else "")
                      + f"({t:.1f} ms/img)", flush=True)
    truth = {name: s[4] for name, s in sets.items()}
    summ = summarise(per, truth)
    res = {"true_response": truth, "n": {k: int(len(s[0])) for k, s in sets.items()},
           "data": repo_relative(cfg.data) if cfg.data else "data",
           "metrics": summ["metrics"], "gamma": summ["gamma"], "ms_per_image": ms,
           "prior": summ["prior"],
           "grid": [float(v3.response.GAMMA_GRID[0]), float(v3.response.GAMMA_GRID[-1])],
           "per_image": {"file": Path(cfg.out).with_suffix(".npz").name,
                         "what": "per set: index (train image), true (x, y, folded yaw), "
                                 "<fit>/pred (x, y, folded yaw; NaN: not detected), "
                                 "<fit>/gamma (the estimated gamma)"},
           "env": environment_info(threads=1)}
    return res, per


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n-pbr", type=int, default=Config.n_pbr)
    ap.add_argument("--n-hard", type=int, default=Config.n_hard)
    ap.add_argument("--data", type=Path, default=None, help="data root holding pbr/ (default data/)")
    ap.add_argument("--out", type=Path, default=Config.out)
    ap.add_argument("--hard-sample", type=int, default=0, metavar="K",
                    help="fit only K of the --n-hard hard images, drawn per commit "
                         "(infra.quick_sample; tier 2's subset; default 0: all)")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    if a.n_pbr < 0 or a.n_hard < 1 or a.hard_sample < 0:
        raise UserError(f"--n-pbr must be 0 (all) or more, --n-hard at least 1 and "
                        f"--hard-sample 0 or more (got {a.n_pbr}, {a.n_hard}, {a.hard_sample})")
    cfg = Config(a.n_pbr, a.n_hard, a.data, a.out, not a.no_progress, a.hard_sample)
    res, per = run(cfg)
    save_npz_atomic(Path(cfg.out).with_suffix(".npz"), npz_arrays(per))
    write_json_atomic(cfg.out, res)
    print(f"wrote {cfg.out}: chosen prior sd {res['prior']['chosen_sd']} (code: "
          f"{v3.response.GAMMA_PRIOR_SD})")


if __name__ == "__main__":
    run_main(main)
