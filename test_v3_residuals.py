"""Smoke test for v3_residuals.py: it runs end to end at a tiny size, as a subprocess, on a
16 + 16 image hard dataset in a temporary folder, and writes the figure and a JSON with
native and supersampled scores of the same seeded poses.

    pytest -q test_v3_residuals.py       # ~10 s
"""
import json
import math
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent


def run(*args):
    return subprocess.run([sys.executable, *map(str, args)], cwd=ROOT, check=True,
                          capture_output=True, text=True, timeout=300)


def test_v3_residuals_smoke(tmp_path):
    data, out = tmp_path / "data", tmp_path / "fig" / "v3.png"
    run("gen_dataset.py", "--regime", "hard", "--n", 16, "--n-val", 16, "--data", data)
    r = run("v3_residuals.py", "--data", data, "--out", out, "--n-super", 6, "--seed", 3,
            "--no-progress")
    assert out.stat().st_size > 0 and "wrote" in r.stdout
    m = json.loads(out.with_suffix(".json").read_text())
    ss = m["supersampling"]
    assert ss["n"] == 6 and ss["seed"] == 3
    assert ss["samples_per_px_supersampled"] == ss["samples_per_px_native"] * ss["factor"] ** 2
    for k in ("native", "supersampled"):
        assert ss[k]["n"] == 6
        for f in ("median_xy_mm", "p95_xy_mm", "median_yaw_deg", "p95_yaw_deg"):
            assert f in ss[k]
    assert math.isfinite(ss["supersampled"]["median_xy_mm"])
    assert math.isfinite(ss["supersampled"]["median_yaw_deg"])
    assert m["val"]["n"] == 16
    bins = m["val_yaw_bins"]
    assert bins[0]["lo_deg"] == 0.0 and bins[-1]["hi_deg"] == 45.0
    assert sum(b["n"] for b in bins) == m["val"]["n_detected"]
    assert not list(out.parent.glob("*.tmp*"))          # no temporary file left behind
