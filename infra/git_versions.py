"""An earlier commit's version of a repo module, imported beside the current one (old v3
against new, side by side: analyses/bench_v3.py, analyses/v3_profile.py).
"""
import sys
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
