"""Smoke test for analyses/v3_residuals.py: it runs end to end at a tiny size, as a subprocess, on a
16 + 16 image hard dataset in a temporary folder, and writes the figure and a JSON with
native and supersampled scores of the same seeded poses.

    pytest -q test_v3_residuals.py
"""
import json
import math

from conftest import ROOT, run_script


def test_v3_residuals_smoke(tmp_path):
    data, out = tmp_path / "data", tmp_path / "fig" / "v3.png"
    run_script("gen_dataset.py", "--regime", "hard", "--n", 16, "--n-val", 16, "--data", data)
    r = run_script("analyses/v3_residuals.py", "--data", data, "--out", out, "--n-super", 12, "--seed", 3,
            "--no-progress")
    assert out.stat().st_size > 0 and "wrote" in r.stdout
    m = json.loads(out.with_suffix(".json").read_text())
    ss = m["supersampling"]
    assert ss["n"] == 12 and ss["seed"] == 3
    # the renderer's multisample count, read from the compiled model, must be scene.xml's
    # (MuJoCo's default is 4 when the attribute is absent)
    import xml.etree.ElementTree as ET
    q = ET.parse(ROOT / "scene.xml").getroot().find(".//quality")
    assert ss["samples_per_px_native"] == int(q.get("offsamples", 4))
    # the finding itself, on 12 poses: more samples per pixel, a better fit
    assert ss["native"]["n_detected"] == ss["supersampled"]["n_detected"] == 12
    assert ss["supersampled"]["median_xy_mm"] < 0.5 * ss["native"]["median_xy_mm"]
    assert ss["native"]["median_xy_mm"] < 0.2              # v3 is sub-0.2 mm at 4 samples
    assert math.isfinite(ss["supersampled"]["median_yaw_deg"])
    assert m["val"]["n"] == 16
    bins = m["val_yaw_bins"]
    assert bins[0]["lo_deg"] == 0.0 and bins[-1]["hi_deg"] == 45.0
    assert sum(b["n"] for b in bins) == m["val"]["n_detected"]
    assert not list(out.parent.glob("*.tmp*"))          # no temporary file left behind
