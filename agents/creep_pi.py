"""Creep PI with a fixed creep target (needs ``ground_speed_sensor=True``): draft."""

from __future__ import annotations

import numpy as np

from agents._common import DEMAND, GROUND_SPEED, OMEGA, Scales, as_batch, batch_state


class CreepPI:
    name = "creep_pi"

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
        v_meas = o[:, GROUND_SPEED] * s.v_scale
        st["v"][reset] = v_meas[reset]
        # alpha-beta tracker on the ground speed (tracks an acceleration without lag, smooths the noise)
        v_pred = st["v"] + s.dt * st["vdot"]
        resid = v_meas - v_pred
        v = v_pred + self.alpha * resid
        vdot = st["vdot"] + self.beta / s.dt * resid
        v_ref = np.maximum(np.abs(v), self.v_min)
        xi = (w * s.r / s.n_i - v) / v_ref
        err = np.clip((self.target - xi) / self.target, -self.err_clip, 1.0)
        cap = np.clip(o[:, DEMAND], 0.0, 1.0) * s.available_fraction(w)
        ln_cap = np.log(np.maximum(cap, 1e-6))
        ln_u = st["ln_u"] + self.ki * err * s.dt
        ln_u = np.clip(ln_u, np.log(self.u_min), np.maximum(ln_cap, np.log(self.u_min)))
        u = np.exp(ln_u + self.kp * err)
        u = np.clip(np.minimum(u, cap), 0.0, 1.0)
        st.update(v=v, vdot=vdot, ln_u=ln_u, xi=xi)
        return u.astype(np.float32)[:, None], st
