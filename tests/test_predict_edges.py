"""predict.py's edge cases (image formats, --draw, --out targets), each run as the user runs it (a
subprocess on files in tmp_path), each failing on the behaviour before the fix:

  * 16-bit PNGs: RGB was cut to its high byte and predicted, grey refused as greyscale;
    now both are refused by the same one-line 16-bit message (exit 2);
  * --draw with a later image that fails: drawings of the earlier batches were left in DIR;
    now none is, and no temporary folder either (DIR new or existing);
  * --out onto a FIFO, /dev/stdout or a symlink: the rename replaced them with a regular
    file; now a FIFO and /dev/stdout receive the output directly, a symlink's target is
    written and the link kept;
  * a phone's MPO "JPEG" was refused; now its first frame is read, as a JPEG of that frame.

    pytest -q tests/test_predict_edges.py
"""
import json
import os
import subprocess
import sys
import threading

import numpy as np
import pytest
from PIL import Image

from conftest import ROOT

PREDICT = ROOT / "predict.py"
POSES = [(0.0, 0.0, 0.3), (0.05, -0.03, 0.7), (-0.06, 0.04, 1.3), (0.02, 0.065, 2.0)]


def run(*args, ok=True, **kw):
    return subprocess.run([sys.executable, str(PREDICT), *map(str, args), "--no-progress"],
                          capture_output=True, text=True, cwd=ROOT, timeout=300, check=ok, **kw)


def one_error_line(res):
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    return lines[0]


@pytest.fixture(scope="module")
def images():
    from gen_dataset import Scene, sample_appearance
    scene = Scene()
    try:
        scene.set_appearance(*sample_appearance(None, "easy"))
        return np.stack([scene.render(*p).copy() for p in POSES])
    finally:
        scene.close()


def pngs(d, images, n):
    out = []
    for i in range(n):
        out.append(d / f"s{i:02d}.png")
        Image.fromarray(images[i % len(images)]).save(out[-1])
    return out


# --- 16-bit input ---------------------------------------------------------------------------------
def test_16_bit_rgb_and_grey_refused_alike(images, tmp_path):
    import cv2
    rgb16 = images[0].astype(np.uint16) * 257            # the 8-bit image, exactly, at 16 bits
    cv2.imwrite(str(tmp_path / "rgb16.png"), rgb16[..., ::-1])
    cv2.imwrite(str(tmp_path / "grey16.png"), rgb16[..., 0])
    assert Image.open(tmp_path / "rgb16.png").mode == "RGB"   # what PIL calls it: 8-bit RGB
    msgs = {}
    for name in ("rgb16.png", "grey16.png"):
        res = run(tmp_path / name, "--method", "cv-sat", ok=False)
        msgs[name] = one_error_line(res)
        assert res.stdout == "" and "16-bit image" in msgs[name] and name in msgs[name]
    # the same message but for the file name and the raw mode
    strip = {k: v.split(": ", 2)[2].split("(")[0] for k, v in msgs.items()}
    assert strip["rgb16.png"] == strip["grey16.png"], msgs
    print(msgs)


# --- --draw: nothing partial --------------------------------------------------------------------
def corrupt_png(path, like):
    """A PNG whose header (checked up front) is fine but whose pixel data is cut short: it
    fails only when decoded, after the batches before it are done."""
    Image.fromarray(like).save(path)
    data = path.read_bytes()
    path.write_bytes(data[:len(data) // 2])


@pytest.mark.parametrize("existing", [False, True])
def test_draw_leaves_nothing_when_a_later_image_fails(images, tmp_path, existing):
    files = pngs(tmp_path, images, 20)                 # batch 1 (16) is drawn before the error
    bad = tmp_path / "z_bad.png"
    corrupt_png(bad, images[0])
    d = tmp_path / "drawn"
    if existing:
        d.mkdir()
        (d / "keep.txt").write_text("mine\n")
    res = run(*files, bad, "--method", "cv-sat", "--draw", d, ok=False)
    line = one_error_line(res)
    assert "z_bad.png" in line and res.stdout == ""
    if existing:
        assert sorted(p.name for p in d.iterdir()) == ["keep.txt"]
    else:
        assert not d.exists()
    assert not [p for p in tmp_path.iterdir() if ".tmp" in p.name]
    # the same call without the bad file draws all of them into DIR
    ok = run(*files, "--method", "cv-sat", "--draw", d)
    assert len([p for p in d.iterdir() if p.suffix == ".png"]) == 20
    assert not [p for p in d.iterdir() if ".tmp" in p.name]
    print(ok.stderr.strip())


# --- --out onto things that are not regular files ------------------------------------------------
def test_out_fifo_is_written_directly(images, tmp_path):
    files = pngs(tmp_path, images, 4)
    fifo = tmp_path / "poses.fifo"
    os.mkfifo(fifo)
    got = {}

    def reader():
        with open(fifo) as f:
            got["text"] = f.read()

    t = threading.Thread(target=reader, daemon=True)
    t.start()
    res = run(*files, "--method", "cv-sat", "--out", fifo)
    t.join(30)
    recs = [json.loads(s) for s in got["text"].splitlines()]
    assert [r["input"] for r in recs] == [str(f) for f in files] and all(r["detected"] for r in recs)
    assert fifo.is_fifo()                            # not replaced by a regular file
    assert "not a regular file: written directly" in res.stderr
    print(res.stderr.strip())


def test_out_dev_stdout(images, tmp_path):
    """--out /dev/stdout: a link to the process's fd 1, here a pipe. Tested through
    /dev/fd/1 and through a link of the same shape in tmp_path (-> /proc/self/fd/1), never
    through the machine's own /dev/stdout: the old code renamed a regular file onto the
    name it was given, which would have replaced the system's link."""
    files = pngs(tmp_path, images, 3)
    link = tmp_path / "stdout"
    link.symlink_to("/proc/self/fd/1")
    for out in ("/dev/fd/1", link):
        res = run(*files, "--method", "cv-sat", "--out", out)
        lines = res.stdout.splitlines()
        assert len(lines) == 3 and json.loads(lines[0])["detected"], (out, res.stderr)
        assert "written directly" in res.stderr
    assert link.is_symlink()
    print(res.stderr.strip())


def test_out_symlink_writes_its_target(images, tmp_path):
    files = pngs(tmp_path, images, 3)
    target = tmp_path / "real" / "poses.jsonl"
    target.parent.mkdir()
    target.write_text("old\n")
    link = tmp_path / "poses.jsonl"
    link.symlink_to(target)
    res = run(*files, "--method", "cv-sat", "--out", link)
    assert link.is_symlink() and os.readlink(link) == str(target)
    assert len(target.read_text().splitlines()) == 3
    assert not [p for p in target.parent.iterdir() if ".tmp" in p.name]
    # a dangling link: its target is created
    target.unlink()
    run(*files, "--method", "cv-sat", "--out", link)
    assert link.is_symlink() and len(target.read_text().splitlines()) == 3
    print(res.stderr.strip())


# --- MPO --------------------------------------------------------------------------------------------
def test_mpo_read_as_its_first_frame(images, tmp_path):
    """An MPO whose two frames show the cube at different poses: the records must be those
    of a plain JPEG of the first frame (the same encoder and quality), not of the second."""
    first, second = Image.fromarray(images[1]), Image.fromarray(images[2])
    mpo = tmp_path / "phone.jpg"
    first.save(mpo, format="MPO", save_all=True, append_images=[second], quality=95)
    assert Image.open(mpo).format == "MPO"
    first.save(tmp_path / "first.jpg", quality=95)
    second.save(tmp_path / "second.jpg", quality=95)
    res = run(mpo, tmp_path / "first.jpg", tmp_path / "second.jpg", "--method", "cv-sat")
    r = [json.loads(s) for s in res.stdout.splitlines()]
    pose = lambda k: (r[k]["x_m"], r[k]["y_m"], r[k]["yaw_deg"])    # noqa: E731
    assert pose(0) == pose(1) and pose(0) != pose(2), r
    assert abs(r[0]["x_m"] - POSES[1][0]) < 0.006            # cv-sat's few-mm reading
    print(res.stderr.strip())
