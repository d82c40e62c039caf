"""railgym: wheel-rail re-adhesion control environments with an EKF in the observation pipeline.

Implements the traction system of M. Moradi and R. Havangi, "Estimation of Wheel-Rail Adhesion Force Using
Traction System Behavior": induction motor in the (alpha, beta) frame, gearbox, wheelset, Polach contact,
changing rail conditions, EKF/UKF estimators, and Gymnasium environments around them. How railgym resolves
the paper's inconsistencies is in the documentation's design page (docs/design.md).

Importing railgym registers ``railgym/ReAdhesion-v0`` and points numba's on-disk cache at a folder keyed on
railgym's source (:mod:`railgym._numba_cache`).
"""

from railgym import _numba_cache

_numba_cache.configure()  # before any kernel is defined: the cache folder is keyed on railgym's source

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
