"""A stable-baselines3 ``VecEnv`` over the batched :class:`railgym.envs.core.EnvCore`.

SB3 trains on its own ``VecEnv`` interface (same-step autoreset with ``info["terminal_observation"]``),
not on Gymnasium's ``VectorEnv``. ``RailVecEnv`` gives SB3 the native batched kernel directly, so N axles
cost one compiled call per step instead of N Python envs. Sub-env ``i`` seeded with ``s`` follows the
same streams as ``ReAdhesionEnv`` reset with ``s + i`` (tests/envs/test_sb3_vec.py). Wrap it in SB3's
``VecMonitor`` for episode statistics (train.py does).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from railgym._validation import check_int
from railgym.envs.core import OBS_CLIP, EnvCore, Nameplate, as_actions
from railgym.envs.readhesion import make_config, spawn_rngs


class RailVecEnv(VecEnv):
    """``RailVecEnv(num_envs, **env_options)``: the options of ``railgym/ReAdhesion-v0``."""

    def __init__(self, num_envs: int = 1, parallel: bool = False, **kwargs):
        num_envs = check_int("RailVecEnv", "num_envs", num_envs, 1, 1 << 20)
        self.config = make_config(kwargs)
        self.core = EnvCore(num_envs, self.config, parallel=parallel)
        dim = self.core.obs_dim_base * self.config.history
        obs_space = spaces.Box(-OBS_CLIP, OBS_CLIP, (dim,), np.float32)
        act_space = spaces.Box(*self.core.action_bounds, (1,), np.float32)
        self.render_mode = None
        super().__init__(num_envs, obs_space, act_space)
        self._np_randoms = [seeding.np_random(None)[0] for _ in range(num_envs)]
        self._sensor_rngs: list = [None] * num_envs
        self._pending_seeds: list = [None] * num_envs
        self._actions = np.zeros((num_envs, 1))

    @property
    def nameplate(self) -> Nameplate:
        """The drive's and the env's constants a controller may use (:class:`railgym.envs.core.Nameplate`)."""
        return self.core.nameplate

    # --- SB3 VecEnv API ------------------------------------------------------------------------------
    def seed(self, seed: int | None = None):
        self._pending_seeds = [None if seed is None else seed + i for i in range(self.num_envs)]
        return self._pending_seeds

    def seed_each(self, seeds) -> list:
        """Seed sub-env ``i`` with ``seeds[i]`` at its next reset (``seed(s)`` seeds it with ``s + i``); paired
        sub-envs given one seed run the same scenario and sensor noise."""
        seeds = list(seeds)
        if len(seeds) != self.num_envs:
            raise ValueError(f"RailVecEnv.seed_each: seeds must have one entry per sub-env ({self.num_envs}), "
                             f"got {len(seeds)}")
        self._pending_seeds = [check_int("RailVecEnv.seed_each", f"seeds[{i}]", s, 0, 2**63 - 1)
                               for i, s in enumerate(seeds)]
        return list(self._pending_seeds)

    def _reset_index(self, i: int) -> None:
        seed = self._pending_seeds[i]
        if seed is not None:
            self._np_randoms[i], _ = seeding.np_random(seed)
            self._pending_seeds[i] = None
        scen_rng, self._sensor_rngs[i] = spawn_rngs(self._np_randoms[i])
        self.core.reset_one(i, scen_rng, self._sensor_rngs[i])

    def reset(self):
        for i in range(self.num_envs):
            self._reset_index(i)
        return self.core.observation(self.core.all)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = as_actions(actions, self.num_envs)

    def step_wait(self):
        obs, reward, term, trunc = self.core.step(self._actions, self._sensor_rngs)
        dones = term | trunc
        infos: list[dict] = [{} for _ in range(self.num_envs)]
        if dones.any():
            for i in np.flatnonzero(dones):
                infos[i] = {"terminal_observation": obs[i].copy(), "TimeLimit.truncated": bool(trunc[i])}
                self._reset_index(int(i))
        return obs.copy(), reward.astype(np.float32), dones, infos

    def close(self) -> None:
        pass

    def get_attr(self, attr_name, indices=None):
        return [getattr(self, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name, value, indices=None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        return [getattr(self, method_name)(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False for _ in self._get_indices(indices)]

    def get_images(self):
        return [None for _ in range(self.num_envs)]
