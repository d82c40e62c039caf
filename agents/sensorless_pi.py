"""Sensorless re-adhesion PI: adhesion-slope seeking on the estimator's outputs (docstring: see below)."""

from __future__ import annotations

import numpy as np

from agents._common import ACCEL, ADHESION, DEMAND, LOAD_TORQUE, OMEGA, Scales, SlipDetector, as_batch, batch_state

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
                "n_soft": zi.copy()}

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
        applied = st["u_prev"] * s.t_max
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
        err = np.clip((slope - self.slope_target) / self.slope_target, self.err_lo, self.err_hi)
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
