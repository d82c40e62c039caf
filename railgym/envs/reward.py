"""Reward of the re-adhesion task: deliver the achievable traction, stay left of the adhesion peak.

Per control step (vectorised over envs)::

    F_target = max(min(F_demand, F_peak), F_floor)          achievable traction per wheel [N]
    r_traction = clip(1 - |F_mean - F_target| / F_target, -1, 1)
    r_creep    = -min(max(|xi_max| / xi_peak - 1, 0), 5)     how far past the peak (relative), capped
    r_past     = -1 if |xi_max| > xi_peak else 0             any excursion past the peak
    r_rate     = -(a_k - a_{k-1})^2                          torque-command rate (normalised action)
    r_term     = -1 on the step that terminates (runaway slip), else 0
    reward     = w_traction r_traction + w_creep r_creep + w_past r_past + w_rate r_rate + w_termination r_term

``F_demand`` is the driver's torque demand (a fraction of ``min(T_max, P_max / omega)``) capped by the
drive's steady-state torque capability, both at the motor speed of a wheel rolling at the vehicle's
speed, converted to the wheel (``n_i T / (2 r)``); ``F_peak`` the
peak of the current adhesion curve at the current speed, ``F_mean`` the true adhesion force averaged over
the step, ``F_floor`` = 1 % of the force at the drive's torque limit (so coasting stays well defined).
The per-step reward lies in ``[-(w_traction + 5 w_creep + w_past + 4 w_rate + w_termination), w_traction]``.
Near the peak the traction term hardly changes with creepage (the curve is flat there), so ``r_past``
makes the stable side clearly better than balancing just beyond the peak.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from railgym._validation import check_nonnegative


@dataclass(frozen=True, kw_only=True)
class RewardWeights:
    """Weights of the reward terms (a misspelt weight is an error, not a silent zero)."""

    traction: float = 1.0
    creep: float = 1.0
    past_peak: float = 0.5
    torque_rate: float = 0.5
    termination: float = 10.0

    def __post_init__(self) -> None:
        for f in fields(self):
            check_nonnegative("RewardWeights", f.name, getattr(self, f.name))

    @property
    def bounds(self) -> tuple[float, float]:
        low = self.traction + 5.0 * self.creep + self.past_peak + 4.0 * self.torque_rate + self.termination
        return (-low, self.traction)


def reward_terms(f_mean, f_demand, f_peak, xi_max, xi_peak, action, prev_action, terminated, f_floor):
    """The unweighted terms (arrays of shape (N,)) of the module doc."""
    f_target = np.maximum(np.minimum(f_demand, f_peak), f_floor)
    r_traction = np.clip(1.0 - np.abs(f_mean - f_target) / f_target, -1.0, 1.0)
    excess = np.abs(xi_max) / np.maximum(xi_peak, 1e-6) - 1.0
    r_creep = -np.minimum(np.maximum(excess, 0.0), 5.0)
    r_past = -(excess > 0.0).astype(float)
    r_rate = -((action - prev_action) ** 2)
    r_term = -np.asarray(terminated, dtype=float)
    return {"traction": r_traction, "creep": r_creep, "past_peak": r_past, "torque_rate": r_rate,
            "termination": r_term,
            "f_target": f_target}


def combine(terms: dict, w: RewardWeights) -> np.ndarray:
    return (w.traction * terms["traction"] + w.creep * terms["creep"] + w.past_peak * terms["past_peak"]
            + w.torque_rate * terms["torque_rate"] + w.termination * terms["termination"])
