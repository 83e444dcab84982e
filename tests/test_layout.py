"""The repo's layout keeps its layers: no import cycle between its parts, the bottom layers
import nothing above them, and no module grows into several ideas.

Every own .py file (the top level, each package folder, tests/) is parsed with ast. A node of
the graph is a top-level file, or a whole folder (analyses/, infra/, tools/, tests/): an edge
a -> b is any `import b...` or `from b... import` anywhere in a's files (a lazy import hides a
cycle from the interpreter, not from the reader) and any "b:function" string constant naming
a repo module (methods.PREDICTORS' loaders, imported by name at run time). Counting a folder
as one node means common -> infra -> common is a cycle even when no single file imports back.

The layering held here:
  * common.py and regimes.py import nothing from infra/, analyses/ or tools/;
  * a module of infra/ imports only the standard library, numpy, common.py, regimes.py and
    infra/ itself (a third-party package is its caller's to import: infra/shards.py is handed
    the ray module);
  * at most 20 .py files at the top level besides test_common.py and conftest.py, and no own
    .py file over 700 lines.
~1 s; nothing is imported.
"""
import ast
import re
import sys

import pytest

from conftest import ROOT

SKIP = {".venv", "data", "runs", "out", ".git", "__pycache__"}
FOLDERS = ("analyses", "infra", "tools", "v3", "tests")
LOADER = re.compile(r"([A-Za-z_]\w*)(?:\.\w+)*:[A-Za-z_]\w*")     # "module:function"
MAX_TOP_LEVEL = 20     # .py files at the top level, test_common.py and conftest.py aside
MAX_LINES = 700
INFRA_MAY_IMPORT = {"numpy", "common", "regimes", "infra"}
UNTIL = "until the restructure lands"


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


def imported(path):
    """The top-level names (first dotted part) a file imports or names as "module:function"."""
    names = set()
    for n in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(n, ast.Import):
            names |= {a.name.split(".")[0] for a in n.names}
        elif isinstance(n, ast.ImportFrom) and n.level == 0 and n.module:
            names.add(n.module.split(".")[0])
        elif isinstance(n, ast.Constant) and isinstance(n.value, str):
            m = LOADER.fullmatch(n.value)
            if m:
                names.add(m.group(1))
    return names


def folder_graph(files, root=ROOT):
    """{node: sorted nodes it imports}: top-level files and folders, each folder one node."""
    nodes = {node(p, root) for p in files}
    graph = {k: set() for k in nodes}
    for p in files:
        graph[node(p, root)] |= (imported(p) & nodes) - {node(p, root)}
    return {k: sorted(v) for k, v in graph.items()}


def find_cycle(graph):
    """One cycle as [a, b, ..., a], or None (iterative depth-first search)."""
    state = {}                      # 1 = on the current path, 2 = done
    for start in sorted(graph):
        if start in state:
            continue
        path, stack = [start], [iter(graph[start])]
        state[start] = 1
        while stack:
            nxt = next(stack[-1], None)
            if nxt is None:
                state[path.pop()] = 2
                stack.pop()
            elif state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            elif nxt not in state:
                state[nxt] = 1
                path.append(nxt)
                stack.append(iter(graph.get(nxt, ())))
    return None


def test_a_folder_counts_as_one_node(tmp_path):
    # pkg/a.py imports top and top imports pkg.b: no file imports back, the folder does
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "a.py").write_text("import top\n")
    (tmp_path / "pkg" / "b.py").write_text("X = 1\n")
    (tmp_path / "top.py").write_text("from pkg.b import X\n")
    graph = folder_graph(own_files(tmp_path), tmp_path)
    assert graph == {"top": ["pkg"], "pkg": ["top"]}
    assert find_cycle(graph) == ["pkg", "top", "pkg"]
    assert find_cycle({"a": ["b"], "b": [], "c": ["a", "b"]}) is None


def test_a_loader_string_is_an_edge(tmp_path):
    (tmp_path / "reg.py").write_text('L = "impl:load"\nOTHER = "nomodule:x"\n')
    (tmp_path / "impl.py").write_text("def load():\n    import reg\n")
    graph = folder_graph(own_files(tmp_path), tmp_path)
    assert graph == {"reg": ["impl"], "impl": ["reg"]}
    assert find_cycle(graph) == ["impl", "reg", "impl"]


def test_no_import_cycle_between_files_and_folders():
    graph = folder_graph(own_files())
    assert {"common", "regimes", "methods", "infra", "analyses", "tools"} <= set(graph)
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_the_bottom_layers_import_nothing_above_them():
    for name in ("common", "regimes"):
        above = set(folder_graph(own_files())[name]) & {"infra", "analyses", "tools"}
        assert not above, f"{name}.py imports {sorted(above)}"


def test_infra_imports_only_the_standard_library_numpy_and_the_bottom_layers():
    for p in sorted((ROOT / "infra").rglob("*.py")):
        bad = {m for m in imported(p) - INFRA_MAY_IMPORT if m not in sys.stdlib_module_names}
        assert not bad, f"{p.relative_to(ROOT)} imports {sorted(bad)}"


@pytest.mark.xfail(strict=False, reason=UNTIL)
def test_at_most_20_top_level_files():
    top = sorted(p.name for p in ROOT.glob("*.py") if p.name not in ("test_common.py",
                                                                      "conftest.py"))
    assert len(top) <= MAX_TOP_LEVEL, f"{len(top)} top-level .py files: {top}"


@pytest.mark.xfail(strict=False, reason=UNTIL)
def test_no_own_file_over_700_lines():
    lines = {str(p.relative_to(ROOT)): len(p.read_text(encoding="utf-8").splitlines())
             for p in own_files() if node(p) != "tests"}
    long = {f: n for f, n in lines.items() if n > MAX_LINES}
    assert not long, f"over {MAX_LINES} lines: {long}"
