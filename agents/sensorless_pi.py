"""Sensorless re-adhesion PI: adhesion-slope seeking on the estimator's outputs only.

The headline baseline. It uses the EKF's motor speed, acceleration and adhesion force (``F_a = n_i T_L /
(2 r)``) and the driver's demand, never the ground speed: the creepage is not observable, so the
controller regulates the *slope of the adhesion curve* ``d mu / d xi``, which is positive left of the peak,
zero at it and negative past it, and which it measures by dithering the torque.

Law (per env, every control period ``dt`` = 10 ms)
-------------------------------------------------
1. **Slope from a torque dither.** A sinusoidal dither at 2 Hz (exactly 50 control steps per period) is
   added to the torque. Each step, a DFT over the last period of the *differences* of the EKF speed and of
   the force estimate gives their phasors ``W`` and ``F`` at the dither frequency (differencing plus a
   whole period cancels a constant vehicle acceleration exactly). The EKF's force estimate lags the truth
   like a first-order filter with ``tau_F`` = 57 ms (measured with a 2 Hz dither on the ``paper`` schedule:
   -35 deg, gain 0.85; the motor torque follows the command within one 10 ms step, so no torque lag needs
   correcting), undone by ``F (1 + j Omega tau_F)``. The in-phase ratio ``Re(F W*) / |W|^2`` is
   ``dF_a / d omega_m``; times ``|omega_m| / F_N`` (``omega_m ~ V n_i / r``) it is ``d mu / d xi``, a
   condition- and speed-independent scale. Far left of the peak the contact is stiff and the speed response
   drowns in noise: there the lower bound ``|F| / (|W| + 0.03 rad/s)`` is used once it exceeds 3x the
   target (a large slope magnitude can only be the stable side: the falling branch of the Polach curve is
   flat). The dither amplitude adapts (time constant 0.2 s) to a speed response of 0.5 rad/s, within
   5-180 N m and at most half the torque plus 5 N m.
2. **Integral action on the slope error** (the "I" of the PI), in the log domain,
   ``d ln u_I / dt = K_i e`` with ``e = (s - s*) / s*``, ``s*`` = 0.6: ``K_i`` = 0.1 /s for
   ``-1 <= e <= 5``, an extra 0.03 /s per unit beyond 5 (far left, up to about 1 /s), and
   ``-0.1 - 2 (|e| - 1)`` /s once the slope is negative (past the peak).
3. **Fast ramp** at the start (and whenever the slope stays above 15x the target for a whole window):
   ``u`` grows at 5 /s (log) from 0.025 (90 N m, below the very-low peak at any speed) until, on two
   consecutive steps, the excess torque ``J_eqv dw/dt`` exceeds ``max(8 % of the torque, 20 N m)``: the
   creep accelerating under a ramp means the contact is softening near the peak. The torque then backs
   off to 0.97 x the load torque ``T - J_eqv dw/dt`` (by at most 30 %) and the slope loop takes over.
4. **Slip detection** (the "P" acting on the creep acceleration): the shared
   :class:`agents._common.SlipDetector` (excess torque above 10 % of the torque, 60 / 30 N m floors, 4
   sigma of the measured acceleration noise) catches sudden drops within a step; a slow runaway past the
   peak is caught on the mean acceleration over the last dither period (the dither cancels; noise about
   3 N m): excess above ``max(10 % of the torque, 15 N m)``.
5. **Recovery** after a slip: a braking torque of 0.3 x the load torque measured at the slip (deepened while
   the wheel still accelerates) until the peak is crossed on the way back - the force estimate has risen by
   100 N from its trough and then fallen by ``max(1.5 %, 100 N)`` on two consecutive steps, or the two-step
   load torque has fallen by ``max(8 %, 30 N m)`` from its largest value on two steps, while the wheel
   decelerates - then the torque is restored to 0.88 x that largest value (0.6 x after a 1 s timeout), and
   the slope loop resumes once a clean dither period is in its window.
6. **Anti-windup.** The integrator is clamped to ``demand * min(T_max, P_max/|omega|) - dither`` (so the
   dither keeps its full swing under the limit and the estimate stays valid when the demand limits), and to
   what the drive actually delivers, ``T_e = T_L^ + J_eqv dw/dt`` (+5 %), when the command has run more
   than that for 10 steps (the drive's voltage limit in field weakening delivers far less than
   ``P_max/omega`` above base speed).
7. **Output**: ``u = min(cap, u_I + d sin(Omega t))`` (a negative value only while braking in a recovery).

Tuning and reasoning
--------------------
* Time scales: near the target the wheel's creep time constant is ``J_eqv / k_T`` = 0.2 s
  (``k_T = (2 r / n_i) dF/d omega`` ~ 7 N m s/rad at 15 m/s), i.e. a corner at 0.8 Hz; the EKF's force lag
  is 57 ms (2.8 Hz). A 2 Hz dither sits above the creep corner (the speed response is inertia-dominated and
  its phase well defined) and below the EKF's corner (a 35 deg correction; a 4 Hz dither needs 55-60 deg,
  which magnifies any error of the lag model close to the peak, where the force response vanishes). The
  one-period window lags the slope by ~0.25 s. Near the target the slope falls about 19x faster than
  ``ln u`` rises (dry curve), so ``K_i`` = 0.1 /s gives a loop crossover near 1.9 rad/s with ~40 deg of
  phase margin left after the 0.45 s of window and creep lag.
* ``s*`` = 0.6 sits at 87-98 % of the peak force on the paper's curves from 5 to 25 m/s (dry 93-96 %,
  very low 87-93 %). On paper, the named scenarios and random:100000-100039, 0.5 raised the mean
  utilisation from 0.854 to 0.865 but doubled the mean time past the peak on the random set (0.72 % ->
  1.44 %, worst episode 2.6 % -> 6.2 %).
* Measured estimator quality (open loop, 10 N m dither, dry rail at 15 m/s): the slope reads 15-30 % high
  near the target with a standard deviation of 0.1-0.16 (in ``d mu / d xi``, against a target of 0.6).
* Observation scales behind the thresholds: one step of EKF speed noise (0.08 rad/s at 15 m/s) is
  ``J_eqv dw/dt`` ~ 19 N m rms (~30 N m at 16-18 m/s, hence the noise-following threshold); the force
  estimate's noise is ~26 N per sample. The 100 N force steps of the recovery are ~4 sigma.
* Braking in the recovery (``cut`` = -0.3): at very low adhesion (100 N m) zero torque decelerates the
  wheel at only 0.2 creepage/s; braking with 30 % of the adhesion torque is 30 % faster and cannot itself
  slip the wheel (it stays below the adhesion). Against the non-braking variant (``cut`` = +0.2, a
  constructor argument) it cut the mean time past the peak from 1.8 % to 1.2 % on the four named scenarios
  and from 1.0 % to 0.7 % on random:100000-100039, for 0.5 % of utilisation on the latter.
* What was measured while tuning (seed 0; paper, dry_to_very_low, leaves, oil and random:100000-100079;
  the held-out random:0-99 were not used): the start ramp at 5 /s instead of 3 /s raised the mean
  utilisation by 0.8 % on random:100000-100039 and 2 % on the named scenarios (paper 0.907 -> 0.923);
  following the measured acceleration noise removed false slips at 16-18 m/s; the mean-acceleration
  runaway test removed the worst case (a 5 s drift past the peak at 3 m/s on very-low rail, where
  creepage is a poor coordinate and the slope past the peak is only -0.02); the drive-limit clamp stopped
  an integrator windup above base speed.

Measured (traction, EKF, 10 ms, max_creepage=None) when tuned: paper 0.923 utilisation, 0.17 % of the
time past the peak (seeds 0-5: 0.911-0.927 and 0.14-0.17 %); dry_to_very_low 0.869 / 2.3 % (the recovery
from the drop: at very-low adhesion the wheel needs ~0.3 s to come back even while braking); tuning set
random:100000-100079 mean 0.85 / 0.85 %. With the drive's voltage-limited torque current and the
capability-capped achievable traction (later): paper 0.919 / 0.1 % (seed 0), 0.920 over seeds 0-2;
random:100000-100023 0.877 / 0.94 %. The applied torque is read from the observation (``prev_action``),
so a supervising policy that scales the output does not bias the slip detector.
"""

from __future__ import annotations

import numpy as np

from agents._common import (
    ACCEL,
    ADHESION,
    DEMAND,
    LOAD_TORQUE,
    OMEGA,
    PREV_ACTION,
    Scales,
    SlipDetector,
    as_batch,
    batch_state,
)

NORMAL, RECOVER, RAMP = 0, 1, 2


class SensorlessPI:
    """Adhesion-slope seeking re-adhesion controller on the EKF outputs only (see the module docstring)."""

    name = "sensorless_pi"

    def __init__(self, scales: Scales, *,
                 # slope estimation by a torque dither
                 dither_hz: float = 2.0, w_target: float = 0.5, d_min_nm: float = 5.0, d_max_nm: float = 180.0,
                 d_start_nm: float = 72.0, d_adapt_s: float = 0.2, d_rel_max: float = 0.5,
                 ekf_lag_s: float = 0.057, w_noise: float = 0.03, stiff_factor: float = 3.0,
                 # integral action on the slope error
                 slope_target: float = 0.6, ki: float = 0.1, e_knee: float = 5.0, ki_far: float = 0.03,
                 k_neg: float = 2.0, err_lo: float = -10.0, err_hi: float = 30.0, blind_rate: float = 0.05,
                 # fast ramp (start, and whenever far left of the peak)
                 u_start: float = 0.025, ramp_rate: float = 5.0, ramp_stop: float = 0.08, ramp_stop_nm: float = 20.0,
                 ramp_back: float = 0.97, ramp_back_min: float = 0.7, ramp_enter: float = 15.0,
                 # slip detection and recovery
                 slip_rel: float = 0.1, slip_abs1_nm: float = 60.0, slip_abs2_nm: float = 30.0,
                 allow_tau_s: float = 0.03, allow_dither: float = 1.5, drift_rel: float = 0.1, drift_nm: float = 15.0,
                 cut: float = -0.3, restore: float = 0.88,
                 rec_rise_n: float = 100.0, rec_drop: float = 0.015, rec_drop_n: float = 100.0,
                 rec_drop_t: float = 0.08, rec_drop_nm: float = 30.0, rec_max_s: float = 1.0,
                 restore_timeout: float = 0.6,
                 # drive-limit anti-windup
                 sat_margin: float = 0.05, sat_steps: int = 10, u_min: float = 0.005):
        self.s = scales
        dt = scales.dt
        self.n_win = max(2, int(round(1.0 / (dither_hz * dt))))
        self.omega_d = 2.0 * np.pi / (self.n_win * dt)  # a whole number of samples per dither period
        self.phase = np.exp(-1j * self.omega_d * dt * np.arange(self.n_win))
        self.sine = np.sin(self.omega_d * dt * np.arange(self.n_win))
        self.to_amp = 2.0 / self.n_win / (self.omega_d * dt)  # DFT of differences -> amplitude of the signal
        self.lag_comp = 1.0 + 1j * self.omega_d * ekf_lag_s  # undoes the EKF's first-order lag on F_a
        self.w_target, self.d_min, self.d_max, self.d_start = w_target, d_min_nm, d_max_nm, d_start_nm
        self.d_adapt, self.d_rel_max = dt / d_adapt_s, d_rel_max
        self.w_noise, self.stiff_factor = w_noise, stiff_factor
        self.slope_target, self.ki, self.e_knee, self.ki_far = slope_target, ki, e_knee, ki_far
        self.k_neg, self.err_lo, self.err_hi, self.blind_rate = k_neg, err_lo, err_hi, blind_rate
        self.u_start, self.ramp_rate, self.ramp_stop, self.ramp_stop_nm = u_start, ramp_rate, ramp_stop, ramp_stop_nm
        self.ramp_back, self.ramp_back_min, self.ramp_enter = ramp_back, ramp_back_min, ramp_enter
        self.detector = SlipDetector(scales, slip_rel, slip_abs1_nm, slip_abs2_nm, allow_tau_s)
        self.allow_dither = allow_dither
        self.drift_rel, self.drift_nm = drift_rel, drift_nm
        self.cut, self.restore = cut, restore
        self.rec_rise_n, self.rec_drop, self.rec_drop_n = rec_rise_n, rec_drop, rec_drop_n
        self.rec_drop_t, self.rec_drop_nm = rec_drop_t, rec_drop_nm
        self.restore_timeout = restore_timeout
        self.rec_max = max(3, int(round(rec_max_s / dt)))
        self.sat_margin, self.sat_steps, self.u_min = sat_margin, int(sat_steps), u_min

    @classmethod
    def from_env(cls, env, **kw) -> SensorlessPI:
        return cls(Scales.from_env(env), **kw)

    def _init(self, n: int) -> dict[str, np.ndarray]:
        z = np.zeros(n)
        zi = np.zeros(n, dtype=np.int64)
        return {"k": zi.copy(), "mode": np.full(n, RAMP, dtype=np.int64), "u_i": np.full(n, self.u_start),
                "u_prev": z.copy(), "w_prev": z.copy(), "f_prev": z.copy(), "a_prev": z.copy(),
                "t_load_prev": z.copy(), "n_below": zi.copy(), "nf_below": zi.copy(),
                "buf_w": np.zeros((n, self.n_win)), "buf_f": np.zeros((n, self.n_win)),
                "clean": zi.copy(), "dither": np.full(n, self.d_start), "slope": z.copy(), "allow": z.copy(),
                "rec": zi.copy(), "t_slip": z.copy(), "t_best": z.copy(), "f_min": z.copy(), "f_best": z.copy(),
                "sat": zi.copy(), "noise": np.full(n, self.detector.noise_init), "ramp_k": zi.copy(),
                "n_soft": zi.copy(), "target": np.full(n, self.slope_target)}

    def _slope(self, st, w, f, k):
        """Adhesion slope d mu / d xi from the last dither period of speed and force differences."""
        rows = np.arange(w.size)
        slot = k % self.n_win
        st["buf_w"][rows, slot] = w - st["w_prev"]
        st["buf_f"][rows, slot] = f - st["f_prev"]
        sw = (st["buf_w"] @ self.phase) * self.to_amp  # speed phasor at the dither frequency [rad/s]
        sf = (st["buf_f"] @ self.phase) * self.to_amp * self.lag_comp  # force phasor, EKF lag undone [N]
        w_amp, f_amp = np.abs(sw), np.abs(sf)
        k_re = np.real(sf * np.conj(sw)) / np.maximum(w_amp**2, 1e-12)  # in-phase dF_a/d omega_m [N s/rad]
        k_low = f_amp / (w_amp + self.w_noise)  # a lower bound on |dF/dw| that speed noise cannot inflate
        to_slope = np.abs(w) / self.s.f_n  # dF/d omega_m -> d mu / d xi, with omega_m ~ V n_i / r
        stiff = k_low * to_slope > self.stiff_factor * self.slope_target
        return np.where(stiff, k_low, k_re) * to_slope, w_amp

    def features(self, state) -> np.ndarray:
        """Internal signals for a supervising policy, ``(n, 5)``: the slope estimate and the set-point over the
        nominal target (slope clipped to [-5, 20]), and the mode (normal, recovering, ramping) one-hot."""
        s0 = self.slope_target
        mode = state["mode"]
        return np.stack([np.clip(state["slope"] / s0, -5.0, 20.0), state["target"] / s0, mode == NORMAL,
                         mode == RECOVER, mode == RAMP], axis=1).astype(np.float32)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        s = self.s
        o = as_batch(obs, s.obs_dim)
        n = o.shape[0]
        st, reset = batch_state(state, n, episode_start, self._init)
        w = o[:, OMEGA] * s.w_scale
        a = o[:, ACCEL] * s.a_scale
        f = o[:, ADHESION] * s.f_n
        t_l = o[:, LOAD_TORQUE] * s.t_max
        cap = np.clip(o[:, DEMAND], 0.0, 1.0) * s.available_fraction(w)
        for key, val in (("w_prev", w), ("f_prev", f), ("a_prev", a)):
            st[key][reset] = val[reset]
        k = st["k"]
        mode, u_i = st["mode"].copy(), st["u_i"].copy()

        # --- adhesion slope, dither amplitude ------------------------------------------------------------
        slope, w_amp = self._slope(st, w, f, k)
        clean = np.minimum(st["clean"] + 1, self.n_win)
        full = clean >= self.n_win
        ratio = np.clip(self.w_target / np.maximum(w_amp, 1e-6), 0.5, 2.0)
        dither = np.where(full & (mode == NORMAL), st["dither"] * ratio**self.d_adapt, st["dither"])
        dither = np.clip(dither, self.d_min, self.d_max)

        # --- slip detection ------------------------------------------------------------------------------
        applied = o[:, PREV_ACTION] * s.t_max  # what the env applied (a residual policy may scale our output)
        t_load = applied - s.j_eqv * a  # load torque from the shaft balance over the last step [N m]
        t_avg = 0.5 * (t_load + st["t_load_prev"])
        slipping = self.detector.slipping(a, st["a_prev"], applied, st["allow"], st["noise"]) & ~reset

        # --- RAMP: fast exponential ramp until the creep acceleration shows the contact softening --------
        ramping = mode == RAMP
        ramp_k = np.where(ramping, st["ramp_k"] + 1, 0)
        _, ex2 = self.detector.excess(a, st["a_prev"], st["allow"])
        softening = ramping & (ex2 > np.maximum(self.ramp_stop * np.abs(applied), self.ramp_stop_nm))
        n_soft = np.where(softening & (ramp_k > 3), st["n_soft"] + 1, 0)
        soft = n_soft >= 2
        stop = ramping & (soft | (u_i >= cap))
        u_i = np.where(ramping & ~stop, u_i * np.exp(self.ramp_rate * s.dt), u_i)
        back = np.clip(self.ramp_back * t_avg / s.t_max, self.ramp_back_min * u_i, u_i)
        u_i = np.where(stop & soft, back, u_i)
        mode = np.where(stop, NORMAL, mode)
        clean = np.where(ramping, 0, clean)

        # --- NORMAL: integral action on the relative slope error (log domain) ----------------------------
        normal = (mode == NORMAL) & ~stop
        target = st["target"]  # the set-point s* (a supervisor may set it per env; agents/residual.py)
        err = np.clip((slope - target) / target, self.err_lo, self.err_hi)
        left = self.ki * np.minimum(err, self.e_knee) + self.ki_far * np.maximum(err - self.e_knee, 0.0)
        rate = np.where(err >= -1.0, left, -self.ki + self.k_neg * (err + 1.0))
        u_i = np.where(normal, u_i * np.exp(np.where(full, rate, self.blind_rate) * s.dt), u_i)
        far = normal & full & (slope > self.ramp_enter * self.slope_target) & (u_i < cap - dither / s.t_max)
        mode = np.where(far, RAMP, mode)
        # a slow runaway past the peak: the mean acceleration over the last dither period (the dither
        # cancels over a whole period; noise ~3 N m) shows a persistent excess torque.
        drift_nm = s.j_eqv * st["buf_w"].sum(axis=1) / (self.n_win * s.dt)
        drifting = full & (drift_nm > np.maximum(self.drift_rel * np.abs(applied), self.drift_nm))
        enter = normal & (slipping | drifting)

        # --- RECOVER: cut while the wheel decelerates back over the peak, restore when it is crossed -----
        rec = np.where(enter, 0, st["rec"] + 1)
        t_slip = np.where(enter, np.maximum(t_load, 0.0), st["t_slip"])
        t_best = np.where(enter, 0.0, st["t_best"])
        f_min = np.where(enter, f, st["f_min"])
        f_best = np.where(enter, 0.0, st["f_best"])
        mode = np.where(enter, RECOVER, mode)
        inrec = (mode == RECOVER) & ~enter
        t_slip = np.where(inrec & slipping, np.minimum(t_slip, np.maximum(t_load, 0.0)), t_slip)
        t_best = np.where(inrec & (rec >= 2), np.maximum(t_best, t_avg), t_best)
        f_min = np.where(inrec, np.minimum(f_min, f), f_min)
        f_best = np.where(inrec & ((f_best > 0) | (f > f_min + self.rec_rise_n)), np.maximum(f_best, f), f_best)
        f_below = (f_best > 0) & (f < f_best - np.maximum(self.rec_drop * f_best, self.rec_drop_n))
        nf_below = np.where(inrec & f_below, st["nf_below"] + 1, 0)
        fell_f = nf_below >= 2
        below = (t_best > 0) & (t_avg < t_best - np.maximum(self.rec_drop_t * t_best, self.rec_drop_nm))
        n_below = np.where(inrec & below, st["n_below"] + 1, 0)
        fell_t = n_below >= 2
        crossed = (fell_f | fell_t) & (a < 0.0)
        timeout = rec >= self.rec_max
        leave = inrec & (rec >= 3) & (crossed | timeout)
        peak_nm = np.where(f_best > 0, f_best / s.force_per_torque, np.where(t_best > 0, t_best, t_slip))
        level = np.where(crossed, self.restore, self.restore_timeout) * peak_nm
        u_i = np.where(mode == RECOVER, self.cut * t_slip / s.t_max, u_i)
        u_i = np.where(leave, np.maximum(level, self.cut * t_slip) / s.t_max, u_i)
        mode = np.where(leave, NORMAL, mode)
        clean = np.where((mode == RECOVER) | leave, 0, clean)

        # --- drive-limit anti-windup: T_e = T_L + J dw/dt is what the drive delivers ---------------------
        t_e = t_l + s.j_eqv * 0.5 * (a + st["a_prev"])
        over = (mode == NORMAL) & (u_i * s.t_max > (1.0 + self.sat_margin) * t_e + 2.0 * dither)
        sat = np.where(over, st["sat"] + 1, 0)
        u_i = np.where(sat >= self.sat_steps,
                       np.minimum(u_i, ((1.0 + self.sat_margin) * t_e + dither) / s.t_max), u_i)

        # --- output: integrator + dither, below the demand and the drive's limit -------------------------
        normal = mode == NORMAL
        d = np.minimum(dither / s.t_max, self.d_rel_max * u_i + self.d_min / s.t_max)
        u_i = np.where(normal, np.clip(u_i, self.u_min, np.maximum(cap - d, self.u_min)), u_i)
        u_raw = u_i + np.where(normal, d * self.sine[k % self.n_win], 0.0)
        u = np.clip(np.minimum(cap, u_raw), -1.0, 1.0)
        clean = np.where(u_raw > cap, 0, clean)
        noise = self.detector.next_noise(st["noise"], a, st["a_prev"],
                                         (st["mode"] == NORMAL) & (mode == NORMAL) & ~slipping & ~reset)
        allow = self.detector.next_allow(st["allow"], u, st["u_prev"],
                                         self.allow_dither * np.where(normal, d, 0.0) * s.t_max)

        st.update(k=k + 1, mode=mode, u_i=u_i, u_prev=u, w_prev=w, f_prev=f, a_prev=a, t_load_prev=t_load,
                  clean=clean, dither=dither, slope=slope, allow=allow, rec=rec, t_slip=t_slip, t_best=t_best,
                  n_below=n_below, nf_below=nf_below, f_min=f_min, f_best=f_best, sat=sat, noise=noise,
                  ramp_k=ramp_k, n_soft=n_soft)
        return u.astype(np.float32)[:, None], st
