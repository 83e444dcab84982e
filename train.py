"""Step 3: train one head on one regime and score the FINAL epoch on val.

Targets are put on one scale: x and y divided by XY_RANGE land in [-1, 1] like sin 4yaw and
cos 4yaw; unscaled, a 0.075 m position error would weigh ~1000x less than a yaw error and
the net would learn yaw only. SmoothL1 (beta 0.1), AdamW 2e-3 with a per-step cosine
schedule, batch 64, 40 epochs, no augmentation (on purpose: a later augmentation result
needs this plain reference). Nothing is selected on val: picking the best val epoch and then
reporting val would leak the split we report on into the choice.

Reads  data/<regime>/{train,val}_*.npy (memory-mapped; each batch's indices are sorted so a
       random batch becomes forward reads through the file)
Writes runs/<regime>_<head>/final.pt      state_dict + the constructor arguments
       runs/<regime>_<head>/metrics.json  pose_metrics on val + run facts (seed, threads, ...)
       runs/<regime>_<head>/preds_val.npy per-image predicted pose [x, y, yaw] on val
Each file is written to a temporary name and renamed, so a killed run never leaves a
checkpoint that looks finished. A retrain deletes the run's now-stale ONNX export.

    python train.py --regime hard --head softargmax     # 40 epochs, 12-16 min on 2 cores
"""
import argparse
import os
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

from common import (REGIMES, atomic_write, RUNS_DIR, XY_RANGE, UserError, environment_info, labels_to_pose,
                    load_split, outputs_to_pose, pose_metrics, run_main, save_npy_atomic, to_nchw,
                    write_json_atomic)
from model import HEADS, build_model, default_args, n_params

THROTTLE_WARN = 0.20      # warn when an epoch runs this much slower than epoch 1


def to_input(images):
    """(B, H, W, 3) uint8 -> (B, 3, H, W) float32 tensor of raw pixels (common.to_nchw)."""
    return torch.from_numpy(to_nchw(images))


def to_target(labels):
    """Label rows -> the normalised regression target [x/R, y/R, sin4yaw, cos4yaw]."""
    t = np.asarray(labels, dtype=np.float32)[:, :4].copy()
    t[:, :2] /= XY_RANGE
    return torch.from_numpy(t)


@torch.no_grad()
def predict_outputs(model, images, batch=256):
    """Raw network outputs (N, 4) for an image array, in order, eval mode."""
    model.eval()
    outs = [model(to_input(images[i:i + batch])).numpy() for i in range(0, len(images), batch)]
    return np.concatenate(outs).astype(np.float64)


def train(regime, head, epochs=40, batch=64, lr=2e-3, seed=0, threads=None, n_train=None,
          data_dir=None, out_dir=None, progress=True):
    from tqdm import tqdm
    threads = threads or os.cpu_count()
    torch.set_num_threads(threads)
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    tr_img, tr_lab, meta = load_split(regime, "train", data_dir)
    va_img, va_lab, _ = load_split(regime, "val", data_dir)
    n = len(tr_img) if n_train is None else min(n_train, len(tr_img))
    targets = to_target(tr_lab[:n])

    args = default_args(head)
    model = build_model(head, **args)
    opt = torch.optim.AdamW(model.parameters(), lr=lr)
    steps_per_epoch = (n + batch - 1) // batch
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=epochs * steps_per_epoch)
    loss_fn = nn.SmoothL1Loss(beta=0.1)
    history, rates, warnings = [], [], []
    t_start = time.perf_counter()
    for epoch in range(1, epochs + 1):
        model.train()
        perm = rng.permutation(n)
        total, t0 = 0.0, time.perf_counter()
        bar = tqdm(range(steps_per_epoch), desc=f"epoch {epoch}/{epochs}", unit="batch",
                   disable=not progress, leave=False)
        for b in bar:
            idx = np.sort(perm[b * batch:(b + 1) * batch])
            x, y = to_input(tr_img[idx]), targets[idx]
            loss = loss_fn(model(x), y)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            total += loss.item() * len(idx)
        rate = n / (time.perf_counter() - t0)
        rates.append(rate)
        val_out = predict_outputs(model, va_img)
        val_loss = float(loss_fn(torch.from_numpy(val_out).float(), to_target(va_lab)))
        history.append({"epoch": epoch, "train_loss": total / n, "val_loss": val_loss,
                        "img_per_s": round(rate, 1)})
        msg = (f"epoch {epoch:3d}/{epochs}  train loss {total / n:.5f}  val loss {val_loss:.5f}"
               f"  {rate:6.0f} img/s")
        drop = 1 - rate / rates[0]
        if epoch > 1 and drop > THROTTLE_WARN:
            msg += (f"  WARNING: training throughput fell {100 * drop:.0f} % below epoch 1 "
                    f"({rates[0]:.0f} img/s): throttling or a competing process")
            warnings.append(msg)
        print(msg, flush=True)
    wall = time.perf_counter() - t_start

    # the final epoch's val outputs are the reported ones; nothing above looked at val to
    # choose weights
    pred = outputs_to_pose(val_out)
    metrics = pose_metrics(pred, labels_to_pose(va_lab))
    run = Path(out_dir) if out_dir else RUNS_DIR / f"{regime}_{head}"
    try:
        run.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"cannot create run dir {run} ({e.strerror or e})")
    # metrics.json marks a finished run: remove the old one first, so a run killed while
    # saving can never pair a new checkpoint with old metrics
    (run / "metrics.json").unlink(missing_ok=True)
    ckpt = {"head": head, "model_args": args, "state_dict": model.state_dict(),
            "regime": regime, "epochs": epochs, "seed": seed}
    atomic_write(run / "final.pt", lambda tmp: torch.save(ckpt, tmp))
    save_npy_atomic(run / "preds_val.npy", pred)
    info = {"method": f"cnn_{head}", "head": head, "regime": regime, "split": "val",
            **metrics, "params": n_params(model), "model_args": args, "epochs": epochs,
            "batch": batch, "lr": lr, "loss": "SmoothL1(beta=0.1)", "optimizer": "AdamW",
            "schedule": "cosine per step", "seed": seed, "n_train": n,
            "wall_time_s": round(wall, 1), "img_per_s_median": round(float(np.median(rates)), 1),
            "img_per_s_epoch1": round(rates[0], 1), "throughput_warnings": len(warnings),
            "data_seed": meta.get("seed"), "env": environment_info(threads), "history": history}
    write_json_atomic(run / "metrics.json", info)
    for stale in ("model.onnx", "onnx_report.json"):      # they describe the old weights
        (run / stale).unlink(missing_ok=True)
    return run, info


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--regime", required=True, choices=REGIMES)
    ap.add_argument("--head", required=True, choices=HEADS)
    ap.add_argument("--epochs", type=int, default=40)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: all cores)")
    ap.add_argument("--n-train", type=int, default=None, help="use only the first N train images")
    ap.add_argument("--data", type=Path, default=None, help="data root (default data/)")
    ap.add_argument("--out", type=Path, default=None, help="run dir (default runs/<regime>_<head>)")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    for name in ("epochs", "batch", "n_train", "threads"):
        v = getattr(args, name)
        if v is not None and v < 1:
            raise UserError(f"--{name.replace('_', '-')} must be at least 1, got {v}")
    run, m = train(args.regime, args.head, args.epochs, args.batch, args.lr, args.seed,
                   args.threads, args.n_train, args.data, args.out, not args.no_progress)
    print(f"{args.regime}/{args.head}: median xy {m['median_xy_mm']:.2f} mm, p95 "
          f"{m['p95_xy_mm']:.2f} mm, median yaw {m['median_yaw_deg']:.2f} deg, p95 "
          f"{m['p95_yaw_deg']:.2f} deg, detect {100 * m['detect_rate']:.1f} %  "
          f"({m['params']} params, {m['wall_time_s'] / 60:.1f} min) -> wrote {run}/")


if __name__ == "__main__":
    run_main(main)
