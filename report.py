"""The results and latency tables and the README contract, generated from the tracked run dirs.

Nothing here measures anything: every number comes from a run dir written by an earlier
step, so the tables cannot drift from the runs they describe. The figures are drawn by
plot_results.py; this file never imports matplotlib, so the README drift test stays cheap.

  * the accuracy table: one row per registered (method, regime) run (methods.py, in
    registry order, regimes in common.REGIMES order), then a footnote defining the columns;
  * the latency table: the same runs, one row each: PyTorch eager at all cores and ONNX
    Runtime at 1 thread and at all cores for the exported networks, the per-image time on
    1 thread for the classical methods; then the machine, the latency definition, and one
    sentence on the ONNX Runtime accuracy (each export's onnx_metrics against its
    metrics.json to two decimals: equal, or the cells that differ are named).
    `results_table(runs_dir)` is out/results.md's block; `readme_table(runs_dir)` returns
    exactly the one `--readme` places between the `<!-- results:begin -->` and
    `<!-- results:end -->` markers of docs/reproduce.md (the same without the regimes with a
    quick-start subset, pbr: FINDINGS.md's "A second renderer" holds those);
    tests/test_report.py checks that the page's copy still equals the one generated from
    runs/.
  * the front-page table (`frontpage_block`): one row per method the README names (v1, v2,
    v3, the seed-recipe, deployed, field, pbr-reference and many-looks networks, the hybrid), one column
    per regime (easy, hard, field, pbr, wild), each cell median / p95 mm and within 5 mm; a
    recipe's seeds as mean ± sd (ddof 1, as analyses/ablation.py); the MuJoCo-trained
    networks' pbr and wild cells from out/renderers.json. `--readme` places it between the
    `<!-- frontpage:begin -->` and `<!-- frontpage:end -->` markers of README.md, and
    tests/test_report.py checks that copy too. Tagged variant runs (seeds, ablation rows) are not in these tables: analyses/ablation.py
    tabulates them (its block lives in FINDINGS.md).
  * the docs' prose numbers are tools/claims.py's job (each tied to its named source): this
    pipeline step does not import the checker; reproduce.sh runs
    `python -m tools.claims --write` after the steps it re-ran, so timing figures follow
    re-measured runs.

Reads  methods.py, runs/*/metrics.json, runs/*/onnx_report.json (when exported),
       out/renderers.json (the front page's pbr cells of the MuJoCo-trained networks)
Writes out/results.md; with --readme also docs/reproduce.md between the results markers and
       README.md between the frontpage markers.
Every file is written to a temporary name and renamed.

    python report.py              # < 1 s
    python report.py --readme     # also refresh docs/reproduce.md's tables and the README's
"""
import argparse
import json
import math
import sys
from pathlib import Path

import methods as registry
from common import OUT_DIR, ROOT, RUNS_DIR, UserError
from infra import doc_blocks
from infra.doc_blocks import marked_block, write_readme_block
from infra.files import write_text_atomic
from infra.processes import run_main

README = ROOT / "README.md"
# the full results and latency block lives on the reproduction page; the README holds the
# front-page table (frontpage_block), one row per method, one column per regime
RESULTS_DOC = ROOT / "docs" / "reproduce.md"
BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"
FRONT_BEGIN, FRONT_END = "<!-- frontpage:begin -->", "<!-- frontpage:end -->"
HEADER = ["Method", "Params", "Regime", "Detect", "Within 5 mm", "Median xy (mm)", "p95 xy (mm)",
          "Median yaw (°)", "p95 yaw (°)", "Radial bias (mm)"]
# the accuracy figures an ONNX export must reproduce to two decimals (export_onnx.PARITY_KEYS
# without mean_xy_mm, which no table shows, plus within_5mm)
PARITY_KEYS = ("detect_rate", "within_5mm", "median_xy_mm", "p95_xy_mm", "median_yaw_deg",
               "p95_yaw_deg", "radial_bias_mm")
METRIC_KEYS = ("n", "n_detected", "detect_rate", "median_xy_mm", "p95_xy_mm",
               "median_yaw_deg", "p95_yaw_deg", "radial_bias_mm")


# --- loading ---------------------------------------------------------------------------------
def _read_run(d, m, regime):
    p = d / "metrics.json"
    try:
        metrics = json.loads(p.read_text())
        onnx_p = d / "onnx_report.json"
        onnx = json.loads(onnx_p.read_text()) if onnx_p.exists() else None
    except (OSError, ValueError) as e:
        raise UserError(f"cannot read {d}/ ({e}): rerun the step that wrote it")
    if onnx is not None and not ({"onnx_metrics", "latency"} <= set(onnx)
                                 and "cores" in onnx["latency"]):
        raise UserError(f"{onnx_p} is incomplete: rerun `{' '.join(m.export_command(regime))}`")
    missing = [k for k in ("method", "regime", *METRIC_KEYS) if k not in metrics]
    if missing:
        raise UserError(f"{p} lacks {', '.join(missing)}: rerun `{' '.join(m.command(regime))}`")
    if (metrics["method"], metrics["regime"]) != (m.id, regime):
        raise UserError(f"{p} says method {metrics['method']!r} on {metrics['regime']!r}, but "
                        f"methods.py gives that directory to {m.id!r} on {regime!r}")
    return {"name": d.name, "dir": d, "m": metrics, "onnx": onnx, "method": m}


def load_runs(runs_dir, warn=True):
    """The registered runs under runs_dir that exist -> list of dicts (name, dir, m = its
    metrics, onnx = its onnx_report or None, method = its methods.Method), in table order.
    A registered run that is missing, and a directory nobody claims, are named on stderr
    (tools/check_claims.py fails on both); no registered run at all is a UserError."""
    runs_dir = Path(runs_dir)
    runs = []
    for m, regime in registry.registered_runs():
        d = m.run_dir(regime, runs_dir=runs_dir)
        if (d / "metrics.json").exists():
            runs.append(_read_run(d, m, regime))
        elif warn:
            print(f"warning: no run {d.name} in the table (no {d}/metrics.json): make it with "
                  f"`{' '.join(m.command(regime))}`", file=sys.stderr)
    if warn:
        for name in registry.unclaimed_dirs(runs_dir):
            print(f"warning: {runs_dir}/{name} is claimed by no methods.py entry or ablation "
                  f"variant; it is not in the table", file=sys.stderr)
    if not runs:
        raise UserError(f"no registered runs under {runs_dir}/ (no <method>_<regime>/"
                        f"metrics.json): run a baseline first, e.g. "
                        f"`python baseline_cv.py --regime hard --method sat`")
    return runs


# --- formatting ------------------------------------------------------------------------------
def _bad(v):
    return v is None or (isinstance(v, float) and not math.isfinite(v))


def fmt_num(v):
    """Two decimals; three below 0.1, where two would hide v3's errors (0.03 vs 0.12 mm)."""
    if _bad(v):
        return "–"
    return f"{v:.3f}" if abs(v) < 0.1 else f"{v:.2f}"


def fmt_signed(v):
    return "–" if _bad(v) else f"{v:+.2f}"


def fmt_params(v):
    return "–" if v is None else f"{int(v):,}".replace(",", " ")


def fmt_detect(m):
    return f"{100.0 * m['n_detected'] / m['n']:.1f} %" if m["n"] else "–"


def fmt_within(m):
    """Fraction of ALL images detected and within 5 mm (pose_metrics' within_5mm): beside
    Detect it shows an answer about the wrong object. Two decimals, so that one miss in
    2 000 (0.05 %) does not round to 100 %. A run scored before it existed: –."""
    v = m.get("within_5mm")
    return "–" if _bad(v) else f"{100.0 * v:.2f} %"


def fmt_latency(v):
    if _bad(v):
        return "–"
    return f"{v:.3f}" if v < 0.1 else f"{v:.2f}"


def _row(label, params, regime, m):
    return [label, fmt_params(params), regime, fmt_detect(m), fmt_within(m),
            fmt_num(m["median_xy_mm"]),
            fmt_num(m["p95_xy_mm"]), fmt_num(m["median_yaw_deg"]), fmt_num(m["p95_yaw_deg"]),
            fmt_signed(m["radial_bias_mm"])]


def table_rows(runs):
    """The accuracy table body as lists of cells: one row per run, PyTorch for the networks
    (their ONNX Runtime figures are compared in the latency footnote, not repeated)."""
    return [_row(r["method"].label, r["m"].get("params"), r["m"]["regime"], r["m"])
            for r in runs]


def _cores(runs):
    """The sorted 'all cores' thread counts of the exports (empty if there is none)."""
    cores = sorted({r["onnx"]["latency"]["cores"] for r in runs
                    if r["method"].kind == "network" and r["onnx"]})
    return cores


def _threads(t):
    return f"{t} thread{'s' if t > 1 else ''}"


def latency_header(runs):
    onnx_t = sorted({1, *_cores(runs)})
    return (["Method", "Regime", "PyTorch eager (ms)"]
            + [f"ONNX Runtime, {_threads(t)} (ms)" for t in onnx_t]
            + ["Per image, 1 thread (ms)"])


def latency_rows(runs):
    """The latency table body: per run, PyTorch eager at all cores and ONNX Runtime at each
    thread count of the header (networks), or the per-image time on 1 thread (classical and
    hybrid)."""
    onnx_t = sorted({1, *_cores(runs)})
    rows = []
    for r in runs:
        m, label = r["m"], r["method"].label
        if r["method"].kind != "network":
            rows.append([label, m["regime"], "–"] + ["–"] * len(onnx_t)
                        + [fmt_latency(m.get("latency_ms"))])
            continue
        lat = (r["onnx"] or {}).get("latency", {})
        cores = lat.get("cores")
        rows.append([label, m["regime"],
                     fmt_latency(lat.get(f"torch_{cores}t_ms") if cores else None)]
                    + [fmt_latency(lat.get(f"onnx_{t}t_ms")) for t in onnx_t] + ["–"])
    return rows


def onnx_parity(runs):
    """[(label, regime, key, torch value, onnx value)] for every accuracy figure an export's
    onnx_metrics does not reproduce to two decimals (empty: all equal)."""
    out = []
    for r in runs:
        if r["method"].kind != "network" or not r["onnx"]:
            continue
        om = r["onnx"]["onnx_metrics"]
        for k in PARITY_KEYS:
            a, b = r["m"].get(k), om.get(k)
            if _bad(a) and _bad(b):
                continue
            if _bad(a) or _bad(b) or round(a, 2) != round(b, 2):
                out.append((r["method"].label, r["m"]["regime"], k, a, b))
    return out


def _machines(runs):
    seen = []
    for r in runs:
        env = r["m"].get("env", {})
        s = f"{env.get('cpu', 'unknown CPU')} ({env.get('machine', 'unknown machine')})"
        if s not in seen:
            seen.append(s)
    return seen


def footnote(runs):
    """The accuracy table's footnote: what the images and the columns are."""
    ns = sorted({(r["m"]["regime"], r["m"]["n"]) for r in runs})
    n_txt = ", ".join(f"{n} {reg}" for reg, n in ns)
    return (f"Val split ({n_txt} images). Accuracy columns are over "
            f"detected images only, so read them beside Detect. Yaw errors are folded (the cube "
            f"repeats every 90°). Within 5 mm = share of all images detected and within 5 mm "
            f"of the truth. Radial bias = mean of (predicted − true) · t̂, t̂ the unit vector "
            f"of the true position away from the optical axis; positive = outward. Networks: "
            f"PyTorch (`final.pt`).")


def latency_footnote(runs):
    """The latency table's footnote: the machine, what was timed, and the ONNX accuracy."""
    machines = _machines(runs)
    cnn = [r for r in runs if r["method"].kind == "network"]
    lines = [f"Machine: {'; '.join(machines)}. "
             "Latency: classical rows = median per-image time on 1 thread (HSV mask to pose, "
             "image already in memory)"]
    if any(r["method"].kind == "hybrid" for r in runs):
        lines[-1] += ("; hybrid rows = median per-image time on 1 thread over batches of 64 "
                      "(ONNX start, v3 refine, v3's search where the fit diverged)")
    exported = [r for r in cnn if r["onnx"]]
    if cnn:
        reps = sorted({r["onnx"]["latency"].get("repeats") for r in exported} - {None})
        rep_txt = f" over {'/'.join(map(str, reps))} timed calls after warm-up" if reps else ""
        cores = "/".join(map(str, _cores(runs)))
        lines[-1] += (f"; CNN rows = batch-1 median{rep_txt}: PyTorch eager at all "
                      f"{cores or '(all)'} cores, "
                      f"ONNX Runtime at the stated thread count.")
        if any(r["onnx"] is None for r in cnn):
            lines.append("A CNN row without latency (–) has not been exported yet: run "
                         "`python export_onnx.py --regime R --head H`.")
    else:
        lines[-1] += "."
    if exported:
        # the ONNX accuracy ends the first line: one paragraph, and the block one line shorter
        differ = onnx_parity(runs)
        if not differ:
            lines[0] += (" Through ONNX Runtime the same weights give every figure of the accuracy "
                         "table to two decimals (`onnx_report.json`; `./verify.sh` "
                         "tier 3 re-scores both engines), so each network has one accuracy row.")
        else:
            lines[0] += (" Through ONNX Runtime the same weights differ from PyTorch at two "
                         "decimals in: " + "; ".join(
                             f"{label} {reg} {k} {fmt_num(a)} vs {fmt_num(b)}"
                             for label, reg, k, a, b in differ)
                         + "; every other figure is equal (`onnx_report.json`).")
    return "\n".join(lines)


def results_table(runs_dir, warn=True):
    """The markdown results block (table + footnote) for the registered runs under runs_dir."""
    return table_block(load_runs(runs_dir, warn))


def readme_runs(runs):
    """The runs README.md's tables show: every regime's but those with a quick-start subset
    (regimes.Regime.quick_val: pbr), whose rows stay in out/results.md and whose figures
    FINDINGS.md's "A second renderer" gives (analyses/renderers.py)."""
    from common import quick_regimes
    quick = set(quick_regimes())
    return [r for r in runs if r["m"]["regime"] not in quick]


def readme_table(runs_dir, warn=True):
    """The README's results block: results_table without the quick-subset regimes."""
    return table_block(readme_runs(load_runs(runs_dir, warn)))


def _markdown(header, right, rows):
    out = ["| " + " | ".join(header) + " |",
           "|" + "|".join("---:" if r else "---" for r in right) + "|"]
    return out + ["| " + " | ".join(row) + " |" for row in rows]


def table_block(runs):
    """The markdown results block for runs already loaded by load_runs: the accuracy table
    and its footnote, then the latency table and its footnote."""
    acc = _markdown(HEADER, [False, True, False] + [True] * (len(HEADER) - 3), table_rows(runs))
    lh = latency_header(runs)
    lat = _markdown(lh, [False, False] + [True] * (len(lh) - 2), latency_rows(runs))
    return ("\n".join(acc) + "\n\n" + footnote(runs) + "\n\n" + "\n".join(lat) + "\n\n"
            + latency_footnote(runs) + "\n")


# --- the front page ----------------------------------------------------------------------------
FRONT_REGIMES = ("easy", "hard", "field", "pbr", "wild")
RENDERERS = OUT_DIR / "renderers.json"


def _runs_cell(dirs):
    return ("runs", tuple(dirs))


def front_rows():
    """[(row label, {regime: cell source})] of the front-page table. A cell source is
    ("runs", run dirs): one run, or a recipe's seeds (mean ± sd); ("renderers", row label):
    a network trained on MuJoCo renders scored on pbr val by analyses/renderers.py
    (out/renderers.json, seed 0); a regime left out is a "—"."""
    R = registry.RECIPES
    classical = [(f"v1 · {registry.METHODS['cv_red'].label} (`cv_red`)", "cv_red"),
                 (f"v1 · {registry.METHODS['cv_sat'].label} (`cv_sat`)", "cv_sat"),
                 ("v2 · v1 + 1 calibrated scalar (`cv_v2`)", "cv_v2"),
                 ("v3 · exact silhouette fit, nothing learned (`cv_v3`)", "cv_v3")]
    rows = [(label, {reg: _runs_cell([registry.METHODS[mid].run_dir(reg)])
                     for reg in FRONT_REGIMES}) for label, mid in classical]
    nets = lambda label: {r: ("renderers", label, r) for r in ("pbr", "wild")}
    rows += [
        ("seed-recipe network (`cnn_softargmax`)",
         {"easy": _runs_cell(R["easy"].runs()), "hard": _runs_cell(R["seed"].runs()),
          **nets("CNN soft-argmax, seed recipe, hard-trained")}),
        ("deployed network, `predict.py`'s default on hard and pbr (`cnn_softargmax_hard_deploy`)",
         {"hard": _runs_cell(registry.DEPLOYED.runs()),
          **nets("CNN deployed (32² maps, 24 k), hard-trained")}),
        ("field network, `predict.py`'s default on field (`cnn_centre_field_n24k`)",
         {"field": _runs_cell(registry.FIELD_NET.runs()),
          **nets("CNN centre head (24 k), field-trained")}),
        ("pbr-trained reference network (`cnn_softargmax_pbr_ref`)",
         {"pbr": _runs_cell(R["pbr_ref"].runs())}),
        ("many-looks network, `predict.py`'s default on wild (`cnn_softargmax_hard_looks`)",
         {"hard": _runs_cell(R["looks"].runs()), **nets("CNN many looks (seed 0)")}),
        ("hybrid · field network finds, v3 refines (`hybrid`)",
         {reg: _runs_cell([registry.METHODS["hybrid"].run_dir(reg)]) for reg in ("field", "pbr", "wild")}),
    ]
    return rows


def _mean_sd(vals, fmt, unit=""):
    """One figure, or the seeds' mean ± sd (ddof 1, as analyses/ablation.py) in the mean's
    format."""
    if len(vals) == 1:
        return fmt(vals[0]) + unit
    mean = sum(vals) / len(vals)
    sd = math.sqrt(sum((v - mean) ** 2 for v in vals) / (len(vals) - 1))
    txt = fmt(mean)
    nd = len(txt.split(".")[1]) if "." in txt else 0
    return f"{txt} ± {sd:.{nd}f}{unit}"


def _front_cell(source, renderers):
    """'median / p95 mm · within 5 mm' for one cell source, or '—'."""
    if source is None:
        return "—"
    kind, what = source[:2]
    if kind == "runs":
        ms = []
        for d in what:
            p = Path(d) / "metrics.json"
            try:
                ms.append(json.loads(p.read_text()))
            except (OSError, ValueError) as e:
                raise UserError(f"cannot read {_show(p)} ({e}): rerun the step that wrote it")
        mark = ""
    else:
        if renderers is None:
            raise UserError(f"cannot read {_show(RENDERERS)}: run `python analyses/renderers.py`")
        what, regime = what, source[2]
        if what not in renderers["rows"] or regime not in renderers["rows"][what]["cells"]:
            raise UserError(f"{_show(RENDERERS)} has no row {what!r} on {regime}")
        cell = renderers["rows"][what]["cells"][regime]
        if "refused" in cell:
            return "refused ‡"
        ms, mark = [cell], " †"
    med = _mean_sd([m["median_xy_mm"] for m in ms], fmt_num)
    p95 = _mean_sd([m["p95_xy_mm"] for m in ms], fmt_num)
    within = _mean_sd([100.0 * m["within_5mm"] for m in ms], lambda v: f"{v:.2f}", " %")
    return f"{med} / {p95} · {within}{mark}"


FRONT_NOTES = (
    "Each cell: median / p95 position error (mm, over the detected images) · share of all val "
    "images detected and within 5 mm; {n} val images per regime. A row with several seeds "
    "(the networks' recipes) gives mean ± sd over its seeds, as FINDINGS.md's ablation does. "
    "† a network scored on a path-traced regime's val (seed 0, `out/renderers.json`): "
    "`predict.py --regime pbr` runs hard's deployed network, `--regime wild` the many-looks "
    "one. ‡ wild's camera curve is unknown (response `estimate`): a network that decodes a "
    "known curve refuses it. wild: any cube colour, suns and area lights, near-mirror gloss, "
    "drawn film curves (500 val images). "
    "Generated by `python report.py --readme` from `runs/*/metrics.json` and "
    "`out/renderers.json`.\n\n"
    "Why a cell is —: a network is trained on the regimes its recipes name and nowhere else "
    "(`methods.py`; easy has the seed recipe only, the original design's training recipe; "
    "field has its own network, pbr only the in-domain reference, hard the many-looks "
    "fine-tune too); the hybrid starts from the field network, so it runs on field, pbr and "
    "wild only. Every method on every regime, with yaw, detection and latency columns: "
    "[docs/reproduce.md](docs/reproduce.md#results).")


def frontpage_block(runs_dir=RUNS_DIR, renderers_path=None):
    """The README's front-page table: front_rows() as markdown, then its notes."""
    runs_dir = Path(runs_dir)
    rp = Path(renderers_path or RENDERERS)
    renderers = json.loads(rp.read_text()) if rp.exists() else None
    head = ["Method", *FRONT_REGIMES]
    lines = _markdown(head, [False] + [True] * len(FRONT_REGIMES), [])
    ns = set()
    for label, cells in front_rows():
        row = [label]
        for reg in FRONT_REGIMES:
            src = cells.get(reg)
            if src is not None and src[0] == "runs":
                src = ("runs", tuple(runs_dir / Path(d).name for d in src[1]))
                for d in src[1]:
                    ns.add(json.loads((d / "metrics.json").read_text())["n"])
            row.append(_front_cell(src, renderers))
        lines.append("| " + " | ".join(row) + " |")
    n = " / ".join(f"{v:,}".replace(",", " ") for v in sorted(ns))
    return "\n".join(lines) + "\n\n" + FRONT_NOTES.format(n=n) + "\n"


# --- README ----------------------------------------------------------------------------------
def replace_block(text, block, where="README.md", begin=BEGIN, end=END):
    """doc_blocks.replace_block with the results markers as the default pair."""
    return doc_blocks.replace_block(text, block, where, begin, end)


def readme_block(text, begin=BEGIN, end=END):
    """The text between a pair of markers (default the results block;
    doc_blocks.marked_block), or None."""
    return marked_block(text, begin, end)


def update_readme(path, block, begin=BEGIN, end=END):
    """Rewrite a doc's block between begin and end (default: the results markers;
    doc_blocks.write_readme_block) unless it already holds `block`; True when it changed."""
    path = Path(path)
    text = path.read_text() if path.exists() else None
    if text is not None and replace_block(text, block, path.name, begin, end) == text:
        return False
    write_readme_block(block, begin, end, path)
    return True


def _show(path):
    """A path relative to the repo when it lies inside it (stable across checkouts)."""
    try:
        return str(Path(path).resolve().relative_to(ROOT))
    except ValueError:
        return str(path)


# --- main ------------------------------------------------------------------------------------
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=Path, default=RUNS_DIR, help="runs root (default runs/)")
    ap.add_argument("--out", type=Path, default=OUT_DIR, help="output dir (default out/)")
    ap.add_argument("--readme", action="store_true",
                    help="also replace the results block of docs/reproduce.md and the "
                         "front-page table of README.md")
    args = ap.parse_args(argv)
    runs = load_runs(args.runs)
    block = table_block(runs)
    md = (f"# Results\n\nGenerated by `python report.py` from `{_show(args.runs)}/*/metrics.json` "
          f"(+ `onnx_report.json`); do not edit by hand. Figures: `python plot_results.py`.\n\n"
          f"{block}\n![error CDF](error_cdf.png)\n\n![worst cases](worst_cases.png)\n")
    write_text_atomic(args.out / "results.md", md)
    print(f"results and latency tables: {len(runs)} runs -> wrote {args.out / 'results.md'}")
    if args.readme:
        changed = update_readme(RESULTS_DOC, table_block(readme_runs(runs)))
        print(f"results and latency tables {'updated' if changed else 'already current'} -> "
              f"{_show(RESULTS_DOC)}")
        changed = update_readme(README, frontpage_block(args.runs), FRONT_BEGIN, FRONT_END)
        print(f"front-page table {'updated' if changed else 'already current'} -> {_show(README)}")


if __name__ == "__main__":
    run_main(main)
