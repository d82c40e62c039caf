"""The Gymnasium residual wrappers are the task train.py trains on: step for step equal to the SB3
composition (ResidualVecEnv over the railgym VecEnv), across an episode boundary."""

import gymnasium as gym
import numpy as np
import pytest

import railgym  # noqa: F401  (registers the env)
from agents.registry import make_controller
from agents.residual import ResidualSpec, ResidualVecEnv, ResidualVectorWrapper, ResidualWrapper
from railgym.envs.sb3_vec import RailVecEnv

SPEC = {"base": "sensorless_pi", "scale": 0.25, "target_range": 0.5, "features": True}
KW = {"scenario": "random", "history": 2}


def _sb3(n):
    raw = RailVecEnv(n, **KW)
    venv = ResidualVecEnv(raw, make_controller("sensorless_pi", raw), ResidualSpec.from_dict(SPEC))
    venv.seed(11)
    return venv


def test_gymnasium_wrapper_equals_the_sb3_composition_step_for_step():
    venv = _sb3(1)
    env = ResidualWrapper(gym.make("railgym/ReAdhesion-v0", **KW), SPEC)
    assert env.observation_space == venv.observation_space and env.action_space == venv.action_space
    rng = np.random.default_rng(0)
    obs_v = venv.reset()
    obs_g, _ = env.reset(seed=11)
    episodes, n = 0, 0
    while episodes < 2 and n < 20_000:
        np.testing.assert_array_equal(obs_v[0], obs_g)
        a = rng.uniform(-1, 1, size=(1, 2)).astype(np.float32)
        obs_v, r_v, done, infos = venv.step(a)
        obs_g, r_g, term, trunc, info = env.step(a[0])
        n += 1
        assert r_v[0] == np.float32(r_g) and done[0] == (term or trunc)
        assert env.observation_space.contains(obs_g) and abs(info["applied_action"][0]) <= 1.0
        if done[0]:
            episodes += 1
            np.testing.assert_array_equal(infos[0]["terminal_observation"], obs_g)  # the last obs, augmented
            obs_g, _ = env.reset()  # the generator continues, as the VecEnv's autoreset does
    assert episodes == 2


def test_vector_wrapper_equals_the_sb3_composition():
    venv = _sb3(2)
    vec = ResidualVectorWrapper(gym.make_vec("railgym/ReAdhesion-v0", num_envs=2,
                                             vectorization_mode="vector_entry_point", **KW), SPEC)
    assert vec.single_observation_space == venv.observation_space
    rng = np.random.default_rng(1)
    obs_v = venv.reset()
    obs_g, _ = vec.reset(seed=11)
    pending = np.zeros(2, dtype=bool)  # sub-envs whose next gymnasium step is the autoreset
    for _ in range(400):
        a = rng.uniform(-1, 1, size=(2, 2)).astype(np.float32)
        assert not pending.any()
        np.testing.assert_array_equal(obs_v, obs_g)
        obs_v, r_v, done, _ = venv.step(a)
        obs_g, r_g, term, trunc, _ = vec.step(a)
        np.testing.assert_array_equal(r_v, r_g.astype(np.float32))
        pending = term | trunc
        if pending.any():
            break


def test_bad_spec_is_refused():
    with pytest.raises(ValueError, match="scale"):
        ResidualWrapper(gym.make("railgym/ReAdhesion-v0"), {"base": "sensorless_pi", "scale": 2.5})
    with pytest.raises(TypeError, match="base"):
        ResidualWrapper(gym.make("railgym/ReAdhesion-v0"), 0.5)
