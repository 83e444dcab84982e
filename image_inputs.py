"""predict.py's inputs, read without tracebacks: PNG/JPEG files, .npy arrays and directories
of them, checked cheaply first (a header, a .npy's shape and dtype) and decoded a batch at a
time.

  * PNG or JPEG, 128 x 128, RGB: an alpha channel is dropped (not composited), a palette
    expanded to its RGB colours; greyscale, other colour modes and 16-bit files are refused
    (which 8-bit values a 16-bit file stands for only its maker knows); a phone's MPO "JPEG"
    is read as its first frame
  * .npy (N, 128, 128, 3) uint8 RGB, C order, read row by row from the file (no memory map,
    whose touched pages would stay resident)
  * a directory: its *.png / *.jpg / *.jpeg / *.npy, sorted by name, dot-files (macOS `._x.png`
    resource forks, hidden files) skipped
Anything wrong is one UserError line naming the input (long names cut in the middle).

And what predict.py makes of an answer, shared with the analyses that run a method as it does
(analyses/camera_check.py, analyses/bench_v3.py): BATCH, the images decoded and predicted at
once; to_record, one answer's output record; default_min_score, --min-score's default.
"""
import json
import math
import warnings
from pathlib import Path

import numpy as np

import methods
from common import IMG, OUT_DIR, ROOT, YAW_PERIOD, UserError, fold_yaw

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
IMAGE_FORMATS = ("PNG", "JPEG", "MPO")   # MPO: a phone's "JPEG" (stereo/depth frames after
                                          # the first); read as JPEG, its first frame
GREY_MODES = ("1", "L", "LA", "La", "I", "I;16", "I;16B", "I;16L", "I;16N", "F")
DETECTION_JSON = OUT_DIR / "detection.json"   # the thresholds chosen on train
BATCH = 16     # images decoded and predicted at once; peak RSS is set by this, not by N
               # (ONNX Runtime at 256 holds ~480 MB; at 16 no slower, ~90 MB)


# --- looking at paths without tracebacks ------------------------------------------------------
def path_kind(p, label=None):
    """'dir', 'file', 'other' or None (absent) for a path; an OSError from stat (a name too
    long for the file system, a folder on the way that cannot be searched) is one line."""
    try:
        if p.is_dir():
            return "dir"
        if p.is_file():
            return "file"
        return "other" if p.exists() else None
    except OSError as e:
        raise UserError(f"{label or p}: cannot access ({e.strerror or type(e).__name__})") from None


def short(name, n=80):
    """A path for a message: very long names are cut in the middle, so the line stays one."""
    name = str(name)
    return name if len(name) <= n else f"{name[:n // 2 - 2]}...{name[-(n // 2 - 2):]}"


# --- reading inputs -------------------------------------------------------------------------
def list_folder(d, label):
    """A directory's input files (images and .npy), sorted by name, dot-files skipped."""
    try:
        entries = sorted(d.iterdir())
    except OSError as e:
        raise UserError(f"{short(label)}: cannot list directory "
                        f"({e.strerror or type(e).__name__})") from None
    files = [q for q in entries if not q.name.startswith(".")
             and q.suffix.lower() in IMAGE_SUFFIXES + (".npy",)
             and path_kind(q) == "file"]
    if not files:
        raise UserError(f"{short(label)}: directory holds no .png/.jpg/.jpeg/.npy inputs "
                        f"(names starting with a dot are skipped)")
    return [str(q) for q in files]


def expand_inputs(args):
    """Command-line INPUTs -> file paths (str) in order; a directory becomes its inputs."""
    paths = []
    for a in args:
        kind = path_kind(Path(a), short(a))
        if kind == "dir":
            paths += list_folder(Path(a), a)
        elif kind is None:
            raise UserError(f"{short(a)}: no such file")
        elif kind == "other":
            raise UserError(f"{short(a)}: not a regular file")
        else:
            paths.append(a)
    return paths


def is_npy(path):
    return str(path).lower().endswith(".npy")


def open_image(path):
    """PIL image opened lazily (the header only, no pixels decoded) and checked as far as a
    header allows: format, size, colour mode. The caller closes it."""
    from PIL import Image, UnidentifiedImageError
    try:
        with warnings.catch_warnings():  # a header claiming > MAX_IMAGE_PIXELS: an error here
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            im = Image.open(path)
    except UnidentifiedImageError:
        raise UserError(f"{short(path)}: not an image (expected a PNG or JPEG, or a .npy "
                        f"array)") from None
    except (Image.DecompressionBombError, Image.DecompressionBombWarning) as e:
        raise UserError(f"{short(path)}: header claims an image far too large to decode "
                        f"({str(e).split(',')[0]}), expected {IMG}x{IMG}") from None
    except (OSError, SyntaxError, ValueError) as e:
        raise UserError(f"{short(path)}: corrupt or unreadable image "
                        f"({str(e).strip()[:120] or type(e).__name__})") from None
    try:
        if im.format not in IMAGE_FORMATS:
            raise UserError(f"{short(path)}: {im.format} image, expected PNG or JPEG")
        if im.size != (IMG, IMG):
            raise UserError(f"{short(path)}: wrong size {im.size[0]}x{im.size[1]} px, "
                            f"expected {IMG}x{IMG}")
        if sixteen_bit(im):
            # PIL would keep only the high byte of RGB and refuse grey; which 8-bit values a
            # 16-bit file stands for (x 257, or 0..255 in a wide container, or linear) only
            # its maker knows, so both are refused alike
            raise UserError(f"{short(path)}: 16-bit image ({sixteen_bit(im)}), expected 8 "
                            f"bits per channel: convert it to 8-bit RGB first, choosing how "
                            f"its values map to 0..255")
        if im.mode in GREY_MODES:
            raise UserError(f"{short(path)}: greyscale image (mode {im.mode}), expected RGB: "
                            f"the cube is found by its colour")
        if im.mode not in ("RGB", "RGBA", "P"):
            raise UserError(f"{short(path)}: colour mode {im.mode}, expected RGB (or RGBA)")
    except BaseException:
        im.close()
        raise
    return im


def sixteen_bit(im):
    """The raw mode of an image stored at 16 bits per sample (PNG's RGB;16B, I;16B, ...),
    read from its header; None for an 8-bit one."""
    if im.mode.startswith("I;16"):
        return im.mode
    for t in getattr(im, "tile", None) or ():
        raw = t.args if isinstance(t.args, str) else (t.args[0] if t.args else "")
        if isinstance(raw, str) and ";16" in raw:
            return raw
    return None


def read_image(path):
    """One PNG/JPEG file -> (IMG, IMG, 3) uint8 RGB (decoded now), or UserError."""
    im = open_image(path)
    try:
        im.load()
        if im.mode == "P":                         # palette: expand to the colours it holds
            im = im.convert("RGBA" if "transparency" in im.info else "RGB")
        rgb = im.convert("RGB") if im.mode != "RGB" else im   # RGBA: alpha dropped
        arr = np.asarray(rgb, dtype=np.uint8)
    except UserError:
        raise
    except Exception as e:             # truncated data, a bad checksum, zlib errors, ...
        raise UserError(f"{short(path)}: corrupt or unreadable image "
                        f"({str(e).strip()[:120] or type(e).__name__})") from None
    finally:
        im.close()
    if arr.shape != (IMG, IMG, 3):               # belt and braces after the checks above
        raise UserError(f"{short(path)}: decoded to shape {arr.shape}, expected "
                        f"({IMG}, {IMG}, 3)")
    return arr


def check_npy(path):
    """A .npy file's header -> (number of images, byte offset of the data), or UserError.
    Only the header is read (np.load's memory map touches no pixel)."""
    try:
        arr = np.load(path, mmap_mode="r", allow_pickle=False)
    except (ValueError, OSError, EOFError) as e:
        raise UserError(f"{short(path)}: not a readable .npy array "
                        f"({str(e).strip()[:120]})") from None
    if not isinstance(arr, np.ndarray):
        raise UserError(f"{short(path)}: an .npz archive, expected a single .npy array")
    problems = []
    if arr.ndim != 4 or arr.shape[1:] != (IMG, IMG, 3):
        problems.append(f"wrong shape {arr.shape}, expected (N, {IMG}, {IMG}, 3)")
    if arr.dtype != np.uint8:
        problems.append(f"wrong dtype {arr.dtype}, expected uint8 (raw pixels 0..255)")
    if problems:
        raise UserError(f"{short(path)}: " + "; ".join(problems))
    if arr.shape[0] == 0:
        raise UserError(f"{short(path)}: holds no images (shape {arr.shape})")
    if not arr.flags.c_contiguous:
        raise UserError(f"{short(path)}: Fortran-order array, expected C order (save it as "
                        f"np.save(path, np.ascontiguousarray(a)))")
    n, offset = arr.shape[0], arr.offset
    del arr
    return n, offset


def check_inputs(paths):
    """Check every input cheaply, in order. Returns sources [(path, n_images, npy offset or
    None)]: nothing is decoded and nothing is kept but these numbers."""
    sources = []
    for p in paths:
        if is_npy(p):
            sources.append((p, *check_npy(p)))
        else:
            open_image(p).close()
            sources.append((p, 1, None))
    return sources


def read_npy_rows(path, offset, start, n):
    """Images start .. start + n of a checked .npy, read from the file (not a memory map,
    whose touched pages would stay in this process's resident memory)."""
    row = IMG * IMG * 3
    buf = bytearray(n * row)
    try:
        with open(path, "rb") as f:
            f.seek(offset + start * row)
            got = f.readinto(buf)
    except OSError as e:
        raise UserError(f"{short(path)}: cannot read ({e.strerror or e})") from None
    if got != len(buf):
        raise UserError(f"{short(path)}: file ends early (changed while being read?)")
    return np.frombuffer(buf, np.uint8).reshape(n, IMG, IMG, 3)


def batches(sources, size):
    """Yield (names, stems, images (B, IMG, IMG, 3) uint8) in input order, decoding one
    batch of `size` (BATCH) at a time; a stem names the input in --draw file names
    (`shot3`, `val_images_17`). A batch holds rows of one .npy, or consecutive image files,
    never both (so the network sees the same batches whatever else the call holds)."""
    run = []

    def files(run):
        for i in range(0, len(run), size):
            names = run[i:i + size]
            yield names, [Path(p).stem for p in names], np.stack([read_image(p) for p in names])

    for path, n, offset in sources:
        if offset is None:
            run.append(path)
            continue
        yield from files(run)
        run = []
        for i in range(0, n, size):
            m = min(size, n - i)
            js = range(i, i + m)
            yield ([f"{path}#{j}" for j in js], [f"{Path(path).stem}_{j}" for j in js],
                   read_npy_rows(path, offset, i, m))
    yield from files(run)


# --- what predict.py makes of an answer ---------------------------------------------------
def to_record(name, pose, score=1.0, min_score=0.0):
    """One (x, y, yaw_rad) row and its score -> output record. A NaN row (nothing found), or
    a score under min_score, is no detection: the file name, the score, `detected` false
    and a null pose."""
    raw = float(score) if np.isfinite(score) else 0.0
    score = round(raw, 4)         # for output only: analyses/detection.py compares the unrounded score
    if np.isnan(pose).any() or raw < min_score:
        return {"input": name, "x_m": None, "y_m": None, "yaw_deg": None, "score": score,
                "detected": False}
    yaw = round(math.degrees(float(fold_yaw(pose[2]))), 3)
    if yaw >= math.degrees(YAW_PERIOD):            # 89.9996 rounds to 90, which is 0
        yaw = 0.0
    return {"input": name, "x_m": round(float(pose[0]), 6), "y_m": round(float(pose[1]), 6),
            "yaw_deg": yaw, "score": score, "detected": True}


def default_min_score(name, model_path, path=DETECTION_JSON, verify=False):
    """--min-score's default: the threshold analyses/detection.py chose on train for this method
    (out/detection.json: the row of this model's run, else this predictor's first row, else
    that of the predictor it takes its threshold from, methods.Predictor.threshold_of -- the
    same network through another engine scores alike; a network's own score takes its own
    run's row only: one UserError without it); 0 for a method without a score of
    its own or that the table has no row of. verify (predict.py --verify): the rows that
    scored the network by v3's verification (their "verify" true), whose threshold is
    another scale's than the network's own score's."""
    if methods.predictor(name).scored is None:
        return 0.0
    try:
        rows = json.loads(Path(path).read_text())["rows"]
    except (OSError, ValueError, KeyError) as e:
        raise UserError(f"cannot read the detection thresholds from {short(path)} "
                        f"({type(e).__name__}): make them with `python analyses/detection.py --readme`, "
                        f"or give --min-score") from None
    p = methods.predictor(name)
    mine = [r for r in rows.values() if r.get("predictor") in (name, p.threshold_of)
            and bool(r.get("verify", False)) == bool(verify)]
    run = None
    if model_path is not None:
        try:
            run = Path(model_path).resolve().parent.relative_to(ROOT)
        except ValueError:
            run = None
    # the row of this model's run (torch's final.pt and onnx's model.onnx share it), else
    # the predictor's own first row, else the one it takes its threshold from
    own = [r for r in mine if r.get("model") and run is not None and Path(r["model"]).parent == run]
    if not own and not verify and any(r.get("model") for r in mine):
        # a network scores itself on its own scale: another network's threshold means nothing
        # for it (v3's verification, --verify, is one scale for every network)
        raise UserError(f"no threshold was chosen for {short(model_path) if model_path else name}'s "
                        f"own score (out/detection.json has none of its run): give --min-score, "
                        f"or --verify to score its answers by v3's checks")
    same = own or [r for r in mine if r.get("predictor") == name] or mine
    if not same:
        return 0.0           # a method analyses/detection.py does not score: every answer is kept
    return float(same[0]["threshold"])
