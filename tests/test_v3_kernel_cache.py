"""numba's cache of v3's kernels is dropped whenever any source file of the package changes
(a kernel calling another module's kernel is cached with the callee frozen in), and kept
while none does. On a copy of the package's layout in a temporary folder."""
import subprocess
import sys

from conftest import ROOT
from v3.kernel_cache import STAMP, drop_stale_kernels, sources_digest


def _package(tmp_path):
    pkg = tmp_path / "pkg"
    (pkg / "__pycache__").mkdir(parents=True)
    (pkg / "profile.py").write_text("A = 1\n")
    (pkg / "search.py").write_text("from pkg.profile import A\n")
    return pkg


def _kernels(pkg):
    for name in ("search._fit_nb-10.py311.nbi", "search._fit_nb-10.py311.1.nbc"):
        (pkg / "__pycache__" / name).write_bytes(b"machine code")
    return sorted(p.name for p in (pkg / "__pycache__").glob("*.nb?"))


def test_an_edit_to_a_callee_module_drops_the_callers_kernels(tmp_path):
    pkg = _package(tmp_path)
    _kernels(pkg)
    assert drop_stale_kernels(pkg)              # no stamp: made from unknown sources
    assert not list((pkg / "__pycache__").glob("*.nb?"))
    assert (pkg / "__pycache__" / STAMP).read_text() == sources_digest(pkg)
    kept = _kernels(pkg)
    assert not drop_stale_kernels(pkg)          # sources unchanged: the kernels stay
    assert sorted(p.name for p in (pkg / "__pycache__").glob("*.nb?")) == kept
    (pkg / "profile.py").write_text("A = 2\n")  # only the callee's file changes
    assert drop_stale_kernels(pkg)
    assert not list((pkg / "__pycache__").glob("*.nb?"))


def test_importing_v3_records_its_sources():
    subprocess.run([sys.executable, "-c", "import v3"], cwd=ROOT, check=True)
    stamp = ROOT / "v3" / "__pycache__" / STAMP
    assert stamp.read_text() == sources_digest(ROOT / "v3")
