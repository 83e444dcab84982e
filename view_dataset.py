"""Label check: draw the ground truth back onto the images it labels.

Each label is projected through the analytic overhead camera (common.world_to_pixel for the
centre, common.project_points for the cube's top face) and drawn on its image: a cross at
the centre, a line along the yaw direction, the outline of the top face. If the marks miss
the cubes, the axis or sign convention is wrong and every number downstream is consistently,
silently wrong -- so look at this picture before trusting anything else.

Reads  data/<regime>/<split>_{images,labels}.npy
Writes out/labels_<regime>.png

    python view_dataset.py --regime hard      # ~2 s
"""
import argparse
import math
from pathlib import Path

import numpy as np

from common import (CUBE_HALF, OUT_DIR, REGIMES, SPLITS, UserError, cube_corners,
                    load_split, project_points, px_per_m, run_main, save_figure_atomic,
                    world_to_pixel)


def draw_labels(images, labels, path, cols=6, title=""):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = math.ceil(len(images) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(2.2 * cols, 2.3 * rows), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for ax, img, (x, y, _, _, yaw) in zip(axes.flat, images, labels):
        ax.imshow(img, interpolation="nearest")
        u, v = world_to_pixel(x, y)
        top = project_points(cube_corners(x, y, yaw)[4:])[[0, 1, 3, 2, 0]]   # corners in order
        ax.plot(top[:, 0], top[:, 1], "-", color="cyan", lw=0.8)
        # a world direction (cos, sin) maps to (+du, -dv): image v grows toward -y
        d = 1.5 * CUBE_HALF * px_per_m()
        ax.plot([u, u + d * math.cos(yaw)], [v, v - d * math.sin(yaw)], "-", color="yellow", lw=1.2)
        ax.plot(u, v, "+", color="lime", ms=9, mew=1.5)
        ax.set_title(f"({1000 * x:+.0f}, {1000 * y:+.0f}) mm  {math.degrees(yaw) % 90:.0f}°",
                     fontsize=7)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    save_figure_atomic(fig, path, dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--regime", required=True, choices=REGIMES)
    ap.add_argument("--split", default="val", choices=SPLITS)
    ap.add_argument("--n", type=int, default=18, help="images in the grid")
    ap.add_argument("--data", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=None, help="PNG path (default out/labels_<regime>.png)")
    args = ap.parse_args(argv)
    images, labels, _ = load_split(args.regime, args.split, args.data)
    if args.n < 1:
        raise UserError("--n must be at least 1")
    n = min(args.n, len(images))
    out = args.out or OUT_DIR / f"labels_{args.regime}.png"
    draw_labels(np.asarray(images[:n]), np.asarray(labels[:n]), out,
                title=f"{args.regime}/{args.split}: labels projected back "
                      "(green + centre, yellow yaw, cyan top face)")
    print(f"drew {n} labelled {args.regime}/{args.split} images -> wrote {out}")


if __name__ == "__main__":
    run_main(main)
