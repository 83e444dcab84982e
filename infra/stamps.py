"""Step stamps: whether a reproduce.sh step is up to date, from the contents of what it reads.

A git clone gives every tracked file the clone's time, so "output newer than input" says
nothing on a fresh checkout; reproduce.sh decides whether a step is up to date from the
contents of its inputs instead, recorded when the step last ran (out/step_stamps.json; a
render's beside the data, data/step_stamps.json). A step's inputs are completed by the import
closure of its script (step_inputs). The measured wall times of the steps are kept here too
(record_time, expected_seconds: out/step_times.json).

reproduce.sh and verify.sh reach these through one entry, step_cli:
    python -c "from infra.stamps import step_cli; step_cli()" check NAME CMD OUT INPUT...
"""
import json
import os
import sys
from pathlib import Path

from common import DATA_DIR, OUT_DIR, ROOT, UserError
from infra.files import write_json_atomic
from infra.machine import _cpu_model
from infra.processes import run_main

_VOLATILE_META = ("render_img_per_s", "render_img_per_s_by_workers", "load_avg_1min_at_start",
                  "env", "workers", "mujoco_gl", "content_sha256", "pbr_llvm_target")


def data_content_sha256(folder):
    """sha256 over the arrays of a dataset folder (every *.npy and *.npz, by name then bytes):
    what the runs were measured on. meta.json's render rates and load average are left out:
    they are measurements of the render, not part of the data."""
    import hashlib
    h = hashlib.sha256()
    for p in sorted([*Path(folder).glob("*.npy"), *Path(folder).glob("*.npz")]):
        h.update(p.name.encode() + b"\0")
        with open(p, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 24), b""):
                h.update(chunk)
    return h.hexdigest()


def _is_dataset_meta(p):
    return p.name == "meta.json" and (p.parent / "val_images.npy").exists()


def _meta_digest(meta_path):
    """A dataset's meta.json stands for its arrays: the content hash gen_dataset.py recorded
    (computed once and recorded now for data made before it did), the size of every array
    file (so a truncated or deleted file is a change, without re-hashing gigabytes), plus the
    meta fields that are definitions (sizes, seeds, the regime record)."""
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, ValueError):
        return "<unreadable meta.json>"          # never equal to a recorded digest
    if "content_sha256" not in meta:
        meta["content_sha256"] = data_content_sha256(meta_path.parent)
        write_json_atomic(meta_path, meta)
    sizes = {p.name: p.stat().st_size for p in sorted(meta_path.parent.iterdir())
             if p.suffix in (".npy", ".npz")}
    fixed = {k: v for k, v in meta.items() if k not in _VOLATILE_META}
    return meta["content_sha256"] + json.dumps([sizes, fixed], sort_keys=True)


# The registry is not followed as an input: it names every method, so any entry added there
# would make every step stale (and, with training, retrain every network). A step's command
# carries what the registry decided for it (script, options, regime, tag); what the registry
# changes beyond that is the step's own listed inputs (robustness and holdout list it).
_NOT_FOLLOWED = {"methods.py"}
# data files a module reads as it is imported: inputs wherever that module is one (the
# training recipes are methods.py's table, kept as data)
_DATA_OF = {"methods.py": ("recipes.toml",)}


def _local_imports(path, root):
    """Repo modules a Python file uses, as paths relative to the repo: imported anywhere in it
    (top level or inside a function; `import pkg.mod`, `from pkg import mod` and `from
    pkg.mod import x` resolve to pkg/mod.py), or named by a "module:function" loader string
    (methods.Predictor.loader, imported by name at run time)."""
    import ast
    import re
    try:
        tree = ast.parse(Path(path).read_text())
    except (OSError, SyntaxError):
        return set()
    names = []
    for n in ast.walk(tree):
        if isinstance(n, ast.Import):
            names += [a.name for a in n.names]
        elif isinstance(n, ast.ImportFrom) and n.module and not n.level:
            names.append(n.module)
            names += [f"{n.module}.{a.name}" for a in n.names]    # a module of a package
        elif isinstance(n, ast.Constant) and isinstance(n.value, str) and \
                re.fullmatch(r"[A-Za-z_][\w.]*:[A-Za-z_]\w*", n.value):
            names.append(n.value.split(":")[0])
    out = set()
    for name in names:
        first, *rest = name.split(".")
        f = Path(root) / (first + ".py")
        if f.is_file():
            out.add(f.name)
            continue
        # a package: its __init__.py (Python runs it first), then each submodule along the
        # dotted name; a name that is no file is an attribute, and the walk stops there
        folder = Path(root) / first
        while (folder / "__init__.py").is_file():
            out.add((folder / "__init__.py").relative_to(root).as_posix())
            if not rest:
                break
            part, rest = rest[0], rest[1:]
            if (folder / f"{part}.py").is_file():
                out.add((folder / f"{part}.py").relative_to(root).as_posix())
                break
            folder = folder / part
    return out


def step_inputs(command, inputs, root=ROOT):
    """A step's inputs, completed: the script its command runs and every repo module that
    script (or a listed .py input) uses, transitively -- a hand-written list would miss the
    modules a change actually reaches (common.py, regimes.py, model.py...). methods.py is
    followed only when listed (_NOT_FOLLOWED), and brings its recipes.toml (_DATA_OF)."""
    listed = list(inputs)
    py = [w for w in command.split() if w.endswith(".py")][:1] + \
        [i for i in listed if i.endswith(".py")]
    seen, todo = set(), list(py)
    while todo:
        f = todo.pop()
        if f in seen or not (Path(root) / f).exists():
            continue
        seen.add(f)
        todo += sorted(_local_imports(Path(root) / f, root) - seen - _NOT_FOLLOWED)
    data = {d for f in seen for d in _DATA_OF.get(f, ()) if (Path(root) / d).exists()}
    return sorted(set(listed) | seen | data)


def step_digest(command, inputs, root=ROOT):
    """sha256 of a reproduce.sh step: its command and the contents of its inputs
    (step_inputs: the listed ones plus the import closure of its script; a
    data/<regime>/meta.json by its arrays; a folder by every *.json under it). A missing
    input hashes as missing, so it differs from any present one."""
    import hashlib
    h = hashlib.sha256(command.encode() + b"\0")
    for name in step_inputs(command, inputs, root):
        p = Path(root) / name
        h.update(name.encode() + b"\0")
        if p.is_dir():            # a runs/ folder: its reports and the exported models
            for f in sorted([*p.rglob("*.json"), *p.rglob("*.onnx")]):
                h.update(str(f.relative_to(p)).encode() + b"\0" + f.read_bytes())
        elif _is_dataset_meta(p):
            h.update(_meta_digest(p).encode())
        elif p.exists():
            h.update(p.read_bytes())
        else:
            h.update(b"<missing>")
    return h.hexdigest()


def file_sha256(path):
    import hashlib
    p = Path(path)
    return hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else None


STEP_STAMPS = OUT_DIR / "step_stamps.json"


def output_digest(path):
    """What a step made: a dataset by its arrays (so a re-render that draws the same images
    is the same output, whatever its meta.json says about render speed), else the bytes."""
    p = Path(path)
    return _meta_digest(p) if _is_dataset_meta(p) else file_sha256(p)


def _stamps(path):
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return {}


DATA_STAMPS = DATA_DIR / "step_stamps.json"


def stamps_for(output):
    """Where a step's stamp is kept: beside the data for a step that writes under data/ (a
    render's stamp depends on this machine -- a path-traced set differs per CPU, a quick
    sample per commit -- and data/ is not tracked), else out/step_stamps.json (tracked: a
    fresh clone finds its outputs up to date)."""
    return DATA_STAMPS if str(output).startswith("data/") else STEP_STAMPS


def step_up_to_date(name, command, output, inputs, stamps=STEP_STAMPS, root=ROOT):
    """True when `output` is what step `name` last wrote and its command and inputs have not
    changed since (out/step_stamps.json, written by record_step)."""
    rec = _stamps(stamps).get(name)
    return (rec is not None and (Path(root) / output).exists()
            and rec.get("output") == output_digest(Path(root) / output)
            and rec.get("inputs") == step_digest(command, inputs, root))


def record_step(name, command, output, inputs, stamps=STEP_STAMPS, root=ROOT):
    """Record step `name` as up to date; the file is rewritten only when a stamp moved."""
    all_ = _stamps(stamps)
    if not (Path(root) / output).exists():
        raise UserError(f"step {name!r} finished without writing {output}")
    rec = {"inputs": step_digest(command, inputs, root),
           "output": output_digest(Path(root) / output)}
    if all_.get(name) != rec:
        all_[name] = rec
        write_json_atomic(stamps, dict(sorted(all_.items())))


STEP_TIMES = OUT_DIR / "step_times.json"


def record_time(path, name, seconds, top_level=False):
    """Add one measured wall time to a step-times file ({"machine", "recorded", "steps":
    {name: s}, and top-level totals such as reproduce_no_train_s}); the machine is recorded
    with it, since times compare only within one machine."""
    import datetime
    path = Path(path)
    t = _stamps(path)
    t.pop("provisional", None)          # a measured value replaces every placeholder note
    t["machine"] = f"{_cpu_model()} ({os.cpu_count()} cores)"
    t["recorded"] = datetime.date.today().isoformat()
    if top_level:
        t[name] = round(float(seconds), 1)
    else:
        t.setdefault("steps", {})[name] = round(float(seconds), 1)
    write_json_atomic(path, t)


def expected_seconds(name, default, path=STEP_TIMES):
    """A step's measured wall time from the tracked step-times file, else the registry's guess."""
    try:
        return float(_stamps(path)["steps"][name])
    except (KeyError, TypeError, ValueError):
        return float(default)


def step_cli(argv=None):
    """reproduce.sh's and verify.sh's one entry into the functions above (a traceback there
    would be a shell script's error message):
      check NAME CMD OUT INPUT...   exit 0 when the step is up to date, 1 when not
      record NAME CMD OUT INPUT...  record the step as up to date
      time FILE NAME SECONDS [top]  add a measured time to FILE
      expected NAME DEFAULT         print the step's expected seconds"""
    argv = sys.argv[1:] if argv is None else argv

    def main(_=None):
        if not argv:
            raise UserError("step_cli: give check, record, time or expected")
        verb, rest = argv[0], argv[1:]
        if verb == "check" and len(rest) >= 3:
            sys.exit(0 if step_up_to_date(rest[0], rest[1], rest[2], rest[3:],
                                          stamps_for(rest[2])) else 1)
        if verb == "record" and len(rest) >= 3:
            where = stamps_for(rest[2])
            if where != STEP_STAMPS and rest[0] in _stamps(STEP_STAMPS):
                # a data/ step's stamp kept in out/ before it moved beside the data
                write_json_atomic(STEP_STAMPS, {k: v for k, v in _stamps(STEP_STAMPS).items()
                                                if k != rest[0]})
            return record_step(rest[0], rest[1], rest[2], rest[3:], where, root=ROOT)
        if verb == "time" and len(rest) in (3, 4):
            return record_time(rest[0], rest[1], float(rest[2]), len(rest) == 4)
        if verb == "expected" and len(rest) == 2:
            return print(round(expected_seconds(rest[0], rest[1])))
        raise UserError(f"step_cli: bad arguments {argv!r}")
    run_main(main)
