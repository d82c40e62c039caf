"""Shared pieces of the classic re-adhesion baselines: the env's constant scales, the observation layout,
batched controller memory (the predictor protocol's ``state``) and a wheel-slip detector.

Every baseline reads only the observation at run time. The constants below are read once from the env at
construction (``Scales.from_env``, from the env's public ``nameplate``): they are the drive's and the
drivetrain's nameplate data (torque and power limits, gear ratio, wheel radius, inertia, the control period),
which any traction controller knows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from railgym.envs.core import BASE_OBS, V_SCALE

OMEGA = BASE_OBS.index("omega_m_est")
ACCEL = BASE_OBS.index("accel_est")
LOAD_TORQUE = BASE_OBS.index("load_torque_est")
ADHESION = BASE_OBS.index("adhesion_coeff_est")
DEMAND = BASE_OBS.index("demand")
PREV_ACTION = BASE_OBS.index("prev_action")
GROUND_SPEED = len(BASE_OBS)  # only with ground_speed_sensor=True

try:  # the ufunc behind np.clip, without its Python dispatch (the same numbers, a few us less per call)
    from numpy._core.umath import clip
except ImportError:  # pragma: no cover - another numpy layout
    clip = np.clip


@dataclass(frozen=True)
class Scales:
    """The env's constant scales and nameplate data (SI units)."""

    w_scale: float  # motor speed at 30 m/s [rad/s]: obs[OMEGA] * w_scale = omega_m
    a_scale: float  # T_max / J_eqv [rad/s^2]
    t_max: float  # drive torque limit [N m]
    p_max: float  # drive power limit [W]
    f_n: float  # nominal wheel load [N]
    n_i: float  # gear ratio [-]
    r: float  # wheel radius [m]
    dt: float  # control period [s]
    obs_dim: int  # entries per observation frame
    v_scale: float = V_SCALE  # [m/s] ground-speed normalisation

    @property
    def j_eqv(self) -> float:
        """Inertia referred to the motor shaft [kg m^2]."""
        return self.t_max / self.a_scale

    @property
    def force_per_torque(self) -> float:
        """Adhesion force per wheel per N m of motor torque, ``n_i / (2 r)`` [1/m]."""
        return self.n_i / (2.0 * self.r)

    @classmethod
    def from_env(cls, env) -> Scales:
        """From the env's public nameplate (``env.unwrapped.nameplate``; a vector env's ``nameplate``)."""
        npl = getattr(env, "unwrapped", env).nameplate
        return cls(w_scale=npl.speed_scale, a_scale=npl.accel_scale, t_max=npl.torque_limit, p_max=npl.power_limit,
                   f_n=npl.f_n, n_i=npl.gear_ratio, r=npl.wheel_radius, dt=npl.dt, obs_dim=npl.frame_size,
                   v_scale=npl.v_scale)

    def available_fraction(self, omega_m: np.ndarray) -> np.ndarray:
        """The drive's torque limit ``min(T_max, P_max / |omega_m|)`` as a fraction of ``T_max``."""
        return np.minimum(1.0, self.p_max / np.maximum(np.abs(omega_m), 1e-6) / self.t_max)


def phasor(window: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """``window @ basis`` (one DFT bin of each row of a real ``(n, N)`` window) as a sum of products over
    each row, so that a row's result does not depend on the rows beside it (BLAS's matrix-vector product
    rounds a row alone differently from a row in a batch)."""
    return (window * basis.real).sum(axis=1) + 1j * (window * basis.imag).sum(axis=1)


def as_batch(obs, obs_dim: int) -> np.ndarray:
    """Observations as a float64 ``(n_env, obs_dim)`` array of the newest frame (stacked history is
    newest first, so the first ``obs_dim`` entries are the current frame)."""
    o = np.atleast_2d(np.asarray(obs, dtype=np.float64))
    if o.shape[1] < obs_dim:
        raise ValueError(f"observation has {o.shape[1]} entries per env, expected at least {obs_dim}")
    return o[:, :obs_dim]


def ground_speed_creepage(w, v_meas, st, reset, dt: float, alpha: float, beta: float, v_min: float, r: float,
                          n_i: float):
    """Creepage from the motor speed ``w`` [rad/s] and the measured ground speed ``v_meas`` [m/s] through an
    alpha-beta tracker (it follows an acceleration without lag and smooths the sensor noise); the tracker's
    state is ``st["v"]``, ``st["vdot"]`` (started at the measurement where ``reset``). Returns
    ``(xi, v, vdot, innovation)``: the caller stores ``v`` and ``vdot`` back when the step is done; the
    innovation ``v_meas - v_predicted`` [m/s] is the sensor's noise plus the tracker's prediction error."""
    st["v"][reset] = v_meas[reset]
    v_pred = st["v"] + dt * st["vdot"]
    resid = v_meas - v_pred
    v = v_pred + alpha * resid
    vdot = st["vdot"] + beta / dt * resid
    xi = (w * r / n_i - v) / np.maximum(np.abs(v), v_min)
    return xi, v, vdot, resid


def start_mask(episode_start, n: int) -> np.ndarray:
    if episode_start is None:
        return np.zeros(n, dtype=bool)
    m = np.asarray(episode_start, dtype=bool).reshape(-1)
    if m.size == 1 and n > 1:
        m = np.full(n, bool(m[0]))
    if m.size != n:
        raise ValueError(f"episode_start has {m.size} entries for {n} envs")
    return m


def batch_state(state, n: int, episode_start, init, keys: tuple[str, ...] | None = None
                ) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Controller memory for ``n`` envs: a copy of ``state`` (a dict of arrays with first axis ``n``), or a
    fresh one from ``init(n)`` when ``state`` is None, lacks one of ``init``'s names or is sized for another
    batch (the first axis of its first array; a controller's state arrays share it). Envs flagged in
    ``episode_start`` (and all envs of a fresh state) are reset to ``init``'s values. ``keys`` (the names
    ``init`` returns, if the caller knows them) spares building a fresh state on steps that reset no env.
    Returns the state and the mask of the envs reset in this call."""
    reset = start_mask(episode_start, n)
    fresh = None
    if keys is None:
        fresh = init(n)
        keys = tuple(fresh)
    if not isinstance(state, dict) or not state.keys() >= set(keys) or _rows(state[keys[0]]) != n:
        return (init(n) if fresh is None else fresh), np.ones(n, dtype=bool)
    st = {k: np.array(state[k], copy=True) for k in keys}
    if reset.any():
        fresh = init(n) if fresh is None else fresh
        for k, v in fresh.items():
            st[k][reset] = v[reset]
    return st, reset


def _rows(value) -> int | None:
    """The length of the first axis of ``value`` (None for a scalar)."""
    shape = value.shape if isinstance(value, np.ndarray) else np.shape(value)
    return shape[0] if shape else None


class SlipDetector:
    """Macro-slip detection on the estimated motor acceleration (shared by the sensorless PI and the
    pattern controller).

    On the stable side of the adhesion curve the wheel follows the vehicle: its acceleration is the
    vehicle's (below 1 m/s^2, about 20 rad/s^2 at the motor, i.e. ``J_eqv dw/dt`` below 30 N m on
    ``traction``) plus the short transient of the controller's own torque steps. A macro-slip (an
    adhesion drop, or a torque beyond the peak) shows as an excess torque ``J_eqv dw/dt`` that is a sizeable
    fraction of the applied torque, since the adhesion torque falls away behind the drive torque.

    The observation's acceleration is a one-step (10 ms) difference of the EKF speed estimate, whose
    noise (about 0.08 rad/s per sample on ``traction``) makes ``J_eqv dw/dt`` about 19 N m rms; the mean of
    two steps halves that. Slip is flagged when

        J a_1  - allow > max(rel |T|, abs1)   or   J (a_1 + a_2)/2 - allow > max(rel |T|, abs2)

    (``a_1`` this step's acceleration, ``a_2`` the previous one, ``T`` the torque applied over the last step),
    with both thresholds raised to 4 standard deviations of the measured acceleration noise where that is
    larger (the EKF speed noise grows with speed: about 30 N m rms for one step at 16 m/s):
    the one-step test catches a sudden drop within one control period, the two-step test catches smaller
    excesses at low torque with a lower noise floor. ``allow`` is the acceleration the controller's own
    torque increases explain: it jumps to each torque increase and decays with ``allow_tau_s`` (the creep
    transient of a stiff contact is a few ms; 30 ms is conservative), plus whatever the caller adds for a
    deliberate dither.
    """

    def __init__(self, scales: Scales, rel: float = 0.15, abs1_nm: float = 60.0, abs2_nm: float = 30.0,
                 allow_tau_s: float = 0.03, k_sigma: float = 4.0, noise_tau_s: float = 1.0,
                 noise_init_nm: float = 20.0, noise_max_nm: float = 50.0):
        self.s = scales
        self.rel = float(rel)
        self.abs1 = float(abs1_nm)
        self.abs2 = float(abs2_nm)
        self.decay = float(np.exp(-scales.dt / allow_tau_s))
        self.k_sigma = float(k_sigma)
        self.noise_gain = float(scales.dt / noise_tau_s)
        self.noise_init = float(noise_init_nm) ** 2
        self.noise_max = float(noise_max_nm) ** 2

    def excess(self, accel: np.ndarray, accel_prev: np.ndarray, allow: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One-step and two-step excess torques ``J dw/dt - allow`` [N m]."""
        j = self.s.j_eqv
        return j * accel - allow, j * 0.5 * (accel + accel_prev) - allow

    def slipping(self, accel: np.ndarray, accel_prev: np.ndarray, applied_nm: np.ndarray, allow: np.ndarray,
                 noise_var: np.ndarray | float | None = None) -> np.ndarray:
        """Slip flags. ``noise_var`` (the running variance of ``J dw/dt`` on the stable side, see
        :meth:`next_noise`) raises both thresholds to ``k_sigma`` standard deviations where the speed
        estimate is noisier than the fixed floors assume (it grows with speed)."""
        ex1, ex2 = self.excess(accel, accel_prev, allow)
        thr = self.rel * np.abs(applied_nm)
        sig = np.sqrt(self.noise_init if noise_var is None else noise_var)
        thr1 = np.maximum(np.maximum(thr, self.abs1), self.k_sigma * sig)
        thr2 = np.maximum(np.maximum(thr, self.abs2), self.k_sigma * sig / np.sqrt(2.0))
        return (ex1 > thr1) | (ex2 > thr2)

    def next_noise(self, noise_var: np.ndarray, accel: np.ndarray, accel_prev: np.ndarray,
                   update: np.ndarray) -> np.ndarray:
        """Running variance of the noise on ``J dw/dt`` (time constant ``noise_tau_s``), updated where
        ``update``. It is estimated from the step-to-step change of the acceleration (``/ sqrt 2``): the noise
        is white while a slip develops smoothly, so a slow runaway does not inflate it (and so cannot raise its
        own detection threshold). Capped at ``noise_max_nm``."""
        x = 0.5 * (self.s.j_eqv * (accel - accel_prev)) ** 2
        var = np.where(update, noise_var + self.noise_gain * (x - noise_var), noise_var)
        return np.minimum(var, self.noise_max)

    def next_allow(self, allow: np.ndarray, u_new: np.ndarray, u_prev: np.ndarray,
                   floor_nm: np.ndarray | float = 0.0) -> np.ndarray:
        """The allowance for the next step, after the command moved from ``u_prev`` to ``u_new``."""
        step = (u_new - u_prev) * self.s.t_max
        return np.maximum(np.maximum(allow * self.decay, step), floor_nm)
