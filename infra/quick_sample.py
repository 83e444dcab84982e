"""The quick start's sample of a large tracked set, and the tracked records it is checked with.

A path-traced set (pbr) is too slow to render in the quick start, so gen_dataset.py --quick
renders a sample of its val images, drawn per commit (quick_sample_seed: the checked-out
commit's hash), and meta.json records which rows of the full set they are (quick_rows). The
full set's per-image records are tracked beside it (write_val_hashes): each image's sha256
and its 16x16 block sums, which infra/sample_check.py compares a re-rendered sample with.
"""
import os
from pathlib import Path

import numpy as np

import regimes
from common import BLOCK_PX, OUT_DIR, ROOT, UserError, load_split, regime_dir
from infra.files import save_npz_atomic, write_json_atomic

QUICK_SEED_ENV = "QUICK_SAMPLE_SEED"     # set it to re-draw a failed check's sample exactly


def quick_sample_seed():
    """The seed of this checkout's quick samples: the checked-out commit's hash (git), so
    that each commit re-checks other images of a large tracked set and a doctored row cannot
    count on never being drawn. QUICK_SAMPLE_SEED overrides it (an integer or a hex string);
    without git and without it, a one-line UserError (the sample must be a stated one)."""
    import subprocess
    given = os.environ.get(QUICK_SEED_ENV, "").strip()
    if given:
        try:
            # a commit hash (hex, as git prints it) gives that commit's sample: its first 16
            # digits, as below; a decimal integer is taken as the seed itself
            return int(given) if given.isdigit() else int(given[:16], 16)
        except ValueError:
            raise UserError(f"{QUICK_SEED_ENV}={given!r}: give an integer or a commit hash")
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True,
                              text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        raise UserError(f"the quick sample is drawn from the checked-out commit, and git cannot "
                        f"name it here: set {QUICK_SEED_ENV}=<integer> to choose the sample")
    return int(head[:16], 16)


def quick_sample(n_total, k, salt, seed=None):
    """k distinct indices of range(n_total), sorted, drawn from `seed` (default
    quick_sample_seed()) and `salt` (which set is sampled: two sets drawn from one commit get
    unrelated samples). k >= n_total gives every index."""
    if n_total < 1 or k < 1:
        raise UserError(f"quick_sample: need n_total >= 1 and k >= 1 (got {n_total}, {k})")
    if k >= n_total:
        return np.arange(n_total)
    seed = quick_sample_seed() if seed is None else int(seed)
    import zlib
    rng = np.random.default_rng([seed & (2**63 - 1), zlib.crc32(str(salt).encode())])
    return np.sort(rng.choice(n_total, size=k, replace=False))


def quick_salt(regime, seed=0):
    """The salt of a quick subset's sample: the set it is drawn from (regime, data seed)."""
    return f"{regime}/seed{int(seed)}/val"


def quick_rows(meta, n_tracked=None):
    """The rows of the full val set a dataset's val images are (meta.json of gen_dataset.py
    --quick: "quick_indices"), or None for a full set. n_tracked: the full set's size a
    tracked run was scored on; a subset drawn from another size is refused in one line."""
    idx = meta.get("quick_indices")
    if idx is None:
        return None
    if n_tracked is not None and meta.get("quick_of") != n_tracked:
        raise UserError(f"the quick subset was drawn from {meta.get('quick_of')} val images, the "
                        f"tracked run has {n_tracked}: re-render it (gen_dataset.py --quick)")
    return np.asarray(idx, dtype=np.int64)


def image_sha256(images):
    """sha256 (hex) of each image's bytes, in order: what a re-render is compared with."""
    import hashlib
    return [hashlib.sha256(np.ascontiguousarray(im).tobytes()).hexdigest() for im in images]


def val_sha256_path(regime, out_dir=None, seed=0):
    """The tracked per-image sha256 of a quick regime's full val split of data seed `seed`
    (gen_dataset.py); its 16x16 block sums lie beside it (val_blocks_path)."""
    tag = "" if int(seed) == 0 else f"_seed{int(seed)}"
    return Path(out_dir or OUT_DIR) / f"{regime}{tag}_val_sha256.json"


def val_blocks_path(regime, out_dir=None, seed=0):
    """The tracked per-image block sums of the same set (image_block_sums), .npz."""
    p = val_sha256_path(regime, out_dir, seed)
    return p.with_name(p.name.replace("_sha256.json", "_blocks.npz"))


def image_block_sums(images, block=BLOCK_PX):
    """(N, H/block, W/block, 3) uint16: each block's sum of 8-bit levels per channel (at most
    255 * 256 = 65 280 for 16x16). What a re-render on another CPU is compared with when its
    bytes differ: a few pixels one level off move a block's sum by a few units, a cube drawn
    a quarter pixel elsewhere moves its edge blocks by hundreds."""
    a = np.asarray(images)
    if a.ndim != 4 or a.dtype != np.uint8 or a.shape[1] % block or a.shape[2] % block:
        raise UserError(f"image_block_sums: need (N, H, W, C) uint8 with H, W multiples of "
                        f"{block}, got {a.shape} {a.dtype}")
    n, h, w, c = a.shape
    return a.reshape(n, h // block, block, w // block, block, c).sum(axis=(2, 4), dtype=np.uint32) \
        .astype(np.uint16)


def write_val_hashes(regime, data_dir=None, out_dir=None, seed=0):
    """The tracked per-image record of a quick regime's full val split (seed 0, or a
    hold-out's seed) from the dataset on disk: each image's sha256
    (out/<regime>[_seed<S>]_val_sha256.json) and its 16x16 block sums (..._val_blocks.npz).
    check_claims compares a quick start's re-render of a sample of the set with them: the
    hashes where this CPU renders the same bytes, the block sums within a stated budget
    where it does not. Returns the JSON's path."""
    images, _, meta = load_split(regime, "val", data_dir)
    reg = regimes.get(regime)
    if meta.get("quick") or meta.get("seed") != seed or (seed == 0 and meta["n_val"] != reg.n_val):
        raise UserError(f"{regime_dir(regime, data_dir)} is not the full seed-{seed} val split "
                        f"({meta['n_val']} images, seed {meta.get('seed')}): the tracked hashes "
                        f"are of that one")
    path = val_sha256_path(regime, out_dir, seed)
    # what rendering the full set cost, from its meta.json: data/ is not tracked, and the
    # render rate of a path-traced set is a figure the docs quote
    cost = {k: meta[k] for k in ("n_train", "n_val", "workers", "render_img_per_s",
                                 "load_avg_1min_at_start", "mitsuba_variant",
                                 "threads_per_worker", "env", "content_sha256") if k in meta}
    save_npz_atomic(val_blocks_path(regime, out_dir, seed),
                    {"block_sums": image_block_sums(np.asarray(images))})
    write_json_atomic(path, {"regime": regime, "split": "val", "seed": seed, "n": len(images),
                             "what": "sha256 of each val image's bytes (H, W, 3 uint8), in order",
                             "sha256": image_sha256(images), "full_set": cost})
    return path
