"""A re-rendered sample of a large tracked set, checked against the set's tracked records.

A path-traced set (pbr: ~3.4 img/s) is too slow to re-render in the quick start, so
gen_dataset.py --quick renders a sample of it, drawn per commit (infra.quick_sample), and
the test command checks the tracked runs on that sample, image by image:

  1. the images: each one's sha256 against the tracked set's (out/<regime>_val_sha256.json).
     Dr.Jit compiles its kernels for the host CPU, so on another CPU some images differ in
     their last bits; those are compared by their 16x16 block sums with the tracked ones
     (out/<regime>_val_blocks.npz) within the pixel budget of infra/tolerances.py, and the
     difference is said in one line;
  2. the answers: a method re-run on the sample must give, on each image, the tracked
     run's answer at that image's row of preds_val.npy -- within the same-bytes tolerance
     where the image is byte-identical, within the re-render tolerance where it is not.

Because the sample moves with every commit, a doctored row of a tracked preds_val.npy is
found with the probability that the sample draws it (95 of 100 rows doctored: certain).
"""
from dataclasses import dataclass

import numpy as np

from common import OUT_DIR, UserError, yaw_distance
from infra.quick_sample import (image_block_sums, image_sha256, quick_rows, val_blocks_path,
                                val_sha256_path)
from infra.tolerances import (TOL_NET_PRED_XY_M, TOL_NET_PRED_YAW, TOL_PRED_XY_M, TOL_PRED_YAW,
                        TOL_RERENDER_BLOCK_SUM, TOL_RERENDER_MEDIAN_XY_M,
                        TOL_RERENDER_MEDIAN_YAW, TOL_RERENDER_XY_M, TOL_RERENDER_XY_M_ESTIMATE,
                        TOL_RERENDER_YAW)


MEDIAN_MIN_N = 10        # re-rendered images needed before their median is held (compare_preds)


@dataclass(frozen=True)
class Sample:
    """Which rows of the tracked set the images on disk are, and which are its bytes."""
    regime: str
    rows: np.ndarray          # row of the tracked full set for each image on disk
    same: np.ndarray          # bool per image: byte-identical to the tracked set's row
    failures: tuple           # lines: hashes missing, images outside the pixel budget
    line: str                 # one line saying what was found

    @property
    def n(self):
        return len(self.rows)


def _load_json(path):
    import json
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise UserError(f"cannot read {path}: {e}")


def full_set(regime, n, line=None):
    """A full set on disk (its first n rows are the tracked ones): nothing to hash."""
    rows = np.arange(n)
    return Sample(regime, rows, np.ones(n, bool), (), line or f"first {n} images")


def sample_of(regime, images, meta, n_tracked, out_dir=OUT_DIR):
    """The Sample of a dataset whose val images are a quick subset of a tracked set of
    n_tracked images (meta.json "quick_indices"), or its first images when it is not a
    subset. The images are compared with the tracked hashes and, where those differ, with
    the tracked block sums."""
    rows = quick_rows(meta, n_tracked)
    seed = int(meta.get("seed", 0))
    if rows is None:
        if len(images) > n_tracked:
            raise UserError(f"data/{regime}: {len(images)} val images, the tracked set has {n_tracked}")
        rows = np.arange(len(images))
    where = f"{regime} val" if not seed else f"{regime}'s seed-{seed} set"
    hpath = val_sha256_path(regime, out_dir, seed)
    if not hpath.exists():
        return Sample(regime, rows, np.zeros(len(rows), bool),
                      (f"{hpath.name}: tracked per-image hashes missing: render the full set and "
                       f"run `python gen_dataset.py --regime {regime} --hashes`",), "no hashes")
    want = _load_json(hpath)["sha256"]
    if len(want) != n_tracked or rows.max(initial=-1) >= len(want):
        return Sample(regime, rows, np.zeros(len(rows), bool),
                      (f"{hpath.name}: {len(want)} hashes, the tracked set has {n_tracked} images",),
                      "hashes of another set")
    got = image_sha256(images)
    same = np.array([g == want[r] for g, r in zip(got, rows)], bool)
    if meta.get("quick_seed") is not None:       # to re-draw it: QUICK_SAMPLE_SEED=<this>
        where += f" (sample seed {meta['quick_seed']})"
    if same.all():
        return Sample(regime, rows, same, (),
                      f"{where}: all {len(rows)} sampled images byte-identical to the tracked set's")
    bpath = val_blocks_path(regime, out_dir, seed)
    if not bpath.exists():
        return Sample(regime, rows, same, (f"{bpath.name}: tracked block sums missing, and {(~same).sum()} "
                                           f"of {len(rows)} images differ in bytes: cannot compare them",),
                      "no block sums")
    blocks = np.load(bpath)["block_sums"]
    if len(blocks) != n_tracked:
        return Sample(regime, rows, same, (f"{bpath.name}: {len(blocks)} images' block sums, the "
                                           f"tracked set has {n_tracked}",), "block sums of another set")
    tracked = blocks[rows[~same]].astype(np.int64)
    fresh = image_block_sums(np.asarray(images)[~same]).astype(np.int64)
    worst = np.abs(fresh - tracked).max(axis=(1, 2, 3))
    over = np.flatnonzero(worst > TOL_RERENDER_BLOCK_SUM)
    line = (f"{where}: {(~same).sum()} of {len(rows)} sampled images differ in bytes from the tracked "
            f"set's (this CPU's compiled render kernels round otherwise); largest 16x16 block-sum "
            f"change {int(worst.max())} (budget {TOL_RERENDER_BLOCK_SUM}); their answers are "
            f"compared within the re-render tolerances")
    fails = tuple(f"{where}: image {int(rows[~same][i])} differs from the tracked one by a 16x16 "
                  f"block sum of {int(worst[i])} (> {TOL_RERENDER_BLOCK_SUM}): not the same picture"
                  for i in over[:5])
    if len(over) > 5:
        fails += (f"{where}: ... {len(over) - 5} more images outside the pixel budget",)
    return Sample(regime, rows, same, fails, line)


def rerender_xy_tolerance(regime):
    """The per-image |x|, |y| tolerance on a re-rendered image: TOL_RERENDER_XY_M, or under a
    camera curve the fit estimates from the image (an `estimate` regime) the wider one."""
    from common import get_regime
    try:
        estimated = get_regime(regime).response == "estimate"
    except UserError:
        estimated = False
    return TOL_RERENDER_XY_M_ESTIMATE if estimated else TOL_RERENDER_XY_M


def compare_preds(name, tracked_full, fresh, sample, network=False, same_tol=None, true=None):
    """Failure lines for answers on the sample against the tracked full set's rows: the
    same images detected; |x|, |y| and folded yaw within the same-bytes tolerance on
    byte-identical images (same_tol, else v3's or, network, a network's:
    tolerances.same_bytes_tolerance), within the re-render one elsewhere.

    true: the sample's true poses (aligned with fresh). Given, a re-rendered image whose
    tracked answer is a miss (more than HIT_MM from the truth) must only stay a miss: such
    a fit sits in a wrong basin, and a pixel one level off can move it to another wrong one
    (pbr val image 1919, 21 mm off, moved 1.5 mm when 2 of its pixels changed by one
    level). What the docs claim of it is that it is a miss; every figure that reads its
    position is re-scored from the tracked answers (preds_check)."""
    from common import HIT_MM
    tracked_full = np.asarray(tracked_full, np.float64)
    fresh = np.asarray(fresh, np.float64)
    if len(fresh) != sample.n:
        return [f"{name}: {len(fresh)} answers for {sample.n} sampled images"]
    if sample.rows.max(initial=-1) >= len(tracked_full):
        return [f"{name}: the tracked run has {len(tracked_full)} rows, the sample reaches row "
                f"{int(sample.rows.max())}"]
    tracked = tracked_full[sample.rows]
    nan_t, nan_f = np.isnan(tracked).any(1), np.isnan(fresh).any(1)
    if not np.array_equal(nan_t, nan_f):
        i = int(np.flatnonzero(nan_t != nan_f)[0])
        return [f"{name}: detections differ from the tracked run's (first: image {int(sample.rows[i])}, "
                f"tracked {'none' if nan_t[i] else 'detected'})"]
    bad = []
    miss = np.zeros(sample.n, bool)
    if true is not None:
        true = np.asarray(true, np.float64)
        hit = HIT_MM / 1000

        def far(p):
            return ~np.isnan(p).any(1) & (np.hypot(*(p[:, :2] - true[:, :2]).T) > hit)
        miss = ~sample.same & far(tracked)
        flipped = miss & ~far(fresh)
        if flipped.any():
            bad.append(f"{name}: re-rendered image {int(sample.rows[flipped][0])} was a miss in the "
                       f"tracked run and is within {HIT_MM:g} mm now")
    same_xy, same_yaw = same_tol or ((TOL_NET_PRED_XY_M, TOL_NET_PRED_YAW) if network
                                     else (TOL_PRED_XY_M, TOL_PRED_YAW))
    for mask, tol_xy, tol_yaw, what in ((sample.same, same_xy, same_yaw, "byte-identical"),
                                        (~sample.same & ~miss, rerender_xy_tolerance(sample.regime),
                                         TOL_RERENDER_YAW,
                                         "re-rendered")):
        ok = mask & ~nan_t
        if not ok.any():
            continue
        dxy = np.abs(fresh[ok, :2] - tracked[ok, :2]).max(axis=1)
        dyaw = np.abs(yaw_distance(fresh[ok, 2], tracked[ok, 2]))
        rows = sample.rows[ok]
        if not dxy.max() <= tol_xy:
            bad.append(f"{name}: |xy - tracked| {dxy.max():.2e} m on {what} image {int(rows[dxy.argmax()])} "
                       f"(> {tol_xy:g}; {(dxy > tol_xy).sum()} of {ok.sum()} images over)")
        if not dyaw.max() <= tol_yaw:
            bad.append(f"{name}: |yaw - tracked| {dyaw.max():.2e} rad on {what} image "
                       f"{int(rows[dyaw.argmax()])} (> {tol_yaw:g})")
        if what == "re-rendered" and ok.sum() >= MEDIAN_MIN_N:
            # the tail is loose (a poorly determined fit moves more); the median over the
            # re-rendered images is not, so a change of the method on every image fails
            # (over too few images a median is one image's value: the tail bound holds then)
            mxy, myaw = float(np.median(dxy)), float(np.median(dyaw))
            if not mxy <= TOL_RERENDER_MEDIAN_XY_M:
                bad.append(f"{name}: median |xy - tracked| {mxy:.2e} m over {ok.sum()} re-rendered "
                           f"images (> {TOL_RERENDER_MEDIAN_XY_M:g})")
            if not myaw <= TOL_RERENDER_MEDIAN_YAW:
                bad.append(f"{name}: median |yaw - tracked| {myaw:.2e} rad over {ok.sum()} "
                           f"re-rendered images (> {TOL_RERENDER_MEDIAN_YAW:g})")
    return bad
