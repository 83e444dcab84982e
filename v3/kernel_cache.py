"""numba's on-disk kernel cache, kept true to the package's sources.

numba (`@njit(cache=True)`) keys a cached kernel by the file that defines it, and checks only
that file's time stamp and size. A kernel that calls a kernel of another module (the shadow
search in search.py calls gauss_newton's solve and profile's edge coverage; shadow.py inlines
profile's knot and reads its constants) is frozen with the callee as it was when compiled:
edit profile.py and search.py's cached machine code still runs the old profile, silently.
So the whole package is one unit: one digest over every source file of v3/, and when it
changes, every cached kernel of the package is dropped (each is compiled again on first use,
~1 min). This module imports neither numba nor the rest of v3: v3/__init__.py calls it
before any kernel is defined.
"""
import hashlib
import os
from pathlib import Path

STAMP = "kernels.sources.sha256"


def sources_digest(folder):
    """sha256 over the package's .py files, by name then bytes."""
    h = hashlib.sha256()
    for p in sorted(Path(folder).glob("*.py")):
        h.update(p.name.encode() + b"\0" + p.read_bytes())
    return h.hexdigest()


def drop_stale_kernels(folder=Path(__file__).resolve().parent):
    """Delete the package's cached kernels (__pycache__/*.nbi, *.nbc) unless they were made
    from the sources as they are now (the stamp beside them holds their digest); record the
    current digest. Returns True when it dropped them. An unwritable folder (a read-only
    install) is left alone: numba then cannot cache there either."""
    cache = Path(folder) / "__pycache__"
    digest = sources_digest(folder)
    stamp = cache / STAMP
    try:
        if stamp.read_text() == digest:
            return False
    except OSError:
        pass
    try:
        cache.mkdir(exist_ok=True)
        for f in [*cache.glob("*.nbi"), *cache.glob("*.nbc")]:
            f.unlink(missing_ok=True)
        tmp = cache / f"{STAMP}.{os.getpid()}.tmp"
        tmp.write_text(digest)
        os.replace(tmp, stamp)
    except OSError:
        return False
    return True
