"""The classic re-adhesion baselines of agents/: they run through the benchmark's evaluator, stay in the
action space, re-adhere after an adhesion drop, and behave the same for a batch as for single envs."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import railgym
from agents.creep_pi import CreepPI
from agents.no_control import NoControl
from agents.pattern import PatternReadhesion
from agents.sensorless_pi import SensorlessPI
from railgym.envs.core import BASE_OBS
from railgym.evaluation import _adhesion_drops, run_episode

BASELINES = {"creep_pi": CreepPI, "sensorless_pi": SensorlessPI, "pattern": PatternReadhesion}


def make_env(controller_name: str, scenario: str = "dry_to_very_low"):
    """The benchmark's convention: traction preset, default EKF, 10 ms control, no early termination."""
    return gym.make(railgym.ENV_ID, preset="traction", scenario=scenario, control_period=0.01, max_creepage=None,
                    ground_speed_sensor=controller_name == "creep_pi")


def make_controller(name: str, env):
    return NoControl() if name == "no_control" else BASELINES[name].from_env(env)


class Recorder:
    """Wraps a controller and records every observation batch and action it returns."""

    def __init__(self, controller):
        self.c = controller
        self.name = controller.name
        self.obs: list[np.ndarray] = []
        self.actions: list[np.ndarray] = []

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        action, state = self.c.predict(obs, state=state, episode_start=episode_start, deterministic=deterministic)
        self.obs.append(np.array(obs, copy=True))
        self.actions.append(np.array(action, copy=True))
        return action, state


@pytest.fixture(scope="module")
def dry_to_very_low_runs():
    """One full dry_to_very_low episode (15 s) per baseline: (episode, recorder)."""
    runs = {}
    for name in BASELINES:
        env = make_env(name)
        rec = Recorder(make_controller(name, env))
        runs[name] = (run_episode(rec, env, seed=0), rec)
    return runs


@pytest.mark.parametrize("name", ["no_control", *BASELINES])
def test_runs_through_the_evaluator_within_the_action_space(name):
    env = make_env(name, scenario="oil")
    rec = Recorder(make_controller(name, env))
    ep = run_episode(rec, env, seed=1, max_steps=300)
    actions = np.concatenate(rec.actions)
    assert actions.shape == (300, 1) and actions.dtype == np.float32
    assert np.all(np.isfinite(actions)) and np.all(np.abs(actions) <= 1.0)
    assert ep.record["duration_s"] == pytest.approx(3.0)
    assert np.isfinite(ep.record["utilisation"])
    assert getattr(rec.c, "name", None)
    # The torque actually applied follows the commands (nothing was clipped by the env).
    assert env.unwrapped.core.clip_count[0] == 0


@pytest.mark.parametrize("name", ["creep_pi", "sensorless_pi"])
def test_creepage_stays_left_of_the_peak_after_recovery(name, dry_to_very_low_runs):
    ep, _ = dry_to_very_low_runs[name]
    tr = ep.trace
    t = tr["time_s"]
    drops = _adhesion_drops(t, tr["peak_force_n"])
    assert len(drops) == 1 and t[drops[0]] == pytest.approx(5.0, abs=0.02)  # the dry -> very-low step
    recovery = ep.record["recovery_time_s"]
    assert 0.0 < recovery < 5.0  # it does recover, well within the 10 s of very-low rail
    after = t > t[drops[0]] + recovery
    assert after.sum() > 500
    assert np.all(np.abs(tr["creepage"][after]) <= tr["peak_creepage"][after])
    # ... and it keeps delivering traction there (not by backing off to nothing).
    f_ach = np.minimum(tr["demand_force_n"], tr["peak_force_mean_n"])
    assert tr["adhesion_force_mean_n"][after].sum() > 0.5 * f_ach[after].sum()


def test_no_control_slips_where_the_baselines_do_not(dry_to_very_low_runs):
    env = make_env("no_control")
    nc = run_episode(NoControl(), env, seed=0).record
    assert nc["time_past_peak_frac"] > 0.5
    for name in ("creep_pi", "sensorless_pi"):
        rec = dry_to_very_low_runs[name][0].record
        assert rec["time_past_peak_frac"] < 0.1
        assert rec["utilisation"] > nc["utilisation"] - 0.4  # a sanity bound; the baselines' table is in README


@pytest.mark.parametrize("name", list(BASELINES))
def test_batch_equals_single_calls_with_episode_start_resets(name):
    # Three single-env episodes: A and B from the start, C a different scenario and seed.
    seqs = {}
    for key, (scenario, seed) in {"A": ("oil", 3), "B": ("dry_to_very_low", 4), "C": ("leaves", 5)}.items():
        env = make_env(name, scenario)
        rec = Recorder(make_controller(name, env))
        run_episode(rec, env, seed=seed, max_steps=120)
        seqs[key] = (np.concatenate(rec.obs), np.concatenate(rec.actions))
    # One controller over a batch of two: row 0 plays A throughout; row 1 plays C for 40 steps, then is
    # reset (episode_start) and plays B from its first step.
    env = make_env(name)
    ctrl = make_controller(name, env)
    state = None
    switch = 40
    for k in range(120):
        kb = k - switch
        row1 = seqs["C"][0][k] if kb < 0 else seqs["B"][0][kb]
        obs = np.stack([seqs["A"][0][k], row1])
        start = np.array([k == 0, k == 0 or kb == 0])
        action, state = ctrl.predict(obs, state=state, episode_start=start, deterministic=True)
        assert action.shape == (2, 1) and action.dtype == np.float32
        np.testing.assert_array_equal(action[0], seqs["A"][1][k])
        expected = seqs["C"][1][k] if kb < 0 else seqs["B"][1][kb]
        np.testing.assert_array_equal(action[1], expected)


def test_no_control_passes_the_demand_through():
    demand = BASE_OBS.index("demand")
    obs = np.random.default_rng(0).uniform(-1.0, 1.0, (5, len(BASE_OBS))).astype(np.float32)
    obs[:, demand] = [0.0, 0.25, 0.5, 0.9, 1.0]
    action, state = NoControl().predict(obs, state=None, episode_start=np.ones(5, dtype=bool))
    assert action.shape == (5, 1) and action.dtype == np.float32 and state is None
    np.testing.assert_array_equal(action[:, 0], obs[:, demand])
    # and in a closed loop: the env's info shows the demand as the command
    env = make_env("no_control", scenario="random:7")
    rec = Recorder(NoControl())
    run_episode(rec, env, seed=0, max_steps=50)
    np.testing.assert_array_equal(np.concatenate(rec.actions)[:, 0], np.concatenate(rec.obs)[:, demand])


def test_creep_pi_requires_the_ground_speed_sensor():
    env = gym.make(railgym.ENV_ID, scenario="dry", max_creepage=None)
    with pytest.raises(ValueError, match="ground_speed_sensor"):
        CreepPI.from_env(env)
