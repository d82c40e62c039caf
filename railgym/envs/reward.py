"""Reward of the re-adhesion task: deliver the achievable traction, stay left of the adhesion peak.

Per control step (vectorised over envs)::

    F_target = max(min(F_demand, F_peak), F_floor)          achievable traction per wheel [N]
    r_traction = clip(1 - |F_mean - F_target| / F_ref, -1, 1)     F_ref = F_target, or F_drive (below)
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
``traction_reference`` chooses ``F_ref``: ``"target"`` (the default) scores each step's traction relative
to what that step allows, so a step on very-low rail weighs as much as one on dry rail; ``"drive"`` divides
by ``F_drive``, the force at the drive's torque limit (a constant), so that the episode's traction term
sums the traction lost in newtons, as the benchmark's utilisation (delivered / achievable impulse) does.
The per-step reward lies in ``[-(w_traction + 5 w_creep + w_past + 4 w_rate + w_termination), w_traction]``.
Near the peak the traction term hardly changes with creepage (the curve is flat there), so ``r_past``
makes the stable side clearly better than balancing just beyond the peak.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from railgym._validation import check_nonnegative

#: The reward's terms, in the order of ``RewardWeights``' weight fields and of :func:`reward_kernel`'s output.
TERM_NAMES = ("traction", "creep", "past_peak", "torque_rate", "termination")
R_TRACTION, R_CREEP, R_PAST, R_RATE, R_TERM = range(len(TERM_NAMES))
#: The traction term's reference force: each step's achievable force, or the force at the drive's limit.
TRACTION_REFERENCES = ("target", "drive")


@dataclass(frozen=True, kw_only=True)
class RewardWeights:
    """Weights of the reward terms (a misspelt weight is an error, not a silent zero), and the traction
    term's reference force (``"target"`` or ``"drive"``, the module doc)."""

    traction: float = 1.0
    creep: float = 1.0
    past_peak: float = 0.5
    torque_rate: float = 0.5
    termination: float = 10.0
    traction_reference: str = "target"

    def __post_init__(self) -> None:
        for name in TERM_NAMES:
            check_nonnegative("RewardWeights", name, getattr(self, name))
        if self.traction_reference not in TRACTION_REFERENCES:
            raise ValueError(f"RewardWeights.traction_reference must be one of {', '.join(TRACTION_REFERENCES)}, "
                             f"got {self.traction_reference!r}")

    def reference_force(self, f_drive: float) -> float:
        """``F_ref`` for the compiled step: ``f_drive`` [N] with ``"drive"``, 0 (each step's F_target) with
        ``"target"``."""
        return float(f_drive) if self.traction_reference == "drive" else 0.0

    @property
    def bounds(self) -> tuple[float, float]:
        low = self.traction + 5.0 * self.creep + self.past_peak + 4.0 * self.torque_rate + self.termination
        return (-low, self.traction)


def weight_vector(w: RewardWeights) -> np.ndarray:
    """The weights in ``TERM_NAMES`` order, for the compiled step."""
    return np.array([getattr(w, n) for n in TERM_NAMES], dtype=float)


@nb.njit(cache=True)
def reward_kernel(f_mean, f_demand, f_peak, xi_max, xi_peak, action, prev_action, terminated, f_floor, f_ref,
                  weights, terms):
    """One axle's reward (the module doc); writes the unweighted terms (``TERM_NAMES``) into ``terms`` and
    returns (reward, F_target). ``f_ref`` > 0 is the traction term's fixed reference force, else F_target."""
    f_target = max(min(f_demand, f_peak), f_floor)
    ref = f_ref if f_ref > 0.0 else f_target
    terms[R_TRACTION] = min(max(1.0 - abs(f_mean - f_target) / ref, -1.0), 1.0)
    excess = abs(xi_max) / max(xi_peak, 1e-6) - 1.0
    terms[R_CREEP] = -min(max(excess, 0.0), 5.0)
    terms[R_PAST] = -(1.0 if excess > 0.0 else 0.0)
    terms[R_RATE] = -((action - prev_action) ** 2)
    terms[R_TERM] = -(1.0 if terminated else 0.0)
    r = weights[R_TRACTION] * terms[R_TRACTION]
    for k in range(R_CREEP, len(TERM_NAMES)):
        r = r + weights[k] * terms[k]
    return r, f_target


def reward_terms(f_mean, f_demand, f_peak, xi_max, xi_peak, action, prev_action, terminated, f_floor,
                 f_ref: float = 0.0):
    """The unweighted terms (arrays of shape (N,)) of the module doc, and ``f_target`` (``f_ref`` > 0: the
    traction term's fixed reference force)."""
    arrays = [np.asarray(v, dtype=float).reshape(-1) for v in (f_mean, f_demand, f_peak, xi_max, xi_peak, action,
                                                                prev_action)]
    term = np.asarray(terminated, dtype=bool).reshape(-1)
    n = arrays[0].size
    out = np.zeros((n, len(TERM_NAMES)))
    f_target = np.zeros(n)
    for i in range(n):
        _, f_target[i] = reward_kernel(*(v[i] for v in arrays), bool(term[i]), float(f_floor), float(f_ref),
                                       np.zeros(len(TERM_NAMES)), out[i])
    terms = {name: out[:, k] for k, name in enumerate(TERM_NAMES)}
    terms["f_target"] = f_target
    return terms


def combine(terms: dict, w: RewardWeights) -> np.ndarray:
    """The weighted sum of the terms (as :func:`reward_kernel` sums them)."""
    r = w.traction * terms["traction"]
    for name in TERM_NAMES[1:]:
        r = r + getattr(w, name) * terms[name]
    return r
