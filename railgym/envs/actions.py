"""Action designs of ``railgym/ReAdhesion-v0``: how the agent's number becomes the torque command.

``action=`` (an env option) selects one; every design clips the action to its bounds and counts the clips
(``info["action_clip_count"]``); the previous-action observation entry and the reward's torque-rate term
use the (clipped) action in the design's own units.

| design | action bounds | torque command T [N m] |
|---|---|---|
| ``"torque"`` (default) | [-1, 1] | ``a T_max`` |
| ``"demand_fraction"`` | [-1, 1] | ``f T_demand``, ``f = 0.75 (a + 1)`` in [0, 1.5], ``T_demand`` below |
| ``"log_torque"`` | [-1, 1] | ``T_min (T_max / T_min) ** ((a + 1) / 2)`` (log-spaced, ``T_min = T_max / 1000``) |
| ``"log_rate"`` | [-1, 1] | ``ln T_k = clip(ln T_{k-1} + a ln 2, ln T_min, ln T_max)`` (x2 per step at most) |

``T_demand = demand min(T_max, P_max / abs(omega_hat))`` is the driver's demanded torque on the drive's
nameplate envelope, ``omega_hat`` the estimated motor speed at the step's start (what a drive knows);
``a = 1/3`` delivers the demand, ``a = 1`` asks for 1.5 times it (the drive's limits still apply). All
bounds are [-1, 1], the normalised range RL libraries expect. With ``"log_rate"`` the torque starts each
episode at ``T_start = 0.025 T_max`` (90 N m on ``traction``: below the very-low-rail peak at any speed,
where the sensorless PI's start ramp begins too); from ``T_min`` an agent would need ten doublings before
it delivers anything. The designs other than ``"torque"`` command traction only (T > 0) except
``demand_fraction`` at ``a = -1`` (no torque). :func:`torque_from_action` and :func:`action_from_torque` are
the mapping and its inverse (for analysis and for wrapping controllers that output torques).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

ACTION_DESIGNS = ("torque", "demand_fraction", "log_torque", "log_rate")
A_TORQUE, A_DEMAND_FRACTION, A_LOG_TORQUE, A_LOG_RATE = range(len(ACTION_DESIGNS))
#: (low, high) action bounds of each design.
ACTION_BOUNDS = {"torque": (-1.0, 1.0), "demand_fraction": (-1.0, 1.0), "log_torque": (-1.0, 1.0),
                 "log_rate": (-1.0, 1.0)}
DEMAND_FRACTION_MAX = 1.5  # the demand fraction at a = 1
LOG_TORQUE_DECADES = 3.0  # T_min = T_max / 10**3
LOG_RATE_STEP = math.log(2.0)  # the largest change of ln T per step (a = +-1)
LOG_RATE_START = 0.025  # the log_rate torque at the start of each episode (fraction of T_max)


def torque_floor(t_max: float) -> float:
    """``T_min`` of the log designs [N m]."""
    return t_max / 10.0**LOG_TORQUE_DECADES


def log_rate_start(t_max: float) -> float:
    """``ln T_start``: the ``log_rate`` design's log torque at the start of an episode."""
    return math.log(LOG_RATE_START * t_max)


@nb.njit(cache=True)
def action_torque_kernel(design, a, t_max, t_min, t_demand, log_prev):
    """(torque command [N m], new ln T) for the clipped action ``a`` of ``design``; ``t_demand`` [N m] is the
    demanded torque (``demand_fraction``), ``log_prev`` the previous ln T (``log_rate``)."""
    if design == A_TORQUE:
        return a * t_max, log_prev
    if design == A_DEMAND_FRACTION:
        return 0.5 * DEMAND_FRACTION_MAX * (a + 1.0) * t_demand, log_prev
    lo, hi = math.log(t_min), math.log(t_max)
    if design == A_LOG_TORQUE:
        lt = lo + 0.5 * (a + 1.0) * (hi - lo)
    else:
        lt = min(max(log_prev + a * LOG_RATE_STEP, lo), hi)
    return math.exp(lt), lt


def torque_from_action(design: str, a, t_max: float, t_demand=0.0, log_prev=None) -> np.ndarray:
    """The torque command [N m] of actions ``a`` (clipped to the design's bounds) for ``design``."""
    code = ACTION_DESIGNS.index(design)
    lo, hi = ACTION_BOUNDS[design]
    a = np.clip(np.asarray(a, dtype=float), lo, hi)
    t_demand = np.broadcast_to(np.asarray(t_demand, dtype=float), a.shape)
    prev = np.broadcast_to(log_rate_start(t_max) if log_prev is None else np.asarray(log_prev, float), a.shape)
    out = np.empty(a.shape)
    for idx in np.ndindex(a.shape):
        out[idx] = action_torque_kernel(code, float(a[idx]), float(t_max), torque_floor(t_max), float(t_demand[idx]),
                                        float(prev[idx]))[0]
    return out


def action_from_torque(design: str, torque, t_max: float, t_demand=0.0, log_prev=None) -> np.ndarray:
    """The inverse of :func:`torque_from_action`: the action that commands ``torque`` [N m] (clipped to the
    design's bounds where the torque is outside its reach)."""
    lo, hi = ACTION_BOUNDS[design]
    torque = np.asarray(torque, dtype=float)
    t_min = torque_floor(t_max)
    if design == "torque":
        a = torque / t_max
    elif design == "demand_fraction":
        t_demand = np.asarray(t_demand, dtype=float)
        frac = np.divide(torque, t_demand, out=np.zeros(np.broadcast(torque, t_demand).shape), where=t_demand > 0)
        a = 2.0 * frac / DEMAND_FRACTION_MAX - 1.0
    else:
        lt = np.log(np.clip(torque, t_min, t_max))
        if design == "log_torque":
            a = 2.0 * (lt - math.log(t_min)) / (math.log(t_max) - math.log(t_min)) - 1.0
        else:
            prev = log_rate_start(t_max) if log_prev is None else np.asarray(log_prev, dtype=float)
            a = (lt - prev) / LOG_RATE_STEP
    return np.clip(a, lo, hi)


__all__ = ["ACTION_BOUNDS", "ACTION_DESIGNS", "action_from_torque", "action_torque_kernel", "log_rate_start",
           "torque_from_action"]
