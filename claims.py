"""Every number in the docs' prose, tied to the one source the sentence means.

CLAIMS is a table, one entry per prose phrase that carries numbers: the phrase as it reads in
the docs with each checked number marked in braces (`reaches **{0.029} mm median**`), and one
named source per marked number:

  * `run:key.path` - runs/<run>/metrics.json (`run/onnx:` for runs/<run>/onnx_report.json);
    `out/x.json:key.path` - a tracked analysis; a key path walks nested dicts by `.` (keys
    that hold a dot themselves are matched whole) and lists by index;
  * `=name`        - a DERIVED figure: a small formula over the tracked JSON (ratios,
    percentages, differences, counts, MACs counted from model.py);
  * `git:COMMIT:path:key.path` - a tracked file as an earlier commit held it (the "before"
    side of a Corrections entry; a commit git cannot read is a problem, never a pass);
  * `K:name`       - a definition computed from code (scene and projection constants from
    common.py, check_claims.py's tolerances, the methods' settings);
  * `step:name`    - a measured step time from out/step_times.json (the `steps` entry of
    that name, or a top-level field such as `reproduce_no_train_s`).
A trailing ` *100` or ` /60` scales the value (percent, minutes). A trailing ` ==` makes the
number an exact count: the source must equal the written number itself, not merely round to
it (an "every ... (100 %)" fails on one miss in 2 000, where rounding would pass 99.95 %).
Several sources joined by ` & ` are all checked against the one written number (a sentence
saying "2 000 images per regime" or "on both hard and easy" asserts each of them).

A claim's kind is "exact" (the written number must equal its source rounded as written:
sign, decimals, thousands written "2 000", exponent), "timing" (the same, but its source is
a measured time or throughput, so `--write` may rewrite it) or "estimate" (a "~N min" for
the reader: passes within 1.5x of its measured source either way; `--write` rewrites it).
UNTRACKED lists the few numbers no tracked file holds (the seed project's published figures,
the issue's targets, the review's own count, literature references), each with its reason;
each snippet must still be in the docs. A time in the docs is never UNTRACKED: it is tied to
a measured source or it is not written.

The check reads every doc of DOCS that exists (README.md, FINDINGS.md, CORRECTIONS.md,
docs/v3.md: a phrase is found in whichever doc holds it), locates each phrase whitespace-insensitively
(line breaks anywhere), compares each captured number, and then requires every other number
of the prose (outside generated blocks, code, link targets, list and step-table numbering,
single-digit counts) to lie inside a claimed number or an UNTRACKED snippet.

Reads  README.md, FINDINGS.md, CORRECTIONS.md, docs/v3.md (when present), runs/*/metrics.json,
       runs/*/onnx_report.json, out/*.json (out/step_times.json for the estimates), the
       SUPERSEDED files through `git show`, runs/*/final.pt (the MAC count's model args)
Writes only with --write: the docs, in place (temporary name, then renamed), changing only
       the numbers of timing and estimate claims.

    python claims.py            # or --check: print every problem, exit 1 if any (~2 s)
    python claims.py --write    # rewrite timing and estimate numbers from the current JSON
    python report.py --check-numbers   # the same check (kept as an alias)
"""
import argparse
import json
import math
import re
import subprocess
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np

from common import OUT_DIR, ROOT, RUNS_DIR, UserError, run_main, write_text_atomic  # noqa: F401

DOCS = ("README.md", "FINDINGS.md", "CORRECTIONS.md", "docs/v3.md")
ESTIMATE_FACTOR = 1.5          # an estimate passes within this factor of its source


# --- the tracked JSON ------------------------------------------------------------------------
class Tracked:
    """The tracked files under one runs dir and one out dir (temp copies in the tests), read
    once each; paths are named as in the repo (runs/..., out/...)."""

    def __init__(self, runs_dir=RUNS_DIR, out_dir=OUT_DIR):
        self.runs_dir, self.out_dir = Path(runs_dir), Path(out_dir)
        self._cache = {}

    def file(self, path):
        if path not in self._cache:
            top, _, rest = path.partition("/")
            base = {"runs": self.runs_dir, "out": self.out_dir}.get(top)
            if base is None:
                raise UserError(f"claims: source file {path!r} is neither under runs/ nor out/")
            p = base / rest
            try:
                self._cache[path] = json.loads(p.read_text())
            except (OSError, ValueError) as e:
                raise UserError(f"cannot read {path} ({e}): rerun the step that wrote it")
        return self._cache[path]

    def metric(self, run, key):
        return walk(self.file(f"runs/{run}/metrics.json"), key)

    def onnx(self, run, key):
        return walk(self.file(f"runs/{run}/onnx_report.json"), key)


def walk(obj, keypath):
    """obj[k1][k2]... for keypath 'k1.k2...'; a key that itself holds dots is matched whole
    (the longest run of segments that is a key wins)."""
    parts = keypath.split(".") if keypath else []
    i = 0
    while i < len(parts):
        if isinstance(obj, list):
            obj, i = obj[int(parts[i])], i + 1
            continue
        for j in range(len(parts), i, -1):
            k = ".".join(parts[i:j])
            if isinstance(obj, dict) and k in obj:
                obj, i = obj[k], j
                break
        else:
            raise KeyError(".".join(parts[i:]))
    return obj


@lru_cache(maxsize=None)
def _git_json(commit, path):
    r = subprocess.run(["git", "show", f"{commit}:{path}"], cwd=ROOT, capture_output=True,
                       text=True)
    if r.returncode != 0:
        raise LookupError((r.stderr.strip() or "git show failed")[:80])
    try:
        return json.loads(r.stdout)
    except ValueError:
        raise LookupError("not JSON")


# Tracked files as they were at an earlier commit, for the "before" side of a Corrections
# entry. Every `git:` source must name one of these, so the list says which history the
# docs lean on; a commit that cannot be read (a shallow clone) is a problem line.
SUPERSEDED = [
    ("5b06969", "runs/cv_red_easy/metrics.json"), ("5b06969", "runs/cv_red_hard/metrics.json"),
    ("5b06969", "runs/cv_sat_easy/metrics.json"), ("5b06969", "runs/cv_sat_hard/metrics.json"),
    ("5b06969", "runs/cv_v2_easy/metrics.json"), ("5b06969", "runs/cv_v2_hard/metrics.json"),
    ("5b06969", "runs/cv_v3_easy/metrics.json"), ("5b06969", "runs/cv_v3_hard/metrics.json"),
    ("5b06969", "runs/cnn_flat_hard/metrics.json"),
    ("5b06969", "runs/cnn_softargmax_easy/metrics.json"),
    ("5b06969", "runs/cnn_softargmax_hard/metrics.json"),
    *[("c7fd0f5", f"runs/{r}/metrics.json") for r in (   # Correction 8: the rescored runs
        "cv_red_easy", "cv_red_hard", "cv_sat_easy", "cv_sat_hard", "cv_v2_easy", "cv_v2_hard",
        "cv_v3_easy", "cv_v3_hard", "cnn_flat_hard", "cnn_softargmax_easy",
        "cnn_softargmax_hard")],
    ("1e32f78", "out/robustness.json"),     # Correction 11: the robustness block before
    ("7b9e810", "out/robustness.json"),     # Correction 11: ... and after (its commit)
    ("7b9e810", "out/holdout.json"),        # docs/v3.md: the seed-7 hold-out, refine's check
    # Correction 9's "after" (the commit that re-made the robust v3's runs); docs/v3.md's
    # EDGE_ERR choice: 1/4 at 1e32f78 (easy val p95 0.138 mm), 1/2 at 1867a0c
    ("1867a0c", "runs/cv_v3_hard/metrics.json"), ("1867a0c", "runs/cv_v3_easy/metrics.json"),
    ("1e32f78", "runs/cv_v3_easy/metrics.json"),
]


def _version(T, pkg):
    """A version as requirements.txt pins it, else as the tracked runs' env records it."""
    req = ROOT / "requirements.txt"
    pins = dict(re.findall(r"(?m)^([\w\-]+)==(\S+)", req.read_text())) if req.exists() else {}
    if pkg in pins:
        return pins[pkg]
    for path in ("runs/cv_v3_hard/metrics.json", "out/onnx_latency.json"):
        env = T.file(path).get("env", {})
        if pkg in env:
            return str(env[pkg])
    raise KeyError(f"version of {pkg}")


# --- derived figures -------------------------------------------------------------------------
def _gap_closed(T, regime="hard"):
    """% of the median-xy gap between v1 (cv_sat) and the soft-argmax net closed by v2."""
    v1 = T.metric(f"cv_sat_{regime}", "median_xy_mm")
    v2 = T.metric(f"cv_v2_{regime}", "median_xy_mm")
    net = T.metric(f"cnn_softargmax_{regime}", "median_xy_mm")
    return 100.0 * (v1 - v2) / (v1 - net)


def _ratio(T, a, b, key):
    return T.metric(a, key) / T.metric(b, key)


def _network_runs():
    import methods as registry
    return [m.run_dir(r).name for m, r in registry.registered_runs() if m.kind == "network"]


def _round_spread(T):
    """Widest spread of one export's interleaved timing rounds (max / min round median)."""
    return max(max(r) / min(r) for run in _network_runs()
               for r in T.onnx(run, "latency.round_medians_ms").values())


def _ablation_row(T, name):
    for row in T.file("out/ablation.json")["rows"]:
        if row["name"] == name:
            return row
    raise KeyError(f"ablation row {name!r}")


def _row_cut(T, name, key):
    """% by which an ablation row cut a mean figure of the seed recipe."""
    seed = _ablation_row(T, "seed recipe (fp32)")[key][0]
    return 100.0 * (seed - _ablation_row(T, name)[key][0]) / seed


def _registered_network_runs():
    """The network runs reproduce.sh retrains (registered, not the ablation's variants)."""
    import methods as registry
    return [m.run_dir(r).name for m, r in registry.registered_runs() if m.kind == "network"
            and not m.run_dir(r).name.endswith(("_s1", "_s2"))]


def _v3_slices(T):
    """v3's field val median in every distractor-count and table-texture slice."""
    runs = T.file("out/field_breakdown.json")["runs"]["cv_v3"]
    return [s["median_xy_mm"] for k in ("n_distractors", "texture") for s in runs[k].values()]


ANALYSIS_STEPS = ("v3 residuals", "half-pixel check", "yaw snap check", "field breakdown")


def _analysis_steps(T):
    return [T.file("out/step_times.json")["steps"][s] for s in ANALYSIS_STEPS]


def _v1v2_latency(T, commit):
    """Latency of every v1 (red, sat) and v2 run on easy and hard as `commit` held it
    (Correction 7's before, 5b06969, and after, c7fd0f5: history, never rewritten)."""
    runs = [f"cv_{m}_{r}" for m in ("red", "sat", "v2") for r in ("easy", "hard")]
    for r in runs:
        if (commit, f"runs/{r}/metrics.json") not in SUPERSEDED:
            raise KeyError(f"{commit}:runs/{r}/metrics.json is not in SUPERSEDED")
    return [_git_json(commit, f"runs/{r}/metrics.json")["latency_ms"] for r in runs]


def _regime_generate(T):
    import common
    steps = T.file("out/step_times.json")["steps"]
    import regimes
    # pbr's quick subset is a different step ("tens of minutes" in full mode, stated apart)
    return [steps[f"generate {r}"] for r in common.REGIMES if not regimes.get(r).quick_val]


def _steps(T, prefix):
    """Every measured step time of out/step_times.json whose name starts with prefix."""
    v = [t for k, t in T.file("out/step_times.json")["steps"].items() if k.startswith(prefix)]
    if not v:
        raise KeyError(f"no step {prefix!r}* in out/step_times.json")
    return v


def _step_or(T, name, fallback):
    """A step's time as reproduce.sh records it in out/step_times.json, else the run time its
    own output file measured (fallback(T), seconds)."""
    steps = T.file("out/step_times.json")["steps"]
    return float(steps[name]) if name in steps else fallback(T)


def _render_projection_min(T, regime, n_train):
    """Minutes to render regime with n_train train images (and the default val split), from
    its default set's measured generate step, scaled by the image count."""
    import regimes
    r = regimes.get(regime)
    return (T.file("out/step_times.json")["steps"][f"generate {regime}"]
            * (n_train + r.n_val) / (r.n_train + r.n_val) / 60)


def _onnx_calls(T):
    """Timed calls of every tracked ONNX export (runs/*/onnx_report.json)."""
    return [T.onnx(p.parent.name, "latency.repeats")
            for p in sorted(T.runs_dir.glob("*/onnx_report.json"))]


def _onnx_rounds(T):
    """Interleaved timing rounds of every tracked ONNX export."""
    return [T.onnx(p.parent.name, "latency.rounds")
            for p in sorted(T.runs_dir.glob("*/onnx_report.json"))]


def _val_sizes(T):
    """Val images scored by every registered run (each method on each of its regimes)."""
    import methods as registry
    return [T.metric(m.run_dir(r).name, "n") for m, r in registry.registered_runs()]


def _holdout_sizes(T):
    return [row["n"] for rows in T.file("out/holdout.json")["results"].values()
            for row in rows.values()]


def _ablation_cuts(T):
    """The reading's % cut, seed recipe -> deployed, of each of the four error figures."""
    rd = T.file("out/ablation.json")["reading"]
    return [rd[k]["cut_pct"] for k in ("median_xy_mm", "p95_xy_mm", "median_yaw_deg",
                                       "p95_yaw_deg")]


@lru_cache(maxsize=None)
def _macs(run_path):
    """Multiply-adds of one forward pass of a run's network (conv and linear layers), counted
    with forward hooks on the model model.py builds from the run's own checkpoint args."""
    import torch
    import model as M
    ck = torch.load(Path(run_path) / "final.pt", map_location="cpu", weights_only=True)
    net = M.build_model(ck["head"], **ck["model_args"])
    total = [0]

    def hook(mod, inp, out):
        if isinstance(mod, torch.nn.Conv2d):
            total[0] += out.numel() * (mod.in_channels // mod.groups) * \
                mod.kernel_size[0] * mod.kernel_size[1]
        elif isinstance(mod, torch.nn.Linear):
            total[0] += out.numel() * mod.in_features
    for mod in net.modules():
        if isinstance(mod, (torch.nn.Conv2d, torch.nn.Linear)):
            mod.register_forward_hook(hook)
    with torch.no_grad():
        net.eval()(torch.zeros(1, 3, 128, 128))
    return total[0]


# name -> (formula over the tracked files T, is it a timing)
DERIVED = {
    "v2 gap closed % hard": (lambda T: _gap_closed(T, "hard"), False),
    "red misses % hard": (lambda T: 100.0 * (1 - T.metric("cv_red_hard", "detect_rate")), False),
    "softargmax/v3 median xy hard":
        (lambda T: _ratio(T, "cnn_softargmax_hard", "cv_v3_hard", "median_xy_mm"), False),
    "softargmax/v3 p95 xy hard":
        (lambda T: _ratio(T, "cnn_softargmax_hard", "cv_v3_hard", "p95_xy_mm"), False),
    "flat/softargmax params": (lambda T: _ratio(T, "cnn_flat_hard", "cnn_softargmax_hard",
                                                "params"), False),
    "flat/softargmax onnx 1t hard":
        (lambda T: T.onnx("cnn_flat_hard", "latency.onnx_1t_ms")
         / T.onnx("cnn_softargmax_hard", "latency.onnx_1t_ms"), True),
    "softargmax torch all cores / onnx 1t hard":
        (lambda T: T.onnx("cnn_softargmax_hard",
                          f"latency.torch_{T.onnx('cnn_softargmax_hard', 'latency.cores')}t_ms")
         / T.onnx("cnn_softargmax_hard", "latency.onnx_1t_ms"), True),
    "timing round spread": (_round_spread, True),
    # issue 16: the augmented recipe's hard-val excess over the deployed one, and what a
    # default-size pbr train split would cost at the quick start's pbr rate
    "augmented/deployed hard median excess %":
        (lambda T: 100 * (walk(T.file("out/augment.json"), "default_rule.ratio") - 1), False),
    "pbr train render min measured":
        (lambda T: walk(T.file("out/pbr_val_sha256.json"), "full_set.n_train")
         / walk(T.file("out/pbr_val_sha256.json"), "full_set.render_img_per_s.train") / 60, True),
    "pbr train render min at the quick rate":
        (lambda T: __import__("regimes").REGISTRY["hard"].n_train
         * T.file("out/step_times.json")["steps"]["generate pbr (quick subset)"]
         / _pbr("quick_val") / 60, True),
    "network train wall shortest min":
        (lambda T: min(T.metric(r, "wall_time_s") for r in _network_runs()) / 60, True),
    "network train wall longest min":
        (lambda T: max(T.metric(r, "wall_time_s") for r in _network_runs()) / 60, True),
    "deployed/seed onnx latency":
        (lambda T: walk(T.file("out/onnx_latency.json"),
                        "models.runs/cnn_softargmax_hard_deploy.median_ms")
         / walk(T.file("out/onnx_latency.json"), "models.runs/cnn_softargmax_hard.median_ms"),
         True),
    "map32/map16 MACs":
        (lambda T: _macs(T.runs_dir / "cnn_softargmax_hard_deploy")
         / _macs(T.runs_dir / "cnn_softargmax_hard"), False),
    "registered network train wall total h":
        (lambda T: sum(T.metric(r, "wall_time_s") for r in _registered_network_runs()) / 3600,
         True),
    # 32x32 maps at 48 000 images for 40 epochs were never trained: the 32² row's time
    # (12 000 images, 40 epochs) scaled by the images seen
    "map32 n48k projected min":
        (lambda T: _ablation_row(T, "+ 32 x 32 maps")["wall_min"][0]
         * T.metric("cnn_softargmax_hard_n48k", "n_train")
         / _ablation_row(T, "+ 32 x 32 maps")["n_train"], True),
    "v3 robustness worst within %":
        (lambda T: 100.0 * min(c["within_5mm"] for c in walk(
            T.file("out/robustness.json"), "rows.v3 (robust silhouette fit).cells").values()),
         False),
    "v3 field slice median min": (lambda T: min(_v3_slices(T)), False),
    "v3 field slice median max": (lambda T: max(_v3_slices(T)), False),
    "analysis steps shortest s": (lambda T: min(_analysis_steps(T)), True),
    "analysis steps longest s": (lambda T: max(_analysis_steps(T)), True),
    "ablation median train wall min":
        (lambda T: float(np.median([r["wall_min"][0] for r in T.file("out/ablation.json")["rows"]])),
         True),
    "seed7 hybrid misses":
        (lambda T: round(walk(_git_json("7b9e810", "out/holdout.json"),
                              "results.field.hybrid (seed-0 24 k field net + v3).n")
                         * (1 - walk(_git_json("7b9e810", "out/holdout.json"),
                                     "results.field.hybrid (seed-0 24 k field net + v3)"
                                     ".within_5mm"))), False),
    # Correction 7: the latencies as its commit measured them, and before (history: exact)
    "v1v2 latency min c7fd0f5": (lambda T: min(_v1v2_latency(T, "c7fd0f5")), False),
    "v1v2 latency max c7fd0f5": (lambda T: max(_v1v2_latency(T, "c7fd0f5")), False),
    "v1v2 latency min before": (lambda T: min(_v1v2_latency(T, "5b06969")), False),
    "v1v2 latency max before": (lambda T: max(_v1v2_latency(T, "5b06969")), False),
    # the steps-table row is about the regimes' own sets, not the robustness columns or the
    # hold-out (their steps are also named "generate ...")
    "generate steps shortest s": (lambda T: min(_regime_generate(T)), True),
    "generate steps longest s": (lambda T: max(_regime_generate(T)), True),
    "export steps shortest s": (lambda T: min(_steps(T, "export ")), True),
    "export steps longest s": (lambda T: max(_steps(T, "export ")), True),
    "hard 48k render projected min":
        (lambda T: _render_projection_min(T, "hard", T.metric("cnn_softargmax_hard_n48k",
                                                              "n_train")), True),
    "field 24k render projected min":
        (lambda T: _render_projection_min(T, "field", T.metric("cnn_centre_field_n24k",
                                                               "n_train")), True),
    # reproduce.sh's `robustness` / `holdout` steps once recorded; until then the scripts'
    # own measurements: robustness.py's per-row seconds, holdout.py's runtime_s
    "robustness run min":
        (lambda T: _step_or(T, "robustness", lambda T: sum(
            r["seconds"] for r in T.file("out/robustness.json")["rows"].values())) / 60, True),
    "holdout run min":
        (lambda T: _step_or(T, "holdout",
                            lambda T: T.file("out/holdout.json")["runtime_s"]) / 60, True),
    "onnx rounds min": (lambda T: min(_onnx_rounds(T)), False),
    "onnx rounds max": (lambda T: max(_onnx_rounds(T)), False),
    "onnx calls min": (lambda T: min(_onnx_calls(T)), False),
    "onnx calls max": (lambda T: max(_onnx_calls(T)), False),
    "val images min": (lambda T: min(_val_sizes(T)), False),
    "val images max": (lambda T: max(_val_sizes(T)), False),
    "holdout images min": (lambda T: min(_holdout_sizes(T)), False),
    "holdout images max": (lambda T: max(_holdout_sizes(T)), False),
    "ablation cut % min": (lambda T: min(_ablation_cuts(T)), False),
    "ablation cut % max": (lambda T: max(_ablation_cuts(T)), False),
    # share of the 24 000-image row's median cut (from the bf16 row, the same loop at 12 000
    # images) that the steps control (12 000 images, 80 epochs) also made
    "steps control share %":
        (lambda T: 100.0 * (T.metric("cnn_softargmax_hard_bf16", "median_xy_mm")
                            - T.metric("cnn_softargmax_hard_e80", "median_xy_mm"))
         / (T.metric("cnn_softargmax_hard_bf16", "median_xy_mm")
            - T.metric("cnn_softargmax_hard_n24k", "median_xy_mm")), False),
    # docs/v3.md: EDGE_ERR 1/4's easy val p95 (1e32f78) above the non-robust v3's (5b06969)
    "edge_err quarter excess %":
        (lambda T: 100.0 * (_git_json("1e32f78", "runs/cv_v3_easy/metrics.json")["p95_xy_mm"]
                            / _git_json("5b06969", "runs/cv_v3_easy/metrics.json")["p95_xy_mm"]
                            - 1), False),
    "seed/deployed robustness hard median":
        (lambda T: walk(T.file("out/robustness.json"),
                        "rows.CNN soft-argmax, seed recipe, hard-trained.cells.hard.median_xy_mm")
         / walk(T.file("out/robustness.json"),
                "rows.CNN deployed (32² maps, 24 k), hard-trained.cells.hard.median_xy_mm"),
         False),
}


# --- definitions computed from code ----------------------------------------------------------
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


def _c(name):
    import common as C
    return getattr(C, name)


def _pbr(field):
    """A pbr-regime record field (regimes.REGISTRY["pbr"]): split sizes, quick subset."""
    return getattr(__import__("regimes").REGISTRY["pbr"], field)


def _rfx(field):
    """A field-regime render setting as regimes.FIELD_RENDER holds it."""
    return getattr(__import__("regimes").FIELD_RENDER, field)


def _mm_px():
    import common as C
    return 1000.0 / C.px_per_m()


def _hard(name, i):
    """One end of a hard-regime sampling range, as regimes.HARD_RANGES holds it."""
    return __import__("regimes").HARD_RANGES[name][i]


def _render_samples():
    """Samples per pixel of the native renders: scene.xml's visual/quality offsamples (MuJoCo's
    default when the scene does not set it)."""
    import mujoco
    return mujoco.MjModel.from_xml_path(str(ROOT / "scene.xml")).vis.quality.offsamples


def _data_default_gb():
    """Bytes of every regime's default train + val images (uint8 RGB), in GB (1e9)."""
    import common as C
    import regimes
    return sum((r.n_train + r.n_val) * C.IMG * C.IMG * 3
               for r in regimes.REGISTRY.values()) / 1e9


def _v3(name):
    return getattr(__import__("baseline_v3"), name)


def _cauchy_efficiency(c, n=200001):
    """Asymptotic efficiency under N(0, 1) of the Cauchy M-estimator psi(x) = x / (1 + x²/c²):
    E[psi']² / E[psi²], by quadrature on +-12."""
    x = np.linspace(-12, 12, n)
    w = np.exp(-x ** 2 / 2)
    u = 1 + x ** 2 / c ** 2
    psi, dpsi = x / u, (1 - x ** 2 / c ** 2) / u ** 2
    return float((dpsi * w).sum() ** 2 / ((psi ** 2 * w).sum() * w.sum()))


def _norm_cdf_error():
    """Largest error of baseline_v3.norm_cdf against math.erfc, on the grid its test uses."""
    t = np.linspace(-10.0, 10.0, 20001)
    ref = np.array([0.5 * math.erfc(-x / math.sqrt(2.0)) for x in t])
    return float(np.abs(_v3("norm_cdf")(t) - ref).max())


def _shadow_magnification_pct(z):
    """% by which a point light at height z magnifies the top corners' shadow offset against
    the bottom's: 2h / (z - 2h) (baseline_v3's shadow model)."""
    h2 = 2 * _c("CUBE_HALF")
    return 100 * h2 / (z - h2)


def _code_constant(path, name):
    """An integer constant `NAME = n` of a script, read from its source (no import)."""
    m = re.search(rf"(?m)^{name} = (\d+)\b", (ROOT / path).read_text())
    if not m:
        raise KeyError(f"{name} in {path}")
    return int(m.group(1))


CONSTANTS = {
    "pbr n train": lambda: _pbr("n_train"),
    "pbr choice n": lambda: __import__("regimes").PBR_CHOICE_N,
    "pbr n val": lambda: _pbr("n_val"),
    "pbr quick val": lambda: _pbr("quick_val"),
    "pbr edge radius mm": lambda: _pbr("edge_radius_m") * 1000,
    "pbr blur bound px": lambda: _pbr("blur_max_px"),
    "pbr bevel max mm": lambda: _pbr("pbr").bevel_m[1] * 1000,
    "cam height m": lambda: _c("CAM_HEIGHT"),
    "fovy deg": lambda: _c("FOVY_DEG"),
    "half fovy deg": lambda: _c("FOVY_DEG") / 2,
    "cube half m": lambda: _c("CUBE_HALF"),
    "xy range m": lambda: _c("XY_RANGE"),
    "img px": lambda: _c("IMG"),
    "block px": lambda: _c("BLOCK_PX"),
    "img half px": lambda: _c("IMG") / 2,
    "principal point px": lambda: _c("principal_point")(),
    "focal px": lambda: _c("focal_px")(),
    "px per m": lambda: _c("px_per_m")(),
    "mm per px": _mm_px,
    "cube centre depth m": lambda: _c("CAM_HEIGHT") - _c("CUBE_HALF"),
    "top face depth m": lambda: _c("CAM_HEIGHT") - 2 * _c("CUBE_HALF"),
    "yaw period deg": lambda: math.degrees(_c("YAW_PERIOD")),
    "min area px2": lambda: _c("MIN_AREA_PX"),
    "half-pixel shift px": lambda: math.hypot(0.5, 0.5),
    "half-pixel shift mm": lambda: math.hypot(0.5, 0.5) * _mm_px(),
    "hit mm": lambda: _c("HIT_MM"),
    "angle sigma px": lambda: __import__("baseline_cv").ANGLE_SIGMA_PX,
    "k fit images": lambda: __import__("baseline_v2").K_FIT_IMAGES,
    "tol median mm": lambda: __import__("tolerances").TOL_ABS["median_xy_mm"],
    "tol p95 mm": lambda: __import__("tolerances").TOL_ABS["p95_xy_mm"],
    "tol rel %": lambda: __import__("tolerances").TOL_REL * 100,
    "tol k": lambda: __import__("tolerances").TOL_K,
    "tol summary rel": lambda: __import__("tolerances").TOL_SUMMARY_REL,
    "tol torch onnx": lambda: __import__("tolerances").TOL_TORCH_ONNX,
    "tol pbr gamma": lambda: __import__("tolerances").TOL_PBR_GAMMA,
    "pbr train subset n": lambda: __import__("analysis_checks").PBR_K,
    "noise rice offset mm": lambda: _rice_offset(NOISE_EXAMPLE["radius_mm"],
                                                 NOISE_EXAMPLE["sigma_mm"]),
    "noise sigma mm": lambda: NOISE_EXAMPLE["sigma_mm"],
    "noise radius mm": lambda: NOISE_EXAMPLE["radius_mm"],
    "half yaw period deg": lambda: math.degrees(_c("YAW_PERIOD")) / 2,
    "pixel centre offset": lambda: _c("IMG") / 2 - _c("principal_point")(),
    "default n train": lambda: __import__("regimes").Regime.__dataclass_fields__["n_train"].default,
    "default n val": lambda: __import__("regimes").Regime.__dataclass_fields__["n_val"].default,
    "checker min cm": lambda: 100 * _rfx("texture_period_m")[0],
    "checker max cm": lambda: 100 * _rfx("texture_period_m")[1],
    "texture contrast %": lambda: 100 * _rfx("texture_contrast")[1],
    "distractors min": lambda: __import__("regimes").FIELD_RENDER.distractors[0],
    "distractors max": lambda: __import__("regimes").FIELD_RENDER.distractors[1],
    "distractor gap mm": lambda: 1000 * __import__("regimes").CLEARANCE_M,
    "tol median yaw deg": lambda: __import__("tolerances").TOL_ABS["median_yaw_deg"],
    "noise mean se mm": lambda: NOISE_EXAMPLE["sigma_mm"] / math.sqrt(NOISE_EXAMPLE["n"]),
    "hard sat min": lambda: _hard("saturation", 0), "hard sat max": lambda: _hard("saturation", 1),
    "hard value min": lambda: _hard("value", 0), "hard value max": lambda: _hard("value", 1),
    "hard grey min": lambda: _hard("table grey", 0), "hard grey max": lambda: _hard("table grey", 1),
    "hard tint min": lambda: _hard("table tint", 0), "hard tint max": lambda: _hard("table tint", 1),
    "hard light xy m": lambda: _hard("light xy m", 1),
    "hard light xy -m": lambda: -_hard("light xy m", 0),
    "hard light z min m": lambda: _hard("light height m", 0),
    "hard light z max m": lambda: _hard("light height m", 1),
    "hard diffuse min": lambda: _hard("light diffuse", 0),
    "hard diffuse max": lambda: _hard("light diffuse", 1),
    "render samples": _render_samples,
    "field jpeg %": lambda: 100 * __import__("regimes").FIELD_CAMERA.jpeg_prob,
    "data default GB": _data_default_gb,
    "regime count": lambda: len(__import__("regimes").REGISTRY),
    "worst n": lambda: _code_constant("plot_results.py", "N_WORST"),
    # docs/v3.md: baseline_v3.py's settings and what they imply
    "v3 cauchy c": lambda: _v3("ROBUST_C"),
    "v3 cauchy efficiency %": lambda: 100 * _cauchy_efficiency(_v3("ROBUST_C")),
    "v3 cdf grid per unit": lambda: 1 / _v3("_PHI_STEP"),
    "v3 cdf max error": _norm_cdf_error,
    "shadow magnification min %": lambda: _shadow_magnification_pct(_hard("light height m", 1)),
    "shadow magnification max %": lambda: _shadow_magnification_pct(_hard("light height m", 0)),
    # issue 18: the bench set's seed and the shadow search's trial count
    "bench seed": lambda: _code_constant("bench_v3.py", "SEED"),
    "v3 shadow trials": lambda: 8 * len(_v3("SHADOW_LENGTHS")),
}


# --- sources ---------------------------------------------------------------------------------
_TIMING_KEY = re.compile(r"latency|_ms\b|_ms\.|img_per_s|wall|ratio_to_seed|runtime_s")


class Source:
    """One marked number's source, parsed from its spec string."""

    def __init__(self, spec):
        self.spec = spec
        self.subs = None
        if " & " in spec:                       # several sources for one written number
            self.subs = [Source(p) for p in spec.split(" & ")]
            self.kind, self.timing, self.exact = "all", any(s.timing for s in self.subs), False
            self.body, self.scale = spec, 1.0
            return
        m = re.fullmatch(r"(.*?)\s*(?:([*/])\s*(\d+(?:\.\d+)?))?\s*(==)?", spec.strip())
        body, op, k, eq = m.groups()
        self.exact = bool(eq)
        self.scale = 1.0 if not op else (float(k) if op == "*" else 1.0 / float(k))
        self.body = body
        if body.startswith("="):
            if body[1:] not in DERIVED:
                raise UserError(f"claims: unknown derived figure {body[1:]!r}")
            self.kind, self.timing = "derived", DERIVED[body[1:]][1]
        elif body.startswith("K:"):
            if body[2:] not in CONSTANTS:
                raise UserError(f"claims: unknown constant {body[2:]!r}")
            self.kind, self.timing = "constant", False
        elif body.startswith("git:"):
            _, commit, path, key = body.split(":", 3)
            if (commit, path) not in SUPERSEDED:
                raise UserError(f"claims: {commit}:{path} is not in SUPERSEDED")
            self.kind, self.timing, self.commit, self.path, self.key = \
                "git", False, commit, path, key
        elif body.startswith("V:"):
            self.kind, self.timing, self.key = "version", False, body[2:]
        elif body.startswith("step:"):
            self.kind, self.timing, self.path, self.key = \
                "step", True, "out/step_times.json", body[5:]
        else:
            path, _, key = body.partition(":")
            if "/" not in path or path.endswith("/onnx"):
                run = path[:-5] if path.endswith("/onnx") else path
                path = f"runs/{run}/{'onnx_report' if path.endswith('/onnx') else 'metrics'}.json"
            self.kind, self.path, self.key = "json", path, key
            self.timing = bool(_TIMING_KEY.search(key)) or "onnx_latency" in path \
                or "train_speed" in path

    def value(self, T):
        if self.kind == "all":
            return [s.value(T) for s in self.subs]
        if self.kind == "derived":
            v = DERIVED[self.body[1:]][0](T)
        elif self.kind == "constant":
            v = CONSTANTS[self.body[2:]]()
        elif self.kind == "git":
            v = walk(_git_json(self.commit, self.path), self.key)
        elif self.kind == "version":
            return _version(T, self.key)
        elif self.kind == "step":
            d = T.file(self.path)
            v = d[self.key] if self.key in d else d["steps"][self.key]
        else:
            v = walk(T.file(self.path), self.key)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise KeyError(f"{self.spec} is not a number ({v!r})")
        return float(v) * self.scale

    def regex(self):
        return r"(\d+(?:\.\d+)+)" if self.kind == "version" else f"({NUMBER})"

    def checks(self, v):
        """[(source, value)] the written number is compared with: one, or each of an `&`."""
        return list(zip(self.subs, v)) if self.kind == "all" else [(self, v)]

    def describe(self, v):
        if self.kind == "version":
            return f"version of {self.key} = {v}"
        if self.kind == "derived":
            what = f"derived {self.body[1:]!r}"
        elif self.kind == "constant":
            what = f"constant {self.body[2:]!r}"
        elif self.kind == "git":
            what = f"{self.commit}:{self.path} {self.key}"
        else:
            what = f"{self.path} {self.key}"
        if self.scale != 1:
            what += f" {'*' if self.scale > 1 else '/'}{self.scale if self.scale > 1 else 1 / self.scale:g}"
        return f"{what} = {v:.4g}" + (", exactly" if self.exact else "")


class Claim:
    def __init__(self, cid, phrase, *specs, kind=None):
        self.id, self.phrase = cid, phrase
        self.sources = [Source(s) for s in specs]
        self.parts = re.split(r"\{([^{}]*)\}", phrase)     # literal, number, literal, ...
        n = len(self.parts) // 2
        if n != len(self.sources):
            raise UserError(f"claims: claim {cid} marks {n} numbers but names "
                            f"{len(self.sources)} sources")
        self.kind = kind or ("timing" if any(s.timing for s in self.sources) else "exact")
        self.pattern = re.compile(_phrase_regex(self.parts, self.sources))

    def tokens(self):
        return self.parts[1::2]


# a number as the prose writes it: sign, thousands grouped by spaces ("2 000"), decimals,
# exponent
NUMBER = r"[+\-−]?(?:\d{1,3}(?: \d{3})+(?!\d|\.\d)|\d+(?:\.\d+)?)(?:e[\-−]?\d+)?"


def _literal(s):
    words = s.split()
    pat = r"\s+".join(re.escape(w) for w in words)
    if words and s[:1].isspace():
        pat = r"\s+" + pat
    if words and s[-1:].isspace():
        pat += r"\s+"
    if not words and s:
        pat = r"\s+"
    return pat


def _phrase_regex(parts, sources):
    out = []
    for i, p in enumerate(parts):
        out.append(_literal(p) if i % 2 == 0 else sources[i // 2].regex())
    pat = "".join(out)
    # a phrase that starts or ends on a number must not cut a longer number in two
    if parts[0] == "":
        pat = r"(?<![\w.])" + pat
    if parts[-1] == "":
        pat += r"(?![\d])"
    return pat


# --- formatting ------------------------------------------------------------------------------
def written_as(token, v):
    """v formatted the way token is written: its decimals, its sign (only if it has one),
    its thousands grouping and exponent."""
    t = " ".join(token.split())
    sign = t[0] if t[0] in "+-−" else ""
    body = t[len(sign):]
    if "e" in body:
        mant, _ = body.split("e")
        d = len(mant.split(".")[1]) if "." in mant else 0
        m, e = f"{abs(v):.{d}e}".split("e")
        minus = "−" if "−" in body else "-"
        s = f"{m}e{minus if int(e) < 0 else ''}{abs(int(e))}"
    else:
        d = len(body.split(".")[1]) if "." in body else 0
        s = f"{abs(v):.{d}f}"
        if " " in body:
            ip, _, fp = s.partition(".")
            ip = f"{int(ip):,}".replace(",", " ")
            s = ip + ("." + fp if fp else "")
    if sign:
        neg = v < 0 and float(s.replace(" ", "").replace("−", "-")) != 0
        s = (("−" if sign == "+" else sign) if neg else "+") + s
    return s


def estimate_as(token, v):
    """An estimate rewritten from its source: the written precision, but never 0."""
    s = written_as(token, v)
    d = len(token.split(".")[1]) if "." in token else 0
    while float(s) == 0 and v > 0 and d < 3:
        d += 1
        s = f"{v:.{d}f}"
    return s


def _value(token):
    return float(token.replace(" ", "").replace("−", "-"))


def number_ok(kind, token, v):
    if isinstance(v, str):                       # a version: as pinned, or a prefix of it
        v = v.split("+")[0]                      # 2.13.0+cpu is torch 2.13.0
        return token == v or v.startswith(token + ".")
    if kind == "estimate":
        w = _value(token)
        return w > 0 and v > 0 and max(w / v, v / w) <= ESTIMATE_FACTOR
    return written_as(token, v) == " ".join(token.split())


# --- the prose -------------------------------------------------------------------------------
_NUM = re.compile(r"(?<![\w.\-−+])([+\-−]?)(\d{1,3}(?: \d{3})+(?!\d|\.\d)|\d+(?:\.\d+)*)"
                  r"(e[\-−]?\d+)?(?![\w])(\s?×(?!\d)|\s?%)?")


def prose(text):
    """The doc with everything that is not prose blanked out (same length, so offsets into
    it still point into the original)."""
    def blank(m):
        return re.sub(r"[^\n]", " ", m.group(0))
    text = re.sub(r"<!-- (\w+):begin -->.*?<!-- \1:end -->", blank, text, flags=re.S)
    text = re.sub(r"```.*?```", blank, text, flags=re.S)
    text = re.sub(r"`[^`\n]*`", blank, text)
    text = re.sub(r"\]\([^)\n]*\)", blank, text)                   # link / image targets
    text = re.sub(r"(?m)^(\s*)\d+\.(?= )", lambda m: m.group(1) + " " * (len(m.group(0))
                                                                         - len(m.group(1))), text)
    text = re.sub(r"(?m)^\| *[\d✓]+[a-z]? *\|", blank, text)      # step-table numbering
    return text


def prose_numbers(text):
    """[(token as written, start, end)] for every number in the prose, single-digit counts
    ("8 worst images", "2 cores", "step 3") left out."""
    out = []
    for m in _NUM.finditer(prose(text)):
        sign, digits, exp, suffix = m.groups()
        if re.fullmatch(r"\d", digits) and not exp and not suffix:
            continue
        out.append((m.group(0).strip(), m.start(2), m.end(3) if exp else m.end(2)))
    return out


# --- the check -------------------------------------------------------------------------------
def read_docs(docs_dir=ROOT):
    """{name: text} for every doc of DOCS present under docs_dir."""
    docs = {}
    for name in DOCS:
        p = Path(docs_dir) / name
        if p.exists():
            docs[name] = p.read_text()
    if "README.md" not in docs:
        raise UserError(f"{Path(docs_dir) / 'README.md'} not found")
    return docs


def _line(text, at):
    return text.count("\n", 0, at) + 1


def evaluate(docs, T, claims=None, untracked=None):
    """(problems, fixes): every problem line, and for every captured number of a timing or
    estimate claim (doc, start, end, new token)."""
    claims = CLAIMS if claims is None else claims
    untracked = UNTRACKED if untracked is None else untracked
    problems, fixes = [], []
    covered = {name: [] for name in docs}
    for c in claims:
        try:
            values = [s.value(T) for s in c.sources]
        except LookupError as e:
            if isinstance(e, KeyError) or not str(e):
                raise UserError(f"claims: claim {c.id} cannot be computed from the tracked "
                                f"files ({type(e).__name__}: {e}): fix its source or the runs")
            problems.append(f"claim {c.id}: source cannot be read from git ({e}); a shallow "
                            f"clone?")
            continue
        except ZeroDivisionError as e:
            raise UserError(f"claims: claim {c.id} cannot be computed ({e})")
        found = False
        for name, text in docs.items():
            for m in c.pattern.finditer(text):
                found = True
                for i, (group, gv) in enumerate(zip(c.sources, values)):
                    tok, a, b = m.group(i + 1), m.start(i + 1), m.end(i + 1)
                    covered[name].append((a, b))
                    for j, (src, v) in enumerate(group.checks(gv)):
                        want = (v if isinstance(v, str) else estimate_as(tok, v)
                                if c.kind == "estimate" else written_as(tok, v))
                        # only the numbers whose own source is a measured time move: a timing
                        # claim may also quote accuracy or an earlier commit's figure (one
                        # rewrite per number: its first source's)
                        if (c.kind == "estimate" or src.timing) and j == 0:
                            fixes.append((name, a, b, want))
                        if src.exact and not isinstance(v, str) and \
                                abs(_value(tok) - v) > 1e-9 * max(1.0, abs(v)):
                            problems.append(f"{name} line {_line(text, a)}: {tok} is not exactly "
                                            f"{src.describe(v)} [claim {c.id}]")
                        elif not number_ok(c.kind, tok, v):
                            how = (f" (an estimate: within {ESTIMATE_FACTOR}x)"
                                   if c.kind == "estimate" else "")
                            problems.append(f"{name} line {_line(text, a)}: {tok} should read "
                                            f"{want}{how} ({src.describe(v)}) [claim {c.id}]")
        if not found:
            problems.append(f"claim {c.id} not found in {', '.join(docs)}: {c.phrase[:70]!r}")
    for snippet, _why in untracked:
        pat = r"\s+".join(re.escape(w) for w in snippet.split())
        hits = [(name, m.start(), m.end()) for name, text in docs.items()
                for m in re.finditer(pat, text)]
        if not hits:
            problems.append(f"UNTRACKED entry no longer in the docs: {snippet[:60]!r}")
        for name, a, b in hits:
            covered[name].append((a, b))
    for name, text in docs.items():
        spans = covered[name]
        for tok, a, b in prose_numbers(text):
            if any(s <= a and b <= e for s, e in spans):
                continue
            ctx = " ".join(text[max(0, a - 30):b + 30].split())
            problems.append(f"{name} line {_line(text, a)}: {tok} has no source ({ctx!r})")
    return problems, fixes


def check(docs_dir=ROOT, runs_dir=RUNS_DIR, out_dir=OUT_DIR):
    """Every problem of the docs under docs_dir against the tracked files."""
    return evaluate(read_docs(docs_dir), Tracked(runs_dir, out_dir))[0]


def write(docs_dir=ROOT, runs_dir=RUNS_DIR, out_dir=OUT_DIR):
    """Rewrite the numbers of timing and estimate claims from the current files; every other
    byte of the docs is kept. Returns [(doc, old token, new token)] for what changed."""
    docs = read_docs(docs_dir)
    _, fixes = evaluate(docs, Tracked(runs_dir, out_dir))
    changed = []
    for name, text in docs.items():
        new = text
        for _, a, b, want in sorted((f for f in fixes if f[0] == name), key=lambda f: -f[1]):
            if " ".join(new[a:b].split()) != want:
                changed.append((name, new[a:b], want))
                new = new[:a] + want + new[b:]
        if new != text:
            write_text_atomic(Path(docs_dir) / name, new)
    return changed


# --- the table -------------------------------------------------------------------------------
# Shorthands for the long key paths; every entry still names one file and one key.
RB = "out/robustness.json:rows.{}.cells.{}.{}"
FB = "out/field_breakdown.json:runs.cv_v3.{}.{}"
HP = "out/half_pixel_check.json:{}, {}.v2_sat.median_xy_mm"
YS = "out/yaw_snap_check.json:{}"
OL = "out/onnx_latency.json:models.runs/{}.median_ms"
AB = "out/ablation.json:rows.{}.{}.0"            # an ablation row's mean (or only) value
G = "git:5b06969:runs/{}/metrics.json:{}"        # the Corrections' "before" figures
G8 = "git:c7fd0f5:runs/{}/metrics.json:{}"       # Corrections 7-8's "after": their commit
G9 = "git:1867a0c:runs/{}/metrics.json:{}"       # Correction 9's "after": the robust v3's runs
AG = "out/augment.json:summary.{}.sets.{}.{}.{}"   # group, val set, key, mean / sd / n_seeds
RR = "out/renderers.json:rows.CNN deployed (32² maps, 24 k), hard-trained.cells.{}.{}"
SEED, SAT, V2, V3, RED = ("cnn_softargmax_hard", "cv_sat_hard", "cv_v2_hard", "cv_v3_hard",
                          "cv_red_hard")
C = Claim
CLAIMS = [
    # the opening and the machine
    C("image-size", "One {128}×{128} overhead picture", "K:img px", "K:img px"),
    C("yaw-period", "only defines modulo {90}°", "K:yaw period deg"),
    # the headline answer
    C("head-v3-hard", "On hard val it reaches {0.029} mm median / {0.126} mm p95 position error, "
      "against {0.29} / {0.65} mm for the best network (the ablation's deployed recipe, mean of "
      "{3} seeds)", f"{V3}:median_xy_mm", f"{V3}:p95_xy_mm",
      "out/ablation.json:reading.median_xy_mm.deployed",
      "out/ablation.json:reading.p95_xy_mm.deployed", "out/ablation.json:reading.deployed_seeds"),
    C("head-v3-field", "it keeps {100} % of its answers within 5 mm at {0.14} mm median, against "
      "{98.87} % at {0.45} mm for the deployed field-trained network",
      "cv_v3_field:within_5mm *100 ==", "cv_v3_field:median_xy_mm",
      "out/ablation.json:field_rows.1.within_5mm.0 *100",
      "out/ablation.json:field_rows.1.median_xy_mm.0"),
    C("head-clutter", "the soft-argmax networks keep {60.5} % (seed recipe) and {70.0} % "
      "(deployed) of their answers within 5 mm once one distractor is on the table",
      RB.format("CNN soft-argmax, seed recipe, hard-trained", "distract1",
                "within_5mm") + " *100",
      RB.format("CNN deployed (32² maps, 24 k), hard-trained", "distract1",
                "within_5mm") + " *100"),
    C("head-speed", "({0.35} ms for the soft-argmax network in the latency table, {0.58} ms "
      "for the deployed one), against {7.5} ms for v3", f"{SEED}/onnx:latency.onnx_1t_ms",
      OL.format("cnn_softargmax_hard_deploy"), f"{V3}:latency_ms"),
    C("head-hybrid", "keeps v3's accuracy on field, at {30} ms per image",
      "hybrid_field:latency_ms"),
    C("machine-versions", "MuJoCo {3.12} rendering through EGL/llvmpipe, torch {2.13.0}+cpu",
      "V:mujoco", "V:torch"),
    C("quick-start-python", "(Python {3.11} and the system GL libraries", "V:python"),
    C("quick-start-reproduce", "the whole pipeline on the tracked checkpoints: ~{5} min here",
      "step:reproduce_no_train_s /60", kind="estimate"),
    C("quick-start-verify", "the test command: every claim re-checked, ~{13} min here", "step:verify_s /60",
      kind="estimate"),
    C("full-retrain", "(~{1} h on these 2 cores", "=registered network train wall total h",
      kind="estimate"),
    C("corr12-48k", "32² maps with {48 000} images were said", "cnn_softargmax_hard_n48k:n_train"),
    C("corr14-seed", "is a new draw (seed {11}), scored once", "out/holdout.json:seed"),
    C("corr-pbr-gamma-tol", "The bound is now {5e-3}", "K:tol pbr gamma"),
    C("corr-pbr-gamma-n", "one of the {40} images", "K:pbr train subset n"),
    C("holdout-seed", "Seed {11} was drawn after that", "out/holdout.json:seed"),
    C("val-size", "Validation split, {2 000} images per regime", "=val images min & =val images max"),
    C("cdf-caption", "stops at its {10.8} % detection rate", "cv_red_hard:detect_rate *100"),
    # What the numbers say
    C("say1-red", 'finds {217} of {2 000} hard cubes ({10.8} %), and on those its error '
      '({3.33} mm median)', "cv_red_hard:n_detected", "cv_red_hard:n",
      "cv_red_hard:detect_rate *100", "cv_red_hard:median_xy_mm"),
    C("say2-sat", "finds {100} % on hard with the same error as on easy ({3.24} vs {3.40} mm)",
      "cv_sat_hard:detect_rate *100 ==", "cv_sat_hard:median_xy_mm", "cv_sat_easy:median_xy_mm"),
    C("say3-bias", "Of its {3.24} mm median, {+3.11} mm is a mean outward radial bias",
      "cv_sat_hard:median_xy_mm", "cv_sat_hard:radial_bias_mm"),
    C("say3-v2", "(k = {0.951}) brings the median to {0.67} mm and p95 to {1.25} mm, bias "
      "{+0.18} mm", "cv_v2_hard:k", "cv_v2_hard:median_xy_mm", "cv_v2_hard:p95_xy_mm",
      "cv_v2_hard:radial_bias_mm"),
    C("say3-gap", "That closes **{96.5} %** of the median gap between v1 and the soft-argmax "
      "network ({0.58} mm)", "=v2 gap closed % hard", "cnn_softargmax_hard:median_xy_mm"),
    C("say4", "Median xy {0.58} vs {0.67} mm, p95 xy {1.31} vs {1.25} mm",
      f"{SEED}:median_xy_mm", f"{V2}:median_xy_mm", f"{SEED}:p95_xy_mm", f"{V2}:p95_xy_mm"),
    C("say4-yaw", "the baseline is ahead: {0.070}° vs {0.21}° median, {0.26}° vs {0.66}° p95",
      f"{V2}:median_yaw_deg", f"{SEED}:median_yaw_deg", f"{V2}:p95_yaw_deg",
      f"{SEED}:p95_yaw_deg"),
    C("say4-v3-yaw", "costs little (v3: {0.049}° / {0.22}°)", f"{V3}:median_yaw_deg",
      f"{V3}:p95_yaw_deg"),
    C("v3-hard", "It reaches **{0.029} mm median / {0.126} mm p95** and **{0.049}° / {0.223}°** "
      "on hard", f"{V3}:median_xy_mm", f"{V3}:p95_xy_mm", f"{V3}:median_yaw_deg",
      f"{V3}:p95_yaw_deg"),
    C("say5-latency", "({0.35} ms through ONNX Runtime, against {7.5} ms per image for v3",
      f"{SEED}/onnx:latency.onnx_1t_ms", f"{V3}:latency_ms"),
    C("say5-v3-before", "the first, non-robust v3 took {1.6} ms", G.format(V3, "latency_ms")),
    C("say5-residuals", "The same {400} poses rendered with {64} samples per pixel are fitted "
      "to {0.004} mm median / {0.012} mm p95 (native: {0.029} / {0.127} mm)",
      "out/v3_residuals.json:supersampling.n",
      "out/v3_residuals.json:supersampling.samples_per_px_supersampled",
      "out/v3_residuals.json:supersampling.supersampled.median_xy_mm",
      "out/v3_residuals.json:supersampling.supersampled.p95_xy_mm",
      "out/v3_residuals.json:supersampling.native.median_xy_mm",
      "out/v3_residuals.json:supersampling.native.p95_xy_mm"),
    C("say6-params", "The {27 109}-parameter soft-argmax head beats the {130 452}-parameter "
      "flatten head", f"{SEED}:params", "cnn_flat_hard:params"),
    C("say6-accuracy", "({0.58} vs {0.79} mm median, {1.31} vs {2.09} mm p95, {0.66}° vs "
      "{0.86}° p95 yaw) with {4.8}× fewer parameters", f"{SEED}:median_xy_mm",
      "cnn_flat_hard:median_xy_mm", f"{SEED}:p95_xy_mm", "cnn_flat_hard:p95_xy_mm",
      f"{SEED}:p95_yaw_deg", "cnn_flat_hard:p95_yaw_deg", "=flat/softargmax params"),
    C("say6-speed", "seed project's 2.6×: {0.35} vs {0.46} ms through ONNX Runtime on one thread "
      "(about {1.3}×", f"{SEED}/onnx:latency.onnx_1t_ms", "cnn_flat_hard/onnx:latency.onnx_1t_ms",
      "=flat/softargmax onnx 1t hard"),
    C("say6-spread", "within one export the {5} interleaved timing rounds of one setting differ "
      "by up to {2}×", f"{SEED}/onnx:latency.rounds & cnn_flat_hard/onnx:latency.rounds",
      "=timing round spread"),
    C("say7-rounds", "median of each of the {5} interleaved timing rounds",
      f"{SEED}/onnx:latency.rounds"),
    C("say6-torch", "and {1.13} vs {1.19} ms in PyTorch eager", f"{SEED}/onnx:latency.torch_2t_ms",
      "cnn_flat_hard/onnx:latency.torch_2t_ms"),
    C("say7-identical", "(max |Δ| {8.0e-7} over all {2 000} val outputs",
      f"{SEED}/onnx:tensor_max_abs_diff", f"{SEED}/onnx:tensor_images"),
    C("say7-runtime", "eager needs {1.13} ms at batch 1 on both cores, ONNX Runtime {0.35} ms on "
      "one — about {3}× faster on half the cores ({0.22} ms with the second core)",
      f"{SEED}/onnx:latency.torch_2t_ms", f"{SEED}/onnx:latency.onnx_1t_ms",
      "=softargmax torch all cores / onnx 1t hard", f"{SEED}/onnx:latency.onnx_2t_ms"),
    C("say8-easy", "Soft-argmax on easy: {0.37} mm / {0.80} mm", "cnn_softargmax_easy:median_xy_mm",
      "cnn_softargmax_easy:p95_xy_mm"),
    C("say8-classical", "(v1 {3.40} vs {3.24} mm, v3 {0.028} vs {0.029} mm)",
      "cv_sat_easy:median_xy_mm", f"{SAT}:median_xy_mm", "cv_v3_easy:median_xy_mm",
      f"{V3}:median_xy_mm"),
    C("latency-note", "(a median over {2 000} images for the classical methods, over {300} or "
      "{1 000} timed calls for the networks", "=val images min & =val images max",
      "=onnx calls min", "=onnx calls max"),
    C("latency-note-spread", "(the {5} interleaved timing rounds of one ONNX export differ by up "
      "to {2}×", "=onnx rounds min & =onnx rounds max", "=timing round spread"),
    C("red-no-blob", "on hard {89} % of its masks hold no blob", "=red misses % hard"),
    # Reading the ablation
    C("abl-levers", "the same {27 109} weights with the last block at stride 1) takes the bf16 "
      "row's median from {0.55} to {0.37} mm", "cnn_softargmax_hard_map32:params",
      "cnn_softargmax_hard_bf16:median_xy_mm", "cnn_softargmax_hard_map32:median_xy_mm"),
    C("abl-data", "takes it to {0.38} mm with {24 000} images and to {0.25} mm with {48 000} "
      "images", "cnn_softargmax_hard_n24k:median_xy_mm", "cnn_softargmax_hard_n24k:n_train",
      "cnn_softargmax_hard_n48k:median_xy_mm", "cnn_softargmax_hard_n48k:n_train"),
    C("abl-data-cost", "Data is the dearer lever: {48 000} images for {40} epochs",
      "cnn_softargmax_hard_n48k:n_train", "cnn_softargmax_hard_n48k:epochs"),
    C("abl-data-time", "took {56} minutes of training on one thread",
      "cnn_softargmax_hard_n48k:wall_time_s /60"),
    C("abl-deployed", "The deployed recipe ({32}² maps, {24 000} images, {30} epochs) trains in "
      "about {21} minutes", AB.format(7, "map_size").removesuffix(".0"),
      AB.format(7, "n_train").removesuffix(".0"), AB.format(7, "epochs").removesuffix(".0"),
      AB.format(7, "wall_min")),
    C("abl-steps-title", "Most of what {24 000} images bought", "cnn_softargmax_hard_n24k:n_train"),
    C("abl-steps", "The steps control, {12 000} images for {80} epochs (the same number of steps "
      "as {24 000} images for {40} epochs), reaches {0.42} / {0.90} mm and {0.16}° / {0.50}°, "
      "against {0.38} / {0.87} mm and {0.13}° / {0.39}° with {24 000} new images and {0.55} / "
      "{1.28} mm, {0.20}° / {0.62}° with {12 000} images for {40} epochs",
      "cnn_softargmax_hard_e80:n_train", "cnn_softargmax_hard_e80:epochs",
      "cnn_softargmax_hard_n24k:n_train", "cnn_softargmax_hard_n24k:epochs",
      "cnn_softargmax_hard_e80:median_xy_mm", "cnn_softargmax_hard_e80:p95_xy_mm",
      "cnn_softargmax_hard_e80:median_yaw_deg", "cnn_softargmax_hard_e80:p95_yaw_deg",
      "cnn_softargmax_hard_n24k:median_xy_mm", "cnn_softargmax_hard_n24k:p95_xy_mm",
      "cnn_softargmax_hard_n24k:median_yaw_deg", "cnn_softargmax_hard_n24k:p95_yaw_deg",
      "cnn_softargmax_hard_n24k:n_train",
      "cnn_softargmax_hard_bf16:median_xy_mm", "cnn_softargmax_hard_bf16:p95_xy_mm",
      "cnn_softargmax_hard_bf16:median_yaw_deg", "cnn_softargmax_hard_bf16:p95_yaw_deg",
      "cnn_softargmax_hard_bf16:n_train", "cnn_softargmax_hard_bf16:epochs"),
    C("abl-steps-share", "about {74} % of the {24 000}-image row's cut",
      "=steps control share %", "cnn_softargmax_hard_n24k:n_train"),
    C("abl-recipe-share", "was the recipe:** {47}–{51} % of every error", "=ablation cut % min",
      "=ablation cut % max"),
    C("abl-latency-ratio", "The deployed net takes {1.97} times the seed architecture's time",
      "=deployed/seed onnx latency"),
    C("abl-spread", "the seed recipe's spread (± {0.03} mm median, ± {0.08} mm p95)",
      "out/ablation.json:rows.0.median_xy_mm.1", "out/ablation.json:rows.0.p95_xy_mm.1"),
    C("abl-coord", "{27 397} weights instead of {27 109}) give {0.55} / {1.19} mm, {0.21}° / "
      "{0.65}°", "cnn_softargmax_hard_coord:params", f"{SEED}:params",
      "cnn_softargmax_hard_coord:median_xy_mm", "cnn_softargmax_hard_coord:p95_xy_mm",
      "cnn_softargmax_hard_coord:median_yaw_deg", "cnn_softargmax_hard_coord:p95_yaw_deg"),
    C("abl-v3-lead", "shrinks from about {19} times to about {10} times, in p95 position from "
      "about {10} times to about {5} times",
      "out/ablation.json:reading.median_xy_mm.v3_factor_seed",
      "out/ablation.json:reading.median_xy_mm.v3_factor_deployed",
      "out/ablation.json:reading.p95_xy_mm.v3_factor_seed",
      "out/ablation.json:reading.p95_xy_mm.v3_factor_deployed"),
    C("abl-targets", "the position targets ({0.20} / {0.45} mm) are missed, median yaw ({0.10}°) "
      "is met", "out/ablation.json:reading.median_xy_mm.target",
      "out/ablation.json:reading.p95_xy_mm.target",
      "out/ablation.json:reading.median_yaw_deg.target"),
    C("abl-n48k-row", "the {48 000}-image row shows more data", "cnn_softargmax_hard_n48k:n_train"),
    C("abl-map32-n48k", "{32}² maps with {48 000} images (about {61} minutes per seed at one "
      "thread, from the 32² row's time)", AB.format(5, "map_size").removesuffix(".0"),
      "cnn_softargmax_hard_n48k:n_train", "=map32 n48k projected min"),
    C("abl-latency", "seed architecture {0.295} ms, deployed network {0.580} ms, field network "
      "{0.797} ms", OL.format("cnn_softargmax_hard"), OL.format("cnn_softargmax_hard_deploy"),
      OL.format("cnn_centre_field_n24k")),
    C("abl-macs", "since its {32}² maps take {2.3} times the multiply-adds",
      AB.format(7, "map_size").removesuffix(".0"), "=map32/map16 MACs"),
    # the field regime
    C("field-texture", "checker of {1}–{5} cm period", "K:checker min cm", "K:checker max cm"),
    C("field-contrast", "contrast up to {15} % of the table shade", "K:texture contrast %"),
    C("field-distractors", "{0}–{4} distractors", "K:distractors min", "K:distractors max"),
    C("field-jpeg", "JPEG on {50} % of the images", "K:field jpeg %"),
    C("field-distractor-gap", "never within {5} mm of its circumscribed", "K:distractor gap mm"),
    C("fr-clutter", "one distractor takes it to {60.5} % and four to {26.0} %",
      RB.format("CNN soft-argmax, seed recipe, hard-trained", "distract1", "within_5mm") + " *100",
      RB.format("CNN soft-argmax, seed recipe, hard-trained", "distract4", "within_5mm") + " *100"),
    C("fr-deployed-hard", "at half the seed network's median error on hard ({0.28} against "
      "{0.56} mm in the block's `hard` column)",
      RB.format("CNN deployed (32² maps, 24 k), hard-trained", "hard", "median_xy_mm"),
      RB.format("CNN soft-argmax, seed recipe, hard-trained", "hard", "median_xy_mm")),
    C("fr-deployed", "is no more robust ({70.0} %, {28.0} %)",
      RB.format("CNN deployed (32² maps, 24 k), hard-trained", "distract1", "within_5mm") + " *100",
      RB.format("CNN deployed (32² maps, 24 k), hard-trained", "distract4", "within_5mm") + " *100"),
    C("fr-v3-every", "stays at {100} % within 5 mm in every", "=v3 robustness worst within % =="),
    C("fr-v3-jpeg", "JPEG ({0.14} mm median in the `jpeg50` column, {0.03} clean)",
      RB.format("v3 (robust silhouette fit)", "jpeg50", "median_xy_mm"),
      RB.format("v3 (robust silhouette fit)", "hard", "median_xy_mm")),
    C("fr-jpeg-split", "v3's field val median is {0.065} mm on the images without JPEG and "
      "{0.268} mm on those with it (p95 {0.361} against {0.914} mm)",
      FB.format("jpeg", "off.median_xy_mm"), FB.format("jpeg", "on.median_xy_mm"),
      FB.format("jpeg", "off.p95_xy_mm"), FB.format("jpeg", "on.p95_xy_mm")),
    C("fr-blur", "without JPEG, {0.046} mm median in the lowest third of the blur range and "
      "{0.114} mm in the highest", FB.format("blur_px without jpeg", "0.00-0.33.median_xy_mm"),
      FB.format("blur_px without jpeg", "0.67-1.00.median_xy_mm")),
    C("fr-slices", "move it little ({0.124} to {0.150} mm median across their slices)",
      "=v3 field slice median min", "=v3 field slice median max"),
    C("fr-centre-params", "a window around it; {27 174} weights", "cnn_centre_field_n24k:params"),
    C("fr-centre-clutter", "under clutter ({97.5} % within 5 mm with four distractors in the "
      "robustness block, the deployed {24 000}-image seed 0)",
      RB.format("CNN centre head (24 k), field-trained", "distract4", "within_5mm") + " *100",
      "cnn_centre_field_n24k:n_train"),
    C("fr-centre-doubling", "Doubling its training set ({12 000} → {24 000} images, the ablation "
      "block's field rows) took the median from {0.54} mm to under {0.5} mm",
      "cnn_centre_field:n_train", "cnn_centre_field_n24k:n_train",
      "cnn_centre_field:median_xy_mm", "out/ablation.json:field_reading.median_xy_mm.target"),
    C("fr-centre-target", "stays under the {99.5} % target",
      "out/ablation.json:field_reading.within_5mm.target *100"),
    C("fr-hybrid", "On field val it handed over {20} of {2 000} images and fell back on none, "
      "and every answer is within 5 mm ({100} %, against {99.0} % for its start",
      "hybrid_field:n_searched", "hybrid_field:n", "hybrid_field:within_5mm *100 ==",
      "cnn_centre_field_n24k:within_5mm *100"),
    C("fr-hybrid-precision", "at v3's precision ({0.14} / {0.75} mm, yaw {0.11}° / {0.77}°)",
      "hybrid_field:median_xy_mm", "hybrid_field:p95_xy_mm", "hybrid_field:median_yaw_deg",
      "hybrid_field:p95_yaw_deg"),
    C("holdout-sizes", "{2 000} val images each of hard and field",
      "=holdout images min & =holdout images max"),
    C("model-cost", "and costs {7.5} ms per image on hard and {12.6} ms on field",
      f"{V3}:latency_ms", "cv_v3_field:latency_ms"),
    C("v3-samples", "the renderer's {4}-sample anti-aliasing", "K:render samples"),
    # the task, precisely
    C("scene", "camera `top` at (0, 0, {0.45} m) looking straight down with a {45}° vertical "
      "field of view", "K:cam height m", "K:fovy deg"),
    C("scene-cube", "a cube of half-edge {0.03} m", "K:cube half m"),
    C("pbr-steps", "path-traced by Mitsuba 3: {12 000} train + {2 000} val images", "K:pbr n train",
      "K:pbr n val"),
    # docs/v3.md: the pbr regime's two model terms and its val run
    C("v3-pbr-train", "were chosen on the first {200} **pbr train**", "K:pbr choice n"),
    C("v3-pbr-bevel", "radius drawn per image up to {1.5} mm", "K:pbr bevel max mm"),
    C("v3-pbr-edge", "from five candidates: {0.75} mm, the", "K:pbr edge radius mm"),
    C("v3-pbr-val", "after all three choices were made ({2 000} images): the tracked run "
      "(`runs/cv_v3_pbr`) is **{0.129} / {0.379} mm median / p95, radial bias {−0.018} mm, "
      "{99.65} % within 5 mm** ({1 997} of {2 000} detected)", "cv_v3_pbr:n",
      "cv_v3_pbr:median_xy_mm", "cv_v3_pbr:p95_xy_mm", "cv_v3_pbr:radial_bias_mm",
      "cv_v3_pbr:within_5mm *100", "cv_v3_pbr:n_detected ==", "cv_v3_pbr:n =="),
    C("v3-pbr-gamma-edge", "both with the {0.75} mm edge", "K:pbr edge radius mm"),
    C("v3-pbr-cap-later", "the same rule would pick {1.2} px by about ten micrometres of p95 (a "
      "sweep not kept): {1.8} px was kept", "out/pbr_breakdown.json:blur_bound.candidates.1",
      "K:pbr blur bound px"),
    C("v3-pbr-limit-edge", "deviation from the assumed {0.75} mm", "K:pbr edge radius mm"),
    C("pbr-quick", "renders a per-commit sample of {100} `pbr` val images", "K:pbr quick val"),
    C("block-px-findings", "within a pixel budget on its {16}×{16} block sums", "K:block px",
      "K:block px"),
    C("block-px-cpu", "compared with the tracked ones by their {16}×{16} block sums",
      "K:block px", "K:block px"),
    C("scene-range", "Cube centre uniform in ±{0.075} m", "K:xy range m"),
    C("projection", "f = {64} / tan {22.5}° = {154.5} px, and on the plane through the cube "
      "centre ({0.42} m from the camera) {367.9} px/m, one pixel = {2.72} mm", "K:img half px",
      "K:half fovy deg", "K:focal px", "K:cube centre depth m", "K:px per m", "K:mm per px"),
    C("projection-pixel", "samples pixel j at the continuous coordinate j + {0.5}",
      "K:pixel centre offset"),
    C("projection-axis", "the optical axis is at **{63.5}, not {64}**", "K:principal point px",
      "K:img half px"),
    C("projection-worth", "this half pixel was worth {1.9} mm", "K:half-pixel shift mm"),
    C("yaw-fold", "θ and θ + {90}° are the same target", "K:yaw period deg"),
    C("yaw-fold-range", "folded into [0°, {90}°)", "K:yaw period deg"),
    # the steps, in order
    C("step-generate", "render {12 000} train + {2 000} val images", "K:default n train",
      "K:default n val"),
    C("step-generate-time", "`data/<regime>/` | ~{20}–{140} s, by regime",
      "=generate steps shortest s", "=generate steps longest s", kind="estimate"),
    C("step-label-time", "look at it before anything else | ~{2} s", "step:label check hard",
      kind="estimate"),
    C("step-v1", "area floor {30} px²", "K:min area px2"),
    C("step-v1-time", "moments centroid and the blob's yaw | ~{5} s", "step:cv_sat hard",
      kind="estimate"),
    C("step-v2", "(k = {0.951} on hard)", "cv_v2_hard:k"),
    C("step-v2-time", "on hard) | ~{10} s", "step:cv_v2 hard", kind="estimate"),
    C("step-v3-time", "nothing fitted on data | ~{20} s", "step:cv_v3 hard", kind="estimate"),
    C("step-train", "| {40} epochs, AdamW {2e-3} cosine, SmoothL1, batch {64}", f"{SEED}:epochs",
      f"{SEED}:lr", f"{SEED}:batch"),
    C("step-train-time", "final epoch reported | {12}–{16} min per run",
      "=network train wall shortest min", "=network train wall longest min"),
    C("step-export-time", "batch-1 latency | ~{6}–{60} s each", "=export steps shortest s",
      "=export steps longest s", kind="estimate"),
    C("step-hybrid-time", "(the network's answer only when that finds nothing) | ~{1} min",
      "step:hybrid field /60", kind="estimate"),
    C("step-analyses-time", "(`out/field_breakdown.json`) | ~{15}–{40} s each",
      "=analysis steps shortest s", "=analysis steps longest s", kind="estimate"),
    C("step-report-time", "`out/results.md` and the results and latency tables of README.md | ~{1} s", "step:report",
      kind="estimate"),
    C("step-figures-time", "`out/worst_cases.png` | ~{10} s", "step:figures", kind="estimate"),
    C("extra-ablation-time", "the ablation block of FINDINGS.md | ~{20} min per run",
      "=ablation median train wall min", kind="estimate"),
    C("extra-gen48k-time", "the default set, byte for byte) | ~{1} min",
      "=hard 48k render projected min", kind="estimate"),
    C("extra-genfield-time", "(`data/robust/`) | ~{4} min; not timed", "=field 24k render projected min",
      kind="estimate"),
    C("extra-robustness-time", "the robustness block of FINDINGS.md | ~{3} min",
      "=robustness run min", kind="estimate"),
    C("extra-holdout-time", "the hold-out block of FINDINGS.md | ~{1.5} min", "=holdout run min",
      kind="estimate"),
    C("data-size", "(≈{2.1} GB of images for the {3} regimes' default sets", "K:data default GB",
      "K:regime count"),
    C("worst-caption", "*The {8} worst hard-val images of every method", "K:worst n"),
    C("hard-ranges", "cube hue over the whole wheel (saturation {0.6}–{1}, value {0.5}–{1}), a "
      "near-grey table ({0.25}–{0.85}, green and blue tinted by ×{0.9}–{1.1}), the light's "
      "position (x, y in ±{0.5} m, height {0.9}–{1.4} m) and its diffuse level ({0.4}–{1.0})",
      "K:hard sat min", "K:hard sat max", "K:hard value min", "K:hard value max",
      "K:hard grey min", "K:hard grey max", "K:hard tint min", "K:hard tint max",
      "K:hard light xy m & K:hard light xy -m", "K:hard light z min m", "K:hard light z max m",
      "K:hard diffuse min", "K:hard diffuse max"),
    C("extra-gen48k", "hard with {48 000} train images, for the data rows and the deployed "
      "recipe (its first {12 000} are the default set", "cnn_softargmax_hard_n48k:n_train",
      "K:default n train"),
    C("extra-genfield", "the `field` regime ({24 000} train images: the deployed field network's "
      "set; its first {12 000} are the default set)", "cnn_centre_field_n24k:n_train",
      "K:default n train"),
    C("extra-field-nets", "the {12 000}-image run and the three seeds of the deployed "
      "{24 000}-image recipe", "cnn_centre_field:n_train", "cnn_centre_field_n24k:n_train"),
    C("extra-field-nets-time", "recipe | ~{16} / ~{40} min per run",
      "cnn_centre_field:wall_time_s /60", "cnn_centre_field_n24k:wall_time_s /60",
      kind="estimate"),
    # predict.py and verify.sh
    C("predict-size", "PNG/JPEG files ({128}×{128} RGB", "K:img px", "K:img px"),
    C("predict-npy", "arrays of shape (N, {128}, {128}, 3) uint8", "K:img px", "K:img px"),
    C("predict-yaw", "`yaw_deg` (in [0, {90}))", "K:yaw period deg"),
    C("predict-check", "its header says {128}×{128} PNG/JPEG", "K:img px", "K:img px"),
    C("predict-check-npy", "header says (N, {128}, {128}, 3) uint8)", "K:img px", "K:img px"),
    C("verify-png", "on the hard val split written out as {2 000} PNG files", f"{SEED}:n"),
    C("verify-tier2", "`out/v3_residuals.json` with all {400} poses",
      "out/v3_residuals.json:supersampling.n"),
    C("verify-tols", "identical; {0.02} mm / {0.02}° on medians and bias, {0.05} on p95, each "
      "capped at {5} % of the figure; k within {1e-3}", "K:tol median mm", "K:tol median yaw deg",
      "K:tol p95 mm", "K:tol rel %", "K:tol k"),
    C("verify-tol-onnx", "output difference ≤ {1e-4}", "K:tol torch onnx"),
    C("verify-tol-summary", "a summary re-made from its per-image values to {1e-9} relative",
      "K:tol summary rel"),
    C("env-versions", "Python {3.11.7}; MuJoCo {3.12.0} with", "V:python", "V:mujoco"),
    C("env-torch", "torch {2.13.0}+cpu (the seed's runs", "V:torch"),
    C("env-ort", "ONNX Runtime {1.32.0}; OpenCV {5.1}.", "V:onnxruntime", "V:cv2"),
    # Corrections
    C("corr1-axis", "continuous coordinate j + {0.5}, so in OpenCV's pixel-index coordinates the "
      "optical axis is at (W − 1)/2 = {63.5}, not W/2 = {64}. Using {64} shifts",
      "K:pixel centre offset", "K:principal point px", "K:img half px", "K:img half px"),
    C("corr1-shift", "in u and in v: {0.71} px ≈ {1.92} mm", "K:half-pixel shift px",
      "K:half-pixel shift mm"),
    C("corr1-both", "with {64}, v2 gives **{1.91} mm** median on both hard and easy",
      "K:img half px",
      HP.format("hard", "seed-style W/2 = 64") + " & " + HP.format("easy", "seed-style W/2 = 64")),
    C("corr1-fixed", "and with {63.5} it gives **{0.67} / {0.69} mm**", "K:principal point px",
      HP.format("hard", "correct (W-1)/2 = 63.5"), HP.format("easy", "correct (W-1)/2 = 63.5")),
    C("corr1-test", "mask centroid at {63.5} ±", "K:principal point px"),
    C("corr1-gap", "v1→network gap ({96.5} %)", "=v2 gap closed % hard"),
    C("corr3-samples", "anti-aliased ({4} samples each)", "K:render samples"),
    C("corr2", "the top face, {0.03} m nearer the camera than the cube centre, is magnified by "
      "{0.42}/{0.39}", "K:cube half m", "K:cube centre depth m", "K:top face depth m"),
    C("corr3", "v3 reaches {0.029} mm median on hard val, and {0.004} mm on {64}-sample renders",
      f"{V3}:median_xy_mm", "out/v3_residuals.json:supersampling.supersampled.median_xy_mm",
      "out/v3_residuals.json:supersampling.samples_per_px_supersampled"),
    C("corr7-snap", "On hard val {160} of {2 000} v1 yaws were exactly 0° (true yaws up to {4.6}° "
      "off an axis", YS.format("n_exactly_0deg"), YS.format("n"),
      YS.format("max_axis_distance_of_snapped_deg")),
    C("corr7-diag", "and near {45}° the diagonal one", "K:half yaw period deg"),
    C("corr7-worst", "{80} of the {100} worst yaw errors", YS.format("snapped_among_worst"),
      YS.format("worst_n")),
    C("corr7-p95", "p95 fell from {1.63}° to {0.97}°", YS.format("old_p95_yaw_deg"),
      YS.format("old_p95_yaw_deg_without_snapped")),
    C("corr7-sigma", "σ = {2.5} px", "K:angle sigma px"),
    C("corr7-before-after", "sat and v2 hard {0.20}° / {1.63}° → {0.070}° / {0.26}°, easy {0.21}° "
      "/ {1.77}° → {0.066}° / {0.27}°; red hard {0.23}° / {2.13}° → {0.070}° / {0.23}°, easy "
      "{0.22}° / {1.48}° → {0.066}° / {0.27}°",
      G.format(SAT, "median_yaw_deg"), G.format(SAT, "p95_yaw_deg"),
      G8.format(SAT, "median_yaw_deg"), G8.format(SAT, "p95_yaw_deg"),
      G.format("cv_sat_easy", "median_yaw_deg"), G.format("cv_sat_easy", "p95_yaw_deg"),
      G8.format("cv_sat_easy", "median_yaw_deg"), G8.format("cv_sat_easy", "p95_yaw_deg"),
      G.format(RED, "median_yaw_deg"), G.format(RED, "p95_yaw_deg"),
      G8.format(RED, "median_yaw_deg"), G8.format(RED, "p95_yaw_deg"),
      G.format("cv_red_easy", "median_yaw_deg"), G.format("cv_red_easy", "p95_yaw_deg"),
      G8.format("cv_red_easy", "median_yaw_deg"), G8.format("cv_red_easy", "p95_yaw_deg")),
    C("corr7-snapped", "on the {160} formerly snapped images the median error fell from {1.63}° "
      "to {0.12}°", YS.format("n_exactly_0deg"), YS.format("snapped_median_yaw_deg_old"),
      YS.format("snapped_median_yaw_deg_new")),
    C("corr7-weaker", "the weaker ({0.21}° / {0.66}° against v2's {0.070}° / {0.26}°)",
      f"{SEED}:median_yaw_deg", f"{SEED}:p95_yaw_deg", f"{V2}:median_yaw_deg",
      f"{V2}:p95_yaw_deg"),
    C("corr7-nfit", "fitted on the first {12 000} train images", "K:k fit images"),
    C("corr7-test", "which the old reading returned as exactly 0° or {45}°",
      "K:half yaw period deg"),
    C("corr7-latency", "the re-made v1/v2 latencies ({0.13}–{0.29} ms, was {0.07}–{0.15} ms)",
      "=v1v2 latency min c7fd0f5", "=v1v2 latency max c7fd0f5",
      "=v1v2 latency min before", "=v1v2 latency max before"),
    C("corr8-noise", "reads {+0.42} mm the old way (the Rice mean, on paper) and 0 ± {0.014} mm "
      "the new", "K:noise rice offset mm", "K:noise mean se mm"),
    C("corr8-noise-setup", "{2} mm isotropic noise on truths {5} mm from the axis",
      "K:noise sigma mm", "K:noise radius mm"),
    C("corr8-bias", "red easy {+3.081} → {+3.080}, hard {+3.241} → {+3.210}; sat easy {+3.251} → "
      "{+3.250}, hard {+3.116} → {+3.114}; v2 easy {+0.173} → {+0.172}, hard {+0.184} → "
      "{+0.182}; v3 easy {+0.001} → {+0.001}, hard {−0.0003} → {−0.0003}; flatten hard {+0.049} "
      "→ {+0.045}; soft-argmax easy {−0.004} → {−0.006}, hard {+0.010} → {+0.007}",
      *[s for run in ("cv_red_easy", RED, "cv_sat_easy", SAT, "cv_v2_easy", V2, "cv_v3_easy", V3,
                      "cnn_flat_hard", "cnn_softargmax_easy", SEED)
        for s in (G.format(run, "radial_bias_mm"), G8.format(run, "radial_bias_mm"))]),
    C("corr9", "moved hard val from {0.029} / {0.12} mm (median / p95) to {0.029} / {0.126} mm and "
      "easy from {0.028} / {0.12} to {0.028} / {0.129} mm — within the issue's 10 % — and its "
      "median time per image from {1.6} ms to {7.5} ms",
      G.format(V3, "median_xy_mm"), G.format(V3, "p95_xy_mm"), G9.format(V3, "median_xy_mm"),
      G9.format(V3, "p95_xy_mm"), G.format("cv_v3_easy", "median_xy_mm"),
      G.format("cv_v3_easy", "p95_xy_mm"), G9.format("cv_v3_easy", "median_xy_mm"),
      G9.format("cv_v3_easy", "p95_xy_mm"), G.format(V3, "latency_ms"),
      G9.format(V3, "latency_ms")),
    C("corr10", "re-rendered with {48 000} images for the data rows, so they trained on {48 000} "
      "images instead of the row's {12 000} images", "cnn_softargmax_hard_n48k:n_train",
      "cnn_softargmax_hard_n48k:n_train", "cnn_softargmax_hard_bf16:n_train"),
    C("corr10-default", "the regime's default size ({12 000})", "K:default n train"),
    C("corr11", "figure went from {0.15} to {0.14} mm",
      "git:1e32f78:out/robustness.json:rows.v3 (robust silhouette fit).cells.jpeg50.median_xy_mm",
      "git:7b9e810:out/robustness.json:rows.v3 (robust silhouette fit).cells.jpeg50.median_xy_mm"),
    # docs/v3.md
    C("v3md-samples", "The renderer approximates this with {4} samples", "K:render samples"),
    C("v3md-cdf", "on a 1/{256} grid, within {3.3e-13} of it", "K:v3 cdf grid per unit",
      "K:v3 cdf max error"),
    C("v3md-shadow", "share one offset up to a magnification of {4.5}–{7.1} % (over the light "
      "heights hard draws)", "K:shadow magnification min %", "K:shadow magnification max %"),
    C("v3md-period", "exactly periodic in yaw with a period of {90}°", "K:yaw period deg"),
    C("v3md-cauchy", "c = {2.385} gives {95} % efficiency under Gaussian noise", "K:v3 cauchy c",
      "K:v3 cauchy efficiency %"),
    C("v3md-edge-samples", "because the renderer's {4} samples quantise coverage",
      "K:render samples"),
    C("v3md-edge-err", "put easy val p95 at {0.138} mm, {13} % above the {0.122} mm the commit "
      "compared it with; at 1/2 it is {0.129} mm", "git:1e32f78:runs/cv_v3_easy/metrics.json:p95_xy_mm",
      "=edge_err quarter excess %", "git:5b06969:runs/cv_v3_easy/metrics.json:p95_xy_mm",
      "git:1867a0c:runs/cv_v3_easy/metrics.json:p95_xy_mm"),
    C("v3md-seed7", "hold-out misses from 2 to {1} of {2 000}", "=seed7 hybrid misses",
      "git:7b9e810:out/holdout.json:results.field.hybrid (seed-0 24 k field net + v3).n"),
    C("v3md-seed11", "It has been replaced: seed {11} was drawn after this change",
      "out/holdout.json:seed"),
    C("v3md-limit", "rendered at {4}× and box-filtered down ({64} samples per pixel instead of "
      "{4}) fit about {8}× better: {0.004} mm and {0.006}° median",
      "out/v3_residuals.json:supersampling.factor",
      "out/v3_residuals.json:supersampling.samples_per_px_supersampled",
      "out/v3_residuals.json:supersampling.samples_per_px_native",
      "out/v3_residuals.json:supersampling.ratio_median_xy",
      "out/v3_residuals.json:supersampling.supersampled.median_xy_mm",
      "out/v3_residuals.json:supersampling.supersampled.median_yaw_deg"),
    C("v3md-quarters", "With {4} samples an edge's coverage comes in quarters", "K:render samples"),
    C("v3md-slopes", "yaw near {0}, {18.4}, {26.6}, {33.7} or {45}° mod {90}",
      "out/v3_residuals.json:slope_angles.angles_deg.0",
      "out/v3_residuals.json:slope_angles.angles_deg.1",
      "out/v3_residuals.json:slope_angles.angles_deg.2",
      "out/v3_residuals.json:slope_angles.angles_deg.3",
      "out/v3_residuals.json:slope_angles.angles_deg.4", "K:yaw period deg"),
    # issue 16 (FINDINGS.md, "A second renderer"): the camera-augmented recipe and the status
    # of the targets
    C("aug-gamma", "or a gamma of {1.6}–{2.6}", "out/augment.json:ops.gamma.0",
      "out/augment.json:ops.gamma.1"),
    C("aug-hard", "Over {3} seeds each (`python augment.py --score`, `out/augment.json`) it "
      "reaches **{0.464} ± {0.026} mm median on hard val against {0.290} ± {0.013} mm** for the "
      "deployed recipe, {60} % worse",
      AG.format("augmented", "hard", "median_xy_mm", "n_seeds") + " & "
      + AG.format("deployed", "hard", "median_xy_mm", "n_seeds"),
      AG.format("augmented", "hard", "median_xy_mm", "mean"),
      AG.format("augmented", "hard", "median_xy_mm", "sd"),
      AG.format("deployed", "hard", "median_xy_mm", "mean"),
      AG.format("deployed", "hard", "median_xy_mm", "sd"),
      "=augmented/deployed hard median excess %"),
    C("aug-pbr", "tail: {96.9} % within 5 mm against {96.2} % and p95 {3.40} against {3.46} mm, "
      "at a median of {0.95} against {0.40} mm",
      AG.format("augmented", "pbr", "within_5mm", "mean") + " *100",
      AG.format("deployed", "pbr", "within_5mm", "mean") + " *100",
      AG.format("augmented", "pbr", "p95_xy_mm", "mean"),
      AG.format("deployed", "pbr", "p95_xy_mm", "mean"),
      AG.format("augmented", "pbr", "median_xy_mm", "mean"),
      AG.format("deployed", "pbr", "median_xy_mm", "mean")),
    C("aug-srgb", "the tone curve alone, {0.447} against {0.543} mm",
      AG.format("augmented", "hard_srgb", "median_xy_mm", "mean"),
      AG.format("deployed", "hard_srgb", "median_xy_mm", "mean")),
    C("aug-field", "({45.9} against {50.9} % within 5 mm)",
      AG.format("augmented", "field", "within_5mm", "mean") + " *100",
      AG.format("deployed", "field", "within_5mm", "mean") + " *100"),
    C("i16-v3-pbr", "v3 on pbr val is at {0.129} / {0.379} mm median / p95 with {99.65} % within "
      "5 mm", "cv_v3_pbr:median_xy_mm", "cv_v3_pbr:p95_xy_mm", "cv_v3_pbr:within_5mm *100"),
    C("i16-v3-hard", "hard is unchanged, {0.029} / {0.126} mm", f"{V3}:median_xy_mm",
      f"{V3}:p95_xy_mm"),
    C("i16-net-pbr", "seed 0, decoded) is at {0.404} / {3.506} mm, {96.0} % within 5 mm and a "
      "radial bias of {−0.036} mm on pbr", RR.format("pbr", "median_xy_mm"),
      RR.format("pbr", "p95_xy_mm"), RR.format("pbr", "within_5mm") + " *100",
      RR.format("pbr", "radial_bias_mm")),
    C("i16-net-hard", "only its hard median is met ({0.275} mm)",
      "cnn_softargmax_hard_deploy:median_xy_mm & " + RR.format("hard", "median_xy_mm")),
    C("i16-decode", "decoding takes the deployed recipe on pbr val from **{0.758} to {0.398} mm "
      "median**, p95 {6.58} to {3.46} mm and {93.4} to {96.2} % within 5 mm",
      AG.format("deployed", "pbr_undecoded", "median_xy_mm", "mean"),
      AG.format("deployed", "pbr", "median_xy_mm", "mean"),
      AG.format("deployed", "pbr_undecoded", "p95_xy_mm", "mean"),
      AG.format("deployed", "pbr", "p95_xy_mm", "mean"),
      AG.format("deployed", "pbr_undecoded", "within_5mm", "mean") + " *100",
      AG.format("deployed", "pbr", "within_5mm", "mean") + " *100"),
    C("i16-ref", "pbr's own {12 000} train images (recipe `pbr_ref`, {3} seeds, its input decoded "
      "like every network's) reaches **{0.50} ± {0.05} mm median, {1.28} ± {0.15} mm p95 and "
      "{100.0} % within 5 mm on pbr val**", "K:pbr n train",
      AG.format("pbr-trained", "pbr", "median_xy_mm", "n_seeds"),
      AG.format("pbr-trained", "pbr", "median_xy_mm", "mean"),
      AG.format("pbr-trained", "pbr", "median_xy_mm", "sd"),
      AG.format("pbr-trained", "pbr", "p95_xy_mm", "mean"),
      AG.format("pbr-trained", "pbr", "p95_xy_mm", "sd"),
      AG.format("pbr-trained", "pbr", "within_5mm", "mean") + " *100"),
    C("i16-ref-vs", "has the lower median ({0.398} mm;",
      AG.format("deployed", "pbr", "median_xy_mm", "mean")),
    C("i16-pbr-n", "The pbr train split was rendered at {12 000} images", "K:pbr n train"),
    C("i16-pbr-render", "images ({58} min on both cores, {3.42} img/s",
      "=pbr train render min measured",
      "out/pbr_val_sha256.json:full_set.render_img_per_s.train", kind="timing"),
    C("pbr-intro-ref", "the deployed recipe on pbr's {12 000} train images), a bound",
      "K:pbr n train"),
    # CORRECTIONS.md 16: the pbr render estimate against the render
    C("corr16-n", "that {12 000} pbr train images would take", "K:pbr n train"),
    C("corr16-est", "would take about {33} min here", "=pbr train render min at the quick rate",
      kind="estimate"),
    C("corr16-took", "Rendered, they took {58} min on both cores ({3.42} img/s",
      "=pbr train render min measured",
      "out/pbr_val_sha256.json:full_set.render_img_per_s.train", kind="timing"),
    # issue 18: v3's speed (FINDINGS.md, "v3's time, phase by phase")
    C("bench-seed", "on an independent render (seed {18})", "K:bench seed"),
    C("shadow-trials", "the shadow search's {16} trial offsets", "K:v3 shadow trials"),
    # timings: out/bench_v3.json is a measurement tier 2 does not re-make
    # (check_claims.NOT_RECHECKED); kind="timing" lets `--write` follow a new measurement
    C("i18-targets", "the deployed ONNX net is still {4.9}x faster than v3 on hard",
      "out/bench_v3.json:ratios.onnx_over_v3_new_unscored_hard", kind="timing"),
    C("i18-targets-field", "the field ONNX net {8.9}x faster than the hybrid on field",
      "out/bench_v3.json:ratios.onnx_field_over_hybrid_new_unscored_field", kind="timing"),
    C("i18-speedup", "v3 itself became {2.7}x faster",
      "out/bench_v3.json:ratios.v3_new_unscored_over_old_hard", kind="timing"),
    # issue 17: the detection table's headline figures (FINDINGS.md, "No cube")
    C("det-v3", "v3 detects a cube in **{0.05} %** of the nocube val scenes",
      "out/detection.json:rows.v3 (silhouette fit).val.false_positive_rate *100"),
    C("det-v3-recall", "keeps **{100.00} %** of field val within 5 mm",
      "out/detection.json:rows.v3 (silhouette fit).val.recall *100"),
    C("det-hybrid", "the hybrid detects one in **{0.05} %** and keeps **{100.00} %**",
      "out/detection.json:rows.hybrid: field CNN finds, v3 refines.val.false_positive_rate *100",
      "out/detection.json:rows.hybrid: field CNN finds, v3 refines.val.recall *100"),
    C("det-field-net", "detects one in **{0.10} %** (target at most 5 %) at **{98.80} %** "
      "recall, its own within-5-mm share without the score being **{99.00} %**",
      "out/detection.json:rows.CNN centre head (24 k), field-trained.val.false_positive_rate *100",
      "out/detection.json:rows.CNN centre head (24 k), field-trained.val.recall *100",
      "out/detection.json:rows.CNN centre head (24 k), field-trained.val.within_5mm_any_score *100"),
    # issue 17 (fix17b): the detection targets on the seed-17 hold-out (FINDINGS.md, "No cube")
    C("det-holdout-seed", "set and its nocube twin, seed {17}", "out/detection_holdout.json:seed =="),
    C("det-holdout-v3", "within 5 mm **{998} of {1 000}** field images",
      "out/detection_holdout.json:rows.v3 (silhouette fit).recalled ==",
      "out/detection_holdout.json:n =="),
    C("det-holdout-hybrid", "the hybrid **{999} of {1 000}**",
      "out/detection_holdout.json:rows.hybrid: field CNN finds, v3 refines.recalled ==",
      "out/detection_holdout.json:n =="),
    # issue 16: the `estimate` response (docs/v3.md "An unknown camera"; gamma_check.py)
    C("gamma-pbr", "pbr train ({200} images, sRGB): estimated gamma median {2.16}, 5–95 % "
      "{1.55}–{2.41}; v3 {0.128} / {0.414} mm median / p95, against {0.124} / {0.396} mm "
      "told the sRGB curve and {0.268} / {0.682} mm fitted as linear",
      "out/gamma_estimate.json:n.pbr_train ==", "out/gamma_estimate.json:gamma.pbr_train.estimate_sd_0.5.median",
      "out/gamma_estimate.json:gamma.pbr_train.estimate_sd_0.5.q05", "out/gamma_estimate.json:gamma.pbr_train.estimate_sd_0.5.q95",
      "out/gamma_estimate.json:metrics.pbr_train.estimate_sd_0.5.median_xy_mm",
      "out/gamma_estimate.json:metrics.pbr_train.estimate_sd_0.5.p95_xy_mm",
      "out/gamma_estimate.json:metrics.pbr_train.srgb.median_xy_mm", "out/gamma_estimate.json:metrics.pbr_train.srgb.p95_xy_mm",
      "out/gamma_estimate.json:metrics.pbr_train.linear.median_xy_mm", "out/gamma_estimate.json:metrics.pbr_train.linear.p95_xy_mm"),
    C("gamma-hard", "hard train (the first {500} images, linear): gamma median {1.03}; v3 "
      "{0.0299} / {0.118} mm, against {0.0287} / {0.115} mm told it is linear, and "
      "{0.094} / {0.296} mm decoded as sRGB",
      "out/gamma_estimate.json:n.hard_train ==", "out/gamma_estimate.json:gamma.hard_train.estimate_sd_0.5.median",
      "out/gamma_estimate.json:metrics.hard_train.estimate_sd_0.5.median_xy_mm",
      "out/gamma_estimate.json:metrics.hard_train.estimate_sd_0.5.p95_xy_mm",
      "out/gamma_estimate.json:metrics.hard_train.linear.median_xy_mm", "out/gamma_estimate.json:metrics.hard_train.linear.p95_xy_mm",
      "out/gamma_estimate.json:metrics.hard_train.srgb.median_xy_mm", "out/gamma_estimate.json:metrics.hard_train.srgb.p95_xy_mm"),
    C("gamma-noprior", "pbr train's gammas spread to {1.08}–{2.60} (5–95 %) and v3 is at "
      "{0.137} / {0.483} mm", "out/gamma_estimate.json:gamma.pbr_train.estimate_sd_none.q05",
      "out/gamma_estimate.json:gamma.pbr_train.estimate_sd_none.q95",
      "out/gamma_estimate.json:metrics.pbr_train.estimate_sd_none.median_xy_mm",
      "out/gamma_estimate.json:metrics.pbr_train.estimate_sd_none.p95_xy_mm"),
    C("gamma-bound-pbr", "A bound of {1.8} px (of the candidate bounds {0.6}, {1.2} and {1.8} px, "
      "each a point of SIGMA_GRID, the one with the least summed relative median and p95; the "
      "sweep is in the same file) took pbr train from {0.124} / {0.396} mm to {0.122} / "
      "{0.324} mm", "K:pbr blur bound px", "out/pbr_breakdown.json:blur_bound.candidates.0",
      "out/pbr_breakdown.json:blur_bound.candidates.1", "out/pbr_breakdown.json:blur_bound.candidates.2",
      "out/pbr_breakdown.json:blur_bound.metrics.None.median_xy_mm", "out/pbr_breakdown.json:blur_bound.metrics.None.p95_xy_mm",
      "out/pbr_breakdown.json:blur_bound.metrics.1.8.median_xy_mm", "out/pbr_breakdown.json:blur_bound.metrics.1.8.p95_xy_mm"),
    C("pbr-breakdown-bevel", "Spearman {0.36} against the error, the next being exposure at "
      "{0.11}; median {0.105} mm on the sharpest third against {0.183} mm on the most rounded, "
      "the radial bias turning from {+0.086} to {−0.103} mm", "out/pbr_breakdown.json:spearman_xy.bevel_m",
      "out/pbr_breakdown.json:spearman_xy.exposure", "out/pbr_breakdown.json:slices.bevel (mm).0-0.5.median_xy_mm",
      "out/pbr_breakdown.json:slices.bevel (mm).1-1.5.median_xy_mm", "out/pbr_breakdown.json:slices.bevel (mm).0-0.5.radial_bias_mm",
      "out/pbr_breakdown.json:slices.bevel (mm).1-1.5.radial_bias_mm"),
]

# (snippet as it reads in the docs, why its numbers are not measured here). Each snippet must
# occur verbatim (up to whitespace); the numbers inside it are not checked.
UNTRACKED = [
    ("to 1e-4, from the 1.7e-5 measured with", "the old bound, and what was measured by hand "
     "under the simulated AVX2 target when it was set (tolerances.py's comment), quoted"),
    ("(train 21) re-rendered with a few pixels changed and its gamma moved by 9.8e-4 while its\n"
     "    pose moved under 1e-6 m", "measured by hand on a real AMD EPYC (tolerances.py's comment)"),
    ("moves the median image by 2.1e-2", "measured by hand from out/gamma_estimate.npz's sd 0.5 "
     "and sd 1.0 rows (tolerances.py's comment)"),
    ("`./reproduce.sh --no-train` took 693 s", "the issue's fresh-clone measurement, quoted"),
    ("rewrote 30 tracked files", "the issue's count, quoted"),
    ("about 45 minutes per seed", "the wrong estimate being corrected, quoted"),
    ("the v3 step about 5 s", "the wrong estimate being corrected, quoted"),
    ("about 4 500 values pooled", "the issue's count of the old check's pool, quoted"),
    ("7 of 11 headline", "the issue's doctoring experiment, quoted"),
    ("the seed published 1.91 mm (hard) and 1.94 mm (easy)", "the seed project's published figures"),
    ("not the 53 % the seed", "the seed project's published figure"),
    ("not 53 %", "the seed project's published figure"),
    ("the seed project's 2.6×", "the seed project's published figure"),
    ("torch==2.14.0+cpu", "the seed's pin, quoted as the thing that does not hold"),
    ("(the review counted 81)", "the review's own count, quoted beside ours"),
    ("the \"+0.27 mm unexplained bias\" in the v3 issue", "the v3 issue's figure, quoted"),
    ('"aggregate quantisation floor near 0.12 mm"', "the seed's claim, quoted"),
    ("over the 30-minute budget", "the issue's training budget: a target, not a measurement"),
    ("do not fit the 30-minute budget", "the issue's training budget: a target"),
    ("against a target of at most 1.5 times", "the issue's latency target"),
    ("for issue 10's precision targets", "an issue number"),
    ("The seed's calibrated baseline (1.91 mm)", "the seed project's published figure"),
    ("the seed's remaining 1.9 mm", "the seed project's published figure (1.91 mm, hard)"),
    ("renders five cubes 0.7–3° off an axis", "a test's parameters (test_common.py)"),
    ("mask centroid at 63.5 ± 0.02 px", "a test's tolerance (test_common.py)"),
    ("89° and 1° are neighbours", "an example of the fold"),
    ("within the issue's 10 %", "the issue's tolerance, quoted"),
    # docs/v3.md
    ("from 0.255 / 0.770 mm (median / p95, raw sRGB fitted as linear) to 0.184 / 0.526 mm",
     "measured once on pbr train by hand when the response was added; train images are "
     "scored by no tracked run"),
    ("the lowest median (0.124 / 0.396 mm against 0.184 / 0.526 mm with a sharp edge)",
     "measured once on pbr train by hand when the edge radius was chosen, not tracked"),
    ("give 0.101 / 0.355 mm", "measured once on pbr train by hand (the true-radius oracle), "
     "not tracked"),
    ("(0.163 / 0.449 mm)", "measured once on pbr train by hand (a trial not adopted), "
     "not tracked"),
    ("it was 0.272 / 0.971 mm", "a temporary pbr val run (`--response linear --edge-mm 0`), "
     "not kept"),
    ("(<= 0.08 / 0.30 mm, >= 99.9 %)", "the issue's targets, quoted"),
    ("(0.170 / 0.508 mm against 0.124 / 0.396 mm", "measured once on pbr train by hand "
     "(a trial not adopted), not tracked"),
    ('"Accurate subpixel edge location based on partial area effect", Image Vision Comput. 31, '
     '2013', "a literature reference"),
    ("ISO 12233's", "a standard's number"),
    ('"The structure of images", Biol. Cybern. 50, 1984', "a literature reference"),
    ("SIAM J. Numer. Anal. 10, 1973", "a literature reference"),
    ("(BIT 15, 1975)", "a literature reference"),
    ("Commun. Stat. 6, 1977", "a literature reference"),
    ("its σ comes out at about 0.1 px", "observed on sharp renders (baseline_v3.py's fit "
     "docstring); no tracked file holds it"),
    ("On easy train, 1/4 had given p95 0.194 mm against 0.158 mm at 1/2",
     "measured by hand on easy train when EDGE_ERR was chosen (baseline_v3.py's comment); "
     "train images are scored by no tracked run"),
    ("each alone lets 5–25 % through", "measured by hand on hard train images when the shadow "
     "criteria were set (baseline_v3.py's docstring); no tracked file holds it"),
    ("made field train p95 worse, 0.74 → 0.84 mm", "measured by hand on field train when the "
     "pre-test was set; no tracked file holds it"),
    ("misses about 0.3 or more of the outline there", "read from val-free mini renders when "
     "the threshold was set (baseline_v3.py's comment); no tracked file holds it"),
    ("A disc of about 0.8 times the cube's silhouette area overlaps a fitted square well, IoU "
     "about 0.8", "a test's setup and its measured IoU (tests/test_baseline_v3.py)"),
    ("(to about 1.25 px in the test case)", "a test's measured figure "
     "(tests/test_baseline_v3.py)"),
    # issue 16 (FINDINGS.md, "A second renderer")
    ("Camera augmentation (issue 16, part 4)", "an issue number"),
    ("Issue 16's targets, as they stand", "an issue number"),
    ("(hard val within 10 % of the deployed net's)", "the issue's rule, quoted"),
    ("against targets of at most 0.08 / 0.30 mm and at least 99.9 %", "the issue's targets"),
    ("against at most 0.40 / 1.20 mm, at least 99.5 % and a bias within 0.10 mm",
     "the issue's targets"),
    # issue 18
    ("what issue 18's speed-ups bought", "an issue number"),
    ("v3's time, phase by phase (issue 18)", "an issue number"),
    ("what issue 18's changes bought", "an issue number"),
    ("Issue 18's targets: both missed", "an issue number"),
    ("(target at most 4x)", "the issue's target, quoted"),
    ("(target at\nmost 5x)", "the issue's target, quoted"),
    ("the way issue 18 states its targets", "an issue number"),
    # issue 17
    ("before scores the issue measured 80.2 %", "the issue's measurement, quoted"),
    ("(target at least 99.8 %)", "the issue's target, quoted"),
    ("(target at most 1 %;", "the issue's target, quoted"),
    ("(target at most 5 %)", "the issue's target, quoted"),
    ("(target at least 99.9 %)", "the issue's target, quoted"),
    # issue 16: the `estimate` response
    ("5–95 %", "the names of two quantiles"),
    ("widened the\n    blur to about 1.7 px, against the renderer's filter of about 0.5 px",
     "read by hand from pbr_breakdown.py's worst hits before the bound (not tracked); the "
     "filter is Mitsuba's gaussian reconstruction filter (regimes.PbrEffects.rfilter)"),
]


# --- main ------------------------------------------------------------------------------------
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="list every problem (the default)")
    ap.add_argument("--write", action="store_true",
                    help="rewrite timing and estimate numbers from the current JSON")
    ap.add_argument("--docs", type=Path, default=ROOT, help="folder of the docs (default: repo)")
    ap.add_argument("--runs", type=Path, default=RUNS_DIR, help="runs root (default runs/)")
    ap.add_argument("--out", type=Path, default=OUT_DIR, help="output dir (default out/)")
    args = ap.parse_args(argv)
    if args.write:
        for name, old, new in write(args.docs, args.runs, args.out):
            print(f"{name}: {old} -> {new}")
    problems = check(args.docs, args.runs, args.out)
    for p in problems:
        print(p)
    print(f"claims: {len(CLAIMS)} claims, {len(UNTRACKED)} untracked snippets, "
          f"{len(problems)} problems")
    sys.exit(1 if problems else 0)


if __name__ == "__main__":
    run_main(main)
