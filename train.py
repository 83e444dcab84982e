"""Train one head on one regime and score the FINAL epoch on val.

Targets are put on one scale: x and y divided by XY_RANGE land in [-1, 1] like sin 4yaw and
cos 4yaw; unscaled, a 0.075 m position error would weigh ~1000x less than a yaw error and
the net would learn yaw only. SmoothL1 (beta 0.1), AdamW with a per-step cosine schedule,
no augmentation by default (on purpose: the field regime's randomisation is one augmentation
result, and it needs this plain reference); `--augment camera` applies augment.py's
camera-style photometric ops to each train batch (the camera augmentation study's recipe
deploy_aug). Nothing is selected on val: picking the best val epoch and then reporting val
would leak the split we report on into the choice.

Speed (the only change to the original training loop, and it changes no arithmetic that
matters): the first n_train images are decoded once into RAM as uint8 (12 000 images are 0.6 GB) instead
of being read from the memory-mapped file batch by batch, and model and input use the
channels_last memory format, which the CPU convolution kernels run faster. bf16 autocast is
an option, off by default. `analyses/bench_train.py` measures each against the original
training loop.

Every option is one field of TrainConfig below (its doc line is the --help text): the shared
ones in _Options, the head options derived from model.HEADS (each head config's fields marked
TRAIN_OPTION); the whole config is written into metrics.json and the checkpoint. A named
recipe (recipes.toml, read into methods.RECIPES: every ablation row, the deployed networks)
stands for its arguments:
`python train.py --recipe deploy --seed 1`.

Reads  data/<regime>/{train,val}_*.npy
Writes <run>/final.pt      state_dict + head + model_args + the whole TrainConfig
       <run>/metrics.json  pose_metrics on val + run facts (seed, threads, img/s, ...)
       <run>/preds_val.npy per-image predicted pose [x, y, yaw] on val
       <run> = common.run_dir(f"cnn_{head}", regime, tag) unless --out is given.
Each file is written to a temporary name and renamed, so a killed run never leaves a
checkpoint that looks finished. A retrain deletes the run's now-stale ONNX export.

    python train.py --regime hard --head softargmax     # 40 epochs on 12 000 (its time: runs/cnn_*/metrics.json wall_time_s)
    python train.py --recipe deploy --seed 1            # = the ablation's deployed row, seed 1
"""
import argparse
import dataclasses
import os
import sys
import time
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

import photometric
import regimes

from common import (DATASET_CAMERA, REGIMES, XY_RANGE, UserError, labels_to_pose, load_split,
                    outputs_to_pose, pose_metrics, run_dir)
from infra.files import atomic_write, save_npy_atomic, write_json_atomic
from infra.machine import environment_info
from infra.processes import run_main
from methods import RECIPES
from model import (HEADS, build_model, field_docs, load_checkpoint, model_args, n_params, predict_outputs,
                   to_input, to_target, train_options)

THROTTLE_WARN = 0.20      # warn when an epoch runs this much slower than epoch 1


@dataclass
class _Options:
    """The options every head shares (TrainConfig adds each head option of model.HEADS)."""
    regime: str = field(default="hard", metadata={"choices": REGIMES})
    """dataset regime under data/ to train and score on"""
    head: str = field(default="softargmax", metadata={"choices": tuple(HEADS)})
    """network head (model.HEADS)"""
    epochs: int = 40
    """passes over the training images; the final epoch is the one reported"""
    batch: int = 64
    """images per optimizer step"""
    lr: float = 2e-3
    """AdamW peak learning rate, cosine-annealed to 0 per step"""
    weight_decay: float = 0.01
    """AdamW decoupled weight decay (torch's default)"""
    seed: int = 0
    """torch and numpy seed: initial weights and batch order"""
    threads: int = 0
    """torch intra-op threads (0 = every core)"""
    n_train: int = 0
    """train on the first N images (0 = the regime's default size, 12 000, or all of a smaller
    set); a bigger set rendered with gen_dataset.py --n extends a smaller one"""
    channels_last: bool = True
    """channels_last memory format for model and input (same arithmetic, faster kernels)"""
    bf16: bool = False
    """bf16 autocast for forward and backward (weights and optimizer stay fp32)"""
    val_every: int = 5
    """print the val loss every N epochs (only printed: nothing is selected on it)"""
    data: str = ""
    """data root (default data/)"""
    out: str = ""
    """run directory (default common.run_dir(cnn_<head>, regime, tag))"""
    tag: str = ""
    """suffix of the default run directory, e.g. s1 or n24k"""
    progress: bool = True
    """progress bar per epoch (off when not a terminal)"""
    # last: added after the earlier runs were trained, so their recorded configs keep their
    # layout (a run without it recorded was trained with its default, no augmentation)
    augment: str = field(default="", metadata={"choices": tuple(photometric.AUGMENTS)})
    """photometric augmentation of each train batch ("" = none; "camera" = photometric.CAMERA:
    tone curve, exposure, white balance, blur, sensor noise, JPEG, shading, shadow blob;
    "wide" = photometric.WIDE: those + a filmic S-curve and desaturation); with --mix it is
    applied to the images of linear-response regimes only (the others carry a curve already)"""
    # added after the runs above: a run that does not record them had them off
    mix: str = ""
    """more train images from other regimes' train splits, "REGIME:N,REGIME:N" (their first N
    each), appended to this regime's first n_train; val stays this regime's"""
    raw_input: bool = False
    """feed the camera's pixels as they are, undecoded: the network must learn each tone curve
    it is shown, and so takes any camera's, an unknown one (responses.ESTIMATED_RESPONSE)
    included; loaders read it from the export (export_onnx.py) and skip the decoding"""
    init: str = ""
    """a run directory whose final.pt starts the weights (same head and head options): a
    fine-tune, recorded as such; "" = PyTorch's initialisation at --seed"""


# Head options: every head-config field model.py marks TRAIN_OPTION (model.train_options()),
# one option each, default None ("unset"), which keeps the head's own default; so a bool
# defaulting to True can be switched off (--no-<name>) and 0 can be given explicitly. They
# sit after n_train, where the hand-written fields stood, in the order the tracked runs
# recorded them (RECORDED_ORDER; an option added later goes after those), so the recorded
# config keeps its layout.
HEAD_OPTIONS = train_options()
RECORDED_ORDER = ("map_size", "keypoints", "coordconv")
HEAD_OPTION_NAMES = sorted(HEAD_OPTIONS, key=lambda k: RECORDED_ORDER.index(k)
                           if k in RECORDED_ORDER else len(RECORDED_ORDER))


def _head_option_doc(name):
    kind, doc, defaults = HEAD_OPTIONS[name]
    heads = ", ".join(f"{h} {d}" for h, d in defaults.items())
    return f"{doc} (unset = the head's default: {heads})"


class _Methods:
    def head_args(self):
        """The head's constructor arguments: the head options given that the head has."""
        given = {k: getattr(self, k) for k in HEAD_OPTION_NAMES if getattr(self, k) is not None}
        try:
            return model_args(self.head, **given)
        except ValueError as e:
            raise UserError(f"{e}: drop --{'/--'.join(k.replace('_', '-') for k in given)}")

    def run_path(self):
        return Path(self.out) if self.out else run_dir(f"cnn_{self.head}", self.regime,
                                                       self.tag or None)

    def validate(self):
        for name in ("epochs", "batch", "val_every"):
            if getattr(self, name) < 1:
                raise UserError(f"--{name.replace('_', '-')} must be at least 1, "
                                f"got {getattr(self, name)}")
        for name in ("threads", "n_train"):
            if getattr(self, name) < 0:
                raise UserError(f"--{name.replace('_', '-')} must be 0 (the default) or more, "
                                f"got {getattr(self, name)}")
        for name in HEAD_OPTION_NAMES:
            v = getattr(self, name)
            if HEAD_OPTIONS[name][0] is int and v is not None and v < 0:
                raise UserError(f"--{name.replace('_', '-')} must be 0 or more, got {v}")
        if not self.lr > 0:
            raise UserError(f"--lr must be positive, got {self.lr}")
        if self.augment and not self.mix and regimes.get(self.regime).response != "linear":
            # augment.py draws a camera over a linear render; these images have a camera's
            # curve already, and training decodes it afterwards
            raise UserError(f"--augment {self.augment} takes a linear-response regime; "
                            f"{self.regime}'s camera is {regimes.get(self.regime).response}")
        self.mix_sources()
        if self.mix and not self.raw_input:
            # decoded per source, a mix would need one response per image at predict time
            raise UserError("--mix needs --raw-input: the mixed regimes' cameras have different "
                            "curves, and a network that decodes takes one")
        if self.init and not (Path(self.init) / "final.pt").is_file():
            raise UserError(f"--init {self.init}: no final.pt there")
        args = self.head_args()
        try:
            build_model(self.head, **args)
        except ValueError as e:
            raise UserError(str(e))

    def mix_sources(self):
        """--mix as [(regime, n), ...] (one-line errors for a bad spec)."""
        out = []
        for part in filter(None, (p.strip() for p in self.mix.split(","))):
            name, _, n = part.partition(":")
            if name not in REGIMES or not n.isdigit() or int(n) < 1:
                raise UserError(f"--mix {self.mix!r}: give REGIME:N[,REGIME:N] with a regime of "
                                f"{', '.join(REGIMES)} and N >= 1 (got {part!r})")
            out.append((name, int(n)))
        return out


def _make_config():
    shared = [(f.name, f.type, f) for f in dataclasses.fields(_Options)]
    at = [n for n, _, _ in shared].index("n_train") + 1
    heads = [(name, typing.Optional[HEAD_OPTIONS[name][0]], field(default=None))
             for name in HEAD_OPTION_NAMES]
    return dataclasses.make_dataclass("TrainConfig", shared[:at] + heads + shared[at:],
                                      bases=(_Methods,))


TrainConfig = _make_config()
TrainConfig.__doc__ = """Every train.py option: _Options' fields plus model.py's head options
(its field docs are the --help texts); the whole config is written into metrics.json."""


def parse_config(argv=None):
    """argparse built from TrainConfig's fields: one declaration of every default. With
    --recipe KEY (methods.RECIPES) the recipe's arguments at --seed come first, so any other
    option given overrides them; with --help too, the expanded arguments are printed first."""
    given = list(sys.argv[1:] if argv is None else argv)
    argv = expand_recipe(given)
    help_flags = ("-h", "--help")
    if argv != given and any(a in help_flags for a in given):
        # the defaults below are train.py's own; say first what the recipe sets over them
        print("--recipe expands to: python train.py "
              + " ".join(a for a in argv if a not in help_flags) + "\n")
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--recipe", choices=tuple(RECIPES), default=None,
                    help="a named recipe of recipes.toml (methods.RECIPES: the ablation rows, "
                         "the deployed networks): its train.py arguments at --seed, tag included")
    docs = {**field_docs(_Options), **{k: _head_option_doc(k) for k in HEAD_OPTIONS}}
    hints = {**typing.get_type_hints(_Options), **{k: t for k, (t, _, _) in HEAD_OPTIONS.items()}}
    for f in dataclasses.fields(TrainConfig):
        flag, kind = "--" + f.name.replace("_", "-"), hints[f.name]
        if kind is bool:
            ap.add_argument(flag, action=argparse.BooleanOptionalAction, default=f.default,
                            help=docs[f.name])
        else:
            ap.add_argument(flag, type=kind, default=f.default, help=docs[f.name],
                            choices=f.metadata.get("choices"))
    opts = vars(ap.parse_args(argv))
    opts.pop("recipe")
    cfg = TrainConfig(**opts)
    cfg.validate()
    return cfg


def expand_recipe(argv):
    """argv with `--recipe KEY` replaced by the recipe's arguments at the --seed given (0 by
    default), placed first so that every other option given overrides them."""
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--recipe", default=None)
    pre.add_argument("--seed", type=int, default=0)
    known, rest = pre.parse_known_args(argv)
    if known.recipe is None:
        return argv
    if known.recipe not in RECIPES:
        raise UserError(f"unknown recipe {known.recipe!r} (recipes: {', '.join(RECIPES)})")
    return RECIPES[known.recipe].argv(known.seed) + rest


def train(cfg: TrainConfig):
    from tqdm import tqdm
    threads = cfg.threads or os.cpu_count()
    torch.set_num_threads(threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    data_dir = cfg.data or None
    # any camera: the network learns whichever camera drew its set (it takes no camera to
    # get wrong), and train and val come from the same set
    tr_img, tr_lab, meta = load_split(cfg.regime, "train", data_dir, camera=DATASET_CAMERA)
    va_img, va_lab, _ = load_split(cfg.regime, "val", data_dir, camera=DATASET_CAMERA)
    # never "all": data/<regime> may hold a bigger set rendered for another run, and a
    # default that followed it would silently change what the seed recipe trains on
    n = cfg.n_train or min(regimes.get(cfg.regime).n_train, len(tr_img))
    if n > len(tr_img):
        raise UserError(f"--n-train {n} but data/{cfg.regime} has {len(tr_img)} train images: "
                        f"run `python gen_dataset.py --regime {cfg.regime} --n {n}`")
    t_load = time.perf_counter()
    images = [np.ascontiguousarray(tr_img[:n])]        # decoded once: (n, H, W, 3) uint8 in RAM
    labels = [np.asarray(tr_lab[:n])]
    linear = [np.full(n, regimes.get(cfg.regime).response == "linear")]
    sources = {cfg.regime: n}
    for name, k in cfg.mix_sources():
        m_img, m_lab, _ = load_split(name, "train", data_dir, camera=DATASET_CAMERA)
        if k > len(m_img):
            raise UserError(f"--mix {name}:{k} but data/{name} has {len(m_img)} train images")
        images.append(np.ascontiguousarray(m_img[:k]))
        labels.append(np.asarray(m_lab[:k]))
        linear.append(np.full(k, regimes.get(name).response == "linear"))
        sources[name] = sources.get(name, 0) + k
    images, linear = np.concatenate(images), np.concatenate(linear)
    t_load = time.perf_counter() - t_load
    targets = to_target(np.concatenate(labels))
    n = len(images)
    va_target = to_target(va_lab)
    # the network sees linear intensity whatever camera drew the split: the regime's camera
    # response is decoded here as every consumer decodes it (model.to_input; linear for the
    # MuJoCo regimes, i.e. the raw pixels, bit for bit what every earlier run saw); a raw-input
    # network sees the pixels as they are
    response = "linear" if cfg.raw_input else regimes.get(cfg.regime).response

    args = cfg.head_args()
    model = build_model(cfg.head, **args)
    if cfg.init:
        # load_checkpoint: weights only (a checkpoint is data), a bad file one UserError
        start, ck = load_checkpoint(Path(cfg.init) / "final.pt")
        if ck.get("head") != cfg.head or ck.get("model_args") != args:
            raise UserError(f"--init {cfg.init}: its network ({ck.get('head')}, "
                            f"{ck.get('model_args')}) is not this one ({cfg.head}, {args})")
        model.load_state_dict(start.state_dict())
    if cfg.channels_last:
        model = model.to(memory_format=torch.channels_last)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps_per_epoch = (n + cfg.batch - 1) // cfg.batch
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=cfg.epochs * steps_per_epoch)
    loss_fn = nn.SmoothL1Loss(beta=0.1)
    # a head with its own training objective (the centre head's objectness term) says so
    head_loss = getattr(model, "train_loss", None)
    history, rates, warnings = [], [], []
    aug_rng = photometric.make_rng(cfg.seed) if cfg.augment else None
    t_start = time.perf_counter()
    for epoch in range(1, cfg.epochs + 1):
        model.train()
        perm = rng.permutation(n)
        total, t0 = 0.0, time.perf_counter()
        bar = tqdm(range(steps_per_epoch), desc=f"epoch {epoch}/{cfg.epochs}", unit="batch",
                   disable=not (cfg.progress and sys.stderr.isatty()), leave=False)
        for b in bar:
            # sorted: the original loop's order within a batch, so its batches hold the same images
            idx = np.sort(perm[b * cfg.batch:(b + 1) * cfg.batch])
            batch = images[idx]
            if aug_rng is not None:     # own stream: the batch order is the unaugmented run's
                if cfg.mix:             # a curve over a curve is no camera: linear sources only
                    lin = linear[idx]
                    if lin.any():
                        batch = batch.copy()
                        batch[lin] = photometric.augment(
                            batch[lin], aug_rng, targets[idx[lin], :2].numpy() * XY_RANGE,
                            photometric.AUGMENTS[cfg.augment])
                else:
                    batch = photometric.augment(batch, aug_rng, targets[idx, :2].numpy() * XY_RANGE,
                                                photometric.AUGMENTS[cfg.augment])
            x, y = to_input(batch, cfg.channels_last, response), targets[idx]
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=cfg.bf16):
                loss = head_loss(x, y, loss_fn) if head_loss else loss_fn(model(x).float(), y)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            total += loss.item() * len(idx)
        rate = n / (time.perf_counter() - t0)
        rates.append(rate)
        row = {"epoch": epoch, "train_loss": total / n, "img_per_s": round(rate, 1)}
        msg = f"epoch {epoch:3d}/{cfg.epochs}  train loss {total / n:.5f}"
        if epoch % cfg.val_every == 0 or epoch == cfg.epochs:
            val_out = predict_outputs(model, va_img, channels_last=cfg.channels_last,
                                      response=response)
            row["val_loss"] = float(loss_fn(torch.from_numpy(val_out).float(), va_target))
            msg += f"  val loss {row['val_loss']:.5f}"
        msg += f"  {rate:6.0f} img/s"
        drop = 1 - rate / rates[0]
        if epoch > 1 and drop > THROTTLE_WARN:
            msg += (f"  WARNING: training throughput fell {100 * drop:.0f} % below epoch 1 "
                    f"({rates[0]:.0f} img/s): throttling or a competing process")
            warnings.append(msg)
        history.append(row)
        print(msg, flush=True)
    wall = time.perf_counter() - t_start

    # the final epoch's val outputs are the reported ones; nothing above looked at val to
    # choose weights
    pred = outputs_to_pose(val_out)
    metrics = pose_metrics(pred, labels_to_pose(va_lab))
    run = cfg.run_path()
    try:
        run.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"cannot create run dir {run} ({e.strerror or e})")
    # metrics.json marks a finished run: remove the old one first, so a run killed while
    # saving can never pair a new checkpoint with old metrics
    (run / "metrics.json").unlink(missing_ok=True)
    config = dataclasses.asdict(cfg)
    # the checkpoint is stored in the default layout: loaders need not know the option
    model = model.to(memory_format=torch.contiguous_format)
    ckpt = {"head": cfg.head, "model_args": args, "state_dict": model.state_dict(),
            "regime": cfg.regime, "epochs": cfg.epochs, "seed": cfg.seed, "config": config}
    atomic_write(run / "final.pt", lambda tmp: torch.save(ckpt, tmp))
    save_npy_atomic(run / "preds_val.npy", pred)
    info = {"method": f"cnn_{cfg.head}", "head": cfg.head, "regime": cfg.regime, "split": "val",
            **metrics, "params": n_params(model), "model_args": args, "config": config,
            "epochs": cfg.epochs, "batch": cfg.batch, "lr": cfg.lr,
            "loss": "SmoothL1(beta=0.1)", "optimizer": "AdamW", "schedule": "cosine per step",
            "seed": cfg.seed, "n_train": n, "images_seen": n * cfg.epochs,
            **({"train_sources": sources} if cfg.mix else {}),
            **({"input": "raw"} if cfg.raw_input else {}),
            **({"init": str(cfg.init)} if cfg.init else {}),
            "wall_time_s": round(wall, 1), "load_time_s": round(t_load, 1),
            "img_per_s_median": round(float(np.median(rates)), 1),
            "img_per_s_epoch1": round(rates[0], 1), "throughput_warnings": len(warnings),
            "data_seed": meta.get("seed"), "env": environment_info(threads), "history": history}
    write_json_atomic(run / "metrics.json", info)
    for stale in ("model.onnx", "onnx_report.json"):      # they describe the old weights
        (run / stale).unlink(missing_ok=True)
    return run, info


def main(argv=None):
    cfg = parse_config(argv)
    run, m = train(cfg)
    print(f"{cfg.regime}/{cfg.head}: median xy {m['median_xy_mm']:.2f} mm, p95 "
          f"{m['p95_xy_mm']:.2f} mm, median yaw {m['median_yaw_deg']:.2f} deg, p95 "
          f"{m['p95_yaw_deg']:.2f} deg, detect {100 * m['detect_rate']:.1f} %  "
          f"({m['params']} params, {m['wall_time_s'] / 60:.1f} min, "
          f"{m['img_per_s_median']:.0f} img/s) -> wrote {run}/")


if __name__ == "__main__":
    run_main(main)
