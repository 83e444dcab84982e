"""The Extending page (docs/extending.md) keeps its word: a new classical method and a new
regime, each added by touching only the files that page names, reach every consumer.

The page is read, not restated: each addition's changed files must be the files its
"## A classical method" / "## A regime" table names (`<name>` standing for the dummy's
file name), and each "one `Ctor(...)` in `CONTAINER`" a cell states must be one more entry of
that type in that container of the copy than of the repo; a doctored page fails naming it.

The repo's tracked files (`git ls-files`) are copied to a temporary folder (data/ and .venv
are symlinked: nothing is written there), then:
  * a dummy classical method: a new file dummy_cv.py (script + predict loader) and one
    Method and one Predictor entry in methods.py;
  * a dummy regime: one Regime record added to regimes.REGISTRY.
Every file of the copy is hashed before and after the additions: only those files (and the
new one) may differ. Then, in that copy: `python methods.py` lists the method with a run on
every regime, `./reproduce.sh --list` has its steps and the regime's, check_claims requires
their runs, predict.py --method dummy answers on 3 PNGs, and gen_dataset.py renders the
regime at 2 + 2 images.
"""
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, run_script
from v1.detect import save_classical

PAGE = ROOT / "docs" / "extending.md"

DUMMY_SCRIPT = '''"""A dummy classical method (tests/test_extending.py): the table centre, yaw 0."""
import argparse
from pathlib import Path

import numpy as np

from common import REGIMES, load_split, run_dir
from infra.processes import run_main


def answer(batch):
    return np.zeros((len(batch), 3))


def load_dummy(path=None, threads=1, make=None):
    answer.description = "dummy"
    return answer


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--regime", required=True, choices=REGIMES)
    ap.add_argument("--data", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    images, labels, meta = load_split(a.regime, "val", a.data)
    save_classical(a.out or run_dir("dummy_cv", a.regime), "dummy_cv", a.regime,
                   answer(images), 0.0, labels, meta, 0, "dummy")


if __name__ == "__main__":
    run_main(main)
'''

METHOD_ENTRY = '''    Method("dummy_cv", "dummy (centre)", "dummy", "classical", ("dummy_cv.py",),
           regimes=CLASSICAL_REGIMES, secs=1),
'''
PREDICTOR_ENTRY = '''    Predictor("dummy", "dummy_cv", "dummy_cv:load_dummy"),
'''
REGIME_ENTRY = '''
REGISTRY["dummy"] = Regime("dummy", 99, easy_appearance, n_train=2, n_val=2,
                           per_image_streams=True, doc="tests/test_extending.py")
'''


def insert_before(text, anchor, new):
    """new inserted before the first line that starts with anchor (after a list's last item)."""
    assert anchor in text, anchor
    i = text.index(anchor)
    return text[:i] + new + text[i:]


def file_hashes(root):
    """{relative path: sha256} of every regular file under root (symlinks not followed)."""
    out = {}
    for d, dirs, names in os.walk(root):
        for n in names:
            f = Path(d) / n
            if not f.is_symlink():
                out[str(f.relative_to(root))] = hashlib.sha256(f.read_bytes()).hexdigest()
    return out


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """(the copy, the files the additions changed or created, by hashing every file of the
    copy before and after them)."""
    dst = tmp_path_factory.mktemp("repo")
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True,
                           check=True).stdout.decode().split("\0")
    for f in filter(None, files):
        src = ROOT / f
        if src.is_symlink() or not src.is_file():
            continue
        (dst / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, dst / f)
    for link in ("data", ".venv"):
        if (ROOT / link).exists() and not (dst / link).exists():
            (dst / link).symlink_to((ROOT / link).resolve())
    before = file_hashes(dst)
    # the classical method: a new script and its methods.py entries
    (dst / "dummy_cv.py").write_text(DUMMY_SCRIPT)
    m = (dst / "methods.py").read_text()
    m = insert_before(m, "]\nMETHODS = {m.id: m for m in _METHODS}", METHOD_ENTRY)
    m = insert_before(m, "]\nPREDICTORS = {p.name: p for p in _PREDICTORS}", PREDICTOR_ENTRY)
    (dst / "methods.py").write_text(m)
    mid = file_hashes(dst)
    # the regime: its regimes.py record
    (dst / "regimes.py").write_text((dst / "regimes.py").read_text() + REGIME_ENTRY)
    after = file_hashes(dst)

    def diff(a, b):
        return {f for f in a.keys() | b.keys() if a.get(f) != b.get(f)}
    return dst, {"A classical method": diff(before, mid), "A regime": diff(mid, after)}


@pytest.fixture(scope="module")
def copy(made):
    return made[0]


# the copy's scripts run with this interpreter first on PATH (reproduce.sh calls `python`)
# the copy is no git checkout: the quick start's pbr sample is given a seed instead of the
# commit's (infra.quick_sample.quick_sample_seed)
ENV = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "QUICK_SAMPLE_SEED": "1",
       "PATH": os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", "")}


def py(copy, *args):
    r = run_script(*args, cwd=copy, env=ENV, check=False, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    return r


def extending_tables(page=PAGE):
    """{section title: {file as the table spells it: its "what goes in it" cell}} of the
    Extending page's "## " sections, read from the page itself."""
    assert page.exists(), f"{page} is missing"
    text = page.read_text(encoding="utf-8")
    assert text.startswith("# Extending"), f"{page}: not the Extending page"
    tables = {}
    for part in text.split("\n## ")[1:]:
        title, body = part.split("\n", 1)
        rows = {}
        for line in body.splitlines():
            m = re.match(r"\| `([^`]+)`( \(new\))? \| (.*) \|$", line)
            if m:
                rows[m.group(1) + (m.group(2) or "")] = m.group(3)
        tables[title.strip()] = rows
    return tables


def stated_entries(cell):
    """The entries a table cell says go in a file: [(constructor, container)] for each
    "one `Ctor(...)` in `CONTAINER`" of it."""
    return re.findall(r"one `(\w+)\([^`]*\)` in `(\w+)`", cell)


# what this test adds stands for the page's placeholders: <name> is the dummy's file name
NAME = "dummy_cv"


def test_page_names_the_files_each_addition_changed(made):
    copy, changed = made
    assert len(file_hashes(copy)) > 50          # the whole tracked tree was hashed
    tables = extending_tables()
    for title, files in changed.items():
        assert title in tables, f"docs/extending.md has no '## {title}' table"
        named = {f.replace("<name>", NAME).replace(" (new)", "") for f in tables[title]}
        assert files == named, (f"docs/extending.md, '{title}': the table names {sorted(named)}, "
                                f"the addition changed {sorted(files)}")
        new = {f.replace("<name>", NAME).replace(" (new)", "") for f in tables[title]
               if f.endswith(" (new)")}
        assert all(not (ROOT / f).exists() and (copy / f).exists() for f in new), new


def _count_entries(root, module, ctor, container):
    """How many entries of type ctor `module.container` holds in the tree at root; None when
    the module has no such container."""
    code = ("import importlib; m = importlib.import_module(%r); c = getattr(m, %r, None); "
            "vals = [] if c is None else c.values() if isinstance(c, dict) else c; "
            "print(-1 if c is None else sum(type(v).__name__ == %r for v in vals))"
            % (module, container, ctor))
    n = int(py(root, "-c", code).stdout.strip())
    return None if n < 0 else n


def test_each_addition_is_the_entries_the_page_states(made):
    # the page: "one `Method(...)` in `_METHODS`" etc.; the copy holds exactly one more of
    # each than the repo does, in the container the page names
    copy, changed = made
    tables = extending_tables()
    for title in changed:
        stated = {f: stated_entries(cell) for f, cell in tables[title].items()
                  if f.endswith(".py") and "<name>" not in f}
        assert any(stated.values()), f"docs/extending.md, '{title}': no entry stated"
        for f, entries in stated.items():
            for ctor, container in entries:
                before = _count_entries(ROOT, f[:-3], ctor, container)
                assert before is not None, (f"docs/extending.md, '{title}': {f} has no "
                                            f"`{container}`")
                after = _count_entries(copy, f[:-3], ctor, container)
                assert after == before + 1, (f"docs/extending.md, '{title}': one `{ctor}` "
                                             f"in `{container}` of {f}; the copy has "
                                             f"{after - before} more")


def test_methods_lists_it_on_every_regime(copy):
    out = py(copy, "methods.py").stdout
    line = next(l for l in out.splitlines() if l.startswith("dummy_cv"))
    for r in ("easy", "hard", "field", "dummy"):
        assert f"dummy_cv_{r}" in line, line
    assert "predict --method dummy" in out


def test_reproduce_lists_their_steps(copy):
    r = subprocess.run(["bash", "reproduce.sh", "--list"], cwd=copy, capture_output=True,
                       text=True, env=ENV, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    out = r.stdout
    assert "generate dummy|" in out and "label check dummy|" in out
    for r in ("easy", "hard", "field", "dummy"):
        assert f"dummy_cv {r}|" in out and f"-- python dummy_cv.py --regime {r}" in out
    assert "cv_sat dummy|" in out and "cv_v3 dummy|" in out


def test_check_claims_requires_their_runs(copy):
    code = ("import json; from tools import check_claims as cc; "
            "print(json.dumps([(m.id, r, t) for m, r, t in cc.expected_runs()]))")
    exp = json.loads(py(copy, "-c", code).stdout)
    for r in ("easy", "hard", "field", "dummy"):
        assert ["dummy_cv", r, None] in exp
    assert ["cv_sat", "dummy", None] in exp and ["cv_v3", "dummy", None] in exp
    # networks are not retrained implicitly: no network run on the new regime
    assert not any(m.startswith("cnn_") and r == "dummy" for m, r, _ in exp)


def test_predict_runs_it(copy, tmp_path):
    from PIL import Image
    img = np.full((128, 128, 3), 128, np.uint8)
    for i in range(3):
        Image.fromarray(img).save(tmp_path / f"{i}.png")
    r = py(copy, "predict.py", str(tmp_path), "--method", "dummy", "--no-progress")
    recs = [json.loads(l) for l in r.stdout.splitlines()]
    assert len(recs) == 3 and all(d["detected"] and d["x_m"] == 0.0 for d in recs)


def test_gen_dataset_renders_the_regime(copy, tmp_path):
    py(copy, "gen_dataset.py", "--regime", "dummy", "--n", "2", "--n-val", "2", "--data",
       str(tmp_path), "--no-progress")
    images = np.load(tmp_path / "dummy" / "val_images.npy")
    assert images.shape == (2, 128, 128, 3) and images.std() > 0
    meta = json.loads((tmp_path / "dummy" / "meta.json").read_text())
    assert meta.get("regime", "dummy") == "dummy"


def test_page_says_a_new_number_needs_a_claim():
    # every prose number of the docs is checked by tools/claims.py: the page must say so,
    # and the page itself must be one of the docs that check reads
    from tools import claims
    text = " ".join(PAGE.read_text(encoding="utf-8").split())
    assert "needs a `[[claim]]` entry in `tools/claims.toml`" in text
    assert "docs/extending.md" in claims.DOCS
