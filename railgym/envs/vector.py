"""Native vector env of ``railgym/ReAdhesion-v0``: N axles stepped in one batched compiled call.

``gymnasium.make_vec("railgym/ReAdhesion-v0", num_envs=N, vectorization_mode="vector_entry_point",
**options)`` builds it. It shares :class:`railgym.envs.core.EnvCore` and the compiled pipeline with the
single env; sub-env ``i`` reset with seed ``s`` follows the same random streams as a single env reset with
``s + i``, so the two agree step for step (a test). Autoreset: next step (``AutoresetMode.NEXT_STEP``):
the step after an episode ends resets that sub-env, ignores its action and returns reward 0.
``reset(options={"scenario": spec})`` starts every sub-env on ``spec`` (what the single env's reset
option takes), ``options={"scenario": [spec_0, ..., spec_N-1]}`` sub-env ``i`` on ``spec_i``; an autoreset
draws from the env's ``scenario`` option again.
``parallel=True`` spreads the batch's physics over numba's threads (identical numbers). It is opt-in and
never chosen automatically: on a 2-vCPU VM shared with other jobs it ran 5-15x slower than serial for every
N measured (2, 4, 8, 32; ``benchmarks/bench_env.py``), since each step's thread barrier waits for a core.
It can pay only where idle cores are reserved for the env.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from railgym._validation import check_int
from railgym.envs.core import OBS_CLIP, EnvCore, Nameplate, as_actions
from railgym.envs.readhesion import ReAdhesionEnv, make_config, spawn_rngs


class ReAdhesionVectorEnv(VectorEnv):
    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, render_mode: str | None = None, parallel: bool = False, **kwargs):
        num_envs = check_int("ReAdhesionVectorEnv", "num_envs", num_envs, 1, 1 << 20)
        if render_mode is not None:
            raise ValueError("the vector env does not render; use the single env (render_mode='rgb_array')")
        self.config = make_config(kwargs)
        self.num_envs = num_envs
        self.core = EnvCore(num_envs, self.config, parallel=parallel)
        dim = self.core.obs_dim_base * self.config.history
        self.single_action_space = spaces.Box(*self.core.action_bounds, (1,), np.float32)
        self.single_observation_space = spaces.Box(-OBS_CLIP, OBS_CLIP, (dim,), np.float32)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.render_mode = None
        self._np_randoms = [seeding.np_random(None)[0] for _ in range(num_envs)]
        self._sensor_rngs: list[np.random.Generator] | None = None
        self._autoreset = np.zeros(num_envs, dtype=bool)
        self._ready = False
        self.spec = None

    def _reset_index(self, i: int, seed: int | None, scenario=None) -> None:
        if seed is not None:
            self._np_randoms[i], _ = seeding.np_random(seed)
        scen_rng, sensor_rng = spawn_rngs(self._np_randoms[i])
        self._sensor_rngs[i] = sensor_rng
        if scenario is not None:  # as the single env's reset option: "random" draws from this reset's stream
            from railgym.scenarios import get_scenario

            scenario = get_scenario(scenario, rng=scen_rng)
        self.core.reset_one(i, scen_rng, sensor_rng, scenario)

    def _scenario_options(self, options) -> list:
        if not options:
            return [None] * self.num_envs
        unknown = sorted(set(options) - {"scenario"})
        if unknown:
            raise ValueError(f"ReAdhesionVectorEnv.reset options: unknown key(s) {unknown}; allowed: ['scenario']")
        spec = options["scenario"]
        if isinstance(spec, (list, tuple)):
            if len(spec) != self.num_envs:
                raise ValueError(f"reset: options['scenario'] lists {len(spec)} scenarios for {self.num_envs} envs")
            return list(spec)
        return [spec] * self.num_envs

    @property
    def nameplate(self) -> Nameplate:
        """The drive's and the env's constants a controller may use (:class:`railgym.envs.core.Nameplate`)."""
        return self.core.nameplate

    def reset(self, *, seed=None, options=None):
        # A reset that fails leaves the env unusable until a reset succeeds.
        self._ready = False
        scenarios = self._scenario_options(options)
        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, int):
            seeds = [seed + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"reset: {len(seeds)} seeds given for {self.num_envs} envs")
        if self._sensor_rngs is None:
            self._sensor_rngs = [None] * self.num_envs
        for i, s in enumerate(seeds):
            self._reset_index(i, s, scenarios[i])
        self._autoreset[:] = False
        self._ready = True
        obs = self.core.observation(np.arange(self.num_envs))
        return obs, {"scenario": np.array([s.name for s in self.core.scenarios])}

    def step(self, actions):
        if not self._ready:
            raise ResetNeeded("ReAdhesionVectorEnv: call reset() before step() (none made, or the last one failed)")
        a = as_actions(actions, self.num_envs)
        resetting = self._autoreset.copy()
        a[resetting] = 0.0  # ignored: these sub-envs are reset after the batched step
        obs, reward, term, trunc = self.core.step(a, self._sensor_rngs)
        info = self.core.info_batch()
        obs, reward, term, trunc = obs.copy(), reward.copy(), term.copy(), trunc.copy()
        if resetting.any():
            for i in np.flatnonzero(resetting):
                self._reset_index(int(i), None)
            obs = self.core.observation(np.arange(self.num_envs))
            reward = np.where(resetting, 0.0, reward)
            term = np.where(resetting, False, term)
            trunc = np.where(resetting, False, trunc)
        self._autoreset = term | trunc
        return obs, reward, term, trunc, info

    def close_extras(self, **kwargs):
        pass


__all__ = ["ReAdhesionVectorEnv", "ReAdhesionEnv"]
