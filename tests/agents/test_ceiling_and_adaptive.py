"""The privileged ceiling and the adaptive ground-speed controller: the env options they need, batched
calls equal single ones, and where they operate on the adhesion curve."""

from __future__ import annotations

import numpy as np
import pytest

from agents.adaptive_creep import AdaptiveCreep
from agents.oracle_ceiling import OracleCeiling
from railgym.envs.readhesion import ReAdhesionEnv
from railgym.evaluation import run_episode

BASE = {"preset": "traction", "estimator": "ekf", "control_period": 0.01, "max_creepage": None}
CASES = {"oracle_ceiling": (OracleCeiling, {"privileged": True}),
         "adaptive_creep": (AdaptiveCreep, {"ground_speed_sensor": True})}


def test_each_needs_its_env_option():
    env = ReAdhesionEnv(**BASE)
    with pytest.raises(ValueError, match="privileged=True"):
        OracleCeiling.from_env(env)
    with pytest.raises(ValueError, match="ground_speed_sensor=True"):
        AdaptiveCreep.from_env(env)
    with pytest.raises(ValueError, match="fraction"):
        OracleCeiling.from_env(ReAdhesionEnv(**BASE, privileged=True), fraction=0.0)


@pytest.mark.parametrize("name", list(CASES))
def test_batch_equals_single_calls(name):
    cls, kw = CASES[name]
    env = ReAdhesionEnv(**BASE, **kw, scenario="dry_to_very_low")
    ctrl = cls.from_env(env)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    frames = [obs]
    for _ in range(80):
        obs, *_ = env.step(np.array([rng.uniform(0.0, 0.5)], dtype=np.float32))
        frames.append(obs)
    frames = np.array(frames)
    other = frames[::-1].copy()  # a second env with another history
    st_b = st_1 = st_2 = None
    for k in range(frames.shape[0]):
        start = np.array([k == 0, k == 0])
        a_b, st_b = ctrl.predict(np.stack([frames[k], other[k]]), st_b, start)
        a_1, st_1 = ctrl.predict(frames[k][None], st_1, start[:1])
        a_2, st_2 = ctrl.predict(other[k][None], st_2, start[:1])
        np.testing.assert_array_equal(a_b[:, 0], [a_1[0, 0], a_2[0, 0]])


@pytest.mark.parametrize(("name", "lo", "hi"), [("oracle_ceiling", 0.8, 1.0), ("adaptive_creep", 0.2, 1.0)])
def test_operates_left_of_the_peak_and_near_it(name, lo, hi):
    cls, kw = CASES[name]
    env = ReAdhesionEnv(**BASE, **kw)
    ep = run_episode(cls.from_env(env), env, seed=0, scenario="low")
    tr = ep.trace
    # where the adhesion (not the demand or the drive's capability) limits the traction
    limited = (tr["time_s"] > 5.0) & (tr["peak_force_mean_n"] < 0.95 * tr["demand_force_n"])
    assert np.count_nonzero(limited) > 500
    ratio = np.median(tr["creepage"][limited] / tr["peak_creepage"][limited])
    assert lo <= ratio <= hi, ratio  # the ceiling's target is 0.9 x the true peak creepage
    assert ep.record["time_past_peak_frac"] < 0.02
    assert ep.record["utilisation"] > 0.9
