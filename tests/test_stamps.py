"""reproduce.sh's up-to-date rule (infra/stamps.py's step_* functions): a step is up to date
exactly when its output is what it last wrote and its command and the contents of its inputs,
the import closure of its script included, are unchanged; a dataset counts by its arrays, not
by the render speed its meta.json records. Each test builds a tiny repo in a temporary folder.

    pytest -q tests/test_stamps.py
"""
import json
import subprocess
import sys

import numpy as np
import pytest

import common
from conftest import ROOT
from infra import files, machine, stamps


@pytest.fixture
def repo(tmp_path):
    (tmp_path / "step.py").write_text("import helper\n")
    (tmp_path / "helper.py").write_text("def f():\n    import deep\n")
    (tmp_path / "deep.py").write_text("X = 1\n")
    (tmp_path / "other.py").write_text("Y = 1\n")
    d = tmp_path / "data" / "r"
    d.mkdir(parents=True)
    np.save(d / "val_images.npy", np.zeros((2, 4, 4, 3), np.uint8))
    np.savez(d / "val_params.npz", a=np.arange(3))
    (d / "meta.json").write_text(json.dumps({"n_val": 2, "render_img_per_s": {"val": 600}}))
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "o.json").write_text("{}")
    return tmp_path


def _up(repo, name="s", cmd="python step.py", out="out/o.json", inputs=("data/r/meta.json",)):
    return stamps.step_up_to_date(name, cmd, out, list(inputs), repo / "stamps.json", repo)


def _record(repo, name="s", cmd="python step.py", out="out/o.json",
            inputs=("data/r/meta.json",)):
    stamps.record_step(name, cmd, out, list(inputs), repo / "stamps.json", repo)


def test_inputs_are_completed_by_the_scripts_import_closure(repo):
    # a function-level import counts too: it runs when the step does
    got = stamps.step_inputs("python step.py --x 1", ["data/r/meta.json"], repo)
    assert got == ["data/r/meta.json", "deep.py", "helper.py", "step.py"]


def test_unrecorded_step_is_not_up_to_date_then_recorded_is(repo):
    assert not _up(repo)
    _record(repo)
    assert _up(repo)


@pytest.mark.parametrize("change", ["deep module", "command", "array", "params", "truncated",
                                    "output"])
def test_a_change_to_anything_the_step_reads_or_wrote_makes_it_stale(repo, change):
    _record(repo)
    if change == "deep module":          # reached only through helper.f's import
        (repo / "deep.py").write_text("X = 2\n")
    elif change == "command":
        assert not _up(repo, cmd="python step.py --other")
        return
    elif change == "array":
        np.save(repo / "data" / "r" / "val_images.npy", np.ones((2, 4, 4, 3), np.uint8))
        meta = json.loads((repo / "data" / "r" / "meta.json").read_text())
        meta.pop("content_sha256")       # gen_dataset.py writes a new hash with new arrays
        (repo / "data" / "r" / "meta.json").write_text(json.dumps(meta))
    elif change == "params":
        np.savez(repo / "data" / "r" / "val_params.npz", a=np.arange(4))
        meta = json.loads((repo / "data" / "r" / "meta.json").read_text())
        meta.pop("content_sha256")
        (repo / "data" / "r" / "meta.json").write_text(json.dumps(meta))
    elif change == "truncated":          # the recorded hash is trusted, but sizes are checked
        p = repo / "data" / "r" / "val_images.npy"
        p.write_bytes(p.read_bytes()[:-10])
    elif change == "output":
        (repo / "out" / "o.json").write_text('{"edited": 1}')
    assert not _up(repo)


def test_unrelated_files_and_render_speed_do_not_make_it_stale(repo):
    _record(repo)
    (repo / "other.py").write_text("Y = 2\n")
    meta = json.loads((repo / "data" / "r" / "meta.json").read_text())
    meta["render_img_per_s"] = {"val": 123}  # a re-render on a busier machine, same images
    (repo / "data" / "r" / "meta.json").write_text(json.dumps(meta))
    assert _up(repo)


def test_the_content_hash_covers_arrays_and_side_files(repo):
    a = stamps.data_content_sha256(repo / "data" / "r")
    np.savez(repo / "data" / "r" / "val_params.npz", a=np.arange(5))
    assert stamps.data_content_sha256(repo / "data" / "r") != a


def test_record_time_replaces_a_provisional_note_and_keeps_the_machine(tmp_path):
    p = tmp_path / "t.json"
    p.write_text(json.dumps({"provisional": "placeholder", "steps": {"a": 9.0}}))
    stamps.record_time(p, "b", 1.26)
    stamps.record_time(p, "total_s", 12.34, top_level=True)
    t = json.loads(p.read_text())
    assert "provisional" not in t and t["steps"] == {"a": 9.0, "b": 1.3} and t["total_s"] == 12.3
    assert t["machine"].startswith(machine._cpu_model())
    assert stamps.expected_seconds("b", 99, p) == 1.3 and stamps.expected_seconds("z", 7, p) == 7


def test_step_cli_bad_input_is_one_line_exit_2():
    r = subprocess.run([sys.executable, "-c", "from infra.stamps import step_cli; step_cli()",
                        "bogus"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "step_cli" in r.stderr


def test_every_tracked_step_is_up_to_date_on_this_checkout():
    # the promise of the quick start: with the tracked stamps and this machine's renders,
    # a fresh clone re-runs nothing but the rendering. Needs the rendered data.
    if not (common.DATA_DIR / "hard" / "val_images.npy").exists():
        pytest.skip("needs data/ (python gen_dataset.py --regime hard, ...)")
    listed = subprocess.run(["bash", str(ROOT / "reproduce.sh"), "--list", "--no-train"],
                            cwd=ROOT, capture_output=True, text=True, check=True).stdout
    stale = []
    for line in listed.splitlines():
        name, _secs, out, rest = line.split("|", 3)
        inputs, cmd = rest.split(" -- ", 1)
        if out.startswith("data/"):
            # a render (or its label picture): a fresh clone makes it, and its stamp lives
            # beside it in data/ (stamps.stamps_for), since it depends on the CPU and commit
            continue
        if not stamps.step_up_to_date(name, cmd, out, inputs.split()):
            stale.append(name)
    assert not stale, f"steps not up to date with out/step_stamps.json: {stale}"


def test_loader_strings_are_followed_and_the_registry_only_when_listed(repo):
    # a predictor named as "module:function" is imported at run time: a change to it must
    # reach the steps that load it; the registry itself is followed only where listed, so a
    # new entry there does not make every step (and every training) stale
    (repo / "methods.py").write_text('P = "loader:load"\nimport helper\n')
    (repo / "loader.py").write_text("def load():\n    pass\n")
    (repo / "table.py").write_text("import methods\n")
    assert stamps.step_inputs("python table.py", [], repo) == ["table.py"]
    assert stamps.step_inputs("python table.py", ["methods.py"], repo) == \
        ["deep.py", "helper.py", "loader.py", "methods.py", "table.py"]


def test_a_packages_modules_are_followed_to_their_files(repo):
    # `import pkg.mod`, `from pkg.mod import f`, `from pkg import mod` and a "pkg.mod:f"
    # loader string each reach pkg/mod.py and pkg/__init__.py (Python runs it first);
    # a name imported from the package that is no file is an attribute, not a module
    pkg = repo / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("import deep\n")
    (pkg / "b.py").write_text("from pkg.a import x\n")
    (pkg / "c.py").write_text("Z = 1\n")
    (pkg / "d.py").write_text("Z = 1\n")
    (repo / "s1.py").write_text("import pkg.b\n")
    (repo / "s2.py").write_text("from pkg import c, NAME\n")
    (repo / "s3.py").write_text('L = "pkg.d:load"\n')
    assert stamps.step_inputs("python s1.py", [], repo) == \
        ["deep.py", "pkg/__init__.py", "pkg/a.py", "pkg/b.py", "s1.py"]
    assert stamps.step_inputs("python s2.py", [], repo) == ["pkg/__init__.py", "pkg/c.py", "s2.py"]
    assert stamps.step_inputs("python s3.py", [], repo) == ["pkg/__init__.py", "pkg/d.py", "s3.py"]


def test_a_render_keeps_its_stamp_beside_the_data(tmp_path, monkeypatch):
    """A step writing under data/ records its stamp in data/step_stamps.json (untracked: it
    moves with the CPU and the commit), and drops an old copy from out/step_stamps.json;
    any other step's stamp stays in the tracked out/step_stamps.json."""
    assert stamps.stamps_for("data/pbr/meta.json") == stamps.DATA_STAMPS
    assert stamps.stamps_for("data/labels_pbr.png") == stamps.DATA_STAMPS
    assert stamps.stamps_for("out/labels_pbr.png") == stamps.STEP_STAMPS
    out_stamps, data_stamps = tmp_path / "out.json", tmp_path / "data.json"
    monkeypatch.setattr(stamps, "STEP_STAMPS", out_stamps)
    monkeypatch.setattr(stamps, "DATA_STAMPS", data_stamps)
    monkeypatch.setattr(stamps, "ROOT", tmp_path)
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "x.png").write_bytes(b"png")
    files.write_json_atomic(out_stamps, {"render x": {"inputs": "old", "output": "old"},
                                          "other": {"inputs": "a", "output": "b"}})
    stamps.step_cli(["record", "render x", "echo", "data/x.png"])
    assert "render x" in json.loads(data_stamps.read_text())
    assert json.loads(out_stamps.read_text()) == {"other": {"inputs": "a", "output": "b"}}


def test_no_tracked_stamp_is_a_renders():
    """out/step_stamps.json holds no stamp of a step writing under data/: such a stamp moves
    with the CPU and the commit, and a fresh clone's first render would rewrite the tracked
    file (stamps.stamps_for keeps them in data/step_stamps.json)."""
    steps = set()
    for mode in (["--no-train"], []):
        listed = subprocess.run(["bash", str(ROOT / "reproduce.sh"), "--list", *mode], cwd=ROOT,
                                capture_output=True, text=True, check=True).stdout
        steps |= {line.split("|")[0] for line in listed.splitlines()
                  if line.split("|")[2].startswith("data/")}
    assert steps, "reproduce.sh lists no render step"
    tracked = json.loads(stamps.STEP_STAMPS.read_text())
    assert sorted(steps & set(tracked)) == []
