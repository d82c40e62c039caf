"""State and bookkeeping of N re-adhesion axles, shared by the single env and the native vector env.

``EnvCore`` owns the packed parameters and the batched state arrays, resets one axle from a scenario,
and advances all of them with one call of :func:`railgym.envs.pipeline.control_step_kernel`. The single
env is ``EnvCore(1, ...)``; the vector env is ``EnvCore(N, ...)``: one code path, so a vector env equals
N single envs step for step (a test).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numba
import numpy as np

from railgym._validation import (
    check_bool,
    check_choice,
    check_int,
    check_integer_ratio,
    check_positive,
    check_range,
    from_mapping,
)
from railgym.envs import pipeline as pl
from railgym.envs.reward import RewardWeights, combine, reward_terms
from railgym.physics.capability import cached_capability_table
from railgym.physics.contact import CONDITION_SIZE, peak_kernel
from railgym.physics.drive import new_drive_state
from railgym.physics.plant import O_XI, OUTPUT_SIZE, P_EPS, P_FN, P_VREG, X_W, plant_outputs_kernel
from railgym.presets import PRESETS, get_preset
from railgym.scenarios import Scenario, ScenarioSource

MAX_SEGMENTS = 16
V_SCALE = 30.0  # [m/s] speed normalisation (the presets' upper speed)
OBS_CLIP = 10.0
CAPABILITY_TOP_SPEED = 60.0  # [m/s] the capability table spans 0..60 m/s (held at its last value beyond)

BASE_OBS = ("omega_m_est", "accel_est", "load_torque_est", "adhesion_coeff_est", "demand", "prev_action")
#: Truth appended with ``privileged=True`` (never available to a real drive): true creepage [-], true creepage
#: at the adhesion peak [-], true vehicle speed / V_SCALE.
PRIVILEGED_OBS = ("privileged_creepage", "privileged_peak_creepage", "privileged_vehicle_speed")


@dataclass(frozen=True, kw_only=True)
class EnvConfig:
    """Options of ``railgym/ReAdhesion-v0`` (see the env's docstring for their meaning)."""

    preset: str = "traction"
    scenario: object = "paper"
    estimator: str = "ekf"
    discretisation: str = "rk4"
    control_period: float = 0.01
    flux_source: str = "estimator"
    ground_speed_sensor: bool = False
    ground_speed_noise: float = 0.05
    privileged: bool = False
    history: int = 1
    reward: RewardWeights = field(default_factory=RewardWeights)
    max_creepage: float | None = 1.0
    ukf_alpha: float = 1.0
    ukf_beta: float = 0.0
    ukf_kappa: float = 1.0

    def __post_init__(self) -> None:
        owner = "ReAdhesion-v0"
        check_choice(owner, "preset", self.preset, tuple(PRESETS))
        check_choice(owner, "estimator", self.estimator, tuple(pl.ESTIMATORS))
        check_choice(owner, "discretisation", self.discretisation, ("rk4", "euler"))
        check_choice(owner, "flux_source", self.flux_source, ("estimator", "true"))
        check_positive(owner, "control_period", self.control_period)
        check_range(owner, "control_period", self.control_period, 1e-4, 1.0)
        gss = check_bool(owner, "ground_speed_sensor", self.ground_speed_sensor)
        object.__setattr__(self, "ground_speed_sensor", gss)
        check_range(owner, "ground_speed_noise", self.ground_speed_noise, 0.0, 5.0)
        object.__setattr__(self, "privileged", check_bool(owner, "privileged", self.privileged))
        object.__setattr__(self, "history", check_int(owner, "history", self.history, 1, 64))
        object.__setattr__(self, "reward", from_mapping(RewardWeights, self.reward, f"{owner}: reward"))
        if self.max_creepage is not None:
            check_range(owner, "max_creepage", self.max_creepage, 0.0, 100.0, lo_open=True)
        check_range(owner, "ukf_alpha", self.ukf_alpha, 0.0, 1.0, lo_open=True)
        check_range(owner, "ukf_beta", self.ukf_beta, 0.0, 10.0)
        check_range(owner, "ukf_kappa", self.ukf_kappa, -5.0, 10.0)

    @property
    def obs_names(self) -> tuple[str, ...]:
        base = (BASE_OBS + (("ground_speed",) if self.ground_speed_sensor else ())
                + (PRIVILEGED_OBS if self.privileged else ()))
        if self.history == 1:
            return base
        return tuple(f"{n}[t-{k}]" for k in range(self.history) for n in base)


class EnvCore:
    """N axles, batched. All randomness comes from the generators passed to :meth:`reset_one` / :meth:`step`."""

    def __init__(self, n: int, config: EnvConfig, parallel: bool = False):
        self.n = int(n)
        self.cfg = config
        pre = get_preset(config.preset)
        self.preset = pre
        self.source = ScenarioSource(config.scenario)
        drive = pre.drive
        self.ts = drive.sample_period
        self.n_samples = check_integer_ratio("ReAdhesion-v0", "control_period", config.control_period, self.ts,
                                             "the drive's sample_period")
        self.dt = self.n_samples * self.ts
        self.d = drive.pack()
        dt_par = pre.plant.drivetrain
        self.n_i, self.r = dt_par.n_i, dt_par.r
        self.t_max = drive.torque_limit
        self.p_max = drive.power_limit
        # The drive's steady-state torque capability (voltage and current limits) up to 60 m/s.
        self.cap_w, self.cap_t = cached_capability_table(drive, CAPABILITY_TOP_SPEED * dt_par.n_i / dt_par.r)
        self.f_n_nominal = pre.plant.contact.f_n
        self.w_scale = self.n_i * V_SCALE / self.r
        self.a_scale = self.t_max / dt_par.j_eqv
        self.f_floor = 0.01 * self.t_max * self.n_i / (2.0 * self.r)
        self.m_est = pre.plant.motor.pack(dt_par.j_eqv, dt_par.c_v)
        est = pre.estimator
        self.q_est = np.diag(np.asarray(est.q_diag, dtype=float))
        self.r_est = np.diag(np.asarray(est.r_diag, dtype=float))
        self.p0 = np.diag(np.asarray(est.p0_diag, dtype=float))
        self.sensor_std = est.sensor_noise_std
        self.est_kind = pl.ESTIMATORS[config.estimator]
        self.disc = 1 if config.discretisation == "rk4" else 0
        self.ukf_par = np.array([config.ukf_alpha, config.ukf_beta, config.ukf_kappa])
        self.flux_source = pl.FLUX_ESTIMATED if config.flux_source == "estimator" else pl.FLUX_TRUE
        n = self.n
        self.t = np.zeros(n)
        self.x = np.zeros((n, 7))
        self.dstate = np.zeros((n, len(new_drive_state())))
        self.xh = np.zeros((n, 6))
        self.ph = np.zeros((n, 6, 6))
        self.z = np.zeros((n, 2))
        self.p = np.zeros((n, pre.plant.pack().size))
        self.r_starts = np.full((n, MAX_SEGMENTS), np.inf)
        self.r_table = np.zeros((n, MAX_SEGMENTS, CONDITION_SIZE))
        self.r_trans = np.zeros(n)
        self.r_axis = np.zeros(n, dtype=np.int64)
        self.noise_std = np.zeros((n, 2))
        self.offsets = np.zeros((n, 2))
        self.out = np.zeros((n, pl.OUT_SIZE))
        self.prev_action = np.zeros(n)
        self.prev_w_hat = np.zeros(n)
        self.demand_t: list[np.ndarray] = [np.zeros(1)] * n
        self.demand_f: list[np.ndarray] = [np.ones(1)] * n
        self.scenarios: list[Scenario | None] = [None] * n
        self.clip_count = np.zeros(n, dtype=np.int64)
        self.obs_dim_base = len(config.obs_names) // config.history
        self.hist = np.zeros((n, config.history, self.obs_dim_base))
        self.durations = np.full(n, np.inf)
        # parallel=True spreads a batch over numba's threads (a single axle stays on the calling thread).
        self.parallel = bool(parallel) and n >= 2 and numba.get_num_threads() > 1
        self.all = np.arange(n)
        self._last = None

    # ------------------------------------------------------------------------------------------------
    def reset_one(self, i: int, scen_rng: np.random.Generator, sensor_rng: np.random.Generator,
                  scenario: Scenario | None = None) -> None:
        """Reset axle ``i`` to a scenario drawn from ``scen_rng`` (or ``scenario``); sensor noise from
        ``sensor_rng``."""
        pre = self.preset
        scen = scenario if scenario is not None else self.source.draw(scen_rng)
        if len(scen.schedule.segments) > MAX_SEGMENTS:
            raise ValueError(f"scenario {scen.name!r} has {len(scen.schedule.segments)} rail segments; at most "
                             f"{MAX_SEGMENTS} are supported")
        veh = pre.plant.vehicle
        veh = dataclasses.replace(veh, mode=scen.vehicle_mode or veh.mode, speed=scen.initial_speed)
        contact = dataclasses.replace(pre.plant.contact, f_n=pre.plant.contact.f_n * scen.wheel_load_factor)
        plant = dataclasses.replace(pre.plant, vehicle=veh, contact=contact)
        self.p[i] = plant.pack()
        starts, table = scen.schedule.packed()
        k = starts.size
        self.r_starts[i] = np.inf
        self.r_starts[i, :k] = starts
        self.r_table[i] = table[-1]
        self.r_table[i, :k] = table
        self.r_trans[i] = scen.schedule.transition
        self.r_axis[i] = scen.schedule.axis_code
        # Magnetised to the drive's flux reference at the initial speed (field-weakened above base speed).
        self.x[i] = plant.initial_state(flux=pre.drive.flux_reference(plant.initial_state()[X_W]))
        self.t[i] = 0.0
        self.dstate[i] = 0.0
        self.noise_std[i] = self.sensor_std * scen.sensor_noise_scale
        self.offsets[i] = 0.0
        self.z[i] = self.x[i, :2] + sensor_rng.standard_normal(2) * self.noise_std[i]
        # The estimator starts from the measured currents, the rated flux on the alpha axis (where the
        # drive magnetised the machine), the known initial speed and T_L = 0.
        self.xh[i] = [self.z[i, 0], self.z[i, 1], self.x[i, 2], self.x[i, 3], self.x[i, 4], 0.0]
        self.ph[i] = self.p0
        self.prev_action[i] = 0.0
        self.prev_w_hat[i] = self.xh[i, 4]
        self.demand_t[i], self.demand_f[i] = scen.demand_table()
        self.scenarios[i] = scen
        self.durations[i] = scen.duration
        self.clip_count[i] = 0
        # Fill the outputs and history as if a zero-length step had been taken.
        self.out[i] = 0.0
        self.out[i, pl.Q_W_HAT] = self.xh[i, 4]
        self.out[i, pl.Q_V] = veh.speed
        # The truth at the start (rolling, zero creepage): rail condition and adhesion peak.
        cond = np.zeros(CONDITION_SIZE)
        outs = np.zeros(OUTPUT_SIZE)
        p = self.p[i]
        plant_outputs_kernel(0.0, self.x[i], p, self.r_starts[i], self.r_table[i], self.r_trans[i],
                             self.r_axis[i], cond, outs)
        xi_star, f_star = peak_kernel(veh.speed, p[P_VREG], p[P_FN], p[P_EPS], cond, pl.PEAK_MAX_CREEPAGE)
        self.out[i, pl.Q_XI] = outs[O_XI]
        self.out[i, pl.Q_MU0] = cond[0]
        self.out[i, pl.Q_XI_PEAK] = xi_star
        self.out[i, pl.Q_F_PEAK] = f_star
        ground = sensor_rng.standard_normal(1) if self.cfg.ground_speed_sensor else None
        obs = self._base_obs(np.array([i]), ground=ground)
        self.hist[i] = obs[0]

    def demand(self) -> np.ndarray:
        """The driver's demand (fraction of the torque limit) of every axle at its current time."""
        if self.n == 1:
            return np.array([np.interp(self.t[0], self.demand_t[0], self.demand_f[0])])
        return np.array([np.interp(self.t[i], self.demand_t[i], self.demand_f[i]) for i in range(self.n)])

    def available_torque(self, w) -> np.ndarray:
        """The nameplate envelope ``min(T_max, P_max / |omega_m|)`` [N m] (what the demand is a fraction of)."""
        return np.minimum(self.t_max, self.p_max / np.maximum(np.abs(w), 1e-9))

    def deliverable_torque(self, demand, v) -> np.ndarray:
        """The demanded torque the drive can deliver at vehicle speed ``v`` [N m]: ``demand`` x the nameplate
        envelope, capped by the steady-state capability (above base speed the voltage binds first), both at
        the motor speed of a wheel rolling without creep."""
        w = np.abs(v) * self.n_i / self.r
        return np.minimum(demand * self.available_torque(w), np.interp(w, self.cap_w, self.cap_t))

    def _base_obs(self, idx: np.ndarray, ground=None) -> np.ndarray:
        o = self.out[idx]
        w_hat = o[:, pl.Q_W_HAT]
        accel = (w_hat - self.prev_w_hat[idx]) / self.dt
        cols = [
            w_hat / self.w_scale,
            accel / self.a_scale,
            o[:, pl.Q_TL_HAT] / self.t_max,
            self.n_i * o[:, pl.Q_TL_HAT] / (2.0 * self.r) / self.f_n_nominal,
            self.demand()[idx],
            self.prev_action[idx],
        ]
        if self.cfg.ground_speed_sensor:
            cols.append((o[:, pl.Q_V] + ground * self.cfg.ground_speed_noise) / V_SCALE)
        if self.cfg.privileged:
            cols += [o[:, pl.Q_XI], o[:, pl.Q_XI_PEAK], o[:, pl.Q_V] / V_SCALE]
        return np.clip(np.stack(cols, axis=1), -OBS_CLIP, OBS_CLIP)

    def observation(self, idx: np.ndarray) -> np.ndarray:
        h = self.hist[idx]
        return h.reshape(len(idx), -1).astype(np.float32)

    # ------------------------------------------------------------------------------------------------
    def step(self, actions: np.ndarray, rngs) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Advance all axles one control step; returns (obs, reward, terminated, truncated).

        The step's details for ``info`` are kept and built on demand by :meth:`info_batch` (arrays, the
        vector env) or :meth:`info_one` (Python scalars, the single env).
        """
        a = np.asarray(actions, dtype=float).reshape(self.n)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"ReAdhesion-v0: the action must be finite, got {a.tolist()}")
        clipped = np.abs(a) > 1.0
        self.clip_count += clipped
        a = np.clip(a, -1.0, 1.0)
        demand = self.demand()
        t_cmd = a * self.t_max
        if self.n == 1:
            noise = rngs[0].standard_normal((1, self.n_samples, 2))
        else:
            noise = np.stack([rng.standard_normal((self.n_samples, 2)) for rng in rngs])
        kernel = pl.control_step_parallel_kernel if self.parallel else pl.control_step_kernel
        kernel(self.n_samples, self.ts, self.t, self.x, self.dstate, self.xh, self.ph, self.z, t_cmd, self.p,
               self.d, self.m_est, self.q_est, self.r_est, self.est_kind, self.disc, self.ukf_par, self.flux_source,
               self.r_starts, self.r_table, self.r_trans, self.r_axis, noise, self.noise_std, self.offsets, 0.0,
               self.out)
        o = self.out
        f_demand = self.deliverable_torque(demand, o[:, pl.Q_V]) * self.n_i / (2.0 * self.r)
        if self.cfg.max_creepage is not None:
            terminated = np.abs(o[:, pl.Q_XI]) > self.cfg.max_creepage
        else:
            terminated = np.zeros(self.n, dtype=bool)
        truncated = (self.t >= self.durations - 1e-9) & ~terminated
        terms = reward_terms(o[:, pl.Q_F_MEAN], f_demand, o[:, pl.Q_F_PEAK_MEAN], o[:, pl.Q_XI_MAX],
                             o[:, pl.Q_XI_PEAK], a, self.prev_action, terminated, self.f_floor)
        reward = combine(terms, self.cfg.reward)
        if self.cfg.ground_speed_sensor:
            ground = np.array([rng.standard_normal() for rng in rngs])
        else:
            ground = None
        self.prev_action = a
        base = self._base_obs(self.all, ground)
        self.prev_w_hat = o[:, pl.Q_W_HAT].copy()
        if self.cfg.history > 1:
            self.hist[:, 1:] = self.hist[:, :-1]
        self.hist[:, 0] = base
        self._last = (t_cmd, demand, f_demand, terms, clipped)
        return self.observation(self.all), reward, terminated, truncated

    def _condition_name(self, i: int) -> str:
        s = self.scenarios[i]
        key = self.t[i] if s.schedule.axis == "time" else self.out[i, pl.Q_S]
        return s.schedule.segment_name(key)

    def info_one(self, i: int) -> dict:
        """The last step's info for axle ``i`` as Python scalars (keys carry units)."""
        o = self.out[i]
        t_cmd, demand, f_demand, terms, clipped = self._last
        k = self.n_i / (2.0 * self.r)
        info = {name: float(o[col]) for name, col in _INFO_COLUMNS}
        info["time_s"] = float(self.t[i])
        info["adhesion_force_est_n"] = k * float(o[pl.Q_TL_HAT])
        info["adhesion_force_est_std_n"] = k * float(np.sqrt(max(o[pl.Q_TL_VAR], 0.0)))
        info["demand_fraction"] = float(demand[i])
        info["demand_force_n"] = float(f_demand[i])
        info["target_force_n"] = float(terms["f_target"][i])
        info["torque_cmd_nm"] = float(t_cmd[i])
        info["condition"] = self._condition_name(i)
        info["action_clipped"] = bool(clipped[i])
        info["action_clip_count"] = int(self.clip_count[i])
        info["reward_terms"] = {n: float(terms[n][i]) for n in REWARD_TERM_NAMES}
        return info

    def info_batch(self) -> dict:
        """The last step's info for all axles as arrays."""
        o = self.out
        t_cmd, demand, f_demand, terms, clipped = self._last
        k = self.n_i / (2.0 * self.r)
        info = {name: o[:, col].copy() for name, col in _INFO_COLUMNS}
        info["time_s"] = self.t.copy()
        info["adhesion_force_est_n"] = k * o[:, pl.Q_TL_HAT]
        info["adhesion_force_est_std_n"] = k * np.sqrt(np.maximum(o[:, pl.Q_TL_VAR], 0.0))
        info["demand_fraction"] = demand
        info["demand_force_n"] = f_demand
        info["target_force_n"] = terms["f_target"]
        info["torque_cmd_nm"] = t_cmd
        info["condition"] = np.array([self._condition_name(i) for i in range(self.n)])
        info["action_clipped"] = clipped
        info["action_clip_count"] = self.clip_count.copy()
        info["reward_terms"] = {n: terms[n] for n in REWARD_TERM_NAMES}
        return info


REWARD_TERM_NAMES = ("traction", "creep", "past_peak", "torque_rate", "termination")

# info keys read straight from the pipeline's outputs (units in the names).
_INFO_COLUMNS = (
    ("creepage", pl.Q_XI),
    ("max_creepage_step", pl.Q_XI_MAX),
    ("slip_speed_mps", pl.Q_SLIP),
    ("max_slip_speed_step_mps", pl.Q_SLIP_MAX),
    ("adhesion_force_n", pl.Q_F),
    ("adhesion_force_mean_n", pl.Q_F_MEAN),
    ("peak_force_n", pl.Q_F_PEAK),
    ("peak_force_mean_n", pl.Q_F_PEAK_MEAN),
    ("peak_creepage", pl.Q_XI_PEAK),
    ("vehicle_speed_mps", pl.Q_V),
    ("position_m", pl.Q_S),
    ("mu_0", pl.Q_MU0),
    ("motor_speed_radps", pl.Q_W),
    ("motor_speed_est_radps", pl.Q_W_HAT),
    ("motor_torque_nm", pl.Q_TE),
    ("load_torque_nm", pl.Q_TL),
    ("load_torque_est_nm", pl.Q_TL_HAT),
    ("torque_ref_nm", pl.Q_TREF),
    ("voltage_modulation", pl.Q_UMOD),
    ("wear_increment_j", pl.Q_WEAR),
    ("time_past_peak_s", pl.Q_PAST_PEAK),
    ("estimator_nis", pl.Q_NIS),
    ("estimator_trace_p", pl.Q_TRACE_P),
    ("estimator_recoveries", pl.Q_RECOVER),
)
