"""Property-based fuzzing of actions given to ``step()`` (single env and native vector env).

A real, finite number of the right shape is applied (clipped to [-1, 1] and counted); NaN and infinities
raise ValueError naming the action; a refused action leaves the episode as it was. Episodes here last one
or two control steps (10 ms each), so the whole module simulates well under a second of train time.
"""

from __future__ import annotations

import numpy as np
import pytest
from fuzz_support import fuzz_settings, hostile_scalars, hostile_values, watchdog
from hypothesis import given
from hypothesis import strategies as st

from railgym.envs.readhesion import ReAdhesionEnv
from railgym.envs.vector import ReAdhesionVectorEnv

N_VEC = 3
finite = st.floats(-1e6, 1e6, allow_nan=False)
numeric_scalars = st.one_of(finite, finite.map(np.float64), st.floats(-10, 10, width=32).map(np.float32),
                            st.integers(-3, 3), st.integers(-3, 3).map(np.int64))
non_finite = st.sampled_from([float("nan"), float("inf"), -float("inf"), np.float32("nan")])


def as_action(value, form: str):
    if form == "scalar":
        return value
    if form == "list":
        return [value]
    if form == "array0":
        return np.asarray(value)
    return np.asarray([value], dtype=np.float32 if form == "float32" else None)


@pytest.fixture(scope="module")
def env():
    e = ReAdhesionEnv(scenario="dry")
    e.reset(seed=0)
    e.step(0.0)  # compiles the pipeline (once per source version) before any watched case
    yield e
    e.close()


def fresh_obs_after(env, action):
    env.reset(seed=0)
    return env.step(action)


@fuzz_settings(200)
@given(st.one_of(numeric_scalars, non_finite), st.sampled_from(["scalar", "list", "array0", "array1", "float32"]))
def test_real_actions_are_applied_and_non_finite_ones_refused(env, value, form):
    action = as_action(value, form)
    with watchdog():
        env.reset(seed=0)
        try:
            obs, reward, term, trunc, info = env.step(action)
        except (ValueError, TypeError) as exc:
            assert not np.isfinite(float(value)), f"finite action {action!r} refused: {exc}"
            assert "action" in str(exc)
            # the refused action changed nothing: the next valid step equals a fresh episode's first step
            after = env.step(0.25)
            again = fresh_obs_after(env, 0.25)
            np.testing.assert_array_equal(after[0], again[0])
            return
    v = float(value)
    assert np.isfinite(v)
    assert env.observation_space.contains(obs) and np.isfinite(reward)
    assert info["action_clipped"] == (abs(v) > 1.0)
    assert info["torque_cmd_nm"] == pytest.approx(np.clip(v, -1.0, 1.0) * env.core.t_max)


def _one_real_number(v) -> bool:
    """A one-element list holding a real number (int, float or numpy number, not a bool) is a valid action."""
    return (isinstance(v, list) and len(v) == 1 and isinstance(v[0], (int, float, np.integer, np.floating))
            and not isinstance(v[0], (bool, np.bool_)))


misshaped = st.one_of(
    st.lists(finite, min_size=2, max_size=4), st.just([]), st.just(np.zeros(0)), st.just(np.zeros((1, 2))),
    st.just(np.zeros(2)),
)
not_numbers = st.one_of(st.text(max_size=8), st.binary(max_size=4), st.none(), st.booleans(),
                        st.booleans().map(np.bool_), st.complex_numbers(max_magnitude=2, allow_nan=False),
                        st.just({"a": 1}), st.just(object()), st.just(np.array(["0.5"])))


@fuzz_settings(100)
@given(st.one_of(not_numbers, misshaped, hostile_scalars.filter(lambda v: not isinstance(v, (int, float, np.number))
                                                                 or isinstance(v, (bool, np.bool_))),
                 hostile_values.filter(lambda v: isinstance(v, (list, dict)) and not _one_real_number(v))))
def test_non_numbers_and_misshaped_actions_are_refused_naming_the_action(env, action):
    env.reset(seed=0)
    with watchdog(), pytest.raises((ValueError, TypeError), match="action"):
        env.step(action)


@pytest.fixture(scope="module")
def vec():
    v = ReAdhesionVectorEnv(num_envs=N_VEC, scenario="dry")
    v.reset(seed=0)
    v.step(np.zeros(N_VEC))
    yield v
    v.close()


@fuzz_settings(100)
@given(st.lists(st.one_of(finite, non_finite), min_size=N_VEC, max_size=N_VEC), st.sampled_from([(N_VEC,),
                                                                                                   (N_VEC, 1)]))
def test_vector_actions_of_shape_n_or_n1_are_applied(vec, values, shape):
    actions = np.asarray(values).reshape(shape)
    vec.reset(seed=0)
    with watchdog():
        try:
            obs, reward, term, trunc, info = vec.step(actions)
        except (ValueError, TypeError) as exc:
            assert not np.all(np.isfinite(values)) and "action" in str(exc)
            return
    assert np.all(np.isfinite(values)) and obs.shape == (N_VEC, 6) and np.all(np.isfinite(reward))
    np.testing.assert_array_equal(info["action_clipped"], np.abs(values) > 1.0)


@pytest.mark.parametrize("shape", [(1, N_VEC), (N_VEC, 1, 1), (1, 1, N_VEC)])
def test_vector_actions_of_another_shape_are_refused(vec, shape):
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        vec.step(np.zeros(shape))
