"""``railgym/ReAdhesion-v0``: wheel-rail re-adhesion control with an EKF inside the observation pipeline."""

from __future__ import annotations

from dataclasses import fields

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded

from railgym.envs.core import OBS_CLIP, EnvConfig, EnvCore, Nameplate

_CONFIG_FIELDS = tuple(f.name for f in fields(EnvConfig))


def make_config(kwargs: dict) -> EnvConfig:
    unknown = sorted(set(kwargs) - set(_CONFIG_FIELDS))
    if unknown:
        raise ValueError(f"ReAdhesion-v0: unknown option(s) {unknown}; allowed options are {list(_CONFIG_FIELDS)}")
    return EnvConfig(**kwargs)


def spawn_rngs(parent: np.random.Generator) -> tuple[np.random.Generator, np.random.Generator]:
    """Per-component streams (scenario, sensors) spawned from the env's ``np_random`` at each reset."""
    seq = np.random.SeedSequence(int(parent.integers(0, 2**63 - 1)))
    scen, sensors = seq.spawn(2)
    return np.random.default_rng(scen), np.random.default_rng(sensors)


def compile_kernels(**options) -> None:
    """Compile (or load from numba's cache) the env's kernels in this process: one reset and one step of an
    env with ``options``. Long runs call it before they start their clocks and progress bars; processes
    started afterwards load the kernels from the cache."""
    env = ReAdhesionEnv(**{"scenario": "dry", **options})
    env.reset(seed=0)
    env.step(np.zeros(1, dtype=np.float32))
    env.close()


class ReAdhesionEnv(gym.Env):
    """
    ## Description

    One driven axle of a railway vehicle: an induction motor fed by a rotor-flux-oriented torque drive,
    a gearbox, a rigid wheelset on Polach wheel-rail contact whose friction changes over time or track
    position, and the vehicle's longitudinal dynamics. The agent sets the motor torque command every
    ``control_period``; its task is re-adhesion control: deliver as much of the driver's traction demand
    as the rail allows while keeping the creepage left of the adhesion peak (the stable side).

    The agent sees what a sensorless traction drive knows: a sixth-order Extended Kalman Filter (Moradi &
    Havangi, "Estimation of Wheel-Rail Adhesion Force Using Traction System Behavior", eqs 24-33) runs
    inside the step on the measured stator currents and the applied voltages, and estimates the motor's
    currents, rotor fluxes, speed and load torque; the adhesion force follows from the load torque,
    ``F_a = n_i T_L / (2 r)`` (eq. 18). By default the drive also takes its flux angle from the EKF.
    The true creepage, vehicle speed and friction are never observed; they are in ``info``.

    Within one step, for each drive sample (0.5 ms on ``traction``, 1 ms on ``paper``): drive ->
    held voltage -> plant RK4 substeps -> current sensors (seeded Gaussian noise) -> estimator; then the
    reward, termination, observation and info values: the whole step is one compiled call
    (railgym.envs.task); Python only draws the random numbers and wraps the arrays.

    ## Action Space

    ``Box(-1, 1, (1,), float32)``: the torque command as a fraction of the drive's torque limit
    (3.6 kN m on ``traction``, 100 N m on ``paper``). The drive further limits it to
    ``P_max / |omega_m|`` and by its current and voltage limits. Out-of-range actions are clipped and
    counted (``info["action_clip_count"]``); NaN or infinite actions raise ``ValueError``, actions that are
    not real numbers (strings, bytes, complex, bools) ``TypeError``, an action of more than one value
    ``ValueError``. Integer arrays are accepted.

    ## Observation Space

    ``Box(-10, 10, (6 * history,), float32)`` (+1 per frame with ``ground_speed_sensor=True``, +3 with
    ``estimator_obs=True``, +3 with ``privileged=True``, in that order), newest frame first;
    ``env.obs_names`` labels every entry:

    | Num | Observation | Normalised by | Source |
    |---|---|---|---|
    | 0 | motor speed omega_m [rad/s] | motor speed at 30 m/s | estimated (EKF) |
    | 1 | motor acceleration d omega_m / dt over the last step [rad/s^2] | T_max / J_eqv | estimated (EKF) |
    | 2 | load torque T_L [N m] | drive torque limit T_max | estimated (EKF) |
    | 3 | adhesion coefficient F_a / F_N [-], F_a = n_i T_L / (2 r) | nominal wheel load | estimated (EKF) |
    | 4 | driver's traction demand [-] | fraction of the available torque min(T_max, P_max/omega) | known (driver) |
    | 5 | previous action [-] | - | known |
    | 6 | ground speed V [m/s] (only with ``ground_speed_sensor``) | 30 m/s | measured (noisy) |
    | +0 | estimator health flag [-]: 1 healthy, 0 lost (``estimator_obs``) | - | estimator monitor |
    | +1 | log10(windowed NIS / 2) [-]: about 0 if consistent (``estimator_obs``) | - | estimator monitor |
    | +2 | standard deviation of the load-torque estimate [N m] (``estimator_obs``) | T_max | estimated (EKF) |
    | +0 | true creepage xi [-] (only with ``privileged``) | - | **privileged** (truth) |
    | +1 | true creepage at the adhesion peak xi* [-] (only with ``privileged``) | - | **privileged** (truth) |
    | +2 | true vehicle speed V [m/s] (only with ``privileged``) | 30 m/s | **privileged** (truth) |

    The privileged entries (after the ground speed, if any) are the truth no real drive has: they exist
    for ceiling controllers ("how much does the rail allow?") and ablations, never for a deployable
    controller. They equal ``info["creepage"]``, ``info["peak_creepage"]`` and
    ``info["vehicle_speed_mps"] / 30`` of the same step.

    With ``estimator="oracle"`` entries 0-3 are the *true* states (privileged information, for
    ablations only).

    The estimator is watched (``estimator_health=True``, railgym.estimation.health): after every drive
    sample its state is checked against bounds from the nameplate, its covariance trace against a limit
    and its windowed NIS against a divergence threshold; a lost filter is re-initialised from the measured
    currents, the rated flux and its last trusted speed. ``info["estimator_resets"]`` counts the
    re-initialisations of the episode, ``info["estimator_healthy"]`` is 0 on a step in which the filter
    was lost, ``info["estimator_nis_window"]`` is the windowed NIS (mean 2 for a consistent filter) and
    ``info["estimator_nis_consistent"]`` 1.0 while it lies inside its two-sided 95 % chi-square bounds.

    ## Rewards

    Per step, with ``F_target = min(F_demand, F_peak)`` the achievable traction per wheel (``F_demand``:
    the demanded torque at the wheel, capped by the drive's steady-state capability at the vehicle's
    speed, ``railgym.physics.capability``: above base speed the inverter's voltage allows far less than
    ``P_max / omega``)::

        r = w_traction * clip(1 - |F_mean - F_target| / F_target, -1, 1)
            - w_creep * min(max(xi_max / xi_peak - 1, 0), 5)
            - w_past * [xi_max > xi_peak]
            - w_rate * (a_k - a_{k-1})^2
            - w_termination * [runaway slip]

    Each term is in ``info["reward_terms"]``; the weights are a frozen ``RewardWeights`` (defaults
    1, 1, 0.5, 0.5, 10). See ``railgym.envs.reward``.

    ## Starting State

    The scenario sets the initial vehicle speed; the wheel rolls at zero creepage, the machine is
    magnetised to its rated flux with no torque, the rail is at the scenario's first condition. The EKF
    starts from the measured currents, the rated flux, the known initial speed and ``T_L = 0``, with the
    preset's P0.

    ## Episode End

    - Termination: runaway slip, ``|creepage| > max_creepage`` (default 1.0: the wheel surface runs at
      twice the vehicle speed); ``max_creepage=None`` disables it.
    - Truncation: the scenario's duration (35 s for ``paper``). The env enforces it itself (the number of
      steps depends on ``control_period``), so the registration sets no ``max_episode_steps``.
    - After the end, ``step()`` raises ``gymnasium.error.ResetNeeded`` until ``reset()``; so it does before
      the first reset and after a ``reset()`` that raised (a failed reset leaves the env unusable, never
      half-reset).

    ## Constants for controllers

    ``env.unwrapped.nameplate`` (:class:`railgym.envs.core.Nameplate`): torque and power limits, gear ratio,
    wheel radius, J_eqv, control and sample periods, nominal wheel load and the observation scales.

    ## Arguments

    | argument | default | allowed |
    |---|---|---|
    | preset | "traction" | "traction", "paper" |
    | scenario | "paper" | a name of ``list_scenarios()``, "random", "random:N", a .yaml/.json path, a Scenario |
    | estimator | "ekf" | "ekf", "ukf", "oracle" |
    | discretisation | "adaptive" | the estimator's: "euler", "rk4", "rk4x2", "rk4x4", "rk4x16", "adaptive" |
    | control_period | 0.01 | a whole multiple of the drive's sample period, in [1e-4, 1] s |
    | flux_source | "estimator" | "estimator" (sensorless drive), "true" |
    | ground_speed_sensor | False | add a noisy ground-speed measurement (for creep controllers) |
    | ground_speed_noise | 0.05 | its standard deviation [m/s] |
    | estimator_health | True | watch the estimator and re-initialise it when it is lost |
    | estimator_obs | False | append the estimator's health flag, windowed NIS and load-torque std |
    | privileged | False | append the true creepage, peak creepage and vehicle speed (ceiling controllers only) |
    | history | 1 | number of stacked observation frames, 1-64 |
    | reward | RewardWeights() | a RewardWeights or a dict of its fields |
    | max_creepage | 1.0 | runaway-slip limit, or None |
    | ukf_alpha, ukf_beta, ukf_kappa | 1, 0, 1 | the UKF's sigma-point parameters (the paper's) |
    | render_mode | None | "rgb_array", "human" |

    >>> import gymnasium as gym, railgym
    >>> env = gym.make("railgym/ReAdhesion-v0", preset="traction", scenario="paper", estimator="ekf",
    ...                control_period=0.01)
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape
    (6,)

    ## Version History

    - v0: initial release.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 10}

    def __init__(self, render_mode: str | None = None, **kwargs):
        """``ReAdhesionEnv(render_mode=None, **options)``: the options are the fields of
        :class:`railgym.envs.core.EnvConfig` (``help(EnvConfig)`` lists them with defaults and ranges)."""
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, "
                             f"got {render_mode!r}")
        self.config = make_config(kwargs)
        self.core = EnvCore(1, self.config)
        self.render_mode = render_mode
        self.action_space = spaces.Box(*self.core.action_bounds, (1,), np.float32)
        dim = self.core.obs_dim_base * self.config.history
        self.observation_space = spaces.Box(-OBS_CLIP, OBS_CLIP, (dim,), np.float32)
        #: Names of the observation entries (newest frame first with history > 1).
        self.obs_names = self.config.obs_names
        self._sensor_rng: np.random.Generator | None = None
        self._rngs: list[np.random.Generator] = []
        # Why step() may not run now (None: it may): before the first reset, after a failed reset, after the
        # episode's end.
        self._not_ready: str | None = "call reset() before step()"
        self._trace: list[dict] = []
        self._fig = None

    @property
    def scenario(self):
        return self.core.scenarios[0]

    @property
    def nameplate(self) -> Nameplate:
        """The drive's and the env's constants a controller may use (:class:`railgym.envs.core.Nameplate`)."""
        return self.core.nameplate

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        # A reset that fails (bad seed, options or scenario) leaves the env unusable until a reset succeeds.
        self._not_ready = "the last reset() failed; call reset() again before step()"
        super().reset(seed=seed)
        scen_rng, self._sensor_rng = spawn_rngs(self.np_random)
        scenario = None
        if options:
            unknown = sorted(set(options) - {"scenario"})
            if unknown:
                raise ValueError(f"reset options: unknown key(s) {unknown}; allowed: ['scenario']")
            from railgym.scenarios import get_scenario

            scenario = get_scenario(options["scenario"], rng=scen_rng)
        self.core.reset_one(0, scen_rng, self._sensor_rng, scenario)
        self._rngs = [self._sensor_rng]
        self._not_ready = None
        self._trace = []
        obs = self.core.observation(np.array([0]))[0]
        info = {"scenario": self.scenario.name, "time_s": 0.0}
        if self.render_mode == "human":
            self.render()
        return obs, info

    def step(self, action):
        if self._not_ready is not None:
            raise ResetNeeded(f"ReAdhesion-v0: {self._not_ready}")
        obs, reward, term, trunc = self.core.step(action, self._rngs)
        if term[0] or trunc[0]:
            self._not_ready = "the episode has ended (terminated or truncated); call reset() before step()"
        info = self.core.info_one(0)
        if self.render_mode is not None:
            self._trace.append({k: info[k] for k in ("time_s", "creepage", "peak_creepage", "adhesion_force_n",
                                                     "peak_force_n", "adhesion_force_est_n", "torque_cmd_nm",
                                                     "vehicle_speed_mps")})
            self._trace = self._trace[-600:]
            if self.render_mode == "human":
                self.render()
        return obs[0].copy(), float(reward[0]), bool(term[0]), bool(trunc[0]), info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("ReAdhesion-v0: render() called without a render_mode")
            return None
        from railgym.envs.render import draw_frame

        frame, self._fig = draw_frame(self, self._fig, interactive=self.render_mode == "human")
        return frame if self.render_mode == "rgb_array" else None

    def close(self):
        if self._fig is not None:
            import matplotlib.pyplot as plt

            plt.close(self._fig)
            self._fig = None

