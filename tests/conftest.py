"""Test-session set-up shared by the whole suite.

numba's on-disk cache (``cache=True``) is keyed on each function's own source file, so a compiled caller
(e.g. ``simulation.run_torque_drive_kernel``) is *not* recompiled when a kernel it calls changes in another
file (``plant.py``, ``drive.py``): the tests would silently run stale physics. The suite therefore uses a
cache directory keyed on a hash of every ``railgym`` source file; an edit anywhere means a fresh compile.
An explicitly set ``NUMBA_CACHE_DIR`` is respected. This must run before numba is imported.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

_ROOT = Path(__file__).resolve().parents[1]


def _source_hash() -> str:
    h = hashlib.sha1()
    for path in sorted((_ROOT / "railgym").rglob("*.py")):
        h.update(str(path.relative_to(_ROOT)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


os.environ.setdefault("NUMBA_CACHE_DIR", str(_ROOT / ".pytest_cache" / "numba" / _source_hash()))
