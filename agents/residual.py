"""Residual RL on top of a classic re-adhesion controller.

The action of ``railgym/ReAdhesion-v0`` spans the drive's whole torque range (+-3.6 kN m on
``traction``), while on very-low rail the usable torque is about 150 N m (4 % of it): a Gaussian policy
explores by slipping the wheel. A residual policy instead corrects a base controller multiplicatively,

    a = clip(a_base (1 + scale * a_res), -1, 1),      a_res in [-1, 1],

so its correction scales with the operating point on every rail, and an untrained policy (a_res = 0) is
the base controller. The policy observes the env's observation and the base controller's action.
``ResidualVecEnv`` wraps an SB3 ``VecEnv`` for training (train.py's ``residual`` hyperparameter);
``ResidualPolicy`` is the same composition behind the predictor protocol for evaluation.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnvWrapper


def combine(base_action: np.ndarray, residual: np.ndarray, scale: float) -> np.ndarray:
    """The applied action ``clip(a_base (1 + scale a_res), -1, 1)`` (arrays of shape (n, 1))."""
    res = np.clip(np.asarray(residual, dtype=np.float64), -1.0, 1.0)
    return np.clip(np.asarray(base_action, dtype=np.float64) * (1.0 + scale * res), -1.0, 1.0).astype(np.float32)


def augment(obs: np.ndarray, base_action: np.ndarray) -> np.ndarray:
    """The residual policy's observation: the env's observation and the base action."""
    return np.concatenate([np.atleast_2d(obs), np.asarray(base_action, dtype=np.float32).reshape(-1, 1)],
                          axis=1).astype(np.float32)


def check_scale(scale: float) -> float:
    scale = float(scale)
    if not 0.0 < scale <= 1.0:
        raise ValueError(f"residual scale must be in (0, 1], got {scale}")
    return scale


class ResidualVecEnv(VecEnvWrapper):
    """SB3 ``VecEnv`` wrapper: the agent's action is the residual on ``base``'s action."""

    def __init__(self, venv, base, scale: float):
        self.base = base
        self.scale = check_scale(scale)
        obs_space = venv.observation_space
        low = np.concatenate([obs_space.low, [-1.0]]).astype(np.float32)
        high = np.concatenate([obs_space.high, [1.0]]).astype(np.float32)
        super().__init__(venv, observation_space=spaces.Box(low, high, dtype=np.float32),
                         action_space=spaces.Box(-1.0, 1.0, (1,), np.float32))
        self._state = None
        self._base_action = np.zeros((venv.num_envs, 1), dtype=np.float32)

    def reset(self):
        obs = self.venv.reset()
        start = np.ones(self.num_envs, dtype=bool)
        self._base_action, self._state = self.base.predict(obs, state=None, episode_start=start)
        return augment(obs, self._base_action)

    def step_async(self, actions: np.ndarray) -> None:
        self.venv.step_async(combine(self._base_action, np.asarray(actions).reshape(-1, 1), self.scale))

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        last = self._base_action
        for i in np.flatnonzero(dones):
            if "terminal_observation" in infos[i]:
                infos[i]["terminal_observation"] = augment(infos[i]["terminal_observation"][None], last[i])[0]
        # After an autoreset obs is the new episode's first observation: restart the base controller there.
        self._base_action, self._state = self.base.predict(obs, state=self._state, episode_start=dones)
        return augment(obs, self._base_action), rewards, dones, infos


class ResidualPolicy:
    """A trained residual policy + its base controller, behind the predictor protocol."""

    def __init__(self, base, policy, scale: float, name: str = "rl"):
        self.base = base
        self.policy = policy
        self.scale = check_scale(scale)
        self.name = name

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        obs = np.atleast_2d(np.asarray(obs, dtype=np.float32))
        base_state, pol_state = (None, None) if state is None else state
        base_action, base_state = self.base.predict(obs, state=base_state, episode_start=episode_start)
        res, pol_state = self.policy.predict(augment(obs, base_action), state=pol_state,
                                             episode_start=episode_start, deterministic=deterministic)
        return combine(base_action, res, self.scale), (base_state, pol_state)
