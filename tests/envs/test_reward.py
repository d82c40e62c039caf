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
