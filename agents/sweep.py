"""Many runs of one configuration: seeds in parallel processes or on Ray Tune, and an Optuna search.

    railgym-train --seeds 0 1 2 3 4 --jobs 2                 # <log-folder>/<algo>/<env>_<n>/seed_<s>/
    railgym-train --seeds 0 1 2 3 4 --backend ray            # one Ray Tune trial per seed (railgym[distributed])
    railgym-train --optimize 20 --storage sqlite:///ppo.db --n-timesteps 2e5   # Optuna (pip install optuna)

Each seed is an ordinary train.py run in its own folder (same options, ``--seed s``): a seed trains the
same model whether it runs alone, next to others, or on Ray. Running the same sweep command again
resumes the seeds that did not finish (``--resume`` of their folders) and reports finished ones as
complete. ``sweep.json`` lists every seed's exit code and last evaluation.

``--optimize N`` runs N trials of Optuna's TPE sampler (seeded by ``--seed``), each a short run with
sampled ``learning_rate``, ``n_epochs``, ``gae_lambda`` and ``clip_range`` (PPO), ``learning_rate`` and
``delta_std`` (ARS) or ``learning_rate``, ``tau`` and ``batch_size`` (SAC/TD3), scored by the mean reward
of its last evaluation on the validation scenarios; ``--storage`` keeps the study (Optuna's own storage)
so that a search can be continued.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import traceback
from multiprocessing import get_context
from pathlib import Path

import numpy as np

# Options of the sweep itself (name -> number of values; None: one or more) removed from each run's argv.
_SWEEP_OPTS = {"--seeds": None, "--jobs": 1, "--backend": 1, "--run-dir": 1, "--optimize": 1, "--storage": 1,
               "--seed": 1}


def strip_options(argv: list[str], drop: dict = _SWEEP_OPTS) -> list[str]:
    """``argv`` without the sweep's own options and their values."""
    out, i = [], 0
    while i < len(argv):
        tok = argv[i]
        name = tok.split("=", 1)[0]
        if name in drop:
            i += 1
            if "=" not in tok:
                n = drop[name]
                if n is None:
                    while i < len(argv) and not argv[i].startswith("--"):
                        i += 1
                else:
                    i += n
            continue
        out.append(tok)
        i += 1
    return out


def _absolute(argv: list[str]) -> list[str]:
    """Paths made absolute (Ray runs trials in their own working folders)."""
    out = list(argv)
    for i, tok in enumerate(out[:-1]):
        if tok in ("--hyperparams-file", "--log-folder"):
            out[i + 1] = str(Path(out[i + 1]).resolve())
    return out


def seed_argv(base: list[str], seed: int, run_dir: Path) -> list[str]:
    if (run_dir / "config.yml").is_file():
        return ["--resume", str(run_dir), "--seed", str(seed), *strip_options(base, {**_SWEEP_OPTS,
                                                                                      "--log-folder": 1})]
    return [*base, "--seed", str(seed), "--run-dir", str(run_dir)]


def _run_one(argv: list[str]) -> int:
    from agents.training import main

    try:
        return int(main(argv))
    except SystemExit as e:  # a usage error in one run must not hide the others' results
        print(e, file=sys.stderr)
        return e.code if isinstance(e.code, int) else 1
    except Exception:  # nor a crash: the seed's exit code says it failed, the others train on
        traceback.print_exc()
        return 1


def _last_eval(run_dir: Path) -> dict | None:
    p = run_dir / "evaluations.npz"
    if not p.is_file():
        return None
    ev = np.load(p)
    if not ev["timesteps"].size:
        return None
    return {"timesteps": int(ev["timesteps"][-1]), "mean_reward": float(np.mean(ev["results"][-1])),
            "utilisation": float(np.mean(ev["utilisation"][-1])),
            "time_past_peak_frac": float(np.mean(ev["time_past_peak_frac"][-1]))}


def _exit_on_sigterm(signum, frame):
    raise SystemExit(128 + signum)


def run_local(argvs: list[list[str]], jobs: int) -> list[int]:
    """Each run's exit code, ``jobs`` runs at a time in spawned processes.

    A sweep stopped by SIGTERM (``kill``) or Ctrl-C stops its running seeds with it: their processes are
    terminated, and the seeds resume from their last checkpoints when the same command runs again."""
    if jobs == 1:
        return [_run_one(a) for a in argvs]
    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _exit_on_sigterm) if in_main else None
    pool = get_context("spawn").Pool(processes=jobs, maxtasksperchild=1)
    try:
        codes = pool.map(_run_one, argvs, chunksize=1)
        pool.close()
        return codes
    except BaseException:
        pool.terminate()
        raise
    finally:
        pool.join()
        if in_main and previous is not None:  # None: a handler not set from Python, which cannot be restored
            signal.signal(signal.SIGTERM, previous)


def run_ray(argvs: list[list[str]], jobs: int, storage: Path) -> list[int]:
    try:
        import ray
        from ray import tune
    except ImportError:
        raise SystemExit("--backend ray needs Ray Tune: pip install 'railgym[distributed]'") from None
    root = str(Path(__file__).resolve().parents[1])
    if not ray.is_initialized():
        path = os.pathsep.join([root, os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)
        ray.init(runtime_env={"env_vars": {"PYTHONPATH": path}}, include_dashboard=False, log_to_driver=True)

    def trainable(config):
        return {"rc": _run_one(config["argv"])}

    tuner = tune.Tuner(tune.with_resources(trainable, {"cpu": 1}),
                       param_space={"argv": tune.grid_search(argvs)},
                       tune_config=tune.TuneConfig(max_concurrent_trials=jobs),
                       run_config=tune.RunConfig(storage_path=str(storage.resolve()), name="seeds", verbose=0))
    results = tuner.fit()
    by_argv = {tuple(r.config["argv"]): int(r.metrics.get("rc", 1)) if r.metrics else 1 for r in results}
    return [by_argv.get(tuple(a), 1) for a in argvs]


def run_seeds(args, argv: list[str]) -> int:
    from agents.training import ENV_ID, next_run_dir
    from railgym.io import write_text

    seeds = list(dict.fromkeys(args.seeds))
    algo = args.algo or "ppo"
    sweep_dir = Path(args.run_dir) if args.run_dir else next_run_dir(Path(args.log_folder), algo, args.env or ENV_ID)
    sweep_dir = sweep_dir.resolve()
    sweep_dir.mkdir(parents=True, exist_ok=True)
    base = _absolute(strip_options(argv))
    if args.jobs > 1 and "--no-progress" not in base:
        base.append("--no-progress")  # parallel progress bars would overwrite each other
    argvs = [seed_argv(base, s, sweep_dir / f"seed_{s}") for s in seeds]
    print(f"{sweep_dir}: seeds {' '.join(map(str, seeds))} ({args.backend}, {args.jobs} at a time)", flush=True)
    if args.backend == "ray":
        codes = run_ray(argvs, args.jobs, sweep_dir / "ray")
    else:
        codes = run_local(argvs, args.jobs)
    summary = {"seeds": {str(s): {"run_dir": str(sweep_dir / f"seed_{s}"), "returncode": c,
                                  "last_evaluation": _last_eval(sweep_dir / f"seed_{s}")}
                         for s, c in zip(seeds, codes, strict=True)},
               "command": "railgym-train " + " ".join(argv)}
    write_text(sweep_dir / "sweep.json", json.dumps(summary, indent=2) + "\n")
    for s, c in zip(seeds, codes, strict=True):
        ev = summary["seeds"][str(s)]["last_evaluation"]
        score = (f"utilisation {ev['utilisation']:.4f}, past the peak {100 * ev['time_past_peak_frac']:.2f} % at "
                 f"{ev['timesteps']} steps") if ev else "no evaluation"
        print(f"seed {s}: {'ok' if c == 0 else f'failed (exit code {c})'}; {score}")
    return 0 if all(c == 0 for c in codes) else 1


def _sample(trial, algo: str) -> list[str]:
    if algo in ("ppo", "recurrent_ppo"):
        lr = trial.suggest_float("learning_rate", 1e-5, 1e-3, log=True)
        return [f"learning_rate:{lr!r}", f"n_epochs:{trial.suggest_int('n_epochs', 3, 10)}",
                f"gae_lambda:{trial.suggest_float('gae_lambda', 0.9, 0.99)!r}",
                f"clip_range:{trial.suggest_float('clip_range', 0.1, 0.3)!r}"]
    if algo == "ars":
        return [f"learning_rate:{trial.suggest_float('learning_rate', 0.005, 0.2, log=True)!r}",
                f"delta_std:{trial.suggest_float('delta_std', 0.01, 0.1, log=True)!r}"]
    lr = trial.suggest_float("learning_rate", 1e-5, 1e-3, log=True)
    return [f"learning_rate:{lr!r}", f"tau:{trial.suggest_float('tau', 0.001, 0.05, log=True)!r}",
            f"batch_size:{trial.suggest_categorical('batch_size', [64, 128, 256])}"]


def run_optimize(args, argv: list[str]) -> int:
    try:
        import optuna
    except ImportError:
        raise SystemExit("--optimize needs Optuna: pip install optuna") from None
    from agents.training import ENV_ID, next_run_dir

    if args.optimize < 1:
        raise SystemExit(f"--optimize must be >= 1 trials, got {args.optimize}")
    algo = args.algo or "ppo"
    study_dir = Path(args.run_dir) if args.run_dir else next_run_dir(Path(args.log_folder), algo, args.env or ENV_ID)
    study_dir = study_dir.resolve()
    study_dir.mkdir(parents=True, exist_ok=True)
    base = strip_options(argv, {**_SWEEP_OPTS, "--hyperparams": None})
    given = []
    if args.hyperparams:
        given = list(args.hyperparams)
    seed = 0 if args.seed is None else args.seed
    if args.eval_freq == 0:
        raise SystemExit("--optimize scores trials by their evaluations: --eval-freq must be > 0")

    def objective(trial) -> float:
        run_dir = study_dir / f"trial_{trial.number}"
        rc = _run_one([*base, "--seed", str(seed), "--run-dir", str(run_dir), "--no-progress",
                       "--hyperparams", *given, *_sample(trial, algo)])
        ev = _last_eval(run_dir)
        if rc != 0 or ev is None:
            raise optuna.TrialPruned(f"trial {trial.number}: exit code {rc}, no evaluation")
        trial.set_user_attr("utilisation", ev["utilisation"])
        trial.set_user_attr("time_past_peak_frac", ev["time_past_peak_frac"])
        return ev["mean_reward"]

    study = optuna.create_study(study_name=study_dir.name, storage=args.storage, direction="maximize",
                                load_if_exists=True, sampler=optuna.samplers.TPESampler(seed=seed))
    study.optimize(objective, n_trials=args.optimize)
    best = study.best_trial
    print(f"best trial {best.number}: mean reward {best.value:.2f}, {best.params}")
    return 0


def main(args, argv: list[str]) -> int:
    if args.optimize is not None:
        return run_optimize(args, argv)
    return run_seeds(args, argv)
