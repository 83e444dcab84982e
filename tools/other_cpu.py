"""The checks that compare host-compiled float code with tracked files, re-run as on another CPU.

The tracked answers (runs/*/preds_val.npy, out/*) were made on one machine; a clone runs on
another, whose CPU may round v3's numba kernels and OpenCV's dispatched kernels differently
(an AMD EPYC moved v3's answers by 2e-17 m). This runs those checks again on this machine with
the compiled code built for another CPU (OTHER_CPU below; infra/tolerances.py says what each setting
simulates and what it moved), so a byte-exact comparison, or a tolerance too tight for
another CPU's rounding, fails here and not first on a user's machine:

  1. proof that the simulation changes something: v3 on the first --n val images of each
     --regimes against the tracked runs/cv_v3_<regime>/preds_val.npy must differ in some bytes
     (else this CPU is not simulating another one) and agree within TOL_PRED_XY_M /
     TOL_PRED_YAW, with the same detections; the max differences are printed
  2. the tier-1 tests that compare against tracked answers or compiled against NumPy code
     (TESTS), under pytest
  3. tier 2 for v3 and v2 on hard and easy: the runs re-made on the full val split and their
     figures compared with the tracked metrics (tools/check_claims.py, analyses skipped)
  4. pbr as another CPU renders it: this commit's quick sample rendered under the simulated
     Dr.Jit target into data/other_cpu/ (some images must differ in bytes from the tracked
     set, else nothing was simulated), then tier 2 (the classical and hybrid pbr runs) and
     tier 3 (the pbr-trained networks and the cross-renderer table) on it: the tolerant path
     of infra/sample_check.py, image within the pixel budget and answers per image

    python tools/other_cpu.py                      # all four (CI, after ./verify.sh)
    python tools/other_cpu.py --only measure --n 12 --regimes hard    # step 1 alone (tests/test_other_cpu.py)

numba keeps the other CPU's build next to the host's in its cache (__pycache__/*.nbi is keyed
by CPU name and features), so the first run compiles (~20 s) and later runs load it.
Reads data/{hard,easy}, runs/cv_v3_*, runs/cv_v2_*, the pbr runs; writes numba's cache and
data/other_cpu/ (the pbr sample as the other CPU renders it, and links to the MuJoCo sets).
Exit 0 when every step passed, 1 when one failed, 2 on missing input.
"""
import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

if not __package__:   # run as a file (python tools/x.py): import from the repo root, not tools/
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common import ROOT, UserError
from infra.processes import run_main

# numba: kernels for baseline x86-64 (SSE2, no AVX, no FMA); OpenCV: its SSE code paths;
# Dr.Jit (the pbr renderer): an AVX2 machine's kernels, 8 lanes (render_pbr.LLVM_TARGET_ENV)
OTHER_CPU = {"NUMBA_CPU_NAME": "generic",
             "OPENCV_CPU_DISABLE": "AVX512-SKX,AVX512-CLX,AVX2,FP16,AVX",
             "PBR_LLVM_TARGET": "haswell::8"}
# step 4: the quick start's pbr sample rendered as that CPU renders it, beside data/ (the
# MuJoCo sets linked in: renderers.check reads every column of its table)
PBR_ROOT = ROOT / "data" / "other_cpu"
PBR_RUNS = ["cv_sat", "cv_v2", "cv_v3", "hybrid"]

TESTS = ["tests/test_renderers.py::test_v3_linear_response_keeps_the_tracked_answers",
         "tests/test_pipeline.py::test_baseline_cv_smoke",
         "tests/test_pipeline.py::test_baseline_v2_smoke",
         "tests/test_bench_v3.py",
         "tests/test_v3_repeatable.py",
         "tests/test_hybrid.py::test_a_start_on_nothing_hands_over_to_v3s_candidate_search"]
TIER2 = ["--tier", "2", "--methods", "cv_v3", "cv_v2", "--regimes", "hard", "easy",
         "--skip-analyses"]

# step 1, run in a child process so that OTHER_CPU is set before numba and cv2 load
MEASURE = r"""
import json, sys
import numpy as np
import common, v3.detect
from infra import sample_check
from numba.core.registry import cpu_target
n, out = int(sys.argv[1]), {"codegen": list(map(str, cpu_target.target_context.codegen().magic_tuple()[:2]))}
for r in sys.argv[2:]:
    images = common.load_split(r, "val")[0]
    want = np.load(common.run_dir("cv_v3", r) / "preds_val.npy")[:n]
    got = np.array([v3.detect.detect_v3(np.asarray(im)) for im in images[:n]])
    ok = ~np.isnan(want).any(1)
    out[r] = {"n": len(got), "n_detected": int(ok.sum()),
              "n_bytes_differ": int((got.view(np.uint64) != want.view(np.uint64)).any(1).sum()),
              "max_dxy_m": float(np.abs(got[ok, :2] - want[ok, :2]).max(initial=0.0)),
              "max_dyaw_rad": float(np.abs(common.yaw_distance(got[ok, 2], want[ok, 2])).max(initial=0.0)),
              "failures": sample_check.compare_preds(f"cv_v3_{r}", want, got, sample_check.full_set(r, len(got)))}
print(json.dumps(out))
"""


def env():
    e = dict(os.environ, **OTHER_CPU)
    e.setdefault("OMP_NUM_THREADS", "1")
    e.setdefault("MUJOCO_GL", "egl")       # as verify.sh: the smoke tests render
    return e


def measure(n, regimes):
    """Step 1: {'codegen': [triple, cpu], regime: {...}} from a child under OTHER_CPU."""
    for r in regimes:      # a missing split is missing input (exit 2), not a failure
        from common import load_split
        load_split(r, "val")
    p = subprocess.run([sys.executable, "-c", MEASURE, str(n), *regimes], cwd=ROOT, env=env(),
                       capture_output=True, text=True)
    if p.returncode:
        raise RuntimeError(f"the measurement under {OTHER_CPU} failed:\n{p.stderr[-2000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def measure_failures(res):
    bad = []
    if res["codegen"][1] != OTHER_CPU["NUMBA_CPU_NAME"]:
        bad.append(f"numba compiled for {res['codegen'][1]}, not {OTHER_CPU['NUMBA_CPU_NAME']}")
    for r, m in res.items():
        if r == "codegen":
            continue
        print(f"  v3 {r} first {m['n']} val images vs runs/cv_v3_{r}: {m['n_bytes_differ']} "
              f"differ in their bytes, max |dxy| {m['max_dxy_m']:.2g} m, "
              f"max |dyaw| {m['max_dyaw_rad']:.2g} rad")
        bad += m["failures"]
    if not any(m["n_bytes_differ"] for r, m in res.items() if r != "codegen"):
        bad.append("no answer changed under the simulated CPU: it simulates nothing here")
    return bad


def pbr_step():
    """Step 4: failure lines (empty when it passed)."""
    from common import REGIMES, get_regime, load_split, quick_regimes
    PBR_ROOT.mkdir(parents=True, exist_ok=True)
    for r in REGIMES:          # the full MuJoCo sets, shared (read only)
        link = PBR_ROOT / r
        if not get_regime(r).quick_val and not link.exists():
            link.symlink_to(Path("..") / r)
    bad = []
    for r in quick_regimes():
        cmd = [sys.executable, "gen_dataset.py", "--regime", r, "--quick", "--workers", "2",
               "--no-progress", "--data", str(PBR_ROOT)]
        if subprocess.run(cmd, cwd=ROOT, env=env()).returncode:
            return [f"rendering data/other_cpu/{r} under the simulated CPU failed"]
        _, _, meta = load_split(r, "val", PBR_ROOT)
        if meta.get("pbr_llvm_target") != OTHER_CPU["PBR_LLVM_TARGET"]:
            # rendered before, for another target (or the host): render it again
            shutil.rmtree(PBR_ROOT / r)
            if subprocess.run(cmd, cwd=ROOT, env=env()).returncode:
                return [f"rendering data/other_cpu/{r} under the simulated CPU failed"]
            _, _, meta = load_split(r, "val", PBR_ROOT)
        from infra import sample_check
        images = load_split(r, "val", PBR_ROOT)[0]
        smp = sample_check.sample_of(r, images, meta, get_regime(r).n_val)
        print(f"  {smp.line}")
        if smp.same.all():
            bad.append(f"data/other_cpu/{r}: every image byte-identical to the tracked set's: "
                       f"the simulated Dr.Jit target changed nothing here")
    # each renderer hold-out's sample, rendered the same way, its rows re-predicted
    # (analyses/renderer_holdout.py)
    from analyses import renderer_holdout as H
    for r, h in H.HOLDOUTS.items():
        if not H.paths(r)[0].exists():
            continue
        root = PBR_ROOT / f"holdout_{r}"
        cmd = [sys.executable, "gen_dataset.py", "--regime", r, "--quick", "--quick-n",
               str(h.sample_n), "--seed", str(h.seed), "--n-val", str(h.n),
               "--workers", "2", "--no-progress", "--data", str(root)]
        _, _, meta = (load_split(r, "val", root) if (root / r / "meta.json").exists() else (0, 0, {}))
        if meta.get("pbr_llvm_target") != OTHER_CPU["PBR_LLVM_TARGET"]:
            shutil.rmtree(root, ignore_errors=True)
        if subprocess.run(cmd, cwd=ROOT, env=env()).returncode:
            return bad + [f"rendering data/other_cpu/holdout_{r} under the simulated CPU failed"]
        code = ("import sys; from analyses import renderer_holdout as H; "
                "b = H.check(sys.argv[1], regimes=[sys.argv[2]]); "
                "[print('MISMATCH', x) for x in b]; sys.exit(1 if b else 0)")
        if subprocess.run([sys.executable, "-c", code, str(PBR_ROOT), r], cwd=ROOT, env=env()).returncode:
            bad.append(f"the {r} hold-out check on data/other_cpu failed (its MISMATCH lines above)")
    # the analyses on pbr images (v3's fits on pbr train's first images, the networks on the
    # pbr sample): pbr train's subset rendered the same way, then their tier-2 checks
    from tools import analysis_checks as A
    sub = PBR_ROOT / A.PBR_SUBSET
    _, _, meta = (load_split("pbr", "train", sub) if (sub / "pbr" / "meta.json").exists()
                  else (0, 0, {}))
    if meta.get("pbr_llvm_target") != OTHER_CPU["PBR_LLVM_TARGET"]:
        shutil.rmtree(sub, ignore_errors=True)
        cmd = [sys.executable, "gen_dataset.py", "--regime", "pbr", "--n", str(A.PBR_K),
               "--n-val", "1", "--workers", "2", "--no-progress", "--data", str(sub)]
        if subprocess.run(cmd, cwd=ROOT, env=env()).returncode:
            return bad + [f"rendering data/other_cpu/{A.PBR_SUBSET} under the simulated CPU failed"]
    code = ("import sys; from tools import analysis_checks as A; b = A.check(sys.argv[1], only=['pbr train analyses', "
            "'augment']); [print('MISMATCH', x) for x in b]; sys.exit(1 if b else 0)")
    if subprocess.run([sys.executable, "-c", code, str(PBR_ROOT)], cwd=ROOT, env=env()).returncode:
        bad.append("the pbr analyses' checks on data/other_cpu failed (their MISMATCH lines above)")
    for tier, extra in ((2, ["--methods", *PBR_RUNS, "--skip-analyses"]), (3, ["--skip-predict"])):
        cmd = [sys.executable, "tools/check_claims.py", "--tier", str(tier), "--regimes",
               *quick_regimes(), "--data", str(PBR_ROOT), *extra]
        if subprocess.run(cmd, cwd=ROOT, env=env()).returncode:
            bad.append(f"tier {tier} on data/other_cpu failed (its MISMATCH lines above)")
    return bad


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=50, help="step 1: first val images per regime")
    ap.add_argument("--regimes", nargs="+", default=["hard", "easy"], help="step 1's regimes")
    ap.add_argument("--only", choices=("measure", "tests", "tier2", "pbr"), default=None)
    a = ap.parse_args(argv)
    print(f"== other_cpu: {' '.join(f'{k}={v}' for k, v in OTHER_CPU.items())}")
    failed, t0 = [], time.time()
    if a.only in (None, "measure"):
        t = time.time()
        try:
            bad = measure_failures(measure(a.n, a.regimes))
        except UserError as e:
            raise UserError(f"{e} (tools/other_cpu.py needs the val renders)")
        for b in bad:
            print(f"  FAIL {b}")
        print(f"== step 1 (v3 against the tracked answers): {'FAIL' if bad else 'ok'}, "
              f"{time.time() - t:.0f} s")
        failed += ["measure"] if bad else []
    for step, cmd in (("tests", [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                                 *TESTS]),
                      ("tier2", [sys.executable, "tools/check_claims.py", *TIER2])):
        if a.only not in (None, step):
            continue
        t = time.time()
        rc = subprocess.run(cmd, cwd=ROOT, env=env()).returncode
        print(f"== {step}: {'ok' if rc == 0 else f'FAIL (exit {rc})'}, {time.time() - t:.0f} s")
        failed += [step] if rc else []
    if a.only in (None, "pbr"):
        t = time.time()
        bad = pbr_step()
        for b in bad:
            print(f"  FAIL {b}")
        print(f"== pbr (re-rendered as another CPU would): {'FAIL' if bad else 'ok'}, "
              f"{time.time() - t:.0f} s")
        failed += ["pbr"] if bad else []
    print(f"== other_cpu: {'FAILED: ' + ', '.join(failed) if failed else 'all passed'} in "
          f"{time.time() - t0:.0f} s")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(run_main(main))
