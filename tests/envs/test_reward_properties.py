"""Property tests of the reward: every term and the total stay inside the documented bounds.

The bounds (``railgym.envs.reward``'s module doc and ``RewardWeights.bounds``): traction in [-1, 1],
creep in [-5, 0] (the cap), past-peak and termination in {-1, 0}, torque rate in [-4, 0] (actions in
[-1, 1]), the weighted total in ``[-(w_t + 5 w_c + w_p + 4 w_r + w_term), w_t]``. Checked twice: on
generated inputs through ``reward_terms`` and ``combine``, and through env steps (random actions on very
low rail, where the creepage runs far past the peak), so that the test survives a move of the reward into
a compiled kernel. With the creep cap raised from 5 to 50 in a scratch copy (not committed) both fail:
hypothesis finds a creep term of -6 (``xi_max / xi_peak`` = 7), and the env's fifth step (seed 0, full
torque on very low rail) earns -19.3 against the lower bound -18.5.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from railgym.envs.readhesion import ReAdhesionEnv
from railgym.envs.reward import RewardWeights, combine, reward_terms

pos = st.floats(min_value=1e-6, max_value=1e7, allow_nan=False, allow_infinity=False)
signed = st.floats(min_value=-1e7, max_value=1e7, allow_nan=False, allow_infinity=False)
unit = st.floats(min_value=-1.0, max_value=1.0, allow_nan=False)
weight = st.floats(min_value=0.0, max_value=100.0, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(f_mean=signed, f_demand=signed, f_peak=pos, xi_max=st.floats(-100.0, 100.0), xi_peak=pos, action=unit,
       prev_action=unit, terminated=st.booleans(), f_floor=pos,
       w=st.tuples(weight, weight, weight, weight, weight))
def test_every_term_and_the_total_stay_inside_the_documented_bounds(f_mean, f_demand, f_peak, xi_max, xi_peak,
                                                                     action, prev_action, terminated, f_floor, w):
    a = lambda v: np.array([v], dtype=float)  # noqa: E731
    terms = reward_terms(a(f_mean), a(f_demand), a(f_peak), a(xi_max), a(xi_peak), a(action), a(prev_action),
                         np.array([terminated]), f_floor)
    assert -1.0 <= terms["traction"][0] <= 1.0
    assert -5.0 <= terms["creep"][0] <= 0.0
    assert terms["past_peak"][0] in (-1.0, 0.0)
    assert -4.0 <= terms["torque_rate"][0] <= 0.0
    assert terms["termination"][0] == (-1.0 if terminated else 0.0)
    weights = RewardWeights(traction=w[0], creep=w[1], past_peak=w[2], torque_rate=w[3], termination=w[4])
    lo, hi = weights.bounds
    r = combine(terms, weights)[0]
    tol = 1e-9 * max(1.0, abs(lo))
    assert lo - tol <= r <= hi + tol, (r, lo, hi, terms)


@settings(max_examples=5, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_env_step_rewards_stay_inside_the_configured_bounds(seed):
    """Random actions, full torque half of the time, on very low rail without the runaway-slip stop."""
    env = ReAdhesionEnv(preset="traction", scenario="very_low", max_creepage=None)
    lo, hi = env.unwrapped.config.reward.bounds
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    worst_creep = 0.0
    for k in range(150):
        act = 1.0 if (k // 25) % 2 == 0 else rng.uniform(-1.0, 1.0)
        _, r, term, trunc, info = env.step(np.array([act], dtype=np.float32))
        assert lo - 1e-9 <= r <= hi + 1e-9, (k, r, lo, hi)
        worst_creep = min(worst_creep, info["reward_terms"]["creep"])
        if term or trunc:
            break
    env.close()
    assert -5.0 <= worst_creep <= 0.0
