"""The residual composition's decision period: the policy's action held for K env steps, the same in the
SB3 training wrapper, the evaluation policy and the Gymnasium wrapper."""

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import VecMonitor

import railgym  # noqa: F401  (registers the env)
from agents.registry import make_controller
from agents.residual import ResidualPolicy, ResidualSpec, ResidualVecEnv, ResidualVectorWrapper, ResidualWrapper
from railgym.envs.readhesion import ReAdhesionEnv
from railgym.envs.sb3_vec import RailVecEnv

K = 5
SPEC = {"base": "dither_probe", "scale": 0.25, "climb_range": 10.0, "features": True, "decision_period": K}
KW = {"scenario": "random", "history": 2, "max_creepage": None}


class _Feedback:
    """A stand-in policy whose action depends on what it sees (so a stale or early decision shows)."""

    def __init__(self):
        self.seen = []

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        self.seen.append(np.array(obs))
        x = np.tanh(obs.sum(axis=1, keepdims=True) * 0.1)
        return np.concatenate([0.5 * x, np.cos(3.0 * x)], axis=1).astype(np.float32), state


def test_spec_checks_the_period():
    for bad in (0, 101, 2.5, True, "5"):
        with pytest.raises(ValueError, match="decision_period"):
            ResidualSpec.from_dict({"base": "dither_probe", "decision_period": bad})
    assert ResidualSpec.from_dict({"base": "dither_probe", "decision_period": 10.0}).decision_period == 10
    assert ResidualSpec(base="dither_probe").decision_period == 1


def test_training_wrapper_holds_the_action_and_sums_the_rewards_as_the_evaluation_policy_does():
    spec = ResidualSpec.from_dict(SPEC)
    raw = RailVecEnv(1, **KW)
    venv = ResidualVecEnv(raw, make_controller("dither_probe", raw), spec)
    venv.seed(7)
    env = ReAdhesionEnv(**KW)
    pol_train, pol_eval = _Feedback(), _Feedback()
    policy = ResidualPolicy(make_controller("dither_probe", env), pol_eval, spec)
    obs_v = venv.reset()
    o, _ = env.reset(seed=7)
    state, start, decisions = None, np.array([True]), 0
    for _ in range(40):  # 40 decisions = 200 env steps
        a_v, _ = pol_train.predict(obs_v)
        obs_next, r_v, done, _ = venv.step(a_v)
        total = np.float32(0.0)
        for k in range(K):
            a, state = policy.predict(o[None], state=state, episode_start=start)
            start = np.array([False])
            if k == 0:  # the evaluation policy decides on the observation training decided on
                np.testing.assert_array_equal(pol_eval.seen[-1], obs_v)
            o, r, *_ = env.step(a[0])
            total += np.float32(r)
        assert r_v[0] == total and not done[0]
        obs_v, decisions = obs_next, decisions + 1
    assert decisions == 40 and len(pol_train.seen) == 40
    assert len(pol_eval.seen) == 40  # the evaluation policy runs at the decisions only, on what training saw
    np.testing.assert_array_equal(np.concatenate(pol_eval.seen), np.concatenate(pol_train.seen))


def test_gymnasium_wrapper_equals_the_sb3_wrapper_across_an_episode_end():
    spec = ResidualSpec.from_dict(SPEC)
    raw = RailVecEnv(1, **KW)
    venv = ResidualVecEnv(raw, make_controller("dither_probe", raw), spec)
    venv.seed(3)
    env = ResidualWrapper(gym.make("railgym/ReAdhesion-v0", **KW), SPEC)
    assert env.observation_space == venv.observation_space and env.action_space == venv.action_space
    rng = np.random.default_rng(2)
    obs_v, (obs_g, _) = venv.reset(), env.reset(seed=3)
    n, ended = 0, False
    while not ended and n < 2_000:
        np.testing.assert_array_equal(obs_v[0], obs_g)
        a = rng.uniform(-0.2, 0.2, size=(1, 2)).astype(np.float32)
        obs_v, r_v, done, infos = venv.step(a)
        obs_g, r_g, term, trunc, _ = env.step(a[0])
        n += 1
        assert r_v[0] == np.float32(r_g) and done[0] == (term or trunc)
        if done[0]:  # a 3000-step episode ends on a decision boundary (K divides it)
            ended = True
            np.testing.assert_array_equal(infos[0]["terminal_observation"], obs_g)
            assert infos[0]["TimeLimit.truncated"]
    assert ended and n * K == 3000


def test_an_episode_that_ends_inside_the_period_is_reported_at_the_decision():
    """An env whose episode ends inside the period: done at the decision, its own terminal observation and
    info, the rewards of its last steps only; the others continue."""
    spec = ResidualSpec.from_dict({**SPEC, "decision_period": 7})  # 3000 is not a multiple of 7
    raw = RailVecEnv(2, **KW)
    venv = ResidualVecEnv(VecMonitor(raw), make_controller("dither_probe", raw), spec)
    venv.seed(5)
    venv.reset()
    done = np.zeros(2, bool)
    n = 0
    while not done.any():
        _, r, done, infos = venv.step(np.zeros((2, 2), np.float32))
        n += 1
    assert n == 429 and done.all()  # 428 x 7 = 2996 steps: the episode ends at the 4th of the 429th decision
    for info in infos:
        assert "terminal_observation" in info and info["TimeLimit.truncated"]
        assert info["episode"]["l"] == 3000  # the episode's own length (VecMonitor inside the composition)
    assert np.all(np.isfinite(r))


def test_the_vector_wrapper_and_a_recurrent_policy_refuse_a_period():
    vec = gym.make_vec("railgym/ReAdhesion-v0", num_envs=2, vectorization_mode="vector_entry_point", **KW)
    with pytest.raises(ValueError, match="decision_period"):
        ResidualVectorWrapper(vec, SPEC)

    class _Recurrent(_Feedback):
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return super().predict(obs)[0], np.zeros((1, 4))

    env = ReAdhesionEnv(**KW)
    policy = ResidualPolicy(make_controller("dither_probe", env), _Recurrent(), ResidualSpec.from_dict(SPEC))
    o, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match="recurrent"):
        policy.predict(o[None], episode_start=np.array([True]))


def test_a_batch_whose_episodes_start_apart_decides_as_each_env_alone():
    spec = ResidualSpec.from_dict(SPEC)
    env = ReAdhesionEnv(**KW)
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(60, 2, env.observation_space.shape[0])).astype(np.float32)
    starts = np.zeros((60, 2), bool)
    starts[0], starts[23, 1] = True, True  # env 1 starts a new episode at step 23: its phase moves
    batch, state = ResidualPolicy(make_controller("dither_probe", env), _Feedback(), spec), None
    together = []
    for t in range(60):
        a, state = batch.predict(obs[t], state=state, episode_start=starts[t])
        together.append(a)
    for i in range(2):
        alone, state = ResidualPolicy(make_controller("dither_probe", env), _Feedback(), spec), None
        for t in range(60):
            a, state = alone.predict(obs[t, i:i + 1], state=state, episode_start=starts[t, i:i + 1])
            np.testing.assert_array_equal(a[0], together[t][i])
    # the policy runs on the deciding rows only: env 0 at 0, 5, .., 55 (env 1 with it up to 20), env 1 alone
    # at 23, 28, .., 58
    assert len(batch.policy.seen) == 20
    assert [len(x) for x in batch.policy.seen[:5]] == [2, 2, 2, 2, 2] and len(batch.policy.seen[5]) == 1
