"""Step 1: render labelled overhead images of the cube with MuJoCo.

The label is the input: each pose is written into qpos, mj_forward recomputes the scene
(no physics is stepped), and camera `top` renders it. On `hard` the cube colour, the table
shade and the light are re-drawn per image on the compiled model, so one scene.xml covers
every appearance; geometry and camera never change.

Reads  scene.xml
Writes data/<regime>/{train,val}_images.npy  (N, 128, 128, 3) uint8, memory-mapped
       data/<regime>/{train,val}_labels.npy  (N, 5) float64: x, y, sin4yaw, cos4yaw, yaw
       data/<regime>/meta.json               size, px/m, columns, seeds, versions, GL backend
The directory is built under a temporary name and renamed when complete, so an interrupted
run never leaves a dataset that looks finished.

    python gen_dataset.py --regime hard            # 12 000 + 2 000 images, ~30 s here
"""
import argparse
import json
import math
import os
import shutil
import time
from pathlib import Path

import numpy as np

from common import (CUBE_HALF, EASY_CUBE_RGBA, EASY_LIGHT_DIFFUSE, EASY_LIGHT_POS,
                    EASY_TABLE_RGBA, IMG, LABEL_COLUMNS, REGIMES, SCENE_XML, SPLITS,
                    XY_RANGE, UserError, px_per_m, regime_dir, run_main, setup_gl, yaw_to_target)

setup_gl()
import mujoco  # noqa: E402  (MUJOCO_GL must be set before the import)


def hsv_to_rgb(h, s, v):
    """h, s, v in [0, 1] -> r, g, b in [0, 1] (the six-sector piecewise definition)."""
    i = int(h * 6.0) % 6
    f = h * 6.0 - math.floor(h * 6.0)
    p, q, t = v * (1 - s), v * (1 - s * f), v * (1 - s * (1 - f))
    return [(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)][i]


def split_rng(seed, regime, split):
    """Independent stream per (seed, regime, split): train and val never share draws."""
    return np.random.default_rng([seed, REGIMES.index(regime), SPLITS.index(split)])


class Scene:
    """scene.xml compiled once, with one offscreen renderer at IMG x IMG."""

    def __init__(self, size=IMG):
        self.model = mujoco.MjModel.from_xml_path(str(SCENE_XML))
        self.data = mujoco.MjData(self.model)
        self.renderer = mujoco.Renderer(self.model, size, size)
        self.cube = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, "cube")
        self.table = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, "table")
        self.light = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_LIGHT, "l0")

    def set_appearance(self, cube_rgba, table_rgba, light_pos, light_diffuse):
        self.model.geom_rgba[self.cube] = cube_rgba
        self.model.geom_rgba[self.table] = table_rgba
        self.model.light_pos[self.light] = light_pos
        self.model.light_diffuse[self.light] = (light_diffuse,) * 3

    def render(self, x, y, yaw, out=None):
        # quaternion about +z by yaw: (cos yaw/2, 0, 0, sin yaw/2) -- the half angle is the
        # quaternion convention, and forgetting it doubles every rotation silently
        self.data.qpos[:7] = [x, y, CUBE_HALF, math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
        mujoco.mj_forward(self.model, self.data)
        self.renderer.update_scene(self.data, camera="top")
        return self.renderer.render(out=out)

    def close(self):
        self.renderer.close()     # explicit: a renderer freed at interpreter exit warns under EGL


def sample_appearance(rng, regime):
    if regime == "easy":
        return EASY_CUBE_RGBA, EASY_TABLE_RGBA, EASY_LIGHT_POS, EASY_LIGHT_DIFFUSE
    r, g, b = hsv_to_rgb(rng.uniform(0, 1), rng.uniform(0.6, 1.0), rng.uniform(0.5, 1.0))
    grey = rng.uniform(0.25, 0.85)
    table = (grey, grey * rng.uniform(0.9, 1.1), grey * rng.uniform(0.9, 1.1), 1.0)
    light = (rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(0.9, 1.4))
    return (r, g, b, 1.0), table, light, rng.uniform(0.4, 1.0)


def render_split(scene, regime, split, n, seed, out_dir, progress=True):
    """Render n labelled images into out_dir/<split>_{images,labels}.npy; returns img/s."""
    from tqdm import tqdm
    rng = split_rng(seed, regime, split)
    images = np.lib.format.open_memmap(out_dir / f"{split}_images.npy", mode="w+",
                                       dtype=np.uint8, shape=(n, IMG, IMG, 3))
    labels = np.zeros((n, len(LABEL_COLUMNS)), dtype=np.float64)
    t0 = time.perf_counter()
    for i in tqdm(range(n), desc=f"{regime}/{split}", unit="img", disable=not progress):
        x, y = rng.uniform(-XY_RANGE, XY_RANGE, size=2)
        yaw = rng.uniform(0.0, 2 * math.pi)
        scene.set_appearance(*sample_appearance(rng, regime))
        images[i] = scene.render(x, y, yaw)
        labels[i] = [x, y, *yaw_to_target(yaw), yaw]
    rate = n / max(time.perf_counter() - t0, 1e-9)
    images.flush()
    del images
    np.save(out_dir / f"{split}_labels.npy", labels)
    return rate


def generate(regime, n_train, n_val, seed=0, data_dir=None, progress=True):
    final = regime_dir(regime, data_dir)
    tmp = final.parent / f".{regime}.tmp{os.getpid()}"
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
    except OSError as e:
        raise UserError(f"cannot create the dataset folder under {final.parent} "
                        f"({e.strerror or e})")
    scene = Scene()
    try:
        rates = {split: render_split(scene, regime, split, n, seed, tmp, progress)
                 for split, n in (("train", n_train), ("val", n_val))}
    finally:
        scene.close()
    meta = {"regime": regime, "image_size": IMG, "px_per_m": px_per_m(IMG),
            "label_columns": LABEL_COLUMNS, "n_train": n_train, "n_val": n_val, "seed": seed,
            "seed_streams": {s: [seed, REGIMES.index(regime), SPLITS.index(s)] for s in SPLITS},
            "mujoco": mujoco.__version__, "mujoco_gl": os.environ.get("MUJOCO_GL"),
            "render_img_per_s": {k: round(v, 1) for k, v in rates.items()}}
    (tmp / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
    # swap the finished directory in; the old one is removed only after the new one is in place
    old = final.parent / f".{regime}.old{os.getpid()}"
    if final.exists():
        os.replace(final, old)
    os.replace(tmp, final)
    shutil.rmtree(old, ignore_errors=True)
    return final, rates


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--regime", required=True, choices=REGIMES)
    ap.add_argument("--n", type=int, default=12000, help="train images (default 12000)")
    ap.add_argument("--n-val", type=int, default=2000, help="val images (default 2000)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--data", type=Path, default=None, help="data root (default data/)")
    args = ap.parse_args(argv)
    if args.n < 1 or args.n_val < 1:
        raise UserError("--n and --n-val must be at least 1")
    out, rates = generate(args.regime, args.n, args.n_val, args.seed, args.data)
    print(f"wrote {out}: {args.n} train + {args.n_val} val images, "
          f"{rates['train']:.0f} img/s (train), MUJOCO_GL={os.environ.get('MUJOCO_GL')}")


if __name__ == "__main__":
    run_main(main)
