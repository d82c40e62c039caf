"""The Lagrangian past-peak weight (agents/lagrangian.py, a recipe's ``past_peak_budget``): the update's
closed form and bounds, bad entries named, and in a tiny training run: the update applied after each
rollout to the fraction of time past the peak, and the env's reward computed with the new weight."""

import math

import numpy as np
import pytest

from agents import training
from agents.lagrangian import PastPeakLagrangian, check_spec, next_weight
from railgym.envs.reward import R_PAST, TERM_NAMES
from railgym.envs.task import I_TERMS, INFO_FIELDS


def tiny_run(tmp_path, recipe, *hyperparams):
    """A training run of three rollouts of 2 envs x 64 steps (set up, not yet trained)."""
    args = training.build_parser().parse_args([
        "--recipe", recipe, "--run-dir", str(tmp_path / "run"), "--n-timesteps", "384", "--n-envs", "2",
        "--eval-freq", "0", "--no-progress", "--seed", "0", "--hyperparams", "n_steps:64", "batch_size:64",
        "n_epochs:1", *hyperparams])
    return training.setup(args)


def test_update_closed_form_and_bounds():
    assert next_weight(2.0, 0.01, 0.01, 0.1, 0.5, 20.0) == 2.0  # on budget: unchanged
    assert next_weight(2.0, 0.0, 0.01, 0.1, 0.5, 20.0) == pytest.approx(2.0 * math.exp(-0.1), rel=1e-15)
    assert next_weight(2.0, 0.03, 0.01, 0.1, 0.5, 20.0) == pytest.approx(2.0 * math.exp(0.05), rel=1e-15)
    assert next_weight(2.0, 1.0, 0.01, 0.1, 0.5, 20.0) < 2.0 * math.exp(0.1)  # at most e^lr per rollout
    assert next_weight(19.9, 1.0, 0.01, 0.1, 0.5, 20.0) == 20.0
    assert next_weight(0.51, 0.0, 0.01, 0.1, 0.5, 20.0) == 0.5


@pytest.mark.parametrize("spec, match", [
    ({"budget": 0.01, "lr": 0.1, "min": 0.5}, "mapping"),
    ({"budget": 0.0, "lr": 0.1, "min": 0.5, "max": 20}, r"budget must be in \(0, 1\)"),
    ({"budget": 0.01, "lr": 2.0, "min": 0.5, "max": 20}, r"lr must be in \(0, 1\]"),
    ({"budget": 0.01, "lr": 0.1, "min": 5.0, "max": 2.0}, "0 < min <= max <= 100"),
    ({"budget": 0.01, "lr": 0.1, "min": 0.5, "max": float("nan")}, "past_peak_budget.max must be a finite number"),
    ({"budget": "1%", "lr": 0.1, "min": 0.5, "max": 20}, "past_peak_budget.budget must be a finite number")])
def test_bad_entries_are_named(spec, match):
    with pytest.raises(SystemExit, match=match):
        check_spec(spec)


def test_the_weight_follows_each_rollout_and_the_reward_uses_it(tmp_path):
    exp = tiny_run(tmp_path, "scratch_budget", "past_peak_budget:{budget: 0.01, lr: 0.5, min: 0.5, max: 20.0}")
    (cb,) = [c for c in exp.extra_callbacks if isinstance(c, PastPeakLagrangian)]
    raw = exp.model.env.unwrapped  # under VecNormalize, the residual wrapper, VecMonitor, EpisodeMetrics
    core = raw.core
    assert core.task.weights[R_PAST] == 2.5  # the recipe's reward.past_peak
    past_col = INFO_FIELDS.index("time_past_peak_s")
    seen, mine = [], {"past": 0.0, "n": 0}
    step = core.step

    def counting_step(*a, **kw):  # an independent tally of the time past the peak, axle by axle
        out = step(*a, **kw)
        mine["past"] += float(core.info_rows()[:, past_col].sum())
        mine["n"] += core.n
        return out

    core.step = counting_step
    end = cb.on_rollout_end

    def spy():
        before = float(core.task.weights[R_PAST])
        end()
        frac = mine["past"] / (mine["n"] * core.dt)
        seen.append((before, frac, float(core.task.weights[R_PAST])))
        mine.update(past=0.0, n=0)

    cb.on_rollout_end = spy
    training.learn(exp)
    assert len(seen) == 3
    for before, frac, after in seen:
        assert 0.0 <= frac <= 1.0
        assert after == pytest.approx(next_weight(before, frac, 0.01, 0.5, 0.5, 20.0), rel=1e-12)
    assert seen[1][0] == seen[0][2] and seen[2][0] == seen[1][2]  # the weight persists between rollouts
    # The env's reward is the weighted sum of its terms with the current weight.
    w = core.task.weights.copy()
    assert w[R_PAST] == seen[-1][2]
    _, reward, _, _ = step(np.full(core.n, 0.3), raw._sensor_rngs)
    terms = core.info_rows()[:, I_TERMS:I_TERMS + len(TERM_NAMES)]
    np.testing.assert_allclose(reward, terms @ w, rtol=1e-12, atol=1e-12)


def test_a_past_peak_schedule_sets_the_weight_at_each_rollout_and_the_reward_uses_it(tmp_path):
    """``past_peak_schedule``: the weight at each rollout's start is the schedule's at that step count
    (log-linear, 1 -> 16 over 384 steps), the reward is computed with it, and bad entries are named."""
    from agents.lagrangian import PastPeakSchedule, check_schedule, scheduled_weight

    assert scheduled_weight(1.0, 16.0, 192, 384) == pytest.approx(4.0, rel=1e-15)  # the geometric mean
    assert scheduled_weight(1.0, 16.0, 999, 384) == pytest.approx(16.0, rel=1e-15)
    exp = tiny_run(tmp_path, "scratch_probe", "past_peak_schedule:{start: 1.0, end: 16.0}")
    (cb,) = [c for c in exp.extra_callbacks if isinstance(c, PastPeakSchedule)]
    raw = exp.model.env.unwrapped
    core = raw.core
    seen = []
    start = cb.on_rollout_start

    def spy():
        start()
        seen.append((exp.model.num_timesteps, float(core.task.weights[R_PAST])))

    cb.on_rollout_start = spy
    training.learn(exp)
    assert [s for s, _ in seen] == [0, 128, 256]
    for steps, w in seen:
        assert w == pytest.approx(scheduled_weight(1.0, 16.0, steps, 384), rel=1e-12)
    w = core.task.weights.copy()
    _, reward, _, _ = core.step(np.full(core.n, 0.3), raw._sensor_rngs)
    terms = core.info_rows()[:, I_TERMS:I_TERMS + len(TERM_NAMES)]
    np.testing.assert_allclose(reward, terms @ w, rtol=1e-12, atol=1e-12)
    for spec, match in [({"start": 1.0}, "mapping"), ({"start": 0.0, "end": 5.0}, r"start must be a number in"),
                        ({"start": 1.0, "end": True}, "past_peak_schedule.end")]:
        with pytest.raises(SystemExit, match=match):
            check_schedule(spec)
    args = training.build_parser().parse_args([
        "--recipe", "scratch_budget", "--run-dir", str(tmp_path / "both"), "--n-timesteps", "128", "--n-envs", "2",
        "--eval-freq", "0", "--no-progress", "--hyperparams", "past_peak_schedule:{start: 1.0, end: 2.0}"])
    with pytest.raises(SystemExit, match="either past_peak_budget or past_peak_schedule"):
        training.setup(args)
