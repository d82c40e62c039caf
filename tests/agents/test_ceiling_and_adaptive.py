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


def _steady_adaptive(steps: int = 600):
    """The adaptive controller after ``steps`` control periods on constant low rail: (controller, the last
    observation, its state)."""
    env = ReAdhesionEnv(**BASE, ground_speed_sensor=True)
    ctl = AdaptiveCreep.from_env(env)
    obs, _ = env.reset(seed=0, options={"scenario": "low"})
    state, start = None, np.array([True])
    for _ in range(steps):
        action, state = ctl.predict(obs[None, :], state=state, episode_start=start)
        start = np.array([False])
        obs, *_ = env.step(action[0])
    return ctl, obs, state


@pytest.mark.parametrize(("fall", "fires"), [(0.80, True), (0.92, False)])
def test_an_adhesion_drop_restarts_the_seeker_left_of_every_peak(fall, fires):
    from agents._common import ADHESION

    ctl, obs, state = _steady_adaptive()
    ln_xc = float(state["ln_xc"][0])
    assert ln_xc > np.log(0.012)  # on low rail the centre sits well above the restart level
    dropped = obs.copy()
    dropped[ADHESION] *= fall  # the estimated adhesion coefficient falls by 20 % (8 %) in one step
    action, new = ctl.predict(dropped[None, :], state=state, episode_start=np.array([False]))
    if fires:  # -ln 0.8 = 0.22 > drop_detect 0.15: restart at xi_restart and brake
        assert new["ln_xc"][0] == pytest.approx(np.log(0.008))
        assert action[0, 0] < 0.0
    else:  # -ln 0.92 = 0.08: within the dither's and the noise's swing, no reaction
        assert abs(float(new["ln_xc"][0]) - ln_xc) < 0.05
        assert action[0, 0] > 0.0


def test_adaptive_rejects_restart_and_drop_settings_out_of_range():
    env = ReAdhesionEnv(**BASE, ground_speed_sensor=True)
    with pytest.raises(ValueError, match="xi_restart"):
        AdaptiveCreep.from_env(env, xi_restart=0.001)
    with pytest.raises(ValueError, match="drop_detect"):
        AdaptiveCreep.from_env(env, drop_detect=-0.1)
