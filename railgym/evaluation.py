"""One evaluator for every controller: run an episode, record the truth, compute the benchmark metrics.

A controller is anything with the stable-baselines3 predictor protocol
``predict(obs, state=None, episode_start=None, deterministic=True) -> (action, state)``: the baselines
of ``agents/`` and SB3 policies (through :class:`agents.rl.SB3Policy`) alike.

Metrics of one episode (:func:`episode_metrics`), from the per-step ``info`` truth:

| key | unit | definition |
|---|---|---|
| utilisation | - | eta = sum(F_mean dt) / sum(min(F_demand, F_peak) dt), achieved / achievable (1 = limit) |
| time_past_peak_frac | - | time with the creepage beyond the adhesion peak's / episode time |
| max_creepage | - | maximum creepage |
| max_slip_speed_mps | m/s | maximum slip speed omega_w r - V |
| recovery_time_s | s | mean time from an adhesion drop to recovery (below) |
| n_adhesion_drops | - | number of such drops |
| n_unrecovered_drops | - | drops not recovered from by the end (each counts the rest of the episode) |
| traction_lost_ns | N s | 2 wheels x sum(max(F_target - F_mean, 0) dt): tractive effort lost |
| wear_energy_j | J | sum of F_a x slip speed x dt over both wheels (a wear proxy) |
| torque_rms_nm | N m | RMS of the drive's torque reference |
| torque_rate_rms_nmps | N m/s | RMS of its rate of change |
| adhesion_force_rmse_n | N | RMS error of the estimated adhesion force |
| terminated | - | the episode ended in runaway slip |
| duration_s | s | simulated time |

``F_demand`` is the demanded traction the drive can deliver: the driver's demand capped by the drive's
steady-state torque capability at the vehicle's speed (``railgym.physics.capability``), so that 1 is
reachable at every speed (above base speed the voltage, not ``P_max / omega``, limits the torque). The
utilisation is NaN when less than ``MIN_ACHIEVABLE_NS`` (1e-6 N s) was achievable over the episode.

An adhesion drop is a fall of the peak force by at least 20 % within 0.5 s; the axle has recovered when
the creepage is back left of the peak and F_mean >= 0.9 F_target for 0.2 s. An unrecovered drop counts
the rest of the episode.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np

TRACE_KEYS = ("time_s", "creepage", "peak_creepage", "max_creepage_step", "slip_speed_mps", "adhesion_force_n",
              "adhesion_force_mean_n", "adhesion_force_est_n", "peak_force_n", "peak_force_mean_n",
              "demand_force_n", "target_force_n", "torque_cmd_nm", "torque_ref_nm", "vehicle_speed_mps",
              "time_past_peak_s", "wear_increment_j", "mu_0", "motor_speed_radps", "motor_speed_est_radps",
              "load_torque_nm", "load_torque_est_nm")

DROP_FRACTION = 0.2
DROP_WINDOW_S = 0.5
RECOVERED_HOLD_S = 0.2
RECOVERED_FORCE_FRACTION = 0.9
MIN_ACHIEVABLE_NS = 1e-6  # [N s] below this achievable impulse the utilisation is undefined (NaN)


@dataclass
class Episode:
    """One evaluated episode: its record (metrics and labels), the per-step trace and the sum of the env's
    rewards (the episode return; its length is ``len(trace["time_s"])``)."""

    record: dict
    trace: dict[str, np.ndarray]
    episode_return: float = float("nan")


def run_episode(controller, env: gym.Env, seed: int, scenario=None, max_steps: int | None = None) -> Episode:
    """Run ``controller`` on ``env`` from ``reset(seed=seed)`` (optionally ``options={"scenario": ...}``)."""
    options = {"scenario": scenario} if scenario is not None else None
    obs, info0 = env.reset(seed=seed, options=options)
    state = None
    start = np.array([True])
    trace: dict[str, list] = {k: [] for k in TRACE_KEYS}
    n = 0
    ret = 0.0
    terminated = False
    while True:
        action, state = controller.predict(obs[None, :], state=state, episode_start=start, deterministic=True)
        start = np.array([False])
        obs, reward, terminated, truncated, info = env.step(np.asarray(action, dtype=np.float32).reshape(-1))
        ret += float(reward)
        for k in TRACE_KEYS:
            trace[k].append(info[k])
        n += 1
        if terminated or truncated or (max_steps is not None and n >= max_steps):
            break
    arrays = {k: np.asarray(v, dtype=float) for k, v in trace.items()}
    dt = env.unwrapped.nameplate.dt
    record = {"scenario": info0["scenario"], "seed": int(seed)}
    record.update(episode_metrics(arrays, dt, terminated=bool(terminated)))
    return Episode(record, arrays, ret)


def run_episodes(controller, venv, seeds, scenarios=None, max_steps: int | None = None) -> list[Episode]:
    """Run ``controller`` on every sub-env of ``venv`` (a :class:`railgym.envs.vector.ReAdhesionVectorEnv`)
    at once, sub-env ``i`` from seed ``seeds[i]`` and scenario ``scenarios[i]``, each until its episode ends:
    one batched ``predict`` and one batched step per control step, for all the episodes.

    ``controller.predict`` gets one row per episode. For a controller whose rows do not interact (every
    shipped one, see :func:`batch_invariant`) each episode's record and trace equal bit for bit those of
    :func:`run_episode` on a single env with the same options, seed and scenario (a test); the batch only
    saves the per-step overhead of Python, numpy and the compiled call.
    """
    n = venv.num_envs
    seeds = [int(s) for s in seeds]
    if len(seeds) != n:
        raise ValueError(f"run_episodes: {len(seeds)} seeds for {n} envs")
    options = None if scenarios is None else {"scenario": list(scenarios)}
    obs, info0 = venv.reset(seed=seeds, options=options)
    state = None
    start = np.ones(n, dtype=bool)
    steps: dict[str, list] = {k: [] for k in TRACE_KEYS}
    length = np.zeros(n, dtype=np.int64)
    ended = np.zeros(n, dtype=bool)  # terminated, truncated or at max_steps
    terminated = np.zeros(n, dtype=bool)
    ret = np.zeros(n)
    while not ended.all():
        action, state = controller.predict(obs, state=state, episode_start=start, deterministic=True)
        start = np.zeros(n, dtype=bool)
        obs, reward, term, trunc, info = venv.step(np.asarray(action, dtype=np.float32).reshape(n, -1))
        for k in TRACE_KEYS:
            steps[k].append(info[k])
        live = ~ended
        ret = np.where(live, ret + reward, ret)
        length[live] += 1
        terminated |= live & term
        ended |= live & (term | trunc)
        if max_steps is not None:
            ended |= length >= max_steps
    columns = {k: np.asarray(v, dtype=float) for k, v in steps.items()}  # (steps, n)
    dt = venv.nameplate.dt
    episodes = []
    for i in range(n):
        arrays = {k: np.ascontiguousarray(c[:length[i], i]) for k, c in columns.items()}
        record = {"scenario": str(info0["scenario"][i]), "seed": seeds[i]}
        record.update(episode_metrics(arrays, dt, terminated=bool(terminated[i])))
        episodes.append(Episode(record, arrays, float(ret[i])))
    return episodes


def batch_invariant(controller) -> bool:
    """Whether ``controller`` computes each row of a batched ``predict`` as it would alone, bit for bit: the
    shipped baselines and bases (elementwise numpy), SB3 policies evaluated by :class:`agents.rl.SB3Policy`'s
    row-wise forward pass and residual compositions of both. A controller says so with a
    ``batch_invariant`` attribute; without one it is run one episode at a time."""
    return bool(getattr(controller, "batch_invariant", False))


def adhesion_events(t: np.ndarray, f_peak: np.ndarray, drop: float | None = None, rise: float | None = None,
                    window_s: float = DROP_WINDOW_S) -> list[int]:
    """Indices where the peak force has fallen by at least ``drop`` (a fraction), or risen by at least
    ``rise``, against its extreme over the previous ``window_s`` (one index per event: after an event the
    search resumes one window later). Exactly one of ``drop`` and ``rise`` is given."""
    if (drop is None) == (rise is None):
        raise ValueError("adhesion_events: give exactly one of drop and rise")
    events = []
    if t.size < 2:
        return events
    dt = t[1] - t[0]
    lag = max(1, int(round(window_s / dt)))
    k = lag
    while k < t.size:
        if drop is not None:
            ref = f_peak[k - lag:k].max()
            hit = ref > 0 and f_peak[k] <= (1.0 - drop) * ref
        else:
            ref = f_peak[k - lag:k].min()
            hit = ref > 0 and f_peak[k] >= (1.0 + rise) * ref
        if hit:
            events.append(k)
            k += lag  # the same event is not counted twice
        else:
            k += 1
    return events


def _adhesion_drops(t: np.ndarray, f_peak: np.ndarray) -> list[int]:
    """Indices where the peak force has fallen by >= DROP_FRACTION within DROP_WINDOW_S (one per drop)."""
    return adhesion_events(t, f_peak, drop=DROP_FRACTION, window_s=DROP_WINDOW_S)


def episode_metrics(tr: dict[str, np.ndarray], dt: float, terminated: bool = False) -> dict:
    """The metrics of the module doc from a trace (arrays per step, step length ``dt``)."""
    t = tr["time_s"]
    n = t.size
    f_mean = tr["adhesion_force_mean_n"]
    f_achievable = np.minimum(tr["demand_force_n"], tr["peak_force_mean_n"])
    f_target = tr["target_force_n"]
    denom = np.sum(np.maximum(f_achievable, 0.0)) * dt
    utilisation = float(np.sum(f_mean) * dt / denom) if denom >= MIN_ACHIEVABLE_NS else float("nan")
    past = float(np.sum(tr["time_past_peak_s"]) / (n * dt)) if n else 0.0
    # Recovery after adhesion drops.
    hold = max(1, int(round(RECOVERED_HOLD_S / dt)))
    ok = (np.abs(tr["creepage"]) <= tr["peak_creepage"]) & (f_mean >= RECOVERED_FORCE_FRACTION * f_target)
    recoveries = []
    unrecovered = 0
    for k in _adhesion_drops(t, tr["peak_force_n"]):
        rec = None
        run = 0
        for j in range(k, n):
            run = run + 1 if ok[j] else 0
            if run >= hold:
                rec = (j - hold + 1 - k) * dt
                break
        unrecovered += rec is None
        recoveries.append((n - k) * dt if rec is None else rec)
    torque = tr["torque_ref_nm"]
    rate = np.diff(torque) / dt if n > 1 else np.zeros(1)
    f_err = tr["adhesion_force_est_n"] - tr["adhesion_force_n"]
    return {
        "utilisation": utilisation,
        "time_past_peak_frac": past,
        "max_creepage": float(np.max(np.abs(tr["creepage"]))) if n else 0.0,
        "max_slip_speed_mps": float(np.max(np.abs(tr["slip_speed_mps"]))) if n else 0.0,
        "recovery_time_s": float(np.mean(recoveries)) if recoveries else 0.0,
        "n_adhesion_drops": len(recoveries),
        "n_unrecovered_drops": int(unrecovered),
        "traction_lost_ns": float(2.0 * np.sum(np.maximum(f_target - f_mean, 0.0)) * dt),
        "wear_energy_j": float(np.sum(tr["wear_increment_j"])),
        "torque_rms_nm": float(np.sqrt(np.mean(torque**2))) if n else 0.0,
        "torque_rate_rms_nmps": float(np.sqrt(np.mean(rate**2))),
        "adhesion_force_rmse_n": float(np.sqrt(np.mean(f_err**2))) if n else 0.0,
        "terminated": bool(terminated),
        "duration_s": float(n * dt),
    }
