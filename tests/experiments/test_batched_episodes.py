"""Episodes run in lockstep on one vector env give, for every shipped controller, the records and traces of
the same episodes run one at a time on a single env, bit for bit; the benchmark's batches do not change
its records; the SB3 policies' row-wise forward pass agrees with the model and with itself across batches."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents import registry
from railgym.envs.readhesion import ReAdhesionEnv
from railgym.envs.vector import ReAdhesionVectorEnv
from railgym.evaluation import batch_invariant, run_episode, run_episodes
from railgym.experiments import benchmark
from railgym.experiments.executors import auto_batch_size, execute, make_batches
from railgym.scenarios import get_scenario


def _short(name, first, second, speed, duration):
    return get_scenario({"name": name, "duration": duration, "initial_speed": speed, "vehicle_mode": "dynamic",
                         "rail": {"axis": "time", "segments": [{"start": 0, "condition": first},
                                                               {"start": 1.0, "condition": second}]}})


# Different lengths (2.0, 2.5 and 1.5 s) in one batch; with max_creepage 0.3, an axle that runs away
# terminates early.
SCENARIOS = [_short("drop", "dry", "very_low", 10.0, 2.0), _short("rise", "low", "dry", 12.0, 2.5),
             _short("runaway", "very_low", "very_low", 20.0, 1.5)]
SEEDS = [0, 1, 2]


def _single_and_batch(name, **env_kw):
    f = registry.factory(name)
    kw = {**benchmark.BASE_ENV, **dict(f.env_kwargs), **env_kw}
    env = ReAdhesionEnv(**kw)
    controller = f(env)
    single = [run_episode(controller, env, seed=s, scenario=sc) for s, sc in zip(SEEDS, SCENARIOS, strict=True)]
    batch = run_episodes(controller, ReAdhesionVectorEnv(num_envs=len(SEEDS), **kw), SEEDS, SCENARIOS)
    return controller, single, batch


@pytest.mark.parametrize("name", registry.controller_names())
def test_batched_episodes_equal_single_episodes_bit_for_bit(name):
    controller, single, batch = _single_and_batch(name, max_creepage=0.3)
    assert batch_invariant(controller)
    assert json.dumps([e.record for e in batch]) == json.dumps([e.record for e in single])  # every float's repr
    for a, b in zip(single, batch, strict=True):
        assert a.trace.keys() == b.trace.keys()
        assert all(np.array_equal(a.trace[k], b.trace[k]) for k in a.trace)
    for e, sc in zip(batch, SCENARIOS, strict=True):  # each episode stops at its own end
        n, full = len(e.trace["time_s"]), round(sc.duration / 0.01)
        assert n < full if e.record["terminated"] else n == full


def test_a_batch_keeps_each_episode_to_its_own_end():
    # The driver's full notch with no control runs away on every rail here: each episode ends on its own step.
    _, single, batch = _single_and_batch("no_control", max_creepage=0.3)
    assert all(e.record["terminated"] for e in batch)
    lengths = [len(e.trace["time_s"]) for e in batch]
    assert len(set(lengths)) == 3 and max(lengths) < 150
    assert [e.record["scenario"] for e in batch] == ["drop", "rise", "runaway"]


def test_run_episodes_max_steps_and_bad_seeds():
    f = registry.factory("sensorless_pi")
    kw = {**benchmark.BASE_ENV, **dict(f.env_kwargs)}
    env = ReAdhesionEnv(**kw)
    controller = f(env)
    venv = ReAdhesionVectorEnv(num_envs=2, **kw)
    eps = run_episodes(controller, venv, [0, 1], SCENARIOS[:2], max_steps=50)
    ref = run_episode(controller, env, seed=1, scenario=SCENARIOS[1], max_steps=50)
    assert [len(e.trace["time_s"]) for e in eps] == [50, 50]
    assert json.dumps(eps[1].record) == json.dumps(ref.record)
    with pytest.raises(ValueError, match="3 seeds for 2 envs"):
        run_episodes(controller, venv, [0, 1, 2], SCENARIOS[:2])


def test_vector_reset_takes_one_scenario_or_one_per_sub_env():
    venv = ReAdhesionVectorEnv(num_envs=3, **benchmark.BASE_ENV)
    obs, info = venv.reset(seed=[4, 5, 6], options={"scenario": SCENARIOS})
    assert list(info["scenario"]) == ["drop", "rise", "runaway"]
    for i, (s, sc) in enumerate(zip([4, 5, 6], SCENARIOS, strict=True)):
        o, _ = ReAdhesionEnv(**benchmark.BASE_ENV).reset(seed=s, options={"scenario": sc})
        np.testing.assert_array_equal(obs[i], o)
    _, info = venv.reset(seed=0, options={"scenario": "wet"})
    assert list(info["scenario"]) == ["wet"] * 3
    with pytest.raises(ValueError, match="lists 2 scenarios for 3 envs"):
        venv.reset(seed=0, options={"scenario": SCENARIOS[:2]})
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['speed'\]"):
        venv.reset(seed=0, options={"speed": 3})


def _jobs_and_factories():
    factories = {f.label: f for f in (registry.factory("sensorless_pi"), registry.factory("no_control"))}
    pairs = [(sc, s) for sc, s in zip(SCENARIOS, SEEDS, strict=True)] + [(SCENARIOS[0], 7)]
    return benchmark.make_jobs(list(factories), pairs, figure_scenarios={"rise"}), factories


def test_benchmark_records_do_not_depend_on_the_batch_size():
    jobs, factories = _jobs_and_factories()
    runs = []
    for size in (1, 3, 32):
        out = sorted(execute(jobs, factories, benchmark.BASE_ENV, backend="serial", batch_size=size),
                     key=lambda r: r[0])
        runs.append(out)
    assert json.dumps([r[1] for r in runs[0]]) == json.dumps([r[1] for r in runs[1]])
    assert json.dumps([r[1] for r in runs[0]]) == json.dumps([r[1] for r in runs[2]])
    for a, b in zip(runs[0], runs[1], strict=True):
        assert (a[2] is None) == (b[2] is None)
        if a[2] is not None:
            assert all(np.array_equal(a[2][k], b[2][k]) for k in a[2])
    assert sum(r[2] is not None for r in runs[1]) == 2  # one "rise" trace per controller


def test_batches_hold_one_controller_each_and_respect_the_size():
    jobs, _ = _jobs_and_factories()
    batches = make_batches(jobs, 3)
    assert [len(b) for b in batches] == [3, 1, 3, 1]
    assert all(len({j.controller for j in b}) == 1 for b in batches)
    assert sorted(j.index for b in batches for j in b) == list(range(len(jobs)))
    durations = [j.scenario.duration for j in batches[0] + batches[1]]
    assert durations == sorted(durations)  # a batch's episodes end about together
    with pytest.raises(ValueError, match="batch_size must be an integer >= 1"):
        make_batches(jobs, 0)
    assert auto_batch_size(1792, 2) == 32 and auto_batch_size(32, 2) == 8 and auto_batch_size(1, 4) == 1


class _Unbatched:
    """A controller without the ``batch_invariant`` attribute: it keeps its own state, one episode at a time."""

    def __init__(self):
        self.calls = []

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        self.calls.append(np.atleast_2d(obs).shape[0])
        return np.full((np.atleast_2d(obs).shape[0], 1), 0.2, dtype=np.float32), state


def test_a_controller_that_does_not_say_it_is_batch_invariant_runs_alone(monkeypatch):
    from railgym.experiments import executors

    c = _Unbatched()

    class _Factory:
        label, env_kwargs, information = "mine", {}, "sensorless"

        def __call__(self, env):
            return c

    jobs = benchmark.make_jobs(["mine"], [(SCENARIOS[0], 0), (SCENARIOS[1], 1)])
    out = list(execute(jobs, {"mine": _Factory()}, benchmark.BASE_ENV, backend="serial", batch_size=2))
    assert len(out) == 2 and set(c.calls) == {1}
    assert not batch_invariant(c)
    assert executors._WORKER["vectors"] == {}


@pytest.mark.parametrize("name", sorted(registry.SHIPPED_POLICIES))
def test_sb3_policies_forward_row_by_row_and_agree_with_the_model(name):
    f = registry.factory(name)
    controller = f(ReAdhesionEnv(**{**benchmark.BASE_ENV, **dict(f.env_kwargs)}))
    pol = controller.policy
    assert pol.batch_invariant and controller.batch_invariant
    rng = np.random.default_rng(0)
    x = rng.normal(size=(97, pol.model.observation_space.shape[0])) * 3.0
    full, _ = pol.predict(x)
    alone = np.concatenate([pol.predict(x[i:i + 1])[0] for i in range(len(x))])
    np.testing.assert_array_equal(full, alone)
    np.testing.assert_array_equal(pol.predict(x[:13])[0], alone[:13])
    ref, _ = pol.model.predict(pol.normalise(x), deterministic=True)
    np.testing.assert_allclose(full, np.clip(ref, -1.0, 1.0), rtol=0, atol=1e-6)  # float32 rounding only


def test_policies_without_a_numpy_actor_use_the_model(tmp_path):
    import gymnasium as gym
    from stable_baselines3 import SAC

    from agents.rl import SB3Policy

    model = SAC("MlpPolicy", gym.make("Pendulum-v1"), learning_starts=0, seed=0, device="cpu")
    pol = SB3Policy(model)
    assert not pol.batch_invariant
    x = np.zeros((2, 3))
    np.testing.assert_array_equal(pol.predict(x)[0], np.clip(model.predict(x, deterministic=True)[0], -1, 1))


def test_the_dither_phasor_of_a_row_does_not_depend_on_the_batch():
    from agents._common import phasor

    rng = np.random.default_rng(3)
    basis = np.exp(-2j * np.pi / 20 * np.arange(20))
    for n in (1, 2, 3, 7, 32, 33, 200):
        window = rng.normal(size=(n, 20))
        rows = np.concatenate([phasor(window[i:i + 1], basis) for i in range(n)])
        np.testing.assert_array_equal(phasor(window, basis), rows)
        np.testing.assert_allclose(phasor(window, basis), window @ basis, rtol=0, atol=1e-13)
