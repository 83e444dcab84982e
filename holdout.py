"""Score the headline methods on renders this repo never trained, tuned or reported on.

Val is the split every figure in the README comes from, and nothing is selected on it, but a
choice made while looking at val numbers (which recipe to deploy, which solver settings to
keep) can still fit its noise. So the targets are checked once more on a freshly seeded
set of the same regime: gen_dataset.py --seed 7 draws new poses, colours, lights and (on
field) distractors, textures and camera effects from the same ranges.

Reads  data/holdout7/<regime>/val_* (made by the commands below), the tracked model files
Writes out/holdout.json   per (regime, method): pose_metrics on the hold-out set

    python gen_dataset.py --regime hard --seed 7 --n 1 --n-val 2000 --data data/holdout7
    python gen_dataset.py --regime field --seed 7 --n 1 --n-val 2000 --data data/holdout7 --workers 2
    python holdout.py              # ~2 min here
"""
import argparse
from pathlib import Path

from common import (DATA_DIR, OUT_DIR, UserError, environment_info, load_split, run_dir,
                    run_main, write_json_atomic)
from robustness import score

HOLDOUT = DATA_DIR / "holdout7"
SEED = 7


def rows():
    """regime -> [(label, predict.py method, model file or None)]."""
    from ablation import DEPLOYED, FIELD_NET
    hard = [("CNN soft-argmax, seed recipe (seed 0)", "onnx",
             run_dir("cnn_softargmax", "hard") / "model.onnx")]
    hard += [(f"CNN deployed (seed {s})", "onnx", p / "model.onnx")
             for s, p in zip(DEPLOYED.seeds, DEPLOYED.runs())]
    hard += [("v3", "cv-v3", None)]
    field = [("OpenCV saturation (v1)", "cv-sat", None), ("v3", "cv-v3", None)]
    field += [(f"CNN centre head, field-trained (seed {s})", "onnx", p / "model.onnx")
              for s, p in zip(FIELD_NET.seeds, FIELD_NET.runs()) if (p / "model.onnx").exists()]
    field += [("hybrid (seed-0 field net + v3)", "hybrid", FIELD_NET.runs()[0] / "model.onnx")]
    return {"hard": hard, "field": field}


def main(argv=None):
    import methods
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=HOLDOUT)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", type=Path, default=OUT_DIR / "holdout.json")
    a = ap.parse_args(argv)
    out = {"data": str(a.data.name), "seed": SEED, "env": environment_info(a.threads),
           "results": {}}
    for regime, rs in rows().items():
        images, labels, meta = load_split(regime, "val", a.data)
        if meta.get("seed") != SEED:
            raise UserError(f"{a.data}/{regime} was drawn with seed {meta.get('seed')}, not "
                            f"{SEED}: regenerate it with the commands in holdout.py")
        res = {}
        for label, name, path in rs:
            if path is not None and not Path(path).exists():
                raise UserError(f"{path} missing: export the run first")
            predict = methods.predictor(name).load(path, a.threads)
            m = score(predict, images, labels)
            if hasattr(predict, "fallbacks"):
                m["fallback_rate"] = predict.fallbacks / max(predict.n, 1)
            res[label] = m
            print(f"{regime:5s} {label:40s} median {m['median_xy_mm']:.3f} p95 "
                  f"{m['p95_xy_mm']:.3f} mm, yaw {m['median_yaw_deg']:.3f}/{m['p95_yaw_deg']:.3f}"
                  f" deg, within 5 mm {100 * m['within_5mm']:.2f} %", flush=True)
        out["results"][regime] = res
    write_json_atomic(a.out, out)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    run_main(main)
