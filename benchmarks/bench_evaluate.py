#!/usr/bin/env python
"""Speed of the benchmark's episodes: one at a time on a single env against batched on one vector env.

    python benchmarks/bench_evaluate.py [--alone 3] [--batch 32] [--out benchmarks/results/evaluate.json]

For every registry controller, on the benchmark's env settings (``railgym.experiments.benchmark.BASE_ENV``
plus the controller's own options) and the held-out scenarios random:0, 1, ... (seed 0, 30 s each): the
wall time per episode of ``--alone`` episodes run one after another (``railgym.evaluation.run_episode``)
and of ``--batch`` episodes run in lockstep (``railgym.evaluation.run_episodes``), in one process with
one torch thread, after a warm-up episode (numba compilation excluded). The two give the same records bit
for bit (tests/experiments/test_batched_episodes.py); this script checks it on the episodes both ran.
Prints a markdown table and writes JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np
from machine import cpu_model


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--alone", type=int, default=3, help="episodes run one at a time per controller")
    ap.add_argument("--batch", type=int, default=32, help="episodes in the batch per controller")
    ap.add_argument("--controllers", nargs="+", default=None)
    ap.add_argument("--out", default="benchmarks/results/evaluate.json")
    args = ap.parse_args(argv)
    if args.alone < 1 or args.batch < 1:
        ap.error("--alone and --batch must be >= 1")

    import torch

    torch.set_num_threads(1)
    from agents.registry import controller_names, factory
    from railgym.envs.readhesion import ReAdhesionEnv
    from railgym.envs.vector import ReAdhesionVectorEnv
    from railgym.evaluation import run_episode, run_episodes
    from railgym.experiments.benchmark import BASE_ENV
    from railgym.io import write_json
    from railgym.scenarios import random_scenario

    names = args.controllers or list(controller_names())
    rows = []
    print(f"| controller | alone [s/episode] | batch of {args.batch} [s/episode] | speed-up |")
    print("|---|---|---|---|")
    for name in names:
        f = factory(name)
        kw = {**BASE_ENV, **dict(f.env_kwargs)}
        env = ReAdhesionEnv(**kw)
        controller = f(env)
        run_episode(controller, env, seed=0, scenario=random_scenario(0), max_steps=20)  # warm-up
        scen = [random_scenario(k) for k in range(max(args.alone, args.batch))]
        t0 = time.perf_counter()
        alone = [run_episode(controller, env, seed=0, scenario=scen[k]) for k in range(args.alone)]
        t_alone = (time.perf_counter() - t0) / args.alone
        venv = ReAdhesionVectorEnv(num_envs=args.batch, **kw)
        t0 = time.perf_counter()
        batch = run_episodes(controller, venv, [0] * args.batch, scen[:args.batch])
        t_batch = (time.perf_counter() - t0) / args.batch
        k = min(args.alone, args.batch)
        same = json.dumps([e.record for e in alone[:k]]) == json.dumps([e.record for e in batch[:k]])
        same = same and all(np.array_equal(a.trace[key], b.trace[key])
                            for a, b in zip(alone[:k], batch[:k], strict=True) for key in a.trace)
        rows.append({"controller": name, "alone_s_per_episode": t_alone, "batch_s_per_episode": t_batch,
                     "speed_up": t_alone / t_batch, "records_equal": bool(same)})
        print(f"| {name} | {t_alone:.2f} | {t_batch:.3f} | {t_alone / t_batch:.1f}x |"
              + ("" if same else " (records differ)"), flush=True)
    print(f"load average (1 min) at the end: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    meta = {"machine": cpu_model(), "cpus": os.cpu_count(),
            "load_average_1min": os.getloadavg()[0], "command": "python benchmarks/bench_evaluate.py",
            "alone": args.alone, "batch": args.batch, "episode_s": 30.0}
    write_json(args.out, {"meta": meta, "rows": rows})
    return 0 if all(r["records_equal"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
