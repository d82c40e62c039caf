"""The privileged supervisor of the sensorless PI: it is the PI when its levers are off and each lever
moves the PI the way the truth says (that a batch gives each row's numbers is tested with the ceiling's, in
test_ceiling_and_adaptive.py)."""

from __future__ import annotations

import numpy as np
import pytest

from agents.sensorless_pi import SensorlessPI
from agents.supervision_bound import PISupervisionBound
from railgym.envs.readhesion import ReAdhesionEnv

BASE = {"preset": "traction", "estimator": "ekf", "control_period": 0.01, "max_creepage": None}


def _frames(steps: int = 300, scenario: str = "dry_to_very_low") -> np.ndarray:
    """Observations of a privileged env driven by the sensorless PI."""
    env = ReAdhesionEnv(**BASE, privileged=True, scenario=scenario)
    pi = SensorlessPI.from_env(env)
    obs, _ = env.reset(seed=0)
    frames, state = [obs], None
    for k in range(steps):
        a, state = pi.predict(obs[None], state, np.array([k == 0]))
        obs, *_ = env.step(a.reshape(-1))
        frames.append(obs)
    return np.array(frames)


def test_needs_the_privileged_observation_and_checks_its_settings():
    env = ReAdhesionEnv(**BASE)
    with pytest.raises(ValueError, match="privileged=True"):
        PISupervisionBound.from_env(env)
    env = ReAdhesionEnv(**BASE, privileged=True)
    for name, value in (("r_target", 0.0), ("k_s", -1.0), ("target_range", 4.0), ("climb_range", 25.0)):
        with pytest.raises(ValueError, match=name):
            PISupervisionBound.from_env(env, **{name: value})


def test_with_its_levers_off_it_is_the_sensorless_pi():
    env = ReAdhesionEnv(**BASE, privileged=True)
    frames = _frames()
    off = PISupervisionBound.from_env(env, k_s=0.0, climb_range=0.0)
    pi = SensorlessPI.from_env(env)
    st_a = st_b = None
    for k, o in enumerate(frames):
        start = np.array([k == 0])
        a, st_a = off.predict(o[None], st_a, start)
        b, st_b = pi.predict(o[None], st_b, start)
        np.testing.assert_array_equal(a, b)


def test_levers_follow_the_true_position_on_the_curve():
    """Left of r_target the set-point falls (closer to the peak) by exp(k_s (r - r_target) dt) and the
    integrator climbs (a larger torque than the PI's from the same state); right of it both go the other
    way."""
    env = ReAdhesionEnv(**BASE, privileged=True)
    frames = _frames(200, scenario="low")
    names = env.unwrapped.obs_names
    i_xi, i_pk = names.index("privileged_creepage"), names.index("privileged_peak_creepage")
    sup = PISupervisionBound.from_env(env)
    setpoint = PISupervisionBound.from_env(env, climb_range=0.0)
    climb = PISupervisionBound.from_env(env, k_s=0.0)
    pi = sup.base
    state = None
    for k, o in enumerate(frames):
        _, state = pi.predict(o[None], state, np.array([k == 0]))
    assert state["mode"][0] == 0  # the slope loop runs (NORMAL), where the integrator lever acts
    dt = sup.s.dt
    for r, sign in ((0.2, -1.0), (1.0, 1.0)):
        o = frames[-1].copy()
        o[i_xi] = r * o[i_pk]
        r_obs = np.float64(o[i_xi]) / np.float64(o[i_pk])  # the observation as the controller reads it
        _, st = setpoint.predict(o[None], state, np.array([False]))
        expect = np.clip(state["target"] * np.exp(sup.k_s * (r_obs - sup.r_target) * dt), sup.lo, sup.hi)
        np.testing.assert_allclose(st["target"], expect, rtol=1e-12)
        assert np.sign(st["target"][0] - state["target"][0]) == sign
        a_climb, _ = climb.predict(o[None], state, np.array([False]))
        a_pi, _ = pi.predict(o[None], state, np.array([False]))
        assert np.sign(a_climb[0, 0] - a_pi[0, 0]) == -sign

