"""The asymmetric actor-critic (agents/asymmetric.py, a recipe's ``privileged_critic``): the actor never reads
a privileged column, the critic does, the exported actor is a plain sensorless policy that acts as the trained
one did, and bad entries are named."""

import json

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from agents import select_checkpoint, training
from agents.asymmetric import AsymmetricActorCriticPolicy, actor_columns, export_actor
from agents.rl import SB3Policy

NAMES = ("a[t-0]", "b[t-0]", "privileged_creepage[t-0]", "a[t-1]", "b[t-1]", "privileged_creepage[t-1]")


def test_actor_columns_skip_every_privileged_entry_and_keep_the_composition_features():
    assert actor_columns(NAMES, 6) == [0, 1, 3, 4]
    assert actor_columns(NAMES, 9) == [0, 1, 3, 4, 6, 7, 8]  # the residual composition's features follow
    with pytest.raises(ValueError, match="privileged=True"):
        actor_columns(("a", "b"), 2)
    with pytest.raises(ValueError, match="n_obs must be >= len"):
        actor_columns(NAMES, 5)


def _model():
    from stable_baselines3 import PPO

    from agents.asymmetric import _SpacesEnv

    obs = spaces.Box(-np.inf, np.inf, (6,), np.float32)
    act = spaces.Box(-1.0, 1.0, (2,), np.float32)
    return PPO(AsymmetricActorCriticPolicy, _SpacesEnv(obs, act), n_steps=8, batch_size=8, seed=0, device="cpu",
               policy_kwargs={"actor_columns": [0, 1, 3, 4], "net_arch": [16, 16], "activation_fn": th.nn.Tanh,
                              "log_std_init": -0.7})


def test_the_actor_ignores_the_privileged_columns_and_the_critic_reads_them():
    model = _model()
    rng = np.random.default_rng(0)
    x = rng.normal(size=(32, 6)).astype(np.float32)
    y = x.copy()
    y[:, [2, 5]] = rng.normal(size=(32, 2)) * 5.0
    a_x, _ = model.predict(x, deterministic=True)
    a_y, _ = model.predict(y, deterministic=True)
    np.testing.assert_array_equal(a_x, a_y)
    with th.no_grad():
        v_x = model.policy.predict_values(th.as_tensor(x)).numpy()
        v_y = model.policy.predict_values(th.as_tensor(y)).numpy()
    assert np.abs(v_x - v_y).max() > 1e-3
    assert model.policy.mlp_extractor.policy_net[0].in_features == 4
    assert model.policy.mlp_extractor.value_net[0].in_features == 6


def test_export_gives_a_plain_policy_that_acts_as_the_actor(tmp_path):
    model = _model()
    rng = np.random.default_rng(1)
    x = rng.normal(size=(16, 6)).astype(np.float32)
    mean, var = rng.normal(size=6), rng.uniform(0.5, 2.0, size=6)
    plain, m, v = export_actor(model, mean, var)
    np.testing.assert_array_equal(m, mean[[0, 1, 3, 4]])
    np.testing.assert_array_equal(v, var[[0, 1, 3, 4]])
    assert plain.observation_space.shape == (4,)
    want, _ = model.predict(x, deterministic=True)
    got, _ = plain.predict(x[:, [0, 1, 3, 4]], deterministic=True)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(plain.policy.log_std.detach().numpy(), model.policy.log_std.detach().numpy())
    pol = SB3Policy(plain)
    assert pol.batch_invariant  # the numpy forward pass of a plain MlpPolicy
    np.testing.assert_allclose(pol.predict(x[:, [0, 1, 3, 4]])[0], np.clip(want, -1, 1), atol=1e-6)
    model.save(tmp_path / "m.zip")  # the actor's columns survive a save and a load
    from stable_baselines3 import PPO

    back = PPO.load(tmp_path / "m.zip", device="cpu")
    assert back.policy.actor_columns == [0, 1, 3, 4]
    np.testing.assert_array_equal(back.predict(x, deterministic=True)[0], want)
    with pytest.raises(ValueError, match="AsymmetricActorCriticPolicy"):
        export_actor(plain)


@pytest.mark.parametrize("cols", [[0, 6], [1, 1], [], [-1, 2]])
def test_bad_actor_columns_are_named(cols):
    from stable_baselines3 import PPO

    from agents.asymmetric import _SpacesEnv

    env = _SpacesEnv(spaces.Box(-1, 1, (6,), np.float32), spaces.Box(-1, 1, (1,), np.float32))
    with pytest.raises(ValueError, match=r"actor_columns must be distinct indices in \[0, 5\]"):
        PPO(AsymmetricActorCriticPolicy, env, n_steps=8, batch_size=8, policy_kwargs={"actor_columns": cols})


def _train(tmp_path, *extra):
    args = training.build_parser().parse_args([
        "--recipe", "scratch_memory", "--run-dir", str(tmp_path / "run"), "--n-timesteps", "128", "--n-envs", "2",
        "--eval-freq", "0", "--save-freq", "128", "--no-progress", "--seed", "0", "--hyperparams", "n_steps:64",
        "batch_size:64", "n_epochs:1", "privileged_critic:true", *extra])
    exp = training.setup(args)
    if not isinstance(exp, int):
        training.learn(exp)
        training.save(exp)
    return exp


def test_a_privileged_critic_run_exports_a_sensorless_policy_that_acts_as_the_run_did(tmp_path):
    """A tiny scratch_memory run with the privileged critic: its env reads the truth, its exported checkpoint
    is a sensorless policy (no privileged env option) whose actions on the sensorless observation equal the
    trained model's on the privileged one, step for step along an episode."""
    from stable_baselines3 import PPO

    from agents.registry import policy_factory
    from agents.residual import ResidualVecEnv

    exp = _train(tmp_path)
    assert exp.env_kwargs["privileged"] is True
    run = tmp_path / "run"
    (steps,) = select_checkpoint.available(run)
    prefix = select_checkpoint.export(run, steps, tmp_path / "sel")
    meta = json.loads((tmp_path / "sel.json").read_text())
    assert "privileged" not in meta["env_kwargs"] and meta["trained_with"]["critic"] == "privileged"
    factory = policy_factory(prefix)
    assert factory.information == "sensorless"
    unit = run / "checkpoints" / f"step_{steps}"
    trained = SB3Policy.load(unit / "model.zip", unit / "vecnormalize.pkl")
    deployed = SB3Policy.load(prefix.with_suffix(".zip"), tmp_path / "sel_vecnormalize.pkl")
    assert deployed.model.observation_space.shape[0] == trained.model.observation_space.shape[0] - 12
    venv = training.make_vec_env(exp.env_kwargs, 2, 7, exp.residual)
    assert isinstance(venv, ResidualVecEnv)
    cols = trained.model.policy.actor_columns
    obs = venv.reset()
    for _ in range(50):
        want, _ = trained.predict(obs)
        got, _ = deployed.predict(obs[:, cols])
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-5)
        obs, *_ = venv.step(want)
    assert isinstance(PPO.load(prefix.with_suffix(".zip"), device="cpu").policy, type(deployed.model.policy))


def test_privileged_critic_is_refused_off_ppo_and_for_a_non_boolean(tmp_path):
    with pytest.raises(SystemExit, match="privileged_critic must be true or false"):
        _train(tmp_path, "privileged_critic:1")
    with pytest.raises(SystemExit, match="privileged_critic trains PPO"):
        args = training.build_parser().parse_args([
            "--algo", "sac", "--recipe", "plain", "--run-dir", str(tmp_path / "sac"), "--n-timesteps", "64",
            "--n-envs", "2", "--eval-freq", "0", "--no-progress", "--hyperparams", "privileged_critic:true"])
        training.setup(args)
