"""Scripted rules on the dither probe: their actions follow the features, holding is the bare probe."""

import numpy as np
import pytest

from agents.dither_probe import FEATURES
from agents.probe_rules import ProbeRule, main, score
from agents.registry import make_controller
from agents.residual import ResidualPolicy, ResidualSpec
from railgym.envs.readhesion import ReAdhesionEnv


def _obs(slope, slipping):
    feats = np.zeros((len(slope), len(FEATURES)))
    feats[:, FEATURES.index("slope_over_target")] = slope
    feats[:, FEATURES.index("slipping")] = slipping
    return np.concatenate([np.full((len(slope), 5), 9.0), feats], axis=1)  # env columns: ignored


def test_the_rule_climbs_left_of_its_threshold_backs_off_right_of_it_and_cuts_on_a_slip():
    obs = _obs(np.array([3.0, 1.5, 3.0, -1.0]), np.array([0.0, 0.0, 1.0, 1.0]))
    a, _ = ProbeRule(0.05, 2.0).predict(obs)
    np.testing.assert_allclose(a, [[0, 0.05], [0, -0.05], [0, 0.05], [0, -0.05]], rtol=1e-6)
    a, _ = ProbeRule(0.05, 2.0, slip_cut=True).predict(obs)
    np.testing.assert_allclose(a, [[0, 0.05], [0, -0.05], [-1, -1], [-1, -1]], rtol=1e-6)
    with pytest.raises(ValueError, match="climb"):
        ProbeRule(1.5)
    with pytest.raises(ValueError, match="threshold"):
        ProbeRule(0.1, 30.0)
    always = ProbeRule(0.3, None)  # climbs whatever the slope reads
    a, _ = always.predict(obs)
    np.testing.assert_allclose(a, [[0, 0.3]] * 4, rtol=1e-6)
    assert always.label == "climb 0.3 always"


def test_holding_is_the_bare_probe_and_the_score_is_the_episode_means():
    kw = {"preset": "traction", "scenario": "dry", "max_creepage": None}
    env = ReAdhesionEnv(**kw)
    spec = ResidualSpec(base="dither_probe", scale=0.25, climb_range=10.0, features=True, decision_period=10)
    held = score(ResidualPolicy(make_controller("dither_probe", env), ProbeRule(0.0), spec), env, ["dry"])
    bare = score(make_controller("dither_probe", env), env, ["dry"])
    assert held == bare  # a zero residual and a zero climb leave the probe's actions as they are
    assert held["time_past_peak_frac"] == 0.0 and 0.0 < held["utilisation"] < 0.2  # the start torque, 2.5 %


def test_cli_refuses_a_bad_count():
    with pytest.raises(SystemExit):
        main(["--n-scenarios", "0"])
    for bad in (["--climb-guard", "11"], ["--guard-torque"]):
        with pytest.raises(SystemExit):
            main(bad)


def test_the_shield_alone_holds_no_torque_a_constant_climb_slides_as_no_control_does():
    """A rule that always climbs, shielded, climbs to the demand on a rail whose peak lies below it and
    slides: the shield vetoes climbs where the slope reads low but never backs off."""
    from agents.probe_rules import table

    rows = dict(table(1, decision_period=1, climb_range=20.0, rules=((1.0, None, False),), climb_guard=0.5,
                      guard_torque=True))
    shielded = rows["climb 1 always"]
    assert shielded["time_past_peak_frac"] > 0.3 and shielded["time_past_peak_frac"] > \
        5 * rows["sensorless PI"]["time_past_peak_frac"]


def test_the_recovery_rule_cuts_after_a_slip_until_the_force_reads_the_wheel_back_over_the_peak():
    """Rows (env columns, then the recovery features): no slip yet (the slope rule), the flag up, a recent
    slip with the force still falling or only risen (cut), one with the force risen and fallen again (hold
    the level), an old slip (the slope rule again)."""
    from agents.dither_probe import RECOVERY_FEATURES
    from agents.probe_rules import RecoveryRule

    rows = [  # slope, slipping, slip_memory, force_rise, force_fall
        (3.0, 0.0, 0.0, 0.0, 0.0), (3.0, 1.0, 1.0, 0.0, 0.0), (3.0, 0.0, 0.8, 0.1, 0.0),
        (3.0, 0.0, 0.8, 0.6, 0.01), (1.0, 0.0, 0.8, 0.6, 0.2), (1.0, 0.0, 0.2, 0.6, 0.0)]
    names = ("slope_over_target", "slipping", "slip_memory", "force_rise", "force_fall")
    feats = np.zeros((len(rows), len(RECOVERY_FEATURES)))
    for j, name in enumerate(names):
        feats[:, RECOVERY_FEATURES.index(name)] = [r[j] for r in rows]
    obs = np.concatenate([np.full((len(rows), 5), 9.0), feats], axis=1)
    a, _ = RecoveryRule(0.05, 2.0).predict(obs)
    np.testing.assert_allclose(a, [[0, 0.05], [-1, -1], [-1, -1], [-1, -1], [0, 0], [0, -0.05]], rtol=1e-6)
    for bad in ({"rise": 0.0}, {"fall": 1.5}, {"window": -1.0}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            RecoveryRule(0.05, **bad)
    with pytest.raises(SystemExit):
        main(["--brake-scale", "3"])
