"""numba's on-disk cache for railgym: a folder keyed on railgym's source, and a first-run notice.

numba keys a cached kernel on its own source file only, so a compiled caller (the env's step kernel) would
keep running stale code after a kernel it calls (in ``plant.py``, ``drive.py``, ...) changed. Pointing the
cache at a folder named by a hash of all of railgym's source makes any edit, and any new install, a fresh
compile. A ``NUMBA_CACHE_DIR`` set by the user wins.

Compiling every kernel takes about half a minute on a 2-vCPU x86_64 VM; loading them from the cache takes a
fraction of a second. :func:`first_run_notice` tells the user when the compile is about to happen.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path
from typing import TextIO

NOTICE = "railgym: compiling kernels (about 30 s, once per install)"
PACKAGE_ROOT = Path(__file__).resolve().parent
_notified = False


def source_key(root: Path = PACKAGE_ROOT) -> str:
    """A 16-hex-digit hash of every ``*.py`` file under ``root`` (relative paths and contents)."""
    h = hashlib.sha1()
    for path in sorted(Path(root).rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def keyed_cache_dir(root: Path = PACKAGE_ROOT) -> Path:
    """``$XDG_CACHE_HOME/railgym/numba/<source key>`` (``~/.cache`` when ``XDG_CACHE_HOME`` is unset)."""
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "railgym" / "numba" / source_key(root)


def configure() -> None:
    """Point ``numba.config.CACHE_DIR`` at :func:`keyed_cache_dir`, unless ``NUMBA_CACHE_DIR`` is set.

    Called when railgym is imported, before any of its kernels is defined.
    """
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    import numba

    numba.config.CACHE_DIR = str(keyed_cache_dir())


def cache_dir() -> Path:
    """The folder numba caches railgym's kernels in."""
    import numba

    return Path(numba.config.CACHE_DIR) if numba.config.CACHE_DIR else keyed_cache_dir()


def has_compiled_kernels(path: Path | None = None) -> bool:
    """Whether ``path`` (default :func:`cache_dir`) holds at least one compiled kernel (a ``*.nbc`` file)."""
    path = cache_dir() if path is None else Path(path)
    return path.is_dir() and next(path.rglob("*.nbc"), None) is not None


def first_run_notice(stream: TextIO | None = None) -> bool:
    """Print :data:`NOTICE` as one line on ``stream`` (default standard error) if the cache holds no compiled
    kernel yet; the cache is looked at once per process. Returns whether it printed.

    Call it right before the first call of a compiled kernel (creating an env, a benchmark run).
    """
    global _notified
    if _notified:  # the cache is looked at once per process (envs are created often)
        return False
    _notified = True
    if has_compiled_kernels():
        return False
    out = sys.stderr if stream is None else stream
    print(NOTICE, file=out, flush=True)
    return True
