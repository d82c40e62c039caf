"""Property-based fuzzing of the options of ``railgym/ReAdhesion-v0`` (``ReAdhesionEnv(**options)``).

Each case starts from a random valid option set and breaks (or changes) one option. The expected outcome
comes from the documented allowed values (the env's docstring), not from the validation code: a valid set
must construct an env, a documented-invalid value must raise ValueError/TypeError naming the option, and
a value the documentation leaves open may do either, but an error must still name the option.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from fuzz_support import fuzz_settings, hostile_scalars, hostile_values, is_real_number, valid_docs, watchdog
from hypothesis import given
from hypothesis import strategies as st

from railgym.envs.readhesion import ReAdhesionEnv
from railgym.presets import get_preset

SAMPLE_PERIOD = {name: get_preset(name).drive.sample_period for name in ("traction", "paper")}
CHOICES = {"preset": ("traction", "paper"), "estimator": ("ekf", "ukf", "oracle"),
           "discretisation": ("rk4", "euler"), "flux_source": ("estimator", "true")}
RANGES = {"ground_speed_noise": (0.0, 5.0, False), "ukf_alpha": (0.0, 1.0, True), "ukf_beta": (0.0, 10.0, False),
          "ukf_kappa": (-5.0, 10.0, False), "max_creepage": (0.0, 100.0, True)}
REWARD_FIELDS = ("traction", "creep", "past_peak", "torque_rate", "termination")
NAMED = ("paper", "dry", "wet", "low", "very_low", "dry_to_very_low", "leaves", "oil", "random")


def real(lo, hi):
    return st.one_of(st.floats(lo, hi), st.floats(lo, hi).map(np.float64), st.integers(math.ceil(lo), math.floor(hi)))


valid_option = {
    "preset": st.sampled_from(CHOICES["preset"]),
    "scenario": st.one_of(st.sampled_from(NAMED), st.integers(0, 10**6).map(lambda n: f"random:{n}"), valid_docs()),
    "estimator": st.sampled_from(CHOICES["estimator"]),
    "discretisation": st.sampled_from(CHOICES["discretisation"]),
    "flux_source": st.sampled_from(CHOICES["flux_source"]),
    "ground_speed_sensor": st.one_of(st.booleans(), st.booleans().map(np.bool_)),
    "ground_speed_noise": real(0.0, 5.0),
    "privileged": st.one_of(st.booleans(), st.booleans().map(np.bool_)),
    "history": st.one_of(st.integers(1, 64), st.integers(1, 64).map(np.int64), st.integers(1, 64).map(np.int16)),
    "reward": st.dictionaries(st.sampled_from(REWARD_FIELDS), real(0.0, 100.0), max_size=5),
    "max_creepage": st.one_of(st.none(), real(0.01, 100.0)),
    "ukf_alpha": real(0.01, 1.0),
    "ukf_beta": real(0.0, 10.0),
    "ukf_kappa": real(-5.0, 10.0),
}


def expected_valid(name: str, value, options: dict):
    """True / False from the documentation, None where it leaves the outcome open."""
    if name in CHOICES:
        if isinstance(value, str) and value in CHOICES[name]:
            return True
        # other discretisations the estimators offer may be accepted; anything that is not a string is not
        return None if name == "discretisation" and isinstance(value, str) else False
    if name in ("ground_speed_sensor", "privileged"):
        return isinstance(value, (bool, np.bool_))
    if name == "history":
        return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)) and 1 <= value <= 64
    if name == "max_creepage" and value is None:
        return True
    if name in RANGES:
        lo, hi, lo_open = RANGES[name]
        if not is_real_number(value):
            return False
        return (lo < value if lo_open else lo <= value) and value <= hi
    if name == "control_period":
        if not is_real_number(value) or not 1e-4 <= value <= 1.0:
            return False
        ratio = float(value) / SAMPLE_PERIOD[options.get("preset", "traction")]
        if isinstance(value, np.floating) and np.finfo(type(value)).eps > 1e-12:
            # np.float32(0.01) is 0.01 to 7 digits only: accepting it as 20 samples or refusing it are both fine
            return None if abs(ratio - round(ratio)) < 1e-5 * ratio else False
        if abs(ratio - round(ratio)) < 1e-12 * ratio and round(ratio) >= 1:
            return True
        return None if abs(ratio - round(ratio)) < 1e-6 * ratio else False
    if name == "reward":
        if not isinstance(value, dict):
            return None if value.__class__.__name__ == "RewardWeights" else False
        return all(k in REWARD_FIELDS and is_real_number(v) and v >= 0 for k, v in value.items())
    if name == "scenario":
        if isinstance(value, str):
            if value in NAMED:
                return True
            return None  # random:N, file paths: their own tests
        return None if isinstance(value, dict) else False
    raise AssertionError(name)


def control_periods(preset_period: float):
    return st.one_of(st.integers(1, 2000).map(lambda k: k * preset_period),
                     st.integers(1, 2000).map(lambda k: np.float32(k * preset_period)),
                     st.integers(1, 200).map(lambda k: np.float64(k * 0.005)), st.floats(), hostile_scalars)


def check_env(env: ReAdhesionEnv, options: dict) -> None:
    cfg = env.config
    assert type(cfg.history) is int and type(cfg.ground_speed_sensor) is bool and type(cfg.privileged) is bool
    per_frame = 6 + int(cfg.ground_speed_sensor) + 3 * int(cfg.privileged)
    assert env.observation_space.shape == (per_frame * cfg.history,) and len(env.obs_names) == per_frame * cfg.history
    assert env.core.n_samples * env.core.ts == pytest.approx(cfg.control_period, rel=1e-9)
    for name, value in options.items():
        if name in ("history",):
            assert cfg.history == value
        elif name in ("ground_speed_sensor", "privileged"):
            assert getattr(cfg, name) is bool(value)
        elif name in CHOICES:
            assert getattr(cfg, name) == value


@st.composite
def option_sets(draw):
    names = draw(st.lists(st.sampled_from(sorted(valid_option)), unique=True, max_size=6))
    options = {n: draw(valid_option[n]) for n in names}
    if draw(st.booleans()):
        period = SAMPLE_PERIOD[options.get("preset", "traction")]
        options["control_period"] = draw(st.integers(1, 200)) * period
    return options


@fuzz_settings(250)
@given(option_sets(), st.data())
def test_one_changed_option_is_accepted_or_named(options, data):
    name = data.draw(st.sampled_from(sorted(valid_option) + ["control_period"]), label="option")
    period = SAMPLE_PERIOD[options.get("preset", "traction")] if name != "preset" else 1e-3
    if name == "control_period":
        value = data.draw(control_periods(period), label="value")
    else:
        value = data.draw(st.one_of(valid_option[name], hostile_scalars, hostile_values), label="value")
    if name == "preset" and "control_period" in options:
        del options["control_period"]  # valid for one preset, maybe not for the other
    options = {**options, name: value}
    want = expected_valid(name, value, options)
    with watchdog():
        try:
            env = ReAdhesionEnv(**options)
        except (ValueError, TypeError) as exc:
            msg = str(exc)
            assert want is not True, f"{name}={value!r} is valid but was refused: {msg}"
            assert name in msg and len(msg) < 3000, msg
            return
    assert want is not False, f"{name}={value!r} is invalid but was accepted"
    check_env(env, {name: value})


@fuzz_settings(100)
@given(st.dictionaries(st.one_of(st.sampled_from(sorted(valid_option) + ["control_period", "render_mode"]),
                                 st.text(max_size=12)),
                       st.one_of(hostile_scalars, hostile_values), max_size=5))
def test_arbitrary_option_sets_raise_only_errors_naming_an_option(options):
    with watchdog():
        try:
            env = ReAdhesionEnv(**options)
        except (ValueError, TypeError) as exc:
            msg = str(exc)
            assert any(str(k) in msg for k in options) or "unknown option" in msg, msg
            assert len(msg) < 3000
            return
    check_env(env, options)


def test_unknown_and_misspelt_options_are_named():
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['histroy'\]"):
        ReAdhesionEnv(histroy=2)
    with pytest.raises(ValueError, match=r"reward: unknown field\(s\) \['tracton'\]"):
        ReAdhesionEnv(reward={"tracton": 1.0})
    with pytest.raises(ValueError, match=r"reward: RewardWeights.creep must be a finite number, got '1'"):
        ReAdhesionEnv(reward={"creep": "1"})


@pytest.mark.parametrize("name", sorted(valid_option) + ["control_period"])
def test_huge_values_give_short_messages_naming_the_option(name):
    for huge in ("x" * 100_000, list(range(100_000)), {str(i): i for i in range(10_000)}, 10**3000):
        with pytest.raises((ValueError, TypeError)) as err:
            ReAdhesionEnv(**{name: huge})
        assert name in str(err.value) and len(str(err.value)) < 1000, (name, len(str(err.value)))
