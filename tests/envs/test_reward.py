"""The reward's terms against hand-computed values."""

import numpy as np
import pytest

from railgym.envs.reward import RewardWeights, combine, reward_terms


def test_terms_known_values():
    # Demand 10 kN, peak 8 kN -> target 8 kN; delivering 6 kN is 25 % short.
    t = reward_terms(np.array([6e3]), np.array([10e3]), np.array([8e3]), np.array([0.15]), np.array([0.1]),
                     np.array([0.5]), np.array([0.3]), np.array([False]), 100.0)
    assert t["f_target"][0] == 8e3
    assert t["traction"][0] == pytest.approx(0.75)
    assert t["creep"][0] == pytest.approx(-0.5)  # 50 % past the peak creepage
    assert t["past_peak"][0] == -1.0
    assert t["torque_rate"][0] == pytest.approx(-0.04)
    assert t["termination"][0] == 0.0
    w = RewardWeights()
    assert combine(t, w)[0] == pytest.approx(0.75 - 0.5 - 0.5 - 0.5 * 0.04)


def test_stable_side_and_floor():
    t = reward_terms(np.array([0.0]), np.array([0.0]), np.array([8e3]), np.array([0.05]), np.array([0.1]),
                     np.array([0.0]), np.array([0.0]), np.array([True]), 100.0)
    assert t["f_target"][0] == 100.0  # coasting: the floor keeps the ratio defined
    assert t["creep"][0] == 0.0 and t["past_peak"][0] == 0.0
    assert t["termination"][0] == -1.0
    lo, hi = RewardWeights().bounds
    assert lo <= combine(t, RewardWeights())[0] <= hi


def test_weights_validate():
    with pytest.raises(ValueError, match="creep"):
        RewardWeights(creep=-1.0)
    with pytest.raises(TypeError):
        RewardWeights(creeep=1.0)


def test_drive_reference_scores_the_shortfall_in_newtons():
    # The same 2 kN shortfall against an 8 kN target: 25 % of the target, 10 % of a 20 kN drive force.
    args = (np.array([6e3]), np.array([10e3]), np.array([8e3]), np.array([0.05]), np.array([0.1]),
            np.array([0.5]), np.array([0.5]), np.array([False]), 100.0)
    assert reward_terms(*args)["traction"][0] == pytest.approx(0.75)
    assert reward_terms(*args, f_ref=20e3)["traction"][0] == pytest.approx(0.9)
    assert RewardWeights(traction_reference="drive").reference_force(20e3) == 20e3
    assert RewardWeights().reference_force(20e3) == 0.0
    with pytest.raises(ValueError, match="traction_reference"):
        RewardWeights(traction_reference="peak")


def test_env_drive_reference_uses_the_force_at_the_torque_limit():
    from railgym.envs.readhesion import ReAdhesionEnv

    env = ReAdhesionEnv(scenario="leaves", reward={"traction_reference": "drive"})
    npl = env.nameplate
    f_drive = npl.torque_limit * npl.gear_ratio / (2.0 * npl.wheel_radius)
    env.reset(seed=0)
    for _ in range(50):
        _, _, _, _, info = env.step(np.array([0.3], dtype=np.float32))
        short = abs(info["adhesion_force_mean_n"] - info["target_force_n"])
        assert info["reward_terms"]["traction"] == pytest.approx(1.0 - short / f_drive, rel=1e-9, abs=1e-12)
