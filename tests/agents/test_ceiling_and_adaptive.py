"""The privileged ceiling and the adaptive ground-speed controller: the env options they need, batched
calls equal single ones (also for the privileged supervision bound), and where they operate on the
adhesion curve."""

from __future__ import annotations

import numpy as np
import pytest

from agents.adaptive_creep import AdaptiveCreep
from agents.oracle_ceiling import OracleCeiling
from agents.supervision_bound import PISupervisionBound
from railgym.envs.readhesion import ReAdhesionEnv
from railgym.evaluation import run_episode

BASE = {"preset": "traction", "estimator": "ekf", "control_period": 0.01, "max_creepage": None}
CASES = {"oracle_ceiling": (OracleCeiling, {"privileged": True}),
         "adaptive_creep": (AdaptiveCreep, {"ground_speed_sensor": True}),
         "pi_supervision_bound": (PISupervisionBound, {"privileged": True})}


def test_each_needs_its_env_option():
    env = ReAdhesionEnv(**BASE)
    with pytest.raises(ValueError, match="privileged=True"):
        OracleCeiling.from_env(env)
    with pytest.raises(ValueError, match="ground_speed_sensor=True"):
        AdaptiveCreep.from_env(env)
    with pytest.raises(ValueError, match="fraction"):
        OracleCeiling.from_env(ReAdhesionEnv(**BASE, privileged=True), fraction=0.0)


@pytest.mark.parametrize("name", list(CASES))
def test_batch_equals_single_calls(name):
    cls, kw = CASES[name]
    env = ReAdhesionEnv(**BASE, **kw, scenario="dry_to_very_low")
    ctrl = cls.from_env(env)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    frames = [obs]
    for _ in range(80):
        obs, *_ = env.step(np.array([rng.uniform(0.0, 0.5)], dtype=np.float32))
        frames.append(obs)
    frames = np.array(frames)
    other = frames[::-1].copy()  # a second env with another history
    st_b = st_1 = st_2 = None
    for k in range(frames.shape[0]):
        start = np.array([k == 0, k == 0])
        a_b, st_b = ctrl.predict(np.stack([frames[k], other[k]]), st_b, start)
        a_1, st_1 = ctrl.predict(frames[k][None], st_1, start[:1])
        a_2, st_2 = ctrl.predict(other[k][None], st_2, start[:1])
        np.testing.assert_array_equal(a_b[:, 0], [a_1[0, 0], a_2[0, 0]])


@pytest.mark.parametrize(("name", "lo", "hi"), [("oracle_ceiling", 0.8, 1.0), ("adaptive_creep", 0.2, 1.0)])
def test_operates_left_of_the_peak_and_near_it(name, lo, hi):
    cls, kw = CASES[name]
    env = ReAdhesionEnv(**BASE, **kw)
    ep = run_episode(cls.from_env(env), env, seed=0, scenario="low")
    tr = ep.trace
    # where the adhesion (not the demand or the drive's capability) limits the traction
    limited = (tr["time_s"] > 5.0) & (tr["peak_force_mean_n"] < 0.95 * tr["demand_force_n"])
    assert np.count_nonzero(limited) > 500
    ratio = np.median(tr["creepage"][limited] / tr["peak_creepage"][limited])
    assert lo <= ratio <= hi, ratio  # the ceiling's target is 0.9 x the true peak creepage
    assert ep.record["time_past_peak_frac"] < 0.02
    assert ep.record["utilisation"] > 0.9


def _steady_adaptive(steps: int = 600):
    """The adaptive controller after ``steps`` control periods on constant low rail: (controller, the last
    observation, its state)."""
    env = ReAdhesionEnv(**BASE, ground_speed_sensor=True)
    ctl = AdaptiveCreep.from_env(env)
    obs, _ = env.reset(seed=0, options={"scenario": "low"})
    state, start = None, np.array([True])
    for _ in range(steps):
        action, state = ctl.predict(obs[None, :], state=state, episode_start=start)
        start = np.array([False])
        obs, *_ = env.step(action[0])
    return ctl, obs, state


@pytest.mark.parametrize(("fall", "fires"), [(0.80, True), (0.92, False)])
def test_an_adhesion_drop_restarts_the_seeker_left_of_every_peak(fall, fires):
    from agents._common import ADHESION, GROUND_SPEED

    ctl, obs, state = _steady_adaptive()
    ln_xc = float(state["ln_xc"][0])
    v = float(state["v"][0])
    restart = max(0.008, 0.5 * 0.071 / np.sqrt(v))  # f_restart x the lowest rail's peak creepage at this speed
    assert ln_xc > np.log(restart) + 0.2  # on low rail the centre sits well above the restart level
    dropped = obs.copy()
    dropped[ADHESION] *= fall  # the estimated adhesion coefficient falls by 20 % (8 %) in one step
    action, new = ctl.predict(dropped[None, :], state=state, episode_start=np.array([False]))
    if fires:  # -ln 0.8 = 0.22 > drop_detect 0.15: restart left of the very-low peak and brake
        v_new = float(new["v"][0])
        assert v_new == pytest.approx(dropped[GROUND_SPEED] * ctl.s.v_scale, abs=0.5)
        assert new["ln_xc"][0] == pytest.approx(np.log(max(0.008, 0.5 * 0.071 / np.sqrt(v_new))))
        assert action[0, 0] < 0.0
    else:  # -ln 0.92 = 0.08: within the dither's and the noise's swing, no reaction
        assert abs(float(new["ln_xc"][0]) - ln_xc) < 0.05
        assert action[0, 0] > 0.0


def test_xi_peak_low_is_the_very_low_curve():
    """The speed law of the lowest rail's peak creepage against the Polach curve's own peak."""
    from railgym.physics.contact import peak

    for v in (2.0, 3.0, 5.0, 8.0, 12.0, 18.0, 25.0, 30.0):
        assert 0.071 / np.sqrt(v) == pytest.approx(peak("very_low", v)[0], rel=0.015), v


def test_tracker_noise_gain_matches_a_simulated_tracker():
    """The closed-form output noise of the alpha-beta tracker against the tracker run on white noise."""
    from agents._common import ground_speed_creepage

    env = ReAdhesionEnv(**BASE, ground_speed_sensor=True)
    ctl = AdaptiveCreep.from_env(env)
    rng = np.random.default_rng(1)
    n, steps = 64, 4000
    st = {"v": np.zeros(n), "vdot": np.zeros(n)}
    out = []
    for k in range(steps):
        _, v, vdot, _ = ground_speed_creepage(np.zeros(n), 10.0 + rng.normal(0.0, 1.0, n), st, np.full(n, k == 0),
                                           ctl.s.dt, ctl.alpha, ctl.beta, ctl.v_min, ctl.s.r, ctl.s.n_i)
        st["v"], st["vdot"] = v, vdot
        if k >= 500:
            out.append(v - 10.0)
    assert np.std(np.array(out)) == pytest.approx(ctl.noise_gain, rel=0.03)


def _synthetic_loop(ctl, *, v, sigma, elasticity, steps, seed=0):
    """The controller on a synthetic wheel: the true creepage follows its target exactly, the adhesion
    coefficient is a power law of it with the given elasticity (d ln mu / d ln xi constant), the ground
    speed is measured with white noise ``sigma``. Returns the states' elasticity estimates and how many
    steps the window restarted (a runaway or a drop)."""
    from agents._common import ADHESION, DEMAND, GROUND_SPEED, OMEGA

    env = ReAdhesionEnv(**BASE, ground_speed_sensor=True)
    obs, _ = env.reset(seed=0, options={"scenario": "dry"})
    rng = np.random.default_rng(seed)
    s = ctl.s
    state, xi = None, 0.015
    estimates, restarts = [], 0
    for k in range(steps):
        o = obs.copy()
        o[OMEGA] = (1.0 + xi) * v * s.n_i / s.r / s.w_scale
        o[GROUND_SPEED] = (v + rng.normal(0.0, sigma)) / s.v_scale
        o[ADHESION] = 0.05 * (xi / 0.015) ** elasticity
        o[DEMAND] = 1.0
        _, state = ctl.predict(o[None, :], state=state, episode_start=np.array([k == 0]))
        xi = float(state["target"][0])
        if k > 2 * ctl.n_win:
            estimates.append(float(state["elasticity"][0]))
            restarts += int(state["clean"][0] == 0)
    return np.array(estimates), restarts


@pytest.mark.parametrize("elasticity", [0.3, 1.0])
def test_elasticity_estimate_ignores_the_ground_speed_noise(elasticity):
    """The dither's elasticity estimate uses the wheel's speed, not the noisy ground speed: with a sensor
    noise of 0.1 m/s (a creepage noise of 0.02 at 5 m/s, larger than the dither's swing) it still reads the
    curve's elasticity. The centre is held still (K_E = 0); the drop detector is off, since the synthetic
    wheel follows the dither without the plant's and the estimator's lag, so its adhesion swings by the
    whole dither."""
    env = ReAdhesionEnv(**BASE, ground_speed_sensor=True)
    ctl = AdaptiveCreep.from_env(env, k_e=0.0, tau_f=0.0, drop_detect=0.0)
    est, restarts = _synthetic_loop(ctl, v=5.0, sigma=0.1, elasticity=elasticity, steps=600)
    assert restarts == 0  # the noise-scaled runaway margin: no false slips
    assert np.median(est) == pytest.approx(elasticity, rel=0.1, abs=0.03)


def test_runaway_margin_follows_the_measured_noise():
    """With the runaway margin fixed (runaway_sigma = 0) the same sensor noise fires false slips; the
    measured noise level is the sensor's."""
    env = ReAdhesionEnv(**BASE, ground_speed_sensor=True)
    fixed = AdaptiveCreep.from_env(env, k_e=0.0, tau_f=0.0, drop_detect=0.0, runaway_sigma=0.0)
    _, restarts = _synthetic_loop(fixed, v=5.0, sigma=0.1, elasticity=1.0, steps=600)
    assert restarts > 5
    ctl = AdaptiveCreep.from_env(env, k_e=0.0, tau_f=0.0)
    env2 = ReAdhesionEnv(**BASE, ground_speed_sensor=True)
    obs, _ = env2.reset(seed=0, options={"scenario": "dry"})
    from agents._common import GROUND_SPEED

    rng = np.random.default_rng(3)
    state = None
    for k in range(800):
        o = obs.copy()
        o[GROUND_SPEED] = (12.0 + rng.normal(0.0, 0.08)) / ctl.s.v_scale
        _, state = ctl.predict(o[None, :], state=state, episode_start=np.array([k == 0]))
    assert np.sqrt(state["noise_var"][0]) == pytest.approx(0.08, rel=0.15)


def test_speed_scaled_start_target():
    """The start target is 0.8 xi_low(V) (at least 0.015); with the low-rail cap, no more than the cap at
    the start's adhesion (below mu_low: 0.75 xi_low(V), left of every rail's peak)."""
    env = ReAdhesionEnv(**BASE, ground_speed_sensor=True)
    from agents._common import ADHESION, GROUND_SPEED

    for f_cap in (0.0, 0.75):
        ctl = AdaptiveCreep.from_env(env, f_cap=f_cap)
        for scen in ("dry", "very_low"):
            obs, _ = env.reset(seed=0, options={"scenario": scen})
            _, state = ctl.predict(obs[None, :], state=None, episode_start=np.array([True]))
            v = obs[GROUND_SPEED] * ctl.s.v_scale
            xi_low = 0.071 / np.sqrt(max(v, 1.0))
            expect = min(max(0.015, 0.8 * xi_low), 0.4)
            if f_cap:
                assert obs[ADHESION] < 0.024
                expect = min(expect, f_cap * xi_low)
            assert np.exp(state["ln_xc"][0]) == pytest.approx(expect, rel=1e-6)


def test_adaptive_rejects_restart_and_drop_settings_out_of_range():
    env = ReAdhesionEnv(**BASE, ground_speed_sensor=True)
    with pytest.raises(ValueError, match="xi_restart"):
        AdaptiveCreep.from_env(env, xi_restart=0.001)
    with pytest.raises(ValueError, match="drop_detect"):
        AdaptiveCreep.from_env(env, drop_detect=-0.1)
    with pytest.raises(ValueError, match="f_min"):
        AdaptiveCreep.from_env(env, f_min=0.6, f_restart=0.5)
    with pytest.raises(ValueError, match="xi_peak_low"):
        AdaptiveCreep.from_env(env, xi_peak_low=-0.01)
    with pytest.raises(ValueError, match="runaway_sigma"):
        AdaptiveCreep.from_env(env, runaway_sigma=-1.0)


def test_low_rail_cap_against_the_polach_peaks():
    """The low-rail cap, at each rail's peak adhesion coefficient, lies left of the very-low peak, about at
    the low peak and at or beyond the peaks of wet and dry rail (where the centre, at about half the peak
    creepage, never reaches it), from 5 to 30 m/s."""
    from railgym.physics.contact import ContactParams, peak

    env = ReAdhesionEnv(**BASE, ground_speed_sensor=True)
    ctl = AdaptiveCreep.from_env(env)
    f_n = ContactParams.paper().f_n
    for v in (5.0, 10.0, 20.0, 30.0):
        for rail, lo, hi in (("very_low", 0.7, 0.9), ("low", 0.85, 1.15), ("wet", 1.8, np.inf), ("dry", 1.0, np.inf)):
            xi_pk, f_pk = peak(rail, v)
            cap = float(ctl.creep_cap(v, f_pk / f_n))
            assert lo * xi_pk <= cap <= hi * xi_pk, (rail, v, cap / xi_pk)
    off = AdaptiveCreep.from_env(env, f_cap=0.0)
    assert np.all(np.isinf(off.creep_cap([5.0, 20.0], 0.03)))


def test_low_rail_cap_holds_the_centre():
    """On very-low rail at speed the target's centre never rises above the cap computed from the state
    (the tracked speed and the peak-hold of the EKF's adhesion coefficient); without the cap it does."""
    from railgym.scenarios import RailSchedule, Scenario

    scen = Scenario("very_low_fast", RailSchedule.constant("very_low"), duration=8.0, initial_speed=22.0,
                    vehicle_mode="dynamic")
    env = ReAdhesionEnv(**BASE, ground_speed_sensor=True)
    capped = AdaptiveCreep.from_env(env)
    highest = {}
    for f_cap in (0.75, 0.0):
        ctl = AdaptiveCreep.from_env(env, f_cap=f_cap)
        obs, _ = env.reset(seed=0, options={"scenario": scen})
        state, ratios = None, []
        for k in range(800):
            action, state = ctl.predict(obs[None, :], state=state, episode_start=np.array([k == 0]))
            cap = capped.creep_cap(state["v"][0], np.exp(state["mu_hold"][0]))
            ratios.append(float(np.exp(state["ln_xc"][0]) / cap))
            obs, *_ = env.step(action.reshape(-1))
        highest[f_cap] = max(ratios)
    assert highest[0.75] <= 1.0 + 1e-12
    assert highest[0.0] > 1.05, highest


def test_adaptive_rejects_cap_settings_out_of_range():
    env = ReAdhesionEnv(**BASE, ground_speed_sensor=True)
    with pytest.raises(ValueError, match="f_cap"):
        AdaptiveCreep.from_env(env, f_cap=-0.1)
    with pytest.raises(ValueError, match="cap_exponent"):
        AdaptiveCreep.from_env(env, cap_exponent=5.0)
    with pytest.raises(ValueError, match="mu_low"):
        AdaptiveCreep.from_env(env, mu_low=0.0)
    with pytest.raises(ValueError, match="xi_peak_low > 0"):
        AdaptiveCreep.from_env(env, xi_peak_low=0.0)
    AdaptiveCreep.from_env(env, xi_peak_low=0.0, f_cap=0.0)  # the speed scaling off needs the cap off
