"""The whole env step, compiled: action bookkeeping, the pipeline, reward, termination, observation, info.

:func:`env_step_kernel` is what ``EnvCore.step`` calls once per step for all N axles:

1. the action is clipped to its bounds (clips counted) and mapped to the torque command by the action
   design (``railgym.envs.actions``); the driver's demand is read at the step's start;
2. the control-step pipeline (``railgym.envs.pipeline``) advances every axle;
3. the demanded force (the demand on the nameplate envelope, capped by the drive's capability), the
   reward (``railgym.envs.reward.reward_kernel``), termination and truncation;
4. the observation frame (the module doc of ``railgym.envs.readhesion``), pushed onto the history;
5. every numeric info value, in its unit, as one row of ``StepOutputs.info`` (``INFO_FIELDS``).

Python only draws the random numbers (the generators are numpy's) and wraps the arrays.
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from railgym.envs import pipeline as pl
from railgym.envs.actions import A_DEMAND_FRACTION, action_torque_kernel
from railgym.envs.reward import TERM_NAMES, reward_kernel

V_SCALE = 30.0  # [m/s] speed normalisation (the presets' upper speed)
OBS_CLIP = 10.0

#: Numeric info values in the order of the info array (keys carry units).
INFO_FIELDS = (
    "creepage", "max_creepage_step", "slip_speed_mps", "max_slip_speed_step_mps", "adhesion_force_n",
    "adhesion_force_mean_n", "peak_force_n", "peak_force_mean_n", "peak_creepage", "vehicle_speed_mps",
    "position_m", "mu_0", "motor_speed_radps", "motor_speed_est_radps", "motor_torque_nm", "load_torque_nm",
    "load_torque_est_nm", "torque_ref_nm", "voltage_modulation", "wear_increment_j", "time_past_peak_s",
    "estimator_nis", "estimator_trace_p", "estimator_recoveries", "estimator_resets", "estimator_healthy",
    "estimator_nis_window", "estimator_nis_consistent", "time_s", "adhesion_force_est_n",
    "adhesion_force_est_std_n", "demand_fraction", "demand_force_n", "target_force_n", "torque_cmd_nm",
)
#: The pipeline column behind each of the first info values.
_INFO_FROM_PIPELINE = (pl.Q_XI, pl.Q_XI_MAX, pl.Q_SLIP, pl.Q_SLIP_MAX, pl.Q_F, pl.Q_F_MEAN, pl.Q_F_PEAK,
                       pl.Q_F_PEAK_MEAN, pl.Q_XI_PEAK, pl.Q_V, pl.Q_S, pl.Q_MU0, pl.Q_W, pl.Q_W_HAT, pl.Q_TE, pl.Q_TL,
                       pl.Q_TL_HAT, pl.Q_TREF, pl.Q_UMOD, pl.Q_WEAR, pl.Q_PAST_PEAK, pl.Q_NIS, pl.Q_TRACE_P,
                       pl.Q_RECOVER, pl.Q_RESETS, pl.Q_HEALTHY, pl.Q_NIS_WINDOW, pl.Q_NIS_OK)
INFO_FROM_PIPELINE = np.array(_INFO_FROM_PIPELINE, dtype=np.int64)
(I_TIME, I_F_EST, I_F_EST_STD, I_DEMAND, I_F_DEMAND, I_F_TARGET, I_T_CMD) = (
    INFO_FIELDS.index(n) for n in ("time_s", "adhesion_force_est_n", "adhesion_force_est_std_n", "demand_fraction",
                                   "demand_force_n", "target_force_n", "torque_cmd_nm"))
#: After the numeric values: the reward terms (``TERM_NAMES``), the clip flag, the rail segment index.
I_TERMS = len(INFO_FIELDS)
I_CLIPPED = I_TERMS + len(TERM_NAMES)
I_SEGMENT = I_CLIPPED + 1
INFO_SIZE = I_SEGMENT + 1


class TaskModel(NamedTuple):
    """The task's constants: nameplate (``t_max`` [N m], ``p_max`` [W], ``n_i``, ``r`` [m]), the drive's
    capability table (``cap_w`` [rad/s], ``cap_t`` [N m]), the observation scales (``w_scale`` [rad/s],
    ``a_scale`` [rad/s^2], ``f_n`` [N]), ``dt`` [s], ``f_floor`` [N], ``f_ref`` [N] (the traction term's
    reference force; 0: each step's target), the reward weights (``TERM_NAMES`` order), ``max_creepage``
    (inf: none), the ground-speed noise [m/s], the observation layout flags (ground-speed sensor,
    estimator-health entries, privileged truth) and the action design (``railgym.envs.actions``: its code,
    bounds and ``T_min`` [N m])."""

    t_max: float
    p_max: float
    n_i: float
    r: float
    cap_w: np.ndarray
    cap_t: np.ndarray
    w_scale: float
    a_scale: float
    f_n: float
    dt: float
    f_floor: float
    f_ref: float
    weights: np.ndarray
    max_creepage: float
    ground_noise: float
    ground_sensor: bool
    estimator_obs: bool
    privileged: bool
    action_design: int
    action_lo: float
    action_hi: float
    t_min: float


class TaskState(NamedTuple):
    """The task's per-axle state: previous action and speed estimate, clip counts, episode durations [s], the
    demand tables (``demand_t`` [s], ``demand_f`` [-], (N, K), ``demand_n`` points used), the observation
    history (N, history, frame), ln of the torque command (the ``log_rate`` action design)."""

    prev_action: np.ndarray
    prev_w_hat: np.ndarray
    clip_count: np.ndarray
    durations: np.ndarray
    demand_t: np.ndarray
    demand_f: np.ndarray
    demand_n: np.ndarray
    hist: np.ndarray
    log_torque: np.ndarray


class Pipeline(NamedTuple):
    """The pipeline's inputs and outputs (``railgym.envs.pipeline``)."""

    n_samples: int
    state: pl.EnvState
    model: pl.EnvModel
    rails: pl.EnvRails
    sensors: pl.EnvSensors
    health: pl.EnvHealth
    out: np.ndarray


class StepOutputs(NamedTuple):
    """What a step returns: ``obs`` (N, dim) float32, ``reward`` (N,), ``terminated``, ``truncated`` (N,) bool,
    ``info`` (N, INFO_SIZE)."""

    obs: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    info: np.ndarray


@nb.njit(cache=True, inline="always")
def demand_kernel(i, t, ts):
    n = ts.demand_n[i]
    return np.interp(t, ts.demand_t[i, :n], ts.demand_f[i, :n])


@nb.njit(cache=True)
def observation_frame_kernel(i, ground, pipe, task, ts, frame):
    """Axle ``i``'s newest observation frame from the pipeline's outputs (estimates only, plus the truth
    columns with ``privileged``) into ``frame``; ``ground`` is the ground-speed sensor's standard normal."""
    o = pipe.out[i]
    w_hat = o[pl.Q_W_HAT]
    accel = (w_hat - ts.prev_w_hat[i]) / task.dt
    frame[0] = w_hat / task.w_scale
    frame[1] = accel / task.a_scale
    frame[2] = o[pl.Q_TL_HAT] / task.t_max
    frame[3] = task.n_i * o[pl.Q_TL_HAT] / (2.0 * task.r) / task.f_n
    frame[4] = demand_kernel(i, pipe.state.t[i], ts)
    frame[5] = ts.prev_action[i]
    k = 6
    if task.ground_sensor:
        frame[k] = (o[pl.Q_V] + ground * task.ground_noise) / V_SCALE
        k += 1
    if task.estimator_obs:
        frame[k] = o[pl.Q_HEALTHY]
        frame[k + 1] = np.log10(max(o[pl.Q_NIS_WINDOW], 1e-6) / 2.0)
        frame[k + 2] = np.sqrt(max(o[pl.Q_TL_VAR], 0.0)) / task.t_max
        k += 3
    if task.privileged:
        frame[k] = o[pl.Q_XI]
        frame[k + 1] = o[pl.Q_XI_PEAK]
        frame[k + 2] = o[pl.Q_V] / V_SCALE
    for j in range(frame.shape[0]):
        frame[j] = min(max(frame[j], -OBS_CLIP), OBS_CLIP)


@nb.njit(cache=True)
def reset_observation_kernel(i, ground, pipe, task, ts, obs):
    """After a reset of axle ``i``: every history frame is the first observation; writes ``obs[i]``."""
    h = ts.hist[i]
    observation_frame_kernel(i, ground, pipe, task, ts, h[0])
    for k in range(1, h.shape[0]):
        h[k] = h[0]
    _write_obs(h, obs[i])


@nb.njit(cache=True, inline="always")
def _write_obs(h, row):
    m = h.shape[1]
    for k in range(h.shape[0]):
        for j in range(m):
            row[k * m + j] = np.float32(h[k, j])


@nb.njit(cache=True, inline="always")
def _segment(i, pipe):
    """The index of the rail segment axle ``i`` is on (time or position axis)."""
    rails = pipe.rails
    key = pipe.state.t[i] if rails.axis[i] == 0 else pipe.out[i, pl.Q_S]
    starts = rails.starts[i]
    k = 0
    for j in range(1, starts.shape[0]):
        if starts[j] <= key:
            k = j
    return k


@nb.njit(cache=True)
def _before(actions, pipe, task, ts, res, t_cmd):
    for i in range(actions.shape[0]):
        a = actions[i]
        info = res.info[i]
        clipped = a < task.action_lo or a > task.action_hi
        if clipped:
            ts.clip_count[i] += 1
        a = min(max(a, task.action_lo), task.action_hi)
        actions[i] = a
        info[I_CLIPPED] = 1.0 if clipped else 0.0
        demand = demand_kernel(i, pipe.state.t[i], ts)
        info[I_DEMAND] = demand
        t_demand = 0.0
        if task.action_design == A_DEMAND_FRACTION:  # the demand on the envelope at the estimated speed
            t_demand = demand * min(task.t_max, task.p_max / max(abs(pipe.out[i, pl.Q_W_HAT]), 1e-9))
        t_cmd[i], ts.log_torque[i] = action_torque_kernel(task.action_design, a, task.t_max, task.t_min, t_demand,
                                                          ts.log_torque[i])
        info[I_T_CMD] = t_cmd[i]


@nb.njit(cache=True)
def _after(actions, ground, pipe, task, ts, res):
    terms = np.zeros(len(TERM_NAMES))
    k_f = task.n_i / (2.0 * task.r)
    for i in range(actions.shape[0]):
        o = pipe.out[i]
        info = res.info[i]
        a = actions[i]
        # The demanded force: the demand on the nameplate envelope, capped by the capability (rolling speed).
        w = abs(o[pl.Q_V]) * task.n_i / task.r
        avail = min(task.t_max, task.p_max / max(abs(w), 1e-9))
        deliverable = min(info[I_DEMAND] * avail, np.interp(w, task.cap_w, task.cap_t))
        f_demand = deliverable * task.n_i / (2.0 * task.r)
        term = abs(o[pl.Q_XI]) > task.max_creepage
        res.terminated[i] = term
        res.truncated[i] = (pipe.state.t[i] >= ts.durations[i] - 1e-9) and not term
        r, f_target = reward_kernel(o[pl.Q_F_MEAN], f_demand, o[pl.Q_F_PEAK_MEAN], o[pl.Q_XI_MAX], o[pl.Q_XI_PEAK],
                                    a, ts.prev_action[i], term, task.f_floor, task.f_ref, task.weights, terms)
        res.reward[i] = r
        ts.prev_action[i] = a
        h = ts.hist[i]
        for k in range(h.shape[0] - 1, 0, -1):
            h[k] = h[k - 1]
        observation_frame_kernel(i, ground[i], pipe, task, ts, h[0])
        _write_obs(h, res.obs[i])
        ts.prev_w_hat[i] = o[pl.Q_W_HAT]
        for j in range(INFO_FROM_PIPELINE.shape[0]):
            info[j] = o[INFO_FROM_PIPELINE[j]]
        info[I_TIME] = pipe.state.t[i]
        info[I_F_EST] = k_f * o[pl.Q_TL_HAT]
        info[I_F_EST_STD] = k_f * np.sqrt(max(o[pl.Q_TL_VAR], 0.0))
        info[I_F_DEMAND] = f_demand
        info[I_F_TARGET] = f_target
        for j in range(len(TERM_NAMES)):
            info[I_TERMS + j] = terms[j]
        info[I_SEGMENT] = _segment(i, pipe)


@nb.njit(cache=True)
def env_step_kernel(actions, noise, ground, pipe, task, ts, res):
    """One env step of all axles (the module doc); ``actions`` (N,) finite, clipped in place; ``noise``
    (N, n_samples, 2) and ``ground`` (N,) standard normal."""
    t_cmd = np.empty(actions.shape[0])
    _before(actions, pipe, task, ts, res, t_cmd)
    pl.control_step_kernel(pipe.n_samples, t_cmd, noise, pipe.state, pipe.model, pipe.rails, pipe.sensors,
                           pipe.health, pipe.out)
    _after(actions, ground, pipe, task, ts, res)


@nb.njit(cache=True)
def env_step_parallel_kernel(actions, noise, ground, pipe, task, ts, res):
    """``env_step_kernel`` with the axles' physics spread over numba's threads (the same numbers)."""
    t_cmd = np.empty(actions.shape[0])
    _before(actions, pipe, task, ts, res, t_cmd)
    pl.control_step_parallel_kernel(pipe.n_samples, t_cmd, noise, pipe.state, pipe.model, pipe.rails,
                                    pipe.sensors, pipe.health, pipe.out)
    _after(actions, ground, pipe, task, ts, res)


__all__ = ["INFO_FIELDS", "Pipeline", "StepOutputs", "TaskModel", "TaskState", "env_step_kernel",
           "env_step_parallel_kernel", "observation_frame_kernel", "reset_observation_kernel"]
