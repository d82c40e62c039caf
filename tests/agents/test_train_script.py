"""train.py end to end through a subprocess: a tiny PPO run into tmp_path, then --resume, then the checkpoint
selection (agents/select_checkpoint.py)."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[2]


def run(args, cwd):
    return subprocess.run([sys.executable, str(ROOT / "train.py"), *args], cwd=cwd, capture_output=True,
                          text=True, timeout=600)


def test_train_and_resume(tmp_path):
    run_dir = tmp_path / "run"
    common = ["--no-progress", "--eval-freq", "256", "--eval-episodes", "1", "--save-freq", "256"]
    p = run(["--algo", "ppo", "--n-timesteps", "512", "--n-envs", "2", "--run-dir", str(run_dir), "--seed", "1",
             "--hyperparams", "n_steps:128", "batch_size:64", "n_epochs:1", "learning_rate:lin_3e-4",
             "--env-kwargs", "scenario:dry", *common], tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    for f in ("config.yml", "args.yml", "command.txt", "final_model.zip", "vecnormalize.pkl", "best_model.zip"):
        assert (run_dir / f).is_file(), f
    cfg = yaml.safe_load((run_dir / "config.yml").read_text())
    assert cfg["algo"] == "ppo" and cfg["hyperparams"]["env_kwargs"]["scenario"] == "dry"
    assert sorted(p.name for p in (run_dir / "checkpoints").glob("rl_model_*_steps.zip"))
    p = run(["--resume", str(run_dir), "--n-timesteps", "1024", *common], tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "resuming" in p.stdout and "after 1024 steps" in p.stdout
    assert (run_dir / "checkpoints" / "rl_model_1024_steps.zip").is_file()
    # checkpoint selection on a validation scenario, exported as a policy prefix that evaluate.py loads
    out = tmp_path / "chosen" / "policy"
    p = subprocess.run([sys.executable, "-m", "agents.select_checkpoint", str(run_dir), "--steps", "512", "1024",
                        "--n-scenarios", "1", "--out", str(out)], cwd=ROOT, capture_output=True, text=True,
                       timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    import json

    meta = json.loads(out.with_suffix(".json").read_text())
    sel = meta["selection"]
    assert sel["chosen"] in (512, 1024) and set(sel["checkpoints"]) == {"512", "1024"}
    assert sel["scenarios"] == "random:100000 .. random:100000"
    assert meta["trained_with"]["steps"] == sel["chosen"] and meta["residual"]["base"] == "sensorless_pi"
    assert out.with_suffix(".zip").is_file() and (out.parent / "policy_vecnormalize.pkl").is_file()


def test_policy_loads_and_predicts(tmp_path):
    run_dir = tmp_path / "run"
    p = run(["--algo", "ppo", "--n-timesteps", "256", "--n-envs", "2", "--run-dir", str(run_dir), "--no-progress",
             "--eval-freq", "0", "--hyperparams", "n_steps:128", "batch_size:64", "n_epochs:1"], tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    import json

    from agents.registry import env_kwargs_for, make_controller
    from agents.residual import ResidualPolicy
    from railgym.envs.readhesion import ReAdhesionEnv
    from railgym.evaluation import run_episode

    meta = json.loads((run_dir / "policy.json").read_text())
    assert meta["algo"] == "ppo" and meta["residual"]["base"] == "sensorless_pi"  # hyperparams/ppo.yml
    env = ReAdhesionEnv(scenario="dry", **env_kwargs_for("rl", run_dir))
    pol = make_controller("rl", env, policy=run_dir)
    assert isinstance(pol, ResidualPolicy)
    ep = run_episode(pol, env, seed=0, max_steps=50)
    assert ep.trace["torque_cmd_nm"].size == 50
    assert np.all(np.abs(ep.trace["torque_cmd_nm"]) <= env.core.t_max)
