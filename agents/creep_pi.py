"""Creep PI with a fixed creep target: the textbook wheel-slip controller, with a ground-speed sensor.

Needs ``ground_speed_sensor=True`` (the observation's 7th entry, the measured vehicle speed / 30 m/s, noise
0.05 m/s rms). This is the baseline that *knows* the creepage (up to the sensor's noise); the sensorless PI
(:mod:`agents.sensorless_pi`) has to do without.

Law (per env, every control period ``dt``)
-----------------------------------------
* **Ground speed**: an alpha-beta tracker ``V^ <- V^ + dt Vdot^ + alpha r``, ``Vdot^ <- Vdot^ + beta/dt r``
  on the residual ``r = V_meas - (V^ + dt Vdot^)``. It follows the vehicle's acceleration without lag
  (a plain low-pass lags a 0.8 m/s^2 ramp by ``a tau``, i.e. 0.01 creepage at 15 m/s for tau = 0.2 s).
* **Creepage**: ``xi^ = (omega_m^ r / n_i - V^) / max(V^, 1 m/s)`` with the EKF's motor speed.
* **PI in the log domain** on the relative creep error ``e = clip((xi* - xi^) / xi*, -5, 1)``::

      ln u_I <- ln u_I + K_i e dt,      u = min(demand, u_I exp(K_p e))

  with anti-windup by clamping ``u_I`` to ``[u_min, demand]`` (the integrator never runs above what can be
  applied). The demand is read as a fraction of the drive's available torque
  ``min(T_max, P_max / |omega|)``, as the benchmark's ``demand_force_n`` does.

Tuning and reasoning
--------------------
* ``target`` xi* = 0.012: a *fixed* target must sit left of the lowest adhesion peak the rail can present.
  On the paper's Polach curves the peak creepage falls with friction and speed: very-low rail peaks at
  0.023 (10 m/s), 0.018 (15 m/s), 0.014 (25 m/s). 0.012 keeps a margin of 15-50 % there plus the creep
  estimate's noise. The price is the known weakness of a fixed target: on dry rail 0.012 is a third of
  the way up the curve (45 % of the dry peak force at 15 m/s), on wet rail 70 %.
* Log-domain integrator: the plant gain ``d xi / d T`` differs 70-fold between dry (contact stiffness
  ~54 kN m per unit creepage at the shaft, creep time constant ~9 ms) and very-low rail near the target
  (~0.8 kN m, ~0.6 s). Integrating ``ln u`` makes the loop gain proportional to the torque level (itself
  ~12x larger on dry than on very low), which absorbs most of that spread; a linear PI tuned for very low
  rail would take seconds to reach the dry operating point.
* ``K_i`` = 6 /s, ``K_p`` = 0.6, error clip -5, from a grid on paper, dry_to_very_low, leaves, oil and
  random:100000-100003 (K_i 3/6, K_p 0.3/0.6, clip 2/5/10): going from (3, 0.3, 2) to (6, 0.6, 5) raised
  the mean utilisation from 0.653 to 0.667 and cut the time past the peak in dry_to_very_low (the
  recovery from the drop) from 5.1 % to 1.2 %. The -5 clip (a creepage 6x the target) lets the first steps
  after an adhesion drop cut the torque by up to e^-3 at once.
* Tracker gains alpha = 0.08, beta = 0.002: measured creep-estimate error 0.0006-0.0012 rms (10-23 m/s)
  against the truth, i.e. 5-10 % of the target; the resulting creepage wander in steady state is
  0.0005-0.0011 rms.

Measured (traction preset, EKF, 10 ms, max_creepage=None, seed 0): paper 0.570 utilisation with 0.4 % of
the time past the peak; dry_to_very_low 0.452 / 1.2 %; tuning set random:100000-100039 mean 0.71 / 0.3 %.
The utilisation is low on dry rail by design (the fixed target), close to 1 on low and very-low rail.
"""

from __future__ import annotations

import numpy as np

from agents._common import DEMAND, GROUND_SPEED, OMEGA, Scales, as_batch, batch_state, ground_speed_creepage


class CreepPI:
    """Fixed-creep-target PI on the ground-speed-sensor creepage (see the module docstring)."""

    name = "creep_pi"
    batch_invariant = True  # rows computed elementwise: a batch gives each row's numbers bit for bit

    def __init__(self, scales: Scales, *, target: float = 0.012, kp: float = 0.6, ki: float = 6.0,
                 alpha: float = 0.08, beta: float = 0.002, v_min: float = 1.0, err_clip: float = 5.0,
                 u_min: float = 0.01, u_start: float = 0.02):
        if scales.obs_dim <= GROUND_SPEED:
            raise ValueError("CreepPI needs the ground-speed sensor: make the env with ground_speed_sensor=True")
        self.s = scales
        self.target, self.kp, self.ki = float(target), float(kp), float(ki)
        self.alpha, self.beta = float(alpha), float(beta)
        self.v_min, self.err_clip, self.u_min, self.u_start = float(v_min), float(err_clip), float(u_min), u_start

    @classmethod
    def from_env(cls, env, **kw) -> CreepPI:
        return cls(Scales.from_env(env), **kw)

    def _init(self, n):
        z = np.zeros(n)
        return {"v": z.copy(), "vdot": z.copy(), "ln_u": np.full(n, np.log(self.u_start)), "xi": z.copy()}

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        s = self.s
        o = as_batch(obs, s.obs_dim)
        n = o.shape[0]
        st, reset = batch_state(state, n, episode_start, self._init)
        w = o[:, OMEGA] * s.w_scale
        xi, v, vdot, _ = ground_speed_creepage(w, o[:, GROUND_SPEED] * s.v_scale, st, reset, s.dt, self.alpha,
                                            self.beta, self.v_min, s.r, s.n_i)
        err = np.clip((self.target - xi) / self.target, -self.err_clip, 1.0)
        cap = np.clip(o[:, DEMAND], 0.0, 1.0) * s.available_fraction(w)
        ln_cap = np.log(np.maximum(cap, 1e-6))
        ln_u = st["ln_u"] + self.ki * err * s.dt
        ln_u = np.clip(ln_u, np.log(self.u_min), np.maximum(ln_cap, np.log(self.u_min)))
        u = np.exp(ln_u + self.kp * err)
        u = np.clip(np.minimum(u, cap), 0.0, 1.0)
        st.update(v=v, vdot=vdot, ln_u=ln_u, xi=xi)
        return u.astype(np.float32)[:, None], st
