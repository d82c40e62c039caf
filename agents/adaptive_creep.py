"""Adaptive creep controller with a ground-speed sensor: a creep PI whose creep target seeks the adhesion
peak by extremum seeking on the measured creepage and the estimated adhesion force.

Needs ``ground_speed_sensor=True``. This is what a drive with a radar would use: the creepage is measured
(up to the sensor's noise), but where the adhesion peak lies is not known and moves with the rail and the
speed (on the paper's curves from 0.014 on very-low rail at 25 m/s to 0.23 on dry rail at 5 m/s).

Law (per env, every control period ``dt``)
-----------------------------------------
1. **Creepage** as in :mod:`agents.creep_pi`: an alpha-beta tracker on the measured ground speed and the
   EKF's motor speed, ``xi^ = (omega_m^ r / n_i - V^) / max(V^, 1 m/s)``.
2. **Dithered target.** The creep target is ``xi* = xi_c exp(a sin(Omega t))``: a log-domain dither of
   amplitude ``a`` at ``f_dither`` (a whole number of control steps per period) around the centre ``xi_c``.
3. **Elasticity from the dither.** Each step a DFT over the last dither period of the *differences* of
   the wheel's surface speed ``omega_m^ r / n_i`` (divided by ``V^`` and by the window's mean measured
   creepage: ``d ln xi`` without the ground-speed noise, since the vehicle's speed changes too slowly to
   carry the dither and its steady acceleration cancels in the differences) and of ``ln mu^`` (the EKF's
   adhesion coefficient, its 57 ms lag undone by ``1 + j Omega tau_F``) gives their phasors ``X`` and ``M``;
   ``E = Re(M X*) / |X|^2`` is the curve's elasticity ``d ln mu / d ln xi``: 1 in the linear region, 0 at
   the peak, negative past it. On the Polach curves it is nearly the same function of ``xi / xi_peak`` on
   every rail and speed (about 0.15 at 0.4 of the peak creepage, 0.1 at 0.6, 0.05 at 0.8), which makes it a
   condition-independent set-point.
4. **Peak seeking.** ``d ln xi_c / dt = K_E (E - E*) / E*`` limited to ``[-rate_down, rate_up]``, once the
   window holds a whole clean period with a measurable response (``|X|`` at least ``x_min`` of the dither).
5. **Slips and adhesion drops.** While the measured creepage runs away beyond ``runaway`` x the target and
   a margin above it (``runaway_abs``, or ``runaway_sigma`` standard deviations of the measured creepage's
   noise where that is larger: the sensor's noise is measured from the tracker's innovations), or when the
   EKF's adhesion coefficient falls by more than ``drop_detect`` in ``ln mu`` below its peak-hold (which
   leaks at ``drop_leak`` per second), the centre falls to the restart target at once, the window restarts
   and the drive brakes with ``brake`` x the estimated adhesion torque until the wheel is back.
6. **Speed-scaled targets.** The start, the restart and the lowest centre are fractions ``f_start``,
   ``f_restart`` and ``f_min`` of ``xi_low(V) = xi_peak_low / sqrt(V / 1 m/s)``, the peak creepage of the
   lowest-adhesion rail the drive is designed for (0.071: the paper's very-low curve within 1.5 % from 2 to
   30 m/s), and at least ``xi_start``, ``xi_restart`` and ``xi_min``. At speed this is the paper's
   smallest peak creepage (0.014 at 25 m/s); at a few m/s every curve's peak lies at several times that
   (0.036 at 4 m/s on very-low rail, 0.25 on dry), where a fixed target of 0.008-0.015 is a slip speed
   below the ground-speed sensor's noise, and the seeker climbs from the stable side of the new peak.
7. **Low-rail cap.** The centre stays below ``f_cap xi_low(V) (mu_hold / mu_low)^cap_exponent`` (``mu_hold``:
   the leaky peak-hold of the EKF's adhesion coefficient of step 5, taken as ``mu_low`` where lower;
   ``mu_low`` 0.024, the lowest rail's peak adhesion coefficient). On the Polach curves the peak creepage
   shrinks with the adhesion: over the rails of the random scenarios' family (the named ones and ``mu_0``
   0.03-0.55, ``k_S`` 0.3-0.5, ``D`` 0.1-0.6, ``B`` 0.2-0.6, from 2 to 30 m/s) those whose peak coefficient is
   0.022-0.026 peak at 0.77-1.0 ``xi_low(V)`` (1.0 in the median), those at 0.038-0.045 at 1.0 or more, at
   0.095-0.137 at 1.49 or more (the tuning notes have the table). With the defaults, at each named rail's
   peak coefficient from 3 to 30 m/s, the cap is 0.76-0.86 of the peak creepage on very-low rail, 0.91-1.11
   on low rail, 1.9-2.2 on wet and 1.0-1.9 on dry rail, where the centre (about half the peak creepage)
   does not reach it. It binds where the elasticity estimate is at its noisiest: on very-low rail at speed
   the dither's force swing is about 40 N of a 1.3 kN force, and the estimate's spread over 1 s (0.2-0.4 at
   20 m/s, against the set-point 0.11) lets the centre wander past the peak.
8. **Creep PI** on ``xi*`` (log domain, anti-windup by clamping to the demand), as in :mod:`agents.creep_pi`.

Choices (tuned only on validation scenarios: first random:100000-100029 and the named paper,
dry_to_very_low, leaves, oil, low and dry, checked on random:100030-100099; the speed-scaled targets and
the wheel-speed phasor on random:100000-100199. The README's Results section has the held-out figures;
the documentation's tuning notes list every setting measured):

* The low-rail cap (``f_cap`` 0.75, ``cap_exponent`` 1) with ``E*`` 0.11, against the law without it
  and ``E*`` 0.12 (utilisation / time past the peak): on random:100000-100199 0.933 / 0.74 % against
  0.929 / 1.06 %; checked on random:100200-100399 (0.934 / 0.61 % against 0.931 / 1.07 %) and on the
  eight named scenarios x 3 seeds (0.934 / 0.60 % against 0.930 / 0.63 %). With ``E*`` 0.12 the cap alone
  halved the time past the peak at the same utilisation (0.929 / 0.58 %), where no setting of the seeker
  did (the tuning notes); ``f_cap`` 0.6-0.9 and ``cap_exponent`` 2 measured 0.926-0.930 / 0.54-0.72 % there,
  and with ``E*`` 0.10 ``f_cap`` 0.9 or ``cap_exponent`` 2 let more past the peak (1.23-1.25 % against 0.96 %).
* The speed-scaled targets (``f_start`` 0.8, ``f_restart`` 0.5, ``f_min`` 0.4 of ``xi_low(V)``) and the
  wheel-speed phasor: on random:100000-100199 the fixed targets (0.015 / 0.008 / 0.006) measured 0.916
  utilisation with 1.09 % of the time past the peak, 0.929 / 1.06 % with both. Below about 6 m/s the fixed
  targets were slip speeds of 0.03-0.06 m/s, inside the sensor's noise (0.05 m/s): the seeker, restarted
  there after an adhesion rise or at the start, read the elasticity near zero (the noise in ``X``
  attenuates the ratio: -25 % with a 0.1 m/s noise at 5 m/s on a synthetic curve) and stayed there for
  seconds (utilisation 0.32-0.78 in the worst episodes).
* The force for the elasticity is the EKF's adhesion estimate with its 57 ms lag undone at the dither
  frequency (``force="ekf"``), with ``E*`` = 0.11 (about half the peak creepage, 95 % of the peak force;
  0.12 before the low-rail cap). The shaft balance ``T_applied - J_eqv dw/dt`` (``force="torque_balance"``)
  is noisier: it needs ``E*`` 0.08 for the same operating point (0.929 utilisation / 1.0 % past the peak
  against 0.931 / 0.9 %, without the cap).
* The restart below the centre after a slip: restarting at the start-up target (0.012-0.015) put the
  dithered target past the peak on very-low rail at speed (0.81-1.34 of it) until the first clean window;
  a lower restart (0.008 then, ``f_restart`` 0.5 now) cut the time past the peak on random:100000-100029
  from 1.3 to 0.9 % (utilisation 0.933 -> 0.931). The drop detector (0.15 in ``ln mu``, a 14 % fall)
  catches a drop that the creep PI rides on the falling side without a runaway.
* ``runaway_sigma`` 4: a runaway margin of at least four standard deviations of the measured creepage's
  noise. With the speed-scaled targets it changed 7 of the 200 validation episodes (by less than 0.005
  each) at the default sensor noise, and measured +0.001 utilisation with 0.03 points less time past the
  peak at twice that noise (``ground_speed_noise`` 0.1 m/s): a safeguard for noisier sensors.
* 5 Hz dither (20 steps per period), amplitude 0.25 in ``ln xi``: 2 Hz tracked too slowly after adhesion
  rises, 10 Hz was too noisy (5 % past the peak); 0.25 against 0.15 cut the time past the peak from 2.0 to
  0.7 % for the same utilisation (the Polach curves are flat near the peak, so the swing costs little).
* ``rate_up`` 8 /s with ``K_E`` 1 /s: the climb to a newly higher peak (after a rise, and at the start)
  is where a slower seeker loses most. A slower ``K_E`` near the set-point (0.3 /s) ran the centre closer to
  the peak on constant rail but retreated too slowly after drops (5-7 % past the peak); a stronger brake
  (a floor of 0.2 ``T_max``) left wheels unrecovered.
"""

from __future__ import annotations

import numpy as np

from agents._common import (
    ACCEL,
    ADHESION,
    DEMAND,
    GROUND_SPEED,
    OMEGA,
    PREV_ACTION,
    Scales,
    as_batch,
    batch_state,
    ground_speed_creepage,
    phasor,
)

V_NOISE_START = 0.05  # m/s: the ground-speed noise assumed until the tracker's innovations have measured it


class AdaptiveCreep:
    """Creep PI with an extremum-seeking creep target (see the module docstring)."""

    name = "adaptive_creep"
    batch_invariant = True  # rows computed elementwise: a batch gives each row's numbers bit for bit
    env_kwargs = {"ground_speed_sensor": True}
    information = "ground_speed"

    def __init__(self, scales: Scales, *, e_target: float = 0.11, k_e: float = 1.0, rate_up: float = 8.0,
                 rate_down: float = 3.0, dither: float = 0.25, f_dither: float = 5.0, tau_f: float = 0.057,
                 x_min: float = 0.2, runaway: float = 1.5, runaway_abs: float = 0.006, brake: float = 0.3,
                 xi_start: float = 0.015, xi_restart: float = 0.008, xi_min: float = 0.006, xi_max: float = 0.4,
                 force: str = "ekf", xi_peak_low: float = 0.071, f_start: float = 0.8, f_restart: float = 0.5,
                 f_min: float = 0.4, runaway_sigma: float = 4.0, noise_tau: float = 1.0,
                 retreat_past: bool = False, kp: float = 0.6, ki: float = 6.0, err_clip: float = 5.0,
                 alpha: float = 0.08, beta: float = 0.002, v_min: float = 1.0, u_min: float = 0.01,
                 u_start: float = 0.02, drop_detect: float = 0.15, drop_leak: float = 0.5, f_cap: float = 0.75,
                 cap_exponent: float = 1.0, mu_low: float = 0.024):
        if scales.obs_dim <= GROUND_SPEED:
            raise ValueError("AdaptiveCreep needs the ground-speed sensor: make the env with ground_speed_sensor=True")
        self.s = scales
        self.n_win = int(round(1.0 / (f_dither * scales.dt)))
        if self.n_win < 4:
            raise ValueError(f"AdaptiveCreep: f_dither must leave >= 4 control steps per period, got {f_dither!r}")
        self.omega = 2.0 * np.pi / (self.n_win * scales.dt)
        k = np.arange(self.n_win)
        self.basis = np.exp(-1j * self.omega * scales.dt * k)  # per window slot
        self.lag = 1.0 + 1j * self.omega * float(tau_f)
        self.e_target, self.k_e = float(e_target), float(k_e)
        self.drop_detect, self.drop_leak = float(drop_detect), float(drop_leak) * scales.dt
        self.rate_up, self.rate_down = float(rate_up) * scales.dt, float(rate_down) * scales.dt
        self.dither, self.x_min, self.runaway = float(dither), float(x_min), float(runaway)
        self.runaway_abs = float(runaway_abs)
        self.ln_start, self.ln_min, self.ln_max = np.log(xi_start), np.log(xi_min), np.log(xi_max)
        self.ln_restart = float(np.log(xi_restart))
        self.kp, self.ki, self.err_clip = float(kp), float(ki), float(err_clip)
        self.alpha, self.beta, self.v_min = float(alpha), float(beta), float(v_min)
        self.u_min, self.u_start = float(u_min), float(u_start)
        self.retreat_past = bool(retreat_past)
        for name, value in (("xi_start", xi_start), ("xi_restart", xi_restart)):
            if not xi_min <= value <= xi_max:
                raise ValueError(f"AdaptiveCreep: {name} must be in [xi_min, xi_max] = [{xi_min}, {xi_max}], "
                                 f"got {value!r}")
        if not 0.0 <= xi_peak_low <= 1.0:
            raise ValueError(f"AdaptiveCreep: xi_peak_low must be in [0, 1] (0 turns the speed scaling off), got "
                             f"{xi_peak_low!r}")
        if not 0.0 <= f_min <= f_restart <= 1.5 or not 0.0 <= f_start <= 1.5:
            raise ValueError(f"AdaptiveCreep: need 0 <= f_min <= f_restart <= 1.5 and 0 <= f_start <= 1.5, got "
                             f"f_min={f_min!r}, f_restart={f_restart!r}, f_start={f_start!r}")
        if not 0.0 <= runaway_sigma <= 20.0:
            raise ValueError(f"AdaptiveCreep: runaway_sigma must be in [0, 20] (0 turns it off), got {runaway_sigma!r}")
        if not 0.0 <= f_cap <= 10.0:
            raise ValueError(f"AdaptiveCreep: f_cap must be in [0, 10] (0 turns the low-rail cap off), got {f_cap!r}")
        if not 0.0 <= cap_exponent <= 4.0:
            raise ValueError(f"AdaptiveCreep: cap_exponent must be in [0, 4], got {cap_exponent!r}")
        if not 0.0 < mu_low <= 1.0:
            raise ValueError(f"AdaptiveCreep: mu_low must be in (0, 1], got {mu_low!r}")
        if f_cap > 0.0 and xi_peak_low == 0.0:
            raise ValueError("AdaptiveCreep: the low-rail cap (f_cap > 0) scales with xi_peak_low: set "
                             "xi_peak_low > 0 or f_cap=0")
        if not noise_tau > 0.0:
            raise ValueError(f"AdaptiveCreep: noise_tau must be > 0 s, got {noise_tau!r}")
        self.xi_peak_low, self.f_start, self.f_restart, self.f_min = (float(xi_peak_low), float(f_start),
                                                                      float(f_restart), float(f_min))
        self.runaway_sigma, self.noise_a = float(runaway_sigma), scales.dt / float(noise_tau)
        # The tracker's output noise over the sensor's (steady-state alpha-beta filter): var ratio
        # (2 a^2 + 2 b - 3 a b) / (a (4 - 2 a - b)).
        a, b = float(alpha), float(beta)
        self.noise_gain = float(np.sqrt((2 * a * a + 2 * b - 3 * a * b) / (a * (4 - 2 * a - b))))
        if not 0.0 <= drop_detect <= 2.0:
            raise ValueError(f"AdaptiveCreep: drop_detect must be in [0, 2] (a fall of ln mu; 0 turns it off), got "
                             f"{drop_detect!r}")
        if force not in ("ekf", "torque_balance"):
            raise ValueError(f"AdaptiveCreep: force must be 'ekf' or 'torque_balance', got {force!r}")
        self.force = force
        self.f_cap, self.cap_exponent, self.ln_mu_low = float(f_cap), float(cap_exponent), float(np.log(mu_low))
        self.brake = float(brake)
        if force == "torque_balance":
            self.lag = 1.0 + 0.0j

    @classmethod
    def from_env(cls, env, **kw) -> AdaptiveCreep:
        return cls(Scales.from_env(env), **kw)

    def _init(self, n: int) -> dict[str, np.ndarray]:
        z = np.zeros(n)
        return {"v": z.copy(), "vdot": z.copy(), "mu_hold": np.full(n, -30.0), "ln_u": np.full(n, np.log(self.u_start)),
                "ln_xc": np.full(n, self.ln_start), "k": np.zeros(n, dtype=np.int64),
                "clean": np.zeros(n, dtype=np.int64),
                "dx": np.zeros((n, self.n_win)), "dm": np.zeros((n, self.n_win)), "xs": np.zeros((n, self.n_win)),
                "lw": z.copy(), "lm": z.copy(), "noise_var": np.full(n, V_NOISE_START ** 2),
                "elasticity": np.full(n, np.nan), "target": np.full(n, np.exp(self.ln_start))}

    def _ln_target(self, frac, xi_low, ln_lo):
        """``ln(frac xi_low)``, kept within ``[ln_lo, ln_max]``."""
        return np.log(np.clip(frac * xi_low, np.exp(ln_lo), np.exp(self.ln_max)))

    def _ln_cap(self, xi_low, ln_mu):
        """``ln(f_cap xi_low (mu / mu_low)^cap_exponent)``, with ``mu`` taken as ``mu_low`` where lower."""
        return np.log(self.f_cap * xi_low) + self.cap_exponent * np.maximum(ln_mu - self.ln_mu_low, 0.0)

    def creep_cap(self, speed, mu):
        """The low-rail cap on the target's centre at vehicle speed ``speed`` [m/s] with the adhesion
        coefficient ``mu`` (the module docstring's step 7); ``inf`` with the cap off (``f_cap=0``)."""
        speed, mu = np.asarray(speed, dtype=float), np.asarray(mu, dtype=float)
        if self.f_cap == 0.0:
            return np.full(np.broadcast(speed, mu).shape, np.inf)
        xi_low = self.xi_peak_low / np.sqrt(np.maximum(np.abs(speed), self.v_min))
        return np.exp(self._ln_cap(xi_low, np.log(np.maximum(mu, 1e-12))))

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        s = self.s
        o = as_batch(obs, s.obs_dim)
        n = o.shape[0]
        st, reset = batch_state(state, n, episode_start, self._init)
        w = o[:, OMEGA] * s.w_scale
        v_meas = o[:, GROUND_SPEED] * s.v_scale
        xi, v, vdot, innov = ground_speed_creepage(w, v_meas, st, reset, s.dt, self.alpha, self.beta, self.v_min,
                                                   s.r, s.n_i)
        # The sensor's noise from the tracker's innovations, for the runaway test.
        noise_var = np.where(reset, V_NOISE_START ** 2, st["noise_var"] + self.noise_a * (innov ** 2 - st["noise_var"]))
        v_abs = np.maximum(np.abs(v), self.v_min)
        sigma_xi = self.noise_gain * np.sqrt(noise_var) / v_abs  # the measured creepage's noise

        # The creep targets at the start, after a slip and at least, scaled with the lowest rail's peak creepage.
        xi_low = self.xi_peak_low / np.sqrt(v_abs)
        ln_start = self._ln_target(self.f_start, xi_low, self.ln_start)
        ln_restart = self._ln_target(self.f_restart, xi_low, self.ln_restart)
        ln_floor = self._ln_target(self.f_min, xi_low, self.ln_min)
        st["ln_xc"] = np.where(reset, ln_start, st["ln_xc"])

        # Elasticity from the last dither period: the differences of the wheel's surface speed over the
        # window's mean measured creepage (d ln xi without the ground-speed noise) and of ln mu.
        lw = w * s.r / s.n_i
        ln_mu_ekf = np.log(np.maximum(o[:, ADHESION], 1e-4))  # the EKF's adhesion coefficient (also the drop test)
        if self.force == "ekf":
            lm = ln_mu_ekf
        else:  # the shaft balance: the torque applied over the last step minus the inertia's share
            mu = (o[:, PREV_ACTION] * s.t_max - s.j_eqv * o[:, ACCEL] * s.a_scale) * s.force_per_torque / s.f_n
            lm = np.log(np.maximum(mu, 1e-4))
        k = st["k"] % self.n_win
        rows = np.arange(n)
        first = reset | (st["clean"] == 0)
        st["dx"][rows, k] = np.where(first, 0.0, (lw - st["lw"]) / v_abs)
        st["xs"][rows, k] = xi
        st["dm"][rows, k] = np.where(first, 0.0, lm - st["lm"])
        clean = np.where(reset, 0, st["clean"] + 1)
        xph = phasor(st["dx"], self.basis) / np.maximum(st["xs"].mean(axis=1), 1e-4)
        mph = phasor(st["dm"], self.basis) * self.lag
        x2 = np.abs(xph) ** 2
        # |X| of a pure dither of amplitude a in ln xi: the DFT of its differences has magnitude
        # a |1 - exp(-j Omega dt)| N / 2.
        x_ref = self.dither * abs(1.0 - np.exp(-1j * self.omega * s.dt)) * self.n_win / 2.0
        valid = (clean > self.n_win) & (np.sqrt(x2) >= self.x_min * x_ref)
        e = np.where(valid, np.real(mph * np.conj(xph)) / np.maximum(x2, 1e-30), np.nan)

        # Peak seeking on the centre of the creep target.
        ln_xc = st["ln_xc"]
        rate = np.clip(self.k_e * s.dt * (np.nan_to_num(e) - self.e_target) / self.e_target, -self.rate_down,
                       self.rate_up)
        if self.retreat_past:  # past the peak: back off at the full rate
            rate = np.where(np.nan_to_num(e) < 0.0, -self.rate_down, rate)
        ln_xc = np.where(valid, ln_xc + rate, ln_xc)
        margin = np.maximum(self.runaway_abs, self.runaway_sigma * sigma_xi)
        runaway = (xi > np.maximum(self.runaway * st["target"], st["target"] + margin)) & ~reset
        # The leaky peak-hold of the EKF's ln mu (for the drop test and the low-rail cap).
        hold = np.where(reset, ln_mu_ekf, np.maximum(ln_mu_ekf, st["mu_hold"] - self.drop_leak))
        if self.drop_detect > 0.0:  # an adhesion drop: the EKF's mu falls well below its recent peak-hold
            dropped = (ln_mu_ekf < hold - self.drop_detect) & ~reset
            runaway = runaway | dropped
            hold = np.where(dropped, ln_mu_ekf, hold)
        st["mu_hold"] = hold
        ln_xc = np.where(runaway, np.minimum(ln_xc, ln_restart), ln_xc)
        clean = np.where(runaway, 0, clean)  # the window restarts after the slip
        if self.f_cap > 0.0:  # low rail: no further than its peak creepage allows
            ln_xc = np.minimum(ln_xc, self._ln_cap(xi_low, st["mu_hold"]))
        ln_xc = np.clip(ln_xc, ln_floor, self.ln_max)
        phase = self.omega * s.dt * (st["k"] + 1)
        target = np.exp(ln_xc + self.dither * np.sin(phase))

        # Creep PI on the dithered target.
        err = np.clip((target - xi) / target, -self.err_clip, 1.0)
        cap = np.clip(o[:, DEMAND], 0.0, 1.0) * s.available_fraction(w)
        ln_cap = np.log(np.maximum(cap, 1e-6))
        ln_u = np.clip(st["ln_u"] + self.ki * err * s.dt, np.log(self.u_min), np.maximum(ln_cap, np.log(self.u_min)))
        u = np.clip(np.minimum(np.exp(ln_u + self.kp * err), cap), 0.0, 1.0)
        if self.brake > 0.0:  # in a runaway slip: brake with a share of the adhesion torque to get back
            t_adh = np.maximum(o[:, ADHESION], 0.0) * s.f_n / s.force_per_torque
            u = np.where(runaway, -self.brake * t_adh / s.t_max, u)
        st.update(v=v, vdot=vdot, ln_u=ln_u, ln_xc=ln_xc, k=st["k"] + 1, clean=clean, lw=lw, lm=lm, noise_var=noise_var,
                  elasticity=np.where(valid, e, st["elasticity"]), target=target)
        return u.astype(np.float32)[:, None], st
