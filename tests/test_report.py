"""Tests for report.py: the accuracy and latency tables' formatting and registry order on
synthetic runs, the ONNX accuracy sentence, the marker replacement, that docs/reproduce.md's
copy of both tables and the README's front-page table still match runs/ (without importing
matplotlib), and that docs/reproduce.md's steps are numbered in the order reproduce.sh runs
them.

    pytest -q tests/test_report.py
"""
import json
import re
import subprocess
from pathlib import Path

import pytest

import methods
import report
from common import RUNS_DIR, UserError
from conftest import ROOT, run_script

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
    # written in an order that differs from the table's (registry) order
    write_run(root, "cnn_softargmax_hard", metrics("cnn_softargmax", "hard", 27109, med=0.456,
                                                   p95=1.234, yaw=0.321, yaw95=0.987,
                                                   bias=-0.004),
              onnx={"latency": {"onnx_1t_ms": 0.2287, "onnx_2t_ms": 0.0456, "torch_1t_ms": 0.9,
                                "torch_2t_ms": 1.2345, "cores": 2, "repeats": 1000},
                    "onnx_metrics": metrics("cnn_softargmax", "hard", 27109, med=0.4561,
                                            p95=1.2341, yaw=0.3212, yaw95=0.9871,
                                            bias=-0.0041)})
    write_run(root, "cv_v2_easy", metrics("cv_v2", "easy", 1, med=0.6868, p95=1.2312,
                                          yaw=0.2068, yaw95=1.7702, bias=0.1727,
                                          latency=0.12183))
    write_run(root, "cv_red_hard", metrics("cv_red", "hard", 0, n_det=217, med=3.3325,
                                           p95=5.6649, yaw=0.2267, yaw95=2.1301, bias=3.2408,
                                           latency=0.091757))
    write_run(root, "cnn_flat_hard", metrics("cnn_flat", "hard", 130452, med=12.345, p95=30.0,
                                             yaw=4.0, yaw95=20.0, bias=-1.5))
    return root


def table_lines(block):
    return [l for l in block.splitlines() if l.startswith("|")]


def tables(block):
    """(accuracy lines, latency lines) of a results block: its two markdown tables."""
    found, cur = [], []
    for l in block.splitlines() + [""]:
        if l.startswith("|"):
            cur.append(l)
        elif cur:
            found.append(cur)
            cur = []
    assert len(found) == 2, found
    return found


def cells(lines):
    return [[c.strip() for c in l.strip("|").split("|")] for l in lines[2:]]


def test_results_table_values_and_registry_order(runs_dir):
    block = report.results_table(runs_dir, warn=False)
    acc, lat = tables(block)
    assert acc[0].startswith("| Method | Params | Regime | Detect |")
    assert acc[0].endswith("| p95 yaw (°) | Radial bias (mm) |")
    rows = cells(acc)
    col = {h: i for i, h in enumerate(report.HEADER)}
    # registry order: cv_red, cv_v2, cnn_flat, cnn_softargmax; one row per run, no ONNX copies
    order = ["OpenCV fixed red hue", "v2 · OpenCV + 1 calibrated scalar", "CNN flatten head",
             "CNN soft-argmax head"]
    assert [c[0] for c in rows] == order
    pick = ["Params", "Regime", "Detect", "Median xy (mm)", "p95 xy (mm)", "Median yaw (°)",
            "p95 yaw (°)", "Radial bias (mm)"]
    got = [[c[col[h]] for h in pick] for c in rows]
    assert got == [
        ["0", "hard", "10.8 %", "3.33", "5.66", "0.23", "2.13", "+3.24"],
        ["1", "easy", "100.0 %", "0.69", "1.23", "0.21", "1.77", "+0.17"],
        ["130 452", "hard", "100.0 %", "12.35", "30.00", "4.00", "20.00", "-1.50"],
        ["27 109", "hard", "100.0 %", "0.46", "1.23", "0.32", "0.99", "-0.00"],
    ]
    # the latency table: same runs, same order; PyTorch at all cores, ONNX at 1 and 2
    # threads for an exported network, the 1-thread time for a classical method
    assert lat[0] == ("| Method | Regime | PyTorch eager (ms) | ONNX Runtime, 1 thread (ms) | "
                      "ONNX Runtime, 2 threads (ms) | Per image, 1 thread (ms) |")
    assert cells(lat) == [
        ["OpenCV fixed red hue", "hard", "–", "–", "–", "0.092"],
        ["v2 · OpenCV + 1 calibrated scalar", "easy", "–", "–", "–", "0.12"],
        ["CNN flatten head", "hard", "–", "–", "–", "–"],
        ["CNN soft-argmax head", "hard", "1.23", "0.23", "0.046", "–"],
    ]
    foot = block.split(lat[-1], 1)[1]
    assert "Test CPU 9000 (x86_64, 2 cores, Linux)" in foot
    assert "1 thread" in foot and "batch-1 median" in foot and "all 2 cores" in foot
    assert "export_onnx.py" in foot                   # the flat run has no latency yet
    # the ONNX metrics equal the PyTorch ones to two decimals: said, not tabulated again
    assert "give every figure of the accuracy table to two decimals" in foot
    assert report.results_table(runs_dir, warn=False) == block    # no timestamps


def test_onnx_accuracy_that_differs_is_named(tmp_path):
    root = tmp_path / "runs"
    write_run(root, "cnn_softargmax_easy", metrics("cnn_softargmax", "easy", 5, med=1.0),
              onnx={"latency": {"onnx_1t_ms": 3.0, "torch_1t_ms": 4.0, "cores": 1},
                    "onnx_metrics": metrics("cnn_softargmax", "easy", 5, n_det=1000, med=9.0)})
    block = report.results_table(root, warn=False)
    acc, lat = tables(block)
    assert len(acc) == 3 and "| 100.0 % |" in acc[2] and "| 1.00 |" in acc[2]
    # 1 core: a single ONNX column
    assert lat[0] == ("| Method | Regime | PyTorch eager (ms) | ONNX Runtime, 1 thread (ms) | "
                      "Per image, 1 thread (ms) |")
    assert cells(lat) == [["CNN soft-argmax head", "easy", "4.00", "3.00", "–"]]
    assert "differ from PyTorch at two decimals in: CNN soft-argmax head easy detect_rate " \
        "1.00 vs 0.50; CNN soft-argmax head easy median_xy_mm 1.00 vs 9.00;" in block
    assert "give every figure" not in block


def test_missing_and_unclaimed_runs_are_named_not_dropped_silently(runs_dir, capsys):
    write_run(runs_dir, "cnn_vit_hard", metrics("cnn_vit", "hard", 10 ** 6))
    write_run(runs_dir, "cnn_softargmax_hard_s1", metrics("cnn_softargmax", "hard", 27109))
    block = report.results_table(runs_dir)
    err = capsys.readouterr().err
    assert "cnn_vit_hard is claimed by no methods.py entry" in err
    assert "no run cv_sat_hard in the table" in err and "baseline_cv.py --method sat" in err
    assert "cnn_vit" not in block and "cnn_softargmax_hard_s1" not in block


def test_run_with_the_wrong_method_field_is_an_error(tmp_path):
    write_run(tmp_path, "cv_sat_hard", metrics("cv_red", "hard", 0))
    with pytest.raises(UserError, match="says method 'cv_red' on 'hard'.*'cv_sat'"):
        report.load_runs(tmp_path, warn=False)


def test_no_runs_is_a_user_error(tmp_path):
    with pytest.raises(UserError, match="no registered runs"):
        report.results_table(tmp_path, warn=False)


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


def test_main_writes_results_md(runs_dir, tmp_path):
    out = tmp_path / "out"
    report.main(["--runs", str(runs_dir), "--out", str(out)])
    md = (out / "results.md").read_text()
    assert report.results_table(runs_dir, warn=False) in md
    assert not list(out.glob("*.tmp*"))


# --- the docs against the tracked runs ---------------------------------------------------------
def test_results_table_matches_tracked_runs_without_matplotlib():
    # a subprocess, so that no other test's import of matplotlib can hide one made here;
    # a missing page or missing markers fail: the drift check must not turn into a pass
    code = ("import sys, report\n"
            "assert report.RESULTS_DOC.exists(), 'docs/reproduce.md is missing'\n"
            "block = report.readme_block(report.RESULTS_DOC.read_text())\n"
            "assert block is not None, 'docs/reproduce.md has no results markers'\n"
            "fresh = report.readme_table(report.RUNS_DIR, warn=False).strip()\n"
            "assert block == fresh, 'results and latency tables are stale: python report.py --readme'\n"
            "assert 'matplotlib' not in sys.modules, 'report.py imported matplotlib'\n")
    r = run_script("-c", code, check=False)
    assert r.returncode == 0, r.stderr.strip().splitlines()[-1]


def test_readme_frontpage_table_matches_tracked_runs_without_matplotlib():
    # the README's one results table, generated from runs/ and out/renderers.json
    code = ("import sys, report\n"
            "assert report.README.exists(), 'README.md is missing'\n"
            "text = report.README.read_text()\n"
            "block = report.readme_block(text, report.FRONT_BEGIN, report.FRONT_END)\n"
            "assert block is not None, 'README.md has no frontpage markers'\n"
            "fresh = report.frontpage_block(report.RUNS_DIR).strip()\n"
            "assert block == fresh, 'README front-page table is stale: python report.py --readme'\n"
            "assert report.BEGIN not in text, 'the full results block lives in docs/reproduce.md'\n"
            "assert 'matplotlib' not in sys.modules, 'report.py imported matplotlib'\n")
    r = run_script("-c", code, check=False)
    assert r.returncode == 0, r.stderr.strip().splitlines()[-1]


def test_frontpage_rows_and_cells():
    # every method the brief of the front page names has its row, the deployed networks are
    # the ones predict.py uses, and a multi-seed cell is mean +- sd of its seeds' runs
    rows = dict(report.front_rows())
    labels = list(rows)
    for needle in ("`cv_red`", "`cv_sat`", "`cv_v2`", "`cv_v3`", "`cnn_softargmax`",
                   "`cnn_softargmax_hard_deploy`", "`cnn_centre_field_n24k`", "`hybrid`"):
        assert sum(needle in l for l in labels) == 1, needle
    # the deployed net of each front-page regime (a 4th entry: the regime its run was trained
    # on; its run's cells sit in that regime's column: wild's many-looks net is a hard run)
    deployed = [(on[0] if on else reg, f"{m}_{on[0] if on else reg}" + (f"_{t}" if t else ""))
                for reg, m, t, *on in methods.NETWORK_BY_REGIME if reg in report.FRONT_REGIMES]
    for reg, name in deployed:
        assert any(src and src[0] == "runs" and name in [d.name for d in map(Path, src[1])]
                   for cells in rows.values() for r, src in cells.items() if r == reg), name
    block = report.frontpage_block(RUNS_DIR)
    seeds = [json.loads((RUNS_DIR / n / "metrics.json").read_text())["median_xy_mm"]
             for n in ("cnn_softargmax_hard_deploy", "cnn_softargmax_hard_deploy_s1",
                       "cnn_softargmax_hard_deploy_s2")]
    mean = sum(seeds) / 3
    sd = (sum((v - mean) ** 2 for v in seeds) / 2) ** 0.5
    line = next(l for l in block.splitlines() if "`cnn_softargmax_hard_deploy`" in l)
    assert f"{report.fmt_num(mean)} ± {sd:.2f} /" in line, line
    assert all(len(l.split(" | ")) == 1 + len(report.FRONT_REGIMES)
               for l in block.splitlines() if l.startswith("| ") and "---" not in l)


def test_reproduce_steps_are_numbered_in_the_order_reproduce_runs_them():
    text = report.RESULTS_DOC.read_text()
    section = text.split("## The steps, in order", 1)[1].split("\n## ", 1)[0]
    rows = re.findall(r"(?m)^\| *(\S+) *\| `python ([\w/]+\.py)", section)
    assert [n for n, _ in rows] == [str(i) for i in range(1, len(rows) + 1)], rows
    listed = subprocess.run(["bash", str(ROOT / "reproduce.sh"), "--list"], cwd=ROOT,
                            capture_output=True, text=True, timeout=120, check=True).stdout
    order = []
    for line in listed.splitlines():
        script = line.split(" -- python ", 1)[1].split()[0]
        if script not in order:
            order.append(script)
    readme = []
    for _, s in rows:
        if s not in readme:
            readme.append(s)
    # every step the page numbers is run by reproduce.sh, in the same order; the table's
    # row 9 names three scripts, the second of which is read from the same cell
    assert [s for s in order if s in readme] == readme, (order, readme)
    # every registered method is run by reproduce.sh (its steps come from methods.py); a
    # method added later needs no row here (docs/extending.md)
    for m in methods.METHODS.values():
        assert m.script[0] in order, f"{m.script[0]} makes {m.id}'s runs but reproduce.sh skips it"
