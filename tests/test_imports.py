"""The repo's static import graph has no cycle.

Every top-level *.py and tests/*.py is parsed with ast; an edge a -> b is any `import b` or
`from b import ...` of a repo module b anywhere in a's file (at module level or inside a
function: a lazy import hides a cycle from the interpreter, not from the reader). The
layering this keeps: regimes.py imports nothing from the repo, common.py only regimes.py,
methods.py only common.py; the README-block helpers are common's, the run declarations and
recipes methods'. < 1 s, no imports executed.
"""
import ast

from conftest import ROOT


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


def test_no_import_cycle():
    graph = import_graph(files())
    assert {"common", "regimes", "methods", "report", "ablation"} <= set(graph)
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_the_bottom_layers():
    graph = import_graph(files())
    assert graph["regimes"] == [], graph["regimes"]
    assert graph["common"] == ["regimes"], graph["common"]
    assert graph["methods"] == ["common"], graph["methods"]
