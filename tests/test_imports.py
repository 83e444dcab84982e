"""The repo's static import graph has no cycle.

Every top-level *.py, every *.py of a folder of modules (analyses/, tools/, infra/, v3/...)
and tests/*.py is parsed with ast. A top-level file is one node, a folder of modules one node
(its files together: a cycle between two folders, or between a folder and a top-level file,
is a cycle of the house even when no two files import each other). An edge a -> b is any
`import b`, `import b.x` or `from b import ...` of a repo module or folder b anywhere in a's file (at module level or inside a
function: a lazy import hides a cycle from the interpreter, not from the reader), and any
string constant "b:function" naming a repo module b (methods.PREDICTORS' loaders, imported
by name at run time: a loader's module must not import the registry). The layering this
keeps: responses.py imports nothing from the repo, regimes.py only responses.py and
regime_families/ (regime records too long for regimes.py, which import only responses.py),
common.py only regimes.py and responses.py,
methods.py only common.py, responses.py, infra/, v3's settings and, through its loader
strings, the modules holding the loaders (none of which imports methods); the README-block helpers are infra's
(infra/doc_blocks.py), the run declarations and recipes methods'. The folders (infra/,
analyses/, tools/) and their layering are tests/test_layout.py's. Only methods is
imported (to list its loaders).
"""
import ast
import re

from conftest import ROOT

LOADER = re.compile(r"([A-Za-z_]\w*)(?:\.\w+)*:[A-Za-z_]\w*")     # "module:function"


def folders(root=ROOT):
    """The folders of modules: every folder of the repo holding an __init__.py."""
    return sorted(p.parent for p in root.glob("*/__init__.py"))


def files(root=ROOT):
    return (sorted(root.glob("*.py")) + [f for d in folders(root) for f in sorted(d.glob("*.py"))]
            + sorted((root / "tests").glob("*.py")))


def node_of(path):
    """A file's node: its stem at the top level or in tests/, its folder's name in a folder
    of modules."""
    return path.stem if path.parent.name == "tests" or not (path.parent / "__init__.py").exists() \
        else path.parent.name


def imported(path):
    """The top-level names (first dotted part) a file imports, anywhere in it, or names as a
    "module:function" loader string. tests/test_layout.py reads the same."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            m = LOADER.fullmatch(node.value)
            if m:
                names.add(m.group(1))
    return names


def import_graph(paths):
    """{node: sorted repo nodes it imports} for the given files (node_of)."""
    nodes = {node_of(p) for p in paths}
    graph = {}
    for p in paths:
        me = node_of(p)
        graph[me] = sorted(set(graph.get(me, ())) | ((imported(p) & nodes) - {me}))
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


def test_a_folder_is_one_node(tmp_path):
    # top imports pkg.a, pkg.b imports top: no two files import each other, yet the house
    # has a cycle (the folder stands both above and below top.py)
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "__init__.py").write_text("")
    (tmp_path / "pkg" / "a.py").write_text("X = 1\n")
    (tmp_path / "pkg" / "b.py").write_text("import top\n")
    (tmp_path / "top.py").write_text("from pkg import a\n")
    graph = import_graph(files(tmp_path))
    assert graph == {"top": ["pkg"], "pkg": ["top"]}
    assert find_cycle(graph) in (["top", "pkg", "top"], ["pkg", "top", "pkg"])


def test_every_predictor_loader_is_an_edge():
    import methods
    graph = import_graph(files())
    for p in methods.PREDICTORS.values():
        assert p.loader.split(":")[0].split(".")[0] in graph["methods"], p


def test_no_import_cycle():
    graph = import_graph(files())
    assert {"common", "regimes", "methods", "report", "predict", "analyses", "tools",
            "infra"} <= set(graph)
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_the_bottom_layers():
    graph = import_graph(files())
    assert graph["regimes"] == ["regime_families", "responses"], graph["regimes"]
    assert graph["regime_families"] == ["responses"], graph["regime_families"]
    assert graph["responses"] == [], graph["responses"]
    assert graph["common"] == ["regimes", "responses"], graph["common"]
    # infra/ is machinery below every step: it may use the science core, nothing above it
    assert set(graph["infra"]) <= {"common", "regimes", "responses"}, graph["infra"]
    # common.py, responses.py, and the modules its PREDICTORS' loader strings name (none
    # imports methods)
    assert graph["methods"] == ["baseline_cv", "baseline_v2", "baseline_v3", "common", "infra",
                                "model", "responses", "v3"], graph["methods"]


def test_the_v3_package_imports_no_step_and_no_registry():
    # the loaders' module (baseline_v3.py) and the hybrid's step import the package, never
    # the other way round; v3/hybrid.py holds the hybrid's stages so that neither the loader
    # nor the package reaches methods.py (hybrid.py reads its default network from there)
    graph = import_graph(files())
    assert not {"baseline_v3", "hybrid", "methods", "predict"} & set(graph["v3"]), graph["v3"]
    # v3 starts from v1's mask and blob (v1.detect.make_mask, largest_blob): the one other
    # method the package reads, and v1 imports no step and no v3 in turn
    assert set(graph["v3"]) <= {"v1", "common", "regimes", "responses"}, graph["v3"]
    assert set(graph["v1"]) <= {"common", "infra", "regimes", "responses"}, graph["v1"]
    assert "v3" not in graph["baseline_cv"], graph["baseline_cv"]
    assert "v3" in graph["baseline_v3"] and "v3" in graph["hybrid"]


def _code_imports(code):
    """The modules a piece of Python source imports (dotted names), or None if it is not
    Python (a docstring, a message)."""
    try:
        tree = ast.parse(code)
    except SyntaxError:
        return None
    names = []
    for n in ast.walk(tree):
        if isinstance(n, ast.Import):
            names += [a.name for a in n.names]
        elif isinstance(n, ast.ImportFrom) and n.level == 0 and n.module:
            names.append(n.module)
            names += [f"{n.module}.{a.name}" for a in n.names
                      if (ROOT / n.module.replace(".", "/") / f"{a.name}.py").exists()]
    return names


def _resolves(name):
    """A repo module by its file (top level or in a folder of modules), anything else by
    its top-level package being importable."""
    import importlib.util
    first = name.split(".")[0]
    if (ROOT / f"{first}.py").exists() or (ROOT / first / "__init__.py").exists():
        path = ROOT / name.replace(".", "/")
        return path.with_suffix(".py").exists() or (path / "__init__.py").exists()
    return importlib.util.find_spec(first) is not None


def code_strings():
    """(where, code) for every piece of Python the repo runs as text: `python -c "..."` in
    its shell scripts, and each string constant of its .py files that parses as Python and
    imports something (a child process's program, run with -c); tests/ aside. An import in such a string
    is invisible to the import graph and to an import of the file."""
    out = []
    for sh in [*ROOT.glob("*.sh"), ROOT / ".ci" / "run"]:
        for m in re.finditer(r'python3? -c "([^"]*)"', sh.read_text()):
            out.append((sh.name, m.group(1)))
    for p in files():
        if p.parent.name == "tests":       # the tests' strings are fixtures' made-up modules
            continue
        for n in ast.walk(ast.parse(p.read_text(), str(p))):
            if isinstance(n, ast.Constant) and isinstance(n.value, str) and \
                    re.search(r"(?m)^\s*(import|from) \w", n.value) and "\n" in n.value.strip() \
                    or isinstance(n, ast.Constant) and isinstance(n.value, str) and \
                    re.match(r"(import|from) \w[\w.]*( import|[,;\s])", n.value):
                out.append((str(p.relative_to(ROOT)), n.value))
    return out


def test_code_run_as_text_imports_modules_that_exist():
    """A module moved to a folder must be renamed in the code strings too: `python -c
    "import robustness"` in a shell script, or a child's program in tools/other_cpu.py."""
    strings = code_strings()
    assert any(w == "reproduce.sh" for w, _ in strings) and \
        any(w == "tools/other_cpu.py" for w, _ in strings), "the scan found no code strings"
    bad = []
    for where, code in strings:
        for name in _code_imports(code) or ():
            if not _resolves(name):
                bad.append(f"{where}: imports {name}")
    assert not bad, bad


def test_a_moved_module_in_a_code_string_fails(tmp_path):
    assert _code_imports("import sys, robustness; robustness.columns()") == ["sys", "robustness"]
    assert not _resolves("robustness") and _resolves("analyses.robustness")
    assert _code_imports("from analyses import robustness") == ["analyses", "analyses.robustness"]
    assert _code_imports("a message, not code") is None


# --- scripts import modules, never other scripts ----------------------------------------------
# A script is a repo file with a main run as a step, analysis or tool: a module-level
# `if __name__ == "__main__":`. These two have one and are modules all the same: their main
# only shows what the module holds, and the repo imports them for what they hold.
MODULES_WITH_A_MAIN = {
    "methods": "the registry; `python methods.py` lists its methods and steps",
    "model": "the networks; `python model.py` prints each head's parameter count",
}
# (importer, script) -> why the import stays. An analysis's hold-out or checker re-runs that
# analysis's own scoring (its check(), summarise(), constants) on other data or on its
# tracked output: the analysis is the subject, not a library to be moved out of it.
SCRIPT_IMPORTS_KEPT = {
    ("analyses.detection_holdout", "analyses.detection"):
        "the hold-out re-scores detection's rows (score_rows, POSITIVE/NEGATIVE) on a fresh set",
    ("analyses.holdout", "analyses.robustness"):
        "the hold-out re-runs robustness's score() on a fresh set",
    ("analyses.renderer_holdout", "analyses.renderers"):
        "the hold-outs show renderers' rows (rows) on fresh path-traced sets",
    ("tools.analysis_checks", "analyses.camera_check"): "re-checks the analysis with its own code",
    ("tools.analysis_checks", "analyses.detection"): "re-checks the analysis with its own code",
    ("tools.analysis_checks", "analyses.detection_holdout"): "re-checks the analysis with its own code",
    ("tools.analysis_checks", "analyses.gamma_check"): "re-checks the analysis with its own code",
    ("tools.analysis_checks", "analyses.pbr_breakdown"): "re-checks the analysis with its own code",
    ("tools.analysis_checks", "augment"):
        "re-checks out/augment.json with the analysis's own scoring (runs, summarise, default_rule)",
    ("tools.check_claims", "analyses.detection"): "tier 2 runs the analysis's check()",
    ("tools.check_claims", "analyses.renderer_holdout"): "tier 2 runs the analysis's check()",
    ("tools.check_claims", "analyses.renderers"): "tier 2 runs the analysis's check()",
    ("tools.other_cpu", "analyses.renderer_holdout"): "re-runs the analysis's check() on another CPU",
    # not moved yet: each wants a home the layout has no room for
    ("plot_results", "report"):
        "report.load_runs (with _read_run, METRIC_KEYS, _bad) reads the registered runs; its home by "
        "subject, methods.py, would pass 700 lines, and the one new top-level module is photometric.py",
    ("analyses.v3_residuals", "gen_dataset"):
        "gen_dataset.Scene is the MuJoCo renderer (MUJOCO_GL set before the import), the step's "
        "core, used by the tests too: its own module would be a new top-level file or package",
}


def _is_script(path):
    return any(isinstance(n, ast.If) and isinstance(n.test, ast.Compare)
               and isinstance(n.test.left, ast.Name) and n.test.left.id == "__name__"
               and any(isinstance(c, ast.Constant) and c.value == "__main__"
                       for c in n.test.comparators)
               for n in ast.parse(path.read_text(), str(path)).body)


def _dotted(path, root):
    return ".".join(path.relative_to(root).with_suffix("").parts)


def _is_test(path, root):
    return path.parent == root / "tests" or path.name.startswith("test_") or path.name == "conftest.py"


def script_imports(root=ROOT, modules_with_a_main=MODULES_WITH_A_MAIN):
    """{(importer, script)} for every import (at module level or in a function) of a script
    by another repo file, test files aside (tests/, test_common.py, conftest.py: a test runs a
    script's functions on purpose). `from pkg import mod` imports pkg.mod."""
    paths = files(root)
    scripts = {_dotted(p, root) for p in paths
               if not _is_test(p, root) and _is_script(p)} - set(modules_with_a_main)
    found = set()
    for p in paths:
        if _is_test(p, root):
            continue
        me = _dotted(p, root)
        for n in ast.walk(ast.parse(p.read_text(), str(p))):
            names = []
            if isinstance(n, ast.Import):
                names = [a.name for a in n.names]
            elif isinstance(n, ast.ImportFrom) and n.level == 0 and n.module:
                names = [n.module] + [f"{n.module}.{a.name}" for a in n.names]
            found |= {(me, nm) for nm in names if nm in scripts and nm != me}
    return found


def test_script_imports_finds_one(tmp_path):
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "__init__.py").write_text("")
    (tmp_path / "pkg" / "step.py").write_text('def main():\n    pass\n\n\nif __name__ == "__main__":\n    main()\n')
    (tmp_path / "pkg" / "lib.py").write_text("X = 1\n")
    (tmp_path / "tests").mkdir()
    (tmp_path / "tests" / "test_x.py").write_text("from pkg import step\n")
    (tmp_path / "a.py").write_text('from pkg import lib, step\n\nif __name__ == "__main__":\n    pass\n')
    (tmp_path / "b.py").write_text("def f():\n    import a\n")
    (tmp_path / "cli.py").write_text('if __name__ == "__main__":\n    pass\n')
    (tmp_path / "c.py").write_text("import cli\n")
    assert script_imports(tmp_path, {"cli": "a module"}) == {("a", "pkg.step"), ("b", "a")}


def test_scripts_import_modules_never_other_scripts():
    """A function two scripts share lives in a module both import (photometric.py,
    v1/detect.py, image_inputs.py, model.py...); the imports that stay are
    SCRIPT_IMPORTS_KEPT's, each with its reason, and an entry no longer needed fails too."""
    found = script_imports()
    new = sorted(found - set(SCRIPT_IMPORTS_KEPT))
    assert not new, "a script imports another script (move what it uses to a module): " + \
        ", ".join(f"{a} -> {b}" for a, b in new)
    stale = sorted(set(SCRIPT_IMPORTS_KEPT) - found)
    assert not stale, f"SCRIPT_IMPORTS_KEPT lists imports that are gone: {stale}"
    for m in MODULES_WITH_A_MAIN:
        assert _is_script(ROOT / f"{m}.py"), f"{m}.py has no main: drop it from MODULES_WITH_A_MAIN"
