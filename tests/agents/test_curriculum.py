"""The scenario curriculum (agents/curriculum.py): its schedule in closed form, easy draws that qualify and
reproduce, the mix it sets at each rollout of a train.py run, and its validation."""

from __future__ import annotations

import numpy as np
import pytest

from agents import training
from agents.curriculum import EasyFirstSource, check_spec, least_mu, unrestricted_frac
from railgym.scenarios import ScenarioSource


def test_schedule_closed_form():
    assert unrestricted_frac(0.5, 0, 1000) == 0.0
    assert unrestricted_frac(0.5, 250, 1000) == pytest.approx(0.5, rel=1e-15)
    assert unrestricted_frac(0.5, 500, 1000) == 1.0
    assert unrestricted_frac(0.5, 900, 1000) == 1.0


def test_easy_draws_qualify_reproduce_and_the_full_mix_is_the_base_stream():
    src = EasyFirstSource(ScenarioSource("random"), 0.2)
    a = [src.draw(np.random.default_rng(s)) for s in range(20)]
    b = [src.draw(np.random.default_rng(s)) for s in range(20)]
    assert all(least_mu(s) >= 0.2 for s in a)
    assert [s.name for s in a] == [s.name for s in b]
    base = ScenarioSource("random")
    assert np.mean([least_mu(base.draw(np.random.default_rng(s))) >= 0.2 for s in range(200)]) < 0.2
    src.p_unrestricted = 1.0
    for s in range(5):
        rng, ref = np.random.default_rng(s), np.random.default_rng(s)
        ref.random()  # the mix's own uniform draw
        assert src.draw(rng).name == base.draw(ref).name


@pytest.mark.parametrize("spec, match", [({"easy_mu": 0.2}, "mapping"),
                                         ({"easy_mu": 0.0, "until": 0.5}, r"easy_mu must be a number in \(0.0, 0.55\]"),
                                         ({"easy_mu": 0.2, "until": 1.5}, r"until must be a number in \(0.0, 1.0\]"),
                                         ({"easy_mu": "high", "until": 0.5}, "easy_mu must be a number")])
def test_bad_entries_are_named(spec, match):
    with pytest.raises(SystemExit, match=match):
        check_spec(spec)


def test_a_fixed_scenario_is_refused():
    with pytest.raises(SystemExit, match="scenario: random"):
        EasyFirstSource(ScenarioSource("dry"), 0.2)


def test_each_rollout_sets_the_mix_and_early_episodes_are_easy(tmp_path):
    args = training.build_parser().parse_args([
        "--recipe", "scratch_memory", "--run-dir", str(tmp_path / "run"), "--n-timesteps", "512", "--n-envs", "2",
        "--eval-freq", "0", "--no-progress", "--seed", "0", "--hyperparams", "n_steps:64", "batch_size:64",
        "n_epochs:1", "scenario_curriculum:{easy_mu: 0.25, until: 0.5}"])
    exp = training.setup(args)
    core = exp.env.unwrapped.core
    seen = []
    from stable_baselines3.common.callbacks import BaseCallback

    class Record(BaseCallback):
        def _on_rollout_start(self):
            seen.append((self.model.num_timesteps, core.source.p_unrestricted,
                         [least_mu(s) for s in core.scenarios]))

        def _on_step(self):
            return True

    exp.extra_callbacks.append(Record())
    training.learn(exp)
    assert isinstance(core.source, EasyFirstSource) and isinstance(core.source.base, ScenarioSource)
    assert [(t, p) for t, p, _ in seen] == [(0, 0.0), (128, 0.5), (256, 1.0), (384, 1.0)]
    assert min(seen[0][2]) >= 0.25  # the episodes reset before the first rollout were easy
