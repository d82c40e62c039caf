"""railgym: wheel-rail re-adhesion control environments with an EKF in the observation pipeline.

Implements the traction system of Moradi & Havangi, "Estimation of Wheel-Rail Adhesion Force Using
Traction System Behavior" (see README): induction motor (alpha, beta), gearbox, wheelset, Polach contact,
changing rail conditions, EKF/UKF estimators, and Gymnasium environments around them.

Importing railgym registers ``railgym/ReAdhesion-v0``.
"""

from gymnasium.envs.registration import register, registry

from railgym.scenarios import list_scenarios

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
