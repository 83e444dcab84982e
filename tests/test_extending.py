"""docs/extending.md keeps its word: a new classical method and a new regime, each added by
touching only the files that section names, reach every consumer.

The repo's tracked files (`git ls-files`) are copied to a temporary folder (data/ and .venv
are symlinked: nothing is written there), then:
  * a dummy classical method: a new file dummy_cv.py (script + predict loader) and one
    Method and one Predictor entry in methods.py;
  * a dummy regime: one Regime record added to regimes.REGISTRY;
and in that copy: `python methods.py` lists the method with a run on every regime,
`./reproduce.sh --list` has its steps and the regime's, check_claims requires their runs,
predict.py --method dummy answers on 3 PNGs, and gen_dataset.py renders the regime at
2 + 2 images. ~25 s (one tiny render).
"""
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT

DUMMY_SCRIPT = '''"""A dummy classical method (tests/test_extending.py): the table centre, yaw 0."""
import argparse
from pathlib import Path

import numpy as np

from baseline_cv import save_classical
from common import REGIMES, load_split, run_dir, run_main


def answer(batch):
    return np.zeros((len(batch), 3))


def load_dummy(path=None, threads=1, make=None):
    answer.description = "dummy"
    return answer


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--regime", required=True, choices=REGIMES)
    ap.add_argument("--data", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    images, labels, meta = load_split(a.regime, "val", a.data)
    save_classical(a.out or run_dir("dummy_cv", a.regime), "dummy_cv", a.regime,
                   answer(images), 0.0, labels, meta, 0, "dummy")


if __name__ == "__main__":
    run_main(main)
'''

METHOD_ENTRY = '''    Method("dummy_cv", "dummy (centre)", "dummy", "classical", ("dummy_cv.py",),
           regimes=CLASSICAL_REGIMES, secs=1),
'''
PREDICTOR_ENTRY = '''    Predictor("dummy", "dummy_cv", "dummy_cv:load_dummy"),
'''
REGIME_ENTRY = '''
REGISTRY["dummy"] = Regime("dummy", 99, easy_appearance, n_train=2, n_val=2,
                           per_image_streams=True, doc="tests/test_extending.py")
'''


def insert_before(text, anchor, new):
    """new inserted before the first line that starts with anchor (after a list's last item)."""
    assert anchor in text, anchor
    i = text.index(anchor)
    return text[:i] + new + text[i:]


@pytest.fixture(scope="module")
def copy(tmp_path_factory):
    dst = tmp_path_factory.mktemp("repo")
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True,
                           check=True).stdout.decode().split("\0")
    for f in filter(None, files):
        src = ROOT / f
        if src.is_symlink() or not src.is_file():
            continue
        (dst / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, dst / f)
    for link in ("data", ".venv"):
        if (ROOT / link).exists() and not (dst / link).exists():
            (dst / link).symlink_to((ROOT / link).resolve())
    # the additions: exactly the files docs/extending.md names
    (dst / "dummy_cv.py").write_text(DUMMY_SCRIPT)
    m = (dst / "methods.py").read_text()
    m = insert_before(m, "]\nMETHODS = {m.id: m for m in _METHODS}", METHOD_ENTRY)
    m = insert_before(m, "]\nPREDICTORS = {p.name: p for p in _PREDICTORS}", PREDICTOR_ENTRY)
    (dst / "methods.py").write_text(m)
    (dst / "regimes.py").write_text((dst / "regimes.py").read_text() + REGIME_ENTRY)
    return dst


def run(copy, *args, **kw):
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
           "PATH": os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", "")}
    r = subprocess.run(list(args), cwd=copy, capture_output=True, text=True, env=env,
                       timeout=300, **kw)
    assert r.returncode == 0, r.stderr[-2000:]
    return r


def py(copy, *args):
    return run(copy, sys.executable, *args)


def test_only_the_named_files_changed(copy):
    changed = {p.name for p in copy.glob("*.py")
               if not (ROOT / p.name).exists() or (ROOT / p.name).read_bytes() != p.read_bytes()}
    assert changed == {"dummy_cv.py", "methods.py", "regimes.py"}


def test_methods_lists_it_on_every_regime(copy):
    out = py(copy, "methods.py").stdout
    line = next(l for l in out.splitlines() if l.startswith("dummy_cv"))
    for r in ("easy", "hard", "field", "dummy"):
        assert f"dummy_cv_{r}" in line, line
    assert "predict --method dummy" in out


def test_reproduce_lists_their_steps(copy):
    out = run(copy, "bash", "reproduce.sh", "--list").stdout
    assert "generate dummy|" in out and "label check dummy|" in out
    for r in ("easy", "hard", "field", "dummy"):
        assert f"dummy_cv {r}|" in out and f"-- python dummy_cv.py --regime {r}" in out
    assert "cv_sat dummy|" in out and "cv_v3 dummy|" in out


def test_check_claims_requires_their_runs(copy):
    code = ("import json, check_claims as cc; "
            "print(json.dumps([(m.id, r, t) for m, r, t in cc.expected_runs()]))")
    exp = json.loads(py(copy, "-c", code).stdout)
    for r in ("easy", "hard", "field", "dummy"):
        assert ["dummy_cv", r, None] in exp
    assert ["cv_sat", "dummy", None] in exp and ["cv_v3", "dummy", None] in exp
    # networks are not retrained implicitly: no network run on the new regime
    assert not any(m.startswith("cnn_") and r == "dummy" for m, r, _ in exp)


def test_predict_runs_it(copy, tmp_path):
    from PIL import Image
    img = np.full((128, 128, 3), 128, np.uint8)
    for i in range(3):
        Image.fromarray(img).save(tmp_path / f"{i}.png")
    r = py(copy, "predict.py", str(tmp_path), "--method", "dummy", "--no-progress")
    recs = [json.loads(l) for l in r.stdout.splitlines()]
    assert len(recs) == 3 and all(d["detected"] and d["x_m"] == 0.0 for d in recs)


def test_gen_dataset_renders_the_regime(copy, tmp_path):
    py(copy, "gen_dataset.py", "--regime", "dummy", "--n", "2", "--n-val", "2", "--data",
       str(tmp_path), "--no-progress")
    images = np.load(tmp_path / "dummy" / "val_images.npy")
    assert images.shape == (2, 128, 128, 3) and images.std() > 0
    meta = json.loads((tmp_path / "dummy" / "meta.json").read_text())
    assert meta.get("regime", "dummy") == "dummy"
