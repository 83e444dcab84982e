"""Where predict.py writes and what it keeps: --out to a descriptor or a file under /dev,
--min-score against the unrounded score, a --draw that cannot be written. Each test fails
on the code before its fix:

  * `--out /dev/stdout >> log` truncated log (the descriptor's file was reopened "wb"); now
    the records go through the descriptor already open, appended after what log held;
  * every path under /dev was written "directly": --out /dev/shm/x.jsonl, a regular file,
    skipped temp+rename; now only descriptor names and non-regular files are;
  * to_record compared the rounded score with --min-score (analyses/detection.py the unrounded one);
  * a --draw that is a dangling symlink was refused only after all the predicting.

    pytest -q tests/test_predict_outputs.py
"""
import json
import os
import subprocess
import sys
import uuid

import numpy as np
import pytest
from PIL import Image

from conftest import ROOT

PREDICT = ROOT / "predict.py"


def run(*args, ok=True, **kw):
    if "stdout" not in kw:
        kw["capture_output"] = True
    return subprocess.run([sys.executable, str(PREDICT), *map(str, args), "--no-progress"],
                          text=True, cwd=ROOT, timeout=300, check=ok, **kw)


@pytest.fixture
def greys(tmp_path):
    """Three flat grey images: cv-sat finds nothing in them, but writes one record each."""
    out = []
    for i in range(3):
        out.append(tmp_path / f"g{i}.png")
        Image.fromarray(np.full((128, 128, 3), 100 + i, np.uint8)).save(out[-1])
    return out


def test_out_descriptor_appends_to_the_shells_file(greys, tmp_path):
    """`predict.py --out /dev/fd/1 >> log` (and through a link -> /proc/self/fd/1, the
    shape of /dev/stdout, never the machine's own /dev/stdout): log keeps its old line."""
    link = tmp_path / "stdout"
    link.symlink_to("/proc/self/fd/1")
    for out in ("/dev/fd/1", link):
        log = tmp_path / "log"
        log.write_text("old line\n")
        with open(log, "a") as f:
            res = run(*greys, "--method", "cv-sat", "--out", out, stdout=f,
                      stderr=subprocess.PIPE)
        lines = log.read_text().splitlines()
        assert lines[0] == "old line" and len(lines) == 4, (out, lines)
        assert [json.loads(s)["input"] for s in lines[1:]] == [str(g) for g in greys]
        assert "file descriptor 1: written directly" in res.stderr
    assert link.is_symlink()


def test_out_fd_not_open_refused_up_front(greys):
    res = run(*greys, "--method", "cv-sat", "--out", "/dev/fd/9", ok=False)
    assert res.returncode == 2 and res.stderr.strip().splitlines() == [
        "error: --out /dev/fd/9: file descriptor 9 is not open"], res.stderr


@pytest.mark.skipif(not os.path.isdir("/dev/shm"), reason="no /dev/shm")
def test_out_regular_file_under_dev_is_replaced_atomically(greys):
    """A regular file under /dev (tmpfs /dev/shm) is written by temp+rename like any other:
    a new inode (the old code wrote into the old one), and no 'not a regular file'."""
    out = f"/dev/shm/predict_outputs_{uuid.uuid4().hex}.jsonl"
    try:
        with open(out, "w") as f:
            f.write("old\n")
        before = os.stat(out).st_ino
        res = run(*greys, "--method", "cv-sat", "--out", out)
        assert os.stat(out).st_ino != before
        assert len(open(out).read().splitlines()) == 3
        assert "not a regular file" not in res.stderr and "written directly" not in res.stderr
    finally:
        if os.path.exists(out):
            os.unlink(out)


def test_min_score_compares_the_unrounded_score():
    """Scores either side of min_score that round (4 places) to the other side."""
    from image_inputs import to_record
    pose = np.array([0.01, 0.02, 0.3])
    below = to_record("a", pose, 0.49996, min_score=0.49997)   # rounds to 0.5 >= 0.49997
    above = to_record("b", pose, 0.50004, min_score=0.50003)   # rounds to 0.5 < 0.50003
    assert not below["detected"] and below["score"] == 0.5
    assert above["detected"] and above["score"] == 0.5


def test_draw_dangling_symlink_refused_up_front(greys, tmp_path):
    d = tmp_path / "drawn"
    d.symlink_to(tmp_path / "nowhere")
    res = run(*greys, "--method", "cv-sat", "--draw", d, ok=False)
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1 and res.stdout == "", res.stderr
    assert "symlink" in lines[0] and "does not exist" in lines[0], lines
    assert d.is_symlink() and not (tmp_path / "nowhere").exists()
