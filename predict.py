"""Predict the cube pose (x, y, yaw mod 90 deg) for new overhead images, one record per image.

Inputs (any mix, several per call, records come out in the order given):
  * PNG or JPEG files, 128 x 128, RGB. An alpha channel is dropped (not composited), a
    palette image is expanded to its RGB colours; greyscale (L, LA, 1, I, I;16) and other
    colour modes (CMYK, ...) are REFUSED: every method needs the three colour channels.
    JPEG is accepted, but its compression shifts pixels, so expect slightly worse poses.
  * a directory: its *.png / *.jpg / *.jpeg files (not recursive), sorted by name;
  * a .npy array (N, 128, 128, 3) uint8, memory-mapped; record names are `path#index`.
Every input is read and checked before any model runs; a bad one stops the call with a
one-line message and exit status 2, and no output (file or stdout) is produced at all.

Methods:
  onnx    (default) runs/cnn_softargmax_hard/model.onnx through ONNX Runtime (no torch import)
  torch   runs/cnn_softargmax_hard/final.pt, loaded with torch.load(weights_only=True)
  cv-sat  the saturation-mask baseline (baseline_cv.detect(rgb, 'sat'))
  cv-v2   cv-sat plus the radial scale k read from runs/cv_v2_hard/metrics.json
  cv-v3   the geometric baseline, baseline_v3.detect_v3 (imported only when chosen)
--model overrides the file of onnx / torch / cv-v2 (for cv-v2 a metrics.json holding "k").

Output fields: input, x_m, y_m (metres, table frame), yaw_deg (folded into [0, 90)),
detected (false when a classical method finds nothing; the pose fields are then null).
x_m / y_m are rounded to 1 um and yaw_deg to 0.001 deg. JSON Lines (default) or CSV with a
header row (empty cells for null), to stdout or to --out, which is written under a
temporary name and renamed when complete. A one-line summary goes to stderr.

Reads  the INPUT files; runs/cnn_softargmax_hard/{model.onnx,final.pt} or
       runs/cv_v2_hard/metrics.json (or --model)
Writes stdout, or --out FILE

    python predict.py data/hard/val_images.npy --out out/val_preds.jsonl
    python predict.py shots/ cube.png --method cv-v2 --format csv
"""
import argparse
import csv
import io
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from common import (IMG, ONNX_INPUT, ONNX_OUTPUT, RUNS_DIR, YAW_PERIOD, UserError, fold_yaw,
                    ort_session, outputs_to_pose, run_main, to_nchw, write_text_atomic)

METHODS = ("onnx", "torch", "cv-sat", "cv-v2", "cv-v3")
FORMATS = ("jsonl", "csv")
FIELDS = ("input", "x_m", "y_m", "yaw_deg", "detected")
BATCH = 256
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
IMAGE_FORMATS = ("PNG", "JPEG")
GREY_MODES = ("1", "L", "LA", "La", "I", "I;16", "I;16B", "I;16L", "I;16N", "F")

DEFAULT_MODEL = {"onnx": RUNS_DIR / "cnn_softargmax_hard" / "model.onnx",
                 "torch": RUNS_DIR / "cnn_softargmax_hard" / "final.pt",
                 "cv-v2": RUNS_DIR / "cv_v2_hard" / "metrics.json"}
WHAT = {"onnx": "ONNX model", "torch": "checkpoint", "cv-v2": "calibration"}
MAKE = {"onnx": "python export_onnx.py --regime hard --head softargmax",
        "torch": "python train.py --regime hard --head softargmax",
        "cv-v2": "python baseline_v2.py --regime hard --method sat"}


# --- reading inputs -------------------------------------------------------------------------
def expand_inputs(args):
    """Command-line INPUTs -> file paths (str) in order; a directory becomes its images."""
    paths = []
    for a in args:
        p = Path(a)
        if p.is_dir():
            files = sorted(q for q in p.iterdir()
                           if q.is_file() and q.suffix.lower() in IMAGE_SUFFIXES)
            if not files:
                raise UserError(f"{a}: directory holds no .png/.jpg/.jpeg images")
            paths += [str(q) for q in files]
        elif not p.exists():
            raise UserError(f"{a}: no such file")
        elif not p.is_file():
            raise UserError(f"{a}: not a regular file")
        else:
            paths.append(a)
    return paths


def read_image(path):
    """One PNG/JPEG file -> (IMG, IMG, 3) uint8 RGB, or UserError saying what is wrong."""
    from PIL import Image, UnidentifiedImageError
    try:
        with Image.open(path) as im:
            if im.format not in IMAGE_FORMATS:
                raise UserError(f"{path}: {im.format} image, expected PNG or JPEG")
            if im.size != (IMG, IMG):
                raise UserError(f"{path}: wrong size {im.size[0]}x{im.size[1]} px, "
                                f"expected {IMG}x{IMG}")
            im.load()
            mode = im.mode
            if mode in GREY_MODES:
                raise UserError(f"{path}: greyscale image (mode {mode}), expected RGB: "
                                f"the cube is found by its colour")
            if mode == "P":                        # palette: expand to the colours it holds
                im = im.convert("RGBA" if "transparency" in im.info else "RGB")
            elif mode not in ("RGB", "RGBA"):
                raise UserError(f"{path}: colour mode {mode}, expected RGB (or RGBA)")
            rgb = im.convert("RGB") if im.mode != "RGB" else im   # RGBA: alpha dropped
            arr = np.asarray(rgb, dtype=np.uint8)
    except UnidentifiedImageError:
        raise UserError(f"{path}: not an image (expected a PNG or JPEG, or a .npy array)")
    except (OSError, SyntaxError, ValueError) as e:
        raise UserError(f"{path}: corrupt or unreadable image ({str(e).strip()[:120]})")
    if arr.shape != (IMG, IMG, 3):               # belt and braces after the checks above
        raise UserError(f"{path}: decoded to shape {arr.shape}, expected ({IMG}, {IMG}, 3)")
    return arr


def read_npy(path):
    """A .npy file -> memory-mapped (N, IMG, IMG, 3) uint8 array, or UserError."""
    try:
        arr = np.load(path, mmap_mode="r", allow_pickle=False)
    except (ValueError, OSError, EOFError) as e:
        raise UserError(f"{path}: not a readable .npy array ({str(e).strip()[:120]})")
    if not isinstance(arr, np.ndarray):
        raise UserError(f"{path}: an .npz archive, expected a single .npy array")
    problems = []
    if arr.ndim != 4 or arr.shape[1:] != (IMG, IMG, 3):
        problems.append(f"wrong shape {arr.shape}, expected (N, {IMG}, {IMG}, 3)")
    if arr.dtype != np.uint8:
        problems.append(f"wrong dtype {arr.dtype}, expected uint8 (raw pixels 0..255)")
    if problems:
        raise UserError(f"{path}: " + "; ".join(problems))
    if arr.shape[0] == 0:
        raise UserError(f"{path}: holds no images (shape {arr.shape})")
    return arr


def load_inputs(paths):
    """Read and check every input. Returns chunks [(names, images (n, IMG, IMG, 3) uint8)]
    in input order: each .npy is one chunk, runs of consecutive image files another."""
    chunks, names, imgs = [], [], []
    for p in paths:
        if p.lower().endswith(".npy"):
            if imgs:
                chunks.append((names, np.stack(imgs)))
                names, imgs = [], []
            arr = read_npy(p)
            chunks.append(([f"{p}#{i}" for i in range(len(arr))], arr))
        else:
            imgs.append(read_image(p))
            names.append(p)
    if imgs:
        chunks.append((names, np.stack(imgs)))
    return chunks


# --- the methods: each returns predict(batch (B, IMG, IMG, 3) uint8) -> (B, 3) [x, y, yaw]
def require_file(path, what, method):
    if not path.exists():
        raise UserError(f"{what} {path} not found: create it with `{MAKE[method]}`")
    if not path.is_file():
        raise UserError(f"{what} {path} is not a file: create it with `{MAKE[method]}`")


def load_onnx(path, threads):
    sess = ort_session(path, threads, MAKE["onnx"])
    ins, outs = sess.get_inputs(), sess.get_outputs()
    if ([i.name for i in ins] != [ONNX_INPUT] or ONNX_OUTPUT not in [o.name for o in outs]
            or list(ins[0].shape[1:]) != [3, IMG, IMG]):
        raise UserError(f"{path} is not a cube-pose export (inputs "
                        f"{[(i.name, i.shape) for i in ins]}; want {ONNX_INPUT!r} "
                        f"(B, 3, {IMG}, {IMG}) -> {ONNX_OUTPUT!r}): re-create it with "
                        f"`{MAKE['onnx']}`")

    def predict(batch):
        out = sess.run([ONNX_OUTPUT], {ONNX_INPUT: to_nchw(batch)})[0]
        if out.shape != (len(batch), 4):
            raise UserError(f"{path} returned outputs of shape {out.shape}, expected "
                            f"({len(batch)}, 4): re-create it with `{MAKE['onnx']}`")
        return outputs_to_pose(out)
    return predict


def load_torch(path, threads):
    import torch
    from model import load_checkpoint
    from train import to_input
    torch.set_num_threads(threads)
    try:
        model, ck = load_checkpoint(path)      # torch.load(weights_only=True)
    except UserError as e:
        raise UserError(f"{e}; re-create it with `{MAKE['torch']}`") from None
    img = ck.get("model_args", {}).get("img", IMG)
    if img != IMG:
        raise UserError(f"checkpoint {path} was built for {img} px images, expected {IMG}")

    def predict(batch):
        with torch.inference_mode():
            return outputs_to_pose(model(to_input(batch)).numpy())
    return predict


def cv_predictor(detect_one):
    """Wrap a per-image detector returning (x, y, yaw) or None into a batch predictor;
    no detection (or a non-finite answer) is a NaN row."""
    def predict(batch):
        out = np.full((len(batch), 3), np.nan)
        for i in range(len(batch)):
            d = detect_one(np.ascontiguousarray(batch[i]))
            if d is not None and np.all(np.isfinite(d)):
                out[i] = d
        return out
    return predict


def load_cv_sat():
    import cv2
    from baseline_cv import detect_pose
    cv2.setNumThreads(1)          # 128 px images: one thread per image is fastest
    return lambda rgb: detect_pose(rgb, "sat")


def read_k(path):
    try:
        k = json.loads(path.read_text())["k"]
    except (ValueError, KeyError, TypeError, OSError) as e:
        raise UserError(f"cannot read the radial scale \"k\" from {path} ({type(e).__name__}: "
                        f"{str(e)[:80]}): re-create it with `{MAKE['cv-v2']}`")
    if isinstance(k, bool) or not isinstance(k, (int, float)) or not math.isfinite(k) or k <= 0:
        raise UserError(f"{path}: \"k\" = {k!r} is not a positive number: re-create it with "
                        f"`{MAKE['cv-v2']}`")
    return float(k)


def load_cv_v3():
    import cv2
    from baseline_v3 import detect_v3
    cv2.setNumThreads(1)          # as for cv-sat: one thread per 128 px image
    return detect_v3


def resolve_model(method, model):
    """The model file a method will load (None for cv-sat / cv-v3), checked to exist."""
    if method not in DEFAULT_MODEL:
        if model is not None:
            raise UserError(f"--model is not used by --method {method} (it has no model file)")
        return None
    path = Path(model) if model is not None else DEFAULT_MODEL[method]
    require_file(path, WHAT[method], method)
    return path


def make_predictor(method, path, threads):
    """(predict, description) for one method, its model loaded once; `path` comes from
    resolve_model, which has already checked that the file exists."""
    if method == "onnx":
        return load_onnx(path, threads), f"onnx {path}"
    if method == "torch":
        return load_torch(path, threads), f"torch {path}"
    if method == "cv-sat":
        return cv_predictor(load_cv_sat()), "cv-sat"
    if method == "cv-v2":
        k = read_k(path)
        from baseline_v2 import apply_radial_scale
        sat = cv_predictor(load_cv_sat())
        return (lambda batch: apply_radial_scale(sat(batch), k)), f"cv-v2 (k = {k:.4f})"
    if method == "cv-v3":
        return cv_predictor(load_cv_v3()), "cv-v3"
    raise UserError(f"unknown method {method!r} (choose from {', '.join(METHODS)})")


# --- records and output ---------------------------------------------------------------------
def to_record(name, pose):
    """One (x, y, yaw_rad) row -> output record; a NaN row is a failed detection."""
    if np.isnan(pose).any():
        return {"input": name, "x_m": None, "y_m": None, "yaw_deg": None, "detected": False}
    yaw = round(math.degrees(float(fold_yaw(pose[2]))), 3)
    if yaw >= math.degrees(YAW_PERIOD):            # 89.9996 rounds to 90, which is 0
        yaw = 0.0
    return {"input": name, "x_m": round(float(pose[0]), 6), "y_m": round(float(pose[1]), 6),
            "yaw_deg": yaw, "detected": True}


def format_records(records, fmt):
    if fmt == "jsonl":
        return "".join(json.dumps(r, allow_nan=False) + "\n" for r in records)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(FIELDS)
    for r in records:
        w.writerow(["" if r[f] is None else ("true" if r[f] else "false") if f == "detected"
                    else r[f] for f in FIELDS])
    return buf.getvalue()


def check_out(out, inputs):
    """Refuse an --out that cannot be written, before any work is done."""
    if out.is_dir():
        raise UserError(f"--out {out} is a directory, expected a file name")
    if not out.parent.is_dir():
        raise UserError(f"--out {out}: directory {out.parent} does not exist")
    if any(Path(p).resolve() == out.resolve() for p in inputs):
        raise UserError(f"--out {out} is also an INPUT: refusing to overwrite it")


def predict_all(chunks, predict, progress=True, check_finite=False):
    """Run `predict` over every chunk in batches of BATCH. Returns (records, model seconds)."""
    from tqdm import tqdm
    n = sum(len(names) for names, _ in chunks)
    records, secs = [], 0.0
    with tqdm(total=n, unit="img", desc="predict", disable=not progress or n <= BATCH,
              file=sys.stderr) as bar:
        for names, images in chunks:
            for i in range(0, len(names), BATCH):
                batch = np.asarray(images[i:i + BATCH])
                t0 = time.perf_counter()
                poses = predict(batch)
                secs += time.perf_counter() - t0
                if check_finite and not np.isfinite(poses).all():
                    bad = names[i + int(np.flatnonzero(~np.isfinite(poses).all(1))[0])]
                    raise UserError(f"the network returned non-finite outputs (first at "
                                    f"{bad}): the model file is broken")
                records += [to_record(nm, p) for nm, p in zip(names[i:i + BATCH], poses)]
                bar.update(len(batch))
    return records, secs


def main(argv=None):
    t_start = time.perf_counter()
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("inputs", nargs="+", metavar="INPUT",
                    help=f"PNG/JPEG files, directories of them, or .npy (N, {IMG}, {IMG}, 3) uint8")
    ap.add_argument("--method", default="onnx", choices=METHODS)
    ap.add_argument("--model", default=None,
                    help="model file: .onnx (onnx), .pt (torch), metrics.json with k (cv-v2)")
    ap.add_argument("--format", default="jsonl", choices=FORMATS)
    ap.add_argument("--out", type=Path, default=None, help="output file (default stdout)")
    ap.add_argument("--threads", type=int, default=os.cpu_count(),
                    help="CPU threads for onnx/torch (default: all cores)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    if args.threads < 1:
        raise UserError(f"--threads must be at least 1, got {args.threads}")

    paths = expand_inputs(args.inputs)             # cheap checks first: errors come fast
    if args.out is not None:
        check_out(args.out, paths)
    model_path = resolve_model(args.method, args.model)
    chunks = load_inputs(paths)                    # every input read and checked ...
    predict, desc = make_predictor(args.method, model_path, args.threads)   # ... then the model
    records, secs = predict_all(chunks, predict, not args.no_progress,
                                check_finite=args.method in ("onnx", "torch"))
    text = format_records(records, args.format)
    if args.out is not None:
        write_text_atomic(args.out, text)
        dest = f"wrote {args.out}"
    else:
        try:
            sys.stdout.write(text)
            sys.stdout.flush()
        except BrokenPipeError:                    # e.g. `| head`: the reader left, fine
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        dest = "wrote stdout"
    n, det = len(records), sum(r["detected"] for r in records)
    print(f"predict: {n} image{'s' * (n != 1)}, {desc}, {n / max(secs, 1e-9):.0f} img/s in "
          f"the model, {time.perf_counter() - t_start:.2f} s total, {det}/{n} detected -> {dest} "
          f"({args.format})", file=sys.stderr)


if __name__ == "__main__":
    run_main(main)
