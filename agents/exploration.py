"""Annealed exploration: a Gaussian policy's action standard deviation on a schedule instead of learned.

PPO's diagonal Gaussian policy learns its log standard deviation; without an entropy bonus it hardly moves
(a from-scratch policy started at std 0.61 still had 0.53-0.60 after 2M steps). A policy that must explore
widely at first (the from-scratch recipes: the torque level is the policy's to find) then keeps acting
under that noise to the end, and its mean action, which the benchmark evaluates (deterministic), was
learnt for a noisy closed loop. A recipe's ``exploration_std: {start: s0, end: s1}`` fixes the std of
every action dimension at each rollout's start, log-linearly from ``s0`` at step 0 to ``s1`` at the run's
last step (its ``n_timesteps``), and takes the log std out of the optimiser's reach (no gradient). The std
is a function of the step count alone, so a resumed run continues the same schedule.
"""

from __future__ import annotations

import math

from stable_baselines3.common.callbacks import BaseCallback

STD_RANGE = (1e-3, 5.0)


def check_numbers(spec, key: str, fields: dict) -> tuple[float, ...]:
    """The values of a recipe entry ``key: {name: number, ...}`` with exactly the names of ``fields``, in
    their order; ``fields[name] = (lo, hi, lo_open, meaning)``: the value must lie in ``[lo, hi]`` (``(lo,
    hi]`` if ``lo_open``), ``meaning`` says what it is, for the message. A bad entry: SystemExit naming it."""
    if not isinstance(spec, dict) or set(spec) != set(fields):
        shape = ", ".join(f"{name}: <number>" for name in fields)
        raise SystemExit(f"{key} must be a mapping {{{shape}}}, got {spec!r}")
    out = []
    for name, (lo, hi, lo_open, meaning) in fields.items():
        v = spec[name]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                (lo < float(v) if lo_open else lo <= float(v)) and float(v) <= hi):
            raise SystemExit(f"{key}.{name} must be a number in {'(' if lo_open else '['}{lo}, {hi}] (the {meaning}), "
                             f"got {v!r}")
        out.append(float(v))
    return tuple(out)


def check_start_end(spec, key: str, lo: float, hi: float, meaning: str) -> tuple[float, float]:
    """``(start, end)`` of a recipe entry ``key: {start: .., end: ..}`` (exactly those keys), each a number in
    ``[lo, hi]`` (``meaning``: what the numbers are, for the message); a bad entry: SystemExit naming it."""
    return check_numbers(spec, key, {"start": (lo, hi, False, meaning), "end": (lo, hi, False, meaning)})


def check_spec(spec) -> tuple[float, float]:
    """``(start, end)`` of an ``exploration_std`` entry (a dict with exactly those keys), validated."""
    return check_start_end(spec, "exploration_std", STD_RANGE[0], STD_RANGE[1], "action's standard deviation")


def log_linear(start: float, end: float, step: int, n_total: int) -> float:
    """The value at ``step`` of ``n_total``: log-linear from ``start`` to ``end`` (``end`` from the last step on)."""
    frac = min(max(step / max(n_total, 1), 0.0), 1.0)
    return math.exp(math.log(start) + frac * (math.log(end) - math.log(start)))


def scheduled_std(start: float, end: float, step: int, n_total: int) -> float:
    """The std at ``step`` of ``n_total``: log-linear from ``start`` to ``end`` (``end`` from the last step on)."""
    return log_linear(start, end, step, n_total)


class ExplorationSchedule(BaseCallback):
    """Sets the policy's ``log_std`` at each rollout's start (see the module doc); needs a policy with a
    state-independent log std (SB3's ``MlpPolicy`` with a Box action space, no gSDE)."""

    def __init__(self, start: float, end: float, n_total: int):
        super().__init__(0)
        self.start, self.end, self.n_total = float(start), float(end), int(n_total)

    def _on_training_start(self) -> None:
        log_std = getattr(self.model.policy, "log_std", None)
        if log_std is None or getattr(self.model.policy, "use_sde", False):
            raise SystemExit("exploration_std needs a policy with a state-independent log std (MlpPolicy, no gSDE)")
        log_std.requires_grad_(False)

    def _on_rollout_start(self) -> None:
        std = scheduled_std(self.start, self.end, self.model.num_timesteps, self.n_total)
        self.model.policy.log_std.data.fill_(math.log(std))
        self.logger.record("train/exploration_std", std)

    def _on_step(self) -> bool:
        return True
