"""Tests for report.py: the table's formatting and row order on synthetic runs, the README
marker replacement, the CDF / worst-case helpers, one end-to-end run on a fake 12-image
dataset, and that the README copy of the table still matches runs/.

    pytest -q test_report.py     # ~5 s
"""
import json
import math

import numpy as np
import pytest

import report
from common import LABEL_COLUMNS, RUNS_DIR, UserError, yaw_to_target

ENV = {"python": "3.11.7", "machine": "x86_64, 2 cores, Linux", "cpu": "Test CPU 9000"}


def metrics(method, regime, params, n=2000, n_det=2000, med=1.0, p95=2.0, yaw=0.5, yaw95=1.5,
            bias=0.0, latency=None):
    m = {"method": method, "regime": regime, "split": "val", "params": params, "n": n,
         "n_detected": n_det, "detect_rate": n_det / n, "median_xy_mm": med, "p95_xy_mm": p95,
         "mean_xy_mm": med, "median_yaw_deg": yaw, "p95_yaw_deg": yaw95,
         "radial_bias_mm": bias, "env": ENV}
    if latency is not None:
        m["latency_ms"] = latency
    return m


def write_run(root, name, m, onnx=None):
    d = root / name
    d.mkdir(parents=True)
    (d / "metrics.json").write_text(json.dumps(m))
    if onnx is not None:
        (d / "onnx_report.json").write_text(json.dumps(onnx))
    return d


@pytest.fixture
def runs_dir(tmp_path):
    root = tmp_path / "runs"
    # names chosen so that alphabetical order differs from the table order
    write_run(root, "a_soft_hard", metrics("cnn_softargmax", "hard", 27109, med=0.456,
                                           p95=1.234, yaw=0.321, yaw95=0.987, bias=-0.004),
              onnx={"latency": {"onnx_1t_ms": 0.2287, "onnx_2t_ms": 0.0456, "torch_1t_ms": 0.9,
                                "torch_2t_ms": 1.2345, "cores": 2, "repeats": 1000},
                    "onnx_metrics": metrics("cnn_softargmax", "hard", 27109, med=0.4561,
                                            p95=1.2341, yaw=0.3212, yaw95=0.9871,
                                            bias=-0.0041)})
    write_run(root, "b_v2", metrics("cv_v2", "easy", 1, med=0.6868, p95=1.2312, yaw=0.2068,
                                    yaw95=1.7702, bias=0.1727, latency=0.12183))
    write_run(root, "c_red", metrics("cv_red", "hard", 0, n_det=217, med=3.3325, p95=5.6649,
                                     yaw=0.2267, yaw95=2.1301, bias=3.2408, latency=0.091757))
    write_run(root, "d_flat", metrics("cnn_flat", "hard", 130452, med=12.345, p95=30.0,
                                      yaw=4.0, yaw95=20.0, bias=-1.5))
    return root


def table_lines(block):
    return [l for l in block.splitlines() if l.startswith("|")]


def test_results_table_values_and_order(runs_dir):
    block = report.results_table(runs_dir)
    lines = table_lines(block)
    assert lines[0] == ("| Method | Params | Regime | Detect | Median xy (mm) | p95 xy (mm) | "
                        "Median yaw (°) | p95 yaw (°) | Radial bias (mm) | Latency (ms) |")
    assert lines[2:] == [
        "| OpenCV fixed red hue | 0 | hard | 10.8 % | 3.33 | 5.66 | 0.23 | 2.13 | +3.24 | 0.092 |",
        "| v2 · OpenCV + 1 calibrated scalar | 1 | easy | 100.0 % | 0.69 | 1.23 | 0.21 | 1.77 "
        "| +0.17 | 0.12 |",
        "| CNN flatten head | 130 452 | hard | 100.0 % | 12.35 | 30.00 | 4.00 | 20.00 | -1.50 "
        "| – |",
        "| CNN soft-argmax head | 27 109 | hard | 100.0 % | 0.46 | 1.23 | 0.32 | 0.99 | -0.00 "
        "| 1.23 |",
        "| CNN soft-argmax head · same weights, ONNX Runtime, 1 thread | 27 109 | hard | 100.0 % "
        "| 0.46 | 1.23 | 0.32 | 0.99 | -0.00 | 0.23 |",
        "| CNN soft-argmax head · same weights, ONNX Runtime, 2 threads | 27 109 | hard | "
        "100.0 % | 0.46 | 1.23 | 0.32 | 0.99 | -0.00 | 0.046 |",
    ]
    foot = block.split("\n\n", 1)[1]
    assert "Test CPU 9000 (x86_64, 2 cores, Linux)" in foot
    assert "1 thread" in foot and "batch-1 median" in foot and "all 2 cores" in foot
    assert "export_onnx.py" in foot                   # the flat run has no latency yet
    assert report.results_table(runs_dir) == block    # deterministic: no timestamps


def test_onnx_rows_use_onnx_metrics(tmp_path):
    root = tmp_path / "runs"
    write_run(root, "r", metrics("cnn_softargmax", "easy", 5, med=1.0),
              onnx={"latency": {"onnx_1t_ms": 3.0, "torch_1t_ms": 4.0, "cores": 1},
                    "onnx_metrics": metrics("cnn_softargmax", "easy", 5, n_det=1000, med=9.0)})
    lines = table_lines(report.results_table(root))[2:]
    assert len(lines) == 2                             # 1 core: a single ONNX row
    assert "| 100.0 % | 1.00 |" in lines[0] and lines[0].endswith("| 4.00 |")
    assert "ONNX Runtime, 1 thread |" in lines[1] and "| 50.0 % | 9.00 |" in lines[1]
    assert lines[1].endswith("| 3.00 |")


def test_unknown_and_duplicate_runs_are_listed_last_with_their_name(runs_dir):
    write_run(runs_dir, "z_aug", metrics("cnn_softargmax", "hard", 27109))
    write_run(runs_dir, "y_new", metrics("cnn_vit", "hard", 10 ** 6))
    lines = table_lines(report.results_table(runs_dir))[2:]
    soft = [l for l in lines if l.startswith("| CNN soft-argmax head (`")]
    assert [l.split("`")[1] for l in soft[:2]] == ["a_soft_hard", "z_aug"]
    assert any(l.startswith("| cnn_vit (`y_new`) | 1 000 000 |") for l in lines)


def test_no_runs_is_a_user_error(tmp_path):
    with pytest.raises(UserError, match="no runs"):
        report.results_table(tmp_path)


def test_formatters():
    assert report.fmt_params(27109) == "27 109" and report.fmt_params(0) == "0"
    assert report.fmt_latency(0.0917) == "0.092" and report.fmt_latency(0.1218) == "0.12"
    assert report.fmt_signed(0.17) == "+0.17" and report.fmt_signed(-3.0) == "-3.00"
    assert report.fmt_num(float("nan")) == "–" and report.fmt_latency(None) == "–"
    assert report.fmt_num(0.0288) == "0.029" and report.fmt_num(0.58) == "0.58"


def test_replace_block_keeps_everything_else():
    text = f"# T\n\nintro\n{report.BEGIN}\nold table\n{report.END}\n\nafter\n"
    new = report.replace_block(text, "| a |\n")
    assert new == f"# T\n\nintro\n{report.BEGIN}\n| a |\n{report.END}\n\nafter\n"
    assert report.readme_block(new) == "| a |"
    assert report.replace_block(new, "| a |\n") == new              # idempotent
    with pytest.raises(UserError, match="results:begin"):
        report.replace_block("no markers here", "x")
    with pytest.raises(UserError):
        report.replace_block(f"{report.END}\n{report.BEGIN}\n", "x")    # wrong order


def test_update_readme(tmp_path):
    with pytest.raises(UserError, match="not found"):
        report.update_readme(tmp_path / "README.md", "x")
    p = tmp_path / "README.md"
    p.write_text(f"a\n{report.BEGIN}\n{report.END}\nb\n")
    assert report.update_readme(p, "T\n") is True
    assert p.read_text() == f"a\n{report.BEGIN}\nT\n{report.END}\nb\n"
    assert report.update_readme(p, "T\n") is False


def test_cdf_quantile_counts_undetected_as_infinite():
    err = np.array([1.0, 2.0, 3.0, np.nan])
    assert report.cdf_quantile(err, 0.5) == 2.0
    assert report.cdf_quantile(err, 0.75) == 3.0
    assert math.isinf(report.cdf_quantile(err, 0.95))


def test_worst_indices_put_undetected_first():
    xy = np.array([5.0, np.nan, 1.0, 9.0, np.nan, 3.0, 7.0, 2.0, 8.0, 4.0, np.nan])
    idx, n_und = report.worst_indices({"xy": xy}, k=6)
    assert n_und == 3 and list(idx) == [1, 4, 10, 3, 8, 6]
    idx, _ = report.worst_indices({"xy": np.full(5, np.nan)}, k=3)
    assert list(idx) == [0, 1, 2]


def test_drawn_yaws_pick_the_representative_next_to_the_truth():
    t, p = report.drawn_yaws(math.radians(359.0), math.radians(0.5))
    assert math.degrees(t) == pytest.approx(89.0)
    assert math.degrees(p) == pytest.approx(90.5)


def fake_dataset(root, n=12, seed=0):
    """A tiny hard/val split that passes common.load_split's checks."""
    rng = np.random.default_rng(seed)
    d = root / "hard"
    d.mkdir(parents=True)
    xy = rng.uniform(-0.07, 0.07, (n, 2))
    yaw = rng.uniform(0, 2 * math.pi, n)
    labels = np.c_[xy, yaw_to_target(yaw), yaw]
    np.save(d / "val_images.npy", rng.integers(0, 255, (n, 128, 128, 3), dtype=np.uint8))
    np.save(d / "val_labels.npy", labels)
    (d / "meta.json").write_text(json.dumps({"n_train": 0, "n_val": n, "image_size": 128,
                                             "label_columns": LABEL_COLUMNS, "seed": 0}))
    return labels


def test_main_end_to_end(tmp_path, capsys):
    from common import labels_to_pose, save_run
    true = labels_to_pose(fake_dataset(tmp_path / "data"))
    rng = np.random.default_rng(1)
    pred = true + rng.normal(0, [0.001, 0.001, 0.01], true.shape)
    miss = pred.copy()
    miss[::3] = np.nan
    save_run(tmp_path / "runs/cv_sat_hard", pred, true, {"method": "cv_sat", "regime": "hard",
             "params": 0, "latency_ms": 0.07, "env": ENV})
    save_run(tmp_path / "runs/cv_red_hard", miss, true, {"method": "cv_red", "regime": "hard",
             "params": 0, "latency_ms": 0.09, "env": ENV})
    # a run scored on other data must be left out of the figures, not crash them
    bad = tmp_path / "runs/v2_sat_hard"
    save_run(bad, pred, true, {"method": "cv_v2", "regime": "hard", "params": 1, "env": ENV})
    m = json.loads((bad / "metrics.json").read_text())
    (bad / "metrics.json").write_text(json.dumps({**m, "median_xy_mm": 99.0}))
    out = tmp_path / "out"
    report.main(["--runs", str(tmp_path / "runs"), "--data", str(tmp_path / "data"),
                 "--out", str(out)])
    for f in ("results.md", "error_cdf.png", "worst_cases.png"):
        assert (out / f).stat().st_size > 0
    assert not list(out.glob("*.tmp*"))
    md = (out / "results.md").read_text()
    assert report.results_table(tmp_path / "runs") in md
    printed = capsys.readouterr()
    assert "error CDF: 2 hard run(s)" in printed.out
    assert "v2_sat_hard left out" in printed.err


def test_missing_data_names_the_generator(runs_dir, tmp_path):
    with pytest.raises(UserError, match="gen_dataset.py --regime hard"):
        report.main(["--runs", str(runs_dir), "--data", str(tmp_path / "nodata"),
                     "--out", str(tmp_path / "out")])


def test_readme_table_matches_tracked_runs():
    # a missing README or missing markers fail: the drift check must not turn into a pass
    assert report.README.exists(), "README.md is missing"
    block = report.readme_block(report.README.read_text())
    assert block is not None, f"README.md has no {report.BEGIN} / {report.END} markers"
    assert block == report.results_table(RUNS_DIR).strip("\n"), \
        "README results table is stale: run `python report.py --readme`"
