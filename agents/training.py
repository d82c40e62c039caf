"""Train a stable-baselines3 re-adhesion controller on railgym (``train.py`` and ``railgym-train``).

    railgym-train --algo ppo                               # the shipped residual recipe
    railgym-train --algo ppo --recipe plain                # PPO from scratch, no base controller
    railgym-train --algo sac --n-timesteps 2e5 --seed 3 --env-kwargs scenario:dry_to_very_low
    railgym-train --resume logs/ppo/railgym-ReAdhesion-v0_1   # continue a run from its newest checkpoint
    railgym-train --seeds 0 1 2 3 4 --jobs 2               # five seeds, two processes at a time

Hyperparameters come from ``agents/hyperparams/<algo>.yml`` (or ``--hyperparams-file``), keyed by
``<env id>:<recipe>``; ``--recipe`` picks the entry (default: the file's first) and ``--hyperparams
key:value`` overrides single entries. Recipes: ``residual_climb`` (PPO on top of the sensorless PI, whose
set-point and integrated torque it supervises: agents/residual.py), ``residual`` (the set-point only),
``plain`` (the network's output is the torque command over
the whole range), ``scratch`` (no base controller, the ``log_rate`` action design), ``scratch_probe``
(no control law: the policy drives the log torque around the drive's dither and slope measurement,
agents/dither_probe.py), ``scratch_memory`` (the same on the probe with memory features),
``scratch_anneal`` (``scratch_probe`` with its exploration std annealed: agents/exploration.py) and
``scratch_budget`` (its past-peak weight a Lagrange multiplier on a time budget: agents/lagrangian.py).

``--n-timesteps`` is rounded *up* to whole rollouts (PPO: ``n_steps x n_envs``; SAC/TD3: ``train_freq x
n_envs``), because SB3 only stops between rollouts: the run says so when it starts, stops at exactly the
rounded count and records both in config.yml.

A run folder ``logs/<algo>/<env>_<n>/`` holds ``config.yml``, ``args.yml``, ``command.txt``, checkpoints
(``checkpoints/step_<N>/``, atomic units: agents/checkpoints.py) at the first rollout boundary after
every ``--save-freq`` steps, ``evaluations.npz``, ``best_model.zip`` (+ ``best_vecnormalize.pkl``,
``best.json``), ``final_model.zip`` + ``vecnormalize.pkl``, ``policy.json`` (what evaluate.py needs),
``status.json`` (written last) and TensorBoard logs in ``tb/``.

Every ``--eval-freq`` steps the policy runs the benchmark's episodes (its env settings and metrics) on the
validation scenarios ``random:100000 ..`` (never the held-out ``random:N < 100000``): one line per
evaluation with the mean reward, utilisation and time past the peak, the same under ``eval/`` in
TensorBoard, and the best mean reward selects ``best_model.zip``.

``--resume`` continues from the newest complete checkpoint: the model, the normalisation statistics, the
replay buffer, the envs' generators and the episodes in progress, the evaluations and the best score, and
the python/numpy/torch generators, so that a deterministic run (PPO, one env, CPU, one torch thread)
resumed after a kill continues bit for bit. Options that contradict the run's config.yml are refused; a
finished run is "already complete" for its own ``--n-timesteps`` and is continued to a larger one.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import re
import shlex
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from agents import rl
from agents.rl import ALGO_NAMES as ALGOS
from agents.rl import CONTRIB_ALGOS

ENV_ID = "railgym/ReAdhesion-v0"
ON_POLICY = ("ppo", "recurrent_ppo")
ACTIVATIONS = ("tanh", "relu", "elu", "leaky_relu")
HYPERPARAMS_DIR = Path(__file__).parent / "hyperparams"
VALIDATION_FIRST = 100_000  # random:N with N >= this is the training distribution (never held out)
RUN_DEFAULTS = {"eval_freq": 25_000, "eval_episodes": 4, "save_freq": 50_000}  # options that may change on resume


# --- configuration ------------------------------------------------------------------------------------
def installed_algos() -> tuple[str, ...]:
    """The algorithms whose package is installed (sb3-contrib's only when it is)."""
    contrib = importlib.util.find_spec("sb3_contrib") is not None
    return tuple(a for a in ALGOS if a not in CONTRIB_ALGOS or contrib)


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
    """:func:`agents.rl.algo_class` for the command line: a bad or missing algorithm is a SystemExit."""
    if name not in ALGOS:
        raise SystemExit(f"--algo must be one of {', '.join(ALGOS)}, got {name!r}")
    try:
        return rl.algo_class(name)
    except ImportError:
        if name not in CONTRIB_ALGOS:
            raise
        raise SystemExit(f"--algo {name} needs sb3-contrib, which is not installed: pip install sb3-contrib "
                         f"(installed algorithms: {', '.join(installed_algos())})") from None


def hyperparams_table(algo: str, path: Path | None = None) -> tuple[Path, dict]:
    path = Path(path) if path is not None else HYPERPARAMS_DIR / f"{algo}.yml"
    if not path.is_file():
        shipped = sorted(p.stem for p in HYPERPARAMS_DIR.glob("*.yml"))
        raise SystemExit(f"no hyperparameter file {path} for --algo {algo} (shipped: {', '.join(shipped)}; "
                         f"give one with --hyperparams-file)")
    table = yaml.safe_load(path.read_text())
    if not isinstance(table, dict):
        raise SystemExit(f"{path}: expected a mapping of '<env id>:<recipe>' entries")
    return path, table


def recipes(table: dict, env_id: str) -> list[str]:
    return [k.split(":", 1)[1] for k in table if isinstance(k, str) and k.startswith(env_id + ":")]


def load_hyperparams(algo: str, env_id: str, recipe: str | None, overrides: dict,
                     path: Path | None = None) -> tuple[str, dict]:
    """``(recipe, hyperparameters)`` of entry ``<env_id>:<recipe>`` (default recipe: the file's first)."""
    path, table = hyperparams_table(algo, path)
    names = recipes(table, env_id)
    if not names:
        raise SystemExit(f"{path} has no entry for {env_id!r} (keys must be '<env id>:<recipe>'; has: "
                         f"{sorted(map(str, table))})")
    recipe = recipe or names[0]
    if recipe not in names:
        raise SystemExit(f"--recipe must be one of {', '.join(names)} for --algo {algo} ({path}), got {recipe!r}")
    hp = dict(table[f"{env_id}:{recipe}"])
    hp.update(overrides)
    if hp.get("residual") is None:
        hp.pop("residual", None)
    return recipe, hp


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
    from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

    kind, sigma = spec.get("type", "normal"), float(spec.get("sigma", 0.1))
    cls = {"normal": NormalActionNoise, "ornstein_uhlenbeck": OrnsteinUhlenbeckActionNoise}.get(kind)
    if cls is None:
        raise SystemExit(f"action_noise.type must be normal or ornstein_uhlenbeck, got {kind!r}")
    return cls(mean=np.zeros(n_actions), sigma=sigma * np.ones(n_actions))


def rollout_size(algo: str, hp: dict, n_envs: int) -> int:
    """Env steps per rollout: SB3 stops only between rollouts."""
    if algo in ON_POLICY:
        return int(hp.get("n_steps", 2048)) * n_envs
    if algo == "ars":  # one episode on every sub-env per iteration
        from agents.ars import episode_steps

        return episode_steps(hp.get("env_kwargs") or {}) * n_envs
    tf = hp.get("train_freq", 1)
    if isinstance(tf, (list, tuple)):
        if len(tf) != 2 or tf[1] != "step":
            raise SystemExit(f"train_freq: only a number of steps is supported (got {tf!r})")
        tf = tf[0]
    return int(tf) * n_envs


def round_timesteps(requested: float, rollout: int) -> int:
    if not math.isfinite(requested) or requested <= 0:
        raise SystemExit(f"--n-timesteps must be a positive number, got {requested}")
    return int(math.ceil(int(requested) / rollout) * rollout)


# --- envs ---------------------------------------------------------------------------------------------
def make_vec_env(env_kwargs: dict, n_envs: int, seed: int, residual: dict | None = None, raw=None,
                 env_threads: int = 1):
    """The batched railgym VecEnv (+ episode metrics, VecMonitor), wrapped for residual RL when
    ``residual`` is given. ``raw``: an existing RailVecEnv (a checkpoint's) instead of a new one.
    ``env_threads`` > 1 spreads the batch's physics over that many numba threads (the same numbers)."""
    from stable_baselines3.common.vec_env import VecMonitor

    from agents.monitoring import EPISODE_METRICS, EpisodeMetrics
    from railgym.envs.sb3_vec import RailVecEnv

    if raw is None:
        raw = RailVecEnv(n_envs, **env_kwargs)
        raw.seed(seed)
    raw.core.set_threads(env_threads)
    venv = VecMonitor(EpisodeMetrics(raw), info_keywords=EPISODE_METRICS)
    if residual:
        from agents.registry import make_controller
        from agents.residual import ResidualVecEnv

        spec = residual_spec(residual)
        venv = ResidualVecEnv(venv, make_controller(spec.base, raw), spec, seed=seed)
    return venv


def residual_spec(residual: dict):
    """The recipe's ``residual`` entry as an :class:`agents.residual.ResidualSpec` (a bad entry: SystemExit
    with the spec's message)."""
    from agents.residual import ResidualSpec

    try:
        return ResidualSpec.from_dict(residual)
    except ValueError as e:
        raise SystemExit(str(e)) from None


def layers(venv) -> list:
    """The wrapper chain from ``venv`` down to the railgym VecEnv."""
    out = [venv]
    while hasattr(out[-1], "venv"):
        out.append(out[-1].venv)
    return out


def env_state(venv) -> dict:
    """Everything the env stack holds between steps (pickled in a checkpoint)."""
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    chain = layers(venv)
    state = {"raw": chain[-1], "wrappers": []}
    for layer in chain[:-1]:
        if isinstance(layer, VecNormalize):
            s = {"returns": layer.returns.copy()}
        elif isinstance(layer, VecMonitor):
            s = {"episode_returns": layer.episode_returns.copy(), "episode_lengths": layer.episode_lengths.copy(),
                 "episode_count": layer.episode_count}
        elif hasattr(layer, "get_wrapper_state"):
            s = layer.get_wrapper_state()
        else:
            s = None
        state["wrappers"].append((type(layer).__name__, s))
    return state


def set_env_state(venv, state: dict) -> None:
    """Restore the wrappers' state (the railgym VecEnv itself is passed to make_vec_env as ``raw``)."""
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    chain = layers(venv)[:-1]
    names = [type(layer).__name__ for layer in chain]
    saved = [n for n, _ in state["wrappers"]]
    if names != saved:
        raise SystemExit(f"--resume: the checkpoint's env wrappers {saved} differ from this run's {names}")
    for layer, (_, s) in zip(chain, state["wrappers"], strict=True):
        if isinstance(layer, VecNormalize):
            layer.returns = s["returns"]
        elif isinstance(layer, VecMonitor):
            layer.episode_returns, layer.episode_lengths = s["episode_returns"], s["episode_lengths"]
            layer.episode_count = s["episode_count"]
        elif hasattr(layer, "set_wrapper_state"):
            layer.set_wrapper_state(s)


# --- the experiment -----------------------------------------------------------------------------------
@dataclass
class Experiment:
    """One training run, set up: what :func:`learn` and :func:`save` act on."""

    run_dir: Path
    algo: str
    seed: int
    env_kwargs: dict
    residual: dict | None
    n_timesteps: int
    model: object
    env: object
    callback: object
    normalize: bool
    progress: bool = False
    resumed_from: int | None = None
    config: dict = field(default_factory=dict)
    # Callbacks a recipe asks for before RunCallback: agents.exploration.ExplorationSchedule (exploration_std),
    # agents.lagrangian.PastPeakLagrangian (past_peak_budget).
    extra_callbacks: list = field(default_factory=list)


def next_run_dir(log_folder: Path, algo: str, env_id: str) -> Path:
    base = Path(log_folder) / algo
    base.mkdir(parents=True, exist_ok=True)
    stem = env_id.replace("/", "-")
    nums = [int(m.group(1)) for p in base.iterdir() if (m := re.fullmatch(re.escape(stem) + r"_(\d+)", p.name))]
    return base / f"{stem}_{max(nums, default=0) + 1}"


def build_parser() -> argparse.ArgumentParser:
    avail = installed_algos()
    ap = argparse.ArgumentParser(prog="railgym-train", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--algo", default=None, help=f"algorithm: {', '.join(avail)} (installed; "
                    f"{', '.join(a for a in CONTRIB_ALGOS if a not in avail) or 'none'} need sb3-contrib); "
                    "default ppo")
    ap.add_argument("--recipe", default=None, help="hyperparameter entry <env>:<recipe> (ppo: residual_climb, "
                    "residual, plain, scratch, scratch_probe, scratch_memory, scratch_anneal, scratch_budget; "
                    "default: the file's first)")
    ap.add_argument("--env", default=ENV_ID)
    ap.add_argument("--env-kwargs", nargs="*", help="env options as key:value (YAML values)")
    ap.add_argument("--hyperparams", nargs="*", help="hyperparameter overrides as key:value (YAML values)")
    ap.add_argument("--hyperparams-file", type=Path, default=None,
                    help="a hyperparameter YAML of your own (default: the shipped agents/hyperparams/<algo>.yml)")
    ap.add_argument("--n-timesteps", type=float, default=None,
                    help="total env steps (default: from the YAML), rounded up to whole rollouts "
                         "(PPO: n_steps x n_envs; SAC/TD3: train_freq x n_envs); decisions with a residual "
                         "decision_period")
    ap.add_argument("--n-envs", type=int, default=None)
    ap.add_argument("--seed", type=int, default=None, help="default 0")
    ap.add_argument("--seeds", type=int, nargs="+", default=None,
                    help="train one run per seed (in parallel processes, --jobs) under one sweep folder")
    ap.add_argument("--jobs", type=int, default=1, help="with --seeds: processes at a time")
    ap.add_argument("--backend", choices=("local", "ray"), default="local",
                    help="with --seeds: local processes or Ray Tune (railgym[distributed])")
    ap.add_argument("--optimize", type=int, default=None, metavar="N_TRIALS",
                    help="Optuna hyperparameter search of N_TRIALS short runs (needs optuna)")
    ap.add_argument("--storage", default=None, help="with --optimize: Optuna storage URL (e.g. sqlite:///o.db)")
    ap.add_argument("--log-folder", default="logs")
    ap.add_argument("--run-dir", default=None, help="exact run folder (default: logs/<algo>/<env>_<n>)")
    ap.add_argument("--resume", default=None, help="run folder to continue from its newest complete checkpoint")
    ap.add_argument("--eval-freq", type=int, default=None,
                    help="evaluate at the first rollout boundary after every N env steps (0: never; default "
                         f"{RUN_DEFAULTS['eval_freq']}, or the resumed run's)")
    ap.add_argument("--eval-episodes", type=int, default=None,
                    help="validation scenarios random:100000 .. 100000 + n - 1 (default "
                         f"{RUN_DEFAULTS['eval_episodes']}, or the resumed run's)")
    ap.add_argument("--save-freq", type=int, default=None,
                    help="checkpoint at the first rollout boundary after every N env steps (default "
                         f"{RUN_DEFAULTS['save_freq']}, or the resumed run's)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--torch-threads", type=int, default=1,
                    help="torch CPU threads (default 1: the small networks gain nothing from more, and a "
                         "busy second core slows a multi-threaded learner many times)")
    ap.add_argument("--env-threads", type=int, default=1,
                    help="numba threads for the envs' compiled physics step (default 1; the same numbers on any "
                         "count; on a 2-vCPU VM 2 threads gained 10-20 %% when the other core was idle and lost a "
                         "third or more when it was busy, unless OMP_WAIT_POLICY=PASSIVE)")
    ap.add_argument("--torch-deterministic", action="store_true",
                    help="torch.use_deterministic_algorithms(True)")
    ap.add_argument("--progress", action=argparse.BooleanOptionalAction, default=True,
                    help="show a progress bar (--no-progress to hide)")
    ap.add_argument("--verbose", type=int, default=0)
    return ap


def _check(ap, args) -> None:
    if args.algo is not None and args.algo not in ALGOS:
        ap.error(f"--algo must be one of {', '.join(installed_algos())} (installed), got {args.algo!r}")
    if args.algo in CONTRIB_ALGOS and args.algo not in installed_algos():
        ap.error(f"--algo {args.algo} needs sb3-contrib, which is not installed (pip install sb3-contrib); "
                 f"installed: {', '.join(installed_algos())}")
    for name in ("n_envs", "torch_threads", "env_threads", "jobs"):
        v = getattr(args, name)
        if v is not None and v < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1, got {v}")
    if args.env_threads is not None:
        import numba

        if args.env_threads > numba.config.NUMBA_NUM_THREADS:
            ap.error(f"--env-threads must be in [1, {numba.config.NUMBA_NUM_THREADS}] (NUMBA_NUM_THREADS), got "
                     f"{args.env_threads}")
    if args.eval_freq is not None and args.eval_freq < 0:
        ap.error(f"--eval-freq must be >= 0, got {args.eval_freq}")
    if args.save_freq is not None and args.save_freq < 1:
        ap.error(f"--save-freq must be >= 1 (checkpoints are what --resume continues from), got {args.save_freq}")
    if args.eval_episodes is not None and args.eval_episodes < 1:
        ap.error(f"--eval-episodes must be >= 1, got {args.eval_episodes}")


def _write_config(run_dir: Path, cfg: dict) -> None:
    from railgym.io import write_text

    write_text(run_dir / "config.yml", yaml.safe_dump(cfg, sort_keys=False))


def _resolve_new(args) -> dict:
    algo = args.algo or "ppo"
    recipe, hp = load_hyperparams(algo, args.env, args.recipe, parse_kv(args.hyperparams, "--hyperparams"),
                                  args.hyperparams_file)
    hp["env_kwargs"] = {**dict(hp.get("env_kwargs") or {}), **parse_kv(args.env_kwargs, "--env-kwargs")}
    if args.n_envs is not None:
        hp["n_envs"] = args.n_envs
    hp.setdefault("n_envs", 8)
    if args.n_timesteps is not None:
        hp["n_timesteps"] = float(args.n_timesteps)
    hp.setdefault("n_timesteps", 1e6)
    rollout = rollout_size(algo, hp, int(hp["n_envs"]))
    return {"algo": algo, "recipe": recipe, "env": args.env, "seed": 0 if args.seed is None else args.seed,
            "hyperparams_file": str(args.hyperparams_file) if args.hyperparams_file else None,
            "n_timesteps_requested": float(hp["n_timesteps"]),
            "n_timesteps": round_timesteps(float(hp["n_timesteps"]), rollout), "rollout": rollout,
            "hyperparams": hp}


def _contradictions(args, saved: dict) -> list[str]:
    """Options given with --resume that disagree with the run's config.yml."""
    bad = []
    hp = saved["hyperparams"]
    if args.algo is not None and args.algo != saved["algo"]:
        bad.append(f"--algo {args.algo} (the run's: {saved['algo']})")
    if args.recipe is not None and args.recipe != saved.get("recipe"):
        bad.append(f"--recipe {args.recipe} (the run's: {saved.get('recipe')})")
    if args.seed is not None and args.seed != saved["seed"]:
        bad.append(f"--seed {args.seed} (the run's: {saved['seed']})")
    if args.n_envs is not None and args.n_envs != hp["n_envs"]:
        bad.append(f"--n-envs {args.n_envs} (the run's: {hp['n_envs']})")
    if args.hyperparams_file is not None and str(args.hyperparams_file) != saved.get("hyperparams_file"):
        bad.append(f"--hyperparams-file {args.hyperparams_file} (the run's: {saved.get('hyperparams_file')})")
    for k, v in parse_kv(args.env_kwargs, "--env-kwargs").items():
        if hp.get("env_kwargs", {}).get(k, object()) != v:
            bad.append(f"--env-kwargs {k}:{v!r} (the run's: {hp.get('env_kwargs', {}).get(k, 'unset')!r})")
    for k, v in parse_kv(args.hyperparams, "--hyperparams").items():
        if k in ("n_timesteps",):
            continue
        if hp.get(k, object()) != v:
            bad.append(f"--hyperparams {k}:{v!r} (the run's: {hp.get(k, 'unset')!r})")
    return bad


def read_status(run_dir: Path) -> dict:
    p = Path(run_dir) / "status.json"
    try:
        return json.loads(p.read_text())
    except (OSError, ValueError):
        return {}


def setup(args, argv_for_log: list[str] | None = None) -> Experiment | int:
    """Resolve the configuration, create or reopen the run folder, build the envs, the model and the
    callback (fresh, or from the newest complete checkpoint). Returns 0 when a resumed run is already
    complete."""
    import torch

    torch.set_num_threads(args.torch_threads)
    if args.torch_deterministic:
        torch.use_deterministic_algorithms(True)
    import railgym  # noqa: F401  (registers the env)

    if args.env != railgym.ENV_ID:
        raise SystemExit(f"--env must be {railgym.ENV_ID!r} (the only registered railgym id), got {args.env!r}")
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecNormalize

    from agents import checkpoints as ck
    from agents.monitoring import RunCallback

    ckpt = None
    if args.resume:
        run_dir = Path(args.resume)
        if not (run_dir / "config.yml").is_file():
            raise SystemExit(f"--resume: {run_dir} is not a run folder (no config.yml)")
        cfg = yaml.safe_load((run_dir / "config.yml").read_text())
        bad = _contradictions(args, cfg)
        if bad:
            raise SystemExit(f"--resume {run_dir}: refused, these options contradict the run's config.yml: "
                             f"{'; '.join(bad)}. Resume without them, or start a new run.")
        if args.n_timesteps is not None:
            target = round_timesteps(float(args.n_timesteps), cfg["rollout"])
        else:
            target = cfg["n_timesteps"]
        status = read_status(run_dir)
        done = status.get("num_timesteps") if status.get("finished") else None
        ck.clean_partial(run_dir)
        units = ck.list_checkpoints(run_dir)
        newest = units[-1][0] if units else 0
        if done is not None and target == done:
            print(f"{run_dir}: already complete ({done} steps); give a larger --n-timesteps to continue it")
            return 0
        if target < max(newest, done or 0):
            raise SystemExit(f"--resume: --n-timesteps {target} is below the run's {max(newest, done or 0)} "
                             f"steps already trained; a run is never shortened")
        if target != cfg["n_timesteps"]:
            cfg.setdefault("extended", []).append({"from": cfg["n_timesteps"], "to": target})
            cfg["n_timesteps"], cfg["n_timesteps_requested"] = target, float(args.n_timesteps)
            _write_config(run_dir, cfg)
        if units:
            ckpt = units[-1]
        else:
            print(f"{run_dir}: no complete checkpoint yet; starting the run from the beginning")
    else:
        cfg = _resolve_new(args)
        run_dir = Path(args.run_dir) if args.run_dir else next_run_dir(Path(args.log_folder), cfg["algo"], args.env)
        if (run_dir / "config.yml").exists():
            raise SystemExit(f"--run-dir {run_dir} already holds a run; continue it with --resume {run_dir}")
        run_dir.mkdir(parents=True, exist_ok=True)
        _write_config(run_dir, cfg)
        from railgym.io import write_text

        write_text(run_dir / "args.yml", yaml.safe_dump({k: (str(v) if isinstance(v, Path) else v)
                                                         for k, v in vars(args).items()}, sort_keys=False))
        argv = sys.argv if argv_for_log is None else ["train.py", *argv_for_log]
        write_text(run_dir / "command.txt", "python " + " ".join(shlex.quote(a) for a in argv) + "\n")

    run_opts = {k: getattr(args, k) if getattr(args, k) is not None else cfg.get("run", {}).get(k, v)
                for k, v in RUN_DEFAULTS.items()}
    if run_opts != cfg.get("run"):
        cfg["run"] = run_opts
        _write_config(run_dir, cfg)
    algo, seed = cfg["algo"], cfg["seed"]
    hp = dict(cfg["hyperparams"])
    env_kwargs = dict(hp.pop("env_kwargs", {}))
    n_envs = int(hp.pop("n_envs"))
    hp.pop("n_timesteps", None)
    policy = hp.pop("policy", "MlpPolicy")
    normalize = hp.pop("normalize", None)
    policy_kwargs = build_policy_kwargs(hp.pop("policy_kwargs", None))
    noise_spec = hp.pop("action_noise", None)
    residual = hp.pop("residual", None)
    exploration_std = hp.pop("exploration_std", None)
    if exploration_std is not None:
        from agents.exploration import check_spec

        exploration_std = check_spec(exploration_std)
        if algo != "ppo":
            raise SystemExit(f"exploration_std schedules PPO's Gaussian policy; --algo {algo} has its own noise "
                             f"(action_noise)")
    privileged_critic = hp.pop("privileged_critic", False)
    if not isinstance(privileged_critic, bool):
        raise SystemExit(f"privileged_critic must be true or false, got {privileged_critic!r}")
    if privileged_critic:
        if algo != "ppo" or policy != "MlpPolicy":
            raise SystemExit(f"privileged_critic trains PPO's MlpPolicy with a critic that also reads the truth "
                             f"(agents/asymmetric.py); got --algo {algo} with policy {policy}")
        env_kwargs["privileged"] = True
    past_peak_budget = hp.pop("past_peak_budget", None)
    if past_peak_budget is not None:
        from agents.lagrangian import check_spec as check_budget

        past_peak_budget = check_budget(past_peak_budget)
    past_peak_schedule = hp.pop("past_peak_schedule", None)
    if past_peak_schedule is not None:
        from agents.lagrangian import check_schedule

        past_peak_schedule = check_schedule(past_peak_schedule)
        if past_peak_budget is not None:
            raise SystemExit("give either past_peak_budget or past_peak_schedule: both set the past-peak weight")
    scenario_curriculum = hp.pop("scenario_curriculum", None)
    if scenario_curriculum is not None:
        from agents.curriculum import check_spec as check_curriculum

        scenario_curriculum = check_curriculum(scenario_curriculum)
    cls = algo_class(algo)
    n_total = int(cfg["n_timesteps"])
    if not args.resume:
        print(f"{run_dir}: {algo} ({cfg['recipe']}), seed {seed}, {n_total} steps"
              + (f" (--n-timesteps {cfg['n_timesteps_requested']:.0f} rounded up to whole rollouts of "
                 f"{cfg['rollout']} steps)" if n_total != int(cfg["n_timesteps_requested"]) else ""), flush=True)
        period = residual_spec(residual).decision_period if residual else 1
        if period > 1:
            print(f"{run_dir}: the policy decides every {period} env steps (residual decision_period): its steps, "
                  f"--n-timesteps, --eval-freq and --save-freq count decisions, {n_total * period} env steps in all",
                  flush=True)

    set_random_seed(seed)
    state = ck.load_pickle(ckpt[1] / "state.pkl") if ckpt else None
    env = make_vec_env(env_kwargs, n_envs, seed, residual, raw=state["env"]["raw"] if state else None,
                       env_threads=args.env_threads)
    if normalize:
        if ckpt:
            env = VecNormalize.load(str(ckpt[1] / "vecnormalize.pkl"), env)
        else:
            env = VecNormalize(env, **dict(normalize))
    tb = str(run_dir / "tb")
    if ckpt:
        model = cls.load(str(ckpt[1] / "model.zip"), env=env, device=args.device, tensorboard_log=tb,
                         force_reset=False)
        if (ckpt[1] / "replay_buffer.pkl").is_file():
            model.load_replay_buffer(str(ckpt[1] / "replay_buffer.pkl"))
        set_env_state(env, state["env"])
        print(f"resuming {run_dir} from checkpoint step_{ckpt[0]} at {model.num_timesteps} steps", flush=True)
    else:
        extra = {}
        if noise_spec:
            extra["action_noise"] = build_action_noise(noise_spec, env.action_space.shape[0])
        if privileged_critic:
            from agents.asymmetric import AsymmetricActorCriticPolicy, actor_columns

            names = env.unwrapped.config.obs_names
            policy = AsymmetricActorCriticPolicy
            policy_kwargs = {**policy_kwargs, "actor_columns": actor_columns(names, env.observation_space.shape[0])}
        model = cls(policy, env, seed=seed, device=args.device, verbose=args.verbose, tensorboard_log=tb,
                    policy_kwargs=policy_kwargs, **build_schedules(hp), **extra)
    callback = RunCallback(run_dir, env_kwargs, residual, first_validation=VALIDATION_FIRST, **run_opts)
    callback.model = model  # (learn() initialises it again; save() needs it when nothing is left to learn)
    if ckpt:
        callback.set_state(state["callback"], since=ckpt[0])
        ck.set_rng_state(state["rng"])
    recipe_callbacks = []
    if exploration_std is not None:
        from agents.exploration import ExplorationSchedule

        recipe_callbacks.append(ExplorationSchedule(*exploration_std, n_total))
    if past_peak_budget is not None:
        from agents.lagrangian import PastPeakLagrangian

        recipe_callbacks.append(PastPeakLagrangian(*past_peak_budget))
    if past_peak_schedule is not None:
        from agents.lagrangian import PastPeakSchedule

        recipe_callbacks.append(PastPeakSchedule(*past_peak_schedule, n_total))
    if scenario_curriculum is not None:
        from agents.curriculum import ScenarioCurriculum

        recipe_callbacks.append(ScenarioCurriculum(env, *scenario_curriculum, n_total))
    return Experiment(run_dir, algo, seed, env_kwargs, residual, n_total, model, env, callback, bool(normalize),
                      progress=args.progress, resumed_from=ckpt[0] if ckpt else None, config=cfg,
                      extra_callbacks=recipe_callbacks)


def learn(exp: Experiment) -> None:
    """Train up to ``exp.n_timesteps`` (a whole number of rollouts: stops exactly there)."""
    remaining = exp.n_timesteps - exp.model.num_timesteps
    if remaining > 0:
        from railgym.envs.readhesion import compile_kernels

        compile_kernels()  # before the progress bar starts: its rate and ETA then count training, not compiling
        from stable_baselines3.common.callbacks import CallbackList

        callback = CallbackList([*exp.extra_callbacks, exp.callback]) if exp.extra_callbacks else exp.callback
        exp.model.learn(total_timesteps=remaining, callback=callback, progress_bar=exp.progress,
                        reset_num_timesteps=exp.resumed_from is None, tb_log_name="run")


def save(exp: Experiment) -> Path:
    """The final checkpoint unit, then final_model.zip, vecnormalize.pkl, policy.json and, last, status.json."""
    from agents import checkpoints as ck
    from railgym.io import write_text

    cb = exp.callback
    cb.finish()
    steps = int(exp.model.num_timesteps)
    unit = ck.checkpoint_path(exp.run_dir, steps)
    ck.atomic_copy(unit / "model.zip", exp.run_dir / "final_model.zip")
    if exp.normalize:
        ck.atomic_copy(unit / "vecnormalize.pkl", exp.run_dir / "vecnormalize.pkl")
    # What evaluate.py needs to rebuild the controller: the algorithm, the env options, the residual base.
    write_text(exp.run_dir / "policy.json", json.dumps({"algo": exp.algo, "env_kwargs": exp.env_kwargs,
                                                        "residual": exp.residual}, indent=2))
    write_text(exp.run_dir / "status.json", json.dumps({"finished": True, "num_timesteps": steps}) + "\n")
    print(f"saved {exp.run_dir / 'final_model.zip'} after {steps} steps", flush=True)
    return exp.run_dir / "final_model.zip"


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    _check(ap, args)
    if args.seeds is not None or args.optimize is not None:
        from agents import sweep

        if args.resume:
            ap.error("--seeds/--optimize cannot be combined with --resume (resume each seed's run folder)")
        if args.seeds is not None and args.seed is not None:
            ap.error("give either --seed or --seeds")
        return sweep.main(args, sys.argv[1:] if argv is None else list(argv))
    exp = setup(args, argv_for_log=None if argv is None else list(argv))
    if isinstance(exp, int):
        return exp
    learn(exp)
    save(exp)
    return 0


if __name__ == "__main__":
    sys.exit(main())
