"""railgym: wheel-rail re-adhesion control environments with an EKF in the observation pipeline.

Implements the traction system of Moradi & Havangi, "Estimation of Wheel-Rail Adhesion Force Using
Traction System Behavior" (see README): induction motor (alpha, beta), gearbox, wheelset, Polach contact,
changing rail conditions, EKF/UKF estimators, and Gymnasium environments around them.

Importing railgym registers ``railgym/ReAdhesion-v0``.
"""

import hashlib
import os
from pathlib import Path


def _source_keyed_numba_cache() -> None:
    """Point numba's on-disk cache at a folder keyed on a hash of railgym's source.

    numba keys a cached kernel on its own file only, so a compiled caller (the env pipeline) would keep
    running stale physics after a kernel it calls (in plant.py, drive.py, ...) changes. Keying the cache
    folder on all of railgym's source makes any edit a fresh compile. A user's NUMBA_CACHE_DIR wins.
    """
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    import numba

    root = Path(__file__).resolve().parent
    h = hashlib.sha1()
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "railgym" / "numba"
    numba.config.CACHE_DIR = str(base / h.hexdigest()[:16])


_source_keyed_numba_cache()

from gymnasium.envs.registration import register, registry  # noqa: E402

from railgym.scenarios import list_scenarios  # noqa: E402

__version__ = "0.1.0"
ENV_ID = "railgym/ReAdhesion-v0"

if ENV_ID not in registry:
    # No max_episode_steps: the episode length is the scenario's duration / control_period, enforced by
    # the env itself (see the env's "Episode End").
    register(
        id=ENV_ID,
        entry_point="railgym.envs.readhesion:ReAdhesionEnv",
        vector_entry_point="railgym.envs.vector:ReAdhesionVectorEnv",
        disable_env_checker=False,
    )

__all__ = ["ENV_ID", "list_scenarios", "__version__"]
