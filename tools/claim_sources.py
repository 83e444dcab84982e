"""The sources the claims table names: formulas over the tracked JSON and code definitions.

tools/claims.py reads its table (tools/claims.toml) and checks each prose number against the
source it names; the sources that are code live here:

  * DERIVED   name -> (formula over the tracked files T, is it a timing): ratios,
              percentages, differences, counts, MACs counted from model.py; a table source
              `=name`;
  * CONSTANTS name -> a definition computed from code (scene and projection constants from
              common.py, the tolerances, the methods' settings); a table source `K:name`;
  * SUPERSEDED the (commit, path) pairs whose earlier contents `git:` sources may read;
  * walk, git_json, version: a key path into a JSON object, a tracked file as a commit held
              it, a package's version as pinned.

T is a tools.claims.Tracked (a runs dir and an out dir, each file read once). A formula
raises KeyError (LookupError) when a file lacks what it needs; the check turns that into
one line naming the claim.

Reads  runs/*/metrics.json, runs/*/onnx_report.json, runs/*/final.pt (the MAC count), out/*.json,
       requirements.txt, scene.xml, plot_results.py and analyses/bench_v3.py (integer constants read
       from their source), the SUPERSEDED files through `git show`; imports common, regimes,
       methods, model, v1, baseline_v3, tolerances, mujoco.
"""
import json
import math
import re
import subprocess
from functools import lru_cache
from pathlib import Path

import numpy as np

from common import ROOT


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
def git_json(commit, path):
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


def version(T, pkg):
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
    return [git_json(commit, f"runs/{r}/metrics.json")["latency_ms"] for r in runs]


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
    # the augmented recipe's hard-val excess over the deployed one, and what a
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
        (lambda T: round(walk(git_json("7b9e810", "out/holdout.json"),
                              "results.field.hybrid (seed-0 24 k field net + v3).n")
                         * (1 - walk(git_json("7b9e810", "out/holdout.json"),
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
    # own measurements: analyses/robustness.py's per-row seconds, analyses/holdout.py's runtime_s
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
        (lambda T: 100.0 * (git_json("1e32f78", "runs/cv_v3_easy/metrics.json")["p95_xy_mm"]
                            / git_json("5b06969", "runs/cv_v3_easy/metrics.json")["p95_xy_mm"]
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
    """A constant or function of the package v3, from whichever of its modules holds it."""
    import importlib
    for part in ("gauss_newton", "profile", "search", "geometry", "fit", "band", "shadow",
                 "detect", "score", "refine", "response"):
        mod = importlib.import_module(f"v3.{part}")
        if hasattr(mod, name):
            return getattr(mod, name)
    raise KeyError(f"v3 has no {name}")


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
    "angle sigma px": lambda: __import__("v1.detect", fromlist=["x"]).ANGLE_SIGMA_PX,
    "k fit images": lambda: __import__("v1.radial", fromlist=["x"]).K_FIT_IMAGES,
    "tol median mm": lambda: __import__("infra.tolerances", fromlist=["x"]).TOL_ABS["median_xy_mm"],
    "tol p95 mm": lambda: __import__("infra.tolerances", fromlist=["x"]).TOL_ABS["p95_xy_mm"],
    "tol rel %": lambda: __import__("infra.tolerances", fromlist=["x"]).TOL_REL * 100,
    "tol k": lambda: __import__("infra.tolerances", fromlist=["x"]).TOL_K,
    "tol summary rel": lambda: __import__("infra.tolerances", fromlist=["x"]).TOL_SUMMARY_REL,
    "tol torch onnx": lambda: __import__("infra.tolerances", fromlist=["x"]).TOL_TORCH_ONNX,
    "tol pbr gamma": lambda: __import__("infra.tolerances", fromlist=["x"]).TOL_PBR_GAMMA,
    "pbr train subset n": lambda: __import__("tools.analysis_checks", fromlist=["x"]).PBR_K,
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
    "tol median yaw deg": lambda: __import__("infra.tolerances", fromlist=["x"]).TOL_ABS["median_yaw_deg"],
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
    "wild min delta e": lambda: __import__("regimes").WILD_MIN_DELTA_E,
    "worst n": lambda: _code_constant("plot_results.py", "N_WORST"),
    # docs/v3.md: baseline_v3.py's settings and what they imply
    "v3 cauchy c": lambda: _v3("ROBUST_C"),
    "v3 cauchy efficiency %": lambda: 100 * _cauchy_efficiency(_v3("ROBUST_C")),
    "v3 cdf grid per unit": lambda: 1 / _v3("_PHI_STEP"),
    "v3 cdf max error": _norm_cdf_error,
    "shadow magnification min %": lambda: _shadow_magnification_pct(_hard("light height m", 1)),
    "shadow magnification max %": lambda: _shadow_magnification_pct(_hard("light height m", 0)),
    # the bench set's seed and the shadow search's trial count
    "bench seed": lambda: _code_constant("analyses/bench_v3.py", "SEED"),
    "v3 shadow trials": lambda: 8 * len(_v3("SHADOW_LENGTHS")),
}
