"""What a training run reports: the benchmark's metrics per episode and per evaluation, and its checkpoints.

``EpisodeMetrics`` (a VecEnv wrapper under SB3's ``VecMonitor``) puts the benchmark's ``utilisation`` and
``time_past_peak_frac`` (railgym.evaluation) of every finished training episode into that step's info,
so that ``VecMonitor(info_keywords=EPISODE_METRICS)`` adds them to the episode record and
:class:`RunCallback` logs their means (``rollout/ep_utilisation_mean``, ``rollout/ep_past_peak_mean``).
The railgym VecEnv's info carries no per-step truth, so the wrapper reads the batch's truth after each
step (``core.info_batch()``: an axle that was just autoreset keeps its final step's info): an episode's
figures cover all its steps.

``RunCallback`` acts at rollout boundaries (after a policy update, before the next rollout: the one point
where model, envs and generators form a state that continues exactly): every ``eval_freq`` steps it
evaluates the policy as the benchmark does (its env settings, the validation scenarios ``random:100000 ..``,
seed 0), prints one line, logs ``eval/*`` to TensorBoard, appends to ``evaluations.npz`` and keeps the best
model; every ``save_freq`` steps it writes a checkpoint unit (agents/checkpoints.py).
"""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnvWrapper

from agents import checkpoints as ck
from railgym.envs.task import INFO_FIELDS

_METRIC_COLS = tuple(INFO_FIELDS.index(n) for n in ("adhesion_force_mean_n", "demand_force_n", "peak_force_mean_n",
                                                     "time_past_peak_s"))

EPISODE_METRICS = ("utilisation", "time_past_peak_frac")
EVAL_KEYS = ("timesteps", "results", "ep_lengths", "utilisation", "time_past_peak_frac")


class EpisodeMetrics(VecEnvWrapper):
    """Adds the benchmark's episode metrics to the info of each episode's final step (see module doc)."""

    def __init__(self, venv):
        super().__init__(venv)
        core = getattr(venv, "core", None)
        if core is None or not hasattr(core, "info_batch"):
            raise TypeError("EpisodeMetrics wraps a railgym VecEnv (railgym.envs.sb3_vec.RailVecEnv)")
        self._dt = float(venv.nameplate.dt)
        self._acc = np.zeros((venv.num_envs, 4))  # sum F_mean, sum F_achievable, sum past-peak s, steps

    def get_wrapper_state(self) -> dict:
        return {"acc": self._acc.copy()}

    def set_wrapper_state(self, state: dict) -> None:
        self._acc = np.array(state["acc"], dtype=float)

    def reset(self):
        self._acc[:] = 0.0
        return self.venv.reset()

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        rows = self.venv.core.info_rows()  # the step's info (an autoreset axle keeps its final step's)
        f_mean, demand, peak, past_s = (rows[:, j] for j in _METRIC_COLS)
        acc = self._acc
        acc[:, 0] += f_mean
        acc[:, 1] += np.maximum(np.minimum(demand, peak), 0.0)  # the achievable force
        acc[:, 2] += past_s
        acc[:, 3] += 1.0
        for i in np.flatnonzero(dones):
            f, a, past, n = self._acc[i]
            infos[i]["utilisation"] = float(f / a) if a > 0 else float("nan")
            infos[i]["time_past_peak_frac"] = float(past / (n * self._dt)) if n else 0.0
            self._acc[i] = 0.0
        return obs, rewards, dones, infos


class RunCallback(BaseCallback):
    """Evaluation, best model and checkpoints of one run, at rollout boundaries (see the module doc)."""

    def __init__(self, run_dir: Path, env_kwargs: dict, residual: dict | None, eval_freq: int,
                 eval_episodes: int, save_freq: int, first_validation: int = 100_000, verbose: int = 0):
        super().__init__(verbose)
        self.run_dir = Path(run_dir)
        self.env_kwargs, self.residual = dict(env_kwargs), residual
        self.eval_freq, self.eval_episodes, self.save_freq = int(eval_freq), int(eval_episodes), int(save_freq)
        self.scenarios = [f"random:{first_validation + k}" for k in range(self.eval_episodes)]
        self.evals: dict[str, list] = {k: [] for k in EVAL_KEYS}
        self.best = -np.inf
        self.last_eval = 0
        self.last_save = 0
        self._eval_env = None
        self._eval_venv = None
        self._base = None

    # --- state -------------------------------------------------------------------------------------
    def get_state(self) -> dict:
        return {"evals": {k: list(v) for k, v in self.evals.items()}, "best": self.best,
                "last_eval": self.last_eval, "last_save": self.last_save}

    def set_state(self, state: dict, since: int) -> None:
        self.evals = {k: list(state["evals"][k]) for k in EVAL_KEYS}
        self.best, self.last_eval = float(state["best"]), int(state["last_eval"])
        self.last_save = int(since)
        best = self.run_dir / "best.json"
        if best.is_file():  # a best model saved after the checkpoint (before a kill) stays the bar to beat
            self.best = max(self.best, float(json.loads(best.read_text())["mean_reward"]))
        self._write_evaluations()

    # --- SB3 hooks ---------------------------------------------------------------------------------
    def _on_step(self) -> bool:
        return True

    def _on_rollout_start(self) -> None:
        self._boundary(int(self.model.num_timesteps))

    def _on_rollout_end(self) -> None:
        buf = [e for e in (self.model.ep_info_buffer or []) if "utilisation" in e]
        if buf:
            self.logger.record("rollout/ep_utilisation_mean", float(np.nanmean([e["utilisation"] for e in buf])))
            self.logger.record("rollout/ep_past_peak_mean",
                               float(np.mean([e["time_past_peak_frac"] for e in buf])))

    def _boundary(self, steps: int) -> None:
        if self.eval_freq and steps // self.eval_freq > self.last_eval // self.eval_freq:
            self.evaluate(steps)
        if steps // self.save_freq > self.last_save // self.save_freq:
            self.checkpoint(steps)

    def finish(self) -> None:
        """At the end of training: the evaluation if one is due, and the final checkpoint."""
        steps = int(self.model.num_timesteps)
        if self.eval_freq and steps // self.eval_freq > self.last_eval // self.eval_freq:
            self.evaluate(steps)
        if steps != self.last_save or not ck.checkpoint_path(self.run_dir, steps).is_dir():
            self.checkpoint(steps)

    # --- evaluation --------------------------------------------------------------------------------
    def _policy(self):
        from agents.rl import SB3Policy

        vn = self.model.get_vec_normalize_env()
        if vn is not None and vn.norm_obs:
            pol = SB3Policy(self.model, vn.obs_rms.mean.copy(), vn.obs_rms.var.copy(), vn.clip_obs, vn.epsilon)
        else:
            pol = SB3Policy(self.model)
        if not self.residual:
            return pol
        from agents.registry import make_controller
        from agents.residual import ResidualPolicy, ResidualSpec

        spec = ResidualSpec.from_dict(self.residual)
        if self._base is None:
            self._base = make_controller(spec.base, self._env())
        return ResidualPolicy(self._base, pol, spec)

    def _env_kwargs(self) -> dict:
        from railgym.experiments.benchmark import BASE_ENV

        # The benchmark's settings (EKF, 10 ms, no early termination) on the run's env options.
        return {**self.env_kwargs, **{k: v for k, v in BASE_ENV.items() if k != "preset"}}

    def _env(self):
        if self._eval_env is None:
            self._eval_env = gym.make("railgym/ReAdhesion-v0", **self._env_kwargs())
        return self._eval_env

    def _episodes(self, pol) -> list:
        """The validation episodes (seed 0), in one batch on a vector env when the policy allows it (the same
        numbers as one at a time, several times faster)."""
        from railgym.evaluation import batch_invariant, run_episode, run_episodes

        if len(self.scenarios) > 1 and batch_invariant(pol):
            if self._eval_venv is None:
                from railgym.envs.vector import ReAdhesionVectorEnv

                self._eval_venv = ReAdhesionVectorEnv(num_envs=len(self.scenarios), **self._env_kwargs())
            return run_episodes(pol, self._eval_venv, [0] * len(self.scenarios), self.scenarios)
        return [run_episode(pol, self._env(), seed=0, scenario=scen) for scen in self.scenarios]

    def evaluate(self, steps: int) -> dict:
        eps = self._episodes(self._policy())
        rets = [e.episode_return for e in eps]
        lens = [len(e.trace["time_s"]) for e in eps]
        utils = [e.record["utilisation"] for e in eps]
        pasts = [e.record["time_past_peak_frac"] for e in eps]
        out = {"mean_reward": float(np.mean(rets)), "utilisation": float(np.mean(utils)),
               "time_past_peak_frac": float(np.mean(pasts)), "ep_length": float(np.mean(lens))}
        self.evals["timesteps"].append(steps)
        self.evals["results"].append(rets)
        self.evals["ep_lengths"].append(lens)
        self.evals["utilisation"].append(utils)
        self.evals["time_past_peak_frac"].append(pasts)
        self.last_eval = steps
        self._write_evaluations()
        new_best = out["mean_reward"] > self.best
        if new_best:
            self.best = out["mean_reward"]
            self._save_best(steps, out)
        span = self.scenarios[0] + (f" .. {self.scenarios[-1]}" if len(self.scenarios) > 1 else "")
        print(f"eval at {steps} steps: mean reward {out['mean_reward']:.2f}, utilisation {out['utilisation']:.4f}, "
              f"past the peak {100 * out['time_past_peak_frac']:.2f} % ({span})" + (", new best" if new_best else ""),
              flush=True)
        for k, v in out.items():
            self.logger.record(f"eval/{k}", v)
        self.logger.dump(steps)
        return out

    def _eval_arrays(self) -> dict:
        return {k: np.asarray(v, dtype=np.int64 if k == "timesteps" else float) for k, v in self.evals.items()}

    def _write_evaluations(self) -> None:
        ck.atomic_save(self.run_dir / "evaluations.npz", lambda p: np.savez(p, **self._eval_arrays()))

    def _save_best(self, steps: int, scores: dict) -> None:
        from railgym.io import write_text

        ck.atomic_save(self.run_dir / "best_model.zip", lambda p: self.model.save(str(p)))
        vn = self.model.get_vec_normalize_env()
        if vn is not None:
            ck.atomic_save(self.run_dir / "best_vecnormalize.pkl", lambda p: vn.save(str(p)))
        write_text(self.run_dir / "best.json", json.dumps({"steps": steps, **scores}, indent=2) + "\n")

    # --- checkpoints -------------------------------------------------------------------------------
    def checkpoint(self, steps: int) -> Path:
        from agents.training import env_state

        model = self.model
        writers = {"model.zip": lambda p: model.save(str(p))}
        vn = model.get_vec_normalize_env()
        if vn is not None:
            writers["vecnormalize.pkl"] = lambda p: vn.save(str(p))
        if getattr(model, "replay_buffer", None) is not None:
            writers["replay_buffer.pkl"] = lambda p: model.save_replay_buffer(str(p))
        self.last_save = steps
        state = {"num_timesteps": steps, "env": env_state(model.get_env()), "callback": self.get_state(),
                 "rng": ck.rng_state()}
        writers["state.pkl"] = ck.dump_pickle(state)
        writers["evaluations.npz"] = lambda p: np.savez(p, **self._eval_arrays())
        return ck.write_unit(self.run_dir, steps, writers)
