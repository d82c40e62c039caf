"""Pattern re-adhesion control: cut the torque on slip detection, hold, re-apply with a ramp.

The classic anti-slip scheme of DC and early AC traction (a fixed torque *pattern* triggered by a slip
detector), here on the estimator's outputs only (no ground-speed sensor).

Law (per env, every control period)
-----------------------------------
* **Slip detection** (:class:`agents._common.SlipDetector`, shared with the sensorless PI): the excess shaft
  torque ``J_eqv dw/dt`` of the estimated acceleration, beyond what the controller's own torque increases
  explain, exceeds ``max(15 % of the applied torque, 60 N m, 4 sigma)`` in one step or
  ``max(15 %, 30 N m, 2.8 sigma)`` on a two-step mean (sigma: the running rms of the acceleration noise).
* **Cut**: the command drops by ``cut`` (50 %) at the slip; every further step that still slips cuts again
  (a cascade: a dry -> very-low drop, 2 kN m -> 0.1 kN m, is followed within four or five steps).
* **Hold** for ``hold_s`` (0.25 s) while the wheel decelerates back over the adhesion peak. The largest load
  torque ``T - J_eqv dw/dt`` seen during the hold (the adhesion the wheel passes through on its way back) is
  the *slip memory*; it decays by ``mem_decay`` (0.7) per event when a later event sees less.
* **Re-apply**: a fast ramp (``fast_rate`` = 0.5 T_max/s) up to ``memory`` (85 %) of the slip memory, then
  a slow ramp (``slow_rate`` = 10 %/s of the torque, at least ``slow_abs_rate`` = 2 % T_max/s) up to the
  driver's demand; the next slip restarts the pattern. The result is the familiar saw-tooth: the torque
  creeps up to the adhesion limit, slips, is cut and comes back.
* At episode start the torque ramps from zero at the fast rate (there is no slip memory yet).

The output is limited to the driver's demand as a fraction of the drive's available torque
``min(T_max, P_max/|w|)`` (the reading of the demand the benchmark's ``demand_force_n`` uses), never
negative.

Tuning and what was measured
----------------------------
``cut`` 0.5 per step and ``hold_s`` 0.25 s: the slowest recovery in the named scenarios (very-low rail,
100 N m of adhesion torque against J_eqv = 1.47 kg m^2) needs about 0.25 s at zero torque; a 0.4 s hold
lowered the mean utilisation of paper, the named scenarios and random:100000-100003 from 0.755 to 0.733
and did not shorten the time past the peak. ``memory`` 0.85 re-applies quickly to just below the last
slip level. The slow ramp sets the saw-tooth period (about 1.5 s to climb the last 15 %); the absolute
floor keeps a rising rail (very low -> dry) from taking half a minute to exploit. What the pattern cannot
see: a *stable* operating point past the peak. On dry rail at 15 m/s the falling branch is so flat
(96 % of the peak force at twice the peak creepage) and the drive's power limit ``P/omega`` falls with the
speed, so the wheel settles past the peak with no excess acceleration to detect (paper: 0-10 s).

Measured (traction, EKF, 10 ms, max_creepage=None, seed 0): paper 0.907 utilisation but 42 % of the time
past the peak; dry_to_very_low 0.801 / 29 %; tuning set random:100000-100039 mean 0.72 / 15 %.
"""

from __future__ import annotations

import numpy as np

from agents._common import ACCEL, DEMAND, OMEGA, Scales, SlipDetector, as_batch, batch_state

RUN, HOLD = 0, 1


class PatternReadhesion:
    """Torque cut / hold / ramp re-adhesion on slip detection (see the module docstring)."""

    name = "pattern"
    batch_invariant = True  # rows computed elementwise: a batch gives each row's numbers bit for bit

    def __init__(self, scales: Scales, *, cut: float = 0.5, hold_s: float = 0.25, fast_rate: float = 0.5,
                 slow_rate: float = 0.10, slow_abs_rate: float = 0.02, memory: float = 0.85, mem_decay: float = 0.7,
                 slip_rel: float = 0.15, slip_abs1_nm: float = 60.0, slip_abs2_nm: float = 30.0):
        self.s = scales
        self.cut = float(cut)  # fraction of the torque removed per slipping step
        self.n_hold = max(1, int(round(hold_s / scales.dt)))
        self.fast = float(fast_rate) * scales.dt  # per step, fraction of T_max
        self.slow = float(np.exp(slow_rate * scales.dt))
        self.slow_abs = float(slow_abs_rate) * scales.dt
        self.memory = float(memory)
        self.mem_decay = float(mem_decay)
        self.detector = SlipDetector(scales, slip_rel, slip_abs1_nm, slip_abs2_nm)

    @classmethod
    def from_env(cls, env, **kw) -> PatternReadhesion:
        return cls(Scales.from_env(env), **kw)

    def _init(self, n: int) -> dict[str, np.ndarray]:
        z = np.zeros(n)
        return {"u": z.copy(), "a_prev": z.copy(), "allow": z.copy(), "mode": np.zeros(n, dtype=np.int64),
                "hold": np.zeros(n, dtype=np.int64), "t_mem": np.full(n, np.inf), "t_peak": z.copy(),
                "t_load_prev": z.copy(), "noise": np.full(n, self.detector.noise_init)}

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        s = self.s
        o = as_batch(obs, s.obs_dim)
        n = o.shape[0]
        st, reset = batch_state(state, n, episode_start, self._init)
        w = o[:, OMEGA] * s.w_scale
        a = o[:, ACCEL] * s.a_scale
        st["a_prev"][reset] = a[reset]
        u_prev = st["u"]
        applied = u_prev * s.t_max
        slipping = self.detector.slipping(a, st["a_prev"], applied, st["allow"], st["noise"]) & ~reset
        t_load = np.maximum(applied - s.j_eqv * a, 0.0)  # load torque from the shaft balance

        mode, hold, t_mem, t_peak = st["mode"].copy(), st["hold"].copy(), st["t_mem"].copy(), st["t_peak"].copy()
        cap = np.clip(o[:, DEMAND], 0.0, 1.0) * s.available_fraction(w)
        # Running: fast ramp up to the slip memory, slow ramp above it, at most the demand.
        knee = self.memory * t_mem / s.t_max
        u = np.where(u_prev < knee, np.minimum(u_prev + self.fast, knee),
                     np.maximum(u_prev * self.slow, u_prev + self.slow_abs))
        u = np.where(u_prev <= 0.0, self.fast, u)
        # A slip while running starts the pattern: cut by ``cut``; every further step that still slips
        # cuts again (a cascade, so that a deep adhesion drop is followed within a few steps).
        held = mode == HOLD
        start = ~held & slipping
        u = np.where(start | (held & slipping), (1.0 - self.cut) * u_prev, np.where(held, u_prev, u))
        # During the hold the wheel decelerates back over the peak: the largest load torque seen is the
        # adhesion the rail gives, the slip memory for the re-application.
        t_avg = 0.5 * (t_load + st["t_load_prev"])
        t_peak = np.where(start, 0.0, np.where(held, np.maximum(t_peak, t_avg), t_peak))
        hold = np.where(start, self.n_hold, np.where(held, hold - 1, 0))
        ends = held & (hold <= 0)
        remembered = np.where(np.isfinite(t_mem), np.maximum(t_peak, self.mem_decay * t_mem), t_peak)
        t_mem = np.where(ends, remembered, t_mem)
        mode = np.where(hold > 0, HOLD, RUN)
        u = np.clip(np.minimum(u, cap), 0.0, 1.0)

        noise = self.detector.next_noise(st["noise"], a, st["a_prev"], (mode == RUN) & ~slipping & ~reset)
        st.update(u=u, a_prev=a, noise=noise, mode=mode, hold=hold, t_mem=t_mem, t_peak=t_peak, t_load_prev=t_load,
                  allow=self.detector.next_allow(st["allow"], u, u_prev))
        return u.astype(np.float32)[:, None], st
