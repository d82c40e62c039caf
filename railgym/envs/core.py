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

from railgym._numba_cache import first_run_notice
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
from railgym.envs import task as tk
from railgym.envs.actions import ACTION_BOUNDS, ACTION_DESIGNS, log_rate_start, torque_floor
from railgym.envs.reward import TERM_NAMES, RewardWeights, weight_vector
from railgym.envs.task import OBS_CLIP, V_SCALE  # noqa: F401  (re-exported)
from railgym.estimation.health import MS_NIS_WINDOW, new_monitor, preset_limits
from railgym.estimation.model import DISCRETISATIONS
from railgym.physics.capability import cached_capability_table
from railgym.physics.contact import C_MU0, CONDITION_SIZE, peak_kernel
from railgym.physics.drive import DRIVE_STATE_SIZE
from railgym.physics.plant import O_XI, OUTPUT_SIZE, P_EPS, P_FN, P_VREG, X_W, RailTables, plant_outputs_kernel
from railgym.presets import PRESETS, get_preset
from railgym.scenarios import Scenario, ScenarioSource

MAX_SEGMENTS = 16
CAPABILITY_TOP_SPEED = 60.0  # [m/s] the capability table spans 0..60 m/s (held at its last value beyond)

BASE_OBS = ("omega_m_est", "accel_est", "load_torque_est", "adhesion_coeff_est", "demand", "prev_action")
#: Truth appended with ``privileged=True`` (never available to a real drive): true creepage [-], true creepage
#: at the adhesion peak [-], true vehicle speed / V_SCALE.
PRIVILEGED_OBS = ("privileged_creepage", "privileged_peak_creepage", "privileged_vehicle_speed")
#: Appended with ``estimator_obs=True`` (what a real drive knows of its estimator): the health flag (1 healthy,
#: 0 lost or just re-initialised), log10 of the windowed NIS over its mean 2 (about 0 for a consistent filter),
#: the load-torque estimate's standard deviation / T_max.
ESTIMATOR_OBS = ("estimator_healthy", "estimator_nis_window_log", "load_torque_est_std")


@dataclass(frozen=True, kw_only=True)
class EnvConfig:
    """Options of ``railgym/ReAdhesion-v0``: ``gym.make("railgym/ReAdhesion-v0", **options)`` takes these
    fields as keyword arguments (numpy scalars are accepted where Python numbers and bools are).

    | option | default | meaning |
    |---|---|---|
    | preset | "traction" | the drive, motor, drivetrain, contact and estimator tuning: "traction", "paper" |
    | scenario | "paper" | a name of ``list_scenarios()``, "random", "random:N", a .yaml/.json path, a Scenario |
    | estimator | "ekf" | the estimator inside the step: "ekf", "ukf", "oracle" (the truth, ablations only) |
    | discretisation | "adaptive" | the estimator's model step: "euler", "rk4", "rk4x2/x4/x16", "adaptive" |
    | control_period | 0.01 | [s] a whole multiple of the drive's sample period, in [1e-4, 1] |
    | flux_source | "estimator" | where the drive takes its flux angle and speed: "estimator" or "true" |
    | ground_speed_sensor | False | append a noisy ground-speed measurement to each frame |
    | ground_speed_noise | 0.05 | [m/s] its standard deviation, in [0, 5] |
    | estimator_health | True | monitor the estimator and re-initialise it when it is lost (estimation.health) |
    | estimator_obs | False | append the estimator's health flag, windowed NIS and load-torque std to each frame |
    | privileged | False | append the true creepage, peak creepage and vehicle speed (ceiling controllers) |
    | history | 1 | stacked observation frames, newest first, 1-64 |
    | reward | RewardWeights() | the reward weights (a RewardWeights or a dict of its fields) |
    | max_creepage | 1.0 | runaway-slip termination threshold on abs(creepage), in (0, 100], or None |
    | ukf_alpha, ukf_beta, ukf_kappa | 1, 0, 1 | the UKF's sigma-point parameters |
    | action | "torque" | action design: "torque", "demand_fraction", "log_torque", "log_rate" (envs.actions) |
    """

    preset: str = "traction"
    scenario: object = "paper"
    estimator: str = "ekf"
    discretisation: str = "adaptive"
    control_period: float = 0.01
    flux_source: str = "estimator"
    ground_speed_sensor: bool = False
    ground_speed_noise: float = 0.05
    estimator_health: bool = True
    estimator_obs: bool = False
    privileged: bool = False
    history: int = 1
    reward: RewardWeights = field(default_factory=RewardWeights)
    max_creepage: float | None = 1.0
    ukf_alpha: float = 1.0
    ukf_beta: float = 0.0
    ukf_kappa: float = 1.0
    action: str = "torque"

    def __post_init__(self) -> None:
        owner = "ReAdhesion-v0"
        check_choice(owner, "preset", self.preset, tuple(PRESETS))
        check_choice(owner, "action", self.action, ACTION_DESIGNS)
        check_choice(owner, "estimator", self.estimator, tuple(pl.ESTIMATORS))
        check_choice(owner, "discretisation", self.discretisation, tuple(DISCRETISATIONS))
        check_choice(owner, "flux_source", self.flux_source, ("estimator", "true"))
        check_positive(owner, "control_period", self.control_period)
        check_range(owner, "control_period", self.control_period, 1e-4, 1.0)
        gss = check_bool(owner, "ground_speed_sensor", self.ground_speed_sensor)
        object.__setattr__(self, "ground_speed_sensor", gss)
        check_range(owner, "ground_speed_noise", self.ground_speed_noise, 0.0, 5.0)
        object.__setattr__(self, "privileged", check_bool(owner, "privileged", self.privileged))
        object.__setattr__(self, "estimator_health", check_bool(owner, "estimator_health", self.estimator_health))
        object.__setattr__(self, "estimator_obs", check_bool(owner, "estimator_obs", self.estimator_obs))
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
                + (ESTIMATOR_OBS if self.estimator_obs else ()) + (PRIVILEGED_OBS if self.privileged else ()))
        if self.history == 1:
            return base
        return tuple(f"{n}[t-{k}]" for k in range(self.history) for n in base)


@dataclass(frozen=True)
class Nameplate:
    """What a controller may know of the drive, the drivetrain and the env's scales (SI units); constant for
    an env's lifetime. ``env.unwrapped.nameplate`` (single env), ``venv.nameplate`` (vector envs).

    | field | unit | meaning |
    |---|---|---|
    | torque_limit | N m | the drive's torque limit T_max (action 1.0) |
    | power_limit | W | the drive's power limit P_max (torque limit P_max / abs(omega_m) above it) |
    | gear_ratio | - | n_i, motor speed / wheel speed |
    | wheel_radius | m | r |
    | j_eqv | kg m^2 | the drivetrain's inertia at the motor shaft |
    | dt | s | the control period |
    | sample_period | s | the drive's sample period |
    | f_n | N | the nominal wheel load (observation 3 is the adhesion force over it) |
    | speed_scale | rad/s | observation 0 x speed_scale = omega_m (the motor speed at v_scale) |
    | accel_scale | rad/s^2 | observation 1 x accel_scale = d omega_m / dt (T_max / J_eqv) |
    | v_scale | m/s | speed normalisation of the ground-speed and privileged speed entries |
    | obs_clip | - | every observation entry is clipped to [-obs_clip, obs_clip] |
    | frame_size | - | entries per observation frame (the observation holds ``history`` frames) |
    """

    torque_limit: float
    power_limit: float
    gear_ratio: float
    wheel_radius: float
    j_eqv: float
    dt: float
    sample_period: float
    f_n: float
    speed_scale: float
    accel_scale: float
    v_scale: float
    obs_clip: float
    frame_size: int

    @property
    def force_per_torque(self) -> float:
        """Adhesion force per wheel per N m of motor torque, ``n_i / (2 r)`` [1/m] (eq. 18)."""
        return self.gear_ratio / (2.0 * self.wheel_radius)

    def available_torque(self, omega_m):
        """The nameplate envelope ``min(T_max, P_max / abs(omega_m))`` [N m] at motor speed ``omega_m``."""
        return np.minimum(self.torque_limit, self.power_limit / np.maximum(np.abs(omega_m), 1e-9))


def as_actions(actions, n: int) -> np.ndarray:
    """The actions of ``n`` axles as a fresh float64 ``(n,)`` array: real numbers (no strings, bytes, complex or
    bools), finite, of shape ``(n,)`` or ``(n, 1)`` (a single env: any one-element array). Else a
    TypeError / ValueError naming the action."""
    try:
        arr = np.asarray(actions)
    except (TypeError, ValueError):  # ragged or otherwise not an array of numbers
        raise TypeError(f"ReAdhesion-v0: the action must be real numbers (a float array), got "
                        f"{type(actions).__name__} that is not an array of numbers") from None
    if arr.dtype.kind not in "iuf":
        raise TypeError(f"ReAdhesion-v0: the action must be real numbers (a float array), got dtype {arr.dtype}")
    if n == 1:
        if arr.size != 1:
            raise ValueError(f"ReAdhesion-v0: the action must hold one value, got shape {arr.shape}")
    elif arr.shape not in ((n,), (n, 1)):
        raise ValueError(f"ReAdhesion-v0: the actions must have shape ({n}, 1), got {arr.shape}")
    a = arr.astype(float).reshape(n)
    if not np.isfinite(a).all():
        raise ValueError(f"ReAdhesion-v0: the action must be finite, got {a.tolist()}")
    return a


def _entry_point(dispatcher, args):
    """The compiled entry point of ``dispatcher`` for the types of ``args``.

    Calling it skips numba's per-call type dispatch, which costs ~10 us for the step's named tuples (more than
    the rest of the Python side); the arrays inside them keep their types for the core's lifetime (the demand
    tables are reallocated with the same types).
    """
    return dispatcher.compile(tuple(numba.typeof(a) for a in args))


class EnvCore:
    """N axles, batched. All randomness comes from the generators passed to :meth:`reset_one` / :meth:`step`."""

    def __init__(self, n: int, config: EnvConfig, parallel: bool = False):
        first_run_notice()  # one line on stderr while numba compiles the kernels for the first time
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
        self.f_drive = self.t_max * self.n_i / (2.0 * self.r)  # the force at the torque limit [N]
        self.f_floor = 0.01 * self.t_max * self.n_i / (2.0 * self.r)
        self.m_est = pre.plant.motor.pack(dt_par.j_eqv, dt_par.c_v)
        est = pre.estimator
        self.q_est = np.diag(np.asarray(est.q_diag, dtype=float))
        self.r_est = np.diag(np.asarray(est.r_diag, dtype=float))
        self.p0 = np.diag(np.asarray(est.p0_diag, dtype=float))
        self.sensor_std = est.sensor_noise_std
        self.est_kind = pl.ESTIMATORS[config.estimator]
        self.disc = DISCRETISATIONS[config.discretisation]
        self.ukf_par = np.array([config.ukf_alpha, config.ukf_beta, config.ukf_kappa])
        self.flux_source = pl.FLUX_ESTIMATED if config.flux_source == "estimator" else pl.FLUX_TRUE
        n = self.n
        self.t = np.zeros(n)
        self.x = np.zeros((n, 7))
        self.dstate = np.zeros((n, DRIVE_STATE_SIZE))
        self.xh = np.zeros((n, 6))
        self.ph = np.zeros((n, 6, 6))
        self.z = np.zeros((n, 2))
        self.monitor = np.tile(new_monitor(), (n, 1))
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
        self.scenarios: list[Scenario | None] = [None] * n
        self.clip_count = np.zeros(n, dtype=np.int64)
        self.obs_dim_base = len(config.obs_names) // config.history
        self.hist = np.zeros((n, config.history, self.obs_dim_base))
        self.durations = np.full(n, np.inf)
        self._demand_tables(2)
        # parallel=True spreads a batch over numba's threads (a single axle stays on the calling thread).
        self.parallel = check_bool("ReAdhesion-v0", "parallel", parallel) and n >= 2 and numba.get_num_threads() > 1
        self.all = np.arange(n)
        self._last = None
        # The named structures the compiled pipeline reads (views of the arrays above).
        self.state = pl.EnvState(self.t, self.x, self.dstate, self.xh, self.ph, self.z, self.monitor)
        self.health = pl.EnvHealth(bool(config.estimator_health), preset_limits(pre), self.p0)
        self.model = pl.EnvModel(self.p, self.d, self.m_est, self.q_est, self.r_est, self.ukf_par, self.est_kind,
                                 self.disc, self.flux_source)
        self.rails = pl.EnvRails(self.r_starts, self.r_table, self.r_trans, self.r_axis)
        self.sensors = pl.EnvSensors(self.noise_std, self.offsets, 0.0)
        self.pipeline = tk.Pipeline(self.n_samples, self.state, self.model, self.rails, self.sensors, self.health,
                                    self.out)
        self.task = tk.TaskModel(
            float(self.t_max), float(self.p_max), float(self.n_i), float(self.r), self.cap_w, self.cap_t,
            float(self.w_scale), float(self.a_scale), float(self.f_n_nominal), float(self.dt), float(self.f_floor),
            config.reward.reference_force(self.f_drive), weight_vector(config.reward),
            np.inf if config.max_creepage is None else float(config.max_creepage),
            float(config.ground_speed_noise), bool(config.ground_speed_sensor), bool(config.estimator_obs),
            bool(config.privileged),
            ACTION_DESIGNS.index(config.action), *ACTION_BOUNDS[config.action], torque_floor(float(self.t_max)))
        #: (low, high) of the action space.
        self.action_bounds = ACTION_BOUNDS[config.action]
        dim = self.obs_dim_base * config.history
        self.res = tk.StepOutputs(np.zeros((n, dim), np.float32), np.zeros(n), np.zeros(n, dtype=bool),
                                  np.zeros(n, dtype=bool), np.zeros((n, tk.INFO_SIZE)))
        self._entry = None
        self._no_ground = np.zeros(n)
        self._noise = np.empty((n, self.n_samples, 2))  # the step's sensor noise, drawn in place
        self._segment_names: list[list[str]] = [[""]] * n
        # The segment names of the episodes the info rows belong to (an autoreset after the step keeps them).
        self._row_names = self._segment_names
        self.nameplate = Nameplate(
            torque_limit=float(self.t_max), power_limit=float(self.p_max), gear_ratio=float(self.n_i),
            wheel_radius=float(self.r), j_eqv=float(dt_par.j_eqv), dt=float(self.dt), sample_period=float(self.ts),
            f_n=float(self.f_n_nominal), speed_scale=float(self.w_scale), accel_scale=float(self.a_scale),
            v_scale=V_SCALE, obs_clip=OBS_CLIP, frame_size=int(self.obs_dim_base))

    def set_threads(self, threads: int) -> None:
        """Step the batch on ``threads`` numba threads (1: on the calling thread). The numbers are the same
        either way; ``numba.set_num_threads`` sets the count for the whole process."""
        threads = check_int("ReAdhesion-v0", "threads", threads, 1, numba.config.NUMBA_NUM_THREADS)
        self.parallel = threads > 1 and self.n >= 2
        if self.parallel:
            numba.set_num_threads(threads)
        self._entry = None

    @property
    def _kernel(self):
        """The compiled step for ``parallel`` (the threaded one spreads the axles over numba's threads)."""
        return tk.env_step_parallel_kernel if self.parallel else tk.env_step_kernel

    def __getstate__(self) -> dict:
        # The compiled entry point is bound at the first step of each process (it cannot be pickled).
        state = self.__dict__.copy()
        state["_entry"] = None
        return state

    def _demand_tables(self, k: int) -> None:
        """(Re)allocate the padded demand tables for up to ``k`` points per axle."""
        old = getattr(self, "tstate", None)
        t = np.zeros((self.n, k))
        f = np.zeros((self.n, k))
        m = np.ones(self.n, dtype=np.int64)
        if old is not None:
            kk = old.demand_t.shape[1]
            t[:, :kk], f[:, :kk], m[:] = old.demand_t, old.demand_f, old.demand_n
        log_torque = old.log_torque if old is not None else np.zeros(self.n)
        self.tstate = tk.TaskState(self.prev_action, self.prev_w_hat, self.clip_count, self.durations, t, f, m,
                                   self.hist, log_torque)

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
        self.monitor[i] = new_monitor()
        self.prev_action[i] = 0.0
        self.prev_w_hat[i] = self.xh[i, 4]
        d_t, d_f = scen.demand_table()
        if d_t.size > self.tstate.demand_t.shape[1]:
            self._demand_tables(d_t.size)
        self.tstate.demand_t[i, :d_t.size] = d_t
        self.tstate.demand_f[i, :d_t.size] = d_f
        self.tstate.demand_n[i] = d_t.size
        self._segment_names[i] = [seg.name for seg in scen.schedule.segments]
        self.scenarios[i] = scen
        self.durations[i] = scen.duration
        self.clip_count[i] = 0
        self.tstate.log_torque[i] = log_rate_start(self.task.t_max)
        # Fill the outputs and history as if a zero-length step had been taken.
        self.out[i] = 0.0
        self.out[i, pl.Q_W_HAT] = self.xh[i, 4]
        self.out[i, pl.Q_V] = veh.speed
        self.out[i, pl.Q_TL_VAR] = self.ph[i, 5, 5]
        self.out[i, pl.Q_HEALTHY] = 1.0
        self.out[i, pl.Q_NIS_WINDOW] = self.monitor[i, MS_NIS_WINDOW]
        self.out[i, pl.Q_NIS_OK] = 1.0
        # The truth at the start (rolling, zero creepage): rail condition and adhesion peak.
        cond = np.zeros(CONDITION_SIZE)
        outs = np.zeros(OUTPUT_SIZE)
        p = self.p[i]
        rail = RailTables(self.r_starts[i], self.r_table[i], float(self.r_trans[i]), int(self.r_axis[i]))
        plant_outputs_kernel(0.0, self.x[i], p, rail, cond, outs)
        xi_star, f_star = peak_kernel(veh.speed, p[P_VREG], p[P_FN], p[P_EPS], cond, pl.PEAK_MAX_CREEPAGE)
        self.out[i, pl.Q_XI] = outs[O_XI]
        self.out[i, pl.Q_MU0] = cond[C_MU0]
        self.out[i, pl.Q_XI_PEAK] = xi_star
        self.out[i, pl.Q_F_PEAK] = f_star
        ground = float(sensor_rng.standard_normal(1)[0]) if self.cfg.ground_speed_sensor else 0.0
        tk.reset_observation_kernel(i, ground, self.pipeline, self.task, self.tstate, self.res.obs)

    def demand(self) -> np.ndarray:
        """The driver's demand (fraction of the torque limit) of every axle at its current time."""
        ts = self.tstate
        return np.array([np.interp(self.t[i], ts.demand_t[i, :ts.demand_n[i]], ts.demand_f[i, :ts.demand_n[i]])
                         for i in range(self.n)])

    def available_torque(self, w) -> np.ndarray:
        """The nameplate envelope ``min(T_max, P_max / |omega_m|)`` [N m] (what the demand is a fraction of)."""
        return np.minimum(self.t_max, self.p_max / np.maximum(np.abs(w), 1e-9))

    def deliverable_torque(self, demand, v) -> np.ndarray:
        """The demanded torque the drive can deliver at vehicle speed ``v`` [N m]: ``demand`` x the nameplate
        envelope, capped by the steady-state capability (above base speed the voltage binds first), both at
        the motor speed of a wheel rolling without creep."""
        w = np.abs(v) * self.n_i / self.r
        return np.minimum(demand * self.available_torque(w), np.interp(w, self.cap_w, self.cap_t))

    def observation(self, idx: np.ndarray) -> np.ndarray:
        """The current observations of axles ``idx`` (a copy)."""
        return self.res.obs[idx]

    # ------------------------------------------------------------------------------------------------
    def step(self, actions, rngs) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Advance all axles one control step; returns (obs, reward, terminated, truncated), arrays owned by
        the core (overwritten by the next step: copy what you keep).

        The step's info is one row per axle of ``self.res.info``; :meth:`info_batch` (arrays, the vector env)
        and :meth:`info_one` (Python scalars, the single env) build the dicts from it.
        """
        a = as_actions(actions, self.n)
        if self.n == 1:
            noise = rngs[0].standard_normal((1, self.n_samples, 2))
            ground = (np.array([rngs[0].standard_normal()]) if self.cfg.ground_speed_sensor else self._no_ground)
        else:
            noise = self._noise
            for i, rng in enumerate(rngs):
                rng.standard_normal(out=noise[i])
            ground = (np.array([rng.standard_normal() for rng in rngs]) if self.cfg.ground_speed_sensor
                      else self._no_ground)
        args = (a, noise, ground, self.pipeline, self.task, self.tstate, self.res)
        if self._entry is None:
            self._entry = _entry_point(self._kernel, args)
        self._entry(*args)
        self._row_names = self._segment_names.copy()
        r = self.res
        return r.obs, r.reward, r.terminated, r.truncated

    def info_one(self, i: int) -> dict:
        """The last step's info for axle ``i`` as Python scalars (keys carry units)."""
        row = self.res.info[i].tolist()
        info = dict(zip(tk.INFO_FIELDS, row, strict=False))
        info["condition"] = self._row_names[i][int(row[tk.I_SEGMENT])]
        info["action_clipped"] = row[tk.I_CLIPPED] > 0.0
        info["action_clip_count"] = int(self.clip_count[i])
        info["reward_terms"] = dict(zip(TERM_NAMES, row[tk.I_TERMS:tk.I_CLIPPED], strict=True))
        return info

    def info_rows(self) -> np.ndarray:
        """The last step's numeric info, one row per axle, columns ``INFO_FIELDS`` (a view, overwritten by the
        next step; an axle reset since the step keeps its episode's final step's row)."""
        return self.res.info

    def info_batch(self) -> dict:
        """The last step's info for all axles as arrays (views of one copy of the info rows). An axle reset
        since the step (a vector env's autoreset) keeps the info of its episode's final step."""
        rows = self.res.info.copy()
        info = {name: rows[:, j] for j, name in enumerate(tk.INFO_FIELDS)}
        seg = rows[:, tk.I_SEGMENT].astype(np.int64)
        info["condition"] = np.array([self._row_names[i][seg[i]] for i in range(self.n)])
        info["action_clipped"] = rows[:, tk.I_CLIPPED] > 0.0
        info["action_clip_count"] = self.clip_count.copy()
        info["reward_terms"] = {n: rows[:, tk.I_TERMS + k] for k, n in enumerate(TERM_NAMES)}
        return info


REWARD_TERM_NAMES = TERM_NAMES
