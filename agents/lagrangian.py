"""A Lagrangian past-peak weight: the reward's ``past_peak`` weight adapted to a budget of time past the peak.

The benchmark asks for as much traction as the rail allows *and* little time past the adhesion peak: a
constrained problem. A fixed past-peak weight trades the two at one price, and the from-scratch recipes
showed both failures of a fixed price: light weights let a policy sit past the peak (5-37 % of the time),
heavy ones keep it at the start torque. As in PPO-Lagrangian, a recipe's

    past_peak_budget: {budget: d, lr: eta, min: w_lo, max: w_hi}

makes the weight a multiplier that follows the constraint: after each rollout, with ``c`` the fraction of
the rollout's env time spent past the peak (the env's ``time_past_peak_s``, every axle, every step),

    w <- clip(w exp(eta (c - d) / (c + d)), w_lo, w_hi),

so the weight rises while the policy runs past the peak more than the budget allows and falls (the
traction term then dominates) while it stays inside it, by at most a factor ``e^eta`` per rollout either
way (a multiplier that had risen while early exploration slipped the wheel comes back as fast once the
policy holds back, instead of keeping it at the start torque). The weight starts at the recipe's
``reward.past_peak`` and lives in the env's compiled reward weights, which training checkpoints save with
the env, so a resumed run continues with it. TensorBoard logs ``train/past_peak_weight`` and
``train/past_peak_frac``. With a residual ``decision_period`` K > 1 the tally reads the env at each
decision, so ``c`` is that of every K-th env step (a systematic sample of the rollout's time).

A recipe's ``past_peak_schedule: {start: w0, end: w1}`` (:class:`PastPeakSchedule`) is the open-loop
alternative, a curriculum: the weight goes log-linearly from ``w0`` at the first step to ``w1`` at the
run's last, whatever the policy does.
"""

from __future__ import annotations

import math

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from agents.exploration import check_start_end, log_linear
from railgym.envs.reward import R_PAST
from railgym.envs.task import INFO_FIELDS

_PAST_S = INFO_FIELDS.index("time_past_peak_s")
KEYS = ("budget", "lr", "min", "max")


def check_spec(spec) -> tuple[float, float, float, float]:
    """``(budget, lr, min, max)`` of a ``past_peak_budget`` entry, validated."""
    if not isinstance(spec, dict) or set(spec) != set(KEYS):
        raise SystemExit(f"past_peak_budget must be a mapping {{budget: <fraction>, lr: <step>, min: <weight>, "
                         f"max: <weight>}}, got {spec!r}")
    vals = {}
    for key in KEYS:
        v = spec[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
            raise SystemExit(f"past_peak_budget.{key} must be a finite number, got {v!r}")
        vals[key] = float(v)
    if not 0.0 < vals["budget"] < 1.0:
        raise SystemExit(f"past_peak_budget.budget must be in (0, 1) (a fraction of the time), got {vals['budget']}")
    if not 0.0 < vals["lr"] <= 1.0:
        raise SystemExit(f"past_peak_budget.lr must be in (0, 1] (the log of the largest factor per rollout), got "
                         f"{vals['lr']}")
    if not 0.0 < vals["min"] <= vals["max"] <= 100.0:
        raise SystemExit(f"past_peak_budget needs 0 < min <= max <= 100, got min {vals['min']}, max {vals['max']}")
    return vals["budget"], vals["lr"], vals["min"], vals["max"]


def rail_core(training_env, option: str):
    """The compiled env core (its reward weights) under the training env's wrappers (VecNormalize, the
    residual wrapper, the monitors); ``option``: the recipe entry that needs it, for the message."""
    raw = training_env.unwrapped
    if not hasattr(raw, "core"):
        raise SystemExit(f"{option} needs the railgym VecEnv (railgym.envs.sb3_vec.RailVecEnv)")
    return raw.core


def next_weight(weight: float, frac: float, budget: float, lr: float, lo: float, hi: float) -> float:
    """The multiplier's update after a rollout that spent ``frac`` of its time past the peak."""
    return float(min(max(weight * math.exp(lr * (frac - budget) / (frac + budget)), lo), hi))


class PastPeakLagrangian(BaseCallback):
    """Adapts the env's past-peak reward weight after each rollout (see the module doc)."""

    def __init__(self, budget: float, lr: float, lo: float, hi: float):
        super().__init__(0)
        self.budget, self.lr, self.lo, self.hi = float(budget), float(lr), float(lo), float(hi)
        self._past = 0.0
        self._steps = 0
        self._core = None

    def _on_training_start(self) -> None:
        self._core = rail_core(self.training_env, "past_peak_budget")
        w = self._core.task.weights
        w[R_PAST] = min(max(float(w[R_PAST]), self.lo), self.hi)

    def _on_rollout_start(self) -> None:
        self._past, self._steps = 0.0, 0

    def _on_step(self) -> bool:
        rows = self._core.info_rows()
        self._past += float(rows[:, _PAST_S].sum())
        self._steps += rows.shape[0]
        return True

    def _on_rollout_end(self) -> None:
        if self._steps == 0:
            return
        frac = self._past / (self._steps * self._core.dt)
        w = self._core.task.weights
        w[R_PAST] = next_weight(float(w[R_PAST]), frac, self.budget, self.lr, self.lo, self.hi)
        self.logger.record("train/past_peak_frac", frac)
        self.logger.record("train/past_peak_weight", float(w[R_PAST]))


def check_schedule(spec) -> tuple[float, float]:
    """``(start, end)`` of a ``past_peak_schedule`` entry (a dict with exactly those keys), validated."""
    return check_start_end(spec, "past_peak_schedule", 0.01, 100.0, "past-peak weight")


def scheduled_weight(start: float, end: float, step: int, n_total: int) -> float:
    """The past-peak weight at ``step`` of ``n_total``: log-linear from ``start`` to ``end``."""
    return log_linear(start, end, step, n_total)


class PastPeakSchedule(BaseCallback):
    """A curriculum on the past-peak weight: at each rollout's start the env's weight is
    :func:`scheduled_weight` of the step count (a recipe's ``past_peak_schedule: {start: w0, end: w1}``),
    so that a policy can first learn that traction pays and that a slide is recovered from, under a light
    weight, and is then held to the benchmark's price of the time past the peak. A function of the step
    count alone: a resumed run continues the same schedule. TensorBoard logs ``train/past_peak_weight``."""

    def __init__(self, start: float, end: float, n_total: int):
        super().__init__(0)
        self.start, self.end, self.n_total = float(start), float(end), int(n_total)
        self._core = None

    def _on_training_start(self) -> None:
        self._core = rail_core(self.training_env, "past_peak_schedule")

    def _on_rollout_start(self) -> None:
        w = scheduled_weight(self.start, self.end, self.model.num_timesteps, self.n_total)
        self._core.task.weights[R_PAST] = w
        self.logger.record("train/past_peak_weight", w)

    def _on_step(self) -> bool:
        return True
