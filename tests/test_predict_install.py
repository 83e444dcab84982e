"""The predict-only install (requirements-predict.txt) runs predict.py, and answers as the full one.

A user who only predicts on their own images installs requirements-predict.txt: no torch,
MuJoCo, Mitsuba/Dr.Jit, Ray or matplotlib. Here a fresh venv is made under a temporary
folder (`python -m venv`) and requirements-predict.txt pip-installed into it with setup.sh's
index options (pip's configured index, and --find-links /opt/wheels when that folder exists;
pip's own cache is used). Then:
  * every pin of requirements-predict.txt equals requirements.txt's pin of that package, and
    the venv holds exactly those versions;
  * torch, mujoco, mitsuba, drjit, ray and matplotlib cannot be imported there (so the test
    cannot pass through a package the predict-only install does not have);
  * predict.py, from the repo root with that venv's python, on 4 PNGs rendered here with the
    full environment (gen_dataset.Scene, hard appearances), for --method onnx (the deployed
    network), cv-v3 and cv-sat, gives the records the same call gives in the full
    environment: the same detections, poses within TOL_PRINTED_XY_M / TOL_PRINTED_YAW_DEG
    and scores within TOL_PRINTED_SCORE (infra/tolerances.py). Both environments run the
    same pinned ONNX Runtime, numba and OpenCV wheels on this CPU, so the unrounded answers
    are the same floats and only predict.py's printed rounding could tell them apart (one
    unit of the last printed digit), not the cross-CPU bounds (TOL_NET_PRED_*);
  * --method torch, which does need torch, stops with one line naming torch and
    `pip install -r requirements.txt`, exit status 2, no traceback.

Without an index or wheel store pip can reach, the install tests skip saying so; with the
environment variable CI set to a true value (.ci/run sets it) that is a failure instead.
The venv is made without pip (`--without-pip`) and installed into by this environment's own
pip (`pip --python VENV_PYTHON install ...`): the same pip and options, without ~20 s of
ensurepip. Slow: the install is most of it, and slower still cold, when v3's numba kernels
are not yet compiled for this checkout (the full environment's cv-v3 call compiles them;
the venv then finds them in numba's cache, v3/__pycache__). The wheels here come from local
folders, which pip does not cache: cold and warm installs take alike; from a remote index
pip's cache makes the second one an unpacking only.
"""
import importlib.metadata
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT
from infra.tolerances import TOL_PRINTED_SCORE, TOL_PRINTED_XY_M, TOL_PRINTED_YAW_DEG

FULL = ROOT / "requirements.txt"
PREDICT_ONLY = ROOT / "requirements-predict.txt"
WHEELS = Path("/opt/wheels")               # setup.sh's local wheel store, when the machine has one
# what the predict-only install must not hold (import names)
LEFT_OUT = ("torch", "mujoco", "mitsuba", "drjit", "ray", "matplotlib")
COMPARED = ("onnx", "cv-v3", "cv-sat")     # onnx: the deployed network, predict's default
POSES = [(0.0, 0.0, 0.3), (0.05, -0.03, 0.7), (-0.06, 0.04, 1.3), (0.02, 0.065, 2.0)]
PIN = re.compile(r"([A-Za-z0-9][A-Za-z0-9._-]*)==(\S+)")


def canonical(name):
    return re.sub(r"[-_.]+", "-", name).lower()


def pins(path):
    """{canonical package name: pinned version} of a requirements file; any other line that
    is neither a comment nor blank is an error (the files hold exact pins only)."""
    out = {}
    for line in Path(path).read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        m = PIN.fullmatch(line)
        assert m, f"{Path(path).name}: not an exact pin: {line!r}"
        out[canonical(m[1])] = m[2]
    return out


def in_ci():
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no", "off")


def unavailable(msg):
    """Skip, or in CI fail: CI must run the predict-only install."""
    if in_ci():
        pytest.fail(f"{msg}, and CI is set: CI must run the predict-only install test")
    pytest.skip(msg)


def links():
    return ["--find-links", str(WHEELS)] if WHEELS.is_dir() else []


def clean_env():
    """This environment's variables without what would let another Python's packages in."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP", "VIRTUAL_ENV")}
    env["PYTHONNOUSERSITE"] = "1"
    return env


def test_predict_pins_equal_the_full_pins():
    full, mine = pins(FULL), pins(PREDICT_ONLY)
    assert mine, "requirements-predict.txt pins nothing"
    differ = {n: (v, full.get(n)) for n, v in mine.items() if full.get(n) != v}
    assert not differ, f"requirements-predict.txt pins that requirements.txt does not: {differ}"
    assert not set(mine) & set(map(canonical, LEFT_OUT)), "a left-out package is pinned"


@pytest.fixture(scope="module")
def predict_venv(tmp_path_factory):
    """A fresh venv holding requirements-predict.txt only; its python's path."""
    tmp = tmp_path_factory.mktemp("predict_venv")
    pip = [sys.executable, "-m", "pip"]
    # can pip reach an index or wheel store at all? The smallest pin, no dependencies, a
    # short timeout: an unreachable index is a skip (CI: a failure), while a reachable one
    # that cannot satisfy the file is the test's failure, below
    name, version = "tqdm", pins(PREDICT_ONLY)["tqdm"]
    probe = subprocess.run(pip + ["download", "-q", "--disable-pip-version-check", *links(),
                                  "--no-deps", "--retries", "0", "--timeout", "20",
                                  "-d", str(tmp / "probe"), f"{name}=={version}"],
                           capture_output=True, text=True, timeout=300)
    if probe.returncode != 0:
        last = (probe.stderr.strip().splitlines() or ["no output"])[-1]
        unavailable(f"pip reaches no package index or wheel store that holds {name}=={version} "
                    f"({last})")
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True,
                   capture_output=True, timeout=300)
    py = venv / "bin" / "python"
    r = subprocess.run(pip + ["--python", str(py), "install", "-q", "--disable-pip-version-check",
                              "--no-compile", *links(), "-r", str(PREDICT_ONLY)],
                       capture_output=True, text=True, timeout=1200, env=clean_env())
    assert r.returncode == 0, f"pip install -r requirements-predict.txt failed:\n{r.stderr[-3000:]}"
    return py


@pytest.fixture(scope="module")
def shots(tmp_path_factory):
    """POSES rendered in the full environment (hard appearances), as PNGs in one folder."""
    from PIL import Image

    from gen_dataset import Scene, sample_appearance
    d = tmp_path_factory.mktemp("install_shots")
    rng = np.random.default_rng(3)
    scene = Scene()
    try:
        for i, (x, y, yaw) in enumerate(POSES):
            scene.set_appearance(*sample_appearance(rng, "hard"))
            Image.fromarray(scene.render(x, y, yaw).copy()).save(d / f"shot{i}.png")
    finally:
        scene.close()
    return d


def predict(python, *args):
    return subprocess.run([str(python), str(ROOT / "predict.py"), *map(str, args), "--no-progress"],
                          cwd=ROOT, capture_output=True, text=True, timeout=600, env=clean_env())


def records(r):
    assert r.returncode == 0, r.stderr
    return [json.loads(line) for line in r.stdout.splitlines()]


def test_venv_holds_the_pins_and_none_of_the_rest(predict_venv):
    code = ("import importlib.metadata as md, importlib.util as u, json, sys; "
            f"print(json.dumps({{'prefix': sys.prefix, 'found': [m for m in {LEFT_OUT!r} "
            "if u.find_spec(m) is not None], 'versions': {d.metadata['Name']: d.version "
            "for d in md.distributions()}}))")
    r = subprocess.run([str(predict_venv), "-c", code], capture_output=True, text=True,
                       timeout=120, env=clean_env(), check=True)
    got = json.loads(r.stdout)
    assert Path(got["prefix"]) == predict_venv.parent.parent      # that venv, not this one
    assert got["found"] == [], f"the predict-only venv can import {got['found']}"
    versions = {canonical(n): v for n, v in got["versions"].items()}
    assert {n: versions.get(n) for n in pins(PREDICT_ONLY)} == pins(PREDICT_ONLY)
    # and this environment really has what was left out, so the comparison below is
    # between two different installs
    assert importlib.metadata.version("torch")


@pytest.mark.parametrize("method", COMPARED)
def test_same_answers_as_the_full_install(predict_venv, shots, method):
    full = records(predict(sys.executable, shots, "--method", method))
    mine = records(predict(predict_venv, shots, "--method", method))
    assert len(full) == len(POSES) and [r["input"] for r in mine] == [r["input"] for r in full]
    for a, b in zip(mine, full):
        assert a["detected"] == b["detected"], (a, b)
        assert abs(a["score"] - b["score"]) <= TOL_PRINTED_SCORE, (a, b)
        if b["detected"]:
            assert abs(a["x_m"] - b["x_m"]) <= TOL_PRINTED_XY_M, (a, b)
            assert abs(a["y_m"] - b["y_m"]) <= TOL_PRINTED_XY_M, (a, b)
            d = abs(a["yaw_deg"] - b["yaw_deg"]) % 90.0          # folded: 89.999 is near 0
            assert min(d, 90.0 - d) <= TOL_PRINTED_YAW_DEG, (a, b)
        else:
            assert a["x_m"] is a["y_m"] is a["yaw_deg"] is None, a
    assert sum(r["detected"] for r in full) > 0, f"{method} detected nothing: a vacuous comparison"


def test_torch_method_names_the_full_install(predict_venv, shots):
    r = predict(predict_venv, shots, "--method", "torch")
    assert r.returncode == 2, r.stderr
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert "torch" in lines[0] and "pip install -r requirements.txt" in lines[0], lines[0]
