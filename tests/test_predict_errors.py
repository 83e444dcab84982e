"""predict.py's refusals and its writing, run as the user runs it: every bad input (a missing,
corrupt, oversized or wrongly shaped image or .npy, a missing or unsafe model, a name too
long, an unreadable folder) must give exit status 2, one stderr line naming the problem, no
stdout and no --out file (nor a temporary one) left behind; the atomic writers clean up on
any exception and write any file name's bytes, and Ctrl-C mid-stream leaves nothing. The
helpers and the rendered shots are tests/test_predict.py's.

    pytest -q tests/test_predict_errors.py
"""
import io
import json
import os
import shutil
import signal
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import methods
from common import IMG, UserError
from infra import files
from infra.processes import run_main
from test_predict import KEEP_ALL, PREDICT, run, shots  # noqa: F401  (shots: a fixture)

from conftest import ROOT  # noqa: E402  (the repo root, wherever this file lives)


# --- bad inputs: exit 2, one line naming the problem, nothing written -------------------------
def _png(p, size=(IMG, IMG), mode="RGB"):
    Image.new(mode, size).save(p)
    return p


def _bytes(p, data):
    p.write_bytes(data)
    return p


def _png_header(p, w, h):
    """A PNG holding only a header (IHDR) that claims w x h RGB pixels, and IEND."""
    def chunk(kind, data):
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data)))
    return _bytes(p, b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2,
                                                                        0, 0, 0))
                  + chunk(b"IEND", b""))


def _png_truncated(p):
    """A 128 x 128 PNG whose header is fine and whose pixel data is cut off: only decoding
    finds the problem."""
    noise = np.random.default_rng(1).integers(0, 256, (IMG, IMG, 3), dtype=np.uint8)
    buf = io.BytesIO()
    Image.fromarray(noise).save(buf, format="PNG")
    return _bytes(p, buf.getvalue()[:len(buf.getvalue()) // 2])


def _unsafe_pt(p):
    import torch
    from model import build_model
    torch.save(build_model("softargmax"), p)            # a whole pickled module, not weights
    return p


LONG = "x" * 300 + ".png"                                # longer than NAME_MAX (255)

BAD = {  # name: (make(tmp_path) -> extra argv, words the message must contain)
    "missing_file": (lambda t: [t / "nope.png"], ["nope.png", "no such file"]),
    "not_an_image": (lambda t: [_bytes(t / "notes.png", b"hello, not a picture\n")],
                     ["notes.png", "not an image"]),
    "wrong_size": (lambda t: [_png(t / "small.png", (64, 48))], ["64x48", "expected 128x128"]),
    "greyscale": (lambda t: [_png(t / "grey.png", mode="L")], ["grey.png", "greyscale"]),
    "name_too_long": (lambda t: [t / LONG], ["...xxxx", "xxxx.png: cannot access", "File name too long"]),
    "out_name_too_long": (lambda t: [_png(t / "a.png"), "--out", t / LONG],
                          ["--out", "File name too long"]),
    "model_name_too_long": (lambda t: [_png(t / "a.png"), "--model", t / LONG],
                            ["ONNX model", "File name too long"]),
    "bomb_header": (lambda t: [_png_header(t / "bomb.png", 20000, 20000)],
                    ["bomb.png", "too large", "expected 128x128"]),
    "bomb_warning_size": (lambda t: [_png_header(t / "big.png", 10000, 10000)],
                          ["big.png", "too large", "expected 128x128"]),
    "truncated_after_good": (lambda t: [_png(t / f"g{i}.png") for i in range(40)]
                             + [_png_truncated(t / "cut.png")], ["cut.png", "corrupt"]),
    "npy_dtype": (lambda t: [np.save(t / "f.npy", np.zeros((2, IMG, IMG, 3), np.float32))
                             or t / "f.npy"], ["f.npy", "dtype float32", "uint8"]),
    "npy_shape": (lambda t: [np.save(t / "s.npy", np.zeros((2, 64, 64, 3), np.uint8))
                             or t / "s.npy"],
                  ["s.npy", "shape (2, 64, 64, 3)", "(N, 128, 128, 3)"]),
    "npy_no_channels": (lambda t: [np.save(t / "c.npy", np.zeros((2, IMG, IMG), np.uint8))
                                   or t / "c.npy"], ["c.npy", "shape (2, 128, 128)"]),
    "npy_corrupt": (lambda t: [_bytes(t / "junk.npy", b"\x93NUMPY garbage")],
                    ["junk.npy", "not a readable .npy"]),
    "npy_fortran": (lambda t: [np.save(t / "F.npy", np.asfortranarray(
        np.zeros((2, IMG, IMG, 3), np.uint8))) or t / "F.npy"], ["F.npy", "Fortran"]),
    "bad_after_good": (lambda t: [_png(t / "good.png"), t / "missing.png"],
                       ["missing.png", "no such file"]),
    "onnx_missing": (lambda t: [_png(t / "a.png"), "--model", t / "none.onnx"],
                     ["none.onnx", "not found",
                      methods.make_command("onnx", "hard")]),
    "onnx_corrupt": (lambda t: [_png(t / "a.png"), "--model", _bytes(t / "m.onnx", b"x" * 99)],
                     ["m.onnx", methods.make_command("onnx", "hard")]),
    "pt_missing": (lambda t: [_png(t / "a.png"), "--method", "torch", "--model", t / "no.pt"],
                   ["no.pt", "not found", methods.make_command("torch", "hard")]),
    "pt_corrupt": (lambda t: [_png(t / "a.png"), "--method", "torch", "--model",
                              _bytes(t / "c.pt", b"PK\x03\x04 truncated")],
                   ["c.pt", methods.make_command("torch", "hard")]),
    "pt_unsafe": (lambda t: [_png(t / "a.png"), "--method", "torch", "--model",
                             _unsafe_pt(t / "u.pt")], ["refusing", "u.pt", "weights_only"]),
    "v2_metrics_missing": (lambda t: [_png(t / "a.png"), "--method", "cv-v2", "--model",
                                      t / "metrics.json"],
                           ["metrics.json", methods.make_command("cv-v2", "hard")]),
    "v2_metrics_no_k": (lambda t: [_png(t / "a.png"), "--method", "cv-v2", "--model",
                                   _bytes(t / "m.json", b'{"n": 3}')], ["m.json", '"k"']),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input(case, tmp_path):
    make, words = BAD[case]
    argv = make(tmp_path)
    if "--method" not in argv and "--model" not in argv:
        argv += ["--method", "cv-sat"]        # input cases: not hidden behind a missing model
    outdir = tmp_path / "out"
    outdir.mkdir()
    if "--out" not in argv:
        argv += ["--out", outdir / "preds.jsonl"]
    res = run(*argv, ok=False)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    for w in words:
        assert w in lines[0], f"{w!r} not in {lines[0]!r}"
    assert res.stdout == ""
    assert list(outdir.iterdir()) == []                  # no output, no temporary file
    assert not [p for p in tmp_path.iterdir() if ".tmp" in p.name]


def test_bad_input_leaves_stdout_empty(shots, tmp_path):
    res = run(*shots["pngs"], tmp_path / "gone.png", "--method", "cv-sat", ok=False)
    assert res.returncode == 2 and res.stdout == "" and "gone.png" in res.stderr
    # found only when decoding, after two batches were predicted: still nothing on stdout
    res = run(*shots["pngs"], _png_truncated(tmp_path / "cut.png"), "--method", "cv-sat",
              ok=False)
    assert res.returncode == 2 and res.stdout == "" and "cut.png" in res.stderr


def test_unreadable_folder_simulated(tmp_path, monkeypatch, capsys):
    """A folder whose listing fails (PermissionError from iterdir; simulated, since root
    reads through chmod 000): one line, exit 2."""
    import predict
    d = tmp_path / "locked"
    d.mkdir()
    real = Path.iterdir

    def iterdir(self):
        if self == d:
            raise PermissionError(13, "Permission denied", str(self))
        return real(self)
    monkeypatch.setattr(Path, "iterdir", iterdir)
    with pytest.raises(SystemExit) as e:
        run_main(lambda: predict.main([str(d), "--method", "cv-sat"]))
    err = capsys.readouterr()
    assert e.value.code == 2 and err.out == ""
    assert err.err.strip() == f"error: {d}: cannot list directory (Permission denied)"


def drop_dac_override():
    """preexec_fn for a child of root: remove CAP_DAC_OVERRIDE (1) and CAP_DAC_READ_SEARCH (2)
    from its capability bounding set (prctl PR_CAPBSET_DROP = 24), so that after exec it is
    root without the right to read through permissions, and chmod 000 holds for it as for
    anyone else. Root keeps CAP_SETPCAP in a container by default; without it, exit 97 and
    the test fails saying so."""
    import ctypes
    libc = ctypes.CDLL(None, use_errno=True)
    for cap in (1, 2):
        if libc.prctl(24, cap, 0, 0, 0) != 0:
            os._exit(97)


def test_unreadable_folder_real(tmp_path):
    """A real chmod 000 folder, also when the tests run as root (CI): predict.py is then
    started without the capabilities that let root read through it."""
    d = tmp_path / "locked"
    d.mkdir()
    _png(d / "a.png")
    d.chmod(0)
    try:
        res = subprocess.run([sys.executable, str(PREDICT), d, "--method", "cv-sat",
                              "--no-progress"], capture_output=True, text=True, cwd=ROOT,
                             timeout=120, preexec_fn=drop_dac_override if os.geteuid() == 0
                             else None)
    finally:
        d.chmod(0o755)
    assert res.returncode != 97, "could not drop CAP_DAC_OVERRIDE for the child (no CAP_SETPCAP)"
    assert res.returncode == 2 and res.stdout == "", res.stderr
    assert res.stderr.strip() == f"error: {d}: cannot list directory (Permission denied)"


# --- writing: atomic, any exception, any file name ---------------------------------------------
@pytest.mark.parametrize("exc", [KeyboardInterrupt, RuntimeError, UnicodeEncodeError])
def test_atomic_write_cleans_up_on_any_exception(tmp_path, exc):
    """Half-written temporary files go whatever the exception, the exception itself comes
    back unchanged, and what was at the destination before is kept."""
    dest = tmp_path / "out.txt"
    dest.write_text("old\n")

    def fail(tmp):
        Path(tmp).write_text("half")
        if exc is UnicodeEncodeError:
            "\udcff".encode("utf-8")              # what a non-UTF-8 file name used to raise
        raise exc("boom")
    with pytest.raises(exc):
        files.atomic_write(dest, fail)
    with pytest.raises(exc):
        with files.atomic_open(dest) as f:
            f.write("half")
            fail(files.atomic_path(dest))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]
    assert dest.read_text() == "old\n"


def test_atomic_write_oserror_is_one_line(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for write in (lambda: files.write_text_atomic(blocker / "sub" / "a.txt", "x"),
                  lambda: files.atomic_open(blocker / "a.txt").__enter__()):
        with pytest.raises(UserError, match="cannot write"):
            write()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_text_is_utf8_surrogateescape(tmp_path):
    """A str holding undecodable file-name bytes (as os.listdir returns them) is written
    back as those bytes, by both writers."""
    name = os.fsdecode(b"caf\xe9.png")                  # Latin-1 bytes, not UTF-8
    files.write_text_atomic(tmp_path / "a.txt", f"{name} ok \u00e9\n")
    with files.atomic_open(tmp_path / "b.txt") as f:
        f.write(f"{name} ok \u00e9\n")
    for p in ("a.txt", "b.txt"):
        assert (tmp_path / p).read_bytes() == b"caf\xe9.png ok \xc3\xa9\n"


@pytest.mark.parametrize("fmt", ["csv", "jsonl"])
def test_non_utf8_file_name(shots, tmp_path, fmt):
    """An input whose name is not valid UTF-8: a record like any other, to --out and to
    stdout, CSV keeping the name's own bytes; no crash, no .tmp file."""
    d = tmp_path / "in"
    d.mkdir()
    raw = os.fsencode(d) + b"/caf\xe9.png"
    shutil.copy(shots["pngs"][0], os.fsdecode(raw))
    out = tmp_path / f"p.{fmt}"
    res = run(os.fsdecode(raw), "--method", "cv-sat", "--format", fmt, "--out", out)
    assert res.returncode == 0
    data = out.read_bytes()
    if fmt == "csv":
        assert raw + b"," in data
    else:
        assert json.loads(data.decode().splitlines()[0])["input"] == os.fsdecode(raw)
    stdout = subprocess.run([sys.executable, str(PREDICT), os.fsdecode(raw), "--method",
                             "cv-sat", "--format", fmt, *KEEP_ALL, "--no-progress"],
                            capture_output=True,
                            cwd=ROOT, timeout=120, check=True).stdout
    assert stdout == data
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in", f"p.{fmt}"]


def test_ctrl_c_leaves_nothing(shots, tmp_path):
    """SIGINT while records are being streamed into the temporary --out file: exit 130,
    'interrupted', no output, no temporary file; the old --out content is kept."""
    big = tmp_path / "big.npy"
    np.save(big, np.tile(shots["images"], (80, 1, 1, 1)))        # 3 840 images, ~13 s of v3
    out = tmp_path / "preds.jsonl"
    out.write_text("old\n")
    # the child gets Ctrl-C's default disposition: a test run started in the background of a
    # non-interactive shell (nohup ... &) inherits SIGINT ignored, and Python then installs
    # no KeyboardInterrupt handler, so the signal would be dropped and the run complete
    p = subprocess.Popen([sys.executable, str(PREDICT), str(big), "--method", "cv-v3",
                          "--out", str(out), "--no-progress"], cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    t0 = time.time()
    # signal as soon as records are landing in the temporary file: mid-stream, by construction
    while not [q for q in tmp_path.iterdir() if ".tmp" in q.name and q.stat().st_size > 0]:
        assert p.poll() is None and time.time() - t0 < 60, "no temporary output appeared"
        time.sleep(0.02)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130 and err.strip().splitlines()[-1] == "interrupted", err
    assert sorted(q.name for q in tmp_path.iterdir()) == ["big.npy", "preds.jsonl"]
    assert out.read_text() == "old\n"
