"""Shared pytest helpers (pytest loads this file before any test module).

  run_script(*args, check=True, timeout=600, cwd=ROOT, env=None)  a repo script as a
      subprocess from the repo root (or cwd), with this interpreter; stdout and stderr
      captured as text. Test modules import
      it (`from conftest import run_script`): it is a plain function so that module-scoped
      fixtures can call it too.
  tiny_hard_data   session fixture: a 64-train / 32-val `hard` dataset rendered once into a
      temporary data root for the tests that need real renders but not many.
  fake_split(root, regime, split, n, seed)   a random-pixel split with random labels that
      passes common.load_split's checks, without rendering anything.

Reads and writes only temporary folders.
"""
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent


def run_script(*args, check=True, timeout=600, cwd=ROOT, env=None):
    return subprocess.run([sys.executable, *map(str, args)], cwd=cwd, check=check, env=env,
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="session")
def tiny_hard_data(tmp_path_factory):
    d = tmp_path_factory.mktemp("tiny_data")
    run_script("gen_dataset.py", "--regime", "hard", "--n", 64, "--n-val", 32, "--data", d)
    return d


def fake_split(root, regime="hard", split="val", n=12, seed=0):
    """Write data/<regime>/<split>_*.npy + meta.json (random pixels, random poses); returns
    the labels (n, 5)."""
    from common import LABEL_COLUMNS, yaw_to_target
    rng = np.random.default_rng(seed)
    d = Path(root) / regime
    d.mkdir(parents=True, exist_ok=True)
    xy = rng.uniform(-0.07, 0.07, (n, 2))
    yaw = rng.uniform(0, 2 * math.pi, n)
    labels = np.c_[xy, yaw_to_target(yaw), yaw]
    np.save(d / f"{split}_images.npy", rng.integers(0, 255, (n, 128, 128, 3), dtype=np.uint8))
    np.save(d / f"{split}_labels.npy", labels)
    meta_path = d / "meta.json"
    meta = json.loads(meta_path.read_text()) if meta_path.exists() else {
        "n_train": 0, "n_val": 0, "image_size": 128, "label_columns": LABEL_COLUMNS, "seed": 0}
    meta[f"n_{split}"] = n
    meta_path.write_text(json.dumps(meta))
    return labels
