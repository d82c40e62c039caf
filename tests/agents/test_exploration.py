"""The annealed exploration std (agents/exploration.py, a recipe's ``exploration_std``): the schedule's
closed form, the std the policy samples with at each rollout, no gradient on it, and bad entries named."""

import math

import numpy as np
import pytest

from agents import training
from agents.exploration import check_spec, scheduled_std


def test_schedule_is_log_linear_between_its_ends():
    assert scheduled_std(0.6, 0.15, 0, 1000) == pytest.approx(0.6, rel=1e-15)
    assert scheduled_std(0.6, 0.15, 500, 1000) == pytest.approx(math.sqrt(0.6 * 0.15), rel=1e-15)  # geometric mean
    assert scheduled_std(0.6, 0.15, 1000, 1000) == pytest.approx(0.15, rel=1e-15)
    assert scheduled_std(0.6, 0.15, 5000, 1000) == pytest.approx(0.15, rel=1e-15)  # past the budget: the end


@pytest.mark.parametrize("spec, match", [({"start": 0.6}, "mapping"), ({"start": 0.6, "end": 0.1, "x": 1}, "mapping"),
                                         ({"start": 0.0, "end": 0.1}, r"exploration_std.start .*\[0.001, 5.0\]"),
                                         ({"start": 0.6, "end": True}, "exploration_std.end"),
                                         ({"start": 0.6, "end": "0.1"}, "exploration_std.end")])
def test_bad_entries_are_named(spec, match):
    with pytest.raises(SystemExit, match=match):
        check_spec(spec)


def test_each_rollout_samples_with_the_scheduled_std_and_the_update_leaves_it(tmp_path):
    """Three rollouts of 2 envs x 64 steps: at each rollout's start the policy's std is the schedule's at
    that step count (0.6 -> 0.1 over the 384 steps), PPO's update does not move it, and the run's mean
    weights do move."""
    args = training.build_parser().parse_args([
        "--recipe", "scratch_anneal", "--run-dir", str(tmp_path / "run"), "--n-timesteps", "384", "--n-envs", "2",
        "--eval-freq", "0", "--no-progress", "--seed", "0", "--hyperparams", "n_steps:64", "batch_size:64",
        "n_epochs:1", "exploration_std:{start: 0.6, end: 0.1}"])
    exp = training.setup(args)
    model = exp.model
    seen = []
    (schedule,) = exp.extra_callbacks
    start = schedule.on_rollout_start

    def spy():  # records the std each rollout samples with (set at its start, before its first step)
        start()
        seen.append((model.num_timesteps, np.exp(model.policy.log_std.detach().numpy()).copy()))

    schedule.on_rollout_start = spy
    w0 = model.policy.action_net.weight.detach().clone()
    training.learn(exp)
    assert [s for s, _ in seen] == [0, 128, 256]
    for steps, std in seen:
        want = scheduled_std(0.6, 0.1, steps, 384)
        np.testing.assert_allclose(std, want, rtol=1e-6)  # float32 parameter
    assert not model.policy.log_std.requires_grad
    assert not np.allclose(model.policy.action_net.weight.detach().numpy(), w0.numpy())
    training.save(exp)
    cfg = (tmp_path / "run" / "config.yml").read_text()
    assert "exploration_std" in cfg


def test_only_ppo_takes_the_schedule(tmp_path):
    args = training.build_parser().parse_args([
        "--algo", "sac", "--run-dir", str(tmp_path / "sac"), "--n-timesteps", "64", "--eval-freq", "0",
        "--no-progress", "--hyperparams", "exploration_std:{start: 0.6, end: 0.1}"])
    with pytest.raises(SystemExit, match="exploration_std schedules PPO"):
        training.setup(args)
