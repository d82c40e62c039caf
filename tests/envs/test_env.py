"""ReAdhesion-v0: Gymnasium/SB3 conformance, determinism, no truth leak, vector == single, bad input."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import railgym
from railgym.envs import pipeline as pl
from railgym.envs.core import EnvCore
from railgym.envs.readhesion import ReAdhesionEnv
from railgym.envs.vector import ReAdhesionVectorEnv

ESTIMATORS = ("ekf", "ukf", "oracle")


def rollout(env, seed, n, action_fn=lambda k: np.array([0.4], dtype=np.float32)):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    rewards = []
    for k in range(n):
        obs, r, term, trunc, info = env.step(action_fn(k))
        out.append(obs)
        rewards.append(r)
        if term or trunc:
            break
    return np.array(out), np.array(rewards)


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_gymnasium_env_checker(estimator):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(railgym.ENV_ID, estimator=estimator, scenario="random")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.parametrize("estimator", ("ekf", "ukf"))
def test_sb3_env_checker(estimator):
    sb3_env_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = ReAdhesionEnv(estimator=estimator, scenario="dry")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_env_checker.check_env(env, warn=True)


def test_registered_and_paper_preset_runs():
    assert railgym.ENV_ID in gym.registry
    env = gym.make(railgym.ENV_ID, preset="paper", scenario="dry", control_period=0.01)
    obs, rewards = rollout(env, 3, 50)
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(rewards))


def test_same_seed_same_rollout_different_seed_differs():
    env = ReAdhesionEnv(scenario="random")
    a1, r1 = rollout(env, 7, 200)
    a2, r2 = rollout(env, 7, 200)
    b, rb = rollout(env, 8, 200)
    np.testing.assert_array_equal(a1, a2)
    np.testing.assert_array_equal(r1, r2)
    assert a1.shape != b.shape or not np.array_equal(a1, b)


def test_observation_has_no_truth_leak():
    """Poison every truth-only output of the pipeline with NaN: the compiled observation frame must not change.

    The observation builder may read only the estimator's outputs (and the demand / previous action); if it
    read the true creepage, speed, force or friction, the poisoned frame would hold NaN or differ.
    """
    from railgym.envs import task as tk

    truth_cols = [pl.Q_XI, pl.Q_SLIP, pl.Q_F, pl.Q_F_MEAN, pl.Q_V, pl.Q_S, pl.Q_TE, pl.Q_MU0, pl.Q_F_PEAK,
                  pl.Q_XI_PEAK, pl.Q_WEAR, pl.Q_PAST_PEAK, pl.Q_XI_MAX, pl.Q_SLIP_MAX, pl.Q_TL,
                  pl.Q_F_PEAK_MEAN, pl.Q_W]
    env = ReAdhesionEnv(scenario="dry_to_very_low", max_creepage=None)
    env.reset(seed=5)
    core = env.core
    checked = 0
    for k in range(120):
        env.step(np.array([0.4], dtype=np.float32))
        if k % 10:
            continue
        clean, dirty = np.zeros(core.obs_dim_base), np.zeros(core.obs_dim_base)
        tk.observation_frame_kernel(0, 0.0, core.pipeline, core.task, core.tstate, clean)
        poisoned = core.out.copy()
        poisoned[:, truth_cols] = np.nan
        tk.observation_frame_kernel(0, 0.0, core.pipeline._replace(out=poisoned), core.task, core.tstate, dirty)
        assert np.all(np.isfinite(clean))
        np.testing.assert_array_equal(clean, dirty)
        checked += 1
    assert checked == 12
    # The frame it builds is what the env returned (newest frame first).
    np.testing.assert_array_equal(core.hist[0, 0].astype(np.float32), core.res.obs[0, :core.obs_dim_base])


def test_oracle_observes_truth_and_ekf_tracks_it():
    env = ReAdhesionEnv(scenario="dry", estimator="ekf")
    env.reset(seed=1)
    for _ in range(100):
        _, _, _, _, info = env.step(np.array([0.4], dtype=np.float32))
    # After 1 s the EKF's speed and torque are close to the truth.
    assert abs(info["motor_speed_est_radps"] - info["motor_speed_radps"]) < 0.01 * info["motor_speed_radps"]
    assert abs(info["load_torque_est_nm"] - info["load_torque_nm"]) < 0.05 * abs(info["load_torque_nm"])


def test_vector_env_equals_single_envs():
    n, steps = 3, 150
    venv = ReAdhesionVectorEnv(num_envs=n, scenario="random", max_creepage=0.05)
    singles = [ReAdhesionEnv(scenario="random", max_creepage=0.05) for _ in range(n)]
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.2, 1.0, (steps, n, 1)).astype(np.float32)
    vobs, _ = venv.reset(seed=11)
    sobs = [e.reset(seed=11 + i)[0] for i, e in enumerate(singles)]
    np.testing.assert_array_equal(vobs, np.array(sobs))
    done = np.zeros(n, dtype=bool)
    resets = 0
    for k in range(steps):
        vobs, vr, vterm, vtrunc, _ = venv.step(actions[k])
        for i, e in enumerate(singles):
            if done[i]:
                o, _ = e.reset()
                r, te, tr = 0.0, False, False
                resets += 1
            else:
                o, r, te, tr, _ = e.step(actions[k, i])
            done[i] = te or tr
            np.testing.assert_array_equal(vobs[i], o)
            assert vr[i] == r and vterm[i] == te and vtrunc[i] == tr
    assert resets > 0  # the tight creepage limit made autoreset happen


def test_make_vec_entry_point():
    venv = gym.make_vec(railgym.ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", scenario="wet")
    obs, _ = venv.reset(seed=0)
    assert obs.shape == (2, 6)
    obs, r, *_ = venv.step(np.full((2, 1), 0.3, dtype=np.float32))
    assert np.all(np.isfinite(obs)) and r.shape == (2,)


def test_long_random_run_has_no_nan():
    """10^5 env steps on `random` (vector env of 10 x 10^4 steps), observations and rewards finite."""
    venv = ReAdhesionVectorEnv(num_envs=10, scenario="random")
    obs, _ = venv.reset(seed=123)
    rng = np.random.default_rng(1)
    for _ in range(10_000):
        obs, r, term, trunc, info = venv.step(rng.uniform(-0.1, 1.0, (10, 1)))
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(r))


def test_bad_actions_and_options():
    env = ReAdhesionEnv(scenario="dry")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan], dtype=np.float32))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.inf], dtype=np.float32))
    _, _, _, _, info = env.step(np.array([3.0], dtype=np.float32))
    assert info["action_clipped"] and info["action_clip_count"] == 1
    assert info["torque_cmd_nm"] == pytest.approx(env.core.t_max)
    with pytest.raises(ValueError, match="estimator"):
        ReAdhesionEnv(estimator="kalman")
    with pytest.raises(ValueError, match="flux_source"):
        ReAdhesionEnv(flux_source="magic")
    with pytest.raises(ValueError, match="control_period"):
        ReAdhesionEnv(control_period=0.0101)
    with pytest.raises(ValueError, match="unknown option"):
        ReAdhesionEnv(contol_period=0.01)
    with pytest.raises(ValueError, match="traction"):
        ReAdhesionEnv(reward={"tracton": 1.0})
    with pytest.raises(ValueError, match="scenario"):
        ReAdhesionEnv(scenario="sunny")


def test_estimator_failure_is_recovered_and_flagged():
    env = ReAdhesionEnv(scenario="dry")
    env.reset(seed=0)
    env.core.ph[0] = -np.eye(6)  # a covariance that is not positive definite
    _, r, _, _, info = env.step(np.array([0.3], dtype=np.float32))
    assert info["estimator_recoveries"] >= 1
    assert np.isfinite(r)
    for _ in range(20):
        obs, *_ = env.step(np.array([0.3], dtype=np.float32))
    assert np.all(np.isfinite(obs))
    assert np.all(np.linalg.eigvalsh(env.core.ph[0]) > 0)


def test_termination_on_runaway_slip_and_truncation():
    env = ReAdhesionEnv(scenario="very_low", max_creepage=0.5)
    env.reset(seed=0)
    for _ in range(2000):
        _, _, term, trunc, info = env.step(np.array([1.0], dtype=np.float32))
        if term or trunc:
            break
    assert term and not trunc and abs(info["creepage"]) > 0.5
    env = ReAdhesionEnv(scenario="dry", control_period=0.05)
    env.reset(seed=0)
    n = 0
    while True:
        _, _, term, trunc, info = env.step(np.array([0.2], dtype=np.float32))
        n += 1
        if term or trunc:
            break
    assert trunc and n == round(20.0 / 0.05)


def test_render_rgb_array():
    env = ReAdhesionEnv(scenario="dry", render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.array([0.3], dtype=np.float32))
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert frame.std() > 0  # something was drawn
    env.close()


def test_info_truth_consistency():
    """info's truth agrees with the contact model: F_a = polach(creepage, V) for the current condition."""
    from railgym.physics.contact import CONDITIONS, polach_force

    env = ReAdhesionEnv(scenario="wet")
    env.reset(seed=0)
    for _ in range(30):
        _, _, _, _, info = env.step(np.array([0.2], dtype=np.float32))
    f = polach_force(info["creepage"], info["vehicle_speed_mps"], CONDITIONS["wet"])
    assert info["condition"] == "wet"
    assert f == pytest.approx(info["adhesion_force_n"], rel=1e-9)
    assert 0.0 < info["creepage"] < info["peak_creepage"]


def test_core_is_shared():
    env = ReAdhesionEnv()
    venv = ReAdhesionVectorEnv(num_envs=2)
    assert isinstance(env.core, EnvCore) and isinstance(venv.core, EnvCore)


def test_parallel_vector_env_gives_identical_numbers():
    a = ReAdhesionVectorEnv(num_envs=4, scenario="random", parallel=True)
    b = ReAdhesionVectorEnv(num_envs=4, scenario="random", parallel=False)
    oa, _ = a.reset(seed=3)
    ob, _ = b.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(60):
        act = rng.uniform(0.0, 1.0, (4, 1))
        oa, ra, *_ = a.step(act)
        ob, rb, *_ = b.step(act)
        np.testing.assert_array_equal(oa, ob)
        np.testing.assert_array_equal(ra, rb)


def test_obs_names_label_every_entry():
    env = ReAdhesionEnv(history=3, ground_speed_sensor=True)
    assert len(env.obs_names) == env.observation_space.shape[0] == 21
    assert env.obs_names[0] == "omega_m_est[t-0]" and env.obs_names[6] == "ground_speed[t-0]"


@pytest.mark.parametrize("speed", [8.0, 25.0])
def test_demand_force_is_capped_by_the_drive_capability(speed):
    """info's demand_force_n = min(demand x min(T_max, P_max/omega), T_cap(omega)) n_i / (2 r) at the
    vehicle's rolling speed; at 25 m/s (1.7 x base speed) the capability binds, below 0.8 P_max/omega."""
    from railgym.physics.capability import torque_capability
    from railgym.physics.rail import RailSchedule
    from railgym.scenarios import Scenario

    scen = Scenario(name="fast", schedule=RailSchedule.constant("dry"), initial_speed=speed, duration=1.0,
                    demand=((0.0, 0.9),))
    env = ReAdhesionEnv(scenario=scen)
    env.reset(seed=0)
    drive, dt = env.core.preset.drive, env.core.preset.plant.drivetrain
    for _ in range(5):
        _, _, _, _, info = env.step(np.array([0.1], dtype=np.float32))
    w = info["vehicle_speed_mps"] * dt.n_i / dt.r
    nameplate = 0.9 * float(drive.torque_available(w))
    cap = float(torque_capability(drive, w))
    expected = min(nameplate, cap) * dt.n_i / (2 * dt.r)
    assert info["demand_force_n"] == pytest.approx(expected, rel=2e-3)  # tabulated capability
    if speed > 20.0:
        assert cap < 0.8 * float(drive.torque_available(w)) and info["demand_force_n"] < nameplate * dt.n_i / (2 * dt.r)
    else:
        assert info["demand_force_n"] == pytest.approx(nameplate * dt.n_i / (2 * dt.r), rel=1e-9)


def test_privileged_observation_equals_the_truth_in_info():
    """privileged=True appends the true creepage, peak creepage and vehicle speed (/30 m/s): exactly
    info's truth of the same step; by default they are absent and the other entries are unchanged."""
    from railgym.envs.core import PRIVILEGED_OBS, V_SCALE

    plain = ReAdhesionEnv(scenario="dry_to_very_low")
    priv = ReAdhesionEnv(scenario="dry_to_very_low", privileged=True)
    assert not set(PRIVILEGED_OBS) & set(plain.obs_names)
    assert priv.obs_names[-3:] == PRIVILEGED_OBS
    assert priv.observation_space.shape[0] == plain.observation_space.shape[0] + 3
    o_plain, _ = plain.reset(seed=3)
    o_priv, _ = priv.reset(seed=3)
    np.testing.assert_array_equal(o_priv[:-3], o_plain)
    assert o_priv[-3] == 0.0 and o_priv[-2] > 0.0  # rolling at zero creepage; the peak of the first rail
    ip = None
    for k in range(150):  # through the dry -> very-low change: the creepage moves
        a = np.array([0.9 if k < 120 else 0.2], dtype=np.float32)
        o_plain, *_ = plain.step(a)
        o_priv, _, _, _, ip = priv.step(a)
        np.testing.assert_array_equal(o_priv[:-3], o_plain)
        np.testing.assert_array_equal(
            o_priv[-3:], np.array([ip["creepage"], ip["peak_creepage"], ip["vehicle_speed_mps"] / V_SCALE],
                                  dtype=np.float32))
    assert ip["creepage"] > 0.0
    idx = [priv.obs_names.index(n) for n in PRIVILEGED_OBS]
    assert idx == [6, 7, 8]
    with pytest.raises(ValueError, match="privileged"):
        ReAdhesionEnv(privileged="yes")


def _diverge(env):
    """Throw the EKF's speed estimate where its RK4 prediction is unstable (n_p omega T_s > 2.8), as a filter
    lost after a bad start would be."""
    env.unwrapped.core.xh[0, 4] = 4000.0  # rad/s, about 10x the truth


def test_a_lost_estimator_is_reinitialised_and_reported():
    """With the health monitor (the default) a diverged EKF is re-initialised, counted in info and flagged;
    its speed estimate is back near the truth within 1 s. Without it the same filter stays lost. Nominal
    runs never reset (the pinned trajectories are unchanged with the monitor on)."""
    runs = {}
    for health in (True, False):
        env = ReAdhesionEnv(scenario="dry", estimator_health=health, max_creepage=None)
        env.reset(seed=0)
        a = np.array([0.3], dtype=np.float32)
        for _ in range(100):
            _, _, _, _, info = env.step(a)
        assert info["estimator_resets"] == 0 and info["estimator_healthy"] == 1.0
        _diverge(env)
        infos = [env.step(a)[4] for _ in range(100)]  # 1 s
        runs[health] = infos
    on, off = runs[True], runs[False]
    assert on[-1]["estimator_resets"] >= 1 and min(i["estimator_healthy"] for i in on) == 0.0
    err_on = abs(on[-1]["motor_speed_est_radps"] - on[-1]["motor_speed_radps"]) / on[-1]["motor_speed_radps"]
    err_off = abs(off[-1]["motor_speed_est_radps"] - off[-1]["motor_speed_radps"]) / off[-1]["motor_speed_radps"]
    assert err_on < 0.01, err_on
    assert off[-1]["estimator_resets"] == 0 and not err_off < 0.1  # lost (or NaN)


def test_estimator_observation_entries_equal_info():
    from railgym.envs.core import ESTIMATOR_OBS

    env = ReAdhesionEnv(scenario="dry", estimator_obs=True, ground_speed_sensor=True)
    assert env.obs_names[7:10] == ESTIMATOR_OBS and env.observation_space.shape == (10,)
    obs, _ = env.reset(seed=1)
    assert obs[7] == 1.0 and obs[8] == 0.0  # healthy; windowed NIS at its mean 2
    t_max = env.unwrapped.nameplate.torque_limit
    k = env.unwrapped.nameplate.force_per_torque
    for _ in range(30):
        obs, _, _, _, info = env.step(np.array([0.3], dtype=np.float32))
        expected = [info["estimator_healthy"], np.log10(info["estimator_nis_window"] / 2.0),
                    info["adhesion_force_est_std_n"] / k / t_max]
        np.testing.assert_allclose(obs[7:10], np.array(expected, dtype=np.float32), rtol=1e-6, atol=1e-7)
    assert 0.0 < info["estimator_nis_window"] < 10.0
