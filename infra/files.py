"""Files written whole or not at all: every writer goes through a temporary sibling that is
renamed onto the destination only when complete, and removed on any exception (Ctrl-C and
SIGTERM included), so a killed step never leaves half a file; an OSError is one UserError
line. save_run writes a run directory's two files in the order that keeps metrics.json its
"complete" marker.
"""
import contextlib
import json
import os
from pathlib import Path

import numpy as np

from common import UserError, pose_metrics


def atomic_path(path):
    """A temporary sibling of path (same folder, same suffix): write there, then os.replace.
    The suffix is kept so writers that pick a format from it (savefig, np.save) still work."""
    path = Path(path)
    return path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")


def _discard(tmp):
    """Remove a temporary file if it is there; a failure to remove it must not mask the
    error that is being raised."""
    try:
        Path(tmp).unlink(missing_ok=True)
    except OSError:
        pass


@contextlib.contextmanager
def _replacing(path):
    """Yield a temporary sibling of path; rename it onto path when the block ends normally,
    remove it on any exception (Ctrl-C included) and re-raise, an OSError as one UserError
    line. The one mechanism behind atomic_write and atomic_open."""
    path = Path(path)
    tmp = atomic_path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        yield tmp
        os.replace(tmp, path)
    except BaseException as e:
        _discard(tmp)
        if isinstance(e, OSError):
            raise UserError(f"cannot write {path} ({e.strerror or e})") from None
        raise


def atomic_write(path, write):
    """Call write(tmp_path), then rename tmp_path onto path: a killed run never leaves half
    a file. On ANY exception (a full disk, a UnicodeEncodeError, Ctrl-C) the temporary file
    is removed and the exception re-raised; an OSError (an unwritable destination) becomes
    one UserError line instead of a traceback."""
    with _replacing(path) as tmp:
        write(tmp)


# Text is written as UTF-8; surrogateescape writes a file name that is not valid UTF-8
# (Python holds its undecodable bytes as lone surrogates) back as the bytes it came from.
TEXT_ENCODING = {"encoding": "utf-8", "errors": "surrogateescape"}


@contextlib.contextmanager
def atomic_open(path, mode="w"):
    """`with atomic_open(path) as f:` writes f under a temporary sibling name and renames it
    onto path when the block ends normally; on any exception in the block (or in opening,
    closing, renaming) the temporary file is removed and the exception re-raised, an OSError
    as one UserError line. For writers that stream: memory stays flat, and the destination
    either keeps its old content or holds the complete new one. Text mode is UTF-8 with
    surrogateescape and no newline translation (csv writes its own line ends)."""
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open writes ('w' or 'wb'), got mode {mode!r}")
    with _replacing(path) as tmp:
        with open(tmp, mode, **({} if mode == "wb" else {**TEXT_ENCODING, "newline": ""})) as f:
            yield f


def write_text_atomic(path, text):
    atomic_write(path, lambda tmp: tmp.write_text(text, **TEXT_ENCODING))


def write_json_atomic(path, obj):
    write_text_atomic(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


def save_figure_atomic(fig, path, dpi=110):
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=dpi, bbox_inches="tight"))


def save_npy_atomic(path, arr):
    atomic_write(path, lambda tmp: np.save(tmp, arr))


def save_npz_atomic(path, arrays):
    atomic_write(path, lambda tmp: np.savez_compressed(tmp, **arrays))


def save_run(run_dir, pred, true, info):
    """Score val predictions with pose_metrics and write the run's preds_val.npy (per-image
    [x, y, yaw], NaN = no detection) and metrics.json. Returns the metrics dict written."""
    run_dir = Path(run_dir)
    if run_dir.exists() and not run_dir.is_dir():
        raise UserError(f"--out {run_dir} is a file; a run is written into a directory")
    metrics = {**info, **pose_metrics(pred, true)}
    # metrics.json is the run's "complete" marker: drop the old one before touching the rest
    (run_dir / "metrics.json").unlink(missing_ok=True)
    save_npy_atomic(run_dir / "preds_val.npy", np.asarray(pred, dtype=np.float64))
    write_json_atomic(run_dir / "metrics.json", metrics)
    return metrics
