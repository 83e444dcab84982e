"""The results table and the README contract, generated from the tracked run dirs.

Nothing here measures anything: every number comes from a run dir written by an earlier
step, so the table cannot drift from the runs it describes. The figures are drawn by
plot_results.py; this file never imports matplotlib, so the README drift test stays cheap.

  * the results table: one row per registered (method, regime) run (methods.py, in
    registry order, regimes in common.REGIMES order), then each exported network again
    through ONNX Runtime at 1 thread and at all cores, plus a footnote naming the machine
    and defining latency. `results_table(runs_dir)` returns exactly the block that
    `--readme` places between the `<!-- results:begin -->` and `<!-- results:end -->`
    markers of README.md; test_report.py checks that the README copy still equals the one
    generated from runs/. Tagged variant runs (seeds, ablation rows) are not in this
    table: ablation.py tabulates them.
  * the README's numbers: `readme_number_problems()` lists every number in the README's
    prose (outside the generated blocks and code) that no tracked JSON value, derived
    figure (DERIVED) or stated constant gives when rounded as written; test_report.py
    requires the list to be empty.

Reads  methods.py, runs/*/metrics.json, runs/*/onnx_report.json (when exported),
       out/*.json and README.md (the number check)
Writes out/results.md, and README.md between the results markers (only with --readme).
Every file is written to a temporary name and renamed.

    python report.py              # < 1 s
    python report.py --readme     # also refresh the table in README.md
    python report.py --check-numbers   # list README numbers that no tracked file backs
"""
import argparse
import json
import math
import re
import sys
from pathlib import Path

import numpy as np

import methods as registry
from common import OUT_DIR, ROOT, RUNS_DIR, UserError, run_main, write_text_atomic

README = ROOT / "README.md"
BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"
HEADER = ["Method", "Params", "Regime", "Detect", "Within 5 mm", "Median xy (mm)", "p95 xy (mm)",
          "Median yaw (°)", "p95 yaw (°)", "Radial bias (mm)", "Latency (ms)"]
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
    (check_claims.py fails on both); no registered run at all is a UserError."""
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


def _row(label, params, regime, m, latency):
    return [label, fmt_params(params), regime, fmt_detect(m), fmt_within(m),
            fmt_num(m["median_xy_mm"]),
            fmt_num(m["p95_xy_mm"]), fmt_num(m["median_yaw_deg"]), fmt_num(m["p95_yaw_deg"]),
            fmt_signed(m["radial_bias_mm"]), fmt_latency(latency)]


def table_rows(runs):
    """The table body as lists of cells (PyTorch / classical rows, then the ONNX rows)."""
    rows, onnx_rows = [], []
    for r in runs:
        m, label = r["m"], r["method"].label
        if r["method"].kind != "network":
            rows.append(_row(label, m.get("params"), m["regime"], m, m.get("latency_ms")))
            continue
        lat = (r["onnx"] or {}).get("latency", {})
        cores = lat.get("cores")
        rows.append(_row(label, m.get("params"), m["regime"], m,
                         lat.get(f"torch_{cores}t_ms") if cores else None))
        if r["onnx"] is None:
            continue
        om = r["onnx"]["onnx_metrics"]
        for t in sorted({1, cores}):
            what = f"same weights, ONNX Runtime, {t} thread{'s' if t > 1 else ''}"
            onnx_rows.append(_row(f"{label} · {what}", m.get("params"), m["regime"], om,
                                  lat.get(f"onnx_{t}t_ms")))
    return rows + onnx_rows


def _machines(runs):
    seen = []
    for r in runs:
        env = r["m"].get("env", {})
        s = f"{env.get('cpu', 'unknown CPU')} ({env.get('machine', 'unknown machine')})"
        if s not in seen:
            seen.append(s)
    return seen


def footnote(runs):
    machines = _machines(runs)
    ns = sorted({(r["m"]["regime"], r["m"]["n"]) for r in runs})
    n_txt = ", ".join(f"{n} {reg}" for reg, n in ns)
    cnn = [r for r in runs if r["method"].kind == "network"]
    lines = [
        f"Val split ({n_txt} images). Accuracy columns are over "
        f"detected images only, so read them beside Detect. Yaw errors are folded (the cube "
        f"repeats every 90°). Within 5 mm = share of all images detected and within 5 mm "
        f"of the truth. Radial bias = mean of (predicted − true) · t̂, t̂ the unit vector "
        f"of the true position away from the optical axis; positive = outward.",
        f"Machine: {'; '.join(machines)}.",
        "Latency: classical rows = median per-image time on 1 thread (HSV mask to pose, "
        "image already in memory)",
    ]
    if cnn:
        reps = sorted({r["onnx"]["latency"].get("repeats") for r in cnn if r["onnx"]}
                      - {None})
        rep_txt = f" over {'/'.join(map(str, reps))} timed calls after warm-up" if reps else ""
        cores = "/".join(sorted({str(r["onnx"]["latency"]["cores"]) for r in cnn if r["onnx"]}))
        lines[-1] += (f"; CNN rows = batch-1 median{rep_txt}: PyTorch eager at all "
                      f"{cores or '(all)'} cores, "
                      f"ONNX Runtime rows at the stated thread count.")
        if any(r["onnx"] is None for r in cnn):
            lines.append("A CNN row without latency (–) has not been exported yet: run "
                         "`python export_onnx.py --regime R --head H`.")
    else:
        lines[-1] += "."
    return "\n".join(lines)


def results_table(runs_dir, warn=True):
    """The markdown results block (table + footnote) for the registered runs under runs_dir."""
    return table_block(load_runs(runs_dir, warn))


def table_block(runs):
    """The markdown results block for runs already loaded by load_runs."""
    rows = table_rows(runs)
    right = [False, True, False] + [True] * (len(HEADER) - 3)
    out = ["| " + " | ".join(HEADER) + " |",
           "|" + "|".join("---:" if r else "---" for r in right) + "|"]
    out += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(out) + "\n\n" + footnote(runs) + "\n"


# --- README ----------------------------------------------------------------------------------
def replace_block(text, block, where="README.md", begin=BEGIN, end=END):
    """Replace what lies between a pair of markers (default: the results markers; the
    ablation and robustness blocks use their own); everything else is kept byte for byte."""
    if text.count(begin) != 1 or text.count(end) != 1 or text.index(begin) > text.index(end):
        raise UserError(f"{where} needs exactly one `{begin}` followed by one `{end}` line "
                        f"(found {text.count(begin)} / {text.count(end)}): add them where the "
                        f"block belongs")
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    return head + begin + "\n" + block.strip("\n") + "\n" + end + tail


def write_readme_block(block, begin, end, path=README):
    """Rewrite one generated block of the README in place (temporary name, then renamed)."""
    path = Path(path)
    write_text_atomic(path, replace_block(path.read_text(), block, path.name, begin, end))


def marked_block(text, begin, end):
    """The text strictly between a pair of markers, stripped of surrounding newlines, or None."""
    if text.count(begin) != 1 or text.count(end) != 1:
        return None
    return text.split(begin, 1)[1].split(end, 1)[0].strip("\n")


def readme_block(text):
    """The text between the markers (stripped of the surrounding newlines), or None."""
    if BEGIN not in text or END not in text or text.index(BEGIN) > text.index(END):
        return None
    return text.split(BEGIN, 1)[1].split(END, 1)[0].strip("\n")


def update_readme(path, block):
    path = Path(path)
    if not path.exists():
        raise UserError(f"{path} not found: create it with a `{BEGIN}` / `{END}` marker pair "
                        f"where the results table belongs")
    text = path.read_text()
    new = replace_block(text, block, path.name)
    if new != text:
        write_text_atomic(path, new)
    return new != text


# --- the README's numbers --------------------------------------------------------------------
# Every number in the README's prose must be backed by a tracked file: it must equal, rounded
# to the decimals it is written with, one of
#   * a numeric leaf of the tracked JSON (runs/*/metrics.json, runs/*/onnx_report.json,
#     out/*.json; per-epoch histories and per-bin lists left out), or 100x one (a percent);
#   * a DERIVED figure: a named formula over those files (ratios, gaps, spreads);
#   * a scene or projection constant from common.py (CONSTANTS, worked out on paper);
#   * a version recorded in a run's env or pinned in requirements.txt;
#   * a value of a SUPERSEDED file: a tracked JSON as an earlier commit held it (the
#     "before" figures of a Corrections entry);
# or lie inside one of README_LITERALS, the few numbers that are not measurements, each
# with its reason (and each snippet must still be in the README, so none goes stale).
# "N×" must be a DERIVED ratio; "N %" a percent or DERIVED. Single-digit integers written
# without a decimal point are counts in words ("8 worst images", "2 cores", "step 3") and
# are not checked. Not read: generated blocks (<!-- x:begin --> ... <!-- x:end -->),
# fenced and inline code, link targets, list and step-table numbering.
SKIP_JSON_KEYS = {"history", "val_yaw_bins", "round_medians_ms"}


def _runs_json(runs_dir):
    return sorted(Path(runs_dir).glob("*/metrics.json")) + \
        sorted(Path(runs_dir).glob("*/onnx_report.json"))


def _leaves(obj, strings, out):
    if isinstance(obj, dict):
        for k, v in obj.items():
            if k not in SKIP_JSON_KEYS:
                _leaves(v, strings, out)
    elif isinstance(obj, list):
        for v in obj:
            _leaves(v, strings, out)
    elif isinstance(obj, bool):
        pass
    elif isinstance(obj, (int, float)):
        if math.isfinite(obj):
            out.append(float(obj))
    elif isinstance(obj, str):
        strings.update(re.findall(r"\d+(?:\.\d+)+", obj))


def tracked_json(runs_dir=RUNS_DIR, out_dir=OUT_DIR):
    """{path relative to the repo: parsed JSON} for every tracked result file."""
    files = _runs_json(runs_dir) + sorted(Path(out_dir).glob("*.json"))
    out = {}
    for p in files:
        try:
            out[_show(p)] = json.loads(p.read_text())
        except (OSError, ValueError) as e:
            raise UserError(f"cannot read {p} ({e}): rerun the step that wrote it")
    return out


def _metric(J, run, key, onnx=False):
    d = J[f"runs/{run}/{'onnx_report' if onnx else 'metrics'}.json"]
    return (d["onnx_metrics"] if onnx else d)[key]


def _lat(J, run, key):
    return J[f"runs/{run}/onnx_report.json"]["latency"][key]


def _gap_closed(J, regime="hard"):
    """% of the median-xy gap between v1 (cv_sat) and the soft-argmax net closed by v2."""
    v1 = _metric(J, f"cv_sat_{regime}", "median_xy_mm")
    v2 = _metric(J, f"cv_v2_{regime}", "median_xy_mm")
    net = _metric(J, f"cnn_softargmax_{regime}", "median_xy_mm")
    return 100.0 * (v1 - v2) / (v1 - net)


def _ratio(J, a, b, key, onnx_a=False, onnx_b=False):
    return _metric(J, a, key, onnx_a) / _metric(J, b, key, onnx_b)


# name -> (formula over the tracked JSON J, what it is). Only README prose reads these.
DERIVED = {
    "v2 closes the v1 -> soft-argmax median gap (%), hard":
        lambda J: _gap_closed(J, "hard"),
    "red-hue prior misses on hard (%)":
        lambda J: 100.0 * (1 - _metric(J, "cv_red_hard", "detect_rate")),
    "soft-argmax / v3 median xy, hard":
        lambda J: _ratio(J, "cnn_softargmax_hard", "cv_v3_hard", "median_xy_mm"),
    "soft-argmax / v3 p95 xy, hard":
        lambda J: _ratio(J, "cnn_softargmax_hard", "cv_v3_hard", "p95_xy_mm"),
    "soft-argmax / v3 median yaw, hard":
        lambda J: _ratio(J, "cnn_softargmax_hard", "cv_v3_hard", "median_yaw_deg"),
    "soft-argmax / v3 p95 yaw, hard":
        lambda J: _ratio(J, "cnn_softargmax_hard", "cv_v3_hard", "p95_yaw_deg"),
    "flat / soft-argmax parameters":
        lambda J: _ratio(J, "cnn_flat_hard", "cnn_softargmax_hard", "params"),
    "flat / soft-argmax ONNX 1-thread latency, hard":
        lambda J: _lat(J, "cnn_flat_hard", "onnx_1t_ms") / _lat(J, "cnn_softargmax_hard",
                                                                 "onnx_1t_ms"),
    "soft-argmax PyTorch all cores / ONNX 1 thread latency, hard":
        lambda J: _lat(J, "cnn_softargmax_hard", f"torch_{_lat(J, 'cnn_softargmax_hard', 'cores')}t_ms")
        / _lat(J, "cnn_softargmax_hard", "onnx_1t_ms"),
    "widest spread of one export's timing rounds (max / min round median), any setting":
        lambda J: max(max(r) / min(r) for m, reg in registry.registered_runs()
                      if m.kind == "network"
                      for r in _lat(J, m.run_dir(reg).name, "round_medians_ms").values()),
    "network training wall time, shortest and longest (min)":
        lambda J: [J[f"runs/{m.run_dir(r).name}/metrics.json"]["wall_time_s"] / 60
                   for m, r in registry.registered_runs() if m.kind == "network"],
}


def constants():
    """Values the README states that are definitions, not measurements: scene and projection
    constants from common.py (worked out on paper), the methods' fixed settings and
    check_claims.py's tolerances."""
    import common as C
    f, s = C.focal_px(), C.px_per_m()
    depth = C.CAM_HEIGHT - C.CUBE_HALF
    mm_px = 1000.0 / s
    import baseline_cv
    import baseline_v2
    import check_claims as cc                     # the tolerances verify.sh applies
    tols = [*cc.TOL_ABS.values(), cc.TOL_K, cc.TOL_TORCH_ONNX, cc.TOL_REL * 100]
    methods_ = [baseline_cv.ANGLE_SIGMA_PX, baseline_v2.K_FIT_IMAGES]   # the methods' settings
    ex = NOISE_EXAMPLE                  # the old and the new radial bias under pure noise
    methods_ += [_rice_offset(ex["radius_mm"], ex["sigma_mm"]), ex["sigma_mm"] / math.sqrt(ex["n"])]
    return tols + methods_ + [C.CAM_HEIGHT, C.FOVY_DEG, C.FOVY_DEG / 2, C.CUBE_HALF, C.XY_RANGE, C.TABLE_HALF,
            C.IMG, C.IMG / 2, C.principal_point(), f, s, mm_px, depth, depth - C.CUBE_HALF,
            math.degrees(C.YAW_PERIOD), C.MIN_AREA_PX, 2 * C.CUBE_HALF,
            math.hypot(0.5, 0.5), math.hypot(0.5, 0.5) * mm_px]


# Tracked files as they were at an earlier commit, for the "before" side of a Corrections
# entry: (commit, path). Their values back README numbers like the current files' do; a
# commit that cannot be read (a shallow clone) is a problem line, never a silent pass.
SUPERSEDED = [
    ("5b06969", "runs/cv_red_easy/metrics.json"), ("5b06969", "runs/cv_red_hard/metrics.json"),
    ("5b06969", "runs/cv_sat_easy/metrics.json"), ("5b06969", "runs/cv_sat_hard/metrics.json"),
    ("5b06969", "runs/cv_v2_easy/metrics.json"), ("5b06969", "runs/cv_v2_hard/metrics.json"),
    ("5b06969", "runs/cv_v3_easy/metrics.json"), ("5b06969", "runs/cv_v3_hard/metrics.json"),
    ("5b06969", "runs/cnn_flat_hard/metrics.json"),
    ("5b06969", "runs/cnn_softargmax_easy/metrics.json"),
    ("5b06969", "runs/cnn_softargmax_hard/metrics.json"),
]


def superseded_json(problems):
    """{"commit:path": parsed JSON} for SUPERSEDED; unreadable entries append a problem."""
    import subprocess
    out = {}
    for commit, path in SUPERSEDED:
        r = subprocess.run(["git", "show", f"{commit}:{path}"], cwd=ROOT, capture_output=True,
                           text=True)
        try:
            out[f"{commit}:{path}"] = json.loads(r.stdout) if r.returncode == 0 else None
        except ValueError:
            out[f"{commit}:{path}"] = None
        if out[f"{commit}:{path}"] is None:
            problems.append(f"SUPERSEDED {commit}:{path} cannot be read from git "
                            f"({(r.stderr.strip() or 'not JSON')[:80]}); a shallow clone?")
    return out


def _rice_offset(radius, sigma, n=1601):
    """E|t + e| - |t| for |t| = radius and e ~ N(0, sigma^2 I) in 2-D (the mean of a Rice
    distribution minus its offset), by quadrature on a +-8 sigma grid."""
    g = np.linspace(-8 * sigma, 8 * sigma, n)
    x, y = np.meshgrid(g, g)
    w = np.exp(-(x ** 2 + y ** 2) / (2 * sigma ** 2))
    return float((np.hypot(radius + x, y) * w).sum() / w.sum() - radius)


# Correction 8's example, as test_common.py sets it up: 2 mm isotropic noise on truths 5 mm
# from the axis, 20 000 draws
NOISE_EXAMPLE = {"sigma_mm": 2.0, "radius_mm": 5.0, "n": 20000}


def _versions():
    req = ROOT / "requirements.txt"
    text = req.read_text() if req.exists() else ""
    return set(re.findall(r"==(\d+(?:\.\d+)+)", text))


# (README text, why its numbers are not measured here). The snippet must occur verbatim.
README_LITERALS = [
    ("the seed published 1.91 mm (hard) and 1.94 mm (easy)", "the seed project's published figures"),
    ("not the 53 % the seed", "the seed project's published figure"),
    ("not 53 %", "the seed project's published figure"),
    ("the seed project's 2.6×", "the seed project's published figure"),
    ("torch==2.14.0+cpu", "the seed's pin, quoted as the thing that does not hold"),
    ("(the review counted 81)", "the review's own count, quoted beside ours"),
    ("cube hue over the whole wheel (saturation 0.6–1, value 0.5–1), a near-grey table "
     "(0.25–0.85, green and blue tinted by ×0.9–1.1), the light's position (x, y in ±0.5 m, "
     "height 0.9–1.4 m) and its diffuse level (0.4–1.0)",
     "the hard regime's sampling ranges: definitions (gen_dataset.py), not measurements"),
]

# a number: optional sign, digits grouped by spaces ("2 000") or dotted, an exponent, and a
# "×" (not followed by a digit: 128×128 is a size) or "%" suffix
_NUM = re.compile(r"(?<![\w.\-−+])([+\-−]?)(\d{1,3}(?: \d{3})+(?![\d.])|\d+(?:\.\d+)*)"
                  r"(e[\-−]?\d+)?(?![\w])(\s?×(?!\d)|\s?%)?")
# "~30 s", "~45 min": an approximate wall time of a step, an estimate for the reader
_APPROX_TIME = re.compile(r"~\s?\d+(?:[–-]\d+)?\s?(?:s|min)\b")


def _prose(text):
    """The README with everything that is not prose blanked out (same length, so the
    offsets of what is left still point into the original)."""
    def blank(m):
        return re.sub(r"[^\n]", " ", m.group(0))
    text = re.sub(r"<!-- (\w+):begin -->.*?<!-- \1:end -->", blank, text, flags=re.S)
    text = re.sub(r"```.*?```", blank, text, flags=re.S)
    text = re.sub(r"`[^`\n]*`", blank, text)
    text = re.sub(r"\]\([^)\n]*\)", blank, text)                   # link / image targets
    text = re.sub(r"(?m)^(\s*)\d+\.(?= )", lambda m: m.group(1) + " " * (len(m.group(0))
                                                                         - len(m.group(1))), text)
    text = re.sub(r"(?m)^\| *[\d✓]+[a-z]? *\|", blank, text)      # step-table numbering
    text = _APPROX_TIME.sub(blank, text)
    return text


def readme_numbers(text):
    """[(token as written, offset, kind)] for every number in the README's prose; kind is
    'x' (a ratio N×), '%' (a percent), 'v' (a dotted version) or 'n'."""
    out = []
    prose = _prose(text)
    for m in _NUM.finditer(prose):
        sign, digits, exp, suffix = m.groups()
        suffix = (suffix or "").strip()
        kind = {"×": "x", "%": "%"}.get(suffix, "v" if digits.count(".") > 1 else "n")
        out.append((digits.replace(" ", "") + (exp or "").replace("−", "-"), m.start(2), kind))
    return out


def _written_as(token, v):
    """Does value v, rounded the way token is written, give token?"""
    v = abs(v)
    if "e" in token:
        mant, exp = token.split("e")
        d = len(mant.split(".")[1]) if "." in mant else 0
        return float(f"{v:.{d}e}") == float(token)
    d = len(token.split(".")[1]) if "." in token else 0
    return f"{v:.{d}f}" == token


def readme_number_problems(text, runs_dir=RUNS_DIR, out_dir=OUT_DIR, literals=None):
    """Every README prose number no tracked figure backs, as 'line N: TOKEN (context)', and
    every literal (default README_LITERALS) that is no longer in the text."""
    literals = README_LITERALS if literals is None else literals
    J = tracked_json(runs_dir, out_dir)
    leaves, strings, problems = [], set(_versions()), []
    for obj in [*J.values(), *superseded_json(problems).values()]:
        _leaves(obj, strings, leaves)
    derived = []
    for name, f in DERIVED.items():
        try:
            v = f(J)
        except (KeyError, ZeroDivisionError, TypeError) as e:
            raise UserError(f"report.DERIVED[{name!r}] cannot be computed from the tracked "
                            f"JSON ({type(e).__name__}: {e}): fix the formula or the runs")
        derived += v if isinstance(v, list) else [v]
    consts = constants()
    pools = {"x": derived, "%": derived + [100 * v for v in leaves if 0 <= v <= 1],
             "n": leaves + derived + consts}
    spans = []
    for snippet, _why in literals:
        # any run of whitespace in the snippet matches any run in the README (line breaks)
        pat = r"\s+".join(re.escape(w) for w in snippet.split())
        found = [(m.start(), m.end()) for m in re.finditer(pat, text)]
        if not found:
            problems.append(f"README_LITERALS entry no longer in the README: {snippet[:60]!r}")
        spans += found
    for token, at, kind in readme_numbers(text):
        if any(a <= at < b for a, b in spans):
            continue
        if kind == "n" and re.fullmatch(r"\d", token):
            continue                                   # a count written as a digit
        if kind in ("v", "n") and any(s == token or s.startswith(token + ".") for s in strings):
            continue
        if kind != "v" and any(_written_as(token, v) for v in pools[kind]):
            continue
        line = text.count("\n", 0, at) + 1
        ctx = " ".join(text[max(0, at - 30):at + 30].split())
        problems.append(f"README line {line}: {token}{' ×' if kind == 'x' else ' %' if kind == '%' else ''}"
                        f" is in no tracked file ({ctx!r})")
    return problems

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
                    help="also replace the table between the results markers in README.md")
    ap.add_argument("--check-numbers", action="store_true",
                    help="only list the README numbers no tracked file backs (exit 1 if any)")
    args = ap.parse_args(argv)
    if args.check_numbers:
        problems = readme_number_problems(README.read_text(), args.runs, args.out)
        for p in problems:
            print(p)
        print(f"README numbers: {len(problems)} not backed by tracked JSON")
        sys.exit(1 if problems else 0)

    runs = load_runs(args.runs)
    block = table_block(runs)
    md = (f"# Results\n\nGenerated by `python report.py` from `{_show(args.runs)}/*/metrics.json` "
          f"(+ `onnx_report.json`); do not edit by hand. Figures: `python plot_results.py`.\n\n"
          f"{block}\n![error CDF](error_cdf.png)\n\n![worst cases](worst_cases.png)\n")
    write_text_atomic(args.out / "results.md", md)
    n_rows = block.count("\n|") - 1
    print(f"results table: {n_rows} rows from {len(runs)} runs -> wrote {args.out / 'results.md'}")
    if args.readme:
        changed = update_readme(README, block)
        print(f"README table {'updated' if changed else 'already current'} -> {README}")


if __name__ == "__main__":
    run_main(main)
