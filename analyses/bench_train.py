"""Training throughput: the original training loop against each speed option, measured in one run.

A training step's speed depends on the machine and on whatever else shares it, so the
docs/reproduce.md quotes ratios to the original training loop measured here in interleaved
rounds (each setting takes its turn every round; a slow spell lands on all of them), never
absolute img/s compared across runs. The settings, all forward + backward + AdamW step at batch 64:
  seed        batches read from the memory-mapped file, NCHW fp32 (the original train.py)
  ram         images decoded once into RAM, NCHW fp32
  ram_cl      + channels_last memory format (train.py's default)
  ram_bf16    images in RAM, NCHW, bf16 autocast
  ram_cl_bf16 channels_last + bf16 autocast (what the ablation rows use)
for the seed recipe's 16 x 16 soft-argmax head and the 32 x 32 one.

Reads  data/<regime>/train_*.npy
Writes out/train_speed.json   per setting: median img/s over rounds, ratio to `seed`

    python analyses/bench_train.py
"""
import argparse
import os
import time

import numpy as np
import torch
import torch.nn as nn

import sys
from pathlib import Path

if not __package__:   # run as a file (python analyses/x.py): import from the repo root, not analyses/
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common import OUT_DIR, REGIMES, UserError, load_split, to_nchw
from infra.files import write_json_atomic
from infra.machine import environment_info
from infra.processes import run_main
from model import build_model, to_input, to_target

SETTINGS = ("seed", "ram", "ram_cl", "ram_bf16", "ram_cl_bf16")


def make_step(setting, map_size, mm_images, ram_images, targets, batch, rng):
    torch.manual_seed(0)
    model = build_model("softargmax", map_size=map_size)
    cl = "cl" in setting
    if cl:
        model = model.to(memory_format=torch.channels_last)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    loss_fn = nn.SmoothL1Loss(beta=0.1)
    model.train()

    def step():
        idx = np.sort(rng.choice(len(ram_images), batch, replace=False))
        if setting == "seed":
            x = torch.from_numpy(to_nchw(mm_images[idx]))   # the original per-batch read
        else:
            x = to_input(ram_images[idx], channels_last=cl)
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=setting.endswith("bf16")):
            out = model(x)
        loss = loss_fn(out.float(), targets[idx])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return step


def bench(regime, maps, steps, rounds, batch, threads, data_dir=None):
    torch.set_num_threads(threads)
    import regimes
    mm, labels, _ = load_split(regime, "train", data_dir)
    n = min(regimes.get(regime).n_train, len(mm))    # the default training set, not all of data/
    mm, labels = mm[:n], labels[:n]
    ram = np.ascontiguousarray(mm)
    targets = to_target(labels)
    rng = np.random.default_rng(0)
    fns = {(s, m): make_step(s, m, mm, ram, targets, batch, rng) for m in maps for s in SETTINGS}
    for fn in fns.values():                       # warm-up: allocator, kernels, bf16 packing
        for _ in range(3):
            fn()
    rates = {k: [] for k in fns}
    for r in range(rounds):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            for _ in range(steps):
                fn()
            rates[k].append(steps * batch / (time.perf_counter() - t0))
        print(f"round {r + 1}/{rounds}: " + ", ".join(
            f"{s}@{m}={rates[(s, m)][-1]:.0f}" for s, m in fns), flush=True)
    out = {}
    for m in maps:
        base = np.array(rates[("seed", m)])
        # the ratio is taken within each round, then the median over rounds: that is what
        # interleaving buys (a slow round slows the original loop and the setting alike)
        out[f"map{m}"] = {s: {"img_per_s_median": round(float(np.median(rates[(s, m)])), 1),
                              "img_per_s_rounds": [round(v, 1) for v in rates[(s, m)]],
                              "ratio_to_seed": round(float(np.median(
                                  np.array(rates[(s, m)]) / base)), 3)}
                          for s in SETTINGS}
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--regime", default="hard", choices=REGIMES)
    ap.add_argument("--steps", type=int, default=25, help="optimizer steps per setting per round")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--maps", type=int, nargs="+", default=[16, 32])
    ap.add_argument("--data", default=None)
    ap.add_argument("--out", default=str(OUT_DIR / "train_speed.json"))
    a = ap.parse_args(argv)
    if min(a.steps, a.rounds, a.batch, a.threads) < 1:
        raise UserError("--steps, --rounds, --batch and --threads must be at least 1")
    bad = [m for m in a.maps if m not in (16, 32)]
    if bad:
        raise UserError(f"--maps takes 16 and/or 32 (the soft-argmax map sides), got {bad}")
    res = bench(a.regime, a.maps, a.steps, a.rounds, a.batch, a.threads, a.data)
    report = {"regime": a.regime, "batch": a.batch, "steps_per_round": a.steps,
              "rounds": a.rounds, "env": environment_info(a.threads), **res}
    write_json_atomic(a.out, report)
    for m in a.maps:
        print(f"map {m}: " + ", ".join(f"{s} {v['img_per_s_median']:.0f} img/s "
                                       f"({v['ratio_to_seed']:.2f}x)"
                                       for s, v in res[f'map{m}'].items()))
    print(f"wrote {a.out}")


if __name__ == "__main__":
    run_main(main)
