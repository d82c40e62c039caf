#!/usr/bin/env python
"""Speed of ReAdhesion-v0: simulated seconds per wall second and steps per second.

    python benchmarks/bench_env.py [--steps 3000] [--out benchmarks/results/env.json]

Measured after a warm-up (numba compilation excluded), constant action 0.4 on the `dry` scenario with no
termination, control_period 0.01 s: the single env through ``gym.make`` (with Gymnasium's wrappers) and
unwrapped, for each estimator; the native vector env and the SB3 VecEnv adapter for N = 2, 4, 8 and 32 in
aggregate (serial and ``parallel=True``). In the same run, for comparison, gym-electric-motor's
``Cont-TC-SCIM-v0`` (a squirrel-cage induction motor with continuous current control, 0.1 ms per step,
constant action 0.1) when it is installed (``pip install gym-electric-motor==3.0.3``: a benchmark-only
requirement; without it the row is skipped with a message). Prints a markdown table (with the process CPU
time per env step, which other load on the machine inflates less than the wall time) and writes JSON.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import os
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
from machine import cpu_model

import railgym
from railgym.envs.readhesion import ReAdhesionEnv
from railgym.envs.sb3_vec import RailVecEnv
from railgym.envs.vector import ReAdhesionVectorEnv

OPTS = {"scenario": "dry", "max_creepage": None, "control_period": 0.01}


def time_single(env, steps: int, a=None) -> tuple[float, float]:
    """(wall s, CPU s) of ``steps`` steps with the constant action ``a`` (default 0.4), after a warm-up."""
    a = np.array([0.4], dtype=np.float32) if a is None else a
    env.reset(seed=0)
    for _ in range(50):
        env.step(a)
    env.reset(seed=1)
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return time.perf_counter() - t0, time.process_time() - c0


def time_vector(venv, n: int, steps: int, sb3: bool) -> float:
    a = np.full((n, 1), 0.4, dtype=np.float32)
    if sb3:
        venv.seed(0)
        venv.reset()
        for _ in range(20):
            venv.step(a)
    else:
        venv.reset(seed=0)
        for _ in range(20):
            venv.step(a)
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        venv.step(a)
    return time.perf_counter() - t0, time.process_time() - c0


def time_gem(steps: int) -> dict | None:
    """gym-electric-motor's Cont-TC-SCIM-v0 under the same loop, or None when it is not installed."""
    try:
        import gym_electric_motor as gem
    except ImportError:
        print("gym-electric-motor is not installed (pip install gym-electric-motor==3.0.3): its row is skipped")
        return None
    env = gem.make("Cont-TC-SCIM-v0")
    tau = float(env.unwrapped.physical_system.tau)
    wall, cpu = time_single(env, steps, np.full(env.action_space.shape, 0.1, dtype=np.float32))
    version = importlib.metadata.version("gym-electric-motor")
    return {"what": f"gym-electric-motor {version} Cont-TC-SCIM-v0 (tau = {tau:g} s)", "envs": 1,
            "steps_per_s": steps / wall, "sim_s_per_wall_s": steps * tau / wall, "cpu_us_per_step": 1e6 * cpu / steps}


BIAS_DISCRETISATIONS = ("euler", "rk4", "rk4x2", "rk4x4", "adaptive")
BIAS_REFERENCE = "rk4x16"


def estimator_bias() -> list[dict]:
    """The env estimator's load-torque bias per discretisation (``--estimator-bias``): mean estimated minus
    mean true T_L over the second of a 2 s run (steps 100-199) on the traction preset, from a standstill
    start to top speed on dry rail (action 0.3-0.5) and in runaway slip on very low rail (action 1.0, no
    termination). Each bias is also given against the 16-substep prediction's (the discretisation error:
    what remains at 16 substeps is not the discretisation's, it is the same at 4, 8 and 16), in % of the
    true torque and of the rated torque (3,600 N m)."""
    from railgym.physics.rail import RailSchedule
    from railgym.scenarios import Scenario

    cases = {"standstill 0.2 m/s": ("dry", 0.2, 0.5), "dry 10 m/s": ("dry", 10.0, 0.3),
             "dry 20 m/s": ("dry", 20.0, 0.3), "dry 30 m/s": ("dry", 30.0, 0.3),
             "top speed 40 m/s": ("dry", 40.0, 0.3), "runaway slip 10 m/s": ("very_low", 10.0, 1.0),
             "runaway slip 40 m/s": ("very_low", 40.0, 1.0)}
    rows = []
    for name, (rail, speed, a) in cases.items():
        ref = None
        for disc in (BIAS_REFERENCE, *BIAS_DISCRETISATIONS):
            scen = Scenario(name=name, schedule=RailSchedule.constant(rail), initial_speed=speed, duration=2.0)
            env = ReAdhesionEnv(scenario=scen, discretisation=disc, max_creepage=None)
            env.reset(seed=0)
            rated = env.nameplate.torque_limit
            est, true = [], []
            c0 = 0.0
            for k in range(200):
                if k == 100:
                    c0 = time.process_time()
                _, _, _, _, info = env.step(np.array([a], dtype=np.float32))
                if k >= 100:
                    est.append(info["load_torque_est_nm"])
                    true.append(info["load_torque_nm"])
            t_true, t_est = float(np.mean(true)), float(np.mean(est))
            if ref is None:
                ref = t_est
            rows.append({"discretisation": disc, "case": name, "t_l_true_nm": t_true, "t_l_est_nm": t_est,
                         "bias_percent": 100.0 * (t_est - t_true) / abs(t_true),
                         "disc_error_nm": t_est - ref, "disc_error_percent": 100.0 * (t_est - ref) / abs(t_true),
                         "disc_error_percent_rated": 100.0 * (t_est - ref) / rated,
                         "cpu_us_per_step": 1e6 * (time.process_time() - c0) / 100})
    print("| case | discretisation | T_L true [N m] | T_L estimated [N m] | bias | against 16 substeps "
          "[N m] | [% of T_L] | CPU us per step |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['case']} | {r['discretisation']} | {r['t_l_true_nm']:.1f} | {r['t_l_est_nm']:.2f} | "
              f"{r['bias_percent']:+.2f} % | {r['disc_error_nm']:+.3f} | {r['disc_error_percent']:+.2f} % | "
              f"{r['cpu_us_per_step']:.0f} |")
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--out", default="benchmarks/results/env.json")
    ap.add_argument("--estimator-bias", action="store_true",
                    help="instead: the estimator's load-torque bias per discretisation (standstill, top speed, "
                         "runaway slip)")
    args = ap.parse_args(argv)
    if args.estimator_bias:
        estimator_bias()
        return 0
    dt = OPTS["control_period"]
    rows = []
    for est in ("ekf", "ukf", "oracle"):
        for wrapped in (True, False):
            env = gym.make(railgym.ENV_ID, estimator=est, **OPTS) if wrapped else ReAdhesionEnv(estimator=est, **OPTS)
            wall, cpu = time_single(env, args.steps)
            rows.append({"what": f"single env, {est}, {'gym.make' if wrapped else 'unwrapped'}", "envs": 1,
                         "steps_per_s": args.steps / wall, "sim_s_per_wall_s": args.steps * dt / wall,
                         "cpu_us_per_step": 1e6 * cpu / args.steps})
    gem_row = time_gem(args.steps)
    if gem_row is not None:
        rows.append(gem_row)
    for n in (2, 4, 8, 32):
        steps = max(args.steps // n, 50)
        for kind, par in (("vector env", False), ("vector env", True), ("SB3 VecEnv", False)):
            sb3 = kind == "SB3 VecEnv"
            venv = (RailVecEnv(n, parallel=par, **OPTS) if sb3
                    else ReAdhesionVectorEnv(num_envs=n, parallel=par, **OPTS))
            wall, cpu = time_vector(venv, n, steps, sb3)
            rows.append({"what": f"{kind}, ekf, N = {n}{', parallel' if par else ''}", "envs": n,
                         "steps_per_s": n * steps / wall, "sim_s_per_wall_s": n * steps * dt / wall,
                         "cpu_us_per_step": 1e6 * cpu / (n * steps)})
    print("| configuration | env steps/s | simulated s per wall s | CPU us per env step |")
    print("|---|---|---|---|")
    for r in rows:
        print(f"| {r['what']} | {r['steps_per_s']:,.0f} | {r['sim_s_per_wall_s']:.2f} | {r['cpu_us_per_step']:.0f} |")
    ratio = None
    if gem_row is not None:
        ours = next(r for r in rows if r["what"] == "single env, ekf, gym.make")
        ratio = ours["sim_s_per_wall_s"] / gem_row["sim_s_per_wall_s"]
        print(f"\nsingle env (EKF, gym.make) / gym-electric-motor, simulated s per wall s: {ratio:,.0f}x")
    print(f"load average (1 min) at the end: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    meta = {"machine": cpu_model(), "cpus": os.cpu_count(),
            "load_average_1min": os.getloadavg()[0], "command": "python benchmarks/bench_env.py",
            "numba_threads": int(__import__("numba").config.NUMBA_NUM_THREADS), "control_period_s": dt,
            "ratio_to_gym_electric_motor": ratio}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"meta": meta, "rows": rows}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
