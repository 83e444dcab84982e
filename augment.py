"""Camera-style photometric augmentation of MuJoCo renders, so a net trained on them survives
another renderer (the pbr regime).

Why: a physically based path tracer (Mitsuba) drawing the same scene costs the deployed hard
network 2.5x in error, mostly through the camera's tone curve. MuJoCo writes linear
intensities; a real camera (and a path tracer's default film) encodes them with sRGB or a
gamma, and adds soft shadows, highlights, blur, sensor noise and compression. `augment()`
draws each of those per image, so the net never sees the renderer's one look often enough to
lean on it.

What we follow:
  * Tobin et al. 2017, "Domain Randomization for Transferring Deep Neural Networks from
    Simulation to the Real World" (IROS): randomise appearance in simulation widely enough
    that the real world looks like one more sample. We randomise the camera, not the scene
    (the field regime already randomises the scene).
  * Hodan et al. 2020, "BOP Challenge 2020 on 6D Object Localization" (ECCV workshops): the
    baselines trained on synthetic (PBR) images used imgaug colour, blur and noise ops
    (contrast/brightness multiply, Gaussian blur, additive Gaussian noise, ...). We keep
    that family and make each op camera-shaped: a tone curve instead of a free contrast, an
    exposure gain, white-balance gains, a Gaussian blur, Poisson-Gaussian sensor noise
    (Foi et al. 2008, "Practical Poissonian-Gaussian noise modeling and fitting for
    single-image raw-data", IEEE TIP: variance a*I + b^2 on the linear signal), JPEG.
  * The sRGB encoding is IEC 61966-2-1's piecewise curve (responses.linear_to_srgb; inlined
    through cv2.pow below for speed, and tested equal to it).

Only geometry-preserving ops: no flip, crop, scale or rotation, because the label is the
metric pose of the cube and the camera is calibrated. The two spatial ops (a smooth shading
field and a shadow blob) change brightness only, never where anything is.

Order (the camera's own): the render is taken as linear radiance; illumination changes
(shading field, shadow blob) multiply it; exposure and white balance scale it; optics blur
it; the sensor adds Poisson-Gaussian noise; the tone curve encodes; 8-bit quantisation;
JPEG last. Each op has its own probability (PROB_* in CAMERA) and is drawn per image.

Cost: a 64-image batch's augmentation against a training step of the deployed recipe (1
thread), measured by `python augment.py --bench` and recorded in out/augment.json (`bench`:
augment_64_ms, train_step_64_ms, overhead). What keeps it small: one float32 pass per image
in (H, W*3) rows (numpy's broadcast over a last axis of 3 is ~10x slower), OpenCV for blur,
pow and JPEG, the blob computed in its bounding box only, and the noise cut from a fixed bank
of normals instead of drawn afresh.

The runs it scores are three recipes of recipes.toml, 3 seeds each: `deploy` (the deployed hard
net), `deploy_aug` (the same recipe + `--augment camera`, trained on MuJoCo renders only:
`python train.py --recipe deploy_aug --seed S --data data/big`; time: wall_time_s in each run's
metrics.json) and
`pbr_ref` (the same recipe on pbr's own 12 000 train images, the in-domain reference:
`python train.py --recipe pbr_ref --seed S`). Every set is fed through its camera's
response, decoded (common.to_nchw), as predict.py does; `pbr_undecoded` is pbr val fed raw,
what decoding the tone curve buys.

Reads  runs/cnn_softargmax_hard_deploy{,_aug}{,_s1,_s2}/{model.onnx,metrics.json},
       runs/cnn_softargmax_pbr_ref{,_s1,_s2}/{model.onnx,metrics.json},
       data/{hard,field,pbr}/val_* (pbr: the full 2 000-image val split)
Writes out/augment.json: each run's pose_metrics on hard, field, pbr val, on hard val
       sRGB-encoded (hard_srgb) and on pbr val undecoded (pbr_undecoded), the mean and sd
       over seeds, and the default rule
       (augmented hard-val median within 10 % of the deployed net's: it is not, 0.464 vs
       0.290 mm, so the deployed net stays the default)

    python augment.py --bench          # time a 64-image batch
    python augment.py --score          # score the runs -> out/augment.json (time: score_seconds)
"""
import argparse
import hashlib
import json
import math
import time
from pathlib import Path

import numpy as np

from common import OUT_DIR, ROOT
from photometric import (BLOB_DARK, BLOB_DIST, BLOB_RADIUS, BLOB_SOFT, BLUR_SIGMA, CAMERA,
                         EXPOSURE, GAMMA, JPEG_Q, READ_B, SHADE_TILT, SHADE_VIGNETTE, SHOT_A,
                         WB_GAIN, augment, make_rng)
from responses import linear_to_srgb

# --- measurement and scoring ------------------------------------------------------------------
# the groups compared: recipes of methods.py (every seed each declares); the pbr-trained
# in-domain reference is the bound the two MuJoCo-trained groups are read against
GROUPS = {"deployed": "deploy", "augmented": "deploy_aug", "pbr-trained": "pbr_ref"}


def runs():
    """{group: [run-directory names]} from the methods.py recipes of GROUPS."""
    import methods
    return {g: [p.name for p in methods.RECIPES[k].runs()] for g, k in GROUPS.items()}


VAL_SETS = ("hard", "field", "pbr")   # + hard_srgb, derived from hard val (score_runs)
SUMMARY_KEYS = ("median_xy_mm", "p95_xy_mm", "within_5mm", "radial_bias_mm")


def bench(n=64, repeats=20, seed=0, data_dir=None):
    """Seconds to augment an n-image hard-train batch (median of repeats)."""
    from common import load_split
    import torch
    torch.set_num_threads(1)
    img, lab, _ = load_split("hard", "train", data_dir)
    batch, xy = np.ascontiguousarray(img[:n]), np.asarray(lab[:n, :2])
    rng = make_rng(seed)
    augment(batch, rng, xy)
    t = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        augment(batch, rng, xy)
        t.append(time.perf_counter() - t0)
    return float(np.median(t))


def step_time(n=64, repeats=10, data_dir=None):
    """Seconds of one training step of the deployed recipe (bf16, 32² maps, 1 thread)."""
    import torch
    import torch.nn as nn
    from common import XY_RANGE, load_split
    from model import build_model, model_args, to_input
    torch.set_num_threads(1)
    img, lab, _ = load_split("hard", "train", data_dir)
    batch = np.ascontiguousarray(img[:n])
    y = torch.from_numpy(np.c_[lab[:n, :2] / XY_RANGE, lab[:n, 2:4]].astype(np.float32))
    model = build_model("softargmax", **model_args("softargmax", map_size=32))
    model = model.to(memory_format=torch.channels_last)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    loss_fn = nn.SmoothL1Loss(beta=0.1)
    t = []
    for k in range(repeats + 2):
        t0 = time.perf_counter()
        x = to_input(batch, True)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            loss = loss_fn(model(x).float(), y)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if k >= 2:
            t.append(time.perf_counter() - t0)
    return float(np.median(t))


def load_val(name, data_dir=None, quick_ok=False):
    """(images, labels) of a regime's val split, or None when it is not rendered; a quick
    subset (pbr's first images) is refused unless quick_ok (tier 2's per-image check, which
    compares only those images): the report is over the whole split."""
    from common import UserError, load_split
    try:
        img, lab, meta = load_split(name, "val", data_dir)
    except UserError:
        return None
    if meta.get("quick") and not quick_ok:
        raise UserError(f"data/{name} holds the quick-start subset ({len(img)} val images): "
                        f"render the full set first (python gen_dataset.py --regime {name})")
    return img, lab


def load_sets(data_dir=None, quick_ok=False):
    """({set: (images, labels)}, {set: the response it is fed through}): the val sets and
    the two derived from them. A val set not rendered is an error."""
    from common import UserError, get_regime
    sets = {}
    for n in VAL_SETS:
        if (v := load_val(n, data_dir, quick_ok)) is None:
            raise UserError(f"no {n} val split under the data root: "
                            f"python gen_dataset.py --regime {n}")
        sets[n] = v
    # each set through its camera's response, decoded before the network as predict.py
    # does (common.to_nchw); and the failure under study, the tone curve alone, left
    # undecoded: hard val sRGB-encoded, and pbr val as its camera wrote it (what decoding the tone curve buys)
    response = {n: get_regime(n).response for n in VAL_SETS}
    img, lab = sets["hard"]
    lut = np.rint(255 * linear_to_srgb(np.arange(256) / 255)).astype(np.uint8)
    sets["hard_srgb"] = (lut[np.asarray(img)], lab)
    sets["pbr_undecoded"] = sets["pbr"]
    response.update(hard_srgb="linear", pbr_undecoded="linear")
    return sets, response


def predict_sets(sess, sets, response):
    """{set: a run's answers (N, 3) through its ONNX session}."""
    from common import ort_outputs, outputs_to_pose
    return {s: outputs_to_pose(ort_outputs(sess, img, response=response[s]))
            for s, (img, _) in sets.items()}


def score_runs(runs_dir=None, data_dir=None, threads=1):
    """Each run's ONNX model on every val set: {run: {set: pose_metrics}}, and its own
    metrics.json's hard-val figures (torch, written by train.py) beside them. A val set not
    rendered or a run not there is an error: the report compares all of them. Also returns
    the per-image values the figures are made from (out/augment.npz): "<run>/<set>" the
    answers, "true/<set>" the truth."""
    import methods
    from common import SCORING_KEYS, UserError, labels_to_pose, ort_session, pose_metrics
    from infra.stamps import file_sha256
    runs_dir = Path(runs_dir or ROOT / "runs")
    sets, response = load_sets(data_dir)
    per = {f"true/{s}": labels_to_pose(lab) for s, (_, lab) in sets.items()}
    out = {}
    for group, names in runs().items():
        for run in names:
            path = runs_dir / run / "model.onnx"
            if not (path.exists() and (runs_dir / run / "metrics.json").exists()):
                recipe = methods.RECIPES[GROUPS[group]]
                raise UserError(f"{runs_dir / run} has no model.onnx / metrics.json: train it "
                                f"({' or '.join(recipe.commands())}) and export it")
            sess = ort_session(path, threads)
            m = json.loads((runs_dir / run / "metrics.json").read_text())
            out[run] = {"group": group, "model_sha256": file_sha256(path), "sets": {},
                        # its own val split's figures (torch, train.py): hard's, or pbr's
                        "metrics_json": {"regime": m["regime"], **{k: m[k] for k in SCORING_KEYS}},
                        "train_config": m["config"], "wall_time_s": m["wall_time_s"],
                        "img_per_s_median": m["img_per_s_median"], "train_env": m["env"]}
            for s, pred in predict_sets(sess, sets, response).items():
                per[f"{run}/{s}"] = pred
                out[run]["sets"][s] = pose_metrics(pred, per[f"true/{s}"])
    digest = lambda a: hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()
    info = {n: {"n": int(len(lab)), "images_sha256": digest(img), "labels_sha256": digest(lab)}
            for n, (img, lab) in sets.items()}
    return out, list(sets), info, per


def scores_from(per, runs_of):
    """{run: {set: pose_metrics}} re-made from the per-image values alone (runs_of: {run:
    group}, in the report's order): tier 2 re-makes the report's figures from the .npz."""
    from common import pose_metrics
    sets = [k.split("/", 1)[1] for k in per if k.startswith("true/")]
    return {r: {"group": g, "sets": {s: pose_metrics(per[f"{r}/{s}"], per[f"true/{s}"])
                                     for s in sets}} for r, g in runs_of.items()}, sets


def default_rule(summ):
    dep = summ["deployed"]["sets"]["hard"]["median_xy_mm"]["mean"]
    aug = summ["augmented"]["sets"].get("hard", {}).get("median_xy_mm", {}).get("mean")
    if aug is None or math.isnan(aug):
        return None
    return {"rule": "augmented hard-val median xy (mean over seeds) within 10 % of the "
                    "deployed net's", "deployed_mm": dep, "augmented_mm": aug,
            "ratio": aug / dep, "qualifies": bool(aug <= 1.10 * dep)}


def summarise(scores, sets):
    """mean and sd over each group's seeds, per val set and key."""
    summ = {}
    for group in GROUPS:
        runs = [r for r, v in scores.items() if v["group"] == group]
        summ[group] = {"runs": runs, "sets": {}}
        for s in sets:
            vals = {k: [scores[r]["sets"][s][k] for r in runs] for k in SUMMARY_KEYS}
            summ[group]["sets"][s] = {k: {"mean": float(np.mean(v)), "sd": float(np.std(v, ddof=1))
                                          if len(v) > 1 else float("nan"), "n_seeds": len(v)}
                                      for k, v in vals.items() if v}
    return summ


def table(summ, sets):
    lines = ["| val set | net | median xy (mm) | p95 xy (mm) | within 5 mm (%) | radial bias (mm) |",
             "| --- | --- | --- | --- | --- | --- |"]
    for s in sets:
        for group, g in summ.items():
            c = g["sets"].get(s, {})
            if not c:
                continue
            f = lambda k, sc=1: f"{sc * c[k]['mean']:.3f} ± {sc * c[k]['sd']:.3f}"
            lines.append(f"| {s} | {group} ({len(g['runs'])} seeds) | {f('median_xy_mm')} | "
                         f"{f('p95_xy_mm')} | {f('within_5mm', 100)} | {f('radial_bias_mm')} |")
    return "\n".join(lines)


def main(argv=None):
    from infra.files import write_json_atomic  # noqa: F401
    from infra.machine import environment_info
    from infra.processes import run_main
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bench", action="store_true", help="time augment on a 64-image batch")
    ap.add_argument("--score", action="store_true", help="score the runs -> out/augment.json")
    ap.add_argument("--data", type=Path, default=None)
    ap.add_argument("--runs", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=OUT_DIR / "augment.json")
    args = ap.parse_args(argv)
    if not (args.bench or args.score):
        ap.error("give --bench and/or --score")
    t_aug = t_step = None
    if args.bench:
        t_aug, t_step = bench(data_dir=args.data), step_time(data_dir=args.data)
        print(f"augment 64 images: {1000 * t_aug:.1f} ms; training step: {1000 * t_step:.1f} ms "
              f"({100 * t_aug / t_step:.1f} %)")
    if args.score:
        t0 = time.perf_counter()
        scores, sets, set_info, per = score_runs(args.runs, args.data)
        summ = summarise(scores, sets)
        rule = default_rule(summ)
        dep = summ["deployed"]["sets"]["hard"]["median_xy_mm"]["mean"]
        aug = rule and rule["augmented_mm"]
        report = {"command": "python augment.py --score" + (" --bench" if args.bench else ""),
                  "val_sets": set_info, "runs": scores, "summary": summ, "default_rule": rule,
                  "ops": {"probabilities": CAMERA, "exposure": EXPOSURE, "wb_gain": WB_GAIN,
                          "gamma": GAMMA, "blur_sigma_px": BLUR_SIGMA, "shot_a": SHOT_A,
                          "read_b": READ_B, "jpeg_quality": JPEG_Q, "shade_tilt": SHADE_TILT,
                          "shade_vignette": SHADE_VIGNETTE, "blob_dark": BLOB_DARK,
                          "blob_radius_px": BLOB_RADIUS, "blob_soft_px": BLOB_SOFT,
                          "blob_dist_px": BLOB_DIST, "rng": "numpy default_rng([seed, 7])"},
                  "per_image": {"file": Path(args.out).with_suffix(".npz").name,
                                "what": "<run>/<set>: the run's answers (x, y, folded yaw; "
                                        "NaN: none), true/<set>: the truth"},
                  "env": environment_info(1), "score_threads": 1,
                  "score_seconds": round(time.perf_counter() - t0, 1)}
        if t_aug is not None:
            report["bench"] = {"augment_64_ms": round(1000 * t_aug, 2),
                               "train_step_64_ms": round(1000 * t_step, 2),
                               "overhead": round(t_aug / t_step, 4)}
        elif args.out.exists():
            old = json.loads(args.out.read_text()).get("bench")
            if old:
                report["bench"] = old
        args.out.parent.mkdir(parents=True, exist_ok=True)
        from infra.files import save_npz_atomic
        save_npz_atomic(Path(args.out).with_suffix(".npz"), per)
        write_json_atomic(args.out, report)
        print(table(summ, sets))
        if rule:
            print(f"hard val median xy: augmented {aug:.3f} mm vs deployed {dep:.3f} mm "
                  f"({100 * (rule['ratio'] - 1):+.1f} %): "
                  f"{'qualifies' if rule['qualifies'] else 'does not qualify'} (10 % rule)")
        print(f"wrote {args.out}")


if __name__ == "__main__":
    from infra.processes import run_main
    run_main(main)
