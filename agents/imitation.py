"""Behaviour cloning of a classic re-adhesion controller into a policy with no control law inside: a
measurement of what the from-scratch action design can express, and a warm start for train.py.

    python -m agents.imitation --recipe scratch_memory --seed 0 --run-dir logs/ppo/imitation_s0
    python train.py --resume logs/ppo/imitation_s0                  # PPO fine-tunes from the cloned policy

The from-scratch recipes (``scratch_probe``, ``scratch_memory``) drive the dither probe's torque level
(:mod:`agents.dither_probe`) through :mod:`agents.residual`'s composition: the policy's action is a
``+-scale`` correction of the step's torque and the change of the log level, ``exp(climb_range a dt)`` per
step. The *teacher* (by default the sensorless PI, whose measurement and dither are the probe's) runs the
closed loop: each step it sees the env's observation and decides its torque ``a_T`` and its integrated
level ``u_T``; :func:`teacher_action` is the policy action that applies it through the composition,

    a_res   = clip((a_T / a_base - 1) / scale, -1, 1)       (the applied torque is then a_T)
    a_climb = clip(ln(u_T / u) / (climb_range dt), -1, 1)   (the probe's level follows the teacher's)

with ``a_base`` the probe's action (its level ``u`` plus the dither, the same dither as the teacher's).
Where neither clips, the env applies the teacher's torque exactly; the fractions clipped are reported.
The probe's level is floored above zero and the correction multiplies it, so at a residual ``scale`` up
to 1 (the recipes' 0.25) a teacher's braking torque (the sensorless PI's recovery brakes with a negative
torque) is out of the design's reach: clipped to the smallest torque it can apply; the fraction of the
teacher's steps that brake is reported. With a ``scale`` above 1 the correction reverses the torque, and
``--hold-level`` keeps the probe's level while the teacher brakes (its own level is then negative), so
that the level is where the teacher restores the torque to when the recovery ends.
The recorded pairs (the policy's observation, that action) train the recipe's own network by regression
of the Gaussian's mean on the action (mean squared error), and its value network on the discounted
returns of the recorded rewards, normalised as VecNormalize normalises them in training. The result is
written as the run's checkpoint at step 0 (the run folder of ``train.py --recipe ...``, with the
validation episodes' evaluation), so ``train.py --resume`` fine-tunes it and ``agents.select_checkpoint``
/ ``evaluate.py --policy`` read it as any other run; ``imitation.json`` records the teacher's own
episodes, the clipped fractions, the losses and the options.

``--dagger-rounds R`` adds R rounds of DAgger (Ross et al., 2011): the cloned policy (its deterministic
mean) drives the envs, the teacher labels each step, and the network is refitted on all the recordings.
The teacher is stateful (its integrator, its modes), so it runs alongside on the same observations and,
after each step, takes the probe's level and the applied torque as its own (:data:`SYNCED`): its labels are
its decisions from where the policy put the wheel. Its episodes' metrics per round (the policy's, from
round 1 on) are in ``imitation.json``'s ``rounds``.

A cloned policy has learned from a controller: it is not a from-scratch result (the README's Results keep
the two apart).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agents._common import PREV_ACTION

LEVEL = "u_i"  # the per-env state entry holding a level-driven controller's integrated torque level
SYNCED = (LEVEL, "u_prev")  # what a labelling teacher takes over from the learner's closed loop (DAgger)


def check_spec(spec) -> None:
    """The residual composition a teacher can be cloned through: a level (``climb_range`` > 0) and a torque
    correction, no set-point action."""
    if spec.climb_range <= 0.0:
        raise ValueError("imitation needs a recipe whose residual drives the base's level (climb_range > 0, as "
                         f"the from-scratch recipes on the dither probe); got climb_range {spec.climb_range}")
    if spec.target_range > 0.0:
        raise ValueError("imitation clones a torque and a level, not a set-point: the recipe's residual "
                         f"target_range must be 0, got {spec.target_range}")
    if spec.decision_period != 1:
        raise ValueError(f"imitation records every env step: the recipe's residual decision_period must be 1, got "
                         f"{spec.decision_period}")


def teacher_action(spec, base_action, level, teacher_torque, teacher_level, dt: float, hold_level: bool = False):
    """The policy action ``(n, 2)`` that applies the teacher's torque and moves the base's level to the
    teacher's (see the module docstring), and which rows clipped, ``(n, 2)`` bool.

    :param spec: the :class:`agents.residual.ResidualSpec` (:func:`check_spec`).
    :param base_action: the base's action at the step, ``(n,)`` or ``(n, 1)``.
    :param level: the base's level after its step, ``(n,)`` (> 0).
    :param teacher_torque: the teacher's action at the step, ``(n,)`` or ``(n, 1)``.
    :param teacher_level: the teacher's level after its step, ``(n,)``.
    :param dt: the control step [s].
    :param hold_level: where the teacher's level is not positive (the sensorless PI's braking recovery),
        hold the base's level (climb 0) and leave the braking to the torque correction, instead of driving
        the level down at the largest rate.
    """
    from agents.residual import correction_scale

    base = np.asarray(base_action, dtype=np.float64).reshape(-1)
    want = np.asarray(teacher_torque, dtype=np.float64).reshape(-1)
    safe = np.where(np.abs(base) > 1e-9, base, 1e-9)
    rel = want / safe - 1.0
    res = rel / correction_scale(rel, spec.scale, spec.brake_scale)
    lvl = np.maximum(np.asarray(level, dtype=np.float64).reshape(-1), 1e-12)
    t_raw = np.asarray(teacher_level, dtype=np.float64).reshape(-1)
    climb = np.log(np.maximum(t_raw, 1e-12) / lvl) / (spec.climb_range * dt)
    if hold_level:
        climb = np.where(t_raw > 0.0, climb, 0.0)
    raw = np.stack([res, climb], axis=1)
    clipped = np.abs(raw) > 1.0
    return np.clip(raw, -1.0, 1.0).astype(np.float32), clipped


@dataclass
class Demonstrations:
    """What :func:`collect` recorded: per step ``t`` and env ``i`` (arrays ``(T, n, ...)``)."""

    obs: np.ndarray  # the policy's observation before normalisation (T, n, d)
    actions: np.ndarray  # the teacher's action in the policy's action space (T, n, 2)
    torques: np.ndarray  # the teacher's own torque command (T, n)
    rewards: np.ndarray  # the env's reward (T, n)
    dones: np.ndarray  # episode ends (T, n)
    clipped: np.ndarray  # whether the torque / the level action clipped (T, n, 2)
    episodes: list  # the teacher's completed episodes' metrics (utilisation, time past the peak)

    @property
    def clipped_frac(self) -> np.ndarray:
        """The fraction of steps whose torque / level action clipped, ``(2,)``."""
        return self.clipped.reshape(-1, 2).mean(axis=0)


def collect(venv, teacher, steps: int, learner=None, hold_level: bool = False) -> Demonstrations:
    """Record ``steps`` steps of every env of ``venv`` (train.py's env stack: VecNormalize over
    :class:`agents.residual.ResidualVecEnv` over the railgym VecEnv) with the teacher's actions in the
    policy's action space. Without ``learner`` the teacher drives the envs (its torque applied through the
    composition). With ``learner`` (a function of the policy's un-normalised observation returning its
    actions, ``(n, 2)``) the learner drives them and the teacher, labelling each step, is kept on the
    learner's operating point (DAgger): after each step its level is set to the probe's and its last
    output to the applied torque, so that its next decision starts from where the learner put the wheel.
    VecNormalize's statistics update as in training. ``hold_level``: :func:`teacher_action`'s."""
    from agents.residual import ResidualVecEnv
    from agents.training import layers

    chain = layers(venv)
    found = [layer for layer in chain if isinstance(layer, ResidualVecEnv)]
    if not found:
        raise ValueError("imitation: the env stack has no residual composition (a recipe with a 'residual' base)")
    rvec = found[0]
    spec, obs_dim = rvec.comp.spec, chain[-1].observation_space.shape[0]
    check_spec(spec)
    n, dt = venv.num_envs, rvec.base.s.dt
    venv.reset()
    orig = venv.get_original_obs()
    t_state, start = None, np.ones(n, dtype=bool)
    needed = SYNCED if learner is not None else (LEVEL,)
    obs, acts, torques, rews, dones, clips, episodes = [], [], [], [], [], [], []
    for t in range(int(steps)):
        torque, t_state = teacher.predict(orig[:, :obs_dim], state=t_state, episode_start=start)
        if t == 0 and not (isinstance(t_state, dict) and all(key in t_state for key in needed)):
            raise ValueError(f"imitation: the teacher {getattr(teacher, 'name', teacher)!r} keeps no level "
                             f"(state entries {needed}); a teacher must integrate a torque level, as the "
                             f"sensorless PI")
        probe = rvec.get_wrapper_state()  # the base's action at this step and its state after it
        act, clipped = teacher_action(spec, probe["base_action"], probe["state"][LEVEL], torque, t_state[LEVEL], dt,
                                      hold_level)
        obs.append(orig.copy())
        acts.append(act)
        torques.append(np.asarray(torque, dtype=np.float32).reshape(-1))
        clips.append(clipped)
        _, _, done, infos = venv.step(act if learner is None else learner(orig))
        orig = venv.get_original_obs()
        if learner is not None:
            t_state[LEVEL] = np.array(rvec.get_wrapper_state()["state"][LEVEL], dtype=np.float64)
            t_state["u_prev"] = orig[:, PREV_ACTION].astype(np.float64)
        rews.append(np.asarray(venv.get_original_reward(), dtype=np.float64).copy())
        dones.append(done.copy())
        start = done.copy()
        for i in np.flatnonzero(done):
            ep = infos[i].get("episode", {})
            if "utilisation" in ep:
                episodes.append({"utilisation": float(ep["utilisation"]),
                                 "time_past_peak_frac": float(ep["time_past_peak_frac"])})
    return Demonstrations(np.stack(obs), np.stack(acts), np.stack(torques), np.stack(rews), np.stack(dones),
                          np.stack(clips), episodes)


def discounted_returns(rewards: np.ndarray, dones: np.ndarray, gamma: float) -> np.ndarray:
    """``G_t = r_t + gamma G_{t+1}``, restarted after each episode end (arrays ``(T, n)``); the last steps of
    the recording take no bootstrap (their returns are the recorded rewards' only)."""
    out = np.zeros_like(rewards, dtype=np.float64)
    g = np.zeros(rewards.shape[1])
    for t in range(len(rewards) - 1, -1, -1):
        g = rewards[t] + gamma * g * (1.0 - dones[t])
        out[t] = g
    return out


def dataset(demos: list[Demonstrations], vn, gamma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The recordings as training arrays: the observations normalised by VecNormalize's current statistics,
    the teacher's actions, and the discounted returns scaled and clipped as VecNormalize scales rewards."""
    scale = np.sqrt(vn.ret_rms.var + vn.epsilon)
    xs, acts, gs = [], [], []
    for demo in demos:
        d = demo.obs.shape[-1]
        xs.append(vn.normalize_obs(demo.obs.reshape(-1, d)).astype(np.float32))
        acts.append(demo.actions.reshape(-1, demo.actions.shape[-1]))
        g = discounted_returns(demo.rewards, demo.dones.astype(np.float64), gamma) / scale
        gs.append(np.clip(g, -vn.clip_reward, vn.clip_reward).reshape(-1))
    return np.concatenate(xs), np.concatenate(acts), np.concatenate(gs)


def fit(policy, x: np.ndarray, a: np.ndarray, g: np.ndarray, epochs: int, batch_size: int, lr: float,
        value_weight: float = 0.5) -> list[dict]:
    """Regress an SB3 ``ActorCriticPolicy``'s Gaussian mean on ``a`` and its value on ``g`` (Adam, shuffled
    minibatches from torch's seeded generator); returns each epoch's mean losses."""
    import torch

    xt, at = torch.as_tensor(x, dtype=torch.float32), torch.as_tensor(a, dtype=torch.float32)
    gt = torch.as_tensor(g, dtype=torch.float32)
    opt = torch.optim.Adam(policy.parameters(), lr=lr)
    n, history = len(xt), []
    for _ in range(int(epochs)):
        perm = torch.randperm(n)
        tot_a = tot_v = 0.0
        for k in range(0, n, batch_size):
            idx = perm[k:k + batch_size]
            lat_pi, lat_vf = policy.mlp_extractor(policy.extract_features(xt[idx]))
            la = ((policy.action_net(lat_pi) - at[idx]) ** 2).mean()
            lv = ((policy.value_net(lat_vf).squeeze(-1) - gt[idx]) ** 2).mean()
            opt.zero_grad()
            (la + value_weight * lv).backward()
            opt.step()
            tot_a += la.item() * len(idx)
            tot_v += lv.item() * len(idx)
        history.append({"action_mse": tot_a / n, "value_mse": tot_v / n})
    return history


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m agents.imitation", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--recipe", default="scratch_memory", help="a PPO recipe driving the dither probe's level")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--run-dir", type=Path, required=True, help="the new run folder (train.py's layout)")
    ap.add_argument("--teacher", default="sensorless_pi", help="the controller to clone (registry name)")
    ap.add_argument("--steps", type=int, default=60_000, help="recorded steps per env (x the recipe's n_envs)")
    ap.add_argument("--epochs", type=int, default=15, help="epochs of each fit (after each round)")
    ap.add_argument("--dagger-rounds", type=int, default=0,
                    help="rounds of DAgger after the teacher's: the policy drives, the teacher labels, refit on all")
    ap.add_argument("--hold-level", action="store_true",
                    help="hold the probe's level while the teacher brakes (the correction brakes; needs a residual "
                         "scale > 1 to reverse the torque)")
    ap.add_argument("--dagger-epochs", type=int, default=None,
                    help="epochs of each DAgger round's refit (default: --epochs)")
    ap.add_argument("--batch-size", type=int, default=2048)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--log-std", type=float, default=-2.0, help="the policy's log action std after cloning")
    ap.add_argument("--eval-episodes", type=int, default=24, help="validation episodes of the cloned policy")
    ap.add_argument("--hyperparams", nargs="*", help="recipe overrides as key:value, as train.py's")
    ap.add_argument("--torch-threads", type=int, default=1)
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    for name, value, lo, hi in (("--steps", args.steps, 1, 10**8), ("--epochs", args.epochs, 1, 10**4),
                                ("--batch-size", args.batch_size, 1, 10**7),
                                ("--eval-episodes", args.eval_episodes, 1, 10**4),
                                ("--dagger-rounds", args.dagger_rounds, 0, 100),
                                ("--dagger-epochs", 1 if args.dagger_epochs is None else args.dagger_epochs, 1, 10**4)):
        if not lo <= value <= hi:
            ap.error(f"{name} must be in [{lo}, {hi}], got {value}")
    if not 0.0 < args.lr <= 1.0:
        ap.error(f"--lr must be in (0, 1], got {args.lr}")
    if not -10.0 <= args.log_std <= 1.0:
        ap.error(f"--log-std must be in [-10, 1], got {args.log_std}")
    import torch
    from stable_baselines3.common.logger import configure

    from agents import training
    from agents.registry import make_controller
    from railgym.io import write_text

    train_argv = ["--recipe", args.recipe, "--seed", str(args.seed), "--run-dir", str(args.run_dir),
                  "--eval-episodes", str(args.eval_episodes), "--torch-threads", str(args.torch_threads)]
    if args.hyperparams:
        train_argv += ["--hyperparams", *args.hyperparams]
    targs = training.build_parser().parse_args(train_argv)
    exp = training.setup(targs, argv_for_log=train_argv)
    if exp.algo != "ppo" or not exp.residual or not exp.normalize:
        raise SystemExit(f"imitation clones into a PPO recipe with a residual base and VecNormalize; "
                         f"{args.recipe!r} is not one")
    try:
        check_spec(training.residual_spec(exp.residual))
    except ValueError as e:
        raise SystemExit(str(e)) from None
    raw = training.layers(exp.env)[-1]
    try:
        teacher = make_controller(args.teacher, raw)
    except ValueError as e:
        raise SystemExit(f"--teacher: {e}") from None
    vn, model = exp.env, exp.model

    def learner(obs):
        return model.policy.predict(vn.normalize_obs(obs), deterministic=True)[0]

    demos, rounds, history = [], [], []
    for r in range(args.dagger_rounds + 1):
        t0 = time.time()
        try:
            demo = collect(exp.env, teacher, args.steps, learner=learner if r else None, hold_level=args.hold_level)
        except ValueError as e:  # a teacher without a level to clone
            raise SystemExit(f"--teacher {args.teacher}: {e}") from None
        demos.append(demo)
        eps = demo.episodes
        rounds.append({"driver": "learner" if r else args.teacher, "episodes": len(eps),
                       "utilisation": float(np.mean([e["utilisation"] for e in eps])) if eps else None,
                       "time_past_peak_frac": float(np.mean([e["time_past_peak_frac"] for e in eps])) if eps else None,
                       "clipped_frac": {"torque": float(demo.clipped_frac[0]), "level": float(demo.clipped_frac[1])},
                       "teacher_braking_frac": float(np.mean(demo.torques <= 0.0))})
        x, a, g = dataset(demos, vn, model.gamma)
        print(f"{args.run_dir}: round {r}: recorded {demo.rewards.size} steps driven by {rounds[-1]['driver']} in "
              f"{time.time() - t0:.0f} s ({len(eps)} episodes, utilisation {rounds[-1]['utilisation']}, time past "
              f"the peak {rounds[-1]['time_past_peak_frac']}); the teacher's action clipped: torque "
              f"{100 * demo.clipped_frac[0]:.2f} %, level {100 * demo.clipped_frac[1]:.2f} % (its torque <= 0, "
              f"braking, on {100 * rounds[-1]['teacher_braking_frac']:.2f} % of the steps)", flush=True)
        epochs = args.epochs if r == 0 or args.dagger_epochs is None else args.dagger_epochs
        fitted = fit(model.policy, x, a, g, epochs, args.batch_size, args.lr)
        history.append(fitted)
        print(f"{args.run_dir}: round {r}: fitted {epochs} epochs on {len(x)} steps: action mse "
              f"{fitted[0]['action_mse']:.5f} -> {fitted[-1]['action_mse']:.5f}, value mse "
              f"{fitted[0]['value_mse']:.4f} -> {fitted[-1]['value_mse']:.4f}", flush=True)
    with torch.no_grad():
        model.policy.log_std.fill_(args.log_std)
    model.set_logger(configure(None, []))
    cb = exp.callback
    cb.init_callback(model)
    val = cb.evaluate(0)
    cb.checkpoint(0)
    command = "python -m agents.imitation " + " ".join(sys.argv[1:] if argv is None else argv)
    write_text(args.run_dir / "command.txt", command + "\n")
    write_text(args.run_dir / "imitation.json", json.dumps({
        "teacher": args.teacher, "recipe": args.recipe, "seed": args.seed, "steps_per_env": args.steps,
        "n_envs": vn.num_envs, "epochs": args.epochs, "batch_size": args.batch_size, "lr": args.lr,
        "log_std": args.log_std, "dagger_rounds": args.dagger_rounds,
        "dagger_epochs": args.dagger_epochs, "hold_level": args.hold_level, "rounds": rounds,
        "losses": history, "validation": val,
        "command": command}, indent=2)
        + "\n")
    print(f"{args.run_dir}: checkpoint at step 0 written; fine-tune with: python train.py --resume {args.run_dir}",
          flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
