"""v3 under another camera (`--camera FILE`) and its sensitivity to calibration error.

600 field-regime draws (shadows, textured tables, distractors, camera effects; seed 3852, a
seed stream no other set uses) rendered by MuJoCo from the camera in cameras/low_wide.json
(lower and wider than the scene's; the image and the cube unchanged) are fitted by v3 given:
that file; no file (the scene's camera, what v3 assumed before --camera existed); and that
file with its height or its vertical FOV off by +-1 % (a calibration error). The hybrid (the
field network's answer carried through the training camera to pixels and back through the
file's, then v3's refinement) and the field network itself (which knows no camera and
refuses a file) are scored on the same images. Nothing is tuned here: every setting is v3's
own, chosen on the scene camera's train splits before this set existed.

Reads  data/camera3852/field/val_*.npy, meta.json; cameras/low_wide.json; runs/ (the hybrid's
       and the field network's model.onnx)
Writes out/camera.json  every row's pose_metrics, per-image latency (1 thread), the cameras,
       seeds, versions, CPU, threads and load; out/camera.npz every row's per-image answer
       (and the scored rows' scores), from which the figures are made (summarise(); tier 2
       re-makes them from it and re-fits a subset: analysis_checks.camera_check); with
       --readme the block of docs/predict.md (DOC) between
       <!-- camera:begin --> and <!-- camera:end --> (tests/test_camera.py checks it)

    python gen_dataset.py --regime field --seed 3852 --n 1 --n-val 600 --data data/camera3852 --camera cameras/low_wide.json --workers 2
    python analyses/camera_check.py --readme        # 6 v3 passes, the hybrid, the network, v3 and
                                           # the hybrid scored (its time: out/camera.json wall_s)

Expected: with the right file v3 0.12 mm median / 0.63 mm p95, 100 % within 5 mm; with the
scene's camera 2.69 mm median and a +2.51 mm outward bias; height or FOV off by +-1 %:
~0.8 mm median, ~+-0.8 mm bias (the sign of the error). What predict.py returns (scored
loaders, default --min-score) for v3 and the hybrid with the right file: 99.50 % detected
and within 5 mm (3 correct answers score under the threshold chosen on train on the scene's
camera), short of the 99.8 % target.
"""
import argparse
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # per-image latency on one thread

import numpy as np  # noqa: E402

import sys

if not __package__:   # run as a file (python analyses/x.py): import from the repo root, not analyses/
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common import (DEFAULT_CAMERA, HIT_MM, OUT_DIR, pose_errors, repo_relative, ROOT,  # noqa: E402
                    UserError, labels_to_pose, load_camera, load_split, pose_metrics, summary_line)
from infra.doc_blocks import write_readme_block  # noqa: E402
from infra.files import save_npz_atomic, write_json_atomic  # noqa: E402
from infra.machine import environment_info  # noqa: E402
from infra.processes import run_main  # noqa: E402

BEGIN, END = "<!-- camera:begin -->", "<!-- camera:end -->"
DOC = ROOT / "docs" / "predict.md"      # the doc that holds the block (--readme)
REGIME = "field"
SEED = 3852                    # gen_dataset --seed: [3852, 2, split, i], used by no other set
DATA = ROOT / "data" / "camera3852"
CAMERA_FILE = ROOT / "cameras" / "low_wide.json"
OUT = OUT_DIR / "camera.json"
CALIBRATION_ERROR = 0.01       # the +-1 % rows
# the camera-file targets for v3 given the right file (independent renders of its spec)
TARGETS = {"median_xy_mm": 0.20, "p95_xy_mm": 0.80, "within_5mm": 0.998}


@dataclass
class Config:
    data: Path = DATA
    camera: Path = CAMERA_FILE
    out: Path = OUT
    readme: bool = False
    progress: bool = True


def v3_rows(cam):
    """(key, label, camera given to v3 or None) for every v3 row: the right file, none, and
    the file off by +-1 % in height, then in vertical FOV."""
    e = CALIBRATION_ERROR
    return [("right", "the right file", cam),
            ("scene", "no file (the scene's camera)", None),
            ("height_plus1", "height +1 %", replace(cam, camera_height_m=cam.camera_height_m * (1 + e))),
            ("height_minus1", "height -1 %", replace(cam, camera_height_m=cam.camera_height_m * (1 - e))),
            ("fov_plus1", "vertical FOV +1 %", _fov(cam, cam.fovy_deg * (1 + e))),
            ("fov_minus1", "vertical FOV -1 %", _fov(cam, cam.fovy_deg * (1 - e)))]


def _fov(cam, fovy):
    """cam with another vertical FOV (its focal lengths re-derived from it)."""
    return replace(cam, fovy_deg=fovy, fx=None, fy=None)


def check_data(cfg, cam):
    # read as the file's camera's set (load_split refuses a set of another camera); the
    # rows through other cameras are the study, made by calling v3 directly
    images, labels, meta = load_split(REGIME, "val", cfg.data, camera=cam)
    if meta.get("seed") != SEED or meta.get("camera") != cam.as_dict():
        raise UserError(f"{cfg.data}/{REGIME} was drawn with seed {meta.get('seed')} from camera "
                        f"{meta.get('camera')}, not seed {SEED} from {cfg.camera}: render it with "
                        f"the first command of `python analyses/camera_check.py --help`")
    return images, labels, meta


def run_v3(images, cam, progress, desc):
    import v3.detect
    from v3.settings import V3Settings
    settings = V3Settings(response=(cam.response if cam else None) or "linear", spec=cam)
    return v3.detect.detect_poses_v3(images, progress, desc, settings)


def run_predictor(name, images, cam, batch=64):
    """A predict.py method through the one loading path (methods.Predictor.load), on the
    field regime's tracked model, one thread; (pred, per-image seconds of each batch)."""
    import methods
    p = methods.predictor(name)
    pred = p.load(methods.model_path(name, REGIME), 1, REGIME, cam)
    out, secs = [], []
    for i in range(0, len(images), batch):
        b = np.asarray(images[i:i + batch])
        t0 = time.perf_counter()
        out.append(pred(b))
        secs += [(time.perf_counter() - t0) / len(b)] * len(b)
    return np.concatenate(out), np.array(secs)


def run_scored(name, images, cam, batch=64):
    """What predict.py returns: the method's scored loader (methods.Predictor.load_scored, as
    predict loads it, one thread) and its default --min-score (the threshold analyses/detection.py
    chose on train), each answer made a record by image_inputs.to_record. Returns (poses, scores,
    detected (n,) bool, threshold)."""
    import methods
    from image_inputs import default_min_score, to_record
    path = methods.model_path(name, REGIME)
    pred = methods.predictor(name).load_scored(path, 1, REGIME, cam)
    t = default_min_score(name, path)
    poses, scores = [], []
    for i in range(0, len(images), batch):
        p, s = pred(np.asarray(images[i:i + batch]))
        poses.append(np.asarray(p, np.float64))
        scores.append(np.asarray(s, np.float64))
    poses, scores = np.concatenate(poses), np.concatenate(scores)
    detected = np.array([to_record("", p, s, t)["detected"] for p, s in zip(poses, scores)])
    return poses, scores, detected, t


ROWS_SCORED = (("right", "cv-v3"), ("hybrid_right", "hybrid"))


def predict_rows(images, cam, progress=True):
    """Every row's per-image values on images: "<row>/pred" (N, 3), "<row>/secs" (N,) and,
    for the rows predict.py is scored as (ROWS_SCORED), "<row>/scored_pose", "<row>/score";
    and {row: (label, method, camera given)}. The .npz's arrays (the times excepted)."""
    per, meta = {}, {}
    for key, label, given in v3_rows(cam):
        per[f"{key}/pred"], per[f"{key}/secs"] = run_v3(images, given, progress, f"v3 {key}")
        meta[key] = (label, "cv-v3", given)
    per["hybrid_right/pred"], per["hybrid_right/secs"] = run_predictor("hybrid", images, cam)
    meta["hybrid_right"] = ("the right file", "hybrid", cam)
    per["network/pred"], per["network/secs"] = run_predictor("onnx", images, None)
    meta["network"] = ("no file (it takes none)", "onnx (field network)", None)
    # what predict.py returns with the right file: an answer under the default --min-score
    # is `detected: false`, so it counts as a miss however close it is
    for key, name in ROWS_SCORED:
        pose, score, _, _ = run_scored(name, images, cam)
        per[f"{key}/scored_pose"], per[f"{key}/score"] = pose, score
    return per, meta


def summarise(per, true, meta, min_score, progress=False):
    """The rows and the targets' verdicts from the per-image values alone (min_score: {row:
    the threshold its scored loader is cut at}); tier 2 re-makes them from the .npz."""
    from image_inputs import to_record
    rows = {}
    for key, (label, method, given) in meta.items():
        m = pose_metrics(per[f"{key}/pred"], true)
        rows[key] = {"label": label, "method": method,
                     "camera": given.as_dict() if given is not None else None, **m}
        if f"{key}/secs" in per:
            rows[key]["median_ms_per_image"] = float(np.median(per[f"{key}/secs"]) * 1000.0)
        if progress:
            print(summary_line(f"{method} / {label}", m))
    for key, _ in ROWS_SCORED:
        pose, score, t = per[f"{key}/scored_pose"], per[f"{key}/score"], min_score[key]
        det = np.array([to_record("", p, sc, t)["detected"] for p, sc in zip(pose, score)], bool)
        xy, _ = pose_errors(pose, true)
        hit = det & (np.nan_to_num(xy, nan=np.inf) <= HIT_MM)
        rows[key]["scored"] = {"min_score": t, "detected": int(det.sum()),
                               "detected_within_5mm": float(hit.mean()),
                               "detected_within_5mm_count": int(hit.sum()),
                               "undetected": [int(i) for i in np.flatnonzero(~det)],
                               "undetected_scores": [round(float(s), 4) for s in score[~det]]}
    right = rows["right"]
    meets = {k: (right[k] >= v if k == "within_5mm" else right[k] <= v) for k, v in TARGETS.items()}
    meets["detected_within_5mm"] = right["scored"]["detected_within_5mm"] >= TARGETS["within_5mm"]
    return rows, meets


def row_meta(cam):
    """{row: (label, method, camera given)} in the report's order (predict_rows' own)."""
    meta = {key: (label, "cv-v3", given) for key, label, given in v3_rows(cam)}
    meta["hybrid_right"] = ("the right file", "hybrid", cam)
    meta["network"] = ("no file (it takes none)", "onnx (field network)", None)
    return meta


def min_scores():
    import methods
    from image_inputs import default_min_score
    return {key: default_min_score(name, methods.model_path(name, REGIME))
            for key, name in ROWS_SCORED}


def measure(cfg):
    cam = load_camera(cfg.camera)
    images, labels, meta = check_data(cfg, cam)
    true = labels_to_pose(labels)
    t_all = time.perf_counter()
    load = os.getloadavg()[0]
    per, rmeta = predict_rows(images, cam, cfg.progress)
    rows, meets = summarise(per, true, rmeta, min_scores(), progress=True)
    for key, _ in ROWS_SCORED:
        s = rows[key]["scored"]
        print(f"{key} / the right file, scored: {s['detected_within_5mm_count']} / {len(true)} "
              f"detected and within {HIT_MM:g} mm at min-score {s['min_score']:.3f}")
    per["true"] = true
    return {"regime": REGIME, "seed": SEED, "n": len(images), "data": repo_relative(cfg.data),
            "camera_file": repo_relative(cfg.camera),
            "camera": cam.as_dict(), "scene_camera": DEFAULT_CAMERA.as_dict(),
            "calibration_error": CALIBRATION_ERROR, "targets": TARGETS, "meets_targets": meets,
            "rows": rows, "wall_s": round(time.perf_counter() - t_all, 1),
            "load_avg_1min_at_start": round(load, 2),
            "render": {k: meta.get(k) for k in ("mujoco", "mujoco_gl", "render_img_per_s", "seed_streams")},
            "per_image": {"file": Path(cfg.out).with_suffix(".npz").name,
                          "what": "true; <row>/pred (x, y, folded yaw; NaN: none); "
                                  "<row>/scored_pose, <row>/score (the scored loader's)"},
            "env": environment_info(threads=1)}, per


def _pct(v):
    return f"{100 * v:.2f} %"


def block(res):
    """The docs/predict.md block: one row per camera given, from out/camera.json."""
    c = res["camera"]
    lines = [f"{res['n']} field-regime renders (seed {res['seed']}) from a camera "
             f"{c['camera_height_m']:g} m high with a {c['fovy_deg']:g}° vertical FOV "
             f"(`{res['camera_file']}`; the scene's: {res['scene_camera']['camera_height_m']:g} m, "
             f"{res['scene_camera']['fovy_deg']:g}°), image and cube unchanged. Generated by "
             f"`python analyses/camera_check.py --readme` from `out/camera.json`.",
             "",
             "| Method | Camera given | Within 5 mm | Median xy (mm) | p95 xy (mm) | Median yaw (°) "
             "| Radial bias (mm) | Detected and within 5 mm at the default threshold |",
             "|---|---|---:|---:|---:|---:|---:|---:|"]
    for r in res["rows"].values():
        s = r.get("scored")
        det = "—" if s is None else (f"{_pct(s['detected_within_5mm'])} "
                                     f"(≥ {s['min_score']:.3f})")
        lines.append(f"| {r['method']} | {r['label']} | {_pct(r['within_5mm'])} | "
                     f"{r['median_xy_mm']:.2f} | {r['p95_xy_mm']:.2f} | {r['median_yaw_deg']:.2f} | "
                     f"{r['radial_bias_mm']:+.2f} | {det} |")
    t = res["targets"]
    m = res["meets_targets"]
    pose_ok = all(m[k] for k in TARGETS)
    s = res["rows"]["right"]["scored"]
    miss = ", ".join(f"#{i} ({sc:.3f})" for i, sc in zip(s["undetected"], s["undetected_scores"]))
    lines += ["", f"Targets for v3 with the right camera file: ≤ {t['median_xy_mm']:.2f} mm "
                  f"median, ≤ {t['p95_xy_mm']:.2f} mm p95, ≥ {_pct(t['within_5mm'])} within 5 mm: "
                  f"{'met' if pose_ok else 'NOT met'} by its poses. For what `predict.py` "
                  f"returns (its scored loader and default `--min-score`, the threshold chosen "
                  f"on train; an answer scoring under it is `detected: false`) the "
                  f"≥ {_pct(t['within_5mm'])} target is "
                  f"{'met' if m['detected_within_5mm'] else '**NOT met**'}: "
                  f"{_pct(s['detected_within_5mm'])} detected and within 5 mm"
                  + (f", the score dropping {len(s['undetected'])} answer(s) under "
                     f"{s['min_score']:.3f} (image, score: {miss})" if s["undetected"] else "")
                  + f". The ±1 % rows give v3 the right file with its "
                  f"height or vertical FOV scaled by {1 + res['calibration_error']:g} or "
                  f"{1 - res['calibration_error']:g}. The hybrid carries the network's answer "
                  f"to pixels through the scene's camera and back through the file's; the "
                  f"network takes no file (predict.py refuses one). Per-image times are in "
                  f"`out/camera.json` (1 thread, a shared machine: not quoted here)."]
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=DATA, help="data root of the render")
    ap.add_argument("--camera", type=Path, default=CAMERA_FILE, help="the camera it was rendered from")
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--readme", action="store_true", help="also rewrite the block of docs/predict.md")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    cfg = Config(a.data.absolute(), a.camera.absolute(), a.out, a.readme, not a.no_progress)
    res, per = measure(cfg)
    # the per-image times are a measurement (the JSON's medians): not kept per image
    save_npz_atomic(Path(cfg.out).with_suffix(".npz"),
                    {k: v for k, v in per.items() if not k.endswith("/secs")})
    write_json_atomic(cfg.out, res)
    print(f"wrote {cfg.out} ({res['wall_s']} s)")
    if cfg.readme:
        write_readme_block(block(res), BEGIN, END, DOC)
        print(f"rewrote the camera block of {DOC.relative_to(ROOT)}")


if __name__ == "__main__":
    run_main(main)
