"""Augmented Random Search (agents/ars.py): the batched actor against SB3's own forward pass, the update
against its formula and a known gradient, the common random numbers, and train.py runs that reproduce,
resume exactly and load as benchmark policies."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from agents import training
from agents.ars import ARS, actor_vector, ars_step, batched_actions, set_actor_vector, top_directions
from railgym.envs.sb3_vec import RailVecEnv

SCENARIO = {"name": "short_low", "duration": 0.3, "initial_speed": 10.0,
            "rail": {"segments": [{"start": 0.0, "condition": "low"}]}}


def _model(net_arch, n_delta=2, **kw):
    venv = RailVecEnv(2 * n_delta, scenario=SCENARIO)
    return ARS("MlpPolicy", venv, n_delta=n_delta, policy_kwargs={"net_arch": net_arch}, seed=0, **kw)


@pytest.mark.parametrize("net_arch", [[], [8, 5]])
def test_batched_actor_equals_each_policy_forward(net_arch):
    model = _model(net_arch, zero_policy=False)
    rng = np.random.default_rng(1)
    base = actor_vector(model.policy)
    thetas = base + 0.3 * rng.standard_normal((4, base.size))
    obs = rng.standard_normal((4, model.observation_space.shape[0]))
    out = batched_actions(model.policy, thetas, obs)
    for i in range(4):
        set_actor_vector(model.policy, thetas[i])
        with torch.no_grad():
            ref = model.policy.get_distribution(torch.as_tensor(obs[i:i + 1], dtype=torch.float32)).distribution.mean
        np.testing.assert_allclose(out[i], ref.numpy()[0], rtol=1e-5, atol=1e-5)
    set_actor_vector(model.policy, thetas[2])
    np.testing.assert_array_equal(actor_vector(model.policy), thetas[2].astype(np.float32).astype(np.float64))


def test_zero_policy_starts_at_the_zero_action_and_theta_has_the_actor_size():
    model = _model([])
    d, m = model.observation_space.shape[0], model.action_space.shape[0]
    theta = actor_vector(model.policy)
    assert theta.size == m * d + m and not theta.any()
    act, _ = model.predict(np.ones((3, d), dtype=np.float32))
    np.testing.assert_array_equal(act, 0.0)
    with pytest.raises(ValueError, match="theta has 3 entries"):
        set_actor_vector(model.policy, np.zeros(3))


def test_update_matches_its_formula_and_follows_a_linear_objective():
    rp, rm = np.array([3.0, 1.0, 5.0, 0.0]), np.array([1.0, 2.0, 4.0, 0.5])
    deltas = np.arange(8.0).reshape(4, 2)
    k = top_directions(rp, rm, 2)
    assert list(k) == [2, 0]  # best of each pair: 3, 2, 5, 0.5
    sigma = np.std([5.0, 3.0, 4.0, 1.0])
    np.testing.assert_allclose(ars_step(rp, rm, deltas, 2, 0.1),
                               0.1 / (2 * sigma) * ((5 - 4) * deltas[2] + (3 - 1) * deltas[0]), rtol=1e-14)
    assert not ars_step(np.ones(3), np.ones(3), np.ones((3, 2)), 3, 0.1).any()  # equal returns: no step
    # R(theta) = g . theta: antithetic differences are 2 nu (g . delta); the step points along g.
    rng = np.random.default_rng(0)
    g = rng.standard_normal(50)
    deltas = rng.standard_normal((400, 50))
    step = ars_step(0.03 * deltas @ g, -0.03 * deltas @ g, deltas, 400, 0.02)
    assert step @ g / (np.linalg.norm(step) * np.linalg.norm(g)) > 0.9


def test_seed_each_gives_paired_subenvs_the_same_episode():
    venv = RailVecEnv(4, scenario="random", history=2)
    venv.seed_each([7, 9, 7, 9])
    obs = venv.reset()
    np.testing.assert_array_equal(obs[0], obs[2])
    actions = np.array([[0.3], [0.5], [0.3], [0.5]])
    for _ in range(20):
        obs, rew, _, _ = venv.step(actions)
    np.testing.assert_array_equal(obs[:2], obs[2:])
    np.testing.assert_array_equal(rew[:2], rew[2:])
    assert not np.array_equal(obs[0], obs[1])
    with pytest.raises(ValueError, match="one entry per sub-env"):
        venv.seed_each([1, 2])
    with pytest.raises(ValueError, match=r"seeds\[1\]"):
        venv.seed_each([1, -2, 3, 4])


@pytest.mark.parametrize("kw, match", [({"n_delta": 0}, "n_delta must be an integer"),
                                       ({"n_top": 5}, r"n_top must be an integer in \[1, 2\]"),
                                       ({"delta_std": 0.0}, "delta_std must be > 0"),
                                       ({"learning_rate": -1.0}, "learning_rate must be > 0"),
                                       ({"zero_policy": 1}, "zero_policy must be True or False")])
def test_bad_options_are_named(kw, match):
    with pytest.raises(ValueError, match=match):
        ARS("MlpPolicy", RailVecEnv(4, scenario=SCENARIO), **{"n_delta": 2, **kw})


def test_the_env_must_have_two_subenvs_per_direction():
    with pytest.raises(ValueError, match=r"n_envs must be 2 x n_delta = 6"):
        ARS("MlpPolicy", RailVecEnv(4, scenario=SCENARIO), n_delta=3)


def _run(tmp_path, name, steps, *extra):
    args = training.build_parser().parse_args([
        "--algo", "ars", "--recipe", "scratch_memory", "--run-dir", str(tmp_path / name), "--n-timesteps", str(steps),
        "--n-envs", "4", "--eval-freq", "0", "--save-freq", "60", "--no-progress", "--seed", "3",
        "--hyperparams", "n_delta:2", "n_top:1", "delta_std:0.5", "learning_rate:0.5",
        "--env-kwargs", "scenario:" + repr(SCENARIO).replace("'", ""), *extra])
    exp = training.setup(args)
    training.learn(exp)
    training.save(exp)
    return exp


def test_train_py_runs_reproduce_resume_exactly_and_load_as_policies(tmp_path):
    from agents.rl import SB3Policy

    a = _run(tmp_path, "a", 360)  # 3 iterations of 4 sub-envs x 30 steps
    assert a.config["rollout"] == 120 and a.model.num_timesteps == 360 and a.model._n_updates == 3
    theta = actor_vector(a.model.policy)
    assert theta.any()
    b = _run(tmp_path, "b", 360)
    np.testing.assert_array_equal(actor_vector(b.model.policy), theta)
    # a run stopped after 2 iterations and resumed to 3 trains the same policy
    _run(tmp_path, "c", 240)
    args = training.build_parser().parse_args(["--resume", str(tmp_path / "c"), "--n-timesteps", "360",
                                               "--no-progress"])
    c = training.setup(args)
    training.learn(c)
    np.testing.assert_array_equal(actor_vector(c.model.policy), theta)
    pol = SB3Policy.load(tmp_path / "a" / "final_model.zip", tmp_path / "a" / "vecnormalize.pkl", algo="ars")
    assert pol.batch_invariant
    obs = np.random.default_rng(0).standard_normal((5, a.model.observation_space.shape[0])) * 3
    ref, _ = a.model.predict(pol.normalise(obs))
    np.testing.assert_allclose(pol.predict(obs)[0], ref, atol=1e-5)
