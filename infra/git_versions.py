"""An earlier commit's version of a repo module, imported beside the current one (old v3
against new, side by side: analyses/bench_v3.py, analyses/v3_profile.py).
"""
import re
import sys
import types
from pathlib import Path

from common import ROOT, UserError
from infra.files import TEXT_ENCODING, write_text_atomic


def module_at_commit(name, commit, root=ROOT):
    """Import repo module `name` (e.g. "baseline_v3") as a commit held it, under the new
    module name `<name>_<commit[:8]>`, from `git show` written once to
    __pycache__/at_<commit>/ (git-ignored; kept, so that numba's on-disk cache of that copy's
    kernels is reused by the next process instead of compiled cold again; its own imports
    resolve to the current tree). Returns (module, the full commit hash). A commit git
    cannot read (no git, a shallow clone without it) is a one-line UserError."""
    import importlib.util
    import subprocess
    try:
        full = subprocess.run(["git", "rev-parse", "--verify", f"{commit}^{{commit}}"], cwd=root,
                              capture_output=True, text=True, check=True).stdout.strip()
        src = subprocess.run(["git", "show", f"{full}:{name}.py"], cwd=root,
                             capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError) as e:
        why = " ".join(str(getattr(e, "stderr", "") or e).split())
        raise UserError(f"cannot read {name}.py at commit {commit!r} from git ({why}; a shallow "
                        f"clone needs `git fetch --unshallow`)") from None
    alias = f"{name}_{full[:8]}"
    src = _through_moved_common(src)
    if alias in sys.modules:
        return sys.modules[alias], full
    folder = Path(root) / "__pycache__" / f"at_{full}"
    path = folder / f"{alias}.py"
    if not path.exists() or path.read_text(**TEXT_ENCODING) != src:
        folder.mkdir(parents=True, exist_ok=True)
        write_text_atomic(path, src)
    spec = importlib.util.spec_from_file_location(alias, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[alias] = mod
    spec.loader.exec_module(mod)
    return mod, full


# Modules that took over helpers common.py once held (the restructure moved the build
# machinery out of the science core). An old module's `from common import run_main` must
# still find it: the helper moved, its code did not change.
MOVED_FROM_COMMON = ("infra.files", "infra.processes", "infra.machine", "infra.stamps",
                     "infra.quick_sample", "infra.doc_blocks")
_COMMON_THEN = "_common_with_moved_helpers"


def _through_moved_common(src):
    """An old module's source with its imports of common.py pointed at common.py plus the
    helpers since moved out of it (MOVED_FROM_COMMON), so it imports as it did then."""
    if _COMMON_THEN not in sys.modules:
        import importlib
        import common
        shim = types.ModuleType(_COMMON_THEN, "common.py and the helpers moved out of it")
        for mod in reversed(MOVED_FROM_COMMON):
            shim.__dict__.update({k: v for k, v in vars(importlib.import_module(mod)).items()
                                  if not k.startswith("__")})
        shim.__dict__.update({k: v for k, v in vars(common).items() if not k.startswith("__")})
        sys.modules[_COMMON_THEN] = shim
    src = re.sub(r"(?m)^(\s*)from common import", rf"\1from {_COMMON_THEN} import", src)
    return re.sub(r"(?m)^(\s*)import common as (\w+)", rf"\1import {_COMMON_THEN} as \2", src)
