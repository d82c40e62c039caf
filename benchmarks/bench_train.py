"""End-to-end training throughput: PPO on railgym with the shipped configuration (env + learner).

    python benchmarks/bench_train.py                     # writes benchmarks/results/train.json
    python benchmarks/bench_train.py --rollouts 4 --torch-threads 2
    python benchmarks/bench_train.py --n-envs 8 --n-steps 1024 --out benchmarks/results/train_8x1024.json
    python benchmarks/bench_train.py --env-threads 2 --out benchmarks/results/train_env2.json
    OMP_WAIT_POLICY=PASSIVE python benchmarks/bench_train.py --env-threads 2 --out OUT   # threads that sleep

Trains the shipped recipe (agents/hyperparams/ppo.yml, its first entry ``residual_climb``: 16 envs,
rollouts of 512 x 16 steps, 5 epochs of minibatches of 256, the sensorless PI as base) for ``--rollouts``
rollouts after one warm-up rollout (numba kernels and torch warm), and reports env steps per wall second
including the policy updates: once as it is ("quiet"), and once with another process spinning on a CPU core ("loaded"; a
Python busy loop, as a second training job or a test run would). ``--n-envs`` and ``--n-steps`` (default:
the recipe's) measure the same recipe with another rollout shape (8 x 1024 and 32 x 256 keep the 8192
steps per rollout, so the batch and the updates per env step stay the same); ``--env-threads 2`` steps
the envs' physics on two numba threads (train.py's option of that name; with ``OMP_WAIT_POLICY=PASSIVE``
numba's OpenMP threads sleep between steps instead of spinning, which the json records). Each run is split, per rollout,
into the env stack's steps (the physics, the PI base, the residual composition, VecNormalize), the rest of
SB3's rollout loop (the policy's forward pass, the rollout buffer) and the PPO update; the learner's two
parts alone bound what any env could reach ("learner_only_steps_per_s"). Wall-clock figures depend
on the machine and on whatever else runs on it: the json records the CPU count with the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from machine import cpu_model

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def recipe_shape() -> tuple[int, int]:
    """``(n_envs, n_steps)`` of the shipped PPO recipe (agents/hyperparams/ppo.yml, its first entry)."""
    from agents import training

    _, hp = training.load_hyperparams("ppo", "railgym/ReAdhesion-v0", None, {})
    return int(hp["n_envs"]), int(hp["n_steps"])


def measure(rollouts: int, torch_threads: int, tmp: Path, tag: str, n_envs: int, n_steps: int,
            env_threads: int = 1) -> dict:
    from agents import training

    rollout = n_steps * n_envs
    args = training.build_parser().parse_args([
        "--run-dir", str(tmp / tag), "--n-timesteps", str(rollout * (rollouts + 1)), "--eval-freq", "0",
        "--save-freq", str(10 * rollout * (rollouts + 1)), "--no-progress", "--torch-threads", str(torch_threads),
        "--env-threads", str(env_threads), "--n-envs", str(n_envs), "--hyperparams", f"n_steps:{n_steps}"])
    exp = training.setup(args)
    warm = rollout
    model = exp.model
    model.learn(total_timesteps=warm, progress_bar=False, reset_num_timesteps=True)  # warm-up rollout + update
    split = {"env": 0.0, "collect": 0.0, "update": 0.0}
    timed(model.env, "step", split, "env")  # the env stack, VecNormalize included
    timed(model, "collect_rollouts", split, "collect")
    timed(model, "train", split, "update")
    t0 = time.perf_counter()
    c0 = time.process_time()
    model.learn(total_timesteps=rollout * rollouts, progress_bar=False, reset_num_timesteps=False)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    steps = rollout * rollouts
    per_rollout = {"env": split["env"] / rollouts, "rollout_loop": (split["collect"] - split["env"]) / rollouts,
                   "update": split["update"] / rollouts}
    learner = per_rollout["rollout_loop"] + per_rollout["update"]
    return {"env_steps": steps, "wall_s": round(wall, 3), "cpu_s": round(cpu, 3),
            "steps_per_s": round(steps / wall, 1),
            "s_per_rollout": {k: round(v, 3) for k, v in per_rollout.items()},
            "learner_only_steps_per_s": round(rollout / learner, 1)}


def timed(obj, name: str, acc: dict, key: str) -> None:
    """Wrap ``obj.name`` (on the instance) to add its wall time to ``acc[key]``."""
    f = getattr(obj, name)

    def wrapper(*a, **kw):
        t0 = time.perf_counter()
        try:
            return f(*a, **kw)
        finally:
            acc[key] += time.perf_counter() - t0

    setattr(obj, name, wrapper)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rollouts", type=int, default=6,
                    help="timed rollouts of n_envs x n_steps env steps (after a warm-up one)")
    ap.add_argument("--torch-threads", type=int, default=1)
    ap.add_argument("--env-threads", type=int, default=1, help="numba threads of the envs' physics step")
    n_envs, n_steps = recipe_shape()
    ap.add_argument("--n-envs", type=int, default=n_envs, help=f"envs per rollout (the recipe's: {n_envs})")
    ap.add_argument("--n-steps", type=int, default=n_steps, help=f"steps per env per rollout (the recipe's: {n_steps})")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "train.json")
    args = ap.parse_args(argv)
    if args.rollouts < 1:
        ap.error(f"--rollouts must be >= 1, got {args.rollouts}")
    if args.torch_threads < 1:
        ap.error(f"--torch-threads must be >= 1, got {args.torch_threads}")
    if args.env_threads < 1:
        ap.error(f"--env-threads must be >= 1, got {args.env_threads}")
    if args.n_envs < 1 or args.n_steps < 2:
        ap.error(f"--n-envs must be >= 1 and --n-steps >= 2, got {args.n_envs} and {args.n_steps}")
    with tempfile.TemporaryDirectory() as tmp:
        shape = {"n_envs": args.n_envs, "n_steps": args.n_steps, "env_threads": args.env_threads}
        quiet = measure(args.rollouts, args.torch_threads, Path(tmp), "quiet", **shape)
        split = quiet["s_per_rollout"]
        print(f"quiet:  {quiet['steps_per_s']:.0f} env steps/s ({quiet['env_steps']} steps in "
              f"{quiet['wall_s']:.1f} s); per rollout of {args.n_envs * args.n_steps} steps: env {split['env']:.2f} s, "
              f"SB3's rollout loop {split['rollout_loop']:.2f} s, update {split['update']:.2f} s (the learner alone: "
              f"{quiet['learner_only_steps_per_s']:.0f} env steps/s)", flush=True)
        busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
        try:
            loaded = measure(args.rollouts, args.torch_threads, Path(tmp), "loaded", **shape)
        finally:
            busy.kill()
            busy.wait()
        print(f"loaded: {loaded['steps_per_s']:.0f} env steps/s ({loaded['env_steps']} steps in "
              f"{loaded['wall_s']:.1f} s), quiet / loaded = {quiet['steps_per_s'] / loaded['steps_per_s']:.2f}")
    wait = os.environ.get("OMP_WAIT_POLICY")
    prefix = f"OMP_WAIT_POLICY={wait} " if wait else ""
    result = {"what": f"PPO, shipped residual_climb recipe ({args.n_envs} envs, n_steps {args.n_steps}, 5 epochs, "
                      "batch 256), env + learner",
              "torch_threads": args.torch_threads, "env_threads": args.env_threads, "cpus": os.cpu_count(),
              "machine": cpu_model(), "omp_wait_policy": wait,
              "quiet": quiet, "loaded": loaded,
              "quiet_over_loaded": round(quiet["steps_per_s"] / loaded["steps_per_s"], 2),
              "command": prefix + "python benchmarks/bench_train.py "
              + " ".join(argv if argv is not None else sys.argv[1:])}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
