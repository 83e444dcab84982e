"""Smoke tests of the analysis scripts test_pipeline.py does not run: hybrid.py,
analyses/robustness.py, analyses/holdout.py, analyses/onnx_latency.py, analyses/bench_train.py, analyses/half_pixel_check.py and
analyses/ablation.py, each as a subprocess (conftest.run_script) at a tiny budget, on the
tiny_hard_data fixture or a few images rendered here, writing only into tmp_path (never
out/ or runs/). Each asserts what its output must hold -- keys, row counts and figures a
broken step would get wrong -- not just that a file appeared.

The scripts read the tracked model files (runs/*/model.onnx) as they do for real; a test
whose model file is absent skips naming it.

    pytest -q test_scripts_smoke.py     # slow: seven scripts, each a subprocess
"""
import json

import numpy as np
import pytest

from analyses import ablation
from analyses import bench_train
from analyses import holdout
import methods
from analyses import robustness
from conftest import ROOT, run_script


def needs(*files):
    missing = [str(f.relative_to(ROOT)) for f in files if f is not None and not f.exists()]
    if missing:
        pytest.skip(f"needs {', '.join(missing)}")


@pytest.fixture(scope="module")
def tiny_seeded(tmp_path_factory):
    """Four val images per regime the scripts below need, drawn with holdout.SEED (hard,
    field) and the default seed (easy, for half_pixel_check), in one data root."""
    d = tmp_path_factory.mktemp("tiny_seeded")
    for regime in ("hard", "field"):
        run_script("gen_dataset.py", "--regime", regime, "--seed", holdout.SEED, "--n", 1,
                   "--n-val", 4, "--data", d / "holdout")
    run_script("gen_dataset.py", "--regime", "easy", "--n", 32, "--n-val", 16, "--data",
               d / "plain")
    return d


def test_hybrid_script_refines_on_a_tiny_split(tiny_hard_data, tmp_path):
    """32 hard val images: every one answered, sub-0.3 mm median (the v3 fit's level; the
    network start alone is ~0.5 mm and v1 ~3 mm), and the counts it reports add up."""
    needs(methods.model_path("hybrid", "field"))
    out = tmp_path / "hybrid_hard"
    r = run_script("hybrid.py", "--regime", "hard", "--data", tiny_hard_data, "--out", out,
                   "--no-progress")
    m = json.loads((out / "metrics.json").read_text())
    assert m["method"] == "hybrid" and m["n"] == 32 and m["n_detected"] == 32
    assert m["median_xy_mm"] < 0.3 and m["within_5mm"] == 1.0
    assert 0 <= m["n_searched"] + m["n_fallback"] <= 2 and m["latency_ms"] > 0
    assert np.load(out / "preds_val.npy").shape == (32, 3) and "wrote" in r.stdout


def test_robustness_script_one_column(tiny_hard_data, tmp_path):
    """One column (hard), 4 images, every row of robustness.rows(): the JSON holds a cell
    per row with n = 4, v3 finds every cube within 5 mm, and the markdown has a line per
    row."""
    rows = robustness.rows()
    needs(*[p for _, _, p, _ in rows])
    r = run_script("analyses/robustness.py", "--columns", "hard", "--n", 4, "--data", tiny_hard_data,
                   "--out-dir", tmp_path, "--no-progress")
    rep = json.loads((tmp_path / "robustness.json").read_text())
    assert rep["columns"] == ["hard"] and rep["n_per_column"] == 4
    assert list(rep["rows"]) == [label for label, *_ in rows]
    for label, row in rep["rows"].items():
        assert row["cells"]["hard"]["n"] == 4, label
    v3 = rep["rows"]["v3 (robust silhouette fit)"]["cells"]["hard"]
    assert v3["within_5mm"] == 1.0 and v3["median_xy_mm"] < 0.2
    md = (tmp_path / "robustness.md").read_text().splitlines()
    assert len(md) == 2 + len(rows)
    assert (tmp_path / "robustness.png").stat().st_size > 0 and "wrote" in r.stdout
    bad = run_script("analyses/robustness.py", "--columns", "nowhere", "--out-dir", tmp_path,
                     check=False)
    assert bad.returncode == 2 and "nowhere" in bad.stderr


def test_holdout_script_on_four_holdout_seed_images(tiny_seeded, tiny_hard_data, tmp_path):
    """Both regimes, every row of holdout.rows(), 4 images each: n = 4 per row, the seed is
    recorded, and on a plain hard table v3 and the deployed network are all within 5 mm."""
    rows = holdout.rows()
    needs(*[p for rs in rows.values() for _, _, p, _ in rs])
    out = tmp_path / "holdout.json"
    run_script("analyses/holdout.py", "--data", tiny_seeded / "holdout", "--out", out)
    rep = json.loads(out.read_text())
    assert rep["seed"] == holdout.SEED
    for regime, rs in rows.items():
        assert list(rep["results"][regime]) == [label for label, *_ in rs]
        assert all(m["n"] == 4 for m in rep["results"][regime].values())
    hard = rep["results"]["hard"]
    assert hard["v3"]["within_5mm"] == 1.0 and hard["CNN deployed (seed 0)"]["within_5mm"] == 1.0
    # a data root drawn with another seed is refused, not scored
    bad = run_script("analyses/holdout.py", "--data", tiny_hard_data, "--out", tmp_path / "x.json",
                     check=False)
    assert bad.returncode == 2 and f"drawn with seed 0, not {holdout.SEED}" in bad.stderr, bad.stderr


def test_onnx_latency_script(tiny_hard_data, tmp_path):
    """20 calls in 2 rounds per default model: one entry per model, two round medians,
    and a median between 0 and 100 ms (a 27 k-parameter net runs in ~0.5 ms here)."""
    from analyses import onnx_latency
    runs = onnx_latency.default_runs()
    needs(*[p / "model.onnx" for p in runs])
    out = tmp_path / "lat.json"
    run_script("analyses/onnx_latency.py", "--calls", 20, "--rounds", 2, "--data", tiny_hard_data,
               "--out", out)
    rep = json.loads(out.read_text())
    assert (rep["calls"], rep["rounds"], rep["batch"]) == (20, 2, 1)
    assert list(rep["models"]) == [str(p.relative_to(ROOT)) for p in runs]
    for v in rep["models"].values():
        assert len(v["round_medians_ms"]) == 2 and 0 < v["median_ms"] < 100
    # the throughput of every model with a score output: predict's default path, score
    # included, against the bare graph (a ratio of two positive rates)
    for k, v in rep["throughput"]["models"].items():
        assert k in rep["models"] and v["bare_img_s"] > 0 and v["predict_default_img_s"] > 0
        assert v["ratio"] == pytest.approx(v["predict_default_img_s"] / v["bare_img_s"], abs=2e-3)


def test_bench_train_script(tiny_hard_data, tmp_path):
    """2 steps, 1 round, batch 8, the 16 x 16 map: every setting timed, the `seed`
    setting (the original loop) is the ratio's reference (1.0 exactly), and every throughput is positive."""
    out = tmp_path / "speed.json"
    run_script("analyses/bench_train.py", "--steps", 2, "--rounds", 1, "--batch", 8, "--maps", 16,
               "--threads", 1, "--data", tiny_hard_data, "--out", out)
    rep = json.loads(out.read_text())
    assert (rep["steps_per_round"], rep["rounds"], rep["batch"]) == (2, 1, 8)
    assert list(rep["map16"]) == list(bench_train.SETTINGS) and "map32" not in rep
    assert rep["map16"]["seed"]["ratio_to_seed"] == 1.0
    assert all(v["img_per_s_median"] > 0 for v in rep["map16"].values())


def test_half_pixel_check_script(tiny_hard_data, tiny_seeded, tmp_path):
    """Easy (16 val) and hard (32 val): both conventions per regime, and the offset the
    script exists to show: with k refitted, the original project's centre W/2 leaves v2 worse than
    (W-1)/2 (a constant ~0.7 px shift: out/half_pixel_check.json has v2 medians of 1.91 mm
    with W/2 against 0.67-0.69 mm with (W-1)/2 on 2 000 val images)."""
    data = tmp_path / "d"
    data.mkdir()
    (data / "hard").symlink_to(tiny_hard_data / "hard")
    (data / "easy").symlink_to(tiny_seeded / "plain" / "easy")
    out = tmp_path / "hp.json"
    run_script("analyses/half_pixel_check.py", "--data", data, "--out", out, "--no-progress")
    rep = json.loads(out.read_text())
    for regime in ("easy", "hard"):
        ok, seed = rep[f"{regime}, correct (W-1)/2 = 63.5"], rep[f"{regime}, seed-style W/2 = 64"]
        assert (ok["centre_px"], seed["centre_px"]) == (63.5, 64)
        assert ok["v2_sat"]["median_xy_mm"] < 1.1 < 1.5 < seed["v2_sat"]["median_xy_mm"], regime
        assert ok["v1_sat"]["n"] == 16 if regime == "easy" else 32


def test_ablation_script_writes_its_tables_elsewhere(tmp_path):
    """From the tracked runs, into a temporary folder: one JSON row per ablation row whose
    runs all exist, the seed recipe first, and a markdown table with a line per row."""
    needs(*[p / "metrics.json" for r in ablation.ROWS for p in r.runs()])
    run_script("analyses/ablation.py", "--out-dir", tmp_path)
    rep = json.loads((tmp_path / "ablation.json").read_text())
    assert len(rep["rows"]) == len(ablation.ROWS) and rep["reading"]
    assert rep["rows"][0]["name"] == ablation.ROWS[0].name
    tracked = json.loads((ROOT / "out" / "ablation.json").read_text())
    assert rep["rows"] == tracked["rows"]          # same runs in, same rows out
    md = (tmp_path / "ablation.md").read_text()
    assert all(r.name in md for r in ablation.ROWS)
    assert (tmp_path / "ablation.png").stat().st_size > 0


def test_headline_rows_load_with_their_own_regime():
    """A field-network row's model-file hint names the field export, not the hard one."""
    import methods
    from analyses.rows import HOLDOUT_ROWS, ROBUSTNESS_ROWS, shown_rows
    rows = shown_rows(ROBUSTNESS_ROWS) + [
        r for rs in HOLDOUT_ROWS.values() for r in shown_rows(rs)]
    for label, name, path, regime in rows:
        if path is not None and methods.PREDICTORS[name].model_file:
            assert f"--regime {regime} " in methods.make_command(name, regime) + " "
            assert path.parts[-2].split("_")[2] == regime, (label, path)
