"""train.py end to end through subprocesses: a tiny PPO run into tmp_path, --resume (refusals, "already
complete", continuing to a larger budget), the plain recipe, and the checkpoint selection
(agents/select_checkpoint.py)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from agents.training import build_parser, load_hyperparams, rollout_size, round_timesteps

ROOT = Path(__file__).resolve().parents[2]


def run(args, cwd):
    return subprocess.run([sys.executable, str(ROOT / "train.py"), *args], cwd=cwd, capture_output=True,
                          text=True, timeout=600)


@pytest.mark.slow
def test_train_and_resume(tmp_path):
    run_dir = tmp_path / "run"
    common = ["--no-progress", "--eval-freq", "256", "--eval-episodes", "1", "--save-freq", "256"]
    p = run(["--algo", "ppo", "--n-timesteps", "500", "--n-envs", "2", "--run-dir", str(run_dir), "--seed", "1",
             "--hyperparams", "n_steps:128", "batch_size:64", "n_epochs:1", "learning_rate:lin_3e-4",
             "--env-kwargs", "scenario:dry", *common], tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    # 500 steps round up to two rollouts of 128 x 2, and the run says so
    assert "rounded up to whole rollouts of 256 steps" in p.stdout and "after 512 steps" in p.stdout
    evals = [line for line in p.stdout.splitlines() if line.startswith("eval at ")]
    assert len(evals) == 2 and "utilisation" in evals[0] and "past the peak" in evals[0]
    for f in ("config.yml", "args.yml", "command.txt", "final_model.zip", "vecnormalize.pkl", "best_model.zip",
              "evaluations.npz", "status.json", "policy.json"):
        assert (run_dir / f).is_file(), f
    cfg = yaml.safe_load((run_dir / "config.yml").read_text())
    assert cfg["algo"] == "ppo" and cfg["recipe"] == "residual_climb" and cfg["n_timesteps"] == 512
    assert cfg["hyperparams"]["env_kwargs"]["scenario"] == "dry" and cfg["n_timesteps_requested"] == 500
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tb = EventAccumulator(str(next((run_dir / "tb").glob("run_*")))).Reload()
    tags = set(tb.Tags()["scalars"])
    assert {"eval/utilisation", "eval/time_past_peak_frac", "eval/mean_reward"} <= tags, tags
    assert [e.step for e in tb.Scalars("eval/utilisation")] == [256, 512]
    final = (run_dir / "final_model.zip").read_bytes()
    # A finished run is complete for its own budget; contradicting options are refused and change nothing.
    p = run(["--resume", str(run_dir)], tmp_path)
    assert p.returncode == 0 and "already complete (512 steps)" in p.stdout
    for bad in (["--seed", "2"], ["--n-envs", "4"], ["--env-kwargs", "scenario:wet"], ["--hyperparams", "n_steps:64"]):
        p = run(["--resume", str(run_dir), "--n-timesteps", "1024", *bad], tmp_path)
        assert p.returncode != 0 and "contradict" in p.stderr and bad[0] in p.stderr, p.stderr[-2000:]
    p = run(["--resume", str(run_dir), "--n-timesteps", "256"], tmp_path)
    assert p.returncode != 0 and "never shortened" in p.stderr
    assert (run_dir / "final_model.zip").read_bytes() == final
    # ... and a larger budget continues it, with the evaluations so far kept.
    p = run(["--resume", str(run_dir), "--n-timesteps", "1024", "--seed", "1"], tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "resuming" in p.stdout and "at 512 steps" in p.stdout and "after 1024 steps" in p.stdout
    ev = np.load(run_dir / "evaluations.npz")
    assert list(ev["timesteps"]) == [256, 512, 768, 1024] and ev["utilisation"].shape == (4, 1)
    # checkpoint selection on a validation scenario (default: every checkpoint), exported as a policy prefix
    sel = [sys.executable, "-m", "agents.select_checkpoint", str(run_dir)]
    p = subprocess.run([*sel, "--list"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0 and p.stdout.split() == ["256", "512", "768", "1024"]
    p = subprocess.run([*sel, "--steps", "300", "--out", str(tmp_path / "x")], cwd=ROOT, capture_output=True,
                       text=True, timeout=600)
    assert p.returncode == 2 and "no checkpoint at 300" in p.stderr and "available: 256 512 768 1024" in p.stderr
    out = tmp_path / "chosen" / "policy"
    p = subprocess.run([*sel, "--n-scenarios", "1", "--out", str(out)], cwd=ROOT, capture_output=True, text=True,
                       timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    meta = json.loads(out.with_suffix(".json").read_text())
    sel = meta["selection"]
    assert sel["chosen"] in (256, 512, 768, 1024) and set(sel["checkpoints"]) == {"256", "512", "768", "1024"}
    assert sel["scenarios"] == "random:100000 .. random:100000"
    assert meta["trained_with"]["steps"] == sel["chosen"] and meta["residual"]["base"] == "sensorless_pi"
    assert out.with_suffix(".zip").is_file() and (out.parent / "policy_vecnormalize.pkl").is_file()
    # the paired rule: each checkpoint's paired past-peak difference to the reference in the json
    paired_out = tmp_path / "paired" / "policy"
    p = subprocess.run([sys.executable, "-m", "agents.select_checkpoint", str(run_dir), "--n-scenarios", "2",
                        "--steps", "512", "1024", "--rule", "paired", "--out", str(paired_out)], cwd=ROOT,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    psel = json.loads(paired_out.with_suffix(".json").read_text())["selection"]
    assert "not significantly above the sensorless_pi's" in psel["rule"] and psel["chosen"] in (512, 1024)
    for ck in psel["checkpoints"].values():
        d = ck["past_peak_vs_reference"]
        assert d["n_episodes"] == 2 and d["ci_low"] <= d["mean"] <= d["ci_high"]
    # A deployment shield on the integrator action: exported in the json's residual block, the trained one kept.
    from agents.registry import policy_factory
    from agents.select_checkpoint import export
    from railgym.envs.readhesion import ReAdhesionEnv

    guarded = export(run_dir, 512, tmp_path / "guarded" / "policy", climb_guard=1.5)
    gmeta = json.loads(guarded.with_suffix(".json").read_text())
    assert gmeta["residual"] == {**meta["residual"], "climb_guard": 1.5}
    assert gmeta["trained_with"]["residual"] == meta["residual"]
    pol = policy_factory(guarded, label="g")(ReAdhesionEnv(scenario="dry"))
    assert pol.comp.spec.climb_guard == 1.5
    p = subprocess.run([sys.executable, "-m", "agents.select_checkpoint", str(run_dir), "--climb-guard", "11",
                        "--out", str(tmp_path / "y")], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert p.returncode == 2 and "--climb-guard must be in [0, 10], got 11.0" in p.stderr


def _train_tiny_and_run(recipe, policy_name, tmp_path):
    """Train ``recipe`` for two tiny rollouts; its policy.json, and the controller the registry builds from
    the run (as ``policy_name``) after a 50-step episode on dry rail, whose torque stays in range."""
    run_dir = tmp_path / "run"
    p = run(["--recipe", recipe, "--n-timesteps", "256", "--n-envs", "2", "--run-dir", str(run_dir),
             "--no-progress", "--eval-freq", "0", "--hyperparams", "n_steps:128", "batch_size:64", "n_epochs:1"],
            tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    from agents.registry import env_kwargs_for, make_controller
    from railgym.envs.readhesion import ReAdhesionEnv
    from railgym.evaluation import run_episode

    meta = json.loads((run_dir / "policy.json").read_text())
    env = ReAdhesionEnv(scenario="dry", **env_kwargs_for(policy_name, run_dir))
    pol = make_controller(policy_name, env, policy=run_dir)
    ep = run_episode(pol, env, seed=0, max_steps=50)
    assert ep.trace["torque_cmd_nm"].size == 50
    assert np.all(np.abs(ep.trace["torque_cmd_nm"]) <= env.core.t_max)
    return meta, pol


def test_plain_recipe_trains_without_a_base_and_the_policy_loads(tmp_path):
    from agents.rl import SB3Policy

    meta, pol = _train_tiny_and_run("plain", "rl_residual", tmp_path)
    assert meta["algo"] == "ppo" and meta["residual"] is None
    assert isinstance(pol, SB3Policy)


@pytest.mark.parametrize("recipe, base, features", [("scratch_probe", "dither_probe", "FEATURES"),
                                                     ("scratch_memory", "dither_probe_memory", "MEMORY_FEATURES")])
def test_scratch_recipes_train_on_the_probe_and_the_policy_loads(recipe, base, features, tmp_path):
    """The from-scratch recipes: the policy drives the dither probe's level (no control law inside), its
    json names the probe as the base, and the registry rebuilds the composition for evaluation, with the
    probe's features in the policy's observation."""
    from agents import dither_probe
    from agents.residual import ResidualPolicy

    meta, pol = _train_tiny_and_run(recipe, "rl_scratch", tmp_path)
    assert meta["residual"]["base"] == base and meta["residual"]["climb_range"] == 20.0
    assert meta["env_kwargs"]["max_creepage"] is None  # trained without the runaway termination
    assert isinstance(pol, ResidualPolicy) and isinstance(pol.base, dither_probe.DitherProbe)
    assert pol.base.name == base
    frame = pol.base.s.obs_dim * meta["env_kwargs"]["history"]
    assert pol.policy.model.observation_space.shape == (frame + 1 + len(getattr(dither_probe, features)),)


def test_recipes_rounding_and_bad_options():
    r, hp = load_hyperparams("ppo", "railgym/ReAdhesion-v0", None, {})
    assert r == "residual_climb" and hp["residual"]["base"] == "sensorless_pi" and hp["residual"]["climb_range"] > 0
    r, hp = load_hyperparams("ppo", "railgym/ReAdhesion-v0", "residual", {})
    assert r == "residual" and "climb_range" not in hp["residual"] and hp["n_timesteps"] == 1e6
    r, hp = load_hyperparams("ppo", "railgym/ReAdhesion-v0", "plain", {})
    assert r == "plain" and "residual" not in hp and hp["n_steps"] == 512 and hp["n_envs"] == 16
    with pytest.raises(SystemExit, match="--recipe must be one of residual_climb, residual, plain"):
        load_hyperparams("ppo", "railgym/ReAdhesion-v0", "fancy", {})
    assert rollout_size("ppo", {"n_steps": 1024}, 8) == 8192
    assert rollout_size("sac", {"train_freq": [4, "step"]}, 2) == 8
    assert round_timesteps(50_000, 8192) == 57_344 and round_timesteps(57_344, 8192) == 57_344
    with pytest.raises(SystemExit, match="n-timesteps"):
        round_timesteps(-1, 8)
    help_text = " ".join(build_parser().format_help().split())
    assert "rounded up to whole rollouts" in help_text and "--torch-threads" in help_text


def test_contrib_algorithm_without_the_package_names_it(tmp_path):
    import importlib.util

    if importlib.util.find_spec("sb3_contrib") is not None:
        pytest.skip("sb3-contrib is installed")
    p = run(["--algo", "tqc", "--n-timesteps", "64"], tmp_path)
    assert p.returncode == 2 and "sb3-contrib" in p.stderr and "installed: ppo, sac, td3" in p.stderr


@pytest.mark.slow
def test_env_threads_train_the_same_model(tmp_path):
    """--env-threads 2 steps the envs' physics on two numba threads: the run's model is the same, weight for
    weight, as on one thread."""
    import numba
    from stable_baselines3 import PPO

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("numba has a single thread here")
    params = []
    for threads in (1, 2):
        run_dir = tmp_path / f"t{threads}"
        p = run(["--n-timesteps", "256", "--n-envs", "2", "--run-dir", str(run_dir), "--no-progress",
                 "--eval-freq", "0", "--env-threads", str(threads), "--hyperparams", "n_steps:64", "batch_size:64",
                 "n_epochs:1", "--env-kwargs", "scenario:random"], tmp_path)
        assert p.returncode == 0, p.stderr[-3000:]
        params.append(PPO.load(run_dir / "final_model.zip", device="cpu").policy.state_dict())
    assert params[0].keys() == params[1].keys()
    for key in params[0]:
        assert np.array_equal(params[0][key].numpy(), params[1][key].numpy()), key
    p = run(["--env-threads", "0"], tmp_path)
    assert p.returncode == 2 and "--env-threads must be >= 1" in p.stderr
    p = run(["--env-threads", str(numba.config.NUMBA_NUM_THREADS + 1)], tmp_path)
    assert p.returncode == 2 and "--env-threads must be in [1, " in p.stderr
