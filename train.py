#!/usr/bin/env python
"""Train a stable-baselines3 re-adhesion controller on railgym.

    python train.py --algo ppo                          # hyperparams/ppo.yml, railgym/ReAdhesion-v0
    python train.py --algo sac --n-timesteps 2e5 --seed 3 --env-kwargs scenario:dry_to_very_low
    python train.py --resume logs/ppo/railgym-ReAdhesion-v0_1   # continue a run from its last checkpoint

Hyperparameters come from ``hyperparams/<algo>.yml`` keyed by env id (rl-baselines3-zoo style, YAML only,
nothing is eval'd); ``--hyperparams key:value`` overrides single entries. Each run writes
``logs/<algo>/<env>_<n>/`` with ``config.yml`` (the final hyperparameters), ``args.yml``, ``command.txt``,
``checkpoints/`` (model + VecNormalize statistics every ``--save-freq`` steps), ``best_model.zip`` (by the
EvalCallback on random training-distribution scenarios, never the held-out ``random:N < 100000``),
``final_model.zip`` + ``vecnormalize.pkl``, ``policy.json`` (algorithm, env options, residual base: what
evaluate.py needs), and TensorBoard logs in ``tb/``. With the hyperparameter ``residual: {base: NAME,
scale: S, target_range: R, features: B}`` the policy learns a multiplicative correction of a baseline
controller and, with R > 0, supervises its set-point (agents/residual.py).
"""

from __future__ import annotations

import argparse
import json
import re
import shlex
import sys
from pathlib import Path

import yaml

ALGOS = ("ppo", "sac", "td3", "recurrent_ppo", "tqc")
ACTIVATIONS = ("tanh", "relu", "elu", "leaky_relu")


def parse_kv(items: list[str] | None, what: str) -> dict:
    """``key:value`` pairs; values are parsed as YAML scalars/lists (``scenario:random``, ``history:4``)."""
    out = {}
    for item in items or []:
        if ":" not in item:
            raise SystemExit(f"{what}: expected key:value, got {item!r}")
        k, v = item.split(":", 1)
        out[k] = yaml.safe_load(v)
    return out


def algo_class(name: str):
    if name in ("ppo", "sac", "td3"):
        import stable_baselines3 as sb3

        return {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3}[name]
    try:
        import sb3_contrib
    except ImportError:
        raise SystemExit(f"--algo {name} needs sb3-contrib: pip install sb3-contrib") from None
    return {"recurrent_ppo": sb3_contrib.RecurrentPPO, "tqc": sb3_contrib.TQC}[name]


def load_hyperparams(algo: str, env_id: str, overrides: dict) -> dict:
    path = Path(__file__).parent / "hyperparams" / f"{algo}.yml"
    if not path.is_file():
        raise SystemExit(f"no hyperparameter file {path} for --algo {algo}")
    table = yaml.safe_load(path.read_text())
    if env_id not in table:
        raise SystemExit(f"{path} has no entry for {env_id!r} (has: {sorted(table)})")
    hp = dict(table[env_id])
    hp.update(overrides)
    return hp


def build_policy_kwargs(pk: dict | None) -> dict:
    import torch.nn as nn

    pk = dict(pk or {})
    if "activation_fn" in pk:
        name = pk["activation_fn"]
        if name not in ACTIVATIONS:
            raise SystemExit(f"policy_kwargs.activation_fn must be one of {ACTIVATIONS}, got {name!r}")
        pk["activation_fn"] = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU}[name]
    return pk


def linear_schedule(value: float):
    """``value`` x the remaining progress (1 at the start, 0 at the end): rl-zoo's ``lin_<value>``."""

    def schedule(progress_remaining: float) -> float:
        return progress_remaining * value

    return schedule


def build_schedules(hp: dict) -> dict:
    """``learning_rate``/``clip_range`` given as ``lin_<float>`` become linear schedules."""
    out = dict(hp)
    for key in ("learning_rate", "clip_range"):
        v = out.get(key)
        if isinstance(v, str):
            if not v.startswith("lin_"):
                raise SystemExit(f"{key}: expected a number or lin_<number>, got {v!r}")
            try:
                out[key] = linear_schedule(float(v[4:]))
            except ValueError:
                raise SystemExit(f"{key}: expected lin_<number>, got {v!r}") from None
    return out


def build_action_noise(spec: dict | None, n_actions: int):
    if not spec:
        return None
    import numpy as np
    from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

    kind, sigma = spec.get("type", "normal"), float(spec.get("sigma", 0.1))
    cls = {"normal": NormalActionNoise, "ornstein_uhlenbeck": OrnsteinUhlenbeckActionNoise}.get(kind)
    if cls is None:
        raise SystemExit(f"action_noise.type must be normal or ornstein_uhlenbeck, got {kind!r}")
    return cls(mean=np.zeros(n_actions), sigma=sigma * np.ones(n_actions))


def make_vec_env(env_kwargs: dict, n_envs: int, seed: int, residual: dict | None = None):
    """The batched railgym VecEnv (+ VecMonitor), wrapped for residual RL when ``residual`` is given."""
    from stable_baselines3.common.vec_env import VecMonitor

    from railgym.envs.sb3_vec import RailVecEnv

    env = RailVecEnv(n_envs, **env_kwargs)
    env.seed(seed)
    venv = VecMonitor(env)
    if residual:
        from agents.registry import make_controller
        from agents.residual import ResidualSpec, ResidualVecEnv

        try:
            spec = ResidualSpec.from_dict(residual)
        except ValueError as e:
            raise SystemExit(str(e)) from None
        venv = ResidualVecEnv(venv, make_controller(spec.base, env), spec)
    return venv


def next_run_dir(log_folder: Path, algo: str, env_id: str) -> Path:
    base = log_folder / algo
    base.mkdir(parents=True, exist_ok=True)
    stem = env_id.replace("/", "-")
    nums = [int(m.group(1)) for p in base.iterdir() if (m := re.fullmatch(re.escape(stem) + r"_(\d+)", p.name))]
    return base / f"{stem}_{max(nums, default=0) + 1}"


def latest_checkpoint(run_dir: Path) -> tuple[Path, Path | None, int]:
    ckpts = []
    for p in (run_dir / "checkpoints").glob("rl_model_*_steps.zip"):
        m = re.search(r"_(\d+)_steps\.zip$", p.name)
        if m:
            ckpts.append((int(m.group(1)), p))
    if not ckpts:
        final = run_dir / "final_model.zip"
        if final.is_file():
            vn = run_dir / "vecnormalize.pkl"
            return final, vn if vn.is_file() else None, -1
        raise SystemExit(f"--resume: no checkpoint in {run_dir / 'checkpoints'} and no final_model.zip")
    steps, path = max(ckpts)
    vn = run_dir / "checkpoints" / f"rl_model_vecnormalize_{steps}_steps.pkl"
    return path, vn if vn.is_file() else None, steps


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--algo", choices=ALGOS, default="ppo")
    ap.add_argument("--env", default="railgym/ReAdhesion-v0")
    ap.add_argument("--env-kwargs", nargs="*", help="env options as key:value (YAML values)")
    ap.add_argument("--hyperparams", nargs="*", help="hyperparameter overrides as key:value (YAML values)")
    ap.add_argument("--n-timesteps", type=float, default=None, help="total timesteps (default: from the YAML)")
    ap.add_argument("--n-envs", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--log-folder", default="logs")
    ap.add_argument("--run-dir", default=None, help="exact run folder (default: logs/<algo>/<env>_<n>)")
    ap.add_argument("--resume", default=None, help="run folder to continue from its latest checkpoint")
    ap.add_argument("--eval-freq", type=int, default=25_000, help="evaluate every N env steps (0: never)")
    ap.add_argument("--eval-episodes", type=int, default=4)
    ap.add_argument("--save-freq", type=int, default=50_000, help="checkpoint every N env steps")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--progress", action=argparse.BooleanOptionalAction, default=True,
                    help="show a progress bar (--no-progress to hide)")
    ap.add_argument("--verbose", type=int, default=0)
    args = ap.parse_args(argv)

    import railgym  # noqa: F401  (registers the env)
    from railgym.io import write_text

    if args.env != railgym.ENV_ID:
        raise SystemExit(f"--env must be {railgym.ENV_ID!r} (the only registered railgym id), got {args.env!r}")
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback, EvalCallback
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecNormalize

    resume_from = None
    if args.resume:
        run_dir = Path(args.resume)
        if not (run_dir / "config.yml").is_file():
            raise SystemExit(f"--resume: {run_dir} is not a run folder (no config.yml)")
        saved = yaml.safe_load((run_dir / "config.yml").read_text())
        hp = saved["hyperparams"]
        algo = saved["algo"]
        seed = saved["seed"]
        resume_from = latest_checkpoint(run_dir)
        if args.n_timesteps is not None:
            hp["n_timesteps"] = float(args.n_timesteps)
    else:
        algo, seed = args.algo, args.seed
        hp = load_hyperparams(algo, args.env, parse_kv(args.hyperparams, "--hyperparams"))
        hp.setdefault("env_kwargs", {})
        hp["env_kwargs"].update(parse_kv(args.env_kwargs, "--env-kwargs"))
        if args.n_timesteps is not None:
            hp["n_timesteps"] = float(args.n_timesteps)
        if args.n_envs is not None:
            hp["n_envs"] = args.n_envs
        run_dir = Path(args.run_dir) if args.run_dir else next_run_dir(Path(args.log_folder), algo, args.env)
        run_dir.mkdir(parents=True, exist_ok=True)
        write_text(run_dir / "config.yml", yaml.safe_dump({"algo": algo, "env": args.env, "seed": seed,
                                                           "hyperparams": hp}, sort_keys=False))
        write_text(run_dir / "args.yml", yaml.safe_dump(vars(args), sort_keys=False))
        write_text(run_dir / "command.txt", "python " + " ".join(shlex.quote(a) for a in sys.argv) + "\n")

    hp = dict(hp)
    env_kwargs = dict(hp.pop("env_kwargs", {}))
    n_envs = int(hp.pop("n_envs", 8))
    n_timesteps = int(float(hp.pop("n_timesteps", 1e6)))
    policy = hp.pop("policy", "MlpPolicy")
    normalize = hp.pop("normalize", None)
    policy_kwargs = build_policy_kwargs(hp.pop("policy_kwargs", None))
    noise_spec = hp.pop("action_noise", None)
    residual = hp.pop("residual", None)

    set_random_seed(seed)
    env = make_vec_env(env_kwargs, n_envs, seed, residual)
    # Selection on the training distribution: random scenarios drawn from other seeds (never random:N < 1e5).
    eval_env = make_vec_env(env_kwargs, 1, seed + 10_000, residual)
    if normalize:
        norm = {k: v for k, v in normalize.items()}
        if resume_from and resume_from[1] is not None:
            env = VecNormalize.load(str(resume_from[1]), env)
        else:
            env = VecNormalize(env, **norm)
        eval_env = VecNormalize(eval_env, training=False, norm_obs=norm.get("norm_obs", True), norm_reward=False)

    cls = algo_class(algo)
    if resume_from:
        model = cls.load(str(resume_from[0]), env=env, device=args.device,
                         tensorboard_log=str(run_dir / "tb"))
        done_steps = model.num_timesteps
        print(f"resuming {run_dir} from {resume_from[0].name} at {done_steps} steps")
    else:
        extra = {}
        if noise_spec:
            extra["action_noise"] = build_action_noise(noise_spec, env.action_space.shape[0])
        model = cls(policy, env, seed=seed, device=args.device, verbose=args.verbose,
                    tensorboard_log=str(run_dir / "tb"), policy_kwargs=policy_kwargs, **build_schedules(hp),
                    **extra)
        done_steps = 0

    callbacks = [CheckpointCallback(save_freq=max(args.save_freq // n_envs, 1), save_path=str(run_dir / "checkpoints"),
                                    name_prefix="rl_model", save_vecnormalize=bool(normalize))]
    if args.eval_freq > 0:
        callbacks.append(EvalCallback(eval_env, n_eval_episodes=args.eval_episodes,
                                      eval_freq=max(args.eval_freq // n_envs, 1), best_model_save_path=str(run_dir),
                                      log_path=str(run_dir), deterministic=True, verbose=args.verbose))
    remaining = max(n_timesteps - done_steps, 0)
    model.learn(total_timesteps=remaining, callback=CallbackList(callbacks), progress_bar=args.progress,
                reset_num_timesteps=not resume_from, tb_log_name="run")
    model.save(str(run_dir / "final_model.zip"))
    if normalize:
        env.save(str(run_dir / "vecnormalize.pkl"))
    # What evaluate.py needs to rebuild the controller: the algorithm, the env options, the residual base.
    write_text(run_dir / "policy.json", json.dumps({"algo": algo, "env_kwargs": env_kwargs,
                                                    "residual": residual}, indent=2))
    print(f"saved {run_dir / 'final_model.zip'} after {model.num_timesteps} steps")
    return 0


if __name__ == "__main__":
    sys.exit(main())
