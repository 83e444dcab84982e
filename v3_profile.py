"""Where v3's time goes, phase by phase (issue 18): per image, on 1 thread.

Runs v3 (detect_v3) on the first --n hard and field val images, and the hybrid's second
stage (refine from the deployed field network's start, v3's search where it diverges) on
the same field images, with every phase function of baseline_v3 wrapped by a timer: the
candidates (candidate_blobs, propose_candidates, chroma_mask, blobs_of), coarse_steps, the
blur search (search_blur_and_shadow, its pixel choice included), shadow_search, fine_steps,
the verification (shape_check, verify_fit), the rest of fit_model (setup and result) and
the rest of the call ("other"). Each phase's time is exclusive (a phase called inside
another is not counted twice). It also counts, per image, the candidates proposed and
fitted, the Gauss-Newton steps (coarse and fine) and the shadow searches. The network's own
time is not in the hybrid's figures (its starts are computed before timing).

--commit C profiles baseline_v3.py as commit C held it (common.module_at_commit), so the
'before' section can be re-made after the code changed; --label names the section
(out/v3_profile.json keeps one section per label, each with the commit it measured).

Reads  data/hard/val_*.npy, data/field/val_*.npy, runs/cnn_centre_field_n24k/model.onnx
Writes out/v3_profile.json (section --label), with --readme the block of FINDINGS.md
       between <!-- v3profile:begin --> and <!-- v3profile:end -->

    python v3_profile.py --label before --commit d6e0c7c   # ~40 s (300 + 300 + 300 images)
    python v3_profile.py --label after --readme            # the working tree's v3
"""
import argparse
import functools
import os
import time
from dataclasses import dataclass

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")            # the profile is of one thread

import numpy as np  # noqa: E402

from common import (OUT_DIR, ROOT, UserError, environment_info, load_split,  # noqa: E402
                    marked_block, module_at_commit, ort_outputs, outputs_to_pose, run_main,
                    write_json_atomic, write_readme_block)

OUT = OUT_DIR / "v3_profile.json"
MARK_BEGIN, MARK_END = "<!-- v3profile:begin -->", "<!-- v3profile:end -->"
FINDINGS = ROOT / "FINDINGS.md"
# phase -> the baseline_v3 functions whose (exclusive) time it is
PHASES = {
    "candidates": ("candidate_blobs", "propose_candidates", "chroma_mask", "blobs_of"),
    "coarse": ("coarse_steps",),
    "blur_search": ("search_blur_and_shadow",),
    "shadow_search": ("shadow_search",),
    "fine": ("fine_steps",),
    "verify": ("shape_check", "verify_fit"),
    "fit_other": ("fit_model",),
}
COUNTED = ("fit_model", "gauss_newton_step", "shadow_search")
SETS = ("hard v3", "field v3", "field hybrid")


@dataclass
class Config:
    n: int = 300
    commit: str = None
    label: str = "after"
    readme: bool = False
    progress: bool = True


class Profiler:
    """Exclusive wall time per phase and call counts, for one image at a time: wraps the
    module's phase functions in place (they call each other through module globals)."""

    def __init__(self, mod):
        self.mod = mod
        self.stack = []
        self.t = dict.fromkeys(PHASES, 0.0)
        self.calls = dict.fromkeys(COUNTED, 0)
        self.proposed = 0
        self.shadows = 0
        for phase, names in PHASES.items():
            for name in names:
                setattr(mod, name, self._timed(getattr(mod, name), phase, name))
        for name in ("gauss_newton_step",):
            setattr(mod, name, self._counted(getattr(mod, name), name))

    def _timed(self, f, phase, name):
        @functools.wraps(f)
        def wrapper(*a, **k):
            t0 = time.perf_counter()
            self.stack.append(0.0)                 # time spent in nested phases
            if name in self.calls:
                self.calls[name] += 1
            try:
                out = f(*a, **k)
            finally:
                dt = time.perf_counter() - t0
                inner = self.stack.pop()
                self.t[phase] += dt - inner
                if self.stack:
                    self.stack[-1] += dt
            if name == "propose_candidates":
                self.proposed += len(out)
            elif name == "shadow_search" and out is not None:
                self.shadows += 1
            return out
        return wrapper

    def _counted(self, f, name):
        @functools.wraps(f)
        def wrapper(*a, **k):
            self.calls[name] += 1
            return f(*a, **k)
        return wrapper

    def reset(self):
        self.t = dict.fromkeys(PHASES, 0.0)
        self.calls = dict.fromkeys(COUNTED, 0)
        self.proposed = self.shadows = 0


def profile_set(mod, prof, call, items, desc, progress):
    """Per image: total ms, each phase's ms, the counts."""
    from tqdm import tqdm
    rows = []
    for item in tqdm(items, desc=desc, disable=not progress):
        prof.reset()
        t0 = time.perf_counter()
        call(*item)
        total = (time.perf_counter() - t0) * 1e3
        ph = {p: v * 1e3 for p, v in prof.t.items()}
        ph["other"] = total - sum(ph.values())
        rows.append({"total": total, **ph, "proposed": prof.proposed,
                     "fitted": prof.calls["fit_model"], "steps": prof.calls["gauss_newton_step"],
                     "shadow_searches": prof.calls["shadow_search"],
                     "shadows_kept": prof.shadows})
    return summarise(rows)


def summarise(rows):
    keys = rows[0].keys()
    a = {k: np.array([r[k] for r in rows], np.float64) for k in keys}
    ms = {k: {"mean": round(float(a[k].mean()), 4), "median": round(float(np.median(a[k])), 4)}
          for k in ("total", *PHASES, "other")}
    counts = {k: {"mean": round(float(a[k].mean()), 3), "median": float(np.median(a[k])),
                  "max": int(a[k].max())}
              for k in ("proposed", "fitted", "steps", "shadow_searches", "shadows_kept")}
    return {"n": len(rows), "ms": ms, "counts": counts}


def run(cfg):
    import cv2
    cv2.setNumThreads(1)
    if cfg.commit:
        mod, commit = module_at_commit("baseline_v3", cfg.commit)
    else:
        import subprocess
        import baseline_v3 as mod
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True,
                                text=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "baseline_v3.py"], cwd=ROOT,
                               capture_output=True, text=True).stdout.strip()
        commit += " (+ working tree changes)" if dirty else ""
    if cfg.n < 1:
        raise UserError(f"--n must be at least 1, got {cfg.n}")
    import methods
    hard = np.asarray(load_split("hard", "val")[0][:cfg.n])
    field = np.asarray(load_split("field", "val")[0][:cfg.n])
    h = mod.Hybrid(methods.model_path("hybrid", "field"), 1)
    starts = outputs_to_pose(ort_outputs(h.sess, field))
    for im, st in zip(field[:2], starts[:2]):    # warm-up: compiled kernels load on first call
        mod.detect_v3(hard[0])
        h.from_starts(im[None], st[None])
    h.n = h.searched = h.fallbacks = 0
    prof = Profiler(mod)
    sets = {
        "hard v3": profile_set(mod, prof, mod.detect_v3, [(im,) for im in hard], "hard v3",
                               cfg.progress),
        "field v3": profile_set(mod, prof, mod.detect_v3, [(im,) for im in field], "field v3",
                                cfg.progress),
        "field hybrid": profile_set(mod, prof, lambda im, s: h.from_starts(im[None], s[None]),
                                    list(zip(field, starts)), "field hybrid", cfg.progress),
    }
    return {"commit": commit, "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "images": f"first {cfg.n} val images of hard and field",
            "env": environment_info(1), "sets": sets}


def block(doc):
    """The FINDINGS.md table: per phase, mean ms per image, each section side by side."""
    labels = [k for k in ("before", "after") if k in doc["sections"]]
    labels += [k for k in doc["sections"] if k not in labels]
    secs = [doc["sections"][k] for k in labels]
    head = "| phase (mean ms / image) | " + " | ".join(
        f"{s} · {lab}" for s in SETS for lab in labels) + " |"
    rows = [head, "|" + "---|" * (1 + len(SETS) * len(labels))]
    order = ["candidates", "coarse", "blur_search", "shadow_search", "fine", "verify",
             "fit_other", "other", "total"]
    for p in order:
        cells = [f"{sec['sets'][s]['ms'][p]['mean']:.2f}" for s in SETS for sec in secs]
        name = f"**{p}**" if p == "total" else p
        rows.append(f"| {name} | " + " | ".join(cells) + " |")
    rows.append("| median total | " + " | ".join(
        f"{sec['sets'][s]['ms']['total']['median']:.2f}" for s in SETS for sec in secs) + " |")
    for c in ("proposed", "fitted", "steps", "shadow_searches"):
        rows.append(f"| {c} (mean per image) | " + " | ".join(
            f"{sec['sets'][s]['counts'][c]['mean']:.2f}" for s in SETS for sec in secs) + " |")
    notes = "; ".join(f"{lab}: commit {doc['sections'][lab]['commit'][:12]}, "
                      f"{doc['sections'][lab]['date']}" for lab in labels)
    env = secs[-1]["env"]
    return ("\n".join(rows) + "\n\n"
            f"Generated by `python v3_profile.py` from `out/v3_profile.json` "
            f"({secs[-1]['images']}, 1 thread, {env['cpu']}, {env['machine']}; the machine was "
            f"shared with other jobs, so read the shares, not the absolute figures; {notes}).")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=Config.n, help="images per set")
    ap.add_argument("--commit", default=None, help="profile baseline_v3.py as this commit held it")
    ap.add_argument("--label", default=Config.label, help="the section of out/v3_profile.json")
    ap.add_argument("--readme", action="store_true", help="rewrite FINDINGS.md's block")
    ap.add_argument("--block-only", action="store_true",
                    help="only rewrite FINDINGS.md's block from the JSON")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    import json
    doc = json.loads(OUT.read_text()) if OUT.exists() else {"sections": {}}
    if not a.block_only:
        cfg = Config(a.n, a.commit, a.label, a.readme, not a.no_progress)
        doc["sections"][a.label] = run(cfg)
        write_json_atomic(OUT, doc)
        for s in SETS:
            r = doc["sections"][a.label]["sets"][s]
            print(f"{a.label} {s}: {r['ms']['total']['mean']:.2f} ms/img mean, " + ", ".join(
                f"{p} {r['ms'][p]['mean']:.2f}" for p in (*PHASES, "other")))
        print(f"wrote {OUT}")
    if a.readme or a.block_only:
        write_readme_block(block(doc), MARK_BEGIN, MARK_END, FINDINGS)
        print(f"wrote the {MARK_BEGIN} block of {FINDINGS.name}")


def block_in_findings():
    """The block as FINDINGS.md holds it (tests compare it with block(out/v3_profile.json))."""
    return marked_block(FINDINGS.read_text(), MARK_BEGIN, MARK_END)


if __name__ == "__main__":
    run_main(main)
