"""The dither probe (a from-scratch policy's base): it holds its level, dithers it, measures the slope
the contact really has, and moves only when told to."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import railgym
from agents.dither_probe import FEATURES, DitherProbe
from agents.residual import ResidualWrapper


def make_env(scenario="dry"):
    return gym.make(railgym.ENV_ID, preset="traction", scenario=scenario, control_period=0.01, max_creepage=None)


def run(probe, env, steps, level=None, seed=0):
    """Closed loop with the probe alone (``level``: set the level once, after the first step); returns the
    actions, the states' levels, the features and the infos."""
    obs, _ = env.reset(seed=seed)
    state, out = None, {"a": [], "u": [], "f": [], "info": []}
    for k in range(steps):
        a, state = probe.predict(obs[None], state=state, episode_start=np.array([k == 0]))
        if k == 0 and level is not None:
            probe.scale_integrator(state, level / state["u_i"])
        out["a"].append(a[0, 0])
        out["u"].append(state["u_i"][0])
        out["f"].append(probe.features(state)[0])
        obs, _, terminated, truncated, info = env.step(a[0])
        out["info"].append(info)
        assert not (terminated or truncated)
    return {k: (np.array(v) if k != "info" else v) for k, v in out.items()}


def drive_pair(probe, other, env, n_shared, steps=400):
    """Both probes on one closed loop (``probe``'s actions): a tenth of the torque limit from the first step
    (left of the peak on dry rail), 1.3 x the peak torque from step 200 (the wheel slides); at every step
    the first ``n_shared`` features and the actions of the two agree. Returns the features, the infos, and
    ``probe``'s state and the observation after the last step."""
    obs, _ = env.reset(seed=0)
    state, ostate, feats, infos = None, None, [], []
    for k in range(steps):
        start = np.array([k == 0])
        a, state = probe.predict(obs[None], state=state, episode_start=start)
        b, ostate = other.predict(obs[None], state=ostate, episode_start=start)
        if k == 0:
            for p, st in ((probe, state), (other, ostate)):
                p.scale_integrator(st, 0.1 / st["u_i"])
        if k == 200:
            peak = infos[-1]["peak_force_n"] / probe.s.force_per_torque / probe.s.t_max
            for p, st in ((probe, state), (other, ostate)):
                p.scale_integrator(st, min(1.3 * peak, 0.95) / st["u_i"])
        feats.append(probe.features(state)[0])
        np.testing.assert_array_equal(feats[-1][:n_shared], other.features(ostate)[0])
        np.testing.assert_array_equal(a, b)
        obs, _, _, _, info = env.step(a[0])
        infos.append(info)
    return np.array(feats), infos, state, obs


def test_level_is_held_and_the_dither_averages_out():
    env = make_env()
    probe = DitherProbe.from_env(env)
    r = run(probe, env, 300)
    np.testing.assert_array_equal(r["u"], np.full(300, 0.025))  # nothing moves the level by itself
    n = probe._m.n_win
    # after the first period the action is the level plus a whole-period sine: its period mean is the level
    means = r["a"][n:n + 4 * n].reshape(4, n).mean(axis=1)
    np.testing.assert_allclose(means, 0.025, rtol=1e-5)
    assert np.ptp(r["a"][n:]) > 0.01  # and it is dithered
    assert r["f"].shape == (300, len(FEATURES))


def test_scale_integrator_moves_the_level_within_its_limits():
    env = make_env()
    probe = DitherProbe.from_env(env)
    obs, _ = env.reset(seed=0)
    _, st = probe.predict(obs[None], episode_start=np.array([True]))
    probe.scale_integrator(st, np.array([2.0]))
    assert st["u_i"][0] == pytest.approx(0.05)
    _, st = probe.predict(obs[None], state=st, episode_start=np.array([False]))
    assert st["u_i"][0] == pytest.approx(0.05)
    probe.scale_integrator(st, np.array([1e6]))  # far above the demand: the level stops below the cap
    a, st = probe.predict(obs[None], state=st, episode_start=np.array([False]))
    assert st["u_i"][0] == pytest.approx(st["cap"][0] - st["d"][0]) and a[0, 0] <= st["cap"][0] + 1e-7
    probe.scale_integrator(st, np.array([1e-9]))  # and never below u_min
    _, st = probe.predict(obs[None], state=st, episode_start=np.array([False]))
    assert st["u_i"][0] == pytest.approx(probe.u_min)
    _, st = probe.predict(obs[None], state=st, episode_start=np.array([True]))  # an episode start restarts
    assert st["u_i"][0] == pytest.approx(0.025)


def test_the_slope_estimate_and_the_runaway_signals_follow_the_truth():
    """Left of the peak (a tenth of the peak torque on dry rail) the slope estimate is far above the PI's
    set-point 0.6 and nothing signals a slip; above the peak the wheel runs away and the probe shows it (the
    slip flag or the drift) within a second of the torque step, before the creepage has passed 0.3."""
    env = make_env("dry")
    probe = DitherProbe.from_env(env)
    r = run(probe, env, 200, level=0.1)
    info = r["info"][-1]
    peak_nm = info["peak_force_n"] / probe.s.force_per_torque
    assert info["creepage"] < info["peak_creepage"]
    assert r["f"][-1][FEATURES.index("window_clean")] == 1.0
    assert np.median(r["f"][100:, FEATURES.index("slope_over_target")]) > 3.0
    assert not r["f"][60:, FEATURES.index("slipping")].any()
    over = 1.3 * peak_nm / probe.s.t_max
    r2 = run(probe, env, 150, level=min(over, 0.95))
    creep = np.array([i["creepage"] for i in r2["info"]])
    past = creep > np.array([i["peak_creepage"] for i in r2["info"]])
    assert past.any()
    k_past = int(np.argmax(past))
    signal = (r2["f"][:, FEATURES.index("slipping")] > 0) | (r2["f"][:, FEATURES.index("drift_rel")] > 0.1)
    k_sig = int(np.argmax(signal[k_past:])) + k_past
    assert signal[k_past:].any() and k_sig - k_past < 100 and creep[k_sig] < 0.3


def test_clear_of_peak_reads_the_side_of_the_peak_the_wheel_is_on():
    """Before a whole dither period the probe has no estimate and reports clear (the start level is below
    the very-low-rail peak); left of the peak on dry rail it reports clear at guard 1; after a torque step
    to 1.3 x the peak, with the wheel past it, it reports not clear within a second, whatever the guard; and
    it equals its definition (a clean window with the slope above guard x 0.6 and no slip flag) step by
    step."""
    env = make_env("dry")
    probe = DitherProbe.from_env(env)
    obs, info = env.reset(seed=0)
    state, clear, past, no_estimate = None, [], [], []
    n = probe._m.n_win
    for k in range(500):
        a, state = probe.predict(obs[None], state=state, episode_start=np.array([k == 0]))
        if k == 0:
            probe.scale_integrator(state, 0.1 / state["u_i"])
        if k == 250:
            peak = info["peak_force_n"] / probe.s.force_per_torque / probe.s.t_max
            probe.scale_integrator(state, min(1.3 * peak, 0.95) / state["u_i"])
        c = bool(probe.clear_of_peak(state, 1.0)[0])
        early = state["clean"][0] < n
        assert c == (early or (state["slope"][0] > 0.6 and not state["slipping"][0]))
        assert probe.clear_of_peak(state, 0.5)[0] >= c  # a lower guard blocks less
        clear.append(c)
        no_estimate.append(early)
        obs, _, _, _, info = env.step(a[0])
        past.append(info["creepage"] > info["peak_creepage"])
    clear, past, no_estimate = np.array(clear), np.array(past), np.array(no_estimate)
    assert clear[:n - 1].all() and no_estimate[:n - 1].all()
    assert not past[:250].any() and clear[150:250].all()
    k_past = 250 + int(np.argmax(past[250:]))
    assert past[250:].any() and not clear[k_past:k_past + 100].all()


def test_the_probe_is_a_base_not_a_benchmark_controller():
    from agents.registry import controller_names, factory, make_controller

    assert "dither_probe" not in controller_names()
    with pytest.raises(ValueError, match="controller must be one of"):
        factory("dither_probe")
    assert isinstance(make_controller("dither_probe", make_env()), DitherProbe)


def test_bad_settings_are_refused_by_name():
    env = make_env()
    with pytest.raises(ValueError, match="u_start"):
        DitherProbe.from_env(env, u_start=0.0)
    with pytest.raises(ValueError, match="u_min"):
        DitherProbe.from_env(env, u_start=0.02, u_min=0.03)


def test_the_scratch_composition_is_a_gymnasium_env_whose_zero_action_holds_the_torque():
    env = gym.make(railgym.ENV_ID, preset="traction", scenario="dry")
    wrapped = ResidualWrapper(env, {"base": "dither_probe", "scale": 0.25, "climb_range": 20.0, "features": True})
    check_env(wrapped, skip_render_check=True)
    obs, _ = wrapped.reset(seed=1)
    assert obs.shape == (env.observation_space.shape[0] + 1 + len(FEATURES),)
    for _ in range(100):
        obs, *_ = wrapped.step(np.zeros(2, dtype=np.float32))
    assert wrapped._state["u_i"][0] == pytest.approx(0.025)
    for _ in range(10):  # the climb action at +1: x exp(20 x 0.01) per step
        obs, *_ = wrapped.step(np.array([0.0, 1.0], dtype=np.float32))
    assert wrapped._state["u_i"][0] == pytest.approx(0.025 * np.exp(2.0), rel=1e-9)


def test_a_jittering_torque_correction_is_not_read_as_a_slip():
    """The slip allowance comes from the torque the env applied: a policy's random +-25 % corrections on
    the stable side raise (almost) no slip flag, and the window shows how far the level moved."""
    env = gym.make(railgym.ENV_ID, preset="traction", scenario="dry", max_creepage=None)
    wrapped = ResidualWrapper(env, {"base": "dither_probe", "scale": 0.25, "climb_range": 20.0, "features": True})
    obs, _ = wrapped.reset(seed=2)
    for _ in range(10):  # x e^2 in 10 steps
        obs, *_ = wrapped.step(np.array([0.0, 1.0], dtype=np.float32))
    i_change = -len(FEATURES) + FEATURES.index("level_change")
    assert obs[i_change] == pytest.approx(2.0, rel=1e-6)
    rng = np.random.default_rng(0)
    flags, past = 0, 0
    for _ in range(300):
        obs, _, _, _, info = wrapped.step(np.array([rng.uniform(-1, 1), 0.0], dtype=np.float32))
        flags += bool(obs[-len(FEATURES) + FEATURES.index("slipping")])
        past += info["creepage"] > info["peak_creepage"]
    assert past == 0 and flags <= 6, (flags, past)


def test_exploring_starts_spread_the_training_start_level_from_a_seeded_stream():
    """``start_spread`` (training only): each episode of the training VecEnv starts at the level
    u_start x exp(U(0, spread)), drawn from the wrapper's own seeded generator; the same seed gives the same
    levels, and the evaluation policy starts at u_start."""
    from agents.residual import ResidualPolicy, ResidualSpec
    from agents.training import make_vec_env

    kw = {"preset": "traction", "scenario": "dry", "control_period": 0.01, "max_creepage": None}
    spec = {"base": "dither_probe", "scale": 0.25, "climb_range": 20.0, "features": True, "start_spread": 3.0}
    levels = []
    for _ in range(2):
        venv = make_vec_env(kw, 4, 11, spec)
        venv.reset()
        levels.append(np.array(venv._state["u_i"], copy=True))
    np.testing.assert_array_equal(levels[0], levels[1])
    expected = 0.025 * np.exp(np.random.default_rng([11, 0x5EED]).uniform(0.0, 3.0, 4))
    np.testing.assert_allclose(levels[0], expected, rtol=1e-12)
    assert len(np.unique(levels[0])) == 4
    # the draws are the wrapper's: another seed, other levels; zero actions hold them
    other = make_vec_env(kw, 4, 12, spec)
    other.reset()
    assert not np.allclose(other._state["u_i"], levels[0])
    venv.step(np.zeros((4, 2), dtype=np.float32))
    np.testing.assert_allclose(venv._state["u_i"], levels[1], rtol=1e-12)

    class Zero:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return np.zeros((len(obs), 2), dtype=np.float32), state

    env = make_env()
    pol = ResidualPolicy(DitherProbe.from_env(env), Zero(), ResidualSpec.from_dict(spec))
    obs, _ = env.reset(seed=0)
    _, (st, _) = pol.predict(obs[None], episode_start=np.array([True]))
    assert st["u_i"][0] == pytest.approx(0.025)


def test_a_bad_start_spread_is_refused_by_name():
    from agents.residual import ResidualSpec

    with pytest.raises(ValueError, match="start_spread"):
        ResidualSpec.from_dict({"base": "dither_probe", "start_spread": 6.0})
    with pytest.raises(ValueError, match="start_spread needs a base with an integrator"):
        ResidualWrapper(make_env(), {"base": "no_control", "start_spread": 1.0})


def test_memory_features_remember_the_slip_and_the_cut_since():
    """``dither_probe_memory``: the first seven features and the actions are the plain probe's; the slip
    memory is 1 when the slip flag rises (after a torque above the peak) and decays as exp(-t / 1 s); the
    level against the level at the slip shows the cut."""
    from agents.dither_probe import MEMORY_FEATURES, DitherProbeMemory
    from agents.registry import make_controller

    env = make_env("dry")
    probe = make_controller("dither_probe_memory", env)
    assert isinstance(probe, DitherProbeMemory) and probe.memory_s == 1.0
    f, infos, state, obs = drive_pair(probe, DitherProbe.from_env(env), env, 7)
    col = {name: f[:, i] for i, name in enumerate(MEMORY_FEATURES)}
    assert f.shape == (400, len(MEMORY_FEATURES))
    assert not col["slipping"][:200].any() and np.all(col["slip_memory"][:200] == 0.0)
    assert np.all(col["level_vs_slip"][:200] == 0.0)
    rises = np.flatnonzero(np.diff(col["slipping"]) > 0) + 1
    assert rises.size and rises[0] > 200
    k0 = rises[0]
    assert col["slip_memory"][k0] == pytest.approx(1.0)
    last = rises[rises > k0]
    k1 = last[0] if last.size else 400
    steps = np.arange(k0, k1)
    np.testing.assert_allclose(col["slip_memory"][steps], np.exp(-(steps - k0) * probe.s.dt / 1.0), rtol=1e-5)
    assert infos[k0]["creepage"] > infos[k0]["peak_creepage"]  # the flag rose in the slide
    assert col["level_vs_slip"][k0] == pytest.approx(0.0, abs=1e-9)  # the level at the slip itself
    probe.scale_integrator(state, 0.5)  # halve the level: the feature shows the cut at the next step
    probe.predict(obs[None], state=state, episode_start=np.array([False]))
    _, state = probe.predict(obs[None], state=state, episode_start=np.array([False]))
    ratio = np.log(state["u_i"][0] / state["u_slip"][0])
    assert probe.features(state)[0][MEMORY_FEATURES.index("level_vs_slip")] == pytest.approx(max(ratio, -5.0), rel=1e-5)
    assert ratio < np.log(0.55)
    with pytest.raises(ValueError, match="memory_s"):
        DitherProbe.from_env(env, memory_s=-1.0)


def test_the_excess_feature_shows_the_softening_before_the_slip_flag():
    """``dither_probe_excess``: the first nine features and the actions are the memory probe's; holding a
    tenth of the torque limit on dry rail the excess torque stays below the PI's ramp stop (8 % of the
    torque); above the peak it crosses that threshold no later than the slip flag rises, inside the slide
    (creepage past the peak, below 0.3)."""
    from agents.dither_probe import EXCESS_FEATURES, DitherProbeExcess, DitherProbeMemory
    from agents.registry import make_controller

    env = make_env("dry")
    probe = make_controller("dither_probe_excess", env)
    assert isinstance(probe, DitherProbeExcess)
    f, infos, _, _ = drive_pair(probe, DitherProbeMemory.from_env(env), env, 9)
    assert f.shape == (400, len(EXCESS_FEATURES))
    excess, slipping = f[:, EXCESS_FEATURES.index("excess_rel")], f[:, EXCESS_FEATURES.index("slipping")]
    stop = probe._m.ramp.stop
    assert np.all(excess[60:200] < stop) and np.all(np.abs(excess) <= 2.0)
    k_soft = 201 + int(np.argmax(excess[201:] > stop))
    assert excess[k_soft] > stop
    rises = np.flatnonzero(slipping[201:] > 0)
    assert rises.size and k_soft <= 201 + rises[0]
    assert infos[k_soft]["creepage"] > infos[k_soft]["peak_creepage"] and infos[k_soft]["creepage"] < 0.3
    with pytest.raises(ValueError, match="excess needs the memory features"):
        DitherProbe.from_env(env, excess=True)
    with pytest.raises(ValueError, match="excess must be True or False"):
        DitherProbe.from_env(env, memory_s=1.0, excess=1)


def test_the_recovery_features_read_the_force_back_up_and_over_the_peak():
    """``dither_probe_recovery``: the first nine features and the actions are the memory probe's. A wheel
    driven at 0.3 of the torque limit slides when the rail turns very low (5 s); braking then brings it
    back. Against a plain-loop reference on the observation's force estimate (its least since the slip
    flag's last rise and its largest since that least), the features are exact at every step; the force's
    rise from its least is past half its best when the true creepage comes back under the peak's, and the
    fall after the best is what the force has lost since."""
    from agents._common import ADHESION
    from agents.dither_probe import RECOVERY_FEATURES, DitherProbeMemory, DitherProbeRecovery
    from agents.registry import make_controller

    env = make_env("dry_to_very_low")
    probe = make_controller("dither_probe_recovery", env)
    memory = DitherProbeMemory.from_env(env)
    assert isinstance(probe, DitherProbeRecovery) and probe.memory_s == 1.0
    obs, _ = env.reset(seed=0)
    st = st_m = None
    rows, ref, creep, k_brake = [], [], [], None
    f_min = f_best = 0.0
    for k in range(900):
        a, st = probe.predict(obs[None], state=st, episode_start=np.array([k == 0]))
        a_m, st_m = memory.predict(obs[None], state=st_m, episode_start=np.array([k == 0]))
        assert a[0, 0] == a_m[0, 0]
        f, f_m = probe.features(st)[0], memory.features(st_m)[0]
        np.testing.assert_array_equal(f[:9], f_m)
        rows.append(f)
        force = max(float(obs[-1, ADHESION] if obs.ndim == 2 else obs[ADHESION]) * probe.s.f_n, 0.0)
        if k > 0 and f[RECOVERY_FEATURES.index("slipping")] and not rows[-2][RECOVERY_FEATURES.index("slipping")]:
            f_min = f_best = force  # the flag rose: the reference's memory starts again
        elif force < f_min:
            f_min = f_best = force
        else:
            f_best = max(f_best, force)
        seen = st["u_slip"][0] > 0.0 and f_best > 0.0
        ref.append((1.0 - f_min / f_best, 1.0 - force / f_best) if seen else (0.0, 0.0))
        if k_brake is None and k > 505 and st["slipping"][0]:
            k_brake = k + 30  # brake 0.3 s after the slip
        u = 0.3 if k_brake is None or k < k_brake else -0.02
        obs, _, terminated, truncated, info = env.step(np.array([u], np.float32))
        creep.append((info["creepage"], info["peak_creepage"]))
        assert not (terminated or truncated)
    f, ref, creep = np.array(rows), np.clip(np.array(ref), 0.0, 1.0), np.array(creep)
    assert f.shape == (900, len(RECOVERY_FEATURES))
    rise, fall = f[:, RECOVERY_FEATURES.index("force_rise")], f[:, RECOVERY_FEATURES.index("force_fall")]
    np.testing.assert_allclose(np.c_[rise, fall], ref, atol=1e-5)
    assert np.all(rise[:500] == 0.0) and np.all(fall[:500] == 0.0)  # no slip on dry rail at 0.3
    assert k_brake is not None
    back = k_brake + int(np.argmax(creep[k_brake:, 0] < creep[k_brake:, 1]))
    assert creep[back - 1, 0] >= creep[back - 1, 1] and back < 900  # the wheel came back over the peak
    assert rise[back] > 0.5 and np.all((0.0 <= fall) & (fall <= 1.0))
    with pytest.raises(ValueError, match="recovery needs the memory features"):
        DitherProbe.from_env(env, recovery=True)
    with pytest.raises(ValueError, match="recovery must be True or False"):
        DitherProbe.from_env(env, memory_s=1.0, recovery="yes")
