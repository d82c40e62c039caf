#!/usr/bin/env python
"""Write tests/data/pinned_trajectories.npz: reference trajectories of the env, the vector env, the Simulator
and the low-speed experiment, which tests/envs/test_pinned_trajectories.py compares against bit for bit.

    python tests/data/make_pinned.py

Regenerate it only for a deliberate change of behaviour (and say so in the commit): the file guards
refactorings of the compiled step against any change of the numbers.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

OUT = Path(__file__).with_name("pinned_trajectories.npz")
STEPS = 300


def action(k: int) -> np.ndarray:
    """A deterministic, varying action (crosses the clipping bound now and then)."""
    return np.array([0.55 + 0.5 * np.sin(0.07 * k) + 0.2 * np.sin(0.31 * k)], dtype=np.float32)


def single_env_run(prefix: str, steps: int = STEPS, **options) -> dict[str, np.ndarray]:
    from railgym.envs.readhesion import ReAdhesionEnv

    env = ReAdhesionEnv(**options)
    obs, _ = env.reset(seed=7)
    rows, obs_l, rew, done, cond = [], [obs], [], [], []
    keys = None
    for k in range(steps):
        obs, r, term, trunc, info = env.step(action(k))
        if keys is None:
            keys = sorted(n for n, v in info.items() if isinstance(v, (float, int, bool)))
            keys += sorted(f"reward_terms.{n}" for n in info["reward_terms"])
        flat = {**info, **{f"reward_terms.{n}": v for n, v in info["reward_terms"].items()}}
        rows.append([float(flat[n]) for n in keys])
        obs_l.append(obs)
        rew.append(r)
        done.append([term, trunc])
        cond.append(info["condition"])
        if term or trunc:
            obs, _ = env.reset()
            obs_l.append(obs)
    return {f"{prefix}/obs": np.array(obs_l), f"{prefix}/reward": np.array(rew), f"{prefix}/done": np.array(done),
            f"{prefix}/info": np.array(rows), f"{prefix}/info_keys": np.array(keys),
            f"{prefix}/condition": np.array(cond)}


def vector_env_run(prefix: str, n: int = 3, steps: int = STEPS) -> dict[str, np.ndarray]:
    from railgym.envs.vector import ReAdhesionVectorEnv

    venv = ReAdhesionVectorEnv(num_envs=n, scenario="random", max_creepage=0.2, discretisation="rk4")
    obs, _ = venv.reset(seed=21)
    obs_l, rew, done, creep = [obs], [], [], []
    for k in range(steps):
        a = np.stack([action(k + 40 * i) for i in range(n)])
        obs, r, term, trunc, info = venv.step(a)
        obs_l.append(obs)
        rew.append(r)
        done.append(np.stack([term, trunc], axis=1))
        creep.append(np.stack([info["creepage"], info["adhesion_force_mean_n"], info["load_torque_est_nm"]], 1))
    return {f"{prefix}/obs": np.array(obs_l), f"{prefix}/reward": np.array(rew), f"{prefix}/done": np.array(done),
            f"{prefix}/info": np.array(creep)}


def simulator_run(prefix: str) -> dict[str, np.ndarray]:
    from railgym.physics.simulation import LOG_COLUMNS, Simulator
    from railgym.presets import get_preset
    from railgym.scenarios import get_scenario

    pre = get_preset("traction")
    sim = Simulator(pre.plant, get_scenario("dry_to_very_low").schedule, drive=pre.drive)
    ts = pre.drive.sample_period
    n = round(1.0 / ts)
    cmd = 2500.0 + 1200.0 * np.sin(np.arange(n) * ts * 7.0)
    traj = sim.run_torque(cmd)
    return {f"{prefix}/log": np.stack([traj[c] for c in LOG_COLUMNS], axis=1)[::5], f"{prefix}/x": sim.x.copy(),
            f"{prefix}/substeps": np.array(sim.substeps)}


def low_speed_run(prefix: str) -> dict[str, np.ndarray]:
    from railgym.experiments.low_speed import EST_COLUMNS, run_low_speed
    from railgym.physics.simulation import LOG_COLUMNS

    res = run_low_speed(duration=1.5, steps=((0.0, 6.0), (0.8, -6.0)))
    return {f"{prefix}/plant": np.stack([res["plant"][c] for c in LOG_COLUMNS], axis=1)[::3],
            f"{prefix}/est": np.stack([res["est"][c] for c in EST_COLUMNS], axis=1)[::3],
            f"{prefix}/counts": np.array([res["recoveries"], res["substeps"]])}


def make() -> dict[str, np.ndarray]:
    data: dict[str, np.ndarray] = {}
    # The runs made before the "adaptive" estimator default keep the one-step "rk4" they were pinned with.
    data.update(single_env_run("env_ekf_dry_to_very_low", scenario="dry_to_very_low", discretisation="rk4"))
    data.update(single_env_run("env_ekf_random5", scenario="random:5", discretisation="rk4"))
    data.update(single_env_run("env_ukf_paper_hist", steps=120, scenario="random:9", preset="paper",
                               estimator="ukf", history=3, ground_speed_sensor=True, privileged=True,
                               discretisation="rk4"))
    data.update(single_env_run("env_oracle_true_flux", steps=120, scenario="leaves", estimator="oracle",
                               flux_source="true", max_creepage=None, discretisation="rk4"))
    data.update(single_env_run("env_ekf_adaptive_dry_to_very_low", scenario="dry_to_very_low"))
    data.update(vector_env_run("vec3"))
    data.update(simulator_run("simulator"))
    data.update(low_speed_run("low_speed"))
    return data


if __name__ == "__main__":
    np.savez_compressed(OUT, **make())
    print(f"wrote {OUT} ({OUT.stat().st_size / 1024:.0f} KiB)")
