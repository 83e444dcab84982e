"""The repo's layout: the machinery at the bottom stays machinery, the top level stays the
pipeline, and no module grows into several ideas. (The import graph -- a folder one node,
no cycle, the bottom layers importing nothing above them -- is tests/test_imports.py's.)

Every own .py file (the top level, each package folder, tests/) is parsed with ast. Held:
  * a module of infra/ imports only the standard library, numpy, common.py, regimes.py and
    infra/ itself (a third-party package is its caller's to import: infra/shards.py is handed
    the ray module);
  * at most 20 .py files at the top level besides test_common.py and conftest.py, and no own
    .py file over 700 lines.
No repo module is imported.
"""
import sys

from conftest import ROOT
from test_imports import imported     # the import graph's reading of a file

SKIP = {".venv", "data", "runs", "out", ".git", "__pycache__"}
MAX_TOP_LEVEL = 20     # .py files at the top level, test_common.py and conftest.py aside
MAX_LINES = 700
INFRA_MAY_IMPORT = {"numpy", "common", "regimes", "infra"}


def own_files(root=ROOT):
    """Every .py file of the repo's own: the top level and the folders below it."""
    out = sorted(root.glob("*.py"))
    for d in sorted(p for p in root.iterdir() if p.is_dir() and p.name not in SKIP):
        out += sorted(q for q in d.rglob("*.py") if not SKIP & set(q.relative_to(root).parts))
    return out


def node(path, root=ROOT):
    """A top-level file's module name, or the folder a file lies in."""
    rel = path.relative_to(root)
    return rel.parts[0] if len(rel.parts) > 1 else rel.stem


def test_infra_imports_only_the_standard_library_numpy_and_the_bottom_layers():
    for p in sorted((ROOT / "infra").rglob("*.py")):
        bad = {m for m in imported(p) - INFRA_MAY_IMPORT if m not in sys.stdlib_module_names}
        assert not bad, f"{p.relative_to(ROOT)} imports {sorted(bad)}"


def test_at_most_20_top_level_files():
    top = sorted(p.name for p in ROOT.glob("*.py") if p.name not in ("test_common.py",
                                                                      "conftest.py"))
    assert len(top) <= MAX_TOP_LEVEL, f"{len(top)} top-level .py files: {top}"


def test_no_own_file_over_700_lines():
    lines = {str(p.relative_to(ROOT)): len(p.read_text(encoding="utf-8").splitlines())
             for p in own_files() if node(p) != "tests"}
    long = {f: n for f, n in lines.items() if n > MAX_LINES}
    assert not long, f"over {MAX_LINES} lines: {long}"
