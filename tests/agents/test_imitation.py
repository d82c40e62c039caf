"""Behaviour cloning of a classic controller through the from-scratch action design (agents/imitation.py):
the inverse of the residual composition, the teacher's closed loop reproduced through it, and a run
folder that train.py resumes."""

import json

import numpy as np
import pytest
from stable_baselines3.common.vec_env import VecNormalize

import railgym  # noqa: F401  (registers the env)
from agents import checkpoints as ck
from agents import imitation, training
from agents._common import PREV_ACTION
from agents.registry import make_controller
from agents.residual import ResidualSpec, combine

SPEC = ResidualSpec(base="dither_probe_memory", scale=0.25, climb_range=20.0, features=True)
DT = 0.01


def test_teacher_action_is_the_inverse_of_the_composition():
    rng = np.random.default_rng(3)
    n = 200
    base = rng.uniform(0.01, 0.6, n)
    torque = base * (1.0 + SPEC.scale * rng.uniform(-0.95, 0.95, n))
    level = rng.uniform(0.005, 0.5, n)
    t_level = level * np.exp(SPEC.climb_range * DT * rng.uniform(-0.95, 0.95, n))
    act, clipped = imitation.teacher_action(SPEC, base[:, None], level, torque[:, None], t_level, DT)
    assert act.shape == (n, 2) and act.dtype == np.float32 and not clipped.any()
    np.testing.assert_allclose(combine(base[:, None], act[:, :1], SPEC.scale)[:, 0], torque, rtol=2e-6)
    np.testing.assert_allclose(level * np.exp(SPEC.climb_range * DT * act[:, 1].astype(np.float64)), t_level,
                               rtol=1e-6)
    # Out of reach: the action saturates at the bound and the row is flagged.
    act, clipped = imitation.teacher_action(SPEC, [0.1, 0.1], [0.1, 0.1], [0.2, 0.05], [0.2, 0.05], DT)
    np.testing.assert_array_equal(act, [[1.0, 1.0], [-1.0, -1.0]])
    assert clipped.all()


def test_a_braking_teacher_is_reached_with_a_reversing_correction_and_a_held_level():
    """The sensorless PI brakes in its recovery (its level negative): at a residual scale of 2 the
    correction applies that torque, and ``hold_level`` keeps the probe's level where it was."""
    spec = ResidualSpec(base="dither_probe", scale=2.0, climb_range=20.0, features=True)
    base, level = np.array([0.2, 0.1]), np.array([0.19, 0.1])
    brake = -0.3 * base
    act, clipped = imitation.teacher_action(spec, base, level, brake, brake, DT, hold_level=True)
    np.testing.assert_allclose(combine(base[:, None], act[:, :1], spec.scale)[:, 0], brake, rtol=1e-6)
    np.testing.assert_array_equal(act[:, 1], [0.0, 0.0])
    assert not clipped.any()
    act, clipped = imitation.teacher_action(spec, base, level, brake, brake, DT)  # the level driven down
    np.testing.assert_array_equal(act[:, 1], [-1.0, -1.0])
    act, _ = imitation.teacher_action(SPEC, base, level, brake, brake, DT, hold_level=True)
    np.testing.assert_array_equal(act[:, 0], [-1.0, -1.0])  # at scale 0.25 the torque cannot reverse
    # brake_scale 1.3: the negative correction alone reaches the braking torque, the positive one keeps 0.25
    asym = ResidualSpec(base="dither_probe", scale=0.25, brake_scale=1.3, climb_range=20.0, features=True)
    want = np.array([-0.3 * base[0], 1.2 * base[1]])
    act, clipped = imitation.teacher_action(asym, base, level, want, want, DT, hold_level=True)
    np.testing.assert_allclose(combine(base[:, None], act[:, :1], 0.25, 1.3)[:, 0], want, rtol=1e-6)
    np.testing.assert_allclose(act[:, 0], [-1.0, 0.8], rtol=1e-6)
    with pytest.raises(ValueError, match="scale"):
        ResidualSpec(base="dither_probe", scale=2.5)


@pytest.mark.parametrize("change, match", [({"climb_range": 0.0}, "climb_range"),
                                           ({"target_range": 0.5}, "target_range"),
                                           ({"decision_period": 10}, "decision_period")])
def test_check_spec_names_what_it_needs(change, match):
    d = {"base": "dither_probe", "scale": 0.25, "climb_range": 20.0, **change}
    with pytest.raises(ValueError, match=match):
        imitation.check_spec(ResidualSpec.from_dict(d))


def _residual_stack(env_kwargs, n, seed):
    residual = {"base": SPEC.base, "scale": SPEC.scale, "climb_range": SPEC.climb_range, "features": True}
    return VecNormalize(training.make_vec_env(env_kwargs, n, seed, residual), gamma=0.995)


def test_collect_applies_the_teachers_torque_and_reproduces_its_closed_loop():
    """Every step whose torque action does not clip applies the teacher's torque (the next observation's
    previous action); a clipped one applies the nearest torque the correction reaches. Up to an env's first
    clip, the envs driven through the policy's action space see the observations of the sensorless PI
    driving the same seeded envs directly."""
    kw = {"scenario": "random", "history": 4, "max_creepage": None}
    n, steps, seed = 3, 400, 11
    venv = _residual_stack(kw, n, seed)
    raw = training.layers(venv)[-1]
    demo = imitation.collect(venv, make_controller("sensorless_pi", raw), steps)
    assert demo.obs.shape[:2] == (steps, n) and demo.actions.shape == (steps, n, 2)
    assert 0.0 < demo.clipped_frac[0] < 0.1  # the PI's ramp runs without the probe's dither at first
    applied = demo.obs[1:, :, PREV_ACTION]
    free = ~demo.clipped[:-1, :, 0]
    np.testing.assert_allclose(applied[free], demo.torques[:-1][free], rtol=1e-5, atol=1e-7)
    a_res = demo.actions[:-1, :, 0][~free]
    assert np.all(np.abs(a_res) == 1.0)  # the clipped rows sit at the correction's bound
    direct = training.make_vec_env(kw, n, seed)
    pi = make_controller("sensorless_pi", training.layers(direct)[-1])
    obs, state, start = direct.reset(), None, np.ones(n, dtype=bool)
    d = obs.shape[1]
    first_clip = int(np.flatnonzero(demo.clipped[:, :, 0].any(axis=1))[0])
    assert first_clip >= 5
    for t in range(first_clip + 1):
        np.testing.assert_allclose(demo.obs[t, :, :d], obs, rtol=1e-6, atol=1e-6)
        action, state = pi.predict(obs, state=state, episode_start=start)
        np.testing.assert_array_equal(action[:, 0], demo.torques[t])
        obs, _, start, _ = direct.step(action)


def test_a_learner_that_acts_as_the_teacher_gets_the_teachers_recording():
    """DAgger's labelling teacher, kept on the learner's operating point, is left undisturbed by a learner
    that does what the teacher would: up to the first clip, the recording is the teacher-driven one."""
    kw = {"scenario": "random", "history": 4, "max_creepage": None}
    n, steps, seed = 2, 120, 5
    plain = imitation.collect(*_stack_and_pi(kw, n, seed), steps)
    venv, teacher = _stack_and_pi(kw, n, seed)
    rvec = training.layers(venv)[1]
    twin = make_controller("sensorless_pi", training.layers(venv)[-1])
    box = {"state": None, "start": np.ones(n, dtype=bool)}
    d = training.layers(venv)[-1].observation_space.shape[0]

    def learner(obs):
        torque, box["state"] = twin.predict(obs[:, :d], state=box["state"], episode_start=box["start"])
        probe = rvec.get_wrapper_state()
        act, _ = imitation.teacher_action(rvec.comp.spec, probe["base_action"], probe["state"]["u_i"], torque,
                                          box["state"]["u_i"], DT)
        box["start"] = np.zeros(n, dtype=bool)
        return act

    dagger = imitation.collect(venv, teacher, steps, learner=learner)
    first_clip = int(np.flatnonzero(plain.clipped.any(axis=2).any(axis=1))[0])
    assert first_clip >= 5
    np.testing.assert_array_equal(dagger.obs[:first_clip + 1], plain.obs[:first_clip + 1])
    np.testing.assert_array_equal(dagger.actions[:first_clip + 1], plain.actions[:first_clip + 1])


def _stack_and_pi(kw, n, seed):
    venv = _residual_stack(kw, n, seed)
    return venv, make_controller("sensorless_pi", training.layers(venv)[-1])


def test_discounted_returns_restart_at_episode_ends():
    r = np.array([[1.0], [1.0], [1.0], [1.0]])
    done = np.array([[0.0], [1.0], [0.0], [0.0]])
    np.testing.assert_allclose(imitation.discounted_returns(r, done, 0.5)[:, 0], [1.5, 1.0, 1.5, 1.0])


def test_main_writes_a_checkpoint_that_train_py_resumes(tmp_path, capsys):
    run = tmp_path / "imitation_s0"
    hp = ["n_envs:2", "n_steps:128", "batch_size:64"]
    assert imitation.main(["--run-dir", str(run), "--steps", "300", "--epochs", "6", "--eval-episodes", "1",
                           "--dagger-rounds", "1", "--hyperparams", *hp]) == 0
    units = ck.list_checkpoints(run)
    assert [s for s, _ in units] == [0]
    meta = json.loads((run / "imitation.json").read_text())
    assert meta["teacher"] == "sensorless_pi" and meta["n_envs"] == 2
    assert [r["driver"] for r in meta["rounds"]] == ["sensorless_pi", "learner"]
    assert meta["rounds"][0]["teacher_braking_frac"] < 0.1  # the PI brakes in its recoveries only
    assert all(0.0 <= r["teacher_braking_frac"] <= 1.0 for r in meta["rounds"])
    assert [len(fitted) for fitted in meta["losses"]] == [6, 6]
    assert meta["losses"][0][-1]["action_mse"] < meta["losses"][0][0]["action_mse"]
    assert set(meta["validation"]) >= {"utilisation", "time_past_peak_frac"}
    assert (run / "command.txt").read_text().startswith("python -m agents.imitation ")
    assert training.main(["--resume", str(run), "--n-timesteps", "256", "--eval-freq", "0"]) == 0
    assert "resuming" in capsys.readouterr().out
    assert json.loads((run / "status.json").read_text()) == {"finished": True, "num_timesteps": 256}


def test_main_refuses_a_teacher_without_a_level(tmp_path):
    with pytest.raises(SystemExit, match="--teacher no_control.*level"):
        imitation.main(["--run-dir", str(tmp_path / "r"), "--teacher", "no_control", "--steps", "5",
                        "--hyperparams", "n_envs:2"])
    with pytest.raises(SystemExit, match="--teacher"):
        imitation.main(["--run-dir", str(tmp_path / "r2"), "--teacher", "nonesuch", "--steps", "5"])


def test_main_refuses_a_recipe_without_a_level(tmp_path):
    with pytest.raises(SystemExit, match="climb_range|residual base"):
        imitation.main(["--run-dir", str(tmp_path / "r"), "--recipe", "residual", "--steps", "10"])
