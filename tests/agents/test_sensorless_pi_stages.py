"""The sensorless PI's actions, pinned bit for bit, and its grouped stage parameters.

``data/sensorless_pi_pinned.npz`` holds, for three env episodes (traction preset, EKF, 10 ms, seed 0, no
early termination: ``paper`` and ``random:0`` for 500 steps, ``dry_to_very_low`` for 800 steps, which
crosses the drop to very-low rail at 5 s and so the slip recovery), the observations the controller saw and
the actions it returned, recorded before its ``predict`` was split into stages; and the actions of a
seeded synthetic closed loop over a batch of 8 envs (random observations around plausible operating points,
the controller's own action fed back as ``prev_action``, random episode resets) that drives every stage,
the drive-limit anti-windup included. Replaying the recorded observations isolates the controller from any
change in the env: the actions must be identical, not close. ``python tests/agents/test_sensorless_pi_stages.py
OUT.npz`` re-records the file (only ever after a deliberate change of the controller's behaviour).
"""

from __future__ import annotations

import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import railgym
from agents._common import ACCEL, ADHESION, DEMAND, LOAD_TORQUE, OMEGA, PREV_ACTION
from agents.sensorless_pi import (
    AntiWindupParams,
    DitherParams,
    RampParams,
    RecoveryParams,
    SensorlessPI,
    SlopeLoopParams,
)

PINNED = Path(__file__).parent / "data" / "sensorless_pi_pinned.npz"
EPISODES = {"paper": 500, "random:0": 500, "dry_to_very_low": 800}
MODES = ("normal", "recover", "ramp")


def make_env(scenario: str = "paper"):
    return gym.make(railgym.ENV_ID, preset="traction", scenario=scenario, control_period=0.01, max_creepage=None)


def record_episode(scenario: str, steps: int):
    """Observations seen and actions returned in one closed-loop episode (seed 0)."""
    env = make_env(scenario)
    ctrl = SensorlessPI.from_env(env)
    obs, _ = env.reset(seed=0)
    state, seen, actions = None, [], []
    for k in range(steps):
        action, state = ctrl.predict(obs[None], state=state, episode_start=np.array([k == 0]))
        seen.append(np.array(obs, copy=True))
        actions.append(action[0].copy())
        obs, _, terminated, truncated, _ = env.step(action[0])
        assert not (terminated or truncated)
    return np.array(seen), np.array(actions)


def synthetic_loop(ctrl: SensorlessPI, n: int = 8, steps: int = 600, seed: int = 0):
    """Actions ``(steps, n)``, modes and anti-windup counters of a seeded synthetic closed loop (see the module
    docstring), and the final state."""
    rng = np.random.default_rng(seed)
    w = rng.uniform(0.1, 1.2, n)
    t_l = rng.uniform(0.0, 0.5, n)
    mu = rng.uniform(0.02, 0.35, n)
    demand = rng.choice([0.3, 0.7, 1.0], n)
    prev = np.zeros(n)
    state, actions, modes, sat = None, [], [], []
    for k in range(steps):
        w = np.abs(w + rng.normal(0.0, 0.003, n))
        t_l = np.clip(t_l + rng.normal(0.0, 0.01, n), -0.2, 1.0)
        mu = np.clip(mu + rng.normal(0.0, 0.005, n), 0.0, 0.5)
        accel = rng.normal(0.0, 0.01, n) + (rng.random(n) < 0.02) * rng.uniform(0.02, 0.2, n)
        demand = np.where(rng.random(n) < 0.01, rng.choice([0.3, 0.7, 1.0], n), demand)
        obs = np.zeros((n, ctrl.s.obs_dim), dtype=np.float32)
        obs[:, OMEGA], obs[:, ACCEL], obs[:, LOAD_TORQUE] = w, accel, t_l
        obs[:, ADHESION], obs[:, DEMAND], obs[:, PREV_ACTION] = mu, demand, prev
        action, state = ctrl.predict(obs, state=state, episode_start=(rng.random(n) < 0.005) | (k == 0))
        prev = action[:, 0].astype(np.float64)
        actions.append(action[:, 0])
        modes.append(state["mode"].copy())
        sat.append(state["sat"].copy())
    return np.array(actions), np.array(modes), np.array(sat), state


@pytest.fixture(scope="module")
def pinned():
    return dict(np.load(PINNED))


@pytest.fixture(scope="module")
def controller():
    return SensorlessPI.from_env(make_env())


@pytest.mark.parametrize("scenario", list(EPISODES))
def test_replayed_episode_gives_the_pinned_actions_bit_for_bit(scenario, pinned, controller):
    key = scenario.replace(":", "")
    obs, expected = pinned[f"{key}_obs"], pinned[f"{key}_actions"]
    assert obs.shape[0] == EPISODES[scenario]
    state, got = None, []
    for k, o in enumerate(obs):
        action, state = controller.predict(o[None], state=state, episode_start=np.array([k == 0]))
        got.append(action[0])
    assert np.array_equal(np.array(got), expected)


def test_synthetic_batch_gives_the_pinned_actions_bit_for_bit(pinned, controller):
    actions, modes, sat, state = synthetic_loop(controller)
    assert np.array_equal(actions, pinned["synthetic_actions"])
    # The loop exercises every mode and the drive-limit clamp (else the pin would not guard them).
    assert set(np.unique(modes)) == {0, 1, 2}
    assert (sat >= controller.windup.sat_steps).sum() > 20
    assert np.array_equal(controller.features(state), pinned["synthetic_features"])


def test_parameter_groups_accept_dicts_and_name_bad_fields():
    env = make_env()
    a = SensorlessPI.from_env(env, recovery={"cut": 0.2}, slope=SlopeLoopParams(target=0.5))
    assert a.recovery == RecoveryParams(cut=0.2) and a.slope_target == 0.5
    assert a.dither == DitherParams() and a.ramp == RampParams() and a.windup == AntiWindupParams()
    with pytest.raises(ValueError, match=r"unknown RecoveryParams field\(s\) \['cutt'\]"):
        SensorlessPI.from_env(env, recovery={"cutt": 0.2})
    with pytest.raises(ValueError, match=r"SlopeLoopParams.target must be in \(0.0, inf\]"):
        SlopeLoopParams(target=-0.6)
    with pytest.raises(ValueError, match="RampParams.back must be in"):
        RampParams(back=1.2)
    with pytest.raises(ValueError, match="DitherParams.hz must be a finite number"):
        DitherParams(hz=float("nan"))
    with pytest.raises(ValueError, match="AntiWindupParams.sat_steps must be a whole number"):
        AntiWindupParams(sat_steps=2.5)
    with pytest.raises(TypeError, match="expected a RampParams or a dict"):
        SensorlessPI.from_env(env, ramp=[0.1])
    with pytest.raises(TypeError):
        SensorlessPI.from_env(env, cut=0.2)  # the flat keywords of earlier versions are gone


def test_a_parameter_group_reaches_its_stage(pinned):
    """The recovery's torque (``cut``) only shows once a slip is detected: replaying the drop episode with a
    non-braking recovery changes the actions only from the first recovery step on."""
    obs = pinned["dry_to_very_low_obs"]
    runs = {}
    for cut in (-0.3, 0.2):
        ctrl = SensorlessPI.from_env(make_env(), recovery={"cut": cut})
        state, acts, modes = None, [], []
        for k, o in enumerate(obs):
            action, state = ctrl.predict(o[None], state=state, episode_start=np.array([k == 0]))
            acts.append(action[0, 0])
            modes.append(state["mode"][0])
        runs[cut] = (np.array(acts), np.array(modes))
    first = int(np.argmax(runs[-0.3][1] == 1))
    assert first > 0 and np.array_equal(runs[-0.3][0][:first], runs[0.2][0][:first])
    assert runs[-0.3][0][first] < 0.0 < runs[0.2][0][first]
    assert np.array_equal(runs[-0.3][0], pinned["dry_to_very_low_actions"][:, 0])


def _record(path: str) -> None:
    out = {}
    for scenario, steps in EPISODES.items():
        out[f"{scenario.replace(':', '')}_obs"], out[f"{scenario.replace(':', '')}_actions"] = \
            record_episode(scenario, steps)
    ctrl = SensorlessPI.from_env(make_env())
    out["synthetic_actions"], _, _, state = synthetic_loop(ctrl)
    out["synthetic_features"] = ctrl.features(state)
    np.savez_compressed(path, **out)


if __name__ == "__main__":
    _record(sys.argv[1])
