"""Where v3's time goes, phase by phase: per image, on 1 thread.

Runs v3 (detect_v3) on the first --n hard and field val images, and the hybrid's second
stage (refine from the deployed field network's start, v3's search where it diverges) on
the same field images, with every phase function of v3 wrapped by a timer: the
candidates (candidate_blobs, propose_candidates, chroma_mask, blobs_of), coarse_steps, the
blur search (search_blur_and_shadow, its pixel choice included), shadow_search, fine_steps,
the verification (shape_check, verify_fit), the rest of fit_model (setup and result) and
the rest of the call ("other"). Each phase's time is exclusive (a phase called inside
another is not counted twice). It also counts, per image, the candidates proposed and
fitted, the Gauss-Newton steps (coarse and fine) and the shadow searches. The network's own
time is not in the hybrid's figures (its starts are computed before timing).

Both versions are profiled in one run, image by image in turn (the machine is shared:
a load then falls on both alike): "before" is baseline_v3.py as --commit held it (default:
main before the v3 speed-ups, bench_v3.OLD_COMMIT; infra.git_versions.module_at_commit), "after"
the working tree's package v3/. Each section records the commit it measured. The very first profile,
made alone before any change (the same 300 + 300 + 300 images), is kept as "first_before".

Reads  data/hard/val_*.npy, data/field/val_*.npy, runs/cnn_centre_field_n24k/model.onnx
Writes out/v3_profile.json, with --readme the block of FINDINGS.md between
       <!-- v3profile:begin --> and <!-- v3profile:end -->

    python analyses/v3_profile.py --readme          # 300 + 300 + 300 images, twice
                                           # (its time: "v3 profile" in data/step_times.json, each run's)
    python analyses/v3_profile.py --block-only      # only rewrite the block from the JSON
"""
import argparse
import functools
import os
import time
from dataclasses import dataclass

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")            # the profile is of one thread

import numpy as np  # noqa: E402

import sys
from pathlib import Path

if not __package__:   # run as a file (python analyses/x.py): import from the repo root, not analyses/
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common import OUT_DIR, ROOT, UserError, load_split, ort_outputs, outputs_to_pose  # noqa: E402
from infra.doc_blocks import marked_block, write_readme_block  # noqa: E402
from infra.files import write_json_atomic  # noqa: E402
from infra.git_versions import module_at_commit  # noqa: E402
from infra.machine import environment_info  # noqa: E402
from infra.processes import run_main  # noqa: E402

OUT = OUT_DIR / "v3_profile.json"
MARK_BEGIN, MARK_END = "<!-- v3profile:begin -->", "<!-- v3profile:end -->"
FINDINGS = ROOT / "FINDINGS.md"
# phase -> the v3 functions whose (exclusive) time it is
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
    commit: str = "d6e0c7ce62abc7014639187068a7f11ffb905871"   # = bench_v3.OLD_COMMIT
    readme: bool = False
    progress: bool = True


class Profiler:
    """Exclusive wall time per phase and call counts, for one image at a time: wraps the
    phase functions in place, in every one of `mods` that holds them (they call each other
    through module globals: one module for the old single-file v3, each of the package's
    for the new, where a function is also a global of the modules that import it), until
    restore()."""

    def __init__(self, mods):
        self.mods = list(mods)
        self.stack = []
        self.t = dict.fromkeys(PHASES, 0.0)
        self.calls = dict.fromkeys(COUNTED, 0)
        self.proposed = 0
        self.shadows = 0
        self.saved = []
        for phase, names in PHASES.items():
            for name in names:
                self._wrap(name, lambda f, phase=phase, name=name: self._timed(f, phase, name))
        for name in ("gauss_newton_step",):
            self._wrap(name, lambda f, name=name: self._counted(f, name))

    def _wrap(self, name, make):
        """Replace function `name` by make(function) wherever the modules hold it."""
        wrapped = {}
        for mod in self.mods:
            f = getattr(mod, name, None)
            if f is None:
                continue
            if id(f) not in wrapped:
                wrapped[id(f)] = make(f)
            self.saved.append((mod, name, f))
            setattr(mod, name, wrapped[id(f)])

    def restore(self):
        """Put the modules' own functions back."""
        for mod, name, f in reversed(self.saved):
            setattr(mod, name, f)
        self.saved = []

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


def profile_sets(runs, items, call, desc, progress):
    """Per image, each version's call in turn (their order alternating image by image, so
    a load on the shared machine falls on both alike): {label: summarise(rows)}."""
    from tqdm import tqdm
    rows = {label: [] for label in runs}
    labels = list(runs)
    for j, item in enumerate(tqdm(items, desc=desc, disable=not progress)):
        for label in labels[j % 2:] + labels[:j % 2]:
            prof, h, mod = runs[label]
            prof.reset()
            t0 = time.perf_counter()
            call(mod, h, *item)
            total = (time.perf_counter() - t0) * 1e3
            ph = {p: v * 1e3 for p, v in prof.t.items()}
            ph["other"] = total - sum(ph.values())
            rows[label].append({"total": total, **ph, "proposed": prof.proposed,
                                "fitted": prof.calls["fit_model"],
                                "steps": prof.calls["gauss_newton_step"],
                                "shadow_searches": prof.calls["shadow_search"],
                                "shadows_kept": prof.shadows})
    return {label: summarise(r) for label, r in rows.items()}


def summarise(rows):
    keys = rows[0].keys()
    a = {k: np.array([r[k] for r in rows], np.float64) for k in keys}
    ms = {k: {"mean": round(float(a[k].mean()), 4), "median": round(float(np.median(a[k])), 4)}
          for k in ("total", *PHASES, "other")}
    counts = {k: {"mean": round(float(a[k].mean()), 3), "median": float(np.median(a[k])),
                  "max": int(a[k].max())}
              for k in ("proposed", "fitted", "steps", "shadow_searches", "shadows_kept")}
    return {"n": len(rows), "ms": ms, "counts": counts}


def package_modules():
    """The package v3's modules, each imported."""
    import importlib
    import pkgutil
    import v3
    return [importlib.import_module(f"v3.{m.name}") for m in pkgutil.iter_modules(v3.__path__)]


def run(cfg):
    """Both versions, interleaved: {"before": section, "after": section}."""
    import subprocess
    from types import SimpleNamespace
    import cv2
    import methods
    from v3.detect import detect_v3
    from v3.hybrid import Hybrid
    new = SimpleNamespace(Hybrid=Hybrid, detect_v3=detect_v3)   # as the old module has them
    cv2.setNumThreads(1)
    if cfg.n < 1:
        raise UserError(f"--n must be at least 1, got {cfg.n}")
    old, old_commit = module_at_commit("baseline_v3", cfg.commit)
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True,
                          text=True).stdout.strip()
    dirty = subprocess.run(["git", "status", "--porcelain", "baseline_v3.py", "v3"], cwd=ROOT,
                           capture_output=True, text=True).stdout.strip()
    hard = np.asarray(load_split("hard", "val")[0][:cfg.n])
    field = np.asarray(load_split("field", "val")[0][:cfg.n])
    runs = {}
    for label, mod, mods in (("before", old, [old]), ("after", new, package_modules())):
        h = mod.Hybrid(methods.model_path("hybrid", "field"), 1)
        for im in field[:2]:            # warm-up: compiled kernels load on their first call
            mod.detect_v3(hard[0])
            h.from_starts(im[None], outputs_to_pose(ort_outputs(h.sess, im[None])))
        runs[label] = (Profiler(mods), h, mod)
    starts = outputs_to_pose(ort_outputs(runs["after"][1].sess, field))
    v3 = lambda mod, h, im: mod.detect_v3(im)                                # noqa: E731
    hyb = lambda mod, h, im, s: h.from_starts(im[None], s[None])             # noqa: E731
    sets = {"hard v3": profile_sets(runs, [(im,) for im in hard], v3, "hard v3", cfg.progress),
            "field v3": profile_sets(runs, [(im,) for im in field], v3, "field v3", cfg.progress),
            "field hybrid": profile_sets(runs, list(zip(field, starts)), hyb, "field hybrid",
                                         cfg.progress)}
    for prof, _, _ in runs.values():
        prof.restore()
    common = {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
              "images": f"first {cfg.n} val images of hard and field",
              "env": environment_info(1)}
    return {label: {"commit": commit, **common, "sets": {k: v[label] for k, v in sets.items()}}
            for label, commit in (("before", old_commit),
                                  ("after", head + (" + working tree" if dirty else "")))}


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
            f"Generated by `python analyses/v3_profile.py` from `out/v3_profile.json` "
            f"({secs[-1]['images']}, 1 thread, {env['cpu']}, {env['machine']}; the machine was "
            f"shared with other jobs, so read the shares, not the absolute figures; {notes}).")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=Config.n, help="images per set")
    ap.add_argument("--commit", default=Config.commit,
                    help="the 'before' version: baseline_v3.py as this commit held it")
    ap.add_argument("--readme", action="store_true", help="rewrite FINDINGS.md's block")
    ap.add_argument("--block-only", action="store_true",
                    help="only rewrite FINDINGS.md's block from the JSON")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    import json
    doc = json.loads(OUT.read_text()) if OUT.exists() else None
    if a.block_only and doc is None:
        raise UserError(f"no {OUT}: run python analyses/v3_profile.py first")
    if not a.block_only:
        first = (doc or {}).get("first_before")
        doc = {"sections": run(Config(a.n, a.commit, a.readme, not a.no_progress))}
        if first:
            doc["first_before"] = first
        write_json_atomic(OUT, doc)
        for label, sec in doc["sections"].items():
            for s in SETS:
                r = sec["sets"][s]
                print(f"{label} {s}: {r['ms']['total']['mean']:.2f} ms/img mean, " + ", ".join(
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
