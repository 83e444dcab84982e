"""Predict the cube pose (x, y, yaw mod 90 deg) for new overhead images, one record per image.

Inputs (any mix, several per call, records come out in the order given; image_inputs.py):
  * PNG or JPEG files, 128 x 128, RGB. An alpha channel is dropped (not composited), a
    palette image is expanded to its RGB colours; greyscale (L, LA, 1, I, I;16) and other
    colour modes (CMYK, ...) are REFUSED: every method needs the three colour channels.
    16-bit files (PNG's RGB;16B, I;16) are refused alike, RGB or grey: which 8-bit values
    they stand for (x 257? 0..255 in a wide container? linear?) only their maker knows.
    JPEG is accepted, but its compression shifts pixels, so expect slightly worse poses; a
    phone's MPO "JPEG" (extra frames after the first) is read as its first frame.
  * a .npy array (N, 128, 128, 3) uint8 in RGB channel order (NOT OpenCV's BGR: an array
    from cv2.imread must be flipped with a[..., ::-1] first); record names are `path#index`.
  * a directory: its *.png / *.jpg / *.jpeg / *.npy files (not recursive), sorted by name;
    names starting with a dot (macOS `._x.png` resource forks, hidden files) are skipped.
Every input is checked cheaply before any model runs (it exists, its header says PNG/JPEG
128 x 128 in a colour mode, or .npy (N, 128, 128, 3) uint8); a bad one stops the call with
a one-line message and exit status 2. Images are then decoded and predicted a batch at a
time and each batch's records are written out at once, so memory stays flat in the number
of images. Output goes to a temporary file that is renamed onto --out (or copied to stdout)
only when every image is done: an error at any point (an image whose data turns out
corrupt, Ctrl-C) leaves no output at all, no partial file, no temporary file. An --out
symlink is followed (its target is replaced, the link kept); an --out that is not a regular
file (a FIFO, a terminal) gets the finished output written into it directly, and a
descriptor name (/dev/stdout, /dev/fd/N) through the open descriptor (`>> log` appends).

Methods (each one entry of methods.PREDICTORS: its loader (onnx's common.load_onnx, torch's
model.load_torch, a classical method's in its own file, the hybrid's baseline_v3.load_hybrid),
its model file, the run that holds it; the default model of a method is
methods.model_path(method, regime)):
  onnx    (default) the regime's deployed network through ONNX Runtime (no torch import):
          hard runs/cnn_softargmax_hard_deploy, field runs/cnn_centre_field_n24k, easy
          runs/cnn_softargmax_easy (methods.NETWORK_BY_REGIME)
  torch   the same network's final.pt, loaded with torch.load(weights_only=True)
  cv-sat  the saturation-mask baseline (v1.detect.detect(rgb, 'sat'))
  cv-v2   cv-sat plus the radial scale k read from runs/cv_v2_<R>/metrics.json
  cv-v3   the geometric baseline, v3.detect.detect_v3 (imported only when chosen)
  hybrid  the field network's answer refined by v3's fit (hybrid.py); where that fit
          diverges, v3's own candidate search answers, and where it finds nothing, the network
--regime R (default hard) picks the tracked run of onnx / torch / cv-v2; --model FILE
overrides it (for cv-v2 a metrics.json holding "k"). cv-sat and cv-v3 learn nothing.
--regime also names the camera: cv-v3, the hybrid and the networks (onnx, torch) decode
its response (regimes.Regime.response; pbr: sRGB) to linear intensity before fitting or
before the network (common.to_nchw: the networks were trained on MuJoCo's linear renders).
pbr is evaluation-only: onnx / torch / cv-v2 load hard's deployed network and k there
(methods.Predictor.source).
--camera FILE describes another camera (common.load_camera: width, height, fovy_deg or fx,
fy, cx, cy, camera_height_m, cube_half_m, response; --help prints the scene's): cv-v3 and
the hybrid fit with it; its response, if given, replaces the regime's for them and for
the networks ("estimate": the curve is unknown, v3 estimates a gamma per image,
v3.response.estimate_gamma; the networks decode a known curve only and refuse it). The
hybrid's network answer is carried to pixels through the scene's camera and back through
the file's. Every other method knows only the scene's camera and refuses a file that
differs in anything but the response (exit 2, naming the fields).

Output fields: input, x_m, y_m (metres, table frame), yaw_deg (folded into [0, 90)),
score (0..1: how sure the method is that a cube is there; methods.Predictor.scored: v1/v2
the blob's shape, v3 and the hybrid the fit's edge support on all four sides, outline and
residual, a network its own (its keypoint maps' peak, model.peak_score: the ONNX graph's
second output, at the network's speed), or with --verify v3's verification at its answer),
detected (score >= --min-score, default the method's threshold chosen on train -- the
--verify one with --verify --, out/detection.json; false when nothing was
found or the score is lower: the pose fields are then null, the file name and score kept).
x_m / y_m are rounded to 1 um and yaw_deg to 0.001 deg. JSON Lines (default) or CSV with a
header row (empty cells for null), UTF-8, to stdout or to --out. A one-line summary goes
to stderr. --draw DIR also writes every input as a PNG, upscaled 4x, with the predicted
top face of the cube (magenta square) and a yaw tick from its centre along the folded yaw
direction; an image without a detection is written with a red frame and nothing else.
The drawings are made in a temporary folder and moved into DIR only when every image is
done, so a call that fails leaves none.

Reads  the INPUT files; the chosen method's run under runs/ (or --model)
Writes stdout, or --out FILE; with --draw, DIR/<index>_<name>.png

    python predict.py data/hard/val_images.npy --out out/val_preds.jsonl
    python predict.py shots/ cube.png --method cv-v2 --format csv
    python predict.py shots/ --method cv-v3 --draw out/drawn
"""
import argparse
import csv
import io
import json
import math
import os
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import methods
from common import (DEFAULT_CAMERA, IMG, REGIMES, UserError, cube_corners, fold_yaw, load_camera,
                    project_points)
from image_inputs import (BATCH, batches, check_inputs, default_min_score, expand_inputs,
                          path_kind, short, to_record)
from infra.files import TEXT_ENCODING, atomic_open, atomic_write
from infra.processes import run_main

FORMATS = ("jsonl", "csv")
FIELDS = ("input", "x_m", "y_m", "yaw_deg", "score", "detected")
DEFAULT_REGIME = methods.PREDICT_REGIME         # whose tracked runs the default models are
DRAW_SCALE = 4                                   # --draw upscales each image 4x
DRAW_COLOUR, MISS_COLOUR = (255, 0, 255), (255, 0, 0)

# The --method names, their loaders, model files and the runs those live in are
# methods.PREDICTORS: one registry entry per method, nothing repeated here.
PREDICTORS = methods.PREDICTORS


def check_regime(regime):
    if regime not in REGIMES:
        raise UserError(f"unknown regime {regime!r} (choose from {', '.join(REGIMES)})")


def resolve_model(name, model, regime=DEFAULT_REGIME):
    """The model file --method name will load (None for cv-sat / cv-v3): --model, or the
    registry's default for the regime (methods.model_path); checked to exist."""
    check_regime(regime)
    p = methods.predictor(name)
    if p.model_file is None:
        if model is not None:
            raise UserError(f"--model is not used by --method {name} (it has no model file)")
        return None
    make = methods.make_command(name, regime)
    if model is not None:
        path = Path(model)
    else:
        method, run_regime, _ = p.source(regime)
        m = methods.METHODS[method]
        have = m.run_regimes()
        if run_regime not in have:
            steps = [m.command(run_regime)] + ([m.export_command(run_regime)]
                                               if p.made_by == "export" else [])
            raise UserError(f"no tracked {p.what} for regime {run_regime!r}: {method} has runs "
                            f"for {', '.join(have) or 'no regime'}; make one with "
                            + " then ".join(f"`{' '.join(c)}`" for c in steps)
                            + ", or pass --model")
        path = methods.model_path(name, regime)
    kind = path_kind(path, f"{p.what} {short(path)}")
    if kind is None:
        raise UserError(f"{p.what} {short(path)} not found: create it with `{make}`")
    if kind != "file":
        raise UserError(f"{p.what} {short(path)} is not a file: create it with `{make}`")
    return path


# --- records and output ---------------------------------------------------------------------
class RecordWriter:
    """Writes records to a text stream as they come: JSON Lines, or CSV with a header."""

    def __init__(self, f, fmt):
        self.f, self.fmt = f, fmt
        if fmt == "csv":
            self.csv = csv.writer(f, lineterminator="\n")
            self.csv.writerow(FIELDS)

    def write(self, records):
        if self.fmt == "jsonl":
            self.f.write("".join(json.dumps(r, allow_nan=False) + "\n" for r in records))
            return
        for r in records:
            self.csv.writerow(["" if r[k] is None else ("true" if r[k] else "false")
                               if k == "detected" else r[k] for k in FIELDS])


def stroke(img, a, b, colour, half_width=1.0):
    """Paint onto img (H, W, 3) every pixel whose centre lies within half_width px of the
    segment a-b (pixel-index coordinates (u, v)): a line centred on the exact geometry
    (PIL's lines floor their float end points and sit up to 2 px to one side)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    lo = np.maximum(np.floor(np.minimum(a, b) - half_width), 0).astype(int)
    hi = np.minimum(np.ceil(np.maximum(a, b) + half_width), img.shape[1::-1]).astype(int)
    if (hi <= lo).any():
        return
    uu, vv = np.meshgrid(np.arange(lo[0], hi[0]), np.arange(lo[1], hi[1]))
    p = np.stack([uu, vv], axis=-1).astype(float)
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    near = np.hypot(*np.moveaxis(p - (a + t[..., None] * ab), -1, 0)) <= half_width
    img[vv[near], uu[near]] = colour


def draw_pose(rgb, pose, scale=DRAW_SCALE, camera=DEFAULT_CAMERA):
    """An (IMG, IMG, 3) image upscaled `scale` x (each pixel a block) with the pose drawn on
    it: the cube's top face projected by common.project_points (the model's own geometry)
    as a 2-px magenta square, and a tick from the face's centre to the midpoint of the edge
    that the reported (folded) yaw points at. No pose (NaN): a red frame, nothing else."""
    img = np.repeat(np.repeat(np.asarray(rgb, np.uint8), scale, 0), scale, 1)
    if np.isnan(pose).any():
        img[:scale], img[-scale:], img[:, :scale], img[:, -scale:] = (MISS_COLOUR,) * 4
        return img
    x, y = float(pose[0]), float(pose[1])
    yaw = float(fold_yaw(pose[2]))                 # the yaw the record reports, in [0, 90)
    half = camera.cube_half_m
    top = cube_corners(x, y, yaw, half)[4:][[0, 1, 3, 2]]  # the top face, in polygon order
    centre = np.array([x, y, 2 * half])
    edge = centre + half * np.array([math.cos(yaw), math.sin(yaw), 0.0])
    # pixel-index coordinate c of the original is (c + 0.5) * scale - 0.5 once upscaled
    uv = (project_points(np.vstack([top, centre, edge]), camera) + 0.5) * scale - 0.5
    for j in range(4):
        stroke(img, uv[j], uv[(j + 1) % 4], DRAW_COLOUR)
    stroke(img, uv[4], uv[5], DRAW_COLOUR)
    return img


class Drawer:
    """--draw DIR: one PNG per input, DIR/<record index>_<input name>.png. They are written
    into a temporary folder (a hidden sibling of a new DIR, or hidden inside an existing
    one) and moved into DIR only by finish(), once every image is done; close() removes
    whatever is left, so a call that fails midway leaves no drawing behind."""

    def __init__(self, d, n, camera=DEFAULT_CAMERA):
        self.dir, self.k, self.width = d, 0, max(6, len(str(n - 1)))
        self.camera = camera
        self.existed = path_kind(d, f"--draw {short(d)}") == "dir"
        where = d if self.existed else d.parent
        try:
            self.tmp = Path(tempfile.mkdtemp(prefix=f".{d.name}.tmp", dir=where))
            mask = os.umask(0)
            os.umask(mask)
            os.chmod(self.tmp, 0o777 & ~mask)     # mkdtemp's 0700 would outlive the rename
        except OSError as e:
            raise UserError(f"--draw {short(d)}: cannot create ({e.strerror})") from None
        self.names = []

    def write(self, stems, images, poses):
        from PIL import Image
        for stem, im, pose in zip(stems, images, poses):
            drawn = Image.fromarray(draw_pose(im, pose, camera=self.camera))
            name = f"{self.k:0{self.width}d}_{stem}.png"
            try:
                drawn.save(self.tmp / name, format="PNG")
            except OSError as e:
                raise UserError(f"--draw {short(self.dir)}: cannot write {name} "
                                f"({e.strerror or e})") from None
            self.names.append(name)
            self.k += 1

    def finish(self):
        """Every drawing into DIR: the temporary folder renamed to DIR when DIR is new, else
        each file renamed into it (same file system: no copy)."""
        try:
            if not self.existed:
                os.rename(self.tmp, self.dir)
            else:
                for name in self.names:
                    os.replace(self.tmp / name, self.dir / name)
                self.tmp.rmdir()
        except OSError as e:
            raise UserError(f"--draw {short(self.dir)}: cannot move the drawings in "
                            f"({e.strerror or e})") from None

    def close(self):
        shutil.rmtree(self.tmp, ignore_errors=True)


def check_out(out, inputs):
    """Refuse an --out that cannot be written, before any work is done."""
    kind = path_kind(out, f"--out {short(out)}")
    if kind == "dir":
        raise UserError(f"--out {short(out)} is a directory, expected a file name")
    if path_kind(out.parent, f"--out {short(out)}") != "dir":
        raise UserError(f"--out {short(out)}: directory {short(out.parent)} does not exist")
    if kind is not None and any(Path(p).resolve() == out.resolve() for p in inputs):
        raise UserError(f"--out {short(out)} is also an INPUT: refusing to overwrite it")
    fd = descriptor_of(out)
    if fd is not None and fd[0] is None:
        try:
            os.fstat(fd[1])
        except OSError:
            raise UserError(f"--out {short(out)}: file descriptor {fd[1]} is not open") from None


def check_draw(d, inputs):
    """Refuse a --draw DIR that cannot be used, before any work is done."""
    kind = path_kind(d, f"--draw {short(d)}")
    if kind is None and d.is_symlink():
        raise UserError(f"--draw {short(d)} is a symlink to {short(os.readlink(d))}, which does "
                        f"not exist")
    if kind not in ("dir", None):
        raise UserError(f"--draw {short(d)} exists and is not a directory")
    if kind is None and path_kind(d.parent, f"--draw {short(d)}") != "dir":
        raise UserError(f"--draw {short(d)}: directory {short(d.parent)} does not exist")
    if kind == "dir" and any(Path(p).resolve().parent == d.resolve() for p in inputs):
        raise UserError(f"--draw {short(d)} holds INPUT files: drawings would mix with them; "
                        f"choose another directory")


def predict_stream(sources, predict, sink, drawer=None, progress=True, check_finite=False,
                   min_score=0.0):
    """Run `predict` (batch -> (poses, scores), a scored loader) over every input a batch at
    a time, handing each batch's records to sink(records) (and its drawings to drawer)
    before decoding the next; an answer scoring under min_score is no detection. Returns
    (images, detected, model seconds)."""
    from tqdm import tqdm
    n_total = sum(n for _, n, _ in sources)
    n = det = 0
    secs = 0.0
    with tqdm(total=n_total, unit="img", desc="predict", file=sys.stderr,
              disable=not progress or n_total <= BATCH) as bar:
        for names, stems, batch in batches(sources, BATCH):
            t0 = time.perf_counter()
            poses, scores = predict(batch)
            secs += time.perf_counter() - t0
            if check_finite and not np.isfinite(poses).all():
                bad = names[int(np.flatnonzero(~np.isfinite(poses).all(1))[0])]
                raise UserError(f"the network returned non-finite outputs (first at "
                                f"{short(bad)}): the model file is broken")
            records = [to_record(nm, p, sc, min_score) for nm, p, sc in zip(names, poses, scores)]
            sink(records)
            if drawer is not None:
                shown = np.array(poses, np.float64)
                shown[[not r["detected"] for r in records]] = np.nan
                drawer.write(stems, batch, shown)
            n += len(records)
            det += sum(r["detected"] for r in records)
            bar.update(len(batch))
    return n, det, secs


# a name for a file descriptor, not a file of its own: writing there must go to the open
# descriptor (`--out /dev/stdout >> log` appends), never reopen it (truncating) nor rename
# over it (orphaning the shell's copy, or replacing the system's link)
FD_NAME = re.compile(r"/dev/(?:(stdout)|(stderr)|fd/(\d+))|"
                     r"/proc/(self|thread-self|\d+)(?:/task/\d+)?/fd/(\d+)")


def descriptor_of(out):
    """(pid, fd) when --out is, or links to, a descriptor name (/dev/stdout, /dev/stderr,
    /dev/fd/N, /proc/*/fd/N); pid None for this process's own. None for anything else."""
    def match(path):
        m = FD_NAME.fullmatch(path)
        if m is None:
            return None
        if m[1] or m[2]:
            return None, 1 if m[1] else 2
        if m[3]:
            return None, int(m[3])
        own = m[4] in ("self", "thread-self") or int(m[4]) == os.getpid()
        return (None if own else int(m[4])), int(m[5])

    p = os.path.abspath(out)
    for _ in range(40):                              # the kernel's own limit on a link chain
        if (got := match(p)) is not None:
            return got
        head, name = os.path.split(p)
        head = os.path.realpath(head)                # /dev/fd/1 -> /proc/<pid>/fd/1
        p = os.path.join(head, name)
        if (got := match(p)) is not None:
            return got
        if not os.path.islink(p):
            return None
        p = os.path.normpath(os.path.join(head, os.readlink(p)))
    return None


def out_target(out):
    """Where --out is written and how: ("replace", path) for a regular file or a new name,
    through a symlink to the file it names (the link is kept); ("fd", (pid, fd)) for a
    descriptor name (descriptor_of), written through the descriptor already open; ("direct",
    path) for anything else that is not a regular file (a FIFO, a terminal, /dev/null),
    which cannot be replaced by a rename: the finished output is copied into it."""
    kind = path_kind(out, f"--out {short(out)}")          # follows a symlink
    fd = descriptor_of(out)
    if fd is not None:
        return "fd", fd
    if kind == "other":
        return "direct", Path(out)
    return "replace", Path(os.path.realpath(out))


def write_output(args, sources, predict, drawer, min_score=0.0):
    """Predict every input into --out (or stdout) and finish the drawings; the records are
    complete before anything reaches the destination; an answer scoring under min_score is
    no detection. Returns (n, detected, secs, what was written)."""
    def run(sink):
        out = predict_stream(sources, predict, sink, drawer, not args.no_progress,
                             check_finite=args.method in ("onnx", "torch"),
                             min_score=min_score)
        if drawer is not None:
            drawer.finish()                # before the records land: both or neither
        return out

    how, target = out_target(args.out) if args.out is not None else ("stdout", None)
    if how == "replace":
        with atomic_open(target) as f:           # ... then decoded and written per batch
            n, det, secs = run(RecordWriter(f, args.format).write)
        what = f"wrote {args.out}" + (f" (-> {target})" if target != args.out.absolute() else "")
        return n, det, secs, what
    # spooled to an anonymous file: an error midway writes nothing
    with tempfile.TemporaryFile() as raw:
        f = io.TextIOWrapper(raw, newline="", **TEXT_ENCODING)
        n, det, secs = run(RecordWriter(f, args.format).write)
        f.flush()
        if how == "stdout":
            copy_to_stdout(f.detach())
            return n, det, secs, "wrote stdout"
        copy_to_file(f.detach(), target, args.out, fd=how == "fd")
    if how == "fd":
        return n, det, secs, f"wrote {args.out} (file descriptor {target[1]}: written directly)"
    return n, det, secs, f"wrote {args.out} (not a regular file: written directly)"


def open_descriptor(target, label):
    """A binary writer on descriptor `target` = (pid, fd): this process's own fd duplicated
    (its offset and O_APPEND kept, as the shell opened it), another process's reopened for
    appending -- never truncated."""
    pid, fd = target
    try:
        if pid is None:
            for stream in (sys.stdout, sys.stderr):
                stream.flush()              # anything already buffered stays before the records
            return os.fdopen(os.dup(fd), "wb")
        return open(f"/proc/{pid}/fd/{fd}", "ab")
    except OSError as e:
        raise UserError(f"--out {short(label)}: cannot write ({e.strerror or e})") from None


def copy_to_file(f, target, label, fd=False):
    """Copy a finished spool file into a non-regular --out (a FIFO, a device), or with fd
    into the descriptor target = (pid, fd) names."""
    f.seek(0)
    try:
        with (open_descriptor(target, label) if fd else open(target, "wb")) as dst:
            shutil.copyfileobj(f, dst)
    except BrokenPipeError:
        pass                               # the reader left: as for stdout
    except OSError as e:
        raise UserError(f"--out {short(label)}: cannot write ({e.strerror or e})") from None


def copy_to_stdout(f):
    """Copy a finished spool file to stdout; a reader that left (`| head`) is fine."""
    f.seek(0)
    try:
        shutil.copyfileobj(f, sys.stdout.buffer)
        sys.stdout.buffer.flush()
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


def main(argv=None):
    t_start = time.perf_counter()
    cam = json.dumps(DEFAULT_CAMERA.as_dict())
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog=f".npy input is RGB channel order (N, {IMG}, {IMG}, 3) uint8, not OpenCV's BGR. "
               f"Geometry: every method assumes the scene's camera, straight down over the "
               f"table, and its cube: {cam}. Another camera: write it in that form (or with "
               f"fx, fy, cx, cy in px instead of fovy_deg; response linear, srgb, or estimate "
               f"(an unknown camera: v3 reads a power law's gamma from each image and fits "
               f"through it), or left out for the regime's) and pass "
               f"--camera FILE; cv-v3 and hybrid use it, the networks decode its response "
               f"(not estimate) and refuse any other difference, cv-sat and cv-v2 refuse one "
               f"that differs.")
    ap.add_argument("inputs", nargs="+", metavar="INPUT",
                    help=f"PNG/JPEG files, .npy arrays (N, {IMG}, {IMG}, 3) uint8 in RGB order, "
                         f"or directories of them (dot-files skipped)")
    ap.add_argument("--method", default="onnx", choices=list(PREDICTORS))
    ap.add_argument("--regime", default=DEFAULT_REGIME,
                    help=f"which regime's tracked run onnx/torch/cv-v2 load, and whose camera "
                         f"response cv-v3/hybrid/the networks decode ({', '.join(REGIMES)}; default "
                         f"{DEFAULT_REGIME})")
    ap.add_argument("--model", default=None,
                    help="model file instead of the tracked one: .onnx (onnx), .pt (torch), "
                         "metrics.json with k (cv-v2)")
    ap.add_argument("--camera", type=Path, default=None, metavar="FILE",
                    help=f"a JSON camera (see below; default: the scene's, "
                         f"{DEFAULT_CAMERA.camera_height_m:g} m high, {DEFAULT_CAMERA.fovy_deg:g} "
                         f"deg vertical FOV, a cube of half-edge {DEFAULT_CAMERA.cube_half_m:g} "
                         f"m): cv-v3 / hybrid fit with it")
    ap.add_argument("--format", default="jsonl", choices=FORMATS)
    ap.add_argument("--out", type=Path, default=None, help="output file (default stdout)")
    ap.add_argument("--draw", type=Path, default=None, metavar="DIR",
                    help="also write each input, 4x, with the predicted square and yaw tick")
    ap.add_argument("--min-score", type=float, default=None, metavar="S",
                    help="answers scoring under S (0..1) are `detected: false` (default: the "
                         "method's threshold chosen on train by analyses/detection.py, "
                         "out/detection.json)")
    ap.add_argument("--verify", action="store_true",
                    help="onnx/torch: score each answer by v3's verification at it (edge "
                         "support, outline) instead of the network's own score: slower, "
                         "fewer false detections; its own threshold (out/detection.json)")
    ap.add_argument("--threads", type=int, default=os.cpu_count(),
                    help="CPU threads for onnx/torch (default: all cores)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    if args.threads < 1:
        raise UserError(f"--threads must be at least 1, got {args.threads}")
    if args.min_score is not None and not 0.0 <= args.min_score <= 1.0:
        raise UserError(f"--min-score must be in [0, 1], got {args.min_score:g}")

    paths = expand_inputs(args.inputs)             # cheap checks first: errors come fast
    if args.out is not None:
        check_out(args.out, paths)
    if args.draw is not None:
        check_draw(args.draw, paths)
    camera = load_camera(args.camera) if args.camera is not None else None
    model_path = resolve_model(args.method, args.model, args.regime)
    sources = check_inputs(paths)                  # every input's header checked ...
    if args.verify and methods.predictor(args.method).verify is None:
        raise UserError(f"--verify is for the networks (onnx, torch): --method {args.method} "
                        f"scores its answers its own way")
    min_score = (default_min_score(args.method, model_path, verify=args.verify)
                 if args.min_score is None else args.min_score)
    predict = methods.predictor(args.method).load_scored(model_path, args.threads, args.regime,
                                                         camera, verify=args.verify)
    desc = getattr(predict, "description", args.method)
    drawer = None
    if args.draw is not None:
        drawer = Drawer(args.draw, sum(n for _, n, _ in sources), camera or DEFAULT_CAMERA)
    try:
        n, det, secs, dest = write_output(args, sources, predict, drawer, min_score)
    finally:
        if drawer is not None:
            drawer.close()
    if drawer is not None:
        dest += f", drew {drawer.k} to {args.draw}/"
    print(f"predict: {n} image{'s' * (n != 1)}, {desc}, {n / max(secs, 1e-9):.0f} img/s in "
          f"the model, {time.perf_counter() - t_start:.2f} s total, {det}/{n} detected "
          f"(score >= {min_score:.3f}) -> {dest} "
          f"({args.format})", file=sys.stderr)


if __name__ == "__main__":
    run_main(main)
