"""Tier 1: v3's answers on another CPU still pass the comparison with the tracked answers.

tools/other_cpu.py re-runs v3 with its numba kernels compiled for baseline x86-64 (and OpenCV on its
SSE paths) instead of this CPU. Here its first step, in a child process: on the first 12 hard
val images the answers must differ from the tracked runs/cv_v3_hard/preds_val.npy in some
bytes -- else the simulated CPU simulates nothing and the pass below proves nothing -- and
agree within tolerances.TOL_PRED_XY_M / TOL_PRED_YAW with the same detections. The rest of
tools/other_cpu.py (tier-1 tests, tier 2, and pbr rendered as an AVX2 machine's Dr.Jit renders it,
under the other CPU) is a CI step after ./verify.sh.
Quick with numba's cache warm; slow when it compiles the generic build first.
"""
import json

import pytest

import common
from tools import other_cpu
from conftest import run_script
from infra.tolerances import TOL_PRED_XY_M, TOL_PRED_YAW


def test_v3_on_a_simulated_other_cpu_keeps_the_tracked_answers():
    try:
        common.load_split("hard", "val")
    except common.UserError as e:
        pytest.skip(f"needs data/hard ({e})")
    p = run_script("-c", other_cpu.MEASURE, 12, "hard", env=other_cpu.env(), timeout=300)
    res = json.loads(p.stdout.strip().splitlines()[-1])
    assert res["codegen"][1] == other_cpu.OTHER_CPU["NUMBA_CPU_NAME"] == "generic"
    m = res["hard"]
    assert m["n"] == 12 and m["n_detected"] == 12
    # measured: 4 of these 12 differ, by at most 6.9e-18 m (yaw: none)
    assert m["n_bytes_differ"] > 0, "the simulated CPU gave this CPU's bytes: it tests nothing"
    assert m["max_dxy_m"] <= TOL_PRED_XY_M and m["max_dyaw_rad"] <= TOL_PRED_YAW
    assert m["failures"] == []
