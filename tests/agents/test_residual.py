"""Residual RL: the composition law, the training wrapper and the evaluation policy agree."""

import numpy as np
import pytest

from agents.no_control import NoControl
from agents.residual import ResidualPolicy, ResidualVecEnv, augment, combine
from railgym.envs.readhesion import ReAdhesionEnv
from railgym.envs.sb3_vec import RailVecEnv


def test_combine_is_multiplicative_and_clipped():
    base = np.array([[0.5], [0.04], [-0.2], [0.9]])
    res = np.array([[1.0], [-1.0], [0.5], [3.0]])  # the last is out of range: clipped to 1
    out = combine(base, res, 0.5)
    np.testing.assert_allclose(out[:, 0], [0.75, 0.02, -0.25, 1.0], rtol=1e-6)
    np.testing.assert_array_equal(combine(base, np.zeros_like(base), 0.5), base.astype(np.float32))
    with pytest.raises(ValueError, match="scale"):
        ResidualPolicy(NoControl(), None, 2.5)


def test_brake_scale_scales_the_negative_correction_only_and_can_reverse_the_torque():
    """``brake_scale``: a negative correction at its own scale (above 1 it brakes: 1.3 at -1 is -0.3 x the
    base action), a positive one at ``scale``; through the composition as through ``combine``; refused by
    name outside (0, 2]."""
    from agents.residual import ResidualSpec, _Composition

    base = np.array([[0.5], [0.5], [0.5], [-0.2]])
    res = np.array([[1.0], [-1.0], [-0.5], [-1.0]])
    np.testing.assert_allclose(combine(base, res, 0.25, 1.3)[:, 0], [0.625, -0.15, 0.175, 0.06], rtol=1e-6)
    np.testing.assert_array_equal(combine(base, res, 0.25, None), combine(base, res, 0.25))
    spec = ResidualSpec.from_dict({"base": "no_control", "scale": 0.25, "brake_scale": 1.3})
    assert spec.brake_scale == 1.3 and ResidualSpec.from_dict({"base": "no_control"}).brake_scale is None
    comp = _Composition(NoControl(), spec)
    np.testing.assert_array_equal(comp.act(base, res, {}), combine(base, res, 0.25, 1.3))
    for bad in (0.0, 2.5, True, "1"):
        with pytest.raises(ValueError, match="brake_scale must be in"):
            ResidualSpec.from_dict({"base": "no_control", "brake_scale": bad})


class _Constant:
    """A stand-in policy with a fixed residual; records what it saw."""

    def __init__(self, value):
        self.value = value
        self.seen = []

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        self.seen.append(np.array(obs))
        return np.full((obs.shape[0], 1), self.value, dtype=np.float32), state


def test_wrapper_and_policy_apply_the_same_actions():
    """Training (ResidualVecEnv) and evaluation (ResidualPolicy) compose identically: same seeds and the
    same residual give the same observations and rewards step for step."""
    venv = ResidualVecEnv(RailVecEnv(1, scenario="dry"), NoControl(), 0.5)
    venv.seed(4)
    obs = venv.reset()
    env = ReAdhesionEnv(scenario="dry")
    o, _ = env.reset(seed=4)
    pol = ResidualPolicy(NoControl(), _Constant(-0.3), 0.5)
    state, start = None, np.array([True])
    for _ in range(30):
        np.testing.assert_array_equal(obs[0, :-1], o)
        a, state = pol.predict(o[None], state=state, episode_start=start)
        start = np.array([False])
        assert obs[0, -1] == pytest.approx(o[4])  # the base action (no control: the demand) is observed
        obs, r, done, _ = venv.step(np.array([[-0.3]]))
        o, r1, *_ = env.step(a[0])
        assert r[0] == np.float32(r1)
        np.testing.assert_allclose(a[0, 0], 0.85 * o[4], rtol=1e-6)  # (1 + 0.5 * -0.3) x the demand
    assert augment(o[None], np.array([[0.1]])).shape == (1, 7)


def test_set_point_supervision_wrapper_equals_policy_and_moves_the_target():
    """With target_range > 0 the second action sets the sensorless PI's slope target s*_0 2^(R a): the
    wrapper and the policy give the same actions step for step, the base sees the new target from its next
    step on, the features are observed, and an episode start restores s*_0."""
    from agents.residual import ResidualSpec
    from agents.sensorless_pi import SensorlessPI

    spec = ResidualSpec(base="sensorless_pi", scale=0.5, target_range=1.0, features=True)
    base_env = RailVecEnv(1, scenario="dry")
    venv = ResidualVecEnv(base_env, SensorlessPI.from_env(base_env), spec)
    assert venv.action_space.shape == (2,)
    assert venv.observation_space.shape == (base_env.observation_space.shape[0] + 1 + 5,)
    venv.seed(2)
    obs = venv.reset()
    env = ReAdhesionEnv(scenario="dry")
    o, _ = env.reset(seed=2)
    policy_base = SensorlessPI.from_env(env)

    class _Two(_Constant):
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            self.seen.append(np.array(obs))
            return np.array([[0.1, -1.0]], dtype=np.float32), state

    pol = ResidualPolicy(policy_base, _Two(None), spec)
    state, start = None, np.array([True])
    for _ in range(60):
        a, state = pol.predict(o[None], state=state, episode_start=start)
        np.testing.assert_array_equal(pol.policy.seen[-1], obs)
        start = np.array([False])
        obs, r, _, _ = venv.step(np.array([[0.1, -1.0]], dtype=np.float32))
        o, r1, *_ = env.step(a[0])
        assert r[0] == np.float32(r1)
    assert state[0]["target"][0] == pytest.approx(0.5 * policy_base.slope_target)  # 2^-1
    assert obs[0, -4] == pytest.approx(0.5)  # the target feature, relative to s*_0
    _, st = policy_base.predict(o[None], state=state[0], episode_start=np.array([True]))
    assert st["target"][0] == pytest.approx(policy_base.slope_target)
    with pytest.raises(ValueError, match="target_range"):
        ResidualVecEnv(RailVecEnv(1, scenario="dry"), NoControl(), ResidualSpec(base="no_control", target_range=1.0))
    with pytest.raises(ValueError, match="unknown"):
        ResidualSpec.from_dict({"base": "sensorless_pi", "gain": 2})


def test_integrator_action_scales_the_pi_integrator_in_its_slope_loop_only():
    """With climb_range > 0 the last action multiplies the sensorless PI's integrated torque by
    exp(R dt a) where the slope loop runs (not while ramping or recovering); the wrapper and the policy
    give the same actions step for step."""
    from agents.residual import ResidualSpec, _Composition
    from agents.sensorless_pi import NORMAL, SensorlessPI

    spec = ResidualSpec(base="sensorless_pi", scale=0.25, target_range=0.5, features=True, climb_range=2.0)
    assert spec.action_dim == 3 and spec.climb_index == 2
    assert ResidualSpec(base="sensorless_pi", climb_range=2.0).climb_index == 1
    env = ReAdhesionEnv(scenario="dry")
    base = SensorlessPI.from_env(env)
    comp = _Composition(base, spec)
    o, _ = env.reset(seed=3)
    state, start = None, np.array([True])
    modes = set()
    for _ in range(400):
        base_action, state, _ = comp.observe(o[None], state, start)
        start = np.array([False])
        before, mode = state["u_i"].copy(), state["mode"].copy()
        a = comp.act(base_action, np.array([[0.0, 0.0, 1.0]]), state)
        factor = np.exp(2.0 * base.s.dt) if mode[0] == NORMAL else 1.0
        np.testing.assert_allclose(state["u_i"], before * factor, rtol=1e-12)
        modes.add(int(mode[0]))
        o, *_ = env.step(a[0])
    assert NORMAL in modes and len(modes) > 1  # both branches ran

    base_env = RailVecEnv(1, scenario="dry")
    venv = ResidualVecEnv(base_env, SensorlessPI.from_env(base_env), spec)
    assert venv.action_space.shape == (3,)
    venv.seed(2)
    obs = venv.reset()
    env = ReAdhesionEnv(scenario="dry")
    o, _ = env.reset(seed=2)
    act = np.array([[0.1, -0.5, 0.7]], dtype=np.float32)

    class _Three(_Constant):
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return act, state

    pol = ResidualPolicy(SensorlessPI.from_env(env), _Three(None), spec)
    state, start = None, np.array([True])
    for _ in range(200):
        a, state = pol.predict(o[None], state=state, episode_start=start)
        start = np.array([False])
        obs, r, _, _ = venv.step(act)
        o, r1, *_ = env.step(a[0])
        assert r[0] == np.float32(r1)
        np.testing.assert_array_equal(obs[0, :o.size], o)
    with pytest.raises(ValueError, match="climb_range"):
        ResidualSpec(base="sensorless_pi", climb_range=-1.0)
    with pytest.raises(ValueError, match="scale_integrator"):
        ResidualVecEnv(RailVecEnv(1, scenario="dry"), NoControl(), ResidualSpec(base="no_control", climb_range=1.0))


def test_climb_guard_blocks_a_positive_climb_unless_the_slope_reads_clear_of_the_peak():
    """With climb_guard g, a positive integrator action acts only where the PI's slope loop runs with a slope
    estimate above g x its nominal set-point; a negative one always acts; without the guard both act."""
    from agents.residual import ResidualSpec, _Composition
    from agents.sensorless_pi import NORMAL, SensorlessPI

    guard = 2.0
    spec = ResidualSpec(base="sensorless_pi", scale=0.25, climb_range=5.0, climb_guard=guard)
    assert ResidualSpec.from_dict({"base": "sensorless_pi", "scale": 0.25, "climb_range": 5.0,
                                   "climb_guard": guard}) == spec
    env = ReAdhesionEnv(scenario="dry_to_very_low")
    base = SensorlessPI.from_env(env)
    comp = _Composition(base, spec)
    up, down = np.exp(5.0 * base.s.dt), np.exp(-5.0 * base.s.dt)
    o, _ = env.reset(seed=1)
    state, start = None, np.array([True])
    seen = {"blocked": 0, "climbed": 0}
    for k in range(1500):
        base_action, state, _ = comp.observe(o[None], state, start)
        start = np.array([False])
        before, normal = state["u_i"].copy(), state["mode"][0] == NORMAL
        clear = normal and state["slope"][0] > guard * base.slope_target
        np.testing.assert_array_equal(base.clear_of_peak(state, guard), [clear])
        a_climb = 1.0 if k % 2 == 0 else -1.0
        a = comp.act(base_action, np.array([[0.0, a_climb]]), state)
        if a_climb > 0:
            expected = up if clear else 1.0
            seen["climbed" if clear else "blocked"] += normal
        else:
            expected = down if normal else 1.0
        np.testing.assert_allclose(state["u_i"], before * expected, rtol=1e-12)
        o, *_ = env.step(a[0])
    assert seen["blocked"] > 0 and seen["climbed"] > 0  # both branches of the guard ran in the slope loop
    for bad, match in (({"climb_range": 5.0, "climb_guard": -0.5}, r"climb_guard must be in \[0, 10\]"),
                       ({"climb_range": 5.0, "climb_guard": 11.0}, r"climb_guard must be in \[0, 10\]"),
                       ({"climb_guard": 1.0}, "needs climb_range > 0")):
        with pytest.raises(ValueError, match=match):
            ResidualSpec.from_dict({"base": "sensorless_pi", **bad})

    class LevelOnly:  # an integrator, no report of where it operates
        def scale_integrator(self, state, factor):
            pass

    with pytest.raises(ValueError, match="clear_of_peak"):
        ResidualSpec(base="level_only", climb_range=5.0, climb_guard=1.0).check_base(LevelOnly())


def test_guard_torque_holds_a_positive_torque_correction_where_the_climb_is_shielded():
    """On the dither probe with guard_torque, a positive torque correction acts only where the probe reads
    clear of the peak, a negative one always; the climb shield is the same as without it."""
    from agents.dither_probe import DitherProbe
    from agents.residual import ResidualSpec, _Composition

    kw = {"base": "dither_probe", "scale": 0.25, "climb_range": 20.0, "climb_guard": 1.0}
    spec = ResidualSpec.from_dict({**kw, "guard_torque": True})
    env = ReAdhesionEnv(scenario="dry", max_creepage=None)
    base = DitherProbe.from_env(env)
    comp, plain = _Composition(base, spec), _Composition(DitherProbe.from_env(env), ResidualSpec.from_dict(kw))
    o, _ = env.reset(seed=0)
    state = pstate = None
    seen = {"held": 0, "passed": 0}
    for k in range(600):
        start = np.array([k == 0])
        base_action, state, _ = comp.observe(o[None], state, start)
        pbase, pstate, _ = plain.observe(o[None], pstate, start)
        np.testing.assert_array_equal(base_action, pbase)
        clear = bool(base.clear_of_peak(state, 1.0)[0])
        a_res = 1.0 if k % 2 == 0 else -1.0
        a_climb = 1.0 if k < 300 else 0.0  # climb into the peak and past it, then hold
        a = comp.act(base_action, np.array([[a_res, a_climb]]), state)
        b = plain.act(pbase, np.array([[a_res, a_climb]]), pstate)
        np.testing.assert_array_equal(state["u_i"], pstate["u_i"])
        held = a_res > 0 and not clear
        np.testing.assert_allclose(a, combine(base_action, np.array([[0.0 if held else a_res]]), 0.25), rtol=0)
        if a_res > 0:
            seen["held" if held else "passed"] += 1
            assert (a[0, 0] == b[0, 0]) == clear or b[0, 0] == a[0, 0] == 1.0
        o, *_ = env.step(a[0])
    assert seen["held"] > 0 and seen["passed"] > 0
    for bad, match in (({**kw, "guard_torque": "yes"}, "guard_torque must be true or false"),
                       ({**kw, "climb_guard": 0.0, "guard_torque": True}, "needs climb_guard > 0")):
        with pytest.raises(ValueError, match=match):
            ResidualSpec.from_dict(bad)
