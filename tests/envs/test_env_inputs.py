"""Env input hardening, the public nameplate, the controller protocol and the estimator discretisations."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.error import ResetNeeded

from railgym.controllers import Controller, ResettableController
from railgym.envs.readhesion import ReAdhesionEnv
from railgym.envs.sb3_vec import RailVecEnv
from railgym.envs.vector import ReAdhesionVectorEnv
from railgym.presets import get_preset


@pytest.mark.parametrize("action", ["0.3", b"0.3", np.array([0.3 + 0.1j]), np.array([True]), True,
                                    np.array(["a"]), None])
def test_actions_must_be_real_numbers(action):
    env = ReAdhesionEnv(scenario="dry")
    env.reset(seed=0)
    with pytest.raises(TypeError, match="real numbers"):
        env.step(action)
    # The failed step changed nothing: the env still steps.
    obs, *_ = env.step(np.array([0.3], dtype=np.float32))
    assert np.all(np.isfinite(obs))


def test_integer_and_float64_actions_are_accepted():
    a = ReAdhesionEnv(scenario="dry")
    b = ReAdhesionEnv(scenario="dry")
    a.reset(seed=0)
    b.reset(seed=0)
    oa, *_ = a.step(np.array([1], dtype=np.int64))
    ob, *_ = b.step(np.array([1.0], dtype=np.float32))
    np.testing.assert_array_equal(oa, ob)


def test_vector_env_action_shape_is_checked():
    venv = ReAdhesionVectorEnv(num_envs=2, scenario="dry")
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2, 1\)"):
        venv.step(np.zeros((1, 2)))
    with pytest.raises(ValueError, match=r"shape \(2, 1\)"):
        venv.step(np.zeros((2, 2)))
    with pytest.raises(TypeError, match="real numbers"):
        venv.step(np.array([["x"], ["y"]]))
    obs, *_ = venv.step(np.zeros(2))  # (N,) is accepted as well as (N, 1)
    assert obs.shape == (2, 6)
    sb3 = RailVecEnv(2, scenario="dry")
    sb3.reset()
    with pytest.raises(ValueError, match=r"shape \(2, 1\)"):
        sb3.step_async(np.zeros((1, 2)))


def test_numpy_scalars_accepted_for_options():
    env = ReAdhesionEnv(history=np.int64(3), privileged=np.bool_(True), ground_speed_noise=np.float32(0.1),
                        control_period=np.float64(0.02), max_creepage=np.int64(1))
    assert env.config.history == 3 and type(env.config.history) is int
    assert env.config.privileged is True
    assert env.observation_space.shape == (27,)
    venv = ReAdhesionVectorEnv(num_envs=np.int64(2), parallel=np.bool_(False))
    assert venv.num_envs == 2


@pytest.mark.parametrize("opts", [{"parallel": "yes"}, {"parallel": 1}, {"num_envs": 2.0}, {"num_envs": True}])
def test_vector_options_are_typed(opts):
    kw = {"num_envs": 2, **opts}
    with pytest.raises(ValueError, match="parallel|num_envs"):
        ReAdhesionVectorEnv(**kw)


@pytest.mark.parametrize("opts", [{"history": 2.0}, {"history": np.bool_(True)}, {"privileged": 1},
                                  {"ground_speed_sensor": "no"}, {"control_period": np.bool_(True)}])
def test_bad_option_types_are_rejected(opts):
    with pytest.raises(ValueError, match=next(iter(opts))):
        ReAdhesionEnv(**opts)


def test_step_after_the_episode_end_raises_until_reset():
    env = ReAdhesionEnv(scenario="very_low", max_creepage=0.3)
    with pytest.raises(ResetNeeded, match="reset"):
        env.step(np.array([0.5], dtype=np.float32))
    env.reset(seed=0)
    for _ in range(3000):
        _, _, term, trunc, _ = env.step(np.array([1.0], dtype=np.float32))
        if term or trunc:
            break
    assert term
    with pytest.raises(ResetNeeded, match="ended"):
        env.step(np.array([0.5], dtype=np.float32))
    env.reset(seed=1)
    env.step(np.array([0.5], dtype=np.float32))


def test_a_failed_reset_leaves_the_env_unusable():
    env = ReAdhesionEnv(scenario="dry")
    env.reset(seed=0)
    env.step(np.array([0.3], dtype=np.float32))
    with pytest.raises(ValueError, match="scenario"):
        env.reset(options={"scenario": "sunny"})
    with pytest.raises(ResetNeeded, match="failed"):
        env.step(np.array([0.3], dtype=np.float32))
    env.reset(seed=0)
    env.step(np.array([0.3], dtype=np.float32))
    venv = ReAdhesionVectorEnv(num_envs=2, scenario="dry")
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="seeds"):
        venv.reset(seed=[1, 2, 3])
    with pytest.raises(ResetNeeded):
        venv.step(np.zeros((2, 1)))


def test_nameplate_is_the_preset_nameplate():
    for preset in ("traction", "paper"):
        env = ReAdhesionEnv(preset=preset, control_period=0.02, history=2, ground_speed_sensor=True)
        pre = get_preset(preset)
        npl = env.unwrapped.nameplate
        dt = pre.plant.drivetrain
        assert npl.torque_limit == pre.drive.torque_limit and npl.power_limit == pre.drive.power_limit
        assert npl.gear_ratio == dt.n_i and npl.wheel_radius == dt.r and npl.j_eqv == dt.j_eqv
        assert npl.dt == 0.02 and npl.sample_period == pre.drive.sample_period
        assert npl.f_n == pre.plant.contact.f_n
        assert npl.speed_scale == pytest.approx(30.0 * dt.n_i / dt.r)
        assert npl.accel_scale == pytest.approx(pre.drive.torque_limit / dt.j_eqv)
        assert npl.frame_size * 2 == env.observation_space.shape[0]
        assert npl.force_per_torque == pytest.approx(dt.n_i / (2 * dt.r))
        np.testing.assert_array_equal(npl.available_torque(np.array([1.0, 1e4])),
                                      pre.drive.torque_available(np.array([1.0, 1e4])))
        assert ReAdhesionVectorEnv(num_envs=2, preset=preset).nameplate.torque_limit == npl.torque_limit


def test_the_observation_scales_are_the_nameplate_scales():
    """obs[0] x speed_scale is the estimated motor speed in info (within float32 rounding)."""
    env = ReAdhesionEnv(scenario="dry")
    env.reset(seed=0)
    for _ in range(20):
        obs, _, _, _, info = env.step(np.array([0.3], dtype=np.float32))
    npl = env.unwrapped.nameplate
    assert obs[0] * npl.speed_scale == pytest.approx(info["motor_speed_est_radps"], rel=1e-6)
    assert obs[2] * npl.torque_limit == pytest.approx(info["load_torque_est_nm"], rel=1e-5)


def test_controller_protocol():
    from agents.registry import make_controller

    env = ReAdhesionEnv(scenario="dry")
    for name in ("no_control", "sensorless_pi", "pattern"):
        ctrl = make_controller(name, env)
        assert isinstance(ctrl, Controller), name
        obs, _ = env.reset(seed=0)
        action, _ = ctrl.predict(obs, None, np.array([True]), True)
        assert np.shape(action) in ((1,), (1, 1))

    class Hold:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return np.zeros((1,), np.float32), state

        def reset(self):
            pass

    assert isinstance(Hold(), Controller) and isinstance(Hold(), ResettableController)
    assert not isinstance(object(), Controller)


@pytest.mark.parametrize("disc", ["euler", "rk4", "rk4x2", "rk4x4", "rk4x16", "adaptive"])
def test_every_estimator_discretisation_is_offered(disc):
    env = ReAdhesionEnv(scenario="dry", discretisation=disc)
    env.reset(seed=0)
    for _ in range(30):
        _, _, _, _, info = env.step(np.array([0.3], dtype=np.float32))
    assert np.isfinite(info["load_torque_est_nm"])
    if disc != "euler":  # forward Euler at 0.5 ms is too coarse for the traction motor: it does not track
        assert abs(info["load_torque_est_nm"] - info["load_torque_nm"]) < 0.1 * abs(info["load_torque_nm"])
    with pytest.raises(ValueError, match="discretisation"):
        ReAdhesionEnv(discretisation="rk8")
