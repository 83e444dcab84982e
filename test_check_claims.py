"""verify.sh's tiers 2 and 3 must be able to fail: a tracked figure that no longer
reproduces has to turn the check red, and an untouched one must keep it green.

    pytest -q test_check_claims.py      # ~15 s
"""
import json
import subprocess
import sys
from pathlib import Path

import pytest

import check_claims as cc

ROOT = Path(__file__).resolve().parent


def run(*args, check=True):
    return subprocess.run([sys.executable, *map(str, args)], cwd=ROOT, check=check,
                          capture_output=True, text=True, timeout=600)


def metrics(**over):
    m = {"n": 2000, "n_detected": 2000, "median_xy_mm": 0.029, "p95_xy_mm": 0.124,
         "mean_xy_mm": 0.042, "median_yaw_deg": 0.051, "p95_yaw_deg": 0.22,
         "radial_bias_mm": -0.0003}
    return {**m, **over}


def test_identical_figures_pass():
    assert cc.compare("x", metrics(), metrics()) == []


def test_small_figures_are_held_to_a_few_percent():
    # 0.029 -> 0.035 mm is +20 %: well inside an absolute 0.02 mm, and must still fail
    bad = cc.compare("v3", metrics(), metrics(median_xy_mm=0.035))
    assert len(bad) == 1 and "median_xy_mm" in bad[0]
    assert cc.compare("v3", metrics(), metrics(median_xy_mm=0.0295)) == []


def test_large_figures_use_the_absolute_bound():
    assert cc.tolerance("median_xy_mm", 3.24) == 0.02
    assert cc.compare("v1", metrics(median_xy_mm=3.24), metrics(median_xy_mm=3.25)) == []
    assert cc.compare("v1", metrics(median_xy_mm=3.24), metrics(median_xy_mm=3.30)) != []


def test_detection_count_and_size_must_match():
    assert any("detected" in b for b in cc.compare("r", metrics(n_detected=217),
                                                   metrics(n_detected=218)))
    assert "scored 500 val images" in cc.compare("r", metrics(), metrics(n=500))[0]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("claims")
    data, runs = root / "data", root / "runs"
    run("gen_dataset.py", "--regime", "hard", "--n", 64, "--n-val", 32, "--data", data)
    run("baseline_cv.py", "--regime", "hard", "--method", "sat", "--data", data,
        "--out", runs / "cv_sat_hard", "--no-progress")
    return data, runs


def test_tier2_end_to_end_green_then_red(tiny):
    data, runs = tiny
    ok = run("check_claims.py", "--tier", "2", "--runs", runs, "--data", data)
    assert "1 runs checked, 0 mismatches" in ok.stdout
    p = runs / "cv_sat_hard" / "metrics.json"
    m = json.loads(p.read_text())
    p.write_text(json.dumps({**m, "median_xy_mm": m["median_xy_mm"] + 0.1}))
    bad = run("check_claims.py", "--tier", "2", "--runs", runs, "--data", data, check=False)
    assert bad.returncode == 1
    assert "MISMATCH cv_sat_hard: median_xy_mm" in bad.stdout
