"""Label check: draw the ground truth back onto the images it labels.

Each label is projected through the analytic overhead camera (common.world_to_pixel for the
centre, common.project_points for the cube's top face) and drawn on its image: a cross at
the centre, a line along the yaw direction, the outline of the top face. If the marks miss
the cubes, the axis or sign convention is wrong and every number downstream is consistently,
silently wrong -- so look at this picture before trusting anything else.

Where the dataset has effects (field, the robustness variants), each title gets a second line
from <split>_params.npz: texture kind, period and contrast, distractor count, exposure, blur
sigma, noise g / sigma_r, JPEG quality -- so an odd-looking image can be read off its draws.
For pbr the line is: light side (cm), sky radiance, GGX alpha, bevel radius (mm), table noise
contrast (when textured), exposure factor. For wild: the light (sun elevation / angular
diameter, or the area light's side), GGX alpha, table kind, film curve (+d: highlight
desaturation), the cube/table Delta E, JPEG quality.

Reads  data/<regime>/<split>_{images,labels}.npy, <split>_params.npz (if present)
       (data/robust/<variant>/val_* with --variant)
Writes out/labels_<regime>.png (out/labels_<variant>.png)

    python view_dataset.py --regime hard      # (time: out/step_times.json)
    python view_dataset.py --regime field
"""
import argparse
import math
from pathlib import Path

import numpy as np

from common import (CUBE_HALF, OUT_DIR, REGIMES, SPLITS, VARIANTS, UserError, cube_corners,
                    load_split, project_points, px_per_m, regime_dir, world_to_pixel)
from infra.files import save_figure_atomic
from infra.processes import run_main


def effect_captions(params, n):
    """One short line per image naming its effect draws; None when there are none."""
    if params is None or "texture_kind" not in params:
        return None
    kinds = [str(k) for k in params["texture_kinds"]]
    out = []
    for i in range(n):
        parts = []
        if "pbr_sky" in params:          # pbr: light side, sky, GGX alpha, bevel, noise, exposure
            parts += [f"L{100 * params['pbr_light_side_m'][i]:.0f}cm",
                      f"sky{params['pbr_sky'][i]:.2f}", f"a{params['pbr_alpha'][i]:.2f}",
                      f"r{1000 * params['pbr_bevel_m'][i]:.1f}mm"]
            if params["pbr_textured"][i]:
                parts.append(f"n{100 * params['pbr_texture_contrast'][i]:.0f}%")
            parts.append(f"x{params['pbr_exposure'][i]:.2f}")
        if "wild_sky" in params:         # wild: light, GGX alpha, table, film curve, Delta E, JPEG
            if params["wild_light_kind"][i] == 1:
                parts.append(f"sun{params['wild_sun_elevation_deg'][i]:.0f}°/"
                             f"{params['wild_sun_diameter_deg'][i]:.0f}°")
            else:
                parts.append(f"L{100 * params['wild_light_side_m'][i]:.0f}cm")
            parts += [f"a{params['wild_alpha'][i]:.3f}",
                      str(params["wild_table_kinds"][params["wild_table_kind"][i]]),
                      str(params["wild_curve_kinds"][params["wild_curve_kind"][i]])
                      + ("+d" if params["wild_curve_desat_strength"][i] > 0 else ""),
                      f"dE{params['wild_delta_e'][i]:.0f}"]
            if params["wild_jpeg_quality"][i]:
                parts.append(f"q{params['wild_jpeg_quality'][i]}")
        k = int(params["texture_kind"][i])
        if k >= 0:
            parts.append(kinds[k] + (f" {100 * params['texture_period_m'][i]:.1f}cm"
                                     if kinds[k] == "checker" else "")
                         + (f" {100 * params['texture_contrast'][i]:.0f}%" if kinds[k] != "plain" else ""))
        if params["n_distractors"][i]:
            parts.append(f"{params['n_distractors'][i]}d")
        if params["exposure_gain"][i] != 1.0:
            parts.append(f"x{params['exposure_gain'][i]:.2f}")
        if params["blur_px"][i] > 0:
            parts.append(f"b{params['blur_px'][i]:.1f}")
        if params["noise_gain"][i] > 0:
            parts.append(f"g{params['noise_gain'][i]:.0f}/{params['read_noise'][i]:.1f}")
        if params["jpeg_quality"][i]:
            parts.append(f"q{params['jpeg_quality'][i]}")
        out.append(" ".join(parts))
    return out


def draw_labels(images, labels, path, cols=6, title="", captions=None):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = math.ceil(len(images) / cols)
    w, h = (2.6, 2.7) if captions else (2.2, 2.3)          # room for the effects line
    fig, axes = plt.subplots(rows, cols, figsize=(w * cols, h * rows), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for i, (ax, img, (x, y, _, _, yaw)) in enumerate(zip(axes.flat, images, labels)):
        ax.imshow(img, interpolation="nearest")
        u, v = world_to_pixel(x, y)
        top = project_points(cube_corners(x, y, yaw)[4:])[[0, 1, 3, 2, 0]]   # corners in order
        ax.plot(top[:, 0], top[:, 1], "-", color="cyan", lw=0.8)
        # a world direction (cos, sin) maps to (+du, -dv): image v grows toward -y
        d = 1.5 * CUBE_HALF * px_per_m()
        ax.plot([u, u + d * math.cos(yaw)], [v, v - d * math.sin(yaw)], "-", color="yellow", lw=1.2)
        ax.plot(u, v, "+", color="lime", ms=9, mew=1.5)
        t = f"({1000 * x:+.0f}, {1000 * y:+.0f}) mm  {math.degrees(yaw) % 90:.0f}°"
        ax.set_title(t + (f"\n{captions[i]}" if captions else ""), fontsize=6.5 if captions else 7)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    save_figure_atomic(fig, path, dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    what = ap.add_mutually_exclusive_group(required=True)
    what.add_argument("--regime", choices=REGIMES)
    what.add_argument("--variant", choices=list(VARIANTS), help="a robustness variant (val only)")
    ap.add_argument("--split", default="val", choices=SPLITS)
    ap.add_argument("--n", type=int, default=18, help="images in the grid")
    ap.add_argument("--data", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=None, help="PNG path (default out/labels_<regime>.png)")
    args = ap.parse_args(argv)
    name = args.regime or args.variant
    images, labels, _ = load_split(name, args.split, args.data)
    if args.n < 1:
        raise UserError("--n must be at least 1")
    n = min(args.n, len(images))
    pfile = regime_dir(name, args.data) / f"{args.split}_params.npz"
    params = dict(np.load(pfile)) if pfile.exists() else None
    out = args.out or OUT_DIR / f"labels_{name}.png"
    draw_labels(np.asarray(images[:n]), np.asarray(labels[:n]), out,
                title=f"{name}/{args.split}: labels projected back "
                      "(green + centre, yellow yaw, cyan top face)",
                captions=effect_captions(params, n))
    print(f"drew {n} labelled {name}/{args.split} images -> wrote {out}")


if __name__ == "__main__":
    run_main(main)
