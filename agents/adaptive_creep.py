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
   ``ln xi^`` and of ``ln mu^`` (the EKF's adhesion coefficient, its 57 ms lag undone by ``1 + j Omega tau_F``)
   gives their phasors ``X`` and ``M``; ``E = Re(M X*) / |X|^2`` is the curve's elasticity
   ``d ln mu / d ln xi``: 1 in the linear region, 0 at the peak, negative past it. On the Polach curves it
   is nearly the same function of ``xi / xi_peak`` on every rail and speed (about 0.15 at 0.4 of the peak
   creepage, 0.1 at 0.6, 0.05 at 0.8), which makes it a condition-independent set-point.
4. **Peak seeking.** ``d ln xi_c / dt = K_E (E - E*) / E*`` limited to ``[-rate_down, rate_up]``, once the
   window holds a whole clean period with a measurable response (``|X|`` at least ``x_min`` of the dither).
5. **Slips and adhesion drops.** While the measured creepage runs away beyond ``runaway`` x the target and
   ``runaway_abs`` above it, or when the EKF's adhesion coefficient falls by more than ``drop_detect`` in
   ``ln mu`` below its peak-hold (which leaks at ``drop_leak`` per second), the centre falls to
   ``xi_restart`` at once, the window restarts and the drive brakes with ``brake`` x the estimated adhesion
   torque until the wheel is back. ``xi_restart`` lies left of the smallest peak creepage of the paper's
   curves (0.014 on very-low rail at 25 m/s) with the dither's swing, so that the seeker climbs to the new
   peak from its stable side.
6. **Creep PI** on ``xi*`` (log domain, anti-windup by clamping to the demand), as in :mod:`agents.creep_pi`.

Choices (tuned only on validation scenarios, random:100000-100029 and the named paper, dry_to_very_low,
leaves, oil, low and dry, then checked on random:100030-100099; the README's Results section has the
held-out figures; the documentation's tuning notes list every setting measured):

* The force for the elasticity is the EKF's adhesion estimate with its 57 ms lag undone at the dither
  frequency (``force="ekf"``), with ``E*`` = 0.12 (about half the peak creepage, 95 % of the peak force).
  The shaft balance ``T_applied - J_eqv dw/dt`` (``force="torque_balance"``) is noisier: it needs ``E*``
  0.08 for the same operating point (0.929 utilisation / 1.0 % past the peak against 0.931 / 0.9 %).
* ``xi_restart`` 0.008: restarting at the start-up target (0.012-0.015) put the dithered target past the
  peak on very-low rail at speed (0.81-1.34 of it) until the first clean window; 0.008 cut the time past the
  peak on random:100000-100029 from 1.3 to 0.9 % (utilisation 0.933 -> 0.931). The drop detector (0.15 in
  ``ln mu``, a 14 % fall) catches a drop that the creep PI rides on the falling side without a runaway.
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
)


class AdaptiveCreep:
    """Creep PI with an extremum-seeking creep target (see the module docstring)."""

    name = "adaptive_creep"
    env_kwargs = {"ground_speed_sensor": True}
    information = "ground_speed"

    def __init__(self, scales: Scales, *, e_target: float = 0.12, k_e: float = 1.0, rate_up: float = 8.0,
                 rate_down: float = 3.0, dither: float = 0.25, f_dither: float = 5.0, tau_f: float = 0.057,
                 x_min: float = 0.2, runaway: float = 1.5, runaway_abs: float = 0.006, brake: float = 0.3,
                 xi_start: float = 0.015, xi_restart: float = 0.008, xi_min: float = 0.006, xi_max: float = 0.4,
                 force: str = "ekf",
                 retreat_past: bool = False, kp: float = 0.6, ki: float = 6.0, err_clip: float = 5.0,
                 alpha: float = 0.08, beta: float = 0.002, v_min: float = 1.0, u_min: float = 0.01,
                 u_start: float = 0.02, drop_detect: float = 0.15, drop_leak: float = 0.5):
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
        if not 0.0 <= drop_detect <= 2.0:
            raise ValueError(f"AdaptiveCreep: drop_detect must be in [0, 2] (a fall of ln mu; 0 turns it off), got "
                             f"{drop_detect!r}")
        if force not in ("ekf", "torque_balance"):
            raise ValueError(f"AdaptiveCreep: force must be 'ekf' or 'torque_balance', got {force!r}")
        self.force = force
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
                "dx": np.zeros((n, self.n_win)), "dm": np.zeros((n, self.n_win)), "lx": z.copy(), "lm": z.copy(),
                "elasticity": np.full(n, np.nan), "target": np.full(n, np.exp(self.ln_start))}

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        s = self.s
        o = as_batch(obs, s.obs_dim)
        n = o.shape[0]
        st, reset = batch_state(state, n, episode_start, self._init)
        w = o[:, OMEGA] * s.w_scale
        xi, v, vdot = ground_speed_creepage(w, o[:, GROUND_SPEED] * s.v_scale, st, reset, s.dt, self.alpha,
                                            self.beta, self.v_min, s.r, s.n_i)

        # Elasticity from the last dither period (differences of ln xi and ln mu).
        lx = np.log(np.maximum(xi, 1e-4))
        ln_mu_ekf = np.log(np.maximum(o[:, ADHESION], 1e-4))  # the EKF's adhesion coefficient (also the drop test)
        if self.force == "ekf":
            lm = ln_mu_ekf
        else:  # the shaft balance: the torque applied over the last step minus the inertia's share
            mu = (o[:, PREV_ACTION] * s.t_max - s.j_eqv * o[:, ACCEL] * s.a_scale) * s.force_per_torque / s.f_n
            lm = np.log(np.maximum(mu, 1e-4))
        k = st["k"] % self.n_win
        rows = np.arange(n)
        first = reset | (st["clean"] == 0)
        st["dx"][rows, k] = np.where(first, 0.0, lx - st["lx"])
        st["dm"][rows, k] = np.where(first, 0.0, lm - st["lm"])
        clean = np.where(reset, 0, st["clean"] + 1)
        xph = st["dx"] @ self.basis
        mph = (st["dm"] @ self.basis) * self.lag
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
        runaway = (xi > np.maximum(self.runaway * st["target"], st["target"] + self.runaway_abs)) & ~reset
        if self.drop_detect > 0.0:  # an adhesion drop: the EKF's mu falls well below its recent peak-hold
            hold = np.where(reset, ln_mu_ekf, np.maximum(ln_mu_ekf, st["mu_hold"] - self.drop_leak))
            dropped = (ln_mu_ekf < hold - self.drop_detect) & ~reset
            runaway = runaway | dropped
            st["mu_hold"] = np.where(dropped, ln_mu_ekf, hold)
        ln_xc = np.where(runaway, np.minimum(ln_xc, self.ln_restart), ln_xc)
        clean = np.where(runaway, 0, clean)  # the window restarts after the slip
        ln_xc = np.clip(ln_xc, self.ln_min, self.ln_max)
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
        st.update(v=v, vdot=vdot, ln_u=ln_u, ln_xc=ln_xc, k=st["k"] + 1, clean=clean, lx=lx, lm=lm,
                  elasticity=np.where(valid, e, st["elasticity"]), target=target)
        return u.astype(np.float32)[:, None], st
