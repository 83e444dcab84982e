"""The repo's static import graph has no cycle.

Every top-level *.py, tests/*.py and the package v3's files are parsed with ast; an edge
a -> b is any `import b` or `from b import ...` of a repo module b anywhere in a's file (at
module level or inside a function: a lazy import hides a cycle from the interpreter, not
from the reader), and any string constant "b:function" naming a repo module b
(methods.PREDICTORS' loaders, imported by name at run time: a loader's module must not
import the registry). A package's module is named in full (v3.fit); importing it is an edge
to it and to the package (v3), and `from v3 import fit` is an edge to v3.fit. The layering this
keeps: regimes.py imports nothing from the repo, common.py only regimes.py, methods.py only
common.py and, through its loader strings, the modules holding the loaders (none of which
imports methods); the README-block helpers are common's, the run declarations and recipes
methods'. ~1 s; only methods is imported (to list its loaders).
"""
import ast
import re

from conftest import ROOT

LOADER = re.compile(r"([A-Za-z_][\w.]*):[A-Za-z_]\w*")     # "module:function"


def files():
    return (sorted(ROOT.glob("*.py")) + sorted((ROOT / "tests").glob("*.py"))
            + sorted((ROOT / "v3").glob("*.py")))


def module_name(p):
    """A file's module name: its stem, or package.stem for a file of a package (v3/fit.py:
    v3.fit; its __init__.py: v3)."""
    if not (p.parent / "__init__.py").exists():
        return p.stem
    return p.parent.name if p.stem == "__init__" else f"{p.parent.name}.{p.stem}"


def prefixes(name):
    """a.b.c -> {a, a.b, a.b.c}: importing a package's module runs the package first."""
    parts = name.split(".")
    return {".".join(parts[:k]) for k in range(1, len(parts) + 1)}


def import_graph(paths):
    """{module: sorted repo modules it imports} for the given files."""
    mods = {module_name(p) for p in paths}
    graph = {}
    for p in paths:
        deps = set()
        for node in ast.walk(ast.parse(p.read_text(), str(p))):
            if isinstance(node, ast.Import):
                for a in node.names:
                    deps |= prefixes(a.name)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                deps |= prefixes(node.module) | {f"{node.module}.{a.name}" for a in node.names}
            elif isinstance(node, ast.Constant) and isinstance(node.value, str):
                m = LOADER.fullmatch(node.value)
                if m:
                    deps |= prefixes(m.group(1))
        name = module_name(p)
        graph[name] = sorted((deps & mods) - {name})
    return graph


def find_cycle(graph):
    """One cycle as [a, b, ..., a], or None (iterative depth-first search)."""
    state = {}                      # 1 = on the current path, 2 = done
    for start in graph:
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


def test_find_cycle_finds_one():
    assert find_cycle({"a": ["b"], "b": ["c"], "c": ["a"], "d": []}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": ["b"], "b": [], "c": ["a", "b"]}) is None


def test_loader_strings_are_edges(tmp_path):
    (tmp_path / "reg.py").write_text('L = "impl:load"\nOTHER = "nomodule:x"\n')
    (tmp_path / "impl.py").write_text("def load():\n    import reg\n")
    graph = import_graph([tmp_path / "reg.py", tmp_path / "impl.py"])
    assert graph == {"reg": ["impl"], "impl": ["reg"]}
    assert find_cycle(graph) == ["reg", "impl", "reg"]


def test_every_predictor_loader_is_an_edge():
    import methods
    graph = import_graph(files())
    for p in methods.PREDICTORS.values():
        assert p.loader.split(":")[0] in graph["methods"], p


def test_no_import_cycle():
    graph = import_graph(files())
    assert {"common", "regimes", "methods", "report", "ablation"} <= set(graph)
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_the_bottom_layers():
    graph = import_graph(files())
    assert graph["regimes"] == [], graph["regimes"]
    assert graph["common"] == ["regimes"], graph["common"]
    # common.py, and the modules its PREDICTORS' loader strings name (none imports methods)
    assert graph["methods"] == ["baseline_cv", "baseline_v2", "baseline_v3", "common",
                                "model"], graph["methods"]


def test_the_v3_package_imports_no_step_and_no_registry():
    # the loaders' module (baseline_v3.py) and the hybrid's step import the package, never
    # the other way round; v3.hybrid holds the hybrid's stages so that neither the loader
    # nor the package reaches methods.py (hybrid.py reads its default network from there)
    graph = import_graph(files())
    package = {m for m in graph if m == "v3" or m.startswith("v3.")}
    assert {"v3", "v3.fit", "v3.hybrid", "v3.settings"} <= package
    for m in package:
        assert not {"baseline_v3", "hybrid", "methods", "predict"} & set(graph[m]), (m, graph[m])
    assert "v3.hybrid" in graph["baseline_v3"] and "v3.hybrid" in graph["hybrid"]
