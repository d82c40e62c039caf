"""Action designs: the mapping against closed forms, its inverse, bounds, clipping counted, check_env."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from railgym.envs.actions import ACTION_BOUNDS, ACTION_DESIGNS, action_from_torque, torque_from_action
from railgym.envs.readhesion import ReAdhesionEnv

T_MAX = 3600.0


def test_closed_forms():
    t_min = T_MAX / 1000.0
    np.testing.assert_allclose(torque_from_action("torque", [-1.0, 0.5, 2.0], T_MAX), [-T_MAX, 1800.0, T_MAX])
    np.testing.assert_allclose(torque_from_action("demand_fraction", [-1.0, 1.0 / 3.0, 1.0, 3.0], T_MAX,
                                                  t_demand=2000.0), [0.0, 2000.0, 3000.0, 3000.0])
    np.testing.assert_allclose(torque_from_action("log_torque", [-1.0, 0.0, 1.0], T_MAX),
                               [t_min, math.sqrt(t_min * T_MAX), T_MAX], rtol=1e-12)
    # log_rate: at most x2 (or /2) per step, held inside [T_min, T_max].
    prev = np.log([100.0, 100.0, 3000.0, 4.0])
    np.testing.assert_allclose(torque_from_action("log_rate", [1.0, -0.5, 1.0, -1.0], T_MAX, log_prev=prev),
                               [200.0, 100.0 / math.sqrt(2.0), T_MAX, t_min], rtol=1e-12)


@pytest.mark.parametrize("design", ACTION_DESIGNS)
def test_inverse_round_trips(design):
    lo, hi = ACTION_BOUNDS[design]
    a = np.linspace(lo, hi, 41)
    kw = {"t_demand": 2500.0} if design == "demand_fraction" else {}
    if design == "log_rate":
        kw["log_prev"] = math.log(300.0)
        a = np.linspace(-1.0, 1.0, 41)  # all inside [T_min, T_max] from 300 N m
    t = torque_from_action(design, a, T_MAX, **kw)
    np.testing.assert_allclose(action_from_torque(design, t, T_MAX, **kw), a, atol=1e-12)
    # Out-of-reach torques map to the bounds.
    assert action_from_torque(design, 1e9, T_MAX, **kw) == hi
    if design != "torque":
        assert action_from_torque(design, -5.0, T_MAX, **kw) == lo


@pytest.mark.parametrize("design", ACTION_DESIGNS)
def test_env_maps_and_counts_clips(design):
    env = ReAdhesionEnv(scenario="dry", action=design)
    lo, hi = ACTION_BOUNDS[design]
    assert tuple(env.action_space.low) == (lo,) and tuple(env.action_space.high) == (hi,)
    env.reset(seed=0)
    prev_w = env.core.xh[0, 4]
    log_prev = math.log(0.025 * T_MAX)  # log_rate's start torque
    mid = 0.5 * (lo + hi)
    for k, a in enumerate([mid, hi + 1.0, lo - 1.0, mid]):
        _, _, _, _, info = env.step(np.array([a], dtype=np.float32))
        ac = min(max(a, lo), hi)
        t_demand = info["demand_fraction"] * float(env.nameplate.available_torque(prev_w))
        expected = torque_from_action(design, np.float32(ac), T_MAX, t_demand=t_demand, log_prev=log_prev)
        assert info["torque_cmd_nm"] == pytest.approx(float(expected), rel=1e-6), k
        assert info["action_clipped"] == (a != ac)
        log_prev = math.log(max(info["torque_cmd_nm"], 1e-300))
        prev_w = info["motor_speed_est_radps"]
    assert info["action_clip_count"] == 2


def test_log_rate_starts_at_its_start_torque_and_doubles():
    env = ReAdhesionEnv(scenario="dry", action="log_rate")
    for seed in (0, 1):  # every episode starts from T_start = 0.025 T_max
        env.reset(seed=seed)
        torques = [env.step(np.array([1.0], dtype=np.float32))[4]["torque_cmd_nm"] for _ in range(8)]
        np.testing.assert_allclose(torques[:5], 0.025 * T_MAX * 2.0 ** np.arange(1, 6), rtol=1e-12)
        assert torques[-1] == pytest.approx(T_MAX)
    env.reset(seed=2)
    torques = [env.step(np.array([-1.0], dtype=np.float32))[4]["torque_cmd_nm"] for _ in range(12)]
    np.testing.assert_allclose(torques[:4], 0.025 * T_MAX * 0.5 ** np.arange(1, 5), rtol=1e-12)
    assert torques[-1] == pytest.approx(T_MAX / 1000.0)  # held at T_min


@pytest.mark.parametrize("design", ACTION_DESIGNS[1:])
def test_check_env_passes(design):
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(ReAdhesionEnv(scenario="random", action=design), skip_render_check=True)


def test_default_design_is_torque():
    assert ReAdhesionEnv().config.action == "torque"
    with pytest.raises(ValueError, match="action"):
        ReAdhesionEnv(action="voltage")
