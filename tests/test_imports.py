"""The repo's static import graph has no cycle.

Every top-level *.py and tests/*.py is parsed with ast; an edge a -> b is any `import b` or
`from b import ...` of a repo module b anywhere in a's file (at module level or inside a
function: a lazy import hides a cycle from the interpreter, not from the reader), and any
string constant "b:function" naming a repo module b (methods.PREDICTORS' loaders, imported
by name at run time: a loader's module must not import the registry). The layering this
keeps: regimes.py and responses.py import nothing from the repo, common.py only those two,
methods.py only common.py, responses.py and, through its loader strings, the modules holding
the loaders (none of which imports methods); the README-block helpers are infra's
(infra/doc_blocks.py), the run declarations and recipes methods'. The folders (infra/,
analyses/, tools/) and their layering are tests/test_layout.py's. ~1 s; only methods is
imported (to list its loaders).
"""
import ast
import re

from conftest import ROOT

LOADER = re.compile(r"([A-Za-z_]\w*):[A-Za-z_]\w*")     # "module:function"


def files():
    return sorted(ROOT.glob("*.py")) + sorted((ROOT / "tests").glob("*.py"))


def import_graph(paths):
    """{module: sorted repo modules it imports} for the given files."""
    mods = {p.stem for p in paths}
    graph = {}
    for p in paths:
        deps = set()
        for node in ast.walk(ast.parse(p.read_text(), str(p))):
            if isinstance(node, ast.Import):
                deps |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                deps.add(node.module.split(".")[0])
            elif isinstance(node, ast.Constant) and isinstance(node.value, str):
                m = LOADER.fullmatch(node.value)
                if m:
                    deps.add(m.group(1))
        graph[p.stem] = sorted((deps & mods) - {p.stem})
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
    assert {"common", "regimes", "methods", "report", "predict"} <= set(graph)
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_the_bottom_layers():
    graph = import_graph(files())
    assert graph["regimes"] == [], graph["regimes"]
    assert graph["responses"] == [], graph["responses"]
    assert graph["common"] == ["regimes", "responses"], graph["common"]
    # common.py, responses.py, and the modules its PREDICTORS' loader strings name (none
    # imports methods)
    assert graph["methods"] == ["baseline_cv", "baseline_v2", "baseline_v3", "common",
                                "model", "responses"], graph["methods"]
