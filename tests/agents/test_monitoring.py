"""Training episodes carry the benchmark's metrics in their final step's info (EpisodeMetrics under
VecMonitor), computed as railgym.evaluation computes them; the run's validation episodes run in one batch
with the numbers of one at a time."""

import numpy as np
from stable_baselines3.common.vec_env import VecMonitor

from agents.monitoring import EPISODE_METRICS, EpisodeMetrics
from railgym.envs.readhesion import ReAdhesionEnv
from railgym.envs.sb3_vec import RailVecEnv
from railgym.evaluation import TRACE_KEYS, episode_metrics


def test_episode_metrics_match_the_benchmarks_over_the_episode():
    kw = {"scenario": "random", "max_creepage": None}
    venv = VecMonitor(EpisodeMetrics(RailVecEnv(1, **kw)), info_keywords=EPISODE_METRICS)
    venv.seed(3)
    venv.reset()
    env = ReAdhesionEnv(**kw)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    trace = {k: [] for k in TRACE_KEYS}
    for _ in range(20_000):
        a = rng.uniform(0.0, 0.6, size=(1, 1)).astype(np.float32)
        _, _, done, infos = venv.step(a)
        _, _, term, trunc, info = env.step(a[0])
        for k in TRACE_KEYS:
            trace[k].append(info[k])
        if done[0]:
            break
    assert done[0] and (term or trunc)
    # The wrapper sees every step's truth, the last included (the autoreset keeps the final step's info).
    ref = episode_metrics({k: np.asarray(v, dtype=float) for k, v in trace.items()}, env.core.dt)
    ep = infos[0]["episode"]
    assert np.isclose(ep["utilisation"], ref["utilisation"], rtol=1e-12)
    assert np.isclose(ep["time_past_peak_frac"], ref["time_past_peak_frac"], rtol=1e-12, atol=1e-15)
    assert 0.0 < ep["utilisation"] <= 1.05 and ep["l"] == len(trace["time_s"])


def test_validation_episodes_run_in_one_batch_with_the_numbers_of_one_at_a_time(tmp_path, monkeypatch):
    import json

    import gymnasium as gym
    from stable_baselines3 import PPO

    import railgym.evaluation as evaluation  # (importing railgym registers the env)
    from agents.monitoring import RunCallback
    from agents.rl import SB3Policy

    kw = {"preset": "traction", "scenario": "random", "history": 2}
    cb = RunCallback(tmp_path, kw, None, eval_freq=0, eval_episodes=3, save_freq=0)
    model = PPO("MlpPolicy", gym.make("railgym/ReAdhesion-v0", **kw), n_steps=64, seed=0, device="cpu")
    pol = SB3Policy(model)
    batched = cb._episodes(pol)
    assert cb._eval_venv is not None and cb._eval_venv.num_envs == 3
    monkeypatch.setattr(evaluation, "batch_invariant", lambda c: False)
    alone = cb._episodes(pol)
    assert [e.record["scenario"] for e in alone] == ["random:100000", "random:100001", "random:100002"]
    assert json.dumps([e.record for e in batched]) == json.dumps([e.record for e in alone])
    assert [e.episode_return for e in batched] == [e.episode_return for e in alone]
    assert all(np.isfinite(e.episode_return) and len(e.trace["time_s"]) == 3000 for e in alone)
